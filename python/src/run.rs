//! `mr.optimize` (one optimisation into a results folder, as `optimize` writes it) and
//! `mr.load_result` (such a folder read back): [`RunResult`].

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use mocap_retarget::backend::{
    Backend, ConstrainedEvaluator, Evaluator, GradientEvaluator, Gradients,
};
use mocap_retarget::optim::{
    GenRecord, Observer, OptimizerConfig, OptimizerKind, OptimizerOptions, RunPlan, Setting,
    SettingKind,
};
use mocap_retarget::results::{
    self, Best, Existing, ResultFile, ResultsDir, RunConfig, Summary, TrajectoryFile,
};
use mocap_retarget::run::{self, RunSpec};
use mocap_retarget::Error;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert;
use crate::problem::Problem;
use crate::{bad, py_err};

/// The first Python exception of a run (Ctrl-C, or a callback's), kept until the run returns.
type Stop = Arc<Mutex<Option<PyErr>>>;

/// The library error an interrupted run returns (its Python exception is kept in [`Stop`]).
fn interrupted() -> Error {
    Error::Data {
        context: "optimize".into(),
        what: "interrupted".into(),
    }
}

/// Checks for signals (Ctrl-C) before every batch and stops the run with the Python
/// exception they raise; otherwise passes every call to the backend.
struct Interruptible<'a> {
    inner: &'a mut (dyn Backend + Send),
    stop: Stop,
}

impl Interruptible<'_> {
    fn check(&self) -> mocap_retarget::Result<()> {
        let mut stop = self.stop.lock().unwrap_or_else(|e| e.into_inner());
        if stop.is_some() {
            return Err(interrupted());
        }
        if let Err(e) = Python::with_gil(|py| py.check_signals()) {
            *stop = Some(e);
            return Err(interrupted());
        }
        Ok(())
    }
}

impl Evaluator for Interruptible<'_> {
    fn describe(&self) -> String {
        self.inner.describe()
    }

    fn evaluate(&mut self, genomes: &[f64], out: &mut [f64]) -> mocap_retarget::Result<()> {
        self.check()?;
        self.inner.evaluate(genomes, out)
    }
}

impl ConstrainedEvaluator for Interruptible<'_> {
    fn violations(&mut self, genomes: &[f64], out: &mut [f64]) -> mocap_retarget::Result<()> {
        self.check()?;
        self.inner.violations(genomes, out)
    }

    fn evaluate_with_violations(
        &mut self,
        genomes: &[f64],
        f: &mut [f64],
        g: &mut [f64],
    ) -> mocap_retarget::Result<()> {
        self.check()?;
        self.inner.evaluate_with_violations(genomes, f, g)
    }
}

impl GradientEvaluator for Interruptible<'_> {
    fn gradients(
        &mut self,
        genomes: &[f64],
        with_g: bool,
        out: &mut Gradients,
    ) -> mocap_retarget::Result<()> {
        self.check()?;
        self.inner.gradients(genomes, with_g, out)
    }
}

/// Calls the user's `callback(record)` after every generation, with the interpreter's lock;
/// an exception it raises ends the run (before the next batch) and is re-raised.
struct Callback {
    callback: Option<Py<PyAny>>,
    stop: Stop,
}

impl Observer for Callback {
    fn generation(&mut self, r: &GenRecord, best: f64, evals_per_s: f64) {
        let Some(cb) = &self.callback else { return };
        let mut stop = self.stop.lock().unwrap_or_else(|e| e.into_inner());
        if stop.is_some() {
            return;
        }
        let called = Python::with_gil(|py| -> PyResult<()> {
            let d = PyDict::new(py);
            d.set_item("run", r.run)?;
            d.set_item("gen", r.gen)?;
            d.set_item("nevals", r.nevals)?;
            d.set_item("ngrads", r.ngrads)?;
            d.set_item("min", r.min)?;
            d.set_item("avg", r.avg)?;
            d.set_item("max", r.max)?;
            d.set_item("std", r.std)?;
            d.set_item("feasible", r.feasible)?;
            d.set_item("g_min", r.g_min)?;
            d.set_item("best", best)?;
            d.set_item("evals_per_s", evals_per_s)?;
            cb.call1(py, (d,))?;
            Ok(())
        });
        if let Err(e) = called {
            *stop = Some(e);
        }
    }
}

/// A finished optimisation: the files of its results folder, read back.
#[pyclass(module = "mocap_retarget", frozen)]
pub struct RunResult {
    pub(crate) config: RunConfig,
    best: Best,
    summary: Summary,
    pub(crate) trajectory: TrajectoryFile,
    logbook: Vec<GenRecord>,
    pub(crate) folder: Option<PathBuf>,
}

