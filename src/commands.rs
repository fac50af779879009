//! The subcommands. Each validates its whole configuration before starting work.

use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::Serialize;
use serde_json::{json, Value};

use mocap_retarget::backend::{self, BackendKind};
use mocap_retarget::fitness::{FitnessKind, FitnessParams, Problem, VelocityMode};
use mocap_retarget::ga::{self, GaConfig, GenRecord, Observer, RunResult, RunState};
use mocap_retarget::mocap::{
    self, c3d, FeatureOptions, Features, LoadOptions, MarkerSet, Motion, Prepared,
};
use mocap_retarget::playback;
use mocap_retarget::report::{num, sha256_file, write_atomic, write_json};
use mocap_retarget::robot::Robot;

use crate::cli::{
    BenchArgs, Cli, Command, FeatureArgs, FitnessArgs, MotionArgs, OptimizeArgs, OutFormat,
    PlaybackArgs,
};

/// The bundled demo motion (HDM05, CC BY-SA 3.0; see data/README.md), in the source tree and
/// embedded in the binary so an installed `mocap-retarget` has it too.
const DEMO_MOTION: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/HDM_mm_01-02_03_120.c3d");
const DEMO_BYTES: &[u8] = include_bytes!("../data/HDM_mm_01-02_03_120.c3d");

/// A path to the demo motion: the source tree's copy, or the embedded one written to `dir`.
pub(crate) fn demo_motion(dir: &Path) -> Result<PathBuf> {
    let source = PathBuf::from(DEMO_MOTION);
    if source.is_file() {
        return Ok(source);
    }
    let copy = dir.join("HDM_mm_01-02_03_120.c3d");
    if !copy.is_file() {
        write_atomic(&copy, DEMO_BYTES)?;
    }
    Ok(copy)
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Inspect { motion, json } => inspect(&motion, json),
        Command::Export { motion, out, fill } => export(&motion, &out, fill),
        Command::Features {
            motion,
            features,
            robot,
            format,
            out,
        } => features_cmd(&motion, &features, &robot, format, out.as_deref()),
        Command::Optimize(args) => optimize(&args),
        Command::Evaluate {
            motion,
            features,
            fitness,
            weights,
            one_to_one,
            backend,
            json,
        } => evaluate(
            &motion,
            &features,
            &fitness,
            weights.as_deref(),
            one_to_one,
            backend,
            json,
        ),
        Command::Demo {
            out,
            backend,
            quiet,
        } => demo(&out, backend, quiet),
        Command::Synth {
            frames,
            markers,
            fps,
            seed,
            out,
        } => synth(frames, markers, fps, seed, &out),
        Command::Bench(args) => bench(&args),
        Command::Playback(args) => playback(&args),
        Command::Report { dir } => report(&dir).map(|_| ()),
        Command::Devices { json } => devices(json),
        Command::Experiment(cmd) => match cmd.sub {
            Some(crate::cli::ExperimentSub::Merge { dirs, out }) => {
                crate::experiment::merge(&dirs, &out)
            }
            None => crate::experiment::run(&cmd.run),
        },
    }
}

/// Writes text to stdout; a closed pipe (`| head`) ends the output quietly.
fn stdout(text: &str) -> Result<()> {
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}

fn load_prepared(m: &MotionArgs) -> Result<Prepared> {
    Ok(Prepared::load(&m.file, &m.load_options()?)?)
}

fn inspect(m: &MotionArgs, as_json: bool) -> Result<()> {
    let motion = mocap::load(&m.file, &m.load_options()?)?;
    let missing: serde_json::Map<String, Value> = motion
        .labels
        .iter()
        .enumerate()
        .map(|(k, l)| (l.clone(), json!(motion.missing(k))))
        .collect();
    let analog = motion.analog.clone().unwrap_or_default();
    let doc = json!({
        "file": m.file.display().to_string(),
        "format": motion.format.name(),
        "fps": motion.fps,
        "frames": motion.frames,
        "duration_s": motion.duration(),
        "first_frame": motion.first_frame,
        "units": motion.file_units,
        "up": motion.file_up,
        "markers": motion.markers(),
        "labels": motion.labels,
        "missing": missing,
        "analog": {
            "channels": analog.channels,
            "rate": analog.rate,
            "samples_per_frame": analog.samples_per_frame,
            "labels": analog.labels,
        },
        "warnings": motion.warnings,
    });
    if as_json {
        return stdout(&(serde_json::to_string_pretty(&doc)? + "\n"));
    }
    let mut t = String::new();
    writeln!(t, "file:        {}", m.file.display())?;
    writeln!(t, "format:      {}", motion.format.name())?;
    writeln!(t, "rate:        {} Hz", motion.fps)?;
    writeln!(
        t,
        "frames:      {} ({:.2} s), first frame {}",
        motion.frames,
        motion.duration(),
        motion.first_frame
    )?;
    writeln!(t, "units:       {} (converted to m)", motion.file_units)?;
    writeln!(
        t,
        "up axis:     {:?} in the file (data are z-up)",
        motion.file_up
    )?;
    writeln!(
        t,
        "analog:      {} channels at {} Hz ({} samples/frame)",
        analog.channels, analog.rate, analog.samples_per_frame
    )?;
    for w in &motion.warnings {
        writeln!(t, "warning:     {w}")?;
    }
    writeln!(t, "markers:     {}", motion.markers())?;
    for (k, l) in motion.labels.iter().enumerate() {
        writeln!(t, "  {l:<24} missing {:>6}", motion.missing(k))?;
    }
    stdout(&t)
}

