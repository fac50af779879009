//! Contract: the exact gradient of §13 (`Problem::gradient`, f64) returns the reference f and G
//! (within 1e-12 relative) and gradients that agree with central finite differences of
//! `Problem::fitness` and of the §10 G within 1e-5 relative in the 2-norm, on real fixtures:
//! every fitness, both velocity variants, z and xyz angles, the bias, both JL modes, every
//! §10 kind alone and together at time scales 1 and 2 with and without the floor, and a 7-DOF
//! arm. Every backend's gradient is checked against `cpu-ref` by the parity suite
//! (tests/common/suite.rs: `gradient_matches_reference` and
//! `violation_gradient_matches_reference_for_every_kind`, run as `cpu::…` in
//! tests/cpu_parity.rs and `gpu::…` in tests/gpu_parity.rs).

mod common;

use common::{central, first_frames, norm, rel_diff};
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

/// The motion term K of §16 (μ > 0, c ≠ 1) on every fitness kind, both velocity variants, z and
/// xyz angles, and the free mapping: f equals the reference, ∇f the finite differences.
#[test]
fn the_motion_term_matches_finite_differences() {
    let motion = |kind, velocity| FitnessParams {
        kind,
        velocity,
        motion_weight: 2.5,
        motion_gain: 0.8,
        ..FitnessParams::default()
    };
    for (kind, set) in [
        (FitnessKind::Ejdm, "full20"),
        (FitnessKind::EjdmJl, "full7"),
        (FitnessKind::Euclidean, "arm4"),
        (FitnessKind::BcdmEuclidean, "arm4"),
    ] {
        for velocity in [VelocityMode::Weighted, VelocityMode::Kinematic] {
            let p = problem(set, motion(kind, velocity), FeatureOptions::default(), 120);
            let w = common::random_genomes(1, p.genes(), 13, -0.8, 0.8);
            check(&p, &w, &format!("K {kind:?} {velocity:?} {set}"));
            // K takes part: f exceeds the same genome's f without it by μ·mean K.
            let plain = Problem::new(
                p.robot.clone(),
                p.features.clone(),
                FitnessParams {
                    motion_weight: 0.0,
                    ..p.params
                },
            )
            .unwrap();
            let k = p.evaluate(&w).terms.get("K");
            let gap = p.fitness(&w) - plain.fitness(&w);
            assert!(k > 0.0, "{kind:?}: mean K {k}");
            assert!(
                (gap - 2.5 * k).abs() <= 1e-9 * gap.abs(),
                "{kind:?}: f gains {gap}, μ·mean K = {}",
                2.5 * k
            );
        }
    }
    let opts = FeatureOptions {
        angles: AngleMode::Xyz,
        bias: true,
        ..FeatureOptions::default()
    };
    let p = problem(
        "arm4",
        motion(FitnessKind::Euclidean, VelocityMode::Weighted),
        opts,
        100,
    );
    let w = common::random_genomes(1, p.genes(), 17, -0.5, 0.5);
    check(&p, &w, "K xyz angles + bias");
    let free = problem(
        "arm4",
        motion(FitnessKind::Euclidean, VelocityMode::Kinematic),
        FeatureOptions::default(),
        60,
    )
    .with_mapping(mocap_retarget::fitness::Mapping::Free)
    .unwrap();
    let w = common::random_genomes(1, free.genes(), 19, -1.0, 1.0);
    check(&free, &w, "K free mapping");
    let threads = free.free_gradient(&w, false, 2);
    let one = free.gradient(&w, false);
    assert!((threads.f - one.f).abs() <= 1e-12 * one.f);
    assert!(rel_diff(&threads.df, &one.df) <= 1e-12, "K free, by chunks");
}

