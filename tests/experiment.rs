//! `experiment` end to end on a reduced grid: a run killed mid-job and resumed gives exactly
//! the results of an uninterrupted run, finished jobs are not recomputed, shards merged give
//! the unsharded tables, and bad manifests are rejected before any job starts.

mod common;

use std::path::Path;
use std::process::Stdio;
use std::time::Duration;

use common::{bin, fails, fixture, ok, run, s, wait_until};

fn manifest(dir: &Path, body: &str) -> std::path::PathBuf {
    let path = dir.join("m.toml");
    let text = format!(
        "motions = [\"{}\", \"{}\"]\nbackend = \"cpu\"\ncheckpoint_every = 1\n{body}",
        fixture("HDM_mm_01-02_03_120.c3d").display(),
        fixture("85_02.c3d").display()
    );
    std::fs::write(&path, text).unwrap();
    path
}

const GRID: &str = r#"
runs = 2
seed = 3

[ga]
pop = 80
gens = 25

[[grid]]
name = "body"
markers = ["full28"]
fitness = ["ejdm"]

[[grid]]
name = "arm"
markers = ["arm3"]
fitness = ["euclidean"]
one_to_one = ["arm6"]
"#;

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Every result that must be identical (timings excluded).
fn results_of(dir: &Path) -> Vec<(String, String)> {
    let mut out = vec![("results.csv".to_string(), read(&dir.join("results.csv")))];
    let mut jobs: Vec<_> = std::fs::read_dir(dir.join("jobs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    jobs.sort();
    for j in jobs {
        for f in ["logbook.csv", "best.json", "trajectory.csv"] {
            if j.join(f).exists() {
                out.push((format!("{}/{f}", j.display()), read(&j.join(f))));
            }
        }
    }
    out.into_iter()
        .map(|(k, v)| (k.rsplit("jobs/").next().unwrap().to_string(), v))
        .collect()
}

/// What a job's checkpoint.json holds, once it is there: (runs finished, generations of the run
/// in progress). The file is written atomically, so a read sees a whole checkpoint or none.
fn progress(ckpt: &Path) -> Option<(usize, usize)> {
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(ckpt).ok()?).ok()?;
    let ck = &doc["checkpoint"];
    let finished = ck["completed"].as_array()?.len();
    let generations = ck["current"]["logbook"].as_array().map_or(0, Vec::len);
    Some((finished, generations))
}

#[test]
fn killed_run_resumes_to_identical_results_and_shards_merge() {
    let tmp = tempfile::tempdir().unwrap();
    let m = manifest(tmp.path(), GRID);
    let m = m.to_str().unwrap();
    let full = tmp.path().join("full");
    ok(&["experiment", m, "--out", full.to_str().unwrap(), "--quiet"]);
    let tables = read(&full.join("tables.md"));
    assert!(tables.contains("| full28 | 28 | ejdm |"), "{tables}");
    assert!(tables.contains("| one-to-one | - | arm6 | 6 |"), "{tables}");
    assert_eq!(read(&full.join("results.csv")).lines().count(), 1 + 6);

    // Kill a second run mid-job, then resume it: as soon as the first job's checkpoint holds
    // a finished run and generations of the next one, so the resume restores both.
    let killed = tmp.path().join("killed");
    let mut child = bin()
        .args([
            "experiment",
            m,
            "--out",
            killed.to_str().unwrap(),
            "--quiet",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let ckpt = killed.join("jobs/.body__HDM_mm_01-02_03_120__full28__ejdm.work/checkpoint.json");
    wait_until(
        "a checkpoint with run 0 finished and run 1 under way",
        Duration::from_secs(300),
        || {
            if let Some(status) = child.try_wait().unwrap() {
                panic!("the experiment ended ({status}) before it was killed");
            }
            progress(&ckpt).is_some_and(|(finished, generations)| finished >= 1 && generations >= 1)
        },
    );
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        !killed.join("results.csv").exists(),
        "the run finished before it was killed"
    );
    // Without --resume the unfinished job is not silently restarted.
    let err = fails(&[
        "experiment",
        m,
        "--out",
        killed.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(err.contains("--resume"), "{err}");
    ok(&[
        "experiment",
        m,
        "--out",
        killed.to_str().unwrap(),
        "--quiet",
        "--resume",
    ]);
    assert_eq!(results_of(&killed), results_of(&full));

    // Finished jobs are kept, not recomputed: their files keep their modification times.
    let log = killed.join("jobs/arm__85_02__arm3__euclidean/logbook.csv");
    let before = std::fs::metadata(&log).unwrap().modified().unwrap();
    ok(&[
        "experiment",
        m,
        "--out",
        killed.to_str().unwrap(),
        "--quiet",
        "--resume",
    ]);
    assert_eq!(std::fs::metadata(&log).unwrap().modified().unwrap(), before);

    // Two shards merged give the unsharded tables.
    let (a, b) = (tmp.path().join("s1"), tmp.path().join("s2"));
    ok(&[
        "experiment",
        m,
        "--out",
        a.to_str().unwrap(),
        "--shard",
        "1/2",
        "--quiet",
    ]);
    ok(&[
        "experiment",
        m,
        "--out",
        b.to_str().unwrap(),
        "--shard",
        "2/2",
        "--quiet",
    ]);
    let merged = tmp.path().join("merged");
    // One shard alone is an incomplete set: refused (nothing written) unless --allow-partial.
    let partial = tmp.path().join("partial");
    let err = fails(&[
        "experiment",
        "merge",
        a.to_str().unwrap(),
        "--out",
        partial.to_str().unwrap(),
    ]);
    assert!(
        err.contains("3 of 6 jobs") && err.contains("--allow-partial"),
        "{err}"
    );
    assert!(!partial.exists());
    let (good, _, err) = run(&[
        "experiment",
        "merge",
        a.to_str().unwrap(),
        "--out",
        partial.to_str().unwrap(),
        "--allow-partial",
    ]);
    assert!(good, "{err}");
    assert!(err.contains("3 of 6 jobs from 1 folders"), "{err}");
    assert_eq!(read(&partial.join("results.csv")).lines().count(), 1 + 3);
    ok(&[
        "experiment",
        "merge",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert_eq!(
        read(&merged.join("results.csv")),
        read(&full.join("results.csv"))
    );
    assert_eq!(
        read(&merged.join("tables.md")),
        read(&full.join("tables.md"))
    );
}

#[test]
fn bad_manifests_are_rejected_before_any_job() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("o");
    let check = |body: &str, needle: &str| {
        let m = manifest(tmp.path(), body);
        let (good, _, err) = run(&[
            "experiment",
            m.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(!good, "accepted: {body}");
        assert!(err.contains(needle), "`{needle}` not in: {err}");
        assert!(
            !out.join("jobs").exists()
                || std::fs::read_dir(out.join("jobs"))
                    .unwrap()
                    .next()
                    .is_none()
        );
    };
    check(
        "colour = 3\n[[grid]]\nname = \"g\"\nmarkers = [\"full7\"]\nfitness = [\"ejdm\"]\n",
        "colour",
    );
    check(
        "[[grid]]\nname = \"g\"\nmarkers = [\"full7\"]\nfitness = [\"ejdm\"]\nspeed = 1\n",
        "speed",
    );
    check(
        "[[grid]]\nname = \"g\"\none_to_one = [\"full7\"]\n",
        "one_to_one `full7`",
    );
    check(
        "[[grid]]\nname = \"g\"\nmarkers = [\"full7\"]\nfitness = [\"euclidean\"]\n",
        "paired",
    );
    check(
        "[[grid]]\nname = \"g\"\nmarkers = [\"nosuch\"]\nfitness = [\"ejdm\"]\n",
        "nosuch",
    );
    check(
        "[ga]\npop = 1\n[[grid]]\nname = \"g\"\nmarkers = [\"full7\"]\nfitness = [\"ejdm\"]\n",
        "pop",
    );
    let missing = tmp.path().join("missing.toml");
    std::fs::write(&missing, "motions = [\"nope.c3d\"]\n[[grid]]\nname = \"g\"\nmarkers = [\"full7\"]\nfitness = [\"ejdm\"]\n").unwrap();
    let err = fails(&[
        "experiment",
        missing.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(err.contains("nope.c3d"), "{err}");
}

#[test]
fn motions_with_the_same_file_name_get_their_own_jobs() {
    let tmp = tempfile::tempdir().unwrap();
    for sub in ["a", "b"] {
        std::fs::create_dir_all(tmp.path().join(sub)).unwrap();
        std::fs::copy(fixture("85_02.c3d"), tmp.path().join(sub).join("x.c3d")).unwrap();
    }
    let m = tmp.path().join("m.toml");
    std::fs::write(
        &m,
        "motions = [\"a/x.c3d\", \"b/x.c3d\"]\nbackend = \"cpu\"\n[ga]\npop = 8\ntournament = 3\ngens = 1\nruns = 1\n\
         [[grid]]\nname = \"g\"\nmarkers = [\"arm3\"]\nfitness = [\"bcdm\"]\n",
    )
    .unwrap();
    let out = tmp.path().join("o");
    ok(&[
        "experiment",
        m.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(read(&out.join("results.csv")).lines().count(), 3);
    // Changing the configuration of finished jobs is refused rather than mixed into the tables.
    let err = fails(&[
        "experiment",
        m.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--pop",
        "10",
        "--quiet",
    ]);
    assert!(err.contains("different configuration"), "{err}");
}

/// An `optimizer` grid axis runs each markers × fitness pair with every optimiser listed, into
/// its own job folder, and the tables compare them side by side.
#[test]
fn the_optimizer_axis_compares_ga_cmaes_and_lbfgs() {
    let tmp = tempfile::tempdir().unwrap();
    let m = manifest(
        tmp.path(),
        r#"
runs = 2

[ga]
pop = 30
gens = 8

[cmaes]
pop = 16
evals = 250

[lbfgs]
evals = 300
grad_cost = 3.0

[[grid]]
name = "arm"
markers = ["arm3"]
fitness = ["euclidean"]
optimizer = ["ga", "cmaes", "lbfgs"]
"#,
    );
    let out = tmp.path().join("out");
    ok(&[
        "experiment",
        m.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    for id in [
        "arm__85_02__arm3__euclidean",
        "arm__85_02__arm3__euclidean__cmaes",
        "arm__85_02__arm3__euclidean__lbfgs",
    ] {
        assert!(
            out.join("jobs").join(id).join("summary.json").is_file(),
            "{id}"
        );
    }
    let cma = read(&out.join("jobs/arm__85_02__arm3__euclidean__cmaes/config.toml"));
    assert!(
        cma.contains("[cmaes]") && cma.contains("evals = 250"),
        "{cma}"
    );
    let csv = read(&out.join("results.csv"));
    assert!(
        csv.starts_with("grid,motion,markers,n,method,optimizer,"),
        "{csv}"
    );
    let lb = read(&out.join("jobs/arm__85_02__arm3__euclidean__lbfgs/config.toml"));
    assert!(
        lb.contains("[lbfgs]") && lb.contains("grad_cost = 3.0"),
        "{lb}"
    );
    let log = read(&out.join("jobs/arm__85_02__arm3__euclidean__lbfgs/logbook.csv"));
    assert!(
        log.starts_with("run,gen,nevals,min,max,avg,std,ngrads\n"),
        "{log}"
    );
    // Two motions × three optimisers.
    assert_eq!(csv.lines().count(), 1 + 6, "{csv}");
    assert!(
        csv.contains(",euclidean,cmaes,") && csv.contains(",euclidean,ga,"),
        "{csv}"
    );
    let tables = read(&out.join("tables.md"));
    assert!(
        tables.contains("| arm3 | 3 | euclidean | cmaes | 2 |"),
        "{tables}"
    );
    // An unknown optimiser is rejected before any job.
    let bad = manifest(
        tmp.path(),
        "[[grid]]\nname = \"x\"\nmarkers = [\"arm3\"]\nfitness = [\"bcdm\"]\noptimizer = [\"lbfgs2\"]\n",
    );
    let err = fails(&[
        "experiment",
        bad.to_str().unwrap(),
        "--out",
        tmp.path().join("bad").to_str().unwrap(),
    ]);
    assert!(err.contains("lbfgs2"), "{err}");
}

/// Every file a manifest names is relative to the manifest: marker-set and robot TOML files
/// too, wherever the command is run from.
#[test]
fn marker_set_and_robot_files_resolve_against_the_manifest() {
    let tmp = tempfile::tempdir().unwrap();
    let sub = tmp.path().join("study");
    std::fs::create_dir(&sub).unwrap();
    std::fs::write(
        sub.join("shoulder_wrist.toml"),
        "name = \"sw\"\nroot = \"rshoulder\"\n[[marker]]\nname = \"rshoulder\"\nsources = [\"RSHO\"]\nparent = \"rwrist\"\njoint = 1\n[[marker]]\nname = \"rwrist\"\nsources = [\"RWRA\", \"RWRB\"]\nparent = \"rshoulder\"\njoint = 3\n",
    )
    .unwrap();
    let ur5 = toml::to_string(&mocap_retarget::robot::Robot::preset("ur5").unwrap()).unwrap();
    std::fs::write(sub.join("arm.toml"), ur5).unwrap();
    let m = sub.join("m.toml");
    std::fs::write(
        &m,
        format!(
            "motions = [\"{}\"]\nrobot = \"arm.toml\"\nbackend = \"cpu\"\n[ga]\npop = 10\ngens = 1\nruns = 1\ntournament = 2\n[[grid]]\nname = \"g\"\nmarkers = [\"shoulder_wrist.toml\"]\nfitness = [\"euclidean\"]\n",
            fixture("85_02.c3d").display()
        ),
    )
    .unwrap();
    // Run from a different working directory than the manifest's.
    let out = bin()
        .current_dir(tmp.path())
        .args(["experiment", "study/m.toml", "--out", "res", "--quiet"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = read(&tmp.path().join("res/results.csv"));
    assert!(csv.contains("shoulder_wrist.toml"), "{csv}");
}

/// §10 options in a manifest's `[problem]` reach every job: the ranking, the time scale, the
/// floor, the angle filter and the bias, recorded in each job's config.toml and logbook.
#[test]
fn feasibility_options_in_problem_reach_every_job() {
    let tmp = tempfile::tempdir().unwrap();
    let m = manifest(
        tmp.path(),
        r#"
[ga]
pop = 16
gens = 2
runs = 1
tournament = 2

[problem]
feasibility = "penalty:100"
constraints = "pos,vel,coll"
time_scale = 2
no_floor = true
angle_filter = 0.2
bias = true

[[grid]]
name = "arm"
markers = ["arm3"]
fitness = ["euclidean"]
"#,
    );
    let out = tmp.path().join("out");
    ok(&[
        "experiment",
        m.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    let job = out.join("jobs/arm__85_02__arm3__euclidean");
    let config = read(&job.join("config.toml"));
    for want in [
        "ranking = \"penalty:100\"",
        "time_scale = 2.0",
        "floor = \"none\"",
        "angle_filter = 0.2",
        "bias = true",
    ] {
        assert!(config.contains(want), "{want} in {config}");
    }
    let log = read(&job.join("logbook.csv"));
    assert!(
        log.starts_with("run,gen,nevals,min,max,avg,std,feasible,g_min"),
        "{log}"
    );
    // A bad value is refused by name before any job runs.
    let bad = manifest(
        tmp.path(),
        "[problem]\nfeasibility = \"lenient\"\n[[grid]]\nname = \"a\"\nmarkers = [\"arm3\"]\nfitness = [\"euclidean\"]\n",
    );
    let o2 = tmp.path().join("o2");
    let err = fails(&[
        "experiment",
        bad.to_str().unwrap(),
        "--out",
        o2.to_str().unwrap(),
    ]);
    assert!(err.contains("problem.feasibility"), "{err}");
}

/// A manifest's `robot` may be a bundled URDF robot (`panda`) or a URDF file beside it, and
/// `[robot_options]` picks the chain's tip; the jobs run on that chain.
#[test]
fn a_manifest_runs_on_a_urdf_robot() {
    let tmp = tempfile::tempdir().unwrap();
    let panda = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/robots/panda/panda.urdf"
    ))
    .unwrap();
    std::fs::write(tmp.path().join("arm.urdf"), panda).unwrap();
    for (robot, options, last) in [
        ("panda", "", "panda_joint7"),
        ("arm.urdf", "", "panda_joint7"),
        (
            "panda",
            "[robot_options]\ntip = \"panda_link5\"\n",
            "panda_joint5",
        ),
    ] {
        let m = tmp.path().join("m.toml");
        std::fs::write(
            &m,
            format!(
                "motions = [\"{}\"]\nrobot = \"{robot}\"\nbackend = \"cpu\"\n{options}[ga]\npop = 10\ngens = 1\nruns = 1\ntournament = 2\n[[grid]]\nname = \"g\"\nmarkers = [\"arm4\"]\nfitness = [\"euclidean\"]\n",
                fixture("85_02.c3d").display()
            ),
        )
        .unwrap();
        let res = tmp
            .path()
            .join(format!("res-{}-{last}", robot.replace('.', "_")));
        let out = bin()
            .args(["experiment"])
            .arg(&m)
            .arg("--out")
            .arg(&res)
            .arg("--quiet")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{robot}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let csv = read(&res.join("results.csv"));
        assert!(csv.lines().count() >= 2, "{csv}");
        let job = std::fs::read_dir(&res)
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .find(|p| p.join("best.json").exists())
            .or_else(|| {
                walk(&res)
                    .into_iter()
                    .find(|p| p.ends_with("best.json"))
                    .map(|p| p.parent().unwrap().to_path_buf())
            })
            .expect("a job folder");
        let best = read(&job.join("best.json"));
        assert!(best.contains(last), "{robot} {options}");
        if last == "panda_joint5" {
            assert!(
                !best.contains("panda_joint6"),
                "--tip panda_link5 ends the chain"
            );
        }
    }
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// §15: `mapping = ["linear", "free"]` is an axis; a free job runs L-BFGS (one start, one run)
/// and writes best.json with `mapping = "free"`; what the free mapping cannot do is refused
/// before any job.
#[test]
fn the_mapping_axis_runs_linear_and_free_jobs() {
    let tmp = tempfile::tempdir().unwrap();
    let m = manifest(
        tmp.path(),
        r#"
[ga]
pop = 30
gens = 4
runs = 1

[lbfgs]
evals = 200
grad_cost = 3.0

[[grid]]
name = "arm"
markers = ["arm3"]
fitness = ["euclidean"]
mapping = ["linear", "free"]
"#,
    );
    let out = tmp.path().join("out");
    ok(&[
        "experiment",
        m.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    let linear = read(&out.join("jobs/arm__85_02__arm3__euclidean/best.json"));
    assert!(
        linear.contains("\"mapping\": \"linear\""),
        "linear best.json"
    );
    let free = read(&out.join("jobs/arm__85_02__arm3__euclidean__free/best.json"));
    assert!(free.contains("\"mapping\": \"free\""), "free best.json");
    let config = read(&out.join("jobs/arm__85_02__arm3__euclidean__free/config.toml"));
    assert!(
        config.contains("[lbfgs]") && config.contains("starts = 1"),
        "{config}"
    );
    assert!(config.contains("mapping = \"free\""), "{config}");
    let bad = manifest(
        tmp.path(),
        "[[grid]]\nname = \"x\"\nmarkers = [\"full7\"]\nfitness = [\"ejdm\"]\nmapping = [\"free\"]\n",
    );
    let err = fails(&[
        "experiment",
        bad.to_str().unwrap(),
        "--out",
        tmp.path().join("bad").to_str().unwrap(),
    ]);
    assert!(err.contains("kinematic"), "{err}");
}

/// Manifests written before the run plan gave `runs` and `seed` in an optimiser's table: they
/// still read, as the same top-level plan; two tables that disagree, or a table and the top
/// level, are refused with both named.
#[test]
fn manifests_with_runs_in_an_optimiser_table_still_read() {
    use mocap_retarget::experiment::Manifest;
    let path = Path::new("m.toml");
    let grid = "[[grid]]\nname = \"g\"\nmarkers = [\"arm4\"]\n";
    let old = Manifest::parse(
        &format!("motions = []\n[ga]\nruns = 2\nseed = 9\npop = 8\n{grid}"),
        path,
    )
    .unwrap();
    let new = Manifest::parse(
        &format!("motions = []\nruns = 2\nseed = 9\n[ga]\npop = 8\n{grid}"),
        path,
    )
    .unwrap();
    assert_eq!((old.runs, old.seed), (Some(2), 9));
    assert_eq!((new.runs, new.seed, new.ga.pop), (Some(2), 9, 8));
    assert_eq!(old.ga, new.ga);
    let same = Manifest::parse(
        &format!("motions = []\n[ga]\nruns = 2\n[cmaes]\nruns = 2\n{grid}"),
        path,
    );
    assert_eq!(same.unwrap().runs, Some(2));
    let err = Manifest::parse(
        &format!("motions = []\n[ga]\nruns = 2\n[cmaes]\nruns = 4\n{grid}"),
        path,
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("[ga]") && err.contains("[cmaes]") && err.contains("m.toml"),
        "{err}"
    );
    let err = Manifest::parse(
        &format!("motions = []\nruns = 2\n[ga]\nruns = 2\n{grid}"),
        path,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("once"), "{err}");
    // The plan is checked like the command line's --runs.
    let motion = fixture("85_02.c3d")
        .display()
        .to_string()
        .replace('\\', "/");
    let text = format!("runs = 0\nmotions = [\"{motion}\"]\n[[grid]]\nname = \"g\"\n");
    let err = Manifest::parse(&text, path)
        .unwrap()
        .validate()
        .unwrap_err();
    assert!(format!("{err:#}").contains("`runs`"), "{err:#}");
}

/// A finished job folder keeps its fingerprint whether the manifest spells the run plan the
/// old way (in the optimiser's table) or the new one (at the top): `--resume` keeps the job.
/// (Checked by hand against the build before the run plan too: its experiment folder's
/// finished jobs are kept.) Another number of runs is another configuration.
#[test]
fn the_run_plan_spelling_does_not_change_a_jobs_fingerprint() {
    let tmp = tempfile::tempdir().unwrap();
    let grid = "[[grid]]\nname = \"g\"\nmarkers = [\"arm4\"]\nfitness = [\"euclidean\"]\n";
    let old = manifest(
        tmp.path(),
        &format!("[ga]\npop = 10\ngens = 1\ntournament = 2\nruns = 2\nseed = 4\n{grid}"),
    );
    let out = tmp.path().join("out");
    ok(&["experiment", s(&old), "--out", s(&out), "--quiet"]);
    let new = manifest(
        tmp.path(),
        &format!("runs = 2\nseed = 4\n[ga]\npop = 10\ngens = 1\ntournament = 2\n{grid}"),
    );
    let (good, _, err) = run(&["experiment", s(&new), "--out", s(&out), "--resume"]);
    assert!(good, "{err}");
    assert!(err.contains("finished earlier; kept"), "{err}");
    let other = manifest(
        tmp.path(),
        &format!("runs = 3\nseed = 4\n[ga]\npop = 10\ngens = 1\ntournament = 2\n{grid}"),
    );
    let err = fails(&["experiment", s(&other), "--out", s(&out), "--resume"]);
    assert!(err.contains("different configuration"), "{err}");
}

/// §16.4: the trade-off axes multiply the jobs (each value in the job's id, config and
/// fingerprint), the aggregate writes `tradeoff.csv` with every point, its axes, follow
/// duration, verdict and folder, marks the non-dominated ones, and draws the front; a bad
/// axis value is refused before any job runs.
#[test]
fn the_tradeoff_axes_run_every_point_and_draw_the_front() {
    let tmp = tempfile::tempdir().unwrap();
    let m = manifest(
        tmp.path(),
        r#"
runs = 1

[cmaes]
pop = 8
evals = 64

[problem]
bias = true
root_offset = [0.0, 0.0, 0.5]

[[grid]]
name = "front"
markers = ["arm4"]
fitness = ["euclidean"]
optimizer = ["cmaes"]
motion_weight = [0.0, 3.0]
constraints = ["all", "pos,floor,coll"]
place = ["fixed", "auto"]
"#,
    );
    let out = tmp.path().join("out");
    ok(&[
        "experiment",
        m.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    let id = "front__85_02__arm4__euclidean__cmaes__mw3__c-pos-floor-coll__place-fixed";
    let config = read(&out.join(format!("jobs/{id}/config.toml")));
    assert!(config.contains("motion_weight = 3.0"), "{config}");
    let csv = read(&out.join("tradeoff.csv"));
    let lines: Vec<&str> = csv.lines().collect();
    // 2 motions × 2 weights × 2 constraint sets × 2 placements, and the header.
    assert_eq!(lines.len(), 1 + 16, "{csv}");
    assert!(lines[0].starts_with("grid,motion,markers,method,optimizer,motion_weight"));
    let row = lines
        .iter()
        .find(|l| l.contains(id))
        .expect("the point's row");
    assert!(row.contains("\"pos,floor,coll\""), "{row}");
    let cols: Vec<&str> = csv_fields(row);
    let header: Vec<&str> = csv_fields(lines[0]);
    let at = |name: &str| cols[header.iter().position(|h| *h == name).unwrap()];
    let duration: f64 = at("follow_duration_ratio").parse().unwrap();
    assert!(
        duration >= 1.0,
        "follow never runs ahead of the performer: {duration}"
    );
    let tracking: f64 = at("tracking").parse().unwrap();
    let mean_k: f64 = at("mean_K").parse().unwrap();
    assert!(tracking > 0.0 && mean_k > 0.0, "{row}");
    assert!(at("verdict").contains("executable on ur5"), "{row}");
    assert_eq!(at("place"), "fixed");
    assert_eq!(
        at("root_offset"),
        "",
        "a fixed placement has no searched offset"
    );
    // A placed job records the offset it found, in the csv, best.json and config.toml.
    let placed = id.replace("place-fixed", "place-auto");
    let row = lines
        .iter()
        .find(|l| l.contains(&placed))
        .expect("the placed row");
    let cols: Vec<&str> = csv_fields(row);
    let o = cols[header.iter().position(|h| *h == "root_offset").unwrap()];
    let o: Vec<f64> = o.split(',').map(|x| x.parse().unwrap()).collect();
    assert_eq!(o.len(), 3);
    let config = read(&out.join(format!("jobs/{placed}/config.toml")));
    assert!(config.contains("place_from = ["), "{config}");
    let best = read(&out.join(format!("jobs/{placed}/best.json")));
    assert!(
        best.contains("\"root_offset\""),
        "best.json records the offset"
    );
    // Each motion's front has at least one non-dominated point.
    for motion in ["85_02", "HDM_mm_01-02_03_120"] {
        assert!(
            lines[1..]
                .iter()
                .any(|l| l.contains(&format!(",{motion},")) && csv_fields(l)[17] == "true"),
            "{motion}: no non-dominated point\n{csv}"
        );
        let svg = read(&out.join(format!("tradeoff__front__{motion}.svg")));
        assert!(svg.contains("ringed: non-dominated"), "{motion} front");
    }
    let bad = manifest(
        tmp.path(),
        "[[grid]]\nname = \"x\"\nmarkers = [\"arm4\"]\nfitness = [\"euclidean\"]\nmotion_weight = [-1.0]\n",
    );
    let err = fails(&[
        "experiment",
        bad.to_str().unwrap(),
        "--out",
        tmp.path().join("bad").to_str().unwrap(),
    ]);
    assert!(err.contains("motion-weight"), "{err}");
}

/// The fields of a CSV line whose quoted fields hold no quotes.
fn csv_fields(line: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let mut rest = line;
    while !rest.is_empty() {
        if let Some(r) = rest.strip_prefix('"') {
            let end = r.find('"').unwrap();
            out.push(&r[..end]);
            rest = r[end + 1..].strip_prefix(',').unwrap_or("");
        } else {
            let end = rest.find(',').unwrap_or(rest.len());
            out.push(&rest[..end]);
            rest = rest.get(end + 1..).unwrap_or("");
        }
    }
    out
}
