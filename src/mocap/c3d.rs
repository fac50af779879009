//! C3D reader and writer (§1.2): Intel, DEC and MIPS processor types, float and
//! integer-scaled points, `POINT:LABELS`/`LABELS2`…, residuals and occluded samples.
//!
//! Every offset and count read from the file is checked against the file's length before it
//! is used, so a corrupt or hostile file yields [`Error::Format`] and never a panic or an
//! allocation sized by an untrusted number.

use std::collections::HashMap;
use std::path::Path;

use crate::error::{Error, Result};
use crate::mocap::motion::{metres_per_unit, AnalogSummary, Format, Motion, UpAxis};

/// The processor type byte of the parameter section: it fixes the byte order of integers
/// and the float encoding of the whole file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Processor {
    /// Little-endian, IEEE floats (byte 84).
    Intel,
    /// Little-endian integers, VAX F-floats (byte 85).
    Dec,
    /// Big-endian, IEEE floats (byte 86).
    Mips,
}

impl Processor {
    fn from_byte(b: u8) -> Option<Processor> {
        match b {
            84 => Some(Processor::Intel),
            85 => Some(Processor::Dec),
            86 => Some(Processor::Mips),
            _ => None,
        }
    }

    /// Name as used by the C3D documentation.
    pub fn name(self) -> &'static str {
        match self {
            Processor::Intel => "Intel",
            Processor::Dec => "DEC",
            Processor::Mips => "MIPS",
        }
    }

    fn u16(self, b: [u8; 2]) -> u16 {
        match self {
            Processor::Mips => u16::from_be_bytes(b),
            _ => u16::from_le_bytes(b),
        }
    }

    fn f32(self, b: [u8; 4]) -> f32 {
        match self {
            Processor::Intel => f32::from_le_bytes(b),
            Processor::Mips => f32::from_be_bytes(b),
            Processor::Dec => dec_to_ieee(b),
        }
    }
}

/// A VAX F-float: the two 16-bit halves are swapped relative to IEEE and the exponent bias is
/// 128 instead of 127 (with the hidden bit at 0.1 instead of 1.0), i.e. the value is
/// IEEE(swapped) / 4. An exponent of 0 is zero in DEC.
fn dec_to_ieee(b: [u8; 4]) -> f32 {
    if b[1] & 0x7f == 0 && b[0] & 0x80 == 0 {
        return 0.0;
    }
    f32::from_le_bytes([b[2], b[3], b[0], b[1]]) / 4.0
}

/// One parameter's raw value.
#[derive(Debug, Clone)]
struct Param {
    ty: i8,
    dims: Vec<usize>,
    data: Vec<u8>,
}

/// A parsed C3D file in file units, before conversion into a [`Motion`].
#[derive(Debug, Clone)]
pub struct C3dFile {
    pub processor: Processor,
    /// `POINT:SCALE` (negative: float storage).
    pub scale: f32,
    /// `POINT:RATE` (or the header rate), Hz.
    pub rate: f64,
    /// Header first frame.
    pub first_frame: i64,
    /// Frames in the data section.
    pub frames: usize,
    /// Point labels, trimmed, one per stored point.
    pub labels: Vec<String>,
    /// `POINT:UNITS`, if present.
    pub units: Option<String>,
    /// `POINT:Y_SCREEN`, if present.
    pub y_screen: Option<String>,
    /// Frame-major points: `points[t * labels.len() + k] = [x, y, z, residual]` in file units;
    /// residual −1 marks an invalid (occluded) sample, as py-c3d reports it.
    pub points: Vec<[f32; 4]>,
    pub analog: AnalogSummary,
}

struct Reader<'a> {
    path: &'a Path,
    bytes: &'a [u8],
    proc: Processor,
}

impl<'a> Reader<'a> {
    fn err(&self, what: impl Into<String>) -> Error {
        Error::format(self.path, what)
    }
    fn slice(&self, off: usize, len: usize, what: &str) -> Result<&'a [u8]> {
        off.checked_add(len)
            .and_then(|end| self.bytes.get(off..end))
            .ok_or_else(|| {
                self.err(format!(
                    "{what}: needs bytes {off}..{} but the file has only {} bytes (truncated?)",
                    off.saturating_add(len),
                    self.bytes.len()
                ))
            })
    }
    fn u8(&self, off: usize, what: &str) -> Result<u8> {
        Ok(self.slice(off, 1, what)?[0])
    }
    fn u16(&self, off: usize, what: &str) -> Result<u16> {
        let s = self.slice(off, 2, what)?;
        Ok(self.proc.u16([s[0], s[1]]))
    }
    fn f32(&self, off: usize, what: &str) -> Result<f32> {
        let s = self.slice(off, 4, what)?;
        Ok(self.proc.f32([s[0], s[1], s[2], s[3]]))
    }
}

