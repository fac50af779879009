//! Property tests (proptest) of invariants of §4, §6 and §7: the UR5 rest pose and rigid
//! links of the forward kinematics, crossover conserving genes, non-negative finite fitness
//! on random data (with `cpu` agreeing with `cpu-ref`), joint limits, Gaussian mutation and
//! initialisation bounds, and the range and scale invariance of the segment angles.

mod common;

use std::f64::consts::FRAC_PI_2;

use common::{assert_close, Tolerance};
use mocap_retarget::backend::{cpu::Cpu, cpu_ref::CpuRef, Evaluator};
use mocap_retarget::fitness::{limit, FitnessKind, FitnessParams, JlMode, Problem, VelocityMode};
use mocap_retarget::mocap::features::segment_angles;
use mocap_retarget::mocap::{AngleMode, Features};
use mocap_retarget::optim::ops;
use mocap_retarget::robot::Robot;
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// UR5 (standard DH) at θ = 0, worked out by hand:
///   T1: p1 = (0, 0, d1) = (0, 0, 0.089159); R1 = Rot_x(π/2) (y → z, z → −y)
///   T2: + R1 (a2, 0, 0) = (−0.425, 0, 0)          → p2 = (−0.425, 0, 0.089159)
///   T3: + R1 (a3, 0, 0) = (−0.39225, 0, 0)        → p3 = (−0.81725, 0, 0.089159)
///   T4: + R1 (0, 0, d4) = (0, −0.10915, 0)        → p4 = (−0.81725, −0.10915, 0.089159)
///       R4 = Rot_x(π/2) Rot_x(π/2) = Rot_x(π) = diag(1, −1, −1)
///   T5: + R4 (0, 0, d5) = (0, 0, −0.09465)        → p5 = (−0.81725, −0.10915, −0.005491)
///       R5 = Rot_x(π) Rot_x(−π/2) = Rot_x(π/2)
///   T6: + R5 (0, 0, d6) = (0, −0.0823, 0)         → p6 = (−0.81725, −0.19145, −0.005491)
#[test]
fn ur5_rest_pose_matches_hand_values() {
    let r = Robot::preset("ur5").unwrap();
    let mut p = [[0.0; 3]; 6];
    r.joint_positions(&[0.0; 6], &mut p);
    let want = [
        [0.0, 0.0, 0.089159],
        [-0.425, 0.0, 0.089159],
        [-0.81725, 0.0, 0.089159],
        [-0.81725, -0.10915, 0.089159],
        [-0.81725, -0.10915, -0.005491],
        [-0.81725, -0.19145, -0.005491],
    ];
    for m in 0..6 {
        assert_close(p[m], want[m], Tolerance::abs(1e-12), &format!("p{}", m + 1));
    }
    // The frames' translations are the joint positions.
    let f = r.frames(&[0.0; 6]);
    for m in 0..6 {
        assert_eq!([f[m][0][3], f[m][1][3], f[m][2][3]], p[m]);
    }
    // Rotation of T6 at rest: Rot_x(π/2).
    let want_r = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];
    for i in 0..3 {
        let what = format!("row {i} of T6's rotation");
        assert_close(&f[5][i][..3], want_r[i], Tolerance::abs(1e-12), &what);
    }
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// p_m − p_{m−1} = R_{m−1} (a cos θ, a sin θ, d): rigid links of length √(a² + d²),
    /// and every frame's rotation stays orthonormal.
    #[test]
    fn ur5_links_are_rigid(theta in prop::array::uniform6(-7.0f64..7.0)) {
        let r = Robot::preset("ur5").unwrap();
        let mut p = [[0.0; 3]; 6];
        r.joint_positions(&theta, &mut p);
        let mut prev = [0.0; 3];
        for (m, j) in r.joints.iter().enumerate() {
            let len = (j.a * j.a + j.d * j.d).sqrt();
            prop_assert!((norm(sub(p[m], prev)) - len).abs() < 1e-12, "link {}", m + 1);
            prev = p[m];
        }
        // p1 does not depend on the angles (a1 = 0).
        prop_assert!(norm(sub(p[0], [0.0, 0.0, 0.089159])) < 1e-15);
        for f in r.frames(&theta) {
            for i in 0..3 {
                for k in 0..3 {
                    let dot: f64 = (0..3).map(|c| f[c][i] * f[c][k]).sum();
                    let e = if i == k { 1.0 } else { 0.0 };
                    prop_assert!((dot - e).abs() < 1e-12);
                }
            }
        }
    }

    /// Two-point crossover keeps both lengths, and at every position the pair of genes
    /// {a_i, b_i} is the same multiset; the exchanged positions form [c1, c2), c1 ≥ 1.
    #[test]
    fn crossover_conserves_genes(
        genes in prop::collection::vec((-1e3f64..1e3, -1e3f64..1e3), 2..40),
        seed in any::<u64>(),
    ) {
        let a0: Vec<f64> = genes.iter().map(|g| g.0).collect();
        let b0: Vec<f64> = genes.iter().map(|g| g.1 + 5000.0).collect(); // all distinct from a
        let (mut a, mut b) = (a0.clone(), b0.clone());
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        ops::two_point(&mut a, &mut b, &mut rng);
        prop_assert_eq!(a.len(), a0.len());
        prop_assert_eq!(b.len(), b0.len());
        let mut swapped = Vec::new();
        for i in 0..a.len() {
            let mut before = [a0[i], b0[i]];
            let mut after = [a[i], b[i]];
            before.sort_by(f64::total_cmp);
            after.sort_by(f64::total_cmp);
            prop_assert_eq!(before, after, "position {}", i);
            if a[i] != a0[i] {
                swapped.push(i);
            }
        }
        prop_assert!(!swapped.is_empty());
        let (c1, c2) = (swapped[0], swapped[swapped.len() - 1] + 1);
        prop_assert!(c1 >= 1);
        prop_assert_eq!(swapped.len(), c2 - c1, "contiguous segment");
        // The whole multiset of genes across both parents is conserved too.
        let mut all0: Vec<f64> = a0.iter().chain(&b0).copied().collect();
        let mut all1: Vec<f64> = a.iter().chain(&b).copied().collect();
        all0.sort_by(f64::total_cmp);
        all1.sort_by(f64::total_cmp);
        prop_assert_eq!(all0, all1);
    }

    /// Clamp mode always lands in [lo, hi]; scale mode scales exactly the values outside
    /// [lo, hi) by γ and leaves the others alone.
    #[test]
    fn limit_modes(
        v in -10.0f64..10.0,
        lo in -3.0f64..0.0,
        width in 0.01f64..4.0,
        gamma in 0.0f64..1.0,
    ) {
        let hi = lo + width;
        let c = limit(v, lo, hi, gamma, JlMode::Clamp);
        prop_assert!(lo <= c && c <= hi);
        if (lo..=hi).contains(&v) {
            prop_assert_eq!(c, v);
        }
        let s = limit(v, lo, hi, gamma, JlMode::Scale);
        if v >= lo && v < hi {
            prop_assert_eq!(s, v);
        } else {
            prop_assert_eq!(s, gamma * v);
        }
    }

    /// Segment angles lie in [−π/2, π/2] for any finite vector, zero components included.
    #[test]
    fn segment_angles_in_range(
        v in prop::array::uniform3(prop_oneof![Just(0.0f64), -1e3f64..1e3, -1e-6f64..1e-6]),
    ) {
        for a in segment_angles(v) {
            prop_assert!(a.is_finite());
            prop_assert!((-FRAC_PI_2..=FRAC_PI_2).contains(&a), "{} for {:?}", a, v);
        }
    }

    /// Positive scaling does not change the angles (up to the ε regulariser, negligible for
    /// vectors whose component pairs are not tiny), and sin θz = z / |v| (elevation).
    #[test]
    fn segment_angles_scale_invariant(
        v in prop::array::uniform3(-10.0f64..10.0),
        s in 0.01f64..100.0,
    ) {
        let [x, y, z] = v;
        prop_assume!(x * x + y * y > 1e-4 && y * y + z * z > 1e-4 && x * x + z * z > 1e-4);
        let a = segment_angles(v);
        let b = segment_angles([x * s, y * s, z * s]);
        for c in 0..3 {
            prop_assert!((a[c] - b[c]).abs() < 1e-9, "component {}: {} vs {}", c, a[c], b[c]);
        }
        prop_assert!((a[2].sin() - z / norm(v)).abs() < 1e-9);
        prop_assert!((a[0].sin() - x / norm(v)).abs() < 1e-9);
        // Sign follows the component.
        prop_assert!(a[1] * y >= 0.0);
    }

    /// Gaussian mutation keeps the length, changes at most L genes (exactly the reported
    /// number), and uniform initial genes stay in [lo, hi].
    #[test]
    fn mutation_and_init_bounds(
        l in 1usize..50,
        indpb in 0.0f64..=1.0,
        lo in -5.0f64..5.0,
        width in 0.0f64..5.0,
        seed in any::<u64>(),
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let hi = lo + width;
        let mut g = vec![0.0; l];
        ops::uniform_genome(&mut g, lo, hi, &mut rng);
        prop_assert!(g.iter().all(|&x| lo <= x && x <= hi));
        let g0 = g.clone();
        let n = ops::gaussian(&mut g, 0.0, 1.0, indpb, &mut rng);
        prop_assert_eq!(g.len(), l);
        prop_assert!(n <= l);
        prop_assert_eq!(n, g.iter().zip(&g0).filter(|(a, b)| a != b).count());
    }
}

