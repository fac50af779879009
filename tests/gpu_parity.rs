//! Contract: the `gpu` backend (WGSL through wgpu, f32 per-frame sums reduced pairwise per
//! block of frames) returns the same fitness as `cpu-ref` (f64, the definition) within 1e-4
//! relative and ranks the same individual best, for every fitness function, both velocity
//! variants, both angle modes and every marker preset, on real fixture motions at full
//! length, on a motion longer than 10,000 frames, on a 7-joint robot, and when the work is
//! split into several motion segments, population batches and dispatches. Non-finite
//! fitness comes back as +∞. It runs on whatever adapter wgpu finds (Mesa lavapipe in CI)
//! and FAILS, rather than skips, when there is none.
//!
//! The checks every backend has are tests/common/suite.rs, instantiated here by
//! `backend_suite!(gpu, …)` on the shared device (also G and the §13 gradients against
//! `cpu-ref`; a failure reads `gpu::CHECK`); this file adds what only the GPU has: segments,
//! batches and dispatches, workgroup sizes, buffer reuse, the motion uploads and threads
//! sharing a device.

mod common;

use std::sync::OnceLock;

use common::suite::{self, angles, backend_suite, params, CMU};
use common::{problem, random_genomes, rel_diff, Tolerance};
use mocap_retarget::backend::cpu_ref::CpuRef;
use mocap_retarget::backend::gpu::{Gpu, GpuDevice, GpuOptions};
use mocap_retarget::backend::{
    Backend, ConstrainedEvaluator, Evaluator, GradientEvaluator, Gradients,
};
use mocap_retarget::fitness::{FitnessKind, FitnessParams, JlMode, Problem, VelocityMode};
use mocap_retarget::mocap::{AngleMode, Features};
use mocap_retarget::robot::Robot;

/// One device for the whole test binary (opening one on lavapipe is not free).
fn device() -> GpuDevice {
    static DEVICE: OnceLock<GpuDevice> = OnceLock::new();
    DEVICE
        .get_or_init(|| {
            GpuDevice::best().unwrap_or_else(|e| {
                panic!("no wgpu adapter: this test needs one (CI installs lavapipe): {e}")
            })
        })
        .clone()
}

/// Evaluates `p` random genomes on a GPU evaluator with `options` and on `cpu-ref` and compares
/// them (common::suite::compare); returns the evaluator for what only the GPU has.
fn compare(pr: &Problem, p: usize, options: GpuOptions, what: &str) -> Gpu {
    let mut gpu = Gpu::with_device(pr, device(), options).unwrap();
    suite::compare(&mut gpu, pr, p, what);
    gpu
}

fn new_gpu(problem: &Problem) -> Box<dyn Backend> {
    Box::new(Gpu::with_device(problem, device(), GpuOptions::default()).unwrap())
}

backend_suite!(gpu, new_gpu);

/// Tiny dispatch and binding limits force several motion segments (with their halos, under
/// the kinematic velocity), several population batches and several dispatches per dimension;
/// a population that is not a multiple of K pads the last group.
#[test]
fn gpu_matches_reference_when_split() {
    for velocity in [VelocityMode::Kinematic, VelocityMode::Weighted] {
        let pr = problem(
            CMU,
            "full7",
            params(FitnessKind::Ejdm, velocity),
            angles(AngleMode::Z),
        );
        let options = GpuOptions {
            workgroup_frames: 32,
            max_workgroups_per_dimension: Some(3),
            max_binding_bytes: Some(16 * 1024),
            ..Default::default()
        };
        let (p, what) = (101, format!("split {velocity:?}"));
        let gpu = compare(&pr, p, options, &what);
        assert!(gpu.segments() > 1, "{what}: expected several segments");
        assert!(
            gpu.batch_individuals() < p,
            "{what}: expected several batches"
        );
    }
}

/// A motion shorter than a workgroup gets a workgroup no wider than it (frames past the end
/// would compute on padding), and the same f: 20 frames of the CMU walk, 32-frame workgroups.
#[test]
fn gpu_short_motion_gets_a_narrow_workgroup() {
    let base = problem(
        CMU,
        "arm4",
        params(FitnessKind::Ejdm, VelocityMode::Weighted),
        angles(AngleMode::Z),
    );
    let f = &base.features;
    let (n, cols, t) = (f.markers(), f.angle_columns(), 20);
    let features = Features {
        frames: t,
        q: f.q[..t * n].to_vec(),
        qd: f.qd[..t * n].to_vec(),
        theta: f.theta[..t * cols].to_vec(),
        ..f.clone()
    };
    let pr = Problem::new(base.robot.clone(), features, base.params).unwrap();
    let gpu = compare(&pr, 9, GpuOptions::default(), "20 frames");
    assert_eq!(gpu.kernel_config().workgroup_frames, 32);
}

