//! Contract (§13): `cmaes` is the (μ/μ_w, λ)-CMA-ES of Hansen's tutorial with its default
//! parameters for the chosen λ (sep-CMA-ES learning rates by default, full covariance on
//! request) and IPOP restarts. Through the [`Driver`] it solves the sphere (sep and full), a
//! rotated ill-conditioned ellipsoid (full, and better than sep) and Rosenbrock (full) within
//! its evaluation budget, never spends more than that budget (a generation that does not fit
//! is skipped; flat fitness restarts at once), is reproducible for a seed and
//! differs for another, and resumes from a JSON checkpoint bit for bit. It ranks by the §10
//! order (with `strict`, the best ends feasible on a half-infeasible problem), doubles λ on a
//! restart (visible in the logbook's `nevals`), and rejects invalid parameters by name.

mod common;

use common::Keep;
use mocap_retarget::backend::{ConstrainedEvaluator, Evaluator, GradientEvaluator, Gradients};
use mocap_retarget::optim::{
    Checkpoint, Cmaes, CmaesConfig, CmaesParams, Driver, Optimizer, OptimizerConfig, Ranking,
    RunPlan, RunResult, Silent, Value, FEASIBLE,
};

/// A test function of L genes as a batch evaluator, counting evaluations.
struct Fun {
    f: fn(&[f64]) -> f64,
    genes: usize,
    evals: usize,
}

impl Fun {
    fn new(f: fn(&[f64]) -> f64, genes: usize) -> Fun {
        Fun { f, genes, evals: 0 }
    }
}

impl Evaluator for Fun {
    fn describe(&self) -> String {
        "test function".into()
    }

    fn evaluate(&mut self, genomes: &[f64], out: &mut [f64]) -> mocap_retarget::Result<()> {
        assert_eq!(genomes.len(), out.len() * self.genes);
        for (g, o) in genomes.chunks(self.genes).zip(out.iter_mut()) {
            *o = (self.f)(g);
        }
        self.evals += out.len();
        Ok(())
    }
}

/// The test functions are unconstrained: G = 0.
impl ConstrainedEvaluator for Fun {
    fn violations(&mut self, _genomes: &[f64], out: &mut [f64]) -> mocap_retarget::Result<()> {
        out.fill(0.0);
        Ok(())
    }
}

/// Central differences (CMA-ES never asks for them; the driver's seam requires every
/// capability a runtime-chosen optimiser might ask for).
impl GradientEvaluator for Fun {
    fn gradients(
        &mut self,
        genomes: &[f64],
        _with_g: bool,
        out: &mut Gradients,
    ) -> mocap_retarget::Result<()> {
        const H: f64 = 1e-6;
        for (i, g) in genomes.chunks(self.genes).enumerate() {
            out.f[i] = (self.f)(g);
            let mut x = g.to_vec();
            for k in 0..self.genes {
                x[k] = g[k] + H;
                let up = (self.f)(&x);
                x[k] = g[k] - H;
                let down = (self.f)(&x);
                x[k] = g[k];
                out.df[i * self.genes + k] = (up - down) / (2.0 * H);
            }
        }
        out.g.fill(0.0);
        out.dg.fill(0.0);
        Ok(())
    }
}

/// The optimum of the shifted functions: s_i = 0.2 (i + 1), away from x₀ = 0.
fn shift(i: usize) -> f64 {
    0.2 * (i + 1) as f64
}

fn sphere(x: &[f64]) -> f64 {
    x.iter()
        .enumerate()
        .map(|(i, x)| (x - shift(i)).powi(2))
        .sum()
}

/// A fixed rotation of R^10: Householder reflections of fixed vectors, composed.
fn rotate(y: &mut [f64]) {
    for k in 0..3 {
        let v: Vec<f64> = (0..y.len())
            .map(|i| ((i * 7 + k * 13 + 3) % 11) as f64 - 5.0)
            .collect();
        let vv: f64 = v.iter().map(|v| v * v).sum();
        let vy: f64 = v.iter().zip(y.iter()).map(|(v, y)| v * y).sum();
        for (y, v) in y.iter_mut().zip(&v) {
            *y -= 2.0 * vy / vv * v;
        }
    }
}

/// Σ 10^{6 i/(L−1)} ((R (x − s))_i)²: condition number 1e6, axes rotated.
fn rotated_ellipsoid(x: &[f64]) -> f64 {
    let n = x.len();
    let mut y: Vec<f64> = x.iter().enumerate().map(|(i, x)| x - shift(i)).collect();
    rotate(&mut y);
    y.iter()
        .enumerate()
        .map(|(i, y)| 10f64.powf(6.0 * i as f64 / (n - 1) as f64) * y * y)
        .sum()
}

