//! `gpu`: the §6 fitness of a whole population in WGSL compute shaders through wgpu (§8).
//!
//! Layout of the work. The fitness kernel (`shaders/fitness.wgsl`, filled per problem by
//! [`shader`]) runs one invocation per (frame, group of K individuals): it computes θ̂ = Wθ,
//! the joint limits, unrolled forward kinematics and the D, V, E sums over the markers for its
//! frame, and each workgroup of WG consecutive frames reduces its per-frame sums pairwise in
//! workgroup memory into one partial per (individual, block). The reduction kernel
//! (`shaders/reduce.wgsl`) sums each individual's partials; the host divides by T in f64. The
//! violations kernel (§10, `shaders/violations.wgsl`) has the same shape; the gradient kernels
//! (§13, `shaders/fitness_gradient.wgsl`, `shaders/violations_gradient.wgsl`) too, with 1 + L
//! partial rows per individual (the value, then its ∂/∂W), which the same reduction sums row by
//! row. The four share their bindings, dispatch and tree (`shaders/frames_common.wgsl`). No
//! invocation loops over frames (Mesa llvmpipe silently stops a loop after 65,535
//! iterations), and f32 sums are only ever pairwise or short (§8).
//!
//! One `GpuContext` per evaluator holds the device, what the kernels share (`Shared`: the bind
//! group layouts, the reduction pipeline, the motion's buffers) and the four kernels (f, G, ∇f,
//! ∇G; `Kernel`), each built inside it at its first use.
//!
//! Data movement. The motion goes up once per data kind (θ, q, q̇ for the fitness and its
//! gradient; θ, θ', θ'' for the violations and theirs), into the shared buffers,
//! frame-contiguous per marker or column so that neighbouring invocations read neighbouring
//! addresses. Each `evaluate` copies the genomes (as f32) and the dispatch parameters in
//! through the kernel's staging belt (`wgpu::util::StagingBelt`: its chunks are mapped again
//! during the evaluation's one wait and reused), submits, and maps P values back into a
//! readback buffer that is kept too: one map per call, one submit per batch (normally one).
//! Pipelines, bind groups and buffers are built once and grown only when P grows.
//!
//! Splitting, so that no size fails or is truncated: the motion is cut into segments whose
//! buffers fit the device's storage-binding limit (each with a two-frame halo for the
//! kinematic velocity and its gradient); the population into batches whose genome and partial buffers fit it;
//! and every dispatch into pieces of at most `max_compute_workgroups_per_dimension`
//! workgroups per dimension, each piece reading its offsets from a uniform at a dynamic
//! offset.

pub mod context;
pub mod shader;

use std::num::NonZeroU64;

use wgpu::util::DeviceExt;

pub use context::{adapters, hardware_adapter, list_adapters, AdapterSummary, GpuDevice};
use shader::{FrameParams, KernelConfig, ReduceParams, REDUCE_WORKGROUP};

use super::{check_shapes, ConstrainedEvaluator, Evaluator, GradientEvaluator};
use crate::error::{Error, Result};
use crate::fitness::Problem;

/// Tuning knobs and test overrides of the GPU evaluator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GpuOptions {
    /// Frames per workgroup (power of two); lowered if the device cannot run that many
    /// invocations per workgroup.
    pub workgroup_frames: u32,
    /// Individuals per invocation K: every motion sample an invocation loads serves K genomes.
    /// Lowered until the workgroup memory fits the device.
    pub individuals_per_invocation: u32,
    /// Caps the workgroups per dispatch dimension below the device's limit (tests of the
    /// dispatch splitting).
    pub max_workgroups_per_dimension: Option<u32>,
    /// Caps the bytes of one storage binding below the device's limit (tests of the motion
    /// segments and population batches).
    pub max_binding_bytes: Option<u64>,
}

impl Default for GpuOptions {
    fn default() -> Self {
        // K = 4, WG = 128: each motion sample loaded serves four genomes, and the tree over
        // 128 frames halves the partials of 64; on lavapipe (2 cores, full28, 3,990 frames)
        // this was the fastest of K ∈ {1, 2, 4, 8} × WG ∈ {32, 64, 128} within the noise.
        GpuOptions {
            workgroup_frames: 128,
            individuals_per_invocation: 4,
            max_workgroups_per_dimension: None,
            max_binding_bytes: None,
        }
    }
}

/// The longest per-invocation loop allowed in the reduction (blocks / 256), far below
/// llvmpipe's 65,535-iteration cut-off.
const MAX_REDUCE_LOOP: usize = 16_384;

/// Frames stored beyond each end of a segment: kinematic V reads ṗ at t ± 1 (the fitness) and
/// p at t ± 2 (its gradient, whose ṗ(t ± 1) spans t ± 2).
const HALO: usize = 2;

/// A piece of the motion with its own buffers: frames [first_block · WG, …) evaluated, frames
/// [base, base + len) stored (the evaluated range plus a [`HALO`] each side).
struct Segment {
    first_block: u32,
    blocks: u32,
    /// Its stored frames' buffers (shared with the other kernels of the same data kind).
    data: Uploaded,
}

/// Per-population buffers and the bind groups that use them, sized for `groups` individual
/// groups per batch, `staging_groups` in all, `params` dispatch entries.
struct Buffers {
    groups: usize,
    staging_groups: usize,
    params_entries: usize,
    genomes: wgpu::Buffer,
    /// Partial sums of one batch, [individual · blocks + block] (only the bind groups use it).
    partials: wgpu::Buffer,
    sums: wgpu::Buffer,
    staging: wgpu::Buffer,
    params: wgpu::Buffer,
    frame_groups: Vec<wgpu::BindGroup>,
    reduce_group: wgpu::BindGroup,
}

