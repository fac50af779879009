//! Signal filters of SPEC.md §5: the MoCap Toolbox "fast" time derivative (forward
//! differences, zero-phase order-2 Butterworth low-pass, `filtfilt`) and the
//! Savitzky–Golay second derivative used for accelerations in reports.
//!
//! Everything here is a pure function on `f64` slices with no dependencies. Each function
//! reproduces a SciPy routine to rounding error (checked against values produced by
//! `tests/data/make_filter_reference.py`, see `tests/filter_reference.rs`):
//!
//! | here                 | SciPy                                                                      |
//! |----------------------|----------------------------------------------------------------------------|
//! | [`butter2_lowpass`]  | `scipy.signal.butter(2, wn)`                                               |
//! | [`filtfilt`]         | `scipy.signal.filtfilt(b, a, x, padlen=6)` (= MATLAB `filtfilt`, 3 taps)   |
//! | [`velocity`]         | `np.r_[d[:1], d] * fps`, `d = filtfilt(b, a, np.diff(q), padlen=6)`        |
//! | [`savgol_accel`]     | `scipy.signal.savgol_filter(q, 11, 3, deriv=2, delta=1/fps, mode='interp')`|
//!
//! The `_into` / `_in_place` variants write into caller-provided storage and allocate
//! nothing, for the hot path (hundreds of signals of up to tens of thousands of frames).

/// Number of samples `filtfilt` reflects at each end: 3·(N−1) with N = 3 taps (MATLAB's
/// `nfact`, SciPy's `padlen=6`). The input must be strictly longer than this.
pub const PADLEN: usize = 6;

/// Normalised cutoff (fraction of Nyquist) of the §5 velocity low-pass.
pub const VELOCITY_CUTOFF: f64 = 0.2;

/// Shortest motion §5 accepts: T−1 forward differences must be longer than [`PADLEN`].
pub const MIN_VELOCITY_FRAMES: usize = PADLEN + 2;

/// Savitzky–Golay window length of §5 (polynomial order 3).
pub const SAVGOL_WINDOW: usize = 11;

const SAVGOL_HALF: usize = SAVGOL_WINDOW / 2;

/// Butterworth low-pass coefficients `(b, a)` for order 2, normalised cutoff `wn` (fraction of
/// Nyquist, 0 < wn < 1), as `scipy.signal.butter(2, wn)` returns them (bilinear transform with
/// prewarping). `a[0]` is 1.
///
/// With K = tan(π·wn/2) and n = 1 + √2·K + K²:
/// b = K²/n · [1, 2, 1], a = [1, 2(K²−1)/n, (1 − √2·K + K²)/n].
///
/// # Panics
/// If `wn` is not in the open interval (0, 1) (SciPy raises `ValueError` there).
pub fn butter2_lowpass(wn: f64) -> ([f64; 3], [f64; 3]) {
    assert!(
        wn > 0.0 && wn < 1.0,
        "butter2_lowpass: normalised cutoff must be in (0, 1), got {wn}"
    );
    let k = (std::f64::consts::FRAC_PI_2 * wn).tan();
    let k2 = k * k;
    let s = std::f64::consts::SQRT_2 * k;
    let norm = 1.0 + s + k2;
    let b0 = k2 / norm;
    (
        [b0, 2.0 * b0, b0],
        [1.0, 2.0 * (k2 - 1.0) / norm, (1.0 - s + k2) / norm],
    )
}

/// A 3-tap IIR filter in direct form II transposed, normalised so that a\[0\] = 1, with the
/// steady-state initial state of `scipy.signal.lfilter_zi`.
#[derive(Debug, Clone, Copy)]
struct Biquad {
    b: [f64; 3],
    a1: f64,
    a2: f64,
    /// Steady-state state for a unit step (`lfilter_zi`).
    zi: [f64; 2],
}

