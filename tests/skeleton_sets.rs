//! Skeleton forms of the marker sets (SPEC §2.1): every preset resolves on the ASF/AMC and BVH
//! fixtures to the joints the SPEC's table names, `raw` follows the skeleton's hierarchy, and
//! each preset goes through `optimize` → `playback`. Also the TOML forms of a user set
//! (flat sources, source alternatives, a pasted `[marker_set]` table) and the linear-time
//! validation of a 100,000-joint skeleton.

mod common;

use common::{fixture, ok, s};
use mocap_retarget::mocap::asf::read_asf_amc;
use mocap_retarget::mocap::bvh::read_bvh;
use mocap_retarget::mocap::markerset::Resolved;
use mocap_retarget::mocap::{MarkerSet, Motion};

const ASF: &str = "HDM_mm.asf";
const AMC: &str = "HDM_mm_throwBasketball_011_120.amc";
const BVH: &str = "dataset-2_wave-right-hand_normal_001.bvh";

fn amc() -> Motion {
    read_asf_amc(&fixture(ASF), &fixture(AMC), None).unwrap()
}

fn bvh() -> Motion {
    read_bvh(&fixture(BVH), None).unwrap()
}

fn resolve(set: &str, m: &Motion) -> Resolved {
    MarkerSet::load(set)
        .unwrap()
        .resolve(m, &vec![true; m.markers()])
        .unwrap_or_else(|e| panic!("{set} on {}: {e}", m.name()))
}

/// The labels each slot of virtual marker `name` resolved to.
fn labels_of<'a>(r: &Resolved, m: &'a Motion, name: &str) -> Vec<&'a str> {
    let i = r.names.iter().position(|n| n == name).expect(name);
    r.slots[i].iter().map(|&k| m.labels[k].as_str()).collect()
}

#[test]
fn full28_resolves_to_the_joints_of_the_spec_table() {
    // (virtual, Acclaim bones, BVH joints of the fixture)
    let expected: &[(&str, &[&str], &[&str])] = &[
        ("pelvis", &["root"], &["Hips"]),
        ("chest", &["thorax"], &["Chest"]),
        ("neck", &["lowerneck"], &["Neck"]),
        ("head", &["head"], &["Head"]),
        ("lshoulder", &["lclavicle"], &["UpperArm_L"]),
        ("relbow", &["rhumerus"], &["LowerArm_R"]),
        ("rwrist", &["rradius"], &["Hand_R"]),
        ("rhand", &["rhand"], &["Hand_R_End"]),
        ("lhip", &["lhipjoint"], &["UpperLeg_L"]),
        ("lknee", &["lfemur"], &["LowerLeg_L"]),
        ("rankle", &["rtibia"], &["Foot_R"]),
        ("rfoot", &["rfoot"], &["Toes_R"]),
        // Segment members are midpoints of two joints on a skeleton.
        (
            "ruparm",
            &["rclavicle", "rhumerus"],
            &["UpperArm_R", "LowerArm_R"],
        ),
        (
            "lforearm",
            &["lhumerus", "lradius"],
            &["LowerArm_L", "Hand_L"],
        ),
        (
            "rthigh",
            &["rhipjoint", "rfemur"],
            &["UpperLeg_R", "LowerLeg_R"],
        ),
        ("lshin", &["lfemur", "ltibia"], &["LowerLeg_L", "Foot_L"]),
    ];
    let (a, b) = (amc(), bvh());
    let (ra, rb) = (resolve("full28", &a), resolve("full28", &b));
    assert_eq!(ra.names.len(), 28);
    for (name, acclaim, joints) in expected {
        assert_eq!(labels_of(&ra, &a, name), *acclaim, "{name} on the AMC");
        assert_eq!(labels_of(&rb, &b, name), *joints, "{name} on the BVH");
    }
    // full7's thorax is the chest; the arm sets' helper neck is the skeleton neck.
    let r7 = resolve("full7", &b);
    assert_eq!(labels_of(&r7, &b, "thorax"), ["Chest"]);
    assert_eq!(labels_of(&r7, &b, "lankle"), ["Foot_L"]);
    let r6 = resolve("arm6", &a);
    assert_eq!(r6.names.len(), 6);
    assert_eq!(a.labels[r6.slots[r6.parents[0]][0]], "lowerneck");
}

