//! `demo`'s two problems and where their folders go.

use super::*;

/// The demo's results folder for `robot`: `results/demo` for the UR5 and `results/demo-<robot>`
/// for another (a preset's name, or a file's stem, in letters, digits, `.`, `_` and `-`), so
/// that demos of several robots do not replace one another.
pub fn demo_out_dir(robot: &str) -> PathBuf {
    if robot == "ur5" {
        return PathBuf::from("results/demo");
    }
    let stem = Path::new(robot)
        .file_stem()
        .map_or_else(|| robot.to_string(), |s| s.to_string_lossy().into_owned());
    let name: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    PathBuf::from(format!("results/demo-{name}"))
}

/// μ of the demo's executable mapping (§16): full20 EJDM's D + V is about 135 on the bundled
/// walk, mean K about 0.2–0.4 m²/s², so K counts from μ of a few tens.
pub const DEMO_MOTION_WEIGHT: f64 = 100.0;

/// `demo`'s two problems on `motion` (the bundled HDM05 walk): the thesis mapping (full20,
/// EJDM, the GA of §7, ranked by f alone) and an executable one.
pub fn demo_specs(motion: PathBuf, robot: &str, backend: BackendKind) -> (RunSpec, RunSpec) {
    let spec = RunSpec {
        motion,
        load: LoadOptions::default(),
        markers: "full20".into(),
        robot: robot.into(),
        robot_options: Default::default(),
        // EJDM, ranked by f alone: the thesis (every default).
        problem: ProblemSpec::default(),
        optimizer: OptimizerConfig::Ga(crate::optim::GaConfig::default()),
        plan: RunPlan::default(),
        backend,
        checkpoint_every: 0,
        init_from: None,
    };
    // The same motion and fitness, executable on the UR5 (§10), keeping the motion (§16): the
    // affine map from the home pose, θ low-passed at 0.1 Nyquist, checked at half speed, Deb's
    // feasibility rules, the performer placed by the search (--place auto) and the motion term
    // at μ = 100 (D + V sum over 6 × 20 pairs, so K needs a weight of that order to count),
    // CMA-ES with a small initial step. Measured on the bundled walk (cpu, one run): tracking
    // (f without μK) 135.8 with G = 0, path ratio 0.71 and speed correlation 0.87, follow
    // 1.04× the performer — where the same route without placement and K kept 139.0, 0.39,
    // 0.68 (μ = 1 or 3 changes nothing at this scale; 30: 0.57 / 0.86; 300: 0.68 / 0.88).
    let executable = RunSpec {
        problem: ProblemSpec {
            features: FeatureOptions {
                angle_filter: Some(0.1),
                bias: true,
                ..Default::default()
            },
            fitness: crate::fitness::FitnessParams {
                motion_weight: DEMO_MOTION_WEIGHT,
                ..Default::default()
            },
            feasibility: FeasibilityParams {
                time_scale: 2.0,
                ..Default::default()
            },
            ranking: Ranking::Strict,
            place: crate::fitness::Place::Auto,
            ..ProblemSpec::default()
        },
        optimizer: OptimizerConfig::Cmaes(crate::optim::CmaesConfig {
            sigma0: 0.05,
            evals: 6000,
            ..Default::default()
        }),
        plan: RunPlan { runs: 1, seed: 0 },
        ..spec.clone()
    };
    (spec, executable)
}
