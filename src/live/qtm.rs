//! Qualisys Track Manager's real-time protocol (§17), little-endian, TCP port 22223: a client
//! source and a test double that streams a take the way QTM does.
//!
//! A packet is `u32 size` (the header's 8 bytes included) and `u32 type` (0 error, 1 command,
//! 2 XML, 3 data, 4 no more data, 6 event), then its payload. The client reads the server's
//! welcome, sends `Version 1.22`, `GetParameters General 3D` (the frequency and the labels,
//! `<The_3D><Label><Name>`) and `StreamFrames AllFrames 3D`; a data packet is `i64` timestamp
//! (µs), `u32` frame, `u32` component count, then components of `u32` size, `u32` type; the 3D
//! component (type 1) has `u32` markers, `u16` 2D drop rate, `u16` out-of-sync rate and three
//! `f32` per marker in mm (NaN: not seen). Sources: qualisys/Real-Time-Protocol-Documentation
//! and the qualisys_cpp_sdk (RTPacket.cpp).

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::{Duration, Instant};

use crate::error::{Error, Result};
use crate::live::source::{Frame, Header, Source};
use crate::mocap::Motion;

pub const ERROR: u32 = 0;
pub const COMMAND: u32 = 1;
pub const XML: u32 = 2;
pub const DATA: u32 = 3;
pub const NO_MORE_DATA: u32 = 4;
pub const EVENT: u32 = 6;
/// The 3D component of a data packet.
pub const COMPONENT_3D: u32 = 1;
/// The protocol version asked for.
pub const VERSION: &str = "1.22";
/// The largest packet accepted, bytes (a 3D frame of 10,000 markers is 120 kB).
pub const MAX_PACKET: usize = 16 << 20;

/// One packet: its type and payload.
pub fn write_packet(w: &mut impl Write, kind: u32, payload: &[u8]) -> std::io::Result<()> {
    let mut buf = Vec::with_capacity(8 + payload.len());
    buf.extend_from_slice(&(8 + payload.len() as u32).to_le_bytes());
    buf.extend_from_slice(&kind.to_le_bytes());
    buf.extend_from_slice(payload);
    w.write_all(&buf)
}

/// A command or text packet's payload: the text and its terminating NUL.
pub fn text(s: &str) -> Vec<u8> {
    let mut v = s.as_bytes().to_vec();
    v.push(0);
    v
}

/// Reads one packet: (type, payload).
pub fn read_packet(r: &mut impl Read) -> std::io::Result<(u32, Vec<u8>)> {
    let mut head = [0u8; 8];
    r.read_exact(&mut head)?;
    let size = u32::from_le_bytes(head[0..4].try_into().unwrap()) as usize;
    let kind = u32::from_le_bytes(head[4..8].try_into().unwrap());
    if !(8..=MAX_PACKET).contains(&size) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("packet size {size} outside 8 … {MAX_PACKET} bytes"),
        ));
    }
    let mut payload = vec![0u8; size - 8];
    r.read_exact(&mut payload)?;
    Ok((kind, payload))
}

/// A packet's text (up to its NUL).
pub fn payload_text(p: &[u8]) -> String {
    let end = p.iter().position(|&b| b == 0).unwrap_or(p.len());
    String::from_utf8_lossy(&p[..end]).into_owned()
}

/// A 3D data packet's payload for one frame: positions in mm, NaN where missing.
pub fn data_3d(timestamp_us: i64, frame: u32, markers_mm: &[[f32; 3]]) -> Vec<u8> {
    let comp = 8 + 8 + 12 * markers_mm.len();
    let mut v = Vec::with_capacity(16 + comp);
    v.extend_from_slice(&timestamp_us.to_le_bytes());
    v.extend_from_slice(&frame.to_le_bytes());
    v.extend_from_slice(&1u32.to_le_bytes());
    v.extend_from_slice(&(comp as u32).to_le_bytes());
    v.extend_from_slice(&COMPONENT_3D.to_le_bytes());
    v.extend_from_slice(&(markers_mm.len() as u32).to_le_bytes());
    v.extend_from_slice(&0u16.to_le_bytes());
    v.extend_from_slice(&0u16.to_le_bytes());
    for m in markers_mm {
        for c in m {
            v.extend_from_slice(&c.to_le_bytes());
        }
    }
    v
}

