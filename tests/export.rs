//! §11 trajectories out: resampling of known trajectories at 125 and 500 Hz, `--time-scale
//! auto` leaves no velocity or acceleration violation by construction, the ROS 2 YAML parses
//! with one point per sample and increasing time_from_start, the URScript passes a small
//! grammar check, export refuses what the arm cannot execute (unless --force), and `retarget`
//! applies a W to another take.

mod common;

use std::f64::consts::FRAC_PI_2;
use std::path::Path;
use std::process::Command;

use common::fixture;
use mocap_retarget::export::{auto_time_scale, resample, ExportFormat};
use mocap_retarget::feasibility::{feasibility, FeasibilityParams};
use mocap_retarget::robot::Robot;
use yaml_rust2::YamlLoader;

const HOME: [f64; 6] = [0.0, -FRAC_PI_2, 0.0, -FRAC_PI_2, 0.0, 0.0];

fn names() -> Vec<String> {
    Robot::preset("ur5").unwrap().joint_names()
}

/// Joint m moves linearly: θ_m(t) = home_m + (m + 1)·0.1·t, at 120 Hz for 1 s (121 frames).
fn linear(fps: f64, frames: usize) -> Vec<f64> {
    (0..frames)
        .flat_map(|t| (0..6).map(move |m| HOME[m] + (m + 1) as f64 * 0.1 * t as f64 / fps))
        .collect()
}

#[test]
fn resampling_a_known_trajectory_at_125_and_500_hz() {
    let fps = 120.0;
    let angles = linear(fps, 121);
    for rate in [125.0, 500.0] {
        let r = resample(&names(), &angles, fps, 1.0, rate).unwrap();
        // t_end = 1 s: samples k = 0 … ⌊1 · rate⌋.
        assert_eq!(r.time_s.len(), rate as usize + 1, "{rate} Hz");
        for (k, t) in r.time_s.iter().enumerate() {
            assert!((t - k as f64 / rate).abs() < 1e-15);
            for (m, home) in HOME.iter().enumerate() {
                let want = home + (m + 1) as f64 * 0.1 * t;
                assert!(
                    (r.positions_rad[k][m] - want).abs() < 1e-12,
                    "{rate} Hz k {k}"
                );
                // numpy.gradient of a line is exact, at the ends too.
                let v = r.velocities_rad_s[k][m];
                assert!(
                    (v - (m + 1) as f64 * 0.1).abs() < 1e-9,
                    "{rate} Hz k {k}: {v}"
                );
            }
        }
    }
    // K = 2: the same motion over 2 s at half the speed.
    let r = resample(&names(), &angles, fps, 2.0, 125.0).unwrap();
    assert_eq!(r.time_s.len(), 251);
    assert!((r.positions_rad[250][0] - (HOME[0] + 0.1)).abs() < 1e-12);
    assert!((r.velocities_rad_s[100][5] - 0.3).abs() < 1e-9);

    // A non-linear trajectory is interpolated linearly between frames: frames at 10 Hz of
    // θ = t², sampled at 25 Hz; t = 0.14 lies 40 % of the way from frame 1 (0.01) to 2 (0.04).
    let sq: Vec<f64> = (0..11)
        .flat_map(|t| {
            let s = t as f64 / 10.0;
            [s * s, 0.0, 0.0, 0.0, 0.0, 0.0]
        })
        .collect();
    let r = resample(&names(), &sq, 10.0, 1.0, 25.0).unwrap();
    assert_eq!(r.time_s.len(), 26);
    let k = 3; // 0.12 s: 20 % from frame 1 to frame 2
    assert!((r.positions_rad[k][0] - (0.01 + 0.2 * 0.03)).abs() < 1e-12);
    assert!(
        (r.positions_rad[25][0] - 1.0).abs() < 1e-12,
        "ends on the last frame"
    );
    assert!(resample(&names(), &sq, 10.0, 1.0, 0.0).is_err());
    assert!(resample(&names(), &sq, 10.0, 1.0, f64::NAN).is_err());
}

