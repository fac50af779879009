//! Contract (§6): every fitness function, its per-frame terms and the solution metrics agree
//! with values worked out BY HAND on a tiny planar problem, on the reference definition
//! (`Problem::fitness`), the `cpu-ref` backend (both 1e-9) and the f32 `cpu` backend (1e-4
//! relative). Also: `Problem::new`'s validation errors, the xyz velocity weights and the
//! +∞ ranking of genomes that produce NaN or infinity.
//!
//! # The tiny problem (all values derived by hand below)
//!
//! Robot: 2 revolute joints, DH rows d = 0, a = 1, α = 0, offset 0, i.e. a planar arm with two
//! unit links in the xy plane:
//!   p_1 = (cos θ̂_1, sin θ̂_1, 0)
//!   p_2 = p_1 + (cos(θ̂_1 + θ̂_2), sin(θ̂_1 + θ̂_2), 0)
//!
//! n = 2 virtual markers, T = 3 frames, fps 10, angle mode Z.
//! W (2 × 2, row-major genome [1, 1, 0, 2]) = [[1, 1], [0, 2]].
//!
//! θ(t) and θ̂ = W θ:
//!   t0: θ = (0, 0)       → θ̂ = (0, 0)
//!   t1: θ = (π/4, π/4)   → θ̂ = (π/2, π/2)
//!   t2: θ = (π/2, −π/4)  → θ̂ = (π/4, −π/2)
//!
//! Joint positions (h = √2/2):
//!   t0: p1 = (1, 0, 0)   p2 = (2, 0, 0)
//!   t1: p1 = (0, 1, 0)   p2 = (0, 1, 0) + (cos π, sin π, 0) = (−1, 1, 0)
//!   t2: p1 = (h, h, 0)   p2 = (h, h, 0) + (cos(−π/4), sin(−π/4), 0) = (√2, 0, 0)
//!
//! Marker positions q_j(t):
//!   t0: q1 = (1, 0, 0)   q2 = (1, 3, 4)
//!   t1: q1 = (0, 1, 0)   q2 = (−1, 1, 2)
//!   t2: q1 = (0, 0, 0)   q2 = (√2, 0, 1)
//!
//! D(t) = Σ_m Σ_j |p_m − q_j|:
//!   t0: |p1−q1| = 0, |p1−q2| = |(0,−3,−4)| = 5, |p2−q1| = 1, |p2−q2| = |(1,−3,−4)| = √26
//!       D0 = 6 + √26
//!   t1: 0, |(1,0,−2)| = √5, |(−1,0,0)| = 1, |(0,0,−2)| = 2          D1 = 3 + √5
//!   t2: |(h,h,0)| = 1, |(h−√2,h,−1)| = √(½+½+1) = √2, |p2| = √2, |(0,0,−1)| = 1
//!       D2 = 2 + 2√2
//!
//! Pairs (joint, marker) = (1, 1), (2, 2) (0-based (0,0), (1,1)); E(t) = |p1−q1| + |p2−q2|:
//!   E0 = 0 + √26, E1 = 0 + 2, E2 = 1 + 1 = 2
//!
//! Marker velocities q̇_j(t):
//!   t0: q̇1 = (1, 0, 0)   q̇2 = (0, 1, 0)
//!   t1: q̇1 = (0, 0, 0)   q̇2 = (0, 0, 1)
//!   t2: q̇1 = (3, 0, 0)   q̇2 = (0, 0, 0)
//!
//! Weighted V: u_1 = q̇1 + q̇2, u_2 = 2 q̇2; V = Σ_m Σ_j |u_m − q̇_j|
//!   t0: u1 = (1,1,0), u2 = (0,2,0): |(0,1,0)| + |(1,0,0)| + |(−1,2,0)| + |(0,1,0)| = 3 + √5
//!   t1: u1 = (0,0,1), u2 = (0,0,2): 1 + 0 + 2 + 1 = 4
//!   t2: u1 = (3,0,0), u2 = 0:       0 + 3 + 3 + 0 = 6
//!
//! Kinematic V: ṗ_m = numpy.gradient(p_m) × fps (fps = 10):
//!   ṗ1(0) = (p1(1) − p1(0)) · 10 = (−10, 10, 0)
//!   ṗ1(1) = (p1(2) − p1(0)) / 2 · 10 = (5(h−1), 5h, 0)        |ṗ1(1)| = 5 √(2 − √2)
//!   ṗ1(2) = (p1(2) − p1(1)) · 10 = (10h, 10(h−1), 0)
//!   ṗ2(0) = (−30, 10, 0)
//!   ṗ2(1) = (5(√2 − 2), 0, 0)                                   |ṗ2(1)| = 5 (2 − √2)
//!   ṗ2(2) = (10(√2 + 1), −10, 0)                                |ṗ2(2)| = 10 √(4 + 2√2)
//!   t0: |(−11,10,0)| + |(−10,9,0)| + |(−31,10,0)| + |(−30,9,0)| = √221 + √181 + √1061 + √981
//!   t1: q̇1 = 0, q̇2 = (0,0,1) ⊥ the xy plane:
//!       5√(2−√2) + √(25(2−√2) + 1) + 5(2−√2) + √(25(2−√2)² + 1)
//!   t2: q̇1 = (3,0,0), q̇2 = 0:
//!       √((10h−3)² + 100(h−1)²) + 10√(2−√2) + √((10√2+7)² + 100) + 10√(4+2√2)
//!
//! Joint limits for EJDM-JL: joint 1 [0, π/2], joint 2 [−1, 1].
//!   t0: θ̂1 = 0 == lo1 → inside (kept);        θ̂2 = 0 inside
//!   t1: θ̂1 = π/2 == hi1 → OUTSIDE (≥ hi);      θ̂2 = π/2 > 1 → outside
//!   t2: θ̂1 = π/4 inside;                       θ̂2 = −π/2 < −1 → outside
//! Scale (γ = ½): t1 → (π/4, π/4), t2 → (π/4, −π/4)
//!   t1: p1 = (h,h,0), p2 = (h, h+1, 0)
//!       |p1−q1| = √(h² + (h−1)²) = √(2−√2), |p1−q2| = √((h+1)² + (h−1)² + 4) = √7,
//!       |p2−q1| = √(h² + h²) = 1,            |p2−q2| = √((h+1)² + h² + 4) = √(6+√2)
//!   t2: p1 = (h,h,0), p2 = (h+1, h, 0)
//!       1, √2 (as before), |p2| = √((h+1)² + h²) = √(2+√2),
//!       |p2−q2| = √((1−h)² + h² + 1) = √(3−√2)
//! Clamp: t1 → (π/2, 1) (θ̂1 stays at hi), t2 → (π/4, −1)
//!   t1: p1 = (0,1,0), p2 = (−sin 1, 1 + cos 1, 0)
//!       0, √5, 1, √((1 − sin 1)² + cos² 1 + 4) = √(6 − 2 sin 1)
//!   t2: p1 = (h,h,0), p2 = p1 + (cos φ, sin φ, 0), φ = π/4 − 1
//!       1, √2, |p2| = √(2 + 2 cos 1),
//!       |p2 − q2|² = 3 + 2h(sin φ − cos φ) = 3 − 2 sin 1
//! Weighted V does not depend on θ̂, so EJDM-JL's V is the unlimited one.

