//! CMA-ES (§13) as an ask/tell optimiser: the (μ/μ_w, λ)-CMA-ES of Hansen's tutorial ("The CMA
//! Evolution Strategy: A Tutorial", 2016), with diagonal covariance (sep-CMA-ES, Ros & Hansen
//! 2008) by default or full covariance, and IPOP restarts (Auger & Hansen 2005) within an
//! evaluation budget. Independent of mocap.
//!
//! It owns the strategy state (mean m, step size σ, evolution paths p_σ and p_c, covariance C
//! and, for full covariance, its eigen-decomposition B D² Bᵀ), the sampling generator, the
//! restart logic and the evaluation count. Candidates are ranked by the §10 order
//! ([`Ranking`]); f is never compared directly.
//!
//! Parameters for λ offspring and L genes (tutorial, Table 1; positive weights only):
//! - μ = ⌊λ/2⌋; w'_i = ln((λ+1)/2) − ln i for i = 1..μ, w_i = w'_i / Σ w'_j;
//!   μ_eff = 1 / Σ w_i².
//! - c_σ = (μ_eff + 2) / (L + μ_eff + 5);
//!   d_σ = 1 + 2 max(0, √((μ_eff − 1)/(L + 1)) − 1) + c_σ.
//! - c_c = (4 + μ_eff/L) / (L + 4 + 2 μ_eff/L).
//! - c_1 = 2 / ((L + 1.3)² + μ_eff);
//!   c_μ = min(1 − c_1, 2 (μ_eff − 2 + 1/μ_eff) / ((L + 2)² + μ_eff)).
//! - sep-CMA-ES: c_1 and c_μ times (L + 2)/3, c_μ then capped at 1 − c_1.
//! - E‖N(0, I)‖ ≈ √L (1 − 1/(4L) + 1/(21L²)); c_m = 1.
//!
//! One generation: z_k ~ N(0, I), y_k = B D z_k (sep: D z_k with D = √diag C), x_k = m + σ y_k;
//! ranked best first, y_w = Σ w_i y_{i:λ}, m ← m + σ y_w;
//! p_σ ← (1 − c_σ) p_σ + √(c_σ (2 − c_σ) μ_eff) B z_w (sep: z_w);
//! h_σ = [‖p_σ‖ / √(1 − (1 − c_σ)^{2(g+1)}) < (1.4 + 2/(L+1)) E‖N(0, I)‖];
//! p_c ← (1 − c_c) p_c + h_σ √(c_c (2 − c_c) μ_eff) y_w;
//! C ← (1 + c_1 (1 − h_σ) c_c (2 − c_c) − c_1 − c_μ) C + c_1 p_c p_cᵀ + c_μ Σ w_i y_{i:λ} y_{i:λ}ᵀ
//! (sep: the diagonal of it); σ ← σ exp((c_σ/d_σ)(‖p_σ‖ / E‖N(0, I)‖ − 1)).
//! Full covariance: C is decomposed (nalgebra's `SymmetricEigen`) every
//! ⌈1 / ((c_1 + c_μ) L 10)⌉ generations, the samples in between use the last B and D.
//!
//! Restarts (IPOP): after a generation the run restarts from m = x₀, σ = σ₀, C = I with λ
//! doubled when the best value stalls (no generation's best beats the reference best by more
//! than `tol_fun` within 10 + ⌈30 L/λ⌉ generations), when the fitness is flat (the best and the
//! ⌈0.7 λ⌉-th offspring rank equal), or when the covariance degenerates (a non-finite entry, a
//! condition number above `max_condition`, or σ · max_i max(|p_c,i|, √C_ii) < `tol_x`).
//! With `ipop = false` the run ends there instead.
//!
//! Budget: a generation costs λ evaluations and is only asked for when it fits in what is left
//! of `evals`; a generation that does not fit is skipped, never truncated, so a run may leave
//! up to 2λ − 1 evaluations unspent (a restart can double λ past what is left).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::{Generation, Optimizer, Ranking, Request, Value};
use crate::error::{Error, Result};