/// One dispatch: which segment's bind group (frames kernel) or none (reduction), the uniform
/// offset, and the workgroup counts.
struct Dispatch {
    segment: Option<usize>,
    offset: u32,
    x: u32,
    y: u32,
}

/// What a frames kernel computes per frame: the §6 fitness terms, or the §10 violations
/// (`shader::violations_kernel`; the same dispatch, reduction and read-back give G). Its
/// discriminant is its slot in [`GpuContext::kernels`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum KernelKind {
    Fitness,
    Violations,
    /// f and ∇f (`shader::gradient_kernel`): 1 + L partial rows per individual.
    Gradient,
    /// G and ∇G (`shader::violation_gradient_kernel`): 1 + L rows, θ̂ linear in θ.
    ViolationGradient,
}

/// The GPU evaluator: the problem and its [`GpuContext`], which holds the device, what the
/// kernels share and the kernels themselves.
pub struct Gpu {
    /// The problem itself, for building kernels and the f64 host fallbacks: ∇G (§13), and G
    /// under EJDM-JL limits (θ̂ not linear in θ: the f64 definition on the host).
    problem: Problem,
    options: GpuOptions,
    ctx: GpuContext,
}

/// One compiled kernel of a [`KernelKind`] for one problem: its shape, pipeline, motion
/// segments (the context's shared buffers) and population buffers.
struct Kernel {
    kind: KernelKind,
    /// The free mapping's gradient kernel writes each row in one block only (§15): its
    /// partials are cleared before each batch.
    clear_partials: bool,
    cfg: KernelConfig,
    frames: usize,
    genes: usize,
    blocks: usize,
    max_dim: u32,
    batch_groups: usize,
    param_stride: u64,
    frames_pipeline: wgpu::ComputePipeline,
    segments: Vec<Segment>,
    buffers: Option<Buffers>,
    host: Vec<f32>,
    /// Reused staging memory for the genomes and dispatch parameters: chunks mapped again
    /// during each evaluation's one wait (`queue.write_buffer` would stage every call anew).
    belt: wgpu::util::StagingBelt,
}

/// Threads for the f64 host fallbacks.
fn host_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

fn gpu_err(what: &str, e: impl std::fmt::Display) -> Error {
    Error::Gpu(format!("{what}: {e}"))
}

impl Gpu {
    /// The evaluator on the best adapter there is (discrete > integrated > virtual > cpu).
    pub fn new(problem: &Problem) -> Result<Gpu> {
        Gpu::with_device(problem, GpuDevice::best()?, GpuOptions::default())
    }

    /// The evaluator on a given device (tests pass the software adapter they have).
    pub fn with_device(problem: &Problem, dev: GpuDevice, options: GpuOptions) -> Result<Gpu> {
        let mut ctx = GpuContext::new(dev)?;
        // The fitness kernel now, so that a problem the device cannot run fails here.
        ctx.kernel(problem, options, KernelKind::Fitness)?;
        Ok(Gpu {
            problem: problem.clone(),
            options,
            ctx,
        })
    }

    /// The fitness kernel (built at construction).
    fn fitness(&self) -> &Kernel {
        self.ctx.kernels[KernelKind::Fitness as usize]
            .as_ref()
            .expect("built at construction")
    }

    /// The kernel shape chosen for this device (K, WG, where W lives).
    pub fn kernel_config(&self) -> KernelConfig {
        self.fitness().cfg
    }

    /// Motion segments uploaded for this evaluator and the kernels it built (each data kind's
    /// segments once, whichever kernels read them).
    pub fn motion_uploads(&self) -> usize {
        self.ctx.shared.motion.len()
    }

    /// Motion segments in use (1 unless the motion exceeds a storage binding).
    pub fn segments(&self) -> usize {
        self.fitness().segments.len()
    }

    /// Individuals evaluated per submit (the population is split into batches of this size
    /// when its buffers would exceed a storage binding).
    pub fn batch_individuals(&self) -> usize {
        let k = self.fitness();
        k.batch_groups * k.cfg.individuals as usize
    }
}

