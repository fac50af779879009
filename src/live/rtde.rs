//! Universal Robots' RTDE (§17), protocol version 2, TCP port 30004, big-endian: a client
//! sink that writes each command to six `input_double_register`s plus a cycle counter, the
//! URScript servo loop that reads them, and a test double that plays the controller and
//! checks every command it receives against the robot's limits.
//!
//! A packet is `u16 size` (its 3-byte header included), `u8 type`, payload: `V` protocol
//! version (`u16` 2; reply `u8` accepted), `O` setup outputs (`f64` frequency and the
//! variable names, comma-separated; reply `u8` recipe id and the types), `I` setup inputs
//! (names; reply recipe id and types, `IN_USE` when another client holds one), `S` start
//! (reply `u8` accepted), `U` data (`u8` recipe id, then the values), `P` pause. Registers
//! 24–47 are the external clients' (the e-Series' and CB3 ≥ 3.4's convention). Sources: UR's
//! "Real-Time Data Exchange (RTDE) Guide" and ur_rtde's rtde.cpp (MIT).

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::error::{Error, Result};
use crate::export::Samples;
use crate::robot::Robot;

pub const VERSION: u8 = b'V';
pub const TEXT: u8 = b'M';
pub const DATA: u8 = b'U';
pub const SETUP_OUTPUTS: u8 = b'O';
pub const SETUP_INPUTS: u8 = b'I';
pub const START: u8 = b'S';
pub const PAUSE: u8 = b'P';
/// RTDE's port.
pub const PORT: u16 = 30004;
/// The primary interface, which runs a URScript program sent to it.
pub const SCRIPT_PORT: u16 = 30002;
/// The first of the six joint registers and the counter's register.
pub const REGISTER: usize = 24;
/// The RTDE protocol version spoken.
pub const PROTOCOL: u16 = 2;

/// The input variables: six joint targets and the cycle counter.
pub fn input_names() -> String {
    let mut v: Vec<String> = (0..6)
        .map(|i| format!("input_double_register_{}", REGISTER + i))
        .collect();
    v.push(format!("input_int_register_{REGISTER}"));
    v.join(",")
}

/// The output variables asked for: the controller's time, the joints' actual positions and
/// the program's state (whether the servo script runs).
pub const OUTPUTS: &str = "timestamp,actual_q,runtime_state";

/// Their types, as a controller answers the setup.
pub const OUTPUT_TYPES: &str = "DOUBLE,VECTOR6D,UINT32";

/// `runtime_state` of a running program.
pub const PLAYING: u32 = 2;

/// `runtime_state` of a stopped program.
pub const STOPPED: u32 = 1;

pub fn write_packet(w: &mut impl Write, kind: u8, payload: &[u8]) -> std::io::Result<()> {
    let mut buf = Vec::with_capacity(3 + payload.len());
    buf.extend_from_slice(&(3 + payload.len() as u16).to_be_bytes());
    buf.push(kind);
    buf.extend_from_slice(payload);
    w.write_all(&buf)
}

pub fn read_packet(r: &mut impl Read) -> std::io::Result<(u8, Vec<u8>)> {
    let mut head = [0u8; 3];
    r.read_exact(&mut head)?;
    let size = u16::from_be_bytes([head[0], head[1]]) as usize;
    if size < 3 {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("RTDE packet size {size} < 3"),
        ));
    }
    let mut p = vec![0u8; size - 3];
    r.read_exact(&mut p)?;
    Ok((head[2], p))
}

/// The command data package: recipe id, six joint positions, the counter.
pub fn command_payload(recipe: u8, q: &[f64; 6], counter: i32) -> Vec<u8> {
    let mut v = Vec::with_capacity(1 + 48 + 4);
    v.push(recipe);
    for x in q {
        v.extend_from_slice(&x.to_be_bytes());
    }
    v.extend_from_slice(&counter.to_be_bytes());
    v
}

/// The output data package: recipe id, timestamp, actual_q, runtime_state.
pub fn state_payload(recipe: u8, timestamp: f64, q: &[f64; 6], runtime_state: u32) -> Vec<u8> {
    let mut v = Vec::with_capacity(1 + 60);
    v.push(recipe);
    v.extend_from_slice(&timestamp.to_be_bytes());
    for x in q {
        v.extend_from_slice(&x.to_be_bytes());
    }
    v.extend_from_slice(&runtime_state.to_be_bytes());
    v
}

fn f64_at(p: &[u8], o: usize) -> Option<f64> {
    Some(f64::from_be_bytes(p.get(o..o + 8)?.try_into().ok()?))
}

