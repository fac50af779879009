//! Contract: the results-folder format round-trips (every typed file reads back what was
//! written), and a [`ResultsDir`] can never be seen half-written or mixed: a second writer is
//! refused at once naming the holder, an existing folder is refused unless resumed or
//! replaced, the staging folder is published in one step, stale temporary files are removed,
//! and a symlinked target is written through.

mod common;

use std::collections::BTreeMap;

use mocap_retarget::fitness::{FitnessParams, Metrics, TermMeans};
use mocap_retarget::mocap::AngleMode;
use mocap_retarget::optim::{GenRecord, RunResult};
use mocap_retarget::results::{
    Best, Existing, Lock, Logbook, OneToOneSummary, OptimizeSummary, ResultFile, ResultsDir,
    RunBest, Summary, TrajectoryFile,
};
use mocap_retarget::robot::Robot;
use mocap_retarget::Error;

fn metrics() -> Metrics {
    Metrics {
        mse_pos_mm2: 12.5,
        rmse_pos_mm: 12.5f64.sqrt(),
        mse_qom_rad2: 0.25,
        max_abs_joint_rad: 3.5,
        outside_limits: vec![0.0, 0.5],
        motion_path_ratio: 0.39,
        motion_speed_corr: 0.675,
    }
}

#[test]
fn typed_files_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let run = RunBest {
        run: 1,
        seed: 8,
        fitness: 1.5,
        fitness_ref: 1.500001,
        terms: TermMeans(vec![("D", 1.0), ("V", 0.5), ("E", 0.0)]),
        weights: vec![vec![0.1, -0.2], vec![1e-300, 7.0]],
        root_offset: Some([0.0, 0.1, 0.5]),
        metrics: metrics(),
    };
    let best = Best {
        program: "mocap-retarget".into(),
        version: "0".into(),
        seed: 7,
        motion: "walk.c3d".into(),
        marker_set: "arm2".into(),
        markers: vec!["rshoulder".into(), "rwrist".into()],
        pairs: vec![(0, 0), (2, 1)],
        angles: AngleMode::Z,
        robot: Robot::preset("ur5").unwrap(),
        fitness: FitnessParams::default(),
        backend: "cpu".into(),
        mapping: Default::default(),
        weights: run.weights.clone(),
        root_offset: Some([0.0, 0.1, 0.5]),
        overall: run.clone(),
        runs: vec![run],
    };
    best.write(d).unwrap();
    assert_eq!(Best::read(d).unwrap(), best);

    let opt = Summary::Optimize(OptimizeSummary {
        motion: "walk.c3d".into(),
        marker_set: "full20".into(),
        fitness: "ejdm".into(),
        optimizer: "ga".into(),
        backend: "cpu".into(),
        pop: 300,
        gens: 50,
        seed: 0,
        over_runs: mocap_retarget::optim::Summary {
            runs: 3,
            avg_min: 1.0,
            avg_max: 2.0,
            avg_avg: 1.5,
            avg_std: 0.1,
            best: 0.9,
            best_run: 2,
        },
        frames: 3990,
        filled_samples: BTreeMap::from([("LASI".to_string(), 3usize)]),
        wall_s: 6.0,
        s_per_generation: 0.04,
        feasibility: Some(mocap_retarget::feasibility::summarize(
            &[[0.0, 0.5, 0.0, 0.0, 0.25], [0.0; 5]],
            &Default::default(),
        )),
        verdict: Some(
            "executable on ur5: NO — velocity 1/2 frames, self-collision 1/2 frames".into(),
        ),
        metrics: Some(metrics()),
        sweep: None,
        affine_start: None,
    });
    opt.write(d).unwrap();
    assert_eq!(Summary::read(d).unwrap(), opt);
    let one = Summary::OneToOne(OneToOneSummary {
        kind: "one-to-one".into(),
        motion: "walk.c3d".into(),
        marker_set: "arm6".into(),
        terms: TermMeans(vec![("D", 3.0), ("V", 0.25), ("E", 1.0)]),
        metrics: metrics(),
    });
    one.write(d).unwrap();
    assert_eq!(Summary::read(d).unwrap(), one);
    // A retarget summary reads back as itself, not as the one-to-one kind its fields include.
    let ur5 = Robot::preset("ur5").unwrap();
    let h = std::f64::consts::FRAC_PI_2;
    let home = [0.0, -h, 0.0, -h, 0.0, 0.0];
    let angles: Vec<f64> = (0..60)
        .flat_map(|t| {
            let mut q = home;
            q[0] = 0.01 * t as f64;
            q
        })
        .collect();
    let retimed = mocap_retarget::export::retime(
        &ur5,
        &angles,
        60.0,
        &mocap_retarget::export::RetimeOptions {
            mode: mocap_retarget::export::Retime::Follow,
            rate_hz: 125.0,
            margin: 1.0,
            floor: Some(0.0),
            ending: mocap_retarget::export::Ending::Exact,
        },
    )
    .unwrap();
    let retarget = Summary::Retarget(mocap_retarget::results::RetargetSummary {
        kind: "retarget".into(),
        motion: "other.c3d".into(),
        weights_from: "walk/best.json".into(),
        marker_set: "full20".into(),
        robot: "ur5".into(),
        fitness_kind: "ejdm".into(),
        fitness: 139.0,
        terms: TermMeans(vec![("D", 120.0), ("V", 19.0), ("E", 0.0)]),
        metrics: metrics(),
        feasibility: mocap_retarget::feasibility::summarize(&[[0.0; 5]; 2], &Default::default()),
        frames_verdict: "executable on ur5: yes".into(),
        retime: retimed.report,
        verdict: "executable on ur5: yes".into(),
        frames: 60,
    });
    retarget.write(d).unwrap();
    assert_eq!(Summary::read(d).unwrap(), retarget);

    let row = |run, gen, min: f64| GenRecord {
        run,
        gen,
        nevals: 4,
        min,
        max: f64::INFINITY,
        avg: 2.0 / 3.0,
        std: 0.1,
        ngrads: None,
        feasible: None,
        g_min: None,
    };
    let results = vec![
        RunResult {
            run: 0,
            seed: 0,
            logbook: vec![row(0, 0, 1.0), row(0, 1, 0.5)],
            best: vec![],
            best_fitness: 0.5,
        },
        RunResult {
            run: 1,
            seed: 1,
            logbook: vec![row(1, 0, 0.25)],
            best: vec![],
            best_fitness: 0.25,
        },
    ];
    Logbook::of(&results).write(d).unwrap();
    let back = Logbook::read(d).unwrap().rows;
    let all: Vec<GenRecord> = results.iter().flat_map(|r| r.logbook.clone()).collect();
    assert_eq!(back, all, "every f64 (and +∞) survives the CSV");

    let traj = TrajectoryFile::at_rate(
        120.0,
        vec!["shoulder".into(), "elbow".into()],
        vec![0.0, 1.0, 0.5, -1.0, 1e-17, 2.0],
    );
    traj.write(d).unwrap();
    let back = TrajectoryFile::read(d).unwrap();
    assert_eq!(back, traj);
    assert_eq!(back.fps(), 120.0);
}