/// The four kernels (f, G, ∇f, ∇G) read two kinds of motion data, each uploaded once.
#[test]
fn gpu_kernels_share_the_motion() {
    let pr = problem(
        CMU,
        "arm4",
        params(FitnessKind::Ejdm, VelocityMode::Weighted),
        angles(AngleMode::Z),
    );
    let genomes = random_genomes(3, pr.genes(), 5, -1.0, 1.0);
    let mut gpu = Gpu::with_device(&pr, device(), GpuOptions::default()).unwrap();
    let (mut f, mut g) = (vec![0.0; 3], vec![0.0; 3]);
    gpu.evaluate(&genomes, &mut f).unwrap();
    assert_eq!(gpu.motion_uploads(), 1, "θ, q, q̇");
    gpu.evaluate_with_violations(&genomes, &mut f, &mut g)
        .unwrap();
    let mut grads = Gradients::new(3, pr.genes());
    gpu.gradients(&genomes, true, &mut grads).unwrap();
    assert_eq!(gpu.motion_uploads(), 2, "and θ, θ', θ'' for G and ∇G");
}

/// One evaluator, populations that grow and shrink (buffers grow, are reused), K = 1 and a
/// non-default workgroup size.
#[test]
fn gpu_reuses_buffers_across_population_sizes() {
    let pr = problem(
        CMU,
        "arm4",
        params(FitnessKind::Ejdm, VelocityMode::Weighted),
        angles(AngleMode::Z),
    );
    for options in [
        GpuOptions::default(),
        GpuOptions {
            individuals_per_invocation: 1,
            workgroup_frames: 128,
            ..Default::default()
        },
    ] {
        let mut gpu = Gpu::with_device(&pr, device(), options).unwrap();
        let mut reference = CpuRef::new(pr.clone());
        for (seed, p) in [(1, 5), (2, 41), (3, 1), (4, 41)] {
            let genomes = random_genomes(p, pr.genes(), seed, -2.0, 2.0);
            let (mut want, mut got) = (vec![0.0; p], vec![0.0; p]);
            reference.evaluate(&genomes, &mut want).unwrap();
            gpu.evaluate(&genomes, &mut got).unwrap();
            common::assert_close(
                &got,
                &want,
                Tolerance::rel(1e-4),
                &format!("{options:?} P={p}"),
            );
        }
    }
}

/// Contract (§13): the gradient kernel's f and ∇f equal `cpu-ref`'s f64 gradient within 1e-4
/// relative (f) and 1e-3 relative in the 2-norm (∇f) per genome, on full-length fixture
/// motions: z and xyz angles, both velocity variants, EJDM-JL in both modes, the E term, a
/// 7-joint robot, and split into several motion segments, population batches and dispatches.
#[test]
fn gpu_gradient_matches_reference() {
    let clamp = FitnessParams {
        jl_mode: JlMode::Clamp,
        ..params(FitnessKind::EjdmJl, VelocityMode::Weighted)
    };
    let split = GpuOptions {
        workgroup_frames: 32,
        max_workgroups_per_dimension: Some(3),
        max_binding_bytes: Some(16 * 1024),
        ..Default::default()
    };
    let ur5 = || Robot::preset("ur5").unwrap();
    let cases = [
        (
            "full20",
            params(FitnessKind::Ejdm, VelocityMode::Weighted),
            AngleMode::Z,
            ur5(),
            GpuOptions::default(),
        ),
        (
            "full7",
            params(FitnessKind::EjdmJl, VelocityMode::Weighted),
            AngleMode::Xyz,
            common::seven_dof("ur5"),
            GpuOptions::default(),
        ),
        ("full28", clamp, AngleMode::Z, ur5(), GpuOptions::default()),
        (
            "arm8",
            params(FitnessKind::BcdmEuclidean, VelocityMode::Weighted),
            AngleMode::Xyz,
            ur5(),
            GpuOptions::default(),
        ),
        (
            "full7",
            params(FitnessKind::Ejdm, VelocityMode::Weighted),
            AngleMode::Z,
            ur5(),
            split,
        ),
        // Kinematic V: ṗ couples frames t − 2 … t + 2, also across segment ends.
        (
            "full7",
            params(FitnessKind::Ejdm, VelocityMode::Kinematic),
            AngleMode::Z,
            ur5(),
            split,
        ),
        (
            "arm4",
            params(FitnessKind::EjdmJl, VelocityMode::Kinematic),
            AngleMode::Xyz,
            common::seven_dof("ur5"),
            GpuOptions::default(),
        ),
    ];
    for (set, fp, mode, robot, options) in cases {
        let base = problem(CMU, set, fp, angles(mode));
        let pr = Problem::new(robot, base.features, fp).unwrap();
        let what = format!("{set} {:?} {mode:?} {} dof", fp.kind, pr.dof());
        let (count, l) = (23, pr.genes());
        let genomes = random_genomes(count, l, 11, -0.5, 0.5);
        let mut want = Gradients::new(count, l);
        CpuRef::new(pr.clone())
            .gradients(&genomes, false, &mut want)
            .unwrap();
        let mut gpu = Gpu::with_device(&pr, device(), options).unwrap();
        let mut got = Gradients::new(count, l);
        gpu.gradients(&genomes, false, &mut got).unwrap();
        common::assert_close(&got.f, &want.f, Tolerance::rel(1e-4), &what);
        for i in 0..count {
            let at = i * l..(i + 1) * l;
            let rel = rel_diff(&got.df[at.clone()], &want.df[at]);
            assert!(rel <= 1e-3, "{what}: ∇f of genome {i} off by {rel:e}");
        }
    }
}