fn rosenbrock(x: &[f64]) -> f64 {
    x.windows(2)
        .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
        .sum()
}

/// Rastrigin shifted by 2.0 in every gene: x₀ = 0 starts among local optima.
fn rastrigin(x: &[f64]) -> f64 {
    x.iter()
        .map(|x| {
            let y = x - 2.0;
            y * y - 10.0 * (2.0 * std::f64::consts::PI * y).cos() + 10.0
        })
        .sum()
}

fn cfg(full: bool) -> CmaesConfig {
    CmaesConfig {
        full,
        ..CmaesConfig::default()
    }
}

/// The seed of run 0 in these tests.
const SEED: u64 = 7;

fn driver(cfg: &CmaesConfig, genes: usize) -> Driver {
    driver_runs(cfg, 1, genes)
}

fn driver_runs(cfg: &CmaesConfig, runs: usize, genes: usize) -> Driver {
    let plan = RunPlan { runs, seed: SEED };
    Driver::new(
        OptimizerConfig::Cmaes(cfg.clone()),
        plan,
        genes,
        Ranking::Fitness,
    )
    .unwrap()
}

fn run(cfg: &CmaesConfig, f: fn(&[f64]) -> f64, genes: usize, run: usize) -> (RunResult, usize) {
    let mut ev = Fun::new(f, genes);
    let res = driver(cfg, genes)
        .run_one(run, &mut ev, &mut Silent)
        .unwrap();
    (res, ev.evals)
}

/// Evaluations spent when the logbook's min first fell below `target` (None: never).
fn evals_to(res: &RunResult, target: f64) -> Option<usize> {
    let mut spent = 0;
    for row in &res.logbook {
        spent += row.nevals;
        if row.min < target {
            return Some(spent);
        }
    }
    None
}

fn close(a: f64, b: f64) {
    assert!((a - b).abs() <= 1e-10 * b.abs(), "{a} vs {b}");
}

#[test]
fn default_parameters_for_lambda_64_on_168_genes() {
    // λ = 64: μ = 32, w'_i = ln 32.5 − ln i, Σ w' = 32 ln 32.5 − ln 32! = 29.84200…,
    // w_1 = ln 32.5 / Σ w' = 0.1166568…, μ_eff = 1/Σ w_i² = 17.62165…; L = 168.
    let sep = CmaesParams::new(64, 168, false);
    let full = CmaesParams::new(64, 168, true);
    for p in [&sep, &full] {
        assert_eq!((p.lambda, p.mu, p.weights.len()), (64, 32, 32));
        close(p.weights[0], 0.116656804380);
        close(p.weights[31], 0.000519547290442);
        close(p.weights.iter().sum(), 1.0);
        assert!(p.weights.windows(2).all(|w| w[0] > w[1]));
        close(p.mueff, 17.6216524069);
        // c_σ = (μ_eff + 2)/(L + μ_eff + 5).
        close(p.cs, 0.102935066185);
        // d_σ = 1 + 2 max(0, √((μ_eff − 1)/(L + 1)) − 1) + c_σ = 1 + c_σ.
        close(p.ds, 1.10293506619);
        // c_c = (4 + μ_eff/L)/(L + 4 + 2 μ_eff/L).
        close(p.cc, 0.0238365715964);
        // E‖N(0, I)‖ = √168 (1 − 1/672 + 1/(21·168²)).
        close(p.chi_n, 12.9422153465);
        assert_eq!(p.eigen_every, 1);
    }
    // c_1 = 2/(169.3² + μ_eff), c_μ = 2 (μ_eff − 2 + 1/μ_eff)/(170² + μ_eff).
    close(full.c1, 6.97347354933e-05);
    close(full.cmu, 0.00108434925683);
    // sep-CMA-ES: both times (L + 2)/3 = 170/3.
    close(sep.c1, 0.00395163501129);
    close(sep.cmu, 0.0614464578868);
}

#[test]
fn default_parameters_for_lambda_64_on_10_genes() {
    let sep = CmaesParams::new(64, 10, false);
    let full = CmaesParams::new(64, 10, true);
    for p in [&sep, &full] {
        close(p.cs, 0.601491676821);
        close(p.ds, 2.05999472519);
        close(p.cc, 0.328809437074);
        close(p.chi_n, 3.08472656517);
    }
    close(full.c1, 0.0137635211414);
    close(full.cmu, 0.194013618107);
    // Scaled by 12/3 = 4; c_1 + c_μ stays below 1.
    close(sep.c1, 0.0550540845658);
    close(sep.cmu, 0.776054472429);
}

