//! `retarget` (a W found earlier applied to another take) and `export-trajectory` (a joint
//! trajectory resampled for a controller), §11.

use super::*;

use mocap_retarget::export::{self, Ending, Retime, RetimeOptions, RetimeReport};
use mocap_retarget::io::sha256_file;

/// The results folder and best.json a `--weights` argument names (a folder or its best.json).
fn weights_source(path: &Path) -> Result<(PathBuf, PathBuf)> {
    if !path.exists() {
        bail!(
            "--weights {}: not found (give a results folder or its best.json)",
            path.display()
        );
    }
    Ok(if path.is_dir() {
        (path.to_path_buf(), path.join("best.json"))
    } else {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        (dir, path.to_path_buf())
    })
}

pub(crate) fn retarget(a: &RetargetArgs) -> Result<()> {
    let (src, best_path) = weights_source(&a.weights)?;
    let mut config = RunConfig::read(&src)?.with_context(|| {
        format!(
            "{}: retarget needs the results folder's config.toml beside best.json (it records \
             the marker set, robot and options the W was optimised with)",
            src.display()
        )
    })?;
    if config.mapping == mocap_retarget::fitness::Mapping::Free {
        bail!(
            "{}: a free-mapping result (§15) is the trajectory of its own take, θ̂ frame by \
             frame; there is no W to apply to another motion. Retarget a linear result (optimize \
             without --mapping free), or optimise the new take with --mapping free",
            src.display()
        );
    }
    if let Some(m) = &a.markers {
        config.marker_set = MarkerSet::load(m)?;
        config.markers = m.clone();
    }
    if let Some(r) = &a.robot {
        let robot = Robot::load(r)?;
        warn_robot(&robot);
        config.robot_definition = robot;
        config.robot = r.clone();
    }
    if let Some(k) = a.time_scale {
        config.feasibility.time_scale = k;
    }
    if let Some(c) = &a.constraints {
        config.feasibility.constraints = mocap_retarget::feasibility::Constraints::parse(c)?;
    }
    if a.no_floor {
        config.feasibility.floor = None;
    } else if let Some(z) = a.floor {
        config.feasibility.floor = Some(z);
    }
    // The new take, read with its own options; everything else as recorded.
    config.load = a.motion.load_options()?;
    config.motion = std::fs::canonicalize(&a.motion.file)
        .unwrap_or_else(|_| a.motion.file.clone())
        .display()
        .to_string();
    config.motion_sha256 = sha256_file(&a.motion.file)?;
    let (prepared, problem) = config.problem(None)?;
    warn_reader(&prepared.motion);
    let w = read_weights(&best_path, problem.dof(), problem.columns())?;
    let ev = problem.evaluate(&w);
    let frames_failing =
        feasibility::failing_with_fitness(&ev.feasibility, ev.fitness, problem.frames());
    let frames_verdict =
        feasibility::verdict(&problem.robot.name, &frames_failing, problem.frames());
    // §14: the verdict is about the retimed samples (at the motion's rate) a controller runs.
    let angles = problem.joint_angles(&w);
    let fps = problem.features.fps;
    let opts = retime_options(
        &a.retime,
        a.retime.mode()?,
        fps,
        config.feasibility.floor,
        Ending::Exact,
    );
    let retimed = export::retime(&problem.robot, &angles, fps, &opts)?;
    let extra: Vec<(&str, usize)> = if ev.fitness.is_finite() {
        vec![]
    } else {
        vec![("fitness not finite", problem.frames())]
    };
    let verdict = retimed.report.verdict(&problem.robot.name, &extra);

    let existing = if a.force {
        Existing::Replace
    } else {
        Existing::Refuse
    };
    let dir = ResultsDir::create(&a.out, existing)?;
    let work = dir.work().to_path_buf();
    config.write(&work)?;
    std::fs::copy(&best_path, work.join("best.json"))
        .with_context(|| format!("copying {}", best_path.display()))?;
    TrajectoryFile::at_rate(fps, problem.robot.joint_names(), angles)
        .write(&work.join(TrajectoryFile::FILE))?;
    let doc = results::RetargetSummary {
        kind: "retarget".into(),
        motion: config.motion.clone(),
        weights_from: best_path.display().to_string(),
        marker_set: config.marker_set.name.clone(),
        robot: problem.robot.name.clone(),
        fitness_kind: problem.params.kind.name().into(),
        fitness: ev.fitness,
        mean_d: ev.mean_d,
        mean_v: ev.mean_v,
        mean_e: ev.mean_e,
        metrics: ev.metrics.clone(),
        feasibility: ev.feasibility.clone(),
        frames_verdict: frames_verdict.clone(),
        retime: retimed.report.clone(),
        verdict: verdict.clone(),
        frames: problem.frames(),
    };
    results::Summary::Retarget(doc.clone()).write(&work)?;
    if !a.no_report {
        report(&work)?;
    }
    let published = dir.publish()?;
    if a.json {
        return stdout(&format!("{}\n", serde_json::to_string_pretty(&doc)?));
    }
    println!(
        "retarget {} with W from {} ({}, {}, {} frames)",
        prepared.motion.name(),
        best_path.display(),
        config.marker_set.name,
        problem.robot.name,
        problem.frames()
    );
    println!(
        "fitness ({}): {:.6}",
        problem.params.kind.name(),
        ev.fitness
    );
    println!(
        "rmse_pos {:.2} mm  mse_qom {:.5} rad²  max |θ̂| {:.3} rad",
        ev.metrics.rmse_pos_mm, ev.metrics.mse_qom_rad2, ev.metrics.max_abs_joint_rad
    );
    println!("{}", motion_line(&ev.metrics));
    println!("results in {}", published.display());
    println!("{}", feasibility_line(&ev.feasibility, &problem.robot));
    println!(
        "{frames_verdict} (the frames at k = {}, before retiming)",
        ev.feasibility.time_scale
    );
    println!("{}", retime_lines(&retimed.report, &verdict));
    Ok(())
}

