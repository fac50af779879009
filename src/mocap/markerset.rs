//! Marker sets (§2): virtual markers built from label slots, their parents and paired joints.
//! Presets are built in; user sets load from TOML with the same fields.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::mocap::motion::Motion;

/// One virtual marker: the mean of its slots' positions (thesis eq. 3.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VirtualMarker {
    pub name: String,
    /// Each slot lists alternative labels separated by `|`; the first found in the file is used.
    pub sources: Vec<String>,
    /// Another virtual marker (member or helper) used for the angle (§4).
    pub parent: String,
    /// Paired robot joint, 1-based (Euclidean fitness, §6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint: Option<usize>,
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
        sources: sources.iter().map(|s| slot(s)).collect(),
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
            sources: vec![slot(&label)],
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
            sources: vec![l("WRA"), l("WRB")],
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
            sources: vec![slot(&l("ASI")), slot(&l("PSI"))],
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

impl MarkerSet {
    /// A built-in set by name. `raw` needs the motion's labels, see [`MarkerSet::raw`].
    pub fn preset(name: &str) -> Option<MarkerSet> {
        let neck = || vec![vm("neck", &["C7", "CLAV"], "neck", None)];
        let rshoulder = || vm("rshoulder", &["RSHO"], "neck", Some(1));
        let rwrist = |parent: &str, j| vm("rwrist", &["RWRA", "RWRB"], parent, Some(j));
        let set = |name: &str, root: &str, markers, helpers| MarkerSet {
            name: name.to_string(),
            root: root.to_string(),
            markers,
            helpers,
        };
        Some(match name {
            "full7" => set(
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
            "full20" => set("full20", "pelvis", full20_members(false), vec![]),
            "full28" => set("full28", "pelvis", full20_members(true), vec![]),
            "arm2" => set(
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
                set(name, "rshoulder", m, neck())
            }
            "arm6" => set(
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
            "arm8" => set(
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
        })
    }

    /// The `raw` set for a motion: every label its own virtual marker plus an added `pelvis`
    /// (mean of the four pelvis markers, the root), all parented to `pelvis`; `pelvis`'s
    /// parent is `chest` = STRN,T10 if both exist, else the first marker. Labels with no valid
    /// sample are left out.
    pub fn raw(motion: &Motion, usable: &[bool]) -> MarkerSet {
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
                sources: vec![label.clone()],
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

    /// A preset name or a path to a TOML file (`raw` is resolved against a motion later).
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
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let set: MarkerSet = toml::from_str(&text).map_err(|e| Error::Parse {
            path: path.to_path_buf(),
            what: e.to_string(),
        })?;
        set.validate()?;
        Ok(set)
    }

    /// Structural checks: unique names, known parents and root, at least one member.
    pub fn validate(&self) -> Result<()> {
        let err = |what: String| Error::MarkerSet {
            set: self.name.clone(),
            what,
        };
        if self.markers.is_empty() {
            return Err(err("has no markers".into()));
        }
        let all: Vec<&VirtualMarker> = self.markers.iter().chain(&self.helpers).collect();
        for (i, m) in all.iter().enumerate() {
            if all[..i].iter().any(|o| o.name == m.name) {
                return Err(err(format!("virtual marker `{}` is defined twice", m.name)));
            }
            if m.sources.is_empty()
                || m.sources
                    .iter()
                    .any(|s| s.split('|').any(|a| a.trim().is_empty()))
            {
                return Err(err(format!(
                    "virtual marker `{}` has an empty source or label alternative",
                    m.name
                )));
            }
            if !all.iter().any(|o| o.name == m.parent) {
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

impl MarkerSet {
    /// Binds every slot to a motion label. `usable[k]` is false for markers with no valid
    /// sample. Fails naming the virtual marker, its alternatives and the file's labels.
    pub fn resolve(&self, motion: &Motion, usable: &[bool]) -> Result<Resolved> {
        let set = if self.name == "raw" && self.markers.is_empty() {
            MarkerSet::raw(motion, usable)
        } else {
            self.clone()
        };
        set.validate()?;
        let all: Vec<&VirtualMarker> = set.markers.iter().chain(&set.helpers).collect();
        let mut slots = Vec::with_capacity(all.len());
        for m in &all {
            let mut idx = Vec::with_capacity(m.sources.len());
            for s in &m.sources {
                let alts: Vec<&str> = s.split('|').map(str::trim).collect();
                let found = alts.iter().find_map(|a| motion.find_label(a));
                let k = found.ok_or_else(|| Error::MissingLabel {
                    set: set.name.clone(),
                    marker: m.name.clone(),
                    alternatives: alts.join(" | "),
                    available: motion.labels.join(", "),
                })?;
                if !usable[k] {
                    return Err(Error::NoValidSample {
                        set: set.name.clone(),
                        marker: m.name.clone(),
                        label: motion.labels[k].clone(),
                        frames: motion.frames,
                    });
                }
                idx.push(k);
            }
            slots.push(idx);
        }
        let pos = |name: &str| all.iter().position(|o| o.name == name).unwrap_or(0);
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

#[cfg(test)]
mod tests {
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
