//! A results folder on disk: an exclusive lock for the whole run, a sibling staging folder the
//! run writes into, and one rename that publishes it, so that no reader ever sees a folder
//! mixing the files of two runs, and a crash leaves either the old folder or the new one.
//!
//! For a target `DIR` the lock is the file `.DIR.lock` and the staging folder `.DIR.work`,
//! both beside it (they must survive the rename that replaces `DIR`). The lock file holds the
//! pid of its holder so that a second writer can name it. Checkpoints live in the staging
//! folder, so `--resume` finds them after a crash.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// What to do when the target folder already exists.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Existing {
    /// Fail, naming the folder (the default: never overwrite silently).
    Refuse,
    /// Continue from the staging folder's checkpoint when there is one; a finished folder is
    /// replaced when the run publishes.
    Resume,
    /// Replace it when the run publishes.
    Replace,
}

/// An exclusive, advisory lock on a target path, held until dropped.
#[derive(Debug)]
pub struct Lock {
    _file: File,
    path: PathBuf,
}

impl Lock {
    /// Takes the lock of `target` (the file `.NAME.lock` beside it) without waiting; if another
    /// process holds it, fails naming that process.
    pub fn acquire(target: &Path) -> Result<Lock> {
        let path = sibling(target, "lock")?;
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                return Err(Error::Locked {
                    path: target.to_path_buf(),
                    holder: match holder.trim() {
                        "" => "another process".to_string(),
                        pid => format!("process {pid}"),
                    },
                });
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(Error::io(&path, e)),
        }
        let record = (|| {
            file.set_len(0)?;
            file.rewind()?;
            write!(file, "{}", std::process::id())?;
            file.sync_all()
        })();
        record.map_err(|e| Error::io(&path, e))?;
        Ok(Lock { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// `.NAME.suffix` beside `target`.
fn sibling(target: &Path, suffix: &str) -> Result<PathBuf> {
    let name = target.file_name().ok_or_else(|| {
        Error::param(
            "out",
            target.display(),
            "must name a folder (not `/`, `.` or `..`)",
        )
    })?;
    Ok(target.with_file_name(format!(".{}.{suffix}", name.to_string_lossy())))
}

/// Resolves a symlinked target to the folder it points to, so that the link survives.
fn resolve(target: &Path) -> PathBuf {
    match std::fs::symlink_metadata(target) {
        Ok(m) if m.file_type().is_symlink() => {
            std::fs::canonicalize(target).unwrap_or_else(|_| target.to_path_buf())
        }
        _ => target.to_path_buf(),
    }
}

/// Removes the temporary files an interrupted atomic write leaves (`.X.<pid>.tmp`).
fn remove_stale_temps(dir: &Path) -> Result<()> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') && name.ends_with(".tmp") {
            std::fs::remove_file(e.path()).map_err(|err| Error::io(e.path(), err))?;
        }
    }
    Ok(())
}

/// The checkpoint file's name in a staging folder.
pub const CHECKPOINT: &str = "checkpoint.json";

/// Files of which one marks a folder as written by this program (a run, a retarget, a
/// compare, an experiment or a job).
pub const RESULT_MARKERS: [&str; 4] = [
    "config.toml",
    "summary.json",
    "compare.json",
    "manifest.toml",
];

/// Whether `dir` holds one of [`RESULT_MARKERS`].
pub fn is_results_folder(dir: &Path) -> bool {
    RESULT_MARKERS.iter().any(|m| dir.join(m).is_file())
}

fn is_empty(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|mut d| d.next().is_none())
}

/// A results folder being written: locked, staged, published at the end.
#[derive(Debug)]
pub struct ResultsDir {
    target: PathBuf,
    work: PathBuf,
    lock: Lock,
}

