// reduce.wgsl — sums each individual's per-block partial sums (written by the four frames
// kernels, one row at a time) into one value: one workgroup per individual, a strided
// sequential pass over the blocks (ceil(blocks / 256) iterations per invocation, kept far below
// Mesa llvmpipe's 65,535-iteration loop cut-off by the host) followed by a pairwise tree in
// workgroup memory. The host divides by T in f64.
//
// Bindings (group 0):
//   0  uniform, dynamic offset   Params                (Rust mirror: gpu::shader::ReduceParams)
//   1  storage, read             partials: array<f32>  [individual * blocks + block]
//   2  storage, read_write       sums:     array<f32>  [individual]
//
// Dispatch: (individuals of this dispatch, 1, 1); individual = params.ind_base + workgroup_id.x.

struct Params {
    // First individual (batch-local) of this dispatch.
    ind_base: u32,
    // Blocks per individual (the row stride of `partials`).
    blocks: u32,
    _pad0: u32,
    _pad1: u32,
}

const WG: u32 = 256u;

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> partials: array<f32>;
@group(0) @binding(2) var<storage, read_write> sums: array<f32>;

var<workgroup> red: array<f32, WG>;

@compute @workgroup_size(256)
fn main(
    @builtin(local_invocation_index) l: u32,
    @builtin(workgroup_id) g: vec3<u32>,
) {
    let i = params.ind_base + g.x;
    let row = i * params.blocks;
    var s = 0.0;
    for (var b = l; b < params.blocks; b += WG) {
        s += partials[row + b];
    }
    red[l] = s;
    workgroupBarrier();
    for (var h = WG / 2u; h > 0u; h = h / 2u) {
        if l < h {
            red[l] += red[l + h];
        }
        workgroupBarrier();
    }
    if l == 0u {
        sums[i] = red[0];
    }
}