/// Reads a C3D file into a [`Motion`]: metres, z-up, NaN for missing samples (§1.2–§1.4).
/// `up` overrides the detected vertical axis.
pub fn read_c3d(path: &Path, up: Option<UpAxis>) -> Result<Motion> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let file = parse_c3d(path, &bytes)?;
    file.into_motion(path, up)
}

/// Parses the bytes of a C3D file. Values stay in file units.
pub fn parse_c3d(path: &Path, bytes: &[u8]) -> Result<C3dFile> {
    let (r, header) = parse_header(path, bytes)?;
    let params = parse_params(&r, header.param_start)?;
    let layout = point_layout(&r, &params, &header)?;
    let get = |g: &str, n: &str| params.get(&(g.to_string(), n.to_string()));
    let labels = point_labels(&r, &params, header.points)?;
    let units = get("POINT", "UNITS")
        .map(|p| param_string(&r, p, "POINT:UNITS"))
        .transpose()?
        .map(|v| v.into_iter().next().unwrap_or_default());
    let y_screen = get("POINT", "Y_SCREEN")
        .map(|p| param_string(&r, p, "POINT:Y_SCREEN"))
        .transpose()?
        .and_then(|v| v.into_iter().next());
    let points = read_points(&r, &layout)?;
    let analog = analog_summary(&r, &params, layout.rate, header.analog_total)?;
    Ok(C3dFile {
        processor: r.proc,
        scale: layout.scale,
        rate: layout.rate,
        first_frame: layout.first_frame,
        frames: layout.frames,
        labels,
        units,
        y_screen,
        points,
        analog,
    })
}

/// The 512-byte header's words that the parameter section may override.
struct Header {
    /// Byte offset of the parameter section.
    param_start: usize,
    points: usize,
    /// Analog samples per frame, all channels together.
    analog_total: usize,
    first: i64,
    last: i64,
    scale: f32,
    data_block: usize,
    rate: f32,
}

/// Where the point data lie and how they are stored, from the header and the parameters.
struct PointLayout {
    /// `POINT:SCALE`, or the header's (negative: float storage).
    scale: f32,
    /// `POINT:RATE`, or the header's, Hz.
    rate: f64,
    first_frame: i64,
    frames: usize,
    /// Points per frame.
    points: usize,
    /// Byte offset of the data section.
    data_start: usize,
    /// Bytes per stored value: 4 for floats, 2 for integers.
    word: usize,
    /// Bytes per frame, points and analog samples together.
    frame_bytes: usize,
}

/// Parses the header: the key byte, the parameter block's processor type and the header words.
fn parse_header<'a>(path: &'a Path, bytes: &'a [u8]) -> Result<(Reader<'a>, Header)> {
    if bytes.len() < 512 {
        return Err(Error::format(
            path,
            format!(
                "only {} bytes: a C3D file has at least a 512-byte header",
                bytes.len()
            ),
        ));
    }
    if bytes[1] != 0x50 {
        return Err(Error::format(
            path,
            format!(
                "not a C3D file: byte 2 is 0x{:02x}, the C3D key 0x50 was expected",
                bytes[1]
            ),
        ));
    }
    let param_block = bytes[0] as usize;
    if param_block == 0 {
        return Err(Error::format(path, "header points to parameter block 0"));
    }
    let pstart = (param_block - 1) * 512;
    if pstart + 4 > bytes.len() {
        return Err(Error::format(
            path,
            format!(
                "parameter block {param_block} starts at byte {pstart}, past the end of the {}-byte file",
                bytes.len()
            ),
        ));
    }
    let proc_byte = bytes[pstart + 3];
    let proc = Processor::from_byte(proc_byte).ok_or_else(|| {
        Error::format(
            path,
            format!(
                "unknown processor type byte {proc_byte} (expected 84 Intel, 85 DEC or 86 MIPS)"
            ),
        )
    })?;
    let r = Reader { path, bytes, proc };

    // Header words (1-based word numbers in the C3D documentation).
    let header = Header {
        param_start: pstart,
        points: r.u16(2, "header point count")? as usize,
        analog_total: r.u16(4, "header analog count")? as usize,
        first: r.u16(6, "header first frame")? as i64,
        last: r.u16(8, "header last frame")? as i64,
        scale: r.f32(12, "header scale")?,
        data_block: r.u16(16, "header data block")? as usize,
        rate: r.f32(20, "header frame rate")?,
    };
    Ok((r, header))
}

