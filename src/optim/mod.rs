//! Optimisers behind one ask/tell seam (§13), and the [`Driver`] that owns the loop around them.
//!
//! An optimiser proposes a batch of genomes ([`Optimizer::ask`]), receives their values
//! ([`Optimizer::tell`]) and keeps all its state in one serialisable struct; it never calls an
//! evaluator itself (evosax's ask/tell). The [`Driver`] (argmin's `Executor`) owns everything
//! else: runs and their seeds, the evaluator calls, observers (progress, logbook), checkpoints
//! and the hall of fame. Every optimiser sees the same problem: genomes of L real genes
//! (W row-major), values ranked by the §10 order ([`Ranking`]).
//!
//! Optimisers: [`Ga`] (§7, the default), [`Cmaes`] (sep- or full CMA-ES with IPOP restarts) and
//! [`Lbfgs`] (limited-memory BFGS on the exact gradient, several starts, exterior penalty for
//! the §10 rankings).
//!
//! Adding an optimiser (three files, `docs/extending.md`): implement [`Optimizer`] in a new
//! file with a serde-serialisable state; here, add its name to [`OptimizerKind`], a variant to
//! [`AnyOptimizer`] (checkpoints hold it) and to [`OptimizerConfig`] (the compiler lists the
//! arms), and its place in [`OptimizerConfig::line_up`]; in `options.rs`, its arm of
//! [`OptimizerOptions::config`] and any setting of its own (the CLI's flags and Python's
//! keywords follow from [`SETTINGS`]). Manifests then run it with its defaults (a `[name]`
//! table in `experiment::Manifest` would make them settable there).

pub mod cmaes;
pub mod driver;
pub mod ga;
pub mod lbfgs;
pub mod ops;
pub mod options;
pub mod sweep;

use std::cmp::Ordering;

use serde::{Deserialize, Serialize};

use crate::backend::Gradients;
use crate::error::Result;

pub use cmaes::{Cmaes, CmaesConfig, CmaesParams};
pub use driver::{
    stats, summarize, Checkpoint, CheckpointSink, Driver, GenRecord, NoCheckpoints, Observer,
    RunProgress, RunResult, Silent, Summary,
};
pub use ga::{Ga, GaConfig};
pub use lbfgs::{Lbfgs, LbfgsConfig};
pub use options::{OptimizerOptions, Setting, SettingKind, SETTINGS};

/// What an optimiser learns about one genome: the fitness f (§6, minimised) and the total
/// violation G (§10; 0 when feasibility is not computed). Non-finite values are stored as +∞,
/// so they rank worst and never best.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Value {
    #[serde(with = "crate::io::json_f64")]
    pub f: f64,
    #[serde(with = "crate::io::json_f64")]
    pub g: f64,
}

impl Value {
    /// A value with fitness `f` and violation `g`, non-finite entries mapped to +∞.
    pub fn new(f: f64, g: f64) -> Value {
        let clean = |x: f64| if x.is_finite() { x } else { f64::INFINITY };
        Value {
            f: clean(f),
            g: clean(g),
        }
    }

    /// A value of fitness alone (G = 0).
    pub fn fitness(f: f64) -> Value {
        Value::new(f, 0.0)
    }
}

/// The largest |gene| an optimiser's settings may ask for (mu, sigma, init, x0, sigma0).
pub const MAX_GENE: f64 = 1e6;

/// Largest population (GA P, CMA-ES λ) a run may ask for.
pub const MAX_POP: usize = 1_000_000;
/// Largest number of GA generations.
pub const MAX_GENS: usize = 1_000_000;
/// Largest number of independent runs.
pub const MAX_RUNS: usize = 10_000;
/// Largest evaluation budget per run.
pub const MAX_EVALS: usize = 1_000_000_000;

/// G at or below this counts as feasible (§10).
pub use crate::feasibility::FEASIBLE;

/// The order candidates are ranked by (§10): tournaments, elitism, the hall of fame and every
/// optimiser use it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Ranking {
    /// By fitness f alone (the thesis' method; G is only reported).
    #[default]
    Fitness,
    /// Deb's feasibility rules: smaller G first, feasible ones (G ≤ 1e-9) equal, then f.
    Strict,
    /// By f + ρ·G.
    Penalty { rho: f64 },
}

