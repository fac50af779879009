//! The ∇G kernel (§10, §13): G and its exact gradient, the limit terms through
//! numpy.gradient's transpose and the capsule terms through their closest points.

use super::*;

simd_dispatch! {
    /// G and ∇G of genome `w` (§10, §13) into `dg`: the position, velocity and acceleration terms
    /// in f64 over whole joint series (their adjoints through numpy.gradient's transpose), the
    /// floor and self-collision terms in f32 lanes of [`BLOCK`] frames with the kernel's forward
    /// kinematics and closest points, their adjoints on the capsule ends summed as forces and
    /// moments from the tip (as [`crate::gradient`]), then ∂G/∂W_jc = Σ_t ∂G/∂θ̂_j(t) slope θ_c(t).
    pub(super) fn genome_violation_gradient(d: &Data, w: &[f64], dg: &mut [f64]) -> f64 => violation_gradient_generic(d, w, dg)
}

#[inline(always)]
pub(super) fn violation_gradient_generic(d: &Data, w: &[f64], dg: &mut [f64]) -> f64 {
    let fz = &d.feas;
    let (t_count, dof, cols) = (d.frames, d.dof, d.cols);
    let inv_t = 1.0 / t_count as f64;
    let mut ang = vec![0.0; dof * t_count];
    let mut slope = vec![1.0; dof * t_count];
    joint_angles(d, fz, w, &mut ang, Some(&mut slope));
    // ∂G/∂θ̂ per joint and frame from the joint-space terms.
    let mut adj = vec![0.0; dof * t_count];
    let [pos_on, vel_on, acc_on, floor_on, coll_on] = fz.mask;
    let mut total = 0.0;
    let mut vel = vec![0.0; t_count];
    let mut acc = vec![0.0; t_count];
    let mut dvel = vec![0.0; t_count];
    let mut dacc = vec![0.0; t_count];
    for m in 0..dof {
        let row = &ang[m * t_count..(m + 1) * t_count];
        let a_row = &mut adj[m * t_count..(m + 1) * t_count];
        let (lo, hi, vmax, amax) = fz.limits[m];
        if pos_on {
            for (&a, g) in row.iter().zip(a_row.iter_mut()) {
                total += (a - hi).max(0.0) + (lo - a).max(0.0);
                if a > hi {
                    *g += inv_t;
                } else if a < lo {
                    *g -= inv_t;
                }
            }
        }
        let amax = amax.filter(|_| acc_on);
        if vel_on || amax.is_some() {
            gradient_1d(row, fz.delta, &mut vel);
            dvel.fill(0.0);
            if vel_on {
                for (&v, g) in vel.iter().zip(dvel.iter_mut()) {
                    let excess = v.abs() - vmax;
                    if excess > 0.0 {
                        total += excess / vmax;
                        *g = v.signum() / vmax * inv_t;
                    }
                }
            }
            if let Some(amax) = amax {
                gradient_1d(&vel, fz.delta, &mut acc);
                dacc.fill(0.0);
                for (&a, g) in acc.iter().zip(dacc.iter_mut()) {
                    let excess = a.abs() - amax;
                    if excess > 0.0 {
                        total += excess / amax;
                        *g = a.signum() / amax * inv_t;
                    }
                }
                crate::gradient::gradient_transpose(&dacc, 1, fz.delta, &mut dvel);
            }
            crate::gradient::gradient_transpose(&dvel, 1, fz.delta, a_row);
        }
    }
    let floor = fz.floor.filter(|_| floor_on);
    let collide = coll_on && !fz.pairs.is_empty();
    let mut capsules = 0.0f64;
    if floor.is_some() || collide {
        // Per block: the capsule ends' adjoints, then forces and moments from the tip.
        let mut gends: Vec<Ends> = vec![[[[[0.0; BLOCK]; 3]; 2]; 2]; dof];
        let adj_t = inv_t as f32;
        capsules = capsule_blocks(d, &ang, floor, collide, |blk| {
            let CapsuleBlock {
                b,
                valid,
                pos,
                axes,
                ends,
            } = blk;
            let mut live: Lane = [0.0; BLOCK];
            live[..valid].fill(adj_t);
            for g in gends.iter_mut() {
                *g = [[[[0.0; BLOCK]; 3]; 2]; 2];
            }
            capsule_adjoints(d, ends, floor, collide, &live, &mut gends);
            // Link i's origin and corner move with joints < i, its end with joints ≤ i:
            // forces and moments at "moved by the first k joints", k = i (start) and i + 1.
            let mut force = [[0.0f32; BLOCK]; 3];
            let mut moment = [[0.0f32; BLOCK]; 3];
            let add =
                |force: &mut [Lane; 3], moment: &mut [Lane; 3], x: &[Lane; 3], g: &[Lane; 3]| {
                    for f in 0..BLOCK {
                        let (gx, gy, gz) = (g[0][f], g[1][f], g[2][f]);
                        let (px, py, pz) = (x[0][f], x[1][f], x[2][f]);
                        force[0][f] += gx;
                        force[1][f] += gy;
                        force[2][f] += gz;
                        moment[0][f] += py * gz - pz * gy;
                        moment[1][f] += pz * gx - px * gz;
                        moment[2][f] += px * gy - py * gx;
                    }
                };
            for j in (0..dof).rev() {
                // Points moved by the first j + 1 joints: link j's end, link j + 1's start
                // and corner.
                add(&mut force, &mut moment, &ends[j][1][1], &gends[j][1][1]);
                if j + 1 < dof {
                    for (leg, end) in [(0, 0), (0, 1), (1, 0)] {
                        add(
                            &mut force,
                            &mut moment,
                            &ends[j + 1][leg][end],
                            &gends[j + 1][leg][end],
                        );
                    }
                }
                for f in 0..valid {
                    adj[j * t_count + b + f] +=
                        joint_adjoint(d, pos, axes, &force, &moment, j, f) as f64;
                }
            }
        });
    }
    // ∂G/∂W_jc = Σ_t ∂G/∂θ̂_j(t) · slope · θ_c(t).
    dg.fill(0.0);
    for j in 0..dof {
        let a = &adj[j * t_count..(j + 1) * t_count];
        let s = &slope[j * t_count..(j + 1) * t_count];
        for c in 0..cols {
            let th = &fz.theta[c * t_count..(c + 1) * t_count];
            dg[j * cols + c] = a.iter().zip(s).zip(th).map(|((a, s), th)| a * s * th).sum();
        }
    }
    let g = (total + capsules) * inv_t;
    if g.is_finite() {
        g
    } else {
        f64::INFINITY
    }
}

