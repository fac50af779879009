//! ASF/AMC and BVH readers: the fixtures load with the documented counts, hand-written
//! skeletons give the positions worked out by hand (rest pose and rotated poses, which pin down
//! the rotation-order conventions), the fixture poses are anatomically plausible, and malformed
//! input (bad counts, bad numbers, truncation, corruption) gives a `Format` error, never a panic.

use std::path::{Path, PathBuf};

use mocap_retarget::error::Error;
use mocap_retarget::mocap::asf::{find_asf_for, read_asf_amc};
use mocap_retarget::mocap::bvh::read_bvh;
use mocap_retarget::mocap::motion::{Format, Motion, UpAxis};

mod common;

use common::{assert_close, fixture, Tolerance};

/// Positions worked out by hand: equal to rounding.
const EXACT: Tolerance = Tolerance::abs(1e-9);
const ASF: &str = "HDM_mm.asf";
const AMC: &str = "HDM_mm_throwBasketball_011_120.amc";
const BVH: &str = "dataset-2_wave-right-hand_normal_001.bvh";
/// Metres per ASF unit for `:units length 0.45`.
const ASF_UNIT: f64 = 0.0254 / 0.45;

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn at(m: &Motion, label: &str, t: usize) -> [f64; 3] {
    let k = m
        .labels
        .iter()
        .position(|l| l == label)
        .unwrap_or_else(|| panic!("no marker `{label}` in {:?}", m.labels));
    m.trajectory(k)[t]
}

fn scaled(v: [f64; 3], s: f64) -> [f64; 3] {
    v.map(|x| x * s)
}

/// The message of a `Format` error (the test fails on any other outcome).
fn format_error(result: mocap_retarget::error::Result<Motion>, file: &Path) -> String {
    match result {
        Err(Error::Format { path, what }) => {
            assert_eq!(path, file, "error names the wrong file: {what}");
            what
        }
        Err(other) => panic!("expected a Format error, got {other}"),
        Ok(m) => panic!(
            "expected a Format error, got a motion of {} frames",
            m.frames
        ),
    }
}

// ---------------------------------------------------------------------------------------------
// ASF/AMC

#[test]
fn asf_amc_fixture_loads() {
    let m = read_asf_amc(&fixture(ASF), &fixture(AMC), None).unwrap();
    assert_eq!(m.format, Format::AsfAmc);
    assert_eq!(m.frames, 561);
    assert_eq!(m.fps, 120.0);
    assert_eq!(m.first_frame, 1);
    assert_eq!(m.markers(), 31);
    assert_eq!(m.labels[0], "root");
    assert!(
        m.labels.iter().any(|l| l == "lhipjoint"),
        "no-dof bones get markers"
    );
    assert_eq!(m.positions.len(), 31 * 561);
    assert_eq!(m.file_up, UpAxis::Y);
    assert_eq!(m.file_units, "in/0.45");
    assert!(m.analog.is_none());
    assert!(m.positions.iter().flatten().all(|c| c.is_finite()));
    // The rate came from the `_120` suffix, so nothing had to be assumed.
    assert!(m.warnings.is_empty(), "{:?}", m.warnings);
    // An explicit rate wins over the file name.
    let m = read_asf_amc(&fixture(ASF), &fixture(AMC), Some(60.0)).unwrap();
    assert_eq!(m.fps, 60.0);
}