impl ResultsDir {
    /// Locks `target`, checks what exists there against `existing`, and prepares the staging
    /// folder (kept with its checkpoint for [`Existing::Resume`], emptied otherwise). Fails
    /// before any work starts when the folder cannot be written.
    pub fn create(target: &Path, existing: Existing) -> Result<ResultsDir> {
        let target = resolve(target);
        if target.exists() && !target.is_dir() {
            return Err(Error::param(
                "out",
                target.display(),
                "is a file, not a results folder; nothing was moved",
            ));
        }
        let lock = Lock::acquire(&target)?;
        let work = sibling(&target, "work")?;
        if existing == Existing::Refuse && target.exists() {
            return Err(Error::Exists { path: target });
        }
        // --force and --resume replace a results folder, never a folder of the user's files.
        if target.is_dir() && !is_results_folder(&target) && !is_empty(&target) {
            return Err(Error::param(
                "out",
                target.display(),
                format!(
                    "is a folder with other files in it, not a results folder (none of {}); \
                     refusing to replace it — choose a new or empty folder",
                    RESULT_MARKERS.join(", ")
                ),
            ));
        }
        // A staging folder is resumed only when it holds a checkpoint, or nothing of a result
        // yet (an experiment's job.json): after a crash during publishing it may hold a
        // complete older result instead, which must not be mixed with the new one.
        let resumable = existing == Existing::Resume
            && (work.join(CHECKPOINT).is_file() || !is_results_folder(&work));
        if work.exists() && !resumable {
            std::fs::remove_dir_all(&work).map_err(|e| Error::io(&work, e))?;
        }
        std::fs::create_dir_all(&work).map_err(|e| Error::io(&work, e))?;
        remove_stale_temps(&work)?;
        // Writability now rather than after the optimisation.
        crate::io::write_atomic(&work.join(".write-test"), b"")?;
        std::fs::remove_file(work.join(".write-test")).map_err(|e| Error::io(&work, e))?;
        Ok(ResultsDir { target, work, lock })
    }

    /// The staging folder a run into `target` writes (and resumes from).
    pub fn work_path(target: &Path) -> Result<PathBuf> {
        sibling(&resolve(target), "work")
    }

    /// The folder the results will be published as.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// The staging folder every file of the run is written into.
    pub fn work(&self) -> &Path {
        &self.work
    }

    /// The checkpoint file (in the staging folder).
    pub fn checkpoint(&self) -> PathBuf {
        self.work.join(CHECKPOINT)
    }

    /// Empties the staging folder (a checkpoint of another configuration: start afresh).
    pub fn reset_work(&self) -> Result<()> {
        std::fs::remove_dir_all(&self.work).map_err(|e| Error::io(&self.work, e))?;
        std::fs::create_dir_all(&self.work).map_err(|e| Error::io(&self.work, e))
    }

    /// Publishes the staging folder as the target in one rename (an atomic exchange with an
    /// existing folder on Linux), removes the checkpoint first and the replaced folder after.
    /// Returns the published path; the lock is released.
    pub fn publish(self) -> Result<PathBuf> {
        let ck = self.checkpoint();
        if ck.exists() {
            std::fs::remove_file(&ck).map_err(|e| Error::io(&ck, e))?;
        }
        if let Ok(dir) = File::open(&self.work) {
            let _ = dir.sync_all();
        }
        if self.target.exists() {
            exchange(&self.work, &self.target)?;
            std::fs::remove_dir_all(&self.work).map_err(|e| Error::io(&self.work, e))?;
        } else {
            std::fs::rename(&self.work, &self.target).map_err(|e| Error::io(&self.target, e))?;
        }
        let _ = &self.lock;
        Ok(self.target)
    }
}

/// Swaps two folders: atomically with renameat2(RENAME_EXCHANGE) on Linux, elsewhere by moving
/// the old one aside first (a reader then briefly sees no folder, never a mixed one).
fn exchange(new: &Path, old: &Path) -> Result<()> {
    #[cfg(target_os = "linux")]
    {
        use std::ffi::CString;
        use std::os::unix::ffi::OsStrExt;
        let c = |p: &Path| {
            CString::new(p.as_os_str().as_bytes())
                .map_err(|_| Error::io(p, std::io::Error::other("path contains a NUL byte")))
        };
        let (a, b) = (c(new)?, c(old)?);
        // SAFETY: both pointers are valid NUL-terminated paths for the duration of the call.
        let rc = unsafe {
            libc::renameat2(
                libc::AT_FDCWD,
                a.as_ptr(),
                libc::AT_FDCWD,
                b.as_ptr(),
                libc::RENAME_EXCHANGE,
            )
        };
        if rc == 0 {
            return Ok(());
        }
        let err = std::io::Error::last_os_error();
        // File systems without RENAME_EXCHANGE (some network ones) fall back below.
        if err.raw_os_error() != Some(libc::EINVAL) && err.raw_os_error() != Some(libc::ENOSYS) {
            return Err(Error::io(old, err));
        }
    }
    let aside = old.with_file_name(format!(
        ".{}.old",
        old.file_name().unwrap_or_default().to_string_lossy()
    ));
    if aside.exists() {
        std::fs::remove_dir_all(&aside).map_err(|e| Error::io(&aside, e))?;
    }
    std::fs::rename(old, &aside).map_err(|e| Error::io(old, e))?;
    std::fs::rename(new, old).map_err(|e| Error::io(old, e))?;
    std::fs::rename(&aside, new).map_err(|e| Error::io(new, e))
}