/// Parses the point scale, rate, data start and frame range from the parameters (or the
/// header), and checks that the data section they describe fits in the file.
fn point_layout(
    r: &Reader,
    params: &HashMap<(String, String), Param>,
    hdr: &Header,
) -> Result<PointLayout> {
    let get = |g: &str, n: &str| params.get(&(g.to_string(), n.to_string()));
    let scale = match get("POINT", "SCALE") {
        Some(p) => param_f32(r, p, "POINT:SCALE")?,
        None => hdr.scale,
    };
    if !scale.is_finite() || scale == 0.0 {
        return Err(r.err(format!(
            "POINT:SCALE is {scale}; it must be finite and non-zero"
        )));
    }
    let rate = match get("POINT", "RATE") {
        Some(p) => param_f32(r, p, "POINT:RATE")? as f64,
        None => hdr.rate as f64,
    };
    if !(rate.is_finite() && rate > 0.0) {
        return Err(r.err(format!("frame rate POINT:RATE is {rate}; it must be > 0")));
    }
    let data_block = match get("POINT", "DATA_START") {
        Some(p) if hdr.data_block == 0 => param_u16(r, p, "POINT:DATA_START")? as usize,
        _ => hdr.data_block,
    };
    if data_block == 0 {
        return Err(r.err("data section starts at block 0"));
    }
    let data_start = (data_block - 1) * 512;
    let (frames, first_frame) = frame_range(r, params, hdr)?;

    let word = if scale < 0.0 { 4 } else { 2 };
    let frame_bytes = (hdr.points * 4 + hdr.analog_total) * word;
    if frames > 0 && frame_bytes == 0 {
        return Err(r.err("frames are declared but a frame holds no points and no analog data"));
    }
    let available = r.bytes.len().saturating_sub(data_start);
    let needed = frames.saturating_mul(frame_bytes);
    if needed > available {
        return Err(r.err(format!(
            "the header declares {frames} frames of {frame_bytes} bytes ({needed} bytes) from byte {data_start}, \
             but only {available} bytes follow (truncated file or corrupt frame count)"
        )));
    }
    Ok(PointLayout {
        scale,
        rate,
        first_frame,
        frames,
        points: hdr.points,
        data_start,
        word,
        frame_bytes,
    })
}

/// Parses the frame count and first frame: the header's, unless the parameters give more.
fn frame_range(
    r: &Reader,
    params: &HashMap<(String, String), Param>,
    hdr: &Header,
) -> Result<(usize, i64)> {
    let get = |g: &str, n: &str| params.get(&(g.to_string(), n.to_string()));
    // The header holds 16-bit frame numbers; long recordings carry the true range in
    // TRIAL:ACTUAL_START/END_FIELD (two 16-bit words each) or POINT:FRAMES.
    let mut frames = if hdr.last >= hdr.first {
        (hdr.last - hdr.first + 1) as usize
    } else {
        0
    };
    let mut first_frame = hdr.first;
    if let (Some(s), Some(e)) = (
        get("TRIAL", "ACTUAL_START_FIELD"),
        get("TRIAL", "ACTUAL_END_FIELD"),
    ) {
        let (s, e) = (param_u32(r, s)?, param_u32(r, e)?);
        if let (Some(s), Some(e)) = (s, e) {
            // In u64: start 0 and end 2^32 − 1 are 2^32 frames, which overflow a u32.
            let count = (e as u64 + 1).saturating_sub(s as u64) as usize;
            if e >= s && count > frames {
                frames = count;
                first_frame = s as i64;
            }
        }
    }
    if let Some(p) = get("POINT", "FRAMES") {
        let n = if p.ty == 4 {
            param_f32(r, p, "POINT:FRAMES")? as f64
        } else {
            param_u16(r, p, "POINT:FRAMES")? as f64
        };
        if n.is_finite() && n > frames as f64 && hdr.last == 65535 {
            frames = n as usize;
        }
    }
    Ok((frames, first_frame))
}

