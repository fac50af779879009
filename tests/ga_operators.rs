//! Contract (§7): the GA operators follow their definitions (DEAP semantics) — exact crossover
//! point distribution, gene swapping, Gaussian mutation rates and noise, tournament selection
//! pressure, uniform initialisation, parameter validation — and a whole GA run through the
//! [`Driver`] is reproducible, keeps a consistent logbook and hall of fame, honours elitism,
//! equals the ask/tell optimiser stepped by hand, and resumes from a checkpoint bit for bit.

mod common;

use common::Keep;
use std::collections::HashMap;

use mocap_retarget::backend::{ConstrainedEvaluator, Evaluator, GradientEvaluator, Gradients};
use mocap_retarget::optim::{
    self, ops, Checkpoint, Driver, Ga, GaConfig, GenRecord, Observer, Optimizer, OptimizerConfig,
    Ranking, RunPlan, RunResult, Silent, Value,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Fitness-only values, as the driver hands them to an optimiser.
fn values(f: &[f64]) -> Vec<Value> {
    f.iter().map(|&x| Value::fitness(x)).collect()
}

/// The driver of a GA configuration.
fn driver(cfg: &GaConfig, plan: RunPlan, genes: usize) -> mocap_retarget::Result<Driver> {
    Driver::new(
        OptimizerConfig::Ga(cfg.clone()),
        plan,
        genes,
        Ranking::Fitness,
    )
}

/// One run from `seed`.
fn plan(seed: u64) -> RunPlan {
    RunPlan { runs: 1, seed }
}

/// One GA generation stepped by hand through ask/tell, values from `f`; returns the recorded
/// generation's values.
fn step_by_hand(ga: &mut Ga, f: impl Fn(&[f64]) -> f64) -> Vec<Value> {
    let req = ga.ask().unwrap();
    let l = ga.genes();
    let told: Vec<Value> = req
        .genomes
        .chunks(l)
        .map(|g| Value::fitness(f(g)))
        .collect();
    ga.tell(&told, None).unwrap().unwrap().values
}

/// Exact distribution of the §7 recipe: c1 uniform in [1, L], c2 uniform in [1, L−1];
/// if c2 ≥ c1 then c2 += 1 else swap.
fn recipe_distribution(l: usize) -> HashMap<(usize, usize), f64> {
    let mut out = HashMap::new();
    let p = 1.0 / (l * (l - 1)) as f64;
    for c1 in 1..=l {
        for c2 in 1..l {
            let pair = if c2 >= c1 { (c1, c2 + 1) } else { (c2, c1) };
            *out.entry(pair).or_insert(0.0) += p;
        }
    }
    out
}

#[test]
fn two_point_points_are_valid_and_follow_the_recipe() {
    for l in [2usize, 3, 4, 7] {
        let exact = recipe_distribution(l);
        // Every pair 1 ≤ c1 < c2 ≤ L is reachable, in exactly two ways out of L(L−1):
        // (c1 = a, c2 = b − 1) and (c1 = b, c2 = a). So the recipe is uniform over pairs.
        assert_eq!(exact.len(), l * (l - 1) / 2, "L={l}");
        for (&(a, b), &p) in &exact {
            assert!(1 <= a && a < b && b <= l, "L={l}: ({a},{b})");
            assert!((p - 2.0 / (l * (l - 1)) as f64).abs() < 1e-12);
        }
        let n = 60_000;
        let mut r = rng(l as u64);
        let mut counts: HashMap<(usize, usize), usize> = HashMap::new();
        for _ in 0..n {
            let (c1, c2) = ops::two_point_points(l, &mut r);
            assert!(1 <= c1 && c1 < c2 && c2 <= l, "L={l}: ({c1},{c2})");
            *counts.entry((c1, c2)).or_insert(0) += 1;
        }
        assert_eq!(counts.len(), exact.len(), "L={l}: every pair appears");
        for (pair, &p) in &exact {
            let f = counts.get(pair).copied().unwrap_or(0) as f64 / n as f64;
            let se = (p * (1.0 - p) / n as f64).sqrt();
            assert!(
                (f - p).abs() <= 5.0 * se + 1e-12,
                "L={l} {pair:?}: frequency {f} expected {p} (5 SE = {})",
                5.0 * se
            );
        }
    }
}

#[test]
fn two_point_points_l4_exact_table() {
    // Enumerating the recipe for L = 4 by hand:
    // c1=1: c2=1→(1,2) 2→(1,3) 3→(1,4); c1=2: 1→(1,2) 2→(2,3) 3→(2,4);
    // c1=3: 1→(1,3) 2→(2,3) 3→(3,4);    c1=4: 1→(1,4) 2→(2,4) 3→(3,4)
    // → each of the 6 pairs has probability 2/12 = 1/6.
    let exact = recipe_distribution(4);
    for pair in [(1, 2), (1, 3), (1, 4), (2, 3), (2, 4), (3, 4)] {
        assert!((exact[&pair] - 1.0 / 6.0).abs() < 1e-12, "{pair:?}");
    }
}

#[test]
fn two_point_swaps_exactly_the_segment() {
    let mut r = rng(11);
    for l in [2usize, 3, 5, 12] {
        for _ in 0..200 {
            let a0: Vec<f64> = (0..l).map(|i| i as f64).collect();
            let b0: Vec<f64> = (0..l).map(|i| 100.0 + i as f64).collect();
            let (mut a, mut b) = (a0.clone(), b0.clone());
            // two_point draws its points with two_point_points from the same generator.
            let (c1, c2) = ops::two_point_points(l, &mut r.clone());
            ops::two_point(&mut a, &mut b, &mut r);
            assert_eq!(a.len(), l);
            assert_eq!(b.len(), l);
            for i in 0..l {
                if (c1..c2).contains(&i) {
                    assert_eq!((a[i], b[i]), (b0[i], a0[i]), "L={l} ({c1},{c2}) i={i}");
                } else {
                    assert_eq!((a[i], b[i]), (a0[i], b0[i]), "L={l} ({c1},{c2}) i={i}");
                }
            }
            // Gene 0 is never exchanged (c1 ≥ 1), and at least one gene is.
            assert_eq!(a[0], a0[0]);
            assert!(a != a0);
        }
    }
}

#[test]
fn two_point_leaves_short_genomes_alone() {
    let mut r = rng(3);
    let before = r.clone();
    let (mut a, mut b) = (vec![1.0], vec![2.0]);
    ops::two_point(&mut a, &mut b, &mut r);
    assert_eq!((a, b), (vec![1.0], vec![2.0]));
    let (mut a, mut b): (Vec<f64>, Vec<f64>) = (vec![], vec![]);
    ops::two_point(&mut a, &mut b, &mut r);
    assert!(a.is_empty() && b.is_empty());
    // No randomness consumed.
    assert_eq!(r, before);
}

#[test]
fn gaussian_mutation_rate_and_noise() {
    let (l, indpb, mu, sigma) = (20usize, 0.1, 0.5, 2.0);
    let trials = 20_000;
    let mut r = rng(5);
    let mut changed_total = 0usize;
    let mut noise = Vec::new();
    for _ in 0..trials {
        let g0: Vec<f64> = (0..l).map(|i| i as f64 * 0.1).collect();
        let mut g = g0.clone();
        let changed = ops::gaussian(&mut g, mu, sigma, indpb, &mut r);
        let differing = g.iter().zip(&g0).filter(|(a, b)| a != b).count();
        // A N(0.5, 2) draw is exactly 0 with probability 0.
        assert_eq!(changed, differing, "returned count = genes that changed");
        changed_total += changed;
        noise.extend(
            g.iter()
                .zip(&g0)
                .filter(|(a, b)| a != b)
                .map(|(a, b)| a - b),
        );
    }
    let mean_changed = changed_total as f64 / trials as f64;
    let se = (l as f64 * indpb * (1.0 - indpb) / trials as f64).sqrt();
    assert!(
        (mean_changed - indpb * l as f64).abs() < 5.0 * se,
        "mean changed {mean_changed}, expected {} ± {}",
        indpb * l as f64,
        5.0 * se
    );
    let n = noise.len() as f64;
    let m = noise.iter().sum::<f64>() / n;
    let sd = (noise.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt();
    assert!(
        (m - mu).abs() < 5.0 * sigma / n.sqrt(),
        "noise mean {m} expected {mu}"
    );
    assert!(
        (sd - sigma).abs() < 5.0 * sigma / (2.0 * n).sqrt(),
        "noise std {sd} expected {sigma}"
    );
}

#[test]
fn gaussian_mutation_edge_probabilities() {
    let mut r = rng(8);
    let g0 = vec![1.0; 50];
    let mut g = g0.clone();
    assert_eq!(ops::gaussian(&mut g, 0.0, 1.0, 0.0, &mut r), 0);
    assert_eq!(g, g0);
    assert_eq!(ops::gaussian(&mut g, 0.0, 1.0, 1.0, &mut r), 50);
    assert!(g.iter().all(|&x| x != 1.0));
    // sigma = 0, mu = 3: every selected gene shifts by exactly mu.
    let mut g = g0.clone();
    assert_eq!(ops::gaussian(&mut g, 3.0, 0.0, 1.0, &mut r), 50);
    assert!(g.iter().all(|&x| x == 4.0));
}

/// Distinct fitness values with rank r (1 = best) at a shuffled index.
fn ranked_population(p: usize) -> (Vec<f64>, Vec<usize>) {
    // index → rank: a fixed permutation (3 is coprime with the sizes used, 7 and 10).
    let rank_of: Vec<usize> = (0..p).map(|i| (i * 3 + 2) % p + 1).collect();
    let fitness = rank_of.iter().map(|&r| r as f64 * 1.5 - 4.0).collect();
    (fitness, rank_of)
}

fn tournament_rank_frequencies(p: usize, k: usize, n: usize, seed: u64) -> Vec<f64> {
    let (fitness, rank_of) = ranked_population(p);
    let mut r = rng(seed);
    let mut counts = vec![0usize; p + 1];
    for _ in 0..n {
        let w = ops::tournament(&values(&fitness), k, Ranking::Fitness, &mut r);
        counts[rank_of[w]] += 1;
    }
    counts.iter().map(|&c| c as f64 / n as f64).collect()
}

/// P(winner has rank r) for k aspirants drawn with replacement from P distinct values.
fn tournament_exact(p: usize, k: usize, r: usize) -> f64 {
    let (pf, kf) = (p as f64, k as i32);
    ((pf - r as f64 + 1.0).powi(kf) - (pf - r as f64).powi(kf)) / pf.powi(kf)
}

fn check_tournament(p: usize, k: usize, seed: u64) {
    let n = 100_000;
    let freq = tournament_rank_frequencies(p, k, n, seed);
    let total: f64 = (1..=p).map(|r| tournament_exact(p, k, r)).sum();
    assert!((total - 1.0).abs() < 1e-12);
    assert_eq!(freq.len(), p + 1);
    for (r, &f) in freq.iter().enumerate().skip(1) {
        let e = tournament_exact(p, k, r);
        let se = (e * (1.0 - e) / n as f64).sqrt();
        assert!(
            (f - e).abs() <= 5.0 * se + 1e-12,
            "P={p} k={k} rank {r}: frequency {f} expected {e}"
        );
    }
}

#[test]
fn tournament_k1_is_uniform() {
    check_tournament(10, 1, 1);
    // Formula for k = 1 is 1/P for every rank.
    assert!((tournament_exact(10, 1, 4) - 0.1).abs() < 1e-15);
}

#[test]
fn tournament_k3_matches_exact_formula() {
    check_tournament(10, 3, 2);
    check_tournament(7, 3, 3);
}

#[test]
fn tournament_k_equals_p_with_replacement() {
    // With replacement, k = P does NOT always pick the best: it does so with probability
    // 1 − ((P−1)/P)^P (≈ 0.651 for P = 10); the general formula still holds.
    let p = 10;
    let e = tournament_exact(p, p, 1);
    assert!((e - (1.0 - 0.9f64.powi(10))).abs() < 1e-12);
    check_tournament(p, p, 4);
    // The worst individual can only win if all P aspirants are it.
    let freq = tournament_rank_frequencies(p, p, 100_000, 5);
    assert!(freq[p] < 1e-4);
}

#[test]
fn tournament_with_huge_k_picks_the_best() {
    // k ≫ P: the best is drawn with overwhelming probability (1 − 0.9^500 ≈ 1 − 1e-23).
    let (fitness, rank_of) = ranked_population(10);
    let mut r = rng(9);
    for _ in 0..2000 {
        assert_eq!(
            rank_of[ops::tournament(&values(&fitness), 500, Ranking::Fitness, &mut r)],
            1
        );
    }
}

#[test]
fn tournament_ties_and_infinities() {
    // All equal: the first aspirant wins, so the choice is uniform.
    let fitness = vec![2.0; 5];
    let mut r = rng(10);
    let n = 50_000;
    let mut counts = [0usize; 5];
    for _ in 0..n {
        counts[ops::tournament(&values(&fitness), 4, Ranking::Fitness, &mut r)] += 1;
    }
    for c in counts {
        let f = c as f64 / n as f64;
        assert!((f - 0.2).abs() < 5.0 * (0.16 / n as f64).sqrt(), "{f}");
    }
    // +∞ never beats a finite value: only an all-∞ tournament can choose one.
    let fitness = [f64::INFINITY, 1.0, f64::INFINITY, f64::INFINITY];
    let mut wins_inf = 0usize;
    for _ in 0..n {
        if ops::tournament(&values(&fitness), 3, Ranking::Fitness, &mut r) != 1 {
            wins_inf += 1;
        }
    }
    // P(no aspirant is index 1) = (3/4)³ = 0.421875.
    let f = wins_inf as f64 / n as f64;
    let e = 0.421875;
    assert!(
        (f - e).abs() < 5.0 * (e * (1.0 - e) / n as f64).sqrt(),
        "{f}"
    );
}

#[test]
fn uniform_genome_range_and_moments() {
    let (lo, hi) = (-2.0, 3.0);
    let mut r = rng(12);
    let mut g = vec![0.0; 100_000];
    ops::uniform_genome(&mut g, lo, hi, &mut r);
    assert!(g.iter().all(|&x| (lo..=hi).contains(&x)));
    let n = g.len() as f64;
    let m = g.iter().sum::<f64>() / n;
    let var = g.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
    let sd = (hi - lo) / 12f64.sqrt();
    assert!((m - 0.5).abs() < 5.0 * sd / n.sqrt(), "mean {m}");
    assert!(
        (var - (hi - lo).powi(2) / 12.0).abs() < 0.02 * (hi - lo).powi(2) / 12.0,
        "variance {var}"
    );
    // Roughly uniform: each fifth of the interval holds ≈ 20%.
    for b in 0..5 {
        let c = g
            .iter()
            .filter(|&&x| x >= lo + b as f64 && x < lo + b as f64 + 1.0)
            .count() as f64;
        assert!((c / n - 0.2).abs() < 0.01, "bin {b}: {}", c / n);
    }
    ops::uniform_genome(&mut g[..10], 1.5, 1.5, &mut r);
    assert!(g[..10].iter().all(|&x| x == 1.5));
}

#[test]
fn validate_rejects_bad_parameters() {
    let ok = GaConfig {
        pop: 10,
        gens: 3,
        tournament: 3,
        ..Default::default()
    };
    assert!(ok.validate(6).is_ok());
    assert!(GaConfig::default().validate(36).is_ok());
    let bad: Vec<(&str, GaConfig)> = vec![
        (
            "pop 0",
            GaConfig {
                pop: 0,
                tournament: 1,
                elite: 0,
                ..ok.clone()
            },
        ),
        (
            "pop 1",
            GaConfig {
                pop: 1,
                tournament: 1,
                elite: 0,
                ..ok.clone()
            },
        ),
        (
            "tournament 0",
            GaConfig {
                tournament: 0,
                ..ok.clone()
            },
        ),
        (
            "tournament > pop",
            GaConfig {
                tournament: 11,
                ..ok.clone()
            },
        ),
        (
            "cxpb < 0",
            GaConfig {
                cxpb: -0.01,
                ..ok.clone()
            },
        ),
        (
            "cxpb > 1",
            GaConfig {
                cxpb: 1.01,
                ..ok.clone()
            },
        ),
        (
            "cxpb NaN",
            GaConfig {
                cxpb: f64::NAN,
                ..ok.clone()
            },
        ),
        (
            "mutpb < 0",
            GaConfig {
                mutpb: -0.5,
                ..ok.clone()
            },
        ),
        (
            "mutpb > 1",
            GaConfig {
                mutpb: 2.0,
                ..ok.clone()
            },
        ),
        (
            "indpb > 1",
            GaConfig {
                indpb: Some(1.5),
                ..ok.clone()
            },
        ),
        (
            "indpb < 0",
            GaConfig {
                indpb: Some(-0.1),
                ..ok.clone()
            },
        ),
        (
            "indpb NaN",
            GaConfig {
                indpb: Some(f64::NAN),
                ..ok.clone()
            },
        ),
        (
            "sigma < 0",
            GaConfig {
                sigma: -1.0,
                ..ok.clone()
            },
        ),
        (
            "sigma NaN",
            GaConfig {
                sigma: f64::NAN,
                ..ok.clone()
            },
        ),
        (
            "sigma inf",
            GaConfig {
                sigma: f64::INFINITY,
                ..ok.clone()
            },
        ),
        (
            "mu inf",
            GaConfig {
                mu: f64::INFINITY,
                ..ok.clone()
            },
        ),
        (
            "init lo > hi",
            GaConfig {
                init: (2.0, -2.0),
                ..ok.clone()
            },
        ),
        (
            "init NaN",
            GaConfig {
                init: (f64::NAN, 1.0),
                ..ok.clone()
            },
        ),
        (
            "elite = pop",
            GaConfig {
                elite: 10,
                ..ok.clone()
            },
        ),
        (
            "elite > pop",
            GaConfig {
                elite: 11,
                ..ok.clone()
            },
        ),
    ];
    for (what, cfg) in bad {
        assert!(cfg.validate(6).is_err(), "{what} should be rejected");
    }
    assert!(ok.validate(0).is_err(), "empty genome should be rejected");
    // The boundaries themselves are valid.
    let edges: Vec<(&str, GaConfig)> = vec![
        (
            "pop 2",
            GaConfig {
                pop: 2,
                tournament: 2,
                elite: 1,
                ..ok.clone()
            },
        ),
        (
            "tournament = pop",
            GaConfig {
                tournament: 10,
                ..ok.clone()
            },
        ),
        (
            "tournament 1",
            GaConfig {
                tournament: 1,
                ..ok.clone()
            },
        ),
        (
            "probabilities 0",
            GaConfig {
                cxpb: 0.0,
                mutpb: 0.0,
                indpb: Some(0.0),
                ..ok.clone()
            },
        ),
        (
            "probabilities 1",
            GaConfig {
                cxpb: 1.0,
                mutpb: 1.0,
                indpb: Some(1.0),
                ..ok.clone()
            },
        ),
        (
            "sigma 0",
            GaConfig {
                sigma: 0.0,
                ..ok.clone()
            },
        ),
        (
            "init lo = hi",
            GaConfig {
                init: (1.0, 1.0),
                ..ok.clone()
            },
        ),
        (
            "elite pop-1",
            GaConfig {
                elite: 9,
                ..ok.clone()
            },
        ),
    ];
    for (what, cfg) in edges {
        assert!(cfg.validate(6).is_ok(), "{what} should be accepted");
    }
    // The driver validates too.
    let cfg = GaConfig {
        tournament: 0,
        ..ok
    };
    assert!(driver(&cfg, plan(0), 6).is_err());
    // And the plan: at least one run.
    assert!(driver(&ok, RunPlan { runs: 0, seed: 0 }, 6).is_err());
}

#[test]
fn indpb_defaults_to_one_over_l() {
    let cfg = GaConfig::default();
    assert_eq!(cfg.indpb_for(36), 1.0 / 36.0);
    let cfg = GaConfig {
        indpb: Some(0.3),
        ..cfg
    };
    assert_eq!(cfg.indpb_for(36), 0.3);
}

/// Fitness Σ g² (exact in f64), recording every batch size.
struct Sphere {
    batches: Vec<usize>,
    genes: usize,
}

impl Sphere {
    fn new(genes: usize) -> Sphere {
        Sphere {
            batches: Vec::new(),
            genes,
        }
    }
}

fn sphere(g: &[f64]) -> f64 {
    g.iter().map(|x| x * x).sum()
}

impl Evaluator for Sphere {
    fn describe(&self) -> String {
        "sphere".into()
    }

    fn evaluate(&mut self, genomes: &[f64], out: &mut [f64]) -> mocap_retarget::Result<()> {
        let l = self.genes;
        assert_eq!(genomes.len(), out.len() * l);
        for (g, o) in genomes.chunks(l).zip(out.iter_mut()) {
            *o = sphere(g);
        }
        self.batches.push(out.len());
        Ok(())
    }
}

/// The sphere is unconstrained: G = 0 everywhere.
impl ConstrainedEvaluator for Sphere {
    fn violations(&mut self, _genomes: &[f64], out: &mut [f64]) -> mocap_retarget::Result<()> {
        out.fill(0.0);
        Ok(())
    }
}

/// ∇(Σ x²) = 2x.
impl GradientEvaluator for Sphere {
    fn gradients(
        &mut self,
        genomes: &[f64],
        _with_g: bool,
        out: &mut Gradients,
    ) -> mocap_retarget::Result<()> {
        self.evaluate(genomes, &mut out.f)?;
        for (d, x) in out.df.iter_mut().zip(genomes) {
            *d = 2.0 * x;
        }
        out.g.fill(0.0);
        out.dg.fill(0.0);
        Ok(())
    }
}

/// Records the best-so-far fitness reported after each generation.
#[derive(Default)]
struct Recorder {
    rows: Vec<GenRecord>,
    best: Vec<f64>,
}

impl Observer for Recorder {
    fn generation(&mut self, record: &GenRecord, best_fitness: f64, _: f64) {
        self.rows.push(record.clone());
        self.best.push(best_fitness);
    }
}

const L: usize = 6;

fn cfg() -> GaConfig {
    GaConfig {
        pop: 40,
        gens: 25,
        tournament: 3,
        cxpb: 0.5,
        mutpb: 0.2,
        indpb: None,
        mu: 0.0,
        sigma: 1.0,
        init: (-2.0, 2.0),
        elite: 0,
    }
}

/// The seed [`cfg`]'s runs use.
const SEED: u64 = 42;

fn run(cfg: &GaConfig, seed: u64, run: usize) -> (RunResult, Sphere, Recorder) {
    let mut ev = Sphere::new(L);
    let mut obs = Recorder::default();
    let res = driver(cfg, plan(seed), L)
        .unwrap()
        .run_one(run, &mut ev, &mut obs)
        .unwrap();
    (res, ev, obs)
}

#[test]
fn run_is_reproducible_and_seed_dependent() {
    let c = cfg();
    let (a, _, _) = run(&c, SEED, 0);
    let (b, _, _) = run(&c, SEED, 0);
    assert_eq!(a.logbook, b.logbook);
    assert_eq!(a.best, b.best);
    assert_eq!(a.best_fitness.to_bits(), b.best_fitness.to_bits());
    for (x, y) in a.logbook.iter().zip(&b.logbook) {
        assert_eq!(x.min.to_bits(), y.min.to_bits());
        assert_eq!(x.std.to_bits(), y.std.to_bits());
    }
    // Another seed: different run.
    let (d, _, _) = run(&c, 43, 0);
    assert_ne!(a.logbook, d.logbook);
    assert_ne!(a.best, d.best);
    // Run r uses seed + r: run 1 of seed 42 is run 0 of seed 43 (apart from the run field).
    let (e, _, _) = run(&c, SEED, 1);
    assert_eq!(e.seed, 43);
    assert_eq!(e.best, d.best);
    for (x, y) in e.logbook.iter().zip(&d.logbook) {
        assert_eq!(x.run, 1);
        assert_eq!(
            (x.gen, x.nevals, x.min, x.max, x.avg, x.std),
            (y.gen, y.nevals, y.min, y.max, y.avg, y.std)
        );
    }
}

#[test]
fn logbook_shape_nevals_and_hall_of_fame() {
    for seed in [1u64, 2, 3] {
        let c = cfg();
        let (res, ev, obs) = run(&c, seed, 0);
        assert_eq!(res.logbook.len(), c.gens + 1);
        assert_eq!(obs.rows, res.logbook, "observer sees every row");
        for (g, row) in res.logbook.iter().enumerate() {
            assert_eq!(row.gen, g);
            assert_eq!(row.run, 0);
            assert!(row.nevals <= c.pop);
            assert!(row.min <= row.avg && row.avg <= row.max);
            assert!(row.std >= 0.0);
        }
        assert_eq!(res.logbook[0].nevals, c.pop);
        // nevals = what the evaluator was asked for: one batch per generation with changes.
        let asked: Vec<usize> = ev.batches.clone();
        let logged: Vec<usize> = res
            .logbook
            .iter()
            .map(|r| r.nevals)
            .filter(|&n| n > 0)
            .collect();
        assert_eq!(asked, logged);
        // With cxpb 0.5 and mutpb 0.2 some but not all are re-evaluated.
        assert!(res.logbook[1..].iter().any(|r| r.nevals < c.pop));
        assert!(res.logbook[1..].iter().all(|r| r.nevals > 0));
        // Hall of fame: non-increasing, ≤ every recorded min, equals the best min.
        for w in obs.best.windows(2) {
            assert!(w[1] <= w[0]);
        }
        for (row, &b) in res.logbook.iter().zip(&obs.best) {
            assert!(b <= row.min);
        }
        let best_min = res
            .logbook
            .iter()
            .map(|r| r.min)
            .fold(f64::INFINITY, f64::min);
        assert_eq!(res.best_fitness, best_min);
        assert_eq!(*obs.best.last().unwrap(), res.best_fitness);
        assert_eq!(res.best.len(), L);
        assert_eq!(sphere(&res.best), res.best_fitness);
        // The sphere problem is easy: the GA improves on the initial population.
        assert!(res.best_fitness < res.logbook[0].min);
    }
}

#[test]
fn nevals_counts_changed_individuals() {
    // Nothing changes: selection only, no evaluation after generation 0.
    let c = GaConfig {
        cxpb: 0.0,
        mutpb: 0.0,
        ..cfg()
    };
    let (res, ev, _) = run(&c, SEED, 0);
    assert_eq!(ev.batches, vec![c.pop]);
    assert!(res.logbook[1..].iter().all(|r| r.nevals == 0));
    // Every pair crosses: all P (even) individuals change.
    let c = GaConfig {
        cxpb: 1.0,
        mutpb: 0.0,
        ..cfg()
    };
    let (res, _, _) = run(&c, SEED, 0);
    assert!(res.logbook.iter().all(|r| r.nevals == c.pop));
    // Odd P: the last individual has no partner.
    let c = GaConfig {
        pop: 41,
        cxpb: 1.0,
        mutpb: 0.0,
        ..cfg()
    };
    let (res, _, _) = run(&c, SEED, 0);
    assert!(res.logbook[1..].iter().all(|r| r.nevals == 40));
    // Mutation only, every individual.
    let c = GaConfig {
        cxpb: 0.0,
        mutpb: 1.0,
        ..cfg()
    };
    let (res, _, _) = run(&c, SEED, 0);
    assert!(res.logbook.iter().all(|r| r.nevals == c.pop));
}

#[test]
fn recorded_statistics_describe_the_population() {
    let c = cfg();
    let (res, _, _) = run(&c, SEED, 0);
    let mut ga = Ga::new(c.clone(), L, SEED, Ranking::Fitness);
    let mut gen = 0;
    while !ga.done() {
        let told = step_by_hand(&mut ga, sphere);
        assert_eq!(ga.population().len(), c.pop * L);
        assert_eq!(ga.values().len(), c.pop);
        assert_eq!(
            told,
            ga.values(),
            "the record describes the whole population"
        );
        // Every carried value is its genome's (also those not re-evaluated).
        for (g, v) in ga.population().chunks(L).zip(ga.values()) {
            assert_eq!(sphere(g), v.f);
        }
        let f: Vec<f64> = ga.values().iter().map(|v| v.f).collect();
        let row = &res.logbook[gen];
        let n = f.len() as f64;
        let avg = f.iter().sum::<f64>() / n;
        let var0 = f.iter().map(|x| (x - avg).powi(2)).sum::<f64>() / n;
        let min = f.iter().copied().fold(f64::INFINITY, f64::min);
        let max = f.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(row.min, min);
        assert_eq!(row.max, max);
        assert!((row.avg - avg).abs() <= 1e-12 * avg.abs().max(1.0));
        assert!(
            (row.std - var0.sqrt()).abs() <= 1e-12 * var0.sqrt().max(1.0),
            "ddof 0"
        );
        gen += 1;
    }
    assert_eq!(gen, c.gens + 1);
    // Generation 0's genes lie in the init interval.
    let mut ga = Ga::new(c.clone(), L, 7, Ranking::Fitness);
    step_by_hand(&mut ga, sphere);
    assert!(ga.population().iter().all(|&x| (-2.0..=2.0).contains(&x)));
}

#[test]
fn stats_hand_example() {
    // [1, 2, 3, 4]: avg 2.5, population variance (2.25 + 0.25 + 0.25 + 2.25) / 4 = 1.25
    // (ddof 1 would give 5/3).
    let r = optim::stats(2, 7, 3, &[3.0, 1.0, 4.0, 2.0]);
    assert_eq!((r.run, r.gen, r.nevals), (2, 7, 3));
    assert_eq!((r.min, r.max, r.avg), (1.0, 4.0, 2.5));
    assert!((r.std - 1.25f64.sqrt()).abs() < 1e-15);
    let r = optim::stats(0, 0, 0, &[5.0; 3]);
    assert_eq!(r.std, 0.0);
}

#[test]
fn elitism_keeps_best_fitness_non_increasing() {
    for (elite, seed) in [(1usize, 5u64), (2, 6), (5, 7)] {
        // High mutation makes a non-elitist GA lose its best individual now and then.
        let c = GaConfig {
            elite,
            mutpb: 0.9,
            indpb: Some(0.8),
            sigma: 2.0,
            tournament: 2,
            ..cfg()
        };
        let (res, _, _) = run(&c, seed, 0);
        for w in res.logbook.windows(2) {
            assert!(
                w[1].min <= w[0].min,
                "elite {elite}: gen {} min {} > gen {} min {}",
                w[1].gen,
                w[1].min,
                w[0].gen,
                w[0].min
            );
        }
        assert_eq!(res.best_fitness, res.logbook.last().unwrap().min);
    }
}

#[test]
fn without_elitism_the_minimum_can_rise() {
    // Sanity check that the elitism test is meaningful: the same settings without elites
    // lose the best individual in at least one generation for some seed.
    let mut rose = false;
    for seed in 5..15u64 {
        let c = GaConfig {
            mutpb: 0.9,
            indpb: Some(0.8),
            sigma: 2.0,
            tournament: 2,
            ..cfg()
        };
        let (res, _, _) = run(&c, seed, 0);
        rose |= res.logbook.windows(2).any(|w| w[1].min > w[0].min);
    }
    assert!(rose);
}

#[test]
fn ask_tell_by_hand_equals_the_driver() {
    for (run_idx, c) in [(0usize, cfg()), (2, GaConfig { elite: 2, ..cfg() })] {
        let (res, _, _) = run(&c, SEED, run_idx);
        let mut ga = Ga::new(c.clone(), L, SEED + run_idx as u64, Ranking::Fitness);
        let mut rows = Vec::new();
        while !ga.done() {
            let req = ga.ask().unwrap();
            let told: Vec<Value> = req
                .genomes
                .chunks(L)
                .map(|g| Value::fitness(sphere(g)))
                .collect();
            let gen = ga.tell(&told, None).unwrap().unwrap();
            let f: Vec<f64> = gen.values.iter().map(|v| v.f).collect();
            rows.push(optim::stats(run_idx, rows.len(), gen.nevals, &f));
        }
        assert_eq!(rows.len(), c.gens + 1);
        assert_eq!(rows, res.logbook);
        assert_eq!((res.run, res.seed), (run_idx, SEED + run_idx as u64));
    }
}

#[test]
fn driver_resumes_from_a_checkpoint_bit_for_bit() {
    let c = cfg();
    let d = driver(
        &c,
        RunPlan {
            runs: 2,
            seed: SEED,
        },
        L,
    )
    .unwrap();
    let full = d
        .run(&mut Sphere::new(L), &mut Silent, &mut Keep(0, vec![]), None)
        .unwrap();
    let mut keep = Keep(10, vec![]);
    d.run(&mut Sphere::new(L), &mut Silent, &mut keep, None)
        .unwrap();
    // Checkpoints after generations 10 and 20 of each run.
    assert_eq!(keep.1.len(), 4);
    for ck in keep.1 {
        // Through JSON, as checkpoint.json stores it.
        let json = serde_json::to_string(&ck).unwrap();
        let back: Checkpoint = serde_json::from_str(&json).unwrap();
        let resumed = d
            .run(
                &mut Sphere::new(L),
                &mut Silent,
                &mut Keep(0, vec![]),
                Some(back),
            )
            .unwrap();
        assert_eq!(resumed.len(), full.len());
        for (a, b) in resumed.iter().zip(&full) {
            assert_eq!(a.logbook, b.logbook);
            assert_eq!(a.best, b.best);
            assert_eq!(a.best_fitness.to_bits(), b.best_fitness.to_bits());
        }
    }
}

/// Sphere, but NaN for genomes whose first gene is positive.
struct Poisoned;
impl Evaluator for Poisoned {
    fn describe(&self) -> String {
        "poisoned".into()
    }

    fn evaluate(&mut self, genomes: &[f64], out: &mut [f64]) -> mocap_retarget::Result<()> {
        for (g, o) in genomes.chunks(L).zip(out.iter_mut()) {
            *o = if g[0] > 0.0 { f64::NAN } else { sphere(g) };
        }
        Ok(())
    }
}

/// Unconstrained: G = 0.
impl ConstrainedEvaluator for Poisoned {
    fn violations(&mut self, _genomes: &[f64], out: &mut [f64]) -> mocap_retarget::Result<()> {
        out.fill(0.0);
        Ok(())
    }
}

/// 2x where the sphere is finite, NaN where it is poisoned.
impl GradientEvaluator for Poisoned {
    fn gradients(
        &mut self,
        genomes: &[f64],
        _with_g: bool,
        out: &mut Gradients,
    ) -> mocap_retarget::Result<()> {
        self.evaluate(genomes, &mut out.f)?;
        for (g, d) in genomes.chunks(L).zip(out.df.chunks_mut(L)) {
            for (d, x) in d.iter_mut().zip(g) {
                *d = if g[0] > 0.0 { f64::NAN } else { 2.0 * x };
            }
        }
        out.g.fill(0.0);
        out.dg.fill(0.0);
        Ok(())
    }
}

#[test]
fn non_finite_fitness_ranks_worst() {
    let c = cfg();
    let poisoned = |g: &[f64]| if g[0] > 0.0 { f64::NAN } else { sphere(g) };
    let mut ga = Ga::new(c.clone(), L, SEED, Ranking::Fitness);
    let mut first_max = None;
    while !ga.done() {
        let told = step_by_hand(&mut ga, poisoned);
        for (g, v) in ga.population().chunks(L).zip(&told) {
            if g[0] > 0.0 {
                assert_eq!(v.f, f64::INFINITY, "NaN is stored as +∞");
            } else {
                assert_eq!(v.f, sphere(g));
            }
        }
        let min = told.iter().map(|v| v.f).fold(f64::INFINITY, f64::min);
        assert!(min.is_finite(), "min {min}");
        first_max.get_or_insert(told.iter().map(|v| v.f).fold(0.0, f64::max));
    }
    // Generation 0 (uniform in [−2, 2]) has some NaN individuals: max is +∞.
    assert_eq!(first_max, Some(f64::INFINITY));
    // Through the driver: the hall of fame never holds a NaN genome.
    let res = driver(&c, plan(SEED), L)
        .unwrap()
        .run_one(0, &mut Poisoned, &mut Silent)
        .unwrap();
    assert!(res.best_fitness.is_finite());
    assert!(res.best[0] <= 0.0);
    assert_eq!(res.logbook[0].max, f64::INFINITY);
}

#[test]
fn summarize_averages_final_generations() {
    let row = |run, min, max, avg, std| GenRecord {
        run,
        gen: 1,
        nevals: 4,
        min,
        max,
        avg,
        std,
        ngrads: None,
        feasible: None,
        g_min: None,
    };
    let first = |run| GenRecord {
        gen: 0,
        ..row(run, 100.0, 100.0, 100.0, 100.0)
    };
    let results = vec![
        RunResult {
            run: 0,
            seed: 10,
            logbook: vec![first(0), row(0, 1.0, 5.0, 3.0, 0.5)],
            best: vec![0.0],
            best_fitness: 0.9,
        },
        RunResult {
            run: 1,
            seed: 11,
            logbook: vec![first(1), row(1, 2.0, 7.0, 4.0, 1.5)],
            best: vec![1.0],
            best_fitness: 0.4,
        },
        RunResult {
            run: 2,
            seed: 12,
            logbook: vec![first(2), row(2, 3.0, 9.0, 8.0, 1.0)],
            best: vec![2.0],
            best_fitness: 2.5,
        },
    ];
    let s = optim::summarize(&results);
    assert_eq!(s.runs, 3);
    assert_eq!(s.avg_min, 2.0);
    assert_eq!(s.avg_max, 7.0);
    assert_eq!(s.avg_avg, 5.0);
    assert_eq!(s.avg_std, 1.0);
    assert_eq!(s.best, 0.4);
    assert_eq!(s.best_run, 1);
}
