//! ASF/AMC reader (Acclaim skeleton + motion, as shipped by HDM05 and CMU): forward kinematics
//! of the ASF skeleton turns every AMC frame into one position per bone end plus the root, in
//! metres, in the file's own y-up axes (§1.1, §1.4).
//!
//! Conventions (those of the Acclaim format and CMU's viewers):
//! - A rotation order such as `XYZ` lists the axes in the order they are *applied*, so with
//!   column vectors the matrix is `Rz·Ry·Rx`. The same holds for a bone's `dof` list.
//! - `C` is the rotation given by a bone's `axis` angles and order, `L` the frame's local rotation
//!   from its dof values; the bone's global rotation is `parent · C · L · C⁻¹`, and its end is
//!   `start + global · (direction · length)`, `start` being the parent's end (or the root).
//! - The root: translation from the AMC `TX TY TZ` values (axes the root `order` does not list keep
//!   the ASF `position`), rotation from `RX RY RZ` applied in the root `axis` order, with `C` from
//!   the root `orientation`. All-zero dof values therefore give the ASF rest pose.
//! - Lengths: `:units length u` means metres = value × (1/u) × 0.0254 (Vicon/CMU "inches / u").
//!
//! The rotation helpers and the text loader it shares with the BVH reader are in
//! [`super::skeleton`].

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::mocap::motion::{Format, Motion, UpAxis};
use crate::mocap::skeleton::{
    axis_rotation, check_read_size, decode_text, mat_mul, mat_vec, parse_finite, read_bytes,
    transpose, Axis, Mat3, IDENTITY,
};
use crate::vec3::add;

/// Metres per inch; ASF lengths are inches divided by the `:units length` value.
const METRES_PER_INCH: f64 = 0.0254;
/// Frame rate assumed when neither the caller nor the file name gives one (HDM05 and CMU rate).
const DEFAULT_AMC_FPS: f64 = 120.0;
/// A trailing `_<n>` below this is read as a take number (CMU `01_01`), not as a frame rate.
const MIN_FPS_FROM_NAME: f64 = 10.0;

/// Reads an ASF skeleton and an AMC motion and returns the positions of the root and of every
/// bone's end in every frame.
///
/// Markers: `root` first, then one per ASF bone in `:bonedata` order, labelled with the bone
/// name. Positions are in metres (ASF lengths and the AMC root translation are converted with
/// `:units length`, see the module notes) and in the file's own axes, which are y-up:
/// `file_up` is [`UpAxis::Y`] and the data are *not* rotated to z-up here.
///
/// The frame rate is `fps` if given, else a trailing `_<rate>` in the AMC file stem
/// (`HDM_mm_throwBasketball_011_120.amc` → 120 Hz), else 120 Hz with a warning.
/// `first_frame` is the first AMC frame number. Bones the AMC never mentions keep zero rotation.
///
/// Errors: [`Error::Io`] if a file cannot be read, [`Error::Format`] (file and line) for any
/// malformed content, or when the skeleton's markers × the motion's frames would need more
/// memory than [`read_budget`](crate::mocap::skeleton::read_budget) allows for the two files' size, [`Error::Parameter`] for a
/// non-positive `fps`.
pub fn read_asf_amc(asf: &Path, amc: &Path, fps: Option<f64>) -> Result<Motion> {
    let asf_bytes = read_bytes(asf)?;
    let amc_bytes = read_bytes(amc)?;
    parse_asf_amc(asf, &asf_bytes, amc, &amc_bytes, fps)
}

