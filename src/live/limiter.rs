//! The online limiter of §17: between the mapped θ̂ and the command, every control cycle.
//!
//! Each cycle a jerk-limited state-to-state trajectory (Ruckig's tracking interface, the
//! `rsruckig` crate) is planned from the arm's commanded state (position, velocity,
//! acceleration) toward the target, within vmax, amax and jmax (each × `margin`) and the
//! position limits, for at least one cycle, and sampled one cycle ahead. The commands are
//! therefore samples of one continuous trajectory whose jerk never exceeds jmax: their finite
//! differences (the §14 checks) are averages of its velocity, acceleration and jerk and stay
//! within the limits. A target whose pose meets the floor or another link (§10) is not
//! followed; nor is a cycle after which braking at once would reach such a pose: the arm
//! brakes along a path checked one cycle earlier, holds, and the event is counted.

use rsruckig::prelude::*;

use crate::error::{Error, Result};
use crate::feasibility::PoseCheck;
use crate::robot::Robot;

/// How many points of each candidate's braking path are checked for floor and self-collision
/// (evenly in time, its end included).
pub const BRAKE_CHECKS: usize = 4;

/// The fraction of every limit the planner leaves unused, against rounding.
pub const INSET: f64 = 1e-6;

/// What one cycle did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// Followed the target.
    Follow,
    /// No target (none given, or one refused): decelerating toward rest, or at rest.
    Hold,
    /// The target's pose meets the floor or another link: not followed.
    Refused,
    /// Following would have left no collision-free way to stop: braking instead.
    Brake,
}

impl Step {
    /// The step as the CSV sink and the reports name it.
    pub fn name(self) -> &'static str {
        match self {
            Step::Follow => "follow",
            Step::Hold => "hold",
            Step::Refused => "refused",
            Step::Brake => "brake",
        }
    }
}

/// What the limiter follows: the newest mapped θ̂ and its frame-to-frame velocity, set frame by
/// frame and extrapolated to a control cycle (the live loop and the clock-free path share it).
#[derive(Debug, Clone)]
pub struct Target {
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    /// The source time of the newest frame; none before the first.
    pub time_s: Option<f64>,
}

impl Target {
    pub fn new(dof: usize) -> Target {
        Target {
            position: vec![0.0; dof],
            velocity: vec![0.0; dof],
            time_s: None,
        }
    }

    /// A new frame's θ̂ at source time `t_s`: the velocity is the difference from the last
    /// frame's over max(Δt, `min_dt`) (zero for the first frame).
    pub fn set(&mut self, theta_hat: &[f64], t_s: f64, min_dt: f64) {
        match self.time_s {
            Some(t) => {
                let h = (t_s - t).max(min_dt);
                for ((v, p), x) in self.velocity.iter_mut().zip(&self.position).zip(theta_hat) {
                    *v = (x - p) / h;
                }
            }
            None => self.velocity.iter_mut().for_each(|v| *v = 0.0),
        }
        self.position.copy_from_slice(theta_hat);
        self.time_s = Some(t_s);
    }

    /// The position `ahead` s after the frame, moving at its velocity, into `out`.
    pub fn extrapolate(&self, ahead: f64, out: &mut [f64]) {
        for ((o, p), v) in out.iter_mut().zip(&self.position).zip(&self.velocity) {
            *o = p + v * ahead;
        }
    }
}

/// Counts of what the limiter refused, for the report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Events {
    /// Cycles whose target pose met the floor or another link.
    pub refused: usize,
    /// Cycles that braked because following left no collision-free stop.
    pub braked: usize,
    /// Cycles without a target (the source silent, a frame skipped, a stop asked for).
    pub held: usize,
    /// Cycles in which the planner failed and its last good trajectory was followed.
    pub planner_fallbacks: usize,
}

/// A per-joint jerk-limited tracker with a floor and self-collision guard.
pub struct Limiter {
    dof: usize,
    dt: f64,
    otg: Trackig<0, IgnoreErrorHandler>,
    input: InputParameter<0>,
    output: OutputParameter<0>,
    target: TargetState<0>,
    brake: Ruckig<0, IgnoreErrorHandler>,
    brake_input: InputParameter<0>,
    brake_trajectory: Trajectory<0>,
    pose: PoseCheck,
    probe: DataArrayOrVec<f64, 0>,
    /// A plan has succeeded since the start (or the last reset): the planner has a fallback.
    planned: bool,
    pub events: Events,
}

