// violations_gradient.wgsl — G and its exact gradient ∂G/∂W (§13) of one individual per
// invocation (K = 1), one frame each, θ̂ linear in θ. Per frame: the position, velocity and
// acceleration terms' slopes on θ̂, θ̂' and θ̂'' (linear in W, so numpy.gradient's transpose is
// implicit in θ' and θ''), the floor's −z on the lowest end of each leg under it and a
// colliding pair's −n (1 − s), −n s, n (1 − t), n t on its legs' ends (n the unit vector
// between the closest points; intersecting legs, under 10 µm, none: their normal is rounding),
// forces and moments of those ends summed from the tip into ∂G/∂θ̂_j. The three adjoints go to
// workgroup memory; then each invocation sums its genes' Σ_f (∂G/∂θ̂ θ_c + ∂G/∂θ̂' θ'_c +
// ∂G/∂θ̂'' θ''_c) over the workgroup's frames. R = 1 + L rows per individual: row 0 the G sum
// (sum_frames), row 1 + m·COLS + c the block's sum of ∂G/∂W_mc.
//
// Bindings: those of violations.wgsl.
//
// Generated per problem by shader::violation_gradient_kernel into the slots below:
//   CONSTANTS, WORKGROUP, LOAD_W  as in fitness.wgsl
//   FK         `fk(x0, …)`: the chain, returning p_1 … p_M, the corners c_1 … c_M and the
//              axes z_1 … z_{M−1}
//   BODY       the frame's G into `gv` and its three adjoints into `adj`, `adj_v`, `adj_c`

//#include frames_common.wgsl
//#include segment.wgsl

//#CONSTANTS

// ∂G/∂θ̂_j, ∂G/∂θ̂'_j and ∂G/∂θ̂''_j of the workgroup's frames, [j * WG + l].
var<workgroup> adj: array<f32, M * WG>;
var<workgroup> adj_v: array<f32, M * WG>;
var<workgroup> adj_c: array<f32, M * WG>;

//#WORKGROUP

//#FK

@compute @workgroup_size(WG)
fn main(
    @builtin(local_invocation_index) l: u32,
    @builtin(workgroup_id) g: vec3<u32>,
) {
    let at = locate(l, g);
    let i0 = at.i0;
    let blk = at.blk;
    let t = at.t;
    let tc = at.tc;
    let lt = at.lt;
    let sl = params.seg_len;

//#LOAD_W

//#BODY

    red[l] = select(0.0, gv, t < T);
    workgroupBarrier();
    for (var x = l; x < L; x += WG) {
        if x >= LW {
            // The placement's genes (§16): G does not depend on o.
            partials[(i0 * R + 1u + x) * BLOCKS + blk] = 0.0;
            continue;
        }
        let m = x / COLS;
        let c = x % COLS;
        var s = 0.0;
        for (var f = 0u; f < WG; f++) {
            let lf = min(blk * WG + f, T - 1u) - params.seg_base;
            let dd = q[c * sl + lf];
            s += adj[m * WG + f] * theta[c * sl + lf] + adj_v[m * WG + f] * dd.x
                + adj_c[m * WG + f] * dd.y;
        }
        partials[(i0 * R + 1u + x) * BLOCKS + blk] = s;
    }

    sum_frames(l, i0, blk);
}