/// [`read_asf_amc`] on files already in memory: `asf_bytes` and `amc_bytes` are the contents
/// of the files `asf` and `amc` (the paths name them in messages, and the AMC's gives the frame
/// rate when `fps` is `None`).
pub fn parse_asf_amc(
    asf: &Path,
    asf_bytes: &[u8],
    amc: &Path,
    amc_bytes: &[u8],
    fps: Option<f64>,
) -> Result<Motion> {
    let asf_text = decode_text(asf_bytes);
    let skeleton = Skeleton::parse(asf, &asf_text)?;
    let asf_name = crate::mocap::motion::file_name(asf);
    let mut warnings: Vec<String> = skeleton
        .warnings
        .iter()
        .map(|w| format!("{asf_name}: {w}"))
        .collect();
    let fps = match fps {
        Some(f) if f.is_finite() && f > 0.0 => f,
        Some(f) => return Err(Error::param("fps", f, "must be a positive number of Hz")),
        None => fps_from_stem(amc).unwrap_or_else(|| {
            warnings.push(format!(
                "no frame rate given and none in the file name `{}`; assuming {DEFAULT_AMC_FPS} Hz",
                crate::mocap::motion::file_name(amc)
            ));
            DEFAULT_AMC_FPS
        }),
    };
    let amc_text = decode_text(amc_bytes);
    // Every frame gets a position for every bone, mentioned in the AMC or not, so check the
    // frames' memory (values while parsing, then positions) before any frame is stored.
    let k = skeleton.bones.len() + 1;
    let frames = content_lines(&amc_text)
        .filter(|(_, l)| frame_number_token(l).is_some())
        .count();
    let per_frame = k * std::mem::size_of::<[f64; 3]>()
        + skeleton.values_per_frame * std::mem::size_of::<f64>()
        + std::mem::size_of::<Vec<f64>>();
    check_read_size(
        asf,
        &format!(
            "the root and {} bones of this skeleton, for {}",
            skeleton.bones.len(),
            crate::mocap::motion::file_name(amc)
        ),
        k,
        frames,
        frames as u128 * per_frame as u128,
        asf_bytes.len() + amc_bytes.len(),
    )?;
    drop(asf_text);
    let amc_data = parse_amc(amc, &amc_text, &skeleton, &mut warnings)?;
    let frames = amc_data.frames.len();
    let mut positions = vec![[0.0; 3]; k * frames];
    let mut pose = vec![[0.0; 3]; k];
    for (t, values) in amc_data.frames.iter().enumerate() {
        skeleton.pose(values, amc_data.angle_scale, &mut pose);
        for (m, p) in pose.iter().enumerate() {
            positions[m * frames + t] = *p;
        }
    }
    let mut labels = Vec::with_capacity(k);
    labels.push("root".to_string());
    labels.extend(skeleton.bones.iter().map(|b| b.name.clone()));
    Ok(Motion {
        source: amc.to_path_buf(),
        format: Format::AsfAmc,
        fps,
        first_frame: amc_data.first_frame,
        file_units: skeleton.units_label.clone(),
        file_up: UpAxis::Y,
        labels,
        // Marker 0 is the root; bone b is marker b + 1 and its parent bone p marker p + 1.
        skeleton: Some(
            std::iter::once(None)
                .chain(
                    skeleton
                        .bones
                        .iter()
                        .map(|b| Some(b.parent.map_or(0, |p| p + 1))),
                )
                .collect(),
        ),
        frames,
        positions,
        analog: None,
        warnings,
    })
}

/// Finds the ASF skeleton for an AMC file: in the same directory, the `.asf` whose file stem is
/// the longest prefix of the AMC's stem (ASCII case-insensitive); else the only `.asf` in that
/// directory; else `None`.
pub fn find_asf_for(amc: &Path) -> Option<PathBuf> {
    let dir = match amc.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let amc_stem = amc.file_stem()?.to_string_lossy().to_ascii_lowercase();
    let mut asfs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension()
                    .is_some_and(|e| e.to_string_lossy().eq_ignore_ascii_case("asf"))
        })
        .collect();
    asfs.sort();
    let stem_len = |p: &PathBuf| -> Option<usize> {
        let stem = p.file_stem()?.to_string_lossy().to_ascii_lowercase();
        amc_stem.starts_with(&stem).then_some(stem.len())
    };
    let mut best: Option<(usize, &PathBuf)> = None;
    for p in &asfs {
        if let Some(len) = stem_len(p) {
            if best.is_none_or(|(l, _)| len > l) {
                best = Some((len, p));
            }
        }
    }
    match best {
        Some((_, p)) => Some(p.clone()),
        None if asfs.len() == 1 => asfs.pop(),
        None => None,
    }
}

/// The frame rate in a trailing `_<number>` of the file stem, if it is a plausible rate.
fn fps_from_stem(path: &Path) -> Option<f64> {
    let stem = path.file_stem()?.to_string_lossy().into_owned();
    let (_, tail) = stem.rsplit_once('_')?;
    if tail.is_empty() || !tail.bytes().all(|b| b.is_ascii_digit() || b == b'.') {
        return None;
    }
    let rate: f64 = tail.parse().ok()?;
    (rate.is_finite() && rate >= MIN_FPS_FROM_NAME).then_some(rate)
}

/// One value of the root's `order` line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RootChannel {
    Translation(Axis),
    Rotation(Axis),
}

/// One ASF bone; angles already in radians, lengths in file units.
#[derive(Debug)]
struct Bone {
    /// Line of the bone's `begin`, for messages.
    line: usize,
    name: String,
    direction: [f64; 3],
    length: f64,
    /// `C` from the `axis` line.
    c: Mat3,
    /// Rotation dofs in the order listed (and applied).
    dof: Vec<Axis>,
    /// Parent bone index; `None` for a child of the root.
    parent: Option<usize>,
    /// Index of this bone's first value in a frame's value vector.
    first_value: usize,
}

/// A parsed ASF file.
#[derive(Debug)]
struct Skeleton {
    /// Metres per ASF length unit.
    metres_per_unit: f64,
    units_label: String,
    /// Radians per ASF angle unit (the AMC default unless it says `:DEGREES`/`:RADIANS`).
    angle_scale: f64,
    root_order: Vec<RootChannel>,
    root_axis: [Axis; 3],
    /// In ASF length units.
    root_position: [f64; 3],
    root_c: Mat3,
    bones: Vec<Bone>,
    /// Bone indices with every parent before its children.
    fk_order: Vec<usize>,
    /// Values per frame: the root's, then each bone's dofs.
    values_per_frame: usize,
    warnings: Vec<String>,
}

