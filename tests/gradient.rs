//! Contract: the exact gradient of §13 (`Problem::gradient`, f64) returns the reference f and G
//! (within 1e-12 relative) and gradients that agree with central finite differences of
//! `Problem::fitness` and of the §10 G within 1e-5 relative in the 2-norm, on real fixtures:
//! every fitness, both velocity variants, z and xyz angles, the bias, both JL modes, every
//! §10 kind alone and together at time scales 1 and 2 with and without the floor, and a 7-DOF
//! arm. Every backend's gradient agrees with `cpu-ref` within 1e-3 relative in norm.

mod common;

use common::{central, first_frames, norm, rel_diff};
use mocap_retarget::backend::{self, BackendKind};
use mocap_retarget::feasibility::{Constraints, FeasibilityParams};
use mocap_retarget::fitness::{FitnessKind, FitnessParams, JlMode, Problem, VelocityMode};
use mocap_retarget::mocap::features::AngleMode;
use mocap_retarget::mocap::FeatureOptions;
use mocap_retarget::robot::Joint;

fn assert_gradient(exact: &[f64], fd: &[f64], what: &str) {
    let rel = rel_diff(exact, fd);
    assert!(
        rel <= 1e-5,
        "{what}: |exact − fd| / |fd| = {rel:e} (|fd| {:e}, |exact| {:e})",
        norm(fd),
        norm(exact)
    );
}

/// Checks f, G against the reference and both gradients against finite differences; returns
/// whether ∇G was compared (it is only where G > 0), so callers can require that it was.
fn check(p: &Problem, w: &[f64], what: &str) -> bool {
    let grad = p.gradient(w, true);
    let f = p.fitness(w);
    let g = p.feasibility_of(w).g;
    assert!(
        (grad.f - f).abs() <= 1e-12 * f.abs(),
        "{what}: f {} vs {f}",
        grad.f
    );
    assert!(
        (grad.g - g).abs() <= 1e-12 * g.abs().max(1e-300),
        "{what}: G {} vs {g}",
        grad.g
    );
    assert_gradient(&grad.df, &central(w, 1e-6, |x| p.fitness(x)), what);
    if g > 0.0 {
        let fd = central(w, 1e-7, |x| p.feasibility_of(x).g);
        assert_gradient(&grad.dg, &fd, &format!("{what} ∇G"));
    }
    g > 0.0
}

fn problem(set: &str, params: FitnessParams, opts: FeatureOptions, frames: usize) -> Problem {
    first_frames(common::problem("85_02.c3d", set, params, opts), frames)
}

#[test]
fn every_fitness_and_velocity_variant_matches_finite_differences() {
    let kinds = [
        (FitnessKind::Ejdm, "full20"),
        (FitnessKind::EjdmJl, "full20"),
        (FitnessKind::Bcdm, "full7"),
        (FitnessKind::Euclidean, "arm4"),
        (FitnessKind::BcdmEuclidean, "arm4"),
    ];
    let mut compared = 0;
    for (kind, set) in kinds {
        for velocity in [VelocityMode::Weighted, VelocityMode::Kinematic] {
            let params = FitnessParams {
                kind,
                velocity,
                ..FitnessParams::default()
            };
            let p = problem(set, params, FeatureOptions::default(), 120);
            let w = common::random_genomes(1, p.genes(), 3, -0.8, 0.8);
            compared += usize::from(check(&p, &w, &format!("{kind:?} {velocity:?} {set}")));
        }
    }
    // Random weights violate the limits: ∇G was checked, not skipped, in every case.
    assert_eq!(compared, kinds.len() * 2, "∇G compared in {compared} cases");
}

