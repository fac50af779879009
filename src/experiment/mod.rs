//! `experiment`: the thesis' experiment grids from a manifest, with per-job result folders,
//! checkpoints and resume, deterministic sharding and merging, and thesis-style tables.
//!
//! Jobs run one after another; each job's backend already uses every core (rayon over
//! individuals, or the GPU), so running jobs side by side would only contend. What happens is
//! reported through [`Hooks`]; nothing here prints.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::backend::{self, BackendKind};
use crate::choice::Choice;
use crate::error::{Error, Result};
use crate::fitness::{FitnessKind, FitnessParams, Mapping, VelocityMode};
use crate::io::{num, write_atomic, write_json, Csv};
use crate::mocap::{MarkerSet, Prepared};
use crate::optim::{
    CmaesConfig, GaConfig, GenRecord, LbfgsConfig, Observer, OptimizerConfig, OptimizerKind,
    RunPlan,
};
use crate::results::{
    Best, Existing, Lock, Logbook, OneToOneSummary, ResultFile, ResultsDir, Summary,
};
use crate::robot::{Robot, RobotOptions};
use crate::run::{self, RunSpec};
use crate::spec::ProblemSpec;

/// Returns an experiment error from a format string.
macro_rules! bail {
    ($($t:tt)*) => {
        return Err(Error::Experiment(format!($($t)*)))
    };
}

/// anyhow-style context for the many file and parse steps of an experiment.
trait Context<T> {
    fn context(self, what: &str) -> Result<T>;
    fn with_context<S: std::fmt::Display>(self, what: impl FnOnce() -> S) -> Result<T>;
}

impl<T> Context<T> for Option<T> {
    fn context(self, what: &str) -> Result<T> {
        self.ok_or_else(|| Error::Experiment(what.to_string()))
    }
    fn with_context<S: std::fmt::Display>(self, what: impl FnOnce() -> S) -> Result<T> {
        self.ok_or_else(|| Error::Experiment(what().to_string()))
    }
}

impl<T, E: std::fmt::Display> Context<T> for std::result::Result<T, E> {
    fn context(self, what: &str) -> Result<T> {
        self.map_err(|e| Error::Experiment(format!("{what}: {e}")))
    }
    fn with_context<S: std::fmt::Display>(self, what: impl FnOnce() -> S) -> Result<T> {
        self.map_err(|e| Error::Experiment(format!("{}: {e}", what())))
    }
}
use serde::{Deserialize, Serialize};
use serde_json::json;

/// The experiment manifest (TOML). Unknown keys are errors.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Motion files, relative to the manifest's folder (or absolute).
    pub motions: Vec<PathBuf>,
    #[serde(default = "default_robot")]
    pub robot: String,
    /// A URDF robot's chain and overlay: `[robot_options]` with `base`, `tip`, `extra` (a
    /// TOML path relative to the manifest).
    #[serde(default, skip_serializing_if = "is_default_robot_options")]
    pub robot_options: RobotOptions,
    #[serde(default = "default_backend")]
    pub backend: BackendKind,
    /// Checkpoint every N generations (0: only finished runs are kept).
    #[serde(default = "default_checkpoint")]
    pub checkpoint_every: usize,
    /// Independent runs of every optimisation job (default 3; a free-mapping job runs once).
    /// Manifests before the run plan gave it in an optimiser's table; that is still read.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub runs: Option<usize>,
    /// Seed of run 0 (run r uses seed + r).
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub ga: GaConfig,
    /// CMA-ES parameters, for grids with `optimizer = ["cmaes", …]`.
    #[serde(default)]
    pub cmaes: CmaesConfig,
    /// L-BFGS parameters, for grids with `optimizer = ["lbfgs", …]`.
    #[serde(default)]
    pub lbfgs: LbfgsConfig,
    /// Feature, fitness and §10 options shared by every job (the grids choose the fitness
    /// and the mapping).
    #[serde(default)]
    pub problem: ProblemSpec,
    #[serde(rename = "grid")]
    pub grids: Vec<Grid>,
    /// The manifest's folder: marker-set and robot files named relative to the manifest are
    /// found there (motions are made absolute on load).
    #[serde(skip)]
    pub base: Option<PathBuf>,
}

fn is_default_robot_options(o: &RobotOptions) -> bool {
    *o == RobotOptions::default()
}

fn default_robot() -> String {
    "ur5".into()
}
fn default_backend() -> BackendKind {
    BackendKind::Auto
}
fn default_checkpoint() -> usize {
    5
}