#[test]
fn raw_on_a_skeleton_follows_its_hierarchy() {
    let b = bvh();
    let r = resolve("raw", &b);
    assert_eq!(
        r.names.len(),
        b.markers(),
        "every joint and end site is a marker"
    );
    let name = |i: usize| r.names[i].as_str();
    assert_eq!(name(r.root), "Hips");
    let parent_of = |n: &str| name(r.parents[r.names.iter().position(|x| x == n).unwrap()]);
    assert_eq!(parent_of("LowerArm_L"), "UpperArm_L");
    assert_eq!(parent_of("Hand_R_End"), "Hand_R");
    assert_eq!(
        parent_of("Hips"),
        "Chest",
        "the root's angle is taken against the chest"
    );
    assert_eq!(
        parent_of("joint_Root"),
        "Hips",
        "a parentless joint hangs from the root"
    );

    let a = amc();
    let r = resolve("raw", &a);
    assert_eq!(r.names[r.root], "root");
    let parent_of =
        |n: &str| r.names[r.parents[r.names.iter().position(|x| x == n).unwrap()]].clone();
    assert_eq!(parent_of("lhumerus"), "lclavicle");
    assert_eq!(parent_of("lhipjoint"), "root");
    assert_eq!(parent_of("root"), "thorax");
}

#[test]
fn arm8_has_no_skeleton_form_and_says_so() {
    for m in [amc(), bvh()] {
        let err = MarkerSet::load("arm8")
            .unwrap()
            .resolve(&m, &vec![true; m.markers()])
            .unwrap_err()
            .to_string();
        assert!(err.contains("no skeleton form"), "{err}");
        assert!(err.contains("arm6"), "{err}");
    }
}

#[test]
fn every_preset_goes_through_optimize_and_playback_on_every_skeleton_fixture() {
    let dir = tempfile::tempdir().unwrap();
    let amc = fixture(AMC);
    let bvh = fixture(BVH);
    for motion in [&amc, &bvh] {
        for set in [
            "full7", "full20", "full28", "arm2", "arm3", "arm4", "arm6", "raw",
        ] {
            let out = dir.path().join(format!(
                "{}-{set}",
                motion.extension().unwrap().to_string_lossy()
            ));
            ok(&[
                "optimize",
                s(motion),
                "--markers",
                set,
                "--pop",
                "8",
                "--tournament",
                "2",
                "--gens",
                "1",
                "--runs",
                "1",
                "--backend",
                "cpu",
                "--silent",
                "--out",
                s(&out),
                "--playback",
            ]);
            let report: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(out.join("playback.json")).unwrap())
                    .unwrap();
            let rmse = report["metrics"]["simulated"]["metrics"]["rmse_pos_mm"]
                .as_f64()
                .unwrap_or(f64::NAN);
            assert!(
                rmse.is_finite() && rmse > 0.0,
                "{set} on {motion:?}: {report}"
            );
        }
    }
    // A paired set with the Euclidean fitness: the arm joints pair with skeleton joints.
    let out = dir.path().join("bvh-arm4-euclidean");
    ok(&[
        "optimize",
        s(&bvh),
        "--markers",
        "arm4",
        "--fitness",
        "euclidean",
        "--pop",
        "8",
        "--tournament",
        "2",
        "--gens",
        "1",
        "--runs",
        "1",
        "--silent",
        "--out",
        s(&out),
    ]);
    assert!(out.join("best.json").exists());
}

