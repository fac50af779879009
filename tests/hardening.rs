//! Fail closed (issue 21): what is read from disk is checked like what is typed, nothing unsafe
//! reaches a controller file, inputs are bounded. One regression test per class the red-team
//! found; each failed on the main before the fix.

mod common;

use std::path::{Path, PathBuf};
use std::time::Instant;

use common::{bin, fails, fixture, run, s};
use mocap_retarget::feasibility::{feasibility, FeasibilityParams};
use mocap_retarget::robot::{Origin, Robot};

/// A one-joint URDF with `joint` as the movable joint's XML.
fn urdf(joint: &str) -> String {
    format!(
        r#"<robot name="r"><link name="base"/><link name="l1"><inertial><mass value="1"/>
<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
{joint}</robot>"#
    )
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn joint_names_that_would_break_a_controller_file_are_refused_naming_the_joint() {
    let dir = tempfile::tempdir().unwrap();
    // A newline would put its own statement line into URScript; a quote breaks YAML; a comma
    // the CSV header.
    for name in [
        "a&#10;textmsg(&quot;pwned&quot;)",
        "it&apos;s",
        "a,b",
        "a b",
    ] {
        let text = urdf(&format!(
            r#"<joint name="{name}" type="revolute"><parent link="base"/><child link="l1"/>
<axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="10"/></joint>"#
        ));
        let path = write(dir.path(), "r.urdf", &text);
        let e = Robot::load(s(&path)).unwrap_err().to_string();
        assert!(
            e.contains("joint name") && e.contains("joint 1"),
            "{name}: {e}"
        );
    }
    // A link name with a control character (a tab; it reaches messages and --tip).
    let text = urdf(
        r#"<joint name="j" type="continuous"><parent link="base"/><child link="l1"/></joint>"#,
    )
    .replace("<link name=\"l1\">", "<link name=\"l1&#9;x\">")
    .replace("<child link=\"l1\"/>", "<child link=\"l1&#9;x\"/>");
    let e = Robot::load(s(&write(dir.path(), "r.urdf", &text)))
        .unwrap_err()
        .to_string();
    assert!(e.contains("link name"), "{e}");
    let long = "j".repeat(65);
    let text = urdf(&format!(
        r#"<joint name="{long}" type="continuous"><parent link="base"/><child link="l1"/></joint>"#
    ));
    let e = Robot::load(s(&write(dir.path(), "r.urdf", &text)))
        .unwrap_err()
        .to_string();
    assert!(e.contains("longer than 64"), "{e}");
}

#[test]
fn a_continuous_joint_without_limit_loads_with_the_default_velocity_and_effort() {
    let dir = tempfile::tempdir().unwrap();
    let text = urdf(
        r#"<joint name="spin" type="continuous"><parent link="base"/><child link="l1"/>
<axis xyz="0 0 1"/></joint>"#,
    );
    let r = Robot::load(s(&write(dir.path(), "r.urdf", &text))).unwrap();
    assert_eq!(r.dof(), 1);
    assert!(
        r.joints[0].hi >= 1e4 && r.joints[0].lo <= -1e4,
        "no position limit"
    );
    assert!(r.joints[0].vmax > 0.0 && r.joints[0].effort > 0.0);
    assert!(
        r.assumed.iter().any(|w| w.contains("velocity")),
        "{:?}",
        r.assumed
    );
}

#[test]
fn deep_nesting_and_long_fixed_chains_are_handled_without_an_abort_or_quadratic_time() {
    let dir = tempfile::tempdir().unwrap();
    // 30,000 nested elements (210 KB) overflowed roxmltree's recursion: the process aborted.
    let deep = format!(
        "<robot name=\"r\">{}{}</robot>",
        "<a>".repeat(30_000),
        "</a>".repeat(30_000)
    );
    let e = Robot::load(s(&write(dir.path(), "deep.urdf", &deep)))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nest"), "{e}");
    // 20,000 fixed joints before one revolute: linear now (it took over a minute at 30,000).
    let n = 20_000;
    let mut text = String::from("<robot name=\"long\">");
    for i in 0..=n + 1 {
        text.push_str(&format!(
            "<link name=\"l{i}\"><inertial><mass value=\"1\"/><inertia ixx=\"0.01\" ixy=\"0\" \
             ixz=\"0\" iyy=\"0.01\" iyz=\"0\" izz=\"0.01\"/></inertial></link>"
        ));
    }
    for i in 0..n {
        text.push_str(&format!(
            "<joint name=\"f{i}\" type=\"fixed\"><parent link=\"l{i}\"/><child link=\"l{}\"/>\
             </joint>",
            i + 1
        ));
    }
    text.push_str(&format!(
        "<joint name=\"j\" type=\"revolute\"><parent link=\"l{n}\"/><child link=\"l{}\"/>\
         <axis xyz=\"0 0 1\"/><limit lower=\"-1\" upper=\"1\" velocity=\"1\" effort=\"1\"/>\
         </joint></robot>",
        n + 1
    ));
    let path = write(dir.path(), "long.urdf", &text);
    let start = Instant::now();
    let r = Robot::load(s(&path)).unwrap();
    assert_eq!(r.dof(), 1);
    // A generous bound for a shared 2-core machine: a regression to quadratic is minutes.
    assert!(
        start.elapsed().as_secs_f64() < 20.0,
        "{:?}",
        start.elapsed()
    );
}

#[test]
fn endless_or_special_files_are_refused_as_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let link = |name: &str| {
        let p = dir.path().join(name);
        std::os::unix::fs::symlink("/dev/zero", &p).unwrap();
        p
    };
    for p in [link("zero.urdf"), link("zero.toml")] {
        let e = Robot::load(s(&p)).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
    }
    let traj = link("trajectory.csv");
    let e = fails(&[
        "export-trajectory",
        s(&traj),
        "--format",
        "csv",
        "--out",
        "-",
    ]);
    assert!(e.contains("not a regular file"), "{e}");
    let folder = dir.path().join("results");
    std::fs::create_dir(&folder).unwrap();
    std::os::unix::fs::symlink("/dev/zero", folder.join("config.toml")).unwrap();
    let e = fails(&["playback", s(&folder)]);
    assert!(e.contains("not a regular file"), "{e}");
    // A 40 MB URDF (sparse: no disk used) is refused by its size before it is read.
    let big = dir.path().join("big.urdf");
    std::fs::File::create(&big)
        .unwrap()
        .set_len(40 << 20)
        .unwrap();
    let e = Robot::load(s(&big)).unwrap_err().to_string();
    assert!(e.contains("more than the"), "{e}");
    let manifest = link("manifest.toml");
    let e = fails(&[
        "experiment",
        s(&manifest),
        "--out",
        s(&dir.path().join("x")),
    ]);
    assert!(e.contains("not a regular file"), "{e}");
}