/// A bone while its `begin` … `end` block is read.
#[derive(Default)]
struct BoneDraft {
    line: usize,
    name: Option<String>,
    direction: Option<[f64; 3]>,
    length: Option<f64>,
    axis: Option<([f64; 3], [Axis; 3])>,
    dof: Vec<Axis>,
    limits: Vec<f64>,
    limits_line: usize,
}

/// A skeleton while its ASF file is read, line by line.
struct SkeletonDraft<'a> {
    path: &'a Path,
    section: Section,
    warnings: Vec<String>,
    length_value: Option<f64>,
    angle_scale: f64,
    root_order: Option<Vec<RootChannel>>,
    root_axis: [Axis; 3],
    root_position: [f64; 3],
    root_orientation: [f64; 3],
    /// Bones whose `end` has been read.
    drafts: Vec<BoneDraft>,
    /// The bone whose `begin` … `end` block is open.
    draft: Option<BoneDraft>,
    /// Whether the last bone line was `limits`, so a line starting with `(` continues it.
    in_limits: bool,
    /// `(line, parent, children)` from `:hierarchy` (the parent once per line, not per child,
    /// so a long line of children does not copy a long parent name over and over).
    edges: Vec<(usize, String, Vec<String>)>,
    hierarchy_open: bool,
    seen_hierarchy: bool,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Section {
    Preamble,
    Units,
    Root,
    BoneData,
    Hierarchy,
    Other,
}

/// Rotation for `angles` (radians, indexed x, y, z) applied in `order`: `R_order[2] · R_order[1] ·
/// R_order[0]`.
fn ordered_rotation(order: &[Axis], angles: [f64; 3]) -> Mat3 {
    order.iter().fold(IDENTITY, |acc, &a| {
        mat_mul(&axis_rotation(a, angles[a.index()]), &acc)
    })
}

/// Parses an axis order such as `XYZ` (any permutation, any case).
fn parse_order(path: &Path, line: usize, token: &str) -> Result<[Axis; 3]> {
    let axes: Vec<Axis> = token.chars().filter_map(Axis::from_char).collect();
    let ok = token.chars().count() == 3
        && axes.len() == 3
        && axes[0] != axes[1]
        && axes[0] != axes[2]
        && axes[1] != axes[2];
    if !ok {
        return Err(Error::format(
            path,
            format!("line {line}: `{token}` is not a rotation order (a permutation of XYZ)"),
        ));
    }
    Ok([axes[0], axes[1], axes[2]])
}

fn parse_vec3(path: &Path, line: usize, tokens: &[&str], what: &str) -> Result<[f64; 3]> {
    if tokens.len() != 3 {
        return Err(Error::format(
            path,
            format!(
                "line {line}: `{what}` needs 3 numbers, found {}",
                tokens.len()
            ),
        ));
    }
    let mut v = [0.0; 3];
    for (slot, tok) in v.iter_mut().zip(tokens) {
        *slot = parse_finite(path, line, tok, what)?;
    }
    Ok(v)
}

/// Radians per unit of an ASF `angle` value.
fn angle_unit(path: &Path, line: usize, token: &str) -> Result<f64> {
    match token.to_ascii_lowercase().as_str() {
        "deg" | "degree" | "degrees" => Ok(std::f64::consts::PI / 180.0),
        "rad" | "radian" | "radians" => Ok(1.0),
        _ => Err(Error::format(
            path,
            format!("line {line}: unknown angle unit `{token}` (expected deg or rad)"),
        )),
    }
}

/// Lines of a text with comments (`#` to end of line) removed and whitespace trimmed, numbered
/// from 1; empty lines are skipped.
fn content_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.split('\n').enumerate().filter_map(|(i, l)| {
        let l = l.split('#').next().unwrap_or("").trim();
        (!l.is_empty()).then_some((i + 1, l))
    })
}

/// A format error on `line` of `path`.
fn line_error(path: &Path, line: usize, what: String) -> Error {
    Error::format(path, format!("line {line}: {what}"))
}

impl Skeleton {
    /// Parses an ASF file: each content line goes to the parser of its section.
    fn parse(path: &Path, text: &str) -> Result<Skeleton> {
        let mut draft = SkeletonDraft::new(path);
        for (n, line) in content_lines(text) {
            let tokens: Vec<&str> = line.split_whitespace().collect();
            let key = tokens[0];
            if key.starts_with(':') {
                draft.keyword(n, key)?;
                continue;
            }
            let args = &tokens[1..];
            match draft.section {
                Section::Preamble => {
                    return Err(line_error(
                        path,
                        n,
                        format!("unexpected `{line}` before the first `:` keyword"),
                    ))
                }
                Section::Other => {}
                Section::Units => draft.units_line(n, key, args)?,
                Section::Root => draft.root_line(n, key, args)?,
                Section::BoneData => draft.bonedata_line(n, &tokens)?,
                Section::Hierarchy => draft.hierarchy_line(n, key, args)?,
            }
        }
        draft.finish(text.split('\n').count())
    }