#[test]
fn asf_amc_fixture_pose_is_plausible() {
    let m = read_asf_amc(&fixture(ASF), &fixture(AMC), None).unwrap();
    // Frame 1: the actor stands (y-up, metres).
    let feet = ["lfoot", "ltoes", "rfoot", "rtoes"].map(|l| at(&m, l, 0)[1]);
    let floor = feet.iter().cloned().fold(f64::INFINITY, f64::min);
    let head = at(&m, "head", 0)[1];
    assert!(
        (1.5..1.9).contains(&(head - floor)),
        "head {head} m above feet {floor} m"
    );
    assert!((-0.05..0.15).contains(&floor), "feet at {floor} m");
    let root = at(&m, "root", 0)[1];
    assert!((0.8..1.1).contains(&root), "pelvis at {root} m");
    let knee = at(&m, "lfemur", 0)[1];
    assert!((0.35..0.6).contains(&knee), "knee at {knee} m");
    // Bone lengths are preserved by every pose: the left shin keeps its ASF length.
    let shin = 6.83263 * ASF_UNIT;
    for t in [0, 280, 560] {
        let (a, b) = (at(&m, "lfemur", t), at(&m, "ltibia", t));
        let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        // The ASF direction is a unit vector to 6 digits.
        assert!(
            (d - shin).abs() < 1e-6,
            "frame {t}: shin {d} m, ASF says {shin} m"
        );
    }
}

/// A 3-bone skeleton: `up` (along +y, axis rotated 90° about z, 3 dofs), its child `side`
/// (along +x, dof rz) and `stub` (along +z, no dof), in units of 0.0254/0.45 m.
const TINY_ASF: &str = "# tiny test skeleton\r\n:version 1.10\r\n:name tiny\r\n:units\r\n  mass 1.0\r\n  length 0.45\r\n  angle deg\r\n:documentation\r\n  free text: with a colon\r\n:root\r\n   order TX TY TZ RX RY RZ\r\n   axis XYZ\r\n   position 0 0 0\r\n   orientation 0 0 0\r\n:bonedata\r\n  begin\r\n     id 1\r\n     name up\r\n     direction 0 1 0\r\n     length 2\r\n     axis 0 0 90 XYZ\r\n    dof rx ry rz\r\n    limits (-180.0 180.0)\r\n           (-180.0 180.0)\r\n           (-inf inf)\r\n  end\r\n  begin\r\n\tid 2\r\n\tname side\r\n\tdirection 1 0 0\r\n\tlength 3\r\n\taxis 0 0 0 XYZ\r\n\tdof rz\r\n\tlimits (-180.0 180.0)\r\n  end\r\n  begin\r\n     id 3\r\n     name stub\r\n     direction 0 0 1\r\n     length 1\r\n     axis 0 0 0 XYZ\r\n  end\r\n:hierarchy\r\n  begin\r\n    root up stub\r\n    up side\r\n  end\r\n";

/// Frame 1: rest pose at the origin. Frame 2: root moved to (1, 2, 3), `up` rx = 90 (about the
/// bone's own x axis, i.e. the file's y axis since C = Rz(90)). Frame 3: `up` rx = rz = 90 (rx
/// applied first). Frame 4: root rz = 90 only. Mixed LF/CRLF line endings, as in HDM05.
const TINY_AMC: &str = "#!OML:ASF tiny.asf\r\n:FULLY-SPECIFIED\r\n:DEGREES\r\n1\nroot 0 0 0 0 0 0\r\nup 0 0 0\r\nside 0\r\n2\nroot 1 2 3 0 0 0\r\nup 90 0 0\r\nside 0\r\n3\nroot 0 0 0 0 0 0\r\nup 90  0\t90\r\nside 0\r\n4\r\nroot 0 0 0 0 0 90\r\nup 0 0 0\r\nside 0\r\n";

