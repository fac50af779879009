//! Live (§17): the per-frame mapping against the offline one, and the online limiter's
//! commands against the §14 checks, on the bundled walk.

mod common;

use std::path::Path;

use common::{fixture, walk_results, WALK};
use mocap_retarget::export::Samples;
use mocap_retarget::live::{self, Applied, Limiter, Mapping, Step};
use mocap_retarget::mocap::filter::LowPass;
use mocap_retarget::mocap::Prepared;
use mocap_retarget::results::{ResultFile, RunConfig};

/// The gap-filled take's frames as a source delivers them: per frame, every
/// label's position.
fn frames_of(path: &Path) -> (Vec<String>, f64, Vec<Vec<[f64; 3]>>) {
    let p = Prepared::load(path, &Default::default()).unwrap();
    let m = &p.motion;
    let frames = (0..m.frames)
        .map(|t| (0..m.markers()).map(|k| m.trajectory(k)[t]).collect())
        .collect();
    (m.labels.clone(), m.fps, frames)
}

/// θ̂ of every frame through the live mapping.
fn live_angles(dir: &Path) -> (Vec<f64>, Vec<usize>) {
    let mapping = Mapping::load(dir).unwrap();
    let (labels, fps, frames) = frames_of(&fixture(WALK));
    let mut bound = mapping.bind(&labels, None, fps).unwrap();
    let m = bound.dof();
    let mut out = vec![0.0; frames.len() * m];
    let mut skipped = Vec::new();
    for (t, f) in frames.iter().enumerate() {
        let r = bound.apply(f, t as f64 / fps, &mut out[t * m..(t + 1) * m]);
        if r == Applied::Skipped {
            skipped.push(t);
        }
    }
    (out, skipped)
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn live_mapping_is_the_offline_mapping_frame_by_frame() {
    let dir = walk_results("plain", &[]);
    let config = RunConfig::read(&dir).unwrap();
    let (_, problem) = config.problem(None).unwrap();
    let w = mocap_retarget::results::WeightsFile::read_path(&dir.join("best.json"))
        .unwrap()
        .for_problem(&problem)
        .unwrap();
    let offline = problem.joint_angles(&w);
    let (live, skipped) = live_angles(&dir);
    assert!(skipped.is_empty(), "skipped {skipped:?}");
    let d = max_abs_diff(&live, &offline);
    assert!(d < 1e-12, "live vs offline θ̂: {d:e} rad");
}

#[test]
fn live_angle_filter_is_the_causal_low_pass_of_the_offline_angles() {
    let dir = walk_results("filtered", &["--angle-filter", "0.1"]);
    let config = RunConfig::read(&dir).unwrap();
    // Offline: the same problem with θ unfiltered, then the causal filter per column.
    let mut plain = config.clone();
    plain.features.angle_filter = None;
    let (_, unfiltered) = plain.problem(None).unwrap();
    let (_, filtered) = config.problem(None).unwrap();
    let wf = mocap_retarget::results::WeightsFile::read_path(&dir.join("best.json")).unwrap();
    let w = wf.for_problem(&filtered).unwrap();
    let mut causal = unfiltered.clone();
    let cols = causal.columns();
    let human = cols - 1;
    let frames = causal.frames();
    for c in 0..human {
        let x: Vec<f64> = (0..frames)
            .map(|t| causal.features.theta[t * cols + c])
            .collect();
        for (t, y) in LowPass::run(0.1, &x).into_iter().enumerate() {
            causal.features.theta[t * cols + c] = y;
        }
    }
    let (live, _) = live_angles(&dir);
    let d = max_abs_diff(&live, &causal.joint_angles(&w));
    assert!(d < 1e-12, "live vs causal offline θ̂: {d:e} rad");
    // Against the zero-phase offline θ̂: the causal filter's delay, measured on the walk.
    let zero_phase = filtered.joint_angles(&w);
    let m = filtered.dof();
    let lag = max_abs_diff(&live, &zero_phase);
    let rms = (live
        .iter()
        .zip(&zero_phase)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        / live.len() as f64)
        .sqrt();
    eprintln!(
        "live (causal) vs offline (zero-phase) θ̂ on the walk: max {lag:.4} rad, rms {rms:.4} rad \
         over {m} joints"
    );
    // docs/live.md quotes these (measured: max 0.112 rad, rms 0.0135 rad).
    assert!(lag < 0.15 && rms < 0.02, "max {lag}, rms {rms}");
}

#[test]
fn limiter_commands_pass_every_section14_check_on_three_takes() {
    // The walk's W (full20) on the walk and on two other takes with full20's labels, as read
    // (gaps are missing markers, held or skipped).
    let dir = walk_results("filtered", &["--angle-filter", "0.1"]);
    let mapping = Mapping::load(&dir).unwrap();
    for take in [WALK, "85_02.c3d", "HDM_mm_throwBasketball_011_120.amc"] {
        let load = mocap_retarget::mocap::LoadOptions {
            fps: take.ends_with(".amc").then_some(120.0),
            ..Default::default()
        };
        let motion = mocap_retarget::mocap::load(&fixture(take), &load).unwrap();
        let c = live::bench::commands(&mapping, &motion, 500.0, 1.0).unwrap();
        let follow = c.steps.iter().filter(|s| **s == Step::Follow).count();
        let checks =
            Samples::of_positions(6, 500.0, c.positions).check(&mapping.robot, 1.0, mapping.floor);
        eprintln!(
            "{take}: {} cycles, {follow} following, {:?}; vel {:.3} acc {:?} jerk {:?}",
            c.steps.len(),
            c.events,
            checks.max_vel_ratio(),
            checks.max_acc_ratio(),
            checks.max_jerk_ratio()
        );
        assert!(checks.failing().is_empty(), "{take}: {:?}", checks.counts);
        assert!(
            follow > c.steps.len() / 2,
            "{take}: {follow} of {} cycles followed",
            c.steps.len()
        );
    }
}

// ---------------------------------------------------------------------------------------------
// The limiter's guard.

/// UR5 poses from home with the shoulder lift turned by `lift` rad: where the arm meets the
/// floor first.
fn first_floor_lift(robot: &mocap_retarget::robot::Robot) -> f64 {
    let mut check = mocap_retarget::feasibility::PoseCheck::new(robot, Some(0.0));
    let home: Vec<f64> = robot.joints.iter().map(|j| j.home).collect();
    (0..400)
        .map(|i| i as f64 * 0.01)
        .find(|&d| {
            let mut q = home.clone();
            q[1] += d;
            !check.clear(&q)
        })
        .expect("tilting the shoulder forward reaches the floor")
}

/// Runs the limiter from home toward one fixed target for `cycles`; returns the commanded
/// positions (home first) and the steps.
fn drive(target: &[f64], vel: &[f64], cycles: usize) -> (Vec<f64>, Vec<Step>, Limiter) {
    let robot = mocap_retarget::robot::Robot::preset("ur5").unwrap();
    let home: Vec<f64> = robot.joints.iter().map(|j| j.home).collect();
    let mut lim = Limiter::new(&robot, 500.0, 1.0, Some(0.0), &home).unwrap();
    let mut positions = home.clone();
    let mut steps = Vec::new();
    for _ in 0..cycles {
        steps.push(lim.step(Some((target, vel))));
        positions.extend_from_slice(lim.position());
    }
    (positions, steps, lim)
}

fn checks_of(positions: &[f64], floor: Option<f64>) -> mocap_retarget::export::SampleChecks {
    let robot = mocap_retarget::robot::Robot::preset("ur5").unwrap();
    Samples::of_positions(robot.dof(), 500.0, positions.to_vec()).check(&robot, 1.0, floor)
}

#[test]
fn a_target_in_the_floor_is_refused_and_the_arm_holds() {
    let robot = mocap_retarget::robot::Robot::preset("ur5").unwrap();
    let lift = first_floor_lift(&robot);
    let mut target: Vec<f64> = robot.joints.iter().map(|j| j.home).collect();
    target[1] += lift + 0.2;
    let (positions, steps, lim) = drive(&target, &[0.0; 6], 500);
    assert!(
        steps.iter().all(|s| *s == Step::Refused),
        "{:?}",
        &steps[..5]
    );
    assert_eq!(lim.events.refused, 500);
    // Never moved: it was at rest at home and held.
    assert!(lim.at_rest());
    assert!(positions
        .chunks(6)
        .all(|q| (q[1] - positions[1]).abs() < 1e-12));
}

#[test]
fn a_target_above_the_floor_reached_by_a_path_into_it_brakes_instead() {
    let robot = mocap_retarget::robot::Robot::preset("ur5").unwrap();
    let lift = first_floor_lift(&robot);
    // A clear target just above the floor, to be reached at full speed downward: braking from
    // there would end in the floor, so the guard brakes earlier.
    let mut target: Vec<f64> = robot.joints.iter().map(|j| j.home).collect();
    target[1] += lift - 0.02;
    let mut vel = [0.0; 6];
    vel[1] = robot.joints[1].vmax;
    let (positions, steps, lim) = drive(&target, &vel, 1500);
    let c = checks_of(&positions, Some(0.0));
    assert!(c.failing().is_empty(), "{:?}", c.counts);
    assert!(lim.events.braked > 0, "{:?}", lim.events);
    assert!(steps.contains(&Step::Follow));
    // Without the guard the same plan would have entered the floor (the test is not vacuous).
    let mut check = mocap_retarget::feasibility::PoseCheck::new(&robot, Some(0.0));
    let mut q = target.clone();
    q[1] += 0.05;
    assert!(!check.clear(&q));
}

#[test]
fn the_limiter_refuses_a_robot_without_jerk_limits_naming_the_joints() {
    let mut robot = mocap_retarget::robot::Robot::preset("ur5").unwrap();
    robot.joints[2].jmax = None;
    let err = Limiter::new(&robot, 500.0, 1.0, None, &[0.0; 6])
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("elbow_joint") && err.contains("jmax"), "{err}");
    let err = Limiter::new(&robot, 0.0, 1.0, None, &[0.0; 6])
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("rate"), "{err}");
}

