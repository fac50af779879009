//! Marker sets (§2): virtual markers built from label slots, their parents and paired joints.
//! Presets are built in; user sets load from TOML with the same fields.

use std::collections::HashMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::mocap::motion::{strip_subject, Motion};

/// One virtual marker: the mean of its slots' positions (thesis eq. 3.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VirtualMarker {
    pub name: String,
    /// Source alternatives (§2.1), each a full list of slots; the first alternative whose
    /// slots all resolve in the file is used. Each slot lists alternative labels separated by
    /// `|`; the first found in the file is used. In TOML either one list of slots
    /// (`["LASI", "RASI"]`) or a list of such lists (`[["LASI", "RASI"], ["root"], ["Hips"]]`).
    #[serde(
        serialize_with = "sources_form::serialize",
        deserialize_with = "sources_form::deserialize"
    )]
    pub sources: Vec<Vec<String>>,
    /// Another virtual marker (member or helper) used for the angle (§4).
    pub parent: String,
    /// Paired robot joint, 1-based (Euclidean fitness, §6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint: Option<usize>,
}

/// The two TOML forms of `sources`: one list of slots, or a list of alternatives. A set with a
/// single alternative is written in the old flat form, so existing files read the same.
mod sources_form {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Deserialize, Serialize)]
    #[serde(untagged)]
    enum Form {
        Flat(Vec<String>),
        Alternatives(Vec<Vec<String>>),
    }

    pub fn serialize<S: Serializer>(v: &[Vec<String>], s: S) -> Result<S::Ok, S::Error> {
        match v {
            [one] => one.serialize(s),
            many => many.serialize(s),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Vec<String>>, D::Error> {
        match Form::deserialize(d).map_err(|_| {
            serde::de::Error::custom(
                "`sources` must be a list of label slots (`[\"LASI\", \"RASI|RFWT\"]`) or a list \
                 of such lists, one per alternative (`[[\"LASI\", \"RASI\"], [\"root\"]]`)",
            )
        })? {
            Form::Flat(slots) => Ok(vec![slots]),
            Form::Alternatives(alts) => Ok(alts),
        }
    }
}

/// A marker set: members (which the robot follows) plus helpers (used only as parents).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerSet {
    pub name: String,
    pub root: String,
    #[serde(rename = "marker")]
    pub markers: Vec<VirtualMarker>,
    #[serde(default, rename = "helper", skip_serializing_if = "Vec::is_empty")]
    pub helpers: Vec<VirtualMarker>,
}

/// Names of the built-in marker sets.
pub const PRESETS: &[&str] = &[
    "full7", "full20", "full28", "raw", "arm2", "arm3", "arm4", "arm6", "arm8",
];

/// Label-slot aliases of §2: Plug-in-Gait names first, then the HDM05/CMU 41-marker names.
fn slot(label: &str) -> String {
    match label {
        "LASI" => "LASI|LFWT",
        "RASI" => "RASI|RFWT",
        "LPSI" => "LPSI|LBWT",
        "RPSI" => "RPSI|RBWT",
        "LTIB" => "LTIB|LSHN",
        "RTIB" => "RTIB|RSHN",
        "RBAK" => "RBAK|RBAC",
        other => other,
    }
    .to_string()
}

fn vm(name: &str, sources: &[&str], parent: &str, joint: Option<usize>) -> VirtualMarker {
    VirtualMarker {
        name: name.to_string(),
        sources: vec![sources.iter().map(|s| slot(s)).collect()],
        parent: parent.to_string(),
        joint,
    }
}

