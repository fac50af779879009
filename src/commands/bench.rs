//! `bench` and `devices`: timing the backends and listing adapters.

use super::*;

pub(crate) fn bench(args: &BenchArgs) -> Result<()> {
    // Sizes before anything is allocated.
    check_range("pop", args.pop, 1, optim::MAX_POP)?;
    check_range("reps", args.reps, 1, 10_000)?;
    if args.motion.is_none() {
        check_range("frames", args.frames, 8, MAX_SYNTH_FRAMES)?;
    }
    let set = MarkerSet::load(&args.markers)?;
    let (prepared, source) = match &args.motion {
        Some(path) => (
            Prepared::load(path, &LoadOptions::default())?,
            path.display().to_string(),
        ),
        None => {
            let mut motion = mocap::synth::synthesize(args.frames, 41, 120.0, 0);
            let gaps = mocap::gaps::fill_gaps(&mut motion);
            (
                Prepared { motion, gaps },
                format!("synthetic ({} frames)", args.frames),
            )
        }
    };
    let robots = comma_list(&args.robots);
    anyhow::ensure!(!robots.is_empty(), "--robots is empty (e.g. ur5,panda)");
    let mut all = Vec::new();
    // (robot, DOF, backend, individual-frames/s) for the comparison across robots.
    let mut summary: Vec<(String, usize, String, f64)> = Vec::new();
    for spec in robots {
        let robot = Robot::load(spec)?;
        let set = set.clone().paired_for(robot.dof());
        let rows = bench_robot(args, robot, &set, &prepared, &source)?;
        for r in &rows {
            summary.push((
                spec.to_string(),
                r["dof"].as_u64().unwrap_or(0) as usize,
                r["backend"].as_str().unwrap_or("").to_string(),
                r["individual_frames_per_s"].as_f64().unwrap_or(f64::NAN),
            ));
        }
        all.push(json!({ "robot": spec, "results": rows }));
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({ "motion": source, "robots": all }))?
        );
        return Ok(());
    }
    if summary
        .iter()
        .map(|s| &s.0)
        .collect::<std::collections::BTreeSet<_>>()
        .len()
        > 1
    {
        let first = summary[0].0.clone();
        println!("\nthroughput relative to {first} (same run, same motion and marker set):");
        println!(
            "{:<10} {:>4} {:<8} {:>16} {:>10}",
            "robot", "DOF", "backend", "ind-frames/s", "vs first"
        );
        for (r, dof, b, v) in &summary {
            let base = summary
                .iter()
                .find(|s| s.0 == first && &s.2 == b)
                .map_or(f64::NAN, |s| s.3);
            println!("{r:<10} {dof:>4} {b:<8} {v:>16.4e} {:>9.2}x", v / base);
        }
    }
    Ok(())
}

