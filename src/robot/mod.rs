//! Robot description (standard DH rows, joint limits, link inertia) and forward kinematics (§6).
//!
//! A robot is any serial chain of revolute joints; nothing here assumes six of them.

use std::f64::consts::{FRAC_PI_2, PI};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// One revolute joint in standard Denavit–Hartenberg form, plus its limits and the inertia
/// of the link it moves. Lengths in metres, angles in radians.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Joint {
    /// Offset along the previous z axis, m.
    pub d: f64,
    /// Length along the new x axis, m.
    pub a: f64,
    /// Twist about the new x axis, rad.
    pub alpha: f64,
    /// Constant added to the joint variable, rad.
    #[serde(default)]
    pub offset: f64,
    /// Lower joint limit, rad (EJDM-JL and the limit report).
    pub lo: f64,
    /// Upper joint limit, rad.
    pub hi: f64,
    /// Mass of the link this joint drives, kg (playback).
    #[serde(default = "default_mass")]
    pub mass: f64,
    /// Centre of mass of that link in its own DH frame, m (playback).
    #[serde(default)]
    pub com: [f64; 3],
}

fn default_mass() -> f64 {
    1.0
}

/// A serial revolute arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robot {
    pub name: String,
    /// Joint velocity limit used for playback checks, rad/s (§9: 3.2π).
    #[serde(default = "default_vel_limit")]
    pub velocity_limit: f64,
    /// Joint acceleration limit used for playback checks, rad/s² (§9: 15).
    #[serde(default = "default_acc_limit")]
    pub acceleration_limit: f64,
    /// The joints from base to tool.
    #[serde(rename = "joint")]
    pub joints: Vec<Joint>,
}

fn default_vel_limit() -> f64 {
    3.2 * PI
}
fn default_acc_limit() -> f64 {
    15.0
}

/// Published UR5 link masses (kg) and centres of mass in the DH link frames (m).
const UR5_INERTIA: [(f64, [f64; 3]); 6] = [
    (3.7, [0.0, -0.02561, 0.00193]),
    (8.393, [0.2125, 0.0, 0.11336]),
    (2.275, [0.15, 0.0, 0.0265]),
    (1.219, [0.0, -0.0018, 0.01634]),
    (1.219, [0.0, 0.0018, 0.01634]),
    (0.1879, [0.0, 0.0, -0.001159]),
];

/// The thesis' UR5 joint limits, degrees, symmetric (±).
const UR5_LIMITS_DEG: [f64; 6] = [45.0, 75.0, 45.0, 75.0, 15.0, 35.0];

/// The longest link length (|d|, |a|) a robot may have, m.
pub const MAX_LINK_M: f64 = 100.0;

/// Names of the built-in robots.
pub const PRESETS: &[&str] = &["ur5", "ur5-thesis"];

impl Robot {
    /// A built-in robot by name (`ur5`, `ur5-thesis`).
    pub fn preset(name: &str) -> Option<Robot> {
        let (d, a, alpha): ([f64; 6], [f64; 6], [f64; 6]) = match name {
            "ur5" => (
                [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823],
                [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0],
                [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0],
            ),
            "ur5-thesis" => (
                [0.089, 0.0, 0.0, 0.10915, 0.09456, 0.0823],
                [0.0, 0.425, 0.39225, 0.0, 0.0, 0.0],
                [0.0, FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2],
            ),
            _ => return None,
        };
        let joints = (0..6)
            .map(|i| {
                let lim = UR5_LIMITS_DEG[i].to_radians();
                Joint {
                    d: d[i],
                    a: a[i],
                    alpha: alpha[i],
                    offset: 0.0,
                    lo: -lim,
                    hi: lim,
                    mass: UR5_INERTIA[i].0,
                    com: UR5_INERTIA[i].1,
                }
            })
            .collect();
        Some(Robot {
            name: name.to_string(),
            velocity_limit: default_vel_limit(),
            acceleration_limit: default_acc_limit(),
            joints,
        })
    }

