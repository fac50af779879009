//! Live (§17): a mocap stream in, robot commands out, frame by frame.
//!
//! [`source`] gives frames (a replayed take, [`qtm`]'s real-time protocol, [`osc`]),
//! [`mapping`] turns one frame of markers into θ̂ causally, [`limiter`] turns θ̂ into commands
//! within the arm's limits every control cycle, [`sink`] sends them ([`rtde`] to a UR
//! controller, OSC, CSV; ROS 2 with the `ros2` feature), and [`run`] is the loop that measures every frame's latency.

pub mod bench;
pub mod limiter;
pub mod mapping;
pub mod osc;
pub mod qtm;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod rtde;
pub mod run;
pub mod sink;
pub mod source;

pub use limiter::{Events, Limiter, Step};
pub use mapping::{Applied, Bound, Mapping, HOLD_S};
pub use run::{run, LiveOptions, LiveReport, Spread};
pub use sink::{Sink, SinkSpec};
pub use source::{Source, SourceSpec};