#[test]
fn auto_time_scale_leaves_no_velocity_or_acceleration_violation() {
    let ur5 = Robot::preset("ur5").unwrap();
    let fps = 100.0;
    // Joint 1 swings ±1 rad at 2 Hz (peak 12.6 rad/s, 158 rad/s²), far past vmax and amax.
    let angles: Vec<f64> = (0..200)
        .flat_map(|t| {
            let s = t as f64 / fps;
            let mut q = HOME;
            q[0] = (2.0 * std::f64::consts::PI * 2.0 * s).sin();
            q
        })
        .collect();
    let at = |k: f64| {
        let p = FeasibilityParams {
            time_scale: k,
            ..Default::default()
        };
        feasibility(&ur5, &angles, fps, &p)
    };
    let f1 = at(1.0);
    assert!(f1.vel.frames > 0 && f1.acc.frames > 0, "{f1:?}");
    let k = auto_time_scale(&ur5, &angles, fps);
    assert!(k > 3.0, "K = {k}");
    let fk = at(k);
    assert_eq!((fk.vel.frames, fk.acc.frames), (0, 0), "K = {k}: {fk:?}");
    assert!(fk.feasible, "{fk:?}");
    // The smallest such K: a little faster and a limit is crossed again.
    let faster = at(k * 0.99);
    assert!(faster.vel.frames + faster.acc.frames > 0);
    // A trajectory within every limit needs no slowing down.
    assert_eq!(auto_time_scale(&ur5, &HOME.repeat(10), fps), 1.0);
}

#[test]
fn ros2_yaml_parses_with_one_point_per_sample_and_increasing_time() {
    let fps = 120.0;
    let r = resample(&names(), &linear(fps, 121), fps, 1.0, 125.0).unwrap();
    let text = r.render(ExportFormat::Ros2).unwrap();
    let docs = YamlLoader::load_from_str(&text).expect("valid YAML");
    let doc = &docs[0];
    let joints: Vec<&str> = doc["joint_names"]
        .as_vec()
        .unwrap()
        .iter()
        .map(|j| j.as_str().unwrap())
        .collect();
    assert_eq!(joints, names());
    let points = doc["points"].as_vec().unwrap();
    assert_eq!(points.len(), 126);
    let mut last = -1.0;
    for (k, p) in points.iter().enumerate() {
        let positions = p["positions"].as_vec().unwrap();
        let velocities = p["velocities"].as_vec().unwrap();
        assert_eq!((positions.len(), velocities.len()), (6, 6));
        let pos0 = positions[0].as_f64().unwrap();
        assert!((pos0 - r.positions_rad[k][0]).abs() < 1e-8);
        let t = &p["time_from_start"];
        let time = t["sec"].as_i64().unwrap() as f64 + t["nanosec"].as_i64().unwrap() as f64 * 1e-9;
        assert!(time > last, "point {k}: {time} after {last}");
        assert!((time - k as f64 / 125.0).abs() < 1e-9);
        last = time;
    }
    assert_eq!(doc["header"]["stamp"]["sec"].as_i64(), Some(0));
}

/// A small grammar of the URScript export: `def name():`, `movej(q, a=…, v=…)`, one
/// `servoj(q, 0, 0, t, lookahead, gain)` per sample, `stopj(a)`, `end`; q a list of six numbers
/// with six decimals.
fn check_urscript(text: &str, samples: usize, dt: f64) {
    let lines: Vec<&str> = text
        .lines()
        .filter(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty())
        .collect();
    assert_eq!(lines[0], "def mocap_retarget():");
    assert_eq!(*lines.last().unwrap(), "end");
    let call = |line: &str, name: &str| -> Vec<String> {
        let body = line
            .trim()
            .strip_prefix(&format!("{name}("))
            .and_then(|b| b.strip_suffix(')'))
            .unwrap_or_else(|| panic!("not a {name}(…) call: {line}"));
        // Split on commas outside the [ … ] list.
        let (mut depth, mut cur, mut out) = (0, String::new(), vec![]);
        for c in body.chars() {
            match c {
                '[' => depth += 1,
                ']' => depth -= 1,
                ',' if depth == 0 => {
                    out.push(cur.trim().to_string());
                    cur.clear();
                    continue;
                }
                _ => {}
            }
            cur.push(c);
        }
        out.push(cur.trim().to_string());
        out
    };
    let joints = |q: &str| {
        let inner = q
            .strip_prefix('[')
            .and_then(|q| q.strip_suffix(']'))
            .unwrap();
        let v: Vec<&str> = inner.split(", ").collect();
        assert_eq!(v.len(), 6, "{q}");
        for x in v {
            assert_eq!(
                x.split('.').nth(1).map(str::len),
                Some(6),
                "six decimals: {x}"
            );
            x.parse::<f64>().unwrap();
        }
    };
    let movej = call(lines[1], "movej");
    joints(&movej[0]);
    assert_eq!(movej[1..], ["a=1.4", "v=1.05"]);
    let servos = &lines[2..lines.len() - 2];
    assert_eq!(servos.len(), samples);
    for s in servos {
        let a = call(s, "servoj");
        assert_eq!(a.len(), 6, "{s}");
        joints(&a[0]);
        assert_eq!((a[1].as_str(), a[2].as_str()), ("0", "0"));
        assert!((a[3].parse::<f64>().unwrap() - dt).abs() < 1e-6, "{s}");
        assert_eq!((a[4].as_str(), a[5].as_str()), ("0.1", "300"));
    }
    assert_eq!(call(lines[lines.len() - 2], "stopj"), ["2.0"]);
}