/// A data packet's timestamp (µs), frame number and 3D markers (mm; `None` when the packet has
/// no 3D component).
pub type DataFrame = (i64, u32, Option<Vec<[f32; 3]>>);

/// A data packet's [`DataFrame`].
pub fn parse_data(p: &[u8]) -> std::result::Result<DataFrame, String> {
    let u32_at = |o: usize| -> std::result::Result<u32, String> {
        p.get(o..o + 4)
            .map(|b| u32::from_le_bytes(b.try_into().unwrap()))
            .ok_or_else(|| format!("data packet cut at byte {o}"))
    };
    let ts = p
        .get(0..8)
        .map(|b| i64::from_le_bytes(b.try_into().unwrap()))
        .ok_or("data packet shorter than its timestamp")?;
    let frame = u32_at(8)?;
    let count = u32_at(12)?;
    let mut o = 16;
    for _ in 0..count {
        let size = u32_at(o)? as usize;
        let kind = u32_at(o + 4)?;
        if size < 8 || o + size > p.len() {
            return Err(format!(
                "component of {size} bytes at byte {o} overruns the packet"
            ));
        }
        if kind == COMPONENT_3D {
            let n = u32_at(o + 8)? as usize;
            let start = o + 16;
            if start + 12 * n > o + size {
                return Err(format!(
                    "3D component says {n} markers but has {size} bytes"
                ));
            }
            let mut out = Vec::with_capacity(n);
            for k in 0..n {
                let f = |c: usize| {
                    let b = start + 12 * k + 4 * c;
                    f32::from_le_bytes(p[b..b + 4].try_into().unwrap())
                };
                out.push([f(0), f(1), f(2)]);
            }
            return Ok((ts, frame, Some(out)));
        }
        o += size;
    }
    Ok((ts, frame, None))
}

/// The labels and frequency of a `GetParameters General 3D` reply.
pub fn parse_parameters(xml: &str) -> std::result::Result<(Vec<String>, f64), String> {
    let doc = roxmltree::Document::parse(xml).map_err(|e| format!("parameters XML: {e}"))?;
    let fps = doc
        .descendants()
        .find(|n| n.has_tag_name("General"))
        .and_then(|g| g.children().find(|n| n.has_tag_name("Frequency")))
        .and_then(|f| f.text())
        .and_then(|t| t.trim().parse::<f64>().ok())
        .filter(|f| f.is_finite() && *f > 0.0)
        .ok_or("parameters XML: no positive <General><Frequency>")?;
    let the_3d = doc
        .descendants()
        .find(|n| n.has_tag_name("The_3D"))
        .ok_or("parameters XML: no <The_3D> (is 3D tracking on?)")?;
    let labels = the_3d
        .children()
        .filter(|n| n.has_tag_name("Label"))
        .filter_map(|l| l.children().find(|n| n.has_tag_name("Name")))
        .map(|n| n.text().unwrap_or("").trim().to_string())
        .collect::<Vec<_>>();
    if labels.is_empty() {
        return Err(
            "parameters XML: <The_3D> has no labels (label the trajectories in QTM)".into(),
        );
    }
    Ok((labels, fps))
}

/// The parameters XML a QTM sends for `labels` at `fps`.
pub fn parameters_xml(labels: &[String], fps: f64) -> String {
    let mut x = format!(
        "<QTM_Parameters_Ver_1.22><General><Frequency>{fps}</Frequency></General><The_3D>\
         <AxisUpwards>+Z</AxisUpwards><Label_Count>{}</Label_Count>",
        labels.len()
    );
    for l in labels {
        let esc = l
            .replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;");
        x.push_str(&format!(
            "<Label><Name>{esc}</Name><RGBColor>255</RGBColor></Label>"
        ));
    }
    x.push_str("</The_3D></QTM_Parameters_Ver_1.22>");
    x
}