#[test]
fn robot_bounds_dof_and_tool_frame() {
    let mut r = Robot::load("ur5-urdf").unwrap();
    r.tip = Some(Origin {
        xyz: [1e6, 0.0, 0.0],
        rpy: [0.0; 3],
    });
    let e = r.validate().unwrap_err().to_string();
    assert!(e.contains("tool frame"), "{e}");
    let mut r = Robot::preset("ur5").unwrap();
    let joint = r.joints[1].clone();
    r.joints = (0..65)
        .map(|i| {
            let mut j = joint.clone();
            j.name = format!("j{i}");
            j
        })
        .collect();
    let e = r.validate().unwrap_err().to_string();
    assert!(e.contains("more than 64"), "{e}");
}

/// A small optimisation's results folder.
fn results(dir: &Path) -> PathBuf {
    let out = dir.join("r");
    let motion = fixture("85_02.c3d");
    let (good, _, err) = run(&optimize_args(&out, &[], &motion));
    assert!(good, "{err}");
    out
}

#[test]
fn a_results_folders_config_is_checked_like_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let r = results(dir.path());
    let config = std::fs::read_to_string(r.join("config.toml")).unwrap();
    for (from, to, needle) in [
        ("d = 0.089159", "d = nan", "non-finite"),
        ("d = 0.089159", "d = 1e308", "longer than"),
        ("lo = -6.283185307179586", "lo = 7.0", "not below"),
        (
            "[features.scale]\nfixed = 1.0",
            "[features.scale]\nfixed = 0.0",
            "scale",
        ),
    ] {
        assert!(config.contains(from), "{from}");
        std::fs::write(r.join("config.toml"), config.replacen(from, to, 1)).unwrap();
        for args in [
            vec![
                "retarget",
                s(&fixture("85_02.c3d")),
                "--weights",
                s(&r),
                "--out",
            ],
            vec![
                "export-trajectory",
                s(&r),
                "--format",
                "urscript",
                "--force",
                "--out",
            ],
        ] {
            let mut args = args.clone();
            let out = dir.path().join("out");
            args.push(s(&out));
            let e = fails(&args);
            assert!(e.contains("config.toml") && e.contains(needle), "{to}: {e}");
            assert!(!out.exists());
        }
    }
}