/// One grid: every motion × marker set × fitness, plus optional one-to-one evaluations.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    pub name: String,
    #[serde(default)]
    pub markers: Vec<String>,
    #[serde(default)]
    pub fitness: Vec<FitnessKind>,
    /// Marker sets evaluated with W = identity (need as many markers as robot joints).
    #[serde(default)]
    pub one_to_one: Vec<String>,
    /// Optimisers every markers × fitness pair is run with (default: the GA alone).
    #[serde(default)]
    pub optimizer: Vec<OptimizerKind>,
    /// Mappings (§15) every markers × fitness pair is run with (default: linear alone). A
    /// free-mapping job always runs L-BFGS (one start from the home pose, one run): the only
    /// optimiser that fits T × M genes.
    #[serde(default)]
    pub mapping: Vec<Mapping>,
}

/// One unit of work.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Job {
    pub id: String,
    pub grid: String,
    pub motion: PathBuf,
    pub markers: String,
    /// `None` for a one-to-one evaluation.
    pub fitness: Option<FitnessKind>,
    #[serde(default)]
    pub optimizer: OptimizerKind,
    /// Written only when free, so that linear jobs keep the fingerprints they had.
    #[serde(default, skip_serializing_if = "is_linear")]
    pub mapping: Mapping,
}

fn is_linear(m: &Mapping) -> bool {
    *m == Mapping::Linear
}

/// The thesis' two grids (§7 summary tables; thesis tables 5.3/5.9/5.15 and 5.7/5.8).
pub fn thesis_manifest(motions: Vec<PathBuf>) -> Manifest {
    Manifest {
        motions,
        robot: default_robot(),
        robot_options: RobotOptions::default(),
        backend: BackendKind::Auto,
        checkpoint_every: default_checkpoint(),
        runs: None,
        seed: 0,
        ga: GaConfig::default(),
        cmaes: CmaesConfig::default(),
        lbfgs: LbfgsConfig::default(),
        problem: ProblemSpec::default(),
        base: None,
        grids: vec![
            Grid {
                name: "full-body".into(),
                markers: vec!["full7".into(), "full20".into(), "full28".into()],
                fitness: vec![FitnessKind::Ejdm, FitnessKind::EjdmJl],
                one_to_one: vec![],
                optimizer: vec![],
                mapping: vec![],
            },
            Grid {
                name: "right-arm".into(),
                markers: vec!["arm2".into(), "arm3".into(), "arm4".into(), "arm8".into()],
                fitness: vec![
                    FitnessKind::Bcdm,
                    FitnessKind::Euclidean,
                    FitnessKind::BcdmEuclidean,
                ],
                one_to_one: vec!["arm6".into()],
                optimizer: vec![],
                mapping: vec![],
            },
        ],
    }
}

impl Manifest {
    /// `[robot_options]` with the overlay's path resolved against the manifest.
    pub fn robot_options(&self) -> RobotOptions {
        RobotOptions {
            extra: self
                .robot_options
                .extra
                .as_ref()
                .map(|p| PathBuf::from(self.resolve(&p.display().to_string()))),
            ..self.robot_options.clone()
        }
    }