impl Biquad {
    /// `None` if `a[0] == 0` or the filter has a pole at z = 1 (1 + a1 + a2 = 0), where
    /// `lfilter_zi` is undefined (SciPy raises `LinAlgError`), or a coefficient is not finite.
    fn new(b: &[f64; 3], a: &[f64; 3]) -> Option<Self> {
        if a[0] == 0.0 || !b.iter().chain(a.iter()).all(|c| c.is_finite()) {
            return None;
        }
        let (b, a1, a2) = if a[0] == 1.0 {
            (*b, a[1], a[2])
        } else {
            let a0 = a[0];
            ([b[0] / a0, b[1] / a0, b[2] / a0], a[1] / a0, a[2] / a0)
        };
        // lfilter_zi: solve (I − companion(a)ᵀ)·zi = b[1:] − a[1:]·b[0], i.e.
        // (1+a1)·z0 − z1 = B0 and a2·z0 + z1 = B1.
        let denom = 1.0 + a1 + a2;
        if denom == 0.0 || !denom.is_finite() {
            return None;
        }
        let big_b0 = b[1] - a1 * b[0];
        let big_b1 = b[2] - a2 * b[0];
        let z0 = (big_b0 + big_b1) / denom;
        let z1 = big_b1 - a2 * z0;
        Some(Self {
            b,
            a1,
            a2,
            zi: [z0, z1],
        })
    }

    /// Initial state for a signal starting at `x0` (`lfilter_zi(b, a) * x0`).
    #[inline]
    fn state_for(&self, x0: f64) -> [f64; 2] {
        [self.zi[0] * x0, self.zi[1] * x0]
    }

    /// One sample of `scipy.signal.lfilter` (same operation order as SciPy's C loop).
    #[inline(always)]
    fn step(&self, z: &mut [f64; 2], x: f64) -> f64 {
        let y = z[0] + self.b[0] * x;
        z[0] = z[1] + x * self.b[1] - y * self.a1;
        z[1] = x * self.b[2] - y * self.a2;
        y
    }
}

/// The causal form of the angle filter (§17): the order-2 Butterworth low-pass of
/// [`butter2_lowpass`] run forward only, one sample at a time, started in its steady state at
/// the first sample (`scipy.signal.lfilter(b, a, x, zi=lfilter_zi(b, a) * x[0])`). Offline the
/// same filter runs forward and backward ([`filtfilt`]): zero phase and |H|² there, |H| and a
/// group delay here of about √2 / (2π f_c) at low frequencies, f_c the cutoff in Hz (37 ms at
/// 0.1 × Nyquist of a 120 Hz take).
#[derive(Debug, Clone, Copy)]
pub struct LowPass {
    f: Biquad,
    z: Option<[f64; 2]>,
}

impl LowPass {
    /// The low-pass at normalised cutoff `wn` (fraction of Nyquist, 0 < wn < 1).
    pub fn new(wn: f64) -> LowPass {
        let (b, a) = butter2_lowpass(wn);
        LowPass {
            f: Biquad::new(&b, &a).expect("a Butterworth low-pass has no pole at z = 1"),
            z: None,
        }
    }

    /// The next output for input `x` (the first input sets the steady state).
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        let f = self.f;
        let z = self.z.get_or_insert_with(|| f.state_for(x));
        f.step(z, x)
    }

    /// The whole signal through a fresh filter: what [`LowPass::step`] gives sample by sample.
    pub fn run(wn: f64, x: &[f64]) -> Vec<f64> {
        let mut lp = LowPass::new(wn);
        x.iter().map(|&v| lp.step(v)).collect()
    }
}

/// Zero-phase filtering exactly like MATLAB `filtfilt` / `scipy.signal.filtfilt(b, a, x,
/// padlen=6)` for a 3-tap filter: odd reflection of 3·(N−1) = 6 samples at each end
/// (`2·x[0] − x[6..=1]`, `2·x[n−1] − x[n−2..=n−7]`), steady-state initial conditions
/// (`lfilter_zi`) scaled by the first sample of the padded signal, forward pass, then the
/// reversed pass with `lfilter_zi` scaled by the last sample of the *forward output*, and the
/// padding stripped.
///
/// Returns `None` if `x.len() <= 6`, if `a[0] == 0`, or if the filter has a pole at z = 1.
pub fn filtfilt(b: &[f64; 3], a: &[f64; 3], x: &[f64]) -> Option<Vec<f64>> {
    if x.len() <= PADLEN {
        return None;
    }
    let mut y = x.to_vec();
    filtfilt_in_place(b, a, &mut y).then_some(y)
}

