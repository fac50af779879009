//! The G kernel (§10): position, velocity and acceleration limits in f64 over whole joint
//! series; floor and self-collision of the capsules in f32 lanes.

use super::*;

/// The §10 data of the G kernel: limits, capsules and θ in f64 (velocities and accelerations
/// are differences of θ̂ over Δ = k/fps and lose too much in f32).
pub(super) struct Feas {
    /// pos, vel, acc, floor, coll: which count in G.
    pub(super) mask: [bool; 5],
    pub(super) delta: f64,
    pub(super) floor: Option<f32>,
    /// θ in f64, `theta[c * frames + t]`.
    pub(super) theta: Vec<f64>,
    /// Physical limits per joint: lo, hi, vmax, amax.
    pub(super) limits: Vec<(f64, f64, f64, Option<f64>)>,
    /// EJDM-JL range per joint (applied before anything else when the fitness limits).
    pub(super) jl: Vec<(f64, f64)>,
    pub(super) radius: Vec<f32>,
    /// Per link: whether its d-leg and a-leg are segments (≥ 1e-6 m, §10).
    pub(super) legs: Vec<[bool; 2]>,
    /// Checked self-collision pairs (j, k).
    pub(super) pairs: Vec<(usize, usize)>,
}

impl Feas {
    pub(super) fn new(problem: &Problem) -> Feas {
        let f = &problem.features;
        let (t_count, cols) = (f.frames, f.angle_columns());
        let mut theta = vec![0.0; cols * t_count];
        for t in 0..t_count {
            for c in 0..cols {
                theta[c * t_count + t] = f.theta[t * cols + c];
            }
        }
        let fp = &problem.feasibility;
        let robot = &problem.robot;
        let capsules = crate::feasibility::Capsules::new(robot);
        Feas {
            mask: fp.constraints.mask(),
            delta: fp.time_scale / f.fps,
            floor: fp.floor.map(|z| z as f32),
            theta,
            limits: robot
                .joints
                .iter()
                .map(|j| (j.lo, j.hi, j.vmax, j.amax))
                .collect(),
            jl: robot.joints.iter().map(|j| j.jl_range()).collect(),
            radius: robot.joints.iter().map(|j| j.radius as f32).collect(),
            legs: capsules.legs,
            pairs: capsules.pairs,
        }
    }
}

/// numpy.gradient of `x` (one joint over time) with spacing `delta` into `out`.
pub(super) fn gradient_1d(x: &[f64], delta: f64, out: &mut [f64]) {
    crate::feasibility::gradient_into(x, 1, delta, out)
}

simd_dispatch! {
    /// G of genome `w` (§10): position, velocity and acceleration limits in f64 over whole joint
    /// series, floor and self-collision of the capsules in f32 lanes of [`BLOCK`] frames (the
    /// forward kinematics of the fitness kernel, and a branch-free closest-points computation,
    /// with pairs skipped for a block when their bounding spheres are apart in every frame).
    pub(super) fn genome_violation(d: &Data, fz: &Feas, w: &[f64], scratch: &mut Vec<f64>) -> f64 => violation_generic(d, fz, w, scratch)
}

#[inline(always)]
pub(super) fn violation_generic(d: &Data, fz: &Feas, w: &[f64], scratch: &mut Vec<f64>) -> f64 {
    let (t_count, dof) = (d.frames, d.dof);
    scratch.resize(3 * dof * t_count, 0.0);
    let (ang, rest) = scratch.split_at_mut(dof * t_count);
    let (vel, acc) = rest.split_at_mut(dof * t_count);
    joint_angles(d, fz, w, ang, None);
    let [pos_on, vel_on, acc_on, floor_on, coll_on] = fz.mask;
    let mut total = 0.0;
    for m in 0..dof {
        let row = &ang[m * t_count..(m + 1) * t_count];
        let (lo, hi, vmax, amax) = fz.limits[m];
        if pos_on {
            total += row
                .iter()
                .map(|&a| (a - hi).max(0.0) + (lo - a).max(0.0))
                .sum::<f64>();
        }
        if vel_on || (acc_on && amax.is_some()) {
            let v = &mut vel[m * t_count..(m + 1) * t_count];
            gradient_1d(row, fz.delta, v);
            if vel_on {
                total += v.iter().map(|x| (x.abs() - vmax).max(0.0)).sum::<f64>() / vmax;
            }
            if let Some(amax) = amax.filter(|_| acc_on) {
                let a = &mut acc[m * t_count..(m + 1) * t_count];
                gradient_1d(v, fz.delta, a);
                total += a.iter().map(|x| (x.abs() - amax).max(0.0)).sum::<f64>() / amax;
            }
        }
    }
    let floor = fz.floor.filter(|_| floor_on);
    if floor.is_some() || (coll_on && !fz.pairs.is_empty()) {
        total += capsule_violations(d, ang, floor, coll_on);
    }
    total / t_count as f64
}

