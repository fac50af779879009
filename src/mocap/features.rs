//! Per-frame features of a marker set (§3–§5): robot-frame positions q, velocities q̇,
//! mocap angles θ, plus the report-only acceleration and kinetic energy.
//!
//! Arrays are frame-major and contiguous (`q[t * n + j]`), the layout the evaluators and the
//! GPU upload use as they are.

use serde::Serialize;

use crate::error::{Error, Result};
use crate::mocap::filter;
use crate::mocap::markerset::Resolved;
use crate::mocap::motion::Motion;
use crate::vec3::norm;

/// Which mocap angles feed W (§4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AngleMode {
    /// θ_j = θz, one column per virtual marker.
    Z,
    /// (θx, θy, θz) per virtual marker, 3n columns.
    Xyz,
}

/// How q is made relative to the root (§3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RootMode {
    /// Subtract M_root(t) every frame.
    Frame,
    /// Subtract M_root(0): keeps the human's travel.
    First,
}

crate::choice::choice!(AngleMode { Z => "z", Xyz => "xyz" });
crate::choice::choice!(RootMode {
    Frame => "frame",
    First => "first",
});

/// The scale s of §3.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    Fixed(f64),
    /// reach / 95th percentile of max_j |M_j − M_root|.
    Auto,
}

impl std::str::FromStr for Scale {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        if s.eq_ignore_ascii_case("auto") {
            return Ok(Scale::Auto);
        }
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() && v > 0.0 => Ok(Scale::Fixed(v)),
            _ => Err(format!("`{s}` is neither `auto` nor a positive number")),
        }
    }
}

/// Options of the feature pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct FeatureOptions {
    pub angles: AngleMode,
    pub scale: Scale,
    pub root_mode: RootMode,
    /// Butterworth smoothing of the velocities (§5); false is `--no-smooth`.
    pub smooth: bool,
    /// `--angle-filter C` (§10): each column of θ(t) low-passed with the zero-phase
    /// Butterworth filter of §5 at cutoff C (fraction of Nyquist, 0 < C < 1) before W applies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angle_filter: Option<f64>,
    /// `--bias` (§10): θ gets a last column of ones, so W's last column is the bias b in
    /// θ̂ = Wθ + b (M more genes).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub bias: bool,
    /// `--root-offset X,Y,Z` (§3), m: added to every q_j after scaling, it places the
    /// performer's root relative to the robot's base (`0,0,0.5`: the pelvis 0.5 m above the
    /// mounting plane). Written only when not zero.
    #[serde(default, skip_serializing_if = "is_zero_offset")]
    pub root_offset: [f64; 3],
}

/// Whether a root offset is 0,0,0 (files then leave it out).
pub(crate) fn is_zero_offset(o: &[f64; 3]) -> bool {
    *o == [0.0; 3]
}

/// The largest fixed `--scale` accepted (metres of robot per metre of performer).
pub const MAX_SCALE: f64 = 1000.0;

/// The largest |component| of `--root-offset` accepted, m.
pub const MAX_ROOT_OFFSET: f64 = 100.0;

/// `X,Y,Z` (metres) as a root offset: three finite numbers.
pub fn parse_root_offset(text: &str) -> std::result::Result<[f64; 3], String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    match parts.as_slice() {
        [x, y, z] => match (x.parse::<f64>(), y.parse::<f64>(), z.parse::<f64>()) {
            (Ok(x), Ok(y), Ok(z)) if [x, y, z].iter().all(|v| v.is_finite()) => Ok([x, y, z]),
            _ => Err(format!(
                "`{text}`: expected three finite numbers X,Y,Z (metres)"
            )),
        },
        _ => Err(format!("`{text}`: expected X,Y,Z (metres), e.g. 0,0,0.5")),
    }
}

impl FeatureOptions {
    /// A fixed scale finite in (0, 1000], an angle filter's cutoff in (0, 1).
    pub fn validate(&self) -> crate::Result<()> {
        if let Scale::Fixed(v) = self.scale {
            if !(v.is_finite() && v > 0.0 && v <= MAX_SCALE) {
                return Err(crate::Error::param(
                    "scale",
                    v,
                    format!("must be `auto` or a number in (0, {MAX_SCALE}]"),
                ));
            }
        }
        if let Some(v) = self
            .root_offset
            .iter()
            .find(|v| !(v.is_finite() && v.abs() <= MAX_ROOT_OFFSET))
        {
            return Err(crate::Error::param(
                "root-offset",
                v,
                format!("each component must be a number of metres within ±{MAX_ROOT_OFFSET}"),
            ));
        }
        if let Some(c) = self.angle_filter {
            if !(c.is_finite() && c > 0.0 && c < 1.0) {
                return Err(crate::Error::param(
                    "angle-filter",
                    c,
                    "must be a cutoff between 0 and 1 (fraction of Nyquist)",
                ));
            }
        }
        Ok(())
    }
}

