//! The genetic algorithm of §7 (DEAP `eaSimple`) as an ask/tell optimiser: `ask` runs
//! selection, crossover and mutation and asks for the changed individuals, `tell` stores their
//! values, applies elitism and completes the generation. Independent of mocap.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{ops, Generation, Optimizer, Ranking, Request, Value};
use crate::error::{Error, Result};
use crate::io::{check_memory, check_range};

/// GA parameters (defaults: the thesis' tables 5.2 and 5.6). Missing fields in a TOML
/// table take these defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GaConfig {
    /// Population size P.
    pub pop: usize,
    /// Generations G after the initial population.
    pub gens: usize,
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
    /// The checks of the settings that do not depend on the population or the genome
    /// (probabilities, mu, sigma, init); run for every command line, whichever optimiser it
    /// picks, so an unused option is not silently wrong.
    pub fn validate_values(&self) -> Result<()> {
        let prob = |name: &str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(Error::param(name, v, "a probability must lie in [0, 1]"))
            }
        };
        prob("cxpb", self.cxpb)?;
        prob("mutpb", self.mutpb)?;
        if let Some(p) = self.indpb {
            prob("indpb", p)?;
        }
        // Genes beyond ±1e6 mean nothing (joint angles of millions of radians) and overflow
        // the statistics of the logbook: |mu|, sigma and the init range are bounded alike.
        let big = super::MAX_GENE;
        if !(self.mu.is_finite() && self.mu.abs() <= big) {
            return Err(Error::param(
                "mu",
                self.mu,
                format!("must lie in [-{big:e}, {big:e}]"),
            ));
        }
        if !(self.sigma.is_finite() && (0.0..=big).contains(&self.sigma)) {
            return Err(Error::param(
                "sigma",
                self.sigma,
                format!("must lie in [0, {big:e}]"),
            ));
        }
        let (lo, hi) = self.init;
        if !(lo.is_finite() && hi.is_finite() && lo <= hi && lo.abs() <= big && hi.abs() <= big) {
            return Err(Error::param(
                "init",
                format!(
                    "{},{}",
                    crate::error::cut(&lo.to_string()),
                    crate::error::cut(&hi.to_string())
                ),
                format!("must be two numbers lo ≤ hi in [-{big:e}, {big:e}]"),
            ));
        }
        Ok(())
    }

    /// Checks every parameter against the genome length `genes`.
    pub fn validate(&self, genes: usize) -> Result<()> {
        check_range("pop", self.pop, 2, super::MAX_POP)?;
        check_range("gens", self.gens, 0, super::MAX_GENS)?;
        if self.tournament == 0 || self.tournament > self.pop {
            return Err(Error::param(
                "tournament",
                self.tournament,
                format!("must be between 1 and the population size {}", self.pop),
            ));
        }
        self.validate_values()?;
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
        // Population, offspring and the evaluated batch, P × L f64 each.
        check_memory(
            &format!("a GA population of {} × {genes} genes", self.pop),
            3 * self.pop as u128 * genes as u128 * 8,
        )
    }

    /// The per-gene mutation probability for genome length `genes`.
    pub fn indpb_for(&self, genes: usize) -> f64 {
        self.indpb.unwrap_or(1.0 / genes as f64)
    }
}

/// The offspring of a generation between `ask` and `tell`.
#[derive(Debug, Clone)]
struct Pending {
    off: Vec<f64>,
    values: Vec<Value>,
    changed: Vec<usize>,
}

/// One GA run: everything needed to continue it exactly (checkpoints serialise it between
/// generations, when nothing is pending).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Ga {
    cfg: GaConfig,
    genes: usize,
    ranking: Ranking,
    /// Next generation to produce (0: the initial population is not evaluated yet).
    gen: usize,
    /// P × L genes (non-finite ones survive the JSON round trip too).
    #[serde(with = "crate::io::json_f64::vec")]
    pop: Vec<f64>,
    values: Vec<Value>,
    rng: ChaCha8Rng,
    /// Added to the initial population's genes (empty: none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    centre: Vec<f64>,
    #[serde(skip)]
    pending: Option<Pending>,
}

