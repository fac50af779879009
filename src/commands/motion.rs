//! `inspect`, `export`, `features`, `synth`: looking at and converting motion files.

use super::*;

pub(crate) fn inspect(a: &InspectArgs) -> Result<()> {
    let (m, as_json) = (&a.motion, a.json);
    let motion = mocap::load(&m.file, &m.load_options()?)?;
    let doc = results::MotionReport::of(&m.file, &motion);
    if as_json {
        return stdout(&(serde_json::to_string_pretty(&doc)? + "\n"));
    }
    stdout(&doc.to_string())
}

/// `export MOTION OUT`: CSV (metres) or TRC (mm); `OUT` = `-` writes to standard output.
pub(crate) fn export(a: &ExportArgs) -> Result<()> {
    let (m, out, fill, format) = (&a.motion, a.out.as_path(), a.fill, a.format.as_deref());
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
        "csv" => motion.to_csv(),
        "trc" => motion.to_trc(&if to_stdout {
            m.file.with_extension("trc")
        } else {
            out.to_path_buf()
        }),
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

pub(crate) fn features_cmd(a: &FeaturesArgs) -> Result<()> {
    let (m, f, robot, format, out) = (&a.motion, &a.features, &a.robot, a.format, a.out.as_deref());
    let robot = Robot::load(robot)?;
    warn_robot(&robot);
    let (_, feat) = features_of(m, f, &robot)?;
    let n = feat.markers();
    let text = match format {
        OutFormat::Json => serde_json::to_string(&results::FeaturesReport::of(&feat))? + "\n",
        OutFormat::Csv => results::FeaturesReport::csv(&feat),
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

pub(crate) fn synth(a: &SynthArgs) -> Result<()> {
    let (frames, markers, fps, seed, out) = (a.frames, a.markers, a.fps, a.seed, a.out.as_path());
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
