//! `cpu`: the fast f32 evaluator. Individuals run in parallel on rayon's pool; inside one
//! individual, frames are processed in blocks of [`BLOCK`] with every quantity stored as a
//! structure of arrays over the block's frames, so each inner loop is a fixed-length loop
//! over frames that the compiler turns into SIMD (AVX-512, AVX2 or SSE, chosen at run time).
//!
//! Precision (§8): per-frame sums are accumulated in f32 (at most 2·M·n terms each), the
//! block's frames are summed in f32 pairwise, and blocks are summed in f64.

// The kernels index several fixed-size lanes in lockstep (`a[f]`, `b[f]`, `c[f]`); that is the
// form LLVM vectorises and the clearest way to read them.
#![allow(clippy::needless_range_loop)]

use rayon::prelude::*;

use super::{check_shapes, Evaluator};
use crate::error::Result;
use crate::fitness::{FitnessKind, JlMode, Problem, TermWeights, VelocityMode};
use crate::mocap::features::AngleMode;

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
    /// DH constants per joint: d, a, sin α, cos α, offset, lo, hi.
    dh: Vec<[f32; 7]>,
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
}

/// The fast CPU evaluator.
pub struct Cpu {
    data: Data,
    threads: usize,
    /// The problem itself, for G (§10) by the f64 definition.
    problem: Problem,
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
        let dh = problem
            .robot
            .joints
            .iter()
            .map(|j| {
                [
                    j.d as f32,
                    j.a as f32,
                    j.alpha.sin() as f32,
                    j.alpha.cos() as f32,
                    j.offset as f32,
                    j.jl_range().0 as f32,
                    j.jl_range().1 as f32,
                ]
            })
            .collect();
        let p = &problem.params;
        Ok(Cpu {
            data: Data {
                frames: t_count,
                padded,
                dof: problem.dof(),
                n,
                cols,
                dh,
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
            },
            threads: rayon::current_num_threads(),
            problem: problem.clone(),
        })
    }
}

impl Evaluator for Cpu {
    fn describe(&self) -> String {
        format!("cpu (f32, {} threads, {})", self.threads, simd_level())
    }

    /// G by the f64 definition on the host threads (no SIMD kernel for §10 yet).
    fn violations(&mut self, genomes: &[f64], out: &mut [f64]) -> Result<()> {
        super::host_violations(&self.problem, genomes, out, self.threads)
    }

    fn gradients(
        &mut self,
        genomes: &[f64],
        with_g: bool,
        out: &mut super::Gradients,
    ) -> Result<()> {
        super::host_gradients(&self.problem, genomes, with_g, out, self.threads)
    }

