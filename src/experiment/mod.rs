//! `experiment`: the thesis' experiment grids from a manifest, with per-job result folders,
//! checkpoints and resume, deterministic sharding and merging, and thesis-style tables.
//!
//! Jobs run one after another; each job's backend already uses every core (rayon over
//! individuals, or the GPU), so running jobs side by side would only contend. What happens is
//! reported through [`Hooks`]; nothing here prints.
//!
//! `manifest.rs` reads a manifest and expands its grids into jobs, `run.rs` runs them,
//! `aggregate.rs` makes the tables and plots, `merge.rs` joins shards.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::backend::{self, BackendKind};
use crate::choice::Choice;
use crate::error::{Error, Result};
use crate::fitness::{FitnessKind, FitnessParams, Mapping, VelocityMode};
use crate::io::{num, write_atomic, write_json, Csv};
use crate::mocap::{MarkerSet, Prepared};
use crate::optim::{
    CmaesConfig, GaConfig, GenRecord, LbfgsConfig, Observer, OptimizerConfig, OptimizerKind,
    RunPlan,
};
use crate::results::{
    Best, Existing, Lock, Logbook, OneToOneSummary, ResultFile, ResultsDir, Summary,
};
use crate::robot::{Robot, RobotOptions};
use crate::run::RunSpec;
use crate::spec::ProblemSpec;

/// Returns an experiment error from a format string.
macro_rules! bail {
    ($($t:tt)*) => {
        return Err(Error::Experiment(format!($($t)*)))
    };
}

mod aggregate;
mod manifest;
mod merge;
mod run;

pub use aggregate::*;
pub use manifest::*;
pub use merge::*;
pub use run::*;

/// anyhow-style context for the many file and parse steps of an experiment.
trait Context<T> {
    fn context(self, what: &str) -> Result<T>;
    fn with_context<S: std::fmt::Display>(self, what: impl FnOnce() -> S) -> Result<T>;
}

impl<T> Context<T> for Option<T> {
    fn context(self, what: &str) -> Result<T> {
        self.ok_or_else(|| Error::Experiment(what.to_string()))
    }
    fn with_context<S: std::fmt::Display>(self, what: impl FnOnce() -> S) -> Result<T> {
        self.ok_or_else(|| Error::Experiment(what().to_string()))
    }
}

impl<T, E: std::fmt::Display> Context<T> for std::result::Result<T, E> {
    fn context(self, what: &str) -> Result<T> {
        self.map_err(|e| Error::Experiment(format!("{what}: {e}")))
    }
    fn with_context<S: std::fmt::Display>(self, what: impl FnOnce() -> S) -> Result<T> {
        self.map_err(|e| Error::Experiment(format!("{}: {e}", what())))
    }
}
use serde::{Deserialize, Serialize};
use serde_json::json;