impl Kernel {
    /// Compiles the kernel of `kind` for `problem` on `sh`'s device, its motion segments
    /// taken from (or uploaded into) `sh`'s cache.
    fn build(
        problem: &Problem,
        sh: &mut Shared,
        options: GpuOptions,
        kind: KernelKind,
    ) -> Result<Kernel> {
        let dev = &sh.dev.clone();
        let limits = dev.limits.clone();
        let t_count = problem.frames();
        if t_count == 0 || problem.genes() == 0 {
            return Err(Error::Gpu("the problem has no frames or no genes".into()));
        }
        // No wider than the motion: a workgroup's frames past the end still compute (on the
        // last frame) and take part in the barriers, so a 16-frame motion in 128-frame
        // workgroups spent 7/8 of the kernel on padding.
        let frames_pow2 = u32::try_from(t_count)
            .unwrap_or(u32::MAX)
            .checked_next_power_of_two()
            .unwrap_or(u32::MAX);
        let mut wg = options
            .workgroup_frames
            .max(2)
            .next_power_of_two()
            .min(frames_pow2.max(2));
        while wg > 2
            && (wg > limits.max_compute_invocations_per_workgroup
                || wg > limits.max_compute_workgroup_size_x)
        {
            wg /= 2;
        }
        let gradient = matches!(kind, KernelKind::Gradient | KernelKind::ViolationGradient);
        if gradient {
            // One individual per invocation and its per-frame adjoints in workgroup memory.
            wg = wg.min(64);
        }
        let mut cfg = KernelConfig {
            workgroup_frames: wg,
            individuals: if gradient {
                1
            } else {
                options.individuals_per_invocation.max(1)
            },
            w_in_workgroup: true,
        };
        let wg_limit = limits.max_compute_workgroup_storage_size as u64;
        let bytes = |cfg: &KernelConfig| {
            if kind == KernelKind::ViolationGradient {
                shader::violation_gradient_workgroup_bytes(problem, cfg)
            } else if gradient {
                shader::gradient_workgroup_bytes(problem, cfg)
            } else {
                cfg.workgroup_bytes(problem)
            }
        };
        while bytes(&cfg) > wg_limit {
            if cfg.individuals > 1 {
                cfg.individuals -= 1;
            } else if cfg.w_in_workgroup {
                cfg.w_in_workgroup = false;
            } else if cfg.workgroup_frames > 2 {
                cfg.workgroup_frames /= 2;
            } else {
                return Err(Error::Gpu(format!(
                    "the kernel needs {} bytes of workgroup memory, more than the device's {wg_limit}",
                    bytes(&cfg)
                )));
            }
        }
        let wg = cfg.workgroup_frames;
        let rows = if gradient { 1 + problem.genes() } else { 1 };
        let k = cfg.individuals as usize;
        let wg = wg as usize;
        let blocks = t_count.div_ceil(wg);
        if blocks.div_ceil(REDUCE_WORKGROUP as usize) > MAX_REDUCE_LOOP {
            return Err(Error::Gpu(format!(
                "{t_count} frames is more than this evaluator handles ({} at most)",
                MAX_REDUCE_LOOP * REDUCE_WORKGROUP as usize * wg
            )));
        }
        let max_dim = limits
            .max_compute_workgroups_per_dimension
            .min(options.max_workgroups_per_dimension.unwrap_or(u32::MAX))
            .max(1);
        // Shader indices are u32; keep every binding addressable.
        let max_bind = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size)
            .min(options.max_binding_bytes.unwrap_or(u64::MAX))
            .min(u32::MAX as u64 - 255);
        let (n, cols, genes) = (problem.markers(), problem.columns(), problem.genes());
        let per_group = (k * genes.max(blocks * rows) * 4) as u64;
        let batch_groups = (max_bind / per_group) as usize;
        if batch_groups == 0 {
            return Err(Error::Gpu(format!(
                "one group of {k} individuals needs {per_group} bytes per binding, more than \
                 the device's {max_bind}"
            )));
        }
        let per_frame = match kind {
            KernelKind::Fitness | KernelKind::Gradient => (16 * n).max(4 * cols),
            KernelKind::Violations | KernelKind::ViolationGradient => 16 * cols,
        } as u64;
        let stored = (max_bind / per_frame) as usize;
        let span = stored.saturating_sub(2 * HALO) / wg * wg;
        if span == 0 {
            return Err(Error::Gpu(format!(
                "{wg} frames of motion data need more than the device's {max_bind}-byte \
                 storage bindings"
            )));
        }