    fn evaluate(&mut self, genomes: &[f64], out: &mut [f64]) -> Result<()> {
        let d = &self.data;
        let genes = d.dof * d.cols;
        check_shapes(genes, genomes, out)?;
        let group = if d.kinematic() { 1 } else { GROUP };
        out.par_chunks_mut(group)
            .zip(genomes.par_chunks(group * genes))
            .for_each_init(
                || Scratch::new(d),
                |scratch, (o, w)| {
                    evaluate_group(d, w, o.len(), scratch);
                    for (o, &f) in o.iter_mut().zip(&scratch.totals) {
                        *o = if f.is_finite() { f } else { f64::INFINITY };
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
    full: Vec<f32>,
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
            full,
        }
    }
}

impl Data {
    /// Whether the velocity term uses ṗ from the joint positions over time.
    fn kinematic(&self) -> bool {
        self.kind.weights().uses_velocity() && self.velocity == VelocityMode::Kinematic
    }
}

/// Evaluates `k` ≤ GROUP individuals (`w` holds their genomes) into `s.totals[..k]`.
fn evaluate_group(d: &Data, w: &[f64], k: usize, s: &mut Scratch) {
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
            return unsafe { group_avx512(d, s, k) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: as above.
            return unsafe { group_avx2(d, s, k) };
        }
    }
    group_generic::<Exact>(d, s, k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
unsafe fn group_avx512(d: &Data, s: &mut Scratch, k: usize) {
    group_generic::<Rsqrt512>(d, s, k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn group_avx2(d: &Data, s: &mut Scratch, k: usize) {
    group_generic::<Rsqrt256>(d, s, k)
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
        // SAFETY: Rsqrt512 is only instantiated inside `individual_avx512`, which runs after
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
fn group_generic<R: Roots>(d: &Data, s: &mut Scratch, k: usize) {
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
        full,
    } = s;
    if kinematic {
        debug_assert_eq!(
            k, 1,
            "kinematic velocity evaluates one individual at a time"
        );
        for b in (0..d.padded).step_by(BLOCK) {
            block_positions(d, &w[..genes], b, pos);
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
                block_positions(d, &w[i * genes..(i + 1) * genes], b, pos);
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
        }
    }
    for t in totals[..k].iter_mut() {
        *t /= d.frames as f64;
    }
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
/// positions into `pos[m * 3 + c]`. Each step is its own loop over the block's frames so that
/// every one of them vectorises.
#[inline(always)]
fn block_positions(d: &Data, w: &[f32], b: usize, pos: &mut [Lane]) {
    // Rotation R (3×3, row-major) and translation p of T_m, as lanes.
    let mut r: [Lane; 9] = [[0.0; BLOCK]; 9];
    for i in [0, 4, 8] {
        r[i] = [1.0; BLOCK];
    }
    let mut p: [Lane; 3] = [[0.0; BLOCK]; 3];
    let mut ang: Lane = [0.0; BLOCK];
    let mut st: Lane = [0.0; BLOCK];
    let mut ct: Lane = [0.0; BLOCK];
    let limited = d.kind.limited();
    for m in 0..d.dof {
        ang.fill(0.0);
        for c in 0..d.cols {
            let wmc = w[m * d.cols + c];
            let th = lane(&d.theta, c * d.padded + b);
            for f in 0..BLOCK {
                ang[f] += wmc * th[f];
            }
        }
        let [dd, a, sa, ca, off, lo, hi] = d.dh[m];
        if limited {
            match d.jl_mode {
                JlMode::Scale => {
                    let g = d.gamma;
                    for x in ang.iter_mut() {
                        let v = *x;
                        *x = if v >= hi || v < lo { g * v } else { v };
                    }
                }
                JlMode::Clamp => {
                    for x in ang.iter_mut() {
                        *x = x.clamp(lo, hi);
                    }
                }
            }
        }
        for f in 0..BLOCK {
            let (s, c) = sincos(ang[f] + off);
            st[f] = s;
            ct[f] = c;
        }
        // T ← T · A with A = [[ct, −st·ca, st·sa, a·ct], [st, ct·ca, −ct·sa, a·st], [0, sa, ca, d]].
        for row in 0..3 {
            let (r0, r1, r2) = (row * 3, row * 3 + 1, row * 3 + 2);
            for f in 0..BLOCK {
                let (x0, x1, x2) = (r[r0][f], r[r1][f], r[r2][f]);
                let (s, c) = (st[f], ct[f]);
                p[row][f] += a * (x0 * c + x1 * s) + dd * x2;
                r[r0][f] = x0 * c + x1 * s;
                r[r1][f] = ca * (x1 * c - x0 * s) + sa * x2;
                r[r2][f] = sa * (x0 * s - x1 * c) + ca * x2;
            }
        }
        pos[m * 3] = p[0];
        pos[m * 3 + 1] = p[1];
        pos[m * 3 + 2] = p[2];
    }
}

/// numpy.gradient of joint m's position × fps for the frames of block b.
#[inline(always)]
fn kinematic_velocity(d: &Data, full: &[f32], m: usize, b: usize, vel: &mut [Lane; 3]) {
    let last = d.frames - 1;
    for (c, out) in vel.iter_mut().enumerate() {
        let row = &full[(m * 3 + c) * d.padded..(m * 3 + c + 1) * d.padded];
        for f in 0..BLOCK {
            let t = (b + f).min(last);
            let (lo, hi, h) = if t == 0 {
                (0, 1.min(last), 1.0)
            } else if t == last {
                (t - 1, t, 1.0)
            } else {
                (t - 1, t + 1, 2.0)
            };
            out[f] = (row[hi] - row[lo]) / h * d.fps;
        }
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