impl Ranking {
    /// Parses `--feasibility`: `off` (f alone), `strict` (Deb's rules) or `penalty:ρ` (ρ > 0).
    pub fn parse(text: &str) -> Result<Ranking> {
        let bad = |why: &str| crate::Error::param("feasibility", text, why.to_string());
        match text.trim() {
            "off" => Ok(Ranking::Fitness),
            "strict" => Ok(Ranking::Strict),
            other => {
                let rho = other
                    .strip_prefix("penalty:")
                    .ok_or_else(|| bad("must be off, strict or penalty:ρ (e.g. penalty:100)"))?;
                let rho: f64 = rho
                    .trim()
                    .parse()
                    .map_err(|_| bad("ρ in penalty:ρ must be a number"))?;
                if !(rho.is_finite() && rho > 0.0 && rho <= 1e12) {
                    return Err(bad("ρ in penalty:ρ must be in (0, 1e12]"));
                }
                Ok(Ranking::Penalty { rho })
            }
        }
    }

    /// The `--feasibility` spelling of this ranking.
    pub fn name(self) -> String {
        match self {
            Ranking::Fitness => "off".into(),
            Ranking::Strict => "strict".into(),
            Ranking::Penalty { rho } => format!("penalty:{rho}"),
        }
    }

    /// `Less` when `a` ranks before (is better than) `b`.
    pub fn cmp(self, a: &Value, b: &Value) -> Ordering {
        match self {
            Ranking::Fitness => a.f.total_cmp(&b.f),
            Ranking::Strict => {
                let g = |v: &Value| if v.g <= FEASIBLE { 0.0 } else { v.g };
                g(a).total_cmp(&g(b)).then(a.f.total_cmp(&b.f))
            }
            Ranking::Penalty { rho } => (a.f + rho * a.g).total_cmp(&(b.f + rho * b.g)),
        }
    }

    /// Whether `a` ranks strictly before `b`.
    pub fn better(self, a: &Value, b: &Value) -> bool {
        self.cmp(a, b) == Ordering::Less
    }

    /// Indices of `values` best first; ties keep their order (stable).
    pub fn ranked(self, values: &[Value]) -> Vec<usize> {
        let mut idx: Vec<usize> = (0..values.len()).collect();
        idx.sort_by(|&a, &b| self.cmp(&values[a], &values[b]));
        idx
    }
}

/// A batch an optimiser wants evaluated: `genomes` is count × L, row-major; `gradients` asks for
/// ∇f (and, when the ranking uses G, ∇G) of each as well. An empty batch is valid (a GA generation that changed nobody).
#[derive(Debug, Clone, PartialEq)]
pub struct Request {
    pub genomes: Vec<f64>,
    pub gradients: bool,
}

/// What a [`Optimizer::tell`] that completes a generation (or iteration) reports for the
/// logbook: evaluations and gradients it cost, and the values the statistics describe (the GA's
/// whole population, CMA-ES's offspring, …).
#[derive(Debug, Clone, PartialEq)]
pub struct Generation {
    pub nevals: usize,
    /// Gradients (None: the optimiser never asks for any, and the logbook has no `ngrads`).
    pub ngrads: Option<usize>,
    pub values: Vec<Value>,
}

/// The ask/tell seam every optimiser implements.
pub trait Optimizer {
    /// Genes per genome L.
    fn genes(&self) -> usize;
    /// The next batch to evaluate.
    fn ask(&mut self) -> Result<Request>;
    /// The values (and, when asked, the gradients) of the last ask, in order.
    /// Returns the generation's record when this tell completed one.
    fn tell(
        &mut self,
        values: &[Value],
        gradients: Option<&Gradients>,
    ) -> Result<Option<Generation>>;
    /// Whether the optimiser has finished (budget spent or converged).
    fn done(&self) -> bool;
}

/// Every optimiser, as one serialisable type: checkpoints hold it, and the driver runs it.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AnyOptimizer {
    Ga(Ga),
    Cmaes(Cmaes),
    Lbfgs(Lbfgs),
}

