//! The ∇f kernel (§13): f and its exact gradient for every fitness kind and both velocity
//! variants, in lanes of [`BLOCK`] frames, the adjoints of [`crate::gradient`] in the same
//! layout.

use super::*;

simd_dispatch! {
    /// f and ∇f of genome `w` (§13) into `df` (L values), for every fitness and both velocity
    /// variants, in f32 lanes of [`BLOCK`] frames with per-block pairwise sums and f64 across
    /// blocks, as the fitness.
    /// The same adjoint as [`crate::gradient`]: each joint position's adjoint gₘ, then per frame
    /// ∂f/∂θ̂_j = z_j · (Σ_{m≥j} pₘ × gₘ − o_j × Σ_{m≥j} gₘ), times the limit's slope, then
    /// ∂f/∂W_jc = Σ_t ∂f/∂θ̂_j(t) θ_c(t); the weighted V term adds ((u − q̇ⱼ)/|u − q̇ⱼ|) · q̇ₖ,
    /// the kinematic one adds numpy.gradient's transpose of its directions to the positions'
    /// adjoints (two passes over the motion, as the kinematic fitness).
    pub(super) fn genome_gradient(d: &Data, w: &[f64], df: &mut [f64]) -> f64 => gradient_generic(d, w, df)
}

#[inline(always)]
pub(super) fn gradient_generic(d: &Data, w64: &[f64], df: &mut [f64]) -> f64 {
    let (dof, n, cols) = (d.dof, d.n, d.cols);
    let TermWeights {
        d: wd,
        v: wv_on,
        e: we,
    } = d.kind.weights();
    let inv_t = 1.0 / d.frames as f32;
    let (cd, cv, ce) = (
        wd as f32 * inv_t,
        wv_on as f32 * d.lambda * inv_t,
        we as f32 * inv_t,
    );
    let kinematic = d.kinematic();
    let whole = d.whole_motion();
    // The weighted V term, block by block (the kinematic one: the first pass below).
    let use_v = wv_on != 0.0 && !kinematic;
    let w: Vec<f32> = w64.iter().map(|&x| x as f32).collect();
    // `--place auto` (§16): D and E see p − (o − from); ∂f/∂o = −Σ of their point adjoints.
    let shift = d.shift(&w);
    let mut d_shift = [0.0f64; 3];
    let wv: Vec<f32> = (0..dof * n)
        .map(|mj| {
            let (m, j) = (mj / n, mj % n);
            match d.angle_mode {
                AngleMode::Z => w[m * cols + j],
                AngleMode::Xyz => (0..3).map(|c| w[m * cols + 3 * j + c]).sum(),
            }
        })
        .collect();
    let mut ang: Vec<Lane> = vec![[0.0; BLOCK]; dof];
    let mut slope: Vec<Lane> = vec![[1.0; BLOCK]; dof];
    let mut pos: Vec<Lane> = vec![[0.0; BLOCK]; dof * 3];
    let mut axes: Vec<Lane> = vec![[0.0; BLOCK]; dof * 3];
    // Adjoint of each joint position, 3 lanes per joint.
    let mut gp: Vec<Lane> = vec![[0.0; BLOCK]; dof * 3];
    let mut dw = vec![0.0f64; dof * cols];
    let mut dvw = vec![0.0f64; dof * n];
    let mut value = 0.0f64;
    // Kinematic V (§6): ṗ_m = numpy.gradient(p_m) · fps couples neighbouring frames, so a first
    // pass keeps the positions, axes and slopes of every frame, then sums V per frame with its
    // directions r_m(t) = Σ_j (ṗ_m − q̇_j)/|ṗ_m − q̇_j| and spreads them back onto the positions
    // through numpy.gradient's transpose: `gv`, which the backward sweep adds to each
    // position's adjoint.
    // The motion term K (§16) couples frames the same way: K(t) = (v̄_r − c v̄_h)² with
    // v̄_r = mean_m |ṗ_m| spreads 2 (v̄_r − c v̄_h) ṗ_m / (M |ṗ_m|) through the same transpose.
    let store = if whole { dof * 3 * d.padded } else { 0 };
    let mut all_pos = vec![0.0f32; store];
    let mut all_axes = vec![0.0f32; store];
    let mut all_slope = vec![1.0f32; if whole { dof * d.padded } else { 0 }];
    let mut gv = vec![0.0f32; store];
    if whole {
        for b in (0..d.padded).step_by(BLOCK) {
            gradient_forward(d, &w, b, &mut ang, &mut slope, &mut pos, &mut axes);
            for mc in 0..dof * 3 {
                let o = mc * d.padded + b;
                all_pos[o..o + BLOCK].copy_from_slice(&pos[mc]);
                all_axes[o..o + BLOCK].copy_from_slice(&axes[mc]);
            }
            for (m, sm) in slope.iter().enumerate() {
                all_slope[m * d.padded + b..m * d.padded + b + BLOCK].copy_from_slice(sm);
            }
        }
        let last = d.frames - 1;
        let wvl = wv_on as f32 * d.lambda;
        let mut vels = vec![[[0.0f32; BLOCK]; 3]; dof];
        let mut speeds = vec![[0.0f32; BLOCK]; if d.motion != 0.0 { dof } else { 0 }];
        let inv_m = 1.0 / dof as f32;
        for b in (0..d.padded).step_by(BLOCK) {
            let valid = (d.frames - b).min(BLOCK);
            let mut acc: Lane = [0.0; BLOCK];
            for (m, vel) in vels.iter_mut().enumerate() {
                kinematic_velocity(d, &all_pos, m, b, vel);
            }
            // K's factor per frame, 2 μ (v̄_r − c v̄_h) / M over T (0 without K); `speeds`
            // (|ṗ_m| of the block) is overwritten in full.
            let mut kf: Lane = [0.0; BLOCK];
            if d.motion != 0.0 {
                let mut vr: Lane = [0.0; BLOCK];
                for (vel, sp) in vels.iter().zip(speeds.iter_mut()) {
                    for f in 0..BLOCK {
                        let (x, y, z) = (vel[0][f], vel[1][f], vel[2][f]);
                        sp[f] = (x * x + y * y + z * z).sqrt();
                        vr[f] += sp[f];
                    }
                }
                let human = lane(&d.human_speed, b);
                for f in 0..BLOCK {
                    let excess = vr[f] * inv_m - d.gain * human[f];
                    acc[f] += d.motion * excess * excess;
                    kf[f] = 2.0 * d.motion * excess * inv_m * inv_t;
                }
            }
            for m in 0..dof {
                let vel = &vels[m];
                let mut r = [[0.0f32; BLOCK]; 3];
                let mut rk = [[0.0f32; BLOCK]; 3];
                if d.motion != 0.0 {
                    for f in 0..BLOCK {
                        let s = speeds[m][f];
                        let inv = if s > 0.0 { kf[f] / s } else { 0.0 };
                        for c in 0..3 {
                            rk[c][f] = vel[c][f] * inv;
                        }
                    }
                }
                for j in (0..n).filter(|_| kinematic) {
                    let o = j * d.padded + b;
                    let (qx, qy, qz) = (lane(&d.qd[0], o), lane(&d.qd[1], o), lane(&d.qd[2], o));
                    for f in 0..BLOCK {
                        let (dx, dy, dz) =
                            (vel[0][f] - qx[f], vel[1][f] - qy[f], vel[2][f] - qz[f]);
                        let len = (dx * dx + dy * dy + dz * dz).sqrt();
                        let inv = if len > 0.0 { 1.0 / len } else { 0.0 };
                        acc[f] += wvl * len;
                        r[0][f] += dx * inv;
                        r[1][f] += dy * inv;
                        r[2][f] += dz * inv;
                    }
                }
                for f in 0..valid {
                    let (lo, hi, h) = kinematic_stencil(b + f, last);
                    for (c, rc) in r.iter().enumerate() {
                        let mut x = rc[f] * cv * d.fps / h;
                        if d.motion != 0.0 {
                            x += rk[c][f] * d.fps / h;
                        }
                        let row = (m * 3 + c) * d.padded;
                        gv[row + hi] += x;
                        gv[row + lo] -= x;
                    }
                }
            }
            value += pairwise(&acc[..valid]) as f64;
        }
    }
    for b in (0..d.padded).step_by(BLOCK) {
        let valid = (d.frames - b).min(BLOCK);
        // Lanes past the motion's end contribute nothing.
        let mut live: Lane = [0.0; BLOCK];
        live[..valid].fill(1.0);
        if whole {
            // Stored by the first pass.
            for mc in 0..dof * 3 {
                let o = mc * d.padded + b;
                pos[mc].copy_from_slice(lane(&all_pos, o));
                axes[mc].copy_from_slice(lane(&all_axes, o));
            }
            for (m, sm) in slope.iter_mut().enumerate() {
                sm.copy_from_slice(lane(&all_slope, m * d.padded + b));
            }
        } else {
            gradient_forward(d, &w, b, &mut ang, &mut slope, &mut pos, &mut axes);
        }
        for g in gp.iter_mut() {
            g.fill(0.0);
        }
        let mut acc: Lane = [0.0; BLOCK];
        for m in 0..dof {
            let (mut px, mut py, mut pz) = (pos[m * 3], pos[m * 3 + 1], pos[m * 3 + 2]);
            if let Some([sx, sy, sz]) = shift {
                for f in 0..BLOCK {
                    px[f] -= sx;
                    py[f] -= sy;
                    pz[f] -= sz;
                }
            }
            let mut g = [[0.0f32; BLOCK]; 3];
            let mut add_distance = |x: &[Vec<f32>; 3], o: usize, weight: f32, c_adj: f32| {
                let (qx, qy, qz) = (lane(&x[0], o), lane(&x[1], o), lane(&x[2], o));
                for f in 0..BLOCK {
                    let (dx, dy, dz) = (px[f] - qx[f], py[f] - qy[f], pz[f] - qz[f]);
                    let sq = dx * dx + dy * dy + dz * dz;
                    let len = sq.sqrt();
                    let inv = if len > 0.0 { c_adj / len } else { 0.0 };
                    acc[f] += weight * len;
                    g[0][f] += dx * inv;
                    g[1][f] += dy * inv;
                    g[2][f] += dz * inv;
                }
            };
            if wd != 0.0 {
                for j in 0..n {
                    add_distance(&d.q, j * d.padded + b, wd as f32, cd);
                }
            }
            if we != 0.0 {
                for &(_, j) in d.pairs.iter().filter(|(pm, _)| *pm == m) {
                    add_distance(&d.q, j * d.padded + b, we as f32, ce);
                }
            }
            for c in 0..3 {
                for f in 0..BLOCK {
                    gp[m * 3 + c][f] = g[c][f] * live[f];
                }
                if shift.is_some() {
                    d_shift[c] -= pairwise(&gp[m * 3 + c]) as f64;
                }
                if whole {
                    let v = lane(&gv, (m * 3 + c) * d.padded + b);
                    for f in 0..BLOCK {
                        gp[m * 3 + c][f] += v[f];
                    }
                }
            }
            if use_v {
                let mut u = [[0.0f32; BLOCK]; 3];
                for j in 0..n {
                    let wmj = wv[m * n + j];
                    for (c, uc) in u.iter_mut().enumerate() {
                        let qd = lane(&d.qd[c], j * d.padded + b);
                        for f in 0..BLOCK {
                            uc[f] += wmj * qd[f];
                        }
                    }
                }
                let mut r = [[0.0f32; BLOCK]; 3];
                for j in 0..n {
                    let o = j * d.padded + b;
                    let (qx, qy, qz) = (lane(&d.qd[0], o), lane(&d.qd[1], o), lane(&d.qd[2], o));
                    for f in 0..BLOCK {
                        let (dx, dy, dz) = (u[0][f] - qx[f], u[1][f] - qy[f], u[2][f] - qz[f]);
                        let len = (dx * dx + dy * dy + dz * dz).sqrt();
                        let inv = if len > 0.0 { live[f] / len } else { 0.0 };
                        acc[f] += wv_on as f32 * d.lambda * len;
                        r[0][f] += dx * inv;
                        r[1][f] += dy * inv;
                        r[2][f] += dz * inv;
                    }
                }
                for k in 0..n {
                    let o = k * d.padded + b;
                    let mut t: Lane = [0.0; BLOCK];
                    for c in 0..3 {
                        let qd = lane(&d.qd[c], o);
                        for f in 0..BLOCK {
                            t[f] += r[c][f] * qd[f];
                        }
                    }
                    dvw[m * n + k] += (cv * pairwise(&t)) as f64;
                }
            }
        }
        value += pairwise(&acc[..valid]) as f64;
        // Backward: suffix sums of forces and moments, then ∂f/∂θ̂_j and ∂f/∂W_jc.
        let mut force = [[0.0f32; BLOCK]; 3];
        let mut moment = [[0.0f32; BLOCK]; 3];
        for j in (0..dof).rev() {
            for f in 0..BLOCK {
                let (gx, gy, gz) = (gp[j * 3][f], gp[j * 3 + 1][f], gp[j * 3 + 2][f]);
                let (x, y, z) = (pos[j * 3][f], pos[j * 3 + 1][f], pos[j * 3 + 2][f]);
                force[0][f] += gx;
                force[1][f] += gy;
                force[2][f] += gz;
                moment[0][f] += y * gz - z * gy;
                moment[1][f] += z * gx - x * gz;
                moment[2][f] += x * gy - y * gx;
            }
            let mut dth: Lane = [0.0; BLOCK];
            for f in 0..BLOCK {
                dth[f] = joint_adjoint(d, &pos, &axes, &force, &moment, j, f) * slope[j][f];
            }
            for c in 0..cols {
                let th = lane(&d.theta, c * d.padded + b);
                let mut t: Lane = [0.0; BLOCK];
                for f in 0..BLOCK {
                    t[f] = dth[f] * th[f];
                }
                dw[j * cols + c] += pairwise(&t) as f64;
            }
        }
    }
    for m in 0..dof {
        for j in 0..n {
            match d.angle_mode {
                AngleMode::Z => dw[m * cols + j] += dvw[m * n + j],
                AngleMode::Xyz => {
                    for c in 0..3 {
                        dw[m * cols + 3 * j + c] += dvw[m * n + j];
                    }
                }
            }
        }
    }
    df[..dof * cols].copy_from_slice(&dw);
    if let Some(p) = &d.placement {
        let slope = p.slope(&w64[dof * cols..]);
        for c in 0..3 {
            df[dof * cols + c] = d_shift[c] * slope[c];
        }
    }
    value * inv_t as f64
}