/// Parses the points of the data section, frame-major, as `[x, y, z, residual]`.
fn read_points(r: &Reader, layout: &PointLayout) -> Result<Vec<[f32; 4]>> {
    // Points: 4 words each; the 4th holds the camera mask (high byte) and residual
    // (low byte × |scale|), negative when the sample is invalid.
    let scale = layout.scale;
    let float = scale < 0.0;
    let word = layout.word;
    let abs_scale = scale.abs();
    let mut points = Vec::with_capacity(layout.frames * layout.points);
    for t in 0..layout.frames {
        let base = layout.data_start + t * layout.frame_bytes;
        for k in 0..layout.points {
            let off = base + k * 4 * word;
            let (xyz, w4) = if float {
                let v = [
                    r.f32(off, "point")?,
                    r.f32(off + 4, "point")?,
                    r.f32(off + 8, "point")?,
                ];
                (v, r.f32(off + 12, "point")?)
            } else {
                let i = |o| -> Result<f32> { Ok(r.u16(o, "point")? as i16 as f32 * scale) };
                (
                    [i(off)?, i(off + 2)?, i(off + 4)?],
                    r.u16(off + 6, "point")? as i16 as f32,
                )
            };
            let w = if w4.is_finite() { w4 as i32 } else { -1 };
            let (xyz, res) = if w < 0 || w4.is_nan() {
                ([0.0; 3], -1.0)
            } else {
                let low = (w as i16 as u16 & 0xff) as f32;
                (xyz, low * abs_scale)
            };
            points.push([xyz[0], xyz[1], xyz[2], res]);
        }
    }
    Ok(points)
}

impl C3dFile {
    /// Converts to a [`Motion`] in metres and z-up; invalid samples become NaN.
    pub fn into_motion(self, path: &Path, up: Option<UpAxis>) -> Result<Motion> {
        let mut warnings = Vec::new();
        let units = match &self.units {
            Some(u) if !u.is_empty() => u.clone(),
            _ => {
                warnings.push("POINT:UNITS is missing; assuming mm".to_string());
                "mm".to_string()
            }
        };
        let to_m = metres_per_unit(&units).ok_or_else(|| {
            Error::format(
                path,
                format!("POINT:UNITS is `{units}`; expected mm, cm or m"),
            )
        })?;
        let file_up = match self.y_screen.as_deref().map(str::trim) {
            Some("+Y") | Some("-Y") => UpAxis::Y,
            _ => UpAxis::Z,
        };
        let k_count = self.labels.len();
        let mut positions = vec![[f64::NAN; 3]; k_count * self.frames];
        for t in 0..self.frames {
            for k in 0..k_count {
                let p = self.points[t * k_count + k];
                let missing = p[3] < 0.0
                    || p[..3].iter().any(|c| !c.is_finite())
                    || (p[0] == 0.0 && p[1] == 0.0 && p[2] == 0.0);
                if !missing {
                    positions[k * self.frames + t] =
                        [p[0] as f64 * to_m, p[1] as f64 * to_m, p[2] as f64 * to_m];
                }
            }
        }
        let mut motion = Motion {
            source: path.to_path_buf(),
            format: Format::C3d,
            fps: self.rate,
            first_frame: self.first_frame,
            file_units: units,
            file_up: up.unwrap_or(file_up),
            labels: self.labels,
            skeleton: None,
            frames: self.frames,
            positions,
            analog: Some(self.analog),
            warnings,
        };
        if motion.file_up == UpAxis::Y {
            motion.rotate_y_up_to_z_up();
        }
        Ok(motion)
    }
}