fn export(m: &MotionArgs, out: &Path, fill: bool) -> Result<()> {
    let motion = if fill {
        load_prepared(m)?.motion
    } else {
        mocap::load(&m.file, &m.load_options()?)?
    };
    let ext = out
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let text = match ext.as_str() {
        "csv" => export_csv(&motion),
        "trc" => export_trc(&motion, out),
        _ => bail!("{}: output must end in .csv or .trc", out.display()),
    };
    write_atomic(out, text.as_bytes())?;
    eprintln!(
        "wrote {} ({} frames, {} markers)",
        out.display(),
        motion.frames,
        motion.markers()
    );
    Ok(())
}

fn export_csv(m: &Motion) -> String {
    let mut s = String::from("frame,time");
    for l in &m.labels {
        s.push_str(&format!(",{l}_x,{l}_y,{l}_z"));
    }
    s.push('\n');
    for t in 0..m.frames {
        s.push_str(&format!(
            "{},{}",
            m.first_frame + t as i64,
            num(t as f64 / m.fps)
        ));
        for k in 0..m.markers() {
            let p = m.trajectory(k)[t];
            for c in p {
                s.push(',');
                if c.is_finite() {
                    s.push_str(&num(c));
                }
            }
        }
        s.push('\n');
    }
    s
}

fn export_trc(m: &Motion, out: &Path) -> String {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut s = format!("PathFileType\t4\t(X/Y/Z)\t{name}\n");
    s.push_str("DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n");
    s.push_str(&format!(
        "{}\t{}\t{}\t{}\tmm\t{}\t{}\t{}\n",
        m.fps,
        m.fps,
        m.frames,
        m.markers(),
        m.fps,
        m.first_frame,
        m.frames
    ));
    s.push_str("Frame#\tTime");
    for l in &m.labels {
        s.push_str(&format!("\t{l}\t\t"));
    }
    s.push_str("\n\t");
    for k in 1..=m.markers() {
        s.push_str(&format!("\tX{k}\tY{k}\tZ{k}"));
    }
    s.push_str("\n\n");
    for t in 0..m.frames {
        s.push_str(&format!("{}\t{}", t + 1, num(t as f64 / m.fps)));
        for k in 0..m.markers() {
            for c in m.trajectory(k)[t] {
                s.push('\t');
                if c.is_finite() {
                    s.push_str(&format!("{:.5}", c * 1000.0));
                }
            }
        }
        s.push('\n');
    }
    s
}

/// Loads motion, marker set and robot and computes the features.
fn features_of(m: &MotionArgs, f: &FeatureArgs, robot: &Robot) -> Result<(Prepared, Features)> {
    let set = MarkerSet::load(&f.markers)?;
    let prepared = load_prepared(m)?;
    let features = prepared
        .features(&set, &f.options(), robot.reach())
        .with_context(|| format!("{}", m.file.display()))?;
    Ok((prepared, features))
}

fn features_cmd(
    m: &MotionArgs,
    f: &FeatureArgs,
    robot: &str,
    format: OutFormat,
    out: Option<&Path>,
) -> Result<()> {
    let robot = Robot::load(robot)?;
    let (_, feat) = features_of(m, f, &robot)?;
    let n = feat.markers();
    let cols = feat.angle_columns();
    let text = match format {
        OutFormat::Json => {
            let doc = json!({
                "fps": feat.fps,
                "frames": feat.frames,
                "scale": feat.scale,
                "names": feat.names,
                "pairs": feat.pairs.iter().map(|&(m, j)| [m, j]).collect::<Vec<_>>(),
                "q": feat.q.chunks(n).collect::<Vec<_>>(),
                "qd": feat.qd.chunks(n).collect::<Vec<_>>(),
                "theta": feat.theta.chunks(cols).collect::<Vec<_>>(),
            });
            serde_json::to_string(&doc)? + "\n"
        }
        OutFormat::Csv => {
            let mut s = String::from("frame,time");
            for name in &feat.names {
                for kind in ["q", "qd"] {
                    for c in ["x", "y", "z"] {
                        s.push_str(&format!(",{name}_{kind}_{c}"));
                    }
                }
            }
            for c in 0..cols {
                let name = &feat.names[c * n / cols];
                let axis = if cols == n {
                    "z"
                } else {
                    ["x", "y", "z"][c % 3]
                };
                s.push_str(&format!(",{name}_theta_{axis}"));
            }
            s.push('\n');
            for t in 0..feat.frames {
                s.push_str(&format!("{t},{}", num(t as f64 / feat.fps)));
                for j in 0..n {
                    for v in feat.q[t * n + j].iter().chain(&feat.qd[t * n + j]) {
                        s.push_str(&format!(",{}", num(*v)));
                    }
                }
                for v in &feat.theta[t * cols..(t + 1) * cols] {
                    s.push_str(&format!(",{}", num(*v)));
                }
                s.push('\n');
            }
            s
        }
    };
    match out {
        Some(p) => write_atomic(p, text.as_bytes())?,
        None => stdout(&text)?,
    }
    Ok(())
}

