//! The loop around an optimiser (argmin's `Executor`): runs and seeds, the evaluator calls,
//! the hall of fame, the logbook, observers and checkpoints. Every optimiser runs through it,
//! so resume, logbooks and the hall of fame behave the same for all of them.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::{AnyOptimizer, Optimizer, OptimizerConfig, Ranking, RunPlan, Value, FEASIBLE};
use crate::backend::{Backend, Gradients};
use crate::error::{Error, Result};

/// One logbook row (§7, §13): per run and generation (or iteration), the evaluations it cost
/// and the statistics of the values it reported.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenRecord {
    pub run: usize,
    pub gen: usize,
    pub nevals: usize,
    /// Gradient evaluations (§13; gradient-based optimisers only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ngrads: Option<usize>,
    #[serde(with = "crate::io::json_f64")]
    pub min: f64,
    #[serde(with = "crate::io::json_f64")]
    pub max: f64,
    #[serde(with = "crate::io::json_f64")]
    pub avg: f64,
    #[serde(with = "crate::io::json_f64")]
    pub std: f64,
    /// Constrained ranking (§10): individuals of the generation with G ≤ 1e-9.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feasible: Option<usize>,
    /// Constrained ranking: the generation's smallest G.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub g_min: Option<f64>,
}

/// Receives every generation's statistics (progress bars, logbooks).
pub trait Observer {
    /// Called after each generation; `best_fitness` is the hall of fame's so far.
    fn generation(&mut self, record: &GenRecord, best_fitness: f64, evals_per_s: f64);
    /// Called as a stage before the generations advances (the free mapping's per-frame sweep):
    /// `done` of `total` `what`. Observers that show no progress ignore it.
    fn stage(&mut self, what: &str, done: usize, total: usize) {
        let _ = (what, done, total);
    }
}

/// An observer that ignores everything.
pub struct Silent;
impl Observer for Silent {
    fn generation(&mut self, _: &GenRecord, _: f64, _: f64) {}
}

/// The outcome of one run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunResult {
    pub run: usize,
    pub seed: u64,
    pub logbook: Vec<GenRecord>,
    /// Hall of fame (size 1): the best genome ever evaluated in this run (§10 order).
    #[serde(with = "crate::io::json_f64::vec")]
    pub best: Vec<f64>,
    #[serde(with = "crate::io::json_f64")]
    pub best_fitness: f64,
}

/// A run in progress between two generations: everything needed to continue it exactly.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunProgress {
    pub run: usize,
    pub seed: u64,
    pub optimizer: AnyOptimizer,
    pub logbook: Vec<GenRecord>,
    #[serde(with = "crate::io::json_f64::vec")]
    pub best: Vec<f64>,
    pub best_value: Value,
}

impl RunProgress {
    fn new(run: usize, seed: u64, optimizer: AnyOptimizer) -> RunProgress {
        RunProgress {
            run,
            seed,
            optimizer,
            logbook: Vec::new(),
            best: Vec::new(),
            best_value: Value::fitness(f64::INFINITY),
        }
    }

    fn result(self) -> RunResult {
        RunResult {
            run: self.run,
            seed: self.seed,
            logbook: self.logbook,
            best: self.best,
            best_fitness: self.best_value.f,
        }
    }
}

/// What a checkpoint holds: the finished runs and the run in progress.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Checkpoint {
    pub completed: Vec<RunResult>,
    pub current: Option<RunProgress>,
}

/// Where checkpoints go, and how often.
pub trait CheckpointSink {
    /// Save after every this many generations of a run (0: never).
    fn every(&self) -> usize;
    /// Persists `checkpoint`.
    fn save(&mut self, checkpoint: &Checkpoint) -> Result<()>;
}

/// A sink that never saves.
pub struct NoCheckpoints;
impl CheckpointSink for NoCheckpoints {
    fn every(&self) -> usize {
        0
    }
    fn save(&mut self, _: &Checkpoint) -> Result<()> {
        Ok(())
    }
}

/// Runs an optimiser configuration by its [`RunPlan`]: `runs` independent runs with seeds
/// seed, seed + 1, ….
#[derive(Debug, Clone)]
pub struct Driver {
    pub config: OptimizerConfig,
    /// How many runs, from which seed (the same for every optimiser).
    pub plan: RunPlan,
    pub genes: usize,
    pub ranking: Ranking,
    /// Where every run starts (one value per gene; empty: 0), see [`OptimizerConfig::build`].
    pub centre: Vec<f64>,
}

impl Driver {
    /// A driver for `config`, run by `plan`, on genomes of `genes` genes, ranking by `ranking`.
    pub fn new(
        config: OptimizerConfig,
        plan: RunPlan,
        genes: usize,
        ranking: Ranking,
    ) -> Result<Driver> {
        config.validate(genes)?;
        plan.validate()?;
        Ok(Driver {
            config,
            plan,
            genes,
            ranking,
            centre: Vec::new(),
        })
    }

