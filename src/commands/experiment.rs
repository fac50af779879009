//! `experiment` and `experiment merge`: the manifest (or the thesis preset) from the command
//! line, progress on stderr, the library's job runner.

use super::*;

use mocap_retarget::experiment::{self, Hooks, Job, Manifest, RunOptions};

/// Prints the job list and shows each job's progress.
struct Printer {
    quiet: bool,
    /// Generations a job records (all runs), the length of its progress bar.
    generations: u64,
}

impl Hooks for Printer {
    fn start(&mut self, all: usize, mine: usize, (i, n): (usize, usize), out: &Path) {
        eprintln!(
            "experiment: {all} jobs in all, {mine} in shard {i}/{n}, results in {}",
            out.display()
        );
    }
    fn kept(&mut self, k: usize, n: usize, job: &Job) {
        eprintln!("[{}/{n}] {} finished earlier; kept", k + 1, job.id);
    }
    fn job(&mut self, k: usize, n: usize, job: &Job) -> Box<dyn Observer> {
        eprintln!("[{}/{n}] {}", k + 1, job.id);
        Box::new(Progress::new(!self.quiet, self.generations))
    }
}

pub(crate) fn experiment(args: &ExperimentArgs) -> Result<()> {
    let started = Instant::now();
    let out = args
        .out
        .as_ref()
        .context("experiment: --out DIR is required")?;
    let mut manifest = match (&args.manifest, &args.preset) {
        (Some(path), None) => Manifest::load(path)?,
        (None, Some(p)) if p == "thesis" => {
            let motions = match &args.data {
                // A folder given must hold the takes: a typo never falls back silently.
                Some(dir) => {
                    let found = experiment::hdm05_motions(dir)?;
                    if found.is_empty() {
                        bail!(
                            "--data {}: no HDM05 C3D files (HDM*.c3d) in it; leave --data out to \
                             run on the bundled motion",
                            dir.display()
                        );
                    }
                    found
                }
                None => {
                    let bundled = demo_motion(out)?;
                    eprintln!(
                        "experiment: no --data given; running on the bundled motion {}",
                        bundled.display()
                    );
                    vec![bundled]
                }
            };
            experiment::thesis_manifest(motions)
        }
        (Some(motion), Some(p)) if p == "tradeoff" => {
            if !motion.is_file() {
                bail!(
                    "--preset tradeoff {}: no such motion file",
                    motion.display()
                );
            }
            experiment::tradeoff_manifest(std::fs::canonicalize(motion)?)
        }
        (None, Some(p)) if p == "tradeoff" => {
            bail!(
                "--preset tradeoff needs the motion: experiment --preset tradeoff MOTION --out DIR"
            )
        }
        (Some(m), Some(p)) => bail!(
            "--preset {p} takes no manifest ({}); give either a MANIFEST.toml or a preset",
            m.display()
        ),
        (None, Some(p)) => bail!("unknown --preset `{p}` (available: thesis, tradeoff)"),
        _ => bail!("give a MANIFEST.toml, --preset thesis or --preset tradeoff MOTION"),
    };
    if let Some(b) = args.backend {
        manifest.backend = b;
    }
    if let Some(p) = args.pop {
        manifest.ga.pop = p;
    }
    if let Some(g) = args.gens {
        manifest.ga.gens = g;
    }
    if let Some(r) = args.runs {
        manifest.runs = Some(r);
    }
    let shard = match &args.shard {
        Some(s) => experiment::parse_shard(s)?,
        None => (1, 1),
    };
    experiment::run(
        &manifest,
        out,
        RunOptions {
            resume: args.resume,
            shard,
        },
        &mut Printer {
            quiet: args.quiet,
            generations: (manifest.linear_plan().runs * (manifest.ga.gens + 1)) as u64,
        },
    )?;
    eprintln!(
        "experiment: done in {:.1} s; tables in {}",
        started.elapsed().as_secs_f64(),
        out.join("tables.md").display()
    );
    Ok(())
}

pub(crate) fn merge(dirs: &[PathBuf], out: &Path, allow_partial: bool) -> Result<()> {
    let r = experiment::merge(dirs, out, allow_partial)?;
    eprintln!(
        "experiment merge: {} of {} jobs from {} folders into {}",
        r.merged,
        r.expected,
        r.folders,
        out.display()
    );
    if !r.missing.is_empty() {
        eprintln!(
            "experiment merge: partial — {} jobs missing: {}",
            r.missing.len(),
            r.missing.join(", ")
        );
    }
    Ok(())
}
