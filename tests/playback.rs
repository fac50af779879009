//! Physics playback (§9): the rapier multibody reproduces the DH forward kinematics, the
//! torque-limited PD motors with gravity compensation hold and track smooth motions, limit
//! violations are reported, playback is bit-for-bit deterministic and bad input is refused.

mod common;

use std::f64::consts::PI;

use common::{assert_close, assert_near, Tolerance};
use mocap_retarget::playback::{
    gravity_torques, multibody_link_positions, simulate, PlaybackOptions, Trajectory,
};
use mocap_retarget::robot::Robot;

/// A 7-DOF arm with non-zero offsets and every link longer than two capsule radii.
const SEVEN_DOF: &str = r#"
name = "seven"

[[joint]]
d = 0.34
a = 0.0
alpha = -1.5707963267948966
offset = 0.3
lo = -2.9
hi = 2.9
mass = 4.0
com = [0.0, 0.03, -0.1]

[[joint]]
d = 0.0
a = 0.12
alpha = 1.5707963267948966
offset = -0.5
lo = -2.0
hi = 2.0
mass = 3.5
com = [-0.06, 0.0, 0.02]

[[joint]]
d = 0.4
a = 0.0
alpha = 1.5707963267948966
lo = -2.9
hi = 2.9
mass = 2.5
com = [0.0, -0.05, -0.12]

[[joint]]
d = 0.0
a = -0.09
alpha = -1.5707963267948966
offset = 1.0
lo = -2.0
hi = 2.0
mass = 2.0
com = [0.04, 0.0, 0.0]

[[joint]]
d = 0.3
a = 0.0
alpha = 0.7
lo = -2.9
hi = 2.9
mass = 1.5
com = [0.0, 0.02, -0.1]

[[joint]]
d = 0.0
a = 0.1
alpha = 1.5707963267948966
offset = 0.2
lo = -2.0
hi = 2.0
mass = 1.0
com = [-0.04, 0.0, 0.0]

[[joint]]
d = 0.12
a = 0.0
alpha = 0.0
lo = -2.9
hi = 2.9
mass = 0.3
com = [0.0, 0.0, -0.03]
"#;

fn seven_dof() -> Robot {
    let r: Robot = toml::from_str(SEVEN_DOF).expect("inline robot parses");
    r.validate().expect("inline robot is valid");
    r
}

fn robots() -> Vec<Robot> {
    vec![
        Robot::preset("ur5").unwrap(),
        Robot::preset("ur5-thesis").unwrap(),
        seven_dof(),
    ]
}

/// Seeded xorshift64* in [0, 1): tests need reproducible angles, not a crate.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A sine of `amp_frac` × each joint's half range (capped at `max_amp` rad) at `hz`, about
/// the middle of the range, sampled at `fps` for `seconds`.
fn sine_trajectory(robot: &Robot, amp: f64, hz: f64, fps: f64, seconds: f64) -> Trajectory {
    let dof = robot.dof();
    let frames = (seconds * fps).round() as usize + 1;
    let mut angles = Vec::with_capacity(frames * dof);
    for t in 0..frames {
        let time = t as f64 / fps;
        for (i, j) in robot.joints.iter().enumerate() {
            let mid = 0.5 * (j.lo + j.hi);
            let a = amp.min(0.8 * 0.5 * (j.hi - j.lo));
            angles.push(mid + a * (2.0 * PI * hz * time + i as f64).sin());
        }
    }
    Trajectory { fps, dof, angles }
}

#[test]
fn multibody_link_positions_match_joint_positions() {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    for robot in robots() {
        let mut worst = 0.0f64;
        for _ in 0..50 {
            let q: Vec<f64> = (0..robot.dof())
                .map(|_| (rng.next() * 2.0 - 1.0) * PI)
                .collect();
            let mut expected = vec![[0.0; 3]; robot.dof()];
            robot.joint_positions(&q, &mut expected);
            let actual = multibody_link_positions(&robot, &q);
            assert_eq!(actual.len(), robot.dof());
            for (m, (a, e)) in actual.iter().zip(&expected).enumerate() {
                let d =
                    ((a[0] - e[0]).powi(2) + (a[1] - e[1]).powi(2) + (a[2] - e[2]).powi(2)).sqrt();
                worst = worst.max(d);
                assert!(
                    d < 1e-4,
                    "{}: joint {} at q = {q:?}: multibody {a:?}, DH {e:?}, |diff| = {d:e} m",
                    robot.name,
                    m + 1
                );
            }
        }
        eprintln!("{}: worst FK difference {worst:e} m", robot.name);
    }
}