fn full20_members(with_segments: bool) -> Vec<VirtualMarker> {
    let mut m = vec![
        vm("pelvis", &["LASI", "RASI", "LPSI", "RPSI"], "chest", None),
        vm("chest", &["STRN", "T10"], "pelvis", None),
        vm("neck", &["C7", "CLAV"], "chest", None),
        vm("head", &["LFHD", "RFHD", "LBHD", "RBHD"], "neck", None),
    ];
    for (s, p) in [("l", "L"), ("r", "R")] {
        let n = |x: &str| format!("{s}{x}");
        let l = |x: &str| format!("{p}{x}");
        let mk = |name: String, label: String, parent: String| VirtualMarker {
            name,
            sources: vec![vec![slot(&label)]],
            parent,
            joint: None,
        };
        m.push(mk(n("shoulder"), l("SHO"), "neck".into()));
        if with_segments {
            m.push(mk(n("uparm"), l("UPA"), n("shoulder")));
            m.push(mk(n("elbow"), l("ELB"), n("uparm")));
            m.push(mk(n("forearm"), l("FRM"), n("elbow")));
        } else {
            m.push(mk(n("elbow"), l("ELB"), n("shoulder")));
        }
        m.push(VirtualMarker {
            name: n("wrist"),
            sources: vec![vec![l("WRA"), l("WRB")]],
            parent: if with_segments {
                n("forearm")
            } else {
                n("elbow")
            },
            joint: None,
        });
        m.push(mk(n("hand"), l("FIN"), n("wrist")));
        m.push(VirtualMarker {
            name: n("hip"),
            sources: vec![vec![slot(&l("ASI")), slot(&l("PSI"))]],
            parent: "pelvis".into(),
            joint: None,
        });
        if with_segments {
            m.push(mk(n("thigh"), l("THI"), n("hip")));
            m.push(mk(n("knee"), l("KNE"), n("thigh")));
            m.push(mk(n("shin"), l("TIB"), n("knee")));
            m.push(mk(n("ankle"), l("ANK"), n("shin")));
        } else {
            m.push(mk(n("knee"), l("KNE"), n("hip")));
            m.push(mk(n("ankle"), l("ANK"), n("knee")));
        }
        m.push(mk(n("foot"), l("TOE"), n("ankle")));
    }
    m
}

/// §2.1: the skeleton names of the joints the presets use — (joint, BVH spellings, Acclaim bone).
/// The BVH spellings end with Unity's humanoid bone names (`LeftUpperArm`, …), which VMC
/// streams send (§17).
/// In sided entries `{Side}` is Left/Right, `{S}` is L/R and `{s}` is l/r.
const SKELETON_JOINTS: &[(&str, &str, &str)] = &[
    ("pelvis", "Hips|Hip|Pelvis", "root"),
    ("chest", "Chest|Spine2|Spine1|UpperChest", "thorax"),
    ("neck", "Neck|Neck1", "lowerneck"),
    ("head", "Head", "head"),
    (
        "shoulder",
        "{Side}Arm|UpperArm_{S}|{Side}UpperArm",
        "{s}clavicle",
    ),
    (
        "elbow",
        "{Side}ForeArm|LowerArm_{S}|Forearm_{S}|{Side}LowerArm",
        "{s}humerus",
    ),
    ("wrist", "{Side}Hand|Hand_{S}", "{s}radius"),
    (
        "hand",
        "{Side}Hand_End|Hand_{S}_End|{Side}HandMiddle1|{Side}HandIndex1|{Side}MiddleProximal",
        "{s}hand",
    ),
    (
        "hip",
        "{Side}UpLeg|UpperLeg_{S}|Thigh_{S}|{Side}UpperLeg",
        "{s}hipjoint",
    ),
    (
        "knee",
        "{Side}Leg|LowerLeg_{S}|Shin_{S}|{Side}LowerLeg",
        "{s}femur",
    ),
    ("ankle", "{Side}Foot|Foot_{S}", "{s}tibia"),
    (
        "foot",
        "{Side}ToeBase|Toes_{S}|{Side}Toe|{Side}Toes",
        "{s}foot",
    ),
];

/// Segment members that a skeleton has no joint for: the midpoint of two joints (§2.1).
const SKELETON_MIDPOINTS: &[(&str, &str, &str)] = &[
    ("uparm", "shoulder", "elbow"),
    ("forearm", "elbow", "wrist"),
    ("thigh", "hip", "knee"),
    ("shin", "knee", "ankle"),
];