#[test]
fn user_sets_take_flat_sources_alternatives_or_a_pasted_marker_set_table() {
    let dir = tempfile::tempdir().unwrap();
    let b = bvh();
    // Source alternatives: the C3D form is absent, the BVH form is used.
    let alt = dir.path().join("alt.toml");
    std::fs::write(
        &alt,
        "name = \"mine\"\nroot = \"hip\"\n\
         [[marker]]\nname = \"hip\"\nsources = [[\"LASI\", \"RASI\"], [\"Hips\"]]\nparent = \"hand\"\n\
         [[marker]]\nname = \"hand\"\nsources = [\"Hand_R\"]\nparent = \"hip\"\njoint = 3\n",
    )
    .unwrap();
    let r = resolve(s(&alt), &b);
    assert_eq!(labels_of(&r, &b, "hip"), ["Hips"]);
    assert_eq!(labels_of(&r, &b, "hand"), ["Hand_R"]);

    // The [marker_set] section of a results folder's config.toml, pasted into a file, and the
    // config.toml itself, both load as the set they record.
    let out = dir.path().join("run");
    ok(&[
        "optimize",
        s(&fixture(BVH)),
        "--markers",
        "arm4",
        "--pop",
        "4",
        "--tournament",
        "2",
        "--gens",
        "1",
        "--runs",
        "1",
        "--silent",
        "--out",
        s(&out),
    ]);
    let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
    let start = config
        .find("[marker_set]")
        .expect("config.toml records the marker set");
    let section: String = config[start..]
        .lines()
        .take_while(|l| {
            !l.starts_with('[') || l.starts_with("[marker_set") || l.starts_with("[[marker_set")
        })
        .collect::<Vec<_>>()
        .join("\n");
    let pasted = dir.path().join("pasted.toml");
    std::fs::write(&pasted, &section).unwrap();
    let arm4 = MarkerSet::load("arm4").unwrap();
    assert_eq!(MarkerSet::load(s(&pasted)).unwrap(), arm4);
    assert_eq!(MarkerSet::load(s(&out.join("config.toml"))).unwrap(), arm4);

    // A malformed `sources` says which forms are accepted.
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "name = \"b\"\nroot = \"x\"\n[[marker]]\nname = \"x\"\nsources = 3\nparent = \"x\"\n",
    )
    .unwrap();
    let err = MarkerSet::load(s(&bad)).unwrap_err().to_string();
    assert!(err.contains("list of label slots"), "{err}");

    // Names reach every SVG and report: a control character (a NUL made no SVG valid XML) or
    // an unbounded name is refused at load, in the set's name and in a marker's.
    let set = |name: &str, marker: &str| {
        format!(
            "name = \"{name}\"\nroot = \"{marker}\"\n[[marker]]\nname = \"{marker}\"\n\
             sources = [\"Hips\"]\nparent = \"{marker}2\"\n[[marker]]\nname = \"{marker}2\"\n\
             sources = [\"Hand_R\"]\nparent = \"{marker}\"\njoint = 3\n"
        )
    };
    let long = "x".repeat(65);
    for (name, marker, says) in [
        ("a\\u0000b", "hip", "control character"),
        ("mine", "h\\u0007ip", "control character"),
        (long.as_str(), "hip", "longer than 64"),
    ] {
        std::fs::write(&bad, set(name, marker)).unwrap();
        let err = MarkerSet::load(s(&bad)).unwrap_err().to_string();
        assert!(err.contains(says), "{name:?} {marker:?}: {err}");
    }
    std::fs::write(&bad, set("mine", "hip")).unwrap();
    MarkerSet::load(s(&bad)).unwrap();
}

/// A BVH chain `depth` joints deep with `frames` frames of zeros.
fn deep_chain_bvh(depth: usize, frames: usize) -> String {
    let mut t = String::from("HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\n");
    t.push_str("CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n");
    for i in 1..depth {
        t.push_str(&format!(
            "JOINT j{i}\n{{\nOFFSET 0 0.01 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
        ));
    }
    t.push_str("End Site\n{\nOFFSET 0 1 0\n}\n");
    t.push_str(&"}\n".repeat(depth));
    let values = vec!["0"; 6 + 3 * (depth - 1)].join(" ");
    t.push_str(&format!("MOTION\nFrames: {frames}\nFrame Time: 0.01\n"));
    for _ in 0..frames {
        t.push_str(&values);
        t.push('\n');
    }
    t
}

#[test]
fn a_100000_joint_skeleton_resolves_in_linear_time_with_a_short_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("deep.bvh");
    std::fs::write(&path, deep_chain_bvh(100_000, 2)).unwrap();
    let m = read_bvh(&path, Some("m")).unwrap();
    let usable = vec![true; m.markers()];
    // raw: 100,001 markers, each with its skeleton parent (quadratic validation took 33 s).
    let r = MarkerSet::load("raw")
        .unwrap()
        .resolve(&m, &usable)
        .unwrap();
    assert_eq!(r.names.len(), 100_001);
    assert_eq!(r.names[r.parents[5]], "j4");
    // A preset that does not fit lists a bounded number of labels, not all 100,001.
    let err = MarkerSet::load("full20")
        .unwrap()
        .resolve(&m, &usable)
        .unwrap_err()
        .to_string();
    assert!(err.len() < 4_000, "{} bytes", err.len());
    assert!(err.contains("100001 labels in all"), "{err}");
    assert!(err.contains("markers show full20 --toml"), "{err}");
    assert!(err.contains("[[marker]]\nname = \"pelvis\""), "{err}");
}