        let scope = dev.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let oom = dev.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let segments = sh.segments(problem, span, wg, kind);
        let source = match kind {
            KernelKind::Fitness => shader::frames_kernel(problem, &cfg),
            KernelKind::Violations => shader::violations_kernel(problem, &cfg),
            KernelKind::Gradient => shader::gradient_kernel(problem, &cfg),
            KernelKind::ViolationGradient => shader::violation_gradient_kernel(problem, &cfg),
        };
        let frames_pipeline = pipeline(&dev.device, "frames", &source, &sh.frames_layout);
        if let Some(e) = pollster::block_on(oom.pop()) {
            return Err(gpu_err("out of memory uploading the motion", e));
        }
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(gpu_err("building the pipelines", e));
        }
        if let Some(e) = dev.take_uncaptured() {
            return Err(Error::Gpu(e));
        }
        let param_stride = (std::mem::size_of::<FrameParams>() as u64)
            .next_multiple_of(limits.min_uniform_buffer_offset_alignment as u64);
        Ok(Kernel {
            kind,
            clear_partials: kind == KernelKind::Gradient
                && problem.mapping == crate::fitness::Mapping::Free,
            cfg,
            frames: t_count,
            genes,
            blocks,
            max_dim,
            batch_groups,
            param_stride,
            frames_pipeline,
            segments,
            buffers: None,
            host: Vec::new(),
            belt: new_belt(&dev.device),
        })
    }

    /// Partial rows per individual R: 1, or 1 + L for the gradient kernel.
    fn rows(&self) -> usize {
        match self.kind {
            KernelKind::Gradient | KernelKind::ViolationGradient => 1 + self.genes,
            KernelKind::Fitness | KernelKind::Violations => 1,
        }
    }

    /// Makes sure the population buffers hold `groups` groups per batch, `staging_groups` in
    /// all and `entries` dispatch parameters; rebuilds the bind groups when anything grows.
    fn ensure_buffers(
        &mut self,
        sh: &Shared,
        groups: usize,
        staging_groups: usize,
        entries: usize,
    ) {
        if let Some(b) = &self.buffers {
            if b.groups >= groups
                && b.staging_groups >= staging_groups
                && b.params_entries >= entries
            {
                return;
            }
        }
        let (groups, staging_groups, entries) = match &self.buffers {
            Some(b) => (
                groups.max(b.groups),
                staging_groups.max(b.staging_groups),
                entries.max(b.params_entries),
            ),
            None => (groups, staging_groups, entries),
        };
        let k = self.cfg.individuals as usize;
        let device = &sh.dev.device;
        let buffer = |label: &str, floats: usize, usage: wgpu::BufferUsages| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: (floats.max(1) * 4) as u64,
                usage,
                mapped_at_creation: false,
            })
        };
        use wgpu::BufferUsages as U;
        let genomes = buffer("genomes", groups * k * self.genes, U::STORAGE | U::COPY_DST);
        let r = self.rows();
        // COPY_DST: the free mapping's gradient clears it before each batch (§15).
        let partials = buffer(
            "partials",
            groups * k * r * self.blocks,
            U::STORAGE | U::COPY_DST,
        );
        let sums = buffer("sums", groups * k * r, U::STORAGE | U::COPY_SRC);
        let staging = buffer("staging", staging_groups * k * r, U::MAP_READ | U::COPY_DST);
        let params = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: entries.max(1) as u64 * self.param_stride,
            usage: U::UNIFORM | U::COPY_DST,
            mapped_at_creation: false,
        });
        let uniform = wgpu::BindingResource::Buffer(wgpu::BufferBinding {
            buffer: &params,
            offset: 0,
            size: NonZeroU64::new(std::mem::size_of::<FrameParams>() as u64),
        });
        let frame_groups = self
            .segments
            .iter()
            .map(|s| {
                bind_group(
                    device,
                    &sh.frames_layout,
                    &[
                        uniform.clone(),
                        genomes.as_entire_binding(),
                        partials.as_entire_binding(),
                        s.data.theta.as_entire_binding(),
                        s.data.q.as_entire_binding(),
                        s.data.qd.as_entire_binding(),
                    ],
                )
            })
            .collect();
        let reduce_group = bind_group(
            device,
            &sh.reduce_layout,
            &[
                uniform.clone(),
                partials.as_entire_binding(),
                sums.as_entire_binding(),
            ],
        );
        self.buffers = Some(Buffers {
            groups,
            staging_groups,
            params_entries: entries,
            genomes,
            partials,
            sums,
            staging,
            params,
            frame_groups,
            reduce_group,
        });
    }

    /// The dispatches of one batch of `groups` individual groups, appending their uniform
    /// parameters to `bytes` (one entry every `param_stride` bytes).
    fn plan_batch(&self, groups: usize, bytes: &mut Vec<u8>) -> Vec<Dispatch> {
        let stride = self.param_stride as usize;
        let push = |bytes: &mut Vec<u8>, p: &[u8]| {
            let offset = bytes.len();
            bytes.extend_from_slice(p);
            bytes.resize(offset + stride, 0);
            offset as u32
        };
        let dim = self.max_dim as usize;
        let mut out = Vec::new();
        for (si, s) in self.segments.iter().enumerate() {
            for y0 in (0..s.blocks as usize).step_by(dim) {
                for x0 in (0..groups).step_by(dim) {
                    let p = FrameParams {
                        ind_base: x0 as u32,
                        block_base: s.first_block + y0 as u32,
                        seg_base: s.data.base,
                        seg_len: s.data.len,
                    };
                    out.push(Dispatch {
                        segment: Some(si),
                        offset: push(bytes, bytemuck::bytes_of(&p)),
                        x: (groups - x0).min(dim) as u32,
                        y: (s.blocks as usize - y0).min(dim) as u32,
                    });
                }
            }
        }
        // The reduction sums every partial row: R per individual.
        let individuals = groups * self.cfg.individuals as usize * self.rows();
        for i0 in (0..individuals).step_by(dim) {
            let p = ReduceParams {
                ind_base: i0 as u32,
                blocks: self.blocks as u32,
                _pad0: 0,
                _pad1: 0,
            };
            out.push(Dispatch {
                segment: None,
                offset: push(bytes, bytemuck::bytes_of(&p)),
                x: (individuals - i0).min(dim) as u32,
                y: 1,
            });
        }
        out
    }
}

/// One evaluator's GPU state: what its kernels share ([`Shared`]) and the kernels, each
/// built inside it at its first use.
struct GpuContext {
    shared: Shared,
    /// By [`KernelKind`] (its discriminant): the fitness kernel (built at construction), the
    /// violations (at the first G), the gradient (at the first ∇f) and the violations'
    /// gradient (at the first ∇G).
    kernels: [Option<Kernel>; 4],
}

/// What every kernel of one evaluator shares: the device, the bind group layouts, the
/// reduction pipeline, and the motion's buffers, uploaded once per data kind and segment
/// (θ, q, q̇ for the fitness and its gradient; θ, θ', θ'' for the violations and theirs).
struct Shared {
    dev: GpuDevice,
    frames_layout: wgpu::BindGroupLayout,
    reduce_layout: wgpu::BindGroupLayout,
    reduce_pipeline: wgpu::ComputePipeline,
    motion: Vec<Uploaded>,
}

/// One segment's motion buffers: frames [base, base + len) of one data kind.
#[derive(Clone)]
struct Uploaded {
    derivatives: bool,
    base: u32,
    len: u32,
    theta: wgpu::Buffer,
    q: wgpu::Buffer,
    qd: wgpu::Buffer,
}

