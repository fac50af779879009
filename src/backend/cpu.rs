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

// The kernels index several fixed-size lanes in lockstep (`a[f]`, `b[f]`, `c[f]`); that is the
// form LLVM vectorises and the clearest way to read them.
#![allow(clippy::needless_range_loop)]

use rayon::prelude::*;

use super::{check_shapes, Evaluator};
use crate::error::Result;
use crate::fitness::{FitnessKind, JlMode, Problem, TermWeights, VelocityMode};
use crate::mocap::features::AngleMode;

/// `fn NAME(ARGS) -> RET` that runs `GENERIC` compiled for AVX-512 or AVX2 + FMA when the CPU
/// has them (detected at run time), else as compiled: the kernels are written once, as plain
/// fixed-length loops, and LLVM vectorises each copy for its features.
macro_rules! simd_dispatch {
    ($(#[$doc:meta])* fn $name:ident($($arg:ident: $ty:ty),*) -> $ret:ty => $generic:ident($($call:ident),*)) => {
        $(#[$doc])*
        fn $name($($arg: $ty),*) -> $ret {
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
                angle_mode: f.angle_mode,
                feas: Feas::new(problem),
                dtheta,
                ddtheta,
            },
            threads: rayon::current_num_threads(),
        })
    }
}

impl Evaluator for Cpu {
    fn describe(&self) -> String {
        format!("cpu (f32, {} threads, {})", self.threads, simd_level())
    }

    /// G by the kernel of [`genome_violation`], one genome per task.
    fn violations(&mut self, genomes: &[f64], out: &mut [f64]) -> Result<()> {
        let d = &self.data;
        let genes = d.dof * d.cols;
        check_shapes(genes, genomes, out)?;
        out.par_iter_mut()
            .zip(genomes.par_chunks(genes))
            .for_each_init(Vec::new, |scratch, (o, w)| {
                let g = genome_violation(d, &d.feas, w, scratch);
                *o = if g.is_finite() { g } else { f64::INFINITY };
            });
        Ok(())
    }

    /// ∇f by [`genome_gradient`] (both velocity variants), ∇G by
    /// [`genome_violation_gradient`].
    fn gradients(
        &mut self,
        genomes: &[f64],
        with_g: bool,
        out: &mut super::Gradients,
    ) -> Result<()> {
        let d = &self.data;
        let genes = d.dof * d.cols;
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
        Ok(())
    }

    fn evaluate(&mut self, genomes: &[f64], out: &mut [f64]) -> Result<()> {
        self.run_kernel(genomes, out, None)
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
            check_shapes(self.data.dof * self.data.cols, genomes, g)?;
            return self.run_kernel(genomes, f, Some(g));
        }
        self.evaluate(genomes, f)?;
        self.violations(genomes, g)
    }
}

