//! §10 feasibility, defined once here in plain f64: how far a joint trajectory θ̂(t) is from
//! being executable by the robot — position limits, velocity and acceleration limits at a time
//! scale k, the mounting plane (floor) and self-collision of the link capsules. Every report
//! (evaluate, optimize, retarget, playback) and every backend's G is this definition.
//!
//! Per-frame violations are dimensionless and ≥ 0; G is the frame mean of the kinds that count
//! (`--constraints`); a solution is feasible when G ≤ [`FEASIBLE`].

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::robot::{Kinematics, Robot};
use crate::vec3::{add, dist, dot, scale, sub};

/// A solution is feasible when G ≤ this (§10).
pub const FEASIBLE: f64 = 1e-9;

/// Legs of a link shorter than this are dropped (§10), m.
const MIN_LEG_M: f64 = 1e-6;

/// The five kinds of violation, in report order.
pub const KINDS: [&str; 5] = ["pos", "vel", "acc", "floor", "coll"];

/// Which kinds count in G (`--constraints pos,vel,acc,floor,coll`; all by default).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Constraints {
    pub pos: bool,
    pub vel: bool,
    pub acc: bool,
    pub floor: bool,
    pub coll: bool,
}

impl Default for Constraints {
    fn default() -> Self {
        Constraints {
            pos: true,
            vel: true,
            acc: true,
            floor: true,
            coll: true,
        }
    }
}

impl Constraints {
    /// Parses a comma-separated list of kinds (`pos,vel`); `all` is every kind.
    pub fn parse(text: &str) -> Result<Constraints> {
        if text.trim() == "all" {
            return Ok(Constraints::default());
        }
        let mut c = Constraints {
            pos: false,
            vel: false,
            acc: false,
            floor: false,
            coll: false,
        };
        for kind in text.split(',').map(str::trim) {
            match kind {
                "pos" => c.pos = true,
                "vel" => c.vel = true,
                "acc" => c.acc = true,
                "floor" => c.floor = true,
                "coll" => c.coll = true,
                other => {
                    return Err(Error::param(
                        "constraints",
                        other,
                        format!("is not a constraint kind ({} or all)", KINDS.join(", ")),
                    ))
                }
            }
        }
        Ok(c)
    }

    /// The kinds as a list, in [`KINDS`] order.
    pub fn names(&self) -> Vec<&'static str> {
        KINDS
            .iter()
            .zip(self.mask())
            .filter(|(_, on)| *on)
            .map(|(k, _)| *k)
            .collect()
    }

    /// Which of [`KINDS`] count, in that order.
    pub fn mask(&self) -> [bool; 5] {
        [self.pos, self.vel, self.acc, self.floor, self.coll]
    }
}

/// The settings of §10 besides the robot: which kinds count, the time scale and the floor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FeasibilityParams {
    /// Kinds that count in G.
    #[serde(default)]
    pub constraints: Constraints,
    /// k ≥ 1: the robot executes frame t at time t·k/fps (`--time-scale`).
    #[serde(default = "one")]
    pub time_scale: f64,
    /// Height of the mounting plane in the base frame, m; `None` = no floor (`--no-floor`),
    /// written `"none"` (TOML has no null).
    #[serde(default = "floor_zero", with = "floor_form")]
    pub floor: Option<f64>,
}

/// `floor` in files: a height in metres, or `"none"`.
mod floor_form {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    #[serde(untagged)]
    enum Form {
        Height(f64),
        Word(String),
    }

    pub fn serialize<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(z) => Form::Height(*z),
            None => Form::Word("none".into()),
        }
        .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        match Form::deserialize(d)? {
            Form::Height(z) => Ok(Some(z)),
            Form::Word(w) if w == "none" => Ok(None),
            Form::Word(w) => Err(serde::de::Error::custom(format!(
                "floor must be a height in metres or \"none\", not {w:?}"
            ))),
        }
    }
}

fn one() -> f64 {
    1.0
}
fn floor_zero() -> Option<f64> {
    Some(0.0)
}