/// One robot's bench rows (printed unless `--json`).
fn bench_robot(
    args: &BenchArgs,
    robot: Robot,
    set: &MarkerSet,
    prepared: &Prepared,
    source: &str,
) -> Result<Vec<Value>> {
    let features = prepared.features(set, &FeatureOptions::default(), robot.reach())?;
    let params = FitnessParams {
        kind: args.fitness,
        velocity: args.velocity,
        ..Default::default()
    };
    let problem = Problem::new(robot, features, params)?;
    let (pop, frames) = (args.pop, problem.frames());
    let genes = problem.genes();
    check_memory(
        &format!("bench --pop {pop} on {genes} genes"),
        pop as u128 * genes as u128 * 8,
    )?;
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
    let mut genomes = vec![0.0; pop * genes];
    for g in genomes.chunks_mut(genes) {
        optim::ops::uniform_genome(g, -2.0, 2.0, &mut rng);
    }
    let names = comma_list(&args.backends);
    anyhow::ensure!(
        !names.is_empty(),
        "--backends is empty (e.g. cpu-ref,cpu,gpu)"
    );
    let mut rows: Vec<Value> = Vec::new();
    let mut medians: Vec<(String, f64)> = Vec::new();
    for name in names {
        let kind = BackendKind::parse(name).map_err(|e| anyhow::anyhow!("--backends: {e}"))?;
        let (mut eval, chosen) = backend::create(kind, &problem)?;
        // cpu-ref is slow: time it on a subset of the population and scale.
        let sub = if chosen == BackendKind::CpuRef {
            (args.ref_budget / frames).clamp(1, pop)
        } else {
            pop
        };
        let g = &genomes[..sub * genes];
        let mut out = vec![0.0; sub];
        eval.evaluate(g, &mut out)?;
        let reps = if chosen == BackendKind::CpuRef {
            args.reps.min(3)
        } else {
            args.reps
        };
        let mut times = Vec::with_capacity(reps);
        for _ in 0..reps {
            let t0 = Instant::now();
            eval.evaluate(g, &mut out)?;
            times.push(t0.elapsed().as_secs_f64() * pop as f64 / sub as f64);
        }
        times.sort_by(f64::total_cmp);
        let median = times[times.len() / 2];
        medians.push((chosen.name().to_string(), median));
        // §10 G of the same genomes (the extra cost of f and G over f alone), and §13's c:
        // one gradient (f, ∇f) and one with G (f, G, ∇f, ∇G) per genome over one evaluation,
        // on a subset (gradients are slower) and scaled per genome.
        let per_eval = median / pop as f64;
        // Feasibility on: f and G together, as a constrained ranking asks for them.
        let mut gv = vec![0.0; sub];
        eval.evaluate_with_violations(g, &mut out, &mut gv)?;
        let mut g_times = Vec::with_capacity(reps);
        for _ in 0..reps {
            let t0 = Instant::now();
            eval.evaluate_with_violations(g, &mut out, &mut gv)?;
            g_times.push(t0.elapsed().as_secs_f64() * pop as f64 / sub as f64);
        }
        g_times.sort_by(f64::total_cmp);
        let g_cost = g_times[g_times.len() / 2] / median - 1.0;
        let dsub = sub.min(32);
        let mut grads = backend::Gradients::new(dsub, genes);
        let mut grad_cost = [0.0; 2];
        // Warm-up: a backend may build its gradient kernel on the first call.
        eval.gradients(&g[..genes], true, &mut backend::Gradients::new(1, genes))?;
        for (c, with_g) in grad_cost.iter_mut().zip([false, true]) {
            let t0 = Instant::now();
            eval.gradients(&g[..dsub * genes], with_g, &mut grads)?;
            *c = t0.elapsed().as_secs_f64() / dsub as f64 / per_eval;
        }
        rows.push(json!({
            "backend": chosen.name(),
            "robot": problem.robot.name,
            "dof": problem.dof(),
            "adapter": eval.describe(),
            "pop": pop,
            "frames": frames,
            "markers": problem.markers(),
            "fitness": problem.params.kind.name(),
            "velocity": problem.params.velocity,
            "median_s": median,
            "individual_frames_per_s": (pop * frames) as f64 / median,
            "timed_individuals": sub,
            "feasibility_cost": g_cost,
            "throughput_feasibility_on_vs_off": 1.0 / (1.0 + g_cost),
            "grad_cost": grad_cost[0],
            "grad_cost_with_g": grad_cost[1],
        }));
    }
    let base = |b: &str| medians.iter().find(|(n, _)| n == b).map(|(_, t)| *t);
    for (row, (_, t)) in rows.iter_mut().zip(&medians) {
        if let Some(r) = base("cpu-ref") {
            row["speedup_vs_cpu_ref"] = json!(r / t);
        }
        if let Some(c) = base("cpu") {
            row["speedup_vs_cpu"] = json!(c / t);
        }
    }
    if args.json {
        return Ok(rows);
    }
    println!(
        "bench: {source}, robot {} ({} joints), P {pop}, {} markers, {} ({:?} velocity), median of {} reps (cpu-ref: at most 3, on a subset)",
        problem.robot.name,
        problem.dof(),
        problem.markers(),
        problem.params.kind.name(),
        problem.params.velocity,
        args.reps
    );
    println!(
        "{:<8} {:>12} {:>16} {:>10} {:>10} {:>8} {:>8} {:>8}  device",
        "backend", "median s", "ind-frames/s", "vs ref", "vs cpu", "G cost", "c", "c with G"
    );
    for r in &rows {
        let f = |k: &str| r.get(k).and_then(Value::as_f64);
        println!(
            "{:<8} {:>12.6} {:>16.4e} {:>10} {:>10} {:>8.2} {:>8.2} {:>8.2}  {}",
            r["backend"].as_str().unwrap_or(""),
            f("median_s").unwrap_or(f64::NAN),
            f("individual_frames_per_s").unwrap_or(f64::NAN),
            f("speedup_vs_cpu_ref").map_or("-".into(), |v| format!("{v:.1}x")),
            f("speedup_vs_cpu").map_or("-".into(), |v| format!("{v:.2}x")),
            f("feasibility_cost").unwrap_or(f64::NAN),
            f("grad_cost").unwrap_or(f64::NAN),
            f("grad_cost_with_g").unwrap_or(f64::NAN),
            r["adapter"].as_str().unwrap_or("")
        );
    }
    println!(
        "G cost: the extra time of f and G together over f alone, in evaluations (feasibility \
         on runs at 1/(1 + G cost) of the throughput); c: one exact gradient (§13) in evaluations"
    );
    Ok(rows)
}

/// The non-empty, trimmed items of a comma-separated option.
fn comma_list(s: &str) -> Vec<&str> {
    s.split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect()
}

pub(crate) fn devices(as_json: bool) -> Result<()> {
    let list = backend::gpu::list_adapters();
    if as_json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({ "adapters": list }))?
        );
        return Ok(());
    }
    if list.is_empty() {
        println!("no wgpu adapter found (install a Vulkan driver, e.g. mesa-vulkan-drivers for the software one)");
        return Ok(());
    }
    for a in &list {
        println!("{a}");
    }
    match list.iter().find(|a| a.hardware) {
        Some(a) => println!("--backend auto uses: gpu on {}", a.name),
        None => println!("--backend auto uses: cpu (no hardware GPU; `--backend gpu` runs on the software adapter)"),
    }
    Ok(())
}