    /// The default values of one frame: the ASF root position for root translations, zero for
    /// every angle.
    fn default_values(&self) -> Vec<f64> {
        let mut v = vec![0.0; self.values_per_frame];
        for (slot, ch) in v.iter_mut().zip(&self.root_order) {
            if let RootChannel::Translation(a) = ch {
                *slot = self.root_position[a.index()];
            }
        }
        v
    }

    /// Forward kinematics of one frame: `values` as laid out by `first_value` (angles in AMC
    /// units, converted with `angle_scale`); writes the root and then every bone end, in metres.
    fn pose(&self, values: &[f64], angle_scale: f64, out: &mut [[f64; 3]]) {
        let mut translation = self.root_position;
        let mut root_angles = [0.0; 3];
        for (ch, v) in self.root_order.iter().zip(values) {
            match ch {
                RootChannel::Translation(a) => translation[a.index()] = *v,
                RootChannel::Rotation(a) => root_angles[a.index()] = v * angle_scale,
            }
        }
        let root_l = ordered_rotation(&self.root_axis, root_angles);
        let root_global = mat_mul(&mat_mul(&self.root_c, &root_l), &transpose(&self.root_c));
        let root_pos = translation.map(|x| x * self.metres_per_unit);
        out[0] = root_pos;
        let mut globals = vec![IDENTITY; self.bones.len()];
        for &b in &self.fk_order {
            let bone = &self.bones[b];
            let (parent_global, start) = match bone.parent {
                Some(p) => (globals[p], out[p + 1]),
                None => (root_global, root_pos),
            };
            let mut angles = [0.0; 3];
            for (i, a) in bone.dof.iter().enumerate() {
                angles[a.index()] = values[bone.first_value + i] * angle_scale;
            }
            let l = ordered_rotation(&bone.dof, angles);
            let global = mat_mul(
                &mat_mul(&parent_global, &bone.c),
                &mat_mul(&l, &transpose(&bone.c)),
            );
            let segment = bone
                .direction
                .map(|d| d * bone.length * self.metres_per_unit);
            out[b + 1] = add(start, mat_vec(&global, segment));
            globals[b] = global;
        }
    }
}

