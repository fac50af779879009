//! A trajectory played back as a controller would run it: the §14 samples at the motion's
//! rate are the targets of the §9 simulation, and the verdict covers both.

use super::{simulate, Playback, PlaybackOptions, Trajectory};
use crate::error::Result;
use crate::export::{self, Ending, Retime, RetimeOptions};
use crate::feasibility::{self, Feasibility, FeasibilityParams};
use crate::robot::Robot;

/// A trajectory played back: the retimed samples (the targets), the simulation, the frames'
/// §10 report and the verdict.
pub struct Played {
    pub retimed: export::Retimed,
    pub playback: Playback,
    pub feasibility: Feasibility,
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
    options: &PlaybackOptions,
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
    let traj = Trajectory {
        fps,
        dof: robot.dof(),
        angles: retimed.samples.positions.clone(),
    };
    let playback = simulate(robot, &traj, options)?;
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

/// The §11 verdict's torque part for samples a controller will receive: `samples` simulated
/// (§9, default settings) at their own rate, and the number of samples whose torque saturated;
/// `Err` with the reason when `robot` cannot be simulated (a URDF link without inertia), which
/// the verdict then says instead of a count.
pub fn torque_saturation(
    robot: &Robot,
    samples: &export::Samples,
) -> std::result::Result<usize, String> {
    let traj = Trajectory {
        fps: samples.rate_hz,
        dof: samples.dof,
        angles: samples.positions.clone(),
    };
    simulate(robot, &traj, &PlaybackOptions::default())
        .map(|p| p.report.torque.frames_saturated)
        .map_err(|e| e.to_string())
}
