//! The live loop (§17): frames from a source thread, one command per control cycle, latency
//! measured for every frame.
//!
//! A source thread blocks on the source and hands each frame, stamped with its arrival, to the
//! control loop. Each cycle (due at k / rate after the start) the loop maps the newest frame
//! (θ̂, causally), extrapolates it to the cycle's time with its frame-to-frame velocity (at
//! most one frame ahead), steps the limiter and sends the command to every sink. A frame's
//! *added latency* is its command's send time minus the later of its arrival and its cycle's
//! due time: the time this program took, its wake-up lateness included. Its *latency to
//! send* adds the wait for the next cycle (up to one period: the controller's sampling, which
//! any program at that rate has). The loop ends when the source ends or Ctrl-C is pressed,
//! after decelerating the arm to rest.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::error::Result;
use crate::live::limiter::{Events, Limiter, Target};
use crate::live::mapping::{Applied, Mapping, HOLD_S};
use crate::live::sink::{Command, Sink, SinkSpec};
use crate::live::source::{sleep_until, Frame, SourceSpec};

/// Set by Ctrl-C (SIGINT): the loop decelerates the arm and ends.
pub static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigint(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// Makes Ctrl-C ask the live loop to stop (decelerate, then exit) instead of killing it.
pub fn catch_ctrl_c() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_sigint as *const () as libc::sighandler_t);
    }
}

/// How a live run is set up.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    pub source: SourceSpec,
    pub sinks: Vec<SinkSpec>,
    /// Control cycles per second.
    pub rate_hz: f64,
    /// The limiter uses vmax, amax and jmax × this.
    pub margin: f64,
    /// servoj's lookahead time and gain (the RTDE sink).
    pub lookahead: f64,
    pub gain: f64,
    /// A line every second on stderr.
    pub progress: bool,
    /// End after this many seconds (none: at the source's end or Ctrl-C).
    pub duration_s: Option<f64>,
}

/// p50, p99 and max of a set of durations, ms.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Spread {
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    pub count: usize,
}

impl Spread {
    pub fn of(mut xs: Vec<f64>) -> Spread {
        if xs.is_empty() {
            return Spread::default();
        }
        xs.sort_by(f64::total_cmp);
        let at = |p: f64| xs[((xs.len() - 1) as f64 * p).round() as usize] * 1e3;
        Spread {
            p50_ms: at(0.50),
            p99_ms: at(0.99),
            max_ms: at(1.0),
            count: xs.len(),
        }
    }
}

/// `live --report FILE.json`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LiveReport {
    pub source: String,
    pub sinks: Vec<String>,
    pub weights: String,
    pub robot: String,
    pub rate_hz: f64,
    pub margin: f64,
    /// The angle filter as run live: `causal` (offline it is zero-phase), or none.
    pub angle_filter: String,
    pub duration_s: f64,
    pub cycles: u64,
    pub frames_received: u64,
    /// Frames a command was made from.
    pub frames_used: u64,
    /// Frames replaced by a newer one before any cycle used them.
    pub frames_superseded: u64,
    /// Frames skipped: a marker the set needs missing for longer than 0.25 s.
    pub frames_skipped: u64,
    /// Frames mapped with at least one marker holding its last value.
    pub frames_held: u64,
    /// Frame-number jumps in the stream (frames the source never delivered).
    pub frames_missed: u64,
    /// Send time − max(arrival, cycle due): this program's share.
    pub added_latency: Spread,
    /// Send time − arrival: with the wait for the cycle (≤ 1 / rate).
    pub latency_to_send: Spread,
    /// |send interval − 1 / rate|.
    pub send_jitter: Spread,
    /// Cycles sent more than half a period after they were due.
    pub late_cycles: u64,
    /// Times the loop fell more than 50 cycles behind and restarted its schedule.
    pub stalls: u64,
    /// Mapping + limiter per cycle (the compute alone).
    pub compute: Spread,
    pub limiter: Events,
    pub source_losses: u64,
    pub source_reconnects: u64,
    pub sink_losses: u64,
    pub sink_reconnects: u64,
    /// Why it ended: `source ended`, `stopped (Ctrl-C)`, `duration`, `source lost`.
    pub ended: String,
}

/// How far behind (cycles) the loop may fall before its schedule restarts.
const STALL_CYCLES: u32 = 50;

enum Msg {
    Frame(Frame),
    Lost(String),
    Back,
    End,
}