impl Cpu {
    /// The fitness kernel over all genomes, with the fused G into `g` when given.
    fn run_kernel(&self, genomes: &[f64], out: &mut [f64], g: Option<&mut [f64]>) -> Result<()> {
        let d = &self.data;
        let genes = d.dof * d.cols;
        check_shapes(genes, genomes, out)?;
        let group = if d.kinematic() { 1 } else { GROUP };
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

/// Individuals evaluated together, block by block, so each block of motion data is read
/// from cache once per group rather than from memory once per individual (long motions do not
/// fit in cache). Kinematic velocity keeps whole-motion positions per individual: group of 1.
const GROUP: usize = 4;

struct Scratch {
    /// W of each group member, `w[i * L ..]`, and its per-marker velocity weights.
    w: Vec<f32>,
    wv: Vec<f32>,
    totals: [f64; GROUP],
    /// Joint positions of the block, `pos[(m * 3 + c)]`; for kinematic velocity the whole
    /// motion, `full[(m * 3 + c) * padded + t]`.
    pos: Vec<Lane>,
    /// θ̂ of the block, one lane per joint.
    ang: Vec<Lane>,
    full: Vec<f32>,
    /// Fused G (§10): the z axes of T_m, the capsule segment ends, G per member.
    axes: Vec<Lane>,
    ends: Vec<Ends>,
    g_totals: [f64; GROUP],
}

impl Scratch {
    fn new(d: &Data) -> Scratch {
        let full = if d.velocity == VelocityMode::Kinematic && d.kind.weights().uses_velocity() {
            vec![0.0; d.dof * 3 * d.padded]
        } else {
            Vec::new()
        };
        Scratch {
            w: vec![0.0; GROUP * d.dof * d.cols],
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

impl Data {
    /// Whether G can be computed inside the fitness kernel: θ̂ linear in θ (no EJDM-JL limit)
    /// and positions computed block by block (not kinematic velocity).
    fn fused_g(&self) -> bool {
        !self.kind.limited() && !self.kinematic()
    }

    /// Whether the velocity term uses ṗ from the joint positions over time.
    fn kinematic(&self) -> bool {
        self.kind.weights().uses_velocity() && self.velocity == VelocityMode::Kinematic
    }
}

/// Evaluates `k` ≤ GROUP individuals (`w` holds their genomes) into `s.totals[..k]`.
fn evaluate_group(d: &Data, w: &[f64], k: usize, s: &mut Scratch, with_g: bool) {
    let (genes, mn) = (d.dof * d.cols, d.dof * d.n);
    for (dst, &src) in s.w.iter_mut().zip(w) {
        *dst = src as f32;
    }
    for i in 0..k {
        let wi = &s.w[i * genes..(i + 1) * genes];
        for m in 0..d.dof {
            for j in 0..d.n {
                s.wv[i * mn + m * d.n + j] = match d.angle_mode {
                    AngleMode::Z => wi[m * d.cols + j],
                    AngleMode::Xyz => (0..3).map(|c| wi[m * d.cols + 3 * j + c]).sum(),
                };
            }
        }
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports the features the function is compiled for.
            return unsafe { group_avx512(d, s, k, with_g) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: as above.
            return unsafe { group_avx2(d, s, k, with_g) };
        }
    }
    group_generic::<Exact>(d, s, k, with_g)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
unsafe fn group_avx512(d: &Data, s: &mut Scratch, k: usize, with_g: bool) {
    group_generic::<Rsqrt512>(d, s, k, with_g)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn group_avx2(d: &Data, s: &mut Scratch, k: usize, with_g: bool) {
    group_generic::<Rsqrt256>(d, s, k, with_g)
}

/// Adds `w · sqrt(sq[f])` to `acc[f]` for a whole lane: the square roots are the kernel's
/// bottleneck (2·M·n per frame), so each SIMD level gets its fastest accurate form.
trait Roots {
    fn acc(acc: &mut Chunk, sq: &Chunk, w: f32);
}

/// IEEE square root (vectorised by the compiler where the target allows).
struct Exact;
impl Roots for Exact {
    #[inline(always)]
    fn acc(acc: &mut Chunk, sq: &Chunk, w: f32) {
        for f in 0..CHUNK {
            acc[f] += w * sq[f].sqrt();
        }
    }
}

/// sqrt(x) = x · rsqrt(x) with the 14-bit AVX-512 estimate refined by one Newton step
/// (relative error ≈ 1e-8, far below f32 accumulation error); 4× the throughput of vsqrtps.
#[cfg(target_arch = "x86_64")]
struct Rsqrt512;
#[cfg(target_arch = "x86_64")]
impl Roots for Rsqrt512 {
    #[inline(always)]
    fn acc(acc: &mut Chunk, sq: &Chunk, w: f32) {
        // SAFETY: Rsqrt512 is only instantiated inside `group_avx512`, which runs after
        // avx512f was detected.
        unsafe { rsqrt512(acc, sq, w) }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn rsqrt512(acc: &mut Chunk, sq: &Chunk, w: f32) {
    use std::arch::x86_64::*;
    let wv = _mm512_set1_ps(w);
    let tiny = _mm512_set1_ps(1e-30);
    let half = _mm512_set1_ps(0.5);
    let three_halves = _mm512_set1_ps(1.5);
    for c in 0..CHUNK / 16 {
        // SAFETY: c * 16 + 16 <= CHUNK, so every load and store is in bounds.
        unsafe {
            // max(tiny, x) returns x when x is NaN, so non-finite genomes stay non-finite.
            let x = _mm512_max_ps(tiny, _mm512_loadu_ps(sq.as_ptr().add(c * 16)));
            let y = _mm512_rsqrt14_ps(x);
            let xy = _mm512_mul_ps(x, y);
            let corr = _mm512_fnmadd_ps(_mm512_mul_ps(half, xy), y, three_halves);
            let a = _mm512_loadu_ps(acc.as_ptr().add(c * 16));
            let r = _mm512_fmadd_ps(wv, _mm512_mul_ps(xy, corr), a);
            _mm512_storeu_ps(acc.as_mut_ptr().add(c * 16), r);
        }
    }
}

/// As [`Rsqrt512`] with the 12-bit AVX estimate (relative error ≈ 1e-7 after the Newton step).
#[cfg(target_arch = "x86_64")]
struct Rsqrt256;
#[cfg(target_arch = "x86_64")]
impl Roots for Rsqrt256 {
    #[inline(always)]
    fn acc(acc: &mut Chunk, sq: &Chunk, w: f32) {
        // SAFETY: only instantiated inside `group_avx2`, which runs after avx2 and fma
        // were detected.
        unsafe { rsqrt256(acc, sq, w) }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn rsqrt256(acc: &mut Chunk, sq: &Chunk, w: f32) {
    use std::arch::x86_64::*;
    let wv = _mm256_set1_ps(w);
    let tiny = _mm256_set1_ps(1e-30);
    let half = _mm256_set1_ps(0.5);
    let three_halves = _mm256_set1_ps(1.5);
    for c in 0..CHUNK / 8 {
        // SAFETY: c * 8 + 8 <= CHUNK, so every load and store is in bounds.
        unsafe {
            // max(tiny, x) returns x when x is NaN, so non-finite genomes stay non-finite.
            let x = _mm256_max_ps(tiny, _mm256_loadu_ps(sq.as_ptr().add(c * 8)));
            let y = _mm256_rsqrt_ps(x);
            let xy = _mm256_mul_ps(x, y);
            let corr = _mm256_fnmadd_ps(_mm256_mul_ps(half, xy), y, three_halves);
            let a = _mm256_loadu_ps(acc.as_ptr().add(c * 8));
            let r = _mm256_fmadd_ps(wv, _mm256_mul_ps(xy, corr), a);
            _mm256_storeu_ps(acc.as_mut_ptr().add(c * 8), r);
        }
    }
}

#[inline(always)]
fn group_generic<R: Roots>(d: &Data, s: &mut Scratch, k: usize, with_g: bool) {
    let TermWeights {
        d: wd,
        v: wv_on,
        e: we,
    } = d.kind.weights();
    let use_v = wv_on != 0.0;
    let kinematic = d.kinematic();
    let (wd, wvel, we) = (wd as f32, wv_on as f32 * d.lambda, we as f32);
    let (genes, mn) = (d.dof * d.cols, d.dof * d.n);
    let Scratch {
        w,
        wv,
        totals,
        pos,
        ang,
        full,
        axes,
        ends,
        g_totals,
    } = s;
    debug_assert!(
        !with_g || d.fused_g(),
        "fused G needs linear θ̂ and per-block positions"
    );
    g_totals.fill(0.0);
    if kinematic {
        debug_assert_eq!(
            k, 1,
            "kinematic velocity evaluates one individual at a time"
        );
        for b in (0..d.padded).step_by(BLOCK) {
            block_positions(d, &w[..genes], b, ang, pos, None);
            for (mc, lane) in pos.iter().enumerate() {
                full[mc * d.padded + b..mc * d.padded + b + BLOCK].copy_from_slice(lane);
            }
        }
    }
    totals.fill(0.0);
    let mut acc_block: Lane = [0.0; BLOCK];
    // Kinematic velocities ṗ_m of the block, one set of lanes per joint.
    let mut vel_k: Vec<[Lane; 3]> = vec![[[0.0; BLOCK]; 3]; if kinematic { d.dof } else { 0 }];
    for b in (0..d.padded).step_by(BLOCK) {
        for i in 0..k {
            let wv = &wv[i * mn..(i + 1) * mn];
            if kinematic {
                for (mc, lane) in pos.iter_mut().enumerate() {
                    lane.copy_from_slice(&full[mc * d.padded + b..mc * d.padded + b + BLOCK]);
                }
                for (m, v) in vel_k.iter_mut().enumerate() {
                    kinematic_velocity(d, full, m, b, v);
                }
            } else {
                let axes = with_g.then_some(&mut axes[..]);
                block_positions(d, &w[i * genes..(i + 1) * genes], b, ang, pos, axes);
            }
            // 16 frames at a time, so the accumulator, the joint position and the velocity
            // vector stay in registers over the whole marker loop.
            for c0 in (0..BLOCK).step_by(CHUNK) {
                let mut acc: Chunk = [0.0; CHUNK];
                for m in 0..d.dof {
                    if wd != 0.0 {
                        let p = [
                            chunk(&pos[m * 3], c0),
                            chunk(&pos[m * 3 + 1], c0),
                            chunk(&pos[m * 3 + 2], c0),
                        ];
                        for j in 0..d.n {
                            distance_acc::<R>(&mut acc, &p, &d.q, j * d.padded + b + c0, wd);
                        }
                    }
                    if use_v {
                        let u = if kinematic {
                            [
                                chunk(&vel_k[m][0], c0),
                                chunk(&vel_k[m][1], c0),
                                chunk(&vel_k[m][2], c0),
                            ]
                        } else {
                            let mut u = [[0.0f32; CHUNK]; 3];
                            for j in 0..d.n {
                                let wmj = wv[m * d.n + j];
                                let o = j * d.padded + b + c0;
                                for (c, uc) in u.iter_mut().enumerate() {
                                    let qd = chunk(&d.qd[c], o);
                                    for f in 0..CHUNK {
                                        uc[f] += wmj * qd[f];
                                    }
                                }
                            }
                            u
                        };
                        for j in 0..d.n {
                            distance_acc::<R>(&mut acc, &u, &d.qd, j * d.padded + b + c0, wvel);
                        }
                    }
                }
                if we != 0.0 {
                    for &(m, j) in &d.pairs {
                        let p = [
                            chunk(&pos[m * 3], c0),
                            chunk(&pos[m * 3 + 1], c0),
                            chunk(&pos[m * 3 + 2], c0),
                        ];
                        distance_acc::<R>(&mut acc, &p, &d.q, j * d.padded + b + c0, we);
                    }
                }
                acc_block[c0..c0 + CHUNK].copy_from_slice(&acc);
            }
            let valid = (d.frames - b).min(BLOCK);
            totals[i] += pairwise(&acc_block[..valid]) as f64;
            if with_g {
                let wi = &w[i * genes..(i + 1) * genes];
                let g = block_violation(d, wi, b, ang, pos, axes, ends);
                g_totals[i] += pairwise(&g[..valid]) as f64;
            }
        }
    }
    for t in totals[..k].iter_mut().chain(g_totals[..k].iter_mut()) {
        *t /= d.frames as f64;
    }
}

/// The §10 violations of block b for genome `w` (f32) from the block's θ̂, positions and axes:
/// position limits on θ̂, velocity and acceleration from W θ' and W θ'', then the capsules.
#[inline(always)]
fn block_violation(
    d: &Data,
    w: &[f32],
    b: usize,
    ang: &[Lane],
    pos: &[Lane],
    axes: &[Lane],
    ends: &mut [Ends],
) -> Lane {
    let fz = &d.feas;
    let [pos_on, vel_on, acc_on, floor_on, coll_on] = fz.mask;
    let mut acc: Lane = [0.0; BLOCK];
    for m in 0..d.dof {
        let (lo, hi, vmax, amax) = fz.limits[m];
        if pos_on {
            let (lo, hi) = (lo as f32, hi as f32);
            for f in 0..BLOCK {
                acc[f] += (ang[m][f] - hi).max(0.0) + (lo - ang[m][f]).max(0.0);
            }
        }
        let amax = amax.filter(|_| acc_on);
        for (on, limit, series) in [
            (vel_on, Some(vmax), &d.dtheta),
            (amax.is_some(), amax, &d.ddtheta),
        ] {
            let Some(limit) = limit.filter(|_| on) else {
                continue;
            };
            let mut v: Lane = [0.0; BLOCK];
            for c in 0..d.cols {
                let wmc = w[m * d.cols + c];
                let x = lane(series, c * d.padded + b);
                for f in 0..BLOCK {
                    v[f] += wmc * x[f];
                }
            }
            let (limit, inv) = (limit as f32, 1.0 / limit as f32);
            for f in 0..BLOCK {
                acc[f] += (v[f].abs() - limit).max(0.0) * inv;
            }
        }
    }
    block_capsules(
        d,
        pos,
        axes,
        fz.floor.filter(|_| floor_on),
        coll_on,
        ends,
        &mut acc,
    );
    acc
}

/// Frames per register-resident chunk: one AVX-512 register, two AVX2 ones.
const CHUNK: usize = 16;
type Chunk = [f32; CHUNK];

#[inline(always)]
fn chunk(v: &[f32], o: usize) -> Chunk {
    v[o..o + CHUNK].try_into().expect("chunk in range")
}

/// acc += w · |a − x_j| over a chunk of frames, x_j read from `x[c][o..o + CHUNK]`.
#[inline(always)]
fn distance_acc<R: Roots>(acc: &mut Chunk, a: &[Chunk; 3], x: &[Vec<f32>; 3], o: usize, w: f32) {
    let (xx, xy, xz) = (chunk(&x[0], o), chunk(&x[1], o), chunk(&x[2], o));
    let mut sq: Chunk = [0.0; CHUNK];
    for f in 0..CHUNK {
        let (dx, dy, dz) = (a[0][f] - xx[f], a[1][f] - xy[f], a[2][f] - xz[f]);
        sq[f] = dx * dx + dy * dy + dz * dz;
    }
    R::acc(acc, &sq, w);
}

#[inline(always)]
fn lane(v: &[f32], o: usize) -> &Lane {
    v[o..o + BLOCK].try_into().expect("block in range")
}

/// Pairwise sum of up to BLOCK values.
#[inline(always)]
fn pairwise(v: &[f32]) -> f32 {
    if v.len() <= 8 {
        return v.iter().sum();
    }
    let h = v.len() / 2;
    pairwise(&v[..h]) + pairwise(&v[h..])
}

/// θ̂, joint limits and forward kinematics for the frames [b, b + BLOCK), writing the joint
/// positions into `pos[m * 3 + c]` (`ang`: room for θ̂, one lane per joint). Each step is its
/// own loop over the block's frames so that every one of them vectorises.
#[inline(always)]
fn block_positions(
    d: &Data,
    w: &[f32],
    b: usize,
    ang: &mut [Lane],
    pos: &mut [Lane],
    axes: Option<&mut [Lane]>,
) {
    let limited = d.kind.limited();
    for (m, am) in ang.iter_mut().enumerate() {
        am.fill(0.0);
        for c in 0..d.cols {
            let wmc = w[m * d.cols + c];
            let th = lane(&d.theta, c * d.padded + b);
            for f in 0..BLOCK {
                am[f] += wmc * th[f];
            }
        }
        let [lo, hi] = d.jl[m];
        if limited {
            match d.jl_mode {
                JlMode::Scale => {
                    let g = d.gamma;
                    for x in am.iter_mut() {
                        let v = *x;
                        *x = if v >= hi || v < lo { g * v } else { v };
                    }
                }
                JlMode::Clamp => {
                    for x in am.iter_mut() {
                        *x = x.clamp(lo, hi);
                    }
                }
            }
        }
    }
    block_fk(d, ang, pos, axes);
}

/// Forward kinematics of a block in the z form of `robot::kinematics`: joint coordinates θ̂_m
/// (after limits) → positions p_{m+1} (`pos[m * 3 + c]`) and, when asked, the axis of joint
/// m + 2 (`axes[m * 3 + c]`, the z of T_{m+1} · C_{m+2}; joint 1's axis is `Data::first`'s).
/// T starts at C_1; per joint T ← T · Motion_z(θ̂_m) · C_{m+1}.
#[inline(always)]
fn block_fk(d: &Data, ang: &[Lane], pos: &mut [Lane], mut axes: Option<&mut [Lane]>) {
    // Rotation R (3×3, row-major) and translation p of T, as lanes.
    let mut r: [Lane; 9] = [[0.0; BLOCK]; 9];
    let mut p: [Lane; 3] = [[0.0; BLOCK]; 3];
    for row in 0..3 {
        for k in 0..3 {
            r[row * 3 + k] = [d.first[row * 4 + k]; BLOCK];
        }
        p[row] = [d.first[row * 4 + 3]; BLOCK];
    }
    let mut st: Lane = [0.0; BLOCK];
    let mut ct: Lane = [0.0; BLOCK];
    let last = ang.len().saturating_sub(1);
    for (m, am) in ang.iter().enumerate() {
        if d.prismatic[m] {
            // T ← T · Tz(q): p += q · R e_z.
            for row in 0..3 {
                for f in 0..BLOCK {
                    p[row][f] += am[f] * r[row * 3 + 2][f];
                }
            }
        } else {
            for f in 0..BLOCK {
                let (s, c) = sincos(am[f]);
                st[f] = s;
                ct[f] = c;
            }
            // T ← T · Rz(q): columns 0, 1 turn.
            for row in 0..3 {
                let (r0, r1) = (row * 3, row * 3 + 1);
                for f in 0..BLOCK {
                    let (x0, x1) = (r[r0][f], r[r1][f]);
                    r[r0][f] = x0 * ct[f] + x1 * st[f];
                    r[r1][f] = x1 * ct[f] - x0 * st[f];
                }
            }
        }
        // T ← T · C (the rotation only where a later joint needs it).
        let c = &d.links[m];
        for row in 0..3 {
            let (r0, r1, r2) = (row * 3, row * 3 + 1, row * 3 + 2);
            for f in 0..BLOCK {
                let (x0, x1, x2) = (r[r0][f], r[r1][f], r[r2][f]);
                p[row][f] += x0 * c[3] + x1 * c[7] + x2 * c[11];
                if m < last {
                    r[r0][f] = x0 * c[0] + x1 * c[4] + x2 * c[8];
                    r[r1][f] = x0 * c[1] + x1 * c[5] + x2 * c[9];
                    r[r2][f] = x0 * c[2] + x1 * c[6] + x2 * c[10];
                }
            }
        }
        pos[m * 3] = p[0];
        pos[m * 3 + 1] = p[1];
        pos[m * 3 + 2] = p[2];
        if let Some(z) = axes.as_deref_mut() {
            z[m * 3] = r[2];
            z[m * 3 + 1] = r[5];
            z[m * 3 + 2] = r[8];
        }
    }
}

/// The §10 data of the G kernel: limits, capsules and θ in f64 (velocities and accelerations
/// are differences of θ̂ over Δ = k/fps and lose too much in f32).
struct Feas {
    /// pos, vel, acc, floor, coll: which count in G.
    mask: [bool; 5],
    delta: f64,
    floor: Option<f32>,
    /// θ in f64, `theta[c * frames + t]`.
    theta: Vec<f64>,
    /// Physical limits per joint: lo, hi, vmax, amax.
    limits: Vec<(f64, f64, f64, Option<f64>)>,
    /// EJDM-JL range per joint (applied before anything else when the fitness limits).
    jl: Vec<(f64, f64)>,
    radius: Vec<f32>,
    /// Per link: whether its d-leg and a-leg are segments (≥ 1e-6 m, §10).
    legs: Vec<[bool; 2]>,
    /// Checked self-collision pairs (j, k).
    pairs: Vec<(usize, usize)>,
}

impl Feas {
    fn new(problem: &Problem) -> Feas {
        let f = &problem.features;
        let (t_count, cols) = (f.frames, f.angle_columns());
        let mut theta = vec![0.0; cols * t_count];
        for t in 0..t_count {
            for c in 0..cols {
                theta[c * t_count + t] = f.theta[t * cols + c];
            }
        }
        let fp = &problem.feasibility;
        let robot = &problem.robot;
        let capsules = crate::feasibility::Capsules::new(robot);
        Feas {
            mask: fp.constraints.mask(),
            delta: fp.time_scale / f.fps,
            floor: fp.floor.map(|z| z as f32),
            theta,
            limits: robot
                .joints
                .iter()
                .map(|j| (j.lo, j.hi, j.vmax, j.amax))
                .collect(),
            jl: robot.joints.iter().map(|j| j.jl_range()).collect(),
            radius: robot.joints.iter().map(|j| j.radius as f32).collect(),
            legs: capsules.legs,
            pairs: capsules.pairs,
        }
    }
}

/// numpy.gradient of `x` (one joint over time) with spacing `delta` into `out`.
fn gradient_1d(x: &[f64], delta: f64, out: &mut [f64]) {
    crate::feasibility::gradient_into(x, 1, delta, out)
}

simd_dispatch! {
    /// G of genome `w` (§10): position, velocity and acceleration limits in f64 over whole joint
    /// series, floor and self-collision of the capsules in f32 lanes of [`BLOCK`] frames (the
    /// forward kinematics of the fitness kernel, and a branch-free closest-points computation,
    /// with pairs skipped for a block when their bounding spheres are apart in every frame).
    fn genome_violation(d: &Data, fz: &Feas, w: &[f64], scratch: &mut Vec<f64>) -> f64 => violation_generic(d, fz, w, scratch)
}

#[inline(always)]
fn violation_generic(d: &Data, fz: &Feas, w: &[f64], scratch: &mut Vec<f64>) -> f64 {
    let (t_count, dof) = (d.frames, d.dof);
    scratch.resize(3 * dof * t_count, 0.0);
    let (ang, rest) = scratch.split_at_mut(dof * t_count);
    let (vel, acc) = rest.split_at_mut(dof * t_count);
    joint_angles(d, fz, w, ang, None);
    let [pos_on, vel_on, acc_on, floor_on, coll_on] = fz.mask;
    let mut total = 0.0;
    for m in 0..dof {
        let row = &ang[m * t_count..(m + 1) * t_count];
        let (lo, hi, vmax, amax) = fz.limits[m];
        if pos_on {
            total += row
                .iter()
                .map(|&a| (a - hi).max(0.0) + (lo - a).max(0.0))
                .sum::<f64>();
        }
        if vel_on || (acc_on && amax.is_some()) {
            let v = &mut vel[m * t_count..(m + 1) * t_count];
            gradient_1d(row, fz.delta, v);
            if vel_on {
                total += v.iter().map(|x| (x.abs() - vmax).max(0.0)).sum::<f64>() / vmax;
            }
            if let Some(amax) = amax.filter(|_| acc_on) {
                let a = &mut acc[m * t_count..(m + 1) * t_count];
                gradient_1d(v, fz.delta, a);
                total += a.iter().map(|x| (x.abs() - amax).max(0.0)).sum::<f64>() / amax;
            }
        }
    }
    let floor = fz.floor.filter(|_| floor_on);
    if floor.is_some() || (coll_on && !fz.pairs.is_empty()) {
        total += capsule_violations(d, ang, floor, coll_on);
    }
    total / t_count as f64
}

/// θ̂ = limit(Wθ) of every frame in f64, `ang[m * frames + t]`, and with `slope` the limit's
/// slope (1, γ or 0).
fn joint_angles(d: &Data, fz: &Feas, w: &[f64], ang: &mut [f64], slope: Option<&mut [f64]>) {
    let (t_count, dof, cols) = (d.frames, d.dof, d.cols);
    ang.fill(0.0);
    // θ̂ = Wθ by spans of frames, so each span of θ stays in cache over all joints.
    const SPAN: usize = 512;
    for t0 in (0..t_count).step_by(SPAN) {
        let t1 = (t0 + SPAN).min(t_count);
        for m in 0..dof {
            let row = &mut ang[m * t_count + t0..m * t_count + t1];
            for c in 0..cols {
                let wmc = w[m * cols + c];
                let th = &fz.theta[c * t_count + t0..c * t_count + t1];
                for (a, th) in row.iter_mut().zip(th) {
                    *a = wmc.mul_add(*th, *a);
                }
            }
        }
    }
    let mut slope = slope;
    if let Some(s) = slope.as_deref_mut() {
        s.fill(1.0);
    }
    if d.kind.limited() {
        let gamma = d.gamma as f64;
        for m in 0..dof {
            let (lo, hi) = fz.jl[m];
            let row = &mut ang[m * t_count..(m + 1) * t_count];
            if let Some(s) = slope.as_deref_mut() {
                for (a, s) in row.iter().zip(&mut s[m * t_count..(m + 1) * t_count]) {
                    *s = crate::fitness::limit_slope(*a, lo, hi, gamma, d.jl_mode);
                }
            }
            for a in row.iter_mut() {
                *a = crate::fitness::limit(*a, lo, hi, gamma, d.jl_mode);
            }
        }
    }
}

simd_dispatch! {
    /// G and ∇G of genome `w` (§10, §13) into `dg`: the position, velocity and acceleration terms
    /// in f64 over whole joint series (their adjoints through numpy.gradient's transpose), the
    /// floor and self-collision terms in f32 lanes of [`BLOCK`] frames with the kernel's forward
    /// kinematics and closest points, their adjoints on the capsule ends summed as forces and
    /// moments from the tip (as [`crate::gradient`]), then ∂G/∂W_jc = Σ_t ∂G/∂θ̂_j(t) slope θ_c(t).
    fn genome_violation_gradient(d: &Data, w: &[f64], dg: &mut [f64]) -> f64 => violation_gradient_generic(d, w, dg)
}

#[inline(always)]
fn violation_gradient_generic(d: &Data, w: &[f64], dg: &mut [f64]) -> f64 {
    let fz = &d.feas;
    let (t_count, dof, cols) = (d.frames, d.dof, d.cols);
    let inv_t = 1.0 / t_count as f64;
    let mut ang = vec![0.0; dof * t_count];
    let mut slope = vec![1.0; dof * t_count];
    joint_angles(d, fz, w, &mut ang, Some(&mut slope));
    // ∂G/∂θ̂ per joint and frame from the joint-space terms.
    let mut adj = vec![0.0; dof * t_count];
    let [pos_on, vel_on, acc_on, floor_on, coll_on] = fz.mask;
    let mut total = 0.0;
    let mut vel = vec![0.0; t_count];
    let mut acc = vec![0.0; t_count];
    let mut dvel = vec![0.0; t_count];
    let mut dacc = vec![0.0; t_count];
    for m in 0..dof {
        let row = &ang[m * t_count..(m + 1) * t_count];
        let a_row = &mut adj[m * t_count..(m + 1) * t_count];
        let (lo, hi, vmax, amax) = fz.limits[m];
        if pos_on {
            for (&a, g) in row.iter().zip(a_row.iter_mut()) {
                total += (a - hi).max(0.0) + (lo - a).max(0.0);
                if a > hi {
                    *g += inv_t;
                } else if a < lo {
                    *g -= inv_t;
                }
            }
        }
        let amax = amax.filter(|_| acc_on);
        if vel_on || amax.is_some() {
            gradient_1d(row, fz.delta, &mut vel);
            dvel.fill(0.0);
            if vel_on {
                for (&v, g) in vel.iter().zip(dvel.iter_mut()) {
                    let excess = v.abs() - vmax;
                    if excess > 0.0 {
                        total += excess / vmax;
                        *g = v.signum() / vmax * inv_t;
                    }
                }
            }
            if let Some(amax) = amax {
                gradient_1d(&vel, fz.delta, &mut acc);
                dacc.fill(0.0);
                for (&a, g) in acc.iter().zip(dacc.iter_mut()) {
                    let excess = a.abs() - amax;
                    if excess > 0.0 {
                        total += excess / amax;
                        *g = a.signum() / amax * inv_t;
                    }
                }
                crate::gradient::gradient_transpose(&dacc, 1, fz.delta, &mut dvel);
            }
            crate::gradient::gradient_transpose(&dvel, 1, fz.delta, a_row);
        }
    }
    let floor = fz.floor.filter(|_| floor_on);
    let collide = coll_on && !fz.pairs.is_empty();
    let mut capsules = 0.0f64;
    if floor.is_some() || collide {
        // Per block: the capsule ends' adjoints, then forces and moments from the tip.
        let mut gends: Vec<Ends> = vec![[[[[0.0; BLOCK]; 3]; 2]; 2]; dof];
        let adj_t = inv_t as f32;
        capsules = capsule_blocks(d, &ang, floor, collide, |blk| {
            let CapsuleBlock {
                b,
                valid,
                pos,
                axes,
                ends,
            } = blk;
            let mut live: Lane = [0.0; BLOCK];
            live[..valid].fill(adj_t);
            for g in gends.iter_mut() {
                *g = [[[[0.0; BLOCK]; 3]; 2]; 2];
            }
            capsule_adjoints(d, ends, floor, collide, &live, &mut gends);
            // Link i's origin and corner move with joints < i, its end with joints ≤ i:
            // forces and moments at "moved by the first k joints", k = i (start) and i + 1.
            let mut force = [[0.0f32; BLOCK]; 3];
            let mut moment = [[0.0f32; BLOCK]; 3];
            let add =
                |force: &mut [Lane; 3], moment: &mut [Lane; 3], x: &[Lane; 3], g: &[Lane; 3]| {
                    for f in 0..BLOCK {
                        let (gx, gy, gz) = (g[0][f], g[1][f], g[2][f]);
                        let (px, py, pz) = (x[0][f], x[1][f], x[2][f]);
                        force[0][f] += gx;
                        force[1][f] += gy;
                        force[2][f] += gz;
                        moment[0][f] += py * gz - pz * gy;
                        moment[1][f] += pz * gx - px * gz;
                        moment[2][f] += px * gy - py * gx;
                    }
                };
            for j in (0..dof).rev() {
                // Points moved by the first j + 1 joints: link j's end, link j + 1's start
                // and corner.
                add(&mut force, &mut moment, &ends[j][1][1], &gends[j][1][1]);
                if j + 1 < dof {
                    for (leg, end) in [(0, 0), (0, 1), (1, 0)] {
                        add(
                            &mut force,
                            &mut moment,
                            &ends[j + 1][leg][end],
                            &gends[j + 1][leg][end],
                        );
                    }
                }
                for f in 0..valid {
                    adj[j * t_count + b + f] +=
                        joint_adjoint(d, pos, axes, &force, &moment, j, f) as f64;
                }
            }
        });
    }
    // ∂G/∂W_jc = Σ_t ∂G/∂θ̂_j(t) · slope · θ_c(t).
    dg.fill(0.0);
    for j in 0..dof {
        let a = &adj[j * t_count..(j + 1) * t_count];
        let s = &slope[j * t_count..(j + 1) * t_count];
        for c in 0..cols {
            let th = &fz.theta[c * t_count..(c + 1) * t_count];
            dg[j * cols + c] = a.iter().zip(s).zip(th).map(|((a, s), th)| a * s * th).sum();
        }
    }
    let g = (total + capsules) * inv_t;
    if g.is_finite() {
        g
    } else {
        f64::INFINITY
    }
}

/// The adjoints of the floor and self-collision terms (each × `live`: 1/T, 0 past the motion)
/// on the capsule ends `ends` into `gends`: the floor's lowest end of a leg gets −z, a pair's
/// closest points −n (1 − s), −n s on one segment and n (1 − t), n t on the other (n the unit
/// vector between them), as [`crate::gradient`].
#[inline(always)]
fn capsule_adjoints(
    d: &Data,
    ends: &[Ends],
    floor: Option<f32>,
    collide: bool,
    live: &Lane,
    gends: &mut [Ends],
) {
    let fz = &d.feas;
    if let Some(zf) = floor {
        for i in 1..d.dof {
            let r = fz.radius[i];
            for leg in 0..2 {
                if !fz.legs[i][leg] {
                    continue;
                }
                for f in 0..BLOCK {
                    let (a, e) = (ends[i][leg][0][2][f], ends[i][leg][1][2][f]);
                    if zf + r - a.min(e) > 0.0 {
                        let end = if a <= e { 0 } else { 1 };
                        gends[i][leg][end][2][f] -= live[f];
                    }
                }
            }
        }
    }
    if collide {
        for &(j, k) in &fz.pairs {
            let reach = fz.radius[j] + fz.radius[k];
            for lj in 0..2 {
                for lk in 0..2 {
                    if !(fz.legs[j][lj]
                        && fz.legs[k][lk]
                        && near(&ends[j][lj], &ends[k][lk], reach))
                    {
                        continue;
                    }
                    for f in 0..BLOCK {
                        let (sv, tv, v, dist) = closest_of(&ends[j][lj], &ends[k][lk], f);
                        // Intersecting legs: a zero norm contributes 0 (f32 rounding
                        // makes distances below 10 µm noise; `gradient.rs` uses 1e-9 m).
                        if reach - dist <= 0.0 || dist < 1e-5 {
                            continue;
                        }
                        let scale = -live[f] / dist;
                        for c in 0..3 {
                            let n = v[c] * scale;
                            gends[j][lj][0][c][f] += n * (1.0 - sv);
                            gends[j][lj][1][c][f] += n * sv;
                            gends[k][lk][0][c][f] -= n * (1.0 - tv);
                            gends[k][lk][1][c][f] -= n * tv;
                        }
                    }
                }
            }
        }
    }
}

/// Segment ends of one link: [leg (d, a)][start, end] as 3 lanes.
type Ends = [[[Lane; 3]; 2]; 2];

/// Σ over frames of the floor and self-collision violations, in f32 lanes.
#[inline(always)]
fn capsule_violations(d: &Data, ang: &[f64], floor: Option<f32>, coll: bool) -> f64 {
    capsule_blocks(d, ang, floor, coll, |_| {})
}

/// One block of [`capsule_blocks`]: where it starts, its frames, and the joint positions, axes
/// and capsule ends of its lanes.
struct CapsuleBlock<'a> {
    b: usize,
    valid: usize,
    pos: &'a [Lane],
    axes: &'a [Lane],
    ends: &'a [Ends],
}

/// Σ over frames of the floor and self-collision violations of the joint angles `ang`
/// (`[m * frames + t]`), block by block in f32 lanes (forward kinematics, capsule ends,
/// distances), calling `each` with every block's geometry (for the adjoints of ∇G).
#[inline(always)]
fn capsule_blocks(
    d: &Data,
    ang: &[f64],
    floor: Option<f32>,
    coll: bool,
    mut each: impl FnMut(CapsuleBlock<'_>),
) -> f64 {
    let (t_count, dof) = (d.frames, d.dof);
    let mut lanes: Vec<Lane> = vec![[0.0; BLOCK]; dof];
    let mut pos: Vec<Lane> = vec![[0.0; BLOCK]; dof * 3];
    let mut axes: Vec<Lane> = vec![[0.0; BLOCK]; dof * 3];
    let mut ends: Vec<Ends> = vec![[[[[0.0; BLOCK]; 3]; 2]; 2]; dof];
    let mut total = 0.0f64;
    for b in (0..t_count).step_by(BLOCK) {
        let valid = (t_count - b).min(BLOCK);
        for (m, l) in lanes.iter_mut().enumerate() {
            for f in 0..BLOCK {
                l[f] = ang[m * t_count + (b + f).min(t_count - 1)] as f32;
            }
        }
        block_fk(d, &lanes, &mut pos, Some(&mut axes));
        let mut acc: Lane = [0.0; BLOCK];
        block_capsules(d, &pos, &axes, floor, coll, &mut ends, &mut acc);
        total += acc[..valid].iter().map(|&x| x as f64).sum::<f64>();
        each(CapsuleBlock {
            b,
            valid,
            pos: &pos,
            axes: &axes,
            ends: &ends,
        });
    }
    total
}

/// Adds the floor (`floor`: the plane's height) and self-collision (`coll`) violations of one
/// block to `acc`, from the joint positions and z axes of T_m (§10 capsules: link i's d-leg
/// from o_{i−1} along z_{i−1}, then its a-leg to o_i).
#[inline(always)]
fn block_capsules(
    d: &Data,
    pos: &[Lane],
    axes: &[Lane],
    floor: Option<f32>,
    coll: bool,
    ends: &mut [Ends],
    acc: &mut Lane,
) {
    let fz = &d.feas;
    let collide = coll && !fz.pairs.is_empty();
    if floor.is_none() && !collide {
        return;
    }
    for i in 0..d.dof {
        let leg = d.leg[i];
        for c in 0..3 {
            let (origin, z) = if i == 0 {
                ([d.first[c * 4 + 3]; BLOCK], [d.first[c * 4 + 2]; BLOCK])
            } else {
                (pos[(i - 1) * 3 + c], axes[(i - 1) * 3 + c])
            };
            let mut corner = [0.0; BLOCK];
            for f in 0..BLOCK {
                corner[f] = origin[f] + leg * z[f];
            }
            ends[i][0][0][c] = origin;
            ends[i][0][1][c] = corner;
            ends[i][1][0][c] = corner;
            ends[i][1][1][c] = pos[i * 3 + c];
        }
    }
    if let Some(zf) = floor {
        for i in 1..d.dof {
            let r = fz.radius[i];
            for leg in 0..2 {
                if !fz.legs[i][leg] {
                    continue;
                }
                let (a, e) = (&ends[i][leg][0][2], &ends[i][leg][1][2]);
                for f in 0..BLOCK {
                    acc[f] += (zf + r - a[f].min(e[f])).max(0.0);
                }
            }
        }
    }
    if coll {
        for &(j, k) in &fz.pairs {
            let reach = fz.radius[j] + fz.radius[k];
            for lj in 0..2 {
                for lk in 0..2 {
                    if fz.legs[j][lj] && fz.legs[k][lk] {
                        segment_pair(&ends[j][lj], &ends[k][lk], reach, acc);
                    }
                }
            }
        }
    }
}

/// Adds max(0, reach − dist) per frame for two segments given as (start, end) lanes, unless
/// their bounding spheres are farther apart than `reach` in every frame of the block.
#[inline(always)]
fn segment_pair(s: &[[Lane; 3]; 2], u: &[[Lane; 3]; 2], reach: f32, acc: &mut Lane) {
    if !near(s, u, reach) {
        return;
    }
    for f in 0..BLOCK {
        let (_, _, v, _) = closest_of(s, u, f);
        acc[f] += (reach - (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()).max(0.0);
    }
}

/// Whether segments s and u may come within `reach` in some frame of the block: their
/// bounding spheres are not apart by more than it in every frame.
#[inline(always)]
fn near(s: &[[Lane; 3]; 2], u: &[[Lane; 3]; 2], reach: f32) -> bool {
    let mut near = false;
    for f in 0..BLOCK {
        let mut gap = 0.0f32;
        let (mut ls, mut lu) = (0.0f32, 0.0f32);
        for c in 0..3 {
            let ms = 0.5 * (s[0][c][f] + s[1][c][f]);
            let mu = 0.5 * (u[0][c][f] + u[1][c][f]);
            gap += (ms - mu) * (ms - mu);
            ls += (s[1][c][f] - s[0][c][f]).powi(2);
            lu += (u[1][c][f] - u[0][c][f]).powi(2);
        }
        let bound = 0.5 * (ls.sqrt() + lu.sqrt()) + reach;
        near |= gap <= bound * bound * 1.0001;
    }
    near
}

/// Frame f's closest points of segments s and u (Ericson §5.1.9, branch-free): (s, t,
/// v = (s₀ + s d₁) − (u₀ + t d₂), |v|).
#[inline(always)]
fn closest_of(s: &[[Lane; 3]; 2], u: &[[Lane; 3]; 2], f: usize) -> (f32, f32, [f32; 3], f32) {
    let p0 = [s[0][0][f], s[0][1][f], s[0][2][f]];
    let q0 = [u[0][0][f], u[0][1][f], u[0][2][f]];
    let d1 = [s[1][0][f] - p0[0], s[1][1][f] - p0[1], s[1][2][f] - p0[2]];
    let d2 = [u[1][0][f] - q0[0], u[1][1][f] - q0[1], u[1][2][f] - q0[2]];
    let r = [p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]];
    let dot = |x: [f32; 3], y: [f32; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    let (a, e, b) = (dot(d1, d1), dot(d2, d2), dot(d1, d2));
    let (c, g) = (dot(d1, r), dot(d2, r));
    let denom = a * e - b * b;
    // Parallel within f32 precision: s = 0 and t follows (Ericson §5.1.9).
    let s0 = if denom > 1e-6 * a * e {
        ((b * g - c * e) / denom).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let t0 = (b * s0 + g) / e;
    let s_lo = (-c / a).clamp(0.0, 1.0);
    let s_hi = ((b - c) / a).clamp(0.0, 1.0);
    let sv = if t0 < 0.0 {
        s_lo
    } else if t0 > 1.0 {
        s_hi
    } else {
        s0
    };
    let tv = t0.clamp(0.0, 1.0);
    let v = [
        r[0] + d1[0] * sv - d2[0] * tv,
        r[1] + d1[1] * sv - d2[1] * tv,
        r[2] + d1[2] * sv - d2[2] * tv,
    ];
    (sv, tv, v, dot(v, v).sqrt())
}

simd_dispatch! {
    /// f and ∇f of genome `w` (§13) into `df` (L values), for every fitness and both velocity
    /// variants, in f32 lanes of [`BLOCK`] frames with per-block pairwise sums and f64 across
    /// blocks, as the fitness.
    /// The same adjoint as [`crate::gradient`]: each joint position's adjoint gₘ, then per frame
    /// ∂f/∂θ̂_j = z_j · (Σ_{m≥j} pₘ × gₘ − o_j × Σ_{m≥j} gₘ), times the limit's slope, then
    /// ∂f/∂W_jc = Σ_t ∂f/∂θ̂_j(t) θ_c(t); the weighted V term adds ((u − q̇ⱼ)/|u − q̇ⱼ|) · q̇ₖ,
    /// the kinematic one adds numpy.gradient's transpose of its directions to the positions'
    /// adjoints (two passes over the motion, as the kinematic fitness).
    fn genome_gradient(d: &Data, w: &[f64], df: &mut [f64]) -> f64 => gradient_generic(d, w, df)
}

#[inline(always)]
fn gradient_generic(d: &Data, w64: &[f64], df: &mut [f64]) -> f64 {
    let (dof, n, cols) = (d.dof, d.n, d.cols);
    let TermWeights {
        d: wd,
        v: wv_on,
        e: we,
    } = d.kind.weights();
    let inv_t = 1.0 / d.frames as f32;
    let (cd, cv, ce) = (
        wd as f32 * inv_t,
        wv_on as f32 * d.lambda * inv_t,
        we as f32 * inv_t,
    );
    let kinematic = d.kinematic();
    // The weighted V term, block by block (the kinematic one: the first pass below).
    let use_v = wv_on != 0.0 && !kinematic;
    let w: Vec<f32> = w64.iter().map(|&x| x as f32).collect();
    let wv: Vec<f32> = (0..dof * n)
        .map(|mj| {
            let (m, j) = (mj / n, mj % n);
            match d.angle_mode {
                AngleMode::Z => w[m * cols + j],
                AngleMode::Xyz => (0..3).map(|c| w[m * cols + 3 * j + c]).sum(),
            }
        })
        .collect();
    let mut ang: Vec<Lane> = vec![[0.0; BLOCK]; dof];
    let mut slope: Vec<Lane> = vec![[1.0; BLOCK]; dof];
    let mut pos: Vec<Lane> = vec![[0.0; BLOCK]; dof * 3];
    let mut axes: Vec<Lane> = vec![[0.0; BLOCK]; dof * 3];
    // Adjoint of each joint position, 3 lanes per joint.
    let mut gp: Vec<Lane> = vec![[0.0; BLOCK]; dof * 3];
    let mut dw = vec![0.0f64; dof * cols];
    let mut dvw = vec![0.0f64; dof * n];
    let mut value = 0.0f64;
    // Kinematic V (§6): ṗ_m = numpy.gradient(p_m) · fps couples neighbouring frames, so a first
    // pass keeps the positions, axes and slopes of every frame, then sums V per frame with its
    // directions r_m(t) = Σ_j (ṗ_m − q̇_j)/|ṗ_m − q̇_j| and spreads them back onto the positions
    // through numpy.gradient's transpose: `gv`, which the backward sweep adds to each
    // position's adjoint.
    let store = if kinematic { dof * 3 * d.padded } else { 0 };
    let mut all_pos = vec![0.0f32; store];
    let mut all_axes = vec![0.0f32; store];
    let mut all_slope = vec![1.0f32; if kinematic { dof * d.padded } else { 0 }];
    let mut gv = vec![0.0f32; store];
    if kinematic {
        for b in (0..d.padded).step_by(BLOCK) {
            gradient_forward(d, &w, b, &mut ang, &mut slope, &mut pos, &mut axes);
            for mc in 0..dof * 3 {
                let o = mc * d.padded + b;
                all_pos[o..o + BLOCK].copy_from_slice(&pos[mc]);
                all_axes[o..o + BLOCK].copy_from_slice(&axes[mc]);
            }
            for (m, sm) in slope.iter().enumerate() {
                all_slope[m * d.padded + b..m * d.padded + b + BLOCK].copy_from_slice(sm);
            }
        }
        let last = d.frames - 1;
        let wvl = wv_on as f32 * d.lambda;
        let mut vel = [[0.0f32; BLOCK]; 3];
        for b in (0..d.padded).step_by(BLOCK) {
            let valid = (d.frames - b).min(BLOCK);
            let mut acc: Lane = [0.0; BLOCK];
            for m in 0..dof {
                kinematic_velocity(d, &all_pos, m, b, &mut vel);
                let mut r = [[0.0f32; BLOCK]; 3];
                for j in 0..n {
                    let o = j * d.padded + b;
                    let (qx, qy, qz) = (lane(&d.qd[0], o), lane(&d.qd[1], o), lane(&d.qd[2], o));
                    for f in 0..BLOCK {
                        let (dx, dy, dz) =
                            (vel[0][f] - qx[f], vel[1][f] - qy[f], vel[2][f] - qz[f]);
                        let len = (dx * dx + dy * dy + dz * dz).sqrt();
                        let inv = if len > 0.0 { 1.0 / len } else { 0.0 };
                        acc[f] += wvl * len;
                        r[0][f] += dx * inv;
                        r[1][f] += dy * inv;
                        r[2][f] += dz * inv;
                    }
                }
                for f in 0..valid {
                    let (lo, hi, h) = kinematic_stencil(b + f, last);
                    for (c, rc) in r.iter().enumerate() {
                        let x = rc[f] * cv * d.fps / h;
                        let row = (m * 3 + c) * d.padded;
                        gv[row + hi] += x;
                        gv[row + lo] -= x;
                    }
                }
            }
            value += pairwise(&acc[..valid]) as f64;
        }
    }
    for b in (0..d.padded).step_by(BLOCK) {
        let valid = (d.frames - b).min(BLOCK);
        // Lanes past the motion's end contribute nothing.
        let mut live: Lane = [0.0; BLOCK];
        live[..valid].fill(1.0);
        if kinematic {
            // Stored by the first pass.
            for mc in 0..dof * 3 {
                let o = mc * d.padded + b;
                pos[mc].copy_from_slice(lane(&all_pos, o));
                axes[mc].copy_from_slice(lane(&all_axes, o));
            }
            for (m, sm) in slope.iter_mut().enumerate() {
                sm.copy_from_slice(lane(&all_slope, m * d.padded + b));
            }
        } else {
            gradient_forward(d, &w, b, &mut ang, &mut slope, &mut pos, &mut axes);
        }
        for g in gp.iter_mut() {
            g.fill(0.0);
        }
        let mut acc: Lane = [0.0; BLOCK];
        for m in 0..dof {
            let (px, py, pz) = (pos[m * 3], pos[m * 3 + 1], pos[m * 3 + 2]);
            let mut g = [[0.0f32; BLOCK]; 3];
            let mut add_distance = |x: &[Vec<f32>; 3], o: usize, weight: f32, c_adj: f32| {
                let (qx, qy, qz) = (lane(&x[0], o), lane(&x[1], o), lane(&x[2], o));
                for f in 0..BLOCK {
                    let (dx, dy, dz) = (px[f] - qx[f], py[f] - qy[f], pz[f] - qz[f]);
                    let sq = dx * dx + dy * dy + dz * dz;
                    let len = sq.sqrt();
                    let inv = if len > 0.0 { c_adj / len } else { 0.0 };
                    acc[f] += weight * len;
                    g[0][f] += dx * inv;
                    g[1][f] += dy * inv;
                    g[2][f] += dz * inv;
                }
            };
            if wd != 0.0 {
                for j in 0..n {
                    add_distance(&d.q, j * d.padded + b, wd as f32, cd);
                }
            }
            if we != 0.0 {
                for &(_, j) in d.pairs.iter().filter(|(pm, _)| *pm == m) {
                    add_distance(&d.q, j * d.padded + b, we as f32, ce);
                }
            }
            for c in 0..3 {
                for f in 0..BLOCK {
                    gp[m * 3 + c][f] = g[c][f] * live[f];
                }
                if kinematic {
                    let v = lane(&gv, (m * 3 + c) * d.padded + b);
                    for f in 0..BLOCK {
                        gp[m * 3 + c][f] += v[f];
                    }
                }
            }
            if use_v {
                let mut u = [[0.0f32; BLOCK]; 3];
                for j in 0..n {
                    let wmj = wv[m * n + j];
                    for (c, uc) in u.iter_mut().enumerate() {
                        let qd = lane(&d.qd[c], j * d.padded + b);
                        for f in 0..BLOCK {
                            uc[f] += wmj * qd[f];
                        }
                    }
                }
                let mut r = [[0.0f32; BLOCK]; 3];
                for j in 0..n {
                    let o = j * d.padded + b;
                    let (qx, qy, qz) = (lane(&d.qd[0], o), lane(&d.qd[1], o), lane(&d.qd[2], o));
                    for f in 0..BLOCK {
                        let (dx, dy, dz) = (u[0][f] - qx[f], u[1][f] - qy[f], u[2][f] - qz[f]);
                        let len = (dx * dx + dy * dy + dz * dz).sqrt();
                        let inv = if len > 0.0 { live[f] / len } else { 0.0 };
                        acc[f] += wv_on as f32 * d.lambda * len;
                        r[0][f] += dx * inv;
                        r[1][f] += dy * inv;
                        r[2][f] += dz * inv;
                    }
                }
                for k in 0..n {
                    let o = k * d.padded + b;
                    let mut t: Lane = [0.0; BLOCK];
                    for c in 0..3 {
                        let qd = lane(&d.qd[c], o);
                        for f in 0..BLOCK {
                            t[f] += r[c][f] * qd[f];
                        }
                    }
                    dvw[m * n + k] += (cv * pairwise(&t)) as f64;
                }
            }
        }
        value += pairwise(&acc[..valid]) as f64;
        // Backward: suffix sums of forces and moments, then ∂f/∂θ̂_j and ∂f/∂W_jc.
        let mut force = [[0.0f32; BLOCK]; 3];
        let mut moment = [[0.0f32; BLOCK]; 3];
        for j in (0..dof).rev() {
            for f in 0..BLOCK {
                let (gx, gy, gz) = (gp[j * 3][f], gp[j * 3 + 1][f], gp[j * 3 + 2][f]);
                let (x, y, z) = (pos[j * 3][f], pos[j * 3 + 1][f], pos[j * 3 + 2][f]);
                force[0][f] += gx;
                force[1][f] += gy;
                force[2][f] += gz;
                moment[0][f] += y * gz - z * gy;
                moment[1][f] += z * gx - x * gz;
                moment[2][f] += x * gy - y * gx;
            }
            let mut dth: Lane = [0.0; BLOCK];
            for f in 0..BLOCK {
                dth[f] = joint_adjoint(d, &pos, &axes, &force, &moment, j, f) * slope[j][f];
            }
            for c in 0..cols {
                let th = lane(&d.theta, c * d.padded + b);
                let mut t: Lane = [0.0; BLOCK];
                for f in 0..BLOCK {
                    t[f] = dth[f] * th[f];
                }
                dw[j * cols + c] += pairwise(&t) as f64;
            }
        }
    }
    for m in 0..dof {
        for j in 0..n {
            match d.angle_mode {
                AngleMode::Z => dw[m * cols + j] += dvw[m * n + j],
                AngleMode::Xyz => {
                    for c in 0..3 {
                        dw[m * cols + 3 * j + c] += dvw[m * n + j];
                    }
                }
            }
        }
    }
    df.copy_from_slice(&dw);
    value * inv_t as f64
}

/// θ̂ (after the limit), its slope ∂θ̂/∂(Wθ) (1, γ or 0), the joint positions and the axes of
/// block b, for [`gradient_generic`].
#[inline(always)]
fn gradient_forward(
    d: &Data,
    w: &[f32],
    b: usize,
    ang: &mut [Lane],
    slope: &mut [Lane],
    pos: &mut [Lane],
    axes: &mut [Lane],
) {
    let (dof, cols) = (d.dof, d.cols);
    let limited = d.kind.limited();
    for m in 0..dof {
        let am = &mut ang[m];
        am.fill(0.0);
        for c in 0..cols {
            let wmc = w[m * cols + c];
            let th = lane(&d.theta, c * d.padded + b);
            for f in 0..BLOCK {
                am[f] += wmc * th[f];
            }
        }
        if limited {
            let [lo, hi] = d.jl[m];
            let (g, clamp) = (d.gamma, d.jl_mode == JlMode::Clamp);
            let sm = &mut slope[m];
            for f in 0..BLOCK {
                let v = am[f];
                let out = v >= hi || v < lo;
                am[f] = if !out {
                    v
                } else if clamp {
                    v.clamp(lo, hi)
                } else {
                    g * v
                };
                sm[f] = if !out {
                    1.0
                } else if clamp {
                    0.0
                } else {
                    g
                };
            }
        }
    }
    block_fk(d, ang, pos, Some(axes));
}

/// ∂F/∂θ̂_j at lane f from the forces F and moments Σ x × g of the points joint j moves (summed
/// from the tip): z_j · (moment − o_j × F) for a revolute joint, z_j · F for a prismatic one
/// (∂x/∂q_j = z_j × (x − o_j) or z_j; z_j, o_j joint j's axis and origin, fixed for joint 1).
#[inline(always)]
fn joint_adjoint(
    d: &Data,
    pos: &[Lane],
    axes: &[Lane],
    force: &[Lane; 3],
    moment: &[Lane; 3],
    j: usize,
    f: usize,
) -> f32 {
    let first = &d.first;
    let (ox, oy, oz, zx, zy, zz) = if j == 0 {
        (first[3], first[7], first[11], first[2], first[6], first[10])
    } else {
        let k = (j - 1) * 3;
        (
            pos[k][f],
            pos[k + 1][f],
            pos[k + 2][f],
            axes[k][f],
            axes[k + 1][f],
            axes[k + 2][f],
        )
    };
    let (fx, fy, fz) = (force[0][f], force[1][f], force[2][f]);
    let (lx, ly, lz) = if d.prismatic[j] {
        (fx, fy, fz)
    } else {
        (
            moment[0][f] - (oy * fz - oz * fy),
            moment[1][f] - (oz * fx - ox * fz),
            moment[2][f] - (ox * fy - oy * fx),
        )
    };
    zx * lx + zy * ly + zz * lz
}

/// numpy.gradient of joint m's position × fps for the frames of block b.
#[inline(always)]
fn kinematic_velocity(d: &Data, full: &[f32], m: usize, b: usize, vel: &mut [Lane; 3]) {
    let last = d.frames - 1;
    for (c, out) in vel.iter_mut().enumerate() {
        let row = &full[(m * 3 + c) * d.padded..(m * 3 + c + 1) * d.padded];
        for f in 0..BLOCK {
            let (lo, hi, h) = kinematic_stencil((b + f).min(last), last);
            out[f] = (row[hi] - row[lo]) / h * d.fps;
        }
    }
}

/// numpy.gradient's stencil at frame t of 0..=last: ṗ(t) = (p(hi) − p(lo)) / h (central,
/// one-sided at the ends; 0 for a single frame).
#[inline(always)]
fn kinematic_stencil(t: usize, last: usize) -> (usize, usize, f32) {
    if t == 0 {
        (0, 1.min(last), 1.0)
    } else if t == last {
        (t - 1, t, 1.0)
    } else {
        (t - 1, t + 1, 2.0)
    }
}

/// sin and cos in f32, branch-free so it vectorises: reduction to [−π/4, π/4] by multiples of
/// π/2 (two-constant Cody–Waite), minimax polynomials, quadrant selection. |error| < 2e-7 for
/// |x| < 1e4.
#[inline(always)]
pub fn sincos(x: f32) -> (f32, f32) {
    const TWO_OVER_PI: f32 = std::f32::consts::FRAC_2_PI;
    const PIO2_HI: f32 = 1.570_796_4;
    const PIO2_LO: f32 = -4.371_139e-8;
    let q = (x * TWO_OVER_PI + 0.5).floor();
    let r = (x - q * PIO2_HI) - q * PIO2_LO;
    let r2 = r * r;
    let s = r + r
        * r2
        * (-1.666_666_6e-1 + r2 * (8.333_331e-3 + r2 * (-1.984_09e-4 + r2 * 2.752_6e-6)));
    let c =
        1.0 + r2 * (-0.5 + r2 * (4.166_664_6e-2 + r2 * (-1.388_731_6e-3 + r2 * 2.443_315_7e-5)));
    // Quadrant k = q mod 4 selects (sin, cos) = (s, c), (c, −s), (−s, −c), (−c, s);
    // written as selects so the loop stays vectorised.
    let k = q - 4.0 * (q * 0.25).floor();
    let swap = k == 1.0 || k == 3.0;
    let (sv, cv) = if swap { (c, s) } else { (s, c) };
    let sv = if k >= 2.0 { -sv } else { sv };
    let cv = if k == 1.0 || k == 2.0 { -cv } else { cv };
    (sv, cv)
}

#[cfg(test)]
mod tests {
    use super::sincos;

    #[test]
    fn sincos_is_accurate() {
        let mut worst = 0.0f64;
        let mut x = -100.0f64;
        while x < 100.0 {
            let (s, c) = sincos(x as f32);
            let xf = x as f32 as f64;
            worst = worst
                .max((s as f64 - xf.sin()).abs())
                .max((c as f64 - xf.cos()).abs());
            x += 0.001_3;
        }
        assert!(worst < 1e-5, "worst error {worst}");
    }
}
