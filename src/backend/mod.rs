//! Population evaluators (§8). The GA engine only sees [`Evaluator`]: given P genomes it
//! returns P fitness values.

pub mod cpu;
pub mod cpu_ref;
pub mod free;
pub mod gpu;

use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::fitness::Problem;

/// Evaluates a whole population at once: the fitness f (§6). What an optimiser needs beyond f
/// is a capability of its own, a trait the driver requires at compile time (as argmin's
/// `CostFunction` and `Gradient`): [`ConstrainedEvaluator`] for the §10 violation G,
/// [`GradientEvaluator`] for the exact gradients (§13), and [`Backend`] for all of them.
pub trait Evaluator {
    /// A short description: backend name and device.
    fn describe(&self) -> String;
    /// `genomes` is P × L row-major (L = [`Problem::genes`]); writes P fitness values to `out`.
    /// Non-finite fitness values are reported as +∞ (ranked worst).
    fn evaluate(&mut self, genomes: &[f64], out: &mut [f64]) -> Result<()>;
}

/// An evaluator that also computes the §10 total violation G, for constrained ranking.
pub trait ConstrainedEvaluator: Evaluator {
    /// G of each genome (P values into `out`).
    fn violations(&mut self, genomes: &[f64], out: &mut [f64]) -> Result<()>;
    /// f and G of each genome (the values a constrained ranking needs). By default
    /// [`Evaluator::evaluate`] then [`ConstrainedEvaluator::violations`]; an evaluator that
    /// can compute both in one pass over the motion overrides it.
    fn evaluate_with_violations(
        &mut self,
        genomes: &[f64],
        f: &mut [f64],
        g: &mut [f64],
    ) -> Result<()> {
        self.evaluate(genomes, f)?;
        self.violations(genomes, g)
    }
}

/// An evaluator that also computes the exact gradients ∇f and ∇G (§13).
pub trait GradientEvaluator: ConstrainedEvaluator {
    /// f, G and the exact gradients ∇f, ∇G of each genome (§13), into `out` (sized by
    /// [`Gradients::new`] for P genomes). With `with_g` false, G and ∇G are left 0.
    fn gradients(&mut self, genomes: &[f64], with_g: bool, out: &mut Gradients) -> Result<()>;
}

/// Everything the driver may ask of an evaluator, whichever optimiser and ranking it runs:
/// f, G and the gradients. Every backend is one; implemented for every [`GradientEvaluator`].
pub trait Backend: GradientEvaluator {}

impl<T: GradientEvaluator + ?Sized> Backend for T {}

/// The results of [`GradientEvaluator::gradients`] for P genomes: f and G (P values each),
/// ∇f and ∇G (P × L, row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct Gradients {
    pub f: Vec<f64>,
    pub g: Vec<f64>,
    pub df: Vec<f64>,
    pub dg: Vec<f64>,
}

impl Gradients {
    /// Zeroed room for `count` genomes of `genes` genes.
    pub fn new(count: usize, genes: usize) -> Gradients {
        Gradients {
            f: vec![0.0; count],
            g: vec![0.0; count],
            df: vec![0.0; count * genes],
            dg: vec![0.0; count * genes],
        }
    }
}

/// f, G, ∇f, ∇G of each genome by the f64 definition ([`Problem::gradient`]) on up to
/// `threads` host threads: `cpu-ref`'s gradient, on one thread (`cpu` and `gpu` have their own
/// kernels).
pub(crate) fn host_gradients(
    problem: &Problem,
    genomes: &[f64],
    with_g: bool,
    out: &mut Gradients,
    threads: usize,
) -> Result<()> {
    let genes = problem.genes();
    check_gradient_shapes(genes, genomes, out)?;
    let count = out.f.len();
    let per = count.div_ceil(threads.max(1)).max(1);
    let Gradients { f, g, df, dg } = out;
    std::thread::scope(|scope| {
        let chunks = genomes
            .chunks(per * genes)
            .zip(f.chunks_mut(per))
            .zip(g.chunks_mut(per))
            .zip(df.chunks_mut(per * genes).zip(dg.chunks_mut(per * genes)));
        for (((w, f), g), (df, dg)) in chunks {
            scope.spawn(move || {
                for (i, w) in w.chunks(genes).enumerate() {
                    let r = problem.gradient(w, with_g);
                    f[i] = r.f;
                    g[i] = r.g;
                    df[i * genes..(i + 1) * genes].copy_from_slice(&r.df);
                    dg[i * genes..(i + 1) * genes].copy_from_slice(&r.dg);
                }
            });
        }
    });
    Ok(())
}

