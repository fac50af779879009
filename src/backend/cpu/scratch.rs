//! The working memory of one evaluation thread: a group of individuals' W and the block's
//! positions, angles, axes and capsule ends, allocated once per thread and reused.

use super::*;

/// Individuals evaluated together, block by block, so each block of motion data is read
/// from cache once per group rather than from memory once per individual (long motions do not
/// fit in cache). Kinematic velocity and the motion term keep whole-motion positions per
/// individual: group of 1.
pub(super) const GROUP: usize = 4;

pub(super) struct Scratch {
    /// W of each group member, `w[i * L ..]`, and its per-marker velocity weights.
    pub(super) w: Vec<f32>,
    pub(super) wv: Vec<f32>,
    pub(super) totals: [f64; GROUP],
    /// Joint positions of the block, `pos[(m * 3 + c)]`; for kinematic velocity the whole
    /// motion, `full[(m * 3 + c) * padded + t]`.
    pub(super) pos: Vec<Lane>,
    /// θ̂ of the block, one lane per joint.
    pub(super) ang: Vec<Lane>,
    pub(super) full: Vec<f32>,
    /// Fused G (§10): the z axes of T_m, the capsule segment ends, G per member.
    pub(super) axes: Vec<Lane>,
    pub(super) ends: Vec<Ends>,
    pub(super) g_totals: [f64; GROUP],
}

impl Scratch {
    pub(super) fn new(d: &Data) -> Scratch {
        let full = if d.whole_motion() {
            vec![0.0; d.dof * 3 * d.padded]
        } else {
            Vec::new()
        };
        Scratch {
            w: vec![0.0; GROUP * d.genes()],
            wv: vec![0.0; GROUP * d.dof * d.n],
            totals: [0.0; GROUP],
            pos: vec![[0.0; BLOCK]; d.dof * 3],
            ang: vec![[0.0; BLOCK]; d.dof],
            full,
            axes: vec![[0.0; BLOCK]; d.dof * 3],
            ends: vec![[[[[0.0; BLOCK]; 3]; 2]; 2]; d.dof],
            g_totals: [0.0; GROUP],
        }
    }
}
