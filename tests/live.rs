//! Live (§17): the per-frame mapping against the offline one, and the online limiter's
//! commands against the §14 checks, on the bundled walk.

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use common::{fixture, ok, s};
use mocap_retarget::export::Samples;
use mocap_retarget::live::{Applied, Limiter, Mapping, Step};
use mocap_retarget::mocap::filter::LowPass;
use mocap_retarget::mocap::Prepared;
use mocap_retarget::results::{ResultFile, RunConfig};

const WALK: &str = "HDM_mm_01-02_03_120.c3d";

/// A short optimisation of the walk (full20, θ̂ = Wθ + b, `extra` options) into a folder kept
/// for the test binary's life.
fn results(name: &str, extra: &[&str]) -> PathBuf {
    static ROOT: OnceLock<tempfile::TempDir> = OnceLock::new();
    static MAKING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let root = ROOT.get_or_init(|| tempfile::tempdir().unwrap());
    let out = root.path().join(name);
    let _one_at_a_time = MAKING.lock().unwrap_or_else(|e| e.into_inner());
    if !out.join("best.json").is_file() {
        let walk = fixture(WALK);
        let mut args = vec![
            "optimize",
            s(&walk),
            "--markers",
            "full20",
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
        ];
        args.extend_from_slice(extra);
        ok(&args);
    }
    out
}

/// The filtered (§17: no gaps left) take's frames as a source delivers them: per frame, every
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
    let dir = results("plain", &[]);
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
    let dir = results("filtered", &["--angle-filter", "0.1"]);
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
fn limiter_commands_pass_every_section14_check_on_the_walk() {
    let dir = results("filtered", &["--angle-filter", "0.1"]);
    let mapping = Mapping::load(&dir).unwrap();
    let (labels, fps, frames) = frames_of(&fixture(WALK));
    let mut bound = mapping.bind(&labels, None, fps).unwrap();
    let robot = mapping.robot.clone();
    let m = robot.dof();
    let rate = 500.0;
    let home: Vec<f64> = robot.joints.iter().map(|j| j.home).collect();
    let mut lim = Limiter::new(&robot, rate, 1.0, mapping.floor, &home).unwrap();
    let (mut target, mut prev) = (vec![0.0; m], vec![f64::NAN; m]);
    let mut vel = vec![0.0; m];
    let mut positions = lim.position().to_vec();
    let cycles = (frames.len() as f64 / fps * rate) as usize;
    let mut next = 0;
    let mut kinds = std::collections::HashMap::new();
    for k in 0..cycles {
        let now = k as f64 / rate;
        while next < frames.len() && next as f64 / fps <= now {
            bound.apply(&frames[next], next as f64 / fps, &mut target);
            for i in 0..m {
                vel[i] = if prev[i].is_nan() {
                    0.0
                } else {
                    (target[i] - prev[i]) * fps
                };
            }
            prev.copy_from_slice(&target);
            next += 1;
        }
        *kinds
            .entry(format!("{:?}", lim.step(Some((&target, &vel)))))
            .or_insert(0) += 1;
        positions.extend_from_slice(lim.position());
    }
    let n = positions.len() / m;
    let samples = Samples {
        dof: m,
        rate_hz: rate,
        time_s: (0..n).map(|k| k as f64 / rate).collect(),
        performer_s: (0..n).map(|k| k as f64 / rate).collect(),
        positions: positions.clone(),
        velocities: vec![0.0; n * m],
        accelerations: vec![0.0; n * m],
    };
    let c = samples.check(&robot, 1.0, mapping.floor);
    eprintln!(
        "{kinds:?} {:?} vel {:.3} acc {:?} jerk {:?}",
        c.counts,
        c.max_vel_ratio(),
        c.max_acc_ratio(),
        c.max_jerk_ratio()
    );
    assert!(c.failing().is_empty(), "{:?}", c.counts);
    let _ = Step::Follow;
}
