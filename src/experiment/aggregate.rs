//! Aggregating finished jobs: one row per job, `results.csv` and `results.json`, and the
//! thesis-style tables and plots per grid and motion.

use super::*;

/// One row of results.csv.
#[derive(Debug, Clone, Serialize)]
pub(super) struct Row {
    pub(super) grid: String,
    pub(super) motion: String,
    pub(super) markers: String,
    pub(super) n: usize,
    pub(super) method: String,
    /// `ga`, `cmaes`, `lbfgs`; empty for one-to-one.
    pub(super) optimizer: String,
    pub(super) runs: usize,
    pub(super) avg_min: Option<f64>,
    pub(super) avg_max: Option<f64>,
    pub(super) avg_avg: Option<f64>,
    pub(super) avg_std: Option<f64>,
    pub(super) best: Option<f64>,
    pub(super) mse_pos_mm2: f64,
    pub(super) rmse_pos_mm: f64,
    pub(super) mse_qom_rad2: f64,
    /// The best mapping's §10 violation G (frames at the recorded k).
    pub(super) g: Option<f64>,
    /// G ≤ 1e-9.
    pub(super) feasible: Option<bool>,
    /// The verdict's failing checks (`velocity 10/810 frames; floor 3/810 frames`), empty
    /// when it is `yes`.
    pub(super) failing: String,
    /// The job's §16 trade-off point, for a job of a grid with trade-off axes.
    #[serde(skip)]
    pub(super) front: Option<TradeoffRow>,
    #[serde(skip)]
    pub(super) logbook: Vec<GenRecord>,
    #[serde(skip)]
    pub(super) final_best: Vec<f64>,
}

/// `job.json`: the job and the fingerprint of everything its results depend on.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct JobRecord {
    #[serde(flatten)]
    pub(super) job: Job,
    #[serde(default)]
    pub(super) fingerprint: String,
}

impl ResultFile for JobRecord {
    const FILE: &'static str = "job.json";
    fn read(dir: &Path) -> Result<Self> {
        let path = Self::path(dir);
        let text = crate::io::read_capped(&path, crate::io::MAX_TEXT_BYTES)?;
        serde_json::from_str(&text).with_context(|| format!("{}", path.display()))
    }
    fn write(&self, dir: &Path) -> Result<()> {
        write_json(&Self::path(dir), self)
    }
}

pub(super) fn row_of(dir: &Path) -> Result<Row> {
    let job = JobRecord::read(dir)?.job;
    let summary = Summary::read(dir)?;
    let motion = job
        .motion
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let n = MarkerSet::load(&job.markers)
        .map(|s| s.markers.len())
        .unwrap_or(0);
    let failing_of = |verdict: Option<&str>| {
        verdict
            .and_then(|v| v.split_once(" — "))
            .map(|(_, list)| list.replace(", ", "; "))
            .unwrap_or_default()
    };
    let opt = match summary {
        Summary::OneToOne(one) => {
            let m = &one.metrics;
            return Ok(Row {
                grid: job.grid,
                motion,
                markers: job.markers,
                n,
                method: "one-to-one".into(),
                optimizer: String::new(),
                runs: 0,
                avg_min: None,
                avg_max: None,
                avg_avg: None,
                avg_std: None,
                best: None,
                mse_pos_mm2: m.mse_pos_mm2,
                rmse_pos_mm: m.rmse_pos_mm,
                mse_qom_rad2: m.mse_qom_rad2,
                g: None,
                feasible: None,
                failing: String::new(),
                front: None,
                logbook: vec![],
                final_best: vec![],
            });
        }
        Summary::Optimize(opt) => opt,
        Summary::Retarget(_) => {
            return Err(Error::Experiment(format!(
                "{}: a retarget's summary.json in an experiment's job folder",
                dir.display()
            )))
        }
    };
    let best = Best::read(dir)?;
    let metrics = &best.overall.metrics;
    let o = &opt.over_runs;
    let front = if job.tradeoff.is_empty() {
        None
    } else {
        Some(tradeoff_row(dir, &job, &best)?)
    };
    Ok(Row {
        grid: job.grid,
        motion,
        markers: job.markers,
        n,
        method: job
            .fitness
            .map(|f| f.name().to_string())
            .unwrap_or_default(),
        optimizer: job.optimizer.name().into(),
        runs: o.runs,
        avg_min: Some(o.avg_min),
        avg_max: Some(o.avg_max),
        avg_avg: Some(o.avg_avg),
        avg_std: Some(o.avg_std),
        best: Some(o.best),
        mse_pos_mm2: metrics.mse_pos_mm2,
        rmse_pos_mm: metrics.rmse_pos_mm,
        mse_qom_rad2: metrics.mse_qom_rad2,
        g: opt.feasibility.as_ref().map(|f| f.g),
        feasible: opt.feasibility.as_ref().map(|f| f.feasible),
        failing: failing_of(opt.verdict.as_deref()),
        front,
        logbook: Logbook::read(dir)?.rows,
        final_best: best.runs.iter().map(|r| r.fitness).collect(),
    })
}