/// The skeleton source alternatives (BVH first, then Acclaim) of a preset member, by its
/// virtual name (`pelvis`, `lshoulder`, `ruparm`, …; full7's `thorax`, `lwrist`, `lankle` are
/// the chest, wrist and ankle). Empty for a name with no skeleton form.
///
/// BVH comes before Acclaim because its names cannot be mistaken for Acclaim bones, whereas an
/// Acclaim bone name can equal a BVH joint of another meaning (`lfoot` is the Acclaim toe end,
/// `L_Foot` a BVH ankle) once `_` is ignored.
fn skeleton_sources(name: &str) -> Vec<Vec<String>> {
    let joint = |j: &str, side: Option<(&str, &str, &str)>| -> Option<(String, String)> {
        let &(_, bvh, acclaim) = SKELETON_JOINTS.iter().find(|(n, _, _)| *n == j)?;
        let fill = |t: &str| match side {
            Some((long, upper, lower)) => t
                .replace("{Side}", long)
                .replace("{S}", upper)
                .replace("{s}", lower),
            None => t.to_string(),
        };
        Some((fill(bvh), fill(acclaim)))
    };
    let unsided = match name {
        "thorax" => Some("chest"),
        "pelvis" | "chest" | "neck" | "head" => Some(name),
        _ => None,
    };
    if let Some(j) = unsided {
        let (bvh, acclaim) = joint(j, None).expect("unsided joints are in the table");
        return vec![vec![bvh], vec![acclaim]];
    }
    let side = match name.as_bytes().first() {
        Some(b'l') => ("Left", "L", "l"),
        Some(b'r') => ("Right", "R", "r"),
        _ => return vec![],
    };
    let rest = &name[1..];
    if let Some(&(_, a, b)) = SKELETON_MIDPOINTS.iter().find(|(n, _, _)| *n == rest) {
        let (Some(a), Some(b)) = (joint(a, Some(side)), joint(b, Some(side))) else {
            return vec![];
        };
        return vec![vec![a.0, b.0], vec![a.1, b.1]];
    }
    match joint(rest, Some(side)) {
        Some((bvh, acclaim)) if !["pelvis", "chest", "neck", "head"].contains(&rest) => {
            vec![vec![bvh], vec![acclaim]]
        }
        _ => vec![],
    }
}

impl MarkerSet {
    /// A built-in set by name. `raw` needs the motion's labels, see [`MarkerSet::raw`].
    pub fn preset(name: &str) -> Option<MarkerSet> {
        let neck = || vec![vm("neck", &["C7", "CLAV"], "neck", None)];
        let rshoulder = || vm("rshoulder", &["RSHO"], "neck", Some(1));
        let rwrist = |parent: &str, j| vm("rwrist", &["RWRA", "RWRB"], parent, Some(j));
        let make = |name: &str, root: &str, markers, helpers| MarkerSet {
            name: name.to_string(),
            root: root.to_string(),
            markers,
            helpers,
        };
        let mut set = match name {
            "full7" => make(
                "full7",
                "pelvis",
                vec![
                    vm("pelvis", &["LASI", "RASI", "LPSI", "RPSI"], "thorax", None),
                    vm("thorax", &["C7", "CLAV", "STRN", "T10"], "pelvis", None),
                    vm("head", &["LFHD", "RFHD", "LBHD", "RBHD"], "thorax", None),
                    vm("lwrist", &["LWRA", "LWRB"], "thorax", None),
                    vm("rwrist", &["RWRA", "RWRB"], "thorax", None),
                    vm("lankle", &["LANK", "LHEE"], "pelvis", None),
                    vm("rankle", &["RANK", "RHEE"], "pelvis", None),
                ],
                vec![],
            ),
            "full20" => make("full20", "pelvis", full20_members(false), vec![]),
            "full28" => make("full28", "pelvis", full20_members(true), vec![]),
            "arm2" => make(
                "arm2",
                "rshoulder",
                vec![rshoulder(), rwrist("rshoulder", 3)],
                neck(),
            ),
            "arm3" | "arm4" => {
                let mut m = vec![
                    rshoulder(),
                    vm("relbow", &["RELB"], "rshoulder", Some(2)),
                    rwrist("relbow", 3),
                ];
                if name == "arm4" {
                    m.push(vm("rhand", &["RFIN"], "rwrist", Some(6)));
                }
                make(name, "rshoulder", m, neck())
            }
            "arm6" => make(
                "arm6",
                "rshoulder",
                vec![
                    rshoulder(),
                    vm("ruparm", &["RUPA"], "rshoulder", Some(2)),
                    vm("relbow", &["RELB"], "ruparm", Some(3)),
                    vm("rforearm", &["RFRM"], "relbow", Some(4)),
                    rwrist("rforearm", 5),
                    vm("rhand", &["RFIN"], "rwrist", Some(6)),
                ],
                neck(),
            ),
            "arm8" => make(
                "arm8",
                "RSHO",
                vec![
                    vm("RSHO", &["RSHO"], "neck", Some(1)),
                    vm("RUPA", &["RUPA"], "RSHO", None),
                    vm("RELB", &["RELB"], "RUPA", Some(2)),
                    vm("RFRM", &["RFRM"], "RELB", None),
                    vm("RWRA", &["RWRA"], "RFRM", Some(3)),
                    vm("RWRB", &["RWRB"], "RWRA", None),
                    vm("RFIN", &["RFIN"], "RWRB", Some(6)),
                    vm("CLAV", &["CLAV"], "RSHO", None),
                ],
                neck(),
            ),
            _ => return None,
        };
        // arm8 names skin markers one by one and has no skeleton form (§2.1).
        if name != "arm8" {
            for m in set.markers.iter_mut().chain(set.helpers.iter_mut()) {
                m.sources.extend(skeleton_sources(&m.name));
            }
        }
        Some(set)
    }

