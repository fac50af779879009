//! Where live commands go (§17): a UR controller over RTDE, OSC for visualisers and music
//! software, or a CSV file of every command with its timestamps.

use std::io::Write;
use std::net::UdpSocket;
use std::path::PathBuf;

use crate::error::{Error, Result};
use crate::live::rtde::{RtdeOptions, RtdeSink};
use crate::live::source::host_port;

/// One command as the sinks receive it.
#[derive(Debug, Clone, Copy)]
pub struct Command<'a> {
    /// The control cycle's number (from 0).
    pub cycle: u64,
    /// Its due time since the start, s.
    pub time_s: f64,
    pub positions: &'a [f64],
    pub velocities: &'a [f64],
    pub accelerations: &'a [f64],
    /// The newest frame the target came from, and its arrival since the start, s.
    pub frame: Option<(u64, f64)>,
    /// What the limiter did (`follow`, `hold`, `refused`, `brake`).
    pub step: &'static str,
}

/// A destination of commands. `send` failing means the connection is lost; the loop then
/// decelerates the arm and tries [`Sink::reconnect`].
pub trait Sink: Send {
    fn send(&mut self, cmd: &Command) -> std::io::Result<()>;
    /// Connects again; returns where the arm is when the sink knows (RTDE's actual_q), so the
    /// limiter starts over from there at rest.
    fn reconnect(&mut self) -> Result<Option<Vec<f64>>>;
    /// Where the arm is now, when the sink knows.
    fn actual(&self) -> Option<Vec<f64>> {
        None
    }
    /// Finishes (a file is published, a stream paused).
    fn close(&mut self) -> Result<()>;
    fn name(&self) -> String;
}

/// A `--sink` argument.
#[derive(Debug, Clone, PartialEq)]
pub enum SinkSpec {
    /// `rtde:HOST[:PORT][/SCRIPT_PORT]`.
    Rtde {
        host: String,
        port: u16,
        script_port: u16,
    },
    /// `osc:HOST:PORT`.
    Osc { host: String, port: u16 },
    /// `csv:FILE`.
    Csv { file: PathBuf },
    /// `ros2:TOPIC` (`sensor_msgs/JointState`; the `ros2` feature).
    Ros2 { topic: String },
}

impl SinkSpec {
    /// Parses `rtde:HOST[:PORT][/SCRIPT_PORT]`, `osc:HOST:PORT` or `csv:FILE`.
    pub fn parse(text: &str) -> Result<SinkSpec> {
        let bad = |why: &str| Error::param("sink", text, why.to_string());
        let (kind, rest) = text
            .split_once(':')
            .ok_or_else(|| bad("expected rtde:HOST, osc:HOST:PORT or csv:FILE"))?;
        match kind {
            "rtde" => {
                let (addr, script) = match rest.split_once('/') {
                    Some((a, s)) => (
                        a,
                        s.parse::<u16>()
                            .map_err(|_| bad("the script port after / must be a port number"))?,
                    ),
                    None => (rest, crate::live::rtde::SCRIPT_PORT),
                };
                let (host, port) = host_port(addr, crate::live::rtde::PORT).map_err(|w| bad(&w))?;
                Ok(SinkSpec::Rtde {
                    host,
                    port,
                    script_port: script,
                })
            }
            "osc" => match rest.rsplit_once(':') {
                Some((h, p)) if !h.is_empty() => Ok(SinkSpec::Osc {
                    host: h.into(),
                    port: p
                        .parse()
                        .map_err(|_| bad("osc:HOST:PORT needs a port number"))?,
                }),
                _ => Err(bad("osc:HOST:PORT needs a host and a port")),
            },
            "csv" if !rest.is_empty() => Ok(SinkSpec::Csv { file: rest.into() }),
            "ros2" if rest.starts_with('/') => Ok(SinkSpec::Ros2 { topic: rest.into() }),
            "ros2" => Err(bad(
                "ros2:TOPIC needs an absolute topic, e.g. ros2:/joint_states",
            )),
            _ => Err(bad(
                "unknown sink kind (rtde:HOST[:PORT][/SCRIPT_PORT], osc:HOST:PORT, csv:FILE, \
                 ros2:TOPIC)",
            )),
        }
    }

    /// Opens the sink for `joints` (the robot's controller names).
    pub fn open(
        &self,
        joints: &[String],
        rate_hz: f64,
        servo: (f64, f64),
    ) -> Result<Box<dyn Sink>> {
        Ok(match self {
            SinkSpec::Rtde {
                host,
                port,
                script_port,
            } => {
                if joints.len() != 6 {
                    return Err(Error::param(
                        "sink",
                        format!("rtde:{host}"),
                        format!(
                            "RTDE drives a six-joint UR arm; this robot has {} joints",
                            joints.len()
                        ),
                    ));
                }
                Box::new(RtdeSinkAdapter(RtdeSink::connect(&RtdeOptions {
                    host: host.clone(),
                    port: *port,
                    script_port: *script_port,
                    lookahead: servo.0,
                    gain: servo.1,
                    rate_hz,
                })?))
            }
            SinkSpec::Osc { host, port } => Box::new(OscSink::connect(host, *port)?),
            SinkSpec::Csv { file } => Box::new(CsvSink::create(file, joints)?),
            #[cfg(feature = "ros2")]
            SinkSpec::Ros2 { topic } => {
                Box::new(crate::live::ros2::Ros2Sink::create(topic, joints)?)
            }
            #[cfg(not(feature = "ros2"))]
            SinkSpec::Ros2 { topic } => {
                return Err(Error::param(
                    "sink",
                    format!("ros2:{topic}"),
                    "this build has no ROS 2 sink: build with `cargo build --release --features \
                     ros2` (pure Rust, no ROS installation needed)",
                ))
            }
        })
    }
}