/// The §14 options `args` give, for samples at `rate` Hz.
pub(crate) fn retime_options(
    args: &RetimeArgs,
    mode: Retime,
    rate: f64,
    floor: Option<f64>,
    ending: Ending,
) -> RetimeOptions {
    RetimeOptions {
        mode,
        rate_hz: rate,
        margin: args.margin,
        floor,
        ending,
    }
}

/// The §14 report's last lines: the time law, the sample maxima and the verdict.
pub(crate) fn retime_lines(r: &RetimeReport, verdict: &str) -> String {
    format!("{}\n{}\n{verdict}", r.summary_line(), r.samples_line())
}

/// The largest `--lead-in`, s.
const MAX_LEAD_IN_S: f64 = 600.0;

pub(crate) fn export_trajectory(a: &ExportTrajectoryArgs) -> Result<()> {
    let TrajectoryInput {
        path: traj_path,
        traj,
        config,
        robot,
        ..
    } = trajectory_input(&a.input, a.robot.as_deref())?;
    if a.out != Path::new("-") && a.out.exists() && !a.force {
        bail!(
            "{} exists; pass --force to replace it (nothing was written)",
            a.out.display()
        );
    }
    let fps = traj.fps();
    let mode = match &a.time_scale {
        Some(t) => Retime::from_time_scale(t)?,
        None => a.retime.mode()?,
    };
    if !(a.lead_in.is_finite() && (0.0..=MAX_LEAD_IN_S).contains(&a.lead_in)) {
        bail!(
            "--lead-in {} must be a time in [0, {MAX_LEAD_IN_S}] s",
            a.lead_in
        );
    }
    if a.format == export::ExportFormat::Urscript {
        if robot.dof() != 6 || robot.joints.iter().any(|j| j.prismatic) {
            // URScript's servoj takes six revolute joints (Universal Robots' controllers).
            bail!(
                "--format urscript is for Universal Robots' six revolute joints; robot `{}` has \
                 {} (use --format ros2, csv or json)",
                robot.name,
                robot.dof()
            );
        }
        if !robot.is_universal_robots() {
            if !a.force {
                bail!(
                    "--format urscript runs on Universal Robots' controllers, and robot `{}` is \
                     not a UR arm (its joints are not UR's shoulder_pan … wrist_3); use --format \
                     ros2, csv or json, or --force if it really is one",
                    robot.name
                );
            }
            eprintln!(
                "warning: URScript for robot `{}`, which is not named as a UR arm (--force)",
                robot.name
            );
        }
    }
    let floor = config.as_ref().map_or(Some(0.0), |c| c.feasibility.floor);
    let rate = a.rate.unwrap_or(fps);
    let opts = retime_options(&a.retime, mode, rate, floor, Ending::Exact);
    let r = export::retime(&robot, &traj.angles, fps, &opts)?;
    let refused = r.report.refusals();
    if !refused.is_empty() {
        let hint = if r.report.checks.geometric_failure() {
            "position limits, floor and self-collision lie in the path itself: no retiming \
             can fix them"
        } else if mode == Retime::Follow {
            "try a smaller --margin, or --retime uniform:auto"
        } else {
            "try --retime follow or uniform:auto, or a smaller --margin"
        };
        if !a.force {
            bail!(
                "{}: refusing to export samples robot `{}` cannot execute ({}): {} ({hint}; \
                 --force exports anyway)",
                traj_path.display(),
                robot.name,
                r.report.mode,
                refused.join(", ")
            );
        }
        eprintln!(
            "warning: exporting despite {} (--force)",
            refused.join(", ")
        );
    }
    let s = &r.samples;
    // Never written, even with --force: a position beyond a joint's hard limits, or a
    // revolute angle beyond ±2π (a controller takes it literally).
    if let Some(k) = s.positions.iter().enumerate().position(|(k, v)| {
        let j = &robot.joints[k % s.dof];
        *v < j.lo || *v > j.hi || (!j.prismatic && v.abs() > std::f64::consts::TAU)
    }) {
        let j = &robot.joints[k % s.dof];
        bail!(
            "{}: sample {} puts joint `{}` at {}, beyond its limits [{}, {}] (or ±2π); such a \
             file is never written, even with --force",
            traj_path.display(),
            k / s.dof,
            j.name,
            mocap_retarget::error::cut(&s.positions[k].to_string()),
            j.lo,
            j.hi
        );
    }
    if s.len() < 2 {
        bail!(
            "{}: {} sample at {rate} Hz; a controller needs at least two (raise --rate)",
            traj_path.display(),
            s.len()
        );
    }
    if let Some(k) = s
        .positions
        .iter()
        .chain(&s.velocities)
        .chain(&s.accelerations)
        .position(|v| !v.is_finite())
    {
        bail!(
            "{}: a sample value is not finite (index {k}); nothing written",
            traj_path.display()
        );
    }
    let ctx = export::ExportContext::for_robot(&robot, a.lead_in);
    let text = export::Export {
        ctx: &ctx,
        samples: s,
        report: &r.report,
    }
    .render(a.format)?;
    let verdict = r.report.verdict(&robot.name, &[]);
    if a.out == Path::new("-") {
        stdout(&text)?;
    } else {
        write_atomic(&a.out, text.as_bytes())?;
        eprintln!(
            "wrote {} ({}, {} samples at {rate} Hz, {:.2} s)",
            a.out.display(),
            a.format.name(),
            s.len(),
            r.report.robot_s
        );
    }
    eprintln!("{}", retime_lines(&r.report, &verdict));
    Ok(())
}
