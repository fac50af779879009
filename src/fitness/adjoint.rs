//! The per-frame adjoints of the §6 terms (and of the §10 violations): what a term's
//! [`Term::adjoint`](super::Term::adjoint) writes into for one frame ([`TermFrame`]), and the
//! sums over a window of frames that [`crate::gradient`] chains back to the genome
//! ([`Adjoint`]).

use std::ops::Range;

use super::Problem;
use crate::mocap::features::AngleMode;
use crate::robot::Pose;
use crate::vec3::{add, add_to, cross};

/// Adjoints of one scalar (f or G) over a window of frames: per frame and per "moved by the
/// first n joints" the summed forces and moments on points, direct adjoints of θ̂ (after
/// limits), and of W itself. The whole take is one window; the free mapping's frame-parallel
/// gradient gives each chunk of frames its own, wide enough for the terms that reach the
/// neighbours (kinematic V: t ± 1; velocity and acceleration limits: t ± 2).
pub(crate) struct Adjoint {
    pub(crate) first: usize,
    pub(crate) frames: usize,
    pub(crate) stride: usize,
    pub(crate) force: Vec<[f64; 3]>,
    pub(crate) moment: Vec<[f64; 3]>,
    pub(crate) angle: Vec<f64>,
    pub(crate) w: Vec<f64>,
    /// ∂/∂(o − from) of the placement (§16), summed over the window.
    pub(crate) offset: [f64; 3],
}

impl Adjoint {
    pub(crate) fn new(frames: usize, dof: usize, genes: usize) -> Adjoint {
        Adjoint::window(0..frames, dof, genes)
    }

    /// Room for the frames of `window`.
    pub(crate) fn window(window: Range<usize>, dof: usize, genes: usize) -> Adjoint {
        let stride = dof + 1;
        let frames = window.len();
        Adjoint {
            first: window.start,
            frames,
            stride,
            force: vec![[0.0; 3]; frames * stride],
            moment: vec![[0.0; 3]; frames * stride],
            angle: vec![0.0; frames * dof],
            w: vec![0.0; genes],
            offset: [0.0; 3],
        }
    }

    /// Point `x` of frame `t`, moved by the first `moved` joints, has adjoint `g`.
    pub(crate) fn point(&mut self, t: usize, moved: usize, x: [f64; 3], g: [f64; 3]) {
        if moved == 0 {
            return;
        }
        let k = (t - self.first) * self.stride + moved;
        add_to(&mut self.force[k], g);
        add_to(&mut self.moment[k], cross(x, g));
    }

    /// The adjoint of θ̂_i at frame `t`.
    pub(crate) fn angle(&mut self, t: usize, i: usize) -> &mut f64 {
        let dof = self.stride - 1;
        &mut self.angle[(t - self.first) * dof + i]
    }
}

/// What a fitness term's adjoint ([`crate::fitness::Term::adjoint`]) sees of frame `t`, and
/// where it adds c × ∂(its frame value)/∂(points, W').
pub struct TermFrame<'a> {
    pub problem: &'a Problem,
    /// The poses of every frame of the take.
    pub kin: &'a [Pose],
    /// θ̂ of every frame of the take (after limits), `[t * M + i]`.
    pub angles: &'a [f64],
    /// The velocity weights W'_mj, `[m * n + j]` (weighted V only; empty otherwise).
    pub vw: &'a [f64],
    /// The frame.
    pub t: usize,
    /// The term's weight in f over T: what one unit of the frame's value adds to f.
    pub c: f64,
    /// How the genome moves the markers (`--place auto`, §16; `None`: not placed).
    pub shift: Option<[f64; 3]>,
    pub(crate) adj: &'a mut Adjoint,
}

impl TermFrame<'_> {
    /// Marker position `q` where the genome places it (§16).
    pub fn placed(&self, q: [f64; 3]) -> [f64; 3] {
        match self.shift {
            Some(s) => add(q, s),
            None => q,
        }
    }

    /// θ̂_i of frame `t` (after limits) has adjoint `*result`.
    pub fn angle(&mut self, t: usize, i: usize) -> &mut f64 {
        self.adj.angle(t, i)
    }

    /// The placement has adjoint `g` (a term of markers placed by [`TermFrame::placed`]).
    pub fn offset(&mut self, g: [f64; 3]) {
        if self.shift.is_some() {
            add_to(&mut self.adj.offset, g);
        }
    }

    /// Point `x` of frame `t`, moved by the first `moved` joints, has adjoint `g`.
    pub fn point(&mut self, t: usize, moved: usize, x: [f64; 3], g: [f64; 3]) {
        self.adj.point(t, moved, x, g);
    }

    /// W'_mj has adjoint `g`: it goes to W_mj, or with xyz angles to marker j's three columns.
    pub fn velocity_weight(&mut self, m: usize, j: usize, g: f64) {
        let cols = self.problem.columns();
        match self.problem.features.angle_mode {
            AngleMode::Z => self.adj.w[m * cols + j] += g,
            AngleMode::Xyz => {
                for c in 0..3 {
                    self.adj.w[m * cols + 3 * j + c] += g;
                }
            }
        }
    }
}
