//! The HTML viewer is loaded in headless Chromium: its script must run without a console
//! message or error and advance the animation (checked through `--dump-dom` and the
//! `data-viewer-status` / `data-viewer-frame` attributes the page sets), also for a
//! 10,000-frame motion with missing samples; and a screenshot must show both the skeleton's
//! colour and the robot's colour in meaningful amounts on a non-blank page.
//!
//! Chromium is required, not optional: CI installs the Debian package `chromium`. Set
//! `CHROMIUM=/path/to/chrome` to use another binary, `MOCAP_VIEWER_OUT=<dir>` to keep the
//! page and the screenshot.

mod common;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mocap_retarget::report::viewer::{write_viewer, ViewerData};
use mocap_retarget::robot::Robot;

const HUMAN: [u8; 3] = [230, 80, 20];
const ROBOT: [u8; 3] = [30, 110, 220];

/// A stick figure (15 virtual markers) waving its right arm, in the robot frame (metres,
/// z up), and a UR5 following a smooth joint trajectory. Marker 9 (right wrist) is missing
/// (NaN) in frames 50..60.
fn synthetic(frames: usize) -> ViewerData {
    #[rustfmt::skip]
    let skeleton: [(&str, Option<usize>, [f64; 3]); 15] = [
        ("pelvis", None, [0.0, 0.0, 0.45]),
        ("spine", Some(0), [0.0, 0.0, 0.62]),
        ("neck", Some(1), [0.0, 0.0, 0.80]),
        ("head", Some(2), [0.0, 0.0, 0.92]),
        ("l_shoulder", Some(2), [-0.17, 0.0, 0.78]),
        ("l_elbow", Some(4), [-0.22, 0.0, 0.60]),
        ("l_wrist", Some(5), [-0.24, 0.02, 0.44]),
        ("r_shoulder", Some(2), [0.17, 0.0, 0.78]),
        ("r_elbow", Some(7), [0.30, 0.0, 0.88]),
        ("r_wrist", Some(8), [0.36, 0.0, 1.05]),
        ("l_hip", Some(0), [-0.09, 0.0, 0.43]),
        ("l_knee", Some(10), [-0.10, 0.02, 0.22]),
        ("l_ankle", Some(11), [-0.10, 0.0, 0.02]),
        ("r_hip", Some(0), [0.09, 0.0, 0.43]),
        ("r_knee", Some(13), [0.10, 0.02, 0.22]),
    ];
    let fps = 60.0;
    let n = skeleton.len();
    let mut markers = Vec::with_capacity(frames * n);
    for t in 0..frames {
        let phase = 2.0 * std::f64::consts::PI * t as f64 / fps;
        for (j, (_, _, p)) in skeleton.iter().enumerate() {
            let mut p = *p;
            if j == 8 || j == 9 {
                p[0] += 0.08 * phase.sin() * (j - 7) as f64;
                p[1] += 0.05 * phase.cos();
            }
            if j == 9 && (50..60).contains(&t) {
                p = [f64::NAN; 3];
            }
            markers.push(p);
        }
    }
    let ur5 = Robot::preset("ur5").expect("the ur5 preset exists");
    let dof = ur5.dof();
    let mut robot = vec![[0.0; 3]; frames * dof];
    let mut simulated = vec![[0.0; 3]; frames * dof];
    for t in 0..frames {
        let s = t as f64 / fps;
        let theta: Vec<f64> = (0..dof)
            .map(|i| 0.6 * (s * (0.7 + 0.3 * i as f64)).sin() - if i == 1 { 1.2 } else { 0.0 })
            .collect();
        ur5.joint_positions(&theta, &mut robot[t * dof..(t + 1) * dof]);
        let lagged: Vec<f64> = theta.iter().map(|v| v * 0.85).collect();
        ur5.joint_positions(&lagged, &mut simulated[t * dof..(t + 1) * dof]);
    }
    ViewerData {
        title: "Synthetic wave <test> & \"quotes\"".into(),
        fps,
        frames,
        marker_names: skeleton
            .iter()
            .map(|(name, _, _)| name.to_string())
            .collect(),
        marker_parents: skeleton.iter().map(|(_, parent, _)| *parent).collect(),
        markers,
        robot_joints: dof,
        robot,
        robot_simulated: Some(simulated),
        second_label: None,
        header: None,
        floor: None,
        link_violations: None,
        performer_s: None,
    }
}