/// Parses the parameter section at byte `pstart` into its parameters by (group, name).
fn parse_params(r: &Reader, pstart: usize) -> Result<HashMap<(String, String), Param>> {
    let mut groups: HashMap<i16, String> = HashMap::new();
    let mut raw: Vec<(i8, String, Param)> = Vec::new();
    let mut off = pstart + 4;
    // Bytes the records read so far span. Records of a real file follow one another, so their
    // spans add up to less than the file; a corrupt `next` offset can make records overlap,
    // and then every record (at most 4 bytes further on) would copy up to the whole rest of
    // the file: memory quadratic in the file size.
    let mut spanned = 0usize;
    // Each record is at least 4 bytes further on, so this bounds the loop by the file size.
    while off + 4 <= r.bytes.len() {
        let nlen = r.u8(off, "parameter name length")? as i8;
        let id = r.u8(off + 1, "parameter group id")? as i8;
        if nlen == 0 || id == 0 {
            break;
        }
        let nlen = nlen.unsigned_abs() as usize;
        let name = String::from_utf8_lossy(r.slice(off + 2, nlen, "parameter name")?)
            .trim()
            .to_ascii_uppercase();
        let next_at = off + 2 + nlen;
        let next = r.u16(next_at, "parameter offset")? as i16;
        let body = next_at + 2;
        spanned += 2 + nlen + 2;
        if id < 0 {
            // -(-128) overflows an i8: the group ids are kept as i16.
            groups.insert(-(id as i16), name);
        } else {
            let ty = r.u8(body, "parameter type")? as i8;
            let ndim = r.u8(body + 1, "parameter dimensions")? as usize;
            let dims: Vec<usize> = r
                .slice(body + 2, ndim, "parameter dimensions")?
                .iter()
                .map(|&d| d as usize)
                .collect();
            let elem = match ty {
                -1 | 1 => 1usize,
                2 => 2,
                4 => 4,
                _ => {
                    return Err(r.err(format!(
                        "parameter `{name}` at byte {off} has unknown type {ty}"
                    )))
                }
            };
            // Dimensions are bytes, so this product is at most 255^7 × 4, but check anyway.
            let count = dims
                .iter()
                .try_fold(1usize, |a, &d| a.checked_mul(d))
                .and_then(|c| c.checked_mul(elem))
                .ok_or_else(|| r.err(format!("parameter `{name}` is impossibly large")))?;
            let data = r.slice(body + 2 + ndim, count, &format!("parameter `{name}` data"))?;
            spanned += 2 + ndim + count;
            if spanned > r.bytes.len() {
                return Err(r.err(format!(
                    "parameter `{name}` at byte {off}: the parameter records so far span \
                     {spanned} bytes, more than the {}-byte file (records overlap: corrupt \
                     parameter offsets)",
                    r.bytes.len()
                )));
            }
            let data = data.to_vec();
            raw.push((id, name, Param { ty, dims, data }));
        }
        if next <= 0 {
            break;
        }
        off = next_at + next as usize;
    }
    let mut out = HashMap::new();
    for (id, name, p) in raw {
        if let Some(g) = groups.get(&(id as i16)) {
            out.insert((g.clone(), name), p);
        }
    }
    Ok(out)
}

fn param_f32(r: &Reader, p: &Param, what: &str) -> Result<f32> {
    match (p.ty, p.data.len()) {
        (4, n) if n >= 4 => Ok(r.proc.f32([p.data[0], p.data[1], p.data[2], p.data[3]])),
        (2, n) if n >= 2 => Ok(r.proc.u16([p.data[0], p.data[1]]) as i16 as f32),
        _ => Err(r.err(format!("{what} is not a number"))),
    }
}

fn param_u16(r: &Reader, p: &Param, what: &str) -> Result<u16> {
    match (p.ty, p.data.len()) {
        (2, n) if n >= 2 => Ok(r.proc.u16([p.data[0], p.data[1]])),
        (4, n) if n >= 4 => {
            let v = r.proc.f32([p.data[0], p.data[1], p.data[2], p.data[3]]);
            if (0.0..=65535.0).contains(&v) {
                Ok(v as u16)
            } else {
                Err(r.err(format!("{what} is {v}, outside 0..65535")))
            }
        }
        _ => Err(r.err(format!("{what} is not an integer"))),
    }
}

/// A 32-bit value stored as two 16-bit words (low word first), as TRIAL:ACTUAL_*_FIELD are.
fn param_u32(r: &Reader, p: &Param) -> Result<Option<u32>> {
    if p.ty != 2 || p.data.len() < 4 {
        return Ok(None);
    }
    let lo = r.proc.u16([p.data[0], p.data[1]]) as u32;
    let hi = r.proc.u16([p.data[2], p.data[3]]) as u32;
    Ok(Some(lo | (hi << 16)))
}

