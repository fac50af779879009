//! `bench`: one population evaluated on each backend, f alone, f with the §10 G, and the
//! exact gradient (§13), on a real motion or a synthetic one, for one or several robots.
//! Every figure is measured in the same run (ratios between backends and robots, not absolute
//! times, are what carry between machines).

use std::path::PathBuf;
use std::time::Instant;

use crate::backend::{create, BackendKind, Gradients};
use crate::choice::Choice;
use crate::error::{Error, Result};
use crate::fitness::{FitnessKind, FitnessParams, Problem, VelocityMode};
use crate::io::{check_memory, check_range};
use crate::mocap::{self, FeatureOptions, LoadOptions, MarkerSet, Prepared};
use crate::optim;
use crate::results::{BenchReport, BenchRobot, BenchRow};
use crate::robot::Robot;

/// The largest synthetic motion `bench` makes.
pub const MAX_FRAMES: usize = 10_000_000;

/// What to time.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub backends: Vec<BackendKind>,
    /// Presets or files.
    pub robots: Vec<String>,
    pub pop: usize,
    /// Frames of the synthetic motion (ignored with `motion`).
    pub frames: usize,
    pub motion: Option<PathBuf>,
    pub markers: String,
    pub fitness: FitnessKind,
    pub velocity: VelocityMode,
    /// Timed repetitions per backend, after one warm-up.
    pub reps: usize,
    /// cpu-ref is timed on a subset of the population beyond this many individual-frames.
    pub ref_budget: usize,
}

/// Times every backend on every robot.
pub fn bench(o: &BenchOptions) -> Result<BenchReport> {
    // Sizes before anything is allocated.
    check_range("pop", o.pop, 1, optim::MAX_POP)?;
    check_range("reps", o.reps, 1, 10_000)?;
    if o.motion.is_none() {
        check_range("frames", o.frames, 8, MAX_FRAMES)?;
    }
    let empty = |name: &str, eg: &str| Error::param(name, "", format!("is empty (e.g. {eg})"));
    if o.robots.is_empty() {
        return Err(empty("robots", "ur5,panda"));
    }
    if o.backends.is_empty() {
        return Err(empty("backends", "cpu-ref,cpu,gpu"));
    }
    let set = MarkerSet::load(&o.markers)?;
    let (prepared, source) = match &o.motion {
        Some(path) => (
            Prepared::load(path, &LoadOptions::default())?,
            path.display().to_string(),
        ),
        None => {
            let mut motion = mocap::synth::synthesize(o.frames, 41, 120.0, 0);
            let gaps = mocap::gaps::fill_gaps(&mut motion);
            (
                Prepared { motion, gaps },
                format!("synthetic ({} frames)", o.frames),
            )
        }
    };
    let mut robots = Vec::new();
    for spec in &o.robots {
        let robot = Robot::load(spec)?;
        let set = set.clone().paired_for(robot.dof());
        let features = prepared.features(&set, &FeatureOptions::default(), robot.reach())?;
        let params = FitnessParams {
            kind: o.fitness,
            velocity: o.velocity,
            ..Default::default()
        };
        let problem = Problem::new(robot, features, params)?;
        robots.push(BenchRobot {
            robot: spec.clone(),
            results: bench_problem(o, &problem)?,
        });
    }
    Ok(BenchReport {
        motion: source,
        robots,
    })
}

/// The median of `reps` timings of `f`, each scaled by `scale`.
fn median(reps: usize, scale: f64, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t0 = Instant::now();
        f()?;
        times.push(t0.elapsed().as_secs_f64() * scale);
    }
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

/// One robot's rows.
fn bench_problem(o: &BenchOptions, problem: &Problem) -> Result<Vec<BenchRow>> {
    let (pop, frames, genes) = (o.pop, problem.frames(), problem.genes());
    check_memory(
        &format!("bench --pop {pop} on {genes} genes"),
        pop as u128 * genes as u128 * 8,
    )?;
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
    let mut genomes = vec![0.0; pop * genes];
    for g in genomes.chunks_mut(genes) {
        optim::ops::uniform_genome(g, -2.0, 2.0, &mut rng);
    }
    let mut rows: Vec<BenchRow> = Vec::new();
    for &kind in &o.backends {
        let (mut eval, chosen) = create(kind, problem)?;
        // cpu-ref is slow: time it on a subset of the population and scale.
        let (sub, reps) = if chosen == BackendKind::CpuRef {
            ((o.ref_budget / frames).clamp(1, pop), o.reps.min(3))
        } else {
            (pop, o.reps)
        };
        let g = &genomes[..sub * genes];
        let scale = pop as f64 / sub as f64;
        let mut out = vec![0.0; sub];
        eval.evaluate(g, &mut out)?;
        let median_s = median(reps, scale, || eval.evaluate(g, &mut out))?;
        // §10 G of the same genomes (the extra cost of f and G over f alone, as a constrained
        // ranking asks for them), and §13's c: one gradient (f, ∇f) and one with G (f, G, ∇f,
        // ∇G) per genome over one evaluation, on a subset (gradients are slower).
        let mut gv = vec![0.0; sub];
        eval.evaluate_with_violations(g, &mut out, &mut gv)?;
        let with_g = median(reps, scale, || {
            eval.evaluate_with_violations(g, &mut out, &mut gv)
        })?;
        let g_cost = with_g / median_s - 1.0;
        let per_eval = median_s / pop as f64;
        let dsub = sub.min(32);
        let mut grads = Gradients::new(dsub, genes);
        let mut grad_cost = [0.0; 2];
        // Warm-up: a backend may build its gradient kernel on the first call.
        eval.gradients(&g[..genes], true, &mut Gradients::new(1, genes))?;
        for (c, with_g) in grad_cost.iter_mut().zip([false, true]) {
            let t0 = Instant::now();
            eval.gradients(&g[..dsub * genes], with_g, &mut grads)?;
            *c = t0.elapsed().as_secs_f64() / dsub as f64 / per_eval;
        }
        rows.push(BenchRow {
            backend: chosen.name().into(),
            robot: problem.robot.name.clone(),
            dof: problem.dof(),
            adapter: eval.describe(),
            pop,
            frames,
            markers: problem.markers(),
            fitness: problem.params.kind.name().into(),
            velocity: problem.params.velocity,
            median_s,
            individual_frames_per_s: (pop * frames) as f64 / median_s,
            timed_individuals: sub,
            feasibility_cost: g_cost,
            throughput_feasibility_on_vs_off: 1.0 / (1.0 + g_cost),
            grad_cost: grad_cost[0],
            grad_cost_with_g: grad_cost[1],
            speedup_vs_cpu_ref: None,
            speedup_vs_cpu: None,
        });
    }
    let base = |b: &str| rows.iter().find(|r| r.backend == b).map(|r| r.median_s);
    let (r, c) = (base("cpu-ref"), base("cpu"));
    for row in &mut rows {
        row.speedup_vs_cpu_ref = r.map(|r| r / row.median_s);
        row.speedup_vs_cpu = c.map(|c| c / row.median_s);
    }
    Ok(rows)
}