/// One line of `tradeoff.csv`: a job of a §16 trade-off grid.
#[derive(Debug, Clone)]
pub(super) struct TradeoffRow {
    pub(super) id: String,
    pub(super) folder: PathBuf,
    pub(super) tradeoff: Tradeoff,
    /// Where the best genome placed the performer (`place = auto`).
    pub(super) root_offset: Option<[f64; 3]>,
    /// The fitness without μ·K and λ_S·S (reference f64 of the best genome).
    pub(super) tracking: f64,
    pub(super) mean_k: f64,
    pub(super) path_ratio: f64,
    pub(super) speed_corr: f64,
    /// `follow`'s duration over the performer's (§14, at the motion's limits, margin 1).
    pub(super) duration_ratio: f64,
    /// The §14 verdict of the `follow` samples at 500 Hz.
    pub(super) verdict: String,
}

/// The trade-off point of a finished job: its best genome's tracking and motion kept, and
/// the `follow` retiming of its θ̂ at 500 Hz (duration and verdict).
fn tradeoff_row(dir: &Path, job: &Job, best: &Best) -> Result<TradeoffRow> {
    let config = crate::results::RunConfig::read(dir)?;
    let (_, problem) = config.problem(None)?;
    let w = crate::results::WeightsFile::read_path(&Best::path(dir))?.for_problem(&problem)?;
    let angles = problem.joint_angles(&w);
    let retimed = crate::export::retime(
        &problem.robot,
        &angles,
        problem.features.fps,
        &crate::export::RetimeOptions {
            mode: crate::export::Retime::Follow,
            rate_hz: 500.0,
            margin: 1.0,
            floor: config.feasibility.floor,
            ending: crate::export::Ending::Hold,
        },
    )?;
    let r = &retimed.report;
    let mean_k = best.overall.terms.get("K");
    let mu = best.fitness.motion_weight;
    let metrics = &best.overall.metrics;
    Ok(TradeoffRow {
        id: job.id.clone(),
        folder: dir.to_path_buf(),
        tradeoff: job.tradeoff.clone(),
        root_offset: best.root_offset,
        tracking: {
            // The fitness without the motion and smoothness terms (§16.4).
            let lambda = best.fitness.smooth_weight;
            let mut t = best.overall.fitness_ref;
            if mu != 0.0 {
                t -= mu * mean_k;
            }
            if lambda != 0.0 {
                t -= lambda * best.overall.terms.get("S");
            }
            t
        },
        mean_k,
        path_ratio: metrics.motion_path_ratio,
        speed_corr: metrics.motion_speed_corr,
        duration_ratio: r.robot_s / r.performer_s,
        verdict: r.verdict(&problem.robot.name, &[]),
    })
}

