//! The genetic algorithm of §7 (DEAP `eaSimple`), independent of mocap: it asks an
//! [`Evaluator`] for batches of fitness values and reports each generation to an
//! [`Observer`].

pub mod ops;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::backend::Evaluator;
use crate::error::{Error, Result};

/// GA parameters (defaults: the thesis' tables 5.2 and 5.6). Missing fields in a TOML
/// table take these defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GaConfig {
    /// Population size P.
    pub pop: usize,
    /// Generations G after the initial population.
    pub gens: usize,
    /// Independent runs.
    pub runs: usize,
    /// Run r uses seed + r.
    pub seed: u64,
    /// Tournament size k.
    pub tournament: usize,
    /// Probability that a pair of offspring is crossed over.
    pub cxpb: f64,
    /// Probability that an offspring is mutated.
    pub mutpb: f64,
    /// Per-gene mutation probability; `None` means 1/L.
    pub indpb: Option<f64>,
    /// Mean of the Gaussian mutation noise.
    pub mu: f64,
    /// Standard deviation of the Gaussian mutation noise.
    pub sigma: f64,
    /// Initial genes uniform in [init.0, init.1].
    pub init: (f64, f64),
    /// Best individuals of the old population carried over the worst offspring.
    pub elite: usize,
}

impl Default for GaConfig {
    fn default() -> Self {
        GaConfig {
            pop: 300,
            gens: 50,
            runs: 3,
            seed: 0,
            tournament: 15,
            cxpb: 0.5,
            mutpb: 0.05,
            indpb: None,
            mu: 0.0,
            sigma: 1.0,
            init: (-2.0, 2.0),
            elite: 0,
        }
    }
}

impl GaConfig {
    /// Checks every parameter against the genome length `genes`.
    pub fn validate(&self, genes: usize) -> Result<()> {
        let prob = |name: &str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(Error::param(name, v, "a probability must lie in [0, 1]"))
            }
        };
        if self.pop < 2 {
            return Err(Error::param(
                "pop",
                self.pop,
                "the population needs at least 2 individuals",
            ));
        }
        if self.runs == 0 {
            return Err(Error::param(
                "runs",
                self.runs,
                "at least one run is needed",
            ));
        }
        if self.tournament == 0 || self.tournament > self.pop {
            return Err(Error::param(
                "tournament",
                self.tournament,
                format!("must be between 1 and the population size {}", self.pop),
            ));
        }
        prob("cxpb", self.cxpb)?;
        prob("mutpb", self.mutpb)?;
        if let Some(p) = self.indpb {
            prob("indpb", p)?;
        }
        if !self.mu.is_finite() {
            return Err(Error::param("mu", self.mu, "must be finite"));
        }
        if !(self.sigma.is_finite() && self.sigma >= 0.0) {
            return Err(Error::param("sigma", self.sigma, "must be finite and ≥ 0"));
        }
        let (lo, hi) = self.init;
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(Error::param(
                "init",
                format!("{lo},{hi}"),
                "must be two finite numbers lo ≤ hi",
            ));
        }
        if self.elite >= self.pop {
            return Err(Error::param(
                "elite",
                self.elite,
                format!("must be below the population size {}", self.pop),
            ));
        }
        if genes == 0 {
            return Err(Error::param("genes", genes, "the genome is empty"));
        }
        Ok(())
    }

    /// The per-gene mutation probability for genome length `genes`.
    pub fn indpb_for(&self, genes: usize) -> f64 {
        self.indpb.unwrap_or(1.0 / genes as f64)
    }
}

/// One logbook row (§7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenRecord {
    pub run: usize,
    pub gen: usize,
    pub nevals: usize,
    #[serde(with = "crate::report::json_f64")]
    pub min: f64,
    #[serde(with = "crate::report::json_f64")]
    pub max: f64,
    #[serde(with = "crate::report::json_f64")]
    pub avg: f64,
    #[serde(with = "crate::report::json_f64")]
    pub std: f64,
}

/// Receives every generation's statistics (progress bars, logbooks, checkpoints).
pub trait Observer {
    /// Called after each generation is evaluated; `best` is the hall of fame so far.
    fn generation(&mut self, record: &GenRecord, best_fitness: f64, evals_per_s: f64);
}

