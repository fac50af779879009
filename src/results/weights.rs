//! A weights file: the `weights` matrix of a best.json (or of any JSON with that key) and,
//! when it has them, the problem it was optimised for, so that a W is never applied to a
//! marker set, angle mode or robot it was not made for.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::{parse_err, read_text};
use crate::error::{Error, Result};
use crate::fitness::{FitnessParams, Problem};
use crate::mocap::AngleMode;
use crate::robot::Robot;

/// The largest |W_ij| a weights file may hold.
pub const MAX_WEIGHT: f64 = 1e6;

/// What `evaluate --weights` and `retarget` read: the matrix, and the recorded problem where
/// the file is a best.json (every other key is ignored).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct WeightsFile {
    /// The file it was read from (for messages).
    #[serde(skip)]
    pub path: PathBuf,
    /// W, rows × columns as written.
    #[serde(default)]
    pub weights: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    pub marker_set: Option<String>,
    #[serde(default)]
    pub angles: Option<AngleMode>,
    #[serde(default)]
    pub robot: Option<Robot>,
    #[serde(default)]
    pub fitness: Option<FitnessParams>,
}

impl WeightsFile {
    /// Reads any JSON file with a top-level `weights` matrix.
    pub fn read_path(path: &Path) -> Result<WeightsFile> {
        let text = read_text(path)?;
        let mut file: WeightsFile = serde_json::from_str(&text).map_err(|e| parse_err(path, e))?;
        file.path = path.to_path_buf();
        if file.weights.is_none() {
            return Err(file.err("no top-level `weights` array".into()));
        }
        if let Some(robot) = &file.robot {
            robot
                .validate()
                .map_err(|e| file.err(format!("`robot`: {e}")))?;
        }
        Ok(file)
    }

    fn err(&self, what: String) -> Error {
        Error::Data {
            context: self.path.display().to_string(),
            what,
        }
    }

    /// W as a flat row-major `rows × cols` matrix, every entry finite and at most
    /// [`MAX_WEIGHT`] in magnitude.
    pub fn matrix(&self, rows: usize, cols: usize) -> Result<Vec<f64>> {
        let mat = self.weights.as_deref().unwrap_or_default();
        if mat.len() != rows {
            return Err(self.err(format!(
                "`weights` has {} rows but the robot has {rows} joints (L mismatch: need {rows} × \
                 {cols})",
                mat.len()
            )));
        }
        let mut w = Vec::with_capacity(rows * cols);
        for (i, row) in mat.iter().enumerate() {
            if row.len() != cols {
                return Err(self.err(format!(
                    "weights row {i} has {} columns but the marker set gives {cols} (L mismatch: \
                     need {rows} × {cols})",
                    row.len()
                )));
            }
            for (j, &x) in row.iter().enumerate() {
                if !x.is_finite() {
                    return Err(self.err(format!("weights[{i}][{j}] = {x} is not a finite number")));
                }
                if x.abs() > MAX_WEIGHT {
                    return Err(self.err(format!(
                        "weights[{i}][{j}] = {x} is larger than {MAX_WEIGHT:e} in magnitude (no \
                         mapping needs it; joint angles would be meaningless)"
                    )));
                }
                w.push(x);
            }
        }
        Ok(w)
    }

    /// W for `problem` (its genome shape).
    pub fn for_problem(&self, problem: &Problem) -> Result<Vec<f64>> {
        let (rows, cols) = problem.genome_shape();
        self.matrix(rows, cols)
    }

    /// Refuses a W recorded for another marker set (`set`), angle mode or kinematic chain
    /// than `problem`'s, even when the matrix shape happens to fit. Only the chain matters to
    /// W: limits, capsules and masses may be refined later without invalidating it.
    pub fn check_origin(&self, set: &str, problem: &Problem) -> Result<()> {
        if let Some(got) = self.marker_set.as_deref().filter(|g| *g != set) {
            return Err(self.err(format!(
                "W was optimised for marker_set \"{got}\" but this evaluation uses \"{set}\""
            )));
        }
        let want = problem.features.angle_mode;
        if let Some(got) = self.angles.filter(|g| *g != want) {
            let name = |a: AngleMode| serde_json::to_string(&a).unwrap_or_default();
            return Err(self.err(format!(
                "W was optimised for angles {} but this evaluation uses {}",
                name(got),
                name(want)
            )));
        }
        if let Some(recorded) = &self.robot {
            let p = &problem.robot;
            if recorded.kinematics() != p.kinematics() {
                return Err(self.err(format!(
                    "W was optimised for robot `{}` ({} joints), whose kinematic chain differs \
                     from this evaluation's robot `{}` ({} joints)",
                    recorded.name,
                    recorded.dof(),
                    p.name,
                    p.dof()
                )));
            }
        }
        Ok(())
    }
}
