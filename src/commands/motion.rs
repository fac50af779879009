//! `inspect`, `export`, `features`, `synth`: looking at and converting motion files.

use super::*;

pub(crate) fn inspect(m: &MotionArgs, as_json: bool) -> Result<()> {
    let motion = mocap::load(&m.file, &m.load_options()?)?;
    let missing: serde_json::Map<String, Value> = motion
        .labels
        .iter()
        .enumerate()
        .map(|(k, l)| (l.clone(), json!(motion.missing(k))))
        .collect();
    let analog = motion.analog.clone().unwrap_or_default();
    let doc = json!({
        "file": m.file.display().to_string(),
        "format": motion.format.name(),
        "fps": motion.fps,
        "frames": motion.frames,
        "duration_s": motion.duration(),
        "first_frame": motion.first_frame,
        "units": motion.file_units,
        "up": motion.file_up,
        "markers": motion.markers(),
        "labels": motion.labels,
        "missing": missing,
        "analog": {
            "channels": analog.channels,
            "rate": analog.rate,
            "samples_per_frame": analog.samples_per_frame,
            "labels": analog.labels,
        },
        "warnings": motion.warnings,
    });
    if as_json {
        return stdout(&(serde_json::to_string_pretty(&doc)? + "\n"));
    }
    let mut t = String::new();
    writeln!(t, "file:        {}", m.file.display())?;
    writeln!(t, "format:      {}", motion.format.name())?;
    writeln!(t, "rate:        {} Hz", motion.fps)?;
    writeln!(
        t,
        "frames:      {} ({:.2} s), first frame {}",
        motion.frames,
        motion.duration(),
        motion.first_frame
    )?;
    writeln!(t, "units:       {} (converted to m)", motion.file_units)?;
    writeln!(
        t,
        "up axis:     {:?} in the file (data are z-up)",
        motion.file_up
    )?;
    writeln!(
        t,
        "analog:      {} channels at {} Hz ({} samples/frame)",
        analog.channels, analog.rate, analog.samples_per_frame
    )?;
    for w in &motion.warnings {
        writeln!(t, "warning:     {w}")?;
    }
    writeln!(t, "markers:     {}", motion.markers())?;
    for (k, l) in motion.labels.iter().enumerate() {
        writeln!(t, "  {l:<24} missing {:>6}", motion.missing(k))?;
    }
    stdout(&t)
}

/// `export MOTION OUT`: CSV (metres) or TRC (mm); `OUT` = `-` writes to standard output.
pub(crate) fn export(m: &MotionArgs, out: &Path, fill: bool, format: Option<&str>) -> Result<()> {
    let motion = if fill {
        load_prepared(m)?.motion
    } else {
        let motion = mocap::load(&m.file, &m.load_options()?)?;
        warn_reader(&motion);
        motion
    };
    let to_stdout = out == Path::new("-");
    let ext = match format {
        Some(f) => f.to_string(),
        None if to_stdout => "csv".to_string(),
        None => out
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default(),
    };
    let text = match ext.as_str() {
        "csv" => export_csv(&motion),
        "trc" => export_trc(
            &motion,
            &if to_stdout {
                m.file.with_extension("trc")
            } else {
                out.to_path_buf()
            },
        ),
        _ => bail!(
            "{}: output must end in .csv or .trc (or give --format)",
            out.display()
        ),
    };
    if to_stdout {
        return stdout(&text);
    }
    write_atomic(out, text.as_bytes())?;
    eprintln!(
        "wrote {} ({} frames, {} markers)",
        out.display(),
        motion.frames,
        motion.markers()
    );
    Ok(())
}

pub(crate) fn export_csv(m: &Motion) -> String {
    let mut s = String::from("frame,time");
    for l in &m.labels {
        s.push_str(&format!(",{l}_x,{l}_y,{l}_z"));
    }
    s.push('\n');
    for t in 0..m.frames {
        s.push_str(&format!(
            "{},{}",
            m.first_frame + t as i64,
            num(t as f64 / m.fps)
        ));
        for k in 0..m.markers() {
            let p = m.trajectory(k)[t];
            for c in p {
                s.push(',');
                if c.is_finite() {
                    s.push_str(&num(c));
                }
            }
        }
        s.push('\n');
    }
    s
}

