//! One parity suite for every backend (burn's testgen pattern): [`backend_suite!`]`(NAME,
//! MAKE)` expands, in a test file, to a module `NAME` with one `#[test]` per check below, each
//! run on the evaluator that `MAKE` (any `Fn(&Problem) -> Box<dyn Backend>`) builds, against
//! `cpu-ref` (f64, the definition). A failure names its backend and its check:
//! `cpu::gradient_matches_reference`, `gpu::fitness_matches_reference_full_body`.
//! tests/cpu_parity.rs and tests/gpu_parity.rs instantiate it; what only one backend has
//! (the GPU's segments, batches and dispatches, its shared device) stays in its file.
//!
//! The checks: f within 1e-4 relative and the same best individual, for every fitness
//! function, both velocity variants, both angle modes and every marker preset on real fixture
//! motions, on a 7-joint robot and on a motion longer than 10,000 frames; non-finite fitness
//! as +∞; G (also from the one-pass f and G) within 1e-4 relative + 1e-6 for every §10 kind
//! alone and together, at k = 1 and 2, with and without the floor, on the UR5, a 7-DOF arm
//! and under EJDM-JL; and the §13 gradients: f, G and ∇f, ∇G within 1e-3 in norm on genomes
//! that all violate, and ∇G for every §10 kind wherever G is smooth.

use mocap_retarget::backend::cpu_ref::CpuRef;
use mocap_retarget::backend::{
    Backend, ConstrainedEvaluator, Evaluator, GradientEvaluator, Gradients,
};
use mocap_retarget::feasibility::{Constraints, FeasibilityParams};
use mocap_retarget::fitness::{FitnessKind, FitnessParams, JlMode, Problem, VelocityMode};
use mocap_retarget::mocap::{AngleMode, FeatureOptions, Features};
use mocap_retarget::robot::Joint;

use super::{
    assert_close, central, first_frames, norm, problem, random_genomes, rel_diff, seven_dof,
    Tolerance,
};

/// `backend_suite!(NAME, MAKE)`: the module `NAME` of every check in `common::suite`, each a
/// `#[test]` on the evaluator `MAKE(&problem)` builds (`MAKE` is resolved in `NAME`, which
/// sees everything of the file that invokes the macro).
#[allow(unused_macros)] // Only the parity files expand it; every test binary compiles common.
macro_rules! backend_suite {
    ($name:ident, $make:expr) => {
        mod $name {
            #[allow(unused_imports)]
            use super::*;

            #[test]
            fn fitness_matches_reference_full_body() {
                $crate::common::suite::fitness_matches_reference_full_body(&$make);
            }
            #[test]
            fn fitness_matches_reference_right_arm() {
                $crate::common::suite::fitness_matches_reference_right_arm(&$make);
            }
            #[test]
            fn fitness_matches_reference_seven_joints() {
                $crate::common::suite::fitness_matches_reference_seven_joints(&$make);
            }
            #[test]
            fn fitness_matches_reference_on_long_motion() {
                $crate::common::suite::fitness_matches_reference_on_long_motion(&$make);
            }
            #[test]
            fn non_finite_fitness_is_infinity() {
                $crate::common::suite::non_finite_fitness_is_infinity(&$make);
            }
            #[test]
            fn violations_match_reference() {
                $crate::common::suite::violations_match_reference(&$make);
            }
            #[test]
            fn gradient_matches_reference() {
                $crate::common::suite::gradient_matches_reference(&$make);
            }
            #[test]
            fn motion_term_matches_reference() {
                $crate::common::suite::motion_term_matches_reference(&$make);
            }
            #[test]
            fn placement_matches_reference() {
                $crate::common::suite::placement_matches_reference(&$make);
            }
            #[test]
            fn violation_gradient_matches_reference_for_every_kind() {
                $crate::common::suite::violation_gradient_matches_reference_for_every_kind(&$make);
            }
        }
    };
}
#[allow(unused_imports)]
pub(crate) use backend_suite;

/// What a suite is given: the backend's evaluator for a problem.
pub type Make<'a> = &'a dyn Fn(&Problem) -> Box<dyn Backend>;

