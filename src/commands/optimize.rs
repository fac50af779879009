//! `optimize`, `evaluate`, `demo`: an optimiser run into its results folder (checkpoints and
//! resume live in the library's `run` module), and the evaluation of a given W.

use super::*;

/// Progress on stderr: a bar with ETA on a terminal; elsewhere (a Slurm log, a pipe) one plain
/// line every twentieth of the run (or every 10 generations when the total is unknown).
pub(crate) struct Progress {
    bar: Option<indicatif::ProgressBar>,
    plain: Option<PlainProgress>,
}

struct PlainProgress {
    started: Instant,
    total: u64,
    done: u64,
    every: u64,
}

impl Progress {
    /// Progress over `total` generations (0: not known in advance, e.g. CMA-ES with restarts),
    /// or nothing when `show` is false.
    pub(crate) fn new(show: bool, total: u64) -> Progress {
        if !show {
            return Progress {
                bar: None,
                plain: None,
            };
        }
        if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            return Progress {
                bar: None,
                plain: Some(PlainProgress {
                    started: Instant::now(),
                    total,
                    done: 0,
                    every: if total > 0 { (total / 20).max(1) } else { 10 },
                }),
            };
        }
        let (b, template) = if total > 0 {
            (
                indicatif::ProgressBar::new(total),
                "{elapsed_precise} [{bar:30}] {pos}/{len} gens  ETA {eta}  {msg}",
            )
        } else {
            (
                indicatif::ProgressBar::new_spinner(),
                "{elapsed_precise} {spinner} {pos} gens  {msg}",
            )
        };
        b.set_style(
            indicatif::ProgressStyle::with_template(template)
                .expect("valid template")
                .progress_chars("=> "),
        );
        Progress {
            bar: Some(b),
            plain: None,
        }
    }

    /// Removes the bar (plain lines stay in the log).
    pub(crate) fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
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
        if let Some(p) = &mut self.plain {
            p.done += 1;
            if p.done.is_multiple_of(p.every) || p.done == p.total {
                let secs = p.started.elapsed().as_secs_f64();
                let eta = if p.total > 0 {
                    format!(
                        "  ETA {:.0} s",
                        secs / p.done as f64 * (p.total - p.done.min(p.total)) as f64
                    )
                } else {
                    String::new()
                };
                let of = if p.total > 0 {
                    format!("/{}", p.total)
                } else {
                    String::new()
                };
                eprintln!(
                    "{secs:.1} s  {}{of} gens  run {} gen {}  best {best:.4}  {eps:.0} evals/s{eta}",
                    p.done, r.run, r.gen
                );
            }
        }
    }
}

/// How `optimize` and `demo` treat the results folder and what they do after the optimiser.
pub(crate) struct OutputOptions {
    pub(crate) out: PathBuf,
    pub(crate) existing: Existing,
    /// No progress (the results are still printed).
    pub(crate) quiet: bool,
    /// Nothing but errors.
    pub(crate) silent: bool,
    pub(crate) playback: bool,
    pub(crate) report: bool,
}

pub(crate) fn optimize(args: &OptimizeArgs) -> Result<()> {
    let spec = RunSpec::try_from(args)?;
    let existing = match (args.resume, args.force) {
        (true, _) => Existing::Resume,
        (false, true) => Existing::Replace,
        (false, false) => Existing::Refuse,
    };
    optimize_spec(
        &spec,
        &OutputOptions {
            out: args.out.clone(),
            existing,
            quiet: args.quiet || args.silent,
            silent: args.silent,
            playback: args.playback,
            report: !args.no_report,
        },
    )
}

