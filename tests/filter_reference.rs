//! SPEC.md §5 filters against SciPy reference values.
//!
//! `tests/data/filter_reference.json` is produced by `tests/data/make_filter_reference.py`
//! (scipy.signal.butter / filtfilt(padlen=6) / savgol_filter(mode='interp'); the SciPy and
//! NumPy versions are recorded in the file).

use mocap_retarget::mocap::filter::{
    butter2_lowpass, filtfilt, filtfilt_in_place, savgol_accel, velocity, velocity_into,
};
use serde_json::Value;

const REFERENCE: &str = include_str!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/filter_reference.json"
));

const TOL: f64 = 1e-10;

fn reference() -> Value {
    serde_json::from_str(REFERENCE).expect("filter_reference.json parses")
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn taps(v: &Value) -> [f64; 3] {
    floats(v).try_into().expect("3 coefficients")
}

/// Max |got − want| / max(1, |want|); panics if a length differs or it exceeds `TOL`.
fn assert_close(what: &str, got: &[f64], want: &[f64]) -> f64 {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let mut worst: f64 = 0.0;
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let err = (g - w).abs() / w.abs().max(1.0);
        assert!(
            err <= TOL,
            "{what}[{i}]: got {g}, want {w} (scaled error {err:e})"
        );
        worst = worst.max(err);
    }
    eprintln!("{what}: max scaled error {worst:e}");
    worst
}

#[test]
fn butter_matches_scipy() {
    let r = reference();
    let wn = r["butter"]["wn"].as_f64().unwrap();
    let (b, a) = butter2_lowpass(wn);
    assert_close("butter b", &b, &taps(&r["butter"]["b"]));
    assert_close("butter a", &a, &taps(&r["butter"]["a"]));
}

#[test]
fn filtfilt_matches_scipy() {
    let r = reference();
    let (b, a) = (taps(&r["butter"]["b"]), taps(&r["butter"]["a"]));
    for case in r["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let x = floats(&case["x"]);
        let want = floats(&case["filtfilt"]);
        let got = filtfilt(&b, &a, &x).expect("long enough");
        assert_close(&format!("{name} filtfilt"), &got, &want);
        let mut inplace = x.clone();
        assert!(filtfilt_in_place(&b, &a, &mut inplace));
        assert_eq!(inplace, got);
    }
}

#[test]
fn velocity_matches_scipy() {
    let r = reference();
    let fps = r["fps"].as_f64().unwrap();
    for case in r["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let q = floats(&case["x"]);
        for (smooth, key) in [(true, "velocity_smooth"), (false, "velocity_raw")] {
            let want = floats(&case[key]);
            let got = velocity(&q, fps, smooth).expect("long enough");
            assert_close(&format!("{name} {key}"), &got, &want);
            let mut out = vec![f64::NAN; q.len()];
            assert!(velocity_into(&q, fps, smooth, &mut out));
            assert_eq!(out, got);
        }
    }
}

#[test]
fn savgol_matches_scipy() {
    let r = reference();
    let fps = r["fps"].as_f64().unwrap();
    let mut checked = 0;
    for case in r["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let q = floats(&case["x"]);
        if case["savgol_accel"].is_null() {
            assert!(
                savgol_accel(&q, fps).is_none(),
                "{name}: too short for window 11"
            );
            continue;
        }
        let want = floats(&case["savgol_accel"]);
        let got = savgol_accel(&q, fps).expect("long enough");
        assert_close(&format!("{name} savgol_accel"), &got, &want);
        checked += 1;
    }
    assert!(checked >= 1);
}

#[test]
fn filtfilt_of_constant_is_constant() {
    let (b, a) = butter2_lowpass(0.2);
    for n in [7usize, 8, 40, 1000] {
        for c in [0.0, 1.0, -3.25, 1234.5] {
            let y = filtfilt(&b, &a, &vec![c; n]).unwrap();
            for (i, v) in y.iter().enumerate() {
                assert!(
                    (v - c).abs() <= 1e-12 * c.abs().max(1.0),
                    "n={n} c={c} [{i}] {v}"
                );
            }
        }
    }
}

#[test]
fn velocity_of_ramp_is_constant() {
    let fps = 120.0;
    for n in [8usize, 9, 40, 20_000] {
        for c in [0.5, -0.01, 3.0] {
            let q: Vec<f64> = (0..n).map(|t| c * t as f64).collect();
            for smooth in [false, true] {
                let v = velocity(&q, fps, smooth).unwrap();
                for (i, x) in v.iter().enumerate() {
                    assert!(
                        (x - c * fps).abs() <= 1e-9 * (c * fps).abs().max(1.0),
                        "n={n} c={c} smooth={smooth} [{i}]: {x}"
                    );
                }
            }
        }
    }
}

#[test]
fn short_inputs_are_rejected() {
    let (b, a) = butter2_lowpass(0.2);
    assert!(filtfilt(&b, &a, &[0.0; 6]).is_none());
    assert!(velocity(&[0.0; 7], 120.0, true).is_none());
    assert!(velocity(&[0.0; 7], 120.0, false).is_none());
    assert!(savgol_accel(&[0.0; 10], 120.0).is_none());
}