/// The servo loop sent to the controller: each cycle it reads the six joint registers and the
/// counter; a new counter is followed with `servoj(q, t = 1/rate, lookahead, gain)`; a counter
/// that stops changing for `stale` cycles (live stopped or stalled, the network lost) stops the
/// arm with `stopj` and ends the program: live sees `runtime_state` leave "playing", takes the
/// controller as lost, and starts over at rest from where the arm stopped (it never resumes a
/// stream the arm fell behind).
pub fn servo_script(rate_hz: f64, lookahead: f64, gain: f64, stale: usize) -> String {
    let dt = 1.0 / rate_hz;
    let r = REGISTER;
    let q: Vec<String> = (0..6)
        .map(|i| format!("read_input_float_register({})", r + i))
        .collect();
    format!(
        "def mocap_live():\n\
         \x20 # mocap-retarget live (SPEC §17): follow input_double_register_{r}..{} with servoj.\n\
         \x20 last = read_input_integer_register({r})\n\
         \x20 stale = 0\n\
         \x20 q = get_actual_joint_positions()\n\
         \x20 while True:\n\
         \x20   c = read_input_integer_register({r})\n\
         \x20   if c != last:\n\
         \x20     last = c\n\
         \x20     stale = 0\n\
         \x20     q = [{}]\n\
         \x20     servoj(q, 0, 0, {dt:.6}, {lookahead:.3}, {gain:.0})\n\
         \x20   else:\n\
         \x20     stale = stale + 1\n\
         \x20     if stale > {stale}:\n\
         \x20       stopj(2.0)\n\
         \x20       halt\n\
         \x20     else:\n\
         \x20       servoj(q, 0, 0, {dt:.6}, {lookahead:.3}, {gain:.0})\n\
         \x20     end\n\
         \x20   end\n\
         \x20 end\n\
         end\n",
        r + 5,
        q.join(", ")
    )
}

/// Where the RTDE sink connects and how its servo loop runs.
#[derive(Debug, Clone, PartialEq)]
pub struct RtdeOptions {
    pub host: String,
    pub port: u16,
    pub script_port: u16,
    /// servoj's lookahead time, s (UR: 0.03 … 0.2).
    pub lookahead: f64,
    /// servoj's gain (UR: 100 … 2000).
    pub gain: f64,
    pub rate_hz: f64,
}

/// The RTDE client of `rtde:HOST`.
pub struct RtdeSink {
    opts: RtdeOptions,
    stream: TcpStream,
    recipe: u8,
    /// The controller's latest actual_q (a reader thread keeps it).
    actual: Arc<Mutex<Option<[f64; 6]>>>,
    closed: Arc<AtomicBool>,
}

impl RtdeSink {
    /// Connects, sets the recipes up, starts, sends the servo loop, and waits for the
    /// controller's first state (the arm's actual joint positions).
    pub fn connect(opts: &RtdeOptions) -> Result<RtdeSink> {
        let peer = format!("rtde:{}:{}", opts.host, opts.port);
        Self::open(opts).map_err(|e| Error::net(peer, e))
    }