#[test]
fn limits_angles_xyz_and_the_bias_match_finite_differences() {
    for mode in [JlMode::Scale, JlMode::Clamp] {
        let params = FitnessParams {
            kind: FitnessKind::EjdmJl,
            jl_mode: mode,
            velocity: VelocityMode::Kinematic,
            ..FitnessParams::default()
        };
        let p = problem("full7", params, FeatureOptions::default(), 150);
        // Large weights: many frames beyond the JL range, where the slope is γ or 0.
        let w = common::random_genomes(1, p.genes(), 5, -2.0, 2.0);
        let grad = p.gradient(&w, false);
        assert!(grad.dg.iter().all(|&x| x == 0.0));
        assert!(check(&p, &w, &format!("ejdm-jl {mode:?}")), "G > 0");
    }
    let opts = FeatureOptions {
        angles: AngleMode::Xyz,
        bias: true,
        ..FeatureOptions::default()
    };
    let p = problem("arm4", FitnessParams::default(), opts, 120);
    assert_eq!(p.genes(), 6 * (3 * 4 + 1));
    let w = common::random_genomes(1, p.genes(), 9, -0.5, 0.5);
    assert!(check(&p, &w, "xyz angles + bias"), "G > 0");
}

#[test]
fn every_feasibility_kind_matches_finite_differences() {
    let opts = FeatureOptions {
        bias: true,
        angle_filter: Some(0.1),
        ..FeatureOptions::default()
    };
    let base = problem("full7", FitnessParams::default(), opts, 200);
    let mut checked = 0;
    for kinds in ["pos", "vel", "acc", "floor", "coll", "all"] {
        for k in [1.0, 2.0] {
            for floor in [Some(0.0), Some(0.3), None] {
                if floor != Some(0.0) && !matches!(kinds, "floor" | "all") {
                    continue;
                }
                let f = FeasibilityParams {
                    constraints: Constraints::parse(kinds).unwrap(),
                    time_scale: k,
                    floor,
                };
                let p = base.clone().with_feasibility(f).unwrap();
                let w = common::random_genomes(1, p.genes(), 21, -4.0, 4.0);
                let what = format!("{kinds} k {k} floor {floor:?}");
                check(&p, &w, &what);
                if floor.is_some() || kinds != "floor" {
                    assert!(p.feasibility_of(&w).g > 0.0, "{what}: nothing violated");
                }
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 2 * (4 + 2 * 3));
}

/// Contract: `cpu`'s and `gpu`'s own ∇G kernels equal `cpu-ref`'s for every §10 kind alone and
/// together (`gpu` under EJDM-JL: the f64 definition),
/// at k = 1 and 2, with and without the floor, under EJDM and EJDM-JL (the limit's slope),
/// on genomes that violate each kind (G within 1e-4 relative, ∇G within 1e-3 in norm where G is
/// smooth).
#[test]
fn the_violation_gradient_kernels_match_the_reference_for_every_kind() {
    let opts = FeatureOptions {
        bias: true,
        angle_filter: Some(0.1),
        ..FeatureOptions::default()
    };
    let mut checked = 0;
    for kind in [FitnessKind::Ejdm, FitnessKind::EjdmJl] {
        let params = FitnessParams {
            kind,
            ..FitnessParams::default()
        };
        let base = problem("full7", params, opts, 300);
        for kinds in ["pos", "vel", "acc", "floor", "coll", "all"] {
            for k in [1.0, 2.0] {
                for floor in [Some(0.0), Some(0.3), None] {
                    if floor != Some(0.0) && !matches!(kinds, "floor" | "all") {
                        continue;
                    }
                    let f = FeasibilityParams {
                        constraints: Constraints::parse(kinds).unwrap(),
                        time_scale: k,
                        floor,
                    };
                    let p = base.clone().with_feasibility(f).unwrap();
                    let count = 8;
                    let genomes = common::random_genomes(count, p.genes(), 21, -4.0, 4.0);
                    let what = format!("{kind:?} {kinds} k {k} floor {floor:?}");
                    let mut want = backend::Gradients::new(count, p.genes());
                    backend::create(BackendKind::CpuRef, &p)
                        .unwrap()
                        .0
                        .gradients(&genomes, true, &mut want)
                        .unwrap();
                    let l = p.genes();
                    // Only where G is smooth: a capsule pair whose closest points switch
                    // features (or lie on parallel legs) in some frame is a kink, where f32 and
                    // f64 may take different one-sided values (§13); there the reference itself
                    // disagrees with central differences.
                    let smooth: Vec<bool> = (0..count)
                        .map(|i| {
                            if want.g[i] == 0.0 {
                                return true;
                            }
                            let w = &genomes[i * l..(i + 1) * l];
                            let fd = central(w, 1e-7, |x| p.feasibility_of(x).g);
                            let b = &want.dg[i * l..(i + 1) * l];
                            let e: Vec<f64> = b.iter().zip(&fd).map(|(x, y)| x - y).collect();
                            norm(&e) <= 1e-4 * norm(&fd)
                        })
                        .collect();
                    if floor.is_some() || kinds != "floor" {
                        let compared = (0..count).filter(|&i| smooth[i] && want.g[i] > 0.0);
                        assert!(compared.count() > 0, "{what}: no smooth violated genome");
                    }
                    for backend in [BackendKind::Cpu, BackendKind::Gpu] {
                        let mut got = backend::Gradients::new(count, p.genes());
                        backend::create(backend, &p)
                            .unwrap()
                            .0
                            .gradients(&genomes, true, &mut got)
                            .unwrap();
                        let what = format!("{what} {backend:?}");
                        let tol = common::Tolerance {
                            rel: 1e-4,
                            abs: 1e-6,
                        };
                        common::assert_close(&got.g, &want.g, tol, &format!("{what} G"));
                        for i in (0..count).filter(|&i| smooth[i]) {
                            let (a, b) =
                                (&got.dg[i * l..(i + 1) * l], &want.dg[i * l..(i + 1) * l]);
                            let diff: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
                            let rel = norm(&diff) / norm(b).max(1e-12);
                            assert!(rel <= 1e-3, "{what}: ∇G of genome {i} off by {rel:e}");
                        }
                    }
                    checked += 1;
                }
            }
        }
    }
    assert_eq!(checked, 2 * 2 * (4 + 2 * 3));
}

#[test]
fn a_seven_dof_arm_matches_finite_differences() {
    let base = problem(
        "full20",
        FitnessParams {
            velocity: VelocityMode::Kinematic,
            ..FitnessParams::default()
        },
        FeatureOptions::default(),
        100,
    );
    let mut robot = base.robot.clone();
    robot.joints.push(Joint {
        name: "flange_joint".into(),
        d: 0.1,
        a: 0.05,
        alpha: 0.3,
        amax: Some(10.0),
        ..Default::default()
    });
    let p = Problem::new(robot, base.features.clone(), base.params).unwrap();
    assert_eq!(p.dof(), 7);
    let w = common::random_genomes(1, p.genes(), 13, -0.8, 0.8);
    assert!(check(&p, &w, "7-dof"), "G > 0");
}

/// W = 0 with the bias at the home pose is feasible on the UR5: no violation, so ∇G = 0.
#[test]
fn a_feasible_genome_has_a_zero_violation_gradient() {
    let opts = FeatureOptions {
        bias: true,
        ..FeatureOptions::default()
    };
    let p = problem("full20", FitnessParams::default(), opts, 100);
    let centre = mocap_retarget::run::start_centre(&p);
    let grad = p.gradient(&centre, true);
    assert_eq!(grad.g, 0.0);
    assert!(grad.dg.iter().all(|&x| x == 0.0));
    assert!(norm(&grad.df) > 0.0);
}

/// Contract: every backend's `gradients` agree with `cpu-ref` within 1e-3 relative in norm, f
/// within 1e-4 relative and G within 1e-4 relative + 1e-6 absolute, on genomes that all
/// violate (G > 0, ∇G ≠ 0), so that the ∇G compared is not 0 against 0.
#[test]
fn every_backend_returns_the_reference_gradient() {
    let xyz_bias = FeatureOptions {
        angles: AngleMode::Xyz,
        bias: true,
        ..FeatureOptions::default()
    };
    let with = |kind, velocity| FitnessParams {
        kind,
        velocity,
        ..FitnessParams::default()
    };
    let cases = [
        (
            "full20",
            FitnessParams::default(),
            FeatureOptions::default(),
        ),
        (
            "full20",
            with(FitnessKind::EjdmJl, VelocityMode::Weighted),
            FeatureOptions::default(),
        ),
        (
            "arm4",
            with(FitnessKind::BcdmEuclidean, VelocityMode::Weighted),
            xyz_bias,
        ),
        (
            "full7",
            with(FitnessKind::Ejdm, VelocityMode::Kinematic),
            FeatureOptions::default(),
        ),
        (
            "arm4",
            with(FitnessKind::EjdmJl, VelocityMode::Kinematic),
            xyz_bias,
        ),
    ];
    for (set, params, opts) in cases {
        let p = problem(set, params, opts, 300)
            .with_feasibility(FeasibilityParams::default())
            .unwrap();
        let what = format!("{set} {:?} {:?}", params.kind, params.velocity);
        let count = 5;
        let genomes = common::random_genomes(count, p.genes(), 17, -0.5, 0.5);
        let mut want = backend::Gradients::new(count, p.genes());
        backend::create(BackendKind::CpuRef, &p)
            .unwrap()
            .0
            .gradients(&genomes, true, &mut want)
            .unwrap();
        // Every genome violates something, so ∇G is a gradient to compare, not 0 against 0.
        let l = p.genes();
        for i in 0..count {
            let dg = norm(&want.dg[i * l..(i + 1) * l]);
            assert!(
                want.g[i] > 0.0 && dg > 0.0,
                "{what}: genome {i} has G = {} and |∇G| = {dg}: nothing to compare",
                want.g[i]
            );
        }
        for kind in [BackendKind::Cpu, BackendKind::Gpu] {
            let (mut eval, _) = backend::create(kind, &p).unwrap();
            let mut got = backend::Gradients::new(count, p.genes());
            eval.gradients(&genomes, true, &mut got).unwrap();
            let tol = common::Tolerance {
                rel: 1e-4,
                abs: 1e-6,
            };
            common::assert_close(&got.f, &want.f, tol, &format!("{what} {kind:?} f"));
            common::assert_close(&got.g, &want.g, tol, &format!("{what} {kind:?} G"));
            for i in 0..count {
                for (a, b, name) in [(&got.df, &want.df, "∇f"), (&got.dg, &want.dg, "∇G")] {
                    let (a, b) = (&a[i * l..(i + 1) * l], &b[i * l..(i + 1) * l]);
                    let diff: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
                    let rel = norm(&diff) / norm(b).max(1e-12);
                    assert!(rel <= 1e-3, "{what} {kind:?} {name} of genome {i}: {rel:e}");
                }
            }
        }
    }
}

/// The UR5's upper arm and forearm lie in a vertical plane through the base axis, so when the
/// forearm crosses that axis the capsule legs intersect (closest distance 0 to rounding) and
/// stay so as the arm moves: a zero norm contributes 0 to ∇G (§13), and the reference equals
/// central differences there (here in frames 287 and 296 of genome 11; before the rule the
/// rounding-noise normal put ∇G off by 51 %).
#[test]
fn intersecting_capsule_legs_contribute_no_normal() {
    let opts = FeatureOptions {
        bias: true,
        angle_filter: Some(0.1),
        ..FeatureOptions::default()
    };
    let f = FeasibilityParams {
        constraints: Constraints::parse("coll").unwrap(),
        time_scale: 1.0,
        floor: Some(0.0),
    };
    let p = problem("full7", FitnessParams::default(), opts, 300)
        .with_feasibility(f)
        .unwrap();
    let l = p.genes();
    let genomes = common::random_genomes(24, l, 21, -4.0, 4.0);
    let w = &genomes[11 * l..12 * l];
    assert!(p.feasibility_of(w).g > 0.0);
    assert!(check(&p, w, "intersecting legs"), "G > 0");
}