#[test]
fn asf_amc_tiny_skeleton_matches_hand_computed_poses() {
    let dir = tempfile::tempdir().unwrap();
    let asf = write(dir.path(), "tiny.asf", TINY_ASF);
    let amc = write(dir.path(), "tiny_walk_60.amc", TINY_AMC);
    let m = read_asf_amc(&asf, &amc, None).unwrap();
    assert_eq!(m.labels, ["root", "up", "side", "stub"]);
    assert_eq!((m.frames, m.fps, m.first_frame), (4, 60.0, 1));
    let u = |v: [f64; 3]| scaled(v, ASF_UNIT);
    // Rest pose: cumulative direction · length.
    assert_close(at(&m, "root", 0), [0.0; 3], EXACT, "rest root");
    assert_close(at(&m, "up", 0), u([0.0, 2.0, 0.0]), EXACT, "rest up");
    assert_close(at(&m, "side", 0), u([3.0, 2.0, 0.0]), EXACT, "rest side");
    assert_close(at(&m, "stub", 0), u([0.0, 0.0, 1.0]), EXACT, "rest stub");
    // C·Rx(90)·C⁻¹ = Ry(90): `up` stays, `side` turns from +x to −z.
    assert_close(at(&m, "root", 1), u([1.0, 2.0, 3.0]), EXACT, "frame 2 root");
    assert_close(at(&m, "up", 1), u([1.0, 4.0, 3.0]), EXACT, "frame 2 up");
    assert_close(at(&m, "side", 1), u([1.0, 4.0, 0.0]), EXACT, "frame 2 side");
    assert_close(at(&m, "stub", 1), u([1.0, 2.0, 4.0]), EXACT, "frame 2 stub");
    // L = Rz(90)·Rx(90) (dof order rx, ry, rz = order of application): global = Rz(90)·Ry(90).
    assert_close(at(&m, "up", 2), u([-2.0, 0.0, 0.0]), EXACT, "frame 3 up");
    assert_close(
        at(&m, "side", 2),
        u([-2.0, 0.0, -3.0]),
        EXACT,
        "frame 3 side",
    );
    // Root rotation Rz(90) turns the whole skeleton.
    assert_close(at(&m, "up", 3), u([-2.0, 0.0, 0.0]), EXACT, "frame 4 up");
    assert_close(
        at(&m, "side", 3),
        u([-2.0, 3.0, 0.0]),
        EXACT,
        "frame 4 side",
    );
    assert_close(at(&m, "stub", 3), u([0.0, 0.0, 1.0]), EXACT, "frame 4 stub");
}

#[test]
fn asf_amc_rate_defaults_to_120_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let asf = write(dir.path(), "tiny.asf", TINY_ASF);
    let amc = write(dir.path(), "tiny.amc", TINY_AMC);
    let m = read_asf_amc(&asf, &amc, None).unwrap();
    assert_eq!(m.fps, 120.0);
    assert!(
        m.warnings.iter().any(|w| w.contains("120")),
        "{:?}",
        m.warnings
    );
    // A CMU-style take number is not a frame rate.
    let amc = write(dir.path(), "tiny_01.amc", TINY_AMC);
    assert_eq!(read_asf_amc(&asf, &amc, None).unwrap().fps, 120.0);
    assert!(read_asf_amc(&asf, &amc, Some(0.0)).is_err());
}

#[test]
fn asf_amc_radians_and_non_utf8_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let asf = write(dir.path(), "tiny.asf", TINY_ASF);
    let amc_text = TINY_AMC.replace(":DEGREES", ":RADIANS").replace(
        "up 90 0 0",
        &format!("up {} 0 0", std::f64::consts::FRAC_PI_2),
    );
    let mut bytes = b"# caf\xe9 \xff\xfe\n".to_vec();
    bytes.extend_from_slice(amc_text.as_bytes());
    let amc = dir.path().join("tiny_60.amc");
    std::fs::write(&amc, bytes).unwrap();
    let m = read_asf_amc(&asf, &amc, None).unwrap();
    assert_close(
        at(&m, "side", 1),
        scaled([1.0, 4.0, 0.0], ASF_UNIT),
        EXACT,
        "radians",
    );
}