#[test]
fn a_second_writer_is_refused_naming_the_holder() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("out");
    let first = ResultsDir::create(&target, Existing::Refuse).unwrap();
    let err = ResultsDir::create(&target, Existing::Replace).unwrap_err();
    match &err {
        Error::Locked { holder, .. } => {
            assert_eq!(holder, &format!("process {}", std::process::id()))
        }
        other => panic!("expected Locked, got {other}"),
    }
    assert!(err.to_string().contains("out"), "{err}");
    assert!(Lock::acquire(&target).is_err());
    drop(first);
    // Released with the writer: the next one gets it.
    let _again = ResultsDir::create(&target, Existing::Refuse).unwrap();
}

#[test]
fn publishing_is_one_step_and_existing_folders_need_a_flag() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("out");
    let run = ResultsDir::create(&target, Existing::Refuse).unwrap();
    std::fs::write(run.work().join("a.txt"), "first").unwrap();
    // A results folder (what --force may replace) has one of its marker files.
    std::fs::write(run.work().join("summary.json"), "{}").unwrap();
    std::fs::write(run.checkpoint(), "{}").unwrap();
    assert!(!target.exists(), "nothing is visible before publishing");
    assert_eq!(run.publish().unwrap(), target);
    assert_eq!(
        std::fs::read_to_string(target.join("a.txt")).unwrap(),
        "first"
    );
    assert!(!target.join("checkpoint.json").exists());
    assert!(!ResultsDir::work_path(&target).unwrap().exists());

    // An existing folder: refused by default, untouched.
    let err = ResultsDir::create(&target, Existing::Refuse).unwrap_err();
    assert!(matches!(err, Error::Exists { .. }), "{err}");
    assert!(err.to_string().contains("--force"), "{err}");
    // Replaced whole: a file of the first run never sits beside the second run's.
    let run = ResultsDir::create(&target, Existing::Replace).unwrap();
    std::fs::write(run.work().join("b.txt"), "second").unwrap();
    assert!(
        target.join("a.txt").exists(),
        "the old folder stays until publishing"
    );
    run.publish().unwrap();
    assert!(!target.join("a.txt").exists());
    assert_eq!(
        std::fs::read_to_string(target.join("b.txt")).unwrap(),
        "second"
    );
}

