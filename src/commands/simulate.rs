//! `playback`: a results folder's trajectory through the rapier3d simulation.

use super::*;

use mocap_retarget::export::Ending;

/// §6 metrics of the commanded and the simulated angles of a results folder's best W.
pub(crate) fn playback_metrics(
    c: &RunConfig,
    motion: Option<&Path>,
    dir: &Path,
    commanded: &[f64],
    simulated: &[f64],
) -> Result<Value> {
    let (prepared, problem) = c.problem(motion)?;
    let frames = commanded.len() / problem.dof().max(1);
    if problem.frames() != frames {
        bail!(
            "the trajectory has {frames} frames, but the motion {} has {}",
            prepared.motion.source.display(),
            problem.frames()
        );
    }
    let best = read_weights(
        &dir.join("best.json"),
        problem.genome_shape().0,
        problem.genome_shape().1,
    )?;
    let commanded = problem.evaluate_angles(&best, commanded);
    let simulated = problem.evaluate_angles(&best, simulated);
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

/// Values sampled at robot times (sample-major, `dof` each, performer time `performer_s` per
/// sample, nondecreasing) taken back to the performer's frames t/fps, t = 0 … frames−1, by
/// linear interpolation between the samples on either side of each frame's performer time.
pub(crate) fn at_performer_frames(
    performer_s: &[f64],
    values: &[f64],
    dof: usize,
    fps: f64,
    frames: usize,
) -> Vec<f64> {
    let mut out = Vec::with_capacity(frames * dof);
    let n = performer_s.len();
    let mut k = 0;
    for t in 0..frames {
        let s = t as f64 / fps;
        while k + 1 < n && performer_s[k + 1] < s {
            k += 1;
        }
        let k1 = (k + 1).min(n - 1);
        let (s0, s1) = (performer_s[k], performer_s[k1]);
        let w = if s1 > s0 {
            ((s - s0) / (s1 - s0)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        for j in 0..dof {
            let (a, b) = (values[k * dof + j], values[k1 * dof + j]);
            out.push(a + (b - a) * w);
        }
    }
    out
}

pub(crate) fn playback(args: &PlaybackArgs) -> Result<String> {
    let TrajectoryInput {
        dir,
        traj: file,
        config,
        robot,
        ..
    } = trajectory_input(&args.input, args.robot.as_deref())?;
    let recorded = config
        .as_ref()
        .map_or_else(feasibility::FeasibilityParams::default, |c| c.feasibility);
    let motion_fps = file.fps();
    let dof = file.dof;
    // §14: the targets are the retimed samples at the motion's rate, what a controller runs.
    let opts = retime_options(
        &args.retime,
        args.retime.mode()?,
        motion_fps,
        recorded.floor,
        Ending::Hold,
    );
    let retimed = mocap_retarget::export::retime(&robot, &file.angles, motion_fps, &opts)?;
    let samples = &retimed.samples;
    let traj = playback::Trajectory {
        fps: motion_fps,
        dof,
        angles: samples.positions.clone(),
    };
    let opts = playback::PlaybackOptions {
        substeps: args.substeps,
        gravity_comp: !args.no_gravity_comp,
        ..Default::default()
    };
    let result = playback::simulate(&robot, &traj, &opts)?;
    // The §6 metrics from the simulated angles at the performer's frames, when the problem
    // can be rebuilt; the simulation itself only needs the trajectory, so a missing motion is
    // a warning.
    let frames = file.angles.len() / dof;
    let simulated_at_frames = at_performer_frames(
        &samples.performer_s,
        &result.simulated,
        dof,
        motion_fps,
        frames,
    );
    let metrics = match &config {
        Some(c) => match playback_metrics(
            c,
            args.motion.as_deref(),
            &dir,
            &file.angles,
            &simulated_at_frames,
        ) {
            Ok(m) => Some(m),
            Err(e) => {
                eprintln!("warning: no §6 metrics in playback.json: {e:#}");
                None
            }
        },
        None => None,
    };
    let out_dir = args.out.clone().unwrap_or(dir);
    let mut csv = String::from("frame,time,performer_time");
    for kind in ["cmd", "sim", "torque"] {
        for m in 1..=dof {
            csv.push_str(&format!(",joint{m}_{kind}"));
        }
    }
    csv.push('\n');
    for t in 0..traj.frames() {
        csv.push_str(&format!(
            "{t},{},{}",
            num(samples.time_s[t]),
            num(samples.performer_s[t])
        ));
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
    // The §9 verdict: the §14 checks on the samples played, plus the simulation's torque
    // saturation. The frames' §10 report (at the recorded k) stays in playback.json.
    let feas = feasibility::feasibility(
        &robot,
        &file.angles,
        motion_fps,
        &feasibility::FeasibilityParams {
            constraints: Default::default(),
            ..recorded
        },
    );
    let saturated = result.report.torque.frames_saturated;
    let extra: Vec<(&str, usize)> = if saturated > 0 {
        vec![("torque saturation", saturated)]
    } else {
        vec![]
    };
    let verdict = retimed.report.verdict(&robot.name, &extra);
    let mut doc = serde_json::to_value(&result.report)?;
    doc["metrics"] = metrics.clone().unwrap_or(Value::Null);
    doc["feasibility"] = serde_json::to_value(&feas)?;
    doc["retime"] = serde_json::to_value(&retimed.report)?;
    doc["verdict"] = json!(verdict);
    write_json(&out_dir.join("playback.json"), &doc)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(verdict);
    }
    if args.silent {
        return Ok(verdict);
    }
    let r = &result.report;
    println!(
        "playback: {} samples at {} Hz (retime {}), {} substeps, real-time factor {:.1}",
        r.frames, r.fps, retimed.report.mode, r.substeps, r.real_time_factor
    );
    println!(
        "{:>16} {:>11} {:>11} {:>9} {:>9} {:>10}",
        "joint", "rms err", "max err", "peak τ", "effort", "saturated"
    );
    for (m, j) in robot.joints.iter().enumerate() {
        println!(
            "{:>16} {:>11.5} {:>11.5} {:>9.2} {:>9.2} {:>10}",
            j.name,
            r.tracking.rms_rad[m],
            r.tracking.max_rad[m],
            r.torque.peak_nm[m],
            j.effort,
            r.torque.saturated_frames[m]
        );
    }
    println!(
        "torque: at an effort limit in {} of {} samples (the motor cut in {}, the command \
         touching it in {} joint-samples)",
        saturated,
        r.frames,
        r.torque.frames_limited,
        r.torque.saturated_frames.iter().sum::<usize>()
    );
    let v = &r.violations;
    let frames_of = |c: &playback::LimitViolations| c.frames.iter().sum::<usize>();
    println!(
        "simulated arm, limit violations (joint-samples): velocity {}, acceleration {}",
        frames_of(&v.velocity_simulated),
        frames_of(&v.acceleration_simulated)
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
    println!("self-collision samples: {}", r.self_collision.frames);
    let shown = args.published_as.as_ref().unwrap_or(&out_dir);
    println!("wrote {}/playback.csv and playback.json", shown.display());
    println!("{}", feasibility_line(&feas, &robot));
    println!("{}", retime_lines(&retimed.report, &verdict));
    Ok(verdict)
}

/// A playback.csv's simulated angles (`joint{m}_sim` columns, `[k * M + m]`) and, when it has
/// the column, the performer time of each sample (`performer_time`, §14).
pub(crate) fn read_simulated(path: &Path, dof: usize) -> Result<(Option<Vec<f64>>, Vec<f64>)> {
    let text = mocap_retarget::io::read_capped(path, mocap_retarget::io::MAX_TEXT_BYTES)?;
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
    let perf_col = header.iter().position(|h| *h == "performer_time");
    let mut out = Vec::new();
    let mut perf = Vec::new();
    for (ln, line) in lines.enumerate() {
        let v: Vec<&str> = line.split(',').collect();
        let value = |c: usize| -> Result<f64> {
            v.get(c).and_then(|s| s.parse().ok()).with_context(|| {
                format!(
                    "{}:{}: bad value in column {}",
                    path.display(),
                    ln + 2,
                    c + 1
                )
            })
        };
        for &c in &cols {
            out.push(value(c)?);
        }
        if let Some(c) = perf_col {
            perf.push(value(c)?);
        }
    }
    Ok((perf_col.map(|_| perf), out))
}