impl GpuContext {
    fn new(dev: GpuDevice) -> Result<GpuContext> {
        let scope = dev.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let frames_layout = layout(&dev.device, "frames", &[true, false, true, true, true]);
        let reduce_layout = layout(&dev.device, "reduce", &[true, false]);
        let reduce_pipeline = pipeline(&dev.device, "reduce", shader::REDUCE_WGSL, &reduce_layout);
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(gpu_err("building the reduction", e));
        }
        Ok(GpuContext {
            shared: Shared {
                dev,
                frames_layout,
                reduce_layout,
                reduce_pipeline,
                motion: Vec::new(),
            },
            kernels: [None, None, None, None],
        })
    }

    /// The kernel of `kind` for `problem`, built on first use, with what it shares.
    fn kernel(
        &mut self,
        problem: &Problem,
        options: GpuOptions,
        kind: KernelKind,
    ) -> Result<(&Shared, &mut Kernel)> {
        let slot = &mut self.kernels[kind as usize];
        if slot.is_none() {
            *slot = Some(Kernel::build(problem, &mut self.shared, options, kind)?);
        }
        Ok((&self.shared, slot.as_mut().expect("just built")))
    }
}

impl Shared {
    /// The motion cut into segments of `span` evaluated frames (a multiple of `wg`) for a
    /// kernel of `kind`; a segment's buffers another kernel already uploaded are reused, the
    /// others uploaded (θ as `[c * len + t]`, q and q̇ as vec4 `[j * len + t]`, t relative to
    /// the segment's first stored frame).
    fn segments(
        &mut self,
        problem: &Problem,
        span: usize,
        wg: usize,
        kind: KernelKind,
    ) -> Vec<Segment> {
        let derivatives = matches!(kind, KernelKind::Violations | KernelKind::ViolationGradient);
        let t_count = problem.frames();
        let cache = &mut self.motion;
        (0..t_count)
            .step_by(span)
            .map(|s0| {
                let s1 = (s0 + span).min(t_count);
                let base = s0.saturating_sub(HALO);
                let len = (s1 + HALO).min(t_count) - base;
                let found = cache
                    .iter()
                    .find(|u| {
                        u.derivatives == derivatives
                            && u.base as usize == base
                            && u.len as usize == len
                    })
                    .cloned();
                let data = found.unwrap_or_else(|| {
                    let u = upload(&self.dev.device, problem, base, len, derivatives);
                    cache.push(u.clone());
                    u
                });
                Segment {
                    first_block: (s0 / wg) as u32,
                    blocks: (s1 - s0).div_ceil(wg) as u32,
                    data,
                }
            })
            .collect()
    }
}

/// Uploads frames [base, base + len) of the motion: θ per column, and q, q̇ per marker (as
/// vec4) or, with `derivatives`, (θ', θ'', 0, 0) per column in q's place (numpy.gradient of θ
/// over Δ = k/fps, in f64 before rounding) and no q̇.
fn upload(
    device: &wgpu::Device,
    problem: &Problem,
    base: usize,
    len: usize,
    derivatives: bool,
) -> Uploaded {
    let derivatives_of = derivatives.then(|| {
        let f = &problem.features;
        let (t_count, cols) = (f.frames, f.angle_columns());
        let delta = problem.feasibility.time_scale / f.fps;
        let column =
            |c: usize| -> Vec<f64> { (0..t_count).map(|t| f.theta[t * cols + c]).collect() };
        (0..cols)
            .map(|c| {
                let d1 = crate::feasibility::gradient(&column(c), 1, delta);
                let d2 = crate::feasibility::gradient(&d1, 1, delta);
                (d1, d2)
            })
            .collect::<Vec<_>>()
    });
    let f = &problem.features;
    let (n, cols) = (f.markers(), f.angle_columns());
    let mut theta = vec![0.0f32; cols * len];
    for c in 0..cols {
        for t in 0..len {
            theta[c * len + t] = f.theta[(base + t) * cols + c] as f32;
        }
    }
    let vec4 = |src: &[[f64; 3]]| {
        let mut v = vec![0.0f32; 4 * n * len];
        for j in 0..n {
            for t in 0..len {
                let p = src[(base + t) * n + j];
                let o = 4 * (j * len + t);
                v[o] = p[0] as f32;
                v[o + 1] = p[1] as f32;
                v[o + 2] = p[2] as f32;
            }
        }
        v
    };
    let upload = |label: &str, data: &[f32]| {
        device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::cast_slice(data),
            usage: wgpu::BufferUsages::STORAGE,
        })
    };
    let (q, qd) = match &derivatives_of {
        None => (upload("q", &vec4(&f.q)), upload("qd", &vec4(&f.qd))),
        Some(dd) => {
            let mut v = vec![0.0f32; 4 * cols * len];
            for (c, (d1, d2)) in dd.iter().enumerate() {
                for t in 0..len {
                    let o = 4 * (c * len + t);
                    v[o] = d1[base + t] as f32;
                    v[o + 1] = d2[base + t] as f32;
                }
            }
            (upload("derivatives", &v), upload("unused", &[0.0f32; 4]))
        }
    };
    Uploaded {
        derivatives,
        base: base as u32,
        len: len as u32,
        theta: upload("theta", &theta),
        q,
        qd,
    }
}

/// A bind group layout: binding 0 a uniform with a dynamic offset, then storage buffers
/// (`true` = read-only).
fn layout(device: &wgpu::Device, label: &str, storage: &[bool]) -> wgpu::BindGroupLayout {
    let mut entries = vec![wgpu::BindGroupLayoutEntry {
        binding: 0,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: true,
            min_binding_size: NonZeroU64::new(std::mem::size_of::<FrameParams>() as u64),
        },
        count: None,
    }];
    for (i, &read_only) in storage.iter().enumerate() {
        entries.push(wgpu::BindGroupLayoutEntry {
            binding: i as u32 + 1,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        });
    }
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(label),
        entries: &entries,
    })
}

