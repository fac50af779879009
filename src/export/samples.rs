//! §14 samples: the retimed spline θ̂(s(τ)) at a controller's rate — positions, velocities
//! θ̂'·ṡ and accelerations θ̂''·ṡ² + θ̂'·s̈ — and the checks on them that decide the export
//! and the verdict: finite differences at the samples' own spacing against vmax, amax and
//! jmax (relative tolerance 1e-6; a joint without amax or jmax is not checked for it), §10's
//! position limits, floor and self-collision at every sample.

use serde::{Deserialize, Serialize};

use super::retime::TimeLaw;
use super::spline::PathSpline;
use crate::error::{Error, Result};
use crate::feasibility::{geometry_violations, violates};
use crate::robot::Robot;

/// Largest number of samples one trajectory may have.
pub const MAX_SAMPLES: usize = 10_000_000;

/// Relative tolerance of the velocity and acceleration checks (§14).
pub const TOLERANCE: f64 = 1e-6;

/// How the sample times end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// τ_k = k/HZ for k = 0 … ⌊τ_end·HZ⌋, plus τ_end itself when it falls between two
    /// samples (§14; what the export writes).
    Exact,
    /// τ_k = k/HZ for k = 0 … ⌈τ_end·HZ⌉, the arm resting at the end after τ_end: a uniform
    /// spacing, for a simulation stepping at a fixed rate (playback).
    Hold,
}

/// A retimed trajectory at a controller's rate; arrays are sample-major (`[k * dof + j]`).
#[derive(Debug, Clone, PartialEq)]
pub struct Samples {
    pub dof: usize,
    /// Samples per second.
    pub rate_hz: f64,
    /// Robot time of each sample, s.
    pub time_s: Vec<f64>,
    /// Performer time s(τ) of each sample, s.
    pub performer_s: Vec<f64>,
    /// θ̂ (rad; m for a prismatic joint).
    pub positions: Vec<f64>,
    /// θ̂'(s)·ṡ, per second.
    pub velocities: Vec<f64>,
    /// θ̂''(s)·ṡ² + θ̂'(s)·s̈, per second².
    pub accelerations: Vec<f64>,
}

/// The closest two samples may be, s: a final τ_end nearer than this to the grid sample
/// before it replaces that sample instead of following it (§14: times strictly increase after
/// rounding to any format's resolution; ROS 2 keeps nanoseconds).
pub const MIN_SPACING_S: f64 = 1e-6;

/// How many samples a law of duration `end` gives at `rate` Hz with `ending`.
pub fn sample_count(end: f64, rate: f64, ending: Ending) -> usize {
    let x = end * rate;
    let whole = (x + 1e-9).floor();
    // One more when τ_end falls between two samples: τ_end itself (Exact, unless it is within
    // MIN_SPACING_S of the grid sample before: then it takes that sample's place) or
    // ⌈τ_end·HZ⌉ (Hold).
    let gap = match ending {
        Ending::Exact => (MIN_SPACING_S * rate).max(1e-9),
        Ending::Hold => 1e-9,
    };
    whole as usize + 1 + usize::from(x - whole > gap)
}

/// Samples `path` along `law` at `rate` Hz.
pub fn sample(path: &PathSpline, law: &TimeLaw, rate: f64, ending: Ending) -> Result<Samples> {
    let end = law.duration();
    let count = sample_count(end, rate, ending);
    if count > MAX_SAMPLES {
        return Err(Error::param(
            "rate",
            rate,
            format!(
                "gives {count} samples for {end:.1} s, more than {MAX_SAMPLES} (lower the rate \
                 or the slow-down)"
            ),
        ));
    }
    let dof = path.dof();
    // Positions, velocities and accelerations, two times per sample, and the geometry check's
    // copy: checked against what this process may still allocate, then reserved fallibly.
    let bytes = (count as u128) * (3 * dof as u128 + 2) * 8 * 2;
    crate::io::check_memory(&format!("{count} samples at {rate} Hz"), bytes)?;
    let reserve = |n: usize| -> Result<Vec<f64>> {
        let mut v = Vec::new();
        v.try_reserve_exact(n).map_err(|_| Error::Data {
            context: format!("{count} samples at {rate} Hz"),
            what: "not enough memory".into(),
        })?;
        Ok(v)
    };
    let mut out = Samples {
        dof,
        rate_hz: rate,
        time_s: reserve(count)?,
        performer_s: reserve(count)?,
        positions: reserve(count * dof)?,
        velocities: reserve(count * dof)?,
        accelerations: reserve(count * dof)?,
    };
    let mut hint = super::retime::Hint::default();
    let mut p = path.eval(0.0);
    for k in 0..count {
        let mut tau = k as f64 / rate;
        if ending == Ending::Exact && k + 1 == count {
            tau = end;
        }
        let l = law.at(tau, &mut hint);
        path.eval_into(l.s, &mut p);
        out.time_s.push(tau);
        out.performer_s.push(l.s);
        for j in 0..dof {
            out.positions.push(p.q[j]);
            out.velocities.push(p.dq[j] * l.sd);
            out.accelerations
                .push(p.ddq[j] * l.sd * l.sd + p.dq[j] * l.sdd);
        }
    }
    Ok(out)
}