/// CMA-ES parameters (defaults: §13, measured on this problem). Missing fields in a TOML
/// table take these defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CmaesConfig {
    /// Offspring per generation λ of the first (re)start; each IPOP restart doubles it.
    pub pop: usize,
    /// Initial step size σ₀ (also at every restart).
    pub sigma0: f64,
    /// Every gene of the initial mean m starts at this value (also at every restart).
    pub x0: f64,
    /// Full covariance; `false` is sep-CMA-ES (diagonal covariance).
    pub full: bool,
    /// Fitness evaluations a run may spend.
    pub evals: usize,
    /// Restart with λ doubled when a stopping criterion holds; `false` ends the run there.
    pub ipop: bool,
    /// A generation's best must beat the reference best by more than this in f (absolute) to
    /// count as progress for the stall criterion.
    pub tol_fun: f64,
    /// Restart when σ · max_i max(|p_c,i|, √C_ii) falls below this.
    pub tol_x: f64,
    /// Restart when the condition number of C exceeds this.
    pub max_condition: f64,
}

impl Default for CmaesConfig {
    fn default() -> Self {
        CmaesConfig {
            pop: 64,
            sigma0: 0.3,
            x0: 0.0,
            full: false,
            evals: 8192,
            ipop: true,
            tol_fun: 1e-12,
            tol_x: 1e-11,
            max_condition: 1e14,
        }
    }
}

impl CmaesConfig {
    /// The checks of σ₀ and x₀, run for every command line whichever optimiser it picks.
    pub fn validate_values(&self) -> Result<()> {
        let big = super::MAX_GENE;
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 && v <= big {
                Ok(())
            } else {
                Err(Error::param(name, v, format!("must lie in (0, {big:e}]")))
            }
        };
        positive("sigma0", self.sigma0)?;
        if !(self.x0.is_finite() && self.x0.abs() <= big) {
            return Err(Error::param(
                "x0",
                self.x0,
                format!("must lie in [-{big:e}, {big:e}]"),
            ));
        }
        Ok(())
    }

    /// Checks every parameter against the genome length `genes`.
    pub fn validate(&self, genes: usize) -> Result<()> {
        crate::io::check_range("pop", self.pop, 2, super::MAX_POP)?;
        crate::io::check_range("evals", self.evals, 2, super::MAX_EVALS)?;
        self.validate_values()?;
        if self.evals < self.pop {
            return Err(Error::param(
                "evals",
                self.evals,
                format!("the budget must hold one generation of pop = {}", self.pop),
            ));
        }
        if !(self.tol_fun.is_finite() && self.tol_fun >= 0.0) {
            return Err(Error::param(
                "tol_fun",
                self.tol_fun,
                "must be finite and ≥ 0",
            ));
        }
        if !(self.tol_x.is_finite() && self.tol_x >= 0.0) {
            return Err(Error::param("tol_x", self.tol_x, "must be finite and ≥ 0"));
        }
        if !(self.max_condition.is_finite() && self.max_condition > 1.0) {
            return Err(Error::param(
                "max_condition",
                self.max_condition,
                "must be finite and > 1",
            ));
        }
        if genes == 0 {
            return Err(Error::param("genes", genes, "the genome is empty"));
        }
        // Mean, paths, covariance (L × L when full) and λ samples, f64.
        let l = genes as u128;
        let cov = if self.full { 3 * l * l } else { 3 * l };
        crate::io::check_memory(
            &format!("CMA-ES on {genes} genes with λ {}", self.pop),
            8 * (cov + 2 * self.pop as u128 * l),
        )
    }
}