impl<'a> SkeletonDraft<'a> {
    /// An empty skeleton with the ASF defaults (degrees, `XYZ` root axis, root at the origin).
    fn new(path: &'a Path) -> SkeletonDraft<'a> {
        SkeletonDraft {
            path,
            section: Section::Preamble,
            warnings: Vec::new(),
            length_value: None,
            angle_scale: std::f64::consts::PI / 180.0,
            root_order: None,
            root_axis: [Axis::X, Axis::Y, Axis::Z],
            root_position: [0.0; 3],
            root_orientation: [0.0; 3],
            drafts: Vec::new(),
            draft: None,
            in_limits: false,
            edges: Vec::new(),
            hierarchy_open: false,
            seen_hierarchy: false,
        }
    }

    /// A format error on `line` of this file.
    fn err(&self, line: usize, what: String) -> Error {
        line_error(self.path, line, what)
    }

    /// Parses a `:` keyword line: `:version`, `:name` and `:documentation` (whose lines are
    /// skipped), `:units`, `:root`, `:bonedata`, `:hierarchy`; others are skipped with a warning.
    fn keyword(&mut self, n: usize, key: &str) -> Result<()> {
        if self.draft.is_some() {
            return Err(self.err(n, "`:` keyword inside a bone's begin … end".into()));
        }
        self.in_limits = false;
        self.section = match key.to_ascii_lowercase().as_str() {
            ":units" => Section::Units,
            ":root" => Section::Root,
            ":bonedata" => Section::BoneData,
            ":hierarchy" => {
                self.seen_hierarchy = true;
                Section::Hierarchy
            }
            ":version" | ":name" | ":documentation" => Section::Other,
            other => {
                self.warnings
                    .push(format!("line {n}: ignored unknown ASF section `{other}`"));
                Section::Other
            }
        };
        Ok(())
    }

    /// Parses one `:units` line (`length`, `angle`, `mass`).
    fn units_line(&mut self, n: usize, key: &str, args: &[&str]) -> Result<()> {
        match key.to_ascii_lowercase().as_str() {
            "length" => {
                let v = parse_finite(
                    self.path,
                    n,
                    args.first().copied().unwrap_or(""),
                    "length unit",
                )?;
                if v <= 0.0 {
                    return Err(self.err(n, format!("length unit {v} must be positive")));
                }
                self.length_value = Some(v);
            }
            "angle" => {
                self.angle_scale = angle_unit(self.path, n, args.first().copied().unwrap_or(""))?
            }
            "mass" => {}
            other => self
                .warnings
                .push(format!("line {n}: ignored unknown unit `{other}`")),
        }
        Ok(())
    }

    /// Parses one `:root` line (`order`, `axis`, `position`, `orientation`).
    fn root_line(&mut self, n: usize, key: &str, args: &[&str]) -> Result<()> {
        match key.to_ascii_lowercase().as_str() {
            "order" => self.root_order = Some(parse_root_order(self.path, n, args)?),
            "axis" => {
                let tok = args.first().copied().unwrap_or("");
                self.root_axis = parse_order(self.path, n, tok)?;
            }
            "position" => self.root_position = parse_vec3(self.path, n, args, "position")?,
            "orientation" => self.root_orientation = parse_vec3(self.path, n, args, "orientation")?,
            other => self
                .warnings
                .push(format!("line {n}: ignored unknown root field `{other}`")),
        }
        Ok(())
    }

    /// Parses one `:bonedata` line: a bone's `begin` or `end`, a field between them, or a
    /// continuation line of its `limits`.
    fn bonedata_line(&mut self, n: usize, tokens: &[&str]) -> Result<()> {
        let key = tokens[0];
        let lower = key.to_ascii_lowercase();
        if self.in_limits && key.starts_with('(') {
            if let Some(d) = self.draft.as_mut() {
                push_limits(self.path, n, tokens, &mut d.limits)?;
            }
            return Ok(());
        }
        self.in_limits = false;
        match (lower.as_str(), self.draft.as_mut()) {
            ("begin", None) => {
                self.draft = Some(BoneDraft {
                    line: n,
                    ..BoneDraft::default()
                });
            }
            ("begin", Some(_)) => return Err(self.err(n, "`begin` inside a bone".into())),
            ("end", Some(_)) => {
                self.drafts.extend(self.draft.take());
            }
            (_, None) => return Err(self.err(n, format!("`{key}` outside a bone's begin … end"))),
            (_, Some(d)) => {
                self.in_limits = d.field(self.path, n, key, &tokens[1..], &mut self.warnings)?
            }
        }
        Ok(())
    }

    /// Parses one `:hierarchy` line: `begin`, `end`, or a parent followed by its children.
    fn hierarchy_line(&mut self, n: usize, key: &str, args: &[&str]) -> Result<()> {
        match key.to_ascii_lowercase().as_str() {
            "begin" => self.hierarchy_open = true,
            "end" => self.hierarchy_open = false,
            _ if !self.hierarchy_open => {
                return Err(self.err(n, format!("`{key}` outside :hierarchy begin … end")))
            }
            _ => {
                let children = args.iter().map(|c| (*c).to_string()).collect();
                self.edges.push((n, key.to_string(), children));
            }
        }
        Ok(())
    }

    /// Checks that the file ended cleanly and builds the skeleton; `last_line` is the file's
    /// last line number, for messages.
    fn finish(mut self, last_line: usize) -> Result<Skeleton> {
        if let Some(d) = &self.draft {
            return Err(self.err(
                d.line,
                "bone `begin` without `end` (truncated file?)".into(),
            ));
        }
        if self.hierarchy_open {
            return Err(self.err(
                last_line,
                "end of file inside :hierarchy begin … end (truncated file?)".into(),
            ));
        }
        let root_order = self.root_order.take().ok_or_else(|| {
            self.err(
                last_line,
                "end of file without a `:root` `order` line".into(),
            )
        })?;
        if !self.seen_hierarchy && !self.drafts.is_empty() {
            return Err(self.err(
                last_line,
                "end of file without a `:hierarchy` section".into(),
            ));
        }
        let length_value = self.length_value.unwrap_or_else(|| {
            self.warnings
                .push("no `:units length`; assuming 1 (inches)".into());
            1.0
        });
        let angle_scale = self.angle_scale;
        let (mut bones, index, values_per_frame) =
            build_bones(self.path, self.drafts, root_order.len(), angle_scale)?;
        let fk_order = link_hierarchy(self.path, &mut bones, &index, &self.edges)?;
        Ok(Skeleton {
            metres_per_unit: METRES_PER_INCH / length_value,
            units_label: format!("in/{length_value}"),
            angle_scale,
            root_c: ordered_rotation(
                &self.root_axis,
                self.root_orientation.map(|a| a * angle_scale),
            ),
            root_order,
            root_axis: self.root_axis,
            root_position: self.root_position,
            bones,
            fk_order,
            values_per_frame,
            warnings: self.warnings,
        })
    }
}

/// Checks the bones of `:bonedata` and lays out their dof values after the root's
/// `root_values`; returns the bones, their indices by name and the values per frame.
fn build_bones(
    path: &Path,
    drafts: Vec<BoneDraft>,
    root_values: usize,
    angle_scale: f64,
) -> Result<(Vec<Bone>, HashMap<String, usize>, usize)> {
    let mut bones = Vec::with_capacity(drafts.len());
    let mut index: HashMap<String, usize> = HashMap::new();
    let mut first_value = root_values;
    for d in drafts {
        let line = d.line;
        let missing = |what: &str| line_error(path, line, format!("bone has no `{what}`"));
        let name = d.name.ok_or_else(|| missing("name"))?;
        if name.eq_ignore_ascii_case("root") || index.contains_key(&name) {
            return Err(line_error(
                path,
                line,
                format!("bone name `{name}` is used twice (or is `root`)"),
            ));
        }
        let direction = d.direction.ok_or_else(|| missing("direction"))?;
        let length = d.length.ok_or_else(|| missing("length"))?;
        let (angles, order) = d.axis.ok_or_else(|| missing("axis"))?;
        if !d.limits.is_empty() && d.limits.len() != 2 * d.dof.len() {
            return Err(line_error(
                path,
                d.limits_line,
                format!(
                    "bone `{name}` has {} dof but {} limit values (expected 2 per dof)",
                    d.dof.len(),
                    d.limits.len()
                ),
            ));
        }
        index.insert(name.clone(), bones.len());
        let dof_count = d.dof.len();
        bones.push(Bone {
            line,
            name,
            direction,
            length,
            c: ordered_rotation(&order, angles.map(|a| a * angle_scale)),
            dof: d.dof,
            parent: None,
            first_value,
        });
        first_value += dof_count;
    }
    Ok((bones, index, first_value))
}

/// Sets each bone's parent from the `:hierarchy` `edges` (line, parent, children) and returns
/// the bone indices with every parent before its children.
fn link_hierarchy(
    path: &Path,
    bones: &mut [Bone],
    index: &HashMap<String, usize>,
    edges: &[(usize, String, Vec<String>)],
) -> Result<Vec<usize>> {
    let mut has_parent = vec![false; bones.len()];
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); bones.len() + 1];
    let edges = edges
        .iter()
        .flat_map(|(n, parent, kids)| kids.iter().map(move |child| (n, parent, child)));
    for (n, parent, child) in edges {
        let p = if parent.eq_ignore_ascii_case("root") {
            bones.len()
        } else {
            *index.get(parent).ok_or_else(|| {
                line_error(path, *n, format!("unknown bone `{parent}` in :hierarchy"))
            })?
        };
        let c = *index
            .get(child)
            .ok_or_else(|| line_error(path, *n, format!("unknown bone `{child}` in :hierarchy")))?;
        if has_parent[c] {
            return Err(line_error(
                path,
                *n,
                format!("bone `{child}` has two parents in :hierarchy"),
            ));
        }
        has_parent[c] = true;
        bones[c].parent = (p < bones.len()).then_some(p);
        children[p].push(c);
    }
    let mut fk_order = Vec::with_capacity(bones.len());
    let mut queue = children[bones.len()].clone();
    let mut head = 0;
    while let Some(&b) = queue.get(head) {
        head += 1;
        fk_order.push(b);
        queue.extend_from_slice(&children[b]);
    }
    if fk_order.len() != bones.len() {
        // A bool per bone, not `fk_order.contains`, which is quadratic in the bone count.
        let mut reached = vec![false; bones.len()];
        fk_order.iter().for_each(|&b| reached[b] = true);
        if let Some(b) = (0..bones.len()).find(|&b| !reached[b]) {
            return Err(line_error(
                path,
                bones[b].line,
                format!(
                    "bone `{}` is not connected to the root in :hierarchy",
                    bones[b].name
                ),
            ));
        }
    }
    Ok(fk_order)
}