fn pipeline(
    device: &wgpu::Device,
    label: &str,
    source: &str,
    layout: &wgpu::BindGroupLayout,
) -> wgpu::ComputePipeline {
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts: &[Some(layout)],
        immediate_size: 0,
    });
    device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(label),
        layout: Some(&pl),
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    })
}

fn bind_group(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    resources: &[wgpu::BindingResource<'_>],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry<'_>> = resources
        .iter()
        .enumerate()
        .map(|(i, r)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: r.clone(),
        })
        .collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout,
        entries: &entries,
    })
}

impl Evaluator for Gpu {
    fn describe(&self) -> String {
        let i = &self.ctx.shared.dev.info;
        let cfg = self.fitness().cfg;
        format!(
            "gpu ({}, {:?}, {:?}; {} individuals × {} frames per workgroup{})",
            i.name,
            i.backend,
            i.device_type,
            cfg.individuals,
            cfg.workgroup_frames,
            if cfg.w_in_workgroup {
                ""
            } else {
                ", W from storage"
            }
        )
    }

    /// One evaluation: [`Kernel::submit`] (per batch the genomes as f32, the frames and
    /// reduction dispatches and the copy to staging, one submit each, then the map of the
    /// whole population's sums), one blocking wait, [`Kernel::collect`].
    fn evaluate(&mut self, genomes: &[f64], out: &mut [f64]) -> Result<()> {
        check_shapes(self.problem.genes(), genomes, out)?;
        let (sh, k) = self
            .ctx
            .kernel(&self.problem, self.options, KernelKind::Fitness)?;
        k.run(sh, genomes, out.len(), out)?;
        super::add_smoothness(&self.problem, genomes, out, None, host_threads());
        Ok(())
    }
}

impl ConstrainedEvaluator for Gpu {
    /// G by the violations kernel (built on first use); under EJDM-JL limits, where θ̂ is not
    /// linear in θ, by the f64 definition on the host threads.
    fn violations(&mut self, genomes: &[f64], out: &mut [f64]) -> Result<()> {
        check_shapes(self.problem.genes(), genomes, out)?;
        if self.host_g() {
            return super::host_violations(&self.problem, genomes, out, host_threads());
        }
        let (sh, k) = self
            .ctx
            .kernel(&self.problem, self.options, KernelKind::Violations)?;
        k.run(sh, genomes, out.len(), out)
    }

    /// f and G in one submission and one wait (G on the device); else
    /// [`Evaluator::evaluate`] then [`ConstrainedEvaluator::violations`].
    fn evaluate_with_violations(
        &mut self,
        genomes: &[f64],
        f: &mut [f64],
        g: &mut [f64],
    ) -> Result<()> {
        if self.host_g() {
            self.evaluate(genomes, f)?;
            return self.violations(genomes, g);
        }
        check_shapes(self.problem.genes(), genomes, f)?;
        check_shapes(self.problem.genes(), genomes, g)?;
        self.evaluate_both(genomes, f, g)?;
        super::add_smoothness(&self.problem, genomes, f, None, host_threads());
        Ok(())
    }
}

impl GradientEvaluator for Gpu {
    /// f and ∇f by the gradient kernel (built on first use, both velocity variants), G and ∇G
    /// by the violations' gradient kernel; under EJDM-JL limits (θ̂ not linear in θ) G and ∇G by
    /// the f64 definition on the host threads.
    fn gradients(
        &mut self,
        genomes: &[f64],
        with_g: bool,
        out: &mut super::Gradients,
    ) -> Result<()> {
        let threads = host_threads();
        let l = self.problem.genes();
        super::check_gradient_shapes(l, genomes, out)?;
        let limited = self.host_g();
        let (problem, options, ctx) = (&self.problem, self.options, &mut self.ctx);
        // Row 0 of each genome the value (f or G), rows 1.. its gradient (`run`: sums / T).
        let mut rows = |kind, value: &mut [f64], grad: &mut [f64]| -> Result<()> {
            let (sh, k) = ctx.kernel(problem, options, kind)?;
            let r = k.rows();
            let mut raw = vec![0.0; value.len() * r];
            k.run(sh, genomes, value.len(), &mut raw)?;
            for (i, row) in raw.chunks(r).enumerate() {
                value[i] = row[0]; // non-finite already +∞ (`collect`)
                grad[i * l..(i + 1) * l].copy_from_slice(&row[1..]);
            }
            Ok(())
        };
        rows(KernelKind::Gradient, &mut out.f, &mut out.df)?;
        super::add_smoothness(problem, genomes, &mut out.f, Some(&mut out.df), threads);
        if with_g && !limited {
            rows(KernelKind::ViolationGradient, &mut out.g, &mut out.dg)?;
        } else if with_g {
            super::host_violation_gradients(&self.problem, genomes, out, threads);
        } else {
            out.g.fill(0.0);
            out.dg.fill(0.0);
        }
        Ok(())
    }
}

impl Gpu {
    /// Whether G and ∇G come from the f64 definition on the host threads: under EJDM-JL limits
    /// and for the free mapping (§15), where θ̂', θ̂'' are not W θ', W θ'' (the violations
    /// kernels' shortcut).
    fn host_g(&self) -> bool {
        self.problem.params.kind.limited() || self.problem.mapping == crate::fitness::Mapping::Free
    }