    /// A preset name or a path to a TOML robot file.
    pub fn load(spec: &str) -> Result<Robot> {
        if let Some(r) = Robot::preset(spec) {
            return Ok(r);
        }
        let path = Path::new(spec);
        if !path.exists() {
            return Err(Error::param(
                "robot",
                spec,
                format!(
                    "neither a preset ({}) nor an existing TOML file",
                    PRESETS.join(", ")
                ),
            ));
        }
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let robot: Robot = toml::from_str(&text).map_err(|e| Error::Parse {
            path: path.to_path_buf(),
            what: e.to_string(),
        })?;
        robot.validate()?;
        Ok(robot)
    }

    /// Checks that every number is finite and every limit interval is non-empty.
    pub fn validate(&self) -> Result<()> {
        let err = |what: String| Error::Robot {
            robot: self.name.clone(),
            what,
        };
        if self.joints.is_empty() {
            return Err(err("has no joints".into()));
        }
        for (i, j) in self.joints.iter().enumerate() {
            let vals = [j.d, j.a, j.alpha, j.offset, j.lo, j.hi, j.mass];
            if vals.iter().chain(j.com.iter()).any(|v| !v.is_finite()) {
                return Err(err(format!("joint {} has a non-finite value", i + 1)));
            }
            // Physical sanity: no arm has a 100 m link; beyond it f32 kernels lose all meaning
            // long before they overflow (a 1e308 link made every fitness +∞).
            for (name, v) in [("d", j.d), ("a", j.a)] {
                if v.abs() > MAX_LINK_M {
                    return Err(err(format!(
                        "joint {}: {name} = {v} m is longer than {MAX_LINK_M} m",
                        i + 1
                    )));
                }
            }
            if j.lo >= j.hi {
                return Err(err(format!(
                    "joint {}: lower limit {} is not below upper limit {}",
                    i + 1,
                    j.lo,
                    j.hi
                )));
            }
            if j.mass <= 0.0 {
                return Err(err(format!("joint {}: mass {} must be > 0", i + 1, j.mass)));
            }
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !(positive(self.velocity_limit) && positive(self.acceleration_limit)) {
            return Err(err(
                "velocity and acceleration limits must be finite and > 0".into(),
            ));
        }
        Ok(())
    }

    /// Degrees of freedom `M`.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Reach used by `--scale auto` (§3): Σ |a_i| + |d_i| over joints, excluding d_1.
    pub fn reach(&self) -> f64 {
        self.joints
            .iter()
            .enumerate()
            .map(|(i, j)| j.a.abs() + if i == 0 { 0.0 } else { j.d.abs() })
            .sum()
    }

    /// Forward kinematics: the DH frames T_1..T_M for joint angles `theta` (rad).
    /// Each frame is a row-major 3×4 matrix [R | p].
    pub fn frames(&self, theta: &[f64]) -> Vec<[[f64; 4]; 3]> {
        let mut t = [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ];
        let mut out = Vec::with_capacity(self.dof());
        for (j, &q) in self.joints.iter().zip(theta) {
            t = compose(&t, &dh_matrix(j, q));
            out.push(t);
        }
        out
    }

    /// Forward kinematics: joint positions p_1..p_M (translation of T_m), metres, base frame.
    pub fn joint_positions(&self, theta: &[f64], out: &mut [[f64; 3]]) {
        for (o, f) in out.iter_mut().zip(self.frames(theta)) {
            *o = [f[0][3], f[1][3], f[2][3]];
        }
    }
}

/// A_i = Rot_z(θ + offset) · Trans_z(d) · Trans_x(a) · Rot_x(α), as a 3×4 matrix.
pub fn dh_matrix(j: &Joint, q: f64) -> [[f64; 4]; 3] {
    let (st, ct) = (q + j.offset).sin_cos();
    let (sa, ca) = j.alpha.sin_cos();
    [
        [ct, -st * ca, st * sa, j.a * ct],
        [st, ct * ca, -ct * sa, j.a * st],
        [0.0, sa, ca, j.d],
    ]
}

/// Product of two rigid transforms stored as 3×4 matrices.
pub fn compose(a: &[[f64; 4]; 3], b: &[[f64; 4]; 3]) -> [[f64; 4]; 3] {
    let mut r = [[0.0; 4]; 3];
    for i in 0..3 {
        for k in 0..4 {
            let mut s = if k == 3 { a[i][3] } else { 0.0 };
            for m in 0..3 {
                s += a[i][m] * b[m][k];
            }
            r[i][k] = s;
        }
    }
    r
}