/// An observer that ignores everything.
pub struct Silent;
impl Observer for Silent {
    fn generation(&mut self, _: &GenRecord, _: f64, _: f64) {}
}

/// The state of one run between generations: everything needed to continue it exactly.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunState {
    pub run: usize,
    pub seed: u64,
    /// Next generation to produce (0 means the initial population is not evaluated yet).
    pub gen: usize,
    pub genes: usize,
    /// P × L genes (non-finite ones survive the JSON round trip too).
    #[serde(with = "crate::report::json_f64::vec")]
    pub pop: Vec<f64>,
    #[serde(with = "crate::report::json_f64::vec")]
    pub fitness: Vec<f64>,
    pub rng: ChaCha8Rng,
    pub logbook: Vec<GenRecord>,
    #[serde(with = "crate::report::json_f64::vec")]
    pub best: Vec<f64>,
    #[serde(with = "crate::report::json_f64")]
    pub best_fitness: f64,
}

/// The outcome of one run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunResult {
    pub run: usize,
    pub seed: u64,
    pub logbook: Vec<GenRecord>,
    /// Hall of fame (size 1): the best genome ever seen in this run.
    #[serde(with = "crate::report::json_f64::vec")]
    pub best: Vec<f64>,
    #[serde(with = "crate::report::json_f64")]
    pub best_fitness: f64,
}

impl RunState {
    /// A fresh run with seed `seed`; nothing is evaluated yet.
    pub fn new(run: usize, seed: u64, genes: usize) -> RunState {
        RunState {
            run,
            seed,
            gen: 0,
            genes,
            pop: Vec::new(),
            fitness: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            logbook: Vec::new(),
            best: Vec::new(),
            best_fitness: f64::INFINITY,
        }
    }

    /// Whether all `cfg.gens` generations are done.
    pub fn finished(&self, cfg: &GaConfig) -> bool {
        self.gen > cfg.gens
    }

    /// Produces the next generation (the initial population when `gen == 0`).
    pub fn step(
        &mut self,
        cfg: &GaConfig,
        eval: &mut dyn Evaluator,
        obs: &mut dyn Observer,
    ) -> Result<()> {
        let (p, l) = (cfg.pop, self.genes);
        let started = std::time::Instant::now();
        let nevals;
        if self.gen == 0 {
            self.pop = vec![0.0; p * l];
            for g in self.pop.chunks_mut(l) {
                ops::uniform_genome(g, cfg.init.0, cfg.init.1, &mut self.rng);
            }
            self.fitness = vec![0.0; p];
            eval.evaluate(&self.pop, &mut self.fitness)?;
            sanitize(&mut self.fitness);
            nevals = p;
        } else {
            let rng = &mut self.rng;
            let mut off = vec![0.0; p * l];
            let mut off_fit = vec![0.0; p];
            let mut valid = vec![true; p];
            for i in 0..p {
                let w = ops::tournament(&self.fitness, cfg.tournament, rng);
                off[i * l..(i + 1) * l].copy_from_slice(&self.pop[w * l..(w + 1) * l]);
                off_fit[i] = self.fitness[w];
            }
            for i in (1..p).step_by(2) {
                if rand::Rng::random::<f64>(rng) < cfg.cxpb {
                    let (a, b) = off.split_at_mut(i * l);
                    ops::two_point(&mut a[(i - 1) * l..], &mut b[..l], rng);
                    valid[i - 1] = false;
                    valid[i] = false;
                }
            }
            let indpb = cfg.indpb_for(l);
            for i in 0..p {
                if rand::Rng::random::<f64>(rng) < cfg.mutpb {
                    ops::gaussian(&mut off[i * l..(i + 1) * l], cfg.mu, cfg.sigma, indpb, rng);
                    valid[i] = false;
                }
            }
            let changed: Vec<usize> = (0..p).filter(|&i| !valid[i]).collect();
            if !changed.is_empty() {
                let mut batch = Vec::with_capacity(changed.len() * l);
                for &i in &changed {
                    batch.extend_from_slice(&off[i * l..(i + 1) * l]);
                }
                let mut fit = vec![0.0; changed.len()];
                eval.evaluate(&batch, &mut fit)?;
                sanitize(&mut fit);
                for (&i, f) in changed.iter().zip(fit) {
                    off_fit[i] = f;
                }
            }
            nevals = changed.len();
            if cfg.elite > 0 {
                let old = ranked(&self.fitness);
                let new = ranked(&off_fit);
                for e in 0..cfg.elite {
                    let (src, dst) = (old[e], new[p - 1 - e]);
                    off[dst * l..(dst + 1) * l].copy_from_slice(&self.pop[src * l..(src + 1) * l]);
                    off_fit[dst] = self.fitness[src];
                }
            }
            self.pop = off;
            self.fitness = off_fit;
        }
        // Hall of fame of size 1.
        let best = ranked(&self.fitness)[0];
        if self.best.is_empty() || self.fitness[best] < self.best_fitness {
            self.best_fitness = self.fitness[best];
            self.best = self.pop[best * l..(best + 1) * l].to_vec();
        }
        let record = stats(self.run, self.gen, nevals, &self.fitness);
        let secs = started.elapsed().as_secs_f64().max(1e-9);
        obs.generation(&record, self.best_fitness, nevals as f64 / secs);
        self.logbook.push(record);
        self.gen += 1;
        Ok(())
    }