    /// The `raw` set for a motion: every label its own virtual marker plus an added `pelvis`
    /// (mean of the four pelvis markers, the root), all parented to `pelvis`; `pelvis`'s
    /// parent is `chest` = STRN,T10 if both exist, else the first marker. Labels with no valid
    /// sample are left out. On a skeleton file see [`MarkerSet::raw_skeleton`].
    pub fn raw(motion: &Motion, usable: &[bool]) -> MarkerSet {
        if let Some(parents) = &motion.skeleton {
            return MarkerSet::raw_skeleton(motion, usable, parents);
        }
        let mut markers = vec![];
        let mut helpers = vec![];
        let has = |l: &str| motion.find_label(l).is_some_and(|k| usable[k]);
        let chest = has("STRN") && has("T10");
        let first = motion
            .labels
            .iter()
            .zip(usable)
            .find(|(_, &u)| u)
            .map(|(l, _)| l.clone())
            .unwrap_or_default();
        markers.push(vm(
            "pelvis",
            &["LASI", "RASI", "LPSI", "RPSI"],
            if chest { "chest" } else { &first },
            None,
        ));
        if chest {
            helpers.push(vm("chest", &["STRN", "T10"], "pelvis", None));
        }
        for (label, _) in motion.labels.iter().zip(usable).filter(|(_, &u)| u) {
            markers.push(VirtualMarker {
                name: label.clone(),
                sources: vec![vec![label.clone()]],
                parent: "pelvis".into(),
                joint: None,
            });
        }
        MarkerSet {
            name: "raw".into(),
            root: "pelvis".into(),
            markers,
            helpers,
        }
    }