// ---------------------------------------------------------------------------------------------
// Missing markers.

#[test]
fn a_missing_marker_holds_for_a_quarter_second_then_frames_are_skipped() {
    let dir = walk_results("plain", &[]);
    let mapping = Mapping::load(&dir).unwrap();
    let (labels, fps, frames) = frames_of(&fixture(WALK));
    let mut bound = mapping.bind(&labels, None, fps).unwrap();
    let used = bound.resolved.slots[0][0];
    let mut out = vec![0.0; 6];
    let mut results = Vec::new();
    for (t, f) in frames.iter().enumerate().take(200) {
        let mut f = f.clone();
        if t >= 100 {
            f[used] = [f64::NAN; 3];
        }
        results.push(bound.apply(&f, t as f64 / fps, &mut out));
    }
    // Last seen at frame 99; 0.25 s at 120 Hz: frames 100 … 129 hold it, 130 on are skipped.
    assert!(results[..100]
        .iter()
        .all(|r| *r == Applied::Mapped { held: 0 }));
    assert!(
        results[100..130]
            .iter()
            .all(|r| matches!(r, Applied::Mapped { held } if *held > 0)),
        "{:?}",
        &results[125..135]
    );
    assert!(results[130..].iter().all(|r| *r == Applied::Skipped));
}