/// The strategy parameters for λ offspring and L genes (module docs for the formulas).
#[derive(Debug, Clone, PartialEq)]
pub struct CmaesParams {
    /// Offspring λ.
    pub lambda: usize,
    /// Parents μ = ⌊λ/2⌋.
    pub mu: usize,
    /// Recombination weights w_1..w_μ, decreasing, summing to 1.
    pub weights: Vec<f64>,
    /// Variance-effective selection mass μ_eff = 1 / Σ w_i².
    pub mueff: f64,
    /// Learning rate of the step-size path c_σ.
    pub cs: f64,
    /// Step-size damping d_σ.
    pub ds: f64,
    /// Learning rate of the covariance path c_c.
    pub cc: f64,
    /// Rank-one learning rate c_1 (sep-CMA-ES: scaled by (L + 2)/3).
    pub c1: f64,
    /// Rank-μ learning rate c_μ (sep-CMA-ES: scaled by (L + 2)/3, capped at 1 − c_1).
    pub cmu: f64,
    /// E‖N(0, I)‖ ≈ √L (1 − 1/(4L) + 1/(21L²)).
    pub chi_n: f64,
    /// Generations between eigen-decompositions ⌈1 / ((c_1 + c_μ) L 10)⌉ (full covariance).
    pub eigen_every: usize,
}

impl CmaesParams {
    /// The tutorial's defaults for `lambda` offspring on `genes` genes; `full` picks full
    /// covariance, otherwise the sep-CMA-ES learning rates.
    pub fn new(lambda: usize, genes: usize, full: bool) -> CmaesParams {
        let n = genes as f64;
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=mu)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let total: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / total).collect();
        let mueff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let cs = (mueff + 2.0) / (n + mueff + 5.0);
        let ds = 1.0 + 2.0 * (((mueff - 1.0) / (n + 1.0)).sqrt() - 1.0).max(0.0) + cs;
        let cc = (4.0 + mueff / n) / (n + 4.0 + 2.0 * mueff / n);
        let alpha_cov = 2.0;
        let mut c1 = alpha_cov / ((n + 1.3).powi(2) + mueff);
        let mut cmu = (1.0 - c1).min(
            alpha_cov * (mueff - 2.0 + 1.0 / mueff) / ((n + 2.0).powi(2) + alpha_cov * mueff / 2.0),
        );
        if !full {
            let scale = (n + 2.0) / 3.0;
            c1 *= scale;
            cmu = (cmu * scale).min(1.0 - c1);
        }
        let chi_n = n.sqrt() * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n * n));
        let eigen_every = (1.0 / ((c1 + cmu) * n * 10.0)).ceil().max(1.0) as usize;
        CmaesParams {
            lambda,
            mu,
            weights,
            mueff,
            cs,
            ds,
            cc,
            c1,
            cmu,
            chi_n,
            eigen_every,
        }
    }
}

/// The samples of a generation between `ask` and `tell`: z_k and y_k, λ × L each.
#[derive(Debug, Clone)]
struct Pending {
    z: Vec<f64>,
    y: Vec<f64>,
}

/// One CMA-ES run: everything needed to continue it exactly (checkpoints serialise it between
/// generations, when nothing is pending).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Cmaes {
    cfg: CmaesConfig,
    genes: usize,
    ranking: Ranking,
    /// Added to x₀ per gene at every (re)start (empty: none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    centre: Vec<f64>,
    rng: ChaCha8Rng,
    /// Evaluations told so far, over all restarts.
    evals: usize,
    /// Restarts so far; λ = pop · 2^restarts.
    restarts: usize,
    /// Whether a stopping criterion ended the run (only without IPOP).
    stopped: bool,
    /// Generations since the last (re)start.
    gen: usize,
    #[serde(with = "crate::io::json_f64::vec")]
    mean: Vec<f64>,
    #[serde(with = "crate::io::json_f64")]
    sigma: f64,
    #[serde(with = "crate::io::json_f64::vec")]
    ps: Vec<f64>,
    #[serde(with = "crate::io::json_f64::vec")]
    pc: Vec<f64>,
    /// C: L × L row-major (full) or its diagonal (sep).
    #[serde(with = "crate::io::json_f64::vec")]
    cov: Vec<f64>,
    /// Eigenvectors of C as columns, L × L row-major (full only; empty for sep).
    #[serde(with = "crate::io::json_f64::vec")]
    basis: Vec<f64>,
    /// Square roots of the eigenvalues of C (sep: of its diagonal).
    #[serde(with = "crate::io::json_f64::vec")]
    scale: Vec<f64>,
    /// The generation (since the restart) of the last eigen-decomposition.
    eigen_gen: usize,
    /// The reference best for the stall criterion, and the generation that set it.
    stall_best: Option<Value>,
    stall_gen: usize,
    #[serde(skip)]
    pending: Option<Pending>,
}