    /// `raw` on a skeleton file (§2.1): every joint is a marker, named by its label, whose
    /// parent is its skeleton parent (the nearest usable ancestor). The root is the pelvis as
    /// the skeleton forms resolve it (`Hips`, `root`, …), else the hierarchy's root. A joint
    /// without a parent other than the root (e.g. a BVH `joint_Root` above `Hips`) gets the
    /// root as parent; the root itself gets the chest if there is one, else its first child.
    fn raw_skeleton(motion: &Motion, usable: &[bool], parents: &[Option<usize>]) -> MarkerSet {
        let labels = LabelIndex::new(motion);
        let resolve_joint = |name: &str| {
            skeleton_sources(name).iter().find_map(|alt| {
                let slot = alt.first()?;
                slot.split('|')
                    .find_map(|a| labels.find(a.trim()))
                    .filter(|&k| usable[k])
            })
        };
        let hierarchy_root = (0..motion.labels.len()).find(|&k| usable[k] && parents[k].is_none());
        let root = resolve_joint("pelvis").or(hierarchy_root);
        let usable_parent = |mut k: usize| loop {
            match parents.get(k).copied().flatten() {
                Some(p) if usable[p] => return Some(p),
                Some(p) => k = p,
                None => return None,
            }
        };
        let root_parent = root.and_then(|r| {
            resolve_joint("chest")
                .filter(|&c| c != r)
                .or_else(|| {
                    (0..motion.labels.len()).find(|&k| usable[k] && usable_parent(k) == Some(r))
                })
                .or_else(|| (0..motion.labels.len()).find(|&k| usable[k] && k != r))
        });
        let markers = (0..motion.labels.len())
            .filter(|&k| usable[k])
            .map(|k| {
                let parent = if Some(k) == root {
                    root_parent.unwrap_or(k)
                } else {
                    usable_parent(k).filter(|&p| p != k).or(root).unwrap_or(k)
                };
                VirtualMarker {
                    name: motion.labels[k].clone(),
                    sources: vec![vec![motion.labels[k].clone()]],
                    parent: motion.labels[parent].clone(),
                    joint: None,
                }
            })
            .collect();
        MarkerSet {
            name: "raw".into(),
            root: root.map(|r| motion.labels[r].clone()).unwrap_or_default(),
            markers,
            helpers: vec![],
        }
    }

    /// A preset name or a path to a TOML file (`raw` is resolved against a motion later). The
    /// file is either a marker set itself or a file with a `[marker_set]` table, such as a
    /// results folder's `config.toml`, whose set is then used.
    /// The preset's pairing for an arm of `dof` joints (§12). The presets pair members with
    /// the joints of a 6-joint arm (UR5: shoulder 1, elbow 2, wrist 3, hand 6); on an arm with
    /// M ≠ 6 joints, joint k becomes round(1 + (k − 1)(M − 1)/5), so the first and last joints
    /// keep their roles and the others spread evenly — for 7 joints (Panda, iiwa) 1, 2, 3, 5,
    /// 6, 7. A marker-set TOML names its own joints and is never remapped.
    pub fn paired_for(mut self, dof: usize) -> MarkerSet {
        if dof == 6 || dof == 0 || !PRESETS.contains(&self.name.as_str()) {
            return self;
        }
        for m in &mut self.markers {
            if let Some(k) = m.joint {
                let mapped = 1.0 + (k as f64 - 1.0) * (dof as f64 - 1.0) / 5.0;
                m.joint = Some((mapped.round() as usize).clamp(1, dof));
            }
        }
        self
    }

    pub fn load(spec: &str) -> Result<MarkerSet> {
        if spec == "raw" {
            return Ok(MarkerSet {
                name: "raw".into(),
                root: "pelvis".into(),
                markers: vec![],
                helpers: vec![],
            });
        }
        if let Some(s) = MarkerSet::preset(spec) {
            return Ok(s);
        }
        let path = Path::new(spec);
        if !path.exists() {
            return Err(Error::param(
                "markers",
                spec,
                format!(
                    "neither a preset ({}) nor an existing TOML file",
                    PRESETS.join(", ")
                ),
            ));
        }
        let text = crate::io::read_capped(path, crate::io::MAX_TEXT_BYTES)?;
        let parse_error = |e: toml::de::Error| Error::Parse {
            path: path.to_path_buf(),
            what: e.to_string(),
        };
        let value: toml::Table = toml::from_str(&text).map_err(parse_error)?;
        let set: MarkerSet = match value.get("marker_set") {
            Some(toml::Value::Table(t)) => t.clone().try_into().map_err(parse_error)?,
            _ => toml::from_str(&text).map_err(parse_error)?,
        };
        set.validate()?;
        Ok(set)
    }

