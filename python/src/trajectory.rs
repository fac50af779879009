//! `mr.retarget` (a W applied to another take, §11), `mr.export` (the retimed samples a
//! controller runs, §14) and `mr.playback`: [`Trajectory`].

use std::path::PathBuf;

use mocap_retarget::export::{self, Ending, ExportFormat, Retime, RetimeOptions};
use mocap_retarget::feasibility;
use mocap_retarget::results::RetargetSummary;
use mocap_retarget::retarget::Overrides;
use mocap_retarget::robot::Robot;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert;
use crate::motion::Motion;
use crate::problem::choice;
use crate::py_err;
use crate::run::{load_result, RunResult};

/// A W applied to another take (§11): joint angles, the fitness and §10 report of the
/// frames, and the §14 report and verdict of the retimed samples.
#[pyclass(module = "mocap_retarget", frozen)]
pub struct Trajectory {
    robot: Robot,
    angles: Vec<f64>,
    fps: f64,
    floor: Option<f64>,
    summary: RetargetSummary,
}

#[pymethods]
impl Trajectory {
    /// Joint angles per frame, float64 (T, M), rad.
    #[getter]
    fn angles(&self, py: Python<'_>) -> PyResult<PyObject> {
        let m = self.robot.dof();
        convert::array(py, self.angles.clone(), &[self.angles.len() / m.max(1), m])
    }
    /// The same as `angles` (the name a `RunResult` uses).
    #[getter]
    fn trajectory(&self, py: Python<'_>) -> PyResult<PyObject> {
        self.angles(py)
    }
    /// Frame rate, Hz.
    #[getter]
    fn fps(&self) -> f64 {
        self.fps
    }
    /// The robot's joint names.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.robot.joint_names()
    }
    /// f of W on this take (the f64 reference).
    #[getter]
    fn fitness(&self) -> f64 {
        self.summary.fitness
    }
    /// The §10 report of the frames, a dict.
    #[getter]
    fn feasibility(&self, py: Python<'_>) -> PyResult<PyObject> {
        convert::to_py(py, &self.summary.feasibility)
    }
    /// The verdict of the retimed samples (what `retarget` prints last).
    #[getter]
    fn verdict(&self) -> String {
        self.summary.verdict.clone()
    }
    /// The verdict of the frames before retiming.
    #[getter]
    fn frames_verdict(&self) -> String {
        self.summary.frames_verdict.clone()
    }
    /// The §14 report of the retimed samples, a dict.
    #[getter]
    fn retime(&self, py: Python<'_>) -> PyResult<PyObject> {
        convert::to_py(py, &self.summary.retime)
    }
    /// What `retarget --json` prints (its summary.json), a dict.
    #[getter]
    fn summary(&self, py: Python<'_>) -> PyResult<PyObject> {
        convert::to_py(py, &self.summary)
    }
    fn __repr__(&self) -> String {
        format!(
            "<mocap_retarget.Trajectory {} frames on {}, fitness {:.6}; {}>",
            self.angles.len() / self.robot.dof().max(1),
            self.robot.name,
            self.summary.fitness,
            self.summary.verdict
        )
    }
}

/// Applies the W of `result` (a `RunResult`, or a results folder's path) to `motion` (a
/// `Motion` or a path) with the marker set, robot and options it was optimised with, as the
/// CLI's `retarget` does (without writing a folder). `retime`, `margin`: the §14 time law of
/// the samples the verdict judges; `time_scale`, `constraints`, `floor` (m) or `no_floor`
/// override the recorded §10 settings.
#[pyfunction]
#[pyo3(signature = (motion, result, *, retime="follow", margin=1.0, time_scale=None,
    constraints=None, floor=None, no_floor=false, markers=None))]
