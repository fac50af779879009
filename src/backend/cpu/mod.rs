//! `cpu`: the fast f32 evaluator. Individuals run in parallel on rayon's pool; inside one
//! individual, frames are processed in blocks of [`BLOCK`] with every quantity stored as a
//! structure of arrays over the block's frames, so each inner loop is a fixed-length loop
//! over frames that the compiler turns into SIMD (AVX-512, AVX2 or SSE, chosen at run time).
//!
//! Precision (§8): per-frame sums are accumulated in f32 (at most 2·M·n terms each), the
//! block's frames are summed in f32 pairwise, and blocks are summed in f64.
//!
//! G (§10, [`genome_violation`]): θ̂ and the position, velocity and acceleration terms in f64
//! (differences over Δ = k/fps amplify f32 rounding of θ̂ past the 1e-4 parity), the floor and
//! self-collision terms in f32 lanes with the same forward kinematics as the fitness
//! ([`block_fk`]), a branch-free closest-points computation, and pairs whose bounding spheres
//! are apart in a whole block skipped (exactly: they cannot touch).
//!
//! The exact gradient (§13): ∇f by [`genome_gradient`] (both velocity variants), ∇G by
//! [`genome_violation_gradient`], the adjoints of [`crate::gradient`] in the same layout.
//!
//! One file per kernel: `fitness.rs` (f, and G fused beside it), `violations.rs` (G),
//! `gradient.rs` (∇f), `violation_gradient.rs` (∇G); `lanes.rs` holds the lane arithmetic they
//! share and `scratch.rs` a thread's working memory. This file holds the problem's data in the
//! kernels' layout and the [`Evaluator`].

// The kernels index several fixed-size lanes in lockstep (`a[f]`, `b[f]`, `c[f]`); that is the
// form LLVM vectorises and the clearest way to read them.
#![allow(clippy::needless_range_loop)]

use rayon::prelude::*;

use super::{check_shapes, ConstrainedEvaluator, Evaluator, GradientEvaluator};
use crate::error::Result;
use crate::fitness::{FitnessKind, JlMode, Problem, TermWeights, VelocityMode};
use crate::mocap::features::AngleMode;