    /// Structural checks: unique names, known parents and root, at least one member. Linear in
    /// the number of virtual markers (a 100,000-joint `raw` skeleton validates at once).
    pub fn validate(&self) -> Result<()> {
        let err = |what: String| Error::MarkerSet {
            set: self.name.clone(),
            what,
        };
        check_label("marker-set name", &self.name).map_err(&err)?;
        if self.markers.is_empty() {
            return Err(err("has no markers".into()));
        }
        for m in self.markers.iter().chain(&self.helpers) {
            check_label("virtual marker name", &m.name).map_err(&err)?;
        }
        let mut names: HashMap<&str, usize> = HashMap::with_capacity(self.markers.len());
        for (i, m) in self.markers.iter().chain(&self.helpers).enumerate() {
            if names.insert(m.name.as_str(), i).is_some() {
                return Err(err(format!("virtual marker `{}` is defined twice", m.name)));
            }
        }
        for m in self.markers.iter().chain(&self.helpers) {
            let empty = m.sources.is_empty()
                || m.sources.iter().any(|alt| {
                    alt.is_empty()
                        || alt
                            .iter()
                            .any(|s| s.split('|').any(|a| a.trim().is_empty()))
                });
            if empty {
                return Err(err(format!(
                    "virtual marker `{}` has an empty source or label alternative",
                    m.name
                )));
            }
            if !names.contains_key(m.parent.as_str()) {
                return Err(err(format!(
                    "virtual marker `{}` has parent `{}`, which is not in the set",
                    m.name, m.parent
                )));
            }
            if m.joint == Some(0) {
                return Err(err(format!(
                    "virtual marker `{}`: joints are numbered from 1",
                    m.name
                )));
            }
        }
        if let Some(m) = self.markers.iter().find(|m| m.parent == m.name) {
            return Err(err(format!(
                "virtual marker `{}` is its own parent (its angle would always be 0)",
                m.name
            )));
        }
        if !self.markers.iter().any(|m| m.name == self.root) {
            return Err(err(format!(
                "root `{}` is not a member of the set",
                self.root
            )));
        }
        Ok(())
    }

    /// Whether any member is paired with a robot joint.
    pub fn has_pairs(&self) -> bool {
        self.markers.iter().any(|m| m.joint.is_some())
    }
}

/// A marker set bound to a motion's label indices.
#[derive(Debug, Clone, PartialEq)]
pub struct Resolved {
    pub name: String,
    /// Member names, in set order (the `n` virtual markers).
    pub names: Vec<String>,
    /// For every virtual marker (members, then helpers): the motion marker index of each slot.
    pub slots: Vec<Vec<usize>>,
    /// For every member: index of its parent among all virtual markers.
    pub parents: Vec<usize>,
    /// Index of the root member.
    pub root: usize,
    /// (robot joint, 0-based; member index) pairs.
    pub pairs: Vec<(usize, usize)>,
}

/// A motion's labels indexed for constant-time lookup with the rules of
/// [`Motion::find_label`] (case-insensitive; an exact match wins over a subject-prefixed one),
/// and on skeleton files also with `_`, `-` and spaces ignored (§2.1: `Hand_R_End` = `HandREnd`).
/// The first of several equal labels wins, as in `find_label`.
struct LabelIndex {
    exact: HashMap<String, usize>,
    stripped: HashMap<String, usize>,
    loose: Option<HashMap<String, usize>>,
}

/// The longest marker-set or virtual-marker name, characters.
pub const MAX_LABEL_CHARS: usize = 64;

/// A name that goes into every plot (SVG, XML), report and file: not empty, at most
/// [`MAX_LABEL_CHARS`] characters, none of them a control character (a NUL makes no SVG
/// valid XML).
fn check_label(what: &str, name: &str) -> std::result::Result<(), String> {
    if name.is_empty() {
        return Err(format!("the {what} is empty"));
    }
    if name.chars().count() > MAX_LABEL_CHARS {
        return Err(format!(
            "the {what} `{}` is longer than {MAX_LABEL_CHARS} characters",
            crate::error::cut(name)
        ));
    }
    if let Some(c) = name.chars().find(|c| c.is_control()) {
        return Err(format!(
            "the {what} {:?} contains the control character {c:?}",
            crate::error::cut(name)
        ));
    }
    Ok(())
}

