//! `cpu-ref`: the f64 reference evaluator. It calls [`Problem::fitness`] for each genome,
//! nothing more, so it is the definition every other backend is tested against.

use super::{check_shapes, ConstrainedEvaluator, Evaluator, GradientEvaluator};
use crate::error::Result;
use crate::fitness::Problem;

/// The reference evaluator (single-threaded, f64).
pub struct CpuRef {
    problem: Problem,
}

impl CpuRef {
    /// The reference evaluator of `problem`.
    pub fn new(problem: Problem) -> Self {
        CpuRef { problem }
    }
}

impl Evaluator for CpuRef {
    fn describe(&self) -> String {
        "cpu-ref (f64, 1 thread)".into()
    }

    fn evaluate(&mut self, genomes: &[f64], out: &mut [f64]) -> Result<()> {
        let genes = self.problem.genes();
        check_shapes(genes, genomes, out)?;
        for (w, o) in genomes.chunks(genes).zip(out.iter_mut()) {
            *o = self.problem.fitness(w);
        }
        Ok(())
    }
}

impl ConstrainedEvaluator for CpuRef {
    fn violations(&mut self, genomes: &[f64], out: &mut [f64]) -> Result<()> {
        super::host_violations(&self.problem, genomes, out, 1)
    }
}

impl GradientEvaluator for CpuRef {
    fn gradients(
        &mut self,
        genomes: &[f64],
        with_g: bool,
        out: &mut super::Gradients,
    ) -> Result<()> {
        super::host_gradients(&self.problem, genomes, with_g, out, 1)
    }
}
