//! Live (§17) over loopback, as CI runs it: replay → live → CSV, fake QTM → live → fake RTDE
//! (with a source that drops its connection and a controller that drops its own), OSC markers
//! → live, and Ctrl-C. Every command a sink receives is judged by the §14 checks, which know
//! nothing of the limiter.

mod common;

use std::net::UdpSocket;
use std::path::Path;
use std::time::{Duration, Instant};

use common::{bin, fails, fixture, s, walk_results, WALK};
use mocap_retarget::export::Samples;
use mocap_retarget::live::qtm;
use mocap_retarget::live::rtde::{FakeRtde, FakeRtdeOptions};
use mocap_retarget::live::Mapping;
use serde_json::Value;

fn report(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// A live CSV's commanded positions (rad) and its step column.
fn csv_commands(path: &Path, dof: usize) -> (Vec<f64>, Vec<String>) {
    let (q, _, steps) = csv_columns(path, dof);
    (q, steps)
}

/// The last command's velocities (rad/s) in a live CSV.
fn last_velocity(path: &Path, dof: usize) -> Vec<f64> {
    let (_, v, _) = csv_columns(path, dof);
    v[v.len() - dof..].to_vec()
}

fn csv_columns(path: &Path, dof: usize) -> (Vec<f64>, Vec<f64>, Vec<String>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let first = head.iter().position(|h| h.ends_with("_rad")).unwrap();
    let vel = head.iter().position(|h| h.ends_with("_rad_s")).unwrap();
    let step = head.iter().position(|h| *h == "step").unwrap();
    let (mut q, mut v, mut steps) = (Vec::new(), Vec::new(), Vec::new());
    let num = |c: &&str| c.parse::<f64>().unwrap();
    for l in lines {
        let cells: Vec<&str> = l.split(',').collect();
        q.extend(cells[first..first + dof].iter().map(num));
        v.extend(cells[vel..vel + dof].iter().map(num));
        steps.push(cells[step].to_string());
    }
    (q, v, steps)
}

fn live(args: &[&str]) -> std::process::Output {
    bin().arg("live").args(args).output().unwrap()
}

#[test]
fn replay_to_csv_sends_every_cycle_within_the_limits() {
    let dir = walk_results("filtered", &["--angle-filter", "0.1"]);
    let mapping = Mapping::load(&dir).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let (csv, rep) = (tmp.path().join("live.csv"), tmp.path().join("live.json"));
    let walk = fixture(WALK);
    let out = live(&[
        "--weights",
        s(&dir),
        "--source",
        &format!("replay:{}@4", s(&walk)),
        "--sink",
        &format!("csv:{}", s(&csv)),
        "--report",
        s(&rep),
        "--duration",
        "3",
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("added latency"), "{text}");
    // The CSV appeared complete under its name, nothing partial beside it.
    let names: Vec<String> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
    let r = report(&rep);
    assert_eq!(r["frames_skipped"], 0);
    assert_eq!(r["ended"], "duration");
    assert!(r["frames_used"].as_u64().unwrap() > 1000, "{r}");
    assert!(r["angle_filter"].as_str().unwrap().starts_with("causal"));
    let (q, steps) = csv_commands(&csv, 6);
    assert_eq!(steps.len() as u64, r["cycles"].as_u64().unwrap());
    assert!(steps.iter().filter(|s| *s == "follow").count() > steps.len() / 2);
    let c = Samples::of_positions(6, 500.0, q.clone()).check(&mapping.robot, 1.0, mapping.floor);
    assert!(c.failing().is_empty(), "{:?}", c.counts);
    // It ended at rest.
    assert!(
        last_velocity(&csv, 6).iter().all(|v| v.abs() < 1e-9),
        "at rest at the end"
    );
}

#[test]
fn fake_qtm_to_fake_rtde_survives_a_source_and_a_controller_dropping_out() {
    let dir = walk_results("filtered", &["--angle-filter", "0.1"]);
    let mapping = Mapping::load(&dir).unwrap();
    let take = mocap_retarget::mocap::load(&fixture(WALK), &Default::default()).unwrap();
    let (qtm_addr, _server) = qtm::spawn(
        "127.0.0.1:0",
        take,
        qtm::FakeQtmOptions {
            speed: 8.0,
            drop_after: Some(900),
        },
    )
    .unwrap();
    let home: Vec<f64> = mapping.robot.joints.iter().map(|j| j.home).collect();
    let rtde = FakeRtde::spawn(
        "127.0.0.1",
        0,
        0,
        FakeRtdeOptions {
            robot: mapping.robot.clone(),
            floor: mapping.floor,
            rate_hz: 500.0,
            start: home,
            drop_after: Some(800),
            stop_program_after: None,
        },
    )
    .unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let rep = tmp.path().join("live.json");
    let out = live(&[
        "--weights",
        s(&dir),
        "--source",
        &format!("qtm:{qtm_addr}"),
        "--sink",
        &format!(
            "rtde:127.0.0.1:{}/{}",
            rtde.addr.port(),
            rtde.script_addr.port()
        ),
        "--report",
        s(&rep),
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = report(&rep);
    assert_eq!(r["ended"], "source ended", "{r}");
    assert_eq!(
        (r["source_losses"].as_u64(), r["source_reconnects"].as_u64()),
        (Some(1), Some(1))
    );
    assert_eq!(
        (r["sink_losses"].as_u64(), r["sink_reconnects"].as_u64()),
        (Some(1), Some(1))
    );
    assert_eq!(r["frames_skipped"], 0);
    // The controller's view: two sessions (before and after its drop), every command within
    // vmax, amax, jmax, the position limits, the floor and self-collision, the second starting
    // from rest where the first left the arm; a servo script for each connection.
    let deadline = Instant::now() + Duration::from_secs(5);
    while rtde.report().sessions.len() < 2 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let fake = rtde.report();
    assert_eq!(fake.sessions.len(), 2, "{fake:?}");
    for (i, session) in fake.sessions.iter().enumerate() {
        assert!(session.within_limits(), "session {i}: {session:?}");
        assert_eq!(
            session.counter_gaps + session.counter_disorder,
            0,
            "{session:?}"
        );
        assert!(
            session.commands > 500,
            "session {i}: {} commands",
            session.commands
        );
    }
    assert_eq!(fake.sessions[0].commands, 800);
    assert_eq!(fake.scripts.len(), 2);
    assert!(
        fake.scripts[0].contains("servoj(q, 0, 0, 0.002000, 0.100, 300)"),
        "{}",
        fake.scripts[0]
    );
}

#[test]
fn a_stopped_servo_program_is_noticed_and_started_again_from_where_the_arm_stopped() {
    // The controller reports runtime_state "stopped" after 600 commands (the script's watchdog
    // or the pendant's stop), the connection still open: live takes the controller as lost,
    // decelerates, connects again (sending the script again) and starts from actual_q at rest.
    let dir = walk_results("plain", &[]);
    let mapping = Mapping::load(&dir).unwrap();
    let home: Vec<f64> = mapping.robot.joints.iter().map(|j| j.home).collect();
    let rtde = FakeRtde::spawn(
        "127.0.0.1",
        0,
        0,
        FakeRtdeOptions {
            robot: mapping.robot.clone(),
            floor: mapping.floor,
            rate_hz: 500.0,
            start: home,
            drop_after: None,
            stop_program_after: Some(600),
        },
    )
    .unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let rep = tmp.path().join("live.json");
    let walk = fixture(WALK);
    let out = live(&[
        "--weights",
        s(&dir),
        "--source",
        &format!("replay:{}@4", s(&walk)),
        "--sink",
        &format!(
            "rtde:127.0.0.1:{}/{}",
            rtde.addr.port(),
            rtde.script_addr.port()
        ),
        "--report",
        s(&rep),
        "--duration",
        "3",
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = report(&rep);
    assert_eq!(
        (r["sink_losses"].as_u64(), r["sink_reconnects"].as_u64()),
        (Some(1), Some(1)),
        "{r}"
    );
    let deadline = Instant::now() + Duration::from_secs(5);
    while rtde.report().sessions.len() < 2 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let fake = rtde.report();
    assert_eq!(fake.sessions.len(), 2, "{fake:?}");
    assert!(
        fake.sessions.iter().all(|s| s.within_limits()),
        "{:?}",
        fake.sessions
    );
    assert_eq!(fake.scripts.len(), 2);
    // The second session began where the first left the arm.
    let end_of_first = fake.sessions[1].start.clone();
    assert!(end_of_first
        .iter()
        .zip(&mapping.robot.joints)
        .any(|(q, j)| (q - j.home).abs() > 1e-6));
}

#[test]
fn osc_markers_drive_the_arm() {
    let dir = walk_results("plain", &[]);
    let take = mocap_retarget::mocap::load(&fixture(WALK), &Default::default()).unwrap();
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let tmp = tempfile::tempdir().unwrap();
    let (csv, rep) = (tmp.path().join("osc.csv"), tmp.path().join("osc.json"));
    let child = bin()
        .args([
            "live",
            "--weights",
            s(&dir),
            "--source",
            &format!("osc:{port}"),
            "--sink",
            &format!("csv:{}", s(&csv)),
            "--report",
            s(&rep),
            "--duration",
            "2",
            "--quiet",
        ])
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
    let start = Instant::now();
    let mut t = 0;
    while start.elapsed() < Duration::from_secs(6) && t < take.frames {
        let frame = mocap_retarget::live::source::Replay::frame_of(&take, t);
        for packet in mocap_retarget::live::osc::marker_frame(&take.labels, &frame, t as i32) {
            let _ = sender.send_to(&packet, ("127.0.0.1", port));
        }
        t += 1;
        std::thread::sleep(Duration::from_micros(8333));
        if rep.is_file() {
            break;
        }
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let r = report(&rep);
    assert!(r["frames_used"].as_u64().unwrap() > 100, "{r}");
    assert!(r["sinks"][0].as_str().unwrap().starts_with("csv:"));
}

#[test]
fn ctrl_c_decelerates_to_rest_then_exits() {
    let dir = walk_results("plain", &[]);
    let tmp = tempfile::tempdir().unwrap();
    let (csv, rep) = (tmp.path().join("c.csv"), tmp.path().join("c.json"));
    let walk = fixture(WALK);
    let child = bin()
        .args([
            "live",
            "--weights",
            s(&dir),
            "--source",
            &format!("replay:{}", s(&walk)),
            "--sink",
            &format!("csv:{}", s(&csv)),
            "--report",
            s(&rep),
            "--quiet",
        ])
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: signalling our own child process.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let r = report(&rep);
    assert_eq!(r["ended"], "stopped (Ctrl-C)");
    let (q, steps) = csv_commands(&csv, 6);
    assert_eq!(steps.last().unwrap(), "hold");
    assert!(
        last_velocity(&csv, 6).iter().all(|v| v.abs() < 1e-9),
        "at rest at the end"
    );
    let robot = Mapping::load(&dir).unwrap().robot;
    let c = Samples::of_positions(6, 500.0, q).check(&robot, 1.0, Some(0.0));
    assert!(c.failing().is_empty(), "{:?}", c.counts);
}

#[test]
fn bad_live_arguments_name_what_is_wrong() {
    let dir = walk_results("plain", &[]);
    let walk = format!("replay:{}", s(&fixture(WALK)));
    // (weights, source, sink, more arguments, what the message must name)
    type Case<'a> = (&'a str, &'a str, &'a str, &'a [&'a str], &'a [&'a str]);
    let cases: [Case; 6] = [
        (
            s(&dir),
            "kinect:1",
            "csv:x.csv",
            &[],
            &["source", "kinect:1"],
        ),
        (s(&dir), "replay:x.c3d@0", "csv:x.csv", &[], &["SPEED"]),
        (
            s(&dir),
            "qtm:127.0.0.1:1",
            "csv:x.csv",
            &[],
            &["qtm:127.0.0.1:1", "cannot connect"],
        ),
        (
            s(&dir),
            &walk,
            "rtde:127.0.0.1:1",
            &[],
            &["rtde:127.0.0.1:1"],
        ),
        (s(&dir), &walk, "csv:/x.csv", &["--gain", "5"], &["--gain"]),
        ("/nonexistent", &walk, "csv:x.csv", &[], &["/nonexistent"]),
    ];
    for (weights, source, sink, more, names) in cases {
        let mut args = vec![
            "live",
            "--weights",
            weights,
            "--source",
            source,
            "--sink",
            sink,
        ];
        args.extend_from_slice(more);
        let err = fails(&args);
        assert!(names.iter().all(|n| err.contains(n)), "{args:?}: {err}");
    }
}