    /// Reads a manifest; motion paths become relative to its folder.
    pub fn load(path: &Path) -> Result<Manifest> {
        let text = crate::io::read_capped(path, crate::io::MAX_TEXT_BYTES)?;
        let mut m = Manifest::parse(&text, path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        for p in &mut m.motions {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        m.base = Some(base.to_path_buf());
        Ok(m)
    }

    /// A manifest's text (`path` names it in errors), `runs` and `seed` also where older
    /// manifests wrote them: in the `[ga]`, `[cmaes]` or `[lbfgs]` table.
    pub fn parse(text: &str, path: &Path) -> Result<Manifest> {
        let what = path.display().to_string();
        let mut doc: toml::Table = toml::from_str(text).with_context(|| what.clone())?;
        for (key, found) in ["runs", "seed"]
            .into_iter()
            .zip(crate::optim::take_legacy_plan(&mut doc, &what)?)
        {
            let Some((table, v)) = found else { continue };
            if doc.contains_key(key) {
                bail!(
                    "{what}: `{key}` is given at the top and in [{table}]; give it once, at the \
                     top (it applies to every optimiser)"
                );
            }
            doc.insert(key.into(), v);
        }
        doc.try_into().with_context(|| what.clone())
    }

    /// The runs and seed of `job`: the manifest's, or one run for the free mapping.
    pub fn plan(&self, job: &Job) -> RunPlan {
        match job.mapping {
            Mapping::Linear => self.linear_plan(),
            Mapping::Free => RunPlan::for_mapping(Mapping::Free, None, self.seed),
        }
    }

    /// The runs and seed of the manifest's linear jobs: its `runs` (default 3) and `seed`.
    pub fn linear_plan(&self) -> RunPlan {
        RunPlan::for_mapping(Mapping::Linear, self.runs, self.seed)
    }

    /// A `markers` or `robot` entry as a loadable argument: presets and absolute paths as they
    /// are, a relative file path against the manifest's folder (every file a manifest names is
    /// relative to it, like its motions).
    pub fn resolve(&self, entry: &str) -> String {
        let presets = crate::mocap::markerset::PRESETS
            .iter()
            .chain(crate::robot::PRESETS);
        if presets.clone().any(|p| *p == entry) || Path::new(entry).is_absolute() {
            return entry.to_string();
        }
        match &self.base {
            Some(base) => base.join(entry).display().to_string(),
            None => entry.to_string(),
        }
    }

    /// Rejects missing files, unknown presets and impossible combinations before any job runs.
    pub fn validate(&self) -> Result<()> {
        if self.motions.is_empty() {
            bail!("manifest: `motions` is empty");
        }
        for (i, m) in self.motions.iter().enumerate() {
            if !m.is_file() {
                bail!("manifest: motions[{i}] = {} does not exist", m.display());
            }
        }
        if self.grids.is_empty() {
            bail!("manifest: no [[grid]] entries");
        }
        let robot = Robot::load_with(&self.resolve(&self.robot), &self.robot_options())
            .context("manifest: robot")?;
        self.ga.validate(1).context("manifest: [ga]")?;
        self.cmaes.validate(1).context("manifest: [cmaes]")?;
        self.lbfgs.validate(1).context("manifest: [lbfgs]")?;
        self.linear_plan().validate().context("manifest")?;
        // The [problem] table was parsed and validated into a ProblemSpec (`ProblemTable`); a
        // manifest built in code is checked the same way.
        self.problem
            .validate()
            .map_err(|e| Error::Experiment(format!("manifest: problem: {e}")))?;
        for (gi, g) in self.grids.iter().enumerate() {
            let here = format!("manifest: grid[{gi}] `{}`", g.name);
            if g.markers.is_empty() && g.one_to_one.is_empty() {
                bail!("{here}: no marker sets");
            }
            if !g.markers.is_empty() && g.fitness.is_empty() {
                bail!("{here}: `markers` given but no `fitness`");
            }
            if g.mapping.contains(&Mapping::Free) {
                // What `Problem::with_mapping` refuses, said before any job starts.
                if self.problem.features.bias {
                    bail!("{here}: mapping `free` optimises θ̂ itself; problem.bias (the affine W) does not apply");
                }
                for f in &g.fitness {
                    if f.limited() {
                        bail!("{here}: fitness `ejdm-jl` has no meaning for mapping `free`; use ejdm with problem.feasibility = \"strict\"");
                    }
                    if f.weights().uses_velocity()
                        && self.problem.fitness.velocity == VelocityMode::Weighted
                    {
                        bail!("{here}: fitness `{}` with mapping `free` needs problem.velocity = \"kinematic\" (the weighted V needs W)", f.name());
                    }
                }
            }
            for m in &g.markers {
                let set = MarkerSet::load(&self.resolve(m))
                    .with_context(|| format!("{here}: markers `{m}`"))?;
                for f in &g.fitness {
                    if f.needs_pairs() && !set.has_pairs() {
                        bail!(
                            "{here}: fitness `{}` needs paired markers, but marker set `{m}` has none",
                            f.name()
                        );
                    }
                }
            }
            for m in &g.one_to_one {
                let set = MarkerSet::load(&self.resolve(m))
                    .with_context(|| format!("{here}: one_to_one `{m}`"))?;
                if set.name == "raw" || set.markers.len() != robot.dof() {
                    bail!(
                        "{here}: one_to_one `{m}` has {} virtual markers but robot `{}` has {} joints",
                        set.markers.len(),
                        robot.name,
                        robot.dof()
                    );
                }
            }
        }
        // Every marker set must resolve against every motion (labels present and usable).
        for motion in &self.motions {
            let prepared = Prepared::load(motion, &Default::default())
                .with_context(|| format!("manifest: motion {}", motion.display()))?;
            for g in &self.grids {
                for m in g.markers.iter().chain(&g.one_to_one) {
                    let set = MarkerSet::load(&self.resolve(m))?;
                    set.resolve(&prepared.motion, &prepared.usable())
                        .with_context(|| {
                            format!("manifest: grid `{}`, motion {}", g.name, motion.display())
                        })?;
                }
            }
        }
        let mut ids: Vec<String> = self.jobs().into_iter().map(|j| j.id).collect();
        ids.sort();
        if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
            bail!("manifest: two jobs would share the folder `{}` (duplicate grid name or marker set?)", w[0]);
        }
        Ok(())
    }

    /// What a finished job's results depend on besides the job itself; a job folder computed
    /// under another configuration is not silently reused.
    ///
    /// The run plan is spelled inside the optimiser's table, the manifest's `runs` (default 3,
    /// whatever the mapping) and `seed`, as manifests before the [`RunPlan`] wrote them: job
    /// folders those finished keep their fingerprints (the keys are sorted, so the text is
    /// the same).
    fn fingerprint(&self, job: &Job) -> Result<String> {
        let mut optimizer =
            serde_json::to_value(self.optimizer_config(job.optimizer)).context("fingerprint")?;
        let table = optimizer
            .as_object_mut()
            .and_then(|o| o.values_mut().next())
            .and_then(|v| v.as_object_mut());
        if let Some(table) = table {
            let plan = self.linear_plan();
            table.insert("runs".into(), json!(plan.runs));
            table.insert("seed".into(), json!(plan.seed));
        }
        serde_json::to_string(&json!({
            "job": job,
            "motion_sha256": crate::io::sha256_file(&job.motion)?,
            "robot": self.robot,
            "backend": self.backend,
            "optimizer": optimizer,
            "problem": self.problem,
        }))
        .context("fingerprint")
    }

    /// The parameters of an optimiser as this manifest sets them (its `[ga]`, `[cmaes]` or
    /// `[lbfgs]` table); an optimiser without a table here runs with its defaults.
    pub fn optimizer_config(&self, kind: OptimizerKind) -> OptimizerConfig {
        [
            OptimizerConfig::Ga(self.ga.clone()),
            OptimizerConfig::Cmaes(self.cmaes.clone()),
            OptimizerConfig::Lbfgs(self.lbfgs.clone()),
        ]
        .into_iter()
        .find(|c| c.kind() == kind)
        .unwrap_or_else(|| OptimizerConfig::default_of(kind))
    }

    /// The job list, in a fixed order (grid, motion, marker set, fitness, optimiser). GA jobs
    /// keep the plain id `grid__motion__markers__fitness`; others add `__optimizer`.
    pub fn jobs(&self) -> Vec<Job> {
        let stems: Vec<String> = self
            .motions
            .iter()
            .map(|m| {
                m.file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            })
            .collect();
        let mut jobs = Vec::new();
        for g in &self.grids {
            for (mi, motion) in self.motions.iter().enumerate() {
                // Two motions with the same file name get their list position in the id.
                let stem = if stems.iter().filter(|s| **s == stems[mi]).count() > 1 {
                    format!("{}-{}", stems[mi], mi + 1)
                } else {
                    stems[mi].clone()
                };
                let optimizers = if g.optimizer.is_empty() {
                    vec![OptimizerKind::Ga]
                } else {
                    g.optimizer.clone()
                };
                let mappings = if g.mapping.is_empty() {
                    vec![Mapping::Linear]
                } else {
                    g.mapping.clone()
                };
                for m in &g.markers {
                    for f in &g.fitness {
                        for &mapping in &mappings {
                            // The free mapping has one optimiser: one job, named `__free`.
                            let runs: Vec<OptimizerKind> = match mapping {
                                Mapping::Linear => optimizers.clone(),
                                Mapping::Free => vec![OptimizerKind::Lbfgs],
                            };
                            for o in runs {
                                let mut id = format!("{}__{stem}__{}__{}", g.name, m, f.name());
                                if mapping == Mapping::Free {
                                    id = format!("{id}__free");
                                } else if o != OptimizerKind::Ga {
                                    id = format!("{id}__{}", o.name());
                                }
                                jobs.push(Job {
                                    id: sanitize(&id),
                                    grid: g.name.clone(),
                                    motion: motion.clone(),
                                    markers: m.clone(),
                                    fitness: Some(*f),
                                    optimizer: o,
                                    mapping,
                                });
                            }
                        }
                    }
                }
                for m in &g.one_to_one {
                    jobs.push(Job {
                        id: sanitize(&format!("{}__{stem}__{}__one-to-one", g.name, m)),
                        grid: g.name.clone(),
                        motion: motion.clone(),
                        markers: m.clone(),
                        fitness: None,
                        optimizer: OptimizerKind::Ga,
                        mapping: Mapping::Linear,
                    });
                }
            }
        }
        jobs
    }
}

fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// `I/N`: the I-th (1-based) of N slices; job k belongs to slice k mod N + 1.
pub fn parse_shard(s: &str) -> Result<(usize, usize)> {
    let (i, n) = s
        .split_once('/')
        .with_context(|| format!("--shard `{s}`: expected I/N"))?;
    let (i, n): (usize, usize) = (
        i.trim()
            .parse()
            .with_context(|| format!("--shard `{s}`: I is not a number"))?,
        n.trim()
            .parse()
            .with_context(|| format!("--shard `{s}`: N is not a number"))?,
    );
    if n == 0 || i == 0 || i > n {
        bail!("--shard `{s}`: need 1 ≤ I ≤ N");
    }
    Ok((i, n))
}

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
const JOB_FILES: [&str; 5] = [
    "job.json",
    "config.toml",
    "best.json",
    "logbook.csv",
    "trajectory.csv",
];

/// Whether a job folder holds a finished result: summary.json, job.json and, for an
/// optimisation, every one of [`JOB_FILES`].
fn job_finished(dir: &Path) -> bool {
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
fn spec_for(manifest: &Manifest, job: &Job) -> RunSpec {
    let p = &manifest.problem;
    RunSpec {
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
    }
}

fn run_job(manifest: &Manifest, job: &Job, dir: &Path, obs: &mut dyn Observer) -> Result<()> {
    let spec = spec_for(manifest, job);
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

/// One row of results.csv.
#[derive(Debug, Clone, Serialize)]
struct Row {
    grid: String,
    motion: String,
    markers: String,
    n: usize,
    method: String,
    /// `ga`, `cmaes`, `lbfgs`; empty for one-to-one.
    optimizer: String,
    runs: usize,
    avg_min: Option<f64>,
    avg_max: Option<f64>,
    avg_avg: Option<f64>,
    avg_std: Option<f64>,
    best: Option<f64>,
    mse_pos_mm2: f64,
    rmse_pos_mm: f64,
    mse_qom_rad2: f64,
    /// The best mapping's §10 violation G (frames at the recorded k).
    g: Option<f64>,
    /// G ≤ 1e-9.
    feasible: Option<bool>,
    /// The verdict's failing checks (`velocity 10/810 frames; floor 3/810 frames`), empty
    /// when it is `yes`.
    failing: String,
    #[serde(skip)]
    logbook: Vec<GenRecord>,
    #[serde(skip)]
    final_best: Vec<f64>,
}

/// `job.json`: the job and the fingerprint of everything its results depend on.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct JobRecord {
    #[serde(flatten)]
    job: Job,
    #[serde(default)]
    fingerprint: String,
}

impl ResultFile for JobRecord {
    const FILE: &'static str = "job.json";
    fn read(dir: &Path) -> Result<Self> {
        let path = Self::path(dir);
        let text = crate::io::read_capped(&path, crate::io::MAX_TEXT_BYTES)?;
        serde_json::from_str(&text).with_context(|| format!("{}", path.display()))
    }
    fn write(&self, dir: &Path) -> Result<()> {
        write_json(&Self::path(dir), self)
    }
}

fn row_of(dir: &Path) -> Result<Row> {
    let job = JobRecord::read(dir)?.job;
    let summary = Summary::read(dir)?;
    let motion = job
        .motion
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let n = MarkerSet::load(&job.markers)
        .map(|s| s.markers.len())
        .unwrap_or(0);
    let failing_of = |verdict: Option<&str>| {
        verdict
            .and_then(|v| v.split_once(" — "))
            .map(|(_, list)| list.replace(", ", "; "))
            .unwrap_or_default()
    };
    let opt = match summary {
        Summary::OneToOne(one) => {
            let m = &one.metrics;
            return Ok(Row {
                grid: job.grid,
                motion,
                markers: job.markers,
                n,
                method: "one-to-one".into(),
                optimizer: String::new(),
                runs: 0,
                avg_min: None,
                avg_max: None,
                avg_avg: None,
                avg_std: None,
                best: None,
                mse_pos_mm2: m.mse_pos_mm2,
                rmse_pos_mm: m.rmse_pos_mm,
                mse_qom_rad2: m.mse_qom_rad2,
                g: None,
                feasible: None,
                failing: String::new(),
                logbook: vec![],
                final_best: vec![],
            });
        }
        Summary::Optimize(opt) => opt,
        Summary::Retarget(_) => {
            return Err(Error::Experiment(format!(
                "{}: a retarget's summary.json in an experiment's job folder",
                dir.display()
            )))
        }
    };
    let best = Best::read(dir)?;
    let metrics = &best.overall.metrics;
    let o = &opt.over_runs;
    Ok(Row {
        grid: job.grid,
        motion,
        markers: job.markers,
        n,
        method: job
            .fitness
            .map(|f| f.name().to_string())
            .unwrap_or_default(),
        optimizer: job.optimizer.name().into(),
        runs: o.runs,
        avg_min: Some(o.avg_min),
        avg_max: Some(o.avg_max),
        avg_avg: Some(o.avg_avg),
        avg_std: Some(o.avg_std),
        best: Some(o.best),
        mse_pos_mm2: metrics.mse_pos_mm2,
        rmse_pos_mm: metrics.rmse_pos_mm,
        mse_qom_rad2: metrics.mse_qom_rad2,
        g: opt.feasibility.as_ref().map(|f| f.g),
        feasible: opt.feasibility.as_ref().map(|f| f.feasible),
        failing: failing_of(opt.verdict.as_deref()),
        logbook: Logbook::read(dir)?.rows,
        final_best: best.runs.iter().map(|r| r.fitness).collect(),
    })
}

/// The one-row-per-job table, `results.csv`.
const RESULTS_COLUMNS: [&str; 18] = [
    "grid",
    "motion",
    "markers",
    "n",
    "method",
    "optimizer",
    "runs",
    "avg_min",
    "avg_max",
    "avg_avg",
    "avg_std",
    "best",
    "mse_pos_mm2",
    "rmse_pos_mm",
    "mse_qom_rad2",
    "G",
    "feasible",
    "failing",
];

/// `results.json`.
#[derive(Serialize)]
struct ResultsJson<'a> {
    results: &'a [&'a Row],
}