#[test]
fn gravity_compensation_holds_a_pose_still() {
    for robot in robots() {
        let dof = robot.dof();
        let q0: Vec<f64> = robot.joints.iter().map(|j| 0.3 * j.hi).collect();
        let traj = Trajectory {
            fps: 100.0,
            dof,
            angles: q0.repeat(201),
        };
        let held = simulate(&robot, &traj, &PlaybackOptions::default()).unwrap();
        let drift = held
            .report
            .tracking
            .max_rad
            .iter()
            .cloned()
            .fold(0.0, f64::max);
        eprintln!("{}: held for 2 s, max drift {drift:e} rad", robot.name);
        assert!(drift < 1e-3, "{}: drift {drift} rad", robot.name);
        // The first frame's torque is the pure gravity torque (zero PD error; the multibody
        // stores angles in f32, hence the tolerance).
        let g: Vec<f64> = gravity_torques(&robot, &q0)
            .iter()
            .map(|g| g.clamp(-150.0, 150.0))
            .collect();
        let what = format!(
            "{}: τ of joint index vs its gravity torque, N·m",
            robot.name
        );
        assert_close(&held.torque[..dof], &g, Tolerance::abs(1e-3), &what);

        let opts = PlaybackOptions {
            gravity_comp: false,
            ..PlaybackOptions::default()
        };
        let sagged = simulate(&robot, &traj, &opts).unwrap();
        let sag = sagged
            .report
            .tracking
            .max_rad
            .iter()
            .cloned()
            .fold(0.0, f64::max);
        eprintln!(
            "{}: without gravity compensation, max sag {sag:e} rad",
            robot.name
        );
        assert!(
            sag > 10.0 * drift.max(1e-5),
            "{}: sag {sag} rad",
            robot.name
        );
    }
}

#[test]
fn gravity_torques_alone_hold_the_arm_with_zero_gains() {
    // kp = kd = 0 leaves only the explicit gravity torques, applied as equal and opposite
    // body torques about each joint axis: they must cancel rapier's gravity exactly.
    let opts = PlaybackOptions {
        kp: 0.0,
        kd: 0.0,
        ..PlaybackOptions::default()
    };
    for robot in robots() {
        let q0: Vec<f64> = robot.joints.iter().map(|j| -0.4 * j.hi).collect();
        let traj = Trajectory {
            fps: 100.0,
            dof: robot.dof(),
            angles: q0.repeat(101),
        };
        let p = simulate(&robot, &traj, &opts).unwrap();
        let drift = p
            .report
            .tracking
            .max_rad
            .iter()
            .cloned()
            .fold(0.0, f64::max);
        // The cancellation is exact up to f32: how the joint frames round decides the drift's
        // size (1.8e-4 to 1.3e-3 rad over this second for the same geometry rounded two ways).
        assert!(drift < 2.5e-3, "{}: drift {drift} rad", robot.name);
    }
}

#[test]
fn torque_limit_caps_the_motor_and_the_arm_sags() {
    let mut robot = Robot::preset("ur5").unwrap();
    for j in &mut robot.joints {
        j.effort = 20.0;
    }
    let traj = Trajectory {
        fps: 100.0,
        dof: 6,
        angles: [0.0; 6].repeat(101),
    };
    let p = simulate(&robot, &traj, &PlaybackOptions::default()).unwrap();
    let r = &p.report;
    // The outstretched UR5 needs about 53 N·m at the shoulder and 16 N·m at the elbow.
    assert!(r.torque.saturated_frames[1] > 50, "{:?}", r.torque);
    assert!(
        r.torque.peak_nm.iter().all(|&t| t <= 20.0),
        "{:?}",
        r.torque
    );
    assert!(r.tracking.max_rad[1] > 0.1, "{:?}", r.tracking);
}

#[test]
fn slow_sine_is_tracked_closely() {
    for robot in robots() {
        let traj = sine_trajectory(&robot, 0.3, 0.2, 120.0, 5.0);
        let p = simulate(&robot, &traj, &PlaybackOptions::default()).unwrap();
        let r = &p.report;
        eprintln!(
            "{}: rms {:?} rad, max {:?} rad, rtf {:.1}",
            robot.name, r.tracking.rms_rad, r.tracking.max_rad, r.real_time_factor
        );
        for (i, rms) in r.tracking.rms_rad.iter().enumerate() {
            assert!(*rms < 0.03, "{}: joint {} rms {rms} rad", robot.name, i + 1);
        }
        assert_eq!(r.violations.velocity_commanded.total(), 0);
        assert_eq!(r.violations.acceleration_commanded.total(), 0);
        assert_eq!(r.violations.velocity_simulated.total(), 0);
        assert!(r.real_time_factor > 0.0);
    }
}

