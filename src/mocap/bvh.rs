//! BVH reader (Biovision hierarchy): forward kinematics of the HIERARCHY turns every MOTION frame
//! into one position per joint and per End Site, in metres, in the file's own y-up axes (§1.1,
//! §1.4).
//!
//! Conventions (those of the BVH format as Biovision, MotionBuilder and the PyPI `bvh` package
//! read it):
//! - A joint's rotation is the product of its rotation channels in the order listed:
//!   `Zrotation Xrotation Yrotation` gives `Rz·Rx·Ry` (column vectors), angles in degrees.
//! - A joint's local translation is its OFFSET; position channels, where present, replace the
//!   matching OFFSET components with the frame's values.
//! - `global_j = global_parent · Trans(translation_j) · Rot_j`; an End Site sits at
//!   `global_parent · OFFSET`.

use std::path::Path;

use crate::error::{Error, Result};
use crate::mocap::motion::{metres_per_unit, Format, Motion, UpAxis};
use crate::mocap::skeleton::{
    axis_rotation, check_read_size, decode_text, mat_mul, mat_vec, parse_finite, read_budget,
    read_bytes, Axis, Mat3, IDENTITY,
};
use crate::vec3::add;

/// Rest-pose heights (file units) above which the units are guessed as mm, resp. cm.
const GUESS_MM_ABOVE: f64 = 300.0;
const GUESS_CM_ABOVE: f64 = 3.0;
/// A frame rate within this relative distance of a whole number is snapped to it, since
/// `Frame Time` is usually printed with 6–7 digits (`0.0333333` → 30 Hz, not 30.00003 Hz).
const FPS_SNAP_TOLERANCE: f64 = 1e-4;

/// One BVH channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Channel {
    Position(Axis),
    Rotation(Axis),
}

/// A joint or an End Site of the hierarchy, in file order.
#[derive(Debug)]
struct Node {
    name: String,
    parent: Option<usize>,
    offset: [f64; 3],
    channels: Vec<Channel>,
    /// Index of this node's first channel value in a frame.
    first_value: usize,
    end_site: bool,
}

/// Reads a BVH file and returns the positions of every joint (labelled with the joint name) and
/// every End Site (labelled `<parent joint>_End`), in hierarchy order.
///
/// Positions are in metres and in the file's own axes, which are y-up: `file_up` is
/// [`UpAxis::Y`] and the data are *not* rotated to z-up here. `units` (`mm`, `cm`, `m`, `in`)
/// says what the file's lengths are; if `None`, they are guessed from the rest-pose height (the
/// vertical extent of the accumulated OFFSETs): above 300 mm, above 3 cm, else m, and the guess
/// is recorded in `warnings` and `file_units`. `fps` is 1 / `Frame Time`, snapped to a whole
/// number when within 1e-4 of one. `first_frame` is 1.
///
/// Errors: [`Error::Io`] if the file cannot be read, [`Error::Format`] (file and line) for any
/// malformed content, or when its nodes × frames (or its End Site names) would need more
/// memory than [`read_budget`] allows for the file's size, [`Error::Parameter`] for an unknown
/// `units`.
pub fn read_bvh(path: &Path, units: Option<&str>) -> Result<Motion> {
    parse_bvh(path, &read_bytes(path)?, units)
}

