//! Writing a motion's markers out: CSV (m) and TRC (OpenSim, mm), as `export` does.

use std::path::Path;

use super::Motion;
use crate::io::{num, Csv};

impl Motion {
    /// The markers as CSV, m: `frame,time,<label>_x,<label>_y,<label>_z,…` (the file's frame
    /// numbers; a gap is an empty cell).
    pub fn to_csv(&self) -> String {
        let m = self;
        let header = ["frame".to_string(), "time".to_string()].into_iter().chain(
            m.labels
                .iter()
                .flat_map(|l| ["x", "y", "z"].map(|c| format!("{l}_{c}"))),
        );
        let mut csv = Csv::new(header);
        for t in 0..m.frames {
            csv.row(|r| {
                r.cell(m.first_frame + t as i64).num(t as f64 / m.fps);
                for k in 0..m.markers() {
                    for c in m.trajectory(k)[t] {
                        r.num_or_empty(c);
                    }
                }
            });
        }
        csv.into_string()
    }

    /// The markers as a TRC file (OpenSim's tab-separated format, mm) named `out`.
    pub fn to_trc(&self, out: &Path) -> String {
        let m = self;
        let name = out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let mut s = format!("PathFileType\t4\t(X/Y/Z)\t{name}\n");
        s.push_str("DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n");
        s.push_str(&format!(
            "{}\t{}\t{}\t{}\tmm\t{}\t{}\t{}\n",
            m.fps,
            m.fps,
            m.frames,
            m.markers(),
            m.fps,
            m.first_frame,
            m.frames
        ));
        s.push_str("Frame#\tTime");
        for l in &m.labels {
            s.push_str(&format!("\t{l}\t\t"));
        }
        s.push_str("\n\t");
        for k in 1..=m.markers() {
            s.push_str(&format!("\tX{k}\tY{k}\tZ{k}"));
        }
        s.push_str("\n\n");
        for t in 0..m.frames {
            // The file's own frame numbers, as the CSV export writes them.
            s.push_str(&format!(
                "{}\t{}",
                m.first_frame + t as i64,
                num(t as f64 / m.fps)
            ));
            for k in 0..m.markers() {
                for c in m.trajectory(k)[t] {
                    s.push('\t');
                    if c.is_finite() {
                        s.push_str(&format!("{:.5}", c * 1000.0));
                    }
                }
            }
            s.push('\n');
        }
        s
    }
}
