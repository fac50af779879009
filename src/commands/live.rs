//! `live`, `fake-qtm`, `fake-rtde` and `bench --live` (§17).

use super::*;

use mocap_retarget::live::{self, qtm, rtde, LiveOptions, Mapping, SinkSpec, SourceSpec};

/// The mapping of `--weights`, its robot replaced by `--robot` when given.
fn live_mapping(weights: &Path, robot: Option<&str>) -> Result<Mapping> {
    let mut mapping = Mapping::load(weights)?;
    if let Some(r) = robot {
        let other = Robot::load(r)?;
        if other.dof() != mapping.robot.dof() {
            bail!(
                "--robot {r} has {} joints; the W of {} drives {}",
                other.dof(),
                weights.display(),
                mapping.robot.dof()
            );
        }
        mapping.robot = other;
    }
    Ok(mapping)
}

pub(crate) fn live_cmd(a: &LiveArgs) -> Result<()> {
    let mapping = live_mapping(&a.weights, a.robot.as_deref())?;
    let opts = LiveOptions {
        source: SourceSpec::parse(&a.source)?,
        sinks: a
            .sink
            .iter()
            .map(|s| SinkSpec::parse(s))
            .collect::<mocap_retarget::Result<_>>()?,
        rate_hz: a.rate,
        margin: a.margin,
        lookahead: a.lookahead,
        gain: a.gain,
        progress: !a.quiet,
        duration_s: a.duration,
    };
    if !(0.03..=0.2).contains(&a.lookahead) {
        bail!(
            "--lookahead {}: UR's servoj takes 0.03 … 0.2 s",
            a.lookahead
        );
    }
    if !(100.0..=2000.0).contains(&a.gain) {
        bail!("--gain {}: UR's servoj takes 100 … 2000", a.gain);
    }
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration {d}: must be a positive number of seconds");
        }
    }
    live::run::catch_ctrl_c();
    let report = live::run(&mapping, &opts)?;
    if let Some(path) = &a.report {
        mocap_retarget::io::write_json(path, &report)?;
    }
    println!("{}", report.text());
    Ok(())
}

pub(crate) fn fake_qtm(a: &FakeQtmArgs) -> Result<()> {
    let motion = mocap::load(&a.motion, &Default::default())?;
    if !(a.speed.is_finite() && a.speed > 0.0 && a.speed <= 100.0) {
        bail!("--speed {}: must be in (0, 100]", a.speed);
    }
    let listener = std::net::TcpListener::bind((a.host.as_str(), a.port))
        .with_context(|| format!("fake-qtm: cannot listen on {}:{}", a.host, a.port))?;
    eprintln!(
        "fake-qtm: streaming {} ({} labels, {} frames at {} Hz) on {}",
        a.motion.display(),
        motion.labels.len(),
        motion.frames,
        motion.fps * a.speed,
        listener.local_addr()?
    );
    qtm::serve(
        listener,
        motion,
        qtm::FakeQtmOptions {
            speed: a.speed,
            drop_after: a.drop_after,
        },
    )?;
    Ok(())
}

pub(crate) fn fake_rtde(a: &FakeRtdeArgs) -> Result<()> {
    let path = Path::new(&a.robot);
    let (robot, floor) = if path.is_dir() {
        let m = Mapping::load(path)?;
        (m.robot, m.floor)
    } else {
        (Robot::load(&a.robot)?, None)
    };
    if robot.dof() != 6 {
        bail!(
            "fake-rtde plays a six-joint UR controller; {} has {} joints",
            robot.name,
            robot.dof()
        );
    }
    let start = robot.joints.iter().map(|j| j.home).collect();
    let fake = rtde::FakeRtde::spawn(
        &a.host,
        a.port,
        a.script_port,
        rtde::FakeRtdeOptions {
            robot,
            floor,
            rate_hz: a.rate,
            start,
            drop_after: a.drop_after,
            stop_program_after: a.stop_program_after,
        },
    )?;
    eprintln!(
        "fake-rtde: RTDE on {}, scripts on {}",
        fake.addr, fake.script_addr
    );
    while fake.report().sessions.len() < a.sessions {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let report = fake.report();
    if let Some(p) = &a.report {
        mocap_retarget::io::write_json(p, &report)?;
    }
    let bad: Vec<usize> = (0..report.sessions.len())
        .filter(|&i| !report.sessions[i].within_limits())
        .collect();
    for (i, s) in report.sessions.iter().enumerate() {
        println!(
            "session {i}: {} commands, {} counter gaps, within limits: {} (vel {:.3}, acc {:.3}, jerk {:.3} of the limits; {:?})",
            s.commands,
            s.counter_gaps,
            s.within_limits(),
            s.max_vel_ratio,
            s.max_acc_ratio.unwrap_or(f64::NAN),
            s.max_jerk_ratio.unwrap_or(f64::NAN),
            s.counts
        );
    }
    if !bad.is_empty() {
        bail!("fake-rtde: sessions {bad:?} received commands outside the robot's limits");
    }
    Ok(())
}

/// `bench --live DIR`: the per-cycle cost of mapping + limiter on the take of DIR (or
/// --motion), then `seconds` in real time through the test doubles over loopback.
pub(crate) fn bench_live(
    dir: &Path,
    motion: Option<&Path>,
    rate: f64,
    reps: usize,
    seconds: f64,
) -> Result<()> {
    let mapping = Mapping::load(dir)?;
    let take = match motion {
        Some(p) => p.to_path_buf(),
        None => {
            use mocap_retarget::results::ResultFile;
            PathBuf::from(mocap_retarget::results::RunConfig::read(dir)?.motion)
        }
    };
    let motion = mocap::load(&take, &Default::default())?;
    let b = live::bench::bench(&mapping, &motion, rate, reps)?;
    print!("{}", b.text());
    if !(seconds.is_finite() && seconds >= 0.0) {
        bail!("--live-seconds {seconds}: must be a number of seconds ≥ 0");
    }
    if seconds > 0.0 {
        let (r, fake) = live::bench::loopback(&mapping, &motion, rate, Some(seconds))?;
        let ok = fake.sessions.iter().all(|s| s.within_limits());
        println!(
            "loopback, {:.1} s in real time (fake-qtm at the take's {} Hz → live at {} Hz → fake-rtde):\n  \
             added latency:          p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms\n  \
             latency to send:        p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms (with the wait for the cycle)\n  \
             send jitter:            p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; {} late cycles of {}\n  \
             frames:                 {} received, {} used, {} skipped, {} missed\n  \
             controller double:      {} commands, every one within the limits: {}",
            r.duration_s,
            motion.fps,
            rate,
            r.added_latency.p50_ms,
            r.added_latency.p99_ms,
            r.added_latency.max_ms,
            r.latency_to_send.p50_ms,
            r.latency_to_send.p99_ms,
            r.latency_to_send.max_ms,
            r.send_jitter.p50_ms,
            r.send_jitter.p99_ms,
            r.send_jitter.max_ms,
            r.late_cycles,
            r.cycles,
            r.frames_received,
            r.frames_used,
            r.frames_skipped,
            r.frames_missed,
            fake.sessions.iter().map(|s| s.commands).sum::<usize>(),
            if ok { "yes" } else { "NO" }
        );
        if !ok {
            bail!(
                "the controller double received commands outside the limits: {:?}",
                fake.sessions
            );
        }
    }
    Ok(())
}