/// Adds the smoothness part λ_S·mean S of §16.3 (and, with `df`, its gradient) of each genome,
/// computed in f64 by [`Problem::smoothness_part`] on up to `threads` host threads, to the f
/// (and ∇f) a `cpu` or `gpu` kernel gave; a sum that is not finite becomes +∞. Nothing with
/// λ_S = 0.
pub(crate) fn add_smoothness(
    problem: &Problem,
    genomes: &[f64],
    f: &mut [f64],
    df: Option<&mut [f64]>,
    threads: usize,
) {
    if problem.params.smooth_weight == 0.0 {
        return;
    }
    let genes = problem.genes();
    let with_gradient = df.is_some();
    let genomes: Vec<&[f64]> = genomes.chunks(genes).collect();
    let parts = crate::parallel::parallel_map(&genomes, threads, |w| {
        problem.smoothness_part(w, with_gradient)
    });
    let mut df = df;
    for (i, (value, grad)) in parts.into_iter().enumerate() {
        let sum = f[i] + value;
        f[i] = if sum.is_finite() { sum } else { f64::INFINITY };
        if let (Some(df), Some(grad)) = (df.as_deref_mut(), grad) {
            for (d, g) in df[i * genes..(i + 1) * genes].iter_mut().zip(grad) {
                *d += g;
            }
        }
    }
}

/// G of each genome by the f64 definition ([`Problem::feasibility_of`]) on up to `threads`
/// host threads. `cpu-ref` uses it with one thread, `gpu` with all of them (a WGSL kernel for
/// G is future work); `cpu` has its own SIMD kernel.
pub(crate) fn host_violations(
    problem: &Problem,
    genomes: &[f64],
    out: &mut [f64],
    threads: usize,
) -> Result<()> {
    let genes = problem.genes();
    check_shapes(genes, genomes, out)?;
    let per = out.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|scope| {
        for (g, o) in genomes.chunks(per * genes).zip(out.chunks_mut(per)) {
            scope.spawn(move || {
                for (w, v) in g.chunks(genes).zip(o.iter_mut()) {
                    *v = problem.feasibility_of(w).g;
                }
            });
        }
    });
    Ok(())
}

/// Which evaluator to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BackendKind {
    /// A GPU adapter if one exists, else `cpu`.
    Auto,
    /// Plain f64 reference, the ground truth.
    CpuRef,
    /// f32, multithreaded, vectorised.
    Cpu,
    /// WGSL compute shaders through wgpu, on the best adapter (a software one included).
    Gpu,
}

crate::choice::choice!(BackendKind {
    Auto => "auto",
    CpuRef => "cpu-ref",
    Cpu => "cpu",
    Gpu => "gpu",
});

/// Builds the evaluator for `kind`; returns it with the concrete backend chosen. Every
/// evaluator is `Send`, so a front end may run it on another thread (the Python module runs it
/// with the interpreter's lock released).
pub fn create(
    kind: BackendKind,
    problem: &Problem,
) -> Result<(Box<dyn Backend + Send>, BackendKind)> {
    if problem.mapping == crate::fitness::Mapping::Free {
        return create_free(kind, problem);
    }
    Ok(match kind {
        BackendKind::CpuRef => (Box::new(cpu_ref::CpuRef::new(problem.clone())), kind),
        BackendKind::Cpu => (Box::new(cpu::Cpu::new(problem)?), BackendKind::Cpu),
        BackendKind::Gpu => (Box::new(gpu::Gpu::new(problem)?), BackendKind::Gpu),
        // A real GPU if there is one; a software adapter is slower than `cpu`.
        BackendKind::Auto => match gpu::hardware_adapter() {
            Some(adapter) => {
                let dev = gpu::GpuDevice::new(&adapter)?;
                let options = gpu::GpuOptions::default();
                (
                    Box::new(gpu::Gpu::with_device(problem, dev, options)?),
                    BackendKind::Gpu,
                )
            }
            None => (Box::new(cpu::Cpu::new(problem)?), BackendKind::Cpu),
        },
    })
}

