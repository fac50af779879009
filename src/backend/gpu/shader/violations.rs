//! The G kernel's generator (§10): `violations.wgsl` filled with the limit, floor and
//! self-collision terms unrolled over joints and pairs.

use super::*;

/// The §10 violations kernel for `problem` (θ̂ linear in θ: no EJDM-JL limit;
/// `shaders/violations.wgsl` filled): the bindings, dispatch and reduction of
/// [`frames_kernel`], with binding 4 (`q`) holding
/// (θ', θ'', 0, 0) per angle column, `[c * seg_len + t]` — numpy.gradient of θ over Δ = k/fps
/// and of that again, so θ̂' = W θ' and θ̂'' = W θ'' — and binding 5 unused. Per frame and
/// individual it writes g_pos + g_vel + g_acc + g_floor + g_coll (the kinds that count) into
/// the reduction, so the evaluator's sum / T is G. Capsules as in §10: link i's d-leg from
/// o_{i−1} to the corner c_i, its a-leg from c_i to o_i, legs under 1e-6 m dropped.
pub fn violations_kernel(problem: &Problem, cfg: &KernelConfig) -> String {
    assert!(
        !problem.params.kind.limited(),
        "the violations kernel needs θ̂ linear in θ"
    );
    let m_count = problem.dof();
    let k_count = cfg.individuals as usize;
    let wg = cfg.workgroup_frames as usize;
    let (constants, workgroup, load) = preamble(problem, cfg, 0);
    let fp = &problem.feasibility;
    let [pos_on, vel_on, acc_on, floor_on, coll_on] = fp.constraints.mask();
    let joints = &problem.robot.joints;
    let capsules = crate::feasibility::Capsules::new(&problem.robot);
    let legs = &capsules.legs;
    let mut b = String::new();
    angle_series(&mut b, problem, cfg, k_count);
    for k in 0..k_count {
        let _ = writeln!(b, "    var g{k} = 0.0;");
        for (m, j) in joints.iter().enumerate() {
            if pos_on {
                let _ = writeln!(
                    b,
                    "    g{k} += max(0.0, a{k}_{m} - {}) + max(0.0, {} - a{k}_{m});",
                    lit(j.hi),
                    lit(j.lo)
                );
            }
            if vel_on {
                let _ = writeln!(
                    b,
                    "    g{k} += max(0.0, abs(v{k}_{m}) - {}) * {};",
                    lit(j.vmax),
                    lit(1.0 / j.vmax)
                );
            }
            if let Some(amax) = j.amax.filter(|_| acc_on) {
                let _ = writeln!(
                    b,
                    "    g{k} += max(0.0, abs(c{k}_{m}) - {}) * {};",
                    lit(amax),
                    lit(1.0 / amax)
                );
            }
        }
        let floor = fp.floor.filter(|_| floor_on);
        let collide = coll_on && !capsules.pairs.is_empty();
        if floor.is_some() || collide {
            let args: Vec<String> = (0..m_count).map(|m| format!("a{k}_{m}")).collect();
            let _ = writeln!(b, "    let P{k} = fk({});", args.join(", "));
            // Leg ends of link i: d-leg o_{i−1} → c_i, a-leg c_i → o_i.
            let origin = |i: usize| {
                if i == 0 {
                    first_joint(problem).0
                } else {
                    format!("P{k}[{}]", i - 1)
                }
            };
            let leg = |i: usize, l: usize| -> (String, String) {
                let corner = format!("P{k}[{}]", m_count + i);
                if l == 0 {
                    (origin(i), corner)
                } else {
                    (corner, format!("P{k}[{i}]"))
                }
            };
            if let Some(zf) = floor {
                for (i, lg) in legs.iter().enumerate().skip(1) {
                    for (l, &present) in lg.iter().enumerate() {
                        if present {
                            let (a, e) = leg(i, l);
                            let _ = writeln!(
                                b,
                                "    g{k} += max(0.0, {} - min(({a}).z, ({e}).z));",
                                lit(zf + joints[i].radius)
                            );
                        }
                    }
                }
            }
            if collide {
                for &(j, kk) in &capsules.pairs {
                    let reach = lit(joints[j].radius + joints[kk].radius);
                    for lj in 0..2 {
                        for lk in 0..2 {
                            if legs[j][lj] && legs[kk][lk] {
                                let (a0, a1) = leg(j, lj);
                                let (b0, b1) = leg(kk, lk);
                                let _ = writeln!(
                                    b,
                                    "    g{k} += max(0.0, {reach} - segment_distance({a0}, {a1}, {b0}, {b1}));"
                                );
                            }
                        }
                    }
                }
            }
        }
        let _ = writeln!(b, "    red[{}u + l] = select(0.0, g{k}, t < T);", k * wg);
    }
    fill(
        &VIOLATIONS,
        &[
            ("CONSTANTS", &constants),
            ("WORKGROUP", &workgroup),
            ("FK", &fk_function(problem, FkExtra::Corners)),
            ("LOAD_W", &load),
            ("BODY", &b),
        ],
    )
}
