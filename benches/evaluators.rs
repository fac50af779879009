//! Criterion benches of one population evaluation per backend (§8), EJDM full28 weighted, on a
//! synthetic motion. `MOCAP_BENCH_QUICK=1` shrinks the sizes for CI smoke runs; the GPU bench
//! is skipped when no adapter exists. For the figures docs/performance.md quotes, use the `bench`
//! subcommand, which prints medians, individual-frames/s and ratios in one run.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

use mocap_retarget::backend::{cpu::Cpu, cpu_ref::CpuRef, gpu, Evaluator};
use mocap_retarget::fitness::{FitnessParams, Problem};
use mocap_retarget::mocap::{gaps, synth, FeatureOptions, MarkerSet, Prepared};
use mocap_retarget::robot::Robot;

fn problem(frames: usize) -> Problem {
    let mut motion = synth::synthesize(frames, 41, 120.0, 0);
    let gaps = gaps::fill_gaps(&mut motion);
    let prepared = Prepared { motion, gaps };
    let robot = Robot::preset("ur5").unwrap();
    let set = MarkerSet::preset("full28").unwrap();
    let features = prepared
        .features(&set, &FeatureOptions::default(), robot.reach())
        .unwrap();
    Problem::new(robot, features, FitnessParams::default()).unwrap()
}

fn genomes(p: usize, genes: usize) -> Vec<f64> {
    let mut s = 1u64;
    (0..p * genes)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            -2.0 + 4.0 * ((s >> 11) as f64 / (1u64 << 53) as f64)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let quick = std::env::var_os("MOCAP_BENCH_QUICK").is_some();
    let (pop, frames) = if quick { (32, 600) } else { (300, 3990) };
    let pr = problem(frames);
    let g = genomes(pop, pr.genes());
    let mut out = vec![0.0; pop];
    let mut group = c.benchmark_group("evaluate_population");
    group.sample_size(10);
    group.throughput(Throughput::Elements((pop * frames) as u64));
    let mut backends: Vec<(&str, Box<dyn Evaluator>)> = vec![
        ("cpu", Box::new(Cpu::new(&pr).unwrap())),
        ("cpu-ref", Box::new(CpuRef::new(pr.clone()))),
    ];
    if !gpu::list_adapters().is_empty() {
        backends.push(("gpu", Box::new(gpu::Gpu::new(&pr).unwrap())));
    }
    for (name, eval) in backends.iter_mut() {
        group.bench_with_input(
            BenchmarkId::new(*name, format!("P{pop}xT{frames}")),
            &(),
            |b, _| b.iter(|| eval.evaluate(&g, &mut out).unwrap()),
        );
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
