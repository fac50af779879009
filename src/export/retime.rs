//! §14 time laws s(τ): robot time τ to performer time s. `follow` is TOPP-RA (Pham & Pham,
//! IEEE T-RO 2018) on the path spline with ṡ ≤ 1 as one more constraint, at rest at both ends;
//! `uniform:K` is s = τ/K; `none` is s = τ.
//!
//! A law is stored on a grid s_0 < … < s_N of performer time with ṡ_i at each point and a
//! constant s̈ = u_i on each stage, so ṡ² is linear in s on a stage and, in robot time,
//! s(τ) = s_i + ṡ_i (τ − τ_i) + u_i (τ − τ_i)²/2 for τ in [τ_i, τ_{i+1}]; the stage takes
//! τ_{i+1} − τ_i = 2 (s_{i+1} − s_i) / (ṡ_i + ṡ_{i+1}).
//!
//! TOPP-RA, in the variables x = ṡ² and u = s̈ (x_{i+1} = x_i + 2Δ_i u_i), with the
//! "interpolation" discretisation: the constraints of stage i hold at both of its ends, at s_i
//! with (u_i, x_i) and at s_{i+1} with (u_i, x_i + 2Δ_i u_i), so every grid point's
//! acceleration is bounded under the u of both stages that meet there. The constraints are
//! linear in (u, x): per joint |θ̂'_j| √x ≤ vmax_j, i.e. x ≤ (vmax_j/θ̂'_j)², and
//! |θ̂''_j x + θ̂'_j u| ≤ amax_j; x ≤ 1 (ṡ ≤ 1: never ahead of the performer); x ≥ 0. The
//! backward pass computes each point's controllable set K_i = [lo_i, hi_i] (the x from which
//! the end at rest, x_N = 0, can still be reached) as the projection on x of a two-variable
//! polygon, by Fourier–Motzkin elimination of u (every pair of a lower and an upper bound on u
//! gives one bound on x; with ~4M + 6 constraints that is a few hundred pairs per stage). The
//! forward pass starts at x_0 = 0 and takes at each stage the largest u that keeps x_{i+1} in
//! K_{i+1}: the greedy choice of TOPP-RA, time-optimal on the grid. x = u = 0 satisfies every
//! constraint, so K_i is never empty: any path can be retimed, possibly slowly.
//!
//! The constraints bind only at grid points. Between them the acceleration is a cubic in s
//! whose value can exceed the limit by a little, and a controller's samples see finite
//! differences rather than the analytic value, so [`super::retime`] checks the samples and
//! re-runs with the limits tightened by the measured excess until the samples pass.

use serde::{Deserialize, Serialize};

use super::spline::{PathPoint, PathSpline};
use crate::error::{Error, Result};

/// How the robot's time is mapped onto the performer's (`--retime`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub enum Retime {
    /// Time-optimal under the limits with ṡ ≤ 1, at rest at both ends (the default).
    #[default]
    Follow,
    /// s = τ/K, K ≥ 1 (what `--time-scale K` did).
    Uniform(f64),
    /// The smallest K whose samples pass the checks.
    UniformAuto,
    /// s = τ: the performer's own timing.
    None,
}

/// The largest uniform slow-down accepted.
pub const MAX_TIME_SCALE: f64 = 1000.0;

impl Retime {
    /// `follow`, `uniform:K`, `uniform:auto` or `none`.
    pub fn parse(text: &str) -> Result<Retime> {
        let t = text.trim();
        let bad = |why: &str| {
            Error::param(
                "retime",
                t,
                format!("{why} (follow, uniform:K with K ≥ 1, uniform:auto or none)"),
            )
        };
        match t {
            "follow" => Ok(Retime::Follow),
            "none" => Ok(Retime::None),
            "uniform:auto" => Ok(Retime::UniformAuto),
            _ => {
                let Some(k) = t.strip_prefix("uniform:") else {
                    return Err(bad("is not a retiming mode"));
                };
                let k: f64 = k
                    .trim()
                    .parse()
                    .map_err(|_| bad("K is neither a number nor `auto`"))?;
                Retime::uniform(k)
            }
        }
    }