impl Ga {
    /// A fresh run with seed `seed`; nothing is evaluated yet.
    pub fn new(cfg: GaConfig, genes: usize, seed: u64, ranking: Ranking) -> Ga {
        Ga {
            cfg,
            genes,
            ranking,
            gen: 0,
            pop: Vec::new(),
            values: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            centre: Vec::new(),
            pending: None,
        }
    }

    /// The same run with its initial population centred at `centre` (empty: 0).
    pub fn centred(mut self, centre: &[f64]) -> Ga {
        self.centre = centre.to_vec();
        self
    }

    /// The current population, P × L (empty before generation 0 is told).
    pub fn population(&self) -> &[f64] {
        &self.pop
    }

    /// The values of the current population, in population order.
    pub fn values(&self) -> &[Value] {
        &self.values
    }

    /// The next generation to produce.
    pub fn generation(&self) -> usize {
        self.gen
    }

    /// Selection, crossover and mutation (§7); returns the offspring and which changed.
    fn breed(&mut self) -> Pending {
        let (p, l) = (self.cfg.pop, self.genes);
        let cfg = &self.cfg;
        let rng = &mut self.rng;
        let mut off = vec![0.0; p * l];
        let mut values = vec![Value::fitness(0.0); p];
        let mut valid = vec![true; p];
        for i in 0..p {
            let w = ops::tournament(&self.values, cfg.tournament, self.ranking, rng);
            off[i * l..(i + 1) * l].copy_from_slice(&self.pop[w * l..(w + 1) * l]);
            values[i] = self.values[w];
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
        let changed = (0..p).filter(|&i| !valid[i]).collect();
        Pending {
            off,
            values,
            changed,
        }
    }
}

impl Optimizer for Ga {
    fn genes(&self) -> usize {
        self.genes
    }

    fn ask(&mut self) -> Result<Request> {
        let (p, l) = (self.cfg.pop, self.genes);
        let pending = if self.gen == 0 {
            let mut off = vec![0.0; p * l];
            for g in off.chunks_mut(l) {
                ops::uniform_genome(g, self.cfg.init.0, self.cfg.init.1, &mut self.rng);
                for (x, c) in g.iter_mut().zip(&self.centre) {
                    *x += c;
                }
            }
            Pending {
                off,
                values: vec![Value::fitness(0.0); p],
                changed: (0..p).collect(),
            }
        } else {
            self.breed()
        };
        let mut genomes = Vec::with_capacity(pending.changed.len() * l);
        for &i in &pending.changed {
            genomes.extend_from_slice(&pending.off[i * l..(i + 1) * l]);
        }
        self.pending = Some(pending);
        Ok(Request {
            genomes,
            gradients: false,
        })
    }

    fn tell(
        &mut self,
        values: &[Value],
        _: Option<&crate::backend::Gradients>,
    ) -> Result<Option<Generation>> {
        let Pending {
            mut off,
            values: mut off_values,
            changed,
        } = self.pending.take().ok_or_else(|| {
            Error::param("tell", "ga", "called without a preceding ask".to_string())
        })?;
        if values.len() != changed.len() {
            return Err(Error::param(
                "tell",
                values.len(),
                format!("the GA asked for {} values", changed.len()),
            ));
        }
        for (&i, v) in changed.iter().zip(values) {
            off_values[i] = Value::new(v.f, v.g);
        }
        let p = self.cfg.pop;
        let l = self.genes;
        if self.gen > 0 && self.cfg.elite > 0 {
            let old = self.ranking.ranked(&self.values);
            let new = self.ranking.ranked(&off_values);
            for e in 0..self.cfg.elite {
                let (src, dst) = (old[e], new[p - 1 - e]);
                off[dst * l..(dst + 1) * l].copy_from_slice(&self.pop[src * l..(src + 1) * l]);
                off_values[dst] = self.values[src];
            }
        }
        self.pop = off;
        self.values = off_values;
        self.gen += 1;
        Ok(Some(Generation {
            nevals: changed.len(),
            ngrads: None,
            values: self.values.clone(),
        }))
    }

    fn done(&self) -> bool {
        self.gen > self.cfg.gens
    }
}
