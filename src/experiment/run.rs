//! Running a manifest's jobs one after another, each into its own results folder, with
//! checkpoints, resume and what happens reported through [`Hooks`].

use super::*;
use crate::run;

/// Receives what an experiment does, job by job (the binary prints it and shows progress).
pub trait Hooks {
    /// The job list is known: `all` jobs, `mine` in this shard.
    fn start(&mut self, all: usize, mine: usize, shard: (usize, usize), out: &Path);
    /// Job `k` (0-based) of this shard was finished earlier and is kept.
    fn kept(&mut self, k: usize, n: usize, job: &Job);
    /// Job `k` starts; returns the observer of its optimisation (progress).
    fn job(&mut self, k: usize, n: usize, job: &Job) -> Box<dyn Observer>;
}

/// How to run a manifest's jobs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunOptions {
    /// Continue interrupted jobs from their checkpoints.
    pub resume: bool,
    /// This shard (1-based I of N).
    pub shard: (usize, usize),
}

/// Runs this shard's jobs of a validated manifest into `out` (finished jobs are kept, never
/// recomputed), then writes the tables and plots of every finished job there.
pub fn run(manifest: &Manifest, out: &Path, opts: RunOptions, hooks: &mut dyn Hooks) -> Result<()> {
    manifest.validate()?;
    let (shard_i, shard_n) = opts.shard;
    if shard_n == 0 || shard_i == 0 || shard_i > shard_n {
        bail!("shard {shard_i}/{shard_n}: need 1 ≤ I ≤ N");
    }
    // One experiment writer per folder.
    let _lock = Lock::acquire(out)?;
    let all = manifest.jobs();
    let mine: Vec<&Job> = all
        .iter()
        .enumerate()
        .filter(|(k, _)| k % shard_n == shard_i - 1)
        .map(|(_, j)| j)
        .collect();
    std::fs::create_dir_all(out.join("jobs"))
        .with_context(|| format!("creating {}", out.display()))?;
    write_atomic(
        &out.join("manifest.toml"),
        toml::to_string_pretty(manifest)
            .context("manifest.toml")?
            .as_bytes(),
    )?;
    hooks.start(all.len(), mine.len(), opts.shard, out);
    for (k, job) in mine.iter().enumerate() {
        let dir = out.join("jobs").join(&job.id);
        let work = ResultsDir::work_path(&dir)?;
        let fingerprint = manifest.fingerprint(job)?;
        for d in [&dir, &work] {
            if d.join("job.json").is_file() && JobRecord::read(d)?.fingerprint != fingerprint {
                bail!(
                    "{} was computed with a different configuration (manifest, overrides or motion file changed); use another --out",
                    dir.display()
                );
            }
        }
        if job_finished(&dir) {
            hooks.kept(k, mine.len(), job);
            continue;
        }
        if work.exists() && !opts.resume {
            bail!(
                "{} exists from an earlier, unfinished run; add --resume to continue it",
                work.display()
            );
        }
        let mut obs = hooks.job(k, mine.len(), job);
        // job.json first, in the staging folder the job publishes: a job with summary.json
        // but no job.json never exists.
        JobRecord {
            job: (*job).clone(),
            fingerprint,
        }
        .write(&work)?;
        run_job(manifest, job, &dir, obs.as_mut())?;
    }
    aggregate(std::slice::from_ref(&out.to_path_buf()), out)
}

/// The files an optimisation job's folder holds when it finished (a one-to-one job writes
/// summary.json only); job.json is written first, so it is there too.
pub(super) const JOB_FILES: [&str; 5] = [
    "job.json",
    "config.toml",
    "best.json",
    "logbook.csv",
    "trajectory.csv",
];

/// Whether a job folder holds a finished result: summary.json, job.json and, for an
/// optimisation, every one of [`JOB_FILES`].
pub(super) fn job_finished(dir: &Path) -> bool {
    let summary = dir.join("summary.json");
    if !summary.is_file() || !dir.join("job.json").is_file() {
        return false;
    }
    let one_to_one = matches!(Summary::read(dir), Ok(Summary::OneToOne(_)));
    one_to_one || JOB_FILES.iter().all(|f| dir.join(f).is_file())
}

/// The HDM05 C3D files (`HDM*.c3d`) in `dir`, sorted, for the thesis preset.
pub fn hdm05_motions(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("--data {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_default();
            name.starts_with("HDM") && name.to_ascii_lowercase().ends_with(".c3d")
        })
        .collect();
    found.sort();
    Ok(found)
}

/// The run specification of a job (one-to-one jobs evaluate W = I on the §6 metrics; bcdm
/// needs no pairs).
pub(super) fn spec_for(manifest: &Manifest, job: &Job) -> Result<RunSpec> {
    let mut p = manifest.problem.clone();
    job.tradeoff
        .apply(&mut p)
        .map_err(|e| Error::Experiment(format!("job {}: {e}", job.id)))?;
    let p = &p;
    Ok(RunSpec {
        motion: job.motion.clone(),
        load: Default::default(),
        markers: manifest.resolve(&job.markers),
        robot: manifest.resolve(&manifest.robot),
        robot_options: manifest.robot_options(),
        problem: ProblemSpec {
            fitness: FitnessParams {
                kind: job.fitness.unwrap_or(FitnessKind::Bcdm),
                ..p.fitness
            },
            mapping: job.mapping,
            ..p.clone()
        },
        optimizer: match (job.mapping, manifest.optimizer_config(job.optimizer)) {
            (Mapping::Free, OptimizerConfig::Lbfgs(c)) => OptimizerConfig::Lbfgs(c.for_free()),
            (_, c) => c,
        },
        plan: manifest.plan(job),
        backend: manifest.backend,
        checkpoint_every: manifest.checkpoint_every,
        init_from: None,
    })
}

pub(super) fn run_job(
    manifest: &Manifest,
    job: &Job,
    dir: &Path,
    obs: &mut dyn Observer,
) -> Result<()> {
    let spec = spec_for(manifest, job)?;
    let s = run::setup(&spec)?;
    let results = ResultsDir::create(dir, Existing::Resume)?;
    match job.fitness {
        Some(_) => {
            let (mut eval, chosen) = backend::create(spec.backend, s.searched())?;
            let desc = eval.describe();
            run::optimize(&spec, &s, eval.as_mut(), chosen, &desc, &results, obs)?;
        }
        None => {
            let p = &s.problem;
            let ev = p.evaluate(&run::identity_weights(p)?);
            Summary::OneToOne(OneToOneSummary {
                kind: "one-to-one".into(),
                motion: job.motion.display().to_string(),
                marker_set: job.markers.clone(),
                terms: ev.terms.clone(),
                metrics: ev.metrics,
            })
            .write(results.work())?;
        }
    }
    results.publish()?;
    Ok(())
}
