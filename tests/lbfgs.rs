//! Contract (§13): `lbfgs` is limited-memory BFGS with a strong-Wolfe line search on the exact
//! gradient, behind the same ask/tell seam and driver as the GA and CMA-ES. Through the
//! [`Driver`] it solves an ill-conditioned quadratic and Rosenbrock to high precision, never
//! spends more than its budget of nevals + c·ngrads, logs `ngrads`, is reproducible, resumes
//! from a JSON checkpoint bit for bit, and with `strict` ends feasible. On a real fixture it
//! beats the GA's thesis budget, and with `strict` from the home pose its best is executable.

mod common;

use common::Keep;
use mocap_retarget::backend::{
    self, Backend, BackendKind, ConstrainedEvaluator, Evaluator, GradientEvaluator, Gradients,
};
use mocap_retarget::optim::{
    Checkpoint, Driver, GaConfig, LbfgsConfig, OptimizerConfig, Ranking, RunPlan, RunResult,
    Silent, FEASIBLE,
};

/// A smooth test function with its gradient as a batch evaluator; G = max(0, x₀ − 0.5) when
/// `constrained` (the unconstrained optimum lies at x₀ = 1).
struct Fun {
    f: fn(&[f64], &mut [f64]) -> f64,
    genes: usize,
    constrained: bool,
}

impl Fun {
    fn value(&self, x: &[f64], grad: &mut [f64]) -> (f64, f64, f64) {
        let f = (self.f)(x, grad);
        let g = if self.constrained {
            (x[0] - 0.5).max(0.0)
        } else {
            0.0
        };
        let dg0 = if self.constrained && x[0] > 0.5 {
            1.0
        } else {
            0.0
        };
        (f, g, dg0)
    }
}

impl Evaluator for Fun {
    fn describe(&self) -> String {
        "test function".into()
    }

    fn evaluate(&mut self, genomes: &[f64], out: &mut [f64]) -> mocap_retarget::Result<()> {
        let mut grad = vec![0.0; self.genes];
        for (x, o) in genomes.chunks(self.genes).zip(out.iter_mut()) {
            *o = self.value(x, &mut grad).0;
        }
        Ok(())
    }
}

impl ConstrainedEvaluator for Fun {
    fn violations(&mut self, genomes: &[f64], out: &mut [f64]) -> mocap_retarget::Result<()> {
        let mut grad = vec![0.0; self.genes];
        for (x, o) in genomes.chunks(self.genes).zip(out.iter_mut()) {
            *o = self.value(x, &mut grad).1;
        }
        Ok(())
    }
}

impl GradientEvaluator for Fun {
    fn gradients(
        &mut self,
        genomes: &[f64],
        with_g: bool,
        out: &mut Gradients,
    ) -> mocap_retarget::Result<()> {
        let l = self.genes;
        for (i, x) in genomes.chunks(l).enumerate() {
            let (f, g, dg0) = self.value(x, &mut out.df[i * l..(i + 1) * l]);
            out.f[i] = f;
            out.g[i] = if with_g { g } else { 0.0 };
            out.dg[i * l..(i + 1) * l].fill(0.0);
            if with_g {
                out.dg[i * l] = dg0;
            }
        }
        Ok(())
    }
}

/// Σ 10^(6 i/(L−1)) (x_i − 1)²: condition number 1e6, optimum at 1.
fn ellipsoid(x: &[f64], grad: &mut [f64]) -> f64 {
    let l = x.len() as f64;
    let mut f = 0.0;
    for (i, (xi, gi)) in x.iter().zip(grad.iter_mut()).enumerate() {
        let a = 10f64.powf(6.0 * i as f64 / (l - 1.0));
        f += a * (xi - 1.0).powi(2);
        *gi = 2.0 * a * (xi - 1.0);
    }
    f
}

/// Rosenbrock, optimum at 1.
fn rosenbrock(x: &[f64], grad: &mut [f64]) -> f64 {
    grad.fill(0.0);
    let mut f = 0.0;
    for i in 0..x.len() - 1 {
        let (a, b) = (x[i], x[i + 1]);
        f += 100.0 * (b - a * a).powi(2) + (1.0 - a).powi(2);
        grad[i] += -400.0 * a * (b - a * a) - 2.0 * (1.0 - a);
        grad[i + 1] += 200.0 * (b - a * a);
    }
    f
}

fn cfg(evals: usize) -> LbfgsConfig {
    LbfgsConfig {
        starts: 2,
        evals,
        grad_cost: Some(2.0),
        ..LbfgsConfig::default()
    }
}

/// Two runs from seed 3.
const PLAN: RunPlan = RunPlan { runs: 2, seed: 3 };

fn run(c: &LbfgsConfig, fun: &mut Fun, ranking: Ranking) -> Vec<RunResult> {
    Driver::new(OptimizerConfig::Lbfgs(c.clone()), PLAN, fun.genes, ranking)
        .unwrap()
        .run(fun, &mut Silent, &mut Keep(0, vec![]), None)
        .unwrap()
}