// ---------------------------------------------------------------------------------------------
// The protocols' packets and the arguments.

#[test]
fn qtm_packets_read_back_as_written() {
    use mocap_retarget::live::qtm;
    let markers = [[1.5f32, -2.0, 3.25], [f32::NAN, f32::NAN, f32::NAN]];
    let mut wire = Vec::new();
    qtm::write_packet(&mut wire, qtm::DATA, &qtm::data_3d(123_456, 7, &markers)).unwrap();
    // The header: u32 size (header included), u32 type, little-endian.
    assert_eq!(
        u32::from_le_bytes(wire[0..4].try_into().unwrap()) as usize,
        wire.len()
    );
    assert_eq!(
        u32::from_le_bytes(wire[4..8].try_into().unwrap()),
        qtm::DATA
    );
    let (kind, payload) = qtm::read_packet(&mut wire.as_slice()).unwrap();
    assert_eq!(kind, qtm::DATA);
    let (ts, frame, got) = qtm::parse_data(&payload).unwrap();
    assert_eq!((ts, frame), (123_456, 7));
    let got = got.unwrap();
    assert_eq!(got[0], markers[0]);
    assert!(got[1][0].is_nan());
    // A cut packet is an error, not a panic.
    assert!(qtm::parse_data(&payload[..payload.len() - 5]).is_err());
    let labels = vec!["LFHD".to_string(), "R<&>".to_string()];
    let (l, fps) = qtm::parse_parameters(&qtm::parameters_xml(&labels, 120.0)).unwrap();
    assert_eq!((l, fps), (labels, 120.0));
    let err = qtm::parse_parameters("<QTM_Parameters_Ver_1.22/>").unwrap_err();
    assert!(err.contains("Frequency"), "{err}");
}

