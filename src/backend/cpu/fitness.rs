//! The f kernel (§6): a group of individuals evaluated block by block, their forward
//! kinematics in lanes of [`BLOCK`] frames, and (when it can be fused) G beside f.

use super::*;

/// Evaluates `k` ≤ GROUP individuals (`w` holds their genomes) into `s.totals[..k]`.
pub(super) fn evaluate_group(d: &Data, w: &[f64], k: usize, s: &mut Scratch, with_g: bool) {
    let (genes, mn) = (d.genes(), d.dof * d.n);
    for (dst, &src) in s.w.iter_mut().zip(w) {
        *dst = src as f32;
    }
    for i in 0..k {
        let wi = &s.w[i * genes..(i + 1) * genes];
        for m in 0..d.dof {
            for j in 0..d.n {
                s.wv[i * mn + m * d.n + j] = match d.angle_mode {
                    AngleMode::Z => wi[m * d.cols + j],
                    AngleMode::Xyz => (0..3).map(|c| wi[m * d.cols + 3 * j + c]).sum(),
                };
            }
        }
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports the features the function is compiled for.
            return unsafe { group_avx512(d, s, k, with_g) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: as above.
            return unsafe { group_avx2(d, s, k, with_g) };
        }
    }
    group_generic::<Exact>(d, s, k, with_g)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
pub(super) unsafe fn group_avx512(d: &Data, s: &mut Scratch, k: usize, with_g: bool) {
    group_generic::<Rsqrt512>(d, s, k, with_g)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn group_avx2(d: &Data, s: &mut Scratch, k: usize, with_g: bool) {
    group_generic::<Rsqrt256>(d, s, k, with_g)
}

#[inline(always)]
pub(super) fn group_generic<R: Roots>(d: &Data, s: &mut Scratch, k: usize, with_g: bool) {
    let TermWeights {
        d: wd,
        v: wv_on,
        e: we,
    } = d.kind.weights();
    let use_v = wv_on != 0.0;
    let kinematic = d.kinematic();
    let whole = d.whole_motion();
    let inv_m = 1.0 / d.dof as f32;
    let (wd, wvel, we) = (wd as f32, wv_on as f32 * d.lambda, we as f32);
    let (genes, mn) = (d.genes(), d.dof * d.n);
    let Scratch {
        w,
        wv,
        totals,
        pos,
        ang,
        full,
        axes,
        ends,
        g_totals,
    } = s;
    debug_assert!(
        !with_g || d.fused_g(),
        "fused G needs linear θ̂ and per-block positions"
    );
    g_totals.fill(0.0);
    if whole {
        debug_assert_eq!(
            k, 1,
            "kinematic velocity and K evaluate one individual at a time"
        );
        for b in (0..d.padded).step_by(BLOCK) {
            block_positions(d, &w[..genes], b, ang, pos, None);
            for (mc, lane) in pos.iter().enumerate() {
                full[mc * d.padded + b..mc * d.padded + b + BLOCK].copy_from_slice(lane);
            }
        }
    }
    totals.fill(0.0);
    let mut acc_block: Lane = [0.0; BLOCK];
    // Kinematic velocities ṗ_m of the block, one set of lanes per joint.
    let mut vel_k: Vec<[Lane; 3]> = vec![[[0.0; BLOCK]; 3]; if whole { d.dof } else { 0 }];
    let shifts: [Option<[f32; 3]>; GROUP] = std::array::from_fn(|i| {
        (i < k)
            .then(|| d.shift(&w[i * genes..(i + 1) * genes]))
            .flatten()
    });
    for b in (0..d.padded).step_by(BLOCK) {
        for i in 0..k {
            let wv = &wv[i * mn..(i + 1) * mn];
            // The joint point against the placed markers (§16): p − (o − from).
            let placed = |mut p: [Chunk; 3]| {
                if let Some(s) = shifts[i] {
                    for (pc, sc) in p.iter_mut().zip(s) {
                        for x in pc.iter_mut() {
                            *x -= sc;
                        }
                    }
                }
                p
            };
            if whole {
                for (mc, lane) in pos.iter_mut().enumerate() {
                    lane.copy_from_slice(&full[mc * d.padded + b..mc * d.padded + b + BLOCK]);
                }
                for (m, v) in vel_k.iter_mut().enumerate() {
                    kinematic_velocity(d, full, m, b, v);
                }
            } else {
                let axes = with_g.then_some(&mut axes[..]);
                block_positions(d, &w[i * genes..(i + 1) * genes], b, ang, pos, axes);
            }
            // 16 frames at a time, so the accumulator, the joint position and the velocity
            // vector stay in registers over the whole marker loop.
            for c0 in (0..BLOCK).step_by(CHUNK) {
                let mut acc: Chunk = [0.0; CHUNK];
                for m in 0..d.dof {
                    if wd != 0.0 {
                        let p = placed([
                            chunk(&pos[m * 3], c0),
                            chunk(&pos[m * 3 + 1], c0),
                            chunk(&pos[m * 3 + 2], c0),
                        ]);
                        for j in 0..d.n {
                            distance_acc::<R>(&mut acc, &p, &d.q, j * d.padded + b + c0, wd);
                        }
                    }
                    if use_v {
                        let u = if kinematic {
                            [
                                chunk(&vel_k[m][0], c0),
                                chunk(&vel_k[m][1], c0),
                                chunk(&vel_k[m][2], c0),
                            ]
                        } else {
                            let mut u = [[0.0f32; CHUNK]; 3];
                            for j in 0..d.n {
                                let wmj = wv[m * d.n + j];
                                let o = j * d.padded + b + c0;
                                for (c, uc) in u.iter_mut().enumerate() {
                                    let qd = chunk(&d.qd[c], o);
                                    for f in 0..CHUNK {
                                        uc[f] += wmj * qd[f];
                                    }
                                }
                            }
                            u
                        };
                        for j in 0..d.n {
                            distance_acc::<R>(&mut acc, &u, &d.qd, j * d.padded + b + c0, wvel);
                        }
                    }
                }
                if d.motion != 0.0 {
                    // K = (mean_m |ṗ_m| − c v̄_h)² (§16).
                    let mut speed: Chunk = [0.0; CHUNK];
                    for v in &vel_k {
                        let (x, y, z) = (chunk(&v[0], c0), chunk(&v[1], c0), chunk(&v[2], c0));
                        for f in 0..CHUNK {
                            speed[f] += (x[f] * x[f] + y[f] * y[f] + z[f] * z[f]).sqrt();
                        }
                    }
                    let human = chunk(&d.human_speed, b + c0);
                    for f in 0..CHUNK {
                        let excess = speed[f] * inv_m - d.gain * human[f];
                        acc[f] += d.motion * excess * excess;
                    }
                }
                if we != 0.0 {
                    for &(m, j) in &d.pairs {
                        let p = placed([
                            chunk(&pos[m * 3], c0),
                            chunk(&pos[m * 3 + 1], c0),
                            chunk(&pos[m * 3 + 2], c0),
                        ]);
                        distance_acc::<R>(&mut acc, &p, &d.q, j * d.padded + b + c0, we);
                    }
                }
                acc_block[c0..c0 + CHUNK].copy_from_slice(&acc);
            }
            let valid = (d.frames - b).min(BLOCK);
            totals[i] += pairwise(&acc_block[..valid]) as f64;
            if with_g {
                let wi = &w[i * genes..(i + 1) * genes];
                let g = block_violation(d, wi, b, ang, pos, axes, ends);
                g_totals[i] += pairwise(&g[..valid]) as f64;
            }
        }
    }
    for t in totals[..k].iter_mut().chain(g_totals[..k].iter_mut()) {
        *t /= d.frames as f64;
    }
}

/// The §10 violations of block b for genome `w` (f32) from the block's θ̂, positions and axes:
/// position limits on θ̂, velocity and acceleration from W θ' and W θ'', then the capsules.
#[inline(always)]
pub(super) fn block_violation(
    d: &Data,
    w: &[f32],
    b: usize,
    ang: &[Lane],
    pos: &[Lane],
    axes: &[Lane],
    ends: &mut [Ends],
) -> Lane {
    let fz = &d.feas;
    let [pos_on, vel_on, acc_on, floor_on, coll_on] = fz.mask;
    let mut acc: Lane = [0.0; BLOCK];
    for m in 0..d.dof {
        let (lo, hi, vmax, amax) = fz.limits[m];
        if pos_on {
            let (lo, hi) = (lo as f32, hi as f32);
            for f in 0..BLOCK {
                acc[f] += (ang[m][f] - hi).max(0.0) + (lo - ang[m][f]).max(0.0);
            }
        }
        let amax = amax.filter(|_| acc_on);
        for (on, limit, series) in [
            (vel_on, Some(vmax), &d.dtheta),
            (amax.is_some(), amax, &d.ddtheta),
        ] {
            let Some(limit) = limit.filter(|_| on) else {
                continue;
            };
            let mut v: Lane = [0.0; BLOCK];
            for c in 0..d.cols {
                let wmc = w[m * d.cols + c];
                let x = lane(series, c * d.padded + b);
                for f in 0..BLOCK {
                    v[f] += wmc * x[f];
                }
            }
            let (limit, inv) = (limit as f32, 1.0 / limit as f32);
            for f in 0..BLOCK {
                acc[f] += (v[f].abs() - limit).max(0.0) * inv;
            }
        }
    }
    block_capsules(
        d,
        pos,
        axes,
        fz.floor.filter(|_| floor_on),
        coll_on,
        ends,
        &mut acc,
    );
    acc
}

/// θ̂, joint limits and forward kinematics for the frames [b, b + BLOCK), writing the joint
/// positions into `pos[m * 3 + c]` (`ang`: room for θ̂, one lane per joint). Each step is its
/// own loop over the block's frames so that every one of them vectorises.
#[inline(always)]
pub(super) fn block_positions(
    d: &Data,
    w: &[f32],
    b: usize,
    ang: &mut [Lane],
    pos: &mut [Lane],
    axes: Option<&mut [Lane]>,
) {
    let limited = d.kind.limited();
    for (m, am) in ang.iter_mut().enumerate() {
        am.fill(0.0);
        for c in 0..d.cols {
            let wmc = w[m * d.cols + c];
            let th = lane(&d.theta, c * d.padded + b);
            for f in 0..BLOCK {
                am[f] += wmc * th[f];
            }
        }
        let [lo, hi] = d.jl[m];
        if limited {
            match d.jl_mode {
                JlMode::Scale => {
                    let g = d.gamma;
                    for x in am.iter_mut() {
                        let v = *x;
                        *x = if v >= hi || v < lo { g * v } else { v };
                    }
                }
                JlMode::Clamp => {
                    for x in am.iter_mut() {
                        *x = x.clamp(lo, hi);
                    }
                }
            }
        }
    }
    block_fk(d, ang, pos, axes);
}

/// Forward kinematics of a block in the z form of `robot::kinematics`: joint coordinates θ̂_m
/// (after limits) → positions p_{m+1} (`pos[m * 3 + c]`) and, when asked, the axis of joint
/// m + 2 (`axes[m * 3 + c]`, the z of T_{m+1} · C_{m+2}; joint 1's axis is `Data::first`'s).
/// T starts at C_1; per joint T ← T · Motion_z(θ̂_m) · C_{m+1}.
#[inline(always)]
pub(super) fn block_fk(d: &Data, ang: &[Lane], pos: &mut [Lane], mut axes: Option<&mut [Lane]>) {
    // Rotation R (3×3, row-major) and translation p of T, as lanes.
    let mut r: [Lane; 9] = [[0.0; BLOCK]; 9];
    let mut p: [Lane; 3] = [[0.0; BLOCK]; 3];
    for row in 0..3 {
        for k in 0..3 {
            r[row * 3 + k] = [d.first[row * 4 + k]; BLOCK];
        }
        p[row] = [d.first[row * 4 + 3]; BLOCK];
    }
    let mut st: Lane = [0.0; BLOCK];
    let mut ct: Lane = [0.0; BLOCK];
    let last = ang.len().saturating_sub(1);
    for (m, am) in ang.iter().enumerate() {
        if d.prismatic[m] {
            // T ← T · Tz(q): p += q · R e_z.
            for row in 0..3 {
                for f in 0..BLOCK {
                    p[row][f] += am[f] * r[row * 3 + 2][f];
                }
            }
        } else {
            for f in 0..BLOCK {
                let (s, c) = sincos(am[f]);
                st[f] = s;
                ct[f] = c;
            }
            // T ← T · Rz(q): columns 0, 1 turn.
            for row in 0..3 {
                let (r0, r1) = (row * 3, row * 3 + 1);
                for f in 0..BLOCK {
                    let (x0, x1) = (r[r0][f], r[r1][f]);
                    r[r0][f] = x0 * ct[f] + x1 * st[f];
                    r[r1][f] = x1 * ct[f] - x0 * st[f];
                }
            }
        }
        // T ← T · C (the rotation only where a later joint needs it).
        let c = &d.links[m];
        for row in 0..3 {
            let (r0, r1, r2) = (row * 3, row * 3 + 1, row * 3 + 2);
            for f in 0..BLOCK {
                let (x0, x1, x2) = (r[r0][f], r[r1][f], r[r2][f]);
                p[row][f] += x0 * c[3] + x1 * c[7] + x2 * c[11];
                if m < last {
                    r[r0][f] = x0 * c[0] + x1 * c[4] + x2 * c[8];
                    r[r1][f] = x0 * c[1] + x1 * c[5] + x2 * c[9];
                    r[r2][f] = x0 * c[2] + x1 * c[6] + x2 * c[10];
                }
            }
        }
        pos[m * 3] = p[0];
        pos[m * 3 + 1] = p[1];
        pos[m * 3 + 2] = p[2];
        if let Some(z) = axes.as_deref_mut() {
            z[m * 3] = r[2];
            z[m * 3 + 1] = r[5];
            z[m * 3 + 2] = r[8];
        }
    }
}

/// numpy.gradient of joint m's position × fps for the frames of block b.
#[inline(always)]
pub(super) fn kinematic_velocity(d: &Data, full: &[f32], m: usize, b: usize, vel: &mut [Lane; 3]) {
    let last = d.frames - 1;
    for (c, out) in vel.iter_mut().enumerate() {
        let row = &full[(m * 3 + c) * d.padded..(m * 3 + c + 1) * d.padded];
        for f in 0..BLOCK {
            let (lo, hi, h) = kinematic_stencil((b + f).min(last), last);
            out[f] = (row[hi] - row[lo]) / h * d.fps;
        }
    }
}

/// numpy.gradient's stencil at frame t of 0..=last: ṗ(t) = (p(hi) − p(lo)) / h (central,
/// one-sided at the ends; 0 for a single frame).
#[inline(always)]
pub(super) fn kinematic_stencil(t: usize, last: usize) -> (usize, usize, f32) {
    if t == 0 {
        (0, 1.min(last), 1.0)
    } else if t == last {
        (t - 1, t, 1.0)
    } else {
        (t - 1, t + 1, 2.0)
    }
}
