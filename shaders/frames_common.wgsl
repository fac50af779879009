// frames_common.wgsl — what the four frames kernels share: the dispatch parameters, the six
// bindings, the tree memory, the f32 sin/cos, where an invocation sits in the dispatch, and the
// pairwise tree that sums a workgroup's frames. Not a kernel: fitness.wgsl, violations.wgsl,
// fitness_gradient.wgsl and violations_gradient.wgsl include it with `//#include
// frames_common.wgsl`, and src/backend/gpu/shader.rs fills their slots (tests/shaders.rs
// validates every kernel as generated).
//
// Why this shape: Mesa llvmpipe silently stops any loop after 65,535 iterations per
// invocation, so no invocation loops over frames. Each invocation loops over the angle
// columns and the markers only (a few hundred iterations); frames are spread over
// invocations and reduced pairwise, as §8 asks for f32 accumulation.
//
// Bindings (group 0; what 3–5 hold differs by kernel, see each kernel's header):
//   0  uniform, dynamic offset  Params                    (Rust mirror: gpu::shader::FrameParams)
//   1  storage, read            genomes:  array<f32>      [individual * L + gene], f32
//   2  storage, read_write      partials: array<f32>      [(individual * R + row) * BLOCKS + block]
//   3  storage, read            theta:    array<f32>      [c * seg_len + (t - seg_base)], rad
//   4  storage, read            q:        array<vec4<f32>> [j * seg_len + (t - seg_base)]
//   5  storage, read            qd:       array<vec4<f32>> [j * seg_len + (t - seg_base)]
// Bindings 3–5 belong to one segment of the motion (frames [seg_base, seg_base + seg_len)),
// which includes a halo of frames at each side for the kinematic velocity and its gradient.
//
// Dispatch: (individual groups of this dispatch, blocks of this dispatch, 1).
//   individual group = params.ind_base + workgroup_id.x (K individuals each, batch-local)
//   block            = params.block_base + workgroup_id.y (global, WG frames each)
// Individual groups run along x so that workgroups launched together share the same frames
// of motion data in cache.
//
// Generated constants (the kernel's `//#CONSTANTS`): T (frames), N (markers), COLS (angle
// columns), M (joints), L (genes), K, WG, BLOCKS (blocks per individual = ceil(T / WG)), FPS,
// and R (partial rows per individual: 1 for f and G, whose row is the tree's sum; 1 + L for
// the gradients, whose kernels write rows 1 … L themselves).

struct Params {
    ind_base: u32,
    block_base: u32,
    seg_base: u32,
    seg_len: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> genomes: array<f32>;
@group(0) @binding(2) var<storage, read_write> partials: array<f32>;
@group(0) @binding(3) var<storage, read> theta: array<f32>;
@group(0) @binding(4) var<storage, read> q: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> qd: array<vec4<f32>>;

// Per-frame weighted sums of the workgroup's frames, [k * WG + l].
var<workgroup> red: array<f32, K * WG>;

// sin and cos in f32 (x, y of the result), the same algorithm as the cpu backend: reduction
// to [−π/4, π/4] by multiples of π/2 (two-constant Cody–Waite), minimax polynomials, quadrant
// selection. |error| < 2e-7 for |x| < 1e4, independent of the driver's own sin/cos (WGSL only
// promises 2^-11 absolute on [−π, π]).
fn sincos(x: f32) -> vec2<f32> {
    let qf = floor(x * 0.63661975 + 0.5);
    let r = (x - qf * 1.5707964) - qf * -4.371139e-8;
    let r2 = r * r;
    let s = r + r * r2 * (-1.6666666e-1 + r2 * (8.333331e-3 + r2 * (-1.98409e-4 + r2 * 2.7526e-6)));
    let c = 1.0 + r2 * (-0.5 + r2 * (4.1666646e-2 + r2 * (-1.3887316e-3 + r2 * 2.4433157e-5)));
    let quadrant = i32(qf) & 3;
    var sc = vec2<f32>(s, c);
    if quadrant == 1 {
        sc = vec2<f32>(c, -s);
    } else if quadrant == 2 {
        sc = vec2<f32>(-s, -c);
    } else if quadrant == 3 {
        sc = vec2<f32>(-c, s);
    }
    return sc;
}

// Where invocation l of workgroup g sits: its first individual i0 (batch-local), its block,
// its frame t, the frame tc it computes on (frames past the end, last block only, compute on
// the last frame and contribute 0; they still take part in the barriers) and tc's index lt
// in the bound segment.
struct At {
    i0: u32,
    blk: u32,
    t: u32,
    tc: u32,
    lt: u32,
}

fn locate(l: u32, g: vec3<u32>) -> At {
    let i0 = (params.ind_base + g.x) * K;
    let blk = params.block_base + g.y;
    let t = blk * WG + l;
    let tc = min(t, T - 1u);
    return At(i0, blk, t, tc, tc - params.seg_base);
}

// Sums `red` over the workgroup's WG frames by a pairwise tree, for each of the K individuals,
// and writes the sums to row 0 of their partials. Every invocation of the workgroup calls it,
// after writing its frame's values into `red`.
fn sum_frames(l: u32, i0: u32, blk: u32) {
    workgroupBarrier();
    for (var h = WG / 2u; h > 0u; h = h / 2u) {
        if l < h {
            for (var k = 0u; k < K; k++) {
                red[k * WG + l] += red[k * WG + l + h];
            }
        }
        workgroupBarrier();
    }
    if l < K {
        partials[(i0 + l) * R * BLOCKS + blk] = red[l * WG];
    }
}
