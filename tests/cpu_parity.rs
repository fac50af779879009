//! Contract: the `cpu` backend (f32, SIMD, threads) returns the same fitness as `cpu-ref`
//! (f64, the definition) within 1e-4 relative, for every fitness function and velocity
//! variant, on real fixture motions, and ranks the population the same way at the top.

mod common;

use common::{problem, random_genomes, Tolerance};
use mocap_retarget::backend::{cpu::Cpu, cpu_ref::CpuRef, Evaluator};
use mocap_retarget::fitness::{FitnessKind, FitnessParams, VelocityMode};
use mocap_retarget::mocap::{AngleMode, FeatureOptions};

fn check(file: &str, set: &str, kind: FitnessKind, velocity: VelocityMode, angles: AngleMode) {
    let params = FitnessParams {
        kind,
        velocity,
        ..Default::default()
    };
    let opts = FeatureOptions {
        angles,
        ..Default::default()
    };
    let pr = problem(file, set, params, opts);
    let p = 24;
    let genomes = random_genomes(p, pr.genes(), 7, -2.0, 2.0);
    let mut want = vec![0.0; p];
    let mut got = vec![0.0; p];
    CpuRef::new(pr.clone())
        .evaluate(&genomes, &mut want)
        .unwrap();
    Cpu::new(&pr).unwrap().evaluate(&genomes, &mut got).unwrap();
    let what = format!("{file} {set} {kind:?} {velocity:?} {angles:?}");
    common::assert_close(&got, &want, Tolerance::rel(1e-4), &what);
    let best = |v: &[f64]| (0..v.len()).min_by(|&a, &b| v[a].total_cmp(&v[b])).unwrap();
    assert_eq!(best(&got), best(&want), "{what}: best individual differs");
}

#[test]
fn cpu_matches_reference_full_body() {
    for kind in [FitnessKind::Ejdm, FitnessKind::EjdmJl, FitnessKind::Bcdm] {
        for velocity in [VelocityMode::Weighted, VelocityMode::Kinematic] {
            check(
                "HDM_mm_01-02_03_120.c3d",
                "full28",
                kind,
                velocity,
                AngleMode::Z,
            );
        }
    }
    check(
        "85_02.c3d",
        "full7",
        FitnessKind::Ejdm,
        VelocityMode::Weighted,
        AngleMode::Xyz,
    );
    check(
        "85_02.c3d",
        "full20",
        FitnessKind::EjdmJl,
        VelocityMode::Kinematic,
        AngleMode::Z,
    );
}

#[test]
fn cpu_matches_reference_right_arm() {
    for set in ["arm2", "arm3", "arm4", "arm6", "arm8"] {
        for kind in [
            FitnessKind::Bcdm,
            FitnessKind::Euclidean,
            FitnessKind::BcdmEuclidean,
        ] {
            check(
                "HDM_mm_01-02_03_120.c3d",
                set,
                kind,
                VelocityMode::Weighted,
                AngleMode::Z,
            );
        }
    }
    check(
        "85_02.c3d",
        "arm8",
        FitnessKind::Euclidean,
        VelocityMode::Weighted,
        AngleMode::Xyz,
    );
}
