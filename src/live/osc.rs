//! OSC over UDP as a live source (§17): plain markers (`/mocap/marker label x y z` in metres,
//! z-up, then `/mocap/frame n` to end the frame) or a VMC skeleton (`/VMC/Ext/Root/Pos` and
//! `/VMC/Ext/Bone/Pos name px py pz qx qy qz qw`, each bone relative to its parent in Unity's
//! left-handed y-up frame; a bundle is a frame). The first complete frame gives the labels,
//! matched once; later frames are matched to them by name. The preset marker sets name Unity's
//! bones among their skeleton forms (§2.1), so `full20`, `arm6`, … bind to a VMC stream.

use std::collections::HashMap;
use std::net::UdpSocket;
use std::time::{Duration, Instant};

use rosc::{OscMessage, OscPacket, OscType};

use crate::error::{Error, Result};
use crate::live::source::{Frame, Header, Source};

/// How long the source waits for a datagram before it calls the sender lost.
pub const SILENCE: Duration = Duration::from_secs(2);

/// The humanoid bones of Unity that VMC names and the presets use (the middle finger's first
/// bone ends the hand), each with its parent (the first of the list present
/// in the frame: UpperChest is optional, the chest takes its place).
const VMC_PARENTS: &[(&str, &[&str])] = &[
    ("Hips", &[]),
    ("Spine", &["Hips"]),
    ("Chest", &["Spine"]),
    ("UpperChest", &["Chest"]),
    ("Neck", &["UpperChest", "Chest"]),
    ("Head", &["Neck"]),
    ("LeftShoulder", &["UpperChest", "Chest"]),
    ("LeftUpperArm", &["LeftShoulder"]),
    ("LeftLowerArm", &["LeftUpperArm"]),
    ("LeftHand", &["LeftLowerArm"]),
    ("RightShoulder", &["UpperChest", "Chest"]),
    ("RightUpperArm", &["RightShoulder"]),
    ("RightLowerArm", &["RightUpperArm"]),
    ("RightHand", &["RightLowerArm"]),
    ("LeftMiddleProximal", &["LeftHand"]),
    ("RightMiddleProximal", &["RightHand"]),
    ("LeftUpperLeg", &["Hips"]),
    ("LeftLowerLeg", &["LeftUpperLeg"]),
    ("LeftFoot", &["LeftLowerLeg"]),
    ("LeftToes", &["LeftFoot"]),
    ("RightUpperLeg", &["Hips"]),
    ("RightLowerLeg", &["RightUpperLeg"]),
    ("RightFoot", &["RightLowerLeg"]),
    ("RightToes", &["RightFoot"]),
];

type Quat = [f64; 4]; // x, y, z, w