/// Runs live until the source ends, Ctrl-C, or `duration_s`; returns the report.
pub fn run(mapping: &Mapping, opts: &LiveOptions) -> Result<LiveReport> {
    let mut source = opts.source.open(&Default::default())?;
    let header = source.header().clone();
    let mut bound = mapping.bind(&header.labels, header.skeleton.clone(), header.fps)?;
    let robot = &mapping.robot;
    let m = robot.dof();
    let joints = robot.joint_names();
    let mut sinks: Vec<Box<dyn Sink>> = opts
        .sinks
        .iter()
        .map(|s| s.open(&joints, opts.rate_hz, (opts.lookahead, opts.gain)))
        .collect::<Result<_>>()?;
    let start_q = sinks
        .iter()
        .find_map(|s| s.actual())
        .map(|q| q[..m].to_vec())
        .unwrap_or_else(|| robot.joints.iter().map(|j| j.home).collect());
    let mut lim = Limiter::new(robot, opts.rate_hz, opts.margin, mapping.floor, &start_q)?;
    let source_name = source.name();
    let (tx, rx) = mpsc::channel::<Msg>();
    let finished = std::sync::Arc::new(AtomicBool::new(false));
    let done_reading = finished.clone();
    let stopped = move || STOP.load(Ordering::SeqCst) || done_reading.load(Ordering::SeqCst);
    let _reader = std::thread::spawn(move || loop {
        if stopped() {
            return;
        }
        match source.next() {
            Ok(Some(f)) => {
                if tx.send(Msg::Frame(f)).is_err() {
                    return;
                }
            }
            Ok(None) => {
                let _ = tx.send(Msg::End);
                return;
            }
            Err(e) => {
                let _ = tx.send(Msg::Lost(e.to_string()));
                loop {
                    if stopped() {
                        return;
                    }
                    std::thread::sleep(Duration::from_millis(200));
                    if source.reconnect().is_ok() {
                        let _ = tx.send(Msg::Back);
                        break;
                    }
                }
            }
        }
    });

    let mut report = LiveReport {
        source: source_name,
        sinks: sinks.iter().map(|s| s.name()).collect(),
        weights: mapping.source.clone(),
        robot: robot.name.clone(),
        rate_hz: opts.rate_hz,
        margin: opts.margin,
        angle_filter: mapping.angle_filter.map_or("none".into(), |c| {
            format!("causal low-pass at {c} × Nyquist (offline: zero-phase)")
        }),
        ..Default::default()
    };
    let dt = lim.dt();
    let period = Duration::from_secs_f64(dt);
    let fps = header.fps.max(1e-9);
    let mut target = Target::new(m);
    let (mut mapped, mut extrapolated) = (vec![0.0; m], vec![0.0; m]);
    let mut last_frame: Option<(u64, Instant)> = None; // index, arrival
    let mut last_index: Option<u64> = None;
    let (mut added, mut to_send, mut jitter, mut compute) = (vec![], vec![], vec![], vec![]);
    let mut sink_down = vec![false; sinks.len()];
    let mut next_retry = Instant::now();
    let mut ending: Option<String> = None;
    let mut source_alive = true;
    let t0 = Instant::now();
    let mut last_sent: Option<Instant> = None;
    let mut last_line = t0;
    let mut k: u64 = 0;
    let mut anchor = (t0, 0u64);
    loop {
        let due = anchor.0 + period.mul_f64((k - anchor.1) as f64);
        sleep_until(due);
        let woke = Instant::now();
        // The newest frame since the last cycle.
        let mut fresh: Vec<Frame> = Vec::new();
        while let Ok(msg) = rx.try_recv() {
            match msg {
                Msg::Frame(f) => fresh.push(f),
                Msg::Lost(why) => {
                    report.source_losses += 1;
                    source_alive = false;
                    if opts.progress {
                        eprintln!("live: source lost ({why}); holding, reconnecting");
                    }
                }
                Msg::Back => {
                    report.source_reconnects += 1;
                    source_alive = true;
                }
                Msg::End => {
                    ending.get_or_insert_with(|| "source ended".into());
                }
            }
        }
        report.frames_received += fresh.len() as u64;
        report.frames_superseded += fresh.len().saturating_sub(1) as u64;
        for f in &fresh {
            if let Some(l) = last_index {
                report.frames_missed += f.index.saturating_sub(l + 1);
            }
            last_index = Some(f.index);
        }
        let used = fresh.pop();
        if let Some(f) = &used {
            match bound.apply(&f.markers, f.time_s, &mut mapped) {
                Applied::Mapped { held } => {
                    report.frames_held += u64::from(held > 0);
                    report.frames_used += 1;
                    target.set(&mapped, f.time_s, 1.0 / fps);
                    last_frame = Some((f.index, f.arrival));
                }
                Applied::Skipped => report.frames_skipped += 1,
            }
        }
        // Ctrl-C, the source's end or --duration: decelerate to rest, then end.
        let ending_now = STOP.load(Ordering::SeqCst)
            || ending.is_some()
            || opts
                .duration_s
                .is_some_and(|d| woke.duration_since(t0).as_secs_f64() >= d);
        let stopping = ending_now || sink_down.iter().any(|&d| d);
        // A target older than the hold time (the source silent) is not followed.
        let fresh = last_frame.filter(|(_, a)| woke.duration_since(*a).as_secs_f64() <= HOLD_S);
        let step = if let (Some((_, arrival)), false, true) = (fresh, stopping, source_alive) {
            let ahead = woke.duration_since(arrival).as_secs_f64().min(1.0 / fps);
            target.extrapolate(ahead, &mut extrapolated);
            lim.step(Some((&extrapolated, &target.velocity)))
        } else {
            lim.step(None)
        };
        let computed = Instant::now();
        compute.push(computed.duration_since(woke).as_secs_f64());
        let cmd = Command {
            cycle: k,
            time_s: due.duration_since(t0).as_secs_f64(),
            positions: lim.position(),
            velocities: lim.velocity(),
            accelerations: lim.acceleration(),
            frame: last_frame.map(|(i, a)| (i, a.saturating_duration_since(t0).as_secs_f64())),
            step: step.name(),
        };
        for (s, down) in sinks.iter_mut().zip(sink_down.iter_mut()) {
            if !*down && s.send(&cmd).is_err() {
                *down = true;
                report.sink_losses += 1;
                if opts.progress {
                    eprintln!("live: {} lost; decelerating, reconnecting", s.name());
                }
            }
        }
        let sent = Instant::now();
        // The frame this cycle mapped (not one it skipped): its latencies.
        if let Some(f) = used.filter(|f| last_frame.is_some_and(|(i, _)| i == f.index)) {
            added.push(sent.duration_since(f.arrival.max(due)).as_secs_f64());
            to_send.push(sent.duration_since(f.arrival).as_secs_f64());
        }
        if let Some(l) = last_sent {
            jitter.push((sent.duration_since(l).as_secs_f64() - dt).abs());
        }
        last_sent = Some(sent);
        if sent > due + period / 2 {
            report.late_cycles += 1;
        }
        // A lost sink: the arm decelerates (the commands above hold), then reconnects at rest
        // from where the controller says the arm is.
        if sink_down.iter().any(|&d| d) && lim.at_rest() && Instant::now() >= next_retry {
            next_retry = Instant::now() + Duration::from_millis(200);
            for (s, down) in sinks.iter_mut().zip(sink_down.iter_mut()) {
                if *down {
                    if let Ok(q) = s.reconnect() {
                        *down = false;
                        report.sink_reconnects += 1;
                        if let Some(q) = q {
                            lim.reset(&q[..m]);
                        }
                    }
                }
            }
        }
        if opts.progress && sent.duration_since(last_line) >= Duration::from_secs(1) {
            last_line = sent;
            let a = Spread::of(added.iter().rev().take(1000).copied().collect());
            eprintln!(
                "live {:>6.1} s · frames {} used {} skipped {} · added latency p50 {:.3} p99 {:.3} ms · late cycles {} · refused {} braked {}",
                sent.duration_since(t0).as_secs_f64(),
                report.frames_received,
                report.frames_used,
                report.frames_skipped,
                a.p50_ms,
                a.p99_ms,
                report.late_cycles,
                lim.events.refused,
                lim.events.braked,
            );
        }
        k += 1;
        if ending_now && lim.at_rest() {
            break;
        }
        if sent > due + period * STALL_CYCLES {
            // Far behind (the machine stalled): the schedule starts again from now rather
            // than sending the missed cycles in a burst.
            report.stalls += 1;
            anchor = (Instant::now(), k);
        }
    }
    report.ended = if STOP.load(Ordering::SeqCst) {
        "stopped (Ctrl-C)".into()
    } else if let Some(e) = ending {
        e
    } else {
        "duration".into()
    };
    finished.store(true, Ordering::SeqCst);
    drop(rx);
    for s in &mut sinks {
        s.close()?;
    }
    report.duration_s = t0.elapsed().as_secs_f64();
    report.cycles = k;
    report.added_latency = Spread::of(added);
    report.latency_to_send = Spread::of(to_send);
    report.send_jitter = Spread::of(jitter);
    report.compute = Spread::of(compute);
    report.limiter = lim.events;
    Ok(report)
}

