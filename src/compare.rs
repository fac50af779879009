//! `compare`: GA, CMA-ES (sep and full) and L-BFGS on one problem (§13), at equal wall time
//! (each optimiser's best so far when the GA's thesis configuration finishes) and at equal
//! nevals + c·ngrads (every optimiser gets the GA's ≈ 8,192 evaluations, L-BFGS in
//! evaluation-equivalents with c measured on the backend), over the same seeds.
//! Writes compare.md (the table), compare.json ([`CompareReport`]) and fitness_time.svg.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::backend;
use crate::choice::Choice;
use crate::error::Result;
use crate::io::{check_range, write_atomic};
use crate::optim::{
    self, Driver, GaConfig, GenRecord, Observer, OptimizerConfig, Ranking, RunPlan,
};
use crate::results::{CompareReport, CompareRow, Existing, ResultFile, ResultsDir};
use crate::run::{self, RunSpec};

/// Records the hall of fame's f against wall time.
struct Timed {
    started: Instant,
    trace: Vec<(f64, f64)>,
    nevals: usize,
    ngrads: usize,
}

impl Observer for Timed {
    fn generation(&mut self, record: &GenRecord, best: f64, _: f64) {
        self.nevals += record.nevals;
        self.ngrads += record.ngrads.unwrap_or(0);
        self.trace
            .push((self.started.elapsed().as_secs_f64(), best));
    }
}

