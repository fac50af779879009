//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod suite;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// The binary under test.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mocap-retarget"))
}

/// Runs the binary: (success, stdout, stderr).
pub fn run(args: &[&str]) -> (bool, String, String) {
    let out = bin().args(args).output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Runs the binary expecting success; returns stdout (the failure shows stderr).
pub fn ok(args: &[&str]) -> String {
    let (good, stdout, stderr) = run(args);
    assert!(good, "{args:?} failed:\n{stderr}");
    stdout
}

/// Runs the binary expecting a clean failure: no panic, and the `error: …` line that
/// `main` (or clap) prints for every error. Returns stderr.
pub fn fails(args: &[&str]) -> String {
    let (good, _, err) = run(args);
    assert!(!good, "{args:?} succeeded");
    assert!(!err.contains("panicked"), "{args:?} panicked:\n{err}");
    assert!(
        err.starts_with("error") || err.contains("error:"),
        "{args:?}: no error message:\n{err}"
    );
    err
}

/// Polls `done` every few milliseconds until it holds; panics naming `what` after `timeout`.
/// For a test that waits for another process (a file appearing, a line written), so it
/// neither sleeps a fixed time (flaky on a slow machine, slow on a fast one) nor hangs.
pub fn wait_until(what: &str, timeout: Duration, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(
            start.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The folder of the real recordings: `MOCAP_FIXTURES` when set, else ../shared/data/mocap
/// beside the repository (as CI lays it out).
pub fn fixtures_dir() -> PathBuf {
    std::env::var_os("MOCAP_FIXTURES").map_or_else(
        || PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/mocap")),
        PathBuf::from,
    )
}

/// Path of a file in [`fixtures_dir`]. Without that folder the test stops with one clear
/// message instead of a raw NotFound somewhere inside it.
pub fn fixture(name: &str) -> PathBuf {
    let dir = fixtures_dir();
    assert!(
        dir.is_dir(),
        "these tests read the real recordings in {}: run scripts/fetch-fixtures (it fetches \
         them from their source repositories and checks each file's hash), or set \
         MOCAP_FIXTURES to a folder holding them",
        dir.display()
    );
    dir.join(name)
}

/// The C3D fixtures that have a `.ref.json` beside them.
pub const C3D_FIXTURES: &[&str] = &[
    "HDM_mm_01-02_03_120.c3d",
    "85_02.c3d",
    "Vicon.c3d",
    "FunctionalWalk.c3d",
    "Eb015pi.c3d",
    "Eb015vr.c3d",
    "Eb015sr.c3d",
    "sub_labels.c3d",
];

/// Relative-or-absolute tolerance for [`assert_close`]: a value passes when its difference is
/// within `abs`, or within `rel` times the larger magnitude of the two.
#[derive(Debug, Clone, Copy)]
pub struct Tolerance {
    pub rel: f64,
    pub abs: f64,
}

impl Tolerance {
    pub const fn rel(rel: f64) -> Self {
        Tolerance { rel, abs: 0.0 }
    }
    pub const fn abs(abs: f64) -> Self {
        Tolerance { rel: 0.0, abs }
    }
}

/// Asserts every `actual[i]` is within tolerance of `expected[i]`, reporting the first index
/// that is not, with both values and their difference. Takes slices, vectors and arrays;
/// returns the largest difference (for tests that report how close they came).
pub fn assert_close(
    actual: impl AsRef<[f64]>,
    expected: impl AsRef<[f64]>,
    tol: Tolerance,
    what: &str,
) -> f64 {
    let (actual, expected) = (actual.as_ref(), expected.as_ref());
    assert_eq!(actual.len(), expected.len(), "{what}: lengths differ");
    let mut worst: f64 = 0.0;
    for (i, (&a, &e)) in actual.iter().zip(expected).enumerate() {
        let diff = (a - e).abs();
        let ok = diff <= tol.abs || diff <= tol.rel * e.abs().max(a.abs());
        assert!(
            ok || (a.is_nan() && e.is_nan()),
            "{what}[{i}]: actual {a} expected {e} (diff {diff:e}, rel {:e})",
            diff / e.abs().max(1e-300)
        );
        if !diff.is_nan() {
            worst = worst.max(diff);
        }
    }
    worst
}

/// [`assert_close`] for one value.
pub fn assert_near(actual: f64, expected: f64, tol: Tolerance, what: &str) {
    let diff = (actual - expected).abs();
    let ok = diff <= tol.abs || diff <= tol.rel * expected.abs().max(actual.abs());
    assert!(
        ok,
        "{what}: actual {actual} expected {expected} (diff {diff:e}, rel {:e})",
        diff / expected.abs().max(1e-300)
    );
}

/// Where a test writes files for a person to look at: the folder named by the environment
/// variable `var` (created if needed, kept), else a temporary folder removed with the guard.
pub fn out_dir(var: &str) -> (Option<tempfile::TempDir>, PathBuf) {
    match std::env::var_os(var) {
        Some(dir) => {
            std::fs::create_dir_all(&dir).unwrap();
            (None, PathBuf::from(dir))
        }
        None => {
            let tmp = tempfile::tempdir().unwrap();
            let path = tmp.path().to_path_buf();
            (Some(tmp), path)
        }
    }
}

use mocap_retarget::fitness::{FitnessParams, Problem};
use mocap_retarget::mocap::{FeatureOptions, LoadOptions, MarkerSet, Prepared};
use mocap_retarget::robot::{Joint, Robot};

/// A problem on a fixture file with a marker set preset and fitness parameters.
pub fn problem(file: &str, set: &str, params: FitnessParams, opts: FeatureOptions) -> Problem {
    let prepared = Prepared::load(&fixture(file), &LoadOptions::default()).unwrap();
    let robot = Robot::preset("ur5").unwrap();
    let set = MarkerSet::load(set).unwrap();
    let features = prepared.features(&set, &opts, robot.reach()).unwrap();
    Problem::new(robot, features, params).unwrap()
}

/// The preset `preset` with a seventh joint appended, named `PRESET+1`: the kernels and the
/// evaluators are not tied to six joints.
pub fn seven_dof(preset: &str) -> Robot {
    let mut r = Robot::preset(preset).unwrap();
    r.name = format!("{preset}+1");
    r.joints.push(Joint {
        d: 0.05,
        a: 0.04,
        alpha: 0.3,
        offset: 0.2,
        lo: -0.6,
        hi: 0.7,
        mass: 0.1,
        com: [0.0; 3],
        ..Default::default()
    });
    r.validate().unwrap();
    r
}

/// The first `frames` frames of `p` (keeps finite differences quick).
pub fn first_frames(mut p: Problem, frames: usize) -> Problem {
    let f = &mut p.features;
    let (n, cols) = (f.markers(), f.angle_columns());
    f.frames = frames;
    f.q.truncate(frames * n);
    f.qd.truncate(frames * n);
    f.theta.truncate(frames * cols);
    p
}

/// The Euclidean norm of `v`.
pub fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// |a − b| / |b| in the 2-norm (|b| below 1e-12 counts as 1e-12): how far a gradient is from
/// the one it should equal.
pub fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "rel_diff: lengths differ");
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    norm(&d) / norm(b).max(1e-12)
}

/// Central differences of `value` at `w`, step h.
pub fn central(w: &[f64], h: f64, value: impl Fn(&[f64]) -> f64) -> Vec<f64> {
    let mut x = w.to_vec();
    (0..w.len())
        .map(|i| {
            x[i] = w[i] + h;
            let up = value(&x);
            x[i] = w[i] - h;
            let down = value(&x);
            x[i] = w[i];
            (up - down) / (2.0 * h)
        })
        .collect()
}

/// P random genomes, uniform in [lo, hi], from a fixed seed (a tiny LCG keeps tests free of
/// the GA's generator).
pub fn random_genomes(p: usize, genes: usize, seed: u64, lo: f64, hi: f64) -> Vec<f64> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..p * genes)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            lo + (hi - lo) * ((s >> 11) as f64 / (1u64 << 53) as f64)
        })
        .collect()
}

