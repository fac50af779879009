//! Playback of a results folder (or of a bare trajectory.csv): the trajectory retimed as a
//! controller would run it (§14), simulated (§9), judged, and written as `playback.csv` and
//! `playback.json` beside it. The binary parses options, calls [`play_folder`] and prints.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::export::{at_performer_frames, Retime};
use crate::feasibility::FeasibilityParams;
use crate::playback::{play, PlaybackOptions, Played};
use crate::results::{
    PlaybackCsv, PlaybackFile, PlaybackMetrics, ResultFile, RunConfig, TrajectoryInput, WeightsFile,
};
use crate::robot::Robot;

/// How to play a folder back.
#[derive(Debug, Clone)]
pub struct FolderPlayback {
    /// A robot other than the recorded one (a preset or a file).
    pub robot: Option<String>,
    /// The motion, where it moved since the optimisation (for the §6 metrics).
    pub motion: Option<PathBuf>,
    /// Where to write playback.csv and playback.json (default: the folder).
    pub out: Option<PathBuf>,
    /// The §14 time law and the fraction of the limits it may use.
    pub retime: Retime,
    pub margin: f64,
    /// Simulation settings.
    pub options: PlaybackOptions,
}

/// What [`play_folder`] did.
pub struct FolderPlayed {
    /// playback.json as written.
    pub file: PlaybackFile,
    /// The robot played.
    pub robot: Robot,
    /// Where the files went.
    pub out_dir: PathBuf,
    /// Why the §6 metrics are missing, when they are.
    pub metrics_missing: Option<String>,
}

/// The §6 metrics of the commanded and simulated angles of a results folder's best genome.
fn metrics(
    c: &RunConfig,
    motion: Option<&Path>,
    dir: &Path,
    commanded: &[f64],
    simulated: &[f64],
) -> Result<PlaybackMetrics> {
    let (prepared, problem) = c.problem(motion)?;
    let frames = commanded.len() / problem.dof().max(1);
    if problem.frames() != frames {
        return Err(Error::Data {
            context: prepared.motion.source.display().to_string(),
            what: format!(
                "the trajectory has {frames} frames, but the motion has {}",
                problem.frames()
            ),
        });
    }
    let best =
        WeightsFile::read_path(&dir.join(crate::results::Best::FILE))?.for_problem(&problem)?;
    Ok(PlaybackMetrics {
        commanded: problem.evaluate_angles(&best, commanded),
        simulated: problem.evaluate_angles(&best, simulated),
    })
}

/// Plays a results folder (or a trajectory.csv) back and writes playback.csv and
/// playback.json: the §14 samples at the motion's rate are the targets, the §9 verdict is on
/// them plus the simulation's torque saturation, and the frames' §10 report (at the recorded
/// k) is kept beside it.
pub fn play_folder(input: &Path, o: &FolderPlayback) -> Result<FolderPlayed> {
    let TrajectoryInput {
        dir,
        traj: file,
        config,
        robot,
        ..
    } = TrajectoryInput::resolve(input, o.robot.as_deref())?;
    let recorded = config
        .as_ref()
        .map_or_else(FeasibilityParams::default, |c| c.feasibility);
    let (fps, dof) = (file.fps(), file.dof);
    let played = play(
        &robot,
        &file.angles,
        fps,
        &recorded,
        o.retime,
        o.margin,
        &o.options,
    )?;
    let (samples, result) = (&played.retimed.samples, &played.playback);
    // The §6 metrics from the simulated angles at the performer's frames, when the problem
    // can be rebuilt; the simulation itself only needs the trajectory.
    let frames = file.angles.len() / dof;
    let simulated_at_frames =
        at_performer_frames(&samples.performer_s, &result.simulated, dof, fps, frames);
    let (metrics, metrics_missing) = match &config {
        Some(c) => match metrics(
            c,
            o.motion.as_deref(),
            &dir,
            &file.angles,
            &simulated_at_frames,
        ) {
            Ok(m) => (Some(m), None),
            Err(e) => (None, Some(e.to_string())),
        },
        None => (None, None),
    };
    let out_dir = o.out.clone().unwrap_or(dir);
    let Played {
        retimed,
        playback,
        feasibility,
        verdict,
    } = played;
    PlaybackCsv {
        dof,
        time_s: retimed.samples.time_s,
        performer_s: Some(retimed.samples.performer_s),
        commanded: retimed.samples.positions,
        simulated: playback.simulated,
        torque: playback.torque,
    }
    .write(&out_dir)?;
    let file = PlaybackFile {
        report: playback.report,
        metrics,
        feasibility,
        retime: retimed.report,
        verdict,
    };
    file.write(&out_dir)?;
    Ok(FolderPlayed {
        file,
        robot,
        out_dir,
        metrics_missing,
    })
}