/// Optimises `spec` into a results folder: staged, played back and reported on there, then
/// published in one step.
pub(crate) fn optimize_spec(spec: &RunSpec, o: &OutputOptions) -> Result<()> {
    let s = run::setup(spec)?;
    if !o.silent {
        warn_reader(&s.prepared.motion);
        warn_robot(&s.problem.robot);
    }
    let genes = s.problem.genes();
    let (mut eval, chosen) = backend::create(spec.backend, s.searched())?;
    let backend_desc = eval.describe();
    if !o.quiet {
        eprintln!(
            "{}: {} frames, marker set {} (n = {}), robot {} (M = {}), {} genes, backend {}",
            spec.motion.display(),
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
    let dir = ResultsDir::create(&o.out, o.existing)?;
    let work = dir.work().to_path_buf();
    if o.existing == Existing::Resume && !o.silent {
        match run::checkpoint_state(spec, &s, chosen, &dir)? {
            run::CheckpointState::Resumable => eprintln!(
                "--resume: continuing from the checkpoint {}",
                dir.checkpoint().display()
            ),
            run::CheckpointState::Absent => eprintln!(
                "--resume: no checkpoint for {} (nothing interrupted, or it was written \
                 with --checkpoint-every 0): starting afresh",
                o.out.display()
            ),
            run::CheckpointState::OtherConfiguration => eprintln!(
                "--resume: the checkpoint for {} was written for other options: starting \
                 afresh",
                o.out.display()
            ),
        }
    }
    let opt = &spec.optimizer;
    let total = opt.generations().map_or(0, |g| opt.runs() * g);
    let mut progress = Progress::new(!o.quiet, total as u64);
    let outcome = run::optimize(
        spec,
        &s,
        eval.as_mut(),
        chosen,
        &backend_desc,
        &dir,
        &mut progress,
    )?;
    progress.finish();
    let played = if o.playback {
        Some(playback(&PlaybackArgs {
            input: work.clone(),
            motion: None,
            robot: None,
            substeps: 4,
            retime: RetimeArgs {
                retime: None,
                margin: 1.0,
            },
            no_gravity_comp: false,
            json: false,
            out: None,
            published_as: Some(o.out.clone()),
            silent: o.silent,
        })?)
    } else {
        None
    };
    if o.report {
        report(&work)?;
    }
    let published = dir.publish()?;
    if !o.silent {
        let frames = print_summary(&published, &s, &outcome);
        if o.report {
            println!("viewer: {}", published.join("viewer.html").display());
        }
        // One verdict last, the stricter: the playback's (the retimed samples a controller
        // runs, and the simulation), unless the frames fail a check no retiming can change
        // (position limits, floor, self-collision) where the samples pass.
        if let Some(v) = played {
            let geometric = frames.map(|f| f.geometric_failing()).unwrap_or_default();
            let last = if v.contains(": yes") && !geometric.is_empty() {
                feasibility::verdict(&s.problem.robot.name, &geometric, s.problem.frames())
            } else {
                v
            };
            println!("{last}");
        }
    }
    Ok(())
}

/// Prints the runs' table, the best's §10 line and verdict; returns the best's §10 report.
pub(crate) fn print_summary(out: &Path, s: &Setup, outcome: &run::Outcome) -> Option<Feasibility> {
    let (results, summary, wall) = (&outcome.results, &outcome.summary, outcome.wall_s);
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
    if let Some(w) = &outcome.sweep {
        println!(
            "per-frame optimum {:.5} (each frame alone, best of {} starts; a lower bound of the \
             frame-local terms); the sweep kept {:.5} on one branch ({} switches) in {:.1} s",
            w.per_frame_optimum, w.starts_per_frame, w.swept, w.switches, w.wall_s
        );
        if let Some(alpha) = w.feasible_alpha {
            println!(
                "feasible start: {alpha:.3} of the way from the start pose to the smoothed sweep"
            );
        }
    }
    println!(
        "best fitness {:.5} (run {})",
        summary.best, summary.best_run
    );
    let best = results
        .iter()
        .find(|r| r.run == summary.best_run)
        .map(|best| {
            let m = s.problem.metrics(&s.problem.joint_angles(&best.best));
            println!("{}", motion_line(&m));
            let f = s.problem.feasibility_of(&best.best);
            println!("{}", feasibility_line(&f, &s.problem.robot));
            let verdict =
                feasibility::verdict(&s.problem.robot.name, &f.failing(), s.problem.frames());
            println!(
                "{verdict} (the frames at k = {}, before retiming)",
                f.time_scale
            );
            f
        });
    println!("results in {}", out.display());
    best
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
    let mut spec = crate::cli::run_spec(
        m,
        f,
        fit,
        OptimizerConfig::Ga(GaConfig::default()),
        backend_kind,
        0,
    )?;
    // A results folder's W comes with the options it was optimised with (config.toml beside
    // best.json): the affine bias, the angle filter and the time scale apply unless the
    // command line sets them.
    if let Some(c) = weights
        .and_then(|w| w.parent())
        .map(RunConfig::read)
        .transpose()?
        .flatten()
    {
        if !f.bias {
            spec.features.bias = c.features.bias;
        }
        if f.angle_filter.is_none() {
            spec.features.angle_filter = c.features.angle_filter;
        }
        if fit.feasibility.time_scale == 1.0 {
            spec.feasibility.time_scale = c.feasibility.time_scale;
        }
    }
    // A W is judged by the fitness it was optimised for unless --fitness says otherwise (then
    // the output says so).
    let mut note = None;
    if let Some(recorded) = weights.map(recorded_fitness).transpose()?.flatten() {
        match fit.fitness {
            None => spec.fitness = recorded,
            Some(kind) if recorded != spec.fitness => {
                note = Some(format!(
                    "W was optimised for {} ({:?} velocity, λ {}, γ {}); evaluated with {} as asked",
                    recorded.kind.name(),
                    recorded.velocity,
                    recorded.velocity_weight,
                    recorded.jl_gamma,
                    kind.name()
                ));
            }
            Some(_) => {}
        }
    }
    let s = run::setup(&spec)?;
    warn_reader(&s.prepared.motion);
    warn_robot(&s.problem.robot);
    let p = &s.problem;
    let (rows, cols) = (p.dof(), p.columns());
    let w: Vec<f64> = if one_to_one {
        run::identity_weights(p).with_context(|| format!("marker set `{}`", s.set.name))?
    } else {
        let path = weights.expect("clap requires --weights without --one-to-one");
        check_weights_origin(path, &s)?;
        read_weights(path, rows, cols)?
    };
    let (mut eval, _) = backend::create(backend_kind, p)?;
    let mut out = [0.0];
    eval.evaluate(&w, &mut out)?;
    let ev = p.evaluate(&w);
    let verdict = feasibility::verdict(
        &p.robot.name,
        &feasibility::failing_with_fitness(&ev.feasibility, ev.fitness, p.frames()),
        p.frames(),
    );
    if let Some(n) = &note {
        eprintln!("note: {n}");
    }
    let doc = json!({
        "note": note,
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
        "feasibility": ev.feasibility,
        "verdict": verdict,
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
        println!("{}", motion_line(&ev.metrics));
        println!("{} frames, {} virtual markers", p.frames(), p.markers());
        println!("{}", feasibility_line(&ev.feasibility, &p.robot));
        println!("{verdict}");
    }
    Ok(())
}

/// One line of the §10 report: G, the time scale and each kind's mean and frame count.
/// How much of the performer's motion survives (§6), for every summary.
pub(crate) fn motion_line(m: &mocap_retarget::fitness::Metrics) -> String {
    format!(
        "motion kept: path ratio {:.2} (arm path / performer path; 0 = a statue), speed \
         correlation {:.3}",
        m.motion_path_ratio, m.motion_speed_corr
    )
}

/// `feasibility at k = …: G … (feasible); pos … (n frames), …`; a robot without any amax says
/// `acc: not checked (no amax)` instead of counting zero frames.
pub(crate) fn feasibility_line(f: &Feasibility, robot: &Robot) -> String {
    let kinds = [
        ("pos", f.pos),
        ("vel", f.vel),
        ("acc", f.acc),
        ("floor", f.floor),
        ("coll", f.coll),
    ];
    let no_amax: Vec<String> = robot
        .joints
        .iter()
        .filter(|j| j.amax.is_none())
        .map(|j| j.name.clone())
        .collect();
    let parts: Vec<String> = kinds
        .iter()
        .map(|(name, k)| match *name {
            "acc" if no_amax.len() == robot.dof() => "acc: not checked (no amax)".to_string(),
            "acc" if !no_amax.is_empty() => format!(
                "acc {:.3e} ({} frames; not checked for {}: no amax)",
                k.mean,
                k.frames,
                no_amax.join(", ")
            ),
            _ => format!("{name} {:.3e} ({} frames)", k.mean, k.frames),
        })
        .collect();
    format!(
        "feasibility at k = {}: G {:.4e} ({}); {}",
        f.time_scale,
        f.g,
        if f.feasible { "feasible" } else { "infeasible" },
        parts.join(", ")
    )
}

/// The fitness parameters a best.json records (`None` for a weights file without them).
fn recorded_fitness(path: &Path) -> Result<Option<FitnessParams>> {
    let text = mocap_retarget::io::read_capped(path, mocap_retarget::io::MAX_TEXT_BYTES)?;
    let doc: Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    match doc.get("fitness") {
        Some(v) => Ok(Some(serde_json::from_value(v.clone()).with_context(
            || format!("{}: `fitness` is not a fitness description", path.display()),
        )?)),
        None => Ok(None),
    }
}

pub(crate) fn demo(out: &Path, backend_kind: BackendKind, robot: &str, quiet: bool) -> Result<()> {
    let spec = RunSpec {
        motion: demo_motion(out)?,
        load: LoadOptions::default(),
        markers: "full20".into(),
        robot: robot.into(),
        robot_options: Default::default(),
        features: FeatureOptions::default(),
        fitness: FitnessParams {
            kind: FitnessKind::Ejdm,
            ..Default::default()
        },
        feasibility: Default::default(),
        ranking: Default::default(),
        optimizer: OptimizerConfig::Ga(GaConfig::default()),
        backend: backend_kind,
        checkpoint_every: 0,
        mapping: Default::default(),
        init_from: None,
    };
    let options = |dir: PathBuf| OutputOptions {
        out: dir,
        // The demo's folders are the demo's: a second demo replaces them.
        existing: Existing::Replace,
        quiet,
        silent: false,
        playback: true,
        report: true,
    };
    if !quiet {
        eprintln!(
            "demo 1/2, the thesis mapping: HDM05 actor mm (CC BY-SA 3.0, see data/README.md), \
             full20, EJDM, GA P 300, G 50, 3 runs, robot {robot}"
        );
    }
    optimize_spec(&spec, &options(out.to_path_buf()))?;
    // The same motion and fitness, executable on the UR5 (§10): the affine map from the home
    // pose, θ low-passed at 0.1 Nyquist, played at half speed, Deb's feasibility rules, CMA-ES
    // with a small initial step. Measured on the bundled walk (cpu): f 139.0 with G = 0 in about
    // 2 s, against L-BFGS's 146 (penalty schedule and restoration, 7 s) and the thesis GA's
    // unconstrained 193 — CMA-ES ranks by Deb's rules directly, which suits the hard limits.
    let executable = RunSpec {
        features: FeatureOptions {
            angle_filter: Some(0.1),
            bias: true,
            ..Default::default()
        },
        feasibility: mocap_retarget::feasibility::FeasibilityParams {
            time_scale: 2.0,
            ..Default::default()
        },
        ranking: optim::Ranking::Strict,
        optimizer: OptimizerConfig::Cmaes(optim::CmaesConfig {
            sigma0: 0.05,
            evals: 6000,
            runs: 1,
            ..Default::default()
        }),
        ..spec.clone()
    };
    let name = out
        .file_name()
        .map_or_else(|| "demo".into(), |n| n.to_string_lossy().into_owned());
    let second = out.with_file_name(format!("{name}-executable"));
    if !quiet {
        eprintln!(
            "\ndemo 2/2, an executable mapping: the same, with --bias --angle-filter 0.1 \
             --time-scale 2 --feasibility strict, CMA-ES σ0 0.05, 6000 evaluations"
        );
    }
    optimize_spec(&executable, &options(second.clone()))?;
    let exported = demo_export(&second)?;
    let compare = compare_with_thesis(&second, out)?;
    println!(
        "\nthesis mapping in {}, executable mapping in {} (compare their verdicts above)",
        out.display(),
        second.display()
    );
    println!(
        "both arms: {}; both joint-angle sets against the limits: {}",
        compare.display(),
        second.join("compare_thesis.svg").display()
    );
    println!("{exported}");
    Ok(())
}

/// `demo`'s controller file: the executable mapping retimed with `follow` as a ROS 2
/// trajectory at 500 Hz (a UR e-Series rate) beside its results; returns the lines that say
/// how long it lasts against the performer and a uniform slow-down, and how much motion it
/// keeps.
fn demo_export(dir: &Path) -> Result<String> {
    use mocap_retarget::export::{self, Ending, Retime, RetimeOptions};
    let _lock = results::Lock::acquire(dir)?;
    let input = trajectory_input(dir, None)?;
    let (robot, angles, fps) = (&input.robot, &input.traj.angles, input.traj.fps());
    let floor = input.config.as_ref().and_then(|c| c.feasibility.floor);
    let at = |mode| {
        export::retime(
            robot,
            angles,
            fps,
            &RetimeOptions {
                mode,
                rate_hz: 500.0,
                margin: 1.0,
                floor,
                ending: Ending::Exact,
            },
        )
    };
    let follow = at(Retime::Follow)?;
    let uniform = at(Retime::UniformAuto)?;
    let path = dir.join("trajectory_follow_500hz.ros2.yaml");
    let ctx = export::ExportContext::for_robot(robot, export::DEFAULT_LEAD_IN_S);
    let verdict = follow.report.verdict(&robot.name, &[]);
    if follow.report.refusals().is_empty() {
        let text = export::Export {
            ctx: &ctx,
            samples: &follow.samples,
            report: &follow.report,
        }
        .render(export::ExportFormat::Ros2)?;
        write_atomic(&path, text.as_bytes())?;
    }
    let (_, problem) = input
        .config
        .as_ref()
        .context("the demo's results have a config.toml")?
        .problem(None)?;
    let m = problem.metrics(angles);
    Ok(format!(
        "executable mapping for a controller: performer {:.2} s; retime follow {:.2} s (×{:.3}); \
         uniform:auto {:.2} s (K = {:.3}); {}\n{}\n{verdict}{}",
        follow.report.performer_s,
        follow.report.robot_s,
        follow.report.ratio,
        uniform.report.robot_s,
        uniform.report.time_scale.unwrap_or(f64::NAN),
        motion_line(&m),
        follow.report.samples_line(),
        if follow.report.refusals().is_empty() {
            format!(" (ROS 2 JointTrajectory at 500 Hz: {})", path.display())
        } else {
            String::new()
        }
    ))
}
