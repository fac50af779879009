//! `playback`: a results folder's trajectory through the rapier3d simulation.

use super::*;

/// §6 metrics of the commanded and the simulated angles of a results folder's best W.
pub(crate) fn playback_metrics(
    c: &RunConfig,
    motion: Option<&Path>,
    dir: &Path,
    traj: &playback::Trajectory,
    result: &playback::Playback,
) -> Result<Value> {
    let (prepared, problem) = c.problem(motion)?;
    if problem.frames() != traj.frames() {
        bail!(
            "the trajectory has {} frames, but the motion {} has {}",
            traj.frames(),
            prepared.motion.source.display(),
            problem.frames()
        );
    }
    let best = read_weights(&dir.join("best.json"), problem.dof(), problem.columns())?;
    let commanded = problem.evaluate_angles(&best, &traj.angles);
    let simulated = problem.evaluate_angles(&best, &result.simulated);
    Ok(json!({ "commanded": commanded, "simulated": simulated }))
}

/// What a command reading a trajectory works on: the folder, the trajectory.csv (read, with
/// as many joints as the robot), the folder's config.toml (if any) and the robot (`--robot`,
/// else the recorded one, else ur5).
pub(crate) struct TrajectoryInput {
    pub dir: PathBuf,
    pub path: PathBuf,
    pub traj: TrajectoryFile,
    pub config: Option<RunConfig>,
    pub robot: Robot,
}

/// Resolves a results folder or a trajectory.csv as `playback` and `export-trajectory` take it.
pub(crate) fn trajectory_input(input: &Path, robot: Option<&str>) -> Result<TrajectoryInput> {
    let (dir, path) = if input.is_dir() {
        (input.to_path_buf(), input.join(TrajectoryFile::FILE))
    } else {
        let parent = input
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        (parent, input.to_path_buf())
    };
    let config = RunConfig::read(&dir)?;
    let robot = match (robot, &config) {
        (Some(spec), _) => {
            let robot = Robot::load(spec)?;
            warn_robot(&robot);
            robot
        }
        (None, Some(c)) => c.robot_definition.clone(),
        (None, None) => Robot::preset("ur5").expect("built-in preset"),
    };
    let traj = TrajectoryFile::read(&path)?;
    if traj.dof != robot.dof() {
        bail!(
            "{}: {} joint columns, but robot `{}` has {} joints",
            path.display(),
            traj.dof,
            robot.name,
            robot.dof()
        );
    }
    Ok(TrajectoryInput {
        dir,
        path,
        traj,
        config,
        robot,
    })
}

