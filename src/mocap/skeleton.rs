//! What the skeleton formats (ASF/AMC and BVH) share: 3×3 rotations about the file's axes, and
//! reading their text within a memory budget (a bounded read, line endings normalised, finite
//! numbers or an error naming the line).

use std::path::Path;

use crate::error::{Error, Result};

/// A 3×3 rotation matrix, row-major, acting on column vectors.
pub(crate) type Mat3 = [[f64; 3]; 3];

/// The identity rotation.
pub(crate) const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// A coordinate axis of the file's frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    /// Index of the axis in an xyz triple.
    pub(crate) fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }

    pub(crate) fn from_char(c: char) -> Option<Axis> {
        match c.to_ascii_uppercase() {
            'X' => Some(Axis::X),
            'Y' => Some(Axis::Y),
            'Z' => Some(Axis::Z),
            _ => None,
        }
    }
}

/// `a · b`.
pub(crate) fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, cell) in row.iter_mut().enumerate() {
            *cell = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

/// `m · v`.
pub(crate) fn mat_vec(m: &Mat3, v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2])
}

/// The transpose, which is the inverse of a rotation.
pub(crate) fn transpose(m: &Mat3) -> Mat3 {
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[j][i]))
}

/// Right-handed rotation by `angle` radians about `axis`.
pub(crate) fn axis_rotation(axis: Axis, angle: f64) -> Mat3 {
    let (s, c) = angle.sin_cos();
    match axis {
        Axis::X => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        Axis::Y => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        Axis::Z => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    }
}

/// Reads a file's bytes, or says which file could not be read.
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// Decodes a text file's bytes lossily (non-UTF-8 bytes become U+FFFD) and turns CRLF and bare
/// CR line endings into LF, so line numbers are right whatever the file mixes.
pub(crate) fn decode_text(bytes: &[u8]) -> String {
    let text = String::from_utf8_lossy(bytes);
    text.replace("\r\n", "\n").replace('\r', "\n")
}

/// Bytes a reader may allocate for a motion's frames per byte of the files it reads, on top of
/// [`READ_BUDGET_FLOOR`]. Marker count and frame count come from different places (ASF bones ×
/// AMC frames, BVH nodes × `Frames:`), so their product is not bounded by the input size: a
/// skeleton with thousands of bones and a long motion would otherwise allocate gigabytes from a
/// megabyte of text. Real recordings need 0.5–2 bytes per input byte (HDM05's ASF/AMC 1.6, the
/// BVH fixture 0.5); a root-only AMC with terse numbers for a 30-bone skeleton, the most
/// output per byte a plausible file gives, about 50.
pub const READ_BYTES_PER_INPUT_BYTE: u128 = 64;
/// The part of the read budget that does not depend on the input size (small files may make
/// a few hundred kilobytes of output with any skeleton).
pub const READ_BUDGET_FLOOR: u128 = 1 << 20;

/// The most bytes a reader may allocate for the frames of a motion read from `input_bytes`
/// bytes of files.
pub fn read_budget(input_bytes: usize) -> u128 {
    READ_BYTES_PER_INPUT_BYTE * input_bytes as u128 + READ_BUDGET_FLOOR
}

/// Checks, before allocating, that `needed` bytes for `markers` × `frames` lie within the read
/// budget of `input_bytes` and within the memory the machine has; the error names `path`,
/// `what` the markers are, both counts and the bytes.
pub(crate) fn check_read_size(
    path: &Path,
    what: &str,
    markers: usize,
    frames: usize,
    needed: u128,
    input_bytes: usize,
) -> Result<()> {
    let budget = read_budget(input_bytes);
    let mib = |b: u128| b as f64 / (1u128 << 20) as f64;
    if needed > budget {
        return Err(Error::format(
            path,
            format!(
                "{markers} markers ({what}) × {frames} frames need {needed} bytes ({:.1} MiB), \
                 more than the {budget} bytes ({:.1} MiB) a reader allows for {input_bytes} bytes \
                 of input ({READ_BYTES_PER_INPUT_BYTE} per byte + {READ_BUDGET_FLOOR}); \
                 the marker count does not fit this motion (wrong or corrupt file?)",
                mib(needed),
                mib(budget)
            ),
        ));
    }
    crate::io::check_memory(&crate::mocap::motion::file_name(path), needed)
}

/// Parses a finite number, or says which token on which line is wrong.
pub(crate) fn parse_finite(path: &Path, line: usize, token: &str, what: &str) -> Result<f64> {
    match token.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(Error::format(
            path,
            format!("line {line}: {what}: `{token}` is not a finite number"),
        )),
    }
}