    fn open(opts: &RtdeOptions) -> std::result::Result<RtdeSink, String> {
        let addr = std::net::ToSocketAddrs::to_socket_addrs(&(opts.host.as_str(), opts.port))
            .map_err(|e| format!("cannot resolve: {e}"))?
            .next()
            .ok_or("no address")?;
        let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(2))
            .map_err(|e| format!("cannot connect: {e} (is the controller on, RTDE enabled?)"))?;
        s.set_nodelay(true).map_err(|e| e.to_string())?;
        s.set_read_timeout(Some(Duration::from_secs(2)))
            .map_err(|e| e.to_string())?;
        let io = |e: std::io::Error| format!("during the setup: {e}");
        let mut ask = |kind: u8, payload: &[u8]| -> std::result::Result<Vec<u8>, String> {
            write_packet(&mut s, kind, payload).map_err(io)?;
            loop {
                let (k, p) = read_packet(&mut s).map_err(io)?;
                if k == kind {
                    return Ok(p);
                }
                if k != TEXT {
                    return Err(format!(
                        "asked `{}`, got a `{}` packet",
                        kind as char, k as char
                    ));
                }
            }
        };
        let v = ask(VERSION, &PROTOCOL.to_be_bytes())?;
        if v.first() != Some(&1) {
            return Err(format!(
                "the controller refused RTDE protocol version {PROTOCOL}"
            ));
        }
        let mut out = opts.rate_hz.min(500.0).to_be_bytes().to_vec();
        out.extend_from_slice(OUTPUTS.as_bytes());
        let o = ask(SETUP_OUTPUTS, &out)?;
        let types = String::from_utf8_lossy(o.get(1..).unwrap_or_default()).into_owned();
        if types != OUTPUT_TYPES {
            return Err(format!("outputs `{OUTPUTS}` answered `{types}`"));
        }
        let out_recipe = o[0];
        let i = ask(SETUP_INPUTS, input_names().as_bytes())?;
        let types = String::from_utf8_lossy(i.get(1..).unwrap_or_default()).into_owned();
        if types.contains("IN_USE") || types.contains("NOT_FOUND") {
            return Err(format!(
                "inputs `{}` answered `{types}` (another RTDE client holds registers {}–{}?)",
                input_names(),
                REGISTER,
                REGISTER + 5
            ));
        }
        let recipe = i[0];
        let st = ask(START, &[])?;
        if st.first() != Some(&1) {
            return Err("the controller refused to start the RTDE stream".into());
        }
        // The first state: where the arm is.
        let first = loop {
            let (k, p) = read_packet(&mut s).map_err(io)?;
            if k == DATA && p.first() == Some(&out_recipe) {
                break state_q(&p).ok_or("a state package shorter than its recipe")?;
            }
        };
        let mut script = TcpStream::connect_timeout(
            &(addr.ip(), opts.script_port).into(),
            Duration::from_secs(2),
        )
        .map_err(|e| {
            format!(
                "cannot send the servo script to port {}: {e}",
                opts.script_port
            )
        })?;
        script
            .write_all(servo_script(opts.rate_hz, opts.lookahead, opts.gain, 10).as_bytes())
            .map_err(|e| format!("sending the servo script: {e}"))?;
        drop(script);
        s.set_read_timeout(None).map_err(|e| e.to_string())?;
        let actual = Arc::new(Mutex::new(Some(first)));
        let closed = Arc::new(AtomicBool::new(false));
        let mut reader = s.try_clone().map_err(|e| e.to_string())?;
        let (a, c) = (actual.clone(), closed.clone());
        std::thread::spawn(move || {
            // The servo program has run once it reports "playing"; when it stops after that
            // (its watchdog halted it, someone pressed stop), the controller is lost.
            let mut played = false;
            while let Ok((k, p)) = read_packet(&mut reader) {
                if k == DATA && p.first() == Some(&out_recipe) {
                    if let Some(q) = state_q(&p) {
                        *a.lock().unwrap_or_else(|e| e.into_inner()) = Some(q);
                    }
                    match runtime_state(&p) {
                        Some(PLAYING) => played = true,
                        Some(_) if played => break,
                        _ => {}
                    }
                }
            }
            c.store(true, Ordering::SeqCst);
        });
        Ok(RtdeSink {
            opts: opts.clone(),
            stream: s,
            recipe,
            actual,
            closed,
        })
    }

    /// The controller's latest actual joint positions.
    pub fn actual(&self) -> Option<[f64; 6]> {
        *self.actual.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Writes one command; an error is a lost connection.
    pub fn send(&mut self, q: &[f64], counter: i32) -> std::io::Result<()> {
        if self.closed.load(Ordering::SeqCst) {
            return Err(std::io::Error::new(
                std::io::ErrorKind::ConnectionAborted,
                "the controller closed the connection or stopped the servo program",
            ));
        }
        let mut six = [0.0; 6];
        six[..q.len().min(6)].copy_from_slice(&q[..q.len().min(6)]);
        write_packet(
            &mut self.stream,
            DATA,
            &command_payload(self.recipe, &six, counter),
        )
    }

    /// Connects again (after a lost connection or a stopped program), closing the old
    /// connection first (a controller serves one RTDE client's recipes at a time).
    pub fn reconnect(&mut self) -> Result<()> {
        self.close();
        *self = RtdeSink::connect(&self.opts)?;
        Ok(())
    }

    /// Pauses the stream and closes the connection.
    pub fn close(&mut self) {
        let _ = write_packet(&mut self.stream, PAUSE, &[]);
        let _ = self.stream.shutdown(std::net::Shutdown::Both);
    }

    pub fn name(&self) -> String {
        format!("rtde:{}:{}", self.opts.host, self.opts.port)
    }
}

fn runtime_state(p: &[u8]) -> Option<u32> {
    Some(u32::from_be_bytes(p.get(57..61)?.try_into().ok()?))
}

