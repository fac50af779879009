//! `optimize`, `evaluate`, `demo`: the GA run, its results folder, checkpoints and resume.

use super::*;

/// Progress on stderr: run, generation, best fitness, evaluations per second.
pub(crate) struct Progress {
    bar: Option<indicatif::ProgressBar>,
}

impl Progress {
    fn new(quiet: bool, total: u64) -> Progress {
        let bar = (!quiet).then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:30}] {pos}/{len} gens  {msg}",
                )
                .expect("valid template")
                .progress_chars("=> "),
            );
            b
        });
        Progress { bar }
    }
}

impl Observer for Progress {
    fn generation(&mut self, r: &GenRecord, best: f64, eps: f64) {
        if let Some(b) = &self.bar {
            b.inc(1);
            b.set_message(format!(
                "run {} gen {:>3}  best {:.4}  {:.0} evals/s",
                r.run, r.gen, best, eps
            ));
        }
    }
}

/// checkpoint.json: the driver's checkpoint and the configuration it belongs to.
#[derive(Serialize, serde::Deserialize)]
pub(crate) struct CheckpointFile {
    fingerprint: String,
    checkpoint: Checkpoint,
}

/// Writes checkpoint.json every `every` generations.
struct FileSink<'a> {
    path: PathBuf,
    fingerprint: &'a str,
    every: usize,
}

impl CheckpointSink for FileSink<'_> {
    fn every(&self) -> usize {
        self.every
    }
    fn save(&mut self, checkpoint: &Checkpoint) -> mocap_retarget::Result<()> {
        let file = CheckpointFile {
            fingerprint: self.fingerprint.to_string(),
            checkpoint: checkpoint.clone(),
        };
        let text = serde_json::to_string(&file).map_err(|e| mocap_retarget::Error::Data {
            context: self.path.display().to_string(),
            what: e.to_string(),
        })?;
        write_atomic(&self.path, text.as_bytes())
    }
}

/// Matrix rows of a genome.
pub(crate) fn weights_matrix(w: &[f64], cols: usize) -> Vec<Vec<f64>> {
    w.chunks(cols).map(|r| r.to_vec()).collect()
}