pub(crate) fn export_trc(m: &Motion, out: &Path) -> String {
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

pub(crate) fn features_cmd(
    m: &MotionArgs,
    f: &FeatureArgs,
    robot: &str,
    format: OutFormat,
    out: Option<&Path>,
) -> Result<()> {
    let robot = Robot::load(robot)?;
    warn_robot(&robot);
    let (_, feat) = features_of(m, f, &robot)?;
    let n = feat.markers();
    let cols = feat.angle_columns();
    let text = match format {
        OutFormat::Json => {
            let doc = json!({
                "fps": feat.fps,
                "frames": feat.frames,
                "scale": feat.scale,
                "names": feat.names,
                "pairs": feat.pairs.iter().map(|&(m, j)| [m, j]).collect::<Vec<_>>(),
                "q": feat.q.chunks(n).collect::<Vec<_>>(),
                "qd": feat.qd.chunks(n).collect::<Vec<_>>(),
                "theta": feat.theta.chunks(cols).collect::<Vec<_>>(),
            });
            serde_json::to_string(&doc)? + "\n"
        }
        OutFormat::Csv => {
            let mut s = String::from("frame,time");
            for name in &feat.names {
                for kind in ["q", "qd"] {
                    for c in ["x", "y", "z"] {
                        s.push_str(&format!(",{name}_{kind}_{c}"));
                    }
                }
            }
            for c in 0..cols {
                let name = &feat.names[c * n / cols];
                let axis = if cols == n {
                    "z"
                } else {
                    ["x", "y", "z"][c % 3]
                };
                s.push_str(&format!(",{name}_theta_{axis}"));
            }
            s.push('\n');
            for t in 0..feat.frames {
                s.push_str(&format!("{t},{}", num(t as f64 / feat.fps)));
                for j in 0..n {
                    for v in feat.q[t * n + j].iter().chain(&feat.qd[t * n + j]) {
                        s.push_str(&format!(",{}", num(*v)));
                    }
                }
                for v in &feat.theta[t * cols..(t + 1) * cols] {
                    s.push_str(&format!(",{}", num(*v)));
                }
                s.push('\n');
            }
            s
        }
    };
    match out {
        Some(p) if p != Path::new("-") => write_atomic(p, text.as_bytes())?,
        Some(_) => stdout(&text)?,
        None if std::io::IsTerminal::is_terminal(&std::io::stdout()) => bail!(
            "features: {} frames × {n} markers are {:.1} MB of {}; pass --out FILE, or --out - \
             to print them here anyway",
            feat.frames,
            text.len() as f64 / 1e6,
            match format {
                OutFormat::Json => "JSON",
                OutFormat::Csv => "CSV",
            }
        ),
        None => stdout(&text)?,
    }
    Ok(())
}

/// Largest `synth --frames`.
pub(crate) const MAX_SYNTH_FRAMES: usize = 10_000_000;
/// Largest `synth --markers`.
pub(crate) const MAX_SYNTH_MARKERS: usize = 10_000;

pub(crate) fn synth(frames: usize, markers: usize, fps: f64, seed: u64, out: &Path) -> Result<()> {
    let ext = out
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    if ext.as_deref() != Some("c3d") {
        bail!(
            "{}: synth writes C3D; name the output `….c3d` (convert with `export` afterwards)",
            out.display()
        );
    }
    check_range("frames", frames, 8, MAX_SYNTH_FRAMES)?;
    check_range("markers", markers, 1, MAX_SYNTH_MARKERS)?;
    // Positions (3 f64) and the C3D image (4 f32) of every sample.
    check_memory(
        &format!("synth --frames {frames} --markers {markers}"),
        frames as u128 * markers as u128 * (24 + 16),
    )?;
    if !(1.0..=100_000.0).contains(&fps) {
        bail!("--fps {fps} must be between 1 and 100000 Hz");
    }
    let motion = mocap::synth::synthesize(frames, markers, fps, seed);
    write_atomic(out, &c3d::write_c3d(&motion))?;
    eprintln!(
        "wrote {} ({frames} frames, {markers} markers, {fps} Hz)",
        out.display()
    );
    Ok(())
}

/// `markers show SET [--toml]`: a marker set as a table, or as a TOML file to edit.
pub(crate) fn markers_show(spec: &str, as_toml: bool) -> Result<()> {
    if spec == "raw" {
        bail!("`raw` is built from each motion's own labels (every label its own marker); see SPEC §2 — nothing to show without a motion");
    }
    let set = MarkerSet::load(spec)?;
    if as_toml {
        let text = toml::to_string(&set)?;
        return stdout(&format!(
            "# Marker set `{}` (SPEC §2). Save as a file, edit, and pass it as --markers FILE.\n\
             # sources: label slots, alternatives separated by `|`; a list of such lists gives source forms\n\
             # tried in order (C3D labels, BVH joints, Acclaim bones, SPEC §2.1); joint: paired robot joint (1-based).\n{text}",
            set.name
        ));
    }
    let mut t = String::new();
    writeln!(
        t,
        "marker set {} (root {}), {} members",
        set.name,
        set.root,
        set.markers.len()
    )?;
    for m in set.markers.iter().chain(&set.helpers) {
        let helper = if set.helpers.contains(m) {
            " (helper)"
        } else {
            ""
        };
        let joint = m.joint.map_or(String::new(), |j| format!("  joint {j}"));
        writeln!(
            t,
            "  {:<12} = {:<40} parent {}{joint}{helper}",
            m.name,
            m.sources[0].join(", "),
            m.parent
        )?;
        // Further source forms (§2.1: the skeleton names), one per line.
        for alt in &m.sources[1..] {
            writeln!(t, "  {:<12}   or {}", "", alt.join(", "))?;
        }
    }
    stdout(&t)
}