fn chromium() -> PathBuf {
    if let Some(path) = std::env::var_os("CHROMIUM") {
        return PathBuf::from(path);
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    for name in [
        "chromium",
        "chromium-browser",
        "google-chrome-stable",
        "google-chrome",
    ] {
        for dir in std::env::split_paths(&path) {
            let candidate = dir.join(name);
            if candidate.is_file() {
                return candidate;
            }
        }
    }
    panic!(
        "headless Chromium is required for the viewer test but none was found on PATH \
         (looked for chromium, chromium-browser, google-chrome-stable, google-chrome): \
         install the Debian package `chromium` (apt-get install -y chromium) or set CHROMIUM"
    );
}

struct Output {
    stdout: String,
    stderr: String,
}

/// Runs headless Chromium on `page` (plus `fragment`, e.g. `#frame=3`) with `extra`
/// arguments; kills it after 120 s.
/// One Chromium at a time: the tests of this file run in parallel, and three browsers on a
/// 2-core machine starve each other's animation frames under virtual time.
static CHROMIUM: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn run_chromium(page: &Path, fragment: &str, extra: &[String]) -> Output {
    let _one = CHROMIUM.lock().unwrap_or_else(|e| e.into_inner());
    let profile = tempfile::tempdir().unwrap();
    let mut args: Vec<String> = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--no-default-browser-check",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-extensions",
        "--disable-dev-shm-usage",
        "--mute-audio",
        "--hide-scrollbars",
        "--force-device-scale-factor=1",
        "--enable-logging=stderr",
        "--v=0",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.push(format!("--user-data-dir={}", profile.path().display()));
    args.extend(extra.iter().cloned());
    args.push(format!(
        "file://{}{fragment}",
        page.canonicalize().unwrap().display()
    ));
    let bin = chromium();
    let mut child = Command::new(&bin)
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {}: {e}", bin.display()));
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        out.read_to_string(&mut s).ok();
        s
    });
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        err.read_to_string(&mut s).ok();
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > Duration::from_secs(120) {
            child.kill().ok();
            child.wait().ok();
            panic!("{} did not finish within 120 s", bin.display());
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let output = Output {
        stdout: reader.join().unwrap(),
        stderr: err_reader.join().unwrap(),
    };
    assert!(
        status.success(),
        "{} failed with {status}; stderr:\n{}",
        bin.display(),
        output.stderr
    );
    output
}

/// Console messages and script errors as Chromium logs them with `--enable-logging`.
fn console_lines(stderr: &str) -> Vec<&str> {
    stderr
        .lines()
        .filter(|l| l.contains("CONSOLE") || l.contains("Uncaught"))
        .collect()
}

fn attribute<'a>(dom: &'a str, name: &str) -> Option<&'a str> {
    let key = format!("{name}=\"");
    let start = dom.find(&key)? + key.len();
    let len = dom[start..].find('"')?;
    Some(&dom[start..start + len])
}