#[test]
fn urscript_has_one_servoj_per_sample_and_passes_the_grammar() {
    let fps = 120.0;
    for rate in [125.0, 500.0] {
        let r = resample(&names(), &linear(fps, 121), fps, 1.0, rate).unwrap();
        let text = r.render(ExportFormat::Urscript).unwrap();
        check_urscript(&text, r.time_s.len(), 1.0 / rate);
    }
    let csv = resample(&names(), &linear(fps, 121), fps, 1.0, 125.0)
        .unwrap()
        .render(ExportFormat::Csv)
        .unwrap();
    assert!(csv.starts_with("time_s,shoulder_pan_joint_rad,"));
    assert!(csv
        .lines()
        .next()
        .unwrap()
        .ends_with(",wrist_3_joint_rad_s"));
    assert_eq!(csv.lines().count(), 127);
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mocap-retarget"))
}

fn run(args: &[&str]) -> (bool, String, String) {
    let out = bin().args(args).output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn ok(args: &[&str]) -> String {
    let (good, stdout, stderr) = run(args);
    assert!(good, "{args:?} failed:\n{stderr}");
    stdout
}

fn read_config(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("config.toml")).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn export_refuses_what_the_arm_cannot_execute_and_auto_slows_it_down() {
    let dir = tempfile::tempdir().unwrap();
    // A bare trajectory.csv (robot ur5): joint 1 swings too fast for K = 1.
    let fps = 100.0;
    let mut csv = String::from("frame,time_s");
    for n in names() {
        csv.push_str(&format!(",{n}_rad"));
    }
    csv.push('\n');
    for t in 0..200 {
        let s = t as f64 / fps;
        let mut q = HOME;
        q[0] = (2.0 * std::f64::consts::PI * 2.0 * s).sin();
        let row: Vec<String> = q.iter().map(|v| v.to_string()).collect();
        csv.push_str(&format!("{t},{s},{}\n", row.join(",")));
    }
    let traj = dir.path().join("trajectory.csv");
    std::fs::write(&traj, csv).unwrap();
    let out = dir.path().join("prog.script");
    let (good, _, err) = run(&[
        "export-trajectory",
        s(&traj),
        "--format",
        "urscript",
        "--out",
        s(&out),
    ]);
    assert!(!good && !out.exists());
    assert!(
        err.contains("refusing") && err.contains("velocity") && err.contains("acceleration"),
        "{err}"
    );
    assert!(!err.contains("panicked"));
    let (good, _, err) = run(&[
        "export-trajectory",
        s(&traj),
        "--format",
        "urscript",
        "--time-scale",
        "auto",
        "--rate",
        "125",
        "--out",
        s(&out),
    ]);
    assert!(good, "{err}");
    assert!(err.contains("time scale auto: K = "), "{err}");
    let text = std::fs::read_to_string(&out).unwrap();
    let servos = text
        .lines()
        .filter(|l| l.trim_start().starts_with("servoj("))
        .count();
    assert!(
        servos > 200,
        "slowed down and resampled at 125 Hz: {servos}"
    );
    // --force exports at K = 1 anyway, with a warning; `-` is stdout.
    let (good, yaml, err) = run(&[
        "export-trajectory",
        s(&traj),
        "--format",
        "ros2",
        "--force",
        "--out",
        "-",
    ]);
    assert!(good && err.contains("--force"), "{err}");
    assert_eq!(
        YamlLoader::load_from_str(&yaml).unwrap()[0]["points"]
            .as_vec()
            .unwrap()
            .len(),
        200
    );
    let (good, _, err) = run(&[
        "export-trajectory",
        s(&traj),
        "--format",
        "csv",
        "--time-scale",
        "fast",
        "--out",
        "-",
    ]);
    assert!(!good && err.contains("fast"), "{err}");
}

#[test]
fn retarget_applies_a_w_to_another_take_into_a_results_folder() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    ok(&[
        "optimize",
        s(&fixture("85_02.c3d")),
        "--markers",
        "full20",
        "--pop",
        "16",
        "--tournament",
        "2",
        "--gens",
        "2",
        "--runs",
        "1",
        "--silent",
        "--no-report",
        "--out",
        s(&a),
    ]);
    // The same take: the retargeted fitness is the optimisation's reference fitness.
    let same = dir.path().join("same");
    let doc: serde_json::Value = serde_json::from_str(&ok(&[
        "retarget",
        s(&fixture("85_02.c3d")),
        "--weights",
        s(&a),
        "--out",
        s(&same),
        "--no-report",
        "--json",
    ]))
    .unwrap();
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("best.json")).unwrap()).unwrap();
    let want = best["overall"]["fitness_ref"].as_f64().unwrap();
    assert!(
        (doc["fitness"].as_f64().unwrap() - want).abs() <= 1e-9 * want,
        "{doc}"
    );
    // Another take (HDM05, also full20 labels): a complete folder that playback and export
    // take as they take an optimisation's.
    let b = dir.path().join("b");
    let text = ok(&[
        "retarget",
        s(Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("data/HDM_mm_01-02_03_120.c3d")
            .as_path()),
        "--weights",
        s(&a.join("best.json")),
        "--out",
        s(&b),
        "--time-scale",
        "2",
    ]);
    assert!(
        text.trim_end()
            .lines()
            .last()
            .unwrap()
            .starts_with("executable on ur5: "),
        "{text}"
    );
    for f in [
        "config.toml",
        "best.json",
        "trajectory.csv",
        "summary.json",
        "viewer.html",
        "joint_angles.svg",
    ] {
        assert!(b.join(f).is_file(), "{f}");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(b.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["kind"], "retarget");
    assert_eq!(summary["feasibility"]["time_scale"], 2.0);
    // The §10 options override the recorded ones: no floor, only pos counted in G.
    let c = dir.path().join("c");
    let doc: serde_json::Value = serde_json::from_str(&ok(&[
        "retarget",
        s(&fixture("85_02.c3d")),
        "--weights",
        s(&a),
        "--out",
        s(&c),
        "--no-floor",
        "--constraints",
        "pos",
        "--no-report",
        "--json",
    ]))
    .unwrap();
    assert_eq!(doc["feasibility"]["floor"]["frames"], 0);
    let pos = doc["feasibility"]["pos"]["mean"].as_f64().unwrap();
    assert!(
        (doc["feasibility"]["G"].as_f64().unwrap() - pos).abs() < 1e-12,
        "{doc}"
    );
    assert!(read_config(&c).contains("floor = \"none\""));
    assert_eq!(summary["frames"], 3990);
    ok(&["playback", s(&b), "--json"]);
    ok(&[
        "export-trajectory",
        s(&b),
        "--format",
        "json",
        "--force",
        "--out",
        s(&dir.path().join("t.json")),
    ]);
    // An existing folder is refused; --force replaces it.
    let (good, _, err) = run(&[
        "retarget",
        s(&fixture("85_02.c3d")),
        "--weights",
        s(&a),
        "--out",
        s(&same),
    ]);
    assert!(!good && !err.contains("panicked"), "{err}");
    ok(&[
        "retarget",
        s(&fixture("85_02.c3d")),
        "--weights",
        s(&a),
        "--out",
        s(&same),
        "--force",
        "--no-report",
    ]);
}
