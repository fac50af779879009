//! §14 on the bundled walk, through the binary as a user runs it: the demo's executable mapping
//! (CMA-ES, --bias --angle-filter 0.1 --time-scale 2 --feasibility strict) exported at 125 and
//! 500 Hz with `follow` and `uniform:auto` has every sample within vmax and amax by finite
//! differences of the file itself, and `follow` lasts at most 1 % longer than the independent
//! TOPP-RA's 34.37 s; the geometry-only route (`--constraints pos,floor,coll`, then `follow`)
//! is executable in playback, lasts at most 1.15× the performer and keeps motion_path_ratio
//! ≥ 0.45.

mod common;

use std::path::{Path, PathBuf};

use common::{run, s};
use mocap_retarget::robot::Robot;

fn walk() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/HDM_mm_01-02_03_120.c3d")
}

/// Runs the binary, which must succeed: (stdout, stderr).
fn ok(args: &[&str]) -> (String, String) {
    let (good, o, e) = run(args);
    assert!(good, "{args:?}:\n{e}");
    (o, e)
}

/// The demo's executable optimisation, with `extra` options, into `out`.
fn optimize(out: &Path, extra: &[&str]) {
    let walk = walk();
    let mut args = vec![
        "optimize",
        s(&walk),
        "--markers",
        "full20",
        "--fitness",
        "ejdm",
        "--bias",
        "--angle-filter",
        "0.1",
        "--feasibility",
        "strict",
        "--optimizer",
        "cmaes",
        "--sigma0",
        "0.05",
        "--evals",
        "6000",
        "--runs",
        "1",
        "--no-report",
        "--silent",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    ok(&args);
}

/// Exports `dir` as json and returns (duration, performer duration, max |v|/vmax, max |a|/amax)
/// from finite differences of the file's own samples.
fn exported(dir: &Path, retime: &str, rate: &str) -> (f64, f64, f64, f64) {
    let file = dir.join(format!("{}-{rate}.json", retime.replace(':', "_")));
    ok(&[
        "export-trajectory",
        s(dir),
        "--format",
        "json",
        "--retime",
        retime,
        "--rate",
        rate,
        "--out",
        s(&file),
    ]);
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    let t: Vec<f64> = doc["time_s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let q: Vec<Vec<f64>> = doc["positions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        })
        .collect();
    let ur5 = Robot::preset("ur5").unwrap();
    let (mut v_max, mut a_max) = (0.0f64, 0.0f64);
    for k in 1..t.len() - 1 {
        for (j, joint) in ur5.joints.iter().enumerate() {
            let v0 = (q[k][j] - q[k - 1][j]) / (t[k] - t[k - 1]);
            let v1 = (q[k + 1][j] - q[k][j]) / (t[k + 1] - t[k]);
            let a = 2.0 * (v1 - v0) / (t[k + 1] - t[k - 1]);
            v_max = v_max.max(v1.abs() / joint.vmax);
            a_max = a_max.max(a.abs() / joint.amax.unwrap());
        }
    }
    let performer = doc["retime"]["performer_s"].as_f64().unwrap();
    (*t.last().unwrap(), performer, v_max, a_max)
}

#[test]
fn the_walks_executable_mapping_exports_within_every_limit_at_the_performers_tempo() {
    let tmp = tempfile::tempdir().unwrap();
    let exe = tmp.path().join("exe");
    optimize(&exe, &["--time-scale", "2"]);
    for rate in ["125", "500"] {
        let (follow, performer, v, a) = exported(&exe, "follow", rate);
        assert!((performer - 33.241).abs() < 0.01, "{performer}");
        assert!(
            v <= 1.0 + 1e-6 && a <= 1.0 + 1e-6,
            "follow {rate} Hz: {v} {a}"
        );
        assert!(follow <= 34.37 * 1.01, "follow {rate} Hz lasts {follow} s");
        assert!(follow >= performer);
        let (uniform, _, v, a) = exported(&exe, "uniform:auto", rate);
        assert!(
            v <= 1.0 + 1e-6 && a <= 1.0 + 1e-6,
            "uniform {rate} Hz: {v} {a}"
        );
        assert!(
            uniform > 1.5 * follow,
            "uniform:auto {uniform} s, follow {follow} s"
        );
    }
}

#[test]
fn the_geometry_only_route_is_executable_after_follow_and_keeps_half_the_motion() {
    let tmp = tempfile::tempdir().unwrap();
    let geo = tmp.path().join("geo");
    optimize(&geo, &["--constraints", "pos,floor,coll"]);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(geo.join("summary.json")).unwrap()).unwrap();
    let text = summary.to_string();
    let ratio = find_number(&summary, "motion_path_ratio").unwrap_or_else(|| panic!("{text}"));
    assert!(ratio >= 0.45, "motion_path_ratio {ratio}");
    let (out, _) = ok(&["playback", s(&geo)]);
    assert!(out.trim_end().ends_with("executable on ur5: yes"), "{out}");
    let (follow, performer, v, a) = exported(&geo, "follow", "500");
    assert!(v <= 1.0 + 1e-6 && a <= 1.0 + 1e-6, "{v} {a}");
    assert!(follow <= 1.15 * performer, "{follow} s for {performer} s");
}

/// The first number under `key` anywhere in `doc`.
fn find_number(doc: &serde_json::Value, key: &str) -> Option<f64> {
    match doc {
        serde_json::Value::Object(m) => m
            .get(key)
            .and_then(serde_json::Value::as_f64)
            .or_else(|| m.values().find_map(|v| find_number(v, key))),
        serde_json::Value::Array(a) => a.iter().find_map(|v| find_number(v, key)),
        _ => None,
    }
}

/// A short take whose `follow` law first missed by 1.5 % at 500 Hz (one sample of wrist 2
/// where ṡ ≤ 1 binds, so tightening the limits by the excess alone did not converge): every
/// controller rate now passes without --force.
#[test]
fn follow_passes_its_checks_at_every_controller_rate_on_another_take() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("arm4");
    let motion = common::fixture("85_02.c3d");
    ok(&[
        "optimize",
        s(&motion),
        "--markers",
        "arm4",
        "--fitness",
        "euclidean",
        "--bias",
        "--feasibility",
        "strict",
        "--optimizer",
        "cmaes",
        "--sigma0",
        "0.05",
        "--evals",
        "2000",
        "--runs",
        "1",
        "--no-report",
        "--silent",
        "--out",
        s(&out),
    ]);
    for rate in ["125", "250", "500", "1000"] {
        let (_, performer, v, a) = exported(&out, "follow", rate);
        assert!(v <= 1.0 + 1e-6 && a <= 1.0 + 1e-6, "{rate} Hz: {v} {a}");
        assert!(performer > 6.0);
    }
}