/// A QTM real-time client: the source `qtm:HOST[:PORT]`.
pub struct QtmSource {
    host: String,
    port: u16,
    stream: TcpStream,
    header: Header,
    first_ts: Option<i64>,
}

/// How long the client waits for a reply or a frame before it calls the server lost.
pub const READ_TIMEOUT: Duration = Duration::from_secs(2);

impl QtmSource {
    pub fn connect(host: &str, port: u16) -> Result<QtmSource> {
        let peer = format!("qtm:{host}:{port}");
        let (stream, header) = Self::handshake(host, port).map_err(|e| Error::net(&peer, e))?;
        Ok(QtmSource {
            host: host.into(),
            port,
            stream,
            header,
            first_ts: None,
        })
    }

    fn handshake(host: &str, port: u16) -> std::result::Result<(TcpStream, Header), String> {
        let addr = std::net::ToSocketAddrs::to_socket_addrs(&(host, port))
            .map_err(|e| format!("cannot resolve: {e}"))?
            .next()
            .ok_or("no address")?;
        let mut s = TcpStream::connect_timeout(&addr, READ_TIMEOUT).map_err(|e| {
            format!("cannot connect: {e} (is QTM running with real-time output on?)")
        })?;
        s.set_nodelay(true).map_err(|e| e.to_string())?;
        s.set_read_timeout(Some(READ_TIMEOUT))
            .map_err(|e| e.to_string())?;
        let io = |e: std::io::Error| format!("during the handshake: {e}");
        let (kind, p) = read_packet(&mut s).map_err(io)?;
        if kind != COMMAND || !payload_text(&p).contains("QTM RT Interface connected") {
            return Err(format!(
                "not a QTM real-time server (its first packet: type {kind}, `{}`)",
                crate::error::cut(&payload_text(&p))
            ));
        }
        let mut ask = |cmd: &str, want: u32| -> std::result::Result<Vec<u8>, String> {
            write_packet(&mut s, COMMAND, &text(cmd)).map_err(io)?;
            let (kind, p) = read_packet(&mut s).map_err(io)?;
            if kind == ERROR || kind != want {
                return Err(format!(
                    "`{cmd}` answered `{}`",
                    crate::error::cut(&payload_text(&p))
                ));
            }
            Ok(p)
        };
        ask(&format!("Version {VERSION}"), COMMAND)?;
        let xml = payload_text(&ask("GetParameters General 3D", XML)?);
        let (labels, fps) = parse_parameters(&xml)?;
        write_packet(&mut s, COMMAND, &text("StreamFrames AllFrames 3D")).map_err(io)?;
        Ok((
            s,
            Header {
                labels,
                skeleton: None,
                fps,
            },
        ))
    }
}

impl Source for QtmSource {
    fn header(&self) -> &Header {
        &self.header
    }

    fn next(&mut self) -> Result<Option<Frame>> {
        let peer = self.name();
        loop {
            let (kind, p) = read_packet(&mut self.stream).map_err(|e| Error::net(&peer, e))?;
            let arrival = Instant::now();
            match kind {
                DATA => {
                    let (ts, frame, markers) = parse_data(&p).map_err(|e| Error::net(&peer, e))?;
                    let Some(markers) = markers else { continue };
                    if markers.len() != self.header.labels.len() {
                        return Err(Error::net(
                            &peer,
                            format!(
                                "a frame has {} markers, the parameters {} labels",
                                markers.len(),
                                self.header.labels.len()
                            ),
                        ));
                    }
                    let first = *self.first_ts.get_or_insert(ts);
                    return Ok(Some(Frame {
                        index: u64::from(frame),
                        time_s: (ts - first) as f64 * 1e-6,
                        markers: markers
                            .iter()
                            .map(|m| {
                                m.map(|c| {
                                    if c.is_finite() {
                                        f64::from(c) * 1e-3
                                    } else {
                                        f64::NAN
                                    }
                                })
                            })
                            .collect(),
                        arrival,
                    }));
                }
                NO_MORE_DATA => return Ok(None),
                ERROR => {
                    return Err(Error::net(
                        &peer,
                        format!("server error: {}", payload_text(&p)),
                    ))
                }
                _ => continue,
            }
        }
    }