pub const HDM: &str = "HDM_mm_01-02_03_120.c3d";
pub const CMU: &str = "85_02.c3d";

pub fn params(kind: FitnessKind, velocity: VelocityMode) -> FitnessParams {
    FitnessParams {
        kind,
        velocity,
        ..Default::default()
    }
}

pub fn angles(angles: AngleMode) -> FeatureOptions {
    FeatureOptions {
        angles,
        ..Default::default()
    }
}

/// The index of the smallest value.
pub fn best(v: &[f64]) -> usize {
    (0..v.len()).min_by(|&a, &b| v[a].total_cmp(&v[b])).unwrap()
}

/// Evaluates `p` random genomes with `eval` and with `cpu-ref`: f within 1e-4 relative, the
/// same best individual.
pub fn compare(eval: &mut dyn Backend, pr: &Problem, p: usize, what: &str) {
    let genomes = random_genomes(p, pr.genes(), 7, -2.0, 2.0);
    let mut want = vec![0.0; p];
    let mut got = vec![0.0; p];
    CpuRef::new(pr.clone())
        .evaluate(&genomes, &mut want)
        .unwrap();
    eval.evaluate(&genomes, &mut got).unwrap();
    assert_close(&got, &want, Tolerance::rel(1e-4), what);
    assert_eq!(best(&got), best(&want), "{what}: best individual differs");
}

fn check(make: Make, file: &str, set: &str, fp: FitnessParams, mode: AngleMode) {
    let pr = problem(file, set, fp, angles(mode));
    let what = format!(
        "{file} {set} {:?} {:?} {:?} {mode:?}",
        fp.kind, fp.velocity, fp.jl_mode
    );
    compare(&mut *make(&pr), &pr, 24, &what);
}

pub fn fitness_matches_reference_full_body(make: Make) {
    for kind in [FitnessKind::Ejdm, FitnessKind::EjdmJl, FitnessKind::Bcdm] {
        for velocity in [VelocityMode::Weighted, VelocityMode::Kinematic] {
            check(make, HDM, "full28", params(kind, velocity), AngleMode::Z);
        }
    }
    let clamp = FitnessParams {
        jl_mode: JlMode::Clamp,
        jl_gamma: 0.3,
        velocity_weight: 0.5,
        ..params(FitnessKind::EjdmJl, VelocityMode::Weighted)
    };
    check(make, HDM, "full28", clamp, AngleMode::Xyz);
    check(
        make,
        HDM,
        "full28",
        params(FitnessKind::Ejdm, VelocityMode::Kinematic),
        AngleMode::Xyz,
    );
    let ejdm = params(FitnessKind::Ejdm, VelocityMode::Weighted);
    check(make, CMU, "full7", ejdm, AngleMode::Xyz);
    check(make, CMU, "full7", ejdm, AngleMode::Z);
    check(
        make,
        CMU,
        "full20",
        params(FitnessKind::EjdmJl, VelocityMode::Kinematic),
        AngleMode::Z,
    );
    check(make, CMU, "full20", ejdm, AngleMode::Xyz);
}

pub fn fitness_matches_reference_right_arm(make: Make) {
    for set in ["arm2", "arm3", "arm4", "arm6", "arm8"] {
        for kind in [
            FitnessKind::Bcdm,
            FitnessKind::Euclidean,
            FitnessKind::BcdmEuclidean,
        ] {
            check(
                make,
                HDM,
                set,
                params(kind, VelocityMode::Weighted),
                AngleMode::Z,
            );
        }
        check(
            make,
            CMU,
            set,
            params(FitnessKind::Ejdm, VelocityMode::Kinematic),
            AngleMode::Z,
        );
    }
    check(
        make,
        CMU,
        "arm8",
        params(FitnessKind::Euclidean, VelocityMode::Weighted),
        AngleMode::Xyz,
    );
    check(
        make,
        CMU,
        "arm6",
        params(FitnessKind::EjdmJl, VelocityMode::Weighted),
        AngleMode::Xyz,
    );
}