#[test]
fn resume_keeps_the_checkpoint_and_removes_stale_temporaries() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("out");
    let run = ResultsDir::create(&target, Existing::Refuse).unwrap();
    std::fs::write(run.checkpoint(), "progress").unwrap();
    std::fs::write(run.work().join(".best.json.4242.tmp"), "half").unwrap();
    let work = run.work().to_path_buf();
    drop(run); // as if killed
    let run = ResultsDir::create(&target, Existing::Resume).unwrap();
    assert_eq!(
        std::fs::read_to_string(run.checkpoint()).unwrap(),
        "progress"
    );
    assert!(!work.join(".best.json.4242.tmp").exists());
    drop(run);
    // A fresh run (not resumed) starts from an empty staging folder.
    let run = ResultsDir::create(&target, Existing::Refuse).unwrap();
    assert!(!run.checkpoint().exists());
}

#[cfg(unix)]
#[test]
fn a_symlinked_target_is_written_through() {
    let dir = tempfile::tempdir().unwrap();
    let real = dir.path().join("real");
    std::fs::create_dir(&real).unwrap();
    let link = dir.path().join("link");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    let run = ResultsDir::create(&link, Existing::Replace).unwrap();
    std::fs::write(run.work().join("a.txt"), "x").unwrap();
    run.publish().unwrap();
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(std::fs::read_to_string(link.join("a.txt")).unwrap(), "x");
}

#[test]
fn an_unwritable_target_fails_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plain-file");
    std::fs::write(&file, "").unwrap();
    // A path below a regular file can never be created.
    let err = ResultsDir::create(&file.join("out"), Existing::Refuse).unwrap_err();
    assert!(err.to_string().contains("plain-file"), "{err}");
}

/// A best.json from before the terms list (keys `mean_D`, `mean_V`, `mean_E`, one of them
/// `null` for a non-finite mean) reads back into the terms, in the list's order.
#[test]
fn term_means_read_from_their_keys() {
    let run: RunBest = serde_json::from_str(
        r#"{"run":0,"seed":1,"fitness":2.0,"fitness_ref":2.0,"mean_E":0.5,"mean_D":1.5,
            "mean_V":null,"weights":[[1.0]],"metrics":{"mse_pos_mm2":1.0,"rmse_pos_mm":1.0,
            "mse_qom_rad2":0.0,"max_abs_joint_rad":0.1,"outside_limits":[0.0]}}"#,
    )
    .unwrap();
    let names: Vec<&str> = run.terms.0.iter().map(|(n, _)| *n).collect();
    assert_eq!(names, ["D", "V", "E"]);
    assert_eq!(run.terms.get("D"), 1.5);
    assert!(run.terms.get("V").is_nan());
    let text = serde_json::to_string(&run).unwrap();
    assert!(
        text.contains(r#""mean_D":1.5"#) && text.contains(r#""mean_E":0.5"#),
        "{text}"
    );
}