/// One optimiser's runs.
struct Row {
    name: &'static str,
    best: Vec<f64>,
    wall: Vec<f64>,
    nevals: Vec<usize>,
    ngrads: Vec<usize>,
    traces: Vec<Vec<(f64, f64)>>,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn spread(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// The best so far at `t` (∞ when nothing was recorded by then).
fn at_time(trace: &[(f64, f64)], t: f64) -> f64 {
    trace
        .iter()
        .take_while(|(s, _)| *s <= t)
        .last()
        .map_or(f64::INFINITY, |p| p.1)
}

/// What [`compare`] wrote.
pub struct Compared {
    pub report: CompareReport,
    /// compare.md, the table.
    pub markdown: String,
    /// The published folder.
    pub dir: PathBuf,
}

/// Runs GA (the thesis configuration), CMA-ES (sep and full) and L-BFGS on `spec`'s problem
/// over seeds 0 … runs−1 and publishes compare.md, compare.json and fitness_time.svg in
/// `out`. `progress` hears one line per finished run.
pub fn compare(
    spec: &RunSpec,
    runs: usize,
    evals: usize,
    out: &Path,
    existing: Existing,
    mut progress: impl FnMut(&str),
) -> Result<Compared> {
    check_range("runs", runs, 1, 100)?;
    check_range("evals", evals, 64, optim::MAX_EVALS)?;
    let ga = GaConfig::default();
    let plan = RunPlan { runs, seed: 0 };
    let spec = RunSpec {
        optimizer: OptimizerConfig::Ga(ga.clone()),
        plan,
        ..spec.clone()
    };
    let s = run::setup(&spec)?;
    let p = &s.problem;
    let dir = ResultsDir::create(out, existing)?;
    let (mut eval, _) = backend::create(spec.backend, p)?;
    let desc = eval.describe();
    let with_g = spec.problem.ranking != Ranking::Fitness;
    let c = run::gradient_cost(eval.as_mut(), p, with_g)?;
    let configs = OptimizerConfig::line_up(ga, evals, c);
    let mut rows = Vec::new();
    for (name, config) in configs {
        let mut driver = Driver::new(config, plan, p.genes(), spec.problem.ranking)?;
        driver.centre = run::start_centre(p);
        let mut row = Row {
            name,
            best: vec![],
            wall: vec![],
            nevals: vec![],
            ngrads: vec![],
            traces: vec![],
        };
        for r in 0..runs {
            let mut obs = Timed {
                started: Instant::now(),
                trace: vec![],
                nevals: 0,
                ngrads: 0,
            };
            let result = driver.run_one(r, eval.as_mut(), &mut obs)?;
            row.wall.push(obs.started.elapsed().as_secs_f64());
            row.best.push(result.best_fitness);
            row.nevals.push(obs.nevals);
            row.ngrads.push(obs.ngrads);
            row.traces.push(obs.trace);
            progress(&format!(
                "{name} run {r}: best {:.4} in {:.2} s",
                result.best_fitness,
                obs.started.elapsed().as_secs_f64()
            ));
        }
        rows.push(row);
    }
    let t_ga = mean(&rows[0].wall);
    let mut md = format!(
        "# Optimisers on {} ({}, {}, {} genes, {} frames)\n\n\
         Backend {desc}; {} (0..{}); ranking `{}`; c = {c:.2} (one gradient in \
         evaluations, measured on this backend). \"at GA time\": the best so far after the \
         GA's mean wall time {t_ga:.2} s. Budget: {} evaluation-equivalents (nevals + c·ngrads) \
         for CMA-ES and L-BFGS; the GA's thesis configuration (P 300, G 50) spends what it \
         spends.\n\n\
         | optimiser | best f (mean ± sd) | at GA time | wall s | nevals | ngrads | nevals + c·ngrads |\n\
         |---|---|---|---|---|---|---|\n",
        spec.motion.display(),
        s.set.name,
        p.params.kind.name(),
        p.genes(),
        p.frames(),
        crate::io::plural(runs, "seed", "seeds"),
        runs - 1,
        spec.problem.ranking.name(),
        evals,
    );
    let mut json_rows = Vec::new();
    for row in &rows {
        let at: Vec<f64> = row.traces.iter().map(|t| at_time(t, t_ga)).collect();
        let nevals = mean(&row.nevals.iter().map(|&n| n as f64).collect::<Vec<_>>());
        let ngrads = mean(&row.ngrads.iter().map(|&n| n as f64).collect::<Vec<_>>());
        let _ = writeln!(
            md,
            "| {} | {:.2} ± {:.2} | {:.2} | {:.2} | {:.0} | {:.0} | {:.0} |",
            row.name,
            mean(&row.best),
            spread(&row.best),
            mean(&at),
            mean(&row.wall),
            nevals,
            ngrads,
            nevals + c * ngrads
        );
        json_rows.push(CompareRow {
            optimizer: row.name.into(),
            best: row.best.clone(),
            at_ga_time: at,
            wall_s: row.wall.clone(),
            nevals: row.nevals.clone(),
            ngrads: row.ngrads.clone(),
            traces: row.traces.clone(),
        });
    }
    let work = dir.work();
    write_atomic(&work.join("compare.md"), md.as_bytes())?;
    let report = CompareReport {
        motion: spec.motion.display().to_string(),
        markers: s.set.name.clone(),
        fitness: p.params.kind.name().into(),
        ranking: spec.problem.ranking.name(),
        backend: desc,
        grad_cost: c,
        ga_wall_s: t_ga,
        evals,
        optimizers: json_rows,
    };
    report.write(work)?;
    // The mean over seeds of the best so far, at every time any seed recorded (from the time
    // every seed has a value).
    let series: Vec<(String, Vec<(f64, f64)>)> = rows
        .iter()
        .map(|r| {
            let mut times: Vec<f64> = r.traces.iter().flatten().map(|p| p.0).collect();
            times.sort_by(f64::total_cmp);
            let pts = times
                .into_iter()
                .map(|t| {
                    let at: Vec<f64> = r.traces.iter().map(|tr| at_time(tr, t)).collect();
                    (t, mean(&at))
                })
                .filter(|p| p.1.is_finite())
                .collect();
            (
                format!(
                    "{} (mean of {})",
                    r.name,
                    crate::io::plural(r.traces.len(), "seed", "seeds")
                ),
                pts,
            )
        })
        .collect();
    crate::report::plots::fitness_time_svg(
        &work.join("fitness_time.svg"),
        &format!(
            "best fitness vs wall time, {} {}",
            s.set.name,
            p.params.kind.name()
        ),
        &series,
        Some(t_ga),
    )?;
    Ok(Compared {
        report,
        markdown: md,
        dir: dir.publish()?,
    })
}