/// The UR5 with a seventh joint: nothing is tied to six joints.
pub fn fitness_matches_reference_seven_joints(make: Make) {
    for (set, fp, mode) in [
        (
            "full28",
            params(FitnessKind::EjdmJl, VelocityMode::Weighted),
            AngleMode::Xyz,
        ),
        (
            "full20",
            params(FitnessKind::Ejdm, VelocityMode::Kinematic),
            AngleMode::Z,
        ),
        (
            "arm8",
            params(FitnessKind::BcdmEuclidean, VelocityMode::Weighted),
            AngleMode::Z,
        ),
    ] {
        let base = problem(CMU, set, fp, angles(mode));
        let pr = Problem::new(seven_dof("ur5"), base.features, fp).unwrap();
        assert_eq!(pr.dof(), 7);
        let what = format!("7 dof {set} {fp:?}");
        compare(&mut *make(&pr), &pr, 20, &what);
    }
}

/// Repeats a fixture's frames (alternately reversed, so that the joins stay continuous)
/// into a motion of more than 10,000 frames.
pub fn long_problem(velocity: VelocityMode) -> Problem {
    let base = problem(
        HDM,
        "full28",
        params(FitnessKind::Ejdm, velocity),
        angles(AngleMode::Z),
    );
    let f = &base.features;
    let (n, cols) = (f.markers(), f.angle_columns());
    let mut order: Vec<usize> = Vec::new();
    for r in 0..3 {
        if r % 2 == 0 {
            order.extend(0..f.frames);
        } else {
            order.extend((0..f.frames).rev());
        }
    }
    let pick3 = |src: &[[f64; 3]]| -> Vec<[f64; 3]> {
        order
            .iter()
            .flat_map(|&t| src[t * n..(t + 1) * n].iter().copied())
            .collect()
    };
    let features = Features {
        frames: order.len(),
        q: pick3(&f.q),
        qd: pick3(&f.qd),
        theta: order
            .iter()
            .flat_map(|&t| f.theta[t * cols..(t + 1) * cols].iter().copied())
            .collect(),
        ..f.clone()
    };
    Problem::new(base.robot.clone(), features, base.params).unwrap()
}

pub fn fitness_matches_reference_on_long_motion(make: Make) {
    for velocity in [VelocityMode::Weighted, VelocityMode::Kinematic] {
        let pr = long_problem(velocity);
        assert!(pr.frames() > 10_000);
        let what = format!("{} frames {velocity:?}", pr.frames());
        compare(&mut *make(&pr), &pr, 16, &what);
    }
}

/// A genome with a NaN or an infinity gets f = +∞ (ranked worst), the others their finite
/// value; an output of the wrong length is an error.
pub fn non_finite_fitness_is_infinity(make: Make) {
    let pr = problem(
        CMU,
        "full7",
        params(FitnessKind::Ejdm, VelocityMode::Weighted),
        angles(AngleMode::Z),
    );
    let p = 6;
    let mut genomes = random_genomes(p, pr.genes(), 11, -2.0, 2.0);
    genomes[pr.genes() + 3] = f64::NAN;
    genomes[3 * pr.genes()] = f64::INFINITY;
    let mut got = vec![0.0; p];
    let mut eval = make(&pr);
    eval.evaluate(&genomes, &mut got).unwrap();
    assert_eq!(got[1], f64::INFINITY);
    assert_eq!(got[3], f64::INFINITY);
    for i in [0, 2, 4, 5] {
        assert!(got[i].is_finite() && got[i] > 0.0, "{i}: {}", got[i]);
    }
    let mut wrong = vec![0.0; p + 1];
    assert!(eval.evaluate(&genomes, &mut wrong).is_err());
}