/// Collects every finished job under `dirs/jobs/*` into `out`: results.csv, results.json,
/// tables.md and the comparison plots.
pub fn aggregate(dirs: &[PathBuf], out: &Path) -> Result<()> {
    let mut rows: BTreeMap<String, Row> = BTreeMap::new();
    let mut order: Vec<String> = Vec::new();
    for d in dirs {
        let manifest_jobs = match std::fs::read_to_string(d.join("manifest.toml")) {
            Ok(text) => Manifest::parse(&text, &d.join("manifest.toml"))
                .map(|m| m.jobs())
                .unwrap_or_default(),
            Err(_) => vec![],
        };
        for j in &manifest_jobs {
            if !order.contains(&j.id) {
                order.push(j.id.clone());
            }
        }
        let jobs = d.join("jobs");
        let Ok(entries) = std::fs::read_dir(&jobs) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            // Hidden entries are locks and staging folders of unfinished jobs.
            let hidden = e.file_name().to_string_lossy().starts_with('.');
            if !hidden && job_finished(&p) {
                let id = e.file_name().to_string_lossy().into_owned();
                if !order.contains(&id) {
                    order.push(id.clone());
                }
                rows.insert(id, row_of(&p)?);
            }
        }
    }
    let rows: Vec<&Row> = order.iter().filter_map(|id| rows.get(id)).collect();
    let mut csv = Csv::new(RESULTS_COLUMNS);
    let o = |v: Option<f64>| v.map(num).unwrap_or_default();
    for r in &rows {
        csv.row(|c| {
            c.text(&r.grid)
                .text(&r.motion)
                .text(&r.markers)
                .cell(r.n)
                .text(&r.method)
                .text(&r.optimizer)
                .cell(r.runs);
            for v in [r.avg_min, r.avg_max, r.avg_avg, r.avg_std, r.best] {
                c.cell(o(v));
            }
            c.nums([&r.mse_pos_mm2, &r.rmse_pos_mm, &r.mse_qom_rad2])
                .cell(o(r.g))
                .cell(r.feasible.map(|b| b.to_string()).unwrap_or_default())
                .text(&r.failing);
        });
    }
    csv.write(&out.join("results.csv"))?;
    write_json(&out.join("results.json"), &ResultsJson { results: &rows })?;
    write_atomic(&out.join("tables.md"), tables(&rows).as_bytes())?;
    plots(&rows, out)?;
    Ok(())
}