fn qmul(a: Quat, b: Quat) -> Quat {
    let [ax, ay, az, aw] = a;
    let [bx, by, bz, bw] = b;
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

fn qrot(q: Quat, v: [f64; 3]) -> [f64; 3] {
    let p = qmul(
        qmul(q, [v[0], v[1], v[2], 0.0]),
        [-q[0], -q[1], -q[2], q[3]],
    );
    [p[0], p[1], p[2]]
}

/// Global positions of VMC bones (Unity frame) from the root pose and local bone poses.
pub fn vmc_globals(
    root: ([f64; 3], Quat),
    bones: &HashMap<String, ([f64; 3], Quat)>,
) -> Vec<(String, [f64; 3], Option<String>)> {
    let mut global: HashMap<&str, ([f64; 3], Quat)> = HashMap::new();
    let mut out = Vec::new();
    for (name, parents) in VMC_PARENTS {
        let Some(&(p, r)) = bones.get(*name) else {
            continue;
        };
        let parent = parents.iter().find(|n| global.contains_key(**n)).copied();
        let (pp, pr) = parent.map_or(root, |n| global[n]);
        let pos = qrot(pr, p);
        let g = (
            [pp[0] + pos[0], pp[1] + pos[1], pp[2] + pos[2]],
            qmul(pr, r),
        );
        global.insert(name, g);
        out.push((name.to_string(), g.0, parent.map(str::to_string)));
    }
    out
}

/// Unity's left-handed y-up to this program's right-handed z-up: (x, y, z) → (x, z, y).
pub fn unity_to_z_up(p: [f64; 3]) -> [f64; 3] {
    [p[0], p[2], p[1]]
}

fn floats(args: &[OscType]) -> Option<Vec<f64>> {
    args.iter()
        .map(|a| match a {
            OscType::Float(f) => Some(f64::from(*f)),
            OscType::Double(d) => Some(*d),
            OscType::Int(i) => Some(f64::from(*i)),
            _ => None,
        })
        .collect()
}

/// What the decoder has gathered of the frame under way.
#[derive(Default)]
struct Pending {
    markers: Vec<(String, [f64; 3])>,
    root: Option<([f64; 3], Quat)>,
    bones: HashMap<String, ([f64; 3], Quat)>,
}

/// A decoded frame: labels, positions (z-up, m) and, for VMC, parents.
type Decoded = Vec<(String, [f64; 3], Option<String>)>;

impl Pending {
    /// Takes one message; a frame when it ends one.
    fn message(&mut self, m: &OscMessage) -> Option<Decoded> {
        match m.addr.as_str() {
            "/mocap/marker" => {
                if let [OscType::String(l), rest @ ..] = m.args.as_slice() {
                    if let Some(v) = floats(rest).filter(|v| v.len() == 3) {
                        self.markers.push((l.clone(), [v[0], v[1], v[2]]));
                    }
                }
                None
            }
            "/mocap/frame" => {
                let f = std::mem::take(&mut self.markers);
                Some(f.into_iter().map(|(l, p)| (l, p, None)).collect())
            }
            "/VMC/Ext/Root/Pos" | "/VMC/Ext/Bone/Pos" => {
                if let [OscType::String(name), rest @ ..] = m.args.as_slice() {
                    if let Some(v) = floats(rest).filter(|v| v.len() >= 7) {
                        let pose = ([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]]);
                        if m.addr.ends_with("Root/Pos") {
                            self.root = Some(pose);
                        } else {
                            self.bones.insert(name.clone(), pose);
                        }
                    }
                }
                None
            }
            _ => None,
        }
    }

    /// The end of a bundle: a VMC frame when bones came in it.
    fn bundle_end(&mut self) -> Option<Decoded> {
        if self.bones.is_empty() {
            return None;
        }
        let root = self.root.take().unwrap_or(([0.0; 3], [0.0, 0.0, 0.0, 1.0]));
        let bones = std::mem::take(&mut self.bones);
        Some(
            vmc_globals(root, &bones)
                .into_iter()
                .map(|(n, p, parent)| (n, unity_to_z_up(p), parent))
                .collect(),
        )
    }

    fn packet(&mut self, p: &OscPacket, out: &mut Vec<Decoded>) {
        match p {
            OscPacket::Message(m) => out.extend(self.message(m)),
            OscPacket::Bundle(b) => {
                for c in &b.content {
                    self.packet(c, out);
                }
                out.extend(self.bundle_end());
            }
        }
    }
}

/// The source `osc:PORT`.
pub struct OscSource {
    port: u16,
    socket: UdpSocket,
    header: Header,
    index: HashMap<String, usize>,
    pending: Pending,
    queue: std::collections::VecDeque<Decoded>,
    count: u64,
    start: Instant,
}