/// `--place auto` (§16): the offset genes' gradient ∂f/∂o = −Σ_t Σ_j ∂f/∂q_j(t) (D and E) agrees
/// with finite differences for every fitness kind (V and K do not depend on o, nor does G), with
/// the motion term beside it; beyond the bound (the robot's reach) o is clamped and its gradient
/// is 0; a genome whose o equals --root-offset has the unplaced problem's f, bit for bit.
#[test]
fn the_placement_genes_match_finite_differences() {
    let from = [0.1, -0.05, 0.3];
    for (kind, set, mu) in [
        (FitnessKind::Ejdm, "full7", 0.0),
        (FitnessKind::Bcdm, "full7", 1.5),
        (FitnessKind::Euclidean, "arm4", 2.0),
        (FitnessKind::BcdmEuclidean, "arm4", 0.0),
    ] {
        let params = FitnessParams {
            kind,
            motion_weight: mu,
            ..FitnessParams::default()
        };
        let opts = FeatureOptions {
            bias: true,
            root_offset: from,
            ..FeatureOptions::default()
        };
        let fixed = problem(set, params, opts, 100);
        let placed = fixed.clone().with_placement(from).unwrap();
        assert_eq!(placed.genes(), fixed.genes() + 3);
        let mut w = common::random_genomes(1, placed.genes(), 29, -0.6, 0.6);
        let l = fixed.genes();
        w[l..].copy_from_slice(&[0.25, 0.1, 0.45]);
        check(&placed, &w, &format!("place {kind:?} {set}"));
        let grad = placed.gradient(&w, true);
        assert!(
            grad.df[l..].iter().any(|&x| x != 0.0),
            "{kind:?}: ∂f/∂o = 0"
        );
        assert!(
            grad.dg[l..].iter().all(|&x| x == 0.0),
            "G does not depend on o"
        );
        // At o = from the placed problem is the fixed one.
        let mut at_from = w.clone();
        at_from[l..].copy_from_slice(&from);
        assert_eq!(placed.fitness(&at_from), fixed.fitness(&w[..l]), "{kind:?}");
        // Beyond the bound: clamped, no gradient along it.
        let mut far = w.clone();
        far[l + 2] = placed.placement.unwrap().bound + 1.0;
        let g = placed.gradient(&far, false);
        assert_eq!(g.df[l + 2], 0.0);
        assert_eq!(
            placed.offset_of(&far).unwrap()[2],
            placed.placement.unwrap().bound
        );
    }
}

/// The smoothness term S of §16.3 (`--smooth`): f equals the reference and ∇f the finite
/// differences, through EJDM-JL's limit, the bias, the motion term beside it and the free
/// mapping; `smoothness_part` (what `cpu` and `gpu` add on the host) is λ_S·mean S with the
/// gradient of S alone.
#[test]
fn the_smoothness_term_matches_finite_differences() {
    let smooth = |kind, velocity, motion_weight| FitnessParams {
        kind,
        velocity,
        smooth_weight: 0.7,
        motion_weight,
        ..FitnessParams::default()
    };
    let bias = FeatureOptions {
        bias: true,
        ..FeatureOptions::default()
    };
    for (kind, set, velocity, mu, opts) in [
        (
            FitnessKind::Ejdm,
            "full7",
            VelocityMode::Weighted,
            0.0,
            FeatureOptions::default(),
        ),
        (
            FitnessKind::EjdmJl,
            "full7",
            VelocityMode::Kinematic,
            0.0,
            FeatureOptions::default(),
        ),
        (
            FitnessKind::Euclidean,
            "arm4",
            VelocityMode::Weighted,
            2.0,
            bias,
        ),
    ] {
        let p = problem(set, smooth(kind, velocity, mu), opts, 100);
        let w = common::random_genomes(1, p.genes(), 37, -0.6, 0.6);
        check(&p, &w, &format!("S {kind:?} {set}"));
        let s = p.evaluate(&w).terms.get("S");
        assert!(s > 0.0, "mean S {s}");
        let (part, grad) = p.smoothness_part(&w, true);
        assert!(
            (part - 0.7 * s).abs() <= 1e-12 * part,
            "{part} vs 0.7 × {s}"
        );
        let only = Problem::new(
            p.robot.clone(),
            p.features.clone(),
            FitnessParams {
                smooth_weight: 0.0,
                ..p.params
            },
        )
        .unwrap();
        let fd = central(&w, 1e-6, |x| p.fitness(x) - only.fitness(x));
        assert_gradient(&grad.unwrap(), &fd, &format!("S part {kind:?}"));
    }
    let free = problem(
        "arm4",
        smooth(FitnessKind::Euclidean, VelocityMode::Kinematic, 0.0),
        FeatureOptions::default(),
        60,
    )
    .with_mapping(mocap_retarget::fitness::Mapping::Free)
    .unwrap();
    let w = common::random_genomes(1, free.genes(), 41, -1.0, 1.0);
    check(&free, &w, "S free mapping");
    let threads = free.free_gradient(&w, false, 2);
    let one = free.gradient(&w, false);
    assert!(rel_diff(&threads.df, &one.df) <= 1e-12, "S free, by chunks");
}