/// Which of `points` (tracking, path ratio, duration ratio) no other point dominates: at least
/// as good in all three (lower tracking, higher path ratio, lower duration) and better in one.
pub(super) fn nondominated(points: &[(f64, f64, f64)]) -> Vec<bool> {
    let dominates = |a: &(f64, f64, f64), b: &(f64, f64, f64)| {
        a.0 <= b.0 && a.1 >= b.1 && a.2 <= b.2 && (a.0 < b.0 || a.1 > b.1 || a.2 < b.2)
    };
    points
        .iter()
        .map(|p| !points.iter().any(|q| dominates(q, p)))
        .collect()
}

/// `tradeoff.csv` (every trade-off point, its axes, verdict and folder) and one front per grid
/// and motion, `tradeoff__GRID__MOTION.svg`.
pub(super) fn tradeoff(rows: &[&Row], out: &Path) -> Result<()> {
    let with: Vec<&Row> = rows.iter().copied().filter(|r| r.front.is_some()).collect();
    if with.is_empty() {
        return Ok(());
    }
    let mut csv = Csv::new([
        "grid",
        "motion",
        "markers",
        "method",
        "optimizer",
        "motion_weight",
        "motion_gain",
        "constraints",
        "time_scale",
        "place",
        "smooth",
        "root_offset",
        "tracking",
        "mean_K",
        "motion_path_ratio",
        "motion_speed_corr",
        "follow_duration_ratio",
        "nondominated",
        "verdict",
        "job",
        "folder",
    ]);
    for ((grid, motion), sel) in by_grid_and_motion(&with) {
        let fronts: Vec<&TradeoffRow> = sel.iter().filter_map(|r| r.front.as_ref()).collect();
        let triples: Vec<(f64, f64, f64)> = fronts
            .iter()
            .map(|f| (f.tracking, f.path_ratio, f.duration_ratio))
            .collect();
        let best = nondominated(&triples);
        let opt = |v: Option<f64>| v.map(num).unwrap_or_default();
        for ((r, f), &nd) in sel.iter().zip(&fronts).zip(&best) {
            csv.row(|c| {
                c.text(&r.grid)
                    .text(&r.motion)
                    .text(&r.markers)
                    .text(&r.method)
                    .text(&r.optimizer)
                    .cell(opt(f.tradeoff.motion_weight))
                    .cell(opt(f.tradeoff.motion_gain))
                    .text(f.tradeoff.constraints.as_deref().unwrap_or(""))
                    .cell(opt(f.tradeoff.time_scale))
                    .text(f.tradeoff.place.map_or("", |p| p.name()))
                    .cell(opt(f.tradeoff.smooth))
                    .text(&f.root_offset.map_or(String::new(), |o| {
                        format!("{},{},{}", num(o[0]), num(o[1]), num(o[2]))
                    }))
                    .nums([
                        &f.tracking,
                        &f.mean_k,
                        &f.path_ratio,
                        &f.speed_corr,
                        &f.duration_ratio,
                    ])
                    .cell(nd)
                    .text(&f.verdict)
                    .text(&f.id)
                    .text(&f.folder.display().to_string());
            });
        }
        let points: Vec<crate::report::plots::FrontPoint> = fronts
            .iter()
            .zip(&best)
            .map(|(f, &nondominated)| crate::report::plots::FrontPoint {
                tracking: f.tracking,
                path_ratio: f.path_ratio,
                duration_ratio: f.duration_ratio,
                nondominated,
            })
            .collect();
        let stem = sanitize(&format!("{grid}__{motion}"));
        crate::report::plots::tradeoff_svg(
            &out.join(format!("tradeoff__{stem}.svg")),
            &format!("Trade-off (§16) — {grid}, {motion}"),
            &points,
        )?;
    }
    csv.write(&out.join("tradeoff.csv"))
}

/// The one-row-per-job table, `results.csv`.
pub(super) const RESULTS_COLUMNS: [&str; 18] = [
    "grid",
    "motion",
    "markers",
    "n",
    "method",
    "optimizer",
    "runs",
    "avg_min",
    "avg_max",
    "avg_avg",
    "avg_std",
    "best",
    "mse_pos_mm2",
    "rmse_pos_mm",
    "mse_qom_rad2",
    "G",
    "feasible",
    "failing",
];