/// Parses the channels of the root's `order` line (`TX TY TZ RX RY RZ`, any order and case).
fn parse_root_order(path: &Path, line: usize, tokens: &[&str]) -> Result<Vec<RootChannel>> {
    let mut order = Vec::with_capacity(tokens.len().min(6));
    for tok in tokens {
        let t = tok.to_ascii_uppercase();
        let axis = t.chars().nth(1).and_then(Axis::from_char);
        let ch = match (t.len(), t.chars().next(), axis) {
            (2, Some('T'), Some(a)) => RootChannel::Translation(a),
            (2, Some('R'), Some(a)) => RootChannel::Rotation(a),
            _ => {
                return Err(line_error(
                    path,
                    line,
                    format!("unknown root channel `{tok}`"),
                ))
            }
        };
        if order.contains(&ch) {
            return Err(line_error(
                path,
                line,
                format!("root channel `{tok}` listed twice"),
            ));
        }
        order.push(ch);
    }
    Ok(order)
}

/// Appends the rotation axes of a bone's `dof` line (`rx ry rz`, any order and case) to `out`.
fn push_dof(path: &Path, line: usize, tokens: &[&str], out: &mut Vec<Axis>) -> Result<()> {
    for tok in tokens {
        let t = tok.to_ascii_lowercase();
        let axis = match t.as_str() {
            "rx" => Axis::X,
            "ry" => Axis::Y,
            "rz" => Axis::Z,
            "tx" | "ty" | "tz" | "l" => {
                return Err(line_error(
                    path,
                    line,
                    format!("bone dof `{tok}` (translation/length) is not supported"),
                ))
            }
            _ => return Err(line_error(path, line, format!("unknown dof `{tok}`"))),
        };
        if out.contains(&axis) {
            return Err(line_error(path, line, format!("dof `{tok}` listed twice")));
        }
        out.push(axis);
    }
    Ok(())
}