#[test]
fn rtde_script_and_packets_are_what_a_ur_controller_expects() {
    use mocap_retarget::live::rtde;
    let script = rtde::servo_script(500.0, 0.1, 300.0, 10);
    assert!(script.starts_with("def mocap_live():"));
    assert!(script.contains("read_input_float_register(29)"));
    assert!(script.contains("servoj(q, 0, 0, 0.002000, 0.100, 300)"));
    assert!(script.contains("stopj(2.0)"));
    let mut wire = Vec::new();
    let q = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6];
    rtde::write_packet(&mut wire, rtde::DATA, &rtde::command_payload(2, &q, 41)).unwrap();
    // The header: u16 size (header included), u8 type, big-endian.
    assert_eq!(u16::from_be_bytes([wire[0], wire[1]]) as usize, wire.len());
    assert_eq!(wire[2], b'U');
    assert_eq!(wire[3], 2);
    assert_eq!(f64::from_be_bytes(wire[4..12].try_into().unwrap()), 0.1);
    assert_eq!(rtde::input_names().split(',').count(), 7);
}

#[test]
fn vmc_bones_compose_into_z_up_positions() {
    use mocap_retarget::live::osc::{unity_to_z_up, vmc_globals};
    use std::collections::HashMap;
    // Hips 1 m up; the spine 0.5 m above it, the chest turned 90° about Unity's y (up) axis,
    // so the upper chest's local +x (0.2 m) points along Unity's −z.
    let id = [0.0, 0.0, 0.0, 1.0];
    let half = std::f64::consts::FRAC_1_SQRT_2;
    let mut bones = HashMap::new();
    bones.insert("Hips".to_string(), ([0.0, 1.0, 0.0], id));
    bones.insert("Spine".to_string(), ([0.0, 0.5, 0.0], id));
    bones.insert(
        "Chest".to_string(),
        ([0.0, 0.0, 0.0], [0.0, half, 0.0, half]),
    );
    bones.insert("UpperChest".to_string(), ([0.2, 0.0, 0.0], id));
    let g = vmc_globals(([0.0; 3], id), &bones);
    let upper = g.iter().find(|(n, _, _)| n == "UpperChest").unwrap();
    assert_eq!(upper.2.as_deref(), Some("Chest"));
    let p = unity_to_z_up(upper.1);
    for (a, b) in p.iter().zip([0.0, -0.2, 1.5]) {
        assert!((a - b).abs() < 1e-12, "{p:?}");
    }
}