/// A skeleton joint name with case, `_`, `-` and spaces ignored.
fn loose(name: &str) -> String {
    name.chars()
        .filter(|c| !matches!(c, '_' | '-' | ' '))
        .flat_map(char::to_lowercase)
        .collect()
}

impl LabelIndex {
    fn new(motion: &Motion) -> LabelIndex {
        let index = |key: &dyn Fn(&str) -> String| {
            let mut map = HashMap::with_capacity(motion.labels.len());
            for (k, l) in motion.labels.iter().enumerate() {
                map.entry(key(l)).or_insert(k);
            }
            map
        };
        LabelIndex {
            exact: index(&|l| l.to_lowercase()),
            stripped: index(&|l| strip_subject(l).to_lowercase()),
            loose: motion.skeleton.as_ref().map(|_| index(&loose)),
        }
    }

    fn find(&self, name: &str) -> Option<usize> {
        let lower = name.to_lowercase();
        self.exact
            .get(&lower)
            .or_else(|| self.stripped.get(&lower))
            .or_else(|| self.loose.as_ref()?.get(&loose(name)))
            .copied()
    }
}

/// At most this many of a file's labels are listed in an error message.
const LABELS_SHOWN: usize = 60;

impl MarkerSet {
    /// Binds every slot to a motion label. `usable[k]` is false for markers with no valid
    /// sample. Of a virtual marker's source alternatives the first whose slots all resolve to
    /// usable labels is used (§2.1). Fails naming the virtual marker, its alternatives and the
    /// file's labels, with a TOML example for writing a set that fits the file.
    pub fn resolve(&self, motion: &Motion, usable: &[bool]) -> Result<Resolved> {
        let set = if self.name == "raw" && self.markers.is_empty() {
            MarkerSet::raw(motion, usable)
        } else {
            self.clone()
        };
        set.validate()?;
        let labels = LabelIndex::new(motion);
        let all: Vec<&VirtualMarker> = set.markers.iter().chain(&set.helpers).collect();
        let mut slots = Vec::with_capacity(all.len());
        for m in &all {
            // Per alternative: its slots' label indices, or the first slot that is not found.
            let bind = |alt: &Vec<String>| -> std::result::Result<Vec<usize>, usize> {
                alt.iter()
                    .enumerate()
                    .map(|(i, s)| s.split('|').find_map(|a| labels.find(a.trim())).ok_or(i))
                    .collect()
            };
            let bound: Vec<_> = m.sources.iter().map(bind).collect();
            if let Some(Ok(idx)) = bound
                .iter()
                .find(|b| b.as_ref().is_ok_and(|idx| idx.iter().all(|&k| usable[k])))
            {
                slots.push(idx.clone());
                continue;
            }
            if let Some(Ok(idx)) = bound.iter().find(|b| b.is_ok()) {
                let k = *idx.iter().find(|&&k| !usable[k]).expect("an unusable slot");
                return Err(Error::NoValidSample {
                    set: set.name.clone(),
                    marker: m.name.clone(),
                    label: motion.labels[k].clone(),
                    frames: motion.frames,
                });
            }
            if motion.skeleton.is_some()
                && self.name == "arm8"
                && Some(self) == MarkerSet::preset("arm8").as_ref()
            {
                return Err(Error::MarkerSet {
                    set: set.name.clone(),
                    what: format!(
                        "arm8 names skin markers one by one and has no skeleton form (SPEC §2.1), \
                         and {} is a skeleton file; use arm6 (the one-to-one set) or arm4",
                        motion.name()
                    ),
                });
            }
            return Err(missing_label(&set, m, &bound, motion));
        }
        let index: HashMap<&str, usize> = all
            .iter()
            .enumerate()
            .map(|(i, o)| (o.name.as_str(), i))
            .collect();
        let pos = |name: &str| index.get(name).copied().unwrap_or(0);
        let parents = set.markers.iter().map(|m| pos(&m.parent)).collect();
        let root = pos(&set.root);
        let pairs = set
            .markers
            .iter()
            .enumerate()
            .filter_map(|(j, m)| m.joint.map(|jt| (jt - 1, j)))
            .collect();
        Ok(Resolved {
            name: set.name.clone(),
            names: set.markers.iter().map(|m| m.name.clone()).collect(),
            slots,
            parents,
            root,
            pairs,
        })
    }
}