/// A bare UR5 trajectory.csv with `rows` frames at 100 Hz, joint 1 given by `q0(t)`.
fn trajectory(
    dir: &Path,
    rows: usize,
    q0: impl Fn(usize) -> f64,
    time: impl Fn(usize) -> f64,
) -> PathBuf {
    let ur5 = Robot::preset("ur5").unwrap();
    let mut csv = String::from("frame,time_s");
    for n in ur5.joint_names() {
        csv.push_str(&format!(",{n}_rad"));
    }
    csv.push('\n');
    for t in 0..rows {
        csv.push_str(&format!(
            "{t},{},{},-1.5707963,0,-1.5707963,0,0\n",
            time(t),
            q0(t)
        ));
    }
    write(dir, "trajectory.csv", &csv)
}

#[test]
fn exports_never_carry_what_a_controller_must_not_receive() {
    let dir = tempfile::tempdir().unwrap();
    // A 309-digit target: beyond every limit, refused even with --force.
    let huge = trajectory(
        dir.path(),
        50,
        |t| if t == 20 { 1e300 } else { 0.0 },
        |t| t as f64 / 100.0,
    );
    let out = dir.path().join("x.script");
    let e = fails(&[
        "export-trajectory",
        s(&huge),
        "--format",
        "urscript",
        "--retime",
        "none",
        "--force",
        "--out",
        s(&out),
    ]);
    assert!(e.contains("never written") && !out.exists(), "{e}");
    assert!(e.len() < 2000, "a short message: {} bytes", e.len());
    // Non-uniform times were resampled as if uniform: now refused, naming the row.
    let bumpy = trajectory(
        dir.path(),
        50,
        |_| 0.0,
        |t| if t == 30 { 0.305 } else { t as f64 / 100.0 },
    );
    let e = fails(&[
        "export-trajectory",
        s(&bumpy),
        "--format",
        "csv",
        "--out",
        "-",
    ]);
    assert!(e.contains("not uniform") && e.contains("row 31"), "{e}");
    // A rate that leaves a controller nothing to follow.
    let fine = trajectory(dir.path(), 50, |t| 0.001 * t as f64, |t| t as f64 / 100.0);
    let e = fails(&[
        "export-trajectory",
        s(&fine),
        "--format",
        "csv",
        "--rate",
        "0.001",
        "--force",
        "--out",
        "-",
    ]);
    assert!(e.contains("rate"), "{e}");
}

#[test]
fn a_pose_that_is_not_a_number_fails_every_check() {
    let ur5 = Robot::preset("ur5").unwrap();
    let mut angles = [0.0, -1.57, 0.0, -1.57, 0.0, 0.0].repeat(20);
    angles[6 * 10 + 2] = f64::NAN;
    let f = feasibility(&ur5, &angles, 100.0, &FeasibilityParams::default());
    assert!(!f.feasible);
    let failing: Vec<&str> = f.failing().iter().map(|(w, _)| *w).collect();
    assert!(
        failing.contains(&"position limits") && failing.contains(&"velocity"),
        "{failing:?}"
    );
}

#[test]
fn numeric_options_are_bounded_and_messages_stay_short() {
    let dir = tempfile::tempdir().unwrap();
    let motion = fixture("85_02.c3d");
    for args in [
        vec!["--mu", "1e300"],
        vec!["--sigma", "1e300"],
        vec!["--optimizer", "cmaes", "--mu", "1e300"],
        vec!["--optimizer", "lbfgs", "--sigma0", "-1"],
    ] {
        let mut all = vec![
            "optimize",
            s(&motion),
            "--markers",
            "arm4",
            "--fitness",
            "euclidean",
            "--gens",
            "1",
            "--out",
        ];
        let out = dir.path().join("o");
        all.push(s(&out));
        all.extend_from_slice(&args);
        let e = fails(&all);
        assert!(e.len() < 400 && !e.contains("0000000000"), "{args:?}: {e}");
        assert!(!out.exists());
    }
    let r = results(dir.path());
    let e = fails(&["playback", s(&r), "--substeps", "100000"]);
    assert!(e.contains("substeps"), "{e}");
}