/// G (the `violations` of the Evaluator seam) and the one-pass f and G agree with `cpu-ref`
/// within 1e-4 relative + 1e-6 absolute, on a fixture, for each constraint kind alone and
/// all together, at time scales 1 and 2, with and without the floor, and for a 7-DOF arm and
/// EJDM-JL with the kinematic velocity (θ̂ not linear in θ).
pub fn violations_match_reference(make: Make) {
    let base = problem(
        CMU,
        "full20",
        FitnessParams::default(),
        FeatureOptions::default(),
    );
    let mut seven = base.robot.clone();
    seven.joints.push(Joint {
        name: "flange_joint".into(),
        d: 0.1,
        ..Default::default()
    });
    let seven = Problem::new(seven, base.features.clone(), base.params).unwrap();
    let mut settings = vec![];
    for kinds in ["pos", "vel", "acc", "floor", "coll", "all"] {
        for k in [1.0, 2.0] {
            for floor in [Some(0.0), None] {
                settings.push(FeasibilityParams {
                    constraints: Constraints::parse(kinds).unwrap(),
                    time_scale: k,
                    floor,
                });
            }
        }
    }
    let mut checked = 0;
    // EJDM-JL with kinematic velocity: θ̂ is not linear in θ (`cpu` takes its two-pass path).
    let jl = {
        let mut params = base.params;
        params.kind = FitnessKind::EjdmJl;
        params.velocity = VelocityMode::Kinematic;
        Problem::new(base.robot.clone(), base.features.clone(), params).unwrap()
    };
    let tol = Tolerance {
        rel: 1e-4,
        abs: 1e-6,
    };
    for (problem, label) in [(&base, "ur5"), (&seven, "7-dof"), (&jl, "ur5 ejdm-jl")] {
        // Small weights: some genomes are nearly feasible, most violate several kinds; large
        // ones: the links cross each other and the floor in many frames.
        let mut genomes = random_genomes(6, problem.genes(), 11, -0.3, 0.3);
        genomes.extend(random_genomes(6, problem.genes(), 12, -1.5, 1.5));
        let count = genomes.len() / problem.genes();
        let mut all = vec![0.0; count];
        CpuRef::new(problem.clone())
            .violations(&genomes, &mut all)
            .unwrap();
        assert!(
            all.iter().any(|&x| x > 0.0),
            "{label}: the genomes violate something"
        );
        for f in &settings {
            let p = problem.clone().with_feasibility(*f).unwrap();
            let what = format!(
                "{label} {:?} k {} floor {:?}",
                f.constraints.names(),
                f.time_scale,
                f.floor
            );
            let mut want = vec![0.0; count];
            CpuRef::new(p.clone())
                .violations(&genomes, &mut want)
                .unwrap();
            let mut eval = make(&p);
            let mut got = vec![0.0; count];
            eval.violations(&genomes, &mut got).unwrap();
            // The one-pass f and G (cpu: the fused kernel) give the same f and G.
            let (mut f1, mut f2, mut g2) = (vec![0.0; count], vec![0.0; count], vec![0.0; count]);
            eval.evaluate(&genomes, &mut f1).unwrap();
            eval.evaluate_with_violations(&genomes, &mut f2, &mut g2)
                .unwrap();
            assert_eq!(f1, f2, "{what}: f of the one-pass evaluation");
            assert_close(&g2, &want, tol, &format!("{what}: one-pass G"));
            assert_close(&got, &want, tol, &format!("{what}: G"));
            checked += 1;
        }
    }
    assert_eq!(checked, 3 * 24);
}

