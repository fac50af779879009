//! The subcommands. Each validates its whole configuration before starting work.

use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde_json::{json, Value};

use mocap_retarget::backend::{self, BackendKind};
use mocap_retarget::choice::Choice;
use mocap_retarget::feasibility::{self, Feasibility};
use mocap_retarget::fitness::{FitnessKind, FitnessParams, Problem};
use mocap_retarget::io::{check_memory, check_range, num, write_atomic, write_json};
use mocap_retarget::mocap::{
    self, c3d, FeatureOptions, Features, LoadOptions, MarkerSet, Motion, Prepared,
};
use mocap_retarget::optim::{self, GaConfig, GenRecord, Observer, OptimizerConfig};
use mocap_retarget::playback;
use mocap_retarget::results::{self, Existing, ResultsDir, RunConfig, TrajectoryFile};
use mocap_retarget::robot::Robot;
use mocap_retarget::run::{self, RunSpec, Setup};

use crate::cli::{
    BenchArgs, Cli, Command, ExperimentArgs, ExportTrajectoryArgs, FeatureArgs, FitnessArgs,
    MotionArgs, OptimizeArgs, OutFormat, PlaybackArgs, RetargetArgs, RetimeArgs,
};

mod bench;
mod compare;
mod experiment;
mod motion;
mod optimize;
mod report;
mod simulate;
mod trajectory;

use bench::*;
use compare::*;
use experiment::*;
use motion::*;
use optimize::*;
use report::*;
use simulate::*;
use trajectory::*;

pub(crate) use optimize::optimize;

/// The bundled demo motion (HDM05, CC BY-SA 3.0; see data/README.md), in the source tree and
/// embedded in the binary so an installed `mocap-retarget` has it too.
const DEMO_MOTION: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/HDM_mm_01-02_03_120.c3d");
const DEMO_BYTES: &[u8] = include_bytes!("../../data/HDM_mm_01-02_03_120.c3d");

/// A path to the demo motion: the source tree's copy, or the embedded one written beside the
/// results folder `dir` (not into it: publishing replaces the folder).
pub(crate) fn demo_motion(dir: &Path) -> Result<PathBuf> {
    let source = PathBuf::from(DEMO_MOTION);
    if source.is_file() {
        return Ok(source);
    }
    let copy = dir.with_file_name("HDM_mm_01-02_03_120.c3d");
    if !copy.is_file() {
        write_atomic(&copy, DEMO_BYTES)?;
    }
    Ok(copy)
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Inspect { motion, json } => inspect(&motion, json),
        Command::Export {
            motion,
            out,
            fill,
            format,
        } => export(&motion, &out, fill, format.as_deref()),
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
            robot,
            quiet,
        } => demo(&out, backend, &robot, quiet),
        Command::Synth {
            frames,
            markers,
            fps,
            seed,
            out,
        } => synth(frames, markers, fps, seed, &out),
        Command::Bench(args) => bench(&args),
        Command::Compare(args) => compare(&args),
        Command::Retarget(args) => retarget(&args),
        Command::ExportTrajectory(args) => export_trajectory(&args),
        Command::Playback(args) => {
            // Playback adds files to a results folder: no other writer may swap it meanwhile.
            let folder = args
                .out
                .clone()
                .or_else(|| args.input.is_dir().then(|| args.input.clone()));
            let _lock = folder.map(|d| results::Lock::acquire(&d)).transpose()?;
            playback(&args).map(|_| ())
        }
        Command::Report { dir, retime } => {
            let retime = retime
                .as_deref()
                .map(mocap_retarget::export::Retime::parse)
                .transpose()?;
            let _lock = results::Lock::acquire(&dir)?;
            report_with(&dir, retime).map(|_| ())
        }
        Command::Devices { json } => devices(json),
        Command::Markers {
            sub: crate::cli::MarkersSub::Show { set, toml },
        } => markers_show(&set, toml),
        Command::Experiment(cmd) => match cmd.sub {
            Some(crate::cli::ExperimentSub::Merge {
                dirs,
                out,
                allow_partial,
            }) => merge(&dirs, &out, allow_partial),
            None => experiment(&cmd.run),
        },
    }
}