#[test]
fn asf_amc_errors_name_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let asf = write(dir.path(), "tiny.asf", TINY_ASF);
    let cases = [
        (
            "up 0 0 0\r\nside 0\r\n2",
            "up 0 0\r\nside 0\r\n2",
            "needs 3 values",
        ),
        ("side 0\r\n2", "side zero\r\n2", "not a finite number"),
        ("side 0\r\n2", "side nan\r\n2", "not a finite number"),
        (
            "side 0\r\n2",
            "side 0\r\nelbow 1\r\n2",
            "unknown bone `elbow`",
        ),
        ("side 0\r\n2", "side 0\r\nside 1\r\n2", "twice"),
        (
            "1\nroot",
            "root 0 0 0 0 0 0\r\n1\nroot",
            "before the first frame",
        ),
    ];
    for (from, to, expected) in cases {
        let text = TINY_AMC.replacen(from, to, 1);
        assert_ne!(text, TINY_AMC, "case `{to}` changed nothing");
        let amc = write(dir.path(), "bad_60.amc", &text);
        let what = format_error(read_asf_amc(&asf, &amc, None), &amc);
        assert!(what.contains(expected), "`{what}` lacks `{expected}`");
        assert!(what.contains("line "), "`{what}` has no line number");
    }
    // Truncated after a complete line: the last frame lacks segments the first one has.
    let cut = TINY_AMC.rfind("side 0").unwrap();
    let amc = write(dir.path(), "cut_60.amc", &TINY_AMC[..cut]);
    let what = format_error(read_asf_amc(&asf, &amc, None), &amc);
    assert!(what.contains("frame 4") && what.contains("side"), "{what}");
    // No frames at all.
    let amc = write(dir.path(), "empty_60.amc", ":FULLY-SPECIFIED\n:DEGREES\n");
    format_error(read_asf_amc(&asf, &amc, None), &amc);
    // ASF problems are reported against the ASF.
    let amc = write(dir.path(), "ok_60.amc", TINY_AMC);
    for (from, to) in [
        ("length 2\r\n", "length two\r\n"),
        ("axis 0 0 90 XYZ", "axis 0 0 90 XYY"),
        ("(-inf inf)", ""),
        ("up side", "up side ghost"),
        ("root up stub", "root up"),
        ("  end\r\n:hierarchy", ":hierarchy"),
    ] {
        let text = TINY_ASF.replacen(from, to, 1);
        assert_ne!(text, TINY_ASF, "case `{to}` changed nothing");
        let bad = write(dir.path(), "bad.asf", &text);
        format_error(read_asf_amc(&bad, &amc, None), &bad);
    }
    // A missing file is an I/O error.
    assert!(matches!(
        read_asf_amc(&dir.path().join("none.asf"), &amc, None),
        Err(Error::Io { .. })
    ));
}

#[test]
fn find_asf_picks_the_longest_stem_prefix() {
    let dir = tempfile::tempdir().unwrap();
    let amc = write(dir.path(), "HDM_mm_throw_011_120.amc", "");
    assert_eq!(find_asf_for(&amc), None);
    let other = write(dir.path(), "other.asf", "");
    assert_eq!(find_asf_for(&amc), Some(other), "the only .asf");
    write(dir.path(), "HDM.asf", "");
    let best = write(dir.path(), "HDM_mm.asf", "");
    write(dir.path(), "HDM_mm_x.asf", "");
    assert_eq!(find_asf_for(&amc), Some(best));
    assert_eq!(
        find_asf_for(&fixture(AMC)),
        Some(fixture(ASF)),
        "the fixture's skeleton"
    );
}

// ---------------------------------------------------------------------------------------------
// BVH