/// The resolved problem of an optimize/evaluate call.
pub(crate) struct Setup {
    pub(crate) prepared: Prepared,
    pub(crate) set: MarkerSet,
    pub(crate) problem: Problem,
}

pub(crate) fn setup(m: &MotionArgs, f: &FeatureArgs, fit: &FitnessArgs) -> Result<Setup> {
    let robot = Robot::load(&fit.robot)?;
    let set = MarkerSet::load(&f.markers)?;
    if fit.fitness.needs_pairs() && !set.has_pairs() && set.name != "raw" {
        bail!(
            "fitness `{}` needs a marker set with paired robot joints; `{}` has none (use arm2 … arm8 or add `joint = N` to members)",
            fit.fitness.name(),
            set.name
        );
    }
    let (prepared, features) = features_of(m, f, &robot)?;
    let problem = Problem::new(robot, features, fit.params())?;
    Ok(Setup {
        prepared,
        set,
        problem,
    })
}

/// Progress on stderr: run, generation, best fitness, evaluations per second.
struct Progress {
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

/// `config.toml` of a results folder: every resolved parameter, enough to rebuild the problem.
#[derive(Serialize, serde::Deserialize)]
struct RunConfigFile {
    program: String,
    version: String,
    /// Absolute path of the motion file.
    motion: String,
    motion_sha256: String,
    /// How the motion was read (`--up`, `--fps`, `--asf`, `--units`).
    load: LoadOptions,
    /// The `--markers` argument as given.
    markers: String,
    /// The `--robot` argument as given.
    robot: String,
    backend_requested: String,
    backend: String,
    features: FeatureOptions,
    fitness: FitnessParams,
    ga: GaConfig,
    genes: usize,
    indpb_resolved: f64,
    /// The full marker set and robot definitions, so the folder does not depend on the TOML
    /// files they came from.
    marker_set: MarkerSet,
    robot_definition: Robot,
}

impl RunConfigFile {
    fn read(dir: &Path) -> Result<Option<RunConfigFile>> {
        let path = dir.join("config.toml");
        match std::fs::read_to_string(&path) {
            Ok(text) => Ok(Some(
                toml::from_str(&text).with_context(|| format!("{}", path.display()))?,
            )),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
        }
    }

    /// Rebuilds the optimised problem; `motion` overrides the recorded file, which otherwise
    /// must still have the recorded SHA-256.
    fn problem(&self, motion: Option<&Path>) -> Result<(Prepared, Problem)> {
        let path = motion.map_or_else(|| PathBuf::from(&self.motion), Path::to_path_buf);
        if motion.is_none() && sha256_file(&path)? != self.motion_sha256 {
            bail!(
                "{} changed since the optimisation (SHA-256 differs); pass --motion to use it anyway",
                path.display()
            );
        }
        let prepared = Prepared::load(&path, &self.load)?;
        let robot = self.robot_definition.clone();
        let features = prepared.features(&self.marker_set, &self.features, robot.reach())?;
        let problem = Problem::new(robot, features, self.fitness)?;
        Ok((prepared, problem))
    }
}

/// What `--resume` continues from: finished runs and the run in progress.
#[derive(serde::Deserialize)]
struct Checkpoint {
    fingerprint: String,
    completed: Vec<RunResult>,
    state: Option<RunState>,
}

#[derive(Serialize)]
struct CheckpointRef<'a> {
    fingerprint: &'a str,
    completed: &'a [RunResult],
    state: Option<&'a RunState>,
}

