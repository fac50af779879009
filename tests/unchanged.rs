//! Contract: the terms of §16 change nothing while they are off. With μ = 0 (no motion term) and
//! o = 0 (no root offset) f, ∇f, G, the term means and the §6 metrics of fixed genomes are,
//! bit for bit, what the code gave before §16 existed (the constants below were printed by
//! commit 5735d4a with `UNCHANGED_PRINT=1 cargo test --release --test unchanged -- --nocapture`),
//! in `cpu-ref` (f64) and `cpu` (f32 kernels), for the weighted and the kinematic V and for the
//! free mapping. A change that moves any of these numbers must say why here.

mod common;

use mocap_retarget::backend::cpu::Cpu;
use mocap_retarget::backend::{Evaluator, GradientEvaluator, Gradients};
use mocap_retarget::feasibility::FeasibilityParams;
use mocap_retarget::fitness::{FitnessKind, FitnessParams, Mapping, Problem, VelocityMode};
use mocap_retarget::mocap::FeatureOptions;

/// An order-dependent hash of the bits of `v`.
fn bits(v: &[f64]) -> u64 {
    v.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, x| {
        (h ^ x.to_bits()).wrapping_mul(0x0100_0000_01b3)
    })
}

/// (name, problem, genomes' range) of every case.
fn cases() -> Vec<(&'static str, Problem, f64)> {
    let p = |kind, velocity| FitnessParams {
        kind,
        velocity,
        ..FitnessParams::default()
    };
    let walk = "85_02.c3d";
    let cut = |pr: Problem| {
        common::first_frames(pr, 400)
            .with_feasibility(FeasibilityParams::default())
            .unwrap()
    };
    vec![
        (
            "ejdm weighted full20",
            cut(common::problem(
                walk,
                "full20",
                p(FitnessKind::Ejdm, VelocityMode::Weighted),
                FeatureOptions::default(),
            )),
            0.8,
        ),
        (
            "ejdm kinematic full7",
            cut(common::problem(
                walk,
                "full7",
                p(FitnessKind::Ejdm, VelocityMode::Kinematic),
                FeatureOptions::default(),
            )),
            0.8,
        ),
        (
            "euclidean arm4",
            cut(common::problem(
                walk,
                "arm4",
                p(FitnessKind::Euclidean, VelocityMode::Weighted),
                FeatureOptions::default(),
            )),
            0.8,
        ),
        (
            "free ejdm kinematic arm4",
            cut(common::problem(
                walk,
                "arm4",
                p(FitnessKind::Ejdm, VelocityMode::Kinematic),
                FeatureOptions::default(),
            ))
            .with_mapping(Mapping::Free)
            .unwrap(),
            1.5,
        ),
    ]
}

/// Every number of a case, as hashes of their bits: reference f, ∇f, G, ∇G, the term means
/// D, V, E and the metrics; the `cpu` kernels' f and ∇f.
fn fingerprint(pr: &Problem, range: f64) -> [u64; 6] {
    let count = 3;
    let genomes = common::random_genomes(count, pr.genes(), 41, -range, range);
    let mut f_ref = Vec::new();
    let mut g_ref = Vec::new();
    let mut means = Vec::new();
    for w in genomes.chunks(pr.genes()) {
        let grad = pr.gradient(w, true);
        f_ref.push(pr.fitness(w));
        f_ref.push(grad.f);
        g_ref.extend(&grad.df);
        g_ref.push(grad.g);
        g_ref.extend(&grad.dg);
        let e = pr.evaluate(w);
        for name in ["D", "V", "E"] {
            means.push(e.terms.get(name));
        }
        let m = &e.metrics;
        means.extend([
            m.mse_pos_mm2,
            m.mse_qom_rad2,
            m.max_abs_joint_rad,
            m.motion_path_ratio,
            m.motion_speed_corr,
            e.feasibility.g,
        ]);
    }
    let (mut f_cpu, mut g_cpu) = (vec![0.0; count], Gradients::new(count, pr.genes()));
    if pr.mapping == Mapping::Linear {
        let mut cpu = Cpu::new(pr).unwrap();
        cpu.evaluate(&genomes, &mut f_cpu).unwrap();
        cpu.gradients(&genomes, true, &mut g_cpu).unwrap();
    }
    [
        bits(&f_ref),
        bits(&g_ref),
        bits(&means),
        bits(&f_cpu),
        bits(&g_cpu.df),
        bits(&g_cpu.dg),
    ]
}

/// Printed by 5735d4a (before §16), see the header.
const BEFORE: &[(&str, [u64; 6])] = &[
    (
        "ejdm weighted full20",
        [
            0xfeb567739b7498ee,
            0xe8f210c688f0bc65,
            0x75b1298b44560966,
            0xed0e8ff5650e43d6,
            0xd19f46bac5583c0b,
            0x3d8e5cbffdf3c56e,
        ],
    ),
    (
        "ejdm kinematic full7",
        [
            0x4699a82eebc4d542,
            0xeb2795796fbe1d2,
            0x72f83008a30c51a0,
            0xc72ea83751290dc0,
            0x1201c9d89fd3559d,
            0x6f6a15a904674423,
        ],
    ),
    (
        "euclidean arm4",
        [
            0xd189ad41469a97c2,
            0xb6113bb961b3bf67,
            0x49a175db7ebc15c9,
            0x8f6a32503ea8ba6f,
            0xfd4d0d04ca73bec5,
            0x9b3307fe7fe6b6a6,
        ],
    ),
    (
        "free ejdm kinematic arm4",
        [
            0x3412ab47e01fad20,
            0x5e2caf9e24d0a48a,
            0xbd7dd549d5d1e576,
            0xd94d12186c0f2fb7,
            0x5e9d3c4295cf25a5,
            0x5e9d3c4295cf25a5,
        ],
    ),
];

#[test]
fn with_the_new_terms_off_every_number_is_what_it_was() {
    let print = std::env::var_os("UNCHANGED_PRINT").is_some();
    for (name, pr, range) in cases() {
        let got = fingerprint(&pr, range);
        if print {
            println!("    (\"{name}\", {got:#x?}),");
            continue;
        }
        let want = BEFORE
            .iter()
            .find(|(n, _)| *n == name)
            .unwrap_or_else(|| panic!("no recorded numbers for {name}"))
            .1;
        let parts = [
            "f",
            "∇f, G, ∇G",
            "term means, metrics",
            "cpu f",
            "cpu ∇f",
            "cpu ∇G",
        ];
        for (k, part) in parts.iter().enumerate() {
            assert_eq!(got[k], want[k], "{name}: {part} changed");
        }
    }
}