    /// `uniform:K`, checked: K must be finite and in [1, 1000].
    pub fn uniform(k: f64) -> Result<Retime> {
        if !(k.is_finite() && (1.0..=MAX_TIME_SCALE).contains(&k)) {
            return Err(Error::param(
                "retime",
                k,
                format!(
                    "K must be a number in [1, {MAX_TIME_SCALE}] (uniform:2 plays the motion \
                     at half speed)"
                ),
            ));
        }
        Ok(Retime::Uniform(k))
    }

    /// `--time-scale K|auto`, the older spelling of `uniform:K|auto`.
    pub fn from_time_scale(text: &str) -> Result<Retime> {
        match text.trim() {
            "auto" => Ok(Retime::UniformAuto),
            t => match t.parse::<f64>() {
                Ok(k) => Retime::uniform(k),
                Err(_) => Err(Error::param(
                    "time-scale",
                    t,
                    "is neither a number K ≥ 1 nor `auto` (it is --retime uniform:K)",
                )),
            },
        }
    }

    /// The mode as written on the command line.
    pub fn name(&self) -> String {
        match self {
            Retime::Follow => "follow".into(),
            Retime::Uniform(k) => format!("uniform:{k}"),
            Retime::UniformAuto => "uniform:auto".into(),
            Retime::None => "none".into(),
        }
    }
}

impl From<Retime> for String {
    fn from(r: Retime) -> String {
        r.name()
    }
}

impl TryFrom<String> for Retime {
    type Error = Error;
    fn try_from(s: String) -> Result<Retime> {
        Retime::parse(&s)
    }
}

/// A time law s(τ) on a grid of performer time (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct TimeLaw {
    /// Grid points in performer time, s (increasing; the first 0, the last the path's end).
    pub s: Vec<f64>,
    /// Robot time at each grid point, s.
    pub tau: Vec<f64>,
    /// ṡ at each grid point.
    pub sd: Vec<f64>,
    /// s̈ on each stage (one fewer than the points).
    pub sdd: Vec<f64>,
}

/// s, ṡ and s̈ at one robot time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawPoint {
    pub s: f64,
    pub sd: f64,
    pub sdd: f64,
}

impl TimeLaw {
    /// s = τ/K over a path of performer duration `end`.
    pub fn uniform(end: f64, k: f64) -> TimeLaw {
        TimeLaw {
            s: vec![0.0, end],
            tau: vec![0.0, end * k],
            sd: vec![1.0 / k; 2],
            sdd: vec![0.0],
        }
    }

    /// The robot's duration τ_end, s.
    pub fn duration(&self) -> f64 {
        *self.tau.last().unwrap_or(&0.0)
    }

    /// The performer's duration s_end, s.
    pub fn performer_duration(&self) -> f64 {
        *self.s.last().unwrap_or(&0.0)
    }

    /// s, ṡ, s̈ at robot time `tau`, searching from stage `hint` onwards (pass the stage
    /// returned by the previous call when τ increases; 0 otherwise). Past the end the arm
    /// rests at the last point.
    pub fn at(&self, tau: f64, hint: &mut usize) -> LawPoint {
        let last = self.s.len() - 1;
        if tau >= self.duration() {
            *hint = last.saturating_sub(1);
            let at_end = tau == self.duration();
            return LawPoint {
                s: self.s[last],
                sd: if at_end { self.sd[last] } else { 0.0 },
                sdd: 0.0,
            };
        }
        let mut i = (*hint).min(last - 1);
        if self.tau[i] > tau {
            i = 0;
        }
        while i + 1 < last && self.tau[i + 1] <= tau {
            i += 1;
        }
        *hint = i;
        let dt = (tau - self.tau[i]).max(0.0);
        let (sd0, u) = (self.sd[i], self.sdd[i]);
        let s = (self.s[i] + sd0 * dt + 0.5 * u * dt * dt).clamp(self.s[i], self.s[i + 1]);
        LawPoint {
            s,
            sd: (sd0 + u * dt).max(0.0),
            sdd: u,
        }
    }