#[test]
fn bvh_fixture_loads() {
    let m = read_bvh(&fixture(BVH), None).unwrap();
    assert_eq!(m.format, Format::Bvh);
    assert_eq!(m.frames, 187);
    assert_eq!(m.fps, 30.0);
    assert_eq!(m.first_frame, 1);
    assert_eq!(m.markers(), 22 + 5);
    assert_eq!(m.labels.iter().filter(|l| l.ends_with("_End")).count(), 5);
    assert_eq!(m.labels[0], "joint_Root");
    assert!(m.labels.iter().any(|l| l == "Head_End"));
    assert_eq!(m.positions.len(), 27 * 187);
    assert_eq!(m.file_up, UpAxis::Y);
    assert_eq!(m.file_units, "cm");
    assert!(
        m.warnings.iter().any(|w| w.contains("cm")),
        "{:?}",
        m.warnings
    );
    assert!(m.positions.iter().flatten().all(|c| c.is_finite()));
    // Explicit units: no guess, and metres scale accordingly.
    let mm = read_bvh(&fixture(BVH), Some("mm")).unwrap();
    assert_eq!(mm.file_units, "mm");
    assert!(mm.warnings.is_empty(), "{:?}", mm.warnings);
    let (a, b) = (at(&m, "Head", 10), at(&mm, "Head", 10));
    assert_close(b, scaled(a, 0.1), EXACT, "mm vs cm");
    assert!(matches!(
        read_bvh(&fixture(BVH), Some("furlong")),
        Err(Error::Parameter { .. })
    ));
}

#[test]
fn bvh_fixture_pose_is_plausible() {
    let m = read_bvh(&fixture(BVH), None).unwrap();
    for t in [0, 93, 186] {
        let floor = ["Toes_L", "Toes_R", "Foot_L", "Foot_R"]
            .map(|l| at(&m, l, t)[1])
            .into_iter()
            .fold(f64::INFINITY, f64::min);
        assert!(
            (-0.05..0.15).contains(&floor),
            "frame {t}: feet at {floor} m"
        );
        // `Head` is the skull's base joint (its End Site has zero offset).
        let head = at(&m, "Head", t)[1] - floor;
        assert!(
            (1.2..1.9).contains(&head),
            "frame {t}: head {head} m above the feet"
        );
        let hips = at(&m, "Hips", t)[1];
        assert!((0.8..1.1).contains(&hips), "frame {t}: hips at {hips} m");
        // Left and right toes on the same floor.
        let (l, r) = (at(&m, "Toes_L", t)[1], at(&m, "Toes_R", t)[1]);
        assert!((l - r).abs() < 0.02, "frame {t}: toes at {l} and {r} m");
    }
    // The clip waves the right hand: it rises above the head at some point, the left does not.
    let peak = |label: &str| {
        (0..m.frames)
            .map(|t| at(&m, label, t)[1])
            .fold(f64::MIN, f64::max)
    };
    let head = at(&m, "Head", 0)[1];
    assert!(peak("Hand_R") > head, "right hand never above the head");
    assert!(peak("Hand_L") < head, "left hand above the head");
}

/// Hips (6 channels) with Chest (Z X Y rotations) and Leg (X Y Z rotations), each with an End
/// Site; centimetres (rest height 170), tabs, trailing spaces and CRLF.
const TINY_BVH: &str = "HIERARCHY\r\nROOT Hips\r\n{\r\n\tOFFSET 0 100 0\r\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation \r\n\tJOINT Chest\r\n\t{\r\n\t\tOFFSET 0 50 0\r\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\r\n\t\tEnd Site\r\n\t\t{\r\n\t\t\tOFFSET 0 20 0\r\n\t\t}\r\n\t}\r\n\tJOINT Leg\r\n\t{\r\n\t\tOFFSET 10 -90 0 \r\n\t\tCHANNELS 3 Xrotation Yrotation Zrotation\r\n\t\tEnd Site\r\n\t\t{\r\n\t\t\tOFFSET 0 -10 0\r\n\t\t}\r\n\t}\r\n}\r\nMOTION\r\nFrames:\t3\r\nFrame Time:\t0.04\r\n0 100 0 0 0 0 0 0 0 0 0 0\r\n5 100 0 90 0 0 0 90 0 0 0 0 \r\n0\t100 0 0 0 0 90 90 0 0 90 90\r\n";

