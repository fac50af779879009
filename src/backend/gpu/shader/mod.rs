//! WGSL for the GPU evaluator: the static reduction shader, the four per-problem frames kernels
//! generated from their templates in `shaders/` (`fitness.wgsl`, `violations.wgsl`,
//! `fitness_gradient.wgsl`, `violations_gradient.wgsl`, which include `frames_common.wgsl` and
//! the violations' `segment.wgsl`), and the `#[repr(C)]` mirrors of their uniform structs.
//!
//! Each template is the kernel's WGSL: its header (what it computes, what its bindings hold),
//! its entry point and every part that does not depend on the problem. The generator fills the
//! slots (a line that is exactly `//#NAME`) with what does: the sizes, and the robot's kinematic
//! model (`robot::kinematics`, z form) baked into unrolled forward kinematics (terms that are
//! zero or ±1 are folded away here, since a shader compiler may not fold `0.0 * x`), the
//! fitness weights and the pairs, unrolled over joints and individuals, so the kernel has no
//! loop over joints or individuals, only over angle columns and markers. It works for any joint
//! count.
//!
//! One generator per kernel: `fitness.rs` (f), `violations.rs` (G), `gradient.rs` (∇f) and
//! `violation_gradient.rs` (∇G); `common.rs` holds what they share (the symbolic forward
//! kinematics, W as expressions, the rows' preamble); this file the templates, [`fill`] and the
//! uniform mirrors.

use std::fmt::Write;

use bytemuck::{Pod, Zeroable};

use crate::fitness::{JlMode, Mapping, Problem, TermWeights, VelocityMode};
use crate::mocap::features::AngleMode;

mod common;
mod fitness;
mod gradient;
mod violation_gradient;
mod violations;

use common::*;
pub use fitness::frames_kernel;
pub use gradient::{gradient_kernel, gradient_workgroup_bytes};
pub use violation_gradient::{violation_gradient_kernel, violation_gradient_workgroup_bytes};
pub use violations::violations_kernel;

/// One kernel's template in `shaders/`: WGSL in which a line `//#include FILE` stands for one
/// of [`INCLUDES`] and any other line `//#NAME` is a slot its generator fills.
#[derive(Debug, Clone, Copy)]
pub struct Template {
    /// Its file name in `shaders/`.
    pub file: &'static str,
    /// Its text.
    pub text: &'static str,
}

impl Template {
    /// The names of its slots, in the order of the text.
    pub fn slots(&self) -> Vec<&'static str> {
        self.text
            .lines()
            .filter_map(|l| l.trim_end().strip_prefix("//#"))
            .filter(|name| !name.starts_with("include "))
            .collect()
    }
}

/// The [`Template`] of `shaders/FILE`.
macro_rules! template {
    ($file:literal) => {
        Template {
            file: $file,
            text: include_str!(concat!("../../../../shaders/", $file)),
        }
    };
}

/// The fitness kernel f (§6), [`frames_kernel`].
pub const FITNESS: Template = template!("fitness.wgsl");
/// The violations kernel G (§10), [`violations_kernel`].
pub const VIOLATIONS: Template = template!("violations.wgsl");
/// The fitness gradient kernel ∇f (§13), [`gradient_kernel`].
pub const FITNESS_GRADIENT: Template = template!("fitness_gradient.wgsl");
/// The violations' gradient kernel ∇G (§13), [`violation_gradient_kernel`].
pub const VIOLATIONS_GRADIENT: Template = template!("violations_gradient.wgsl");
/// Every kernel template.
pub const TEMPLATES: [Template; 4] = [FITNESS, VIOLATIONS, FITNESS_GRADIENT, VIOLATIONS_GRADIENT];

