//! The files `playback` adds to a results folder: `playback.json` ([`PlaybackFile`]: the §9
//! report, the §6 metrics of the commanded and simulated angles, the frames' §10 report, the
//! samples' §14 report and the verdict) and `playback.csv` ([`PlaybackCsv`]: every sample's
//! times, commanded and simulated angles and motor torques).

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{at_line, read_json_file, read_text, ResultFile};
use crate::error::{Error, Result};
use crate::export::RetimeReport;
use crate::feasibility::Feasibility;
use crate::fitness::Evaluation;
use crate::io::{write_json, Csv};
use crate::playback::PlaybackReport;

/// The §6 metrics of a results folder's best genome, once on the commanded angles and once on
/// the simulated ones taken back to the performer's frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlaybackMetrics {
    pub commanded: Evaluation,
    pub simulated: Evaluation,
}

/// `playback.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlaybackFile {
    /// The simulation's §9 report (its fields at the top level).
    #[serde(flatten)]
    pub report: PlaybackReport,
    /// `null` when the folder's problem could not be rebuilt (its motion moved, say).
    pub metrics: Option<PlaybackMetrics>,
    /// §10 of the frames at the recorded k.
    pub feasibility: Feasibility,
    /// §14 of the samples played.
    pub retime: RetimeReport,
    /// The §9 verdict on those samples, e.g. `executable on ur5: yes`.
    pub verdict: String,
}

impl PlaybackFile {
    /// What `playback` prints about it: the run, per-joint tracking and torque, the limit
    /// violations of the simulated arm, the §6 metrics and self-collisions.
    pub fn text(&self, robot: &crate::robot::Robot) -> String {
        use std::fmt::Write as _;
        let mut t = String::new();
        let r = &self.report;
        let _ = writeln!(
            t,
            "playback: {} samples at {} Hz (retime {}), {} substeps, real-time factor {:.1}",
            r.frames, r.fps, self.retime.mode, r.substeps, r.real_time_factor
        );
        let _ = writeln!(
            t,
            "{:>16} {:>11} {:>11} {:>9} {:>9} {:>10}",
            "joint", "rms err", "max err", "peak τ", "effort", "saturated"
        );
        for (m, j) in robot.joints.iter().enumerate() {
            let _ = writeln!(
                t,
                "{:>16} {:>11.5} {:>11.5} {:>9.2} {:>9.2} {:>10}",
                j.name,
                r.tracking.rms_rad[m],
                r.tracking.max_rad[m],
                r.torque.peak_nm[m],
                j.effort,
                r.torque.saturated_frames[m]
            );
        }
        let _ = writeln!(
            t,
            "torque: at an effort limit in {} of {} samples (the motor cut in {}, the command \
         touching it in {} joint-samples)",
            r.torque.frames_saturated,
            r.frames,
            r.torque.frames_limited,
            r.torque.saturated_frames.iter().sum::<usize>()
        );
        let v = &r.violations;
        let _ = writeln!(
            t,
            "simulated arm, limit violations (joint-samples): velocity {}, acceleration {}",
            v.velocity_simulated.total(),
            v.acceleration_simulated.total()
        );
        if let Some(m) = &self.metrics {
            let (c, s) = (&m.commanded.metrics, &m.simulated.metrics);
            let _ = writeln!(
                t,
                "rmse_pos {:.1} mm commanded, {:.1} mm simulated; mse_qom {:.4} / {:.4} rad²",
                c.rmse_pos_mm, s.rmse_pos_mm, c.mse_qom_rad2, s.mse_qom_rad2
            );
        }
        let _ = writeln!(t, "self-collision samples: {}", r.self_collision.frames);
        t
    }
}

impl ResultFile for PlaybackFile {
    const FILE: &'static str = "playback.json";
    fn read(dir: &Path) -> Result<Self> {
        read_json_file(&Self::path(dir))
    }
    fn write(&self, dir: &Path) -> Result<()> {
        write_json(&Self::path(dir), self)
    }
}