impl Default for FeatureOptions {
    fn default() -> Self {
        FeatureOptions {
            angles: AngleMode::Z,
            scale: Scale::Fixed(1.0),
            root_mode: RootMode::Frame,
            smooth: true,
            angle_filter: None,
            bias: false,
            root_offset: [0.0; 3],
        }
    }
}

/// The features of one motion under one marker set.
#[derive(Debug, Clone, Serialize)]
pub struct Features {
    /// Frame rate, Hz.
    pub fps: f64,
    /// Frames T.
    pub frames: usize,
    /// Virtual marker names (n).
    pub names: Vec<String>,
    /// For each virtual marker, its parent's index among `names` when the parent is a member.
    pub parents: Vec<Option<usize>>,
    /// (robot joint 0-based, marker index) pairs of the set.
    pub pairs: Vec<(usize, usize)>,
    pub angle_mode: AngleMode,
    /// θ has a last column of ones for the bias (`--bias`, §10).
    pub bias: bool,
    /// The scale s actually used.
    pub scale: f64,
    /// q_j(t), m, robot frame: `q[t * n + j]`.
    pub q: Vec<[f64; 3]>,
    /// q̇_j(t), m/s: `qd[t * n + j]`.
    pub qd: Vec<[f64; 3]>,
    /// θ(t), rad: `theta[t * na + c]` with na = n (z) or 3n (xyz), plus one column of ones
    /// with `--bias`.
    pub theta: Vec<f64>,
}

const EPS: f64 = 2.220446049250313e-16;

/// The segment angles of §4 for a vector (x, y, z) = M_j − M_p.
pub fn segment_angles(v: [f64; 3]) -> [f64; 3] {
    let [x, y, z] = v;
    [
        (x / (y * y + z * z + EPS).sqrt()).atan(),
        (y / (x * x + z * z + EPS).sqrt()).atan(),
        (z / (x * x + y * y + EPS).sqrt()).atan(),
    ]
}

/// The mocap angles θ of one frame (§4) from its virtual marker positions `m` (members, then
/// helpers): per member j, the segment angles of M_j − M_parent(j), θz alone (`out` has n
/// entries) or (θx, θy, θz) (3n). The offline features and the live mapping (§17) both use it.
pub fn frame_angles(m: &[[f64; 3]], parents: &[usize], mode: AngleMode, out: &mut [f64]) {
    for (j, &p) in parents.iter().enumerate() {
        let (a, b) = (m[j], m[p]);
        let ang = segment_angles([a[0] - b[0], a[1] - b[1], a[2] - b[2]]);
        match mode {
            AngleMode::Z => out[j] = ang[2],
            AngleMode::Xyz => out[3 * j..3 * j + 3].copy_from_slice(&ang),
        }
    }
}

impl Features {
    /// Number of virtual markers n.
    pub fn markers(&self) -> usize {
        self.names.len()
    }

    /// Number of angle columns (n or 3n), i.e. the columns of W.
    pub fn angle_columns(&self) -> usize {
        self.human_columns() + usize::from(self.bias)
    }

    /// Columns of θ that are mocap angles (n, or 3n with `--angles xyz`): all but the bias's.
    pub fn human_columns(&self) -> usize {
        match self.angle_mode {
            AngleMode::Z => self.markers(),
            AngleMode::Xyz => 3 * self.markers(),
        }
    }