impl LiveReport {
    /// The closing lines on a terminal.
    pub fn text(&self) -> String {
        format!(
            "live: {} → {} on {} at {} Hz, {:.1} s ({})\n\
             frames: {} received, {} used, {} superseded, {} skipped, {} with a held marker, {} missed by the source\n\
             added latency (this program): p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms\n\
             latency to send (with the wait for the cycle): p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms\n\
             send jitter: p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; late cycles {} of {}\n\
             mapping + limiter: p50 {:.1} µs, p99 {:.1} µs per cycle\n\
             limiter: {} targets refused (floor / self-collision), {} brakes, {} cycles held\n\
             source lost {} (back {}), sinks lost {} (back {})",
            self.source,
            self.sinks.join(", "),
            self.robot,
            self.rate_hz,
            self.duration_s,
            self.ended,
            self.frames_received,
            self.frames_used,
            self.frames_superseded,
            self.frames_skipped,
            self.frames_held,
            self.frames_missed,
            self.added_latency.p50_ms,
            self.added_latency.p99_ms,
            self.added_latency.max_ms,
            self.latency_to_send.p50_ms,
            self.latency_to_send.p99_ms,
            self.latency_to_send.max_ms,
            self.send_jitter.p50_ms,
            self.send_jitter.p99_ms,
            self.send_jitter.max_ms,
            self.late_cycles,
            self.cycles,
            self.compute.p50_ms * 1e3,
            self.compute.p99_ms * 1e3,
            self.limiter.refused,
            self.limiter.braked,
            self.limiter.held,
            self.source_losses,
            self.source_reconnects,
            self.sink_losses,
            self.sink_reconnects,
        )
    }
}