fn optimize_args<'a>(out: &'a Path, extra: &[&'a str], motion: &'a Path) -> Vec<&'a str> {
    let mut v = vec![
        "optimize",
        s(motion),
        "--markers",
        "arm4",
        "--fitness",
        "bcdm-euclidean",
        "--pop",
        "16",
        "--gens",
        "2",
        "--runs",
        "1",
        "--quiet",
        "--no-report",
        "--out",
        s(out),
    ];
    v.extend_from_slice(extra);
    v
}

#[test]
fn force_and_resume_act_only_on_results_folders() {
    let dir = tempfile::tempdir().unwrap();
    let motion = fixture("85_02.c3d");
    // A folder of the user's own files is never replaced.
    let mine = dir.path().join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("thesis.tex"), "precious").unwrap();
    for flag in ["--force", "--resume"] {
        let e = fails(&optimize_args(&mine, &[flag], &motion));
        assert!(e.contains("not a results folder"), "{flag}: {e}");
        assert_eq!(
            std::fs::read_to_string(mine.join("thesis.tex")).unwrap(),
            "precious"
        );
    }
    // A file as --out is refused before anything moves.
    let file = dir.path().join("notes.txt");
    std::fs::write(&file, "keep").unwrap();
    let e = fails(&optimize_args(&file, &["--force"], &motion));
    assert!(e.contains("is a file"), "{e}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep");
    // An empty folder and a results folder are fine.
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let (good, _, err) = run(&optimize_args(&empty, &["--force"], &motion));
    assert!(good, "{err}");
    let (good, _, err) = run(&optimize_args(&empty, &["--force"], &motion));
    assert!(good, "{err}");
}

#[test]
fn resume_after_a_crash_while_publishing_never_mixes_two_results() {
    let dir = tempfile::tempdir().unwrap();
    let motion = fixture("85_02.c3d");
    let out = dir.path().join("r");
    let (good, _, err) = run(&optimize_args(&out, &[], &motion));
    assert!(good, "{err}");
    // kill -9 between the exchange and the removal of the old folder: the staging folder
    // holds a complete older result (here with a viewer the new run does not write) and no
    // checkpoint.
    let work = dir.path().join(".r.work");
    std::fs::create_dir(&work).unwrap();
    for f in std::fs::read_dir(&out).unwrap().flatten() {
        std::fs::copy(f.path(), work.join(f.file_name())).unwrap();
    }
    std::fs::write(work.join("viewer.html"), "old run").unwrap();
    let (good, _, err) = run(&optimize_args(&out, &["--resume"], &motion));
    assert!(good, "{err}");
    assert!(
        err.contains("no checkpoint"),
        "--resume says it starts afresh: {err}"
    );
    assert!(
        !out.join("viewer.html").exists(),
        "the old run's file was published"
    );
}

#[test]
fn ctrl_c_says_how_to_resume_keeps_the_checkpoint_and_other_options_start_afresh() {
    let dir = tempfile::tempdir().unwrap();
    let motion = fixture("85_02.c3d");
    let out = dir.path().join("r");
    let args = optimize_args(&out, &[], &motion);
    let mut long: Vec<&str> = args.clone();
    // Many generations, a checkpoint every one.
    let gens = long.iter().position(|a| *a == "--gens").unwrap();
    long[gens + 1] = "100000";
    long.extend_from_slice(&["--checkpoint-every", "1"]);
    let mut child = bin()
        .args(&long)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let work = dir.path().join(".r.work");
    let start = Instant::now();
    while !work.join("checkpoint.json").is_file() && start.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // SAFETY: signalling our own child process.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(130), "{err}");
    assert!(
        err.contains("interrupted: rerun the same command with --resume"),
        "{err}"
    );
    assert!(!out.exists(), "nothing published");
    assert!(work.join("checkpoint.json").is_file());
    // Resumed with other options (2 generations instead of 100,000): that checkpoint is not
    // this run's, the staging folder is emptied and the run says it starts afresh.
    let (good, _, err) = run(&optimize_args(&out, &["--resume"], &motion));
    assert!(good, "{err}");
    assert!(err.contains("written for other options"), "{err}");
    assert!(out.join("summary.json").is_file());
}