impl Cmaes {
    /// The same fresh run with its mean starting at centre + x₀ (empty: x₀).
    pub fn centred(mut self, centre: &[f64]) -> Cmaes {
        self.centre = centre.to_vec();
        self.reset();
        self
    }

    /// A fresh run with seed `seed`; nothing is evaluated yet.
    pub fn new(cfg: CmaesConfig, genes: usize, seed: u64, ranking: Ranking) -> Cmaes {
        let mut es = Cmaes {
            cfg,
            genes,
            ranking,
            rng: ChaCha8Rng::seed_from_u64(seed),
            centre: Vec::new(),
            evals: 0,
            restarts: 0,
            stopped: false,
            gen: 0,
            mean: Vec::new(),
            sigma: 0.0,
            ps: Vec::new(),
            pc: Vec::new(),
            cov: Vec::new(),
            basis: Vec::new(),
            scale: Vec::new(),
            eigen_gen: 0,
            stall_best: None,
            stall_gen: 0,
            pending: None,
        };
        es.reset();
        es
    }

    /// Offspring per generation λ now (pop · 2^restarts).
    pub fn lambda(&self) -> usize {
        self.cfg.pop << self.restarts
    }

    /// IPOP restarts so far.
    pub fn restarts(&self) -> usize {
        self.restarts
    }

    /// Evaluations told so far, over all restarts.
    pub fn evaluations(&self) -> usize {
        self.evals
    }

    /// The current mean m.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The current step size σ.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// The strategy parameters for the current λ.
    pub fn params(&self) -> CmaesParams {
        CmaesParams::new(self.lambda(), self.genes, self.cfg.full)
    }

    /// The initial state: m = x₀, σ = σ₀, p_σ = p_c = 0, C = I.
    fn reset(&mut self) {
        let n = self.genes;
        self.gen = 0;
        self.mean = vec![self.cfg.x0; n];
        for (m, c) in self.mean.iter_mut().zip(&self.centre) {
            *m += c;
        }
        self.sigma = self.cfg.sigma0;
        self.ps = vec![0.0; n];
        self.pc = vec![0.0; n];
        self.scale = vec![1.0; n];
        if self.cfg.full {
            self.cov = identity(n);
            self.basis = identity(n);
        } else {
            self.cov = vec![1.0; n];
            self.basis = Vec::new();
        }
        self.eigen_gen = 0;
        self.stall_best = None;
        self.stall_gen = 0;
    }

    /// y = B D z (sep: D z).
    fn transform(&self, z: &[f64], y: &mut [f64]) {
        let n = self.genes;
        if self.cfg.full {
            for (i, yi) in y.iter_mut().enumerate() {
                let row = &self.basis[i * n..(i + 1) * n];
                *yi = row
                    .iter()
                    .zip(z)
                    .zip(&self.scale)
                    .map(|((b, z), d)| b * d * z)
                    .sum();
            }
        } else {
            for ((yi, zi), d) in y.iter_mut().zip(z).zip(&self.scale) {
                *yi = d * zi;
            }
        }
    }