    /// f and G of the same genomes with the fitness and the violations kernels submitted
    /// together and one wait for both (the §10 rankings ask for both every generation).
    fn evaluate_both(&mut self, genomes: &[f64], f: &mut [f64], g: &mut [f64]) -> Result<()> {
        let p = f.len();
        if p == 0 {
            return Ok(());
        }
        self.ctx
            .kernel(&self.problem, self.options, KernelKind::Violations)?;
        let sh = &self.ctx.shared;
        let [Some(fit), Some(viol), ..] = &mut self.ctx.kernels else {
            unreachable!("the fitness kernel is built at construction, the violations above")
        };
        let both = waited(&sh.dev, "evaluate", || {
            (fit.submit(sh, genomes, p), viol.submit(sh, genomes, p))
        });
        if both.is_err() {
            fit.cancel_map(sh);
            viol.cancel_map(sh);
        }
        let (sf, sg) = both?;
        let got_g = viol.collect(sh, sg, g);
        fit.collect(sh, sf, f)?;
        got_g
    }
}

impl Kernel {
    /// Runs the kernel over `p` genomes into `out` (R values per genome: row sums / T): one
    /// [`Kernel::submit`], one blocking wait, one [`Kernel::collect`].
    fn run(&mut self, sh: &Shared, genomes: &[f64], p: usize, out: &mut [f64]) -> Result<()> {
        if p == 0 {
            return Ok(());
        }
        let submitted = waited(&sh.dev, "evaluate", || self.submit(sh, genomes, p));
        if submitted.is_err() {
            self.cancel_map(sh);
        }
        self.collect(sh, submitted?, out)
    }

    /// Cancels a pending map of the staging buffer (after a failed wait), so the next
    /// evaluation can map it again, and starts a fresh upload belt (its chunks' maps may have
    /// failed with the device).
    fn cancel_map(&mut self, sh: &Shared) {
        if let Some(b) = &self.buffers {
            b.staging.unmap();
        }
        self.belt = new_belt(&sh.dev.device);
    }

    /// Encodes and submits the evaluation of `p` genomes (per batch: its genomes as f32
    /// through the upload belt, then [`Kernel::encode_batch`], one submit each) and asks for
    /// the population's sums to be mapped when the work is done. Nothing blocks; [`waited`]
    /// waits, [`Kernel::collect`] reads.
    fn submit(&mut self, sh: &Shared, genomes: &[f64], p: usize) -> Submitted {
        let k = self.cfg.individuals as usize;
        let groups = p.div_ceil(k);
        let batches: Vec<(usize, usize)> = (0..groups)
            .step_by(self.batch_groups)
            .map(|g0| (g0, (groups - g0).min(self.batch_groups)))
            .collect();
        let mut bytes = Vec::new();
        let plans: Vec<Vec<Dispatch>> = batches
            .iter()
            .map(|&(_, gn)| self.plan_batch(gn, &mut bytes))
            .collect();
        let entries = bytes.len() / self.param_stride as usize;
        self.ensure_buffers(sh, batches[0].1, groups, entries);
        let b = self.buffers.as_ref().expect("buffers were just ensured");
        for (i, (&(g0, gn), plan)) in batches.iter().zip(&plans).enumerate() {
            let (first, count) = (g0 * k, gn * k);
            let mut enc = sh
                .dev
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("evaluate"),
                });
            // The first batch's commands copy every batch's entries before any dispatch.
            if i == 0 {
                stage(&mut self.belt, &mut enc, &b.params, &bytes);
            }
            genomes_f32(&mut self.host, genomes, self.genes, first, count);
            stage(
                &mut self.belt,
                &mut enc,
                &b.genomes,
                bytemuck::cast_slice(&self.host),
            );
            self.encode_batch(sh, b, plan, first, count, &mut enc);
            self.belt.finish();
            sh.dev.queue.submit([enc.finish()]);
        }
        // The belt's chunks are mapped again after the submitted work, during the one wait.
        self.belt.recall();
        // The map happens after the submitted work (the queue is ordered); its callback runs
        // during the one wait.
        let read = (p * self.rows() * 4) as u64;
        let (tx, rx) = std::sync::mpsc::channel();
        b.staging
            .slice(..read)
            .map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
        Submitted { rx, read }
    }

    /// Reads the sums [`Kernel::submit`] asked for (after [`waited`]) and writes sum / T in f64
    /// per row, +∞ for a non-finite f (row 0). The staging buffer is left unmapped, also on
    /// error.
    fn collect(&self, sh: &Shared, s: Submitted, out: &mut [f64]) -> Result<()> {
        let b = self.buffers.as_ref().expect("submit ensured the buffers");
        let mapped = mapped(&sh.dev, &s.rx);
        if let Err(e) = mapped {
            // Leaves the staging buffer unmapped (a pending map is cancelled) for the next call.
            b.staging.unmap();
            return Err(e);
        }
        let rows = self.rows();
        let copied = b.staging.slice(..s.read).get_mapped_range().map(|view| {
            let sums: &[f32] = bytemuck::cast_slice(&view);
            let t_count = self.frames as f64;
            for (i, (o, &v)) in out.iter_mut().zip(sums).enumerate() {
                let f = v as f64 / t_count;
                *o = if f.is_finite() || i % rows != 0 {
                    f
                } else {
                    f64::INFINITY
                };
            }
        });
        b.staging.unmap();
        copied.map_err(|e| gpu_err("reading the results back", e))?;
        if let Some(e) = sh.dev.take_uncaptured() {
            return Err(Error::Gpu(e));
        }
        Ok(())
    }
}