/// [`filtfilt`] overwriting `x` with the result; allocates nothing. Returns `false` (and leaves
/// `x` untouched) in the cases where [`filtfilt`] returns `None`.
///
/// The padded signal is never materialised: the two 6-sample extensions live on the stack, the
/// forward outputs over the left extension are only needed for their state (the backward pass
/// over them produces samples that are stripped), and the forward outputs over the right
/// extension are kept on the stack to start the backward pass.
pub fn filtfilt_in_place(b: &[f64; 3], a: &[f64; 3], x: &mut [f64]) -> bool {
    let n = x.len();
    if n <= PADLEN {
        return false;
    }
    let Some(f) = Biquad::new(b, a) else {
        return false;
    };
    // Odd extensions (scipy.signal._arraytools.odd_ext), computed before x is overwritten.
    let (first, last) = (x[0], x[n - 1]);
    let left: [f64; PADLEN] = std::array::from_fn(|i| 2.0 * first - x[PADLEN - i]);
    let mut right: [f64; PADLEN] = std::array::from_fn(|i| 2.0 * last - x[n - 2 - i]);

    // Forward pass over [left, x, right].
    let mut z = f.state_for(left[0]);
    for &v in &left {
        f.step(&mut z, v);
    }
    for v in x.iter_mut() {
        *v = f.step(&mut z, *v);
    }
    for v in right.iter_mut() {
        *v = f.step(&mut z, *v);
    }

    // Backward pass, starting from the last forward output.
    let mut z = f.state_for(right[PADLEN - 1]);
    for &v in right.iter().rev() {
        f.step(&mut z, v);
    }
    for v in x.iter_mut().rev() {
        *v = f.step(&mut z, *v);
    }
    true
}

/// The MoCap Toolbox "fast" derivative of §5 for one coordinate signal `q` (T samples) at rate
/// `fps`: forward differences d_t = q(t+1) − q(t) (T−1 values), optionally
/// `filtfilt(butter2_lowpass(0.2))`, the first (filtered) difference prepended again (T values),
/// all multiplied by `fps`. `smooth = false` skips the filter (`--no-smooth`).
///
/// Returns `None` if T < 8 ([`MIN_VELOCITY_FRAMES`]).
pub fn velocity(q: &[f64], fps: f64, smooth: bool) -> Option<Vec<f64>> {
    if q.len() < MIN_VELOCITY_FRAMES {
        return None;
    }
    let mut out = vec![0.0; q.len()];
    velocity_into(q, fps, smooth, &mut out).then_some(out)
}

/// [`velocity`] writing into `out`, which must have the same length as `q`; allocates nothing.
/// Returns `false` (and leaves `out` untouched) if `q.len() < 8` or `out.len() != q.len()`.
pub fn velocity_into(q: &[f64], fps: f64, smooth: bool, out: &mut [f64]) -> bool {
    let t = q.len();
    if t < MIN_VELOCITY_FRAMES || out.len() != t {
        return false;
    }
    for (o, w) in out[1..].iter_mut().zip(q.windows(2)) {
        *o = w[1] - w[0];
    }
    if smooth {
        let (b, a) = butter2_lowpass(VELOCITY_CUTOFF);
        // Cannot fail: T−1 ≥ 7 > PADLEN and the Butterworth filter is well-formed.
        let ok = filtfilt_in_place(&b, &a, &mut out[1..]);
        debug_assert!(ok);
    }
    out[0] = out[1];
    for v in out.iter_mut() {
        *v *= fps;
    }
    true
}

/// Second-derivative weights of the least-squares cubic through 11 equally spaced samples at
/// offsets x = −5..=5, evaluated at offset p: w(x) = (x² − 10)/429 + p·(5x³ − 89x)/5148.
/// The two parts are kept as exact integer weights (even part, odd part) and divided once.
const SG_EVEN: [f64; SAVGOL_WINDOW] = {
    let mut w = [0.0; SAVGOL_WINDOW];
    let mut i = 0;
    while i < SAVGOL_WINDOW {
        let x = i as i64 - SAVGOL_HALF as i64;
        w[i] = (x * x - 10) as f64;
        i += 1;
    }
    w
};
const SG_ODD: [f64; SAVGOL_WINDOW] = {
    let mut w = [0.0; SAVGOL_WINDOW];
    let mut i = 0;
    while i < SAVGOL_WINDOW {
        let x = i as i64 - SAVGOL_HALF as i64;
        w[i] = (5 * x * x * x - 89 * x) as f64;
        i += 1;
    }
    w
};
const SG_EVEN_DIV: f64 = 429.0;
const SG_ODD_DIV: f64 = 5148.0;