#[test]
fn fast_trajectory_violates_the_velocity_limit() {
    let robot = Robot::preset("ur5").unwrap();
    let dof = robot.dof();
    let fps = 100.0;
    // Joint 1 ramps at 15 rad/s for 0.2 s (limit 3.15 rad/s), others stay put.
    let mut angles = Vec::new();
    for t in 0..=40 {
        let time = t as f64 / fps;
        let q1 = 15.0 * (time - 0.1).clamp(0.0, 0.2) - 1.5;
        angles.push(q1);
        angles.extend(std::iter::repeat_n(0.0, dof - 1));
    }
    let traj = Trajectory { fps, dof, angles };
    let p = simulate(&robot, &traj, &PlaybackOptions::default()).unwrap();
    let v = &p.report.violations.velocity_commanded;
    assert!(
        v.frames[0] >= 15,
        "commanded frames over the limit: {:?}",
        v.frames
    );
    assert_near(
        v.peak[0],
        15.0,
        Tolerance::abs(1e-9),
        "peak commanded velocity",
    );
    assert!(v.frames[1..].iter().all(|&n| n == 0));
    assert!(p.report.violations.acceleration_commanded.frames[0] > 0);
}

#[test]
fn playback_is_bit_for_bit_deterministic() {
    let robot = Robot::preset("ur5").unwrap();
    let traj = sine_trajectory(&robot, 0.6, 0.7, 60.0, 2.0);
    let opts = PlaybackOptions::default();
    let a = simulate(&robot, &traj, &opts).unwrap();
    let b = simulate(&robot, &traj, &opts).unwrap();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.simulated), bits(&b.simulated));
    assert_eq!(bits(&a.simulated_vel), bits(&b.simulated_vel));
    assert_eq!(bits(&a.torque), bits(&b.torque));
    assert_eq!(a.report.tracking, b.report.tracking);
    assert_eq!(a.report.violations, b.report.violations);
    assert_eq!(a.report.self_collision, b.report.self_collision);
}

#[test]
fn folding_the_arm_onto_itself_is_a_self_collision() {
    let robot = Robot::preset("ur5").unwrap();
    let dof = robot.dof();
    // Elbow folded back by ~180°: the forearm (link 3) lies on the upper arm (link 2) — those
    // are adjacent; the wrist links then reach back onto link 2.
    let folded = [0.0, 0.0, 3.1, 0.0, 0.0, 0.0];
    let traj = Trajectory {
        fps: 50.0,
        dof,
        angles: folded.repeat(3),
    };
    let p = simulate(&robot, &traj, &PlaybackOptions::default()).unwrap();
    let sc = &p.report.self_collision;
    eprintln!("{sc:?}");
    assert!(sc.frames > 0, "{sc:?}");
    assert!(sc.pairs.iter().all(|c| c.links[1] >= c.links[0] + 2));

    let rest = sine_trajectory(&robot, 0.3, 0.2, 60.0, 1.0);
    let p = simulate(&robot, &rest, &PlaybackOptions::default()).unwrap();
    assert_eq!(
        p.report.self_collision.frames, 0,
        "{:?}",
        p.report.self_collision
    );
}

#[test]
fn invalid_trajectories_are_refused() {
    let robot = Robot::preset("ur5").unwrap();
    let opts = PlaybackOptions::default();
    let good = vec![0.0; 12];
    let cases = [
        (
            "NaN",
            Trajectory {
                fps: 100.0,
                dof: 6,
                angles: {
                    let mut a = good.clone();
                    a[7] = f64::NAN;
                    a
                },
            },
        ),
        (
            "infinite",
            Trajectory {
                fps: 100.0,
                dof: 6,
                angles: {
                    let mut a = good.clone();
                    a[0] = f64::INFINITY;
                    a
                },
            },
        ),
        (
            "ragged",
            Trajectory {
                fps: 100.0,
                dof: 6,
                angles: vec![0.0; 13],
            },
        ),
        (
            "empty",
            Trajectory {
                fps: 100.0,
                dof: 6,
                angles: vec![],
            },
        ),
        (
            "zero fps",
            Trajectory {
                fps: 0.0,
                dof: 6,
                angles: good.clone(),
            },
        ),
        (
            "wrong dof",
            Trajectory {
                fps: 100.0,
                dof: 4,
                angles: good.clone(),
            },
        ),
    ];
    for (what, traj) in cases {
        let err = simulate(&robot, &traj, &opts).expect_err(what);
        eprintln!("{what}: {err}");
    }
    let nan = &cases_nan_message(&robot);
    assert!(nan.contains("joint 2") && nan.contains("frame 1"), "{nan}");
    let zero_substeps = PlaybackOptions {
        substeps: 0,
        ..PlaybackOptions::default()
    };
    let ok = Trajectory {
        fps: 100.0,
        dof: 6,
        angles: good,
    };
    assert!(simulate(&robot, &ok, &zero_substeps).is_err());
    assert!(simulate(&robot, &ok, &opts).is_ok());
}