#[test]
fn config_defaults_toml_and_validation() {
    let d = CmaesConfig::default();
    assert_eq!((d.pop, d.sigma0, d.x0, d.full), (64, 0.3, 0.0, false));
    assert_eq!((d.evals, d.ipop), (8192, true));
    assert_eq!((d.tol_fun, d.tol_x, d.max_condition), (1e-12, 1e-11, 1e14));
    let partial: CmaesConfig = toml::from_str("pop = 32\nfull = true").unwrap();
    assert_eq!(
        partial,
        CmaesConfig {
            pop: 32,
            full: true,
            ..d.clone()
        }
    );
    assert!(toml::from_str::<CmaesConfig>("lambda = 32").is_err());
    d.validate(10).unwrap();
    let bad = [
        (
            "pop",
            CmaesConfig {
                pop: 1,
                ..d.clone()
            },
        ),
        (
            "sigma0",
            CmaesConfig {
                sigma0: 0.0,
                ..d.clone()
            },
        ),
        (
            "sigma0",
            CmaesConfig {
                sigma0: f64::NAN,
                ..d.clone()
            },
        ),
        (
            "x0",
            CmaesConfig {
                x0: f64::INFINITY,
                ..d.clone()
            },
        ),
        (
            "evals",
            CmaesConfig {
                evals: 63,
                ..d.clone()
            },
        ),
        (
            "tol_fun",
            CmaesConfig {
                tol_fun: -1.0,
                ..d.clone()
            },
        ),
        (
            "tol_x",
            CmaesConfig {
                tol_x: f64::NAN,
                ..d.clone()
            },
        ),
        (
            "max_condition",
            CmaesConfig {
                max_condition: 1.0,
                ..d.clone()
            },
        ),
    ];
    for (name, c) in bad {
        let err = c.validate(10).unwrap_err().to_string();
        assert!(err.contains(&format!("`{name}`")), "{name}: {err}");
        let config = OptimizerConfig::Cmaes(c);
        assert!(Driver::new(config, RunPlan::default(), 10, Ranking::Fitness).is_err());
    }
    assert!(d.validate(0).unwrap_err().to_string().contains("`genes`"));
    let config = OptimizerConfig::Cmaes(d);
    assert_eq!(config.name(), "cmaes");
    assert_eq!(config.generations(), None);
    assert_eq!(RunPlan::default(), RunPlan { runs: 3, seed: 0 });
    let no_runs = RunPlan { runs: 0, seed: 0 };
    let err = Driver::new(config, no_runs, 10, Ranking::Fitness).unwrap_err();
    assert!(err.to_string().contains("`runs`"), "{err}");
}

#[test]
fn sep_and_full_reach_the_sphere_within_the_budget() {
    for full in [false, true] {
        let c = cfg(full);
        let (res, evals) = run(&c, sphere, 10, 0);
        let reached = evals_to(&res, 1e-8);
        println!(
            "sphere L=10 full={full}: best {:e}, 1e-8 after {reached:?} evaluations",
            res.best_fitness
        );
        assert!(res.best_fitness < 1e-8, "full={full}: {}", res.best_fitness);
        assert!(
            // Measured: sep 2,880, full 4,992 (a NumPy transcription of the tutorial:
            // 4,800–5,248 for full).
            reached.is_some_and(|e| e <= 6144),
            "full={full}: {reached:?}"
        );
        assert!(evals <= c.evals);
        for (g, i) in res.best.iter().zip(0..) {
            assert!((g - shift(i)).abs() < 1e-4);
        }
    }
}

#[test]
fn full_solves_the_rotated_ellipsoid_and_beats_sep() {
    // Learning a condition number of 1e6 with λ = 64 takes about 9,000 evaluations.
    let budget = |full| CmaesConfig {
        evals: 12288,
        ..cfg(full)
    };
    let (full, _) = run(&budget(true), rotated_ellipsoid, 10, 0);
    let (sep, _) = run(&budget(false), rotated_ellipsoid, 10, 0);
    println!(
        "rotated ellipsoid L=10: full {:e} (1e-6 after {:?}), sep {:e}",
        full.best_fitness,
        evals_to(&full, 1e-6),
        sep.best_fitness
    );
    assert!(full.best_fitness < 1e-6, "{}", full.best_fitness);
    assert!(
        sep.best_fitness > 1e3 * full.best_fitness,
        "{}",
        sep.best_fitness
    );
}

