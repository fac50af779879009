//! `retarget` (a W found earlier applied to another take) and `export-trajectory` (a joint
//! trajectory resampled for a controller), §11.

use super::*;

use mocap_retarget::export;
use mocap_retarget::feasibility::FeasibilityParams;
use mocap_retarget::io::sha256_file;

/// The results folder and best.json a `--weights` argument names (a folder or its best.json).
fn weights_source(path: &Path) -> (PathBuf, PathBuf) {
    if path.is_dir() {
        (path.to_path_buf(), path.join("best.json"))
    } else {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        (dir, path.to_path_buf())
    }
}

pub(crate) fn retarget(a: &RetargetArgs) -> Result<()> {
    let (src, best_path) = weights_source(&a.weights);
    let mut config = RunConfig::read(&src)?.with_context(|| {
        format!(
            "{}: retarget needs the results folder's config.toml beside best.json (it records \
             the marker set, robot and options the W was optimised with)",
            src.display()
        )
    })?;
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
    let verdict = feasibility::verdict(
        &problem.robot.name,
        &ev.feasibility.failing(),
        problem.frames(),
    );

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
    TrajectoryFile::at_rate(
        problem.features.fps,
        problem.robot.joint_names(),
        problem.joint_angles(&w),
    )
    .write(&work.join(TrajectoryFile::FILE))?;
    let doc = json!({
        "kind": "retarget",
        "motion": config.motion,
        "weights_from": best_path.display().to_string(),
        "marker_set": config.marker_set.name,
        "robot": problem.robot.name,
        "fitness_kind": problem.params.kind.name(),
        "fitness": ev.fitness,
        "mean_D": ev.mean_d,
        "mean_V": ev.mean_v,
        "mean_E": ev.mean_e,
        "metrics": ev.metrics,
        "feasibility": ev.feasibility,
        "verdict": verdict,
        "frames": problem.frames(),
    });
    write_json(&work.join("summary.json"), &doc)?;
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
    println!("results in {}", published.display());
    println!("{}", feasibility_line(&ev.feasibility));
    println!("{verdict}");
    Ok(())
}

pub(crate) fn export_trajectory(a: &ExportTrajectoryArgs) -> Result<()> {
    let TrajectoryInput {
        path: traj_path,
        traj,
        config,
        robot,
        ..
    } = trajectory_input(&a.input, a.robot.as_deref())?;
    let fps = traj.fps();
    let recorded = config.as_ref().map_or(1.0, |c| c.feasibility.time_scale);
    let k = match a.time_scale.as_deref().unwrap_or("").trim() {
        "" => recorded,
        "auto" => {
            let k = export::auto_time_scale(&robot, &traj.angles, fps);
            eprintln!("time scale auto: K = {k:.6} (the slowest joint at its vmax/amax)");
            k
        }
        text => text
            .parse::<f64>()
            .ok()
            .with_context(|| format!("--time-scale `{text}` is neither a number nor `auto`"))?,
    };
    let base = config
        .as_ref()
        .map_or_else(FeasibilityParams::default, |c| c.feasibility);
    let params = FeasibilityParams {
        constraints: Default::default(),
        time_scale: k,
        ..base
    };
    params.validate()?;
    let f = feasibility::feasibility(&robot, &traj.angles, fps, &params);
    let refused = export::refusals(&f);
    if !refused.is_empty() {
        if !a.force {
            bail!(
                "{}: refusing to export a trajectory robot `{}` cannot execute at K = {k}: {} \
                 (try --time-scale auto for velocity and acceleration; --force exports anyway)",
                traj_path.display(),
                robot.name,
                refused.join(", ")
            );
        }
        eprintln!(
            "warning: exporting despite {} (--force)",
            refused.join(", ")
        );
    }
    let rate = a.rate.unwrap_or(fps);
    if a.format == export::ExportFormat::Urscript
        && (robot.dof() != 6 || robot.joints.iter().any(|j| j.prismatic))
    {
        // URScript's servoj takes six revolute joints (Universal Robots' controllers).
        bail!(
            "--format urscript is for Universal Robots' six revolute joints; robot `{}` has {} \
             (use --format ros2, csv or json)",
            robot.name,
            robot.dof()
        );
    }
    let out = export::resample(&robot.joint_names(), &traj.angles, fps, k, rate)?;
    let text = out.render(a.format)?;
    if a.out == Path::new("-") {
        return stdout(&text);
    }
    write_atomic(&a.out, text.as_bytes())?;
    eprintln!(
        "wrote {} ({}, {} samples at {rate} Hz, time scale {k:.4}, {:.2} s)",
        a.out.display(),
        a.format.name(),
        out.time_s.len(),
        out.time_s.last().copied().unwrap_or(0.0)
    );
    Ok(())
}