/// Writes text to stdout; a closed pipe (`| head`) ends the output quietly.
pub(crate) fn stdout(text: &str) -> Result<()> {
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}

/// Prints what a reader noticed and assumed ("guessed cm", "assuming 120 Hz") on stderr, in
/// every command that reads a motion, not only `inspect`.
pub(crate) fn warn_reader(motion: &Motion) {
    for w in &motion.warnings {
        eprintln!("warning: {}: {w}", motion.name());
    }
}

/// Prints what loading a robot file assumed for the fields it lacks (older files).
pub(crate) fn warn_robot(robot: &mocap_retarget::robot::Robot) {
    for w in &robot.assumed {
        eprintln!("warning: {w}");
    }
}

pub(crate) fn load_prepared(m: &MotionArgs) -> Result<Prepared> {
    let prepared = Prepared::load(&m.file, &m.load_options()?)?;
    warn_reader(&prepared.motion);
    Ok(prepared)
}

/// Loads motion, marker set and robot and computes the features.
pub(crate) fn features_of(
    m: &MotionArgs,
    f: &FeatureArgs,
    robot: &Robot,
) -> Result<(Prepared, Features)> {
    let set = MarkerSet::load(&f.markers)?.paired_for(robot.dof());
    let prepared = load_prepared(m)?;
    let features = prepared
        .features(&set, &f.options(), robot.reach())
        .with_context(|| format!("{}", m.file.display()))?;
    Ok((prepared, features))
}

/// A best.json records the problem its W was optimised for; refuse one made for another
/// marker set, angle mode or robot even when the matrix shape happens to fit.
pub(crate) fn check_weights_origin(path: &Path, s: &Setup) -> Result<()> {
    let text = mocap_retarget::io::read_capped(path, mocap_retarget::io::MAX_TEXT_BYTES)?;
    let doc: Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let p = &s.problem;
    let checks = [
        ("marker_set", json!(s.set.name)),
        ("angles", serde_json::to_value(p.features.angle_mode)?),
    ];
    for (key, want) in checks {
        if let Some(got) = doc.get(key) {
            if *got != want {
                bail!(
                    "{}: W was optimised for {key} {got} but this evaluation uses {want}",
                    path.display(),
                );
            }
        }
    }
    // The robot: only its kinematic chain matters to W (limits, capsules and masses may be
    // refined later without invalidating it).
    if let Some(got) = doc.get("robot") {
        let recorded: Robot = serde_json::from_value(got.clone())
            .with_context(|| format!("{}: `robot` is not a robot description", path.display()))?;
        recorded
            .validate()
            .with_context(|| format!("{}: `robot`", path.display()))?;
        if recorded.kinematics() != p.robot.kinematics() {
            bail!(
                "{}: W was optimised for robot `{}` ({} joints), whose kinematic chain \
                 differs from this evaluation's robot `{}` ({} joints)",
                path.display(),
                recorded.name,
                recorded.dof(),
                p.robot.name,
                p.robot.dof()
            );
        }
    }
    Ok(())
}

/// The largest |W_ij| a weights file may hold.
const MAX_WEIGHT: f64 = 1e6;

/// Reads a `weights` matrix (M × columns) from a best.json or any JSON with that key.
pub(crate) fn read_weights(path: &Path, rows: usize, cols: usize) -> Result<Vec<f64>> {
    let text = mocap_retarget::io::read_capped(path, mocap_retarget::io::MAX_TEXT_BYTES)?;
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
                Some(x) if x.is_finite() && x.abs() <= MAX_WEIGHT => w.push(x),
                Some(x) if x.is_finite() => bail!(
                    "{}: weights[{i}][{j}] = {x} is larger than {MAX_WEIGHT:e} in magnitude (no \
                     mapping needs it; joint angles would be meaningless)",
                    path.display()
                ),
                _ => bail!(
                    "{}: weights[{i}][{j}] = {v} is not a finite number",
                    path.display()
                ),
            }
        }
    }
    Ok(w)
}