#[test]
fn export_refuses_to_overwrite_a_file_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let traj = trajectory(dir.path(), 50, |t| 0.001 * t as f64, |t| t as f64 / 100.0);
    let out = write(dir.path(), "walk.yaml", "mine");
    let e = fails(&[
        "export-trajectory",
        s(&traj),
        "--format",
        "ros2",
        "--out",
        s(&out),
    ]);
    assert!(e.contains("exists") && e.contains("--force"), "{e}");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "mine");
    let (good, _, err) = run(&[
        "export-trajectory",
        s(&traj),
        "--format",
        "ros2",
        "--force",
        "--out",
        s(&out),
    ]);
    assert!(good, "{err}");
}

fn manifest(dir: &Path, name: &str, pop: usize) -> PathBuf {
    write(
        dir,
        name,
        &format!(
            "motions = [\"{}\"]\nbackend = \"cpu\"\n[ga]\npop = {pop}\ntournament = 3\ngens = 1\n\
             runs = 1\n[[grid]]\nname = \"g\"\nmarkers = [\"arm3\", \"arm4\"]\nfitness = [\"bcdm\"]\n",
            fixture("85_02.c3d").display()
        ),
    )
}

#[test]
fn merge_takes_shards_of_one_manifest_and_finished_jobs_only() {
    let dir = tempfile::tempdir().unwrap();
    let (m10, m12) = (
        manifest(dir.path(), "a.toml", 10),
        manifest(dir.path(), "b.toml", 12),
    );
    let shard = |m: &Path, i: &str, name: &str| {
        let out = dir.path().join(name);
        let (good, _, err) = run(&[
            "experiment",
            s(m),
            "--out",
            s(&out),
            "--shard",
            i,
            "--quiet",
        ]);
        assert!(good, "{err}");
        out
    };
    let a1 = shard(&m10, "1/2", "a1");
    let a2 = shard(&m10, "2/2", "a2");
    let b2 = shard(&m12, "2/2", "b2");
    let e = fails(&[
        "experiment",
        "merge",
        s(&a1),
        s(&b2),
        "--out",
        s(&dir.path().join("m")),
    ]);
    assert!(e.contains("different experiments"), "{e}");
    // Into a folder of another experiment: refused.
    let e = fails(&["experiment", "merge", s(&a1), s(&a2), "--out", s(&b2)]);
    assert!(e.contains("holds something else"), "{e}");
    // A job folder with only summary.json is not finished.
    let jobs: Vec<PathBuf> = std::fs::read_dir(a2.join("jobs"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| !p.file_name().unwrap().to_string_lossy().starts_with('.'))
        .collect();
    for f in ["best.json", "trajectory.csv"] {
        std::fs::remove_file(jobs[0].join(f)).unwrap();
    }
    let e = fails(&[
        "experiment",
        "merge",
        s(&a1),
        s(&a2),
        "--out",
        s(&dir.path().join("m")),
    ]);
    assert!(e.contains("no finished result"), "{e}");
}

#[test]
fn a_data_folder_without_takes_is_an_error_not_the_bundled_motion() {
    let dir = tempfile::tempdir().unwrap();
    for data in [dir.path().join("typo"), dir.path().to_path_buf()] {
        let e = fails(&[
            "experiment",
            "--preset",
            "thesis",
            "--data",
            s(&data),
            "--out",
            s(&dir.path().join("x")),
        ]);
        assert!(e.contains("--data"), "{e}");
    }
}

#[test]
fn first_use_messages_name_what_is_missing() {
    let dir = tempfile::tempdir().unwrap();
    let motion = fixture("85_02.c3d");
    let e = fails(&[
        "evaluate",
        s(&motion),
        "--markers",
        "arm4",
        "--one-to-one",
        "--robot",
        "missing.urdf",
    ]);
    assert!(
        e.contains("missing.urdf") && e.contains("file not found"),
        "{e}"
    );
    let typo = dir.path().join("results").join("typo");
    let e = fails(&[
        "retarget",
        s(&motion),
        "--weights",
        s(&typo),
        "--out",
        s(&dir.path().join("o")),
    ]);
    assert!(e.contains(s(&typo)) && e.contains("not found"), "{e}");
    // A URDF inertia that is not a number is named, not taken for a missing <inertial>.
    let text = urdf(
        r#"<joint name="j" type="revolute"><parent link="base"/><child link="l1"/>
<limit lower="-1" upper="1" velocity="1" effort="1"/></joint>"#,
    )
    .replace("ixx=\"0.01\"", "ixx=\"inf\"");
    let e = Robot::load(s(&write(dir.path(), "r.urdf", &text)))
        .unwrap_err()
        .to_string();
    assert!(e.contains("ixx = inf"), "{e}");
}

#[test]
fn evaluate_takes_the_options_of_the_results_it_is_given() {
    let dir = tempfile::tempdir().unwrap();
    let motion = fixture("85_02.c3d");
    let out = dir.path().join("affine");
    let (good, _, err) = run(&optimize_args(
        &out,
        &["--bias", "--angle-filter", "0.2", "--time-scale", "2"],
        &motion,
    ));
    assert!(good, "{err}");
    // Without --bias this was "L mismatch".
    let (good, text, err) = run(&[
        "evaluate",
        s(&motion),
        "--markers",
        "arm4",
        "--fitness",
        "bcdm-euclidean",
        "--weights",
        s(&out.join("best.json")),
        "--json",
    ]);
    assert!(good, "{err}");
    let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("best.json")).unwrap()).unwrap();
    let want = summary["overall"]["fitness_ref"].as_f64().unwrap();
    let got = doc["fitness"].as_f64().unwrap();
    assert!((got - want).abs() <= 1e-9 * want, "{got} vs {want}");
    assert_eq!(doc["feasibility"]["time_scale"], 2.0);
}

