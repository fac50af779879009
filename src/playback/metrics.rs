//! Playback metrics: finite-difference derivatives, tracking error and velocity/acceleration
//! limit checks (§9). Arrays are frame-major, `x[t * dof + i]`.

use serde::{Deserialize, Serialize};

/// Time derivative like `numpy.gradient`: central differences inside, one-sided at the ends,
/// times `fps` (§10's [`crate::feasibility::gradient`] at spacing 1/fps). A single frame has
/// derivative zero. Units: input unit per second.
pub fn gradient(x: &[f64], dof: usize, fps: f64) -> Vec<f64> {
    crate::feasibility::gradient(x, dof, 1.0 / fps)
}

/// Second time derivative: (x_{t+1} − 2x_t + x_{t−1})·fps² inside, the neighbouring value at
/// the two ends; zero for fewer than three frames. Units: input unit per second².
pub fn second_difference(x: &[f64], dof: usize, fps: f64) -> Vec<f64> {
    let frames = x.len() / dof.max(1);
    let mut out = vec![0.0; x.len()];
    if frames < 3 {
        return out;
    }
    for t in 1..frames - 1 {
        for i in 0..dof {
            out[t * dof + i] =
                (x[(t + 1) * dof + i] - 2.0 * x[t * dof + i] + x[(t - 1) * dof + i]) * fps * fps;
        }
    }
    for i in 0..dof {
        out[i] = out[dof + i];
        out[(frames - 1) * dof + i] = out[(frames - 2) * dof + i];
    }
    out
}

/// Tracking error of the simulated joint angles against the commanded ones, per joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackingError {
    /// Root mean square over frames of (simulated − commanded), rad.
    pub rms_rad: Vec<f64>,
    /// Largest |simulated − commanded| over frames, rad.
    pub max_rad: Vec<f64>,
    /// Frame (0-based) where `max_rad` occurs.
    pub max_frame: Vec<usize>,
}

impl TrackingError {
    /// Compares `simulated` with `commanded` (same shape, rad).
    pub fn compute(simulated: &[f64], commanded: &[f64], dof: usize) -> Self {
        let frames = commanded.len() / dof.max(1);
        let mut sq = vec![0.0; dof];
        let mut max_rad = vec![0.0; dof];
        let mut max_frame = vec![0; dof];
        for t in 0..frames {
            for i in 0..dof {
                let e = simulated[t * dof + i] - commanded[t * dof + i];
                sq[i] += e * e;
                if e.abs() > max_rad[i] {
                    max_rad[i] = e.abs();
                    max_frame[i] = t;
                }
            }
        }
        let rms_rad = sq
            .iter()
            .map(|s| (s / frames.max(1) as f64).sqrt())
            .collect();
        TrackingError {
            rms_rad,
            max_rad,
            max_frame,
        }
    }
}

/// Frames where |value| exceeds a limit, per joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LimitViolations {
    /// Per joint: the limit checked against (rad/s or rad/s²); `None` (not checked) for a
    /// joint without one.
    pub limit: Vec<Option<f64>>,
    /// Number of frames with |value| > limit, per joint.
    pub frames: Vec<usize>,
    /// First such frame (0-based), per joint; `None` when the joint never exceeds the limit.
    pub first_frame: Vec<Option<usize>>,
    /// Largest |value| over all frames, per joint, whether or not it exceeds the limit.
    pub peak: Vec<f64>,
    /// Frame (0-based) of `peak`, per joint.
    pub peak_frame: Vec<usize>,
}

impl LimitViolations {
    /// Checks `values` (frame-major, `dof` per frame) against each joint's `limit`.
    pub fn check(values: &[f64], dof: usize, limit: &[Option<f64>]) -> Self {
        let mut v = LimitViolations {
            limit: limit.to_vec(),
            frames: vec![0; dof],
            first_frame: vec![None; dof],
            peak: vec![0.0; dof],
            peak_frame: vec![0; dof],
        };
        for (k, x) in values.iter().enumerate() {
            let (t, i) = (k / dof, k % dof);
            let a = x.abs();
            if a > v.peak[i] {
                v.peak[i] = a;
                v.peak_frame[i] = t;
            }
            if limit[i].is_some_and(|l| a > l) {
                v.frames[i] += 1;
                v.first_frame[i].get_or_insert(t);
            }
        }
        v
    }

    /// Total number of (frame, joint) samples over the limit.
    pub fn total(&self) -> usize {
        self.frames.iter().sum()
    }
}

/// The four limit checks of §9: velocity and acceleration, commanded and simulated, all by
/// finite differences of the per-frame joint angles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Violations {
    /// |q̇*| against the velocity limit (rad/s).
    pub velocity_commanded: LimitViolations,
    /// |q̇| of the simulated angles against the velocity limit (rad/s).
    pub velocity_simulated: LimitViolations,
    /// |q̈*| against the acceleration limit (rad/s²).
    pub acceleration_commanded: LimitViolations,
    /// |q̈| of the simulated angles against the acceleration limit (rad/s²).
    pub acceleration_simulated: LimitViolations,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_is_exact_on_a_line_and_second_difference_on_a_parabola() {
        let fps = 10.0;
        let x: Vec<f64> = (0..6).map(|t| 0.5 * t as f64 / fps).collect();
        assert!(gradient(&x, 1, fps).iter().all(|v| (v - 0.5).abs() < 1e-12));
        let p: Vec<f64> = (0..6).map(|t| (t as f64 / fps).powi(2)).collect();
        assert!(second_difference(&p, 1, fps)
            .iter()
            .all(|v| (v - 2.0).abs() < 1e-9));
    }

    #[test]
    fn limit_check_counts_frames_and_peaks_per_joint() {
        let v = LimitViolations::check(&[1.0, -5.0, 3.0, 0.5, -4.0, 0.0], 2, &[Some(2.5); 2]);
        let unchecked = LimitViolations::check(&[9.0, 9.0], 2, &[None, Some(10.0)]);
        assert_eq!(unchecked.frames, vec![0, 0]);
        assert_eq!(v.frames, vec![2, 1]);
        assert_eq!(v.first_frame, vec![Some(1), Some(0)]);
        assert_eq!(v.peak, vec![4.0, 5.0]);
        assert_eq!(v.peak_frame, vec![2, 0]);
    }
}