#[test]
fn sources_and_sinks_parse_and_name_a_bad_one() {
    use mocap_retarget::live::{SinkSpec, SourceSpec};
    assert_eq!(
        SourceSpec::parse("qtm:10.0.0.5").unwrap(),
        SourceSpec::Qtm {
            host: "10.0.0.5".into(),
            port: 22223
        }
    );
    assert_eq!(
        SourceSpec::parse("replay:a.c3d@2.5").unwrap(),
        SourceSpec::Replay {
            file: "a.c3d".into(),
            speed: 2.5
        }
    );
    assert_eq!(
        SinkSpec::parse("rtde:ur.local").unwrap(),
        SinkSpec::Rtde {
            host: "ur.local".into(),
            port: 30004,
            script_port: 30002
        }
    );
    assert_eq!(
        SinkSpec::parse("rtde:127.0.0.1:4000/4001").unwrap(),
        SinkSpec::Rtde {
            host: "127.0.0.1".into(),
            port: 4000,
            script_port: 4001
        }
    );
    for bad in ["qtm:", "osc:x", "replay:", "kinect:1"] {
        let e = SourceSpec::parse(bad).unwrap_err().to_string();
        assert!(e.contains(bad), "{e}");
    }
    for bad in ["osc:9000", "rtde:h:x", "csv:", "ros:1"] {
        let e = SinkSpec::parse(bad).unwrap_err().to_string();
        assert!(e.contains(bad), "{e}");
    }
}

#[test]
fn a_jittery_target_still_gives_commands_within_every_limit() {
    // Mocap noise: a target that jumps by up to a milliradian every cycle. A plan shorter than
    // a cycle would be sampled at its end and pass the noise through.
    let robot = mocap_retarget::robot::Robot::preset("ur5").unwrap();
    let home: Vec<f64> = robot.joints.iter().map(|j| j.home).collect();
    let mut lim = Limiter::new(&robot, 500.0, 1.0, Some(0.0), &home).unwrap();
    let mut positions = home.clone();
    let mut target = home.clone();
    for k in 0..2000 {
        for (i, t) in target.iter_mut().enumerate() {
            *t = home[i] + 1e-3 * ((k * (i + 3)) as f64 * 1.7).sin();
        }
        lim.step(Some((&target, &[0.0; 6])));
        positions.extend_from_slice(lim.position());
    }
    let c = checks_of(&positions, Some(0.0));
    assert!(
        c.failing().is_empty(),
        "{:?} jerk {:?}",
        c.counts,
        c.max_jerk_ratio()
    );
}

#[test]
fn the_presets_bind_to_a_vmc_skeleton() {
    use mocap_retarget::live::osc::vmc_globals;
    use std::collections::HashMap;
    // Every bone VMC sends, at any pose: the labels and parents the OSC source gives.
    let names = [
        "Hips",
        "Spine",
        "Chest",
        "UpperChest",
        "Neck",
        "Head",
        "LeftShoulder",
        "LeftUpperArm",
        "LeftLowerArm",
        "LeftHand",
        "LeftMiddleProximal",
        "RightShoulder",
        "RightUpperArm",
        "RightLowerArm",
        "RightHand",
        "RightMiddleProximal",
        "LeftUpperLeg",
        "LeftLowerLeg",
        "LeftFoot",
        "LeftToes",
        "RightUpperLeg",
        "RightLowerLeg",
        "RightFoot",
        "RightToes",
    ];
    let bones: HashMap<String, ([f64; 3], [f64; 4])> = names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            (
                n.to_string(),
                ([0.01 * i as f64, 0.1, 0.02], [0.0, 0.0, 0.0, 1.0]),
            )
        })
        .collect();
    let g = vmc_globals(([0.0; 3], [0.0, 0.0, 0.0, 1.0]), &bones);
    assert_eq!(g.len(), names.len());
    let labels: Vec<String> = g.iter().map(|(n, _, _)| n.clone()).collect();
    let skeleton = g
        .iter()
        .map(|(_, _, p)| p.as_ref().and_then(|p| labels.iter().position(|l| l == p)))
        .collect::<Vec<_>>();
    for set in ["full20", "arm6", "arm4"] {
        let dir = walk_results(&format!("vmc-{set}"), &["--markers", set]);
        let mapping = Mapping::load(&dir).unwrap();
        let bound = mapping.bind(&labels, Some(skeleton.clone()), 60.0);
        assert!(bound.is_ok(), "{set}: {}", bound.err().unwrap());
    }
}
