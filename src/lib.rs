//! mocap-retarget: map human motion capture onto a robot arm.
//!
//! The data flow is one-way: [`mocap`] reads and reduces a recording to per-frame features,
//! [`robot`] describes the arm, [`fitness`] defines the numbers a weight matrix W is judged
//! by, [`backend`] evaluates whole populations (CPU reference, fast CPU, GPU), [`ga`] runs
//! the DEAP-style genetic algorithm, and [`playback`] simulates the result in rapier3d.

pub mod error;
pub mod mocap;
pub mod robot;

pub use error::{Error, Result};
pub mod backend;
pub mod fitness;
pub mod ga;
pub mod playback;
pub mod report;