/// The free mapping's evaluators (§15): `cpu-ref` on one thread, `cpu` on every core, `gpu`
/// the generated kernels (θ̂ from the genome), `auto` a hardware GPU if there is one.
fn create_free(
    kind: BackendKind,
    problem: &Problem,
) -> Result<(Box<dyn Backend + Send>, BackendKind)> {
    Ok(match kind {
        BackendKind::CpuRef => (Box::new(free::Free::new(problem, 1, "cpu-ref")?), kind),
        BackendKind::Cpu => (
            Box::new(free::Free::new(problem, free::Free::host_threads(), "cpu")?),
            BackendKind::Cpu,
        ),
        // f and ∇f in the generated kernels with θ̂ read from the genome; G and ∇G on the host.
        BackendKind::Gpu => (Box::new(gpu::Gpu::new(problem)?), kind),
        BackendKind::Auto => match gpu::hardware_adapter() {
            Some(adapter) => {
                let dev = gpu::GpuDevice::new(&adapter)?;
                let options = gpu::GpuOptions::default();
                (
                    Box::new(gpu::Gpu::with_device(problem, dev, options)?),
                    BackendKind::Gpu,
                )
            }
            None => (
                Box::new(free::Free::new(problem, free::Free::host_threads(), "cpu")?),
                BackendKind::Cpu,
            ),
        },
    })
}

/// Checks that `out` has room for the gradients of `genomes`.
pub(crate) fn check_gradient_shapes(genes: usize, genomes: &[f64], out: &Gradients) -> Result<()> {
    check_shapes(genes, genomes, &out.f)?;
    if out.g.len() != out.f.len() || out.df.len() != genomes.len() || out.dg.len() != genomes.len()
    {
        return Err(crate::Error::param(
            "gradients",
            out.df.len(),
            "output buffers do not match the genomes",
        ));
    }
    Ok(())
}

/// G and ∇G of each genome by the f64 definition ([`Problem::violation_gradient`]) into
/// `out.g`, `out.dg`, on up to `threads` host threads (shapes checked by the caller): `gpu`'s
/// under EJDM-JL limits, where θ̂ is not linear in θ.
pub(crate) fn host_violation_gradients(
    problem: &Problem,
    genomes: &[f64],
    out: &mut Gradients,
    threads: usize,
) {
    let genes = problem.genes();
    let count = out.g.len();
    let per = count.div_ceil(threads.max(1)).max(1);
    std::thread::scope(|scope| {
        let chunks = genomes
            .chunks(per * genes)
            .zip(out.g.chunks_mut(per))
            .zip(out.dg.chunks_mut(per * genes));
        for ((w, g), dg) in chunks {
            scope.spawn(move || {
                for (i, w) in w.chunks(genes).enumerate() {
                    let (gv, grad) = problem.violation_gradient(w);
                    g[i] = gv;
                    dg[i * genes..(i + 1) * genes].copy_from_slice(&grad);
                }
            });
        }
    });
}

/// Checks the shapes of an `evaluate` call.
pub(crate) fn check_shapes(genes: usize, genomes: &[f64], out: &[f64]) -> Result<()> {
    if genes == 0 || genomes.len() != out.len() * genes {
        return Err(crate::Error::param(
            "population",
            genomes.len(),
            format!(
                "genome buffer must hold {} × {genes} values for {} individuals",
                out.len(),
                out.len()
            ),
        ));
    }
    Ok(())
}