impl Default for FeasibilityParams {
    fn default() -> Self {
        FeasibilityParams {
            constraints: Constraints::default(),
            time_scale: 1.0,
            floor: Some(0.0),
        }
    }
}

impl FeasibilityParams {
    /// Checks the time scale (k in [1, 1000]) and the floor height (|z| ≤ 100 m).
    pub fn validate(&self) -> Result<()> {
        if !(self.time_scale.is_finite() && (1.0..=1000.0).contains(&self.time_scale)) {
            return Err(Error::param(
                "time-scale",
                self.time_scale,
                "must be in [1, 1000] (k = 2 plays the motion at half speed)",
            ));
        }
        if let Some(z) = self.floor {
            if !(z.is_finite() && z.abs() <= 100.0) {
                return Err(Error::param(
                    "floor",
                    z,
                    "must be a height in [-100, 100] m",
                ));
            }
        }
        Ok(())
    }
}

/// One kind's share of a report: its mean over frames and how many frames violate it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct KindReport {
    pub mean: f64,
    pub frames: usize,
}

/// The §10 report of one trajectory (the `"feasibility"` object of every JSON output).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Feasibility {
    /// Mean over frames of the counted kinds' violations.
    #[serde(rename = "G")]
    pub g: f64,
    /// G ≤ 1e-9.
    pub feasible: bool,
    /// The time scale k the velocities and accelerations were taken at.
    pub time_scale: f64,
    pub pos: KindReport,
    pub vel: KindReport,
    pub acc: KindReport,
    pub floor: KindReport,
    pub coll: KindReport,
}

impl Feasibility {
    /// `feasibility at k = …: G … (feasible); pos … (n frames), …`, the line every command
    /// prints; a robot without any amax says `acc: not checked (no amax)` instead of counting
    /// zero frames.
    pub fn line(&self, robot: &Robot) -> String {
        let kinds = [
            ("pos", &self.pos),
            ("vel", &self.vel),
            ("acc", &self.acc),
            ("floor", &self.floor),
            ("coll", &self.coll),
        ];
        let no_amax: Vec<&str> = (robot.joints.iter())
            .filter(|j| j.amax.is_none())
            .map(|j| j.name.as_str())
            .collect();
        let parts: Vec<String> = kinds
            .iter()
            .map(|(name, k)| match *name {
                "acc" if no_amax.len() == robot.dof() => "acc: not checked (no amax)".to_string(),
                "acc" if !no_amax.is_empty() => format!(
                    "acc {:.3e} ({} frames; not checked for {}: no amax)",
                    k.mean,
                    k.frames,
                    no_amax.join(", ")
                ),
                _ => format!("{name} {:.3e} ({} frames)", k.mean, k.frames),
            })
            .collect();
        format!(
            "feasibility at k = {}: G {:.4e} ({}); {}",
            self.time_scale,
            self.g,
            if self.feasible {
                "feasible"
            } else {
                "infeasible"
            },
            parts.join(", ")
        )
    }

    /// The kinds with violating frames, as (name for people, frames), in report order.
    pub fn failing(&self) -> Vec<(&'static str, usize)> {
        [
            ("position limits", self.pos.frames),
            ("velocity", self.vel.frames),
            ("acceleration", self.acc.frames),
            ("floor", self.floor.frames),
            ("self-collision", self.coll.frames),
        ]
        .into_iter()
        .filter(|(_, n)| *n > 0)
        .collect()
    }

    /// The failing checks no retiming can change (position limits, floor, self-collision).
    pub fn geometric_failing(&self) -> Vec<(&'static str, usize)> {
        let mut f = self.failing();
        f.retain(|(what, _)| !matches!(*what, "velocity" | "acceleration"));
        f
    }
}

/// The failing checks of a solution with fitness `fitness`: `f.failing()`, preceded by
/// `fitness not finite` when it is NaN or infinite (fail closed: such a mapping is never
/// called executable).
pub fn failing_with_fitness(
    f: &Feasibility,
    fitness: f64,
    frames: usize,
) -> Vec<(&'static str, usize)> {
    let mut out = f.failing();
    if !fitness.is_finite() {
        out.insert(0, ("fitness not finite", frames));
    }
    out
}

