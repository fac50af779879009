//! The in-memory motion: `T` frames × `K` labelled markers × xyz, metres, z-up (§1).

use std::path::{Path, PathBuf};

/// Which reader produced a motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    C3d,
    AsfAmc,
    Bvh,
}

impl Format {
    /// The name used in reports (`c3d`, `asf-amc`, `bvh`).
    pub fn name(self) -> &'static str {
        match self {
            Format::C3d => "c3d",
            Format::AsfAmc => "asf-amc",
            Format::Bvh => "bvh",
        }
    }
}

/// Vertical axis of a recording as stored in its file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UpAxis {
    Y,
    Z,
}

/// Summary of the analog block of a C3D file (channels are not loaded).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct AnalogSummary {
    /// Number of analog channels.
    pub channels: usize,
    /// Analog sample rate in Hz (0 when there are no channels).
    pub rate: f64,
    /// Analog samples per video frame.
    pub samples_per_frame: usize,
    /// Channel labels, trimmed.
    pub labels: Vec<String>,
}

/// A loaded motion.
///
/// Positions are stored marker-major: marker `k`'s trajectory is the contiguous slice
/// `positions[k * frames .. (k + 1) * frames]`. Units are metres and the frame is z-up
/// (a y-up file is rotated with (x, y, z) → (x, −z, y) on load, §1.4). A missing sample
/// (negative residual, NaN, or exactly (0, 0, 0) in the file) is stored as NaN in all three
/// coordinates until [`crate::mocap::gaps::fill_gaps`] replaces it.
#[derive(Debug, Clone)]
pub struct Motion {
    /// The file this motion was read from.
    pub source: PathBuf,
    pub format: Format,
    /// Video frame rate, Hz.
    pub fps: f64,
    /// Frame number of the first frame as the file numbers it (1 for most files).
    pub first_frame: i64,
    /// The units the file stored positions in (`mm`, `cm`, `m`, `in`, ...).
    pub file_units: String,
    /// The vertical axis of the file as detected (or overridden); data here are always z-up.
    pub file_up: UpAxis,
    /// Marker labels, trimmed, in file order.
    pub labels: Vec<String>,
    /// For a skeleton file (ASF/AMC, BVH), where the "markers" are joints: each marker's
    /// parent joint (its index in `labels`; `None` for the hierarchy's root). `None` for
    /// marker files (C3D). Used by the skeleton forms of the marker sets (§2.1).
    pub skeleton: Option<Vec<Option<usize>>>,
    /// Number of frames `T`.
    pub frames: usize,
    /// `K * T` positions in metres, z-up, marker-major.
    pub positions: Vec<[f64; 3]>,
    /// Analog summary (C3D only).
    pub analog: Option<AnalogSummary>,
    /// Non-fatal observations made while reading (e.g. missing POINT:UNITS).
    pub warnings: Vec<String>,
}

impl Motion {
    /// Number of markers `K`.
    pub fn markers(&self) -> usize {
        self.labels.len()
    }

    /// Duration in seconds, `T / fps`.
    pub fn duration(&self) -> f64 {
        self.frames as f64 / self.fps
    }

    /// Marker `k`'s trajectory, `T` samples.
    pub fn trajectory(&self, k: usize) -> &[[f64; 3]] {
        &self.positions[k * self.frames..(k + 1) * self.frames]
    }

    /// Number of missing (NaN) samples of marker `k`.
    pub fn missing(&self, k: usize) -> usize {
        self.trajectory(k)
            .iter()
            .filter(|p| p.iter().any(|c| c.is_nan()))
            .count()
    }

    /// Index of the marker whose label matches `name` (§1.2): case-insensitive, and a label
    /// prefixed by a subject name (`Dancer:LSHO`) matches `LSHO`. An exact match wins over
    /// a prefixed one.
    pub fn find_label(&self, name: &str) -> Option<usize> {
        let exact = self
            .labels
            .iter()
            .position(|l| l.eq_ignore_ascii_case(name));
        exact.or_else(|| {
            self.labels
                .iter()
                .position(|l| strip_subject(l).eq_ignore_ascii_case(name))
        })
    }

    /// Rotates y-up data into z-up in place: (x, y, z) → (x, −z, y) (§1.4).
    pub fn rotate_y_up_to_z_up(&mut self) {
        for p in &mut self.positions {
            *p = [p[0], -p[2], p[1]];
        }
    }

    /// The file name for messages.
    pub fn name(&self) -> String {
        file_name(&self.source)
    }
}

/// The part of a label after its last `:` (the subject prefix removed), trimmed.
pub fn strip_subject(label: &str) -> &str {
    match label.rfind(':') {
        Some(i) => label[i + 1..].trim(),
        None => label.trim(),
    }
}

/// A path's file name as a string, for messages and reports.
pub fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

/// Metres per unit for a `POINT:UNITS`-style string, or `None` if unknown.
pub fn metres_per_unit(units: &str) -> Option<f64> {
    match units.trim().to_ascii_lowercase().as_str() {
        "mm" | "millimeter" | "millimeters" | "millimetre" | "millimetres" => Some(1e-3),
        "cm" | "centimeter" | "centimeters" | "centimetre" | "centimetres" => Some(1e-2),
        "m" | "meter" | "meters" | "metre" | "metres" => Some(1.0),
        "in" | "inch" | "inches" => Some(0.0254),
        _ => None,
    }
}
