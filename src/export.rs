//! §11 trajectories out: the time scale (`--time-scale K|auto`), resampling at a controller's
//! rate by piecewise-linear interpolation, and the formats a controller takes — CSV, JSON, a
//! ROS 2 `trajectory_msgs/msg/JointTrajectory` as YAML, and a URScript program.
//!
//! A trajectory is θ̂ per motion frame (frame-major, rad) at the motion's fps; the robot
//! executes frame t at time t·K/fps.

use std::fmt::Write as _;

use serde::Serialize;

use crate::choice::choice;
use crate::error::{Error, Result};
use crate::feasibility::{gradient, Feasibility};
use crate::robot::Robot;

/// The formats `export-trajectory` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExportFormat {
    /// `time_s,<joint>_rad…,<joint>_rad_s…`.
    Csv,
    /// Times, positions and velocities with units in the keys.
    Json,
    /// A `trajectory_msgs/msg/JointTrajectory` as YAML.
    Ros2,
    /// A URScript program for a UR controller.
    Urscript,
}

choice!(ExportFormat {
    Csv => "csv",
    Json => "json",
    Ros2 => "ros2",
    Urscript => "urscript",
});

/// Largest export rate, Hz (UR e-Series controllers run at 500).
pub const MAX_RATE_HZ: f64 = 10_000.0;
/// Largest number of exported samples.
pub const MAX_SAMPLES: usize = 10_000_000;

/// The smallest K ≥ 1 at which no joint exceeds its vmax or amax (§11 `auto`): with θ̇ and θ̈
/// taken at K = 1 (numpy.gradient twice at Δ = 1/fps), K = max(1, max |θ̇_i|/vmax_i,
/// sqrt(max |θ̈_i|/amax_i)), because velocities scale by 1/K and accelerations by 1/K². The
/// result is raised by one part in 10⁹ so that rounding cannot leave a violation at exactly the
/// limit.
pub fn auto_time_scale(robot: &Robot, angles: &[f64], fps: f64) -> f64 {
    let dof = robot.dof();
    let vel = gradient(angles, dof, 1.0 / fps);
    let acc = gradient(&vel, dof, 1.0 / fps);
    let mut k: f64 = 1.0;
    for (idx, (v, a)) in vel.iter().zip(&acc).enumerate() {
        let j = &robot.joints[idx % dof];
        k = k.max(v.abs() / j.vmax);
        if let Some(amax) = j.amax {
            k = k.max((a.abs() / amax).sqrt());
        }
    }
    if k > 1.0 {
        k * (1.0 + 1e-9)
    } else {
        1.0
    }
}

/// The §10 checks that make a trajectory unsafe to send: position, floor and self-collision
/// always, velocity and acceleration at the chosen K. Empty when it may be exported.
pub fn refusals(f: &Feasibility) -> Vec<String> {
    f.failing()
        .iter()
        .map(|(what, n)| format!("{what} in {n} frames"))
        .collect()
}

/// A trajectory resampled at a controller's rate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Resampled {
    /// Controller joint names.
    pub joint_names: Vec<String>,
    /// Samples per second.
    pub rate_hz: f64,
    /// The time scale K the motion was slowed by.
    pub time_scale: f64,
    /// Sample times k / rate, s.
    pub time_s: Vec<f64>,
    /// Positions per sample, rad.
    pub positions_rad: Vec<Vec<f64>>,
    /// Velocities per sample (numpy.gradient at the new rate), rad/s.
    pub velocities_rad_s: Vec<Vec<f64>>,
}

/// Resamples θ̂ (frame-major, `dof` per frame, frame t at time t·K/fps) at `rate` Hz:
/// t_k = k / rate for k = 0 … ⌊t_end · rate⌋, by piecewise-linear interpolation in time.
pub fn resample(
    names: &[String],
    angles: &[f64],
    fps: f64,
    time_scale: f64,
    rate: f64,
) -> Result<Resampled> {
    let dof = names.len();
    if dof == 0 || !angles.len().is_multiple_of(dof) || angles.len() < 2 * dof {
        return Err(Error::param(
            "trajectory",
            angles.len(),
            "needs at least two frames of every joint",
        ));
    }
    if !(rate.is_finite() && rate > 0.0 && rate <= MAX_RATE_HZ) {
        return Err(Error::param(
            "rate",
            rate,
            format!("must be in (0, {MAX_RATE_HZ}] Hz (UR: 125 for CB3, 500 for e-Series)"),
        ));
    }
    let frames = angles.len() / dof;
    let step = time_scale / fps;
    let t_end = (frames - 1) as f64 * step;
    let count = (t_end * rate + 1e-9).floor() as usize + 1;
    if count > MAX_SAMPLES {
        return Err(Error::param(
            "rate",
            rate,
            format!("gives {count} samples, more than {MAX_SAMPLES}"),
        ));
    }
    let mut time_s = Vec::with_capacity(count);
    let mut flat = Vec::with_capacity(count * dof);
    for k in 0..count {
        let t = k as f64 / rate;
        let x = (t / step).min((frames - 1) as f64);
        let i = (x.floor() as usize).min(frames - 2);
        let u = x - i as f64;
        for m in 0..dof {
            let (a, b) = (angles[i * dof + m], angles[(i + 1) * dof + m]);
            flat.push(a + (b - a) * u);
        }
        time_s.push(t);
    }
    let vel = gradient(&flat, dof, 1.0 / rate);
    let rows = |v: &[f64]| v.chunks(dof).map(<[f64]>::to_vec).collect::<Vec<_>>();
    Ok(Resampled {
        joint_names: names.to_vec(),
        rate_hz: rate,
        time_scale,
        time_s,
        positions_rad: rows(&flat),
        velocities_rad_s: rows(&vel),
    })
}