impl Samples {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time_s.len()
    }

    /// No samples.
    pub fn is_empty(&self) -> bool {
        self.time_s.is_empty()
    }

    /// s̈ at every sample: the second difference of the performer times s(τ_k) at the samples'
    /// spacing (one-sided at the ends, 0 with fewer than three samples).
    pub fn performer_accelerations(&self) -> Vec<f64> {
        let (s, t, n) = (&self.performer_s, &self.time_s, self.len());
        if n < 3 {
            return vec![0.0; n];
        }
        let at = |k: usize| {
            let (h0, h1) = (t[k] - t[k - 1], t[k + 1] - t[k]);
            2.0 * ((s[k + 1] - s[k]) / h1 - (s[k] - s[k - 1]) / h0) / (h0 + h1)
        };
        (0..n).map(|k| at(k.clamp(1, n - 2))).collect()
    }

    /// Commands sent at `rate_hz` from the first at time 0 (a live stream, §17), positions only:
    /// what the §14 checks judge (their finite differences).
    pub fn of_positions(dof: usize, rate_hz: f64, positions: Vec<f64>) -> Samples {
        let n = positions.len() / dof.max(1);
        let time_s: Vec<f64> = (0..n).map(|k| k as f64 / rate_hz).collect();
        Samples {
            dof,
            rate_hz,
            performer_s: time_s.clone(),
            time_s,
            positions,
            velocities: vec![0.0; n * dof],
            accelerations: vec![0.0; n * dof],
        }
    }

    /// Sample k's values of `flat` (positions, velocities or accelerations).
    pub fn row<'a>(&self, flat: &'a [f64], k: usize) -> &'a [f64] {
        &flat[k * self.dof..(k + 1) * self.dof]
    }

    /// Finite differences of the positions at the samples' own spacing: velocities v_k
    /// (forward, k = 0 … n−2), accelerations a_k (second difference, k = 1 … n−2, stored at
    /// k − 1) and jerks (the difference of consecutive a_k over the spacing).
    pub fn differences(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let (n, d) = (self.len(), self.dof);
        let q = &self.positions;
        let t = &self.time_s;
        let mut v = Vec::with_capacity(n.saturating_sub(1) * d);
        for k in 0..n.saturating_sub(1) {
            let h = t[k + 1] - t[k];
            for j in 0..d {
                v.push((q[(k + 1) * d + j] - q[k * d + j]) / h);
            }
        }
        let mut a = Vec::with_capacity(n.saturating_sub(2) * d);
        for k in 1..n.saturating_sub(1) {
            let span = t[k + 1] - t[k - 1];
            for j in 0..d {
                a.push(2.0 * (v[k * d + j] - v[(k - 1) * d + j]) / span);
            }
        }
        let mut jerk = Vec::with_capacity(n.saturating_sub(3) * d);
        for k in 1..n.saturating_sub(2) {
            let h = t[k + 1] - t[k];
            for j in 0..d {
                jerk.push((a[k * d + j] - a[(k - 1) * d + j]) / h);
            }
        }
        (v, a, jerk)
    }

    /// Where the samples' jerk (third difference) exceeds jmax × `margin` (§14): the
    /// performer time of each such sample and its largest |j|/(jmax · margin) over the joints.
    pub fn jerk_excess(&self, robot: &Robot, margin: f64) -> Vec<(f64, f64)> {
        let (_, _, jerk) = self.differences();
        let mut out = Vec::new();
        for (k, row) in jerk.chunks(self.dof).enumerate() {
            let worst = jerk_ratio(row, robot) / margin;
            if worst.is_finite() && worst > 1.0 + TOLERANCE {
                // Third difference k spans samples k … k + 3.
                out.push((self.performer_s[(k + 2).min(self.len() - 1)], worst));
            }
        }
        out
    }

    /// The §14 checks of these samples on `robot`, with vmax and amax multiplied by `margin`.
    pub fn check(&self, robot: &Robot, margin: f64, floor: Option<f64>) -> SampleChecks {
        let mut c = self.check_rates(robot, margin);
        for g in geometry_violations(robot, &self.positions, floor) {
            // A pose that is not a number fails every check (fail closed).
            c.counts.pos += usize::from(violates(g[0]));
            c.counts.floor += usize::from(violates(g[1]));
            c.counts.coll += usize::from(violates(g[2]));
        }
        c
    }

    /// The velocity, acceleration and jerk checks of [`Samples::check`] alone (its position,
    /// floor and self-collision counts 0): what a retiming changes.
    pub fn check_rates(&self, robot: &Robot, margin: f64) -> SampleChecks {
        let d = self.dof;
        let (v, a, jerk) = self.differences();
        let mut per_joint: Vec<JointSamples> = robot
            .joints
            .iter()
            .map(|j| JointSamples {
                name: j.name.clone(),
                prismatic: j.prismatic,
                max_vel_ratio: 0.0,
                max_acc_ratio: j.amax.map(|_| 0.0),
                max_jerk_ratio: j.jmax.map(|_| 0.0),
                max_jerk: 0.0,
                rms_jerk: 0.0,
            })
            .collect();
        let mut counts = SampleCounts::default();
        let over = |x: f64, limit: f64| x.abs() > limit * margin * (1.0 + TOLERANCE);
        for row in v.chunks(d) {
            let mut bad = false;
            for (j, x) in row.iter().enumerate() {
                let vmax = robot.joints[j].vmax;
                let pj = &mut per_joint[j];
                pj.max_vel_ratio = pj.max_vel_ratio.max(x.abs() / vmax);
                bad |= over(*x, vmax) || !x.is_finite();
            }
            counts.vel += usize::from(bad);
        }
        for row in a.chunks(d) {
            let mut bad = false;
            for (j, x) in row.iter().enumerate() {
                let Some(amax) = robot.joints[j].amax else {
                    continue;
                };
                let pj = &mut per_joint[j];
                pj.max_acc_ratio = Some(pj.max_acc_ratio.unwrap_or(0.0).max(x.abs() / amax));
                bad |= over(*x, amax) || !x.is_finite();
            }
            counts.acc += usize::from(bad);
        }
        let mut squares = vec![0.0; d];
        for row in jerk.chunks(d) {
            for (j, x) in row.iter().enumerate() {
                let pj = &mut per_joint[j];
                pj.max_jerk = pj.max_jerk.max(x.abs());
                squares[j] += x * x;
            }
            counts.jerk += usize::from(jerk_ratio(row, robot) > margin * (1.0 + TOLERANCE));
        }
        let rows = jerk.len() / d.max(1);
        for ((pj, joint), sum) in per_joint.iter_mut().zip(&robot.joints).zip(squares) {
            pj.rms_jerk = if rows > 0 {
                (sum / rows as f64).sqrt()
            } else {
                0.0
            };
            pj.max_jerk_ratio = joint.jmax.map(|jmax| pj.max_jerk / jmax);
        }
        SampleChecks {
            samples: self.len(),
            margin,
            counts,
            per_joint,
        }
    }
}