/// The §9 verdict line: `executable on ROBOT: yes`, or `NO — ` with each failing check and
/// its frame count (and `extra` checks such as playback's torque saturation).
pub fn verdict(robot: &str, failing: &[(&str, usize)], frames: usize) -> String {
    if failing.is_empty() {
        return format!("executable on {robot}: yes");
    }
    let list: Vec<String> = failing
        .iter()
        .map(|(what, n)| format!("{what} {n}/{frames} frames"))
        .collect();
    format!("executable on {robot}: NO — {}", list.join(", "))
}

/// One capsule segment in the base frame, with the index of the link it belongs to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub link: usize,
    pub a: [f64; 3],
    pub b: [f64; 3],
    /// How many joints (the first ones of the chain) move `a` and `b`: the exact gradient
    /// (§13) differentiates an endpoint by those joints only.
    pub moved: [usize; 2],
}

/// The link capsules of a robot (§10): which link pairs are checked for self-collision.
#[derive(Debug, Clone, PartialEq)]
pub struct Capsules {
    /// Radius of link i's capsules, m.
    pub radius: Vec<f64>,
    /// Checked pairs (j, k), 0-based, j < k.
    pub pairs: Vec<(usize, usize)>,
    /// Per link: whether its d-leg and its a-leg are segments (at least 1e-6 m long).
    pub legs: Vec<[bool; 2]>,
}

impl Capsules {
    /// Link i is checked against link k ≥ i + 2 when the links strictly between them are
    /// together longer than r_i + r_k (links joined directly, or only through links too short
    /// to separate them, touch at their shared joint by construction). A link without a leg
    /// longer than 1e-6 m has no capsule and is never checked.
    pub fn new(robot: &Robot) -> Capsules {
        let radius: Vec<f64> = robot.joints.iter().map(|j| j.radius).collect();
        // Leg lengths are constant: the first along the joint axis, the second from the
        // corner to the next joint, both fixed in the link (DH: |d_i| and |a_i|).
        let kin = robot.kinematics();
        let pose = kin.pose(&vec![0.0; robot.dof()]);
        let leg_lengths: Vec<[f64; 2]> = (1..=robot.dof())
            .map(|i| {
                let c = pose.corner(&kin, i);
                [kin.links[i - 1].leg.abs(), dist(c, pose.points[i])]
            })
            .collect();
        let length: Vec<f64> = leg_lengths.iter().map(|l| l[0] + l[1]).collect();
        let legs: Vec<[bool; 2]> = leg_lengths
            .iter()
            .map(|l| [l[0] >= MIN_LEG_M, l[1] >= MIN_LEG_M])
            .collect();
        let has = |i: usize| legs[i][0] || legs[i][1];
        let n = robot.dof();
        let mut pairs = Vec::new();
        for j in 0..n {
            for k in j + 2..n {
                let between: f64 = length[j + 1..k].iter().sum();
                if between > radius[j] + radius[k] && has(j) && has(k) {
                    pairs.push((j, k));
                }
            }
        }
        Capsules {
            radius,
            pairs,
            legs,
        }
    }
}

/// The capsule segments of every link for joint coordinates `theta`: link i's first leg from
/// joint i's origin along its axis to the corner c_i (DH: the d-leg, by d_i along z_{i−1}),
/// and its second leg from c_i to p_i (DH: the a-leg; a URDF link is this one segment
/// p_{i−1} → p_i) (§10, §12); legs shorter than 1e-6 m are dropped. Appends to `out` in link
/// order.
pub fn segments(kin: &Kinematics, theta: &[f64], out: &mut Vec<Segment>) {
    out.clear();
    let pose = kin.pose(theta);
    for i in 0..kin.dof() {
        let origin = pose.points[i];
        let corner = pose.corner(kin, i + 1);
        let end = pose.points[i + 1];
        // The corner lies on joint i+1's axis (0-based i), so only joints ≤ i move it.
        for (a, b, moved) in [(origin, corner, [i, i]), (corner, end, [i, i + 1])] {
            if dist(a, b) >= MIN_LEG_M {
                out.push(Segment {
                    link: i,
                    a,
                    b,
                    moved,
                });
            }
        }
    }
}