/// Matrix rows of a genome.
fn weights_matrix(w: &[f64], cols: usize) -> Vec<Vec<f64>> {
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
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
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
    let ckpt_path = args.out.join("checkpoint.json");
    if !args.resume {
        // A fresh optimisation: files derived from an earlier result in this folder would
        // describe the wrong W.
        let stale = [
            "checkpoint.json",
            "playback.csv",
            "playback.json",
            "viewer.html",
        ];
        for entry in std::fs::read_dir(&args.out)?.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if stale.contains(&name.as_str()) || name.ends_with(".svg") {
                std::fs::remove_file(entry.path())
                    .with_context(|| format!("removing stale {}", entry.path().display()))?;
            }
        }
    }
    let mut results: Vec<RunResult> = Vec::with_capacity(cfg.runs);
    let mut current: Option<RunState> = None;
    if args.resume && ckpt_path.exists() {
        let text = std::fs::read_to_string(&ckpt_path)
            .with_context(|| format!("reading {}", ckpt_path.display()))?;
        let ck: Checkpoint = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a checkpoint", ckpt_path.display()))?;
        if ck.fingerprint != fingerprint {
            bail!(
                "{}: the checkpoint was written for a different configuration; remove it or use another --out",
                ckpt_path.display()
            );
        }
        results = ck.completed;
        current = ck.state;
    }
    let mut progress = Progress::new(args.quiet, (cfg.runs * (cfg.gens + 1)) as u64);
    if let Some(b) = &progress.bar {
        let done = results.len() * (cfg.gens + 1) + current.as_ref().map_or(0, |c| c.gen);
        b.set_position(done as u64);
    }
    for r in results.len()..cfg.runs {
        let mut state = current
            .take()
            .unwrap_or_else(|| RunState::new(r, cfg.seed.wrapping_add(r as u64), genes));
        while !state.finished(&cfg) {
            state.step(&cfg, eval.as_mut(), &mut progress)?;
            if args.checkpoint_every > 0 && state.gen.is_multiple_of(args.checkpoint_every) {
                let ck = CheckpointRef {
                    fingerprint: &fingerprint,
                    completed: &results,
                    state: Some(&state),
                };
                write_atomic(&ckpt_path, serde_json::to_string(&ck)?.as_bytes())?;
            }
        }
        results.push(state.result());
    }
    if let Some(b) = &progress.bar {
        b.finish_and_clear();
    }
    let wall = started.elapsed().as_secs_f64();
    let summary = ga::summarize(&results);
    write_results(args, &cfg, &s, &backend_desc, &results, &summary, wall)?;
    if !args.quiet {
        print_summary(&args.out, &s, &results, &summary, wall);
    }
    if ckpt_path.exists() {
        std::fs::remove_file(&ckpt_path)
            .with_context(|| format!("removing {}", ckpt_path.display()))?;
    }
    if args.playback {
        playback(&PlaybackArgs {
            input: args.out.clone(),
            motion: None,
            robot: None,
            substeps: 4,
            no_gravity_comp: false,
            json: false,
            out: None,
        })?;
    }
    if !args.no_report {
        let viewer = report(&args.out)?;
        if !args.quiet {
            println!("viewer: {}", viewer.display());
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn write_results(
    args: &OptimizeArgs,
    cfg: &GaConfig,
    s: &Setup,
    backend_desc: &str,
    results: &[RunResult],
    summary: &ga::Summary,
    wall: f64,
) -> Result<()> {
    let out = &args.out;
    let p = &s.problem;
    let cols = p.columns();
    let config = RunConfigFile {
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
    };
    let toml_text = toml::to_string_pretty(&config).context("serialising config.toml")?;
    write_atomic(&out.join("config.toml"), toml_text.as_bytes())?;

    let mut log = String::from("run,gen,nevals,min,max,avg,std\n");
    for r in results {
        for g in &r.logbook {
            log.push_str(&format!(
                "{},{},{},{},{},{},{}\n",
                g.run,
                g.gen,
                g.nevals,
                num(g.min),
                num(g.max),
                num(g.avg),
                num(g.std)
            ));
        }
    }
    write_atomic(&out.join("logbook.csv"), log.as_bytes())?;

    let per_run: Vec<Value> = results
        .iter()
        .map(|r| {
            let ev = p.evaluate(&r.best);
            json!({
                "run": r.run,
                "seed": r.seed,
                "fitness": r.best_fitness,
                "fitness_ref": ev.fitness,
                "mean_D": ev.mean_d, "mean_V": ev.mean_v, "mean_E": ev.mean_e,
                "weights": weights_matrix(&r.best, cols),
                "metrics": ev.metrics,
            })
        })
        .collect();
    let best = &results[summary.best_run];
    let best_doc = json!({
        "program": env!("CARGO_PKG_NAME"),
        "version": env!("CARGO_PKG_VERSION"),
        "seed": cfg.seed,
        "motion": args.motion.file.display().to_string(),
        "marker_set": s.set.name,
        "markers": p.features.names,
        "pairs": p.features.pairs,
        "angles": p.features.angle_mode,
        "robot": p.robot,
        "fitness": p.params,
        "backend": backend_desc,
        "weights": weights_matrix(&best.best, cols),
        "overall": per_run[summary.best_run],
        "runs": per_run,
    });
    write_json(&out.join("best.json"), &best_doc)?;

    let angles = p.joint_angles(&best.best);
    let m_count = p.dof();
    let mut traj = String::from("frame,time");
    for m in 1..=m_count {
        traj.push_str(&format!(",joint{m}"));
    }
    traj.push('\n');
    for t in 0..p.frames() {
        traj.push_str(&format!("{t},{}", num(t as f64 / p.features.fps)));
        for a in &angles[t * m_count..(t + 1) * m_count] {
            traj.push_str(&format!(",{}", num(*a)));
        }
        traj.push('\n');
    }
    write_atomic(&out.join("trajectory.csv"), traj.as_bytes())?;

    let summary_doc = json!({
        "motion": args.motion.file.display().to_string(),
        "marker_set": s.set.name,
        "fitness": p.params.kind.name(),
        "backend": backend_desc,
        "pop": cfg.pop, "gens": cfg.gens, "runs": cfg.runs, "seed": cfg.seed,
        "avg_min": summary.avg_min, "avg_max": summary.avg_max,
        "avg_avg": summary.avg_avg, "avg_std": summary.avg_std,
        "best": summary.best, "best_run": summary.best_run,
        "frames": p.frames(),
        "filled_samples": filled_samples(s)?,
        "wall_s": wall,
        "s_per_generation": wall / (cfg.runs * (cfg.gens + 1)) as f64,
    });
    write_json(&out.join("summary.json"), &summary_doc)?;
    Ok(())
}

/// §1.3's report: gap-filled samples of every label the marker set uses.
fn filled_samples(s: &Setup) -> Result<serde_json::Map<String, Value>> {
    let resolved = s.set.resolve(&s.prepared.motion, &s.prepared.usable())?;
    let mut used: Vec<usize> = resolved.slots.iter().flatten().copied().collect();
    used.sort_unstable();
    used.dedup();
    Ok(used
        .into_iter()
        .map(|k| {
            (
                s.prepared.gaps[k].label.clone(),
                json!(s.prepared.gaps[k].filled),
            )
        })
        .collect())
}

fn print_summary(out: &Path, s: &Setup, results: &[RunResult], summary: &ga::Summary, wall: f64) {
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

fn evaluate(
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

/// The one-to-one mapping: θ̂_m = θ_m (the z angle of marker m with `--angles xyz`).
pub(crate) fn identity_weights(p: &Problem) -> Result<Vec<f64>> {
    let (rows, cols) = (p.dof(), p.columns());
    if p.markers() != rows {
        bail!(
            "one-to-one needs as many virtual markers as robot joints: the set has {}, robot `{}` has {} (use arm6 for a 6-DOF arm)",
            p.markers(),
            p.robot.name,
            rows
        );
    }
    let per = cols / rows;
    let mut w = vec![0.0; rows * cols];
    for i in 0..rows {
        w[i * cols + i * per + per - 1] = 1.0;
    }
    Ok(w)
}

/// A best.json records the problem its W was optimised for; refuse one made for another
/// marker set, angle mode or robot even when the matrix shape happens to fit.
fn check_weights_origin(path: &Path, s: &Setup) -> Result<()> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let doc: Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let p = &s.problem;
    let checks = [
        ("marker_set", json!(s.set.name)),
        ("angles", serde_json::to_value(p.features.angle_mode)?),
        ("robot", serde_json::to_value(&p.robot)?),
    ];
    for (key, want) in checks {
        if let Some(got) = doc.get(key) {
            if *got != want {
                let show = |v: &Value| v.get("name").cloned().unwrap_or_else(|| v.clone());
                bail!(
                    "{}: W was optimised for {key} {} but this evaluation uses {}",
                    path.display(),
                    show(got),
                    show(&want)
                );
            }
        }
    }
    Ok(())
}

/// Reads a `weights` matrix (M × columns) from a best.json or any JSON with that key.
fn read_weights(path: &Path, rows: usize, cols: usize) -> Result<Vec<f64>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let doc: Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let Some(mat) = doc.get("weights").and_then(Value::as_array) else {
        bail!("{}: no top-level `weights` array", path.display());
    };
    if mat.len() != rows {
        bail!(
            "{}: `weights` has {} rows but the robot has {rows} joints (L mismatch: need {rows} × {cols})",
            path.display(),
            mat.len()
        );
    }
    let mut w = Vec::with_capacity(rows * cols);
    for (i, row) in mat.iter().enumerate() {
        let row = row
            .as_array()
            .with_context(|| format!("{}: weights row {i} is not an array", path.display()))?;
        if row.len() != cols {
            bail!(
                "{}: weights row {i} has {} columns but the marker set gives {cols} (L mismatch: need {rows} × {cols})",
                path.display(),
                row.len()
            );
        }
        for (j, v) in row.iter().enumerate() {
            match v.as_f64() {
                Some(x) if x.is_finite() => w.push(x),
                _ => bail!(
                    "{}: weights[{i}][{j}] = {v} is not a finite number",
                    path.display()
                ),
            }
        }
    }
    Ok(w)
}

fn demo(out: &Path, backend_kind: BackendKind, quiet: bool) -> Result<()> {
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
    };
    if !quiet {
        eprintln!("demo: HDM05 actor mm (CC BY-SA 3.0, see data/README.md), full20, EJDM, P 300, G 50, 3 runs");
    }
    optimize(&args)?;
    Ok(())
}

fn synth(frames: usize, markers: usize, fps: f64, seed: u64, out: &Path) -> Result<()> {
    if frames < 8 {
        bail!("--frames {frames}: at least 8 frames are needed");
    }
    if markers == 0 {
        bail!("--markers must be at least 1");
    }
    if !(1.0..=100_000.0).contains(&fps) {
        bail!("--fps {fps} must be between 1 and 100000 Hz");
    }
    let motion = mocap::synth::synthesize(frames, markers, fps, seed);
    write_atomic(out, &c3d::write_c3d(&motion))?;
    eprintln!(
        "wrote {} ({frames} frames, {markers} markers, {fps} Hz)",
        out.display()
    );
    Ok(())
}

fn bench(args: &BenchArgs) -> Result<()> {
    let robot = Robot::preset("ur5").expect("preset");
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
    let features = prepared.features(&set, &FeatureOptions::default(), robot.reach())?;
    let params = FitnessParams {
        kind: args.fitness,
        velocity: args.velocity,
        ..Default::default()
    };
    let problem = Problem::new(robot, features, params)?;
    let (pop, frames) = (args.pop, problem.frames());
    anyhow::ensure!(pop >= 1, "--pop must be at least 1");
    anyhow::ensure!(args.reps >= 1, "--reps must be at least 1");
    let genes = problem.genes();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
    let mut genomes = vec![0.0; pop * genes];
    for g in genomes.chunks_mut(genes) {
        ga::ops::uniform_genome(g, -2.0, 2.0, &mut rng);
    }
    let names: Vec<&str> = args
        .backends
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    anyhow::ensure!(
        !names.is_empty(),
        "--backends is empty (e.g. cpu-ref,cpu,gpu)"
    );
    let mut rows: Vec<Value> = Vec::new();
    let mut medians: Vec<(String, f64)> = Vec::new();
    for name in names {
        let kind = <BackendKind as clap::ValueEnum>::from_str(name, true)
            .map_err(|_| anyhow::anyhow!("unknown backend `{name}` in --backends"))?;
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
        rows.push(json!({
            "backend": chosen.name(),
            "adapter": eval.describe(),
            "pop": pop,
            "frames": frames,
            "markers": problem.markers(),
            "fitness": problem.params.kind.name(),
            "velocity": problem.params.velocity,
            "median_s": median,
            "individual_frames_per_s": (pop * frames) as f64 / median,
            "timed_individuals": sub,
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
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({ "motion": source, "results": rows }))?
        );
        return Ok(());
    }
    println!(
        "bench: {source}, P {pop}, {} markers, {} ({:?} velocity), median of {} reps (cpu-ref: at most 3, on a subset)",
        problem.markers(),
        problem.params.kind.name(),
        problem.params.velocity,
        args.reps
    );
    println!(
        "{:<8} {:>12} {:>16} {:>10} {:>10}  device",
        "backend", "median s", "ind-frames/s", "vs ref", "vs cpu"
    );
    for r in &rows {
        let f = |k: &str| r.get(k).and_then(Value::as_f64);
        println!(
            "{:<8} {:>12.6} {:>16.4e} {:>10} {:>10}  {}",
            r["backend"].as_str().unwrap_or(""),
            f("median_s").unwrap_or(f64::NAN),
            f("individual_frames_per_s").unwrap_or(f64::NAN),
            f("speedup_vs_cpu_ref").map_or("-".into(), |v| format!("{v:.1}x")),
            f("speedup_vs_cpu").map_or("-".into(), |v| format!("{v:.2}x")),
            r["adapter"].as_str().unwrap_or("")
        );
    }
    Ok(())
}

/// Reads a trajectory.csv (`frame,time,joint1..jointM`), naming the line of any bad value.
fn read_trajectory(path: &Path) -> Result<playback::Trajectory> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        bail!("{}: empty file", path.display());
    };
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    if cols.len() < 3 || cols[0] != "frame" || cols[1] != "time" {
        bail!(
            "{}: header must be `frame,time,joint1,…`; found `{header}`",
            path.display()
        );
    }
    for (i, c) in cols[2..].iter().enumerate() {
        if *c != format!("joint{}", i + 1) {
            bail!(
                "{}: column {} is `{c}`, expected `joint{}`",
                path.display(),
                i + 3,
                i + 1
            );
        }
    }
    let dof = cols.len() - 2;
    let mut times = Vec::new();
    let mut angles = Vec::new();
    for (ln, line) in lines {
        let vals: Vec<&str> = line.split(',').map(str::trim).collect();
        if vals.len() != cols.len() {
            bail!(
                "{}:{}: {} values, the header has {} columns (missing column?)",
                path.display(),
                ln + 1,
                vals.len(),
                cols.len()
            );
        }
        let parse = |v: &str, c: usize| -> Result<f64> {
            match v.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(x),
                _ => bail!(
                    "{}:{}: column `{}` is `{v}`, not a finite number",
                    path.display(),
                    ln + 1,
                    cols[c]
                ),
            }
        };
        times.push(parse(vals[1], 1)?);
        for (c, v) in vals.iter().enumerate().skip(2) {
            angles.push(parse(v, c)?);
        }
    }
    if times.len() < 2 {
        bail!("{}: needs at least 2 frames", path.display());
    }
    if let Some(i) = (1..times.len()).find(|&i| times[i] <= times[i - 1]) {
        bail!(
            "{}: time does not increase at data row {} ({} after {})",
            path.display(),
            i + 1,
            times[i],
            times[i - 1]
        );
    }
    let dt = (times[times.len() - 1] - times[0]) / (times.len() - 1) as f64;
    if dt.is_nan() || dt <= 0.0 {
        bail!("{}: the time column does not increase", path.display());
    }
    let fps = (1.0 / dt * 1e6).round() / 1e6;
    Ok(playback::Trajectory { fps, dof, angles })
}

