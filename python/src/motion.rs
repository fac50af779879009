//! `mr.load`: a motion file read (C3D, ASF/AMC, BVH) and gap-filled, as the CLI reads it.

use std::path::PathBuf;

use mocap_retarget::mocap::{LoadOptions, Prepared, UpAxis};
use pyo3::prelude::*;

use crate::{bad, convert, py_err};

/// A loaded motion: positions in metres, z-up, gaps filled (§1). Made by `mr.load`.
#[pyclass(module = "mocap_retarget", frozen)]
pub struct Motion {
    pub(crate) path: PathBuf,
    pub(crate) load: LoadOptions,
    pub(crate) prepared: Prepared,
}

#[pymethods]
impl Motion {
    /// The file it was read from.
    #[getter]
    fn path(&self) -> String {
        self.path.display().to_string()
    }
    /// Frame rate, Hz.
    #[getter]
    fn fps(&self) -> f64 {
        self.prepared.motion.fps
    }
    /// Number of frames T.
    #[getter]
    fn frames(&self) -> usize {
        self.prepared.motion.frames
    }
    /// Marker (or joint) labels, K of them, in file order.
    #[getter]
    fn labels(&self) -> Vec<String> {
        self.prepared.motion.labels.clone()
    }
    /// `c3d`, `asf-amc` or `bvh`.
    #[getter]
    fn format(&self) -> &'static str {
        self.prepared.motion.format.name()
    }
    /// What the reader noticed and assumed (the CLI prints these as warnings).
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.prepared.motion.warnings.clone()
    }
    /// Positions, numpy float64 of shape (T, K, 3), metres, z-up, gaps filled (§1.3); a
    /// marker without any valid sample stays NaN.
    #[getter]
    fn positions(&self, py: Python<'_>) -> PyResult<PyObject> {
        let m = &self.prepared.motion;
        let (t, k) = (m.frames, m.markers());
        // The library stores marker-major (K × T); Python gets frame-major (T × K × 3).
        let mut flat = Vec::with_capacity(t * k * 3);
        for f in 0..t {
            for j in 0..k {
                flat.extend_from_slice(&m.positions[j * t + f]);
            }
        }
        convert::array(py, flat, &[t, k, 3])
    }
    /// Samples filled per label (§1.3): {label: count}.
    #[getter]
    fn filled(&self) -> std::collections::BTreeMap<String, usize> {
        self.prepared
            .gaps
            .iter()
            .map(|g| (g.label.clone(), g.filled))
            .collect()
    }
    fn __repr__(&self) -> String {
        let m = &self.prepared.motion;
        format!(
            "<mocap_retarget.Motion {} ({}, {} frames at {} Hz, {} labels)>",
            self.path.display(),
            m.format.name(),
            m.frames,
            m.fps,
            m.markers()
        )
    }
}

/// Reads a motion file (`.c3d`, `.amc` with its `.asf` beside it or `asf=`, `.bvh`) and fills
/// its gaps, as every CLI command does. `up` (`"y"`/`"z"`) overrides the detected vertical
/// axis, `fps` sets an AMC file's rate, `units` a BVH file's (`"cm"`, `"m"`, …).
#[pyfunction]
#[pyo3(signature = (path, *, asf=None, fps=None, up=None, units=None))]
pub fn load(
    py: Python<'_>,
    path: PathBuf,
    asf: Option<PathBuf>,
    fps: Option<f64>,
    up: Option<&str>,
    units: Option<String>,
) -> PyResult<Motion> {
    let up = match up {
        None => None,
        Some(u) if u.eq_ignore_ascii_case("y") => Some(UpAxis::Y),
        Some(u) if u.eq_ignore_ascii_case("z") => Some(UpAxis::Z),
        Some(u) => return Err(bad(format!("up = {u:?}: must be \"y\" or \"z\""))),
    };
    let load = LoadOptions {
        up,
        fps,
        asf,
        units,
    };
    let prepared = py
        .allow_threads(|| Prepared::load(&path, &load))
        .map_err(py_err)?;
    Ok(Motion {
        path,
        load,
        prepared,
    })
}
