// fitness.wgsl — the fitness f (§6) of K individuals per invocation, one frame each: θ̂ (W θ,
// or for the free mapping §15 read from the genome), the EJDM-JL joint limit, forward
// kinematics, and the weighted D, λ·V and E sums over the markers and pairs; each workgroup
// sums its WG frames pairwise (sum_frames) into one partial per (individual, block), row 0,
// R = 1. The reduction (reduce.wgsl) and the host's division by T give f.
//
// Bindings: as in frames_common.wgsl, with
//   3  theta  the angle columns θ, rad (unused by the free mapping)
//   4  q      marker positions, m (w unused)
//   5  qd     marker velocities, m/s (w unused)
//   1  genomes: W row-major [m * COLS + c], or θ̂ frame-major [t * M + m] for the free mapping
//
// Generated per problem by shader::frames_kernel into the slots below:
//   CONSTANTS  the sizes and FPS
//   WORKGROUP  W of the workgroup's K individuals (and the xyz angles' per-marker velocity
//              weights) in workgroup memory, when they fit
//   FK         `fk(x0, …)`: the joint limit and the robot's chain, unrolled with its constants
//   LOAD_W     the copy of W into workgroup memory
//   BODY       the frame's terms for individuals 0 … K−1, unrolled over joints, into `red`

//#include frames_common.wgsl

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