    /// Every run, continuing from `resume` when given (its finished runs are kept as they are).
    pub fn run(
        &self,
        eval: &mut dyn Backend,
        obs: &mut dyn Observer,
        sink: &mut dyn CheckpointSink,
        resume: Option<Checkpoint>,
    ) -> Result<Vec<RunResult>> {
        let mut ck = resume.unwrap_or_default();
        for r in ck.completed.len()..self.plan.runs {
            if ck.current.is_none() {
                ck.current = Some(self.fresh(r)?);
            }
            self.finish(&mut ck, eval, obs, sink)?;
        }
        Ok(ck.completed)
    }

    /// Run `run` alone (seed + run), without checkpoints.
    pub fn run_one(
        &self,
        run: usize,
        eval: &mut dyn Backend,
        obs: &mut dyn Observer,
    ) -> Result<RunResult> {
        let mut ck = Checkpoint {
            completed: Vec::new(),
            current: Some(self.fresh(run)?),
        };
        self.finish(&mut ck, eval, obs, &mut NoCheckpoints)?;
        Ok(ck.completed.pop().expect("finish completes the run"))
    }

    /// A new run `r` with seed + r.
    fn fresh(&self, r: usize) -> Result<RunProgress> {
        let seed = self.plan.seed.wrapping_add(r as u64);
        Ok(RunProgress::new(
            r,
            seed,
            self.config
                .build(self.genes, seed, self.ranking, &self.centre)?,
        ))
    }

    /// Steps `ck.current` until its optimiser is done, saving checkpoints as the sink asks,
    /// then moves it to `ck.completed`.
    fn finish(
        &self,
        ck: &mut Checkpoint,
        eval: &mut dyn Backend,
        obs: &mut dyn Observer,
        sink: &mut dyn CheckpointSink,
    ) -> Result<()> {
        while let Some(progress) = ck.current.as_mut().filter(|p| !p.optimizer.done()) {
            let recorded = self.step(progress, eval, obs)?;
            let every = sink.every();
            if recorded && every > 0 && progress.logbook.len().is_multiple_of(every) {
                sink.save(ck)?;
            }
        }
        if let Some(done) = ck.current.take() {
            ck.completed.push(done.result());
        }
        Ok(())
    }

    /// One ask/evaluate/tell round; returns whether it completed a generation.
    fn step(
        &self,
        progress: &mut RunProgress,
        eval: &mut dyn Backend,
        obs: &mut dyn Observer,
    ) -> Result<bool> {
        let started = Instant::now();
        let opt = &mut progress.optimizer;
        let request = opt.ask()?;
        let l = self.genes;
        if request.genomes.len() % l != 0 {
            return Err(Error::param(
                "ask",
                request.genomes.len(),
                format!("not a whole number of {l}-gene genomes"),
            ));
        }
        let count = request.genomes.len() / l;
        // G only when the ranking uses it (§10 `off` ranks by f alone).
        let with_g = self.ranking != Ranking::Fitness;
        let mut grads = None;
        let (mut f, mut g) = (vec![0.0; count], vec![0.0; count]);
        if request.gradients {
            let mut out = Gradients::new(count, l);
            if count > 0 {
                eval.gradients(&request.genomes, with_g, &mut out)?;
            }
            f.clone_from(&out.f);
            g.clone_from(&out.g);
            grads = Some(out);
        } else if count > 0 {
            if with_g {
                eval.evaluate_with_violations(&request.genomes, &mut f, &mut g)?;
            } else {
                eval.evaluate(&request.genomes, &mut f)?;
            }
        }
        let values: Vec<Value> = f.iter().zip(&g).map(|(&f, &g)| Value::new(f, g)).collect();
        // Hall of fame of size 1: the first strictly better genome wins.
        for (g, v) in request.genomes.chunks(l).zip(&values) {
            if progress.best.is_empty() || self.ranking.better(v, &progress.best_value) {
                progress.best_value = *v;
                progress.best = g.to_vec();
            }
        }
        let Some(generation) = opt.tell(&values, grads.as_ref())? else {
            return Ok(false);
        };
        let f: Vec<f64> = generation.values.iter().map(|v| v.f).collect();
        let mut record = stats(progress.run, progress.logbook.len(), generation.nevals, &f);
        record.ngrads = generation.ngrads;
        if self.ranking != Ranking::Fitness {
            let vs = &generation.values;
            record.feasible = Some(vs.iter().filter(|v| v.g <= FEASIBLE).count());
            record.g_min = Some(vs.iter().map(|v| v.g).fold(f64::INFINITY, f64::min));
        }
        let secs = started.elapsed().as_secs_f64().max(1e-9);
        obs.generation(
            &record,
            progress.best_value.f,
            (generation.nevals + generation.ngrads.unwrap_or(0)) as f64 / secs,
        );
        progress.logbook.push(record);
        Ok(true)
    }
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
        ngrads: None,
        feasible: None,
        g_min: None,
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