impl Optimizer for AnyOptimizer {
    fn genes(&self) -> usize {
        match self {
            AnyOptimizer::Ga(o) => o.genes(),
            AnyOptimizer::Cmaes(o) => o.genes(),
            AnyOptimizer::Lbfgs(o) => o.genes(),
        }
    }
    fn ask(&mut self) -> Result<Request> {
        match self {
            AnyOptimizer::Ga(o) => o.ask(),
            AnyOptimizer::Cmaes(o) => o.ask(),
            AnyOptimizer::Lbfgs(o) => o.ask(),
        }
    }
    fn tell(
        &mut self,
        values: &[Value],
        gradients: Option<&Gradients>,
    ) -> Result<Option<Generation>> {
        match self {
            AnyOptimizer::Ga(o) => o.tell(values, gradients),
            AnyOptimizer::Cmaes(o) => o.tell(values, gradients),
            AnyOptimizer::Lbfgs(o) => o.tell(values, gradients),
        }
    }
    fn done(&self) -> bool {
        match self {
            AnyOptimizer::Ga(o) => o.done(),
            AnyOptimizer::Cmaes(o) => o.done(),
            AnyOptimizer::Lbfgs(o) => o.done(),
        }
    }
}

/// Which optimiser, by name (a manifest's `optimizer` grid axis).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum OptimizerKind {
    /// §7.
    #[default]
    Ga,
    /// §13.
    Cmaes,
    /// §13, on the exact gradient.
    Lbfgs,
}

crate::choice::choice!(OptimizerKind {
    Ga => "ga",
    Cmaes => "cmaes",
    Lbfgs => "lbfgs",
});

/// The configuration of one optimiser, from which the driver builds one per run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OptimizerConfig {
    Ga(GaConfig),
    Cmaes(CmaesConfig),
    Lbfgs(LbfgsConfig),
}

/// How an optimiser is run, whichever it is: `runs` independent runs, run r with seed
/// seed + r. The driver holds it; config.toml writes it as `[plan]`, a manifest as its
/// top-level `runs` and `seed`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunPlan {
    /// Independent runs.
    pub runs: usize,
    /// Run r uses seed + r.
    pub seed: u64,
}

impl Default for RunPlan {
    /// Three runs from seed 0 (the thesis' three runs).
    fn default() -> Self {
        RunPlan { runs: 3, seed: 0 }
    }
}

impl RunPlan {
    /// The plan for genomes of `mapping` from seed `seed`: `runs` runs, by default three, or
    /// one for the free mapping (L-BFGS from one deterministic start: every seed gives the
    /// same run). Not checked: see [`RunPlan::validate`].
    pub fn for_mapping(
        mapping: crate::fitness::Mapping,
        runs: Option<usize>,
        seed: u64,
    ) -> RunPlan {
        let default = match mapping {
            crate::fitness::Mapping::Linear => RunPlan::default().runs,
            crate::fitness::Mapping::Free => 1,
        };
        RunPlan {
            runs: runs.unwrap_or(default),
            seed,
        }
    }

    /// `runs` within 1 ..= [`MAX_RUNS`].
    pub fn validate(&self) -> Result<()> {
        crate::io::check_range("runs", self.runs, 1, MAX_RUNS)
    }
}