    /// The mean, path, covariance and step-size updates of one generation; `order` is the
    /// offspring ranked best first.
    fn update(&mut self, p: &CmaesParams, pending: &Pending, order: &[usize]) {
        let n = self.genes;
        let parents = || order[..p.mu].iter().zip(&p.weights);
        let mut yw = vec![0.0; n];
        let mut zw = vec![0.0; n];
        for (&k, w) in parents() {
            for i in 0..n {
                yw[i] += w * pending.y[k * n + i];
                zw[i] += w * pending.z[k * n + i];
            }
        }
        for (m, y) in self.mean.iter_mut().zip(&yw) {
            *m += self.sigma * y;
        }
        // C^{-1/2} y_w = B z_w (sep: z_w).
        let whitened = if self.cfg.full {
            (0..n)
                .map(|i| {
                    let row = &self.basis[i * n..(i + 1) * n];
                    row.iter().zip(&zw).map(|(b, z)| b * z).sum()
                })
                .collect()
        } else {
            zw
        };
        let cs_norm = (p.cs * (2.0 - p.cs) * p.mueff).sqrt();
        for (ps, z) in self.ps.iter_mut().zip(&whitened) {
            *ps = (1.0 - p.cs) * *ps + cs_norm * z;
        }
        let ps_norm = norm(&self.ps);
        let decay = 1.0 - (1.0 - p.cs).powi(2 * (self.gen as i32 + 1));
        let hsig = ps_norm / decay.sqrt() < (1.4 + 2.0 / (n as f64 + 1.0)) * p.chi_n;
        let cc_norm = (p.cc * (2.0 - p.cc) * p.mueff).sqrt();
        let h = if hsig { 1.0 } else { 0.0 };
        for (pc, y) in self.pc.iter_mut().zip(&yw) {
            *pc = (1.0 - p.cc) * *pc + h * cc_norm * y;
        }
        let delta = (1.0 - h) * p.cc * (2.0 - p.cc);
        let keep = 1.0 + p.c1 * delta - p.c1 - p.cmu;
        if self.cfg.full {
            for i in 0..n {
                for j in i..n {
                    let rank_mu: f64 = parents()
                        .map(|(&k, w)| w * pending.y[k * n + i] * pending.y[k * n + j])
                        .sum();
                    let c = keep * self.cov[i * n + j]
                        + p.c1 * self.pc[i] * self.pc[j]
                        + p.cmu * rank_mu;
                    self.cov[i * n + j] = c;
                    self.cov[j * n + i] = c;
                }
            }
        } else {
            for i in 0..n {
                let rank_mu: f64 = parents()
                    .map(|(&k, w)| w * pending.y[k * n + i] * pending.y[k * n + i])
                    .sum();
                self.cov[i] = keep * self.cov[i] + p.c1 * self.pc[i] * self.pc[i] + p.cmu * rank_mu;
            }
        }
        self.sigma *= ((p.cs / p.ds) * (ps_norm / p.chi_n - 1.0)).exp();
    }