#[test]
fn full_solves_rosenbrock() {
    // About 13,000 evaluations with λ = 64 (the NumPy transcription: 13,312–13,440).
    let c = CmaesConfig {
        evals: 16384,
        ..cfg(true)
    };
    let (res, _) = run(&c, rosenbrock, 10, 0);
    println!(
        "rosenbrock L=10 full: {:e} (1e-6 after {:?})",
        res.best_fitness,
        evals_to(&res, 1e-6)
    );
    assert!(res.best_fitness < 1e-6, "{}", res.best_fitness);
    for g in &res.best {
        assert!((g - 1.0).abs() < 1e-2, "{:?}", res.best);
    }
}

#[test]
fn evaluations_never_exceed_the_budget() {
    for (pop, evals, full) in [
        (64, 8192, false),
        (10, 1000, true),
        (7, 100, false),
        (6, 6, true),
    ] {
        let c = CmaesConfig {
            pop,
            evals,
            full,
            ..cfg(full)
        };
        let (res, spent) = run(&c, rastrigin, 5, 0);
        let logged: usize = res.logbook.iter().map(|r| r.nevals).sum();
        assert_eq!(logged, spent);
        assert!(spent <= evals, "{spent} > {evals}");
        // Every generation's λ is pop times a power of two; the one that did not fit is skipped.
        assert!(res
            .logbook
            .iter()
            .all(|r| (r.nevals / pop).is_power_of_two()));
        // The run ended because the next generation (λ, or 2λ after a restart) did not fit.
        let last = res.logbook.last().unwrap().nevals;
        assert!(
            spent + last > evals || spent + 2 * last > evals,
            "{spent} of {evals}"
        );
    }
}

#[test]
fn runs_are_reproducible_and_seed_dependent() {
    for full in [false, true] {
        let c = cfg(full);
        let (a, _) = run(&c, rosenbrock, 10, 0);
        let (b, _) = run(&c, rosenbrock, 10, 0);
        assert_eq!(a.logbook, b.logbook);
        assert_eq!(a.best, b.best);
        assert_eq!(a.best_fitness.to_bits(), b.best_fitness.to_bits());
        let (other, _) = run(&c, rosenbrock, 10, 1);
        assert_eq!(other.seed, SEED + 1);
        assert_ne!(a.logbook, other.logbook);
        assert_ne!(a.best, other.best);
    }
}

#[test]
fn resumes_from_a_json_checkpoint_bit_for_bit() {
    for full in [false, true] {
        // Small λ and budget on Rastrigin: restarts happen, so checkpoints fall mid-restart too.
        let c = CmaesConfig {
            pop: 8,
            evals: 3000,
            ..cfg(full)
        };
        let d = driver_runs(&c, 2, 5);
        let uninterrupted = d
            .run(
                &mut Fun::new(rastrigin, 5),
                &mut Silent,
                &mut Keep(0, vec![]),
                None,
            )
            .unwrap();
        assert!(uninterrupted
            .iter()
            .any(|r| r.logbook.iter().any(|g| g.nevals > 8)));
        let mut keep = Keep(40, vec![]);
        d.run(&mut Fun::new(rastrigin, 5), &mut Silent, &mut keep, None)
            .unwrap();
        assert!(keep.1.len() >= 4, "{}", keep.1.len());
        for ck in keep.1 {
            let json = serde_json::to_string(&ck).unwrap();
            let back: Checkpoint = serde_json::from_str(&json).unwrap();
            let resumed = d
                .run(
                    &mut Fun::new(rastrigin, 5),
                    &mut Silent,
                    &mut Keep(0, vec![]),
                    Some(back),
                )
                .unwrap();
            assert_eq!(resumed.len(), uninterrupted.len());
            for (a, b) in resumed.iter().zip(&uninterrupted) {
                assert_eq!(a.logbook, b.logbook);
                assert_eq!(a.best, b.best);
                assert_eq!(a.best_fitness.to_bits(), b.best_fitness.to_bits());
            }
        }
    }
}

#[test]
fn tell_needs_a_pending_ask_of_lambda_values() {
    let mut es = Cmaes::new(cfg(false), 3, 1, Ranking::Fitness);
    let err = es.tell(&[Value::fitness(1.0); 64], None).unwrap_err();
    assert!(err.to_string().contains("without a preceding ask"), "{err}");
    let req = es.ask().unwrap();
    assert_eq!(req.genomes.len(), 64 * 3);
    assert!(!req.gradients);
    assert!(es.tell(&[Value::fitness(1.0); 63], None).is_err());
    // A checkpoint drops the pending samples: the restored optimiser needs a new ask.
    es.ask().unwrap();
    let mut back: Cmaes = serde_json::from_str(&serde_json::to_string(&es).unwrap()).unwrap();
    assert!(back.tell(&[Value::fitness(1.0); 64], None).is_err());
}