/// A small random problem: UR5, T frames, n markers, random pairs.
#[derive(Debug, Clone)]
struct Case {
    features: Features,
    kind: FitnessKind,
    velocity: VelocityMode,
    jl_mode: JlMode,
    genome: Vec<f64>,
}

fn case() -> impl Strategy<Value = Case> {
    (2usize..7, 1usize..4, any::<bool>()).prop_flat_map(|(t, n, xyz)| {
        let cols = if xyz { 3 * n } else { n };
        (
            prop::collection::vec(prop::array::uniform3(-1.0f64..1.0), t * n),
            prop::collection::vec(prop::array::uniform3(-5.0f64..5.0), t * n),
            prop::collection::vec(-FRAC_PI_2..FRAC_PI_2, t * cols),
            prop::collection::vec((0usize..6, 0..n), 1..4),
            prop::collection::vec(-3.0f64..3.0, 6 * cols),
            0usize..5,
            any::<bool>(),
            any::<bool>(),
            prop::sample::select(vec![5.0, 30.0, 120.0]),
        )
            .prop_map(
                move |(q, qd, theta, pairs, genome, kind, kin, clamp, fps)| Case {
                    features: Features {
                        fps,
                        frames: t,
                        names: (0..n).map(|j| format!("m{j}")).collect(),
                        parents: (0..n).map(|j| j.checked_sub(1)).collect(),
                        pairs,
                        angle_mode: if xyz { AngleMode::Xyz } else { AngleMode::Z },
                        bias: false,
                        scale: 1.0,
                        q,
                        qd,
                        theta,
                    },
                    kind: [
                        FitnessKind::Ejdm,
                        FitnessKind::EjdmJl,
                        FitnessKind::Bcdm,
                        FitnessKind::Euclidean,
                        FitnessKind::BcdmEuclidean,
                    ][kind],
                    velocity: if kin {
                        VelocityMode::Kinematic
                    } else {
                        VelocityMode::Weighted
                    },
                    jl_mode: if clamp { JlMode::Clamp } else { JlMode::Scale },
                    genome,
                },
            )
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Every fitness is a mean of sums of distances: finite and ≥ 0 for finite data; the
    /// terms are ≥ 0; cpu-ref is Problem::fitness exactly and cpu agrees within 1e-4.
    #[test]
    fn fitness_is_non_negative(c in case()) {
        let params = FitnessParams {
            kind: c.kind,
            velocity: c.velocity,
            jl_mode: c.jl_mode,
            ..Default::default()
        };
        let pr = Problem::new(Robot::preset("ur5").unwrap(), c.features.clone(), params).unwrap();
        prop_assert_eq!(pr.genes(), c.genome.len());
        let f = pr.fitness(&c.genome);
        prop_assert!(f.is_finite() && f >= 0.0, "fitness {}", f);
        for t in pr.frame_terms(&c.genome) {
            prop_assert!(t.d >= 0.0 && t.v >= 0.0 && t.e >= 0.0);
        }
        let mut out = [0.0];
        CpuRef::new(pr.clone()).evaluate(&c.genome, &mut out).unwrap();
        prop_assert_eq!(out[0], f);
        Cpu::new(&pr).unwrap().evaluate(&c.genome, &mut out).unwrap();
        prop_assert!(out[0] >= 0.0);
        prop_assert!((out[0] - f).abs() <= 1e-4 * f.max(1e-6), "cpu {} vs ref {}", out[0], f);
        // Metrics are non-negative too.
        let m = pr.evaluate(&c.genome).metrics;
        prop_assert!(m.mse_pos_mm2 >= 0.0 && m.mse_qom_rad2 >= 0.0 && m.max_abs_joint_rad >= 0.0);
        prop_assert!(m.outside_limits.iter().all(|&x| (0.0..=1.0).contains(&x)));
    }
}