/// A character parameter as its list of strings (first dimension = string length), trimmed.
/// Control characters other than NUL padding mean the value is not text: an error.
fn param_string(r: &Reader, p: &Param, what: &str) -> Result<Vec<String>> {
    if p.ty != -1 {
        return Err(r.err(format!("{what} is not a character parameter")));
    }
    let len = p.dims.first().copied().unwrap_or(p.data.len()).max(1);
    let mut out = Vec::new();
    for chunk in p.data.chunks(len) {
        let s: String = chunk.iter().map(|&b| b as char).collect();
        let s = s.trim_matches(|c: char| c == '\0' || c.is_whitespace());
        if let Some(c) = s.chars().find(|c| c.is_control()) {
            return Err(r.err(format!(
                "{what} entry {} contains the control character 0x{:02x}: labels must be text",
                out.len() + 1,
                c as u32
            )));
        }
        out.push(s.to_string());
    }
    Ok(out)
}

fn point_labels(
    r: &Reader,
    params: &HashMap<(String, String), Param>,
    n: usize,
) -> Result<Vec<String>> {
    let mut labels = Vec::new();
    let mut key = "LABELS".to_string();
    let mut i = 1;
    while let Some(p) = params.get(&("POINT".to_string(), key.clone())) {
        labels.extend(param_string(r, p, &format!("POINT:{key}"))?);
        if labels.len() >= n {
            break;
        }
        i += 1;
        key = format!("LABELS{i}");
    }
    labels.truncate(n);
    while labels.len() < n {
        labels.push(format!("*{}", labels.len()));
    }
    // A blank entry is an unlabelled point, named as a missing one is (a marker needs a name).
    for (k, l) in labels.iter_mut().enumerate() {
        if l.is_empty() {
            *l = format!("*{k}");
        }
    }
    Ok(labels)
}

fn analog_summary(
    r: &Reader,
    params: &HashMap<(String, String), Param>,
    point_rate: f64,
    total: usize,
) -> Result<AnalogSummary> {
    let get = |n: &str| params.get(&("ANALOG".to_string(), n.to_string()));
    let channels = match get("USED") {
        Some(p) => param_u16(r, p, "ANALOG:USED")? as usize,
        None => 0,
    };
    let rate = match get("RATE") {
        Some(p) if channels > 0 => param_f32(r, p, "ANALOG:RATE")? as f64,
        _ => 0.0,
    };
    let samples_per_frame = total.checked_div(channels).unwrap_or(0);
    let rate = if rate > 0.0 {
        rate
    } else {
        samples_per_frame as f64 * point_rate
    };
    let mut labels = match get("LABELS") {
        Some(p) => param_string(r, p, "ANALOG:LABELS")?,
        None => Vec::new(),
    };
    labels.truncate(channels);
    Ok(AnalogSummary {
        channels,
        rate,
        samples_per_frame,
        labels,
    })
}