#[test]
fn bvh_tiny_skeleton_matches_hand_computed_poses() {
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), "tiny.bvh", TINY_BVH);
    let m = read_bvh(&path, None).unwrap();
    assert_eq!(m.labels, ["Hips", "Chest", "Chest_End", "Leg", "Leg_End"]);
    assert_eq!((m.frames, m.fps, m.file_units.as_str()), (3, 25.0, "cm"));
    let cm = |v: [f64; 3]| scaled(v, 0.01);
    // Rest pose: cumulative offsets (the root's position channels equal its offset here).
    assert_close(at(&m, "Hips", 0), cm([0.0, 100.0, 0.0]), EXACT, "rest Hips");
    assert_close(
        at(&m, "Chest", 0),
        cm([0.0, 150.0, 0.0]),
        EXACT,
        "rest Chest",
    );
    assert_close(
        at(&m, "Chest_End", 0),
        cm([0.0, 170.0, 0.0]),
        EXACT,
        "rest Chest_End",
    );
    assert_close(at(&m, "Leg", 0), cm([10.0, 10.0, 0.0]), EXACT, "rest Leg");
    assert_close(
        at(&m, "Leg_End", 0),
        cm([10.0, 0.0, 0.0]),
        EXACT,
        "rest Leg_End",
    );
    // Frame 2: Hips at (5, 100, 0) turned Rz(90); Chest Rx(90) on top.
    assert_close(
        at(&m, "Hips", 1),
        cm([5.0, 100.0, 0.0]),
        EXACT,
        "frame 2 Hips",
    );
    assert_close(
        at(&m, "Chest", 1),
        cm([-45.0, 100.0, 0.0]),
        EXACT,
        "frame 2 Chest",
    );
    assert_close(
        at(&m, "Chest_End", 1),
        cm([-45.0, 100.0, 20.0]),
        EXACT,
        "frame 2 Chest_End",
    );
    assert_close(
        at(&m, "Leg", 1),
        cm([95.0, 110.0, 0.0]),
        EXACT,
        "frame 2 Leg",
    );
    assert_close(
        at(&m, "Leg_End", 1),
        cm([105.0, 110.0, 0.0]),
        EXACT,
        "frame 2 Leg_End",
    );
    // Frame 3: listed order is product order: Chest Rz(90)·Rx(90), Leg Ry(90)·Rz(90).
    assert_close(
        at(&m, "Chest_End", 2),
        cm([0.0, 150.0, 20.0]),
        EXACT,
        "frame 3 Chest_End",
    );
    assert_close(
        at(&m, "Leg_End", 2),
        cm([10.0, 10.0, -10.0]),
        EXACT,
        "frame 3 Leg_End",
    );
    // Explicit metres: the same numbers, 100 times larger.
    let m = read_bvh(&path, Some("m")).unwrap();
    assert_close(at(&m, "Leg_End", 2), [10.0, 10.0, -10.0], EXACT, "metres");
}

#[test]
fn bvh_errors_name_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("Frames:\t3", "Frames:\t4000000000", "only 3 frame lines"),
        (
            "0 0 0 0 0 0 0 0 0\r\n5",
            "0 0 0 0 0 0 0 0\r\n5",
            "has 11 values",
        ),
        (
            "90 90 0 0 90 90",
            "90 90 0 0 90 ninety",
            "not a finite number",
        ),
        ("MOTION\r\n", "", "unexpected `Frames:`"),
        ("Frame Time:\t0.04", "Frame Time:\t0", "must be positive"),
        (
            "CHANNELS 3 Zrotation",
            "CHANNELS 3 Wrotation",
            "unknown channel",
        ),
        (
            "CHANNELS 3 Zrotation",
            "CHANNELS 99 Zrotation",
            "not 0 to 6",
        ),
        ("OFFSET 0 50 0", "OFFSET 0 50", "not a finite number"),
        ("}\r\nMOTION", "MOTION", "closed"),
        ("Frames:\t3", "Frames:\t-3", "not a positive frame count"),
    ];
    for (from, to, expected) in cases {
        let text = TINY_BVH.replacen(from, to, 1);
        assert_ne!(text, TINY_BVH, "case `{to}` changed nothing");
        let path = write(dir.path(), "bad.bvh", &text);
        let what = format_error(read_bvh(&path, None), &path);
        assert!(what.contains(expected), "`{what}` lacks `{expected}`");
        assert!(what.contains("line "), "`{what}` has no line number");
    }
    // No MOTION section at all.
    let cut = TINY_BVH.find("MOTION").unwrap();
    let path = write(dir.path(), "cut.bvh", &TINY_BVH[..cut]);
    let what = format_error(read_bvh(&path, None), &path);
    assert!(what.contains("MOTION"), "{what}");
}

