//! The per-frame mapping of §17: a results folder's W applied to one frame of markers as it
//! arrives, causally.
//!
//! Contract: on a take without gaps and without `--angle-filter`, [`Mapping::apply`] gives
//! for every frame the θ̂ that `Problem::joint_angles` gives offline for the same take, to
//! rounding (tests/live.rs checks it on the bundled walk). With the angle filter the live
//! filter is the causal [`LowPass`] (offline: zero-phase `filtfilt`); its difference from
//! the offline θ̂ is measured there and documented in docs/live.md.

use std::path::Path;

use crate::error::{Error, Result};
use crate::fitness::{limit, FitnessParams, Mapping as MappingKind};
use crate::mocap::features::frame_angles;
use crate::mocap::filter::LowPass;
use crate::mocap::markerset::Resolved;
use crate::mocap::{AngleMode, Format, MarkerSet, Motion, UpAxis};
use crate::results::{ResultFile, RunConfig, WeightsFile};
use crate::robot::Robot;

/// How long a missing marker keeps its last position before its frames are skipped, s.
pub const HOLD_S: f64 = 0.25;

/// What a results folder gives the live mapping: W and everything that turns markers into θ.
#[derive(Debug, Clone)]
pub struct Mapping {
    /// The folder it was loaded from (for messages and the report).
    pub source: String,
    pub marker_set: MarkerSet,
    pub robot: Robot,
    pub angles: AngleMode,
    pub bias: bool,
    /// The angle filter's cutoff (fraction of the source's Nyquist), run causally.
    pub angle_filter: Option<f64>,
    pub fitness: FitnessParams,
    /// The mounting plane the results were judged with (§10), m.
    pub floor: Option<f64>,
    /// W, row-major M × columns.
    pub weights: Vec<f64>,
    /// Columns of W (θ's entries, the bias's included).
    pub columns: usize,
}

impl Mapping {
    /// The mapping of a results folder (or its best.json) from `optimize` or `retarget`: its
    /// config.toml (marker set, robot, angle mode, bias, angle filter, fitness) and best.json's
    /// W. A free-mapping result has no W and is refused.
    pub fn load(path: &Path) -> Result<Mapping> {
        let (dir, best) = crate::retarget::weights_source(path)?;
        let config = RunConfig::read(&dir)?;
        if config.mapping == MappingKind::Free {
            return Err(Error::Data {
                context: dir.display().to_string(),
                what: "a free-mapping result (§15) is the trajectory of its own take; live needs \
                       a W (optimize without --mapping free)"
                    .into(),
            });
        }
        let f = config.features;
        let n = config.marker_set.markers.len();
        if n == 0 {
            return Err(Error::Data {
                context: dir.display().to_string(),
                what: format!(
                    "marker set `{}` has no members recorded (the `raw` set follows its take's \
                     labels); live needs a named marker set",
                    config.marker_set.name
                ),
            });
        }
        let human = match f.angles {
            AngleMode::Z => n,
            AngleMode::Xyz => 3 * n,
        };
        let columns = human + usize::from(f.bias);
        let robot = config.robot_definition.clone();
        let weights = WeightsFile::read_path(&best)?.matrix(robot.dof(), columns)?;
        Ok(Mapping {
            source: dir.display().to_string(),
            marker_set: config.marker_set.clone(),
            robot,
            angles: f.angles,
            bias: f.bias,
            angle_filter: f.angle_filter,
            fitness: config.fitness,
            floor: config.feasibility.floor,
            weights,
            columns,
        })
    }

