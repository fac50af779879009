//! The GA operators of §7 (DEAP semantics): tournament selection, two-point crossover,
//! Gaussian mutation, uniform initialisation.

use rand::Rng;
use rand_distr::{Distribution, Normal};

use super::{Ranking, Value};

/// Index of the tournament winner: `k` aspirants drawn uniformly with replacement, the best
/// by `ranking` wins (the first drawn among equals, as Python's `min` does). Non-finite values
/// are +∞ (see [`Value::new`]), so they never win against a finite one.
pub fn tournament<R: Rng>(values: &[Value], k: usize, ranking: Ranking, rng: &mut R) -> usize {
    let mut best = rng.random_range(0..values.len());
    for _ in 1..k {
        let i = rng.random_range(0..values.len());
        if ranking.better(&values[i], &values[best]) {
            best = i;
        }
    }
    best
}

/// The crossover points of §7 for a genome of length `len` ≥ 2: c1 uniform in [1, L],
/// c2 uniform in [1, L−1]; if c2 ≥ c1 then c2 += 1 else swap; genes [c1, c2) are exchanged.
pub fn two_point_points<R: Rng>(len: usize, rng: &mut R) -> (usize, usize) {
    let c1 = rng.random_range(1..=len);
    let c2 = rng.random_range(1..=len - 1);
    if c2 >= c1 {
        (c1, c2 + 1)
    } else {
        (c2, c1)
    }
}

/// Two-point crossover in place. Genomes shorter than 2 are left unchanged.
pub fn two_point<R: Rng>(a: &mut [f64], b: &mut [f64], rng: &mut R) {
    if a.len() < 2 {
        return;
    }
    let (c1, c2) = two_point_points(a.len(), rng);
    a[c1..c2].swap_with_slice(&mut b[c1..c2]);
}

/// Gaussian mutation: each gene with probability `indpb` gets N(mu, sigma) added.
/// Returns how many genes changed.
pub fn gaussian<R: Rng>(g: &mut [f64], mu: f64, sigma: f64, indpb: f64, rng: &mut R) -> usize {
    let normal = Normal::new(mu, sigma).expect("sigma validated finite and ≥ 0");
    let mut changed = 0;
    for x in g.iter_mut() {
        if rng.random::<f64>() < indpb {
            *x += normal.sample(rng);
            changed += 1;
        }
    }
    changed
}

/// Uniform initial genes in [lo, hi] (Python's `random.uniform`: lo + (hi − lo) · U[0, 1)).
pub fn uniform_genome<R: Rng>(g: &mut [f64], lo: f64, hi: f64, rng: &mut R) {
    for x in g.iter_mut() {
        *x = lo + (hi - lo) * rng.random::<f64>();
    }
}