    /// Computes q, q̇ and θ for a gap-filled motion. `reach` is the robot's (for `--scale auto`).
    pub fn compute(
        motion: &Motion,
        set: &Resolved,
        opts: &FeatureOptions,
        reach: f64,
    ) -> Result<Features> {
        let t_count = motion.frames;
        if t_count < 8 {
            return Err(Error::Data {
                context: motion.name(),
                what: format!("{t_count} frames; velocities need at least 8 (§5)"),
            });
        }
        let n = set.names.len();
        let v_count = set.slots.len();
        // Virtual marker positions, frame-major over all virtual markers (members + helpers).
        let mut m = vec![[0.0f64; 3]; t_count * v_count];
        for (v, slots) in set.slots.iter().enumerate() {
            let inv = 1.0 / slots.len() as f64;
            for &k in slots {
                for (t, p) in motion.trajectory(k).iter().enumerate() {
                    let dst = &mut m[t * v_count + v];
                    for c in 0..3 {
                        dst[c] += p[c] * inv;
                    }
                }
            }
        }
        if let Some(i) = m.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
            return Err(Error::Data {
                context: motion.name(),
                what: format!(
                    "virtual marker `{}` is not finite at frame {} (gaps not filled?)",
                    set.names.get(i % v_count).map_or("helper", |s| s.as_str()),
                    i / v_count
                ),
            });
        }
        let root = set.root;
        let rel = |t: usize, j: usize| -> [f64; 3] {
            let rt = match opts.root_mode {
                RootMode::Frame => t,
                RootMode::First => 0,
            };
            let (a, b) = (m[t * v_count + j], m[rt * v_count + root]);
            [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
        };
        let scale = match opts.scale {
            Scale::Fixed(s) => s,
            Scale::Auto => {
                let mut extent: Vec<f64> = (0..t_count)
                    .map(|t| (0..n).map(|j| norm(rel(t, j))).fold(0.0, f64::max))
                    .collect();
                let p95 = percentile(&mut extent, 95.0);
                if p95.is_nan() || p95 <= 0.0 {
                    return Err(Error::Data {
                        context: motion.name(),
                        what: "--scale auto: the markers never leave the root".into(),
                    });
                }
                reach / p95
            }
        };
        let mut q = vec![[0.0; 3]; t_count * n];
        for t in 0..t_count {
            for j in 0..n {
                let r = rel(t, j);
                q[t * n + j] = [r[0] * scale, r[1] * scale, r[2] * scale];
            }
        }
        // §3: the performer placed relative to the base (nothing added at 0, so every earlier
        // number stays bit for bit).
        let o = opts.root_offset;
        if !is_zero_offset(&o) {
            for p in &mut q {
                *p = [p[0] + o[0], p[1] + o[1], p[2] + o[2]];
            }
        }
        let qd = velocities(&q, t_count, n, motion.fps, opts.smooth);
        let na = match opts.angles {
            AngleMode::Z => n,
            AngleMode::Xyz => 3 * n,
        };
        let mut theta = vec![0.0; t_count * na];
        for t in 0..t_count {
            frame_angles(
                &m[t * v_count..(t + 1) * v_count],
                &set.parents,
                opts.angles,
                &mut theta[t * na..(t + 1) * na],
            );
        }
        if let Some(c) = opts.angle_filter {
            filter_columns(&mut theta, na, c)?;
        }
        if opts.bias {
            // A constant last column: W's last column is the bias b (θ̂ = Wθ + b).
            theta = theta
                .chunks(na)
                .flat_map(|row| row.iter().copied().chain([1.0]))
                .collect();
        }
        let parents = set
            .parents
            .iter()
            .map(|&p| if p < n { Some(p) } else { None })
            .collect();
        Ok(Features {
            fps: motion.fps,
            frames: t_count,
            names: set.names.clone(),
            parents,
            pairs: set.pairs.clone(),
            angle_mode: opts.angles,
            bias: opts.bias,
            scale,
            q,
            qd,
            theta,
        })
    }

    /// Savitzky–Golay acceleration of every q_j (§5, reports only): `[t * n + j]`, m/s².
    #[allow(clippy::needless_range_loop)] // gathers strided signals; indices are the clearest
    pub fn acceleration(&self) -> Vec<[f64; 3]> {
        let (t_count, n) = (self.frames, self.markers());
        let mut out = vec![[0.0; 3]; t_count * n];
        let mut sig = vec![0.0; t_count];
        for j in 0..n {
            for c in 0..3 {
                for t in 0..t_count {
                    sig[t] = self.q[t * n + j][c];
                }
                if let Some(a) = filter::savgol_accel(&sig, self.fps) {
                    for t in 0..t_count {
                        out[t * n + j][c] = a[t];
                    }
                }
            }
        }
        out
    }

    /// Kinetic energy K(t) = Σ_j ½ m_j |q̇_j|² (§5, reports only), J, with the 88.8 kg body
    /// split by Winter's fractions over the segments the markers are assigned to.
    pub fn kinetic_energy(&self) -> Vec<f64> {
        let masses = marker_masses(&self.names);
        let n = self.markers();
        (0..self.frames)
            .map(|t| {
                (0..n)
                    .map(|j| {
                        let v = self.qd[t * n + j];
                        0.5 * masses[j] * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
                    })
                    .sum()
            })
            .collect()
    }
}