#[test]
fn reports_show_the_ranked_best_and_tables_the_feasibility() {
    let dir = tempfile::tempdir().unwrap();
    let m = manifest(dir.path(), "m.toml", 10);
    let out = dir.path().join("e");
    let (good, _, err) = run(&["experiment", s(&m), "--out", s(&out), "--quiet"]);
    assert!(good, "{err}");
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert!(
        csv.lines().next().unwrap().ends_with(",G,feasible,failing"),
        "{csv}"
    );
    let row = csv.lines().nth(1).unwrap();
    assert!(row.contains(",false,") && row.contains(" frames"), "{row}");
    let md = std::fs::read_to_string(out.join("tables.md")).unwrap();
    assert!(md.contains("| G | feasible | failing checks |"), "{md}");
    // final_best.svg: the run's ranked best (best.json), under strict ranking a feasible
    // genome, not the logbook's lower infeasible minimum.
    let motion = fixture("85_02.c3d");
    let r = dir.path().join("strict");
    let mut args = optimize_args(&r, &["--feasibility", "strict", "--bias"], &motion);
    args.retain(|a| *a != "--no-report");
    let (good, _, err) = run(&args);
    assert!(good, "{err}");
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(r.join("best.json")).unwrap()).unwrap();
    let fitness = best["runs"][0]["fitness"].as_f64().unwrap();
    let svg = std::fs::read_to_string(r.join("final_best.svg")).unwrap();
    assert!(
        svg.contains(&format!("best {fitness:.4}")),
        "final_best.svg shows {fitness}"
    );
}

#[test]
fn the_memory_check_honours_an_address_space_limit() {
    use std::os::unix::process::CommandExt;
    let dir = tempfile::tempdir().unwrap();
    let mut cmd = bin();
    cmd.args([
        "synth",
        "--frames",
        "10000000",
        "--out",
        s(&dir.path().join("big.c3d")),
    ]);
    // SAFETY: setrlimit is async-signal-safe and only touches the child before exec.
    unsafe {
        cmd.pre_exec(|| {
            let lim = libc::rlimit {
                rlim_cur: 4 << 30,
                rlim_max: 4 << 30,
            };
            libc::setrlimit(libc::RLIMIT_AS, &lim);
            Ok(())
        });
    }
    let out = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    // Before: an abort (memory allocation failed), signal 6.
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("GiB are available"), "{err}");
}