/// The adjoints of the floor and self-collision terms (each × `live`: 1/T, 0 past the motion)
/// on the capsule ends `ends` into `gends`: the floor's lowest end of a leg gets −z, a pair's
/// closest points −n (1 − s), −n s on one segment and n (1 − t), n t on the other (n the unit
/// vector between them), as [`crate::gradient`].
#[inline(always)]
pub(super) fn capsule_adjoints(
    d: &Data,
    ends: &[Ends],
    floor: Option<f32>,
    collide: bool,
    live: &Lane,
    gends: &mut [Ends],
) {
    let fz = &d.feas;
    if let Some(zf) = floor {
        for i in 1..d.dof {
            let r = fz.radius[i];
            for leg in 0..2 {
                if !fz.legs[i][leg] {
                    continue;
                }
                for f in 0..BLOCK {
                    let (a, e) = (ends[i][leg][0][2][f], ends[i][leg][1][2][f]);
                    if zf + r - a.min(e) > 0.0 {
                        let end = if a <= e { 0 } else { 1 };
                        gends[i][leg][end][2][f] -= live[f];
                    }
                }
            }
        }
    }
    if collide {
        for &(j, k) in &fz.pairs {
            let reach = fz.radius[j] + fz.radius[k];
            for lj in 0..2 {
                for lk in 0..2 {
                    if !(fz.legs[j][lj]
                        && fz.legs[k][lk]
                        && near(&ends[j][lj], &ends[k][lk], reach))
                    {
                        continue;
                    }
                    for f in 0..BLOCK {
                        let (sv, tv, v, dist) = closest_of(&ends[j][lj], &ends[k][lk], f);
                        // Intersecting legs: a zero norm contributes 0 (f32 rounding
                        // makes distances below 10 µm noise; `gradient.rs` uses 1e-9 m).
                        if reach - dist <= 0.0 || dist < 1e-5 {
                            continue;
                        }
                        let scale = -live[f] / dist;
                        for c in 0..3 {
                            let n = v[c] * scale;
                            gends[j][lj][0][c][f] += n * (1.0 - sv);
                            gends[j][lj][1][c][f] += n * sv;
                            gends[k][lk][0][c][f] -= n * (1.0 - tv);
                            gends[k][lk][1][c][f] -= n * tv;
                        }
                    }
                }
            }
        }
    }
}