/// [`read_bvh`] on a file already in memory: `bytes` are the contents of the file `path` (the
/// path names it in messages).
pub fn parse_bvh(path: &Path, bytes: &[u8], units: Option<&str>) -> Result<Motion> {
    let text = decode_text(bytes);
    let lines: Vec<&str> = text.split('\n').collect();
    let (nodes, values_per_frame, motion_line) = parse_hierarchy(path, &lines, bytes.len())?;
    let mut warnings = Vec::new();

    let (scale, file_units) = match units {
        Some(u) => {
            let m = metres_per_unit(u)
                .ok_or_else(|| Error::param("units", u, "expected one of mm, cm, m, in"))?;
            (m, u.trim().to_string())
        }
        None => {
            let height = rest_height(&nodes);
            let guess = if height > GUESS_MM_ABOVE {
                "mm"
            } else if height > GUESS_CM_ABOVE {
                "cm"
            } else {
                "m"
            };
            warnings.push(format!(
                "BVH units not given; guessed `{guess}` from the rest-pose height {height:.4} (file units)"
            ));
            (metres_per_unit(guess).unwrap_or(1.0), guess.to_string())
        }
    };

    let (frame_count, frame_time, data_start) = parse_motion_header(path, &lines, motion_line)?;
    let data: Vec<(usize, &str)> = lines
        .iter()
        .enumerate()
        .skip(data_start)
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty())
        .collect();
    if data.len() < frame_count {
        return Err(Error::format(
            path,
            format!(
                "line {}: `Frames: {frame_count}` but only {} frame lines follow (truncated file?)",
                motion_line + 2,
                data.len()
            ),
        ));
    }
    if data.len() > frame_count {
        warnings.push(format!(
            "`Frames: {frame_count}` but {} frame lines follow; the extra lines are ignored",
            data.len()
        ));
    }

    let k = nodes.len();
    check_read_size(
        path,
        "the joints and End Sites of the hierarchy",
        k,
        frame_count,
        (k * std::mem::size_of::<[f64; 3]>()) as u128 * frame_count as u128,
        bytes.len(),
    )?;
    let mut positions = vec![[0.0; 3]; k * frame_count];
    let mut values = vec![0.0; values_per_frame];
    let mut pose = vec![[0.0; 3]; k];
    let mut rotations = vec![IDENTITY; k];
    for (t, (n, line)) in data.iter().take(frame_count).enumerate() {
        let tokens: Vec<&str> = line.split_whitespace().collect();
        if tokens.len() != values_per_frame {
            return Err(Error::format(
                path,
                format!(
                    "line {n}: frame {} has {} values, the hierarchy needs {values_per_frame}",
                    t + 1,
                    tokens.len()
                ),
            ));
        }
        for (v, tok) in values.iter_mut().zip(&tokens) {
            *v = parse_finite(path, *n, tok, "frame value")?;
        }
        forward_kinematics(&nodes, &values, &mut pose, &mut rotations);
        for (m, p) in pose.iter().enumerate() {
            positions[m * frame_count + t] = p.map(|x| x * scale);
        }
    }

    let mut fps = 1.0 / frame_time;
    let whole = fps.round();
    if whole > 0.0 && ((fps - whole) / whole).abs() < FPS_SNAP_TOLERANCE {
        fps = whole;
    }
    Ok(Motion {
        source: path.to_path_buf(),
        format: Format::Bvh,
        fps,
        first_frame: 1,
        file_units,
        file_up: UpAxis::Y,
        labels: nodes.iter().map(|n| n.name.clone()).collect(),
        skeleton: Some(nodes.iter().map(|n| n.parent).collect()),
        frames: frame_count,
        positions,
        analog: None,
        warnings,
    })
}

/// Positions (file units) of every node for one frame's channel values.
fn forward_kinematics(
    nodes: &[Node],
    values: &[f64],
    pose: &mut [[f64; 3]],
    rotations: &mut [Mat3],
) {
    for (j, node) in nodes.iter().enumerate() {
        let mut translation = node.offset;
        let mut rotation = IDENTITY;
        for (i, ch) in node.channels.iter().enumerate() {
            let v = values[node.first_value + i];
            match ch {
                Channel::Position(a) => translation[a.index()] = v,
                Channel::Rotation(a) => {
                    rotation = mat_mul(&rotation, &axis_rotation(*a, v.to_radians()))
                }
            }
        }
        let (parent_rot, parent_pos) = match node.parent {
            Some(p) => (rotations[p], pose[p]),
            None => (IDENTITY, [0.0; 3]),
        };
        pose[j] = add(parent_pos, mat_vec(&parent_rot, translation));
        rotations[j] = mat_mul(&parent_rot, &rotation);
    }
}

/// Vertical (y) extent of the rest pose: the accumulated OFFSETs, channels ignored.
fn rest_height(nodes: &[Node]) -> f64 {
    let mut rest: Vec<[f64; 3]> = Vec::with_capacity(nodes.len());
    for node in nodes {
        let base = node.parent.map_or([0.0; 3], |p| rest[p]);
        rest.push(add(base, node.offset));
    }
    let (lo, hi) = rest
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p[1]), hi.max(p[1]))
        });
    if hi >= lo {
        hi - lo
    } else {
        0.0
    }
}

