//! The subcommands. Each validates its whole configuration before starting work.

use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};

use mocap_retarget::backend::{self, BackendKind};
use mocap_retarget::choice::Choice;
use mocap_retarget::feasibility;
use mocap_retarget::io::{check_memory, check_range, write_atomic};
use mocap_retarget::mocap::{self, c3d, Features, MarkerSet, Motion, Prepared};
use mocap_retarget::optim::{GaConfig, GenRecord, Observer, OptimizerConfig, RunPlan};
use mocap_retarget::playback;
use mocap_retarget::report::folder::report_folder;
use mocap_retarget::results::{self, Existing, ResultsDir};
use mocap_retarget::robot::Robot;
use mocap_retarget::run::{self, RunSpec};

use crate::cli::{
    BenchArgs, Cli, Command, DemoArgs, EvaluateArgs, ExperimentArgs, ExportArgs,
    ExportTrajectoryArgs, FakeQtmArgs, FakeRtdeArgs, FeatureArgs, FeaturesArgs, InspectArgs,
    LiveArgs, MotionArgs, OptimizeArgs, OutFormat, PlaybackArgs, ReportArgs, RetargetArgs,
    RetimeArgs, SynthArgs,
};

mod bench;
mod compare;
mod experiment;
mod live;
mod motion;
mod optimize;
mod simulate;
mod trajectory;

use bench::*;
use compare::*;
use experiment::*;
use live::*;
use motion::*;
use optimize::*;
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
        Command::Inspect(a) => inspect(&a),
        Command::Export(a) => export(&a),
        Command::Features(a) => features_cmd(&a),
        Command::Optimize(args) => optimize(&args),
        Command::Evaluate(a) => evaluate(&a),
        Command::Demo(a) => demo(&a),
        Command::Synth(a) => synth(&a),
        Command::Bench(args) => bench(&args),
        Command::Live(a) => live_cmd(&a),
        Command::FakeQtm(a) => fake_qtm(&a),
        Command::FakeRtde(a) => fake_rtde(&a),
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
        Command::Report(ReportArgs { dir, retime }) => {
            let retime = retime
                .as_deref()
                .map(mocap_retarget::export::Retime::parse)
                .transpose()?;
            let _lock = results::Lock::acquire(&dir)?;
            report_folder(&dir, retime).map(|_| ())?;
            Ok(())
        }
        Command::Devices(a) => devices(a.json),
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

/// `--force`: replace an existing output folder, else refuse it.
pub(crate) fn existing(force: bool) -> Existing {
    if force {
        Existing::Replace
    } else {
        Existing::Refuse
    }
}