impl BoneDraft {
    /// Parses one field line inside a bone's `begin` … `end`; returns whether it was a
    /// `limits` line, which following lines starting with `(` continue.
    fn field(
        &mut self,
        path: &Path,
        n: usize,
        key: &str,
        args: &[&str],
        warnings: &mut Vec<String>,
    ) -> Result<bool> {
        match key.to_ascii_lowercase().as_str() {
            "id" | "bodymass" | "cofmass" => {}
            "name" => {
                let name = args
                    .first()
                    .ok_or_else(|| line_error(path, n, "`name` without a name".into()))?;
                self.name = Some((*name).to_string());
            }
            "direction" => self.direction = Some(parse_vec3(path, n, args, "direction")?),
            "length" => {
                let v = parse_finite(path, n, args.first().copied().unwrap_or(""), "length")?;
                self.length = Some(v);
            }
            "axis" => {
                if args.len() != 4 {
                    return Err(line_error(
                        path,
                        n,
                        format!(
                            "`axis` needs 3 angles and an order, found {} values",
                            args.len()
                        ),
                    ));
                }
                let angles = parse_vec3(path, n, &args[..3], "axis")?;
                self.axis = Some((angles, parse_order(path, n, args[3])?));
            }
            "dof" => push_dof(path, n, args, &mut self.dof)?,
            "limits" => {
                self.limits_line = n;
                push_limits(path, n, args, &mut self.limits)?;
                return Ok(true);
            }
            _ => warnings.push(format!("line {n}: ignored unknown bone field `{key}`")),
        }
        Ok(false)
    }
}

/// Appends the numbers of a `limits` line (`(-160.0 20.0)`, `( -inf inf )`, …) to `out`.
fn push_limits(path: &Path, line: usize, tokens: &[&str], out: &mut Vec<f64>) -> Result<()> {
    for tok in tokens {
        let t = tok.trim_matches(|c| c == '(' || c == ')');
        if t.is_empty() {
            continue;
        }
        match t.parse::<f64>() {
            Ok(v) if !v.is_nan() => out.push(v),
            _ => {
                return Err(Error::format(
                    path,
                    format!("line {line}: limit `{tok}` is not a number"),
                ))
            }
        }
    }
    Ok(())
}

/// The token of an AMC content line that is a frame number (one token of digits and signs).
fn frame_number_token(line: &str) -> Option<&str> {
    let mut tokens = line.split_whitespace();
    match (tokens.next(), tokens.next()) {
        (Some(t), None)
            if t.bytes()
                .all(|b| b.is_ascii_digit() || b == b'-' || b == b'+') =>
        {
            Some(t)
        }
        _ => None,
    }
}

/// The frames of an AMC file, as value vectors laid out like [`Skeleton::default_values`].
struct AmcData {
    first_frame: i64,
    /// Radians per AMC angle unit.
    angle_scale: f64,
    frames: Vec<Vec<f64>>,
}

/// An AMC file while it is read, line by line.
struct AmcReader<'a> {
    path: &'a Path,
    skel: &'a Skeleton,
    /// Segment index by name: 0 for `root`, bone index + 1 for a bone.
    index: HashMap<&'a str, usize>,
    angle_scale: f64,
    frames: Vec<Vec<f64>>,
    first_frame: i64,
    last_number: i64,
    gap_warned: bool,
    /// Segments set in the current frame, and those the first frame set (every frame must match).
    seen: Vec<bool>,
    first_seen: Option<Vec<bool>>,
    /// Line of the current frame's number.
    frame_line: usize,
    defaults: Vec<f64>,
}

/// Parses an AMC file into one value vector per frame for the bones of `skel`.
fn parse_amc(
    path: &Path,
    text: &str,
    skel: &Skeleton,
    warnings: &mut Vec<String>,
) -> Result<AmcData> {
    let mut amc = AmcReader::new(path, skel);
    for (n, line) in content_lines(text) {
        let tokens: Vec<&str> = line.split_whitespace().collect();
        let key = tokens[0];
        if key.starts_with(':') {
            amc.keyword(n, key, warnings)?;
        } else if frame_number_token(line).is_some() {
            amc.frame_number(n, key, warnings)?;
        } else {
            amc.segment_line(n, &tokens)?;
        }
    }
    if amc.frames.is_empty() {
        let last = text.split('\n').count();
        return Err(line_error(
            path,
            last,
            "end of file before any frame (truncated file?)".into(),
        ));
    }
    amc.check_complete()?;
    Ok(AmcData {
        first_frame: amc.first_frame,
        angle_scale: amc.angle_scale,
        frames: amc.frames,
    })
}