/// `results.json`.
#[derive(Serialize)]
pub(super) struct ResultsJson<'a> {
    pub(super) results: &'a [&'a Row],
}

/// Collects every finished job under `dirs/jobs/*` into `out`: results.csv, results.json,
/// tables.md and the comparison plots.
pub fn aggregate(dirs: &[PathBuf], out: &Path) -> Result<()> {
    let mut rows: BTreeMap<String, Row> = BTreeMap::new();
    let mut order: Vec<String> = Vec::new();
    for d in dirs {
        let manifest_jobs = match std::fs::read_to_string(d.join("manifest.toml")) {
            Ok(text) => Manifest::parse(&text, &d.join("manifest.toml"))
                .map(|m| m.jobs())
                .unwrap_or_default(),
            Err(_) => vec![],
        };
        for j in &manifest_jobs {
            if !order.contains(&j.id) {
                order.push(j.id.clone());
            }
        }
        let jobs = d.join("jobs");
        let Ok(entries) = std::fs::read_dir(&jobs) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            // Hidden entries are locks and staging folders of unfinished jobs.
            let hidden = e.file_name().to_string_lossy().starts_with('.');
            if !hidden && job_finished(&p) {
                let id = e.file_name().to_string_lossy().into_owned();
                if !order.contains(&id) {
                    order.push(id.clone());
                }
                rows.insert(id, row_of(&p)?);
            }
        }
    }
    let rows: Vec<&Row> = order.iter().filter_map(|id| rows.get(id)).collect();
    let mut csv = Csv::new(RESULTS_COLUMNS);
    let o = |v: Option<f64>| v.map(num).unwrap_or_default();
    for r in &rows {
        csv.row(|c| {
            c.text(&r.grid)
                .text(&r.motion)
                .text(&r.markers)
                .cell(r.n)
                .text(&r.method)
                .text(&r.optimizer)
                .cell(r.runs);
            for v in [r.avg_min, r.avg_max, r.avg_avg, r.avg_std, r.best] {
                c.cell(o(v));
            }
            c.nums([&r.mse_pos_mm2, &r.rmse_pos_mm, &r.mse_qom_rad2])
                .cell(o(r.g))
                .cell(r.feasible.map(|b| b.to_string()).unwrap_or_default())
                .text(&r.failing);
        });
    }
    csv.write(&out.join("results.csv"))?;
    write_json(&out.join("results.json"), &ResultsJson { results: &rows })?;
    write_atomic(&out.join("tables.md"), tables(&rows).as_bytes())?;
    plots(&rows, out)?;
    tradeoff(&rows, out)?;
    Ok(())
}

/// Rows grouped by (grid, motion), in first-seen order: one table or plot per group.
pub(super) fn by_grid_and_motion<'a>(rows: &[&'a Row]) -> Vec<((String, String), Vec<&'a Row>)> {
    let mut groups: Vec<((String, String), Vec<&Row>)> = Vec::new();
    for &r in rows {
        let key = (r.grid.clone(), r.motion.clone());
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(r),
            None => groups.push((key, vec![r])),
        }
    }
    groups
}