// ---------------------------------------------------------------------------------------------
// Reader allocations are bounded by the input size.

/// The fixture ASF with `extra` more bones appended (a second `:bonedata` and `:hierarchy`),
/// each a child of the root with three dofs, which the fixture AMC never mentions.
fn asf_with_extra_bones(extra: usize) -> String {
    let mut text = std::fs::read_to_string(fixture(ASF)).unwrap();
    text.push_str("\n:bonedata\n");
    for i in 0..extra {
        text.push_str(&format!(
            "  begin\n    name extra{i}\n    direction 1 0 0\n    length 1\n    axis 0 0 0 XYZ\n    dof rx ry rz\n  end\n"
        ));
    }
    text.push_str(":hierarchy\n  begin\n    root");
    for i in 0..extra {
        text.push_str(&format!(" extra{i}"));
    }
    text.push_str("\n  end\n");
    text
}

#[test]
fn asf_with_10000_extra_bones_is_refused_before_allocating_frames() {
    let dir = tempfile::tempdir().unwrap();
    let asf = write(dir.path(), "many_bones.asf", &asf_with_extra_bones(10_000));
    // 10031 markers × 561 frames: 135 MB of positions and 135 MB of dof values for 1.5 MB of
    // text; the reader refuses, naming the ASF, both counts and the bytes.
    let what = format_error(read_asf_amc(&asf, &fixture(AMC), None), &asf);
    for part in [
        "10031 markers",
        "10030 bones",
        "561 frames",
        "need 269989104 bytes",
        "bytes",
        AMC,
    ] {
        assert!(what.contains(part), "`{what}` lacks `{part}`");
    }
}

#[test]
fn asf_with_a_few_extra_bones_still_loads() {
    let dir = tempfile::tempdir().unwrap();
    let asf = write(dir.path(), "more_bones.asf", &asf_with_extra_bones(100));
    let m = read_asf_amc(&asf, &fixture(AMC), None).unwrap();
    assert_eq!((m.markers(), m.frames), (131, 561));
    // Bones the AMC never mentions keep their rest pose relative to the root.
    let (root, extra) = (at(&m, "root", 100), at(&m, "extra7", 100));
    let d = (0..3)
        .map(|i| (extra[i] - root[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        (d - ASF_UNIT).abs() < 1e-9,
        "extra bone {d} m from the root"
    );
}

#[test]
fn bvh_with_many_joints_and_frames_is_refused_before_allocating() {
    // 5000 joints without channels and 100000 one-value frames: 12 GB of positions from
    // 350 kB of text.
    let mut text = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n");
    for i in 0..5000 {
        text.push_str(&format!("JOINT j{i}\n{{\nOFFSET 0 1 0\n}}\n"));
    }
    text.push_str("}\nMOTION\nFrames: 100000\nFrame Time: 0.01\n");
    text.push_str(&"0\n".repeat(100_000));
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), "wide.bvh", &text);
    let what = format_error(read_bvh(&path, Some("cm")), &path);
    for part in ["5001 markers", "100000 frames", "need 12002400000 bytes"] {
        assert!(what.contains(part), "`{what}` lacks `{part}`");
    }
}