    /// The finished run's result.
    pub fn result(&self) -> RunResult {
        RunResult {
            run: self.run,
            seed: self.seed,
            logbook: self.logbook.clone(),
            best: self.best.clone(),
            best_fitness: self.best_fitness,
        }
    }
}

/// Runs one complete GA run (§7) and returns its logbook and hall of fame.
pub fn run(
    cfg: &GaConfig,
    run: usize,
    genes: usize,
    eval: &mut dyn Evaluator,
    obs: &mut dyn Observer,
) -> Result<RunResult> {
    cfg.validate(genes)?;
    let mut state = RunState::new(run, cfg.seed.wrapping_add(run as u64), genes);
    while !state.finished(cfg) {
        state.step(cfg, eval, obs)?;
    }
    Ok(state.result())
}

/// Non-finite fitness ranks worst (§6).
fn sanitize(f: &mut [f64]) {
    for x in f {
        if !x.is_finite() {
            *x = f64::INFINITY;
        }
    }
}

/// Indices sorted by fitness, best first (stable: ties keep population order).
fn ranked(f: &[f64]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..f.len()).collect();
    idx.sort_by(|&a, &b| f[a].total_cmp(&f[b]));
    idx
}

/// Generation statistics; std is the population standard deviation (ddof 0).
pub fn stats(run: usize, gen: usize, nevals: usize, f: &[f64]) -> GenRecord {
    let n = f.len() as f64;
    let avg = f.iter().sum::<f64>() / n;
    let var = f.iter().map(|x| (x - avg).powi(2)).sum::<f64>() / n;
    GenRecord {
        run,
        gen,
        nevals,
        min: f.iter().copied().fold(f64::INFINITY, f64::min),
        max: f.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        avg,
        std: var.sqrt(),
    }
}

/// The thesis-style summary over runs (§7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub runs: usize,
    /// Averages over runs of the final generation's statistics.
    pub avg_min: f64,
    pub avg_max: f64,
    pub avg_avg: f64,
    pub avg_std: f64,
    /// Best fitness over all runs.
    pub best: f64,
    /// The run that found it.
    pub best_run: usize,
}

/// Summarises finished runs.
pub fn summarize(results: &[RunResult]) -> Summary {
    let n = results.len() as f64;
    let last = |r: &RunResult| {
        r.logbook
            .last()
            .cloned()
            .expect("a finished run has generations")
    };
    let mean = |f: fn(&GenRecord) -> f64| results.iter().map(|r| f(&last(r))).sum::<f64>() / n;
    let best = results
        .iter()
        .min_by(|a, b| a.best_fitness.total_cmp(&b.best_fitness))
        .expect("at least one run");
    Summary {
        runs: results.len(),
        avg_min: mean(|g| g.min),
        avg_max: mean(|g| g.max),
        avg_avg: mean(|g| g.avg),
        avg_std: mean(|g| g.std),
        best: best.best_fitness,
        best_run: best.run,
    }
}
