//! [`ProblemSpec`]: everything that defines an optimised problem besides its data (the motion,
//! the marker set, the robot) and its optimiser: the features (§2–§4), the fitness (§6), the
//! §10 settings and ranking, and the mapping (§15). One set of defaults (each part's
//! `Default`) and one [`ProblemSpec::validate`]: the command line converts its flags into it, a
//! manifest's `[problem]` table deserialises into it (the flat spelling [`ProblemTable`],
//! one key per flag), [`crate::run::RunSpec`] carries it, and a retarget's overrides patch it.
//!
//! Not in it: the §14 retiming, which judges a trajectory after the optimisation (playback,
//! retarget and export take it), and the run plan (runs and seeds,
//! [`crate::optim::RunPlan`], which the driver holds).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::feasibility::{Constraints, FeasibilityParams};
use crate::fitness::{FitnessParams, JlMode, Mapping, Place, VelocityMode};
use crate::mocap::{AngleMode, FeatureOptions, RootMode, Scale};
use crate::optim::Ranking;

/// The problem's options, resolved.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(try_from = "ProblemTable", into = "ProblemTable")]
pub struct ProblemSpec {
    pub features: FeatureOptions,
    pub fitness: FitnessParams,
    pub feasibility: FeasibilityParams,
    /// How candidates are ranked (`--feasibility`).
    pub ranking: Ranking,
    /// W (linear) or θ̂ of every frame (free).
    pub mapping: Mapping,
    /// `--place auto`: the root offset optimised with the mapping (§16), from `--root-offset`.
    pub place: Place,
}

impl ProblemSpec {
    /// Every check that needs no data: the scale and angle filter, λ and γ finite and ≥ 0, the
    /// time scale and floor, ρ. The command line, manifests and config.toml go through it.
    pub fn validate(&self) -> Result<()> {
        self.features.validate()?;
        self.fitness.validate()?;
        self.feasibility.validate()?;
        if let Ranking::Penalty { rho } = self.ranking {
            Ranking::parse(&format!("penalty:{rho}"))?;
        }
        Ok(())
    }
}

/// A manifest's `[problem]` table: a [`ProblemSpec`] spelt as the command line spells it, one
/// key per flag (`feasibility` is the ranking, `no_floor` the absence of a floor). The fitness
/// and the mapping are grid axes, so they are not keys here. Missing keys take the defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProblemTable {
    pub angles: AngleMode,
    /// A number or `auto`.
    pub scale: String,
    pub root_mode: RootMode,
    pub smooth: bool,
    pub velocity: VelocityMode,
    pub velocity_weight: f64,
    pub jl_gamma: f64,
    pub jl_mode: JlMode,
    /// μ of the motion term (§16, as `--motion-weight`); absent: 0.
    #[serde(skip_serializing_if = "crate::fitness::is_zero")]
    pub motion_weight: f64,
    /// c of the motion term (§16, as `--motion-gain`); absent: 1.
    #[serde(skip_serializing_if = "crate::fitness::is_unit_gain")]
    pub motion_gain: f64,
    /// λ_S of the smoothness term (§16.3, as `--smooth`; `smooth` is the velocity filter);
    /// absent: 0.
    #[serde(skip_serializing_if = "crate::fitness::is_zero")]
    pub smooth_weight: f64,
    /// §10 ranking: `off`, `strict` or `penalty:ρ` (as `--feasibility`).
    pub feasibility: String,
    /// Kinds counted in G (as `--constraints`).
    pub constraints: String,
    /// k of §10 (as `--time-scale`).
    pub time_scale: f64,
    /// Mounting-plane height, m (as `--floor`); ignored with `no_floor`.
    pub floor: f64,
    /// No floor check (as `--no-floor`).
    pub no_floor: bool,
    /// θ low-pass cutoff (as `--angle-filter`); absent: off.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub angle_filter: Option<f64>,
    /// θ̂ = Wθ + b (as `--bias`).
    pub bias: bool,
    /// The performer's root relative to the robot's base, m (as `--root-offset`); absent: 0.
    #[serde(skip_serializing_if = "crate::mocap::features::is_zero_offset")]
    pub root_offset: [f64; 3],
    /// `auto`: the root offset optimised from `root_offset` (as `--place`, §16); absent: fixed.
    #[serde(skip_serializing_if = "is_fixed")]
    pub place: Place,
}

fn is_fixed(p: &Place) -> bool {
    *p == Place::Fixed
}

impl Default for ProblemTable {
    fn default() -> Self {
        ProblemSpec::default().into()
    }
}

impl From<ProblemSpec> for ProblemTable {
    fn from(p: ProblemSpec) -> ProblemTable {
        let (f, fit, feas) = (p.features, p.fitness, p.feasibility);
        let constraints = if feas.constraints == Constraints::default() {
            "all".to_string()
        } else {
            feas.constraints.names().join(",")
        };
        ProblemTable {
            angles: f.angles,
            scale: match f.scale {
                Scale::Auto => "auto".into(),
                Scale::Fixed(v) => v.to_string(),
            },
            root_mode: f.root_mode,
            smooth: f.smooth,
            velocity: fit.velocity,
            velocity_weight: fit.velocity_weight,
            jl_gamma: fit.jl_gamma,
            jl_mode: fit.jl_mode,
            motion_weight: fit.motion_weight,
            motion_gain: fit.motion_gain,
            smooth_weight: fit.smooth_weight,
            place: p.place,
            feasibility: p.ranking.name(),
            constraints,
            time_scale: feas.time_scale,
            floor: feas.floor.unwrap_or(0.0),
            no_floor: feas.floor.is_none(),
            angle_filter: f.angle_filter,
            bias: f.bias,
            root_offset: f.root_offset,
        }
    }
}

impl TryFrom<ProblemTable> for ProblemSpec {
    type Error = Error;

    /// Parses and validates, naming the key at fault.
    fn try_from(t: ProblemTable) -> Result<ProblemSpec> {
        let key = |name: &str, e: Error| Error::Experiment(format!("problem.{name}: {e}"));
        let spec = ProblemSpec {
            features: FeatureOptions {
                angles: t.angles,
                scale: t
                    .scale
                    .parse()
                    .map_err(|e: String| Error::Experiment(format!("problem.scale: {e}")))?,
                root_mode: t.root_mode,
                smooth: t.smooth,
                angle_filter: t.angle_filter,
                bias: t.bias,
                root_offset: t.root_offset,
            },
            fitness: FitnessParams {
                kind: FitnessParams::default().kind,
                velocity: t.velocity,
                velocity_weight: t.velocity_weight,
                jl_gamma: t.jl_gamma,
                jl_mode: t.jl_mode,
                motion_weight: t.motion_weight,
                motion_gain: t.motion_gain,
                smooth_weight: t.smooth_weight,
            },
            feasibility: FeasibilityParams {
                constraints: Constraints::parse(&t.constraints)
                    .map_err(|e| key("constraints", e))?,
                time_scale: t.time_scale,
                floor: (!t.no_floor).then_some(t.floor),
            },
            ranking: Ranking::parse(&t.feasibility).map_err(|e| key("feasibility", e))?,
            mapping: Mapping::default(),
            place: t.place,
        };
        spec.validate()
            .map_err(|e| Error::Experiment(format!("problem: {e}")))?;
        Ok(spec)
    }
}