#[test]
fn solves_an_ill_conditioned_quadratic_and_rosenbrock() {
    for (f, name, target) in [
        (
            ellipsoid as fn(&[f64], &mut [f64]) -> f64,
            "ellipsoid",
            1e-10,
        ),
        (rosenbrock, "rosenbrock", 1e-8),
    ] {
        let mut fun = Fun {
            f,
            genes: 10,
            constrained: false,
        };
        let results = run(&cfg(20_000), &mut fun, Ranking::Fitness);
        for r in &results {
            assert!(r.best_fitness < target, "{name}: {}", r.best_fitness);
            let grads: usize = r.logbook.iter().map(|g| g.ngrads.unwrap()).sum();
            // Converged starts begin again from reserved genomes until the budget is spent.
            let nevals: usize = r.logbook.iter().map(|g| g.nevals).sum();
            assert!(grads > 10, "{name}: {grads} gradients");
            assert!(
                nevals as f64 + 2.0 * grads as f64 <= 20_000.0,
                "{name}: over budget"
            );
            // No screen by default: every generation is gradients only.
            assert!(r.logbook.iter().all(|g| g.nevals == 0));
        }
    }
}

/// Start 0 sits at the centre, starts 1, 3, … within ±`spread` of it and starts 2, 4, … within
/// ±`wide` (and reach beyond ±`spread`): the wide ones find the basins at large |W| of the
/// small problems (§13, module docs).
#[test]
fn starts_alternate_narrow_and_wide() {
    use mocap_retarget::optim::{Lbfgs, Optimizer};
    let genes = 12;
    let centre: Vec<f64> = (0..genes).map(|i| i as f64 * 0.1).collect();
    let cfg = LbfgsConfig {
        starts: 5,
        ..LbfgsConfig::default()
    };
    let mut opt = Lbfgs::new(cfg.clone(), genes, 7, Ranking::Fitness, &centre);
    let req = opt.ask().unwrap();
    assert!(req.gradients);
    assert_eq!(req.genomes.len(), 5 * genes);
    let radius = |k: usize| -> f64 {
        req.genomes[k * genes..(k + 1) * genes]
            .iter()
            .zip(&centre)
            .map(|(x, c)| (x - c).abs())
            .fold(0.0, f64::max)
    };
    assert_eq!(radius(0), 0.0);
    for k in [1, 3] {
        assert!(radius(k) <= cfg.spread, "start {k}: {}", radius(k));
    }
    for k in [2, 4] {
        let r = radius(k);
        assert!(r > cfg.spread && r <= cfg.wide, "start {k}: {r}");
    }
    // wide = 0, or ranked by feasibility: every start narrow.
    let narrow = LbfgsConfig {
        wide: 0.0,
        ..cfg.clone()
    };
    for (c, ranking) in [(narrow, Ranking::Fitness), (cfg, Ranking::Strict)] {
        let mut opt = Lbfgs::new(c.clone(), genes, 7, ranking, &centre);
        let req = opt.ask().unwrap();
        for k in 1..5 {
            let r = req.genomes[k * genes..(k + 1) * genes]
                .iter()
                .zip(&centre)
                .map(|(x, c)| (x - c).abs())
                .fold(0.0, f64::max);
            assert!(r <= c.spread, "{ranking:?} start {k}: {r}");
        }
    }
}

#[test]
fn never_spends_more_than_the_budget_and_is_reproducible() {
    let mut fun = Fun {
        f: rosenbrock,
        genes: 30,
        constrained: false,
    };
    for evals in [7, 60, 301] {
        let c = LbfgsConfig {
            screen: 1024,
            ..cfg(evals)
        };
        let a = run(&c, &mut fun, Ranking::Fitness);
        for r in &a {
            let grads: usize = r.logbook.iter().map(|g| g.ngrads.unwrap()).sum();
            let nevals: usize = r.logbook.iter().map(|g| g.nevals).sum();
            // The screen takes at most an eighth of the budget (none when that is < 2 starts).
            assert!(
                nevals <= evals / 8,
                "{nevals} screening evaluations of {evals}"
            );
            let spent = nevals as f64 + grads as f64 * 2.0;
            assert!(
                spent <= evals as f64,
                "{nevals} + {grads} gradients × c 2 > {evals}"
            );
            assert!(
                spent > evals as f64 - 2.0 * 2.0 * 2.0 - 1e-9,
                "{spent} of {evals}"
            );
        }
        let b = run(&c, &mut fun, Ranking::Fitness);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.logbook, y.logbook);
            assert_eq!(x.best, y.best);
        }
        // Run 1 starts elsewhere (its own seed).
        assert_ne!(a[0].logbook, a[1].logbook);
    }
}