#[allow(clippy::too_many_arguments)]
pub fn retarget(
    py: Python<'_>,
    motion: &Bound<'_, PyAny>,
    result: &Bound<'_, PyAny>,
    retime: &str,
    margin: f64,
    time_scale: Option<f64>,
    constraints: Option<&str>,
    floor: Option<f64>,
    no_floor: bool,
    markers: Option<&str>,
) -> PyResult<Trajectory> {
    let owned;
    let result: &RunResult = match result.downcast::<RunResult>() {
        Ok(r) => r.get(),
        Err(_) => {
            let folder: PathBuf = result.extract().map_err(|_| {
                pyo3::exceptions::PyTypeError::new_err(
                    "result must be a mocap_retarget.RunResult or a results folder's path",
                )
            })?;
            owned = load_result(py, folder)?;
            &owned
        }
    };
    let (path, load) = match motion.downcast::<Motion>() {
        Ok(m) => (m.get().path.clone(), m.get().load.clone()),
        Err(_) => {
            let path: PathBuf = motion.extract().map_err(|_| {
                pyo3::exceptions::PyTypeError::new_err(
                    "motion must be a mocap_retarget.Motion (mr.load(path)) or a file path",
                )
            })?;
            (path, Default::default())
        }
    };
    let mode = Retime::parse(retime).map_err(py_err)?;
    let mut config = result.config.clone();
    Overrides {
        markers: markers.map(str::to_string),
        time_scale,
        constraints: constraints
            .map(feasibility::Constraints::parse)
            .transpose()
            .map_err(py_err)?,
        floor: if no_floor {
            Some(None)
        } else {
            floor.map(Some)
        },
        ..Overrides::default()
    }
    .apply(&mut config)
    .map_err(py_err)?;
    config.feasibility.validate().map_err(py_err)?;
    config.load = load;
    let w = result.weights_flat();
    let weights_from = result.folder.as_ref().map_or_else(
        || "(mr.optimize result)".into(),
        |f| f.join("best.json").display().to_string(),
    );
    py.allow_threads(|| {
        let a = mocap_retarget::retarget::apply(
            &config,
            Some(&path),
            |_| Ok(w),
            mode,
            margin,
            weights_from,
        )?;
        Ok(Trajectory {
            robot: a.problem.robot.clone(),
            fps: a.problem.features.fps,
            angles: a.angles,
            floor: config.feasibility.floor,
            summary: a.summary,
        })
    })
    .map_err(py_err)
}

/// The retimed samples a controller runs (§14), as `export-trajectory` computes them, from a
/// `RunResult` or a `Trajectory`: a dict of `time_s` (N,), `performer_s` (N,), `positions`,
/// `velocities`, `accelerations` (N, M), `report` (the §14 report), `verdict`, `refused` (the
/// failing checks) and `joint_names`. `rate` Hz (default: the motion's), `retime` `follow`,
/// `uniform:K`, `uniform:auto` or `none`, `margin` the fraction of vmax/amax. With `format`
/// (`csv`, `json`, `ros2`, `urscript`) the dict also holds the file's `text`; like the CLI,
/// that refuses samples the arm cannot execute unless `force=True`.
#[pyfunction]
#[pyo3(signature = (source, rate=None, retime="follow", *, margin=1.0, format=None,
    lead_in=None, lookahead=0.1, gain=300.0, force=false))]
#[pyo3(name = "export")]
#[allow(clippy::too_many_arguments)]
pub fn export_samples<'py>(
    py: Python<'py>,
    source: &Bound<'py, PyAny>,
    rate: Option<f64>,
    retime: &str,
    margin: f64,
    format: Option<&str>,
    lead_in: Option<f64>,
    lookahead: f64,
    gain: f64,
    force: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let (robot, angles, fps, floor) = if let Ok(r) = source.downcast::<RunResult>() {
        let r = r.get();
        (
            r.config.robot_definition.clone(),
            r.trajectory.angles.clone(),
            r.trajectory.fps(),
            r.config.feasibility.floor,
        )
    } else if let Ok(t) = source.downcast::<Trajectory>() {
        let t = t.get();
        (t.robot.clone(), t.angles.clone(), t.fps, t.floor)
    } else {
        return Err(pyo3::exceptions::PyTypeError::new_err(
            "source must be a mocap_retarget.RunResult (mr.optimize) or Trajectory (mr.retarget)",
        ));
    };
    let mode = Retime::parse(retime).map_err(py_err)?;
    let format = format
        .map(|f| choice::<ExportFormat>("format", f))
        .transpose()?;
    // With a format: the CLI's export, its checks and refusals included (one definition,
    // `export::export_samples`); without: the retimed samples as they are.
    let (r, text) = match format {
        Some(format) => {
            let job = export::ExportJob {
                format,
                retime: mode,
                rate,
                margin,
                lead_in,
                servo: export::Servo {
                    lookahead_s: lookahead,
                    gain,
                },
                force,
            };
            let done = py
                .allow_threads(|| {
                    let mut done =
                        export::export_samples(&robot, &angles, fps, floor, &job, "mr.export")?;
                    mocap_retarget::results::judge_torque(&robot, &mut done, force, "mr.export")?;
                    Ok(done)
                })
                .map_err(py_err)?;
            (done.retimed, Some(done.text))
        }
        None => {
            let opts = RetimeOptions {
                mode,
                rate_hz: rate.unwrap_or(fps),
                margin,
                floor,
                ending: Ending::Exact,
            };
            let r = py
                .allow_threads(|| export::retime(&robot, &angles, fps, &opts))
                .map_err(py_err)?;
            (r, None)
        }
    };
    let refused = r.report.refusals();
    let s = &r.samples;
    let n = s.len();
    let d = PyDict::new(py);
    d.set_item("time_s", convert::vec1(py, s.time_s.clone()))?;
    d.set_item("performer_s", convert::vec1(py, s.performer_s.clone()))?;
    d.set_item(
        "positions",
        convert::array(py, s.positions.clone(), &[n, s.dof])?,
    )?;
    d.set_item(
        "velocities",
        convert::array(py, s.velocities.clone(), &[n, s.dof])?,
    )?;
    d.set_item(
        "accelerations",
        convert::array(py, s.accelerations.clone(), &[n, s.dof])?,
    )?;
    d.set_item("rate_hz", s.rate_hz)?;
    d.set_item("report", convert::to_py(py, &r.report)?)?;
    d.set_item("verdict", r.report.verdict(&robot.name, &[]))?;
    d.set_item("refused", refused)?;
    d.set_item("joint_names", robot.joint_names())?;
    if let Some(t) = text {
        d.set_item("text", t)?;
    }
    Ok(d)
}

