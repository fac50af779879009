//! The live path without the clock, and `bench --live` (§17): a take's frames fed as a source
//! would, at the take's rate, into the mapping and the limiter at a control rate — to get the
//! commands (tests judge them) or to time every cycle; and a real-time loopback run through
//! the QTM and RTDE test doubles for the latency.

use std::time::Instant;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::live::limiter::{Events, Limiter, Step, Target};
use crate::live::mapping::{Applied, Mapping};
use crate::live::qtm;
use crate::live::rtde::{FakeRtde, FakeRtdeOptions, FakeRtdeReport};
use crate::live::run::{LiveOptions, LiveReport, Spread};
use crate::live::sink::SinkSpec;
use crate::live::source::{Replay, SourceSpec};
use crate::mocap::Motion;

/// The commands of a take run through the live path without the clock.
#[derive(Debug, Clone)]
pub struct Commands {
    /// Commanded positions, one row of M per cycle (the start at rest first).
    pub positions: Vec<f64>,
    pub steps: Vec<Step>,
    pub events: Events,
    /// Frames the mapping skipped (a needed marker missing for over 0.25 s).
    pub skipped: usize,
}

#[derive(Default)]
struct Times {
    mapping: Vec<f64>,
    limiter: Vec<f64>,
    frame_cycle: Vec<f64>,
}

/// `motion`'s frames (as read: gaps are missing markers) at their rate into `mapping` and a
/// limiter at `rate_hz` × `margin`, from rest at the robot's home: what `live` sends, cycle by
/// cycle, without the clock and the network.
pub fn commands(mapping: &Mapping, motion: &Motion, rate_hz: f64, margin: f64) -> Result<Commands> {
    drive(mapping, motion, rate_hz, margin, None)
}

fn drive(
    mapping: &Mapping,
    motion: &Motion,
    rate_hz: f64,
    margin: f64,
    mut times: Option<&mut Times>,
) -> Result<Commands> {
    let m = mapping.robot.dof();
    let mut bound = mapping.bind(&motion.labels, motion.skeleton.clone(), motion.fps)?;
    let home: Vec<f64> = mapping.robot.joints.iter().map(|j| j.home).collect();
    let mut lim = Limiter::new(&mapping.robot, rate_hz, margin, mapping.floor, &home)?;
    let mut target = Target::new(m);
    let mut theta_hat = vec![0.0; m];
    let cycles = (motion.frames as f64 / motion.fps * rate_hz) as usize;
    let mut out = Commands {
        positions: Vec::with_capacity((cycles + 1) * m),
        steps: Vec::with_capacity(cycles),
        events: Events::default(),
        skipped: 0,
    };
    out.positions.extend_from_slice(lim.position());
    let mut next = 0;
    for k in 0..cycles {
        let now = k as f64 / rate_hz;
        let t0 = Instant::now();
        let mut mapped = false;
        while next < motion.frames && next as f64 / motion.fps <= now {
            let frame = Replay::frame_of(motion, next);
            let t_s = next as f64 / motion.fps;
            match bound.apply(&frame, t_s, &mut theta_hat) {
                Applied::Mapped { .. } => {
                    target.set(&theta_hat, t_s, 1.0 / motion.fps);
                    mapped = true;
                }
                Applied::Skipped => out.skipped += 1,
            }
            next += 1;
        }
        let t1 = Instant::now();
        let have = target.time_s.is_some();
        out.steps
            .push(lim.step(have.then_some((&target.position[..], &target.velocity[..]))));
        let t2 = Instant::now();
        out.positions.extend_from_slice(lim.position());
        if let Some(t) = times.as_deref_mut() {
            t.limiter.push((t2 - t1).as_secs_f64());
            if mapped {
                t.mapping.push((t1 - t0).as_secs_f64());
                t.frame_cycle.push((t2 - t0).as_secs_f64());
            }
        }
    }
    out.events = lim.events;
    Ok(out)
}