/// The §13 gradients: f within 1e-4 relative, G within 1e-4 relative + 1e-6 absolute, ∇f and
/// ∇G within 1e-3 relative in norm per genome, on genomes that all violate (G > 0, ∇G ≠ 0),
/// so that the ∇G compared is not 0 against 0.
pub fn gradient_matches_reference(make: Make) {
    let xyz_bias = FeatureOptions {
        angles: AngleMode::Xyz,
        bias: true,
        ..FeatureOptions::default()
    };
    let cases = [
        (
            "full20",
            FitnessParams::default(),
            FeatureOptions::default(),
        ),
        (
            "full20",
            params(FitnessKind::EjdmJl, VelocityMode::Weighted),
            FeatureOptions::default(),
        ),
        (
            "arm4",
            params(FitnessKind::BcdmEuclidean, VelocityMode::Weighted),
            xyz_bias,
        ),
        (
            "full7",
            params(FitnessKind::Ejdm, VelocityMode::Kinematic),
            FeatureOptions::default(),
        ),
        (
            "arm4",
            params(FitnessKind::EjdmJl, VelocityMode::Kinematic),
            xyz_bias,
        ),
    ];
    let tol = Tolerance {
        rel: 1e-4,
        abs: 1e-6,
    };
    for (set, fp, opts) in cases {
        let p = first_frames(problem(CMU, set, fp, opts), 300)
            .with_feasibility(FeasibilityParams::default())
            .unwrap();
        let what = format!("{set} {:?} {:?}", fp.kind, fp.velocity);
        let (count, l) = (5, p.genes());
        let genomes = random_genomes(count, l, 17, -0.5, 0.5);
        let mut want = Gradients::new(count, l);
        CpuRef::new(p.clone())
            .gradients(&genomes, true, &mut want)
            .unwrap();
        // Every genome violates something, so ∇G is a gradient to compare, not 0 against 0.
        for i in 0..count {
            let dg = norm(&want.dg[i * l..(i + 1) * l]);
            assert!(
                want.g[i] > 0.0 && dg > 0.0,
                "{what}: genome {i} has G = {} and |∇G| = {dg}: nothing to compare",
                want.g[i]
            );
        }
        let mut got = Gradients::new(count, l);
        make(&p).gradients(&genomes, true, &mut got).unwrap();
        assert_close(&got.f, &want.f, tol, &format!("{what} f"));
        assert_close(&got.g, &want.g, tol, &format!("{what} G"));
        for i in 0..count {
            let at = i * l..(i + 1) * l;
            for (a, b, name) in [(&got.df, &want.df, "∇f"), (&got.dg, &want.dg, "∇G")] {
                let rel = rel_diff(&a[at.clone()], &b[at.clone()]);
                assert!(rel <= 1e-3, "{what} {name} of genome {i}: {rel:e}");
            }
        }
    }
}

/// The violations' gradient ∇G (with G) equals `cpu-ref`'s for every §10 kind alone and
/// together, at k = 1 and 2, with and without the floor, under EJDM and EJDM-JL (the limit's
/// slope), on genomes that violate each kind: G within 1e-4 relative + 1e-6, ∇G within 1e-3
/// in norm where G is smooth. (A capsule pair whose closest points switch features, or lie
/// on parallel legs, in some frame is a kink, where f32 and f64 may take different one-sided
/// values (§13); there the reference itself disagrees with central differences.)
pub fn violation_gradient_matches_reference_for_every_kind(make: Make) {
    let opts = FeatureOptions {
        bias: true,
        angle_filter: Some(0.1),
        ..FeatureOptions::default()
    };
    let tol = Tolerance {
        rel: 1e-4,
        abs: 1e-6,
    };
    let mut checked = 0;
    for kind in [FitnessKind::Ejdm, FitnessKind::EjdmJl] {
        let fp = FitnessParams {
            kind,
            ..FitnessParams::default()
        };
        let base = first_frames(problem(CMU, "full7", fp, opts), 300);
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
                    let (count, l) = (8, p.genes());
                    let genomes = random_genomes(count, l, 21, -4.0, 4.0);
                    let what = format!("{kind:?} {kinds} k {k} floor {floor:?}");
                    let mut want = Gradients::new(count, l);
                    CpuRef::new(p.clone())
                        .gradients(&genomes, true, &mut want)
                        .unwrap();
                    let smooth: Vec<bool> = (0..count)
                        .map(|i| {
                            if want.g[i] == 0.0 {
                                return true;
                            }
                            let w = &genomes[i * l..(i + 1) * l];
                            let fd = central(w, 1e-7, |x| p.feasibility_of(x).g);
                            rel_diff(&want.dg[i * l..(i + 1) * l], &fd) <= 1e-4
                        })
                        .collect();
                    if floor.is_some() || kinds != "floor" {
                        let compared = (0..count).filter(|&i| smooth[i] && want.g[i] > 0.0);
                        assert!(compared.count() > 0, "{what}: no smooth violated genome");
                    }
                    let mut got = Gradients::new(count, l);
                    make(&p).gradients(&genomes, true, &mut got).unwrap();
                    assert_close(&got.g, &want.g, tol, &format!("{what} G"));
                    for i in (0..count).filter(|&i| smooth[i]) {
                        let at = i * l..(i + 1) * l;
                        let rel = rel_diff(&got.dg[at.clone()], &want.dg[at]);
                        assert!(rel <= 1e-3, "{what}: ∇G of genome {i} off by {rel:e}");
                    }
                    checked += 1;
                }
            }
        }
    }
    assert_eq!(checked, 2 * 2 * (4 + 2 * 3));
}