#[inline]
fn dot11(w: &[f64; SAVGOL_WINDOW], y: &[f64]) -> f64 {
    w.iter().zip(y).map(|(w, y)| w * y).sum()
}

/// Savitzky–Golay second derivative, window 11, polynomial order 3, as
/// `scipy.signal.savgol_filter(q, 11, 3, deriv=2, delta=1/fps, mode='interp')`: in the interior
/// the least-squares cubic of the centred 11-sample window; for the first (last) 5 samples the
/// least-squares cubic of the first (last) 11 samples, its second derivative evaluated at those
/// positions. Returns `None` if `q.len() < 11`.
pub fn savgol_accel(q: &[f64], fps: f64) -> Option<Vec<f64>> {
    if q.len() < SAVGOL_WINDOW {
        return None;
    }
    let mut out = vec![0.0; q.len()];
    savgol_accel_into(q, fps, &mut out).then_some(out)
}

/// [`savgol_accel`] writing into `out`, which must have the same length as `q`; allocates
/// nothing. Returns `false` (and leaves `out` untouched) if `q.len() < 11` or
/// `out.len() != q.len()`.
pub fn savgol_accel_into(q: &[f64], fps: f64, out: &mut [f64]) -> bool {
    let n = q.len();
    if n < SAVGOL_WINDOW || out.len() != n {
        return false;
    }
    let scale = fps * fps;
    for (o, win) in out[SAVGOL_HALF..n - SAVGOL_HALF]
        .iter_mut()
        .zip(q.windows(SAVGOL_WINDOW))
    {
        *o = dot11(&SG_EVEN, win) / SG_EVEN_DIV * scale;
    }
    // Edges: second derivative 2·a2 + 6·a3·p of the cubic fitted to the end window.
    let edge = |win: &[f64], outs: &mut [f64], first_offset: i32| {
        let even = dot11(&SG_EVEN, win) / SG_EVEN_DIV;
        let odd = dot11(&SG_ODD, win) / SG_ODD_DIV;
        for (k, o) in outs.iter_mut().enumerate() {
            let p = f64::from(first_offset + k as i32);
            *o = (even + p * odd) * scale;
        }
    };
    edge(
        &q[..SAVGOL_WINDOW],
        &mut out[..SAVGOL_HALF],
        -(SAVGOL_HALF as i32),
    );
    edge(&q[n - SAVGOL_WINDOW..], &mut out[n - SAVGOL_HALF..], 1);
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().max(1.0)
    }

    #[test]
    fn butter_matches_scipy_digits() {
        // scipy.signal.butter(2, 0.2), scipy 1.17.1.
        let (b, a) = butter2_lowpass(0.2);
        let want_b = [0.0674552738890719, 0.1349105477781438, 0.0674552738890719];
        let want_a = [1.0, -1.1429805025399011, 0.41280159809618877];
        for i in 0..3 {
            assert!(close(b[i], want_b[i], 1e-14), "b[{i}] = {}", b[i]);
            assert!(close(a[i], want_a[i], 1e-14), "a[{i}] = {}", a[i]);
        }
        // Unit DC gain.
        let dc = (b[0] + b[1] + b[2]) / (a[0] + a[1] + a[2]);
        assert!(close(dc, 1.0, 1e-14));
    }

    #[test]
    #[should_panic]
    fn butter_rejects_bad_cutoff() {
        let _ = butter2_lowpass(1.0);
    }

    #[test]
    fn length_limits() {
        let (b, a) = butter2_lowpass(0.2);
        assert!(filtfilt(&b, &a, &[1.0; 6]).is_none());
        assert!(filtfilt(&b, &a, &[1.0; 7]).is_some());
        assert!(velocity(&[1.0; 7], 120.0, true).is_none());
        assert!(velocity(&[1.0; 7], 120.0, false).is_none());
        assert!(velocity(&[1.0; 8], 120.0, true).is_some());
        assert!(savgol_accel(&[1.0; 10], 120.0).is_none());
        assert!(savgol_accel(&[1.0; 11], 120.0).is_some());
        let mut out = [0.0; 9];
        assert!(!velocity_into(&[1.0; 8], 120.0, true, &mut out));
        assert!(!savgol_accel_into(&[1.0; 11], 120.0, &mut out));
    }

    #[test]
    fn degenerate_filters_rejected() {
        let x = [1.0; 10];
        assert!(filtfilt(&[1.0, 0.0, 0.0], &[0.0, 1.0, 0.0], &x).is_none());
        // Pole at z = 1: lfilter_zi is singular.
        assert!(filtfilt(&[1.0, 0.0, 0.0], &[1.0, -1.0, 0.0], &x).is_none());
    }

    #[test]
    fn unnormalised_a_is_normalised() {
        let (b, a) = butter2_lowpass(0.3);
        let b2 = b.map(|c| c * 2.5);
        let a2 = a.map(|c| c * 2.5);
        let x: Vec<f64> = (0..30).map(|i| (i as f64 * 0.7).sin()).collect();
        let y1 = filtfilt(&b, &a, &x).unwrap();
        let y2 = filtfilt(&b2, &a2, &x).unwrap();
        for (p, q) in y1.iter().zip(&y2) {
            assert!(close(*p, *q, 1e-13));
        }
    }

    #[test]
    fn identity_filter_is_identity() {
        let x: Vec<f64> = (0..12).map(|i| (i * i) as f64 - 3.0).collect();
        let y = filtfilt(&[1.0, 0.0, 0.0], &[1.0, 0.0, 0.0], &x).unwrap();
        assert_eq!(x, y);
    }

    #[test]
    fn into_variants_match_allocating_ones() {
        let q: Vec<f64> = (0..50)
            .map(|i| (i as f64 * 0.3).sin() + 0.01 * i as f64)
            .collect();
        for smooth in [false, true] {
            let v = velocity(&q, 100.0, smooth).unwrap();
            let mut out = vec![f64::NAN; q.len()];
            assert!(velocity_into(&q, 100.0, smooth, &mut out));
            assert_eq!(v, out);
        }
        let s = savgol_accel(&q, 100.0).unwrap();
        let mut out = vec![f64::NAN; q.len()];
        assert!(savgol_accel_into(&q, 100.0, &mut out));
        assert_eq!(s, out);
    }

    #[test]
    fn savgol_exact_on_cubics_including_edges() {
        // A cubic is reproduced exactly by the cubic fit, edges included:
        // q(t) = c0 + c1 t + c2 t² + c3 t³ with t = i/fps, q'' = 2 c2 + 6 c3 t.
        let fps = 50.0;
        let (c0, c1, c2, c3) = (0.3, -1.2, 0.8, 0.25);
        for n in [11usize, 12, 25] {
            let q: Vec<f64> = (0..n)
                .map(|i| {
                    let t = i as f64 / fps;
                    c0 + c1 * t + c2 * t * t + c3 * t * t * t
                })
                .collect();
            let acc = savgol_accel(&q, fps).unwrap();
            for (i, v) in acc.iter().enumerate() {
                let want = 2.0 * c2 + 6.0 * c3 * (i as f64 / fps);
                assert!((v - want).abs() < 1e-8, "n={n} i={i}: {v} vs {want}");
            }
        }
    }

    #[test]
    fn savgol_weights_are_a_second_derivative() {
        // Σw = 0, Σw·x = 0, Σw·x²/2 = 1 at every evaluation offset p; Σw·x³/6 = p.
        for p in -5i32..=5 {
            let w: Vec<f64> = (0..SAVGOL_WINDOW)
                .map(|i| SG_EVEN[i] / SG_EVEN_DIV + f64::from(p) * SG_ODD[i] / SG_ODD_DIV)
                .collect();
            let m = |k: i32| -> f64 {
                w.iter()
                    .enumerate()
                    .map(|(i, w)| w * f64::from(i as i32 - 5).powi(k))
                    .sum()
            };
            assert!(m(0).abs() < 1e-12);
            assert!(m(1).abs() < 1e-12);
            assert!((m(2) / 2.0 - 1.0).abs() < 1e-12);
            assert!((m(3) / 6.0 - f64::from(p)).abs() < 1e-12);
        }
    }
}
