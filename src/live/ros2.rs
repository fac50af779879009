//! `--sink ros2:TOPIC` (§17, the `ros2` feature): every command as a `sensor_msgs/JointState`
//! (names, positions, velocities; `header.stamp` the send time) on a ROS 2 topic, through
//! `ros2-client` (Atostek, pure Rust over RustDDS): no ROS installation is needed to build or
//! run it, and ROS 2 nodes on the same DDS domain (`ROS_DOMAIN_ID`, default 0) receive it.

use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::live::sink::{Command, Sink};

/// `builtin_interfaces/Time`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `sensor_msgs/JointState`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// The ROS 2 JointState sink.
pub struct Ros2Sink {
    topic: String,
    names: Vec<String>,
    publisher: Publisher<JointState>,
    // Kept alive while publishing.
    _node: Node,
    _context: Context,
}

impl Ros2Sink {
    /// A node `mocap_retarget_live` publishing on `topic` (absolute, e.g. `/joint_states`).
    pub fn create(topic: &str, joints: &[String]) -> Result<Ros2Sink> {
        let peer = format!("ros2:{topic}");
        let err = |e: &dyn std::fmt::Debug| Error::net(&peer, format!("{e:?}"));
        let context = Context::new().map_err(|e| err(&e))?;
        let mut node = context
            .new_node(
                NodeName::new("/", "mocap_retarget_live").map_err(|e| err(&e))?,
                NodeOptions::new(),
            )
            .map_err(|e| err(&e))?;
        let (ns, base) = match topic.rsplit_once('/') {
            Some((ns, base)) if !base.is_empty() => (if ns.is_empty() { "/" } else { ns }, base),
            _ => {
                return Err(Error::net(
                    &peer,
                    "the topic must be absolute, e.g. /joint_states",
                ))
            }
        };
        let t = node
            .create_topic(
                &Name::new(ns, base).map_err(|e| err(&e))?,
                MessageTypeName::new("sensor_msgs", "JointState"),
                &ros2_client::DEFAULT_PUBLISHER_QOS,
            )
            .map_err(|e| err(&e))?;
        let publisher = node.create_publisher(&t, None).map_err(|e| err(&e))?;
        Ok(Ros2Sink {
            topic: topic.into(),
            names: joints.to_vec(),
            publisher,
            _node: node,
            _context: context,
        })
    }
}

impl Sink for Ros2Sink {
    fn send(&mut self, c: &Command) -> std::io::Result<()> {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        let msg = JointState {
            header: Header {
                stamp: Time {
                    sec: now.as_secs() as i32,
                    nanosec: now.subsec_nanos(),
                },
                frame_id: String::new(),
            },
            name: self.names.clone(),
            position: c.positions.to_vec(),
            velocity: c.velocities.to_vec(),
            effort: Vec::new(),
        };
        self.publisher
            .publish(msg)
            .map_err(|e| std::io::Error::other(format!("{e:?}")))
    }
    fn reconnect(&mut self) -> Result<Option<Vec<f64>>> {
        Ok(None)
    }
    fn close(&mut self) -> Result<()> {
        Ok(())
    }
    fn name(&self) -> String {
        format!("ros2:{}", self.topic)
    }
}