/// The motion term K of §16 (μ > 0, c ≠ 1) and the smoothness term S of §16.3: f within 1e-4
/// relative and the same best individual, and f, ∇f within 1e-4 / 1e-3 of `cpu-ref`, with
/// every fitness kind beside them, both velocity variants, z and xyz angles, and a 7-joint arm.
pub fn motion_term_matches_reference(make: Make) {
    let motion = |kind, velocity| FitnessParams {
        kind,
        velocity,
        motion_weight: 3.0,
        motion_gain: 0.7,
        ..FitnessParams::default()
    };
    let cases = [
        (
            "full20",
            motion(FitnessKind::Ejdm, VelocityMode::Weighted),
            AngleMode::Z,
        ),
        (
            "full20",
            motion(FitnessKind::Ejdm, VelocityMode::Kinematic),
            AngleMode::Z,
        ),
        (
            "full7",
            motion(FitnessKind::EjdmJl, VelocityMode::Kinematic),
            AngleMode::Xyz,
        ),
        (
            "arm4",
            motion(FitnessKind::Euclidean, VelocityMode::Weighted),
            AngleMode::Z,
        ),
        (
            "arm8",
            motion(FitnessKind::BcdmEuclidean, VelocityMode::Weighted),
            AngleMode::Xyz,
        ),
        (
            "full7",
            motion(FitnessKind::Bcdm, VelocityMode::Weighted),
            AngleMode::Z,
        ),
    ];
    for (set, fp, mode) in cases {
        let pr = problem(CMU, set, fp, angles(mode));
        let what = format!("K {set} {:?} {:?} {mode:?}", fp.kind, fp.velocity);
        compare(&mut *make(&pr), &pr, 12, &what);
        let p = first_frames(pr, 300);
        let (count, l) = (4, p.genes());
        let genomes = random_genomes(count, l, 23, -0.5, 0.5);
        let mut want = Gradients::new(count, l);
        CpuRef::new(p.clone())
            .gradients(&genomes, false, &mut want)
            .unwrap();
        let mut got = Gradients::new(count, l);
        make(&p).gradients(&genomes, false, &mut got).unwrap();
        assert_close(&got.f, &want.f, Tolerance::rel(1e-4), &format!("{what} f"));
        for i in 0..count {
            let at = i * l..(i + 1) * l;
            let rel = rel_diff(&got.df[at.clone()], &want.df[at]);
            assert!(rel <= 1e-3, "{what} ∇f of genome {i}: {rel:e}");
        }
    }
    let base = problem(
        CMU,
        "arm4",
        motion(FitnessKind::Euclidean, VelocityMode::Kinematic),
        angles(AngleMode::Z),
    );
    let pr = Problem::new(seven_dof("ur5"), base.features, base.params).unwrap();
    compare(&mut *make(&pr), &pr, 12, "K 7 dof");
}