/// The rapier3d playback (§9) of the retimed samples a controller runs, as the CLI's
/// `playback` does it (without writing playback.csv/json), from a `RunResult` or a
/// `Trajectory`: a dict of what `playback --json` prints (tracking, torque, violations,
/// self-collision, real-time factor, `feasibility` of the frames, `retime`, `verdict`) plus
/// numpy arrays `commanded`, `simulated` and `torque` (N, M) at the samples. The verdict
/// adds torque saturation to the §14 checks of the samples.
#[pyfunction]
#[pyo3(signature = (source, *, retime="follow", margin=1.0, substeps=4, gravity_comp=true))]
pub fn playback<'py>(
    py: Python<'py>,
    source: &Bound<'py, PyAny>,
    retime: &str,
    margin: f64,
    substeps: usize,
    gravity_comp: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let (robot, angles, fps, recorded) = if let Ok(r) = source.downcast::<RunResult>() {
        let r = r.get();
        (
            r.config.robot_definition.clone(),
            r.trajectory.angles.clone(),
            r.trajectory.fps(),
            r.config.feasibility,
        )
    } else if let Ok(t) = source.downcast::<Trajectory>() {
        let t = t.get();
        let recorded = feasibility::FeasibilityParams {
            floor: t.floor,
            ..Default::default()
        };
        (t.robot.clone(), t.angles.clone(), t.fps, recorded)
    } else {
        return Err(pyo3::exceptions::PyTypeError::new_err(
            "source must be a mocap_retarget.RunResult (mr.optimize) or Trajectory (mr.retarget)",
        ));
    };
    let mode = Retime::parse(retime).map_err(py_err)?;
    let dof = robot.dof();
    let options = mocap_retarget::playback::PlaybackOptions {
        substeps,
        gravity_comp,
        ..Default::default()
    };
    let mocap_retarget::playback::Played {
        retimed,
        playback: played,
        feasibility: feas,
        verdict,
    } = py
        .allow_threads(|| {
            mocap_retarget::playback::play(&robot, &angles, fps, &recorded, mode, margin, &options)
        })
        .map_err(py_err)?;
    let d = convert::to_py(py, &played.report)?
        .into_bound(py)
        .downcast_into::<PyDict>()?;
    d.set_item("feasibility", convert::to_py(py, &feas)?)?;
    d.set_item("retime", convert::to_py(py, &retimed.report)?)?;
    d.set_item("verdict", verdict)?;
    let n = retimed.samples.len();
    d.set_item(
        "commanded",
        convert::array(py, retimed.samples.positions.clone(), &[n, dof])?,
    )?;
    d.set_item(
        "simulated",
        convert::array(py, played.simulated, &[n, dof])?,
    )?;
    d.set_item("torque", convert::array(py, played.torque, &[n, dof])?)?;
    Ok(d)
}