/// §6 metrics of the commanded and the simulated angles of a results folder's best W.
fn playback_metrics(
    c: &RunConfigFile,
    motion: Option<&Path>,
    dir: &Path,
    traj: &playback::Trajectory,
    result: &playback::Playback,
) -> Result<Value> {
    let (prepared, problem) = c.problem(motion)?;
    if problem.frames() != traj.frames() {
        bail!(
            "the trajectory has {} frames, but the motion {} has {}",
            traj.frames(),
            prepared.motion.source.display(),
            problem.frames()
        );
    }
    let best = read_weights(&dir.join("best.json"), problem.dof(), problem.columns())?;
    let commanded = problem.evaluate_angles(&best, &traj.angles);
    let simulated = problem.evaluate_angles(&best, &result.simulated);
    Ok(json!({ "commanded": commanded, "simulated": simulated }))
}

fn playback(args: &PlaybackArgs) -> Result<()> {
    let (dir, traj_path) = if args.input.is_dir() {
        (args.input.clone(), args.input.join("trajectory.csv"))
    } else {
        let parent = args
            .input
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
        (parent, args.input.clone())
    };
    let config = RunConfigFile::read(&dir)?;
    let robot = match (&args.robot, &config) {
        (Some(spec), _) => Robot::load(spec)?,
        (None, Some(c)) => c.robot_definition.clone(),
        (None, None) => Robot::preset("ur5").expect("built-in preset"),
    };
    let traj = read_trajectory(&traj_path)?;
    if traj.dof != robot.dof() {
        bail!(
            "{}: {} joint columns, but robot `{}` has {} joints",
            traj_path.display(),
            traj.dof,
            robot.name,
            robot.dof()
        );
    }
    let opts = playback::PlaybackOptions {
        substeps: args.substeps,
        gravity_comp: !args.no_gravity_comp,
        ..Default::default()
    };
    let result = playback::simulate(&robot, &traj, &opts)?;
    // The §6 metrics from the simulated angles, when the problem can be rebuilt; the
    // simulation itself only needs the trajectory, so a missing motion is a warning.
    let metrics = match &config {
        Some(c) => match playback_metrics(c, args.motion.as_deref(), &dir, &traj, &result) {
            Ok(m) => Some(m),
            Err(e) => {
                eprintln!("warning: no §6 metrics in playback.json: {e:#}");
                None
            }
        },
        None => None,
    };
    let out_dir = args.out.clone().unwrap_or(dir);
    let dof = robot.dof();
    let mut csv = String::from("frame,time");
    for kind in ["cmd", "sim", "torque"] {
        for m in 1..=dof {
            csv.push_str(&format!(",joint{m}_{kind}"));
        }
    }
    csv.push('\n');
    for t in 0..traj.frames() {
        csv.push_str(&format!("{t},{}", num(t as f64 / traj.fps)));
        for v in traj.angles[t * dof..(t + 1) * dof]
            .iter()
            .chain(&result.simulated[t * dof..(t + 1) * dof])
            .chain(&result.torque[t * dof..(t + 1) * dof])
        {
            csv.push_str(&format!(",{}", num(*v)));
        }
        csv.push('\n');
    }
    write_atomic(&out_dir.join("playback.csv"), csv.as_bytes())?;
    let mut doc = serde_json::to_value(&result.report)?;
    doc["metrics"] = metrics.clone().unwrap_or(Value::Null);
    write_json(&out_dir.join("playback.json"), &doc)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    let r = &result.report;
    println!(
        "playback: {} frames at {} Hz, {} substeps, real-time factor {:.1}",
        r.frames, r.fps, r.substeps, r.real_time_factor
    );
    println!("{:>6} {:>12} {:>12}", "joint", "rms err rad", "max err rad");
    for m in 0..dof {
        println!(
            "{:>6} {:>12.5} {:>12.5}",
            m + 1,
            r.tracking.rms_rad[m],
            r.tracking.max_rad[m]
        );
    }
    let v = &r.violations;
    let frames = |c: &playback::LimitViolations| c.frames.iter().sum::<usize>();
    println!(
        "limit violations (joint-frames): velocity {} commanded / {} simulated, acceleration {} / {}",
        frames(&v.velocity_commanded),
        frames(&v.velocity_simulated),
        frames(&v.acceleration_commanded),
        frames(&v.acceleration_simulated)
    );
    if let Some(m) = &metrics {
        let g = |k: &str, f: &str| m[k]["metrics"][f].as_f64().unwrap_or(f64::NAN);
        println!(
            "rmse_pos {:.1} mm commanded, {:.1} mm simulated; mse_qom {:.4} / {:.4} rad²",
            g("commanded", "rmse_pos_mm"),
            g("simulated", "rmse_pos_mm"),
            g("commanded", "mse_qom_rad2"),
            g("simulated", "mse_qom_rad2")
        );
    }
    println!("self-collision frames: {}", r.self_collision.frames);
    println!("wrote {}/playback.csv and playback.json", out_dir.display());
    Ok(())
}

