//! `mocap_retarget` for Python: the library's population evaluators and its whole pipeline
//! (load → problem → optimise → retarget → export) from numpy. Every number comes from the
//! `mocap-retarget` crate; this file only converts arguments and results and maps errors.
//!
//! - Errors: the library's [`mocap_retarget::Error`] becomes `MocapError` (a `ValueError`)
//!   or, for file-system failures, an `OSError` subclass, with the CLI's message text.
//! - The interpreter's lock is released around every evaluation, gradient and optimisation
//!   (`py.allow_threads`); an optimisation checks for signals before each batch, so Ctrl-C
//!   raises `KeyboardInterrupt` within one batch's time.

mod convert;
mod live;
mod motion;
mod problem;
mod run;
mod trajectory;

use pyo3::create_exception;
use pyo3::exceptions::{
    PyBlockingIOError, PyFileExistsError, PyFileNotFoundError, PyOSError, PyPermissionError,
    PyValueError,
};
use pyo3::prelude::*;

create_exception!(
    mocap_retarget,
    MocapError,
    PyValueError,
    "Bad input: a motion, marker set, robot, parameter or array the library rejects. The \
     message is the command-line tool's."
);

/// The Python exception for a library error: `OSError` (its subclass for the error kind) for
/// file-system failures, `MocapError` for everything else; the message is the CLI's (`error: `
/// without the prefix).
pub(crate) fn py_err(e: mocap_retarget::Error) -> PyErr {
    use mocap_retarget::Error;
    let msg = e.to_string();
    match &e {
        Error::Io { error, .. } => match error.kind() {
            std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(msg),
            std::io::ErrorKind::PermissionDenied => PyPermissionError::new_err(msg),
            std::io::ErrorKind::AlreadyExists => PyFileExistsError::new_err(msg),
            _ => PyOSError::new_err(msg),
        },
        Error::Exists { .. } => PyFileExistsError::new_err(msg),
        Error::Locked { .. } => PyBlockingIOError::new_err(msg),
        _ => MocapError::new_err(msg),
    }
}

/// A `MocapError` with `msg`.
pub(crate) fn bad(msg: impl Into<String>) -> PyErr {
    MocapError::new_err(msg.into())
}

/// Map human motion capture onto a robot arm (Python binding of the `mocap-retarget` crate).
#[pymodule]
#[pyo3(name = "mocap_retarget")]
fn py_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // Mesa's Vulkan drivers print "XDG_RUNTIME_DIR is invalid" on every device open when it
    // is unset (headless machines, CI); give them the temporary directory, as the CLI does.
    // At import, before this module starts any thread of its own.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    m.add("MocapError", m.py().get_type::<MocapError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<motion::Motion>()?;
    m.add_class::<problem::Problem>()?;
    m.add_class::<run::RunResult>()?;
    m.add_class::<trajectory::Trajectory>()?;
    m.add_class::<live::Mapping>()?;
    m.add_class::<live::Limiter>()?;
    m.add_function(wrap_pyfunction!(motion::load, m)?)?;
    m.add_function(wrap_pyfunction!(run::optimize, m)?)?;
    m.add_function(wrap_pyfunction!(run::load_result, m)?)?;
    m.add_function(wrap_pyfunction!(trajectory::retarget, m)?)?;
    m.add_function(wrap_pyfunction!(trajectory::export_samples, m)?)?;
    m.add_function(wrap_pyfunction!(trajectory::playback, m)?)?;
    Ok(())
}