impl RunResult {
    /// Reads a results folder written by `optimize` (CLI or Python).
    fn read(dir: &Path, keep: bool) -> mocap_retarget::Result<RunResult> {
        let config = RunConfig::read(dir)?;
        Ok(RunResult {
            config,
            best: Best::read(dir)?,
            summary: Summary::read(dir)?,
            trajectory: TrajectoryFile::read(dir)?,
            logbook: results::Logbook::read(dir)?.rows,
            folder: keep.then(|| dir.to_path_buf()),
        })
    }

    /// The best W, row-major (what the folder's problem, placed where it was found, takes).
    pub(crate) fn weights_flat(&self) -> Vec<f64> {
        self.best.weights.iter().flatten().copied().collect()
    }

    /// The best genome: W row-major, then with `place="auto"` the offset found (§16).
    fn genome_flat(&self) -> Vec<f64> {
        let mut g = self.weights_flat();
        g.extend(self.best.root_offset.iter().flatten());
        g
    }

    fn optimize_summary(&self) -> Option<&results::OptimizeSummary> {
        match &self.summary {
            Summary::Optimize(s) => Some(s),
            _ => None,
        }
    }
}

#[pymethods]
impl RunResult {
    /// The best W over all runs, float64 (M, C).
    #[getter]
    fn weights(&self, py: Python<'_>) -> PyResult<PyObject> {
        let rows = self.best.weights.len();
        let cols = self.best.weights.first().map_or(0, Vec::len);
        convert::array(py, self.weights_flat(), &[rows, cols])
    }
    /// With `place="auto"` (§16): where the best genome placed the performer's root, (x, y, z)
    /// m (the results use it as `root_offset`); else None.
    #[getter]
    fn root_offset(&self) -> Option<(f64, f64, f64)> {
        self.best.root_offset.map(|o| (o[0], o[1], o[2]))
    }
    /// The best genome, float64 (L,) (for `Problem.evaluate(genome[None])`): W, then the
    /// offset with `place="auto"`.
    #[getter]
    fn genome(&self, py: Python<'_>) -> PyObject {
        convert::vec1(py, self.genome_flat())
    }
    /// Its fitness f, as the run's backend evaluated it (best.json's `overall.fitness`).
    #[getter]
    fn fitness(&self) -> f64 {
        self.best.overall.fitness
    }
    /// The joint angles θ̂ of the best W per frame, float64 (T, M), rad (trajectory.csv).
    #[getter]
    fn trajectory(&self, py: Python<'_>) -> PyResult<PyObject> {
        let t = &self.trajectory;
        convert::array(py, t.angles.clone(), &[t.times.len(), t.dof])
    }
    /// The frame rate of the trajectory, Hz.
    #[getter]
    fn fps(&self) -> f64 {
        self.trajectory.fps()
    }
    /// The robot's joint names (the trajectory's columns).
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.trajectory.names.clone()
    }
    /// The §10 report of the best W (summary.json's `feasibility`), a dict.
    #[getter]
    fn feasibility(&self, py: Python<'_>) -> PyResult<PyObject> {
        convert::to_py(
            py,
            &self.optimize_summary().and_then(|s| s.feasibility.clone()),
        )
    }
    /// The verdict of the best W's frames, e.g. `executable on ur5: NO — velocity …`.
    #[getter]
    fn verdict(&self) -> Option<String> {
        self.optimize_summary().and_then(|s| s.verdict.clone())
    }
    /// The logbook (logbook.csv) as a dict of numpy columns: run, gen, nevals, min, max,
    /// avg, std (and ngrads, feasible, g_min where the run recorded them).
    #[getter]
    fn logbook<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let col = |f: &dyn Fn(&GenRecord) -> f64| -> PyObject {
            convert::vec1(py, self.logbook.iter().map(f).collect())
        };
        d.set_item("run", col(&|g| g.run as f64))?;
        d.set_item("gen", col(&|g| g.gen as f64))?;
        d.set_item("nevals", col(&|g| g.nevals as f64))?;
        d.set_item("min", col(&|g| g.min))?;
        d.set_item("max", col(&|g| g.max))?;
        d.set_item("avg", col(&|g| g.avg))?;
        d.set_item("std", col(&|g| g.std))?;
        if self.logbook.iter().any(|g| g.ngrads.is_some()) {
            d.set_item("ngrads", col(&|g| g.ngrads.unwrap_or(0) as f64))?;
        }
        if self.logbook.iter().any(|g| g.feasible.is_some()) {
            d.set_item("feasible", col(&|g| g.feasible.unwrap_or(0) as f64))?;
            d.set_item("g_min", col(&|g| g.g_min.unwrap_or(f64::NAN)))?;
        }
        Ok(d)
    }
    /// best.json as a dict.
    #[getter]
    fn best(&self, py: Python<'_>) -> PyResult<PyObject> {
        convert::to_py(py, &self.best)
    }
    /// summary.json as a dict.
    #[getter]
    fn summary(&self, py: Python<'_>) -> PyResult<PyObject> {
        convert::to_py(py, &self.summary)
    }
    /// config.toml as a dict.
    #[getter]
    fn config(&self, py: Python<'_>) -> PyResult<PyObject> {
        convert::to_py(py, &self.config)
    }
    /// The results folder, or None when `optimize` ran without `out`.
    #[getter]
    fn folder(&self) -> Option<String> {
        self.folder.as_ref().map(|p| p.display().to_string())
    }
    fn __repr__(&self) -> String {
        format!(
            "<mocap_retarget.RunResult {} fitness {:.6}{}>",
            self.config.optimizer.name(),
            self.best.overall.fitness,
            self.folder
                .as_ref()
                .map_or_else(String::new, |f| format!(" in {}", f.display()))
        )
    }
}