/// Rows grouped by (grid, motion), in first-seen order: one table or plot per group.
fn by_grid_and_motion<'a>(rows: &[&'a Row]) -> Vec<((String, String), Vec<&'a Row>)> {
    let mut groups: Vec<((String, String), Vec<&Row>)> = Vec::new();
    for &r in rows {
        let key = (r.grid.clone(), r.motion.clone());
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(r),
            None => groups.push((key, vec![r])),
        }
    }
    groups
}

fn tables(rows: &[&Row]) -> String {
    let mut md = String::from("# Experiment results\n\n");
    for ((grid, motion), sel) in by_grid_and_motion(rows) {
        let sel: Vec<&&Row> = sel.iter().collect();
        let ga: Vec<&&Row> = sel
            .iter()
            .copied()
            .filter(|r| r.avg_min.is_some())
            .collect();
        if !ga.is_empty() {
            md.push_str(&format!(
                "## {grid} — {motion}: fitness (average over runs of the final generation)\n\n\
                 | markers | n | fitness | optimizer | runs | avg min | avg max | avg mean | avg std | best |\n\
                 |---|---:|---|---|---:|---:|---:|---:|---:|---:|\n"
            ));
            for r in &ga {
                let f = |v: Option<f64>| v.map_or("-".into(), |x| format!("{x:.4}"));
                md.push_str(&format!(
                    "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                    r.markers,
                    r.n,
                    r.method,
                    r.optimizer,
                    r.runs,
                    f(r.avg_min),
                    f(r.avg_max),
                    f(r.avg_avg),
                    f(r.avg_std),
                    f(r.best)
                ));
            }
            md.push('\n');
        }
        md.push_str(&format!(
            "## {grid} — {motion}: error of the best mapping\n\n\
             | method | optimizer | markers | n | mse_pos (mm²) | rmse_pos (mm) | mse_qom (rad²) | G | feasible | failing checks |\n\
             |---|---|---|---:|---:|---:|---:|---:|---|---|\n"
        ));
        let mut by_method: Vec<&&Row> = sel.clone();
        by_method
            .sort_by(|a, b| (&a.method, &a.optimizer, a.n).cmp(&(&b.method, &b.optimizer, b.n)));
        for r in by_method {
            md.push_str(&format!(
                "| {} | {} | {} | {} | {:.1} | {:.1} | {:.4} | {} | {} | {} |\n",
                r.method,
                if r.optimizer.is_empty() {
                    "-"
                } else {
                    &r.optimizer
                },
                r.markers,
                r.n,
                r.mse_pos_mm2,
                r.rmse_pos_mm,
                r.mse_qom_rad2,
                r.g.map_or("-".into(), |g| format!("{g:.3e}")),
                r.feasible.map_or("-", |b| if b { "yes" } else { "no" }),
                if r.failing.is_empty() {
                    "-"
                } else {
                    &r.failing
                }
            ));
        }
        md.push('\n');
    }
    md
}