impl Resampled {
    /// The file text in `format`.
    pub fn render(&self, format: ExportFormat) -> Result<String> {
        Ok(match format {
            ExportFormat::Csv => self.csv(),
            ExportFormat::Json => {
                serde_json::to_string_pretty(self).map_err(|e| Error::Data {
                    context: "export json".into(),
                    what: e.to_string(),
                })? + "\n"
            }
            ExportFormat::Ros2 => self.ros2(),
            ExportFormat::Urscript => self.urscript(),
        })
    }

    /// `time_s,<joint>_rad…,<joint>_rad_s…`.
    fn csv(&self) -> String {
        let mut s = String::from("time_s");
        for n in &self.joint_names {
            s.push_str(&format!(",{n}_rad"));
        }
        for n in &self.joint_names {
            s.push_str(&format!(",{n}_rad_s"));
        }
        s.push('\n');
        for (k, t) in self.time_s.iter().enumerate() {
            s.push_str(&format!("{t:.6}"));
            for v in self.positions_rad[k]
                .iter()
                .chain(&self.velocities_rad_s[k])
            {
                s.push_str(&format!(",{v:.9}"));
            }
            s.push('\n');
        }
        s
    }

    /// YAML of a `trajectory_msgs/msg/JointTrajectory`: the `trajectory` of a
    /// `control_msgs/action/FollowJointTrajectory` goal.
    fn ros2(&self) -> String {
        let list = |v: &[f64]| {
            let items: Vec<String> = v.iter().map(|x| format!("{x:.9}")).collect();
            format!("[{}]", items.join(", "))
        };
        let mut s = String::new();
        let _ = writeln!(
            s,
            "# trajectory_msgs/msg/JointTrajectory from mocap-retarget: {} samples at {} Hz, \
             time scale {}",
            self.time_s.len(),
            self.rate_hz,
            self.time_scale
        );
        s.push_str("header:\n  stamp: {sec: 0, nanosec: 0}\n  frame_id: ''\n");
        let names: Vec<String> = self.joint_names.iter().map(|n| format!("'{n}'")).collect();
        let _ = writeln!(s, "joint_names: [{}]", names.join(", "));
        s.push_str("points:\n");
        for (k, t) in self.time_s.iter().enumerate() {
            let ns = (t * 1e9).round() as u64;
            let _ = writeln!(s, "  - positions: {}", list(&self.positions_rad[k]));
            let _ = writeln!(s, "    velocities: {}", list(&self.velocities_rad_s[k]));
            let _ = writeln!(
                s,
                "    time_from_start: {{sec: {}, nanosec: {}}}",
                ns / 1_000_000_000,
                ns % 1_000_000_000
            );
        }
        s
    }

    /// A URScript program: `movej` to the first sample, one `servoj` per sample, `stopj`.
    fn urscript(&self) -> String {
        let q = |v: &[f64]| {
            let items: Vec<String> = v.iter().map(|x| format!("{x:.6}")).collect();
            format!("[{}]", items.join(", "))
        };
        let mut s = String::new();
        let _ = writeln!(
            s,
            "# mocap-retarget: {} samples at {} Hz (time scale {}); joints {}",
            self.time_s.len(),
            self.rate_hz,
            self.time_scale,
            self.joint_names.join(", ")
        );
        s.push_str("def mocap_retarget():\n");
        let _ = writeln!(s, "  movej({}, a=1.4, v=1.05)", q(&self.positions_rad[0]));
        let dt = 1.0 / self.rate_hz;
        for p in &self.positions_rad {
            let _ = writeln!(s, "  servoj({}, 0, 0, {dt:.6}, 0.1, 300)", q(p));
        }
        s.push_str("  stopj(2.0)\nend\n");
        s
    }
}