/// θ̂ (after the limit), its slope ∂θ̂/∂(Wθ) (1, γ or 0), the joint positions and the axes of
/// block b, for [`gradient_generic`].
#[inline(always)]
pub(super) fn gradient_forward(
    d: &Data,
    w: &[f32],
    b: usize,
    ang: &mut [Lane],
    slope: &mut [Lane],
    pos: &mut [Lane],
    axes: &mut [Lane],
) {
    let (dof, cols) = (d.dof, d.cols);
    let limited = d.kind.limited();
    for m in 0..dof {
        let am = &mut ang[m];
        am.fill(0.0);
        for c in 0..cols {
            let wmc = w[m * cols + c];
            let th = lane(&d.theta, c * d.padded + b);
            for f in 0..BLOCK {
                am[f] += wmc * th[f];
            }
        }
        if limited {
            let [lo, hi] = d.jl[m];
            let (g, clamp) = (d.gamma, d.jl_mode == JlMode::Clamp);
            let sm = &mut slope[m];
            for f in 0..BLOCK {
                let v = am[f];
                let out = v >= hi || v < lo;
                am[f] = if !out {
                    v
                } else if clamp {
                    v.clamp(lo, hi)
                } else {
                    g * v
                };
                sm[f] = if !out {
                    1.0
                } else if clamp {
                    0.0
                } else {
                    g
                };
            }
        }
    }
    block_fk(d, ang, pos, Some(axes));
}