impl<'a> AmcReader<'a> {
    /// A reader with no frames yet, angles in the ASF's unit.
    fn new(path: &'a Path, skel: &'a Skeleton) -> AmcReader<'a> {
        let mut index: HashMap<&str, usize> = skel
            .bones
            .iter()
            .enumerate()
            .map(|(i, b)| (b.name.as_str(), i + 1))
            .collect();
        index.insert("root", 0);
        AmcReader {
            path,
            skel,
            index,
            angle_scale: skel.angle_scale,
            frames: Vec::new(),
            first_frame: 0,
            last_number: 0,
            gap_warned: false,
            seen: vec![false; skel.bones.len() + 1],
            first_seen: None,
            frame_line: 0,
            defaults: skel.default_values(),
        }
    }

    /// A format error on `line` of this file.
    fn err(&self, line: usize, what: String) -> Error {
        line_error(self.path, line, what)
    }

    /// Parses a `:` keyword line (`:DEGREES`, `:RADIANS`, `:FULLY-SPECIFIED`; others are
    /// skipped with a warning), which must come before the first frame.
    fn keyword(&mut self, n: usize, key: &str, warnings: &mut Vec<String>) -> Result<()> {
        if !self.frames.is_empty() {
            return Err(self.err(n, format!("keyword `{key}` after frame data")));
        }
        match key.to_ascii_uppercase().as_str() {
            ":DEGREES" => self.angle_scale = std::f64::consts::PI / 180.0,
            ":RADIANS" => self.angle_scale = 1.0,
            ":FULLY-SPECIFIED" => {}
            other => warnings.push(format!(
                "{}: line {n}: ignored AMC keyword `{other}`",
                crate::mocap::motion::file_name(self.path)
            )),
        }
        Ok(())
    }

    /// Parses a frame-number line: checks the previous frame and starts a new one.
    fn frame_number(&mut self, n: usize, key: &str, warnings: &mut Vec<String>) -> Result<()> {
        let number: i64 = key
            .parse()
            .map_err(|_| self.err(n, format!("bad frame number `{key}`")))?;
        if !self.frames.is_empty() {
            self.check_complete()?;
            if self.first_seen.is_none() {
                self.first_seen = Some(self.seen.clone());
            }
            if number != self.last_number.wrapping_add(1) && !self.gap_warned {
                self.gap_warned = true;
                warnings.push(format!(
                    "{}: line {n}: frame {number} follows frame {}; frames are taken in file order",
                    crate::mocap::motion::file_name(self.path),
                    self.last_number
                ));
            }
        } else {
            self.first_frame = number;
        }
        self.last_number = number;
        self.frame_line = n;
        self.seen.iter_mut().for_each(|s| *s = false);
        self.frames.push(self.defaults.clone());
        Ok(())
    }

    /// Parses a segment line (`<bone or root> <values>…`) into the current frame.
    fn segment_line(&mut self, n: usize, tokens: &[&str]) -> Result<()> {
        let key = tokens[0];
        let Some(values) = self.frames.last_mut() else {
            return Err(self.err(n, format!("`{key}` before the first frame number")));
        };
        let s = *self.index.get(key).ok_or_else(|| {
            line_error(
                self.path,
                n,
                format!("unknown bone `{key}` (not in the ASF)"),
            )
        })?;
        if self.seen[s] {
            return Err(line_error(
                self.path,
                n,
                format!("`{key}` appears twice in frame {}", self.last_number),
            ));
        }
        self.seen[s] = true;
        let (first, count) = if s == 0 {
            (0, self.skel.root_order.len())
        } else {
            let bone = &self.skel.bones[s - 1];
            (bone.first_value, bone.dof.len())
        };
        let args = &tokens[1..];
        if args.len() != count {
            return Err(line_error(
                self.path,
                n,
                format!("`{key}` needs {count} values, found {}", args.len()),
            ));
        }
        for (i, tok) in args.iter().enumerate() {
            values[first + i] = parse_finite(self.path, n, tok, key)?;
        }
        Ok(())
    }

    /// Checks that the current frame set some segment, and every segment the first frame set.
    fn check_complete(&self) -> Result<()> {
        let number = self.last_number;
        if !self.seen.iter().any(|&s| s) {
            return Err(self.err(
                self.frame_line,
                format!("frame {number} has no segment lines (truncated file?)"),
            ));
        }
        if let Some(first) = &self.first_seen {
            if let Some(s) = (0..self.seen.len()).find(|&s| first[s] && !self.seen[s]) {
                let name = if s == 0 {
                    "root"
                } else {
                    self.skel.bones[s - 1].name.as_str()
                };
                return Err(self.err(
                    self.frame_line,
                    format!(
                        "frame {number} has no `{name}`, which the first frame has (truncated file?)"
                    ),
                ));
            }
        }
        Ok(())
    }
}
