//! §10 feasibility, the f64 definition: the segment–segment distance against a brute-force
//! search (parallel, collinear, crossing and zero-length segments), and each violation kind on
//! trajectories whose value is known by hand — position limits, velocity at time scales 1 and 2,
//! acceleration, the floor and self-collision of the UR5's capsules. Every backend's G against
//! `cpu-ref`'s is the parity suite's `violations_match_reference` (tests/common/suite.rs).

mod common;

use std::f64::consts::{FRAC_PI_2, PI};

use mocap_retarget::feasibility::{
    feasibility, segment_distance, verdict, Capsules, Constraints, FeasibilityParams,
};
use mocap_retarget::robot::Robot;

/// Seeded xorshift64* in [0, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn point(&mut self) -> [f64; 3] {
        [self.next() - 0.5, self.next() - 0.5, self.next() - 0.5]
    }
}

fn lerp(a: [f64; 3], b: [f64; 3], s: f64) -> [f64; 3] {
    [
        a[0] + (b[0] - a[0]) * s,
        a[1] + (b[1] - a[1]) * s,
        a[2] + (b[2] - a[2]) * s,
    ]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Brute force: a 201 × 201 grid over both segments, then a finer grid around the best cell.
fn brute(p0: [f64; 3], p1: [f64; 3], q0: [f64; 3], q1: [f64; 3]) -> f64 {
    let n = 200;
    let (mut best, mut bs, mut bt) = (f64::INFINITY, 0.0, 0.0);
    for i in 0..=n {
        for j in 0..=n {
            let (s, t) = (i as f64 / n as f64, j as f64 / n as f64);
            let d = dist(lerp(p0, p1, s), lerp(q0, q1, t));
            if d < best {
                (best, bs, bt) = (d, s, t);
            }
        }
    }
    let h = 1.0 / n as f64;
    for i in 0..=n {
        for j in 0..=n {
            let s = (bs - h + 2.0 * h * i as f64 / n as f64).clamp(0.0, 1.0);
            let t = (bt - h + 2.0 * h * j as f64 / n as f64).clamp(0.0, 1.0);
            best = best.min(dist(lerp(p0, p1, s), lerp(q0, q1, t)));
        }
    }
    best
}

#[test]
fn segment_distance_matches_a_brute_force_search() {
    let mut rng = Rng(7);
    let mut cases: Vec<[[f64; 3]; 4]> = (0..120)
        .map(|_| [rng.point(), rng.point(), rng.point(), rng.point()])
        .collect();
    // Parallel (offset and overlapping), collinear (disjoint and overlapping), anti-parallel,
    // crossing, a zero-length segment against a segment, two points, and a point on a segment.
    let o = [0.0, 0.0, 0.0];
    cases.extend([
        [o, [1.0, 0.0, 0.0], [0.2, 0.3, 0.0], [0.8, 0.3, 0.0]],
        [o, [1.0, 0.0, 0.0], [1.5, 0.3, 0.0], [2.5, 0.3, 0.0]],
        [o, [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]],
        [o, [1.0, 0.0, 0.0], [0.5, 0.0, 0.0], [3.0, 0.0, 0.0]],
        [o, [1.0, 0.0, 0.0], [0.9, 0.1, 0.0], [0.1, 0.1, 0.0]],
        [
            [-1.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, -1.0, 0.5],
            [0.0, 1.0, 0.5],
        ],
        [
            [0.3, 0.4, 0.5],
            [0.3, 0.4, 0.5],
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
        ],
        [
            [0.3, 0.4, 0.5],
            [0.3, 0.4, 0.5],
            [0.1, 0.1, 0.1],
            [0.1, 0.1, 0.1],
        ],
        [
            [0.5, 0.0, 0.0],
            [0.5, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
        ],
        [o, [1.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.5, 0.0, 0.0]],
    ]);
    for (k, [p0, p1, q0, q1]) in cases.iter().enumerate() {
        let exact = segment_distance(*p0, *p1, *q0, *q1);
        let bf = brute(*p0, *p1, *q0, *q1);
        // The grid can only overestimate; the refined grid is within 1e-4 of the true minimum.
        assert!(exact <= bf + 1e-12, "case {k}: exact {exact} > brute {bf}");
        assert!(bf - exact < 1e-4, "case {k}: exact {exact}, brute {bf}");
        let swapped = segment_distance(*q1, *q0, *p1, *p0);
        assert!((swapped - exact).abs() < 1e-12, "case {k}: not symmetric");
    }
    // Known values.
    let d = segment_distance(o, [1.0, 0.0, 0.0], [0.2, 0.3, 0.0], [0.8, 0.3, 0.0]);
    assert!((d - 0.3).abs() < 1e-15);
    let d = segment_distance(o, [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]);
    assert!((d - 1.0).abs() < 1e-15);
    let d = segment_distance(
        [-1.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, -1.0, 0.5],
        [0.0, 1.0, 0.5],
    );
    assert!((d - 0.5).abs() < 1e-15);
}

const HOME: [f64; 6] = [0.0, -FRAC_PI_2, 0.0, -FRAC_PI_2, 0.0, 0.0];
const FPS: f64 = 100.0;

/// A trajectory of `frames` frames, `f(t)` giving each frame's angles.
fn traj(frames: usize, f: impl Fn(usize) -> [f64; 6]) -> Vec<f64> {
    (0..frames).flat_map(f).collect()
}

fn ur5() -> Robot {
    Robot::preset("ur5").unwrap()
}

#[test]
fn the_ur5_home_pose_held_still_is_feasible() {
    let r = ur5();
    let home: Vec<f64> = r.joints.iter().map(|j| j.home).collect();
    assert_eq!(home, HOME);
    let f = feasibility(&r, &traj(50, |_| HOME), FPS, &FeasibilityParams::default());
    assert_eq!(f.g, 0.0, "{f:?}");
    assert!(f.feasible);
    assert!(f.failing().is_empty());
    assert_eq!(verdict("ur5", &f.failing(), 50), "executable on ur5: yes");
    // Every link pair two or more apart is checked: the links between are all longer than
    // r_j + r_k = 0.08 m (the shortest, link 5, is 0.09465 m).
    assert_eq!(Capsules::new(&r).pairs.len(), 10);
}

#[test]
fn position_velocity_and_acceleration_violations_have_their_hand_values() {
    let r = ur5();
    let p = FeasibilityParams::default();
    // Joint 1 held 0.5 rad beyond +2π: g_pos = 0.5 in every frame.
    let beyond = traj(20, |_| {
        let mut q = HOME;
        q[0] = 2.0 * PI + 0.5;
        q
    });
    let f = feasibility(&r, &beyond, FPS, &p);
    assert!((f.pos.mean - 0.5).abs() < 1e-12, "{f:?}");
    assert_eq!(f.pos.frames, 20);
    assert!((f.g - 0.5).abs() < 1e-12);
    assert_eq!(
        verdict("ur5", &f.failing(), 20),
        "executable on ur5: NO — position limits 20/20 frames"
    );

    // Joint 1 ramps at 5 rad/s: at k = 1, g_vel = (5 − 3.15)/3.15 every frame (numpy.gradient
    // is exact on a line, so the acceleration is 0); at k = 2 it runs at 2.5 rad/s, within.
    let ramp = traj(30, |t| {
        let mut q = HOME;
        q[0] = 5.0 * t as f64 / FPS - 0.5;
        q
    });
    let f1 = feasibility(&r, &ramp, FPS, &p);
    assert!((f1.vel.mean - (5.0 - 3.15) / 3.15).abs() < 1e-9, "{f1:?}");
    assert_eq!(f1.vel.frames, 30);
    assert_eq!(f1.acc.frames, 0);
    let k2 = FeasibilityParams {
        time_scale: 2.0,
        ..p
    };
    let f2 = feasibility(&r, &ramp, FPS, &k2);
    assert_eq!(f2.vel.frames, 0, "{f2:?}");
    assert!(f2.feasible);
    assert_eq!(f2.time_scale, 2.0);

    // A parabola q = 10 t² on joint 2: |q̈| = 20 rad/s² inside (numpy.gradient twice), against
    // amax 15: g_acc = 5/15 at the interior frames that see only the parabola.
    let para = traj(40, |t| {
        let mut q = HOME;
        let s = t as f64 / FPS;
        q[1] += 10.0 * s * s;
        q
    });
    let f = feasibility(&r, &para, FPS, &p);
    assert!(f.acc.frames >= 36, "{f:?}");
    let per_frame = mocap_retarget::feasibility::frame_violations(&r, &para, FPS, &p);
    assert!(
        (per_frame[20][2] - 5.0 / 15.0).abs() < 1e-9,
        "{:?}",
        per_frame[20]
    );
    // At k = 2 the acceleration is a quarter (5 rad/s²): within the limit.
    let f = feasibility(&r, &para, FPS, &k2);
    assert!(
        f.acc.frames <= 2,
        "only the one-sided ends may exceed: {f:?}"
    );
}

#[test]
fn the_floor_and_self_collision_are_found_and_can_be_switched_off() {
    let r = ur5();
    let p = FeasibilityParams::default();
    // Shoulder lift +π/2: the upper arm points straight down through the mounting plane.
    let down = traj(10, |_| [0.0, FRAC_PI_2, 0.0, -FRAC_PI_2, 0.0, 0.0]);
    let f = feasibility(&r, &down, FPS, &p);
    assert_eq!(f.floor.frames, 10, "{f:?}");
    assert!(
        f.floor.mean > 0.3,
        "the elbow is ~0.34 m below the plane: {f:?}"
    );
    // Without a floor, or with the arm mounted 2 m up, there is no floor violation.
    let none = FeasibilityParams { floor: None, ..p };
    assert_eq!(feasibility(&r, &down, FPS, &none).floor.frames, 0);
    let high = FeasibilityParams {
        floor: Some(-2.0),
        ..p
    };
    assert_eq!(feasibility(&r, &down, FPS, &high).floor.frames, 0);

    // Elbow folded by π: the forearm lies along the upper arm (links 2 and 3 are adjacent and
    // exempt, but the wrist links 4–6 come back onto link 2).
    let folded = traj(10, |_| [0.0, -FRAC_PI_2, PI, -FRAC_PI_2, 0.0, 0.0]);
    let f = feasibility(&r, &folded, FPS, &p);
    assert_eq!(f.coll.frames, 10, "{f:?}");
    assert!(f.coll.mean > 0.0);
    assert!(!f.feasible);

    // --constraints: G counts only the chosen kinds; the others are still reported.
    let only_pos = FeasibilityParams {
        constraints: Constraints::parse("pos").unwrap(),
        ..p
    };
    let f = feasibility(&r, &folded, FPS, &only_pos);
    assert_eq!(f.g, 0.0);
    assert!(f.feasible);
    assert_eq!(f.coll.frames, 10);
    assert_eq!(
        Constraints::parse("vel,coll").unwrap().names(),
        ["vel", "coll"]
    );
    let err = Constraints::parse("pos,speed").unwrap_err().to_string();
    assert!(
        err.contains("speed") && err.contains("pos, vel, acc, floor, coll"),
        "{err}"
    );
    let err = FeasibilityParams {
        time_scale: 0.5,
        ..p
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(err.contains("time-scale"), "{err}");
}

#[test]
fn a_seven_dof_arm_gets_capsules_and_pairs_for_every_link() {
    let mut r = ur5();
    r.joints.push(mocap_retarget::robot::Joint {
        name: "flange_joint".into(),
        d: 0.1,
        ..Default::default()
    });
    r.validate().unwrap();
    let caps = Capsules::new(&r);
    assert_eq!(caps.radius.len(), 7);
    // Link 7 is checked against links 1–5 (link 6 is adjacent).
    assert_eq!(caps.pairs.iter().filter(|(_, k)| *k == 6).count(), 5);
    let mut home = HOME.to_vec();
    home.push(0.0);
    let f = feasibility(&r, &home.repeat(5), FPS, &FeasibilityParams::default());
    assert!(f.feasible, "{f:?}");
}

fn motion() -> String {
    let p = common::fixture("85_02.c3d");
    p.display().to_string()
}

/// The keys every JSON output's `"feasibility"` object has, exactly (issue: evaluate --json).
fn assert_feasibility_object(v: &serde_json::Value, what: &str) {
    let obj = v
        .as_object()
        .unwrap_or_else(|| panic!("{what}: no feasibility object"));
    let mut keys: Vec<&str> = obj.keys().map(String::as_str).collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "G",
            "acc",
            "coll",
            "feasible",
            "floor",
            "pos",
            "time_scale",
            "vel"
        ],
        "{what}"
    );
    for k in ["pos", "vel", "acc", "floor", "coll"] {
        assert!(obj[k]["mean"].as_f64().unwrap() >= 0.0, "{what}: {k}");
        assert!(obj[k]["frames"].as_u64().is_some(), "{what}: {k}");
    }
}

#[test]
fn strict_ranking_is_recorded_and_every_output_carries_the_report_and_verdict() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r");
    let m = motion();
    let text = common::ok(&[
        "optimize",
        &m,
        "--markers",
        "arm4",
        "--fitness",
        "euclidean",
        "--pop",
        "16",
        "--tournament",
        "2",
        "--gens",
        "2",
        "--runs",
        "1",
        "--feasibility",
        "strict",
        "--time-scale",
        "2",
        "--no-floor",
        "--no-report",
        "--playback",
        "--out",
        out.to_str().unwrap(),
    ]);
    let last = text
        .lines()
        .rev()
        .find(|l| l.starts_with("executable on"))
        .unwrap();
    assert!(last.starts_with("executable on ur5: "), "{text}");
    // The logbook gains `feasible` and `g_min`; config.toml records every §10 setting.
    let log = std::fs::read_to_string(out.join("logbook.csv")).unwrap();
    assert!(
        log.starts_with("run,gen,nevals,min,max,avg,std,feasible,g_min\n"),
        "{log}"
    );
    assert_eq!(log.lines().nth(1).unwrap().split(',').count(), 9);
    let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(config.contains("ranking = \"strict\""), "{config}");
    assert!(config.contains("time_scale = 2.0"), "{config}");
    assert!(config.contains("floor = \"none\""), "{config}");
    // summary.json and playback.json have the report and the verdict.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_feasibility_object(&summary["feasibility"], "summary.json");
    assert_eq!(summary["feasibility"]["time_scale"], 2.0);
    assert!(summary["verdict"]
        .as_str()
        .unwrap()
        .starts_with("executable on ur5: "));
    let playback: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("playback.json")).unwrap()).unwrap();
    assert_feasibility_object(&playback["feasibility"], "playback.json");
    // Playback reports the frames at the recorded k, and plays the retimed samples (§14,
    // `follow` by default) at the motion's rate.
    assert_eq!(playback["feasibility"]["time_scale"], 2.0);
    assert_eq!(playback["fps"], 120.0);
    assert_eq!(playback["retime"]["mode"], "follow");
    assert!(
        playback["retime"]["robot_s"].as_f64().unwrap()
            >= playback["retime"]["performer_s"].as_f64().unwrap()
    );
    assert!(playback["verdict"]
        .as_str()
        .unwrap()
        .starts_with("executable on ur5: "));

    // evaluate --json: the object exactly; the text ends with the verdict line.
    let best = out.join("best.json");
    let json = common::ok(&[
        "evaluate",
        &m,
        "--markers",
        "arm4",
        "--weights",
        best.to_str().unwrap(),
        "--json",
    ]);
    let doc: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_feasibility_object(&doc["feasibility"], "evaluate --json");
    let g = doc["feasibility"]["G"].as_f64().unwrap();
    assert_eq!(doc["feasibility"]["feasible"], g <= 1e-9);
    let text = common::ok(&[
        "evaluate",
        &m,
        "--markers",
        "arm4",
        "--weights",
        best.to_str().unwrap(),
    ]);
    assert!(
        text.trim_end()
            .lines()
            .last()
            .unwrap()
            .starts_with("executable on ur5: "),
        "{text}"
    );
}

#[test]
fn bad_feasibility_options_are_refused_by_name() {
    let m = motion();
    for (args, want) in [
        (vec!["--feasibility", "lenient"], "feasibility"),
        (vec!["--feasibility", "penalty:-1"], "penalty"),
        (vec!["--constraints", "pos,speed"], "speed"),
        (vec!["--time-scale", "0.5"], "time-scale"),
        (vec!["--floor", "1e300"], "floor"),
    ] {
        let mut all = vec!["evaluate", m.as_str(), "--markers", "arm6", "--one-to-one"];
        all.extend(&args);
        let err = common::fails(&all);
        assert!(err.contains(want), "{args:?}: {err}");
    }
}