/// ∂F/∂θ̂_j at lane f from the forces F and moments Σ x × g of the points joint j moves (summed
/// from the tip): z_j · (moment − o_j × F) for a revolute joint, z_j · F for a prismatic one
/// (∂x/∂q_j = z_j × (x − o_j) or z_j; z_j, o_j joint j's axis and origin, fixed for joint 1).
#[inline(always)]
pub(super) fn joint_adjoint(
    d: &Data,
    pos: &[Lane],
    axes: &[Lane],
    force: &[Lane; 3],
    moment: &[Lane; 3],
    j: usize,
    f: usize,
) -> f32 {
    let first = &d.first;
    let (ox, oy, oz, zx, zy, zz) = if j == 0 {
        (first[3], first[7], first[11], first[2], first[6], first[10])
    } else {
        let k = (j - 1) * 3;
        (
            pos[k][f],
            pos[k + 1][f],
            pos[k + 2][f],
            axes[k][f],
            axes[k + 1][f],
            axes[k + 2][f],
        )
    };
    let (fx, fy, fz) = (force[0][f], force[1][f], force[2][f]);
    let (lx, ly, lz) = if d.prismatic[j] {
        (fx, fy, fz)
    } else {
        (
            moment[0][f] - (oy * fz - oz * fy),
            moment[1][f] - (oz * fx - ox * fz),
            moment[2][f] - (ox * fy - oy * fx),
        )
    };
    zx * lx + zy * ly + zz * lz
}