impl Limiter {
    /// A limiter for `robot` at `rate_hz` commands per second, its vmax, amax and jmax × `margin`
    /// (0 < margin ≤ 1), the floor at `floor`, starting at rest at `start`. Every joint needs
    /// amax and jmax (a robot file or `--robot-extra` gives them).
    pub fn new(
        robot: &Robot,
        rate_hz: f64,
        margin: f64,
        floor: Option<f64>,
        start: &[f64],
    ) -> Result<Limiter> {
        if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 10_000.0) {
            return Err(Error::param("rate", rate_hz, "must be in (0, 10000] Hz"));
        }
        if !(margin.is_finite() && margin > 0.0 && margin <= 1.0) {
            return Err(Error::param("margin", margin, "must be in (0, 1]"));
        }
        let dof = robot.dof();
        if start.len() != dof || start.iter().any(|x| !x.is_finite()) {
            return Err(Error::param(
                "start",
                format!("{start:?}"),
                format!("must be {dof} finite joint positions"),
            ));
        }
        let missing: Vec<&str> = robot
            .joints
            .iter()
            .filter(|j| j.amax.is_none() || j.jmax.is_none())
            .map(|j| j.name.as_str())
            .collect();
        if !missing.is_empty() {
            return Err(Error::Data {
                context: format!("robot `{}`", robot.name),
                what: format!(
                    "the live limiter needs amax and jmax of every joint, and {} lack them; pass \
                     `live --robot FILE` with a robot file that gives them (`amax = …`, `jmax = \
                     …` per joint)",
                    missing.join(", ")
                ),
            });
        }
        let dt = 1.0 / rate_hz;
        // The planner meets its limits to rounding (measured: 1 + 1e-9 of amax and jmax by finite
        // differences); planning within a hair less keeps every sample strictly inside.
        let margin = margin * (1.0 - INSET);
        let mut input = InputParameter::new(Some(dof));
        input.synchronization = Synchronization::None;
        // A plan shorter than a cycle would be sampled at its end, not at dt: the commands
        // would then not be samples of one trajectory. At least one cycle keeps them so.
        input.minimum_duration = Some(dt);
        let mut lo = Vec::with_capacity(dof);
        let mut hi = Vec::with_capacity(dof);
        for (i, j) in robot.joints.iter().enumerate() {
            input.max_velocity[i] = j.vmax * margin;
            input.max_acceleration[i] = j.amax.unwrap_or(f64::INFINITY) * margin;
            input.max_jerk[i] = j.jmax.unwrap_or(f64::INFINITY) * margin;
            input.current_position[i] = start[i].clamp(j.lo, j.hi);
            lo.push(j.lo);
            hi.push(j.hi);
        }
        input.min_position = Some(DataArrayOrVec::Heap(lo));
        input.max_position = Some(DataArrayOrVec::Heap(hi));
        let mut brake_input = InputParameter::new(Some(dof));
        brake_input.control_interface = ControlInterface::Velocity;
        brake_input.synchronization = Synchronization::None;
        for i in 0..dof {
            brake_input.max_velocity[i] = input.max_velocity[i];
            brake_input.max_acceleration[i] = input.max_acceleration[i];
            brake_input.max_jerk[i] = input.max_jerk[i];
        }
        Ok(Limiter {
            dof,
            dt,
            otg: Trackig::new(Some(dof), dt),
            input,
            output: OutputParameter::new(Some(dof)),
            target: TargetState::new(Some(dof)),
            brake: Ruckig::new(Some(dof), dt),
            brake_input,
            brake_trajectory: Trajectory::new(Some(dof)),
            pose: PoseCheck::new(robot, floor),
            probe: DataArrayOrVec::new(Some(dof), 0.0),
            planned: false,
            events: Events::default(),
        })
    }

    /// The cycle, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The commanded position now.
    pub fn position(&self) -> &[f64] {
        &self.input.current_position
    }

    /// The commanded velocity now.
    pub fn velocity(&self) -> &[f64] {
        &self.input.current_velocity
    }

    /// The commanded acceleration now.
    pub fn acceleration(&self) -> &[f64] {
        &self.input.current_acceleration
    }

    /// Whether the arm is at rest (velocity and acceleration below 1e-9).
    pub fn at_rest(&self) -> bool {
        self.input
            .current_velocity
            .iter()
            .chain(self.input.current_acceleration.iter())
            .all(|x| x.abs() < 1e-9)
    }

    /// Starts over at rest at `position` (a sink that reconnected reports where the arm is).
    pub fn reset(&mut self, position: &[f64]) {
        for i in 0..self.dof {
            let lo = self.input.min_position.as_ref().map_or(f64::MIN, |v| v[i]);
            let hi = self.input.max_position.as_ref().map_or(f64::MAX, |v| v[i]);
            self.input.current_position[i] = position[i].clamp(lo, hi);
            self.input.current_velocity[i] = 0.0;
            self.input.current_acceleration[i] = 0.0;
        }
        self.otg.reset();
        self.planned = false;
    }

    /// One cycle toward `target` (position and velocity per joint; `None`: decelerate and hold).
    /// The new commanded state is then [`Limiter::position`] etc.
    pub fn step(&mut self, target: Option<(&[f64], &[f64])>) -> Step {
        let mut kind = match target {
            Some((p, v)) if self.pose.clear(p) => {
                self.input.control_interface = ControlInterface::Position;
                for i in 0..self.dof {
                    self.target.position[i] = p[i];
                    let vmax = self.input.max_velocity[i];
                    self.target.velocity[i] = v[i].clamp(-vmax, vmax);
                    self.target.acceleration[i] = 0.0;
                }
                Step::Follow
            }
            Some(_) => {
                self.events.refused += 1;
                Step::Refused
            }
            None => {
                self.events.held += 1;
                Step::Hold
            }
        };
        if kind != Step::Follow {
            self.set_hold();
        }
        if !self.plan() {
            self.events.planner_fallbacks += 1;
        }
        if kind == Step::Follow && !self.stop_is_clear() {
            // Following leaves no collision-free stop: brake along the stop checked last cycle.
            self.events.braked += 1;
            kind = Step::Brake;
            self.set_hold();
            if !self.plan() {
                self.events.planner_fallbacks += 1;
            }
        }
        // Before any plan succeeded there is no fallback and `output` holds nothing: the arm
        // stays where it is, at rest (where it started).
        if self.planned {
            self.output.pass_to_input(&mut self.input);
        }
        kind
    }

    /// The next cycle decelerates toward rest.
    fn set_hold(&mut self) {
        self.input.control_interface = ControlInterface::Velocity;
        for i in 0..self.dof {
            self.target.velocity[i] = 0.0;
            self.target.acceleration[i] = 0.0;
        }
    }

    /// Plans one cycle into `output`; false when the planner failed (its fallback was used).
    fn plan(&mut self) -> bool {
        let r = self.otg.update(&self.target, &self.input, &mut self.output);
        let ok = matches!(r, Ok(RuckigResult::Working | RuckigResult::Finished));
        self.planned |= ok;
        ok
    }

    /// Whether the candidate in `output` and the poses of braking from it at once clear the
    /// floor and the other links.
    fn stop_is_clear(&mut self) -> bool {
        if !self.pose.clear(&self.output.new_position) {
            return false;
        }
        for i in 0..self.dof {
            self.brake_input.current_position[i] = self.output.new_position[i];
            self.brake_input.current_velocity[i] = self.output.new_velocity[i];
            self.brake_input.current_acceleration[i] = self.output.new_acceleration[i];
            self.brake_input.target_velocity[i] = 0.0;
            self.brake_input.target_acceleration[i] = 0.0;
        }
        let ok = self
            .brake
            .calculate(&self.brake_input, &mut self.brake_trajectory)
            .is_ok_and(|r| r == RuckigResult::Working);
        if !ok {
            return false;
        }
        let duration = self.brake_trajectory.get_duration();
        if duration <= 0.0 {
            return true;
        }
        for k in 1..=BRAKE_CHECKS {
            let t = duration * k as f64 / BRAKE_CHECKS as f64;
            let mut section = None;
            self.brake_trajectory.at_time(
                t,
                &mut Some(&mut self.probe),
                &mut None,
                &mut None,
                &mut None,
                &mut section,
            );
            if !self.pose.clear(&self.probe) {
                return false;
            }
        }
        true
    }
}