/// The largest |j|/jmax of one sample's third differences over the joints with jmax (∞ for one
/// that is not a number; 0 when no joint has jmax): what the jerk check and the retiming's
/// tightening both judge.
fn jerk_ratio(row: &[f64], robot: &Robot) -> f64 {
    row.iter()
        .zip(&robot.joints)
        .filter_map(|(x, j)| {
            j.jmax.map(|m| {
                if x.is_finite() {
                    x.abs() / m
                } else {
                    f64::INFINITY
                }
            })
        })
        .fold(0.0, f64::max)
}

/// How many samples fail each check.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SampleCounts {
    pub pos: usize,
    pub vel: usize,
    pub acc: usize,
    /// Third differences beyond jmax (§14; joints that have one).
    #[serde(default)]
    pub jerk: usize,
    pub floor: usize,
    pub coll: usize,
}

impl SampleCounts {
    /// The checks with failing samples and how many fail each.
    pub fn failing(&self) -> Vec<(&'static str, usize)> {
        [
            ("position limits", self.pos),
            ("velocity", self.vel),
            ("acceleration", self.acc),
            ("jerk", self.jerk),
            ("floor", self.floor),
            ("self-collision", self.coll),
        ]
        .into_iter()
        .filter(|(_, n)| *n > 0)
        .collect()
    }
}

