//! `retarget` (a W found earlier applied to another take) and `export-trajectory` (a joint
//! trajectory resampled for a controller), §11.

use super::*;

use mocap_retarget::export::{self, Retime};
use mocap_retarget::feasibility::Constraints;
use mocap_retarget::results::TrajectoryInput;
use mocap_retarget::retarget::{Overrides, RetargetJob};

pub(crate) fn retarget(a: &RetargetArgs) -> Result<()> {
    let done = mocap_retarget::retarget::retarget(&RetargetJob {
        weights: a.weights.clone(),
        motion: a.motion.file.clone(),
        load: a.motion.load_options()?,
        overrides: Overrides {
            markers: a.markers.clone(),
            robot: a.robot.clone(),
            time_scale: a.time_scale,
            constraints: a
                .constraints
                .as_deref()
                .map(Constraints::parse)
                .transpose()?,
            floor: if a.no_floor {
                Some(None)
            } else {
                a.floor.map(Some)
            },
        },
        retime: a.retime.mode()?,
        margin: a.retime.margin,
        out: a.out.clone(),
        existing: existing(a.force),
        report: !a.no_report,
    })?;
    warn_reader(&done.motion);
    if a.robot.is_some() {
        warn_robot(&done.robot);
    }
    let doc = &done.summary;
    if a.json {
        return stdout(&format!("{}\n", serde_json::to_string_pretty(doc)?));
    }
    print!(
        "retarget {} with W from {} ({}, {}, {} frames)\n{}",
        done.motion.name(),
        done.best_path.display(),
        doc.marker_set,
        doc.robot,
        doc.frames,
        doc.text(&done.robot, &done.dir)
    );
    Ok(())
}

pub(crate) fn export_trajectory(a: &ExportTrajectoryArgs) -> Result<()> {
    if a.out != Path::new("-") && a.out.exists() && !a.force {
        bail!(
            "{} exists; pass --force to replace it (nothing was written)",
            a.out.display()
        );
    }
    let input = TrajectoryInput::resolve(&a.input, a.robot.as_deref())?;
    if a.robot.is_some() {
        warn_robot(&input.robot);
    }
    let mode = match &a.time_scale {
        Some(t) => Retime::from_time_scale(t)?,
        None => a.retime.mode()?,
    };
    let done = input.export(&export::ExportJob {
        format: a.format,
        retime: mode,
        rate: a.rate,
        margin: a.retime.margin,
        lead_in: a.lead_in,
        servo: export::Servo {
            lookahead_s: a.lookahead,
            gain: a.gain,
        },
        force: a.force,
    })?;
    for w in &done.warnings {
        eprintln!("warning: {w}");
    }
    let r = &done.retimed;
    if a.out == Path::new("-") {
        stdout(&done.text)?;
    } else {
        write_atomic(&a.out, done.text.as_bytes())?;
        eprintln!(
            "wrote {} ({}, {} samples at {} Hz, {:.2} s)",
            a.out.display(),
            a.format.name(),
            r.samples.len(),
            r.report.rate_hz,
            r.report.robot_s
        );
    }
    eprintln!("{}", r.report.lines(&done.verdict));
    Ok(())
}