/// Parses HIERARCHY up to the `MOTION` line. Returns the nodes in file order (parents first),
/// the number of channel values per frame and the 0-based index of the `MOTION` line.
/// `input_bytes` (the file's size) bounds the bytes of End Site names, which repeat their
/// joint's name.
fn parse_hierarchy(
    path: &Path,
    lines: &[&str],
    input_bytes: usize,
) -> Result<(Vec<Node>, usize, usize)> {
    let fmt = |line: usize, what: String| Error::format(path, format!("line {line}: {what}"));
    let mut tokens = lines
        .iter()
        .enumerate()
        .flat_map(|(i, l)| l.split_whitespace().map(move |t| (i + 1, t)));
    let mut next = |after: &str, line: usize| {
        tokens
            .next()
            .ok_or_else(|| fmt(line, format!("file ends during {after} (truncated file?)")))
    };

    let (n, first) = next("its first line: no HIERARCHY", 1)?;
    if !first.eq_ignore_ascii_case("HIERARCHY") {
        return Err(fmt(n, format!("expected `HIERARCHY`, found `{first}`")));
    }
    let mut nodes: Vec<Node> = Vec::new();
    // Open `{ … }` blocks (node indices), and a node declared but whose `{` is still to come.
    let mut stack: Vec<usize> = Vec::new();
    let mut pending: Option<usize> = None;
    let mut offset_seen: Vec<bool> = Vec::new();
    let mut values_per_frame = 0usize;
    let mut end_site_name_bytes = 0u128;
    let mut line = n;
    loop {
        let (n, tok) = next("the hierarchy, before MOTION", line)?;
        line = n;
        if pending.is_some() && tok != "{" {
            return Err(fmt(
                n,
                format!("expected `{{` after a joint name, found `{tok}`"),
            ));
        }
        match tok.to_ascii_uppercase().as_str() {
            "ROOT" | "JOINT" => {
                let is_root = tok.eq_ignore_ascii_case("ROOT");
                if is_root != stack.is_empty() {
                    return Err(fmt(
                        n,
                        format!(
                            "`{tok}` {}",
                            if is_root {
                                "inside a joint"
                            } else {
                                "outside ROOT"
                            }
                        ),
                    ));
                }
                let (_, name) = next("a joint name", n)?;
                if let Some(&p) = stack.last() {
                    if nodes[p].end_site {
                        return Err(fmt(n, "a joint inside an End Site".into()));
                    }
                }
                pending = Some(nodes.len());
                nodes.push(Node {
                    name: name.to_string(),
                    parent: stack.last().copied(),
                    offset: [0.0; 3],
                    channels: Vec::new(),
                    first_value: values_per_frame,
                    end_site: false,
                });
                offset_seen.push(false);
            }
            "END" => {
                let (n2, site) = next("`End Site`", n)?;
                if !site.eq_ignore_ascii_case("Site") {
                    return Err(fmt(
                        n2,
                        format!("expected `Site` after `End`, found `{site}`"),
                    ));
                }
                let parent = match stack.last() {
                    Some(&p) if !nodes[p].end_site => p,
                    _ => return Err(fmt(n, "`End Site` outside a joint".into())),
                };
                // Each End Site copies its joint's name, so many End Sites under a joint with a
                // long name would make names quadratic in the file size.
                end_site_name_bytes += nodes[parent].name.len() as u128 + 4;
                if end_site_name_bytes > read_budget(input_bytes) {
                    return Err(fmt(
                        n,
                        format!(
                            "End Site names would need {end_site_name_bytes} bytes, more than \
                             {} for a {input_bytes}-byte file (thousands of End Sites under \
                             joints with long names?)",
                            read_budget(input_bytes)
                        ),
                    ));
                }
                pending = Some(nodes.len());
                nodes.push(Node {
                    name: format!("{}_End", nodes[parent].name),
                    parent: Some(parent),
                    offset: [0.0; 3],
                    channels: Vec::new(),
                    first_value: values_per_frame,
                    end_site: true,
                });
                offset_seen.push(false);
            }
            "{" => match pending.take() {
                Some(j) => stack.push(j),
                None => return Err(fmt(n, "`{` without a joint".into())),
            },
            "}" => {
                let j = stack.pop().ok_or_else(|| fmt(n, "unmatched `}`".into()))?;
                if !offset_seen[j] {
                    return Err(fmt(n, format!("`{}` has no OFFSET", nodes[j].name)));
                }
            }
            "OFFSET" => {
                let j = *stack
                    .last()
                    .ok_or_else(|| fmt(n, "OFFSET outside a joint".into()))?;
                let mut offset = [0.0; 3];
                for slot in &mut offset {
                    let (n2, v) = next("OFFSET", n)?;
                    *slot = parse_finite(path, n2, v, "OFFSET")?;
                }
                nodes[j].offset = offset;
                offset_seen[j] = true;
            }
            "CHANNELS" => {
                let j = match stack.last() {
                    Some(&j) if !nodes[j].end_site => j,
                    _ => return Err(fmt(n, "CHANNELS outside a joint".into())),
                };
                if !nodes[j].channels.is_empty() {
                    return Err(fmt(
                        n,
                        format!("`{}` has two CHANNELS lines", nodes[j].name),
                    ));
                }
                let (n2, count) = next("CHANNELS", n)?;
                let count: usize = match count.parse() {
                    Ok(c) if c <= 6 => c,
                    _ => {
                        return Err(fmt(n2, format!("channel count `{count}` is not 0 to 6")));
                    }
                };
                for _ in 0..count {
                    let (n3, name) = next("CHANNELS", n)?;
                    let ch = parse_channel(name)
                        .ok_or_else(|| fmt(n3, format!("unknown channel `{name}`")))?;
                    if nodes[j].channels.contains(&ch) {
                        return Err(fmt(n3, format!("channel `{name}` listed twice")));
                    }
                    nodes[j].channels.push(ch);
                }
                nodes[j].first_value = values_per_frame;
                values_per_frame += count;
            }
            "MOTION" => {
                if !stack.is_empty() {
                    return Err(fmt(
                        n,
                        "MOTION before the hierarchy's `}` are closed".into(),
                    ));
                }
                if nodes.is_empty() {
                    return Err(fmt(n, "MOTION before any ROOT".into()));
                }
                return Ok((nodes, values_per_frame, n - 1));
            }
            _ => return Err(fmt(n, format!("unexpected `{tok}` in the hierarchy"))),
        }
    }
}