/// `fn NAME(ARGS) -> RET` that runs `GENERIC` compiled for AVX-512 or AVX2 + FMA when the CPU
/// has them (detected at run time), else as compiled: the kernels are written once, as plain
/// fixed-length loops, and LLVM vectorises each copy for its features.
macro_rules! simd_dispatch {
    ($(#[$doc:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),*) -> $ret:ty => $generic:ident($($call:ident),*)) => {
        $(#[$doc])*
        $vis fn $name($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
                unsafe fn avx512($($arg: $ty),*) -> $ret {
                    $generic($($call),*)
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) -> $ret {
                    $generic($($call),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU supports the features the function is compiled for.
                    return unsafe { avx512($($call),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: as above.
                    return unsafe { avx2($($call),*) };
                }
            }
            $generic($($call),*)
        }
    };
}

mod fitness;
mod gradient;
mod lanes;
mod scratch;
mod violation_gradient;
mod violations;

use fitness::*;
use gradient::*;
use lanes::*;
use scratch::*;
use violation_gradient::*;
use violations::*;

/// Frames per block: 64 f32 lanes fill four AVX-512 registers per quantity.
pub const BLOCK: usize = 64;

type Lane = [f32; BLOCK];

/// Per-problem data in the layout the kernel reads: everything marker-major and padded to a
/// multiple of [`BLOCK`] frames (padding repeats the last frame and is never summed).
struct Data {
    frames: usize,
    padded: usize,
    dof: usize,
    n: usize,
    cols: usize,
    /// The kinematic model (`robot::kinematics`) in f32: C_1 (joint 1's frame), then per
    /// joint m the transform C_{m+1} after it (the tool frame C_{M+1} for the last), row-major
    /// 3×4; which joints are prismatic; the capsules' first legs.
    first: [f32; 12],
    links: Vec<[f32; 12]>,
    prismatic: Vec<bool>,
    leg: Vec<f32>,
    /// EJDM-JL range per joint: lo, hi.
    jl: Vec<[f32; 2]>,
    /// θ, `theta[c * padded + t]`.
    theta: Vec<f32>,
    /// q and q̇ by coordinate, `q[c][j * padded + t]`.
    q: [Vec<f32>; 3],
    qd: [Vec<f32>; 3],
    pairs: Vec<(usize, usize)>,
    kind: FitnessKind,
    velocity: VelocityMode,
    lambda: f32,
    gamma: f32,
    jl_mode: JlMode,
    fps: f32,
    /// `--place auto` (§16): the offset genes after W move the markers of D and E.
    placement: Option<crate::fitness::Placement>,
    /// μ and c of the motion term K (§16), and v̄_h(t), `[t]` (padded).
    motion: f32,
    gain: f32,
    human_speed: Vec<f32>,
    angle_mode: AngleMode,
    feas: Feas,
    /// numpy.gradient of θ over Δ = k/fps (§10) and of that again, `[c * padded + t]`: without
    /// joint limits θ̂ is linear in θ, so θ̂' = W θ' and θ̂'' = W θ'' in the fused G.
    dtheta: Vec<f32>,
    ddtheta: Vec<f32>,
}

/// The fast CPU evaluator.
pub struct Cpu {
    data: Data,
    threads: usize,
    /// The problem, for the smoothness part S of §16.3, taken in f64 on the host
    /// ([`super::add_smoothness`]); `None` when λ_S = 0.
    smooth: Option<Problem>,
}

impl Cpu {
    /// Lays the problem's data out for the kernel.
    pub fn new(problem: &Problem) -> Result<Cpu> {
        let f = &problem.features;
        let (t_count, n, cols) = (f.frames, f.markers(), f.angle_columns());
        let padded = t_count.div_ceil(BLOCK) * BLOCK;
        let pad = |t: usize| t.min(t_count - 1);
        let mut theta = vec![0.0f32; cols * padded];
        for c in 0..cols {
            for t in 0..padded {
                theta[c * padded + t] = f.theta[pad(t) * cols + c] as f32;
            }
        }
        let soa = |src: &[[f64; 3]]| {
            let mut out: [Vec<f32>; 3] = Default::default();
            for (c, o) in out.iter_mut().enumerate() {
                *o = vec![0.0; n * padded];
                for j in 0..n {
                    for t in 0..padded {
                        o[j * padded + t] = src[pad(t) * n + j][c] as f32;
                    }
                }
            }
            out
        };
        let kin = &problem.kinematics;
        let flat = |t: &crate::robot::Transform| -> [f32; 12] {
            let mut o = [0.0f32; 12];
            for r in 0..3 {
                for c in 0..4 {
                    o[r * 4 + c] = t[r][c] as f32;
                }
            }
            o
        };
        let first = flat(&kin.links[0].origin);
        let links = (0..kin.dof())
            .map(|m| flat(kin.links.get(m + 1).map_or(&kin.tip, |l| &l.origin)))
            .collect();
        let jl = problem
            .robot
            .joints
            .iter()
            .map(|j| [j.jl_range().0 as f32, j.jl_range().1 as f32])
            .collect();
        let delta = problem.feasibility.time_scale / f.fps;
        let mut dtheta = vec![0.0f32; cols * padded];
        let mut ddtheta = vec![0.0f32; cols * padded];
        let (mut col, mut d1, mut d2) =
            (vec![0.0; t_count], vec![0.0; t_count], vec![0.0; t_count]);
        for c in 0..cols {
            for (t, x) in col.iter_mut().enumerate() {
                *x = f.theta[t * cols + c];
            }
            gradient_1d(&col, delta, &mut d1);
            gradient_1d(&d1, delta, &mut d2);
            for t in 0..padded {
                dtheta[c * padded + t] = d1[pad(t)] as f32;
                ddtheta[c * padded + t] = d2[pad(t)] as f32;
            }
        }
        let p = &problem.params;
        Ok(Cpu {
            data: Data {
                frames: t_count,
                padded,
                dof: problem.dof(),
                n,
                cols,
                first,
                links,
                prismatic: kin.links.iter().map(|l| l.prismatic).collect(),
                leg: kin.links.iter().map(|l| l.leg as f32).collect(),
                jl,
                theta,
                q: soa(&f.q),
                qd: soa(&f.qd),
                pairs: f.pairs.clone(),
                kind: p.kind,
                velocity: p.velocity,
                lambda: p.velocity_weight as f32,
                gamma: p.jl_gamma as f32,
                jl_mode: p.jl_mode,
                fps: f.fps as f32,
                placement: problem.placement,
                motion: p.motion_weight as f32,
                gain: p.motion_gain as f32,
                human_speed: (0..padded)
                    .map(|t| problem.human_speed(pad(t)) as f32)
                    .collect(),
                angle_mode: f.angle_mode,
                feas: Feas::new(problem),
                dtheta,
                ddtheta,
            },
            threads: rayon::current_num_threads(),
            smooth: (p.smooth_weight != 0.0).then(|| problem.clone()),
        })
    }
}

impl Evaluator for Cpu {
    fn describe(&self) -> String {
        format!("cpu (f32, {} threads, {})", self.threads, simd_level())
    }

    fn evaluate(&mut self, genomes: &[f64], out: &mut [f64]) -> Result<()> {
        self.run_kernel(genomes, out, None)
    }
}

impl ConstrainedEvaluator for Cpu {
    /// G by the kernel of [`genome_violation`], one genome per task.
    fn violations(&mut self, genomes: &[f64], out: &mut [f64]) -> Result<()> {
        let d = &self.data;
        let genes = d.genes();
        check_shapes(genes, genomes, out)?;
        out.par_iter_mut()
            .zip(genomes.par_chunks(genes))
            .for_each_init(Vec::new, |scratch, (o, w)| {
                let g = genome_violation(d, &d.feas, w, scratch);
                *o = if g.is_finite() { g } else { f64::INFINITY };
            });
        Ok(())
    }

    /// f and G in one pass over the motion when θ̂ is linear in θ (the fused kernel shares
    /// the forward kinematics); otherwise the fitness kernel, then [`genome_violation`].
    fn evaluate_with_violations(
        &mut self,
        genomes: &[f64],
        f: &mut [f64],
        g: &mut [f64],
    ) -> Result<()> {
        if self.data.fused_g() {
            check_shapes(self.data.genes(), genomes, g)?;
            return self.run_kernel(genomes, f, Some(g));
        }
        self.evaluate(genomes, f)?;
        self.violations(genomes, g)
    }
}

impl GradientEvaluator for Cpu {
    /// ∇f by [`genome_gradient`] (both velocity variants), ∇G by
    /// [`genome_violation_gradient`].
    fn gradients(
        &mut self,
        genomes: &[f64],
        with_g: bool,
        out: &mut super::Gradients,
    ) -> Result<()> {
        let d = &self.data;
        let genes = d.genes();
        check_shapes(genes, genomes, &out.f)?;
        let super::Gradients { f, g, df, dg } = out;
        f.par_iter_mut()
            .zip(g.par_iter_mut())
            .zip(df.par_chunks_mut(genes).zip(dg.par_chunks_mut(genes)))
            .zip(genomes.par_chunks(genes))
            .for_each(|(((f, g), (df, dg)), w)| {
                let v = genome_gradient(d, w, df);
                *f = if v.is_finite() { v } else { f64::INFINITY };
                if with_g {
                    *g = genome_violation_gradient(d, w, dg);
                } else {
                    *g = 0.0;
                    dg.fill(0.0);
                }
            });
        if let Some(p) = &self.smooth {
            super::add_smoothness(p, genomes, &mut out.f, Some(&mut out.df), self.threads);
        }
        Ok(())
    }
}

impl Cpu {
    /// The fitness kernel over all genomes, with the fused G into `g` when given.
    fn run_kernel(&self, genomes: &[f64], out: &mut [f64], g: Option<&mut [f64]>) -> Result<()> {
        let d = &self.data;
        let genes = d.genes();
        check_shapes(genes, genomes, out)?;
        let group = if d.whole_motion() { 1 } else { GROUP };
        let clean = |x: f64| if x.is_finite() { x } else { f64::INFINITY };
        let with_g = g.is_some();
        let mut unused = Vec::new();
        let g = g.unwrap_or_else(|| {
            unused.resize(out.len(), 0.0);
            &mut unused[..]
        });
        out.par_chunks_mut(group)
            .zip(g.par_chunks_mut(group))
            .zip(genomes.par_chunks(group * genes))
            .for_each_init(
                || Scratch::new(d),
                |scratch, ((o, gv), w)| {
                    evaluate_group(d, w, o.len(), scratch, with_g);
                    for (o, &f) in o.iter_mut().zip(&scratch.totals) {
                        *o = clean(f);
                    }
                    if with_g {
                        for (o, &x) in gv.iter_mut().zip(&scratch.g_totals) {
                            *o = clean(x);
                        }
                    }
                },
            );
        if let Some(p) = &self.smooth {
            super::add_smoothness(p, genomes, out, None, self.threads);
        }
        Ok(())
    }
}

/// The SIMD level the kernel is dispatched to on this machine.
pub fn simd_level() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "avx512";
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return "avx2";
        }
    }
    "baseline"
}

impl Data {
    /// Whether G can be computed inside the fitness kernel: θ̂ linear in θ (no EJDM-JL limit)
    /// and positions computed block by block (not [`Data::whole_motion`]).
    fn fused_g(&self) -> bool {
        !self.kind.limited() && !self.whole_motion()
    }

    /// Genes per genome: W, and the placement's three.
    fn genes(&self) -> usize {
        self.dof * self.cols + if self.placement.is_some() { 3 } else { 0 }
    }

    /// How genome `w` (f32, whole) moves the markers of D and E (§16), when placed.
    fn shift(&self, w: &[f32]) -> Option<[f32; 3]> {
        let p = self.placement.as_ref()?;
        let l = self.dof * self.cols;
        let g = [w[l] as f64, w[l + 1] as f64, w[l + 2] as f64];
        Some(p.shift(&g).map(|x| x as f32))
    }

    /// Whether the fitness reads ṗ, which couples neighbouring frames (kinematic V, the motion
    /// term K of §16): the positions of the whole motion first, one individual at a time.
    fn whole_motion(&self) -> bool {
        self.kinematic() || self.motion != 0.0
    }

    /// Whether the velocity term uses ṗ from the joint positions over time.
    fn kinematic(&self) -> bool {
        self.kind.weights().uses_velocity() && self.velocity == VelocityMode::Kinematic
    }
}