    /// The fraction of performer time during which the robot is slower than the performer
    /// (a stage's mean ṡ below 0.999).
    pub fn slowed_fraction(&self) -> f64 {
        let end = self.performer_duration();
        if end <= 0.0 {
            return 0.0;
        }
        let slowed: f64 = (0..self.s.len() - 1)
            .map(|i| {
                let ds = self.s[i + 1] - self.s[i];
                let dt = self.tau[i + 1] - self.tau[i];
                if dt > 0.0 && ds / dt < 0.999 {
                    ds
                } else {
                    0.0
                }
            })
            .sum();
        slowed / end
    }

    /// The largest lag τ − s(τ) over the grid points, s.
    pub fn max_lag(&self) -> f64 {
        self.s
            .iter()
            .zip(&self.tau)
            .map(|(s, t)| t - s)
            .fold(0.0, f64::max)
    }
}

/// Joint limits TOPP-RA works with (already multiplied by the margin and any tightening).
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    /// Per joint, rad/s (or m/s).
    pub vmax: Vec<f64>,
    /// Per joint, rad/s² (`None`: no acceleration limit).
    pub amax: Vec<Option<f64>>,
    /// The cap on ṡ (1: never ahead of the performer).
    pub sd_max: f64,
}

/// One constraint a·u + b·x ≤ c of a stage.
#[derive(Debug, Clone, Copy)]
struct Lin {
    a: f64,
    b: f64,
    c: f64,
}

/// TOPP-RA `follow` on `path` with grid points every `1/per_frame` frame.
pub fn topp_ra(path: &PathSpline, limits: &Limits, per_frame: usize) -> Result<TimeLaw> {
    let per_frame = per_frame.max(1);
    let stages = (path.frames() - 1) * per_frame;
    let n = stages + 1;
    let end = path.end();
    let s: Vec<f64> = (0..n)
        .map(|i| end * i as f64 / stages as f64)
        .collect::<Vec<_>>();
    let mut pts = Vec::with_capacity(n);
    let mut p = path.eval(0.0);
    for &si in &s {
        path.eval_into(si, &mut p);
        pts.push(p.clone());
    }
    // x ≤ xmax_i: ṡ ≤ sd_max and every joint within vmax.
    let xmax: Vec<f64> = pts
        .iter()
        .map(|p| {
            let mut x = limits.sd_max * limits.sd_max;
            for (dq, v) in p.dq.iter().zip(&limits.vmax) {
                if dq.abs() > 0.0 {
                    x = x.min((v / dq).powi(2));
                }
            }
            x
        })
        .collect();
    let mut cons = Vec::with_capacity(4 * path.dof() + 8);
    let stage = |i: usize, cons: &mut Vec<Lin>| {
        let delta = s[i + 1] - s[i];
        stage_constraints(
            cons,
            &pts[i],
            &pts[i + 1],
            limits,
            xmax[i],
            xmax[i + 1],
            delta,
        );
        delta
    };
    // Backward pass: controllable sets.
    let mut lo = vec![0.0; n];
    let mut hi = vec![0.0; n];
    for i in (0..stages).rev() {
        let delta = stage(i, &mut cons);
        cons.push(Lin {
            a: 2.0 * delta,
            b: 1.0,
            c: hi[i + 1],
        });
        cons.push(Lin {
            a: -2.0 * delta,
            b: -1.0,
            c: -lo[i + 1],
        });
        let (l, h) = x_range(&cons);
        // x = u = 0 is always admissible, so the set holds 0; rounding may nudge `l` above it.
        lo[i] = l.clamp(0.0, h.max(0.0));
        hi[i] = h.max(lo[i]);
    }
    // Forward pass: the largest admissible u at each stage.
    let mut x = vec![0.0; n];
    let mut sdd = vec![0.0; stages];
    for i in 0..stages {
        let delta = stage(i, &mut cons);
        let (mut u_lo, mut u_hi) = (f64::NEG_INFINITY, (hi[i + 1] - x[i]) / (2.0 * delta));
        u_lo = u_lo.max((lo[i + 1] - x[i]) / (2.0 * delta));
        for c in &cons {
            let rest = c.c - c.b * x[i];
            if c.a > 0.0 {
                u_hi = u_hi.min(rest / c.a);
            } else if c.a < 0.0 {
                u_lo = u_lo.max(rest / c.a);
            }
        }
        // On the boundary rounding can leave u_hi a hair below u_lo; u_lo then keeps x in K.
        let u = if u_hi >= u_lo { u_hi } else { u_lo };
        let next = (x[i] + 2.0 * delta * u).clamp(0.0, hi[i + 1]);
        sdd[i] = (next - x[i]) / (2.0 * delta);
        x[i + 1] = next;
    }
    x[stages] = 0.0;
    sdd[stages - 1] = -x[stages - 1] / (2.0 * (s[stages] - s[stages - 1]));
    let sd: Vec<f64> = x.iter().map(|v| v.max(0.0).sqrt()).collect();
    let mut tau = Vec::with_capacity(n);
    tau.push(0.0);
    for i in 0..stages {
        let speed = sd[i] + sd[i + 1];
        if speed <= 0.0 {
            return Err(Error::Data {
                context: "retime follow".into(),
                what: format!(
                    "the path cannot be traversed at any speed near performer time {:.3} s \
                     (the limits leave no admissible velocity)",
                    s[i]
                ),
            });
        }
        tau.push(tau[i] + 2.0 * (s[i + 1] - s[i]) / speed);
    }
    Ok(TimeLaw { s, tau, sd, sdd })
}