fn parse_channel(name: &str) -> Option<Channel> {
    let lower = name.to_ascii_lowercase();
    let (axis, rest) = lower.split_at_checked(1)?;
    let axis = match axis {
        "x" => Axis::X,
        "y" => Axis::Y,
        "z" => Axis::Z,
        _ => return None,
    };
    match rest {
        "position" => Some(Channel::Position(axis)),
        "rotation" => Some(Channel::Rotation(axis)),
        _ => None,
    }
}

/// Parses `Frames:` and `Frame Time:` after the `MOTION` line (0-based `motion_line`). Returns
/// the declared frame count, the frame time in seconds and the 0-based index of the first line
/// after the header.
fn parse_motion_header(
    path: &Path,
    lines: &[&str],
    motion_line: usize,
) -> Result<(usize, f64, usize)> {
    let fmt = |line: usize, what: String| Error::format(path, format!("line {line}: {what}"));
    let mut rest = lines
        .iter()
        .enumerate()
        .skip(motion_line + 1)
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty());
    let mut header = |what: &str| {
        rest.next().ok_or_else(|| {
            fmt(
                motion_line + 1,
                format!("no `{what}` line after MOTION (truncated file?)"),
            )
        })
    };

    let (n, line) = header("Frames:")?;
    let frames = match line.split_once(':') {
        Some((key, value)) if key.trim().eq_ignore_ascii_case("Frames") => value.trim(),
        _ => {
            return Err(fmt(
                n,
                format!("expected `Frames: <count>`, found `{line}`"),
            ))
        }
    };
    let frames: usize = match frames.parse() {
        Ok(f) if f > 0 => f,
        _ => return Err(fmt(n, format!("`{frames}` is not a positive frame count"))),
    };

    let (n, line) = header("Frame Time:")?;
    let time = match line.split_once(':') {
        Some((key, value))
            if key
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" ")
                .eq_ignore_ascii_case("Frame Time") =>
        {
            value.trim()
        }
        _ => {
            return Err(fmt(
                n,
                format!("expected `Frame Time: <seconds>`, found `{line}`"),
            ))
        }
    };
    let time = parse_finite(path, n, time, "Frame Time")?;
    if time <= 0.0 {
        return Err(fmt(n, format!("Frame Time {time} must be positive")));
    }
    Ok((frames, time, n))
}
