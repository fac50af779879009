// violations.wgsl — the §10 violation G of K individuals per invocation, one frame each, θ̂
// linear in θ: θ̂ = W θ, θ̂' = W θ', θ̂'' = W θ''; per joint the position, velocity and
// acceleration excesses; with the floor or self-collision, forward kinematics to the capsule
// legs (link i's d-leg from o_{i−1} to the corner c_i, its a-leg from c_i to o_i, legs under
// 1e-6 m dropped) and their clearance. Each workgroup sums its frames pairwise (sum_frames) into
// one partial per (individual, block), row 0, R = 1; the reduction and the host's division by T
// give G.
//
// Bindings: as in frames_common.wgsl, with
//   3  theta  the angle columns θ, rad
//   4  q      (θ', θ'', 0, 0) per angle column [c * seg_len + t]: numpy.gradient of θ over
//             Δ = k/fps, and of that again
//   5  qd     unused (bound to keep one layout)
//   1  genomes: W row-major [m * COLS + c]
//
// Generated per problem by shader::violations_kernel into the slots below:
//   CONSTANTS, WORKGROUP, LOAD_W  as in fitness.wgsl
//   FK         `fk(x0, …)`: the chain, returning p_1 … p_M and the corners c_1 … c_M
//   BODY       g_pos + g_vel + g_acc + g_floor + g_coll of the kinds that count, for
//              individuals 0 … K−1, unrolled over joints, legs and link pairs, into `red`

//#include frames_common.wgsl
//#include segment.wgsl

//#CONSTANTS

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

    sum_frames(l, i0, blk);
}