/// The error for a virtual marker none of whose alternatives resolves: the first missing slot
/// of its first alternative, its other forms, the file's labels (at most [`LABELS_SHOWN`]) and
/// a copy-pasteable TOML member that uses the file's own labels.
fn missing_label(
    set: &MarkerSet,
    m: &VirtualMarker,
    bound: &[std::result::Result<Vec<usize>, usize>],
    motion: &Motion,
) -> Error {
    let slot_of = |alt: usize| {
        let i = *bound[alt].as_ref().expect_err("unresolved");
        m.sources[alt][i]
            .split('|')
            .map(str::trim)
            .collect::<Vec<_>>()
            .join(" | ")
    };
    let mut alternatives = format!("one of [{}]", slot_of(0));
    if m.sources.len() > 1 {
        let others: Vec<String> = (1..m.sources.len())
            .map(|a| format!("[{}]", m.sources[a].join(", ")))
            .collect();
        alternatives.push_str(&format!(
            " (or, on a skeleton file, {})",
            others.join(" or ")
        ));
    }
    let mut available = motion
        .labels
        .iter()
        .take(LABELS_SHOWN)
        .cloned()
        .collect::<Vec<_>>()
        .join(", ");
    if motion.labels.len() > LABELS_SHOWN {
        available.push_str(&format!(", … ({} labels in all)", motion.labels.len()));
    }
    let example: Vec<String> = motion
        .labels
        .iter()
        .take(2)
        .map(|l| format!("{:?}", l))
        .collect();
    let preset = if MarkerSet::preset(&set.name).is_some() {
        set.name.as_str()
    } else {
        "full20"
    };
    let hint = format!(
        "To use this file's own labels, write the marker set as a TOML file and pass \
         `--markers FILE`: start from `mocap-retarget markers show {preset} --toml > my-set.toml` \
         and edit the members' `sources`, e.g.\n\n\
         [[marker]]\nname = {name:?}\nsources = [{labels}]\nparent = {parent:?}\n",
        name = m.name,
        labels = example.join(", "),
        parent = m.parent,
    );
    Error::MissingLabel {
        set: set.name.clone(),
        marker: m.name.clone(),
        alternatives,
        available,
        hint,
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn preset_pairs_follow_the_arm_s_joint_count() {
        let joints = |set: &MarkerSet| {
            set.markers
                .iter()
                .filter_map(|m| m.joint)
                .collect::<Vec<_>>()
        };
        let arm6 = MarkerSet::preset("arm6").unwrap();
        assert_eq!(joints(&arm6), [1, 2, 3, 4, 5, 6]);
        assert_eq!(joints(&arm6.clone().paired_for(6)), [1, 2, 3, 4, 5, 6]);
        assert_eq!(joints(&arm6.clone().paired_for(7)), [1, 2, 3, 5, 6, 7]);
        assert_eq!(
            joints(&MarkerSet::preset("arm4").unwrap().paired_for(7)),
            [1, 2, 3, 7]
        );
        let mut custom = arm6;
        custom.name = "mine".into();
        assert_eq!(joints(&custom.paired_for(7)), [1, 2, 3, 4, 5, 6]);
    }

    use super::*;

    #[test]
    fn presets_have_the_documented_sizes() {
        let sizes = [
            ("full7", 7),
            ("full20", 20),
            ("full28", 28),
            ("arm2", 2),
            ("arm3", 3),
            ("arm4", 4),
            ("arm6", 6),
            ("arm8", 8),
        ];
        for (name, n) in sizes {
            let s = MarkerSet::preset(name).unwrap();
            assert_eq!(s.markers.len(), n, "{name}");
            s.validate().unwrap();
        }
    }

    #[test]
    fn toml_roundtrip() {
        let s = MarkerSet::preset("arm4").unwrap();
        let text = toml::to_string(&s).unwrap();
        let back: MarkerSet = toml::from_str(&text).unwrap();
        assert_eq!(s, back);
    }
}