    /// Binds the marker set to a source's labels (matched once, §17; `skeleton` as a
    /// [`Motion`]'s, for VMC bones) and starts the causal state at `fps` Hz.
    pub fn bind(
        &self,
        labels: &[String],
        skeleton: Option<Vec<Option<usize>>>,
        fps: f64,
    ) -> Result<Bound> {
        let probe = Motion {
            source: "live source".into(),
            format: Format::C3d,
            fps,
            first_frame: 0,
            file_units: "m".into(),
            file_up: UpAxis::Z,
            labels: labels.to_vec(),
            skeleton,
            frames: 0,
            positions: Vec::new(),
            analog: None,
            warnings: Vec::new(),
        };
        let resolved = self.marker_set.resolve(&probe, &vec![true; labels.len()])?;
        let human = self.columns - usize::from(self.bias);
        let filters = self
            .angle_filter
            .map(|c| vec![LowPass::new(c); human])
            .unwrap_or_default();
        Ok(Bound {
            mapping: self.clone(),
            resolved,
            last: vec![[f64::NAN; 3]; labels.len()],
            seen: vec![f64::NEG_INFINITY; labels.len()],
            virtual_m: Vec::new(),
            theta: vec![0.0; self.columns],
            filters,
        })
    }
}

/// What one frame gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Applied {
    /// θ̂ was written; `held` of the marker slots used were missing and held their last value.
    Mapped { held: usize },
    /// A marker the set needs was missing for longer than [`HOLD_S`] (or was never seen):
    /// no θ̂ for this frame.
    Skipped,
}

/// A mapping bound to one source's labels, with the causal state (held markers, filter).
#[derive(Debug, Clone)]
pub struct Bound {
    pub mapping: Mapping,
    pub resolved: Resolved,
    last: Vec<[f64; 3]>,
    seen: Vec<f64>,
    virtual_m: Vec<[f64; 3]>,
    theta: Vec<f64>,
    filters: Vec<LowPass>,
}

impl Bound {
    /// The robot's joints M.
    pub fn dof(&self) -> usize {
        self.mapping.robot.dof()
    }

    /// θ̂ of one frame of `markers` (the source's labels' positions in metres, z-up; NaN where
    /// missing) at source time `t_s`, into `out` (M entries).
    pub fn apply(&mut self, markers: &[[f64; 3]], t_s: f64, out: &mut [f64]) -> Applied {
        let mut held = 0;
        for slots in &self.resolved.slots {
            for &k in slots {
                let p = markers.get(k).copied().unwrap_or([f64::NAN; 3]);
                if p.iter().all(|c| c.is_finite()) {
                    self.last[k] = p;
                    self.seen[k] = t_s;
                } else if t_s - self.seen[k] <= HOLD_S + 1e-9 {
                    held += 1;
                } else {
                    return Applied::Skipped;
                }
            }
        }
        self.virtual_m.clear();
        for slots in &self.resolved.slots {
            let inv = 1.0 / slots.len() as f64;
            let mut v = [0.0; 3];
            for &k in slots {
                for (a, b) in v.iter_mut().zip(self.last[k]) {
                    *a += b * inv;
                }
            }
            self.virtual_m.push(v);
        }
        let human = self.theta.len() - usize::from(self.mapping.bias);
        frame_angles(
            &self.virtual_m,
            &self.resolved.parents,
            self.mapping.angles,
            &mut self.theta[..human],
        );
        for (x, f) in self.theta[..human].iter_mut().zip(&mut self.filters) {
            *x = f.step(*x);
        }
        if self.mapping.bias {
            self.theta[human] = 1.0;
        }
        let cols = self.mapping.columns;
        let p = &self.mapping.fitness;
        for (m, o) in out.iter_mut().enumerate() {
            let row = &self.mapping.weights[m * cols..(m + 1) * cols];
            *o = row.iter().zip(&self.theta).map(|(a, b)| a * b).sum();
        }
        if p.kind.limited() {
            for (o, j) in out.iter_mut().zip(&self.mapping.robot.joints) {
                let (lo, hi) = j.jl_range();
                *o = limit(*o, lo, hi, p.jl_gamma, p.jl_mode);
            }
        }
        Applied::Mapped { held }
    }
}