#[test]
fn resumes_from_a_json_checkpoint_bit_for_bit() {
    for ranking in [Ranking::Fitness, Ranking::Strict] {
        let c = cfg(400);
        let d = Driver::new(OptimizerConfig::Lbfgs(c), PLAN, 6, ranking).unwrap();
        let fun = || Fun {
            f: rosenbrock,
            genes: 6,
            constrained: true,
        };
        let whole = d
            .run(&mut fun(), &mut Silent, &mut Keep(0, vec![]), None)
            .unwrap();
        let mut keep = Keep(7, vec![]);
        d.run(&mut fun(), &mut Silent, &mut keep, None).unwrap();
        assert!(keep.1.len() >= 10, "{}", keep.1.len());
        for ck in keep.1 {
            let json = serde_json::to_string(&ck).unwrap();
            let back: Checkpoint = serde_json::from_str(&json).unwrap();
            let resumed = d
                .run(&mut fun(), &mut Silent, &mut Keep(0, vec![]), Some(back))
                .unwrap();
            for (a, b) in resumed.iter().zip(&whole) {
                assert_eq!(a.logbook, b.logbook);
                assert_eq!(a.best, b.best);
                assert_eq!(a.best_fitness.to_bits(), b.best_fitness.to_bits());
            }
        }
    }
}

#[test]
fn strict_ends_feasible_on_the_constraint_boundary() {
    let mut fun = Fun {
        f: ellipsoid,
        genes: 4,
        constrained: true,
    };
    let results = run(&cfg(4000), &mut fun, Ranking::Strict);
    for r in &results {
        // The constrained optimum: x₀ = 0.5 (f = 0.25), the others at 1.
        assert!(r.best[0] <= 0.5 + FEASIBLE, "{:?}", r.best);
        assert!(r.best_fitness < 0.25 + 1e-3, "{}", r.best_fitness);
        let last = r.logbook.last().unwrap();
        assert!(last.feasible.is_some() && last.g_min.is_some());
    }
}

/// On the 85_02 fixture (full7, EJDM, cpu-ref): L-BFGS at the thesis GA's 8,192-evaluation
/// budget (c fixed at 3) beats the GA's thesis configuration; with `strict`, the bias at the
/// home pose, the angle filter and k = 2, the best is feasible and below W = 0's fitness.
#[test]
fn beats_the_ga_on_a_fixture_and_strict_ends_executable() {
    use mocap_retarget::feasibility::FeasibilityParams;
    use mocap_retarget::fitness::FitnessParams;
    use mocap_retarget::mocap::FeatureOptions;

    let p = common::problem(
        "85_02.c3d",
        "full7",
        FitnessParams::default(),
        FeatureOptions::default(),
    );
    let genes = p.genes();
    let (mut eval, _) = backend::create(BackendKind::Cpu, &p).unwrap();
    let lbfgs = LbfgsConfig {
        grad_cost: Some(3.0),
        ..LbfgsConfig::default()
    };
    let best = |config: OptimizerConfig, eval: &mut dyn Backend, ranking, centre: Vec<f64>| {
        let mut d = Driver::new(config, RunPlan::default(), genes, ranking).unwrap();
        d.centre = centre;
        d.run_one(0, eval, &mut Silent).unwrap()
    };
    let ga = best(
        OptimizerConfig::Ga(GaConfig::default()),
        eval.as_mut(),
        Ranking::Fitness,
        vec![],
    );
    let lb = best(
        OptimizerConfig::Lbfgs(lbfgs.clone()),
        eval.as_mut(),
        Ranking::Fitness,
        vec![],
    );
    assert!(
        lb.best_fitness < ga.best_fitness,
        "lbfgs {} vs ga {}",
        lb.best_fitness,
        ga.best_fitness
    );

    let opts = FeatureOptions {
        bias: true,
        angle_filter: Some(0.1),
        ..FeatureOptions::default()
    };
    let p = common::problem("85_02.c3d", "full7", FitnessParams::default(), opts)
        .with_feasibility(FeasibilityParams {
            time_scale: 2.0,
            ..FeasibilityParams::default()
        })
        .unwrap();
    let centre = mocap_retarget::run::start_centre(&p);
    let home = p.evaluate(&centre);
    let (mut eval, _) = backend::create(BackendKind::Cpu, &p).unwrap();
    let plan = RunPlan::default();
    let mut d = Driver::new(
        OptimizerConfig::Lbfgs(lbfgs),
        plan,
        p.genes(),
        Ranking::Strict,
    )
    .unwrap();
    d.centre = centre;
    let r = d.run_one(0, eval.as_mut(), &mut Silent).unwrap();
    let ev = p.evaluate(&r.best);
    assert!(ev.feasibility.feasible, "{:?}", ev.feasibility);
    if home.feasibility.feasible {
        assert!(
            ev.fitness < home.fitness,
            "{} vs {}",
            ev.fitness,
            home.fitness
        );
    }
}