fn cases_nan_message(robot: &Robot) -> String {
    let mut angles = vec![0.0; 12];
    angles[7] = f64::NAN;
    let traj = Trajectory {
        fps: 100.0,
        dof: 6,
        angles,
    };
    simulate(robot, &traj, &PlaybackOptions::default())
        .unwrap_err()
        .to_string()
}

#[test]
fn report_serialises_to_json() {
    let robot = Robot::preset("ur5").unwrap();
    let traj = sine_trajectory(&robot, 0.3, 0.2, 30.0, 0.5);
    let p = simulate(&robot, &traj, &PlaybackOptions::default()).unwrap();
    let json = serde_json::to_string(&p.report).unwrap();
    assert!(json.contains("\"real_time_factor\""));
    assert!(json.contains("\"velocity_commanded\""));
}

/// Regression: a fast, large command that saturates the wrist (joint 6, link inertia about its
/// axis ≈ 1.5e-4 kg·m²). A constant ±τmax on that link changes its velocity by ~2000 rad/s per
/// physics step; applied explicitly at saturation it made the wrist spin off by hundreds of
/// radians. The torque limit must behave like a real motor's: bounded, finite tracking.
#[test]
fn saturating_the_wrist_stays_bounded() {
    let robot = Robot::preset("ur5").unwrap();
    let dof = robot.dof();
    let fps = 120.0;
    let frames = 3 * 120 + 1;
    let mut angles = Vec::with_capacity(frames * dof);
    for t in 0..frames {
        let time = t as f64 / fps;
        for i in 0..5 {
            angles.push(0.8 * (2.0 * PI * 0.5 * time + i as f64).sin() - 0.3 * i as f64);
        }
        // 6 rad at 2 Hz plus a ±1.5 rad square wave at 1 Hz (steps every 0.5 s).
        let square = if (2.0 * time).floor() as i64 % 2 == 0 {
            1.5
        } else {
            -1.5
        };
        angles.push(6.0 * (2.0 * PI * 2.0 * time).sin() + square);
    }
    let traj = Trajectory { fps, dof, angles };
    let p = simulate(&robot, &traj, &PlaybackOptions::default()).unwrap();
    let r = &p.report;
    eprintln!(
        "rms {:?} rad, max {:?} rad, saturated frames {:?}, clamped steps {:?}, rtf {:.1}",
        r.tracking.rms_rad,
        r.tracking.max_rad,
        r.torque.saturated_frames,
        r.torque.clamped_steps,
        r.real_time_factor
    );
    assert!(p.simulated.iter().all(|v| v.is_finite()));
    assert!(p.simulated_vel.iter().all(|v| v.is_finite()));
    assert!(p.torque.iter().all(|v| v.is_finite() && v.abs() <= 150.0));
    for i in 0..dof {
        let cmd = traj.angles.iter().skip(i).step_by(dof);
        let ptp =
            cmd.clone().cloned().fold(f64::MIN, f64::max) - cmd.cloned().fold(f64::MAX, f64::min);
        let max = r.tracking.max_rad[i];
        assert!(
            max.is_finite() && max < 2.0 * ptp + 1.0,
            "joint {}: max tracking error {max} rad, commanded peak-to-peak {ptp} rad",
            i + 1
        );
    }
    // The commanded wrist velocity jumps by far more than τmax/D = 1 rad/s between frames:
    // its motor saturates whenever a new target arrives, yet it keeps up within about one
    // target step (the error is measured at the frame instant, before the step is answered).
    assert!(r.torque.saturated_frames[5] > 0, "{:?}", r.torque);
    assert!(r.tracking.max_rad[5] < 3.5, "{:?}", r.tracking);
    assert!(r.tracking.rms_rad[5] < 0.5, "{:?}", r.tracking);
    let wrist_vel = p.simulated_vel.iter().skip(5).step_by(dof);
    let peak_vel = wrist_vel.fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(peak_vel < 1000.0, "wrist peak velocity {peak_vel} rad/s");
}