/// The violations' gradient kernel (§13) gives the same G and ∇G when the motion is split into
/// segments, the population into batches and the dispatch into pieces as in one piece (the
/// same f32 per-frame work, summed in another order), with every §10 kind counting.
#[test]
fn gpu_violation_gradient_is_the_same_when_split() {
    use mocap_retarget::feasibility::{Constraints, FeasibilityParams};
    let base = problem(
        CMU,
        "full7",
        params(FitnessKind::Ejdm, VelocityMode::Weighted),
        angles(AngleMode::Z),
    );
    let pr = base
        .with_feasibility(FeasibilityParams {
            constraints: Constraints::parse("all").unwrap(),
            time_scale: 1.0,
            floor: Some(0.0),
        })
        .unwrap();
    let (count, l) = (9, pr.genes());
    let genomes = random_genomes(count, l, 5, -3.0, 3.0);
    let split = GpuOptions {
        workgroup_frames: 32,
        max_workgroups_per_dimension: Some(3),
        max_binding_bytes: Some(16 * 1024),
        ..Default::default()
    };
    let mut one = Gradients::new(count, l);
    Gpu::with_device(&pr, device(), GpuOptions::default())
        .unwrap()
        .gradients(&genomes, true, &mut one)
        .unwrap();
    let mut parts = Gradients::new(count, l);
    let mut gpu = Gpu::with_device(&pr, device(), split).unwrap();
    assert!(gpu.segments() > 1);
    gpu.gradients(&genomes, true, &mut parts).unwrap();
    assert!(one.g.iter().all(|&g| g > 0.0), "{:?}", one.g);
    common::assert_close(&parts.g, &one.g, Tolerance::rel(1e-5), "G");
    for i in 0..count {
        let at = i * l..(i + 1) * l;
        let rel = rel_diff(&parts.dg[at.clone()], &one.dg[at]);
        assert!(rel <= 1e-4, "∇G of genome {i} off by {rel:e}");
    }
}

/// Threads that share one device (the tests here, an experiment's jobs, Python threads) each
/// wait for their own submissions, but the map callback of one thread's results may run in
/// another thread's poll. Every evaluation must still read its own results back, equal to
/// the reference (CI once failed with "receiving on an empty channel").
#[test]
fn gpu_threads_sharing_a_device_each_read_their_results() {
    let pr = problem(
        CMU,
        "arm4",
        params(FitnessKind::Ejdm, VelocityMode::Weighted),
        angles(AngleMode::Z),
    );
    let genomes = random_genomes(8, pr.genes(), 11, -1.0, 1.0);
    let mut want = vec![0.0; 8];
    CpuRef::new(pr.clone())
        .evaluate(&genomes, &mut want)
        .unwrap();
    let dev = device();
    std::thread::scope(|s| {
        for t in 0..6 {
            let (pr, dev, genomes, want) = (&pr, dev.clone(), &genomes, &want);
            s.spawn(move || {
                let mut gpu = Gpu::with_device(pr, dev, GpuOptions::default()).unwrap();
                let (mut f, mut g) = (vec![0.0; 8], vec![0.0; 8]);
                for i in 0..150 {
                    let what = format!("thread {t}, evaluation {i}");
                    if i % 2 == 0 {
                        gpu.evaluate(genomes, &mut f)
                            .unwrap_or_else(|e| panic!("{what}: {e}"));
                    } else {
                        gpu.evaluate_with_violations(genomes, &mut f, &mut g)
                            .unwrap_or_else(|e| panic!("{what}: {e}"));
                    }
                    common::assert_close(&f, want, Tolerance::rel(1e-4), &what);
                }
            });
        }
    });
}