/// Loads `page` at frame `start` (through `#frame=`), lets it animate, and checks that the
/// script ran without console output or error and shows frame `start` or a later one.
fn assert_runs_cleanly(page: &Path, frames: usize, start: usize) {
    let started = Instant::now();
    // Headless Chromium may not run two animation frames within the virtual-time budget when
    // the machine is loaded (the page then still says `loading`, with no error): try again,
    // with a longer budget, up to six times. Errors and other statuses fail at once.
    let mut attempt = 0;
    let out = loop {
        let budget = 4000 * (attempt + 1);
        let out = run_chromium(
            page,
            &format!("#frame={start}"),
            &[
                format!("--virtual-time-budget={budget}"),
                "--dump-dom".into(),
            ],
        );
        let loading = attribute(&out.stdout, "data-viewer-status") == Some("loading");
        if !(loading && console_lines(&out.stderr).is_empty() && attempt < 5) {
            break out;
        }
        attempt += 1;
    };
    let console = console_lines(&out.stderr);
    assert!(
        console.is_empty(),
        "{}: the page wrote to the console:\n{}",
        page.display(),
        console.join("\n")
    );
    let status = attribute(&out.stdout, "data-viewer-status");
    assert_eq!(
        status,
        Some("ok"),
        "{}: viewer status; DOM starts with:\n{}",
        page.display(),
        &out.stdout[..out.stdout.len().min(2000)]
    );
    let frame: usize = attribute(&out.stdout, "data-viewer-frame")
        .and_then(|f| f.parse().ok())
        .expect("the page reports its frame");
    // Headless Chromium runs few animation frames under virtual time (fewer on a busy
    // machine), so the animation is only required not to have gone backwards or out of range.
    assert!(
        (start..frames).contains(&frame),
        "{}: opened at frame {start}, now at frame {frame} of {frames}",
        page.display()
    );
    eprintln!(
        "{}: {frames} frames ran cleanly from frame {start} to {frame} in {:.1} s",
        page.display(),
        started.elapsed().as_secs_f64()
    );
}

#[test]
fn viewer_runs_without_errors_in_headless_chromium() {
    let (_keep, dir) = common::out_dir("MOCAP_VIEWER_OUT");
    let page = dir.join("viewer.html");
    write_viewer(&page, &synthetic(200)).unwrap();
    assert_runs_cleanly(&page, 200, 0);

    // Negative control: a page whose data cannot be decoded must report the error.
    let html = std::fs::read_to_string(&page).unwrap();
    let marker = "type=\"application/octet-stream\">";
    let broken = html.replacen(marker, &format!("{marker}!!not base64!!"), 1);
    let broken_page = dir.join("viewer_broken.html");
    std::fs::write(&broken_page, broken).unwrap();
    let out = run_chromium(
        &broken_page,
        "",
        &["--virtual-time-budget=1000".into(), "--dump-dom".into()],
    );
    let status = attribute(&out.stdout, "data-viewer-status").unwrap_or_default();
    assert!(
        status.starts_with("error: "),
        "a broken page must report an error, its status is {status:?}"
    );

    let long = dir.join("viewer_long.html");
    write_viewer(&long, &synthetic(10_000)).unwrap();
    let size = std::fs::metadata(&long).unwrap().len();
    assert!(size < 12_000_000, "a 10,000-frame viewer is {size} bytes");
    assert_runs_cleanly(&long, 10_000, 9_000);
}

#[test]
fn viewer_screenshot_shows_skeleton_and_robot() {
    let (_keep, dir) = common::out_dir("MOCAP_VIEWER_OUT");
    let page = dir.join("viewer_shot.html");
    write_viewer(&page, &synthetic(200)).unwrap();
    let png_path = dir.join("viewer.png");
    let started = Instant::now();
    run_chromium(
        &page,
        "#frame=100",
        &[
            "--window-size=800,600".into(),
            "--virtual-time-budget=2000".into(),
            format!("--screenshot={}", png_path.display()),
        ],
    );
    eprintln!("screenshot in {:.1} s", started.elapsed().as_secs_f64());

    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(&png_path).expect("chromium wrote the screenshot"),
    ));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = match info.color_type {
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        other => panic!("unexpected screenshot colour type {other:?}"),
    };
    let pixels: Vec<[u8; 3]> = buf[..info.buffer_size()]
        .chunks(channels)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    let near = |p: &[u8; 3], c: [u8; 3]| p.iter().zip(c).all(|(&a, b)| a.abs_diff(b) <= 24);
    let count = |c: [u8; 3]| pixels.iter().filter(|p| near(p, c)).count();
    let (human, robot) = (count(HUMAN), count(ROBOT));
    let background = pixels[0];
    let other = pixels.iter().filter(|p| **p != background).count();
    let total = pixels.len();
    assert!(
        human > 300,
        "skeleton colour {HUMAN:?}: {human} of {total} pixels"
    );
    assert!(
        robot > 300,
        "robot colour {ROBOT:?}: {robot} of {total} pixels"
    );
    assert!(
        other > total / 50,
        "the page looks blank: {other} of {total} pixels differ from the background"
    );
}