/// Comparison plots per grid and motion: convergence per configuration and final-best box plots.
fn plots(rows: &[&Row], out: &Path) -> Result<()> {
    let with_logbook: Vec<&Row> = rows
        .iter()
        .copied()
        .filter(|r| !r.logbook.is_empty())
        .collect();
    for ((grid, motion), sel) in by_grid_and_motion(&with_logbook) {
        let label = |r: &Row| match r.optimizer.as_str() {
            "ga" | "" => format!("{} {}", r.markers, r.method),
            o => format!("{} {} {o}", r.markers, r.method),
        };
        let conv: Vec<(String, Vec<GenRecord>)> =
            sel.iter().map(|r| (label(r), r.logbook.clone())).collect();
        let boxes: Vec<(String, Vec<f64>)> = sel
            .iter()
            .map(|r| (label(r), r.final_best.clone()))
            .collect();
        let stem = sanitize(&format!("{grid}__{motion}"));
        crate::report::plots::convergence_svg(
            &out.join(format!("convergence__{stem}.svg")),
            &format!("Convergence — {grid}, {motion}"),
            &conv,
        )?;
        crate::report::plots::box_svg(
            &out.join(format!("final_best__{stem}.svg")),
            &format!("Final best fitness per configuration — {grid}, {motion}"),
            &boxes,
        )?;
    }
    Ok(())
}