mod common;

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI, SQRT_2};

use common::{assert_near, Tolerance};
use mocap_retarget::backend::{cpu::Cpu, cpu_ref::CpuRef, Evaluator};
use mocap_retarget::fitness::{
    limit, FitnessKind, FitnessParams, JlMode, Problem, Terms, VelocityMode,
};
use mocap_retarget::mocap::{AngleMode, Features};
use mocap_retarget::robot::{Joint, Robot};
use mocap_retarget::Error;

const H: f64 = SQRT_2 / 2.0;
const W: [f64; 4] = [1.0, 1.0, 0.0, 2.0];

fn sqrt(x: f64) -> f64 {
    x.sqrt()
}

fn joint(lo: f64, hi: f64) -> Joint {
    Joint {
        d: 0.0,
        a: 1.0,
        alpha: 0.0,
        offset: 0.0,
        lo,
        hi,
        mass: 1.0,
        com: [0.0; 3],
        ..Default::default()
    }
}

/// The planar 2-link arm with the given limits per joint.
fn planar(limits: [(f64, f64); 2]) -> Robot {
    Robot {
        name: "planar2".into(),
        velocity_limit: None,
        acceleration_limit: None,
        joints: limits.iter().map(|&(lo, hi)| joint(lo, hi)).collect(),
        tip: None,
        assumed: vec![],
    }
}

fn robot() -> Robot {
    planar([(0.0, FRAC_PI_2), (-1.0, 1.0)])
}