fn state_q(p: &[u8]) -> Option<[f64; 6]> {
    let mut q = [0.0; 6];
    for (i, x) in q.iter_mut().enumerate() {
        *x = f64_at(p, 9 + 8 * i)?;
    }
    Some(q)
}

/// What the RTDE test double received on one connection and how it judged it.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Session {
    /// Commands received.
    pub commands: usize,
    /// Counter values that never came (a robot would have held the last target).
    pub counter_gaps: usize,
    /// Counter values that went backwards or repeated.
    pub counter_disorder: usize,
    /// Where the arm stood when the session began (the previous session's last command).
    pub start: Vec<f64>,
    /// The §14 checks of the session's commands at the controller's rate, from rest at
    /// `start`: samples failing each check.
    pub counts: crate::export::samples::SampleCounts,
    pub max_vel_ratio: f64,
    pub max_acc_ratio: Option<f64>,
    pub max_jerk_ratio: Option<f64>,
    /// The largest step between consecutive commands over the joints, rad.
    pub max_step: f64,
}

impl Session {
    /// Whether every command was within every limit.
    pub fn within_limits(&self) -> bool {
        self.counts.failing().is_empty()
    }
}

/// What the test double saw, all sessions.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct FakeRtdeReport {
    pub sessions: Vec<Session>,
    /// The scripts received on the script port.
    pub scripts: Vec<String>,
}

/// What the RTDE test double plays.
#[derive(Debug, Clone)]
pub struct FakeRtdeOptions {
    pub robot: Robot,
    pub floor: Option<f64>,
    /// The controller's cycle, Hz (the commands are judged at it).
    pub rate_hz: f64,
    /// Where the arm stands at first.
    pub start: Vec<f64>,
    /// Close the first connection after this many commands (a sink-disconnect test).
    pub drop_after: Option<usize>,
    /// On the first connection, report the servo program stopped after this many commands
    /// (its watchdog, or the pendant's stop), keeping the connection open.
    pub stop_program_after: Option<usize>,
}

/// Judges one session's commands (counter order) from rest at `start` (three samples at rest
/// before them) with the §14 checks at `rate_hz`.
pub fn judge(opts: &FakeRtdeOptions, start: &[f64], commands: &[Received]) -> Session {
    let m = opts.robot.dof();
    let mut positions: Vec<f64> = (0..3).flat_map(|_| start.iter().copied()).collect();
    let (mut gaps, mut disorder, mut max_step) = (0, 0, 0.0f64);
    let mut last: Option<i32> = None;
    let mut prev = start.to_vec();
    for (c, q) in commands {
        if let Some(l) = last {
            if *c <= l {
                disorder += 1;
                continue;
            }
            // A missed cycle: the controller holds the last target for it.
            for _ in l + 1..*c {
                gaps += 1;
                positions.extend_from_slice(&prev);
            }
        }
        last = Some(*c);
        for (a, b) in q.iter().zip(&prev) {
            max_step = max_step.max((a - b).abs());
        }
        positions.extend_from_slice(&q[..m]);
        prev = q[..m].to_vec();
    }
    let samples = Samples::of_positions(m, opts.rate_hz, positions);
    let c = samples.check(&opts.robot, 1.0, opts.floor);
    Session {
        commands: commands.len(),
        counter_gaps: gaps,
        counter_disorder: disorder,
        start: start.to_vec(),
        counts: c.counts,
        max_vel_ratio: c.max_vel_ratio(),
        max_acc_ratio: c.max_acc_ratio(),
        max_jerk_ratio: c.max_jerk_ratio(),
        max_step,
    }
}

/// A running RTDE test double.
pub struct FakeRtde {
    pub addr: SocketAddr,
    pub script_addr: SocketAddr,
    report: Arc<Mutex<FakeRtdeReport>>,
    stop: Arc<AtomicBool>,
}

