//! `compare`: GA, CMA-ES (sep and full) and L-BFGS on one problem ([`mocap_retarget::compare`]).

use super::*;
use crate::cli::CompareArgs;

pub(crate) fn compare(args: &CompareArgs) -> Result<()> {
    let spec = crate::cli::run_spec(
        &args.motion,
        &args.features,
        &args.fitness,
        (OptimizerConfig::Ga(GaConfig::default()), RunPlan::default()),
        args.backend,
        0,
    )?;
    let quiet = args.quiet;
    let done = mocap_retarget::compare::compare(
        &spec,
        args.runs,
        args.evals,
        &args.out,
        existing(args.force),
        |line| {
            if !quiet {
                eprintln!("{line}");
            }
        },
    )?;
    print!("{}", done.markdown);
    println!("\nwritten to {}", done.dir.display());
    Ok(())
}