/// What [`merge`] combined.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MergeReport {
    /// Shard folders read.
    pub folders: usize,
    /// Jobs of the manifest.
    pub expected: usize,
    /// Finished jobs found and merged.
    pub merged: usize,
    /// Jobs of the manifest without a finished result in any folder.
    pub missing: Vec<String>,
}

/// `experiment merge DIR... --out OUT`: copies the shards' finished jobs into OUT and writes the
/// same tables an unsharded run produces. A set in which some job of the manifest has no finished
/// result (a failed or missing shard) is refused before anything is written, unless
/// `allow_partial`.
pub fn merge(dirs: &[PathBuf], out: &Path, allow_partial: bool) -> Result<MergeReport> {
    if dirs.is_empty() {
        bail!("experiment merge: give at least one shard folder");
    }
    let mut manifest: Option<(PathBuf, toml::Value, String)> = None;
    let mut expected: Vec<String> = Vec::new();
    let mut found: BTreeMap<String, PathBuf> = BTreeMap::new();
    let mut fingerprints: BTreeMap<String, (String, PathBuf)> = BTreeMap::new();
    for d in dirs {
        let entries = std::fs::read_dir(d.join("jobs"))
            .with_context(|| format!("{}: not an experiment folder", d.display()))?;
        let path = d.join("manifest.toml");
        let text = crate::io::read_capped(&path, crate::io::MAX_TEXT_BYTES).with_context(|| {
            format!(
                "{}: not an experiment folder (no manifest.toml)",
                d.display()
            )
        })?;
        let value: toml::Value =
            toml::from_str(&text).with_context(|| format!("{}", path.display()))?;
        // Shards of one experiment share its manifest exactly (same grid, same settings).
        match &manifest {
            Some((first, v, _)) if *v != value => bail!(
                "experiment merge: {} and {} are different experiments (their manifest.toml \
                 differ); merge shards of one manifest only",
                first.display(),
                path.display()
            ),
            Some(_) => {}
            None => manifest = Some((path.clone(), value, text.clone())),
        }
        let m = Manifest::parse(&text, &path)?;
        for j in m.jobs() {
            if !expected.contains(&j.id) {
                expected.push(j.id);
            }
        }
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') || !job_finished(&e.path()) {
                continue;
            }
            let fp = JobRecord::read(&e.path())?.fingerprint;
            if let Some((other, at)) = fingerprints.get(&name) {
                if *other != fp {
                    bail!(
                        "experiment merge: job {name} was computed with different settings in \
                         {} and {}",
                        at.display(),
                        e.path().display()
                    );
                }
            }
            fingerprints.insert(name.clone(), (fp, e.path()));
            found.entry(name).or_insert_with(|| e.path());
        }
    }
    let manifest_text = manifest.as_ref().map(|(_, _, t)| t.clone());
    // The output: new, empty, one of the inputs, or an earlier merge of the same experiment.
    if out.exists() {
        let own = out.join("manifest.toml");
        let same = own.is_file()
            && crate::io::read_capped(&own, crate::io::MAX_TEXT_BYTES)
                .ok()
                .and_then(|t| toml::from_str::<toml::Value>(&t).ok())
                == manifest.as_ref().map(|(_, v, _)| v.clone());
        let empty = std::fs::read_dir(out).is_ok_and(|mut d| d.next().is_none());
        if !same && !empty {
            bail!(
                "experiment merge: --out {} holds something else (another experiment's results \
                 or other files); merge into a new or empty folder",
                out.display()
            );
        }
    }
    let missing: Vec<String> = expected
        .iter()
        .filter(|id| !found.contains_key(*id))
        .cloned()
        .collect();
    if !missing.is_empty() && !allow_partial {
        let shown: Vec<&str> = missing.iter().take(5).map(String::as_str).collect();
        bail!(
            "experiment merge: {} of {} jobs have no finished result in the {} folders given ({}{}); \
             a shard failed or is missing — rerun it with --resume, or pass --allow-partial to merge \
             what there is",
            missing.len(),
            expected.len(),
            dirs.len(),
            shown.join(", "),
            if missing.len() > shown.len() { ", …" } else { "" }
        );
    }
    let _lock = Lock::acquire(out)?;
    std::fs::create_dir_all(out.join("jobs")).map_err(|e| Error::io(out.join("jobs"), e))?;
    if let Some(text) = &manifest_text {
        write_atomic(&out.join("manifest.toml"), text.as_bytes())?;
    }
    for (name, src) in &found {
        let dst = out.join("jobs").join(name);
        if src.canonicalize().ok() == dst.canonicalize().ok() {
            continue;
        }
        std::fs::create_dir_all(&dst).map_err(|e| Error::io(&dst, e))?;
        for f in std::fs::read_dir(src)
            .map_err(|e| Error::io(src, e))?
            .flatten()
        {
            if f.path().is_file() {
                std::fs::copy(f.path(), dst.join(f.file_name()))
                    .map_err(|e| Error::io(f.path(), e))?;
            }
        }
    }
    aggregate(&[out.to_path_buf()], out)?;
    Ok(MergeReport {
        folders: dirs.len(),
        expected: expected.len(),
        merged: found.len(),
        missing,
    })
}
