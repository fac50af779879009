//! A synthetic but plausible articulated human (HDM05 41-marker labels) moving smoothly:
//! walking in place with arm swing, elbow and knee flexion, trunk yaw and slow travel.
//! Any length and marker count, so benchmarks can scale frames and markers independently.

use std::f64::consts::TAU;
use std::path::PathBuf;

use crate::mocap::motion::{Format, Motion, UpAxis};

/// HDM05 rest pose (frame 0 of HDM_mm_01-02_03_120.c3d, mm, z-up), label by label.
const REST: [(&str, [f64; 3]); 41] = [
    ("LFHD", [143., 31., 1711.]),
    ("RFHD", [-16., 46., 1709.]),
    ("LBHD", [133., 166., 1637.]),
    ("RBHD", [31., 184., 1629.]),
    ("C7", [78., 163., 1539.]),
    ("T10", [76., 211., 1358.]),
    ("CLAV", [63., 22., 1473.]),
    ("STRN", [59., -38., 1338.]),
    ("RBAC", [152., 206., 1408.]),
    ("LSHO", [233., 113., 1539.]),
    ("LUPA", [322., 111., 1515.]),
    ("LELB", [514., 110., 1477.]),
    ("LFRM", [604., 93., 1470.]),
    ("LWRA", [753., 28., 1441.]),
    ("LWRB", [761., 161., 1427.]),
    ("LFIN", [874., 79., 1440.]),
    ("RSHO", [-91., 125., 1531.]),
    ("RUPA", [-269., 166., 1466.]),
    ("RELB", [-360., 197., 1438.]),
    ("RFRM", [-493., 233., 1410.]),
    ("RWRA", [-633., 183., 1412.]),
    ("RWRB", [-588., 304., 1380.]),
    ("RFIN", [-736., 270., 1367.]),
    ("LFWT", [206., 31., 1016.]),
    ("RFWT", [-91., 32., 1019.]),
    ("LBWT", [145., 199., 948.]),
    ("RBWT", [-40., 202., 955.]),
    ("LTHI", [254., 76., 827.]),
    ("LKNE", [257., 90., 504.]),
    ("LSHN", [278., 140., 326.]),
    ("LANK", [260., 134., 121.]),
    ("LHEE", [203., 206., 36.]),
    ("LTOE", [245., -47., 30.]),
    ("LMT5", [313., -24., 28.]),
    ("RTHI", [-146., 71., 840.]),
    ("RKNE", [-166., 118., 505.]),
    ("RSHN", [-183., 129., 215.]),
    ("RANK", [-176., 142., 124.]),
    ("RHEE", [-124., 206., 35.]),
    ("RTOE", [-145., -46., 34.]),
    ("RMT5", [-210., -31., 33.]),
];

/// Body part a marker moves with: (limb chain, side).
fn part(label: &str) -> (u8, f64) {
    let side = if label.starts_with('L') { 1.0 } else { -1.0 };
    let upper_arm = ["SHO", "UPA", "ELB"];
    let forearm = ["FRM", "WRA", "WRB", "FIN"];
    let thigh = ["THI", "KNE"];
    let shank = ["SHN", "ANK", "HEE", "TOE", "MT5"];
    let tail = &label[1..];
    if upper_arm.contains(&tail) && tail != "SHO" {
        (1, side)
    } else if forearm.contains(&tail) {
        (2, side)
    } else if thigh.contains(&tail) {
        (3, side)
    } else if shank.contains(&tail) {
        (4, side)
    } else {
        (0, side)
    }
}

fn rot(axis: [f64; 3], angle: f64, v: [f64; 3]) -> [f64; 3] {
    let (s, c) = angle.sin_cos();
    let [x, y, z] = axis;
    let dot = x * v[0] + y * v[1] + z * v[2];
    let cross = [
        y * v[2] - z * v[1],
        z * v[0] - x * v[2],
        x * v[1] - y * v[0],
    ];
    [
        v[0] * c + cross[0] * s + x * dot * (1.0 - c),
        v[1] * c + cross[1] * s + y * dot * (1.0 - c),
        v[2] * c + cross[2] * s + z * dot * (1.0 - c),
    ]
}