/// θ̂ = limit(Wθ) of every frame in f64, `ang[m * frames + t]`, and with `slope` the limit's
/// slope (1, γ or 0).
pub(super) fn joint_angles(
    d: &Data,
    fz: &Feas,
    w: &[f64],
    ang: &mut [f64],
    slope: Option<&mut [f64]>,
) {
    let (t_count, dof, cols) = (d.frames, d.dof, d.cols);
    ang.fill(0.0);
    // θ̂ = Wθ by spans of frames, so each span of θ stays in cache over all joints.
    const SPAN: usize = 512;
    for t0 in (0..t_count).step_by(SPAN) {
        let t1 = (t0 + SPAN).min(t_count);
        for m in 0..dof {
            let row = &mut ang[m * t_count + t0..m * t_count + t1];
            for c in 0..cols {
                let wmc = w[m * cols + c];
                let th = &fz.theta[c * t_count + t0..c * t_count + t1];
                for (a, th) in row.iter_mut().zip(th) {
                    *a = wmc.mul_add(*th, *a);
                }
            }
        }
    }
    let mut slope = slope;
    if let Some(s) = slope.as_deref_mut() {
        s.fill(1.0);
    }
    if d.kind.limited() {
        let gamma = d.gamma as f64;
        for m in 0..dof {
            let (lo, hi) = fz.jl[m];
            let row = &mut ang[m * t_count..(m + 1) * t_count];
            if let Some(s) = slope.as_deref_mut() {
                for (a, s) in row.iter().zip(&mut s[m * t_count..(m + 1) * t_count]) {
                    *s = crate::fitness::limit_slope(*a, lo, hi, gamma, d.jl_mode);
                }
            }
            for a in row.iter_mut() {
                *a = crate::fitness::limit(*a, lo, hi, gamma, d.jl_mode);
            }
        }
    }
}

/// Segment ends of one link: [leg (d, a)][start, end] as 3 lanes.
pub(super) type Ends = [[[Lane; 3]; 2]; 2];

/// Σ over frames of the floor and self-collision violations, in f32 lanes.
#[inline(always)]
pub(super) fn capsule_violations(d: &Data, ang: &[f64], floor: Option<f32>, coll: bool) -> f64 {
    capsule_blocks(d, ang, floor, coll, |_| {})
}

/// One block of [`capsule_blocks`]: where it starts, its frames, and the joint positions, axes
/// and capsule ends of its lanes.
pub(super) struct CapsuleBlock<'a> {
    pub(super) b: usize,
    pub(super) valid: usize,
    pub(super) pos: &'a [Lane],
    pub(super) axes: &'a [Lane],
    pub(super) ends: &'a [Ends],
}