/// Writes a motion as an Intel float C3D file (mm, z-up, residual 0 for valid samples and −1
/// for NaN ones). Long recordings store their frame range in TRIAL:ACTUAL_*_FIELD.
pub fn write_c3d(motion: &Motion) -> Vec<u8> {
    let k = motion.markers();
    let t_count = motion.frames;
    let mut params = ParamWriter::default();
    let point = params.group("POINT", 1);
    params.int(point, "USED", &[k as u16]);
    params.float(point, "SCALE", &[-1.0]);
    params.float(point, "RATE", &[motion.fps as f32]);
    params.int(point, "FRAMES", &[t_count.min(65535) as u16]);
    params.chars(point, "UNITS", &["mm".to_string()]);
    params.chars(point, "X_SCREEN", &["+X".to_string()]);
    params.chars(point, "Y_SCREEN", &["+Z".to_string()]);
    for (i, chunk) in motion.labels.chunks(255).enumerate() {
        let name = if i == 0 {
            "LABELS".to_string()
        } else {
            format!("LABELS{}", i + 1)
        };
        params.chars(point, &name, chunk);
    }
    let analog = params.group("ANALOG", 2);
    params.int(analog, "USED", &[0]);
    params.float(analog, "RATE", &[motion.fps as f32]);
    let trial = params.group("TRIAL", 3);
    let last = t_count.max(1) as u32;
    params.int(trial, "ACTUAL_START_FIELD", &[1, 0]);
    params.int(
        trial,
        "ACTUAL_END_FIELD",
        &[last as u16, (last >> 16) as u16],
    );
    let pbytes = params.finish();
    let param_blocks = (pbytes.len() + 4).div_ceil(512);
    let data_block = 2 + param_blocks;

    let mut out = vec![0u8; 512];
    out[0] = 2;
    out[1] = 0x50;
    let w = |out: &mut Vec<u8>, word: usize, v: u16| {
        out[(word - 1) * 2..word * 2].copy_from_slice(&v.to_le_bytes())
    };
    w(&mut out, 2, k as u16);
    w(&mut out, 3, 0);
    w(&mut out, 4, 1);
    w(&mut out, 5, t_count.min(65535) as u16);
    w(&mut out, 6, 0);
    out[12..16].copy_from_slice(&(-1.0f32).to_le_bytes());
    w(&mut out, 9, data_block as u16);
    w(&mut out, 10, 0);
    out[20..24].copy_from_slice(&(motion.fps as f32).to_le_bytes());
    w(&mut out, 150, 0x3039);

    let mut pblock = vec![0u8, 0, param_blocks as u8, 84];
    pblock.extend_from_slice(&pbytes);
    pblock.resize(param_blocks * 512, 0);
    out.extend_from_slice(&pblock);

    out.reserve(t_count * k * 16);
    for t in 0..t_count {
        for m in 0..k {
            let p = motion.positions[m * t_count + t];
            if p.iter().any(|c| !c.is_finite()) {
                for v in [0.0f32, 0.0, 0.0, -1.0] {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            } else {
                for c in p {
                    out.extend_from_slice(&((c * 1000.0) as f32).to_le_bytes());
                }
                out.extend_from_slice(&0.0f32.to_le_bytes());
            }
        }
    }
    let padded = out.len().div_ceil(512) * 512;
    out.resize(padded, 0);
    out
}

#[derive(Default)]
struct ParamWriter {
    bytes: Vec<u8>,
}

impl ParamWriter {
    fn record(&mut self, name: &str, id: i8, body: &[u8]) {
        self.bytes.push(name.len() as u8);
        self.bytes.push(id as u8);
        self.bytes.extend_from_slice(name.as_bytes());
        let next = (2 + body.len()) as u16;
        self.bytes.extend_from_slice(&next.to_le_bytes());
        self.bytes.extend_from_slice(body);
    }
    fn group(&mut self, name: &str, id: i8) -> i8 {
        self.record(name, -id, &[0]);
        id
    }
    fn param(&mut self, g: i8, name: &str, ty: i8, dims: &[u8], data: &[u8]) {
        let mut body = vec![ty as u8, dims.len() as u8];
        body.extend_from_slice(dims);
        body.extend_from_slice(data);
        body.push(0);
        self.record(name, g, &body);
    }
    fn int(&mut self, g: i8, name: &str, v: &[u16]) {
        let data: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        let dims: &[u8] = if v.len() == 1 { &[] } else { &[v.len() as u8] };
        self.param(g, name, 2, dims, &data);
    }
    fn float(&mut self, g: i8, name: &str, v: &[f32]) {
        let data: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        let dims: &[u8] = if v.len() == 1 { &[] } else { &[v.len() as u8] };
        self.param(g, name, 4, dims, &data);
    }
    fn chars(&mut self, g: i8, name: &str, v: &[String]) {
        let len = v.iter().map(|s| s.len()).max().unwrap_or(1).clamp(1, 255);
        let mut data = Vec::new();
        for s in v {
            let mut b: Vec<u8> = s.bytes().take(len).collect();
            b.resize(len, b' ');
            data.extend_from_slice(&b);
        }
        self.param(g, name, -1, &[len as u8, v.len() as u8], &data);
    }
    fn finish(mut self) -> Vec<u8> {
        // The last record's "next" offset is 0: nothing follows.
        self.bytes.extend_from_slice(&[0, 0, 0, 0]);
        self.bytes
    }
}