use mocap_retarget::optim::{Checkpoint, CheckpointSink};

/// A checkpoint sink that saves every `.0` generations into `.1` (tests of resume).
pub struct Keep(pub usize, pub Vec<Checkpoint>);

impl CheckpointSink for Keep {
    fn every(&self) -> usize {
        self.0
    }
    fn save(&mut self, ck: &Checkpoint) -> mocap_retarget::Result<()> {
        self.1.push(ck.clone());
        Ok(())
    }
}

/// The bundled walk's file name among the fixtures.
pub const WALK: &str = "HDM_mm_01-02_03_120.c3d";

/// A short optimisation of the walk (full20 unless `extra` names `--markers`, θ̂ = Wθ + b,
/// CMA-ES, 600 evaluations, `extra` options) into a folder kept for the test binary's life, made once per name.
pub fn walk_results(name: &str, extra: &[&str]) -> PathBuf {
    static ROOT: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    static MAKING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let root = ROOT.get_or_init(|| tempfile::tempdir().unwrap());
    let out = root.path().join(name);
    let _one_at_a_time = MAKING.lock().unwrap_or_else(|e| e.into_inner());
    if !out.join("best.json").is_file() {
        let walk = fixture(WALK);
        let mut args = vec!["optimize", s(&walk)];
        if !extra.contains(&"--markers") {
            args.extend(["--markers", "full20"]);
        }
        args.extend([
            "--bias",
            "--feasibility",
            "strict",
            "--time-scale",
            "2",
            "--optimizer",
            "cmaes",
            "--sigma0",
            "0.05",
            "--evals",
            "600",
            "--runs",
            "1",
            "--backend",
            "cpu",
            "--quiet",
            "--no-report",
            "--out",
            s(&out),
        ]);
        args.extend_from_slice(extra);
        ok(&args);
    }
    out
}