/// An evaluation submitted by [`Kernel::submit`]: the map of its staging buffer, pending.
struct Submitted {
    rx: MapOutcome,
    read: u64,
}

/// Where a staging buffer's map callback reports.
type MapOutcome = std::sync::mpsc::Receiver<std::result::Result<(), wgpu::BufferAsyncError>>;

/// The outcome of a staging buffer's map, after [`waited`]. The wait has finished the mapped
/// work, but when threads share the device another thread's poll may be the one that runs the
/// callback and may not have run it yet: then this polls (without blocking) until the callback
/// has reported, for at most a minute.
fn mapped(dev: &GpuDevice, rx: &MapOutcome) -> Result<()> {
    use std::sync::mpsc::TryRecvError;
    let what = "reading the results back";
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    loop {
        match rx.try_recv() {
            Ok(r) => return r.map_err(|e| gpu_err(what, e)),
            Err(TryRecvError::Disconnected) => {
                return Err(gpu_err(what, "the map was dropped without a result"))
            }
            Err(TryRecvError::Empty) if std::time::Instant::now() > deadline => {
                return Err(gpu_err(what, "the map did not finish within a minute"))
            }
            Err(TryRecvError::Empty) => {
                dev.device
                    .poll(wgpu::PollType::Poll)
                    .map_err(|e| gpu_err("waiting for the device", e))?;
                std::thread::yield_now();
            }
        }
    }
}

/// Runs `submit` (encoding and submitting work) inside validation and out-of-memory error
/// scopes, then waits for the device once: the only blocking wait of an evaluation.
fn waited<T>(dev: &GpuDevice, what: &str, submit: impl FnOnce() -> T) -> Result<T> {
    if let Some(e) = dev.take_uncaptured() {
        return Err(Error::Gpu(e));
    }
    let device = &dev.device;
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let oom = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
    let submitted = submit();
    let polled = device.poll(wgpu::PollType::wait_indefinitely());
    let oom_err = pollster::block_on(oom.pop());
    let val_err = pollster::block_on(scope.pop());
    if let Some(e) = val_err {
        return Err(gpu_err(what, e));
    }
    if let Some(e) = oom_err {
        return Err(gpu_err(&format!("{what}: out of memory"), e));
    }
    polled.map_err(|e| gpu_err("waiting for the device", e))?;
    Ok(submitted)
}

/// The genomes of individuals [first, first + count) as f32 in `host` (zeros past the
/// population's end). Each batch's commands copy them into the one genome buffer before its
/// dispatches, after the previous batch's work (the queue is ordered).
fn genomes_f32(host: &mut Vec<f32>, genomes: &[f64], genes: usize, first: usize, count: usize) {
    let p = genomes.len() / genes;
    host.clear();
    host.resize(count * genes, 0.0);
    let rows = p.min(first + count) - first;
    for (dst, &src) in host
        .iter_mut()
        .zip(&genomes[first * genes..(first + rows) * genes])
    {
        *dst = src as f32;
    }
}

/// Copies `bytes` into the start of `target` by `enc`'s commands, through `belt`'s reused
/// staging memory.
fn stage(
    belt: &mut wgpu::util::StagingBelt,
    enc: &mut wgpu::CommandEncoder,
    target: &wgpu::Buffer,
    bytes: &[u8],
) {
    if let Some(size) = wgpu::BufferSize::new(bytes.len() as u64) {
        belt.write_buffer(enc, target, 0, size)
            .copy_from_slice(bytes);
    }
}

/// Bytes per chunk of a kernel's upload belt: a larger upload gets a chunk of its own, which
/// is kept and reused like the others.
const BELT_CHUNK: u64 = 1 << 20;

fn new_belt(device: &wgpu::Device) -> wgpu::util::StagingBelt {
    wgpu::util::StagingBelt::new(device.clone(), BELT_CHUNK)
}

impl Kernel {
    /// The commands of one batch, into `enc` after its uploads: every frames dispatch, then
    /// the reductions, in one compute pass, and the copy of its sums into the staging buffer
    /// at the batch's offset.
    fn encode_batch(
        &self,
        sh: &Shared,
        b: &Buffers,
        plan: &[Dispatch],
        first: usize,
        count: usize,
        enc: &mut wgpu::CommandEncoder,
    ) {
        // The free mapping's gradient writes each row in one block only (§15).
        if self.clear_partials {
            enc.clear_buffer(&b.partials, 0, None);
        }
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("fitness"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.frames_pipeline);
            for d in plan.iter().filter(|d| d.segment.is_some()) {
                let seg = d.segment.expect("filtered");
                pass.set_bind_group(0, &b.frame_groups[seg], &[d.offset]);
                pass.dispatch_workgroups(d.x, d.y, 1);
            }
            // Same pass: wgpu orders dispatches that write then read `partials`.
            pass.set_pipeline(&sh.reduce_pipeline);
            for d in plan.iter().filter(|d| d.segment.is_none()) {
                pass.set_bind_group(0, &b.reduce_group, &[d.offset]);
                pass.dispatch_workgroups(d.x, d.y, 1);
            }
        }
        let r = self.rows();
        enc.copy_buffer_to_buffer(
            &b.sums,
            0,
            &b.staging,
            (first * r * 4) as u64,
            (count * r * 4) as u64,
        );
    }
}