pub(crate) fn playback(args: &PlaybackArgs) -> Result<()> {
    let TrajectoryInput {
        dir,
        traj: file,
        config,
        robot,
        ..
    } = trajectory_input(&args.input, args.robot.as_deref())?;
    // The recorded §10 settings: the arm plays frame t at t·k/fps (k = --time-scale).
    let recorded = config
        .as_ref()
        .map_or_else(feasibility::FeasibilityParams::default, |c| c.feasibility);
    let k = recorded.time_scale;
    let motion_fps = file.fps();
    let traj = playback::Trajectory {
        fps: motion_fps / k,
        dof: file.dof,
        angles: file.angles,
    };
    let opts = playback::PlaybackOptions {
        substeps: args.substeps,
        gravity_comp: !args.no_gravity_comp,
        ..Default::default()
    };
    let result = playback::simulate(&robot, &traj, &opts)?;
    // The §6 metrics from the simulated angles, when the problem can be rebuilt; the
    // simulation itself only needs the trajectory, so a missing motion is a warning.
    let metrics = match &config {
        Some(c) => match playback_metrics(c, args.motion.as_deref(), &dir, &traj, &result) {
            Ok(m) => Some(m),
            Err(e) => {
                eprintln!("warning: no §6 metrics in playback.json: {e:#}");
                None
            }
        },
        None => None,
    };
    let out_dir = args.out.clone().unwrap_or(dir);
    let dof = robot.dof();
    let mut csv = String::from("frame,time");
    for kind in ["cmd", "sim", "torque"] {
        for m in 1..=dof {
            csv.push_str(&format!(",joint{m}_{kind}"));
        }
    }
    csv.push('\n');
    for t in 0..traj.frames() {
        csv.push_str(&format!("{t},{}", num(t as f64 / traj.fps)));
        for v in traj.angles[t * dof..(t + 1) * dof]
            .iter()
            .chain(&result.simulated[t * dof..(t + 1) * dof])
            .chain(&result.torque[t * dof..(t + 1) * dof])
        {
            csv.push_str(&format!(",{}", num(*v)));
        }
        csv.push('\n');
    }
    write_atomic(&out_dir.join("playback.csv"), csv.as_bytes())?;
    // The §9 verdict: the commanded trajectory's §10 report as played at time scale k (every
    // kind counts, the recorded floor), plus the simulation's sustained torque saturation.
    let feas = feasibility::feasibility(
        &robot,
        &traj.angles,
        motion_fps,
        &feasibility::FeasibilityParams {
            constraints: Default::default(),
            ..recorded
        },
    );
    let mut failing = feas.failing();
    let saturated = result.report.torque.frames_limited;
    if saturated > 0 {
        let at = failing
            .iter()
            .position(|(what, _)| matches!(*what, "floor" | "self-collision"))
            .unwrap_or(failing.len());
        failing.insert(at, ("torque saturation", saturated));
    }
    let verdict = feasibility::verdict(&robot.name, &failing, traj.frames());
    let mut doc = serde_json::to_value(&result.report)?;
    doc["metrics"] = metrics.clone().unwrap_or(Value::Null);
    doc["feasibility"] = serde_json::to_value(&feas)?;
    doc["verdict"] = json!(verdict);
    write_json(&out_dir.join("playback.json"), &doc)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    if args.silent {
        return Ok(());
    }
    let r = &result.report;
    println!(
        "playback: {} frames at {} Hz{}, {} substeps, real-time factor {:.1}",
        r.frames,
        r.fps,
        if k > 1.0 {
            format!(" (the motion slowed by its time scale {k})")
        } else {
            String::new()
        },
        r.substeps,
        r.real_time_factor
    );
    println!("{:>6} {:>12} {:>12}", "joint", "rms err rad", "max err rad");
    for m in 0..dof {
        println!(
            "{:>6} {:>12.5} {:>12.5}",
            m + 1,
            r.tracking.rms_rad[m],
            r.tracking.max_rad[m]
        );
    }
    let v = &r.violations;
    let frames = |c: &playback::LimitViolations| c.frames.iter().sum::<usize>();
    println!(
        "limit violations (joint-frames): velocity {} commanded / {} simulated, acceleration {} / {}",
        frames(&v.velocity_commanded),
        frames(&v.velocity_simulated),
        frames(&v.acceleration_commanded),
        frames(&v.acceleration_simulated)
    );
    if let Some(m) = &metrics {
        let g = |k: &str, f: &str| m[k]["metrics"][f].as_f64().unwrap_or(f64::NAN);
        println!(
            "rmse_pos {:.1} mm commanded, {:.1} mm simulated; mse_qom {:.4} / {:.4} rad²",
            g("commanded", "rmse_pos_mm"),
            g("simulated", "rmse_pos_mm"),
            g("commanded", "mse_qom_rad2"),
            g("simulated", "mse_qom_rad2")
        );
    }
    println!("self-collision frames: {}", r.self_collision.frames);
    let shown = args.published_as.as_ref().unwrap_or(&out_dir);
    println!("wrote {}/playback.csv and playback.json", shown.display());
    println!("{}", feasibility_line(&feas));
    println!("{verdict}");
    Ok(())
}

/// The simulated angles of a playback.csv (`joint{m}_sim` columns), `[t * M + m]`.
pub(crate) fn read_simulated(path: &Path, dof: usize) -> Result<Vec<f64>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let cols: Vec<usize> = (1..=dof)
        .map(|m| {
            header
                .iter()
                .position(|h| *h == format!("joint{m}_sim"))
                .with_context(|| format!("{}: no column joint{m}_sim", path.display()))
        })
        .collect::<Result<_>>()?;
    let mut out = Vec::new();
    for (ln, line) in lines.enumerate() {
        let v: Vec<&str> = line.split(',').collect();
        for &c in &cols {
            let x: f64 = v.get(c).and_then(|s| s.parse().ok()).with_context(|| {
                format!(
                    "{}:{}: bad value in column {}",
                    path.display(),
                    ln + 2,
                    c + 1
                )
            })?;
            out.push(x);
        }
    }
    Ok(out)
}