/// The optimiser configuration and run plan of `mr.optimize`'s arguments: every optimiser
/// setting the library lists ([`SETTINGS`]) is a keyword of the same name, set through
/// [`OptimizerOptions::set`] as the CLI's flags are; None leaves the default.
fn optimizer_config(
    mapping: mocap_retarget::fitness::Mapping,
    optimizer: &str,
    evals: Option<usize>,
    runs: usize,
    seed: u64,
    settings: &Bound<'_, PyDict>,
) -> PyResult<(OptimizerConfig, RunPlan)> {
    use mocap_retarget::choice::Choice;
    let kind = OptimizerKind::parse(optimizer)
        .map_err(|e| py_err(Error::param("optimizer", optimizer, e)))?;
    let mut o = OptimizerOptions {
        optimizer: Some(kind),
        runs: Some(runs),
        seed,
        ..OptimizerOptions::default()
    };
    if let Some(evals) = evals {
        let reads = Setting::named("evals").is_some_and(|s| s.used_by(kind));
        if !reads {
            return Err(bad(format!(
                "evals is not a setting of optimizer={optimizer:?} (the GA runs pop × (gens + 1) \
                 evaluations)"
            )));
        }
        o.evals = evals;
    }
    for (key, value) in settings.iter() {
        let key: String = key.extract()?;
        let Some(setting) = Setting::named(&key).filter(|_| !EXPLICIT.contains(&key.as_str()))
        else {
            return Err(pyo3::exceptions::PyTypeError::new_err(format!(
                "optimize() got an unexpected keyword argument '{key}'"
            )));
        };
        if value.is_none() {
            continue;
        }
        if !setting.used_by(kind) {
            return Err(bad(format!(
                "{key} is not a setting of optimizer={optimizer:?} (it is read by {})",
                setting
                    .used_by
                    .iter()
                    .map(|k| k.name())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        let text = match setting.kind {
            SettingKind::Count => value.extract::<u64>()?.to_string(),
            SettingKind::Number => format!("{:?}", value.extract::<f64>()?),
            SettingKind::Flag => value.extract::<bool>()?.to_string(),
            SettingKind::Range => {
                let (lo, hi) = value.extract::<(f64, f64)>()?;
                format!("{lo:?},{hi:?}")
            }
            SettingKind::Optimizer => value.extract::<String>()?,
        };
        o.set(&key, &text).map_err(py_err)?;
    }
    Ok((
        o.config(mapping).map_err(py_err)?,
        o.plan(mapping).map_err(py_err)?,
    ))
}

/// The settings `mr.optimize` takes as its own parameters rather than as `**settings`, and
/// `precondition`, which smooths a free mapping's steps (`mr.optimize` optimises W only).
const EXPLICIT: &[&str] = &["optimizer", "evals", "runs", "seed", "precondition"];

/// Optimises W for `problem` as the CLI's `optimize` does (same defaults, seeds and files):
/// `optimizer` `ga` (§7), `cmaes` or `lbfgs` (§13), and any optimiser setting of the CLI as a
/// keyword of the same name (`pop`, `gens`, `tournament`, `cxpb`, `mutpb`, `indpb`, `mu`,
/// `sigma`, `init`, `elite` for the GA; `pop` λ, `sigma0`, `x0`, `cma_full` for CMA-ES;
/// `starts`, `grad_cost` (c fixed makes the run reproducible) for L-BFGS; `evals` the budget
/// of the last two), refused when the optimiser does not read it; None keeps the default.
/// `out`: a results folder to write (config.toml, logbook.csv, best.json, trajectory.csv,
/// summary.json; an existing one only with `force=True`, or `resume=True` to continue its
/// checkpoint), or None for a temporary one removed afterwards. `callback(record)` is called
/// after every generation. The interpreter's lock is released during the run (the problem's
/// evaluator is busy meanwhile: another thread's `evaluate` on it waits); Ctrl-C raises
/// KeyboardInterrupt before the next batch.
#[pyfunction]
#[pyo3(signature = (problem, optimizer="lbfgs", evals=None, runs=1, seed=1, out=None, *,
    force=false, resume=false, checkpoint_every=0, callback=None, **settings))]
#[allow(clippy::too_many_arguments)]
pub fn optimize(
    py: Python<'_>,
    problem: PyRef<'_, Problem>,
    optimizer: &str,
    evals: Option<usize>,
    runs: usize,
    seed: u64,
    out: Option<PathBuf>,
    force: bool,
    resume: bool,
    checkpoint_every: usize,
    callback: Option<Py<PyAny>>,
    settings: Option<&Bound<'_, PyDict>>,
) -> PyResult<RunResult> {
    let empty = PyDict::new(py);
    let (config, plan) = optimizer_config(
        problem.spec.problem.mapping,
        optimizer,
        evals,
        runs,
        seed,
        settings.unwrap_or(&empty),
    )?;
    if callback.as_ref().is_some_and(|c| !c.bind(py).is_callable()) {
        return Err(pyo3::exceptions::PyTypeError::new_err(
            "callback must be callable (it receives one dict per generation)",
        ));
    }
    let p: &Problem = &problem;
    let spec = RunSpec {
        optimizer: config,
        plan,
        checkpoint_every,
        ..p.spec.clone()
    };
    // RunSpec's own checks (the free mapping's optimiser among them), then the optimiser's.
    spec.validate().map_err(py_err)?;
    spec.optimizer
        .validate(p.setup.problem.genes())
        .map_err(py_err)?;
    let (target, temp) = match out {
        Some(o) => (o, None),
        None => {
            let parent = temp_folder().map_err(py_err)?;
            (parent.join("results"), Some(parent))
        }
    };
    let existing = match (resume, force || temp.is_some()) {
        (true, _) => Existing::Resume,
        (false, true) => Existing::Replace,
        (false, false) => Existing::Refuse,
    };
    let stop: Stop = Arc::new(Mutex::new(None));
    let mut observer = Callback {
        callback,
        stop: stop.clone(),
    };
    let ran = py.allow_threads(|| -> PyResult<RunResult> {
        // Taken before the results folder: a nested optimise of this Problem (from a
        // callback) raises here and writes nothing.
        let mut eval = p.evaluator()?;
        let mut run = || -> mocap_retarget::Result<RunResult> {
            let dir = ResultsDir::create(&target, existing)?;
            let mut guarded = Interruptible {
                inner: &mut **eval,
                stop: stop.clone(),
            };
            run::optimize(
                &spec,
                &p.setup,
                &mut guarded,
                p.chosen,
                &p.desc,
                &dir,
                &mut observer,
            )?;
            let published = dir.publish()?;
            RunResult::read(&published, temp.is_none())
        };
        run().map_err(py_err)
    });
    if let Some(parent) = &temp {
        let _ = std::fs::remove_dir_all(parent);
    }
    if let Some(e) = stop.lock().unwrap_or_else(|e| e.into_inner()).take() {
        return Err(e);
    }
    ran
}

/// A fresh folder under the system's temporary directory.
fn temp_folder() -> mocap_retarget::Result<PathBuf> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static COUNT: AtomicUsize = AtomicUsize::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let dir = std::env::temp_dir().join(format!(
        "mocap-retarget-py-{}-{}-{nanos}",
        std::process::id(),
        COUNT.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    Ok(dir)
}

/// Reads a results folder written by `optimize` (the CLI's or `mr.optimize(..., out=...)`).
#[pyfunction]
pub fn load_result(py: Python<'_>, folder: PathBuf) -> PyResult<RunResult> {
    py.allow_threads(|| RunResult::read(&folder, true))
        .map_err(py_err)
}