/// Reads a logbook.csv written by `optimize`.
pub(crate) fn read_logbook(path: &Path) -> Result<Vec<GenRecord>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    for (ln, line) in text.lines().enumerate().skip(1) {
        let v: Vec<&str> = line.split(',').collect();
        if v.len() != 7 {
            bail!("{}:{}: expected 7 columns", path.display(), ln + 1);
        }
        let f = |s: &str| -> Result<f64> {
            match s {
                "inf" => Ok(f64::INFINITY),
                "-inf" => Ok(f64::NEG_INFINITY),
                "nan" => Ok(f64::NAN),
                _ => s.parse().with_context(|| {
                    format!("{}:{}: `{s}` is not a number", path.display(), ln + 1)
                }),
            }
        };
        let u = |s: &str| -> Result<usize> {
            s.parse()
                .with_context(|| format!("{}:{}: `{s}` is not a count", path.display(), ln + 1))
        };
        out.push(GenRecord {
            run: u(v[0])?,
            gen: u(v[1])?,
            nevals: u(v[2])?,
            min: f(v[3])?,
            max: f(v[4])?,
            avg: f(v[5])?,
            std: f(v[6])?,
        });
    }
    Ok(out)
}

/// The simulated angles of a playback.csv (`joint{m}_sim` columns), `[t * M + m]`.
fn read_simulated(path: &Path, dof: usize) -> Result<Vec<f64>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let cols: Vec<usize> = (1..=dof)
        .map(|m| {
            header
                .iter()
                .position(|h| *h == format!("joint{m}_sim"))
                .with_context(|| format!("{}: no column joint{m}_sim", path.display()))
        })
        .collect::<Result<_>>()?;
    let mut out = Vec::new();
    for (ln, line) in lines.enumerate() {
        let v: Vec<&str> = line.split(',').collect();
        for &c in &cols {
            let x: f64 = v.get(c).and_then(|s| s.parse().ok()).with_context(|| {
                format!(
                    "{}:{}: bad value in column {}",
                    path.display(),
                    ln + 2,
                    c + 1
                )
            })?;
            out.push(x);
        }
    }
    Ok(out)
}