struct RtdeSinkAdapter(RtdeSink);

impl Sink for RtdeSinkAdapter {
    fn send(&mut self, cmd: &Command) -> std::io::Result<()> {
        self.0.send(cmd.positions, cmd.cycle as i32)
    }
    fn reconnect(&mut self) -> Result<Option<Vec<f64>>> {
        self.0.reconnect()?;
        Ok(self.0.actual().map(|q| q.to_vec()))
    }
    fn actual(&self) -> Option<Vec<f64>> {
        self.0.actual().map(|q| q.to_vec())
    }
    fn close(&mut self) -> Result<()> {
        self.0.close();
        Ok(())
    }
    fn name(&self) -> String {
        self.0.name()
    }
}

/// `csv:FILE`: every command, written to `FILE.partial` and renamed to FILE when live ends,
/// so a file under the final name is always complete.
pub struct CsvSink {
    path: PathBuf,
    partial: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
}

impl CsvSink {
    pub fn create(path: &std::path::Path, joints: &[String]) -> Result<CsvSink> {
        let partial = crate::io::partial_path(path);
        let file = std::fs::File::create(&partial).map_err(|e| Error::io(&partial, e))?;
        let mut out = std::io::BufWriter::new(file);
        let mut head = vec![
            "cycle".to_string(),
            "time_s".into(),
            "frame".into(),
            "arrival_s".into(),
            "step".into(),
        ];
        for suffix in ["rad", "rad_s", "rad_s2"] {
            head.extend(joints.iter().map(|j| format!("{j}_{suffix}")));
        }
        writeln!(out, "{}", head.join(",")).map_err(|e| Error::io(&partial, e))?;
        Ok(CsvSink {
            path: path.to_path_buf(),
            partial,
            out,
        })
    }
}

impl Sink for CsvSink {
    fn send(&mut self, c: &Command) -> std::io::Result<()> {
        let (frame, arrival) = c.frame.map_or((String::new(), String::new()), |(f, a)| {
            (f.to_string(), format!("{a:.6}"))
        });
        write!(
            self.out,
            "{},{:.6},{frame},{arrival},{}",
            c.cycle, c.time_s, c.step
        )?;
        // Every digit (the shortest form that reads back to the same f64): the commands run at
        // the limits, and rounding them would put their finite differences past them.
        for x in c
            .positions
            .iter()
            .chain(c.velocities)
            .chain(c.accelerations)
        {
            write!(self.out, ",{x}")?;
        }
        writeln!(self.out)
    }
    fn reconnect(&mut self) -> Result<Option<Vec<f64>>> {
        Ok(None)
    }
    fn close(&mut self) -> Result<()> {
        self.out.flush().map_err(|e| Error::io(&self.partial, e))?;
        std::fs::rename(&self.partial, &self.path).map_err(|e| Error::io(&self.path, e))
    }
    fn name(&self) -> String {
        format!("csv:{}", self.path.display())
    }
}

/// `osc:HOST:PORT`: `/robot/joints` with M floats (rad) per command, over UDP.
pub struct OscSink {
    host: String,
    port: u16,
    socket: UdpSocket,
}

impl OscSink {
    pub fn connect(host: &str, port: u16) -> Result<OscSink> {
        let peer = format!("osc:{host}:{port}");
        let socket = UdpSocket::bind("0.0.0.0:0").map_err(|e| Error::net(&peer, e))?;
        socket
            .connect((host, port))
            .map_err(|e| Error::net(&peer, e))?;
        Ok(OscSink {
            host: host.into(),
            port,
            socket,
        })
    }
}

impl Sink for OscSink {
    fn send(&mut self, c: &Command) -> std::io::Result<()> {
        let msg = rosc::OscPacket::Message(rosc::OscMessage {
            addr: "/robot/joints".into(),
            args: c
                .positions
                .iter()
                .map(|&x| rosc::OscType::Float(x as f32))
                .collect(),
        });
        let bytes = rosc::encoder::encode(&msg)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, format!("{e:?}")))?;
        match self.socket.send(&bytes) {
            // UDP: nobody listening is not a lost connection.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => Ok(()),
            r => r.map(|_| ()),
        }
    }
    fn reconnect(&mut self) -> Result<Option<Vec<f64>>> {
        Ok(None)
    }
    fn close(&mut self) -> Result<()> {
        Ok(())
    }
    fn name(&self) -> String {
        format!("osc:{}:{}", self.host, self.port)
    }
}