pub(super) fn tables(rows: &[&Row]) -> String {
    let mut md = String::from("# Experiment results\n\n");
    for ((grid, motion), sel) in by_grid_and_motion(rows) {
        let sel: Vec<&&Row> = sel.iter().collect();
        let ga: Vec<&&Row> = sel
            .iter()
            .copied()
            .filter(|r| r.avg_min.is_some())
            .collect();
        if !ga.is_empty() {
            md.push_str(&format!(
                "## {grid} — {motion}: fitness (average over runs of the final generation)\n\n\
                 | markers | n | fitness | optimizer | runs | avg min | avg max | avg mean | avg std | best |\n\
                 |---|---:|---|---|---:|---:|---:|---:|---:|---:|\n"
            ));
            for r in &ga {
                let f = |v: Option<f64>| v.map_or("-".into(), |x| format!("{x:.4}"));
                md.push_str(&format!(
                    "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                    r.markers,
                    r.n,
                    r.method,
                    r.optimizer,
                    r.runs,
                    f(r.avg_min),
                    f(r.avg_max),
                    f(r.avg_avg),
                    f(r.avg_std),
                    f(r.best)
                ));
            }
            md.push('\n');
        }
        md.push_str(&format!(
            "## {grid} — {motion}: error of the best mapping\n\n\
             | method | optimizer | markers | n | mse_pos (mm²) | rmse_pos (mm) | mse_qom (rad²) | G | feasible | failing checks |\n\
             |---|---|---|---:|---:|---:|---:|---:|---|---|\n"
        ));
        let mut by_method: Vec<&&Row> = sel.clone();
        by_method
            .sort_by(|a, b| (&a.method, &a.optimizer, a.n).cmp(&(&b.method, &b.optimizer, b.n)));
        for r in by_method {
            md.push_str(&format!(
                "| {} | {} | {} | {} | {:.1} | {:.1} | {:.4} | {} | {} | {} |\n",
                r.method,
                if r.optimizer.is_empty() {
                    "-"
                } else {
                    &r.optimizer
                },
                r.markers,
                r.n,
                r.mse_pos_mm2,
                r.rmse_pos_mm,
                r.mse_qom_rad2,
                r.g.map_or("-".into(), |g| format!("{g:.3e}")),
                r.feasible.map_or("-", |b| if b { "yes" } else { "no" }),
                if r.failing.is_empty() {
                    "-"
                } else {
                    &r.failing
                }
            ));
        }
        md.push('\n');
    }
    md
}

/// Comparison plots per grid and motion: convergence per configuration and final-best box plots.
pub(super) fn plots(rows: &[&Row], out: &Path) -> Result<()> {
    let with_logbook: Vec<&Row> = rows
        .iter()
        .copied()
        .filter(|r| !r.logbook.is_empty())
        .collect();
    for ((grid, motion), sel) in by_grid_and_motion(&with_logbook) {
        let label = |r: &Row| match r.optimizer.as_str() {
            "ga" | "" => format!("{} {}", r.markers, r.method),
            o => format!("{} {} {o}", r.markers, r.method),
        };
        let conv: Vec<crate::report::plots::ConvergenceSeries> = sel
            .iter()
            .map(|r| crate::report::plots::ConvergenceSeries {
                label: label(r),
                records: r.logbook.clone(),
                ranked_best: r.final_best.iter().copied().reduce(f64::min),
            })
            .collect();
        let boxes: Vec<(String, Vec<f64>)> = sel
            .iter()
            .map(|r| (label(r), r.final_best.clone()))
            .collect();
        let stem = sanitize(&format!("{grid}__{motion}"));
        crate::report::plots::convergence_svg(
            &out.join(format!("convergence__{stem}.svg")),
            &format!("Convergence — {grid}, {motion}"),
            &conv,
        )?;
        crate::report::plots::box_svg(
            &out.join(format!("final_best__{stem}.svg")),
            &format!("Final best fitness per configuration — {grid}, {motion}"),
            &boxes,
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::nondominated;

    /// Lower tracking, higher path ratio, lower duration: a point beaten in all three is
    /// dominated; one better in any is not; a duplicate does not dominate its twin.
    #[test]
    fn nondominated_points_are_those_no_other_beats_in_all_three() {
        let points = [
            (1.0, 0.5, 1.0),
            (1.2, 0.4, 1.1), // beaten by the first in all three
            (1.5, 0.9, 3.0), // more motion
            (0.9, 0.1, 1.0), // better tracking
            (1.0, 0.5, 1.0), // the first's twin
            (1.0, 0.5, 0.9), // beats both twins on duration
        ];
        assert_eq!(
            nondominated(&points),
            vec![false, false, true, true, false, true]
        );
    }
}
