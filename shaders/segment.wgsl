// segment.wgsl — the closest points of segments p0–p1 and q0–q1 as (s, t) along them
// (Ericson §5.1.9), as the cpu kernel computes them: both segments non-degenerate (legs under
// 1e-6 m are dropped), near-parallel (within f32 precision) ones take s = 0; and their
// distance. Included as it is by violations.wgsl and violations_gradient.wgsl (self-collision,
// §10); tests/shaders.rs validates it alone and inside every generated kernel.

fn closest_st(p0: vec3<f32>, p1: vec3<f32>, q0: vec3<f32>, q1: vec3<f32>) -> vec2<f32> {
    let d1 = p1 - p0;
    let d2 = q1 - q0;
    let r = p0 - q0;
    let a = dot(d1, d1);
    let e = dot(d2, d2);
    let b = dot(d1, d2);
    let c = dot(d1, r);
    let f = dot(d2, r);
    let denom = a * e - b * b;
    let s0 = select(0.0, clamp((b * f - c * e) / denom, 0.0, 1.0), denom > 1e-6 * a * e);
    let t0 = (b * s0 + f) / e;
    let s_lo = clamp(-c / a, 0.0, 1.0);
    let s_hi = clamp((b - c) / a, 0.0, 1.0);
    let s = select(select(s0, s_hi, t0 > 1.0), s_lo, t0 < 0.0);
    return vec2<f32>(s, clamp(t0, 0.0, 1.0));
}

fn segment_distance(p0: vec3<f32>, p1: vec3<f32>, q0: vec3<f32>, q1: vec3<f32>) -> f32 {
    let st = closest_st(p0, p1, q0, q1);
    let v = (p0 + (p1 - p0) * st.x) - (q0 + (q1 - q0) * st.y);
    return sqrt(dot(v, v));
}
