//! `retarget`: a W found earlier applied to another take (§11). The folder's config.toml gives
//! the marker set, robot, feature, fitness and §10 options; [`Overrides`] patch them; the new
//! take's retimed samples (§14) get the verdict. The result is a results folder like
//! optimize's (config.toml, best.json, trajectory.csv, summary.json, the report).

use std::path::{Path, PathBuf};

use crate::choice::Choice;
use crate::error::{Error, Result};
use crate::export::{self, Ending, Retime, RetimeOptions};
use crate::feasibility::{self, Constraints};
use crate::fitness::Mapping;
use crate::io::sha256_file;
use crate::mocap::{LoadOptions, MarkerSet, Motion};
use crate::results::{
    Best, Existing, ResultFile, ResultsDir, RetargetSummary, RunConfig, Summary, TrajectoryFile,
    WeightsFile,
};
use crate::robot::Robot;
use crate::spec::ProblemSpec;

/// What a retarget may change of the recorded problem; `None` keeps the recorded value.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// A marker set with the same number of virtual markers (a preset or a TOML path).
    pub markers: Option<String>,
    /// A robot with the same joints (a preset or a file).
    pub robot: Option<String>,
    /// The §10 report's time scale k.
    pub time_scale: Option<f64>,
    /// The kinds counted in G.
    pub constraints: Option<Constraints>,
    /// The mounting-plane height (`Some(None)`: no floor check).
    pub floor: Option<Option<f64>>,
}

impl Overrides {
    /// The patch on the problem's options: the §10 settings given.
    pub fn patch(&self, spec: &mut ProblemSpec) {
        let f = &mut spec.feasibility;
        if let Some(k) = self.time_scale {
            f.time_scale = k;
        }
        if let Some(c) = self.constraints {
            f.constraints = c;
        }
        if let Some(z) = self.floor {
            f.floor = z;
        }
    }

    /// Applies the overrides to a recorded configuration: the marker set and robot, and
    /// [`Overrides::patch`] on its problem, validated.
    pub fn apply(&self, config: &mut RunConfig) -> Result<()> {
        if let Some(m) = &self.markers {
            config.marker_set = MarkerSet::load(m)?;
            config.markers = m.clone();
        }
        if let Some(r) = &self.robot {
            config.robot_definition = Robot::load(r)?;
            config.robot = r.clone();
        }
        let mut spec = config.spec()?;
        self.patch(&mut spec);
        spec.validate()?;
        config.set_spec(spec);
        Ok(())
    }
}

/// A retarget: the W, the new take, the patches, the §14 time law and where it goes.
#[derive(Debug, Clone)]
pub struct RetargetJob {
    /// A results folder or its best.json.
    pub weights: PathBuf,
    pub motion: PathBuf,
    pub load: LoadOptions,
    pub overrides: Overrides,
    pub retime: Retime,
    pub margin: f64,
    pub out: PathBuf,
    pub existing: Existing,
    /// Write the plots and viewer.html.
    pub report: bool,
}

/// What [`retarget`] did.
pub struct Retargeted {
    pub summary: RetargetSummary,
    /// The robot the W was applied on (the override's notes on what it assumed among it).
    pub robot: Robot,
    /// The best.json whose W was applied.
    pub best_path: PathBuf,
    /// The new take as read (its reader's warnings among it).
    pub motion: Motion,
    /// The published folder.
    pub dir: PathBuf,
}

/// The results folder and best.json a `--weights` argument names (a folder or its best.json).
pub fn weights_source(path: &Path) -> Result<(PathBuf, PathBuf)> {
    if !path.exists() {
        return Err(Error::Data {
            context: format!("--weights {}", path.display()),
            what: "not found (give a results folder or its best.json)".into(),
        });
    }
    Ok(if path.is_dir() {
        (path.to_path_buf(), Best::path(path))
    } else {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        (dir, path.to_path_buf())
    })
}

/// W applied to a configuration's take: what `retarget` writes and prints.
pub struct Applied {
    pub summary: RetargetSummary,
    pub problem: crate::fitness::Problem,
    /// θ̂ of every frame, rad.
    pub angles: Vec<f64>,
    /// The take as read.
    pub motion: Motion,
}