/// Percentile with linear interpolation between order statistics (numpy's default).
pub fn percentile(values: &mut [f64], p: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    let pos = p / 100.0 * (values.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    values[lo] + (values[hi] - values[lo]) * (pos - lo as f64)
}

/// §5 velocities of every coordinate of every q_j.
fn velocities(q: &[[f64; 3]], t_count: usize, n: usize, fps: f64, smooth: bool) -> Vec<[f64; 3]> {
    let mut qd = vec![[0.0; 3]; t_count * n];
    let mut sig = vec![0.0; t_count];
    let mut out = vec![0.0; t_count];
    for j in 0..n {
        for c in 0..3 {
            for t in 0..t_count {
                sig[t] = q[t * n + j][c];
            }
            let ok = filter::velocity_into(&sig, fps, smooth, &mut out);
            debug_assert!(ok, "length checked by the caller");
            for t in 0..t_count {
                qd[t * n + j][c] = out[t];
            }
        }
    }
    qd
}

/// Winter's segment fractions of body mass (§5).
const BODY_MASS: f64 = 88.8;

/// Body segment a virtual marker belongs to, by its name (documented choice: the marker at a
/// joint belongs to the segment distal to it, e.g. the elbow to the forearm).
fn segment_of(name: &str) -> (&'static str, f64, char) {
    let lower = crate::mocap::motion::strip_subject(name).to_ascii_lowercase();
    let side = match lower.chars().next() {
        Some('l') if lower.len() > 1 && !lower.starts_with("lower") => 'l',
        Some('r') => 'r',
        _ => 'c',
    };
    let has = |keys: &[&str]| keys.iter().any(|k| lower.contains(k));
    if has(&["head", "fhd", "bhd", "neck", "c7"]) {
        ("head", 0.081, 'c')
    } else if has(&["shoulder", "uparm", "sho", "upa"]) {
        ("uparm", 0.028, side)
    } else if has(&["elbow", "forearm", "elb", "frm"]) {
        ("forearm", 0.016, side)
    } else if has(&["wrist", "hand", "wra", "wrb", "fin"]) {
        ("hand", 0.006, side)
    } else if has(&["hip", "thigh", "thi", "asi", "psi", "fwt", "bwt"]) && side != 'c' {
        ("thigh", 0.100, side)
    } else if has(&["knee", "shin", "kne", "tib", "shn"]) {
        ("shank", 0.0465, side)
    } else if has(&["ankle", "foot", "ank", "hee", "toe", "mt5", "mt1"]) {
        ("foot", 0.0145, side)
    } else {
        ("trunk", 0.497, 'c')
    }
}

/// Mass assigned to each virtual marker, kg.
pub fn marker_masses(names: &[String]) -> Vec<f64> {
    let segs: Vec<_> = names.iter().map(|n| segment_of(n)).collect();
    segs.iter()
        .map(|&(s, frac, side)| {
            let count = segs
                .iter()
                .filter(|&&(s2, _, side2)| s2 == s && side2 == side)
                .count();
            BODY_MASS * frac / count as f64
        })
        .collect()
}

/// Low-passes every column of a frame-major `[t * cols + c]` array with the §5 zero-phase
/// Butterworth filter (order 2) at cutoff `c` (fraction of Nyquist).
fn filter_columns(x: &mut [f64], cols: usize, c: f64) -> Result<()> {
    if !(c.is_finite() && c > 0.0 && c < 1.0) {
        return Err(crate::Error::param(
            "angle-filter",
            c,
            "must be a cutoff between 0 and 1 (fraction of Nyquist)",
        ));
    }
    let (b, a) = crate::mocap::filter::butter2_lowpass(c);
    let frames = x.len() / cols.max(1);
    let mut column = vec![0.0; frames];
    for j in 0..cols {
        for t in 0..frames {
            column[t] = x[t * cols + j];
        }
        if !crate::mocap::filter::filtfilt_in_place(&b, &a, &mut column) {
            return Err(crate::Error::param(
                "angle-filter",
                c,
                format!("needs more than 6 frames; the motion has {frames}"),
            ));
        }
        for t in 0..frames {
            x[t * cols + j] = column[t];
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_of_axis_vectors() {
        let a = segment_angles([0.0, 0.0, 1.0]);
        assert!((a[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-6);
        assert!(a[0].abs() < 1e-12 && a[1].abs() < 1e-12);
        let b = segment_angles([1.0, 0.0, 1.0]);
        assert!((b[2] - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
    }

    #[test]
    fn percentile_matches_numpy() {
        let mut v: Vec<f64> = (1..=10).map(f64::from).collect();
        assert!((percentile(&mut v, 95.0) - 9.55).abs() < 1e-12);
    }
}
