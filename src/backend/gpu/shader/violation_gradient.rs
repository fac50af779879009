//! The ∇G kernel's generator (§10, §13): `violations_gradient.wgsl` filled with the
//! adjoints of the limit and capsule terms, and the workgroup memory it needs.

use super::*;

/// The §13 gradient of G (θ̂ linear in θ, K = 1; `shaders/violations_gradient.wgsl` filled):
/// the bindings of [`violations_kernel`] (θ', θ'' in binding 4) and the rows of
/// [`gradient_kernel`], row 0 the G sum, row 1 + m·COLS + c the sum of ∂G/∂W_mc. The body
/// generated here computes the frame's G and its adjoints on θ̂, θ̂' and θ̂'' (the template's
/// header says how); the template sums them into the rows.
pub fn violation_gradient_kernel(problem: &Problem, cfg: &KernelConfig) -> String {
    assert!(
        !problem.params.kind.limited(),
        "the violations' gradient kernel needs θ̂ linear in θ"
    );
    assert!(cfg.individuals == 1, "the gradient kernels take K = 1");
    let m_count = problem.dof();
    let l_genes = problem.genes();
    let (constants, workgroup, load) = preamble_rows(problem, cfg, 0, 1 + l_genes);
    let fp = &problem.feasibility;
    let [pos_on, vel_on, acc_on, floor_on, coll_on] = fp.constraints.mask();
    let joints = &problem.robot.joints;
    let capsules = crate::feasibility::Capsules::new(&problem.robot);
    let legs = &capsules.legs;
    let mut b = String::new();
    angle_series(&mut b, problem, cfg, 1);
    let _ = writeln!(b, "    var gv = 0.0;");
    for (m, j) in joints.iter().enumerate() {
        let _ = writeln!(
            b,
            "    var da{m} = 0.0;\n    var dv{m} = 0.0;\n    var dc{m} = 0.0;"
        );
        if pos_on {
            let (hi, lo) = (lit(j.hi), lit(j.lo));
            let _ = writeln!(
                b,
                "    gv += max(0.0, a0_{m} - {hi}) + max(0.0, {lo} - a0_{m});
    da{m} = select(0.0, 1.0, a0_{m} > {hi}) - select(0.0, 1.0, a0_{m} < {lo});"
            );
        }
        if vel_on {
            let (vmax, inv) = (lit(j.vmax), lit(1.0 / j.vmax));
            let _ = writeln!(
                b,
                "    gv += max(0.0, abs(v0_{m}) - {vmax}) * {inv};
    dv{m} = select(0.0, sign(v0_{m}) * {inv}, abs(v0_{m}) > {vmax});"
            );
        }
        if let Some(amax) = j.amax.filter(|_| acc_on) {
            let (amax, inv) = (lit(amax), lit(1.0 / amax));
            let _ = writeln!(
                b,
                "    gv += max(0.0, abs(c0_{m}) - {amax}) * {inv};
    dc{m} = select(0.0, sign(c0_{m}) * {inv}, abs(c0_{m}) > {amax});"
            );
        }
    }
    let floor = fp.floor.filter(|_| floor_on);
    let collide = coll_on && !capsules.pairs.is_empty();
    if floor.is_some() || collide {
        let args: Vec<String> = (0..m_count).map(|m| format!("a0_{m}")).collect();
        let _ = writeln!(b, "    let P = fk({});", args.join(", "));
        // Leg ends of link i: d-leg o_{i−1} → c_i, a-leg c_i → o_i; their adjoints ge{i}_{leg}_{end}.
        let origin = |i: usize| {
            if i == 0 {
                first_joint(problem).0
            } else {
                format!("P[{}]", i - 1)
            }
        };
        let corner = |i: usize| format!("P[{}]", m_count + i);
        let end_at = |i: usize, l: usize, e: usize| match (l, e) {
            (0, 0) => origin(i),
            (1, 1) => format!("P[{i}]"),
            _ => corner(i),
        };
        for (i, lg) in legs.iter().enumerate() {
            for (l, &present) in lg.iter().enumerate() {
                if present {
                    let _ = writeln!(
                        b,
                        "    var ge{i}_{l}_0 = vec3<f32>(0.0);\n    var ge{i}_{l}_1 = vec3<f32>(0.0);"
                    );
                }
            }
        }
        if let Some(zf) = floor {
            for (i, lg) in legs.iter().enumerate().skip(1) {
                for (l, &present) in lg.iter().enumerate() {
                    if present {
                        let (a, e) = (end_at(i, l, 0), end_at(i, l, 1));
                        let _ = writeln!(
                            b,
                            "    let fl{i}_{l} = {} - min(({a}).z, ({e}).z);
    gv += max(0.0, fl{i}_{l});
    ge{i}_{l}_0.z -= select(0.0, 1.0, fl{i}_{l} > 0.0 && ({a}).z <= ({e}).z);
    ge{i}_{l}_1.z -= select(0.0, 1.0, fl{i}_{l} > 0.0 && ({a}).z > ({e}).z);",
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
                            let (a0, a1) = (end_at(j, lj, 0), end_at(j, lj, 1));
                            let (b0, b1) = (end_at(kk, lk, 0), end_at(kk, lk, 1));
                            let id = format!("{j}_{lj}_{kk}_{lk}");
                            let _ = writeln!(
                                b,
                                "    let st{id} = closest_st({a0}, {a1}, {b0}, {b1});
    let cv{id} = ({a0} + ({a1} - {a0}) * st{id}.x) - ({b0} + ({b1} - {b0}) * st{id}.y);
    let cd{id} = sqrt(dot(cv{id}, cv{id}));
    gv += max(0.0, {reach} - cd{id});
    let n{id} = select(vec3<f32>(0.0), cv{id} * (-1.0 / cd{id}), {reach} - cd{id} > 0.0 && cd{id} >= 1e-5);
    ge{j}_{lj}_0 += n{id} * (1.0 - st{id}.x);
    ge{j}_{lj}_1 += n{id} * st{id}.x;
    ge{kk}_{lk}_0 -= n{id} * (1.0 - st{id}.y);
    ge{kk}_{lk}_1 -= n{id} * st{id}.y;"
                            );
                        }
                    }
                }
            }
        }
        // Backward from the tip: link j's end and link j + 1's origin and corner move with
        // joints ≤ j.
        let _ = writeln!(
            b,
            "    var force = vec3<f32>(0.0);\n    var moment = vec3<f32>(0.0);"
        );
        for j in (0..m_count).rev() {
            let mut ends = Vec::new();
            if legs[j][1] {
                ends.push((format!("ge{j}_1_1"), end_at(j, 1, 1)));
            }
            if j + 1 < m_count {
                let i = j + 1;
                if legs[i][0] {
                    ends.push((format!("ge{i}_0_0"), end_at(i, 0, 0)));
                    ends.push((format!("ge{i}_0_1"), end_at(i, 0, 1)));
                }
                if legs[i][1] {
                    ends.push((format!("ge{i}_1_0"), end_at(i, 1, 0)));
                }
            }
            for (g, x) in &ends {
                let _ = writeln!(b, "    force += {g};\n    moment += cross({x}, {g});");
            }
            let o = if j == 0 {
                first_joint(problem).0
            } else {
                format!("P[{}]", j - 1)
            };
            let axis = if j == 0 {
                first_joint(problem).1
            } else {
                format!("P[{}]", 2 * m_count + j - 1)
            };
            let lever = if problem.kinematics.links[j].prismatic {
                "force".to_string()
            } else {
                format!("moment - cross({o}, force)")
            };
            let _ = writeln!(b, "    da{j} += dot({axis}, {lever});");
        }
    }
    for m in 0..m_count {
        let _ = writeln!(
            b,
            "    adj[{m}u * WG + l] = select(0.0, da{m}, t < T);
    adj_v[{m}u * WG + l] = select(0.0, dv{m}, t < T);
    adj_c[{m}u * WG + l] = select(0.0, dc{m}, t < T);"
        );
    }
    fill(
        &VIOLATIONS_GRADIENT,
        &[
            ("CONSTANTS", &constants),
            ("WORKGROUP", &workgroup),
            ("FK", &fk_function(problem, FkExtra::CornersAxes)),
            ("LOAD_W", &load),
            ("BODY", &b),
        ],
    )
}

/// Bytes of workgroup memory the violations' gradient kernel declares: the tree, three adjoints
/// per joint and frame, and W.
pub fn violation_gradient_workgroup_bytes(problem: &Problem, cfg: &KernelConfig) -> u64 {
    let wg = cfg.workgroup_frames as u64;
    let m = problem.dof() as u64;
    let w = if cfg.w_in_workgroup {
        problem.genes() as u64
    } else {
        0
    };
    4 * (wg * (1 + 3 * m) + w)
}