/// Sphere with its optimum at (1, 1, …) in the infeasible half x_0 > 0: G = max(0, x_0).
fn constrained(x: &[f64]) -> Value {
    let f = x.iter().map(|x| (x - 1.0).powi(2)).sum();
    Value::new(f, x[0].max(0.0))
}

/// Runs CMA-ES by hand on `constrained`, keeping the best by `ranking`.
fn best_by_hand(ranking: Ranking) -> (Vec<f64>, Value) {
    let c = CmaesConfig {
        evals: 4096,
        ..cfg(false)
    };
    let mut es = Cmaes::new(c, 4, 3, ranking);
    let mut best: Option<(Vec<f64>, Value)> = None;
    while !es.done() {
        let req = es.ask().unwrap();
        let values: Vec<Value> = req.genomes.chunks(4).map(constrained).collect();
        for (g, v) in req.genomes.chunks(4).zip(&values) {
            if best.as_ref().is_none_or(|(_, b)| ranking.better(v, b)) {
                best = Some((g.to_vec(), *v));
            }
        }
        es.tell(&values, None).unwrap().unwrap();
    }
    best.unwrap()
}

#[test]
fn strict_ranking_ends_feasible() {
    let (x, v) = best_by_hand(Ranking::Strict);
    println!("strict: f {} G {} at {x:?}", v.f, v.g);
    assert!(v.g <= FEASIBLE, "{x:?}");
    // The constrained optimum: x_0 = 0, the rest 1, f = 1.
    assert!((v.f - 1.0).abs() < 1e-3, "{}", v.f);
    let (x, v) = best_by_hand(Ranking::Fitness);
    println!("fitness: f {} G {} at {x:?}", v.f, v.g);
    assert!(v.g > 0.5 && v.f < 1e-6, "{v:?}");
}

#[test]
fn ipop_doubles_lambda_on_rastrigin() {
    let c = CmaesConfig {
        pop: 8,
        evals: 4000,
        ..cfg(false)
    };
    let (res, _) = run(&c, rastrigin, 5, 0);
    let lambdas: Vec<usize> = res.logbook.iter().map(|r| r.nevals).collect();
    let mut seen = lambdas.clone();
    seen.dedup();
    println!(
        "rastrigin L=5: λ per restart {seen:?}, generations {}, best {}",
        lambdas.len(),
        res.best_fitness
    );
    assert!(seen.len() >= 2, "{seen:?}");
    assert!(seen.windows(2).all(|w| w[1] == 2 * w[0]), "{seen:?}");
    assert_eq!(seen[0], 8);
    // By hand: the optimiser reports the restarts and the current λ.
    let mut es = Cmaes::new(c.clone(), 5, SEED, Ranking::Fitness);
    while !es.done() {
        let req = es.ask().unwrap();
        let v: Vec<Value> = req
            .genomes
            .chunks(5)
            .map(|g| Value::fitness(rastrigin(g)))
            .collect();
        es.tell(&v, None).unwrap();
    }
    // Every restart ran, except perhaps the last one, whose first generation did not fit.
    assert!(
        [seen.len() - 1, seen.len()].contains(&es.restarts()),
        "{}",
        es.restarts()
    );
    assert_eq!(es.lambda(), 8 << es.restarts());
    assert!(es.evaluations() <= c.evals);
}

#[test]
fn without_ipop_a_converged_run_stops_early() {
    let c = CmaesConfig {
        ipop: false,
        evals: 100_000,
        ..cfg(false)
    };
    let (res, spent) = run(&c, sphere, 10, 0);
    assert!(spent < c.evals, "{spent}");
    assert!(res.logbook.iter().all(|r| r.nevals == 64));
    // Stopped by the stall criterion: no progress by more than tol_fun = 1e-12.
    assert!(res.best_fitness < 1e-12, "{}", res.best_fitness);
}

fn flat(_: &[f64]) -> f64 {
    1.0
}

#[test]
fn flat_fitness_restarts_at_once_and_skips_what_does_not_fit() {
    let c = CmaesConfig {
        pop: 4,
        evals: 100,
        ..cfg(true)
    };
    let (res, spent) = run(&c, flat, 3, 0);
    let lambdas: Vec<usize> = res.logbook.iter().map(|r| r.nevals).collect();
    // 4 + 8 + 16 + 32 = 60; the next generation (64) would exceed 100 and is skipped.
    assert_eq!(lambdas, [4, 8, 16, 32]);
    assert_eq!(spent, 60);
}