    fn reconnect(&mut self) -> Result<()> {
        let (stream, header) =
            Self::handshake(&self.host, self.port).map_err(|e| Error::net(self.name(), e))?;
        if header.labels != self.header.labels {
            return Err(Error::net(
                self.name(),
                "reconnected, but the labels changed; restart live to match them again",
            ));
        }
        self.stream = stream;
        Ok(())
    }

    fn name(&self) -> String {
        format!("qtm:{}:{}", self.host, self.port)
    }
}

/// What the test double does.
#[derive(Debug, Clone, Default)]
pub struct FakeQtmOptions {
    /// Rate × this (1: the take's own rate).
    pub speed: f64,
    /// Drop the connection once, after this many frames (a reconnect test).
    pub drop_after: Option<u64>,
}

/// A QTM test double on `listener`: answers the handshake with `motion`'s labels and rate and
/// streams its frames in real time (mm, NaN where missing) from the first `StreamFrames`; the
/// clock runs on while a client is away, as a live system's does, so a reconnecting client
/// misses the frames in between. Serves clients one after another until the take ends.
pub fn serve(listener: TcpListener, motion: Motion, opts: FakeQtmOptions) -> std::io::Result<()> {
    let speed = if opts.speed > 0.0 { opts.speed } else { 1.0 };
    let fps = motion.fps * speed;
    let mut start: Option<Instant> = None;
    let mut dropped = false;
    let mut sent = 0u64;
    loop {
        let (mut s, _) = listener.accept()?;
        s.set_nodelay(true)?;
        write_packet(&mut s, COMMAND, &text("QTM RT Interface connected"))?;
        let streaming = loop {
            let (kind, p) = match read_packet(&mut s) {
                Ok(x) => x,
                Err(_) => break false,
            };
            if kind != COMMAND {
                continue;
            }
            let cmd = payload_text(&p);
            if cmd.starts_with("Version") {
                write_packet(&mut s, COMMAND, &text(&format!("Version set to {VERSION}")))?;
            } else if cmd.starts_with("GetParameters") {
                write_packet(&mut s, XML, &text(&parameters_xml(&motion.labels, fps)))?;
            } else if cmd.starts_with("StreamFrames") {
                break true;
            } else {
                write_packet(&mut s, ERROR, &text("Parse error"))?;
            }
        };
        if !streaming {
            continue;
        }
        let t0 = *start.get_or_insert_with(Instant::now);
        let mut markers = vec![[0f32; 3]; motion.markers()];
        loop {
            let t = (t0.elapsed().as_secs_f64() * fps) as usize;
            if t >= motion.frames {
                let _ = write_packet(&mut s, NO_MORE_DATA, &[]);
                return Ok(());
            }
            if opts.drop_after.is_some_and(|n| sent >= n) && !dropped {
                dropped = true;
                break;
            }
            for (k, m) in markers.iter_mut().enumerate() {
                let p = motion.trajectory(k)[t];
                *m = p.map(|c| (c * 1e3) as f32);
            }
            let ts = (t as f64 / fps * 1e6) as i64;
            if write_packet(&mut s, DATA, &data_3d(ts, t as u32, &markers)).is_err() {
                break;
            }
            sent += 1;
            crate::live::source::sleep_until(t0 + Duration::from_secs_f64((t + 1) as f64 / fps));
        }
    }
}

/// Starts [`serve`] on a thread at `addr` (port 0: any free one); returns the bound address.
pub fn spawn(
    addr: &str,
    motion: Motion,
    opts: FakeQtmOptions,
) -> std::io::Result<(SocketAddr, std::thread::JoinHandle<std::io::Result<()>>)> {
    let listener = TcpListener::bind(addr)?;
    let local = listener.local_addr()?;
    Ok((
        local,
        std::thread::spawn(move || serve(listener, motion, opts)),
    ))
}