/// What the frames kernels share (bindings, `sincos`, `locate`, `sum_frames`); not a kernel.
pub const FRAMES_COMMON_WGSL: &str = include_str!("../../../../shaders/frames_common.wgsl");
/// The segment distance of the self-collision check (§10), included by the violations kernels.
pub const SEGMENT_WGSL: &str = include_str!("../../../../shaders/segment.wgsl");
/// The files a template may include with a line `//#include FILE`, by file name.
pub const INCLUDES: [(&str, &str); 2] = [
    ("frames_common.wgsl", FRAMES_COMMON_WGSL),
    ("segment.wgsl", SEGMENT_WGSL),
];
/// The per-individual reduction over blocks (see its header for bindings).
pub const REDUCE_WGSL: &str = include_str!("../../../../shaders/reduce.wgsl");
/// Invocations per workgroup of `reduce.wgsl`.
pub const REDUCE_WORKGROUP: u32 = 256;

/// Mirror of `Params` in `frames_common.wgsl`: one dispatch of a frames kernel.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Pod, Zeroable)]
pub struct FrameParams {
    /// First individual group (of K) of the dispatch, batch-local.
    pub ind_base: u32,
    /// Global index of the dispatch's first block of frames.
    pub block_base: u32,
    /// Global frame index of the bound segment's first stored frame.
    pub seg_base: u32,
    /// Frames stored in the bound segment.
    pub seg_len: u32,
}

/// Mirror of `Params` in `reduce.wgsl`: one dispatch of the reduction.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Pod, Zeroable)]
pub struct ReduceParams {
    /// First individual of the dispatch, batch-local.
    pub ind_base: u32,
    /// Blocks per individual.
    pub blocks: u32,
    pub _pad0: u32,
    pub _pad1: u32,
}

/// The shape choices of one frames kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KernelConfig {
    /// Frames per workgroup, a power of two ≥ 2.
    pub workgroup_frames: u32,
    /// Individuals per invocation K (≥ 1): each loaded frame of motion data serves K genomes.
    pub individuals: u32,
    /// Whether W is staged in workgroup memory (else read from the genome buffer directly,
    /// for genomes too large for the device's workgroup storage).
    pub w_in_workgroup: bool,
}

impl KernelConfig {
    /// Bytes of workgroup memory the kernel declares.
    pub fn workgroup_bytes(&self, problem: &Problem) -> u64 {
        let k = self.individuals as u64;
        let red = k * self.workgroup_frames as u64;
        let w = if self.w_in_workgroup {
            k * problem.genes() as u64 + k * separate_wv(problem) as u64
        } else {
            0
        };
        4 * (red + w)
    }
}

/// `template` with its includes and its slots filled by `parts` (slot name, text), given in the
/// template's order. Every slot of the template must be given, and only those: a generator
/// that gives another is a bug, caught here and by tests/shaders.rs.
fn fill(template: &Template, parts: &[(&str, &str)]) -> String {
    let given: Vec<&str> = parts.iter().map(|(name, _)| *name).collect();
    assert_eq!(given, template.slots(), "the parts of {}", template.file);
    let extra: usize = parts.iter().map(|(_, text)| text.len()).sum();
    let mut out = String::with_capacity(template.text.len() + FRAMES_COMMON_WGSL.len() + extra);
    for line in template.text.lines() {
        let line = line.trim_end();
        if let Some(file) = line.strip_prefix("//#include ") {
            let (_, text) = INCLUDES
                .iter()
                .find(|(name, _)| *name == file)
                .unwrap_or_else(|| panic!("{}: no shader {file} to include", template.file));
            out.push_str(text.trim_end_matches('\n'));
        } else if let Some((_, text)) = line
            .strip_prefix("//#")
            .and_then(|name| parts.iter().find(|(n, _)| *n == name))
        {
            out.push_str(text.trim_end_matches('\n'));
        } else {
            out.push_str(line);
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symbolic_terms_fold_constants() {
        let s = Sym::var(1.0, "c0").mul(&Sym::constant(0.5));
        assert_eq!(s.expr(), "0.5 * c0");
        let z = Sym::var(0.0, "c0").add(Sym::constant(-2.0));
        assert_eq!(z.expr(), "-2.0");
        assert_eq!(lit(1e-5), "1e-5");
        assert_eq!(lit(3.0), "3.0");
    }
}
