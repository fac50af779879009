//! The experiment manifest: its TOML, the grids it spells, their expansion into jobs (each
//! with a stable id) and sharding, and the thesis' own manifest.

use super::*;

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

pub(super) fn is_default_robot_options(o: &RobotOptions) -> bool {
    *o == RobotOptions::default()
}

pub(super) fn default_robot() -> String {
    "ur5".into()
}
pub(super) fn default_backend() -> BackendKind {
    BackendKind::Auto
}
pub(super) fn default_checkpoint() -> usize {
    5
}

/// One grid: every motion × marker set × fitness (× the §16 trade-off axes), plus optional
/// one-to-one evaluations.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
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
    /// The §16 trade-off axes: each value list multiplies the jobs, each value replaces the
    /// `[problem]` one. μ of the motion term (as `--motion-weight`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub motion_weight: Vec<f64>,
    /// c of the motion term (as `--motion-gain`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub motion_gain: Vec<f64>,
    /// The §10 kinds that count (as `--constraints`: `all`, `pos,floor,coll`, …).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub constraints: Vec<String>,
    /// k of §10 (as `--time-scale`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub time_scale: Vec<f64>,
    /// Where the performer is placed (as `--place`: `fixed` at the problem's `root_offset`, or
    /// `auto`, optimised from there).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub place: Vec<crate::fitness::Place>,
    /// λ_S of the smoothness term (as `--smooth`, §16.3; `[problem]`'s `smooth_weight`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub smooth: Vec<f64>,
}

impl Grid {
    /// Whether the grid varies a §16 trade-off axis (then its report draws the front).
    pub fn is_tradeoff(&self) -> bool {
        !(self.motion_weight.is_empty()
            && self.motion_gain.is_empty()
            && self.constraints.is_empty()
            && self.time_scale.is_empty()
            && self.place.is_empty()
            && self.smooth.is_empty())
    }

    /// Every combination of the trade-off axes' values (one empty point without axes).
    pub fn tradeoff_points(&self) -> Vec<Tradeoff> {
        fn or_none<T: Clone>(v: &[T]) -> Vec<Option<T>> {
            if v.is_empty() {
                vec![None]
            } else {
                v.iter().cloned().map(Some).collect()
            }
        }
        let mut out = Vec::new();
        for &motion_weight in &or_none(&self.motion_weight) {
            for &motion_gain in &or_none(&self.motion_gain) {
                for constraints in or_none(&self.constraints) {
                    for &time_scale in &or_none(&self.time_scale) {
                        for &place in &or_none(&self.place) {
                            for &smooth in &or_none(&self.smooth) {
                                out.push(Tradeoff {
                                    motion_weight,
                                    motion_gain,
                                    constraints: constraints.clone(),
                                    time_scale,
                                    place,
                                    smooth,
                                });
                            }
                        }
                    }
                }
            }
        }
        out
    }
}

/// A job's values of the §16 trade-off axes (each absent: the `[problem]` value). Written into
/// job.json only when set, so jobs of grids without axes keep their fingerprints.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Tradeoff {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion_weight: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion_gain: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub constraints: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_scale: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub place: Option<crate::fitness::Place>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub smooth: Option<f64>,
}

impl Tradeoff {
    /// Whether no axis is set.
    pub fn is_empty(&self) -> bool {
        *self == Tradeoff::default()
    }

    /// The job id's suffix: `__mw3__mg1__c-pos-floor-coll__k1.15` for the axes set.
    pub fn suffix(&self) -> String {
        let mut s = String::new();
        if let Some(v) = self.motion_weight {
            s.push_str(&format!("__mw{v}"));
        }
        if let Some(v) = self.motion_gain {
            s.push_str(&format!("__mg{v}"));
        }
        if let Some(c) = &self.constraints {
            s.push_str(&format!("__c-{}", c.replace(',', "-")));
        }
        if let Some(v) = self.time_scale {
            s.push_str(&format!("__k{v}"));
        }
        if let Some(p) = self.place {
            s.push_str(&format!("__place-{}", p.name()));
        }
        if let Some(v) = self.smooth {
            s.push_str(&format!("__s{v}"));
        }
        s
    }

    /// The axes' values put into `problem`, validated.
    pub fn apply(&self, problem: &mut ProblemSpec) -> Result<()> {
        if let Some(v) = self.motion_weight {
            problem.fitness.motion_weight = v;
        }
        if let Some(v) = self.motion_gain {
            problem.fitness.motion_gain = v;
        }
        if let Some(c) = &self.constraints {
            problem.feasibility.constraints = crate::feasibility::Constraints::parse(c)?;
        }
        if let Some(v) = self.time_scale {
            problem.feasibility.time_scale = v;
        }
        if let Some(p) = self.place {
            problem.place = p;
        }
        if let Some(v) = self.smooth {
            problem.fitness.smooth_weight = v;
        }
        problem.validate()
    }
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
    /// The §16 trade-off axes' values of this job.
    #[serde(default, flatten)]
    pub tradeoff: Tradeoff,
}

pub(super) fn is_linear(m: &Mapping) -> bool {
    *m == Mapping::Linear
}

/// The `tradeoff` preset (§16.4) on one take: arm4 Euclidean with the affine W, the performer
/// 0.5 m above the mounting plane, ranked `strict` at k = 1.15, one L-BFGS run per point, and
/// the axes μ ∈ {0, 1, 5} × constraints ∈ {all five, geometry only} × place ∈ {fixed,
/// auto}: twelve jobs, a minute or two on two cores for a take of a few thousand frames.
pub fn tradeoff_manifest(motion: PathBuf) -> Manifest {
    let mut problem = ProblemSpec::default();
    problem.features.bias = true;
    problem.features.root_offset = [0.0, 0.0, 0.5];
    problem.feasibility.time_scale = 1.15;
    problem.ranking = crate::optim::Ranking::Strict;
    Manifest {
        runs: Some(1),
        grids: vec![Grid {
            name: "tradeoff".into(),
            markers: vec!["arm4".into()],
            fitness: vec![FitnessKind::Euclidean],
            optimizer: vec![OptimizerKind::Lbfgs],
            motion_weight: vec![0.0, 1.0, 5.0],
            constraints: vec!["all".into(), "pos,floor,coll".into()],
            place: vec![crate::fitness::Place::Fixed, crate::fitness::Place::Auto],
            ..Default::default()
        }],
        problem,
        ..thesis_manifest(vec![motion])
    }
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
                ..Default::default()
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
                ..Default::default()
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
            for point in g.tradeoff_points() {
                let mut p = self.problem.clone();
                point
                    .apply(&mut p)
                    .map_err(|e| Error::Experiment(format!("{here}: {e}")))?;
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
    pub(super) fn fingerprint(&self, job: &Job) -> Result<String> {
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
                                for tradeoff in g.tradeoff_points() {
                                    jobs.push(Job {
                                        id: sanitize(&format!("{id}{}", tradeoff.suffix())),
                                        grid: g.name.clone(),
                                        motion: motion.clone(),
                                        markers: m.clone(),
                                        fitness: Some(*f),
                                        optimizer: o,
                                        mapping,
                                        tradeoff,
                                    });
                                }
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
                        tradeoff: Tradeoff::default(),
                    });
                }
            }
        }
        jobs
    }
}

pub(super) fn sanitize(s: &str) -> String {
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
