//! The crate's one error type: structured variants naming the file, field or value at fault.

use std::path::PathBuf;

/// Every failure the library reports. Variants carry what a user needs to fix the input.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Reading or writing a file failed at the OS level.
    /// (The OS error is part of the message, not a `source`, so `{:#}` prints it once.)
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A motion file is malformed; `what` says where and how.
    #[error("{path}: {what}")]
    Format { path: PathBuf, what: String },
    /// The file's extension or contents match no supported format.
    #[error("{path}: unknown motion format (expected .c3d, .asf/.amc or .bvh)")]
    UnknownFormat { path: PathBuf },
    /// A marker set member needs a label the motion does not have.
    #[error(
        "marker set `{set}`: virtual marker `{marker}` needs {alternatives}, \
         but the motion has none of them; its labels are: {available}\n{hint}"
    )]
    MissingLabel {
        set: String,
        marker: String,
        alternatives: String,
        available: String,
        /// How to write a marker set for the file: a TOML member using its labels.
        hint: String,
    },
    /// A marker the set uses has no valid sample at all.
    #[error(
        "marker set `{set}`: virtual marker `{marker}` uses label `{label}`, which has no valid \
         sample in any of the {frames} frames"
    )]
    NoValidSample {
        set: String,
        marker: String,
        label: String,
        frames: usize,
    },
    /// A marker set definition is inconsistent (unknown parent, no root, cycle, ...).
    #[error("marker set `{set}`: {what}")]
    MarkerSet { set: String, what: String },
    /// A robot description is invalid.
    #[error("robot `{robot}`: {what}")]
    Robot { robot: String, what: String },
    /// A parameter is outside its allowed range or inconsistent with another.
    #[error("invalid parameter `{name}` = {value}: {why}")]
    Parameter {
        name: String,
        value: String,
        why: String,
    },
    /// Input data contains a value that cannot be used (NaN, infinity, wrong shape).
    #[error("{context}: {what}")]
    Data { context: String, what: String },
    /// The GPU backend could not be created or failed while running.
    #[error("gpu: {0}")]
    Gpu(String),
    /// Another process holds the lock of a results folder.
    #[error(
        "{path} is being written by {holder} (its lock is held); wait for it or use another folder"
    )]
    Locked { path: PathBuf, holder: String },
    /// A results folder exists and the run was not told to resume or replace it.
    #[error("{path} exists; pass --resume to continue it or --force to replace it")]
    Exists { path: PathBuf },
    /// An experiment manifest, job folder or shard set is unusable; the message says where.
    #[error("{0}")]
    Experiment(String),
    /// A TOML or JSON document failed to parse.
    #[error("{path}: {what}")]
    Parse { path: PathBuf, what: String },
    /// A live source or sink (§17) failed: `peer` names it (`qtm:HOST:PORT`, `rtde:HOST`, …).
    #[error("{peer}: {what}")]
    Net { peer: String, what: String },
}

/// Shorthand used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error tied to a path.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            error: source,
        }
    }

    /// A format error tied to a path (or `path:line`).
    pub fn format(path: impl Into<PathBuf>, what: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            what: what.into(),
        }
    }

    /// A live source's or sink's failure.
    pub fn net(peer: impl Into<String>, what: impl std::fmt::Display) -> Self {
        Error::Net {
            peer: peer.into(),
            what: what.to_string(),
        }
    }

    /// A parameter error. A long value is shortened (a number to its exponent form).
    pub fn param(name: &str, value: impl std::fmt::Display, why: impl Into<String>) -> Self {
        Error::Parameter {
            name: name.to_string(),
            value: cut(&value.to_string()),
            why: why.into(),
        }
    }
}

/// The longest value a message quotes in full, characters.
const MAX_QUOTED: usize = 80;

/// `text` for a message: a number longer than 24 characters in exponent form (1e300, not 301
/// digits), any other text longer than 80 characters cut with its length said.
pub fn cut(text: &str) -> String {
    let n = text.chars().count();
    if n > 24 {
        if let Ok(v) = text.trim().parse::<f64>() {
            return format!("{v:e}");
        }
    }
    if n <= MAX_QUOTED {
        return text.to_string();
    }
    let head: String = text.chars().take(MAX_QUOTED).collect();
    format!("{head}… ({n} characters)")
}

/// Items for a message: the first ten joined by `, `, then how many more there are.
pub fn cut_list<S: AsRef<str>>(items: &[S]) -> String {
    const SHOWN: usize = 10;
    let shown: Vec<String> = items.iter().take(SHOWN).map(|s| cut(s.as_ref())).collect();
    if items.len() > SHOWN {
        format!("{}, … ({} more)", shown.join(", "), items.len() - SHOWN)
    } else {
        shown.join(", ")
    }
}