/// Smallest distance between two points of segments p0–p1 and q0–q1: the standard
/// closest-points computation (Ericson, Real-Time Collision Detection §5.1.9), robust for
/// parallel and zero-length segments.
pub fn segment_distance(p0: [f64; 3], p1: [f64; 3], q0: [f64; 3], q1: [f64; 3]) -> f64 {
    let (_, _, cp, cq) = closest_points(p0, p1, q0, q1);
    dist(cp, cq)
}

/// The closest points of segments p0–p1 and q0–q1: (s, t, p0 + s·(p1 − p0), q0 + t·(q1 − q0)),
/// s, t ∈ [0, 1] (Ericson §5.1.9; for parallel segments s = 0 where the overlap allows).
pub fn closest_points(
    p0: [f64; 3],
    p1: [f64; 3],
    q0: [f64; 3],
    q1: [f64; 3],
) -> (f64, f64, [f64; 3], [f64; 3]) {
    const EPS: f64 = 1e-18;
    let d1 = sub(p1, p0);
    let d2 = sub(q1, q0);
    let r = sub(p0, q0);
    let a = dot(d1, d1);
    let e = dot(d2, d2);
    let f = dot(d2, r);
    let (s, t);
    if a <= EPS && e <= EPS {
        return (0.0, 0.0, p0, q0);
    }
    if a <= EPS {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = dot(d1, r);
        if e <= EPS {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = dot(d1, d2);
            let denom = a * e - b * b;
            // Parallel segments (denom ≈ 0): any s works; take 0 and let t follow.
            let mut s0 = if denom > EPS * a * e {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t0 = (b * s0 + f) / e;
            if t0 < 0.0 {
                t0 = 0.0;
                s0 = (-c / a).clamp(0.0, 1.0);
            } else if t0 > 1.0 {
                t0 = 1.0;
                s0 = ((b - c) / a).clamp(0.0, 1.0);
            }
            s = s0;
            t = t0;
        }
    }
    (s, t, add(p0, scale(d1, s)), add(q0, scale(d2, t)))
}

/// numpy.gradient along frames (central differences, one-sided first-order at the ends,
/// `edge_order=1`) with spacing `delta`, per joint. Frame-major `[t * dof + i]`.
pub fn gradient(x: &[f64], dof: usize, delta: f64) -> Vec<f64> {
    let mut out = vec![0.0; x.len()];
    gradient_into(x, dof, delta, &mut out);
    out
}

/// [`gradient`] into `out` (same length as `x`).
pub fn gradient_into(x: &[f64], dof: usize, delta: f64, out: &mut [f64]) {
    let frames = x.len() / dof.max(1);
    if frames < 2 {
        out.fill(0.0);
        return;
    }
    for t in 0..frames {
        let (a, b, span) = stencil(t, frames, delta);
        for i in 0..dof {
            out[t * dof + i] = (x[b * dof + i] - x[a * dof + i]) / span;
        }
    }
}

/// numpy.gradient's stencil at frame t of `frames` (≥ 2): the value is (x_b − x_a) / span.
pub fn stencil(t: usize, frames: usize, delta: f64) -> (usize, usize, f64) {
    if t == 0 {
        (0, 1, delta)
    } else if t + 1 == frames {
        (t - 1, t, delta)
    } else {
        (t - 1, t + 1, 2.0 * delta)
    }
}

/// How far `value` exceeds `limit` (≥ 0); a value that is not a number exceeds every limit
/// (∞), so NaN never passes a check (f64::max would drop it).
fn excess(value: f64, limit: f64) -> f64 {
    if value.is_nan() {
        f64::INFINITY
    } else {
        (value - limit).max(0.0)
    }
}

/// Whether a violation value counts: positive, or NaN (fail closed: not a number never passes).
pub fn violates(g: f64) -> bool {
    g > 0.0 || g.is_nan()
}

/// Per-frame violations of the five kinds, `[t][kind]` in [`KINDS`] order.
pub fn frame_violations(
    robot: &Robot,
    angles: &[f64],
    fps: f64,
    params: &FeasibilityParams,
) -> Vec<[f64; 5]> {
    let geometry = geometry_violations(robot, angles, params.floor);
    with_rates(robot, angles, fps, params, geometry)
}

/// [`frame_violations`] with the per-pose part computed in chunks of
/// [`crate::parallel::FRAME_CHUNK`] frames on up to `threads` threads (the same values).
pub fn frame_violations_threads(
    robot: &Robot,
    angles: &[f64],
    fps: f64,
    params: &FeasibilityParams,
    threads: usize,
) -> Vec<[f64; 5]> {
    let chunks: Vec<&[f64]> = angles
        .chunks(crate::parallel::FRAME_CHUNK * robot.dof().max(1))
        .collect();
    let geometry = crate::parallel::parallel_map(&chunks, threads, |a| {
        geometry_violations(robot, a, params.floor)
    })
    .into_iter()
    .flatten()
    .collect();
    with_rates(robot, angles, fps, params, geometry)
}

/// The per-frame violations from the per-pose ones, adding the velocity and acceleration terms.
fn with_rates(
    robot: &Robot,
    angles: &[f64],
    fps: f64,
    params: &FeasibilityParams,
    geometry: Vec<[f64; 3]>,
) -> Vec<[f64; 5]> {
    let dof = robot.dof();
    let delta = params.time_scale / fps;
    let vel = gradient(angles, dof, delta);
    let acc = gradient(&vel, dof, delta);
    geometry
        .iter()
        .enumerate()
        .map(|(t, &[pos, floor, coll])| {
            let mut g = [pos, 0.0, 0.0, floor, coll];
            for (i, j) in robot.joints.iter().enumerate() {
                g[1] += excess(vel[t * dof + i].abs(), j.vmax) / j.vmax;
                if let Some(amax) = j.amax {
                    g[2] += excess(acc[t * dof + i].abs(), amax) / amax;
                }
            }
            g
        })
        .collect()
}

/// Visits the violation terms of one pose that no timing can change, in the order G sums them:
/// `f(kind, link, other link, value)` with kind 0 (position limit of joint `link`), 1 (floor,
/// a segment of `link`) or 2 (self-collision of a segment pair of `link` and `other`), value ≥ 0.
#[allow(clippy::too_many_arguments)]
fn visit_geometry(
    robot: &Robot,
    kin: &Kinematics,
    capsules: &Capsules,
    th: &[f64],
    floor: Option<f64>,
    segs: &mut Vec<Segment>,
    mut f: impl FnMut(usize, usize, Option<usize>, f64),
) {
    for (i, j) in robot.joints.iter().enumerate() {
        let a = th[i];
        f(0, i, None, (a - j.hi).max(0.0) + (j.lo - a).max(0.0));
    }
    segments(kin, th, segs);
    if let Some(z) = floor {
        for s in segs.iter().filter(|s| s.link >= 1) {
            let r = capsules.radius[s.link];
            f(1, s.link, None, (z + r - s.a[2].min(s.b[2])).max(0.0));
        }
    }
    for &(j, k) in &capsules.pairs {
        let reach = capsules.radius[j] + capsules.radius[k];
        for sj in segs.iter().filter(|s| s.link == j) {
            for sk in segs.iter().filter(|s| s.link == k) {
                f(
                    2,
                    j,
                    Some(k),
                    (reach - segment_distance(sj.a, sj.b, sk.a, sk.b)).max(0.0),
                );
            }
        }
    }
}

/// The geometry of one robot held for checking pose after pose without allocating: what
/// [`geometry_violations`] runs over a trajectory and the live limiter (§17) runs on every
/// command it is about to send.
#[derive(Debug, Clone)]
pub struct PoseCheck {
    robot: Robot,
    kin: Kinematics,
    capsules: Capsules,
    floor: Option<f64>,
    segs: Vec<Segment>,
}

impl PoseCheck {
    /// The checks of `robot`'s poses against its position limits, the mounting plane at
    /// `floor` (none: no floor check) and its own links.
    pub fn new(robot: &Robot, floor: Option<f64>) -> PoseCheck {
        PoseCheck {
            robot: robot.clone(),
            kin: robot.kinematics(),
            capsules: Capsules::new(robot),
            floor,
            segs: Vec::new(),
        }
    }

    /// `[pos, floor, coll]` of one pose θ̂ (each ≥ 0; 0 where it passes; every entry infinite
    /// for a pose that is not a number: fail closed).
    pub fn violations(&mut self, th: &[f64]) -> [f64; 3] {
        if th.iter().any(|a| !a.is_finite()) {
            return [f64::INFINITY; 3];
        }
        let mut g = [0.0; 3];
        visit_geometry(
            &self.robot,
            &self.kin,
            &self.capsules,
            th,
            self.floor,
            &mut self.segs,
            |kind, _, _, v| g[kind] += v,
        );
        g
    }

    /// Whether the pose meets the floor and self-collision checks (its position limits not
    /// judged: the limiter keeps those by construction).
    pub fn clear(&mut self, th: &[f64]) -> bool {
        let g = self.violations(th);
        !violates(g[1]) && !violates(g[2])
    }
}

/// The violations of one pose that no timing can change — position limits, floor and
/// self-collision — per frame (or per controller sample, §14), `[t][pos, floor, coll]`.
pub fn geometry_violations(robot: &Robot, angles: &[f64], floor: Option<f64>) -> Vec<[f64; 3]> {
    let mut check = PoseCheck::new(robot, floor);
    angles
        .chunks_exact(robot.dof().max(1))
        .map(|th| check.violations(th))
        .collect()
}

/// Which links violate a limit in each frame (`[t * M + i]` is 1 when link i is beyond its
/// joint's position limit, below the floor, or intersecting another link), for the viewer.
pub fn link_violations(robot: &Robot, angles: &[f64], floor: Option<f64>) -> Vec<u8> {
    let dof = robot.dof().max(1);
    let capsules = Capsules::new(robot);
    let kin = robot.kinematics();
    let mut segs = Vec::new();
    let mut out = vec![0u8; angles.len() / dof * dof];
    for (th, flags) in angles.chunks_exact(dof).zip(out.chunks_exact_mut(dof)) {
        if th.iter().any(|a| !a.is_finite()) {
            continue;
        }
        visit_geometry(
            robot,
            &kin,
            &capsules,
            th,
            floor,
            &mut segs,
            |_, link, other, v| {
                if v > 0.0 {
                    flags[link] = 1;
                    if let Some(k) = other {
                        flags[k] = 1;
                    }
                }
            },
        );
    }
    out
}

/// The §10 report of a trajectory `angles` (θ̂ after any JL transform, frame-major, rad) at
/// `fps` Hz: G over the counted kinds, each kind's mean and violating-frame count.
pub fn feasibility(
    robot: &Robot,
    angles: &[f64],
    fps: f64,
    params: &FeasibilityParams,
) -> Feasibility {
    let per_frame = frame_violations(robot, angles, fps, params);
    summarize(&per_frame, params)
}

/// Folds per-frame violations into a report.
pub fn summarize(per_frame: &[[f64; 5]], params: &FeasibilityParams) -> Feasibility {
    let frames = per_frame.len().max(1) as f64;
    let mask = params.constraints.mask();
    let mut kinds = [KindReport::default(); 5];
    let mut total = 0.0;
    for g in per_frame {
        for k in 0..5 {
            kinds[k].mean += g[k];
            kinds[k].frames += usize::from(violates(g[k]));
            if mask[k] {
                total += g[k];
            }
        }
    }
    for k in &mut kinds {
        k.mean /= frames;
    }
    let g = total / frames;
    let g = if g.is_finite() { g } else { f64::INFINITY };
    Feasibility {
        g,
        feasible: g <= FEASIBLE,
        time_scale: params.time_scale,
        pos: kinds[0],
        vel: kinds[1],
        acc: kinds[2],
        floor: kinds[3],
        coll: kinds[4],
    }
}