/// What [`bench`] measured.
#[derive(Debug, Clone, Serialize)]
pub struct LiveBench {
    pub frames: usize,
    pub cycles: usize,
    pub rate_hz: f64,
    /// Mapping one frame (markers → θ̂).
    pub mapping: Spread,
    /// One limiter cycle (plan, floor and self-collision checks of the stop).
    pub limiter: Spread,
    /// A cycle with a new frame: mapping + limiter.
    pub frame_cycle: Spread,
    /// The real-time loopback run, when asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loopback: Option<LiveReport>,
}

/// Times every cycle of [`commands`] over `reps` passes after a warm-up (the spreads pool them).
pub fn bench(mapping: &Mapping, motion: &Motion, rate_hz: f64, reps: usize) -> Result<LiveBench> {
    let mut times = Times::default();
    for rep in 0..=reps {
        let mut t = Times::default();
        drive(mapping, motion, rate_hz, 1.0, Some(&mut t))?;
        if rep > 0 {
            times.mapping.extend(t.mapping);
            times.limiter.extend(t.limiter);
            times.frame_cycle.extend(t.frame_cycle);
        }
    }
    Ok(LiveBench {
        frames: motion.frames,
        cycles: times.limiter.len(),
        rate_hz,
        mapping: Spread::of(times.mapping),
        limiter: Spread::of(times.limiter),
        frame_cycle: Spread::of(times.frame_cycle),
        loopback: None,
    })
}

/// A real-time run of `seconds` (at most the take's length): the QTM double streaming
/// `motion` at its rate, `live` at `rate_hz`, the RTDE double judging every command; all on
/// this machine's loopback.
pub fn loopback(
    mapping: &Mapping,
    motion: &Motion,
    rate_hz: f64,
    seconds: Option<f64>,
) -> Result<(LiveReport, FakeRtdeReport)> {
    let net = |e: std::io::Error| Error::net("loopback", e);
    let (qtm_addr, _server) = qtm::spawn(
        "127.0.0.1:0",
        motion.clone(),
        qtm::FakeQtmOptions {
            speed: 1.0,
            drop_after: None,
        },
    )
    .map_err(net)?;
    let rtde = FakeRtde::spawn(
        "127.0.0.1",
        0,
        0,
        FakeRtdeOptions {
            robot: mapping.robot.clone(),
            floor: mapping.floor,
            rate_hz,
            start: mapping.robot.joints.iter().map(|j| j.home).collect(),
            drop_after: None,
            stop_program_after: None,
        },
    )
    .map_err(net)?;
    let report = crate::live::run(
        mapping,
        &LiveOptions {
            source: SourceSpec::Qtm {
                host: "127.0.0.1".into(),
                port: qtm_addr.port(),
            },
            sinks: vec![SinkSpec::Rtde {
                host: "127.0.0.1".into(),
                port: rtde.addr.port(),
                script_port: rtde.script_addr.port(),
            }],
            rate_hz,
            margin: 1.0,
            lookahead: 0.1,
            gain: 300.0,
            progress: false,
            duration_s: seconds,
        },
    )?;
    let deadline = Instant::now() + std::time::Duration::from_secs(5);
    while rtde.report().sessions.is_empty() && Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    rtde.stop();
    Ok((report, rtde.report()))
}

impl LiveBench {
    pub fn text(&self) -> String {
        let us = |s: &Spread| {
            format!(
                "p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
                s.p50_ms * 1e3,
                s.p99_ms * 1e3,
                s.max_ms * 1e3
            )
        };
        format!(
            "live path, {} frames, {} cycles at {} Hz (no network):\n  mapping a frame:        {}\n  limiter cycle:          {}\n  mapping + limiter:      {}\n",
            self.frames,
            self.cycles,
            self.rate_hz,
            us(&self.mapping),
            us(&self.limiter),
            us(&self.frame_cycle)
        )
    }
}