/// Takes `runs` and `seed` out of the `[ga]`, `[cmaes]` and `[lbfgs]` tables of `doc`, where
/// config.toml files and manifests wrote them before the [`RunPlan`] (`what` names the file
/// in the error when two tables disagree). Returns what it found.
pub fn take_legacy_plan(
    doc: &mut toml::Table,
    what: &str,
) -> Result<[Option<(&'static str, toml::Value)>; 2]> {
    let mut found: [Option<(&'static str, toml::Value)>; 2] = [None, None];
    for table in ["ga", "cmaes", "lbfgs"] {
        let Some(toml::Value::Table(t)) = doc.get_mut(table) else {
            continue;
        };
        for (slot, key) in found.iter_mut().zip(["runs", "seed"]) {
            let Some(v) = t.remove(key) else { continue };
            match slot {
                Some((first, old)) if *old != v => {
                    return Err(crate::Error::Data {
                        context: what.into(),
                        what: format!(
                            "[{first}] and [{table}] give different `{key}` ({old} and {v}); \
                             runs and seed are the same for every optimiser: write one `{key}` \
                             at the top of the file"
                        ),
                    })
                }
                Some(_) => {}
                None => *slot = Some((table, v)),
            }
        }
    }
    Ok(found)
}
impl OptimizerConfig {
    /// The line-up `compare` runs on one problem: the GA as configured (`ga`), then every
    /// other optimiser (CMA-ES diagonal and full, L-BFGS with the gradient cost `grad_cost`
    /// measured on the backend) within the same `evals` budget. A new optimiser joins it here.
    pub fn line_up(
        ga: GaConfig,
        evals: usize,
        grad_cost: f64,
    ) -> Vec<(&'static str, OptimizerConfig)> {
        vec![
            ("ga", OptimizerConfig::Ga(ga)),
            (
                "cmaes",
                OptimizerConfig::Cmaes(CmaesConfig {
                    evals,
                    ..CmaesConfig::default()
                }),
            ),
            (
                "cmaes-full",
                OptimizerConfig::Cmaes(CmaesConfig {
                    full: true,
                    evals,
                    ..CmaesConfig::default()
                }),
            ),
            (
                "lbfgs",
                OptimizerConfig::Lbfgs(LbfgsConfig {
                    evals,
                    grad_cost: Some(grad_cost),
                    ..LbfgsConfig::default()
                }),
            ),
        ]
    }

    /// `kind` with its default parameters (for linear genomes).
    pub fn default_of(kind: OptimizerKind) -> OptimizerConfig {
        OptimizerOptions {
            optimizer: Some(kind),
            ..OptimizerOptions::default()
        }
        .config(crate::fitness::Mapping::Linear)
        .expect("the defaults are valid")
    }

    /// Which optimiser.
    pub fn kind(&self) -> OptimizerKind {
        match self {
            OptimizerConfig::Ga(_) => OptimizerKind::Ga,
            OptimizerConfig::Cmaes(_) => OptimizerKind::Cmaes,
            OptimizerConfig::Lbfgs(_) => OptimizerKind::Lbfgs,
        }
    }

    /// The name used on the command line and in reports.
    pub fn name(&self) -> &'static str {
        use crate::choice::Choice;
        self.kind().name()
    }
    /// What summary.json calls `pop`: the GA's P, CMA-ES's initial λ, L-BFGS's starts.
    pub fn pop(&self) -> usize {
        match self {
            OptimizerConfig::Ga(c) => c.pop,
            OptimizerConfig::Cmaes(c) => c.pop,
            OptimizerConfig::Lbfgs(c) => c.starts,
        }
    }

    /// Generations (or iterations) a run records, for progress bars; `None` when unknown.
    pub fn generations(&self) -> Option<usize> {
        match self {
            OptimizerConfig::Ga(c) => Some(c.gens + 1),
            // IPOP restarts change λ, so the count is not known in advance.
            OptimizerConfig::Cmaes(_) | OptimizerConfig::Lbfgs(_) => None,
        }
    }
    /// Checks every parameter against the genome length.
    pub fn validate(&self, genes: usize) -> Result<()> {
        match self {
            OptimizerConfig::Ga(c) => c.validate(genes),
            OptimizerConfig::Cmaes(c) => c.validate(genes),
            OptimizerConfig::Lbfgs(c) => c.validate(genes),
        }
    }
    /// A fresh optimiser for one run. `centre` (one value per gene, or empty for 0) shifts
    /// the start: the GA's initial population is centre + uniform, CMA-ES's mean centre + x₀
    /// (§10: the bias genes start at the robot's home pose).
    pub fn build(
        &self,
        genes: usize,
        seed: u64,
        ranking: Ranking,
        centre: &[f64],
    ) -> Result<AnyOptimizer> {
        self.validate(genes)?;
        if !centre.is_empty() && centre.len() != genes {
            return Err(crate::Error::param(
                "centre",
                centre.len(),
                format!("must have one value per gene ({genes})"),
            ));
        }
        Ok(match self {
            OptimizerConfig::Ga(c) => {
                AnyOptimizer::Ga(Ga::new(c.clone(), genes, seed, ranking).centred(centre))
            }
            OptimizerConfig::Cmaes(c) => {
                AnyOptimizer::Cmaes(Cmaes::new(c.clone(), genes, seed, ranking).centred(centre))
            }
            OptimizerConfig::Lbfgs(c) => {
                AnyOptimizer::Lbfgs(Lbfgs::new(c.clone(), genes, seed, ranking, centre))
            }
        })
    }
}
