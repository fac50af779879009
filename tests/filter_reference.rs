//! SPEC.md §5 filters against SciPy reference values.
//!
//! `tests/data/filter_reference.json` is produced by `tests/data/make_filter_reference.py`
//! (scipy.signal.butter / filtfilt(padlen=6) / savgol_filter(mode='interp'); the SciPy and
//! NumPy versions are recorded in the file).

mod common;

use common::Tolerance;
use mocap_retarget::mocap::filter::{
    butter2_lowpass, filtfilt, filtfilt_in_place, savgol_accel, velocity, velocity_into,
};
use serde_json::Value;

const REFERENCE: &str = include_str!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/filter_reference.json"
));

const TOL: Tolerance = Tolerance {
    rel: 1e-10,
    abs: 1e-10,
};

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

/// Checks `got` against SciPy's `want` (differences within 1e-10, relative where |want| > 1)
/// and reports the largest difference (seen with `--nocapture`).
fn check(got: &[f64], want: &[f64], what: &str) {
    let worst = common::assert_close(got, want, TOL, what);
    eprintln!("{what}: max difference {worst:e}");
}

#[test]
fn butter_matches_scipy() {
    let r = reference();
    let wn = r["butter"]["wn"].as_f64().unwrap();
    let (b, a) = butter2_lowpass(wn);
    check(&b, &taps(&r["butter"]["b"]), "butter b");
    check(&a, &taps(&r["butter"]["a"]), "butter a");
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
        check(&got, &want, &format!("{name} filtfilt"));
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
            check(&got, &want, &format!("{name} {key}"));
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
        check(&got, &want, &format!("{name} savgol_accel"));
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
            let tol = Tolerance {
                rel: 1e-12,
                abs: 1e-12,
            };
            common::assert_close(&y, vec![c; n], tol, &format!("n={n} c={c}"));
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
                let tol = Tolerance {
                    rel: 1e-9,
                    abs: 1e-9,
                };
                let what = format!("n={n} c={c} smooth={smooth}");
                common::assert_close(&v, vec![c * fps; n], tol, &what);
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