/// The constraints of one stage in (u, x = x_i), at both of its ends (the module doc).
fn stage_constraints(
    out: &mut Vec<Lin>,
    p0: &PathPoint,
    p1: &PathPoint,
    limits: &Limits,
    xmax0: f64,
    xmax1: f64,
    delta: f64,
) {
    out.clear();
    let two = 2.0 * delta;
    out.push(Lin {
        a: 0.0,
        b: -1.0,
        c: 0.0,
    });
    out.push(Lin {
        a: 0.0,
        b: 1.0,
        c: xmax0,
    });
    // x_{i+1} = x + 2Δu within [0, xmax_{i+1}].
    out.push(Lin {
        a: two,
        b: 1.0,
        c: xmax1,
    });
    out.push(Lin {
        a: -two,
        b: -1.0,
        c: 0.0,
    });
    for (j, amax) in limits.amax.iter().enumerate() {
        let Some(amax) = *amax else { continue };
        // At s_i: θ''x + θ'u; at s_{i+1}: θ''(x + 2Δu) + θ'u.
        let (d0, dd0) = (p0.dq[j], p0.ddq[j]);
        let (d1, dd1) = (p1.dq[j], p1.ddq[j]);
        for sign in [1.0, -1.0] {
            out.push(Lin {
                a: sign * d0,
                b: sign * dd0,
                c: amax,
            });
            out.push(Lin {
                a: sign * (d1 + two * dd1),
                b: sign * dd1,
                c: amax,
            });
        }
    }
}

/// The projection on x of {(u, x) : every constraint}, by Fourier–Motzkin elimination of u.
/// Returns (lo, hi); lo > hi means empty.
fn x_range(cons: &[Lin]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut bound = |b: f64, c: f64| {
        // b·x ≤ c
        if b > 0.0 {
            hi = hi.min(c / b);
        } else if b < 0.0 {
            lo = lo.max(c / b);
        } else if c < 0.0 {
            lo = f64::INFINITY;
        }
    };
    for p in cons {
        if p.a == 0.0 {
            bound(p.b, p.c);
        }
    }
    for p in cons.iter().filter(|p| p.a < 0.0) {
        for q in cons.iter().filter(|q| q.a > 0.0) {
            // q.a·p + (−p.a)·q eliminates u.
            let (alpha, beta) = (q.a, -p.a);
            bound(alpha * p.b + beta * q.b, alpha * p.c + beta * q.c);
        }
    }
    (lo, hi)
}
