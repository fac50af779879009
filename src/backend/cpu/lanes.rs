//! Fixed-length f32 lanes and the arithmetic the kernels share: square roots (exact or by
//! `rsqrt` with a Newton step where the CPU has it), chunks of lanes, pairwise sums, `sincos`.

use super::*;

/// Adds `w · sqrt(sq[f])` to `acc[f]` for a whole lane: the square roots are the kernel's
/// bottleneck (2·M·n per frame), so each SIMD level gets its fastest accurate form.
pub(super) trait Roots {
    fn acc(acc: &mut Chunk, sq: &Chunk, w: f32);
}

/// IEEE square root (vectorised by the compiler where the target allows).
pub(super) struct Exact;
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
pub(super) struct Rsqrt512;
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
pub(super) unsafe fn rsqrt512(acc: &mut Chunk, sq: &Chunk, w: f32) {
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
pub(super) struct Rsqrt256;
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
pub(super) unsafe fn rsqrt256(acc: &mut Chunk, sq: &Chunk, w: f32) {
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

/// Frames per register-resident chunk: one AVX-512 register, two AVX2 ones.
pub(super) const CHUNK: usize = 16;
pub(super) type Chunk = [f32; CHUNK];

#[inline(always)]
pub(super) fn chunk(v: &[f32], o: usize) -> Chunk {
    v[o..o + CHUNK].try_into().expect("chunk in range")
}

/// acc += w · |a − x_j| over a chunk of frames, x_j read from `x[c][o..o + CHUNK]`.
#[inline(always)]
pub(super) fn distance_acc<R: Roots>(
    acc: &mut Chunk,
    a: &[Chunk; 3],
    x: &[Vec<f32>; 3],
    o: usize,
    w: f32,
) {
    let (xx, xy, xz) = (chunk(&x[0], o), chunk(&x[1], o), chunk(&x[2], o));
    let mut sq: Chunk = [0.0; CHUNK];
    for f in 0..CHUNK {
        let (dx, dy, dz) = (a[0][f] - xx[f], a[1][f] - xy[f], a[2][f] - xz[f]);
        sq[f] = dx * dx + dy * dy + dz * dz;
    }
    R::acc(acc, &sq, w);
}

#[inline(always)]
pub(super) fn lane(v: &[f32], o: usize) -> &Lane {
    v[o..o + BLOCK].try_into().expect("block in range")
}

/// Pairwise sum of up to BLOCK values.
#[inline(always)]
pub(super) fn pairwise(v: &[f32]) -> f32 {
    if v.len() <= 8 {
        return v.iter().sum();
    }
    let h = v.len() / 2;
    pairwise(&v[..h]) + pairwise(&v[h..])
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