impl OscSource {
    /// Listens on `port` and waits (up to [`SILENCE`] × 5) for the first frame, whose labels
    /// the stream then keeps.
    pub fn bind(port: u16) -> Result<OscSource> {
        let peer = format!("osc:{port}");
        let socket = UdpSocket::bind(("0.0.0.0", port)).map_err(|e| Error::net(&peer, e))?;
        socket
            .set_read_timeout(Some(SILENCE))
            .map_err(|e| Error::net(&peer, e))?;
        let mut s = OscSource {
            port,
            socket,
            header: Header {
                labels: vec![],
                skeleton: None,
                fps: 0.0,
            },
            index: HashMap::new(),
            pending: Pending::default(),
            queue: Default::default(),
            count: 0,
            start: Instant::now(),
        };
        let deadline = Instant::now() + SILENCE * 5;
        let first = loop {
            if Instant::now() > deadline {
                return Err(Error::net(&peer, "no OSC frame arrived in 10 s"));
            }
            if let Some(f) = s.receive()? {
                break f;
            }
        };
        let labels: Vec<String> = first.iter().map(|(l, _, _)| l.clone()).collect();
        let index: HashMap<String, usize> = labels
            .iter()
            .enumerate()
            .map(|(i, l)| (l.clone(), i))
            .collect();
        let vmc = first.iter().any(|(_, _, p)| p.is_some());
        s.header = Header {
            skeleton: vmc.then(|| {
                first
                    .iter()
                    .map(|(_, _, p)| p.as_ref().and_then(|p| index.get(p).copied()))
                    .collect()
            }),
            labels,
            // Only the timing of the frames tells; the causal filter assumes this nominal rate.
            fps: 60.0,
        };
        s.index = index;
        s.queue.push_front(first);
        s.start = Instant::now();
        Ok(s)
    }

    /// One datagram's frames into the queue; the first of them.
    fn receive(&mut self) -> Result<Option<Decoded>> {
        if let Some(f) = self.queue.pop_front() {
            return Ok(Some(f));
        }
        let mut buf = [0u8; 65_536];
        let n = match self.socket.recv(&mut buf) {
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return Err(Error::net(self.name(), "nothing received for 2 s"))
            }
            Err(e) => return Err(Error::net(self.name(), e)),
        };
        let Ok((_, packet)) = rosc::decoder::decode_udp(&buf[..n]) else {
            return Ok(None);
        };
        let mut out = Vec::new();
        self.pending.packet(&packet, &mut out);
        self.queue.extend(out);
        Ok(self.queue.pop_front())
    }
}

impl Source for OscSource {
    fn header(&self) -> &Header {
        &self.header
    }

    fn next(&mut self) -> Result<Option<Frame>> {
        loop {
            let Some(f) = self.receive()? else { continue };
            let arrival = Instant::now();
            let mut markers = vec![[f64::NAN; 3]; self.header.labels.len()];
            for (l, p, _) in f {
                if let Some(&k) = self.index.get(&l) {
                    markers[k] = p;
                }
            }
            self.count += 1;
            return Ok(Some(Frame {
                index: self.count - 1,
                time_s: arrival.duration_since(self.start).as_secs_f64(),
                markers,
                arrival,
            }));
        }
    }

    fn reconnect(&mut self) -> Result<()> {
        Ok(())
    }

    fn name(&self) -> String {
        format!("osc:{}", self.port)
    }
}

/// The OSC packets of one marker frame (what `/mocap/marker` senders send; for tests and
/// bridges).
pub fn marker_frame(labels: &[String], positions: &[[f64; 3]], n: i32) -> Vec<Vec<u8>> {
    let mut out: Vec<Vec<u8>> = labels
        .iter()
        .zip(positions)
        .filter(|(_, p)| p.iter().all(|c| c.is_finite()))
        .map(|(l, p)| {
            let mut args = vec![OscType::String(l.clone())];
            args.extend(p.iter().map(|&c| OscType::Float(c as f32)));
            rosc::encoder::encode(&OscPacket::Message(OscMessage {
                addr: "/mocap/marker".into(),
                args,
            }))
            .unwrap_or_default()
        })
        .collect();
    out.push(
        rosc::encoder::encode(&OscPacket::Message(OscMessage {
            addr: "/mocap/frame".into(),
            args: vec![OscType::Int(n)],
        }))
        .unwrap_or_default(),
    );
    out
}