pub(crate) fn optimize(args: &OptimizeArgs) -> Result<()> {
    let cfg = args.ga.config()?;
    let s = setup(&args.motion, &args.features, &args.fitness)?;
    let genes = s.problem.genes();
    cfg.validate(genes)?;
    let (mut eval, chosen) = backend::create(args.backend, &s.problem)?;
    let backend_desc = eval.describe();
    if !args.quiet {
        eprintln!(
            "{}: {} frames, marker set {} (n = {}), robot {} (M = {}), {} genes, backend {}",
            args.motion.file.display(),
            s.problem.frames(),
            s.set.name,
            s.problem.markers(),
            s.problem.robot.name,
            s.problem.dof(),
            genes,
            backend_desc
        );
    }
    // Locked and staged before any work: an unwritable or busy --out fails now, and the
    // folder appears complete or not at all.
    let existing = match (args.resume, args.force) {
        (true, _) => Existing::Resume,
        (false, true) => Existing::Replace,
        (false, false) => Existing::Refuse,
    };
    let dir = ResultsDir::create(&args.out, existing)?;
    let work = dir.work().to_path_buf();
    let started = Instant::now();
    let fingerprint = serde_json::to_string(&json!({
        "motion_sha256": sha256_file(&args.motion.file)?,
        "load": args.motion.load_options()?,
        "backend": chosen.name(),
        "markers": args.features.markers,
        "robot": s.problem.robot,
        "features": args.features.options(),
        "fitness": s.problem.params,
        "ga": cfg,
    }))?;
    let ckpt_path = dir.checkpoint();
    let mut resume: Option<Checkpoint> = None;
    if args.resume && ckpt_path.exists() {
        let text = std::fs::read_to_string(&ckpt_path)
            .with_context(|| format!("reading {}", ckpt_path.display()))?;
        let ck: CheckpointFile = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a checkpoint", ckpt_path.display()))?;
        if ck.fingerprint != fingerprint {
            bail!(
                "{}: the checkpoint was written for a different configuration; remove it or use another --out",
                ckpt_path.display()
            );
        }
        resume = Some(ck.checkpoint);
    }
    let mut progress = Progress::new(args.quiet, (cfg.runs * (cfg.gens + 1)) as u64);
    if let (Some(b), Some(ck)) = (&progress.bar, &resume) {
        let done = ck.completed.len() * (cfg.gens + 1)
            + ck.current.as_ref().map_or(0, |c| c.logbook.len());
        b.set_position(done as u64);
    }
    let driver = Driver::new(OptimizerConfig::Ga(cfg.clone()), genes, Ranking::Fitness)?;
    let mut sink = FileSink {
        path: ckpt_path.clone(),
        fingerprint: &fingerprint,
        every: args.checkpoint_every,
    };
    let results = driver.run(eval.as_mut(), &mut progress, &mut sink, resume)?;
    if let Some(b) = &progress.bar {
        b.finish_and_clear();
    }
    let wall = started.elapsed().as_secs_f64();
    let summary = summarize(&results);
    write_results(
        &work,
        args,
        &cfg,
        &s,
        &backend_desc,
        &results,
        &summary,
        wall,
    )?;
    if args.playback {
        playback(&PlaybackArgs {
            input: work.clone(),
            motion: None,
            robot: None,
            substeps: 4,
            no_gravity_comp: false,
            json: false,
            out: None,
        })?;
    }
    if !args.no_report {
        report(&work)?;
    }
    let published = dir.publish()?;
    if !args.quiet {
        print_summary(&published, &s, &results, &summary, wall);
        if !args.no_report {
            println!("viewer: {}", published.join("viewer.html").display());
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn write_results(
    out: &Path,
    args: &OptimizeArgs,
    cfg: &GaConfig,
    s: &Setup,
    backend_desc: &str,
    results: &[RunResult],
    summary: &Summary,
    wall: f64,
) -> Result<()> {
    let p = &s.problem;
    let cols = p.columns();
    RunConfig {
        program: env!("CARGO_PKG_NAME").into(),
        version: env!("CARGO_PKG_VERSION").into(),
        motion: std::fs::canonicalize(&args.motion.file)
            .unwrap_or_else(|_| args.motion.file.clone())
            .display()
            .to_string(),
        motion_sha256: sha256_file(&args.motion.file)?,
        load: args.motion.load_options()?,
        markers: args.features.markers.clone(),
        robot: args.fitness.robot.clone(),
        backend_requested: args.backend.name().into(),
        backend: backend_desc.to_string(),
        features: args.features.options(),
        fitness: p.params,
        ga: cfg.clone(),
        genes: p.genes(),
        indpb_resolved: cfg.indpb_for(p.genes()),
        marker_set: s.set.clone(),
        robot_definition: p.robot.clone(),
    }
    .write(out)?;
    results::write_logbook(out, results)?;
    let per_run: Vec<RunBest> = results
        .iter()
        .map(|r| {
            let ev = p.evaluate(&r.best);
            RunBest {
                run: r.run,
                seed: r.seed,
                fitness: r.best_fitness,
                fitness_ref: ev.fitness,
                mean_d: ev.mean_d,
                mean_v: ev.mean_v,
                mean_e: ev.mean_e,
                weights: weights_matrix(&r.best, cols),
                metrics: ev.metrics,
            }
        })
        .collect();
    let best = &results[summary.best_run];
    Best {
        program: env!("CARGO_PKG_NAME").into(),
        version: env!("CARGO_PKG_VERSION").into(),
        seed: cfg.seed,
        motion: args.motion.file.display().to_string(),
        marker_set: s.set.name.clone(),
        markers: p.features.names.clone(),
        pairs: p.features.pairs.clone(),
        angles: p.features.angle_mode,
        robot: p.robot.clone(),
        fitness: p.params,
        backend: backend_desc.to_string(),
        weights: weights_matrix(&best.best, cols),
        overall: per_run[summary.best_run].clone(),
        runs: per_run,
    }
    .write(out)?;
    TrajectoryFile::at_rate(p.features.fps, p.dof(), p.joint_angles(&best.best))
        .write(&out.join(TrajectoryFile::FILE))?;
    SummaryFile::Optimize(OptimizeSummary {
        motion: args.motion.file.display().to_string(),
        marker_set: s.set.name.clone(),
        fitness: p.params.kind.name().into(),
        backend: backend_desc.to_string(),
        pop: cfg.pop,
        gens: cfg.gens,
        runs: cfg.runs,
        seed: cfg.seed,
        avg_min: summary.avg_min,
        avg_max: summary.avg_max,
        avg_avg: summary.avg_avg,
        avg_std: summary.avg_std,
        best: summary.best,
        best_run: summary.best_run,
        frames: p.frames(),
        filled_samples: filled_samples(s)?,
        wall_s: wall,
        s_per_generation: wall / (cfg.runs * (cfg.gens + 1)) as f64,
    })
    .write(out)?;
    Ok(())
}

/// §1.3's report: gap-filled samples of every label the marker set uses.
pub(crate) fn filled_samples(s: &Setup) -> Result<std::collections::BTreeMap<String, usize>> {
    let resolved = s.set.resolve(&s.prepared.motion, &s.prepared.usable())?;
    let mut used: Vec<usize> = resolved.slots.iter().flatten().copied().collect();
    used.sort_unstable();
    used.dedup();
    Ok(used
        .into_iter()
        .map(|k| (s.prepared.gaps[k].label.clone(), s.prepared.gaps[k].filled))
        .collect())
}

pub(crate) fn print_summary(
    out: &Path,
    s: &Setup,
    results: &[RunResult],
    summary: &Summary,
    wall: f64,
) {
    println!(
        "{} on {} with {} ({}), {} runs in {:.1} s",
        s.problem.params.kind.name(),
        s.prepared.motion.name(),
        s.set.name,
        s.problem.robot.name,
        results.len(),
        wall
    );
    println!(
        "{:>4} {:>12} {:>12} {:>12} {:>12}",
        "run", "final min", "final avg", "final max", "final std"
    );
    for r in results {
        let g = r.logbook.last().expect("generations recorded");
        println!(
            "{:>4} {:>12.5} {:>12.5} {:>12.5} {:>12.5}",
            r.run, g.min, g.avg, g.max, g.std
        );
    }
    println!(
        "{:>4} {:>12.5} {:>12.5} {:>12.5} {:>12.5}",
        "avg", summary.avg_min, summary.avg_avg, summary.avg_max, summary.avg_std
    );
    println!(
        "best fitness {:.5} (run {})",
        summary.best, summary.best_run
    );
    println!("results in {}", out.display());
}

pub(crate) fn evaluate(
    m: &MotionArgs,
    f: &FeatureArgs,
    fit: &FitnessArgs,
    weights: Option<&Path>,
    one_to_one: bool,
    backend_kind: BackendKind,
    as_json: bool,
) -> Result<()> {
    let s = setup(m, f, fit)?;
    let p = &s.problem;
    let (rows, cols) = (p.dof(), p.columns());
    let w: Vec<f64> = if one_to_one {
        identity_weights(p).with_context(|| format!("marker set `{}`", s.set.name))?
    } else {
        let path = weights.expect("clap requires --weights without --one-to-one");
        check_weights_origin(path, &s)?;
        read_weights(path, rows, cols)?
    };
    let (mut eval, _) = backend::create(backend_kind, p)?;
    let mut out = [0.0];
    eval.evaluate(&w, &mut out)?;
    let ev = p.evaluate(&w);
    let doc = json!({
        "fitness": out[0],
        "fitness_ref": ev.fitness,
        "backend": eval.describe(),
        "mean_D": ev.mean_d,
        "mean_V": ev.mean_v,
        "mean_E": ev.mean_e,
        "mse_pos_mm2": ev.metrics.mse_pos_mm2,
        "rmse_pos_mm": ev.metrics.rmse_pos_mm,
        "mse_qom_rad2": ev.metrics.mse_qom_rad2,
        "max_abs_joint_rad": ev.metrics.max_abs_joint_rad,
        "outside_limits": ev.metrics.outside_limits,
        "frames": p.frames(),
        "markers": p.markers(),
    });
    if as_json {
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!("fitness ({}): {:.6}", p.params.kind.name(), out[0]);
        println!(
            "mean D {:.6}  mean V {:.6}  mean E {:.6}",
            ev.mean_d, ev.mean_v, ev.mean_e
        );
        println!(
            "rmse_pos {:.2} mm  mse_pos {:.1} mm²  mse_qom {:.5} rad²  max |θ̂| {:.3} rad",
            ev.metrics.rmse_pos_mm,
            ev.metrics.mse_pos_mm2,
            ev.metrics.mse_qom_rad2,
            ev.metrics.max_abs_joint_rad
        );
        println!("{} frames, {} virtual markers", p.frames(), p.markers());
    }
    Ok(())
}

pub(crate) fn demo(out: &Path, backend_kind: BackendKind, quiet: bool) -> Result<()> {
    let args = OptimizeArgs {
        motion: MotionArgs {
            file: demo_motion(out)?,
            up: None,
            fps: None,
            asf: None,
            units: None,
        },
        features: FeatureArgs {
            markers: "full20".into(),
            angles: mocap::AngleMode::Z,
            scale: mocap::Scale::Fixed(1.0),
            root_mode: mocap::RootMode::Frame,
            no_smooth: false,
        },
        fitness: FitnessArgs {
            robot: "ur5".into(),
            fitness: FitnessKind::Ejdm,
            velocity: VelocityMode::Weighted,
            velocity_weight: 1.0,
            jl_gamma: 0.5,
            jl_mode: mocap_retarget::fitness::JlMode::Scale,
        },
        ga: (&GaConfig::default()).into(),
        backend: backend_kind,
        out: out.to_path_buf(),
        quiet,
        playback: true,
        no_report: false,
        checkpoint_every: 0,
        resume: false,
        force: true,
    };
    if !quiet {
        eprintln!("demo: HDM05 actor mm (CC BY-SA 3.0, see data/README.md), full20, EJDM, P 300, G 50, 3 runs");
    }
    optimize(&args)?;
    Ok(())
}