/// One joint's sample maxima.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointSamples {
    /// Controller joint name.
    pub name: String,
    /// A prismatic joint (jerk in m/s³) rather than a revolute one (rad/s³); written only
    /// when true.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub prismatic: bool,
    /// Largest |v_k| / vmax.
    pub max_vel_ratio: f64,
    /// Largest |a_k| / amax; `None` when the joint has no amax (not checked).
    pub max_acc_ratio: Option<f64>,
    /// Largest |jerk| / jmax; `None` when the joint has no jmax (not checked).
    #[serde(default)]
    pub max_jerk_ratio: Option<f64>,
    /// Largest |jerk|, rad/s³ (m/s³ for a prismatic joint).
    pub max_jerk: f64,
    /// RMS jerk, rad/s³ (m/s³ for a prismatic joint).
    pub rms_jerk: f64,
}

/// The §14 checks of one set of samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleChecks {
    /// Samples checked.
    pub samples: usize,
    /// The fraction of vmax and amax the checks allow.
    pub margin: f64,
    /// Failing samples per check.
    pub counts: SampleCounts,
    /// Per joint maxima.
    pub per_joint: Vec<JointSamples>,
}

impl SampleChecks {
    /// The largest |v|/vmax over joints and samples.
    pub fn max_vel_ratio(&self) -> f64 {
        self.per_joint
            .iter()
            .map(|j| j.max_vel_ratio)
            .fold(0.0, f64::max)
    }

    /// The largest |a|/amax over the joints that have amax; `None` when none has.
    pub fn max_acc_ratio(&self) -> Option<f64> {
        self.max_ratio(|j| j.max_acc_ratio)
    }

    /// The largest |j|/jmax over the joints that have jmax; `None` when none has.
    pub fn max_jerk_ratio(&self) -> Option<f64> {
        self.max_ratio(|j| j.max_jerk_ratio)
    }

    /// Joints without amax, whose acceleration is not checked.
    pub fn acc_unchecked(&self) -> Vec<&str> {
        self.unchecked(|j| j.max_acc_ratio)
    }

    /// Joints without jmax, whose jerk is not checked.
    pub fn jerk_unchecked(&self) -> Vec<&str> {
        self.unchecked(|j| j.max_jerk_ratio)
    }

    /// The largest of a per-joint ratio that only some joints have (their limit given).
    fn max_ratio(&self, ratio: fn(&JointSamples) -> Option<f64>) -> Option<f64> {
        self.per_joint.iter().filter_map(ratio).reduce(f64::max)
    }

    /// The joints without that ratio's limit, whose check does not run.
    fn unchecked(&self, ratio: fn(&JointSamples) -> Option<f64>) -> Vec<&str> {
        self.per_joint
            .iter()
            .filter(|j| ratio(j).is_none())
            .map(|j| j.name.as_str())
            .collect()
    }

    /// The failing checks with their sample counts, in report order.
    pub fn failing(&self) -> Vec<(&'static str, usize)> {
        self.counts.failing()
    }

    /// Whether a failing check is one no retiming can fix (position, floor, self-collision).
    pub fn geometric_failure(&self) -> bool {
        let c = &self.counts;
        c.pos + c.floor + c.coll > 0
    }
}

/// Values sampled at robot times (sample-major, `dof` each, performer time `performer_s` per
/// sample, nondecreasing) taken back to the performer's frames t/fps, t = 0 … frames−1, by
/// linear interpolation between the samples on either side of each frame's performer time.
pub fn at_performer_frames(
    performer_s: &[f64],
    values: &[f64],
    dof: usize,
    fps: f64,
    frames: usize,
) -> Vec<f64> {
    let mut out = Vec::with_capacity(frames * dof);
    let n = performer_s.len();
    let mut k = 0;
    for t in 0..frames {
        let s = t as f64 / fps;
        while k + 1 < n && performer_s[k + 1] < s {
            k += 1;
        }
        let k1 = (k + 1).min(n - 1);
        let (s0, s1) = (performer_s[k], performer_s[k1]);
        let w = if s1 > s0 {
            ((s - s0) / (s1 - s0)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        for j in 0..dof {
            let (a, b) = (values[k * dof + j], values[k1 * dof + j]);
            out.push(a + (b - a) * w);
        }
    }
    out
}