    /// Refreshes B and D from C when due (sep: every generation); returns whether C has
    /// degenerated (non-finite, not positive definite, or too ill-conditioned).
    fn refresh(&mut self, p: &CmaesParams) -> bool {
        let n = self.genes;
        if self.cov.iter().any(|c| !c.is_finite()) || !self.sigma.is_finite() {
            return true;
        }
        let eigenvalues = if self.cfg.full {
            if self.gen - self.eigen_gen < p.eigen_every {
                return false;
            }
            let eig =
                nalgebra::SymmetricEigen::new(nalgebra::DMatrix::from_row_slice(n, n, &self.cov));
            self.eigen_gen = self.gen;
            for i in 0..n {
                for j in 0..n {
                    self.basis[i * n + j] = eig.eigenvectors[(i, j)];
                }
            }
            eig.eigenvalues.iter().copied().collect()
        } else {
            self.cov.clone()
        };
        let (lo, hi) = eigenvalues
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &e| {
                (lo.min(e), hi.max(e))
            });
        for (d, e) in self.scale.iter_mut().zip(&eigenvalues) {
            *d = e.max(0.0).sqrt();
        }
        !(lo > 0.0 && hi / lo <= self.cfg.max_condition)
    }

    /// Whether σ · max_i max(|p_c,i|, √C_ii) is below `tol_x`.
    fn tiny_steps(&self) -> bool {
        let n = self.genes;
        let diag = |i: usize| {
            if self.cfg.full {
                self.cov[i * n + i]
            } else {
                self.cov[i]
            }
        };
        let widest = (0..n)
            .map(|i| self.pc[i].abs().max(diag(i).sqrt()))
            .fold(0.0, f64::max);
        self.sigma * widest < self.cfg.tol_x
    }

    /// Updates the stall reference with this generation's best; returns whether the best has
    /// not improved by more than `tol_fun` for 10 + ⌈30 L/λ⌉ generations.
    fn stalled(&mut self, best: Value) -> bool {
        let improved = match self.stall_best {
            None => true,
            Some(reference) => {
                let bar = Value {
                    f: reference.f - self.cfg.tol_fun,
                    g: reference.g,
                };
                self.ranking.better(&best, &bar)
            }
        };
        if improved {
            self.stall_best = Some(best);
            self.stall_gen = self.gen;
        }
        let window = 10 + (30 * self.genes).div_ceil(self.lambda());
        self.gen - self.stall_gen >= window
    }
}

fn identity(n: usize) -> Vec<f64> {
    let mut m = vec![0.0; n * n];
    for i in 0..n {
        m[i * n + i] = 1.0;
    }
    m
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

impl Optimizer for Cmaes {
    fn genes(&self) -> usize {
        self.genes
    }

    fn ask(&mut self) -> Result<Request> {
        if self.done() {
            return Err(Error::param(
                "ask",
                "cmaes",
                "the run is done: its evaluation budget or a stopping criterion is reached",
            ));
        }
        let (lambda, n) = (self.lambda(), self.genes);
        let z: Vec<f64> = (0..lambda * n)
            .map(|_| self.rng.sample(StandardNormal))
            .collect();
        let mut y = vec![0.0; lambda * n];
        for (zk, yk) in z.chunks(n).zip(y.chunks_mut(n)) {
            self.transform(zk, yk);
        }
        let mut genomes = Vec::with_capacity(lambda * n);
        for yk in y.chunks(n) {
            genomes.extend(self.mean.iter().zip(yk).map(|(m, y)| m + self.sigma * y));
        }
        self.pending = Some(Pending { z, y });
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
        let lambda = self.lambda();
        let pending = self.pending.take().ok_or_else(|| {
            Error::param(
                "tell",
                "cmaes",
                "called without a preceding ask".to_string(),
            )
        })?;
        if values.len() != lambda {
            return Err(Error::param(
                "tell",
                values.len(),
                format!("CMA-ES asked for {lambda} values"),
            ));
        }
        let values: Vec<Value> = values.iter().map(|v| Value::new(v.f, v.g)).collect();
        self.evals += lambda;
        let p = self.params();
        let order = self.ranking.ranked(&values);
        self.update(&p, &pending, &order);
        self.gen += 1;
        let stalled = self.stalled(values[order[0]]);
        let flat_at = (7 * lambda).div_ceil(10).min(lambda - 1);
        let flat = self
            .ranking
            .cmp(&values[order[0]], &values[order[flat_at]])
            .is_eq();
        let degenerate = self.refresh(&p);
        if stalled || flat || degenerate || self.tiny_steps() {
            if self.cfg.ipop {
                self.restarts += 1;
                self.reset();
            } else {
                self.stopped = true;
            }
        }
        Ok(Some(Generation {
            nevals: lambda,
            ngrads: None,
            values,
        }))
    }

    fn done(&self) -> bool {
        self.stopped || self.evals + self.lambda() > self.cfg.evals
    }
}