/// Evaluates the W `weights` gives for the problem of `config` (its motion, or `motion` when
/// given, read without the SHA-256 check) and retimes its trajectory (§14) for the verdict;
/// writes nothing. `weights_from` names W's source in the summary.
pub fn apply(
    config: &RunConfig,
    motion: Option<&Path>,
    weights: impl FnOnce(&crate::fitness::Problem) -> Result<Vec<f64>>,
    retime: Retime,
    margin: f64,
    weights_from: String,
) -> Result<Applied> {
    let (prepared, problem) = config.problem(motion)?;
    let w = weights(&problem)?;
    if w.len() != problem.genes() {
        return Err(Error::param(
            "weights",
            w.len(),
            format!(
                "W has {} genes but this take gives {} × {} (marker set `{}`)",
                w.len(),
                problem.dof(),
                problem.columns(),
                config.marker_set.name
            ),
        ));
    }
    let ev = problem.evaluate(&w);
    let frames_failing =
        feasibility::failing_with_fitness(&ev.feasibility, ev.fitness, problem.frames());
    let frames_verdict =
        feasibility::verdict(&problem.robot.name, &frames_failing, problem.frames());
    // §14: the verdict is about the retimed samples (at the motion's rate) a controller runs.
    let angles = problem.joint_angles(&w);
    let fps = problem.features.fps;
    let retimed = export::retime(
        &problem.robot,
        &angles,
        fps,
        &RetimeOptions {
            mode: retime,
            rate_hz: fps,
            margin,
            floor: config.feasibility.floor,
            ending: Ending::Exact,
        },
    )?;
    let mut extra: Vec<(&str, usize)> = if ev.fitness.is_finite() {
        vec![]
    } else {
        vec![("fitness not finite", problem.frames())]
    };
    // §11: one verdict, the simulated torque included, as playback and export give it.
    let torque = crate::playback::TorqueCheck::of(&problem.robot, &retimed.samples);
    extra.extend(torque.failing());
    let verdict = torque.noted(retimed.report.verdict(&problem.robot.name, &extra));
    let source = motion.map_or_else(|| PathBuf::from(&config.motion), Path::to_path_buf);
    let summary = RetargetSummary {
        kind: "retarget".into(),
        motion: std::fs::canonicalize(&source)
            .unwrap_or(source)
            .display()
            .to_string(),
        weights_from,
        marker_set: config.marker_set.name.clone(),
        robot: problem.robot.name.clone(),
        fitness_kind: problem.params.kind.name().into(),
        fitness: ev.fitness,
        terms: ev.terms.clone(),
        metrics: ev.metrics,
        feasibility: ev.feasibility,
        frames_verdict,
        retime: retimed.report,
        verdict,
        frames: problem.frames(),
    };
    Ok(Applied {
        summary,
        problem,
        angles,
        motion: prepared.motion,
    })
}

/// Applies a recorded W to another take and publishes the results folder.
pub fn retarget(job: &RetargetJob) -> Result<Retargeted> {
    let (src, best_path) = weights_source(&job.weights)?;
    let mut config = RunConfig::read(&src).map_err(|e| Error::Data {
        context: src.display().to_string(),
        what: format!(
            "retarget needs the results folder's config.toml beside best.json (it records the \
             marker set, robot and options the W was optimised with): {e}"
        ),
    })?;
    if config.mapping == Mapping::Free {
        return Err(Error::Data {
            context: src.display().to_string(),
            what: "a free-mapping result (§15) is the trajectory of its own take, θ̂ frame by \
                   frame; there is no W to apply to another motion. Retarget a linear result \
                   (optimize without --mapping free), or optimise the new take with --mapping \
                   free"
                .into(),
        });
    }
    job.overrides.apply(&mut config)?;
    // The new take, read with its own options; everything else as recorded.
    config.load = job.load.clone();
    config.motion = std::fs::canonicalize(&job.motion)
        .unwrap_or_else(|_| job.motion.clone())
        .display()
        .to_string();
    config.motion_sha256 = sha256_file(&job.motion)?;
    let weights = WeightsFile::read_path(&best_path)?;
    let Applied {
        summary,
        problem,
        angles,
        motion,
    } = apply(
        &config,
        None,
        |p| weights.matrix(p.dof(), p.columns()),
        job.retime,
        job.margin,
        best_path.display().to_string(),
    )?;
    let fps = problem.features.fps;
    let dir = ResultsDir::create(&job.out, job.existing)?;
    let work = dir.work().to_path_buf();
    config.write(&work)?;
    std::fs::copy(&best_path, Best::path(&work)).map_err(|e| Error::io(&best_path, e))?;
    TrajectoryFile::at_rate(fps, problem.robot.joint_names(), angles).write(&work)?;
    Summary::Retarget(summary.clone()).write(&work)?;
    if job.report {
        crate::report::folder::report_folder(&work, None)?;
    }
    Ok(Retargeted {
        summary,
        robot: problem.robot.clone(),
        best_path,
        motion,
        dir: dir.publish()?,
    })
}
