//! The f kernel's generator (§6): `fitness.wgsl` filled with the problem's sizes, W in
//! workgroup memory, the unrolled forward kinematics and the per-frame terms.

use super::*;

/// The fitness kernel for `problem` (`shaders/fitness.wgsl` filled), ready for
/// `create_shader_module`.
pub fn frames_kernel(problem: &Problem, cfg: &KernelConfig) -> String {
    assert!(
        cfg.workgroup_frames >= 2 && cfg.workgroup_frames.is_power_of_two(),
        "workgroup_frames must be a power of two ≥ 2"
    );
    assert!(cfg.individuals >= 1, "individuals must be ≥ 1");
    let (m_count, cols) = (problem.dof(), problem.columns());
    let l_genes = problem.genes();
    let k_count = cfg.individuals as usize;
    let wg = cfg.workgroup_frames as usize;
    let params = &problem.params;
    let Terms {
        wd,
        wvl,
        we,
        use_d,
        use_v,
        use_e,
        motion,
    } = terms(problem);
    let kinematic = use_v && params.velocity == VelocityMode::Kinematic;
    // ṗ at t from the positions at the stencil's ends (kinematic V, K of §16).
    let neighbours = kinematic || motion.is_some();
    let weighted = use_v && !kinematic;
    let wv_len = separate_wv(problem);

    let (constants, workgroup, load) = preamble(problem, cfg, wv_len);
    // Expressions for W_k[idx] and W'_k[m][j] (idx and j are WGSL expressions).
    let w_at = |k: usize, idx: &str| w_expr(cfg, l_genes, k, idx);
    let wv_at = |k: usize, m: usize, j: &str| wv_expr(problem, cfg, k, m, j);

    let mut body = String::new();
    let b = &mut body;
    let km = || (0..k_count).flat_map(|k| (0..m_count).map(move |m| (k, m)));
    // θ̂ = W θ at t (and at the gradient's neighbours lo, hi for kinematic V).
    let at_sets: &[&str] = if neighbours { &["", "lo", "hi"] } else { &[""] };
    if neighbours {
        let _ = writeln!(
            b,
            "    // numpy.gradient: central differences, one-sided at the ends.\n    \
             let tlo = select(tc - 1u, 0u, tc == 0u);\n    let thi = select(tc + 1u, T - 1u, tc == T - 1u);\n    \
             let hs = FPS / f32(thi - tlo);\n    let llo = tlo - params.seg_base;\n    let lhi = thi - params.seg_base;"
        );
    }
    if problem.mapping == Mapping::Free {
        // §15: θ̂ itself, frame-major in the genome (global frame indices).
        for set in at_sets {
            let frame = if set.is_empty() {
                "tc".to_string()
            } else {
                format!("t{set}")
            };
            for (k, m) in km() {
                let a = w_at(k, &format!("{frame} * M + {m}u"));
                let _ = writeln!(b, "    let a{set}{k}_{m} = {a};");
            }
        }
    } else {
        for set in at_sets {
            for (k, m) in km() {
                let _ = writeln!(b, "    var a{set}{k}_{m} = 0.0;");
            }
        }
        let _ = writeln!(b, "    for (var c = 0u; c < COLS; c++) {{");
        for set in at_sets {
            let idx = if set.is_empty() {
                "lt".to_string()
            } else {
                format!("l{set}")
            };
            let _ = writeln!(b, "        let th{set} = theta[c * sl + {idx}];");
        }
        for (k, m) in km() {
            let _ = writeln!(
                b,
                "        let w{k}_{m} = {};",
                w_at(k, &format!("{}u + c", m * cols))
            );
            for set in at_sets {
                let _ = writeln!(b, "        a{set}{k}_{m} += w{k}_{m} * th{set};");
            }
        }
        let _ = writeln!(b, "    }}");
    }
    let call = |set: &str, k: usize| {
        let a: Vec<String> = (0..m_count).map(|m| format!("a{set}{k}_{m}")).collect();
        format!("fk({})", a.join(", "))
    };
    for k in 0..k_count {
        let _ = writeln!(b, "    let p{k} = {};", call("", k));
    }
    if neighbours {
        for k in 0..k_count {
            let _ = writeln!(b, "    let plo{k} = {};", call("lo", k));
            let _ = writeln!(b, "    let phi{k} = {};", call("hi", k));
            for m in 0..m_count {
                let _ = writeln!(b, "    let pd{k}_{m} = (phi{k}[{m}] - plo{k}[{m}]) * hs;");
                if kinematic {
                    let _ = writeln!(b, "    let u{k}_{m} = pd{k}_{m};");
                }
            }
        }
    }
    if let Some(mo) = motion {
        b.push_str(&human_speed("vh", "llo", "lhi", "hs"));
        for k in 0..k_count {
            let speeds: Vec<String> = (0..m_count)
                .map(|m| format!("sqrt(dot(pd{k}_{m}, pd{k}_{m}))"))
                .collect();
            let _ = writeln!(
                b,
                "    let kx{k} = ({}) * {} - {} * vh;\n    let kk{k} = kx{k} * kx{k};",
                speeds.join(" + "),
                lit(1.0 / m_count as f64),
                lit(mo.gain)
            );
        }
    }
    if weighted {
        for (k, m) in km() {
            let _ = writeln!(b, "    var u{k}_{m} = vec3<f32>(0.0);");
        }
        let _ = writeln!(
            b,
            "    for (var j = 0u; j < N; j++) {{\n        let y = qd[j * sl + lt].xyz;"
        );
        for (k, m) in km() {
            let _ = writeln!(b, "        u{k}_{m} += {} * y;", wv_at(k, m, "j"));
        }
        let _ = writeln!(b, "    }}");
    }
    placement_shifts(b, problem, cfg, k_count);
    for k in 0..k_count {
        let _ = writeln!(
            b,
            "    var d{k} = 0.0;\n    var v{k} = 0.0;\n    var e{k} = 0.0;"
        );
    }
    if use_d || use_v {
        let _ = writeln!(b, "    for (var j = 0u; j < N; j++) {{");
        if use_d {
            let _ = writeln!(b, "        let x = q[j * sl + lt].xyz;");
        }
        if use_v {
            let _ = writeln!(b, "        let y = qd[j * sl + lt].xyz;");
        }
        for (k, m) in km() {
            if use_d {
                let _ = writeln!(
                    b,
                    "        let dp{k}_{m} = {} - x;\n        d{k} += sqrt(dot(dp{k}_{m}, dp{k}_{m}));",
                    placed_point(problem, &format!("p{k}[{m}]"), k)
                );
            }
            if use_v {
                let _ = writeln!(
                    b,
                    "        let dv{k}_{m} = u{k}_{m} - y;\n        v{k} += sqrt(dot(dv{k}_{m}, dv{k}_{m}));"
                );
            }
        }
        let _ = writeln!(b, "    }}");
    }
    if use_e {
        for (i, &(m, j)) in problem.features.pairs.iter().enumerate() {
            let _ = writeln!(b, "    let z{i} = q[{j}u * sl + lt].xyz;");
            for k in 0..k_count {
                let _ = writeln!(
                    b,
                    "    let de{k}_{i} = {} - z{i};\n    e{k} += sqrt(dot(de{k}_{i}, de{k}_{i}));",
                    placed_point(problem, &format!("p{k}[{m}]"), k)
                );
            }
        }
    }
    for k in 0..k_count {
        let mut terms = Vec::new();
        if use_d {
            terms.push(format!("{} * d{k}", lit(wd)));
        }
        if use_v {
            terms.push(format!("{} * v{k}", lit(wvl)));
        }
        if use_e {
            terms.push(format!("{} * e{k}", lit(we)));
        }
        if let Some(mo) = motion {
            terms.push(format!("{} * kk{k}", lit(mo.weight)));
        }
        if terms.is_empty() {
            terms.push("0.0".into());
        }
        let _ = writeln!(
            b,
            "    red[{}u + l] = select(0.0, {}, t < T);",
            k * wg,
            terms.join(" + ")
        );
    }

    fill(
        &FITNESS,
        &[
            ("CONSTANTS", &constants),
            ("WORKGROUP", &workgroup),
            ("FK", &fk_function(problem, FkExtra::None)),
            ("LOAD_W", &load),
            ("BODY", &body),
        ],
    )
}
