//! Where live frames come from (§17): a take replayed at its rate, a Qualisys Track Manager
//! over its real-time protocol, or OSC. Every source gives its labels once, then frames of
//! positions in metres, z-up, NaN where a marker is missing.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::error::{Error, Result};
use crate::mocap::{LoadOptions, Motion};

/// One frame as it arrived.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The source's frame number.
    pub index: u64,
    /// The source's time of the frame, s (from its first frame).
    pub time_s: f64,
    /// Per label: the position, m, z-up (NaN: missing).
    pub markers: Vec<[f64; 3]>,
    /// When the frame's last byte was read.
    pub arrival: Instant,
}

/// What a source says it streams, once, before its frames.
#[derive(Debug, Clone)]
pub struct Header {
    pub labels: Vec<String>,
    /// For a skeleton source (VMC bones): each label's parent label index.
    pub skeleton: Option<Vec<Option<usize>>>,
    /// Frames per second.
    pub fps: f64,
}

/// A stream of frames. `next` blocks until a frame arrives; `Ok(None)` is the end of the
/// stream (a take replayed to its end, a server that said it has no more data); an `Err` is a
/// lost connection, after which [`Source::reconnect`] may be tried.
pub trait Source: Send {
    /// What the source streams (labels matched once, §17).
    fn header(&self) -> &Header;
    fn next(&mut self) -> Result<Option<Frame>>;
    /// Connects again after a lost connection; a source that cannot (a replay) says so.
    fn reconnect(&mut self) -> Result<()>;
    /// The source as the command line names it.
    fn name(&self) -> String;
}

/// A `--source` argument.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceSpec {
    /// `replay:FILE[@SPEED]`.
    Replay { file: PathBuf, speed: f64 },
    /// `qtm:HOST[:PORT]` (port 22223: the little-endian RT protocol).
    Qtm { host: String, port: u16 },
    /// `osc:PORT` (UDP).
    Osc { port: u16 },
}

/// The QTM real-time server's port for the little-endian protocol (22222 speaks 1.0 only).
pub const QTM_PORT: u16 = 22223;

impl SourceSpec {
    /// Parses `replay:FILE[@SPEED]`, `qtm:HOST[:PORT]` or `osc:PORT`.
    pub fn parse(text: &str) -> Result<SourceSpec> {
        let bad = |why: &str| Error::param("source", text, why.to_string());
        let (kind, rest) = text
            .split_once(':')
            .ok_or_else(|| bad("expected replay:FILE[@SPEED], qtm:HOST[:PORT] or osc:PORT"))?;
        match kind {
            "replay" => {
                let (file, speed) = match rest.rsplit_once('@') {
                    Some((f, s)) => (
                        f,
                        s.parse::<f64>()
                            .ok()
                            .filter(|v| v.is_finite() && *v > 0.0 && *v <= 100.0)
                            .ok_or_else(|| bad("SPEED after @ must be a number in (0, 100]"))?,
                    ),
                    None => (rest, 1.0),
                };
                if file.is_empty() {
                    return Err(bad("replay: needs a file"));
                }
                Ok(SourceSpec::Replay {
                    file: file.into(),
                    speed,
                })
            }
            "qtm" => {
                let (host, port) = host_port(rest, QTM_PORT).map_err(|w| bad(&w))?;
                Ok(SourceSpec::Qtm { host, port })
            }
            "osc" => Ok(SourceSpec::Osc {
                port: rest
                    .parse()
                    .map_err(|_| bad("osc:PORT needs a UDP port number"))?,
            }),
            _ => Err(bad(
                "unknown source kind (replay:FILE[@SPEED], qtm:HOST[:PORT], osc:PORT)",
            )),
        }
    }

    /// Opens the source (connects, reads its labels).
    pub fn open(&self, load: &LoadOptions) -> Result<Box<dyn Source>> {
        Ok(match self {
            SourceSpec::Replay { file, speed } => Box::new(Replay::open(file, *speed, load)?),
            SourceSpec::Qtm { host, port } => {
                Box::new(crate::live::qtm::QtmSource::connect(host, *port)?)
            }
            SourceSpec::Osc { port } => Box::new(crate::live::osc::OscSource::bind(*port)?),
        })
    }
}

/// `HOST[:PORT]` with a default port.
pub fn host_port(text: &str, default: u16) -> std::result::Result<(String, u16), String> {
    match text.rsplit_once(':') {
        Some((h, p)) if !h.is_empty() => p
            .parse::<u16>()
            .map(|p| (h.to_string(), p))
            .map_err(|_| format!("`{p}` is not a port number")),
        _ if text.is_empty() => Err("needs a host".into()),
        _ => Ok((text.to_string(), default)),
    }
}

/// A take read from a file (not gap-filled: a gap is a missing marker, as live) and replayed
/// at its own rate × speed, frame k due at k / (fps · speed) after the first.
pub struct Replay {
    motion: Motion,
    header: Header,
    speed: f64,
    next: usize,
    start: Option<Instant>,
}

impl Replay {
    pub fn open(file: &std::path::Path, speed: f64, load: &LoadOptions) -> Result<Replay> {
        let motion = crate::mocap::load(file, load)?;
        Ok(Replay {
            header: Header {
                labels: motion.labels.clone(),
                skeleton: motion.skeleton.clone(),
                fps: motion.fps * speed,
            },
            motion,
            speed,
            next: 0,
            start: None,
        })
    }

    /// The take as read.
    pub fn motion(&self) -> &Motion {
        &self.motion
    }

    /// Frame `t` of `motion`: every label's position (NaN where missing).
    pub fn frame_of(motion: &Motion, t: usize) -> Vec<[f64; 3]> {
        (0..motion.markers())
            .map(|k| motion.trajectory(k)[t])
            .collect()
    }
}

impl Source for Replay {
    fn header(&self) -> &Header {
        &self.header
    }

    fn next(&mut self) -> Result<Option<Frame>> {
        if self.next >= self.motion.frames {
            return Ok(None);
        }
        let start = *self.start.get_or_insert_with(Instant::now);
        let t = self.next;
        let due = start + Duration::from_secs_f64(t as f64 / self.header.fps);
        sleep_until(due);
        self.next += 1;
        Ok(Some(Frame {
            index: t as u64,
            // Real time: the hold time and the target's velocity are the arm's, not the take's.
            time_s: t as f64 / self.header.fps,
            markers: Replay::frame_of(&self.motion, t),
            arrival: Instant::now(),
        }))
    }

    fn reconnect(&mut self) -> Result<()> {
        Err(Error::net(self.name(), "a replay does not reconnect"))
    }

    fn name(&self) -> String {
        format!("replay:{}@{}", self.motion.source.display(), self.speed)
    }
}

/// Sleeps until `due`: the OS's sleep to within 200 µs of it, then a short spin (the OS wakes
/// a thread up to ~100 µs late; a 2 ms control cycle wants better).
pub fn sleep_until(due: Instant) {
    const SPIN: Duration = Duration::from_micros(200);
    let now = Instant::now();
    if due > now + SPIN {
        std::thread::sleep(due - now - SPIN);
    }
    while Instant::now() < due {
        std::hint::spin_loop();
    }
}