/// Writes every plot and viewer.html into a results folder; returns the viewer's path.
fn report(dir: &Path) -> Result<PathBuf> {
    use mocap_retarget::report::{plots, viewer};
    let c = RunConfigFile::read(dir)?
        .with_context(|| format!("{}: not a results folder (no config.toml)", dir.display()))?;
    let (prepared, problem) = c.problem(None)?;
    let set = &c.marker_set;
    let (dof, fps) = (problem.dof(), problem.features.fps);
    let w = read_weights(&dir.join("best.json"), dof, problem.columns())?;
    let logbook = read_logbook(&dir.join("logbook.csv"))?;
    let label = format!("{} {}", set.name, c.fitness.kind.name());
    let title = format!("{} — {}", prepared.motion.name(), label);
    plots::convergence_svg(
        &dir.join("convergence.svg"),
        &format!("Convergence: {title}"),
        &[(label.clone(), logbook.clone())],
    )?;
    let finals: Vec<f64> = (0..c.ga.runs)
        .filter_map(|r| {
            logbook
                .iter()
                .filter(|g| g.run == r)
                .map(|g| g.min)
                .reduce(f64::min)
        })
        .collect();
    plots::box_svg(
        &dir.join("final_best.svg"),
        &format!("Best fitness per run: {title}"),
        &[(label, finals)],
    )?;
    let commanded = problem.joint_angles(&w);
    let simulated = match dir.join("playback.csv") {
        p if p.is_file() => Some(read_simulated(&p, dof)?),
        _ => None,
    };
    let limits: Vec<(f64, f64)> = problem.robot.joints.iter().map(|j| (j.lo, j.hi)).collect();
    plots::joint_angles_svg(
        &dir.join("joint_angles.svg"),
        &format!("Joint angles: {title}"),
        fps,
        dof,
        &commanded,
        simulated.as_deref(),
        &limits,
    )?;
    plots::kinetic_energy_svg(
        &dir.join("kinetic_energy.svg"),
        &format!("Kinetic energy of the motion ({} markers)", set.name),
        fps,
        &problem.features.kinetic_energy(),
    )?;
    plots::terms_svg(
        &dir.join("terms.svg"),
        &format!("Fitness terms of the best W: {title}"),
        fps,
        &problem.frame_terms(&w),
    )?;
    let viewer_path = dir.join("viewer.html");
    viewer::write_viewer(
        &viewer_path,
        &viewer::ViewerData {
            title,
            fps,
            frames: problem.frames(),
            marker_names: problem.features.names.clone(),
            marker_parents: problem.features.parents.clone(),
            markers: problem.features.q.clone(),
            robot_joints: dof,
            robot: problem.positions(&commanded),
            robot_simulated: simulated.as_ref().map(|s| problem.positions(s)),
        },
    )?;
    Ok(viewer_path)
}

fn devices(as_json: bool) -> Result<()> {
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