/// Σ over frames of the floor and self-collision violations of the joint angles `ang`
/// (`[m * frames + t]`), block by block in f32 lanes (forward kinematics, capsule ends,
/// distances), calling `each` with every block's geometry (for the adjoints of ∇G).
#[inline(always)]
pub(super) fn capsule_blocks(
    d: &Data,
    ang: &[f64],
    floor: Option<f32>,
    coll: bool,
    mut each: impl FnMut(CapsuleBlock<'_>),
) -> f64 {
    let (t_count, dof) = (d.frames, d.dof);
    let mut lanes: Vec<Lane> = vec![[0.0; BLOCK]; dof];
    let mut pos: Vec<Lane> = vec![[0.0; BLOCK]; dof * 3];
    let mut axes: Vec<Lane> = vec![[0.0; BLOCK]; dof * 3];
    let mut ends: Vec<Ends> = vec![[[[[0.0; BLOCK]; 3]; 2]; 2]; dof];
    let mut total = 0.0f64;
    for b in (0..t_count).step_by(BLOCK) {
        let valid = (t_count - b).min(BLOCK);
        for (m, l) in lanes.iter_mut().enumerate() {
            for f in 0..BLOCK {
                l[f] = ang[m * t_count + (b + f).min(t_count - 1)] as f32;
            }
        }
        block_fk(d, &lanes, &mut pos, Some(&mut axes));
        let mut acc: Lane = [0.0; BLOCK];
        block_capsules(d, &pos, &axes, floor, coll, &mut ends, &mut acc);
        total += acc[..valid].iter().map(|&x| x as f64).sum::<f64>();
        each(CapsuleBlock {
            b,
            valid,
            pos: &pos,
            axes: &axes,
            ends: &ends,
        });
    }
    total
}

/// Adds the floor (`floor`: the plane's height) and self-collision (`coll`) violations of one
/// block to `acc`, from the joint positions and z axes of T_m (§10 capsules: link i's d-leg
/// from o_{i−1} along z_{i−1}, then its a-leg to o_i).
#[inline(always)]
pub(super) fn block_capsules(
    d: &Data,
    pos: &[Lane],
    axes: &[Lane],
    floor: Option<f32>,
    coll: bool,
    ends: &mut [Ends],
    acc: &mut Lane,
) {
    let fz = &d.feas;
    let collide = coll && !fz.pairs.is_empty();
    if floor.is_none() && !collide {
        return;
    }
    for i in 0..d.dof {
        let leg = d.leg[i];
        for c in 0..3 {
            let (origin, z) = if i == 0 {
                ([d.first[c * 4 + 3]; BLOCK], [d.first[c * 4 + 2]; BLOCK])
            } else {
                (pos[(i - 1) * 3 + c], axes[(i - 1) * 3 + c])
            };
            let mut corner = [0.0; BLOCK];
            for f in 0..BLOCK {
                corner[f] = origin[f] + leg * z[f];
            }
            ends[i][0][0][c] = origin;
            ends[i][0][1][c] = corner;
            ends[i][1][0][c] = corner;
            ends[i][1][1][c] = pos[i * 3 + c];
        }
    }
    if let Some(zf) = floor {
        for i in 1..d.dof {
            let r = fz.radius[i];
            for leg in 0..2 {
                if !fz.legs[i][leg] {
                    continue;
                }
                let (a, e) = (&ends[i][leg][0][2], &ends[i][leg][1][2]);
                for f in 0..BLOCK {
                    acc[f] += (zf + r - a[f].min(e[f])).max(0.0);
                }
            }
        }
    }
    if coll {
        for &(j, k) in &fz.pairs {
            let reach = fz.radius[j] + fz.radius[k];
            for lj in 0..2 {
                for lk in 0..2 {
                    if fz.legs[j][lj] && fz.legs[k][lk] {
                        segment_pair(&ends[j][lj], &ends[k][lk], reach, acc);
                    }
                }
            }
        }
    }
}

/// Adds max(0, reach − dist) per frame for two segments given as (start, end) lanes, unless
/// their bounding spheres are farther apart than `reach` in every frame of the block.
#[inline(always)]
pub(super) fn segment_pair(s: &[[Lane; 3]; 2], u: &[[Lane; 3]; 2], reach: f32, acc: &mut Lane) {
    if !near(s, u, reach) {
        return;
    }
    for f in 0..BLOCK {
        let (_, _, v, _) = closest_of(s, u, f);
        acc[f] += (reach - (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()).max(0.0);
    }
}

/// Whether segments s and u may come within `reach` in some frame of the block: their
/// bounding spheres are not apart by more than it in every frame.
#[inline(always)]
pub(super) fn near(s: &[[Lane; 3]; 2], u: &[[Lane; 3]; 2], reach: f32) -> bool {
    let mut near = false;
    for f in 0..BLOCK {
        let mut gap = 0.0f32;
        let (mut ls, mut lu) = (0.0f32, 0.0f32);
        for c in 0..3 {
            let ms = 0.5 * (s[0][c][f] + s[1][c][f]);
            let mu = 0.5 * (u[0][c][f] + u[1][c][f]);
            gap += (ms - mu) * (ms - mu);
            ls += (s[1][c][f] - s[0][c][f]).powi(2);
            lu += (u[1][c][f] - u[0][c][f]).powi(2);
        }
        let bound = 0.5 * (ls.sqrt() + lu.sqrt()) + reach;
        near |= gap <= bound * bound * 1.0001;
    }
    near
}

/// Frame f's closest points of segments s and u (Ericson §5.1.9, branch-free): (s, t,
/// v = (s₀ + s d₁) − (u₀ + t d₂), |v|).
#[inline(always)]
pub(super) fn closest_of(
    s: &[[Lane; 3]; 2],
    u: &[[Lane; 3]; 2],
    f: usize,
) -> (f32, f32, [f32; 3], f32) {
    let p0 = [s[0][0][f], s[0][1][f], s[0][2][f]];
    let q0 = [u[0][0][f], u[0][1][f], u[0][2][f]];
    let d1 = [s[1][0][f] - p0[0], s[1][1][f] - p0[1], s[1][2][f] - p0[2]];
    let d2 = [u[1][0][f] - q0[0], u[1][1][f] - q0[1], u[1][2][f] - q0[2]];
    let r = [p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]];
    let dot = |x: [f32; 3], y: [f32; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    let (a, e, b) = (dot(d1, d1), dot(d2, d2), dot(d1, d2));
    let (c, g) = (dot(d1, r), dot(d2, r));
    let denom = a * e - b * b;
    // Parallel within f32 precision: s = 0 and t follows (Ericson §5.1.9).
    let s0 = if denom > 1e-6 * a * e {
        ((b * g - c * e) / denom).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let t0 = (b * s0 + g) / e;
    let s_lo = (-c / a).clamp(0.0, 1.0);
    let s_hi = ((b - c) / a).clamp(0.0, 1.0);
    let sv = if t0 < 0.0 {
        s_lo
    } else if t0 > 1.0 {
        s_hi
    } else {
        s0
    };
    let tv = t0.clamp(0.0, 1.0);
    let v = [
        r[0] + d1[0] * sv - d2[0] * tv,
        r[1] + d1[1] * sv - d2[1] * tv,
        r[2] + d1[2] * sv - d2[2] * tv,
    ];
    (sv, tv, v, dot(v, v).sqrt())
}