#[test]
fn bvh_end_site_names_are_bounded() {
    // Each End Site is named after its joint: 30000 of them under a joint with a 100 kB name
    // would be 3 GB of names from 1 MB of text.
    let name = "n".repeat(100_000);
    let mut text = format!("HIERARCHY\nROOT {name}\n{{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n");
    text.push_str(&"End Site\n{\nOFFSET 0 1 0\n}\n".repeat(30_000));
    text.push_str("}\nMOTION\nFrames: 1\nFrame Time: 0.01\n0\n");
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), "sites.bvh", &text);
    let what = format_error(read_bvh(&path, Some("cm")), &path);
    assert!(what.contains("End Site names"), "{what}");
    // The same with a short name loads: 30000 End Sites are fine in themselves.
    let text = text.replace(&name, "Hips");
    let path = write(dir.path(), "sites_short.bvh", &text);
    assert_eq!(read_bvh(&path, Some("cm")).unwrap().markers(), 30_001);
}

// ---------------------------------------------------------------------------------------------
// Robustness: cut and corrupted fixtures never panic.

/// A deterministic pseudo-random sequence (64-bit LCG, Knuth's constants), seeded.
fn lcg(seed: u64) -> impl FnMut(usize) -> usize {
    let mut state = seed;
    move |n| {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 33) as usize) % n.max(1)
    }
}

/// Byte strings that exercise the parsers when pasted over a file: numbers that overflow or
/// are not numbers, stray braces and keywords, line breaks, invalid UTF-8.
const GARBAGE: [&[u8]; 10] = [
    b"x",
    b"\n",
    b"\r",
    b"-",
    b"}",
    b"{",
    b" 4000000000 ",
    b"1e999",
    b"\xff\xfe",
    b"\nEnd Site\n",
];

/// Reads many cut and corrupted copies of `original` (written to `path`) with `read`. A panic in
/// `read` fails the test; errors and successes are both fine.
fn mangle_and_read(path: &Path, original: &[u8], seed: u64, read: &dyn Fn() -> bool) {
    let mut rng = lcg(seed);
    let mut ok = 0;
    let mut cuts: Vec<usize> = (0..40).map(|_| rng(original.len())).collect();
    // Short prefixes and cuts right at the end hit the header and the last frame.
    cuts.extend([0, 1, 2, 10, 50, 200, 1000]);
    cuts.extend((1..40).map(|i| original.len() - i));
    for cut in cuts {
        std::fs::write(path, &original[..cut.min(original.len())]).unwrap();
        ok += usize::from(read());
    }
    for i in 0..60 {
        let mut bytes = original.to_vec();
        let at = rng(bytes.len());
        let garbage = GARBAGE[i % GARBAGE.len()];
        let end = (at + garbage.len()).min(bytes.len());
        bytes.splice(at..end, garbage.iter().copied());
        std::fs::write(path, &bytes).unwrap();
        ok += usize::from(read());
    }
    std::fs::write(path, original).unwrap();
    assert!(
        read(),
        "the unmangled file must load ({ok} mangled copies loaded)"
    );
}

#[test]
fn mangled_amc_never_panics() {
    let dir = tempfile::tempdir().unwrap();
    let asf = fixture(ASF);
    let amc = dir.path().join(AMC);
    let original = std::fs::read(fixture(AMC)).unwrap();
    mangle_and_read(&amc, &original, 1, &|| {
        read_asf_amc(&asf, &amc, None).is_ok()
    });
}

#[test]
fn mangled_asf_never_panics() {
    let dir = tempfile::tempdir().unwrap();
    let asf = dir.path().join(ASF);
    let amc = fixture(AMC);
    let original = std::fs::read(fixture(ASF)).unwrap();
    mangle_and_read(&asf, &original, 2, &|| {
        read_asf_amc(&asf, &amc, None).is_ok()
    });
}

#[test]
fn mangled_bvh_never_panics() {
    let dir = tempfile::tempdir().unwrap();
    let bvh = dir.path().join(BVH);
    let original = std::fs::read(fixture(BVH)).unwrap();
    mangle_and_read(&bvh, &original, 3, &|| read_bvh(&bvh, None).is_ok());
}