fn about(pivot: [f64; 3], axis: [f64; 3], angle: f64, p: [f64; 3]) -> [f64; 3] {
    let r = rot(
        axis,
        angle,
        [p[0] - pivot[0], p[1] - pivot[1], p[2] - pivot[2]],
    );
    [r[0] + pivot[0], r[1] + pivot[1], r[2] + pivot[2]]
}

fn rest(label: &str) -> [f64; 3] {
    let p = REST
        .iter()
        .find(|(l, _)| *l == label)
        .expect("known label")
        .1;
    [p[0] / 1000.0, p[1] / 1000.0, p[2] / 1000.0]
}

/// Generates `frames` frames of `markers` markers at `fps`. Markers beyond the 41 HDM05
/// labels repeat them with a suffix (`LFHD_2`, …) and a small offset. The seed varies the
/// phases and amplitudes.
pub fn synthesize(frames: usize, markers: usize, fps: f64, seed: u64) -> Motion {
    let mut labels = Vec::with_capacity(markers);
    for k in 0..markers {
        let (l, _) = REST[k % REST.len()];
        labels.push(if k < REST.len() {
            l.to_string()
        } else {
            format!("{l}_{}", k / REST.len() + 1)
        });
    }
    let jitter = |i: u64| {
        let x = seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(i.wrapping_mul(0xBF58_476D_1CE4_E5B9));
        ((x >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let gait = 0.9 + 0.2 * jitter(1);
    let phase = TAU * jitter(2);
    let mut positions = vec![[0.0; 3]; markers * frames];
    let pelvis = {
        let (a, b) = (rest("LFWT"), rest("RBWT"));
        [
            (a[0] + b[0]) / 2.0,
            (a[1] + b[1]) / 2.0,
            (a[2] + b[2]) / 2.0,
        ]
    };
    let x_axis = [1.0, 0.0, 0.0];
    let y_axis = [0.0, 1.0, 0.0];
    let z_axis = [0.0, 0.0, 1.0];
    for t in 0..frames {
        let s = t as f64 / fps;
        let w = TAU * gait * s + phase;
        let yaw = 0.25 * (TAU * 0.07 * s).sin();
        let travel = [
            0.4 * (TAU * 0.03 * s).sin(),
            -0.6 * (TAU * 0.05 * s).sin(),
            0.02 * (2.0 * w).sin(),
        ];
        for (k, label) in labels.iter().enumerate() {
            let base = &label[..label.find('_').unwrap_or(label.len())];
            let mut p = rest(base);
            if k >= REST.len() {
                let o = 0.01 * (k / REST.len()) as f64;
                p = [p[0] + o, p[1] + o, p[2]];
            }
            let (chain, side) = part(base);
            let swing = side * w.sin();
            match chain {
                1 | 2 => {
                    let shoulder = rest(&format!("{}SHO", &base[..1]));
                    let elbow = rest(&format!("{}ELB", &base[..1]));
                    if chain == 2 {
                        let flex = 0.4 + 0.35 * (w + 0.5).sin().abs();
                        p = about(elbow, z_axis, side * flex, p);
                    }
                    let abduct = 0.9 + 0.3 * (TAU * 0.2 * s + side).sin();
                    p = about(shoulder, y_axis, -side * abduct, p);
                    p = about(shoulder, x_axis, 0.5 * swing, p);
                }
                3 | 4 => {
                    let hip = rest(&format!("{}FWT", &base[..1]));
                    let knee = rest(&format!("{}KNE", &base[..1]));
                    if chain == 4 {
                        let flex = 0.6 * (0.5 - 0.5 * (w + side).cos());
                        p = about(knee, x_axis, flex, p);
                    }
                    p = about(hip, x_axis, -0.35 * swing, p);
                }
                _ => {
                    if !base.ends_with("WT") {
                        p = about(pelvis, x_axis, 0.05 * (2.0 * w).sin(), p);
                    }
                }
            }
            p = about(pelvis, z_axis, yaw, p);
            positions[k * frames + t] = [p[0] + travel[0], p[1] + travel[1], p[2] + travel[2]];
        }
    }
    Motion {
        source: PathBuf::from(format!("synthetic-{frames}x{markers}")),
        format: Format::C3d,
        fps,
        first_frame: 1,
        file_units: "m".into(),
        file_up: UpAxis::Z,
        labels,
        skeleton: None,
        frames,
        positions,
        analog: None,
        warnings: Vec::new(),
    }
}
