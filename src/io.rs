//! File helpers shared by every writer: atomic writes (temporary file + fsync + rename, so an
//! interrupted run never leaves a complete-looking partial file), the one CSV writer ([`Csv`])
//! and its number formatting, SHA-256 of inputs, and serde helpers for non-finite floats.

use std::io::Write;
use std::path::Path;

use crate::error::{Error, Result};

/// Writes `bytes` to `path` atomically (temporary file + fsync + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let tmp = partial_path(path);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// The hidden file beside `path` that a writer fills before it renames it to `path`
/// (`.NAME.PID.tmp`): a file under the final name is always complete.
pub fn partial_path(path: &Path) -> std::path::PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Serialises `value` as pretty JSON and writes it atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| Error::Data {
        context: path.display().to_string(),
        what: e.to_string(),
    })?;
    write_atomic(path, text.as_bytes())
}

/// Checks that `value` of option `name` lies in [lo, hi]; the error names the option, the value
/// and the range. Run sizes are checked with it before anything is allocated.
pub fn check_range(name: &str, value: usize, lo: usize, hi: usize) -> Result<()> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(Error::param(
            name,
            value,
            format!("must lie in [{lo}, {hi}]"),
        ))
    }
}

/// Memory this process can still get, bytes: the smallest of the machine's `MemAvailable`, what
/// is left under the address-space limit (`ulimit -v`, RLIMIT_AS) and what is left under the
/// cgroup's memory limit (v2 `memory.max`, v1 `memory.limit_in_bytes`); `None` where none of
/// them can be read (not Linux).
pub fn available_memory() -> Option<u128> {
    let read = |p: &str| std::fs::read_to_string(p).ok();
    let number = |t: Option<String>| t.and_then(|t| t.trim().parse::<u128>().ok());
    let mut limits = Vec::new();
    if let Some(text) = read("/proc/meminfo") {
        let kib = text
            .lines()
            .find(|l| l.starts_with("MemAvailable:"))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<u128>().ok());
        limits.extend(kib.map(|k| k * 1024));
    }
    #[cfg(target_os = "linux")]
    {
        let mut lim = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit writes one rlimit struct into the valid pointer it is given.
        let ok = unsafe { libc::getrlimit(libc::RLIMIT_AS, &mut lim) } == 0;
        if ok && lim.rlim_cur != libc::RLIM_INFINITY {
            // The address space already in use: /proc/self/statm's first field, in pages.
            let pages = read("/proc/self/statm")
                .and_then(|t| {
                    t.split_whitespace()
                        .next()
                        .and_then(|v| v.parse::<u128>().ok())
                })
                .unwrap_or(0);
            // SAFETY: sysconf has no preconditions.
            let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) }.max(4096) as u128;
            limits.push(u128::from(lim.rlim_cur).saturating_sub(pages * page));
        }
    }
    for (max, current) in [
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
        (
            "/sys/fs/cgroup/memory/memory.limit_in_bytes",
            "/sys/fs/cgroup/memory/memory.usage_in_bytes",
        ),
    ] {
        // "max" (v2) or a huge number (v1) mean no limit; either fails the parse or is larger
        // than the machine.
        if let Some(m) = number(read(max)) {
            let used = number(read(current)).unwrap_or(0);
            limits.push(m.saturating_sub(used));
        }
    }
    limits.into_iter().min()
}

/// Reads a text input file of at most `max` bytes: it must be a regular file (not a device
/// such as /dev/zero, a pipe or a folder), no larger than `max`, and UTF-8. The read itself is
/// bounded too, so a file that grows meanwhile cannot exhaust memory.
pub fn read_capped(path: &Path, max: u64) -> Result<String> {
    use std::io::Read;
    let fail = |what: String| Error::io(path, std::io::Error::other(what));
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(fail(
            "is not a regular file (a folder, device or pipe cannot be read as input)".into(),
        ));
    }
    let too_big = |n: u64| fail(format!("is {n} bytes, more than the {max} accepted"));
    if meta.len() > max {
        return Err(too_big(meta.len()));
    }
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut bytes = Vec::new();
    file.take(max + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > max {
        return Err(too_big(bytes.len() as u64));
    }
    String::from_utf8(bytes).map_err(|e| fail(format!("is not UTF-8 text: {e}")))
}

/// The largest results-folder or manifest text file read (config.toml, best.json,
/// trajectory.csv, a manifest), bytes.
pub const MAX_TEXT_BYTES: u64 = 256 << 20;

/// Fails, saying how much is needed and how much there is, when `bytes` (an estimate of what
/// `what` will allocate) exceed the available memory.
pub fn check_memory(what: &str, bytes: u128) -> Result<()> {
    let gib = |b: u128| b as f64 / (1u128 << 30) as f64;
    match available_memory() {
        Some(avail) if bytes > avail => Err(Error::Data {
            context: what.to_string(),
            what: format!(
                "needs about {:.1} GiB of memory, but only {:.1} GiB are available",
                gib(bytes),
                gib(avail)
            ),
        }),
        _ => Ok(()),
    }
}

/// Formats a float for CSV: shortest round-trip representation, `inf`/`nan` spelled out.
pub fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else if v.is_nan() {
        "nan".into()
    } else if v > 0.0 {
        "inf".into()
    } else {
        "-inf".into()
    }
}

