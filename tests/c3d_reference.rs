//! The C3D reader against the independently produced `*.c3d.ref.json` values (py-c3d 0.6.0,
//! cross-checked with ezc3d): rate, frame count, first frame, labels, every point of the
//! listed frames, residuals, and per-label invalid counts over the whole file.

mod common;

use std::path::Path;

use common::{fixture, C3D_FIXTURES};
use mocap_retarget::mocap::c3d::{parse_c3d, Processor};
use serde_json::Value;

fn reference(name: &str) -> Value {
    let text = std::fs::read_to_string(fixture(&format!("{name}.ref.json"))).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn every_fixture_matches_its_reference() {
    for name in C3D_FIXTURES {
        let path = fixture(name);
        let bytes = std::fs::read(&path).unwrap();
        let file = parse_c3d(&path, &bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        let r = reference(name);
        assert_eq!(file.rate, r["point_rate"].as_f64().unwrap(), "{name} rate");
        assert_eq!(
            file.frames as u64,
            r["frames_read"].as_u64().unwrap(),
            "{name} frames"
        );
        assert_eq!(
            file.first_frame,
            r["first_frame"].as_i64().unwrap(),
            "{name} first"
        );
        let labels: Vec<String> = r["labels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|l| l.as_str().unwrap().trim().to_string())
            .collect();
        assert_eq!(file.labels, labels, "{name} labels");
        assert_eq!(
            file.processor.name().to_ascii_uppercase(),
            r["raw"]["processor_name"].as_str().unwrap(),
            "{name} processor"
        );
        assert_eq!(
            file.analog.channels as u64,
            r["analog_channels"].as_u64().unwrap()
        );
        let k = file.labels.len();
        for fr in r["frames"].as_array().unwrap() {
            let t = fr["index"].as_u64().unwrap() as usize;
            for (j, p) in fr["points"].as_array().unwrap().iter().enumerate() {
                let want: Vec<f64> = p
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap())
                    .collect();
                let got = file.points[t * k + j];
                for c in 0..4 {
                    let (g, w) = (got[c] as f64, want[c]);
                    let tol = 1e-6 * w.abs().max(1.0);
                    assert!(
                        (g - w).abs() <= tol,
                        "{name} frame {t} point {j} ({}) component {c}: got {g}, want {w}",
                        file.labels[j]
                    );
                }
            }
        }
        // Invalid samples over the whole file, per label.
        let mut total = 0;
        for (j, label) in file.labels.iter().enumerate() {
            let n = (0..file.frames)
                .filter(|&t| file.points[t * k + j][3] < 0.0)
                .count();
            total += n;
            let want = r["invalid_points_per_label"][label.as_str()]
                .as_u64()
                .unwrap_or(0);
            assert_eq!(n as u64, want, "{name} invalid count of {label}");
        }
        assert_eq!(
            total as u64,
            r["invalid_points_total"].as_u64().unwrap(),
            "{name}"
        );
    }
}

#[test]
fn three_encodings_of_sample01_are_identical() {
    let read = |n: &str| {
        let p = fixture(n);
        parse_c3d(&p, &std::fs::read(&p).unwrap()).unwrap()
    };
    let pi = read("Eb015pi.c3d");
    let vr = read("Eb015vr.c3d");
    let sr = read("Eb015sr.c3d");
    assert_eq!(pi.processor, Processor::Intel);
    assert_eq!(vr.processor, Processor::Dec);
    assert_eq!(sr.processor, Processor::Mips);
    assert!(pi.scale > 0.0 && vr.scale < 0.0 && sr.scale < 0.0);
    assert_eq!(pi.points, vr.points);
    assert_eq!(pi.points, sr.points);
}

#[test]
fn motion_is_metres_z_up_with_nan_for_occluded() {
    let m = mocap_retarget::mocap::c3d::read_c3d(&fixture("Vicon.c3d"), None).unwrap();
    assert_eq!(m.frames, 580);
    assert_eq!(m.fps, 100.0);
    let missing: usize = (0..m.markers()).map(|k| m.missing(k)).sum();
    assert_eq!(missing, 305);
    let hdm =
        mocap_retarget::mocap::c3d::read_c3d(&fixture("HDM_mm_01-02_03_120.c3d"), None).unwrap();
    let head = hdm.find_label("LFHD").unwrap();
    let z = hdm.trajectory(head)[0][2];
    assert!((1.4..2.0).contains(&z), "head height {z} m");
    assert_eq!(hdm.labels[head], "meinard:LFHD");
    assert!(hdm.find_label("lfhd").is_some());
}

#[test]
fn writer_output_reads_back() {
    let src = mocap_retarget::mocap::c3d::read_c3d(&fixture("Vicon.c3d"), None).unwrap();
    let bytes = mocap_retarget::mocap::c3d::write_c3d(&src);
    let back = parse_c3d(Path::new("roundtrip.c3d"), &bytes).unwrap();
    let back = back.into_motion(Path::new("roundtrip.c3d"), None).unwrap();
    assert_eq!(back.labels, src.labels);
    assert_eq!(back.frames, src.frames);
    for (a, b) in back.positions.iter().zip(&src.positions) {
        for c in 0..3 {
            assert!(
                (a[c].is_nan() && b[c].is_nan()) || (a[c] - b[c]).abs() < 1e-6,
                "{a:?} vs {b:?}"
            );
        }
    }
}

#[test]
fn more_than_255_points_use_labels2() {
    let motion = mocap_retarget::mocap::synth::synthesize(12, 300, 100.0, 1);
    let bytes = mocap_retarget::mocap::c3d::write_c3d(&motion);
    assert!(bytes.windows(7).any(|w| w == b"LABELS2"));
    let back = parse_c3d(Path::new("many.c3d"), &bytes).unwrap();
    assert_eq!(back.labels.len(), 300);
    assert_eq!(back.labels, motion.labels);
    assert_eq!(back.frames, 12);
}

#[test]
fn y_screen_selects_the_up_axis_and_up_overrides_it() {
    use mocap_retarget::mocap::UpAxis;
    let motion = mocap_retarget::mocap::synth::synthesize(10, 5, 100.0, 1);
    let mut bytes = mocap_retarget::mocap::c3d::write_c3d(&motion);
    // The writer says Y_SCREEN = +Z; make it +Y: the reader must rotate (x, y, z) → (x, −z, y).
    let at = bytes.windows(8).position(|w| w == b"Y_SCREEN").unwrap();
    let data = at + 8 + 2 + 1 + 1 + 2; // name, offset, type, ndims, dims
    assert_eq!(&bytes[data..data + 2], b"+Z");
    bytes[data + 1] = b'Y';
    let path = Path::new("yup.c3d");
    let y = parse_c3d(path, &bytes)
        .unwrap()
        .into_motion(path, None)
        .unwrap();
    assert_eq!(y.file_up, UpAxis::Y);
    let z = parse_c3d(path, &bytes)
        .unwrap()
        .into_motion(path, Some(UpAxis::Z))
        .unwrap();
    for (a, b) in y.positions.iter().zip(&z.positions) {
        assert!(
            (a[0] - b[0]).abs() < 1e-12
                && (a[1] + b[2]).abs() < 1e-12
                && (a[2] - b[1]).abs() < 1e-12
        );
    }
}
