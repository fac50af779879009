//! Contract: the `cpu` backend (f32, SIMD, threads) returns the same fitness as `cpu-ref`
//! (f64, the definition) within 1e-4 relative, for every fitness function and velocity
//! variant, on real fixture motions, and ranks the population the same way at the top.
//!
//! The checks are every backend's: `backend_suite!(cpu, …)` instantiates tests/common/suite.rs
//! for `cpu` (also a 7-joint robot, a motion longer than 10,000 frames, +∞ for non-finite
//! fitness, G and the §13 gradients against `cpu-ref`); a failure reads `cpu::CHECK`.

mod common;

use common::suite::backend_suite;
use mocap_retarget::backend::{cpu::Cpu, Backend};
use mocap_retarget::fitness::Problem;

fn new_cpu(problem: &Problem) -> Box<dyn Backend> {
    Box::new(Cpu::new(problem).unwrap())
}

backend_suite!(cpu, new_cpu);
