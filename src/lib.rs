//! mocap-retarget: map human motion capture onto a robot arm.
//!
//! The data flow is one-way: [`mocap`] reads and reduces a recording to per-frame features,
//! [`robot`] describes the arm, [`fitness`] defines the numbers a weight matrix W is judged
//! by, [`backend`] evaluates whole populations (CPU reference, fast CPU, GPU), [`optim`] holds
//! the optimisers behind one ask/tell seam and the driver that runs them, and [`playback`]
//! simulates the result in rapier3d. [`io`] has the file helpers every writer uses.

pub mod choice;
pub mod compare;
pub mod error;
pub mod experiment;
pub mod export;
pub mod feasibility;
pub mod mocap;
pub mod robot;

pub use error::{Error, Result};
pub mod backend;
pub mod bench;
pub mod fitness;
pub mod gradient;
pub mod io;
pub mod live;
pub mod optim;
pub mod parallel;
pub mod play;
pub mod playback;
pub mod report;
pub mod results;
pub mod retarget;
pub mod run;
pub mod spec;
pub mod vec3;