impl FakeRtde {
    /// Starts the controller double on `host` (ports `port` and `script_port`; 0: any free).
    pub fn spawn(
        host: &str,
        port: u16,
        script_port: u16,
        opts: FakeRtdeOptions,
    ) -> std::io::Result<FakeRtde> {
        let listener = TcpListener::bind((host, port))?;
        let scripts = TcpListener::bind((host, script_port))?;
        let (addr, script_addr) = (listener.local_addr()?, scripts.local_addr()?);
        let report = Arc::new(Mutex::new(FakeRtdeReport::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let r = report.clone();
        std::thread::spawn(move || {
            for s in scripts.incoming().flatten() {
                let mut s = s;
                let mut text = String::new();
                let _ = s.read_to_string(&mut text);
                r.lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .scripts
                    .push(text);
            }
        });
        let (r, st) = (report.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut at = opts.start.clone();
            let mut dropped = false;
            for s in listener.incoming().flatten() {
                if st.load(Ordering::SeqCst) {
                    break;
                }
                let first = !dropped;
                let (commands, end) = controller_session(
                    s,
                    &at,
                    opts.drop_after.filter(|_| first),
                    opts.stop_program_after.filter(|_| first),
                );
                dropped = true;
                let session = judge(&opts, &at, &commands);
                if let Some(q) = end {
                    at = q;
                }
                r.lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .sessions
                    .push(session);
            }
        });
        Ok(FakeRtde {
            addr,
            script_addr,
            report,
            stop,
        })
    }

    /// What it has judged so far (sessions that ended).
    pub fn report(&self) -> FakeRtdeReport {
        self.report
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Stops accepting connections.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
        let _ = TcpStream::connect(self.addr);
    }
}

/// One command as the controller double received it: its counter and the joint targets.
pub type Received = (i32, Vec<f64>);

/// One connection as a controller: the setup, then a state package (actual_q = where the arm
/// stands) for every command. Returns the commands and the last one's position.
fn controller_session(
    mut s: TcpStream,
    start: &[f64],
    drop_after: Option<usize>,
    stop_program_after: Option<usize>,
) -> (Vec<Received>, Option<Vec<f64>>) {
    let _ = s.set_nodelay(true);
    let mut six = [0.0; 6];
    six[..start.len().min(6)].copy_from_slice(&start[..start.len().min(6)]);
    let (out_recipe, in_recipe) = (1u8, 2u8);
    let mut commands = Vec::new();
    let mut started = false;
    let t0 = std::time::Instant::now();
    while let Ok((k, p)) = read_packet(&mut s) {
        let reply = match k {
            VERSION => write_packet(&mut s, VERSION, &[u8::from(p == PROTOCOL.to_be_bytes())]),
            SETUP_OUTPUTS => {
                let names = String::from_utf8_lossy(p.get(8..).unwrap_or_default()).into_owned();
                let types: Vec<&str> = names
                    .split(',')
                    .map(|n| match n {
                        "timestamp" => "DOUBLE",
                        "actual_q" => "VECTOR6D",
                        "runtime_state" => "UINT32",
                        _ => "NOT_FOUND",
                    })
                    .collect();
                let mut v = vec![out_recipe];
                v.extend_from_slice(types.join(",").as_bytes());
                write_packet(&mut s, SETUP_OUTPUTS, &v)
            }
            SETUP_INPUTS => {
                let names = String::from_utf8_lossy(&p).into_owned();
                let types: Vec<&str> = names
                    .split(',')
                    .map(|n| {
                        if n.starts_with("input_double_register_") {
                            "DOUBLE"
                        } else if n.starts_with("input_int_register_") {
                            "INT32"
                        } else {
                            "NOT_FOUND"
                        }
                    })
                    .collect();
                let mut v = vec![in_recipe];
                v.extend_from_slice(types.join(",").as_bytes());
                write_packet(&mut s, SETUP_INPUTS, &v)
            }
            START => {
                started = true;
                write_packet(&mut s, START, &[1]).and_then(|_| {
                    write_packet(&mut s, DATA, &state_payload(out_recipe, 0.0, &six, STOPPED))
                })
            }
            PAUSE => {
                let _ = write_packet(&mut s, PAUSE, &[1]);
                break;
            }
            DATA if started && p.first() == Some(&in_recipe) && p.len() >= 1 + 48 + 4 => {
                let mut q = vec![0.0; 6];
                for (i, x) in q.iter_mut().enumerate() {
                    *x = f64_at(&p, 1 + 8 * i).unwrap_or(f64::NAN);
                }
                let c = i32::from_be_bytes(p[49..53].try_into().unwrap());
                six.copy_from_slice(&q);
                commands.push((c, q));
                if drop_after.is_some_and(|n| commands.len() >= n) {
                    let _ = s.shutdown(std::net::Shutdown::Both);
                    break;
                }
                let state = if stop_program_after.is_some_and(|n| commands.len() >= n) {
                    STOPPED
                } else {
                    PLAYING
                };
                write_packet(
                    &mut s,
                    DATA,
                    &state_payload(out_recipe, t0.elapsed().as_secs_f64(), &six, state),
                )
            }
            _ => Ok(()),
        };
        if reply.is_err() {
            break;
        }
    }
    let end = commands.last().map(|(_, q)| q.clone());
    (commands, end)
}