fn features(pairs: Vec<(usize, usize)>) -> Features {
    Features {
        fps: 10.0,
        frames: 3,
        names: vec!["a".into(), "b".into()],
        parents: vec![None, Some(0)],
        pairs,
        angle_mode: AngleMode::Z,
        bias: false,
        scale: 1.0,
        q: vec![
            [1.0, 0.0, 0.0],
            [1.0, 3.0, 4.0],
            [0.0, 1.0, 0.0],
            [-1.0, 1.0, 2.0],
            [0.0, 0.0, 0.0],
            [SQRT_2, 0.0, 1.0],
        ],
        qd: vec![
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            [3.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
        ],
        theta: vec![0.0, 0.0, FRAC_PI_4, FRAC_PI_4, FRAC_PI_2, -FRAC_PI_4],
    }
}

fn paired() -> Features {
    features(vec![(0, 0), (1, 1)])
}

fn params(kind: FitnessKind) -> FitnessParams {
    FitnessParams {
        kind,
        ..Default::default()
    }
}

fn problem(kind: FitnessKind) -> Problem {
    Problem::new(robot(), paired(), params(kind)).unwrap()
}

// Hand values (see the module comment).
fn d_unlimited() -> [f64; 3] {
    [6.0 + sqrt(26.0), 3.0 + sqrt(5.0), 2.0 + 2.0 * SQRT_2]
}
fn v_weighted() -> [f64; 3] {
    [3.0 + sqrt(5.0), 4.0, 6.0]
}
fn v_kinematic() -> [f64; 3] {
    let a = 2.0 - SQRT_2;
    [
        sqrt(221.0) + sqrt(181.0) + sqrt(1061.0) + sqrt(981.0),
        5.0 * sqrt(a) + sqrt(25.0 * a + 1.0) + 5.0 * a + sqrt(25.0 * a * a + 1.0),
        sqrt((10.0 * H - 3.0).powi(2) + 100.0 * (H - 1.0).powi(2))
            + 10.0 * sqrt(a)
            + sqrt((10.0 * SQRT_2 + 7.0).powi(2) + 100.0)
            + 10.0 * sqrt(4.0 + 2.0 * SQRT_2),
    ]
}
fn e_pairs() -> [f64; 3] {
    [sqrt(26.0), 2.0, 2.0]
}
fn d_jl_scale() -> [f64; 3] {
    [
        6.0 + sqrt(26.0),
        sqrt(2.0 - SQRT_2) + sqrt(7.0) + 1.0 + sqrt(6.0 + SQRT_2),
        1.0 + SQRT_2 + sqrt(2.0 + SQRT_2) + sqrt(3.0 - SQRT_2),
    ]
}
fn d_jl_clamp() -> [f64; 3] {
    let (s1, c1) = 1f64.sin_cos();
    [
        6.0 + sqrt(26.0),
        sqrt(5.0) + 1.0 + sqrt(6.0 - 2.0 * s1),
        1.0 + SQRT_2 + sqrt(2.0 + 2.0 * c1) + sqrt(3.0 - 2.0 * s1),
    ]
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Asserts the reference, `cpu-ref` (1e-9) and `cpu` (1e-4 relative) all give `expected`.
fn check_all_backends(pr: &Problem, w: &[f64], expected: f64, what: &str) {
    assert_near(
        pr.fitness(w),
        expected,
        Tolerance::abs(1e-9),
        &format!("{what} Problem::fitness"),
    );
    let mut out = [0.0];
    CpuRef::new(pr.clone()).evaluate(w, &mut out).unwrap();
    assert_near(
        out[0],
        expected,
        Tolerance::abs(1e-9),
        &format!("{what} cpu-ref"),
    );
    Cpu::new(pr).unwrap().evaluate(w, &mut out).unwrap();
    assert_near(
        out[0],
        expected,
        Tolerance::rel(1e-4),
        &format!("{what} cpu"),
    );
}

fn check_terms(terms: &[Terms], d: [f64; 3], v: [f64; 3], e: [f64; 3], what: &str) {
    assert_eq!(terms.len(), 3, "{what}: one Terms per frame");
    for t in 0..3 {
        assert_near(
            terms[t].d,
            d[t],
            Tolerance::abs(1e-9),
            &format!("{what} D({t})"),
        );
        assert_near(
            terms[t].v,
            v[t],
            Tolerance::abs(1e-9),
            &format!("{what} V({t})"),
        );
        assert_near(
            terms[t].e,
            e[t],
            Tolerance::abs(1e-9),
            &format!("{what} E({t})"),
        );
    }
}

#[test]
fn joint_angles_are_w_times_theta() {
    let pr = problem(FitnessKind::Ejdm);
    let a = pr.joint_angles(&W);
    let want = [0.0, 0.0, FRAC_PI_2, FRAC_PI_2, FRAC_PI_4, -FRAC_PI_2];
    for (i, (&g, &e)) in a.iter().zip(&want).enumerate() {
        assert_near(g, e, Tolerance::abs(1e-15), &format!("θ̂[{i}]"));
    }
    assert_eq!(pr.genes(), 4);
    assert_eq!(pr.columns(), 2);
    assert_eq!(pr.markers(), 2);
    assert_eq!(pr.frames(), 3);
}

#[test]
fn joint_positions_of_planar_arm() {
    let pr = problem(FitnessKind::Ejdm);
    let p = pr.positions(&pr.joint_angles(&W));
    let want = [
        [1.0, 0.0, 0.0],
        [2.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [-1.0, 1.0, 0.0],
        [H, H, 0.0],
        [SQRT_2, 0.0, 0.0],
    ];
    for (i, (g, e)) in p.iter().zip(&want).enumerate() {
        for c in 0..3 {
            assert_near(g[c], e[c], Tolerance::abs(1e-12), &format!("p[{i}][{c}]"));
        }
    }
}

#[test]
fn frame_terms_weighted_match_hand_values() {
    let pr = problem(FitnessKind::Ejdm);
    check_terms(
        &pr.frame_terms(&W),
        d_unlimited(),
        v_weighted(),
        e_pairs(),
        "weighted",
    );
}

#[test]
fn frame_terms_kinematic_match_hand_values() {
    let mut p = params(FitnessKind::Ejdm);
    p.velocity = VelocityMode::Kinematic;
    let pr = Problem::new(robot(), paired(), p).unwrap();
    check_terms(
        &pr.frame_terms(&W),
        d_unlimited(),
        v_kinematic(),
        e_pairs(),
        "kinematic",
    );
}

#[test]
fn ejdm_weighted_is_mean_of_d_plus_v() {
    let pr = problem(FitnessKind::Ejdm);
    let (d, v) = (d_unlimited(), v_weighted());
    let want = mean(&[d[0] + v[0], d[1] + v[1], d[2] + v[2]]);
    // (6 + √26 + 3 + √5 + 3 + √5 + 4 + 2 + 2√2 + 6) / 3
    assert_near(
        want,
        (24.0 + sqrt(26.0) + 2.0 * sqrt(5.0) + 2.0 * SQRT_2) / 3.0,
        Tolerance::abs(1e-12),
        "hand sum",
    );
    check_all_backends(&pr, &W, want, "ejdm weighted");
}

#[test]
fn ejdm_velocity_weight_scales_v() {
    for lambda in [0.0, 0.25, 3.0] {
        let mut p = params(FitnessKind::Ejdm);
        p.velocity_weight = lambda;
        let pr = Problem::new(robot(), paired(), p).unwrap();
        let (d, v) = (d_unlimited(), v_weighted());
        let want = mean(&[
            d[0] + lambda * v[0],
            d[1] + lambda * v[1],
            d[2] + lambda * v[2],
        ]);
        check_all_backends(&pr, &W, want, &format!("ejdm λ={lambda}"));
    }
}

#[test]
fn ejdm_kinematic_is_mean_of_d_plus_v() {
    let mut p = params(FitnessKind::Ejdm);
    p.velocity = VelocityMode::Kinematic;
    let pr = Problem::new(robot(), paired(), p).unwrap();
    let (d, v) = (d_unlimited(), v_kinematic());
    let want = mean(&[d[0] + v[0], d[1] + v[1], d[2] + v[2]]);
    check_all_backends(&pr, &W, want, "ejdm kinematic");
}

#[test]
fn ejdm_jl_scale_mode() {
    let pr = problem(FitnessKind::EjdmJl);
    let a = pr.joint_angles(&W);
    // t0 untouched (θ̂1 == lo counts as inside), t1 both scaled (θ̂1 == hi counts as outside),
    // t2 only joint 2 scaled.
    let want = [0.0, 0.0, FRAC_PI_4, FRAC_PI_4, FRAC_PI_4, -FRAC_PI_4];
    for (i, (&g, &e)) in a.iter().zip(&want).enumerate() {
        assert_near(g, e, Tolerance::abs(1e-15), &format!("limited θ̂[{i}]"));
    }
    let (d, v) = (d_jl_scale(), v_weighted());
    check_terms(&pr.frame_terms(&W), d, v, e_pairs_scaled(), "jl scale");
    let want = mean(&[d[0] + v[0], d[1] + v[1], d[2] + v[2]]);
    check_all_backends(&pr, &W, want, "ejdm-jl scale");
}

/// E on the scale-limited angles: t1 |p1−q1| = √(2−√2), |p2−q2| = √(6+√2);
/// t2 |p1−q1| = 1, |p2−q2| = √(3−√2).
fn e_pairs_scaled() -> [f64; 3] {
    [
        sqrt(26.0),
        sqrt(2.0 - SQRT_2) + sqrt(6.0 + SQRT_2),
        1.0 + sqrt(3.0 - SQRT_2),
    ]
}

#[test]
fn ejdm_jl_scale_with_other_gamma() {
    // γ = 0 sends every out-of-limit angle to 0: t1 → (0, 0), t2 → (π/4, 0).
    // t1: p1 = (1,0,0), p2 = (2,0,0); q1 = (0,1,0), q2 = (−1,1,2):
    //     √2 + |(2,−1,−2)| = 3, |(2,−1,0)| = √5, |(3,−1,−2)| = √14
    // t2: p1 = (h,h,0), p2 = (2h, 2h, 0) = (√2, √2, 0); q1 = 0, q2 = (√2,0,1):
    //     1 + √2 + 2 + |(0, √2, −1)| = √3
    let mut p = params(FitnessKind::EjdmJl);
    p.jl_gamma = 0.0;
    let pr = Problem::new(robot(), paired(), p).unwrap();
    let d = [
        6.0 + sqrt(26.0),
        SQRT_2 + 3.0 + sqrt(5.0) + sqrt(14.0),
        3.0 + SQRT_2 + sqrt(3.0),
    ];
    let v = v_weighted();
    let want = mean(&[d[0] + v[0], d[1] + v[1], d[2] + v[2]]);
    check_all_backends(&pr, &W, want, "ejdm-jl γ=0");
}

#[test]
fn ejdm_jl_clamp_mode() {
    let mut p = params(FitnessKind::EjdmJl);
    p.jl_mode = JlMode::Clamp;
    let pr = Problem::new(robot(), paired(), p).unwrap();
    let a = pr.joint_angles(&W);
    let want = [0.0, 0.0, FRAC_PI_2, 1.0, FRAC_PI_4, -1.0];
    for (i, (&g, &e)) in a.iter().zip(&want).enumerate() {
        assert_near(g, e, Tolerance::abs(1e-15), &format!("clamped θ̂[{i}]"));
    }
    let (d, v) = (d_jl_clamp(), v_weighted());
    let want = mean(&[d[0] + v[0], d[1] + v[1], d[2] + v[2]]);
    check_all_backends(&pr, &W, want, "ejdm-jl clamp");
}

#[test]
fn ejdm_ignores_limits() {
    // Plain EJDM never applies limits, even with angles outside them.
    let pr = problem(FitnessKind::Ejdm);
    let want = [0.0, 0.0, FRAC_PI_2, FRAC_PI_2, FRAC_PI_4, -FRAC_PI_2];
    assert_eq!(pr.joint_angles(&W).len(), want.len());
    for (g, e) in pr.joint_angles(&W).iter().zip(want) {
        assert_near(*g, e, Tolerance::abs(1e-15), "unlimited θ̂");
    }
}

#[test]
fn limit_function_cases() {
    let (lo, hi) = (-1.0, 2.0);
    // inside
    assert_eq!(limit(0.5, lo, hi, 0.5, JlMode::Scale), 0.5);
    assert_eq!(limit(0.5, lo, hi, 0.5, JlMode::Clamp), 0.5);
    // v == lo is inside
    assert_eq!(limit(-1.0, lo, hi, 0.5, JlMode::Scale), -1.0);
    assert_eq!(limit(-1.0, lo, hi, 0.5, JlMode::Clamp), -1.0);
    // v == hi is outside: scaled once
    assert_eq!(limit(2.0, lo, hi, 0.5, JlMode::Scale), 1.0);
    assert_eq!(limit(2.0, lo, hi, 0.5, JlMode::Clamp), 2.0);
    // above hi
    assert_eq!(limit(4.0, lo, hi, 0.5, JlMode::Scale), 2.0);
    assert_eq!(limit(4.0, lo, hi, 0.5, JlMode::Clamp), 2.0);
    // "once": the scaled value may still lie outside
    assert_eq!(limit(10.0, lo, hi, 0.5, JlMode::Scale), 5.0);
    // below lo
    assert_eq!(limit(-3.0, lo, hi, 0.5, JlMode::Scale), -1.5);
    assert_eq!(limit(-3.0, lo, hi, 0.5, JlMode::Clamp), -1.0);
    assert_eq!(limit(-3.0, lo, hi, 0.25, JlMode::Scale), -0.75);
}

#[test]
fn bcdm_is_mean_d() {
    let pr = problem(FitnessKind::Bcdm);
    let want = mean(&d_unlimited());
    assert_near(
        want,
        (11.0 + sqrt(26.0) + sqrt(5.0) + 2.0 * SQRT_2) / 3.0,
        Tolerance::abs(1e-12),
        "hand sum",
    );
    check_all_backends(&pr, &W, want, "bcdm");
    // Velocity is excluded in both variants.
    let mut p = params(FitnessKind::Bcdm);
    p.velocity = VelocityMode::Kinematic;
    let pr = Problem::new(robot(), paired(), p).unwrap();
    check_all_backends(&pr, &W, want, "bcdm kinematic");
}

#[test]
fn euclidean_is_mean_e() {
    let pr = problem(FitnessKind::Euclidean);
    let want = mean(&e_pairs());
    assert_near(
        want,
        (4.0 + sqrt(26.0)) / 3.0,
        Tolerance::abs(1e-12),
        "hand sum",
    );
    check_all_backends(&pr, &W, want, "euclidean");
}

#[test]
fn euclidean_with_single_pair() {
    // Only (joint 2, marker 1): |p2 − q1| = 1, 1, √2.
    let pr = Problem::new(
        robot(),
        features(vec![(1, 0)]),
        params(FitnessKind::Euclidean),
    )
    .unwrap();
    check_all_backends(&pr, &W, (2.0 + SQRT_2) / 3.0, "euclidean single pair");
}

#[test]
fn bcdm_euclidean_is_mean_d_plus_e() {
    let pr = problem(FitnessKind::BcdmEuclidean);
    let (d, e) = (d_unlimited(), e_pairs());
    let want = mean(&[d[0] + e[0], d[1] + e[1], d[2] + e[2]]);
    assert_near(
        want,
        (15.0 + 2.0 * sqrt(26.0) + sqrt(5.0) + 2.0 * SQRT_2) / 3.0,
        Tolerance::abs(1e-12),
        "hand sum",
    );
    check_all_backends(&pr, &W, want, "bcdm-euclidean");
}

#[test]
fn population_evaluation_is_per_genome() {
    // Three genomes in one batch: W, the zero matrix and W again; each gets its own value.
    // Zero W: θ̂ = 0 every frame: p1 = (1,0,0), p2 = (2,0,0) throughout.
    //   D: t0 6 + √26; t1 |(1,−1,0)| = √2, |(2,−1,−2)| = 3, |(2,−1,0)| = √5, |(3,−1,−2)| = √14
    //      t2 1 + |(1−√2, 0, −1)| + 2 + |(2−√2, 0, −1)|
    // bcdm: mean D.
    let pr = problem(FitnessKind::Bcdm);
    let t2 = 3.0 + sqrt((1.0 - SQRT_2).powi(2) + 1.0) + sqrt((2.0 - SQRT_2).powi(2) + 1.0);
    let zero = (6.0 + sqrt(26.0) + SQRT_2 + 3.0 + sqrt(5.0) + sqrt(14.0) + t2) / 3.0;
    let w_val = mean(&d_unlimited());
    let genomes: Vec<f64> = W.iter().chain(&[0.0; 4]).chain(&W).copied().collect();
    let mut out = [0.0; 3];
    CpuRef::new(pr.clone())
        .evaluate(&genomes, &mut out)
        .unwrap();
    for (g, e) in out.iter().zip([w_val, zero, w_val]) {
        assert_near(*g, e, Tolerance::abs(1e-9), "cpu-ref batch");
    }
    Cpu::new(&pr).unwrap().evaluate(&genomes, &mut out).unwrap();
    for (g, e) in out.iter().zip([w_val, zero, w_val]) {
        assert_near(*g, e, Tolerance::rel(1e-4), "cpu batch");
    }
    // A shape mismatch is an error, not a panic.
    let mut short = [0.0; 2];
    assert!(CpuRef::new(pr.clone())
        .evaluate(&genomes, &mut short)
        .is_err());
    assert!(Cpu::new(&pr)
        .unwrap()
        .evaluate(&genomes, &mut short)
        .is_err());
}

#[test]
fn evaluate_reports_term_means() {
    let pr = problem(FitnessKind::Ejdm);
    let ev = pr.evaluate(&W);
    let (d, v, e) = (ev.terms.get("D"), ev.terms.get("V"), ev.terms.get("E"));
    assert_near(d, mean(&d_unlimited()), Tolerance::abs(1e-9), "mean_D");
    assert_near(v, mean(&v_weighted()), Tolerance::abs(1e-9), "mean_V");
    assert_near(e, mean(&e_pairs()), Tolerance::abs(1e-9), "mean_E");
    assert_near(ev.fitness, d + v, Tolerance::abs(1e-9), "fitness");
}

#[test]
fn metrics_with_pairs() {
    // Limits joint 1 [−0.1, 1], joint 2 [−1, 1] (no boundary values hit).
    let r = planar([(-0.1, 1.0), (-1.0, 1.0)]);
    let pr = Problem::new(r, paired(), params(FitnessKind::Ejdm)).unwrap();
    let m = pr.evaluate(&W).metrics;
    // Squared paired distances (m²): t0 0, 26; t1 0, 4; t2 1, 1 → 32 / 6 = 16/3 m².
    let mse = 16.0 / 3.0 * 1e6;
    assert_near(m.mse_pos_mm2, mse, Tolerance::rel(1e-12), "mse_pos_mm2");
    assert_near(
        m.rmse_pos_mm,
        mse.sqrt(),
        Tolerance::rel(1e-12),
        "rmse_pos_mm",
    );
    // (Σθ̂ − Σθ)²: t0 0; t1 (π − π/2)² = π²/4; t2 (−π/4 − π/4)² = π²/4 → mean π²/6.
    assert_near(
        m.mse_qom_rad2,
        PI * PI / 6.0,
        Tolerance::rel(1e-12),
        "mse_qom_rad2",
    );
    assert_near(
        m.max_abs_joint_rad,
        FRAC_PI_2,
        Tolerance::abs(1e-15),
        "max_abs_joint_rad",
    );
    // Joint 1: 0, π/2, π/4 → only π/2 > 1 → 1/3. Joint 2: 0, π/2, −π/2 → 2/3.
    assert_eq!(m.outside_limits.len(), 2);
    assert_near(
        m.outside_limits[0],
        1.0 / 3.0,
        Tolerance::abs(1e-15),
        "outside joint 1",
    );
    assert_near(
        m.outside_limits[1],
        2.0 / 3.0,
        Tolerance::abs(1e-15),
        "outside joint 2",
    );
}

#[test]
fn metrics_without_pairs_use_all_joint_marker_pairs() {
    let r = planar([(-0.1, 1.0), (-1.0, 1.0)]);
    let pr = Problem::new(r, features(vec![]), params(FitnessKind::Ejdm)).unwrap();
    let m = pr.evaluate(&W).metrics;
    // All (m, j) squared distances: t0 0, 25, 1, 26; t1 0, 5, 1, 4; t2 1, 2, 2, 1
    // → 68 / 12 = 17/3 m².
    let mse = 17.0 / 3.0 * 1e6;
    assert_near(m.mse_pos_mm2, mse, Tolerance::rel(1e-12), "mse_pos_mm2");
    assert_near(
        m.rmse_pos_mm,
        mse.sqrt(),
        Tolerance::rel(1e-12),
        "rmse_pos_mm",
    );
    assert_near(
        m.mse_qom_rad2,
        PI * PI / 6.0,
        Tolerance::rel(1e-12),
        "mse_qom_rad2",
    );
}

#[test]
fn metrics_use_limited_angles_for_ejdm_jl() {
    // Scale mode: θ̂ = (0,0), (π/4, π/4), (π/4, −π/4).
    let pr = problem(FitnessKind::EjdmJl);
    let m = pr.evaluate(&W).metrics;
    assert_near(
        m.max_abs_joint_rad,
        FRAC_PI_4,
        Tolerance::abs(1e-15),
        "max_abs_joint_rad",
    );
    // (Σθ̂ − Σθ)²: t0 0; t1 (π/2 − π/2)² = 0; t2 (0 − π/4)² = π²/16 → π²/48.
    assert_near(
        m.mse_qom_rad2,
        PI * PI / 48.0,
        Tolerance::rel(1e-12),
        "mse_qom_rad2",
    );
    // Paired squared distances: t0 0, 26; t1 2 − √2, 6 + √2; t2 1, 3 − √2 → (38 − √2) / 6.
    assert_near(
        m.mse_pos_mm2,
        (38.0 - SQRT_2) / 6.0 * 1e6,
        Tolerance::rel(1e-12),
        "mse_pos_mm2",
    );
    // Limited angles: joint 1 ∈ [0, π/2] always; joint 2 π/4 and −π/4 are inside [−1, 1].
    assert_eq!(m.outside_limits, vec![0.0, 0.0]);
}

/// Xyz features equivalent to the Z ones: every marker's three columns carry the same θ_j.
fn xyz_features() -> Features {
    let mut f = paired();
    f.angle_mode = AngleMode::Xyz;
    f.theta = f.theta.iter().flat_map(|&t| [t, t, t]).collect();
    f
}

/// 2 × 6 genome whose per-marker column sums are W = [[1, 1], [0, 2]].
const W_XYZ: [f64; 12] = [
    0.5, 0.25, 0.25, 2.0, -0.5, -0.5, //
    1.0, -2.0, 1.0, 0.5, 0.5, 1.0,
];

#[test]
fn xyz_velocity_weights_sum_three_columns() {
    let pr = Problem::new(robot(), xyz_features(), params(FitnessKind::Ejdm)).unwrap();
    assert_eq!(pr.columns(), 6);
    assert_eq!(pr.genes(), 12);
    assert_eq!(pr.velocity_weights(&W_XYZ), vec![1.0, 1.0, 0.0, 2.0]);
    // The Z-mode weights are W itself.
    let pz = problem(FitnessKind::Ejdm);
    assert_eq!(pz.velocity_weights(&W), W.to_vec());
    // Another xyz genome: columns 0..3 → marker 1, 3..6 → marker 2.
    let w: Vec<f64> = (1..=12).map(f64::from).collect();
    assert_eq!(
        pr.velocity_weights(&w),
        vec![6.0, 15.0, 24.0, 33.0] // 1+2+3, 4+5+6, 7+8+9, 10+11+12
    );
}

#[test]
fn xyz_fitness_matches_equivalent_z_problem() {
    // θ̂_m = Σ_j (Σ_c W_m,3j+c) θ_j = W θ, and the weighted V uses the same column sums,
    // so every term equals the Z problem's hand values.
    let pr = Problem::new(robot(), xyz_features(), params(FitnessKind::Ejdm)).unwrap();
    check_terms(
        &pr.frame_terms(&W_XYZ),
        d_unlimited(),
        v_weighted(),
        e_pairs(),
        "xyz",
    );
    let (d, v) = (d_unlimited(), v_weighted());
    let want = mean(&[d[0] + v[0], d[1] + v[1], d[2] + v[2]]);
    check_all_backends(&pr, &W_XYZ, want, "xyz ejdm");
    let pr = Problem::new(robot(), xyz_features(), params(FitnessKind::Bcdm)).unwrap();
    check_all_backends(&pr, &W_XYZ, mean(&d), "xyz bcdm");
}

fn param_error(r: mocap_retarget::Result<Problem>, name: &str) {
    match r {
        Err(Error::Parameter { name: n, .. }) => assert_eq!(n, name),
        other => panic!("expected a parameter error for `{name}`, got {other:?}"),
    }
}

#[test]
fn new_rejects_pair_fitness_without_pairs() {
    for kind in [FitnessKind::Euclidean, FitnessKind::BcdmEuclidean] {
        param_error(
            Problem::new(robot(), features(vec![]), params(kind)),
            "fitness",
        );
    }
    // The others accept a set without pairs.
    for kind in [FitnessKind::Ejdm, FitnessKind::EjdmJl, FitnessKind::Bcdm] {
        assert!(Problem::new(robot(), features(vec![]), params(kind)).is_ok());
    }
}

#[test]
fn new_rejects_pair_joint_beyond_dof() {
    // Joint index 2 (the third joint) on a 2-joint robot.
    param_error(
        Problem::new(robot(), features(vec![(2, 0)]), params(FitnessKind::Ejdm)),
        "markers",
    );
    param_error(
        Problem::new(
            robot(),
            features(vec![(0, 0), (5, 1)]),
            params(FitnessKind::Euclidean),
        ),
        "markers",
    );
    assert!(Problem::new(
        robot(),
        features(vec![(1, 1)]),
        params(FitnessKind::Euclidean)
    )
    .is_ok());
}

#[test]
fn new_rejects_non_finite_features() {
    let bad: [fn(&mut Features); 5] = [
        |f| f.theta[3] = f64::NAN,
        |f| f.q[2][1] = f64::NAN,
        |f| f.qd[5][2] = f64::NAN,
        |f| f.q[0][0] = f64::INFINITY,
        |f| f.theta[0] = f64::NEG_INFINITY,
    ];
    for (i, spoil) in bad.iter().enumerate() {
        let mut f = paired();
        spoil(&mut f);
        match Problem::new(robot(), f, params(FitnessKind::Ejdm)) {
            Err(Error::Data { .. }) => {}
            other => panic!("case {i}: expected a data error, got {other:?}"),
        }
    }
}

#[test]
fn new_rejects_bad_weights() {
    for (lambda, gamma, name) in [
        (-1.0, 0.5, "velocity-weight"),
        (f64::NAN, 0.5, "velocity-weight"),
        (1.0, -0.5, "jl-gamma"),
        (1.0, f64::INFINITY, "jl-gamma"),
    ] {
        let mut p = params(FitnessKind::EjdmJl);
        p.velocity_weight = lambda;
        p.jl_gamma = gamma;
        param_error(Problem::new(robot(), paired(), p), name);
    }
}

const KINDS: [FitnessKind; 5] = [
    FitnessKind::Ejdm,
    FitnessKind::EjdmJl,
    FitnessKind::Bcdm,
    FitnessKind::Euclidean,
    FitnessKind::BcdmEuclidean,
];

/// Genomes whose θ̂ or u_m are NaN or infinite in f64 (and so in f32).
const BAD: [[f64; 4]; 4] = [
    [f64::NAN, 1.0, 0.0, 2.0],
    [1.0, 1.0, 0.0, f64::INFINITY],
    [1.0, f64::NEG_INFINITY, 0.0, 2.0],
    // t1: θ̂1 = MAX·π/4 + MAX·π/4 overflows to +inf; in f32 MAX is already +inf.
    [f64::MAX, f64::MAX, 0.0, 2.0],
];

/// Evaluates [W, BAD...] with `eval` for every kind and velocity variant and asserts the bad
/// genomes get +∞ and W ranks best.
fn check_non_finite(backend: &str, eval: fn(&Problem, &[f64], &mut [f64])) {
    let mut failures = Vec::new();
    for kind in KINDS {
        for velocity in [VelocityMode::Weighted, VelocityMode::Kinematic] {
            let mut p = params(kind);
            p.velocity = velocity;
            let pr = Problem::new(robot(), paired(), p).unwrap();
            let genomes: Vec<f64> = W.iter().chain(BAD.iter().flatten()).copied().collect();
            let n = 1 + BAD.len();
            let mut out = vec![0.0; n];
            eval(&pr, &genomes, &mut out);
            assert!(
                out[0].is_finite(),
                "{backend} {kind:?} {velocity:?}: W is finite"
            );
            for (i, g) in BAD.iter().enumerate() {
                if out[i + 1] != f64::INFINITY {
                    failures.push(format!(
                        "{kind:?} {velocity:?} genome {g:?}: {} (W: {})",
                        out[i + 1],
                        out[0]
                    ));
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{backend}: non-finite genomes not ranked worst (+inf expected):\n{}",
        failures.join("\n")
    );
}

#[test]
fn non_finite_genomes_get_infinite_fitness_reference() {
    check_non_finite("Problem::fitness", |pr, g, out| {
        for (w, o) in g.chunks(pr.genes()).zip(out.iter_mut()) {
            *o = pr.fitness(w);
        }
    });
    check_non_finite("cpu-ref", |pr, g, out| {
        CpuRef::new(pr.clone()).evaluate(g, out).unwrap()
    });
    // Evaluation (fitness field) agrees.
    let pr = problem(FitnessKind::Ejdm);
    assert_eq!(pr.evaluate(&BAD[0]).fitness, f64::INFINITY);
}

#[test]
fn non_finite_genomes_get_infinite_fitness_cpu() {
    check_non_finite("cpu", |pr, g, out| {
        Cpu::new(pr).unwrap().evaluate(g, out).unwrap()
    });
}