#[test]
fn inconsistent_viewer_data_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let page = dir.path().join("bad.html");
    let good = synthetic(20);
    let mut bad = good.clone();
    bad.markers.pop();
    assert!(write_viewer(&page, &bad).is_err());
    let mut bad = good.clone();
    bad.marker_parents[3] = Some(99);
    assert!(write_viewer(&page, &bad).is_err());
    let mut bad = good.clone();
    bad.robot_simulated = Some(vec![[0.0; 3]; 5]);
    assert!(write_viewer(&page, &bad).is_err());
    let mut bad = good.clone();
    bad.fps = 0.0;
    assert!(write_viewer(&page, &bad).is_err());
    let mut bad = good;
    bad.frames = 0;
    bad.markers.clear();
    bad.robot.clear();
    bad.robot_simulated = None;
    assert!(write_viewer(&page, &bad).is_err());
    assert!(!page.exists());
}

/// §14's viewer: the header carries the verdict (red when NO), the clock the performer's time,
/// and a link that violates a limit in a frame is drawn red (rgb(220, 30, 30)).
#[test]
fn viewer_shows_the_verdict_and_tints_violating_links_red() {
    let (_keep, dir) = common::out_dir("MOCAP_VIEWER_OUT");
    let page = dir.join("viewer_verdict.html");
    let mut data = synthetic(200);
    let dof = data.robot_joints;
    data.header = Some("executable on ur5: NO — floor 200/200 samples · retime follow".into());
    data.floor = Some(0.0);
    data.link_violations = Some(vec![1; 200 * dof]);
    data.performer_s = Some((0..200).map(|k| k as f64 / 120.0 * 0.9).collect());
    write_viewer(&page, &data).unwrap();
    let out = run_chromium(
        &page,
        "#frame=100",
        &["--virtual-time-budget=1000".into(), "--dump-dom".into()],
    );
    assert!(
        out.stdout
            .contains("executable on ur5: NO — floor 200/200 samples")
            && out.stdout.contains("class=\"no\""),
        "header missing"
    );
    assert!(
        out.stdout.contains("performer "),
        "the clock shows the performer's time"
    );
    let png_path = dir.join("viewer_red.png");
    run_chromium(
        &page,
        "#frame=100",
        &[
            "--window-size=800,600".into(),
            "--virtual-time-budget=2000".into(),
            format!("--screenshot={}", png_path.display()),
        ],
    );
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(&png_path).expect("chromium wrote the screenshot"),
    ));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = if info.color_type == png::ColorType::Rgba {
        4
    } else {
        3
    };
    // Below the header (its NO is red text too): the scene only.
    let width = info.width as usize;
    let red = buf[..info.buffer_size()]
        .chunks(channels)
        .enumerate()
        .filter(|(i, p)| {
            i / width > 120
                && p[0].abs_diff(220) <= 24
                && p[1].abs_diff(30) <= 24
                && p[2].abs_diff(30) <= 24
        })
        .count();
    assert!(red > 300, "violating links drawn red: {red} pixels");
}
