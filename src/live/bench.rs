//! `bench --live` (§17): the per-cycle cost of the live path, without the network: a take's
//! frames fed as a source would, at the take's rate, into the mapping and the limiter at a
//! control rate, every cycle timed.

use std::time::Instant;

use serde::Serialize;

use crate::error::Result;
use crate::live::limiter::Limiter;
use crate::live::mapping::{Applied, Mapping};
use crate::live::run::Spread;
use crate::live::source::Replay;
use crate::mocap::Motion;

/// What [`bench`] measured.
#[derive(Debug, Clone, Serialize)]
pub struct LiveBench {
    pub frames: usize,
    pub cycles: usize,
    pub rate_hz: f64,
    /// Mapping one frame (markers → θ̂).
    pub mapping: Spread,
    /// One limiter cycle (plan, floor and self-collision checks of the stop).
    pub limiter: Spread,
    /// A cycle with a new frame: mapping + limiter.
    pub frame_cycle: Spread,
}

/// Times the mapping and the limiter over `motion`'s frames (as read: gaps are missing
/// markers) at `rate_hz`, with `reps` passes after a warm-up (the spreads pool them).
pub fn bench(mapping: &Mapping, motion: &Motion, rate_hz: f64, reps: usize) -> Result<LiveBench> {
    let m = mapping.robot.dof();
    let (mut map_t, mut lim_t, mut frame_t) = (vec![], vec![], vec![]);
    let mut cycles = 0;
    for rep in 0..=reps {
        let mut bound = mapping.bind(&motion.labels, motion.skeleton.clone(), motion.fps)?;
        let home: Vec<f64> = mapping.robot.joints.iter().map(|j| j.home).collect();
        let mut lim = Limiter::new(&mapping.robot, rate_hz, 1.0, mapping.floor, &home)?;
        let (mut target, mut prev) = (vec![0.0; m], vec![f64::NAN; m]);
        let mut vel = vec![0.0; m];
        let mut have = false;
        let n = (motion.frames as f64 / motion.fps * rate_hz) as usize;
        let mut next = 0;
        for k in 0..n {
            let now = k as f64 / rate_hz;
            let t0 = Instant::now();
            let mut mapped = false;
            while next < motion.frames && next as f64 / motion.fps <= now {
                let frame = Replay::frame_of(motion, next);
                if let Applied::Mapped { .. } =
                    bound.apply(&frame, next as f64 / motion.fps, &mut target)
                {
                    for i in 0..m {
                        vel[i] = if prev[i].is_nan() {
                            0.0
                        } else {
                            (target[i] - prev[i]) * motion.fps
                        };
                    }
                    prev.copy_from_slice(&target);
                    have = true;
                    mapped = true;
                }
                next += 1;
            }
            let t1 = Instant::now();
            lim.step(have.then_some((&target[..], &vel[..])));
            let t2 = Instant::now();
            if rep > 0 {
                lim_t.push((t2 - t1).as_secs_f64());
                if mapped {
                    map_t.push((t1 - t0).as_secs_f64());
                    frame_t.push((t2 - t0).as_secs_f64());
                }
                cycles += 1;
            }
        }
    }
    Ok(LiveBench {
        frames: motion.frames,
        cycles,
        rate_hz,
        mapping: Spread::of(map_t),
        limiter: Spread::of(lim_t),
        frame_cycle: Spread::of(frame_t),
    })
}

impl LiveBench {
    pub fn text(&self) -> String {
        let us = |s: &Spread| {
            format!(
                "p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
                s.p50_ms * 1e3,
                s.p99_ms * 1e3,
                s.max_ms * 1e3
            )
        };
        format!(
            "live path, {} frames, {} cycles at {} Hz (no network):\n  mapping a frame:        {}\n  limiter cycle:          {}\n  mapping + limiter:      {}\n",
            self.frames,
            self.cycles,
            self.rate_hz,
            us(&self.mapping),
            us(&self.limiter),
            us(&self.frame_cycle)
        )
    }
}
