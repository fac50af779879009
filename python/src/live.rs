//! `mr.Mapping` and `mr.Limiter`: the live path (§17) frame by frame, as GMR's
//! `retarget(frame)` is used — a results folder's W on one frame of markers, and the online
//! limiter that turns its θ̂ into commands within the arm's limits.

use std::path::PathBuf;

use mocap_retarget::live;
use mocap_retarget::robot::Robot;
use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::{bad, convert, py_err};

/// A results folder's W applied to one frame of markers at a time, causally (§17): the
/// marker set matched once to `labels`, θ low-passed by the causal form of the recorded angle
/// filter, θ̂ = Wθ (+ b), a missing marker (NaN) holding its last position for 0.25 s.
#[pyclass(module = "mocap_retarget", unsendable)]
pub struct Mapping {
    bound: live::Bound,
    labels: usize,
    fps: f64,
    t: Option<f64>,
}

#[pymethods]
impl Mapping {
    /// `Mapping(results_dir, labels, fps=120.0)`: `labels` are the source's marker names in
    /// the order `apply` receives them; `fps` spaces frames given no time.
    #[new]
    #[pyo3(signature = (results_dir, labels, fps = 120.0))]
    fn new(results_dir: PathBuf, labels: Vec<String>, fps: f64) -> PyResult<Mapping> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(bad(format!("fps = {fps}: must be a positive number")));
        }
        let mapping = live::Mapping::load(&results_dir).map_err(py_err)?;
        let bound = mapping.bind(&labels, None, fps).map_err(py_err)?;
        Ok(Mapping {
            bound,
            labels: labels.len(),
            fps,
            t: None,
        })
    }

    /// θ̂ (rad, float64 (M,)) of one frame: `markers` float64 (K, 3), metres, z-up, in the
    /// order of `labels`, NaN where a marker is missing; `t` its time in s (default: the last
    /// frame's + 1/fps). None when a marker the set needs has been missing for over 0.25 s.
    #[pyo3(signature = (markers, t = None))]
    fn apply(
        &mut self,
        py: Python<'_>,
        markers: &Bound<'_, PyAny>,
        t: Option<f64>,
    ) -> PyResult<Option<PyObject>> {
        let array = markers.downcast::<PyArrayDyn<f64>>().map_err(|_| {
            bad(format!(
                "markers must be a float64 numpy array of shape ({}, 3) (use np.asarray(markers, dtype=np.float64))",
                self.labels
            ))
        })?;
        if array.shape() != [self.labels, 3] {
            return Err(bad(format!(
                "markers has shape {:?}; expected ({}, 3): one row per label given to Mapping",
                array.shape(),
                self.labels
            )));
        }
        let ro = array.readonly();
        let flat = ro
            .as_slice()
            .map_err(|e| bad(format!("markers: {e} (pass np.ascontiguousarray(markers))")))?;
        let rows: Vec<[f64; 3]> = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let t = t.unwrap_or_else(|| self.t.map_or(0.0, |p| p + 1.0 / self.fps));
        if !t.is_finite() || self.t.is_some_and(|p| t < p) {
            return Err(bad(format!(
                "t = {t}: must be finite and not before the last frame's"
            )));
        }
        self.t = Some(t);
        let mut out = vec![0.0; self.bound.dof()];
        Ok(match self.bound.apply(&rows, t, &mut out) {
            live::Applied::Mapped { .. } => Some(convert::vec1(py, out)),
            live::Applied::Skipped => None,
        })
    }

    /// The robot's joint names (θ̂'s order).
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.bound.mapping.robot.joint_names()
    }

    /// The robot's name.
    #[getter]
    fn robot(&self) -> String {
        self.bound.mapping.robot.name.clone()
    }

    /// The angle filter's cutoff (fraction of Nyquist, run causally), or None.
    #[getter]
    fn angle_filter(&self) -> Option<f64> {
        self.bound.mapping.angle_filter
    }
}

/// The online limiter (§17): each `step` plans a jerk-limited trajectory from the commanded
/// state toward the target within vmax, amax, jmax (× margin) and the position limits, and
/// returns the next command; a target whose pose meets the floor or another link is not
/// followed (the arm decelerates and holds).
#[pyclass(module = "mocap_retarget", unsendable)]
pub struct Limiter {
    inner: live::Limiter,
    dof: usize,
}

#[pymethods]
impl Limiter {
    /// `Limiter(robot, rate=500.0, margin=1.0, floor=0.0, start=None)`: `robot` a results
    /// folder (its robot and floor), a preset or a robot file; `floor=None`: no floor check;
    /// `start`: the joint positions it starts at rest at (default: the robot's home).
    #[new]
    #[pyo3(signature = (robot, rate = 500.0, margin = 1.0, floor = Some(0.0), start = None))]
    fn new(
        robot: &str,
        rate: f64,
        margin: f64,
        floor: Option<f64>,
        start: Option<Vec<f64>>,
    ) -> PyResult<Limiter> {
        let path = std::path::Path::new(robot);
        let (robot, floor) = if path.is_dir() {
            let m = live::Mapping::load(path).map_err(py_err)?;
            (m.robot, m.floor)
        } else {
            (Robot::load(robot).map_err(py_err)?, floor)
        };
        let start = start.unwrap_or_else(|| robot.joints.iter().map(|j| j.home).collect());
        let inner = live::Limiter::new(&robot, rate, margin, floor, &start).map_err(py_err)?;
        Ok(Limiter {
            inner,
            dof: robot.dof(),
        })
    }

    /// One control cycle toward `target` (rad, (M,)) moving at `velocity` (rad/s, default
    /// 0); None decelerates and holds. Returns the command's positions (M,).
    #[pyo3(signature = (target = None, velocity = None))]
    fn step(
        &mut self,
        py: Python<'_>,
        target: Option<Vec<f64>>,
        velocity: Option<Vec<f64>>,
    ) -> PyResult<PyObject> {
        let v = velocity.unwrap_or_else(|| vec![0.0; self.dof]);
        for (name, x) in [("target", target.as_deref()), ("velocity", Some(&v[..]))] {
            if let Some(x) = x {
                if x.len() != self.dof || x.iter().any(|a| !a.is_finite()) {
                    return Err(bad(format!(
                        "{name} must be {} finite numbers, one per joint",
                        self.dof
                    )));
                }
            }
        }
        self.inner.step(target.as_deref().map(|p| (p, &v[..])));
        Ok(convert::vec1(py, self.inner.position().to_vec()))
    }

    /// The commanded velocity now (rad/s).
    #[getter]
    fn velocity(&self, py: Python<'_>) -> PyObject {
        convert::vec1(py, self.inner.velocity().to_vec())
    }

    /// The commanded acceleration now (rad/s²).
    #[getter]
    fn acceleration(&self, py: Python<'_>) -> PyObject {
        convert::vec1(py, self.inner.acceleration().to_vec())
    }

    /// Counts of refused targets, brakes, held cycles and planner fallbacks.
    #[getter]
    fn events(&self, py: Python<'_>) -> PyResult<PyObject> {
        convert::to_py(py, &self.inner.events)
    }
}