/// A CSV field: quoted (RFC 4180, inner quotes doubled) when it holds a comma, quote or line
/// break. Names are validated at load; this keeps the file well-formed whatever reaches it.
pub fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

/// The one CSV writer every file goes through (logbooks, trajectories, playback, exports,
/// experiment tables): a header of quoted names, then rows of exactly as many cells, `\n`
/// line ends. Numbers are spelled by [`num`] (shortest round-trip, `inf`/`nan`) unless a cell
/// asks for fixed decimals.
#[derive(Debug, Clone)]
pub struct Csv {
    text: String,
    columns: usize,
    rows: usize,
}

/// One row being written; [`Csv::row`] ends it.
pub struct CsvRow<'a> {
    text: &'a mut String,
    cells: usize,
}

impl CsvRow<'_> {
    fn sep(&mut self) {
        if self.cells > 0 {
            self.text.push(',');
        }
        self.cells += 1;
    }
    /// A cell written with `Display` (integers, preformatted text that needs no quoting).
    pub fn cell(&mut self, v: impl std::fmt::Display) -> &mut Self {
        use std::fmt::Write as _;
        self.sep();
        let _ = write!(self.text, "{v}");
        self
    }
    /// A text cell, quoted when it must be.
    pub fn text(&mut self, v: &str) -> &mut Self {
        self.sep();
        self.text.push_str(&csv_field(v));
        self
    }
    /// A number as [`num`] spells it.
    pub fn num(&mut self, v: f64) -> &mut Self {
        self.sep();
        self.text.push_str(&num(v));
        self
    }
    /// A number, empty when it is not finite (a gap in a marker trajectory).
    pub fn num_or_empty(&mut self, v: f64) -> &mut Self {
        self.sep();
        if v.is_finite() {
            self.text.push_str(&num(v));
        }
        self
    }
    /// Numbers as [`num`] spells them.
    pub fn nums<'v>(&mut self, vs: impl IntoIterator<Item = &'v f64>) -> &mut Self {
        for v in vs {
            self.num(*v);
        }
        self
    }
}

impl Csv {
    /// A table with these column names.
    pub fn new<S: AsRef<str>>(header: impl IntoIterator<Item = S>) -> Csv {
        let mut text = String::new();
        let mut columns = 0;
        for (i, h) in header.into_iter().enumerate() {
            if i > 0 {
                text.push(',');
            }
            text.push_str(&csv_field(h.as_ref()));
            columns += 1;
        }
        text.push('\n');
        Csv {
            text,
            columns,
            rows: 0,
        }
    }

    /// Appends one row, its cells written by `fill`; it must write one cell per column.
    pub fn row(&mut self, fill: impl FnOnce(&mut CsvRow<'_>)) {
        let mut row = CsvRow {
            text: &mut self.text,
            cells: 0,
        };
        fill(&mut row);
        debug_assert_eq!(
            row.cells, self.columns,
            "a CSV row with the wrong cell count"
        );
        self.text.push('\n');
        self.rows += 1;
    }

    /// Data rows written so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The file's text.
    pub fn into_string(self) -> String {
        self.text
    }

    /// Writes the table to `path` atomically.
    pub fn write(self, path: &Path) -> Result<()> {
        write_atomic(path, self.text.as_bytes())
    }
}

/// SHA-256 of a file, hex.
pub fn sha256_file(path: &Path) -> Result<String> {
    use sha2::Digest;
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    Ok(format!("{:x}", sha2::Sha256::digest(&bytes)))
}

/// SHA-256 (hex) of the little-endian bytes of `values` (fingerprints of start points).
pub fn sha256_f64(values: &[f64]) -> String {
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    for v in values {
        h.update(v.to_le_bytes());
    }
    format!("{:x}", h.finalize())
}

/// Serde helpers that keep non-finite floats in JSON (as the strings `inf`, `-inf`, `nan`),
/// which plain JSON numbers cannot hold; used for checkpoints and logbooks.
pub mod json_f64 {
    use serde::{Deserialize, Deserializer, Serializer};

    #[derive(serde::Serialize, Deserialize)]
    #[serde(untagged)]
    enum Repr {
        Num(f64),
        Text(String),
        /// `null`, what serde_json writes for a non-finite float: read as NaN.
        Null,
    }

    fn to_repr(v: f64) -> Repr {
        if v.is_finite() {
            Repr::Num(v)
        } else {
            Repr::Text(super::num(v))
        }
    }

    fn from_repr<E: serde::de::Error>(r: Repr) -> Result<f64, E> {
        match r {
            Repr::Num(v) => Ok(v),
            Repr::Null => Ok(f64::NAN),
            Repr::Text(s) => match s.as_str() {
                "inf" => Ok(f64::INFINITY),
                "-inf" => Ok(f64::NEG_INFINITY),
                "nan" => Ok(f64::NAN),
                other => Err(E::custom(format!("`{other}` is not a number"))),
            },
        }
    }

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        serde::Serialize::serialize(&to_repr(*v), s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        from_repr(Repr::deserialize(d)?)
    }

    /// The same for `Vec<f64>`.
    pub mod vec {
        use super::*;

        pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
            s.collect_seq(v.iter().map(|x| to_repr(*x)))
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
            Vec::<Repr>::deserialize(d)?
                .into_iter()
                .map(from_repr)
                .collect()
        }
    }
}

/// `n` and the noun's singular or plural form: `1 run`, `3 runs`.
pub fn plural(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}
