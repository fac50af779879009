//! Playback of a results folder (or of a bare trajectory.csv): the trajectory retimed as a
//! controller would run it (§14), simulated (§9), judged, and written as `playback.csv` and
//! `playback.json` beside it. The binary parses options, calls [`play_folder`] and prints.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::export::{self, Ending, Retime, RetimeOptions};
use crate::feasibility::{self, FeasibilityParams};
use crate::results::{
    PlaybackCsv, PlaybackFile, PlaybackMetrics, ResultFile, RunConfig, TrajectoryFile, WeightsFile,
};
use crate::robot::Robot;

/// What a command reading a trajectory works on: the folder, the trajectory.csv (read, with
/// as many joints as the robot), the folder's config.toml (if any) and the robot (given, else
/// the recorded one, else ur5).
pub struct TrajectoryInput {
    pub dir: PathBuf,
    pub path: PathBuf,
    pub traj: TrajectoryFile,
    pub config: Option<RunConfig>,
    pub robot: Robot,
}

impl TrajectoryInput {
    /// Resolves a results folder or a trajectory.csv as `playback` and `export-trajectory`
    /// take it; `robot` is a preset or a file (its `assumed` notes are the caller's to show).
    pub fn resolve(input: &Path, robot: Option<&str>) -> Result<TrajectoryInput> {
        let (dir, path) = if input.is_dir() {
            (input.to_path_buf(), TrajectoryFile::path(input))
        } else {
            let parent = input
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
            (parent, input.to_path_buf())
        };
        let config = RunConfig::read_opt(&dir)?;
        let robot = match (robot, &config) {
            (Some(spec), _) => Robot::load(spec)?,
            (None, Some(c)) => c.robot_definition.clone(),
            (None, None) => Robot::load("ur5")?,
        };
        let traj = TrajectoryFile::read_path(&path)?;
        if traj.dof != robot.dof() {
            return Err(Error::Data {
                context: path.display().to_string(),
                what: format!(
                    "{} joint columns, but robot `{}` has {} joints",
                    traj.dof,
                    robot.name,
                    robot.dof()
                ),
            });
        }
        Ok(TrajectoryInput {
            dir,
            path,
            traj,
            config,
            robot,
        })
    }
}

/// Values sampled at robot times (sample-major, `dof` each, performer time `performer_s` per
/// sample, nondecreasing) taken back to the performer's frames t/fps, t = 0 … frames−1, by
/// linear interpolation between the samples on either side of each frame's performer time.
pub fn at_performer_frames(
    performer_s: &[f64],
    values: &[f64],
    dof: usize,
    fps: f64,
    frames: usize,
) -> Vec<f64> {
    let mut out = Vec::with_capacity(frames * dof);
    let n = performer_s.len();
    let mut k = 0;
    for t in 0..frames {
        let s = t as f64 / fps;
        while k + 1 < n && performer_s[k + 1] < s {
            k += 1;
        }
        let k1 = (k + 1).min(n - 1);
        let (s0, s1) = (performer_s[k], performer_s[k1]);
        let w = if s1 > s0 {
            ((s - s0) / (s1 - s0)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        for j in 0..dof {
            let (a, b) = (values[k * dof + j], values[k1 * dof + j]);
            out.push(a + (b - a) * w);
        }
    }
    out
}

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
    pub options: super::PlaybackOptions,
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

/// A trajectory played back: the retimed samples (the targets), the simulation, the frames'
/// §10 report and the verdict.
pub struct Played {
    pub retimed: export::Retimed,
    pub playback: super::Playback,
    pub feasibility: crate::feasibility::Feasibility,
    pub verdict: String,
}

/// Plays θ̂ `angles` (frame-major at `fps`) back on `robot`: the §14 samples at the motion's
/// rate are the targets, the §9 verdict is on them plus the simulation's torque saturation,
/// and the frames' §10 report uses `recorded`'s time scale and floor with every kind counted.
pub fn play(
    robot: &Robot,
    angles: &[f64],
    fps: f64,
    recorded: &FeasibilityParams,
    retime: Retime,
    margin: f64,
    options: &super::PlaybackOptions,
) -> Result<Played> {
    let retimed = export::retime(
        robot,
        angles,
        fps,
        &RetimeOptions {
            mode: retime,
            rate_hz: fps,
            margin,
            floor: recorded.floor,
            ending: Ending::Hold,
        },
    )?;
    let traj = super::Trajectory {
        fps,
        dof: robot.dof(),
        angles: retimed.samples.positions.clone(),
    };
    let playback = super::simulate(robot, &traj, options)?;
    let feasibility = feasibility::feasibility(
        robot,
        angles,
        fps,
        &FeasibilityParams {
            constraints: Default::default(),
            ..*recorded
        },
    );
    let saturated = playback.report.torque.frames_saturated;
    let extra: Vec<(&str, usize)> = if saturated > 0 {
        vec![("torque saturation", saturated)]
    } else {
        vec![]
    };
    let verdict = retimed.report.verdict(&robot.name, &extra);
    Ok(Played {
        retimed,
        playback,
        feasibility,
        verdict,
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