/// `playback.csv`: `frame,time,performer_time`, then `joint{m}_cmd`, `joint{m}_sim` and
/// `joint{m}_torque` for m = 1 … M. Sample-major arrays, M values per sample.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaybackCsv {
    pub dof: usize,
    /// Robot time of each sample, s.
    pub time_s: Vec<f64>,
    /// Performer time of each sample (§14), s; absent in files written before retiming.
    pub performer_s: Option<Vec<f64>>,
    /// Commanded angles (the retimed samples), rad.
    pub commanded: Vec<f64>,
    /// Simulated angles, rad.
    pub simulated: Vec<f64>,
    /// Motor torques at each sample instant, N·m.
    pub torque: Vec<f64>,
}

const KINDS: [&str; 3] = ["cmd", "sim", "torque"];

impl PlaybackCsv {
    /// Samples in the file.
    pub fn len(&self) -> usize {
        self.time_s.len()
    }

    /// Whether it has no sample.
    pub fn is_empty(&self) -> bool {
        self.time_s.is_empty()
    }

    fn header(dof: usize) -> Vec<String> {
        let mut h: Vec<String> = ["frame", "time", "performer_time"].map(String::from).into();
        for kind in KINDS {
            h.extend((1..=dof).map(|m| format!("joint{m}_{kind}")));
        }
        h
    }
}

impl ResultFile for PlaybackCsv {
    const FILE: &'static str = "playback.csv";

    fn write(&self, dir: &Path) -> Result<()> {
        let dof = self.dof;
        let mut csv = Csv::new(Self::header(dof));
        for t in 0..self.len() {
            let perf = self.performer_s.as_ref().map_or(f64::NAN, |p| p[t]);
            let row = |v: &[f64]| v[t * dof..(t + 1) * dof].to_vec();
            csv.row(|r| {
                r.cell(t)
                    .num(self.time_s[t])
                    .num(perf)
                    .nums(&row(&self.commanded))
                    .nums(&row(&self.simulated))
                    .nums(&row(&self.torque));
            });
        }
        csv.write(&Self::path(dir))
    }

    /// Reads the columns by name; `performer_time` may be missing (older files).
    fn read(dir: &Path) -> Result<Self> {
        let path = Self::path(dir);
        let text = read_text(&path)?;
        let mut lines = text.lines().enumerate();
        let header: Vec<&str> = lines.next().map_or("", |l| l.1).split(',').collect();
        let col = |name: &str| header.iter().position(|h| *h == name);
        let dof = (1..)
            .take_while(|m| col(&format!("joint{m}_sim")).is_some())
            .count();
        if dof == 0 {
            return Err(Error::format(&path, "no column joint1_sim"));
        }
        let need = |name: String| {
            col(&name).ok_or_else(|| Error::format(&path, format!("no column {name}")))
        };
        let time = need("time".into())?;
        let perf = col("performer_time");
        let mut cols = Vec::with_capacity(3 * dof);
        for kind in KINDS {
            for m in 1..=dof {
                cols.push(need(format!("joint{m}_{kind}"))?);
            }
        }
        let mut out = PlaybackCsv {
            dof,
            time_s: vec![],
            performer_s: perf.map(|_| vec![]),
            commanded: vec![],
            simulated: vec![],
            torque: vec![],
        };
        for (ln, line) in lines.filter(|(_, l)| !l.trim().is_empty()) {
            let v: Vec<&str> = line.split(',').collect();
            let value = |c: usize| -> Result<f64> {
                v.get(c)
                    .and_then(|s| s.parse().ok())
                    .ok_or_else(|| at_line(&path, ln + 1, format!("bad value in column {}", c + 1)))
            };
            out.time_s.push(value(time)?);
            if let (Some(c), Some(p)) = (perf, out.performer_s.as_mut()) {
                p.push(value(c)?);
            }
            for (k, &c) in cols.iter().enumerate() {
                let x = value(c)?;
                match k / dof {
                    0 => out.commanded.push(x),
                    1 => out.simulated.push(x),
                    _ => out.torque.push(x),
                }
            }
        }
        Ok(out)
    }
}