/// `--place auto` (§16): genomes with three offset genes after W. f within 1e-4 relative and
/// the same best individual, the one-pass f and G equal to the separate ones, and f, G, ∇f,
/// ∇G within 1e-4 / 1e-3 of `cpu-ref`, for every fitness kind, both velocity variants, the
/// motion term and the bias, with offsets inside and beyond the bound.
pub fn placement_matches_reference(make: Make) {
    let from = [0.0, 0.1, 0.4];
    let opts = |angles, bias| FeatureOptions {
        angles,
        bias,
        root_offset: from,
        ..FeatureOptions::default()
    };
    let fp = |kind, velocity, motion_weight| FitnessParams {
        kind,
        velocity,
        motion_weight,
        ..FitnessParams::default()
    };
    let cases = [
        (
            "full20",
            fp(FitnessKind::Ejdm, VelocityMode::Weighted, 0.0),
            opts(AngleMode::Z, false),
        ),
        (
            "full7",
            fp(FitnessKind::EjdmJl, VelocityMode::Kinematic, 0.0),
            opts(AngleMode::Z, true),
        ),
        (
            "arm4",
            fp(FitnessKind::Euclidean, VelocityMode::Weighted, 0.0),
            opts(AngleMode::Z, true),
        ),
        (
            "arm4",
            fp(FitnessKind::Euclidean, VelocityMode::Weighted, 3.0),
            opts(AngleMode::Xyz, true),
        ),
        (
            "arm8",
            fp(FitnessKind::BcdmEuclidean, VelocityMode::Kinematic, 1.0),
            opts(AngleMode::Z, false),
        ),
    ];
    let tol = Tolerance {
        rel: 1e-4,
        abs: 1e-6,
    };
    for (set, params, o) in cases {
        let pr = first_frames(problem(CMU, set, params, o), 300)
            .with_feasibility(FeasibilityParams::default())
            .unwrap()
            .with_placement(from)
            .unwrap();
        let what = format!(
            "place {set} {:?} {:?} μ {}",
            params.kind, params.velocity, params.motion_weight
        );
        let (count, l) = (6, pr.genes());
        let mut genomes = random_genomes(count, l, 31, -0.5, 0.5);
        let bound = pr.placement.unwrap().bound;
        for i in 0..count {
            let o = &mut genomes[i * l + l - 3..(i + 1) * l];
            o[2] += 0.4;
            if i == 5 {
                o[0] = bound + 0.5;
            }
        }
        let mut want = vec![0.0; count];
        CpuRef::new(pr.clone())
            .evaluate(&genomes, &mut want)
            .unwrap();
        let mut eval = make(&pr);
        let mut got = vec![0.0; count];
        eval.evaluate(&genomes, &mut got).unwrap();
        assert_close(&got, &want, Tolerance::rel(1e-4), &format!("{what} f"));
        assert_eq!(best(&got), best(&want), "{what}: best individual differs");
        let (mut f2, mut g2) = (vec![0.0; count], vec![0.0; count]);
        eval.evaluate_with_violations(&genomes, &mut f2, &mut g2)
            .unwrap();
        assert_eq!(f2, got, "{what}: f of the one-pass evaluation");
        let mut wg = Gradients::new(count, l);
        CpuRef::new(pr.clone())
            .gradients(&genomes, true, &mut wg)
            .unwrap();
        assert_close(&g2, &wg.g, tol, &format!("{what}: one-pass G"));
        let mut gg = Gradients::new(count, l);
        eval.gradients(&genomes, true, &mut gg).unwrap();
        assert_close(&gg.f, &wg.f, Tolerance::rel(1e-4), &format!("{what} ∇ f"));
        assert_close(&gg.g, &wg.g, tol, &format!("{what} ∇ G"));
        for i in 0..count {
            let at = i * l..(i + 1) * l;
            let rel = rel_diff(&gg.df[at.clone()], &wg.df[at.clone()]);
            assert!(rel <= 1e-3, "{what} ∇f of genome {i}: {rel:e}");
            let o = &wg.df[at.end - 3..at.end];
            assert!(o.iter().any(|&x| x != 0.0), "{what}: ∂f/∂o = 0");
            let rel_o = rel_diff(&gg.df[at.end - 3..at.end], o);
            assert!(rel_o <= 1e-3, "{what} ∂f/∂o of genome {i}: {rel_o:e}");
            assert!(gg.dg[at.end - 3..at.end].iter().all(|&x| x == 0.0));
            if i == 5 {
                assert_eq!(gg.df[at.end - 3], 0.0, "{what}: beyond the bound");
            }
        }
    }
}
