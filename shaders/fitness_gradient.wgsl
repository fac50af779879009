// fitness_gradient.wgsl — f and its exact gradient ∂f/∂genes (§13) of one individual per
// invocation (K = 1), one frame each, by the adjoint of src/gradient.rs: each joint position's
// adjoint g_m (the D and E terms' unit vectors times their weights, and kinematic V's through
// its numpy.gradient stencil), forces and moments summed from the tip, then ∂f/∂θ̂_j =
// z_{j−1} · (Σ_{m≥j} p_m × g_m − o_{j−1} × Σ_{m≥j} g_m) times the limit's slope, into `adj`.
// R = 1 + L partial rows per individual: row 0 the f sum (sum_frames), row 1 + gene the
// gradient's sum over the block (ROWS); the reduction sums every row, the host divides by T.
//
// Bindings: those of fitness.wgsl.
//
// Generated per problem by shader::gradient_kernel into the slots below:
//   CONSTANTS, LOAD_W  as in fitness.wgsl
//   WORKGROUP  W in workgroup memory when it fits, and with weighted V the velocity
//              directions r_m = λ Σ_j (u_m − q̇_j)/|u_m − q̇_j| of the workgroup's frames
//   FK         `fk(x0, …)`: the joint limit and the chain, returning p_1 … p_M and the axes
//              z_1 … z_{M−1}
//   BODY       the frame's value into `fv`, its ∂f/∂θ̂ into `adj` (and r_m into `res`)
//   ROWS       rows 1 … L of the block: for W, each invocation sums its genes' WG frames of
//              ∂f/∂θ̂_m θ_c (+ r_m · q̇_k for the velocity column k of c) in order; for the
//              free mapping, frame t's M entries are its own

//#include frames_common.wgsl

//#CONSTANTS

// ∂f/∂θ̂_j of the workgroup's frames, [j * WG + l].
var<workgroup> adj: array<f32, M * WG>;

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

    red[l] = select(0.0, fv, t < T);
    workgroupBarrier();

//#ROWS

    sum_frames(l, i0, blk);
}
