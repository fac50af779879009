//! Contract: a GA run on the `gpu` backend matches the same run on `cpu` in distribution: the
//! same seed gives the same initial population, so generation 0's statistics agree within the
//! parity tolerance (later generations may diverge once an f32 rounding difference changes a
//! tournament).

mod common;

use common::problem;
use mocap_retarget::backend::{cpu::Cpu, gpu::Gpu};
use mocap_retarget::fitness::{FitnessKind, FitnessParams};
use mocap_retarget::mocap::FeatureOptions;
use mocap_retarget::optim::{Driver, GaConfig, OptimizerConfig, Ranking, RunPlan, Silent};

#[test]
fn gpu_generation_zero_matches_cpu() {
    let params = FitnessParams {
        kind: FitnessKind::Ejdm,
        ..Default::default()
    };
    let pr = problem(
        "HDM_mm_01-02_03_120.c3d",
        "full28",
        params,
        FeatureOptions::default(),
    );
    let cfg = GaConfig {
        pop: 64,
        gens: 2,
        ..Default::default()
    };
    let mut gpu = Gpu::new(&pr).expect("a wgpu adapter (lavapipe in CI)");
    let mut cpu = Cpu::new(&pr).unwrap();
    let plan = RunPlan { runs: 1, seed: 11 };
    let driver = Driver::new(OptimizerConfig::Ga(cfg), plan, pr.genes(), Ranking::Fitness).unwrap();
    let a = driver.run_one(0, &mut gpu, &mut Silent).unwrap();
    let b = driver.run_one(0, &mut cpu, &mut Silent).unwrap();
    let (g, c) = (&a.logbook[0], &b.logbook[0]);
    for (x, y, what) in [
        (g.min, c.min, "min"),
        (g.max, c.max, "max"),
        (g.avg, c.avg, "avg"),
        (g.std, c.std, "std"),
    ] {
        assert!(
            (x - y).abs() <= 1e-4 * y.abs(),
            "generation 0 {what}: gpu {x} cpu {y}"
        );
    }
    assert_eq!(a.logbook.len(), 3);
    assert!(a.best_fitness <= g.min);
}
