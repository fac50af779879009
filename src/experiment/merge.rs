//! Merging the output folders of several shards into one, refusing jobs that disagree.

use super::*;

/// What [`merge`] combined.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MergeReport {
    /// Shard folders read.
    pub folders: usize,
    /// Jobs of the manifest.
    pub expected: usize,
    /// Finished jobs found and merged.
    pub merged: usize,
    /// Jobs of the manifest without a finished result in any folder.
    pub missing: Vec<String>,
}

/// `experiment merge DIR... --out OUT`: copies the shards' finished jobs into OUT and writes the
/// same tables an unsharded run produces. A set in which some job of the manifest has no finished
/// result (a failed or missing shard) is refused before anything is written, unless
/// `allow_partial`.
pub fn merge(dirs: &[PathBuf], out: &Path, allow_partial: bool) -> Result<MergeReport> {
    if dirs.is_empty() {
        bail!("experiment merge: give at least one shard folder");
    }
    let mut manifest: Option<(PathBuf, toml::Value, String)> = None;
    let mut expected: Vec<String> = Vec::new();
    let mut found: BTreeMap<String, PathBuf> = BTreeMap::new();
    let mut fingerprints: BTreeMap<String, (String, PathBuf)> = BTreeMap::new();
    for d in dirs {
        let entries = std::fs::read_dir(d.join("jobs"))
            .with_context(|| format!("{}: not an experiment folder", d.display()))?;
        let path = d.join("manifest.toml");
        let text = crate::io::read_capped(&path, crate::io::MAX_TEXT_BYTES).with_context(|| {
            format!(
                "{}: not an experiment folder (no manifest.toml)",
                d.display()
            )
        })?;
        let value: toml::Value =
            toml::from_str(&text).with_context(|| format!("{}", path.display()))?;
        // Shards of one experiment share its manifest exactly (same grid, same settings).
        match &manifest {
            Some((first, v, _)) if *v != value => bail!(
                "experiment merge: {} and {} are different experiments (their manifest.toml \
                 differ); merge shards of one manifest only",
                first.display(),
                path.display()
            ),
            Some(_) => {}
            None => manifest = Some((path.clone(), value, text.clone())),
        }
        let m = Manifest::parse(&text, &path)?;
        for j in m.jobs() {
            if !expected.contains(&j.id) {
                expected.push(j.id);
            }
        }
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') || !job_finished(&e.path()) {
                continue;
            }
            let fp = JobRecord::read(&e.path())?.fingerprint;
            if let Some((other, at)) = fingerprints.get(&name) {
                if *other != fp {
                    bail!(
                        "experiment merge: job {name} was computed with different settings in \
                         {} and {}",
                        at.display(),
                        e.path().display()
                    );
                }
            }
            fingerprints.insert(name.clone(), (fp, e.path()));
            found.entry(name).or_insert_with(|| e.path());
        }
    }
    let manifest_text = manifest.as_ref().map(|(_, _, t)| t.clone());
    // The output: new, empty, one of the inputs, or an earlier merge of the same experiment.
    if out.exists() {
        let own = out.join("manifest.toml");
        let same = own.is_file()
            && crate::io::read_capped(&own, crate::io::MAX_TEXT_BYTES)
                .ok()
                .and_then(|t| toml::from_str::<toml::Value>(&t).ok())
                == manifest.as_ref().map(|(_, v, _)| v.clone());
        let empty = std::fs::read_dir(out).is_ok_and(|mut d| d.next().is_none());
        if !same && !empty {
            bail!(
                "experiment merge: --out {} holds something else (another experiment's results \
                 or other files); merge into a new or empty folder",
                out.display()
            );
        }
    }
    let missing: Vec<String> = expected
        .iter()
        .filter(|id| !found.contains_key(*id))
        .cloned()
        .collect();
    if !missing.is_empty() && !allow_partial {
        let shown: Vec<&str> = missing.iter().take(5).map(String::as_str).collect();
        bail!(
            "experiment merge: {} of {} jobs have no finished result in the {} folders given ({}{}); \
             a shard failed or is missing — rerun it with --resume, or pass --allow-partial to merge \
             what there is",
            missing.len(),
            expected.len(),
            dirs.len(),
            shown.join(", "),
            if missing.len() > shown.len() { ", …" } else { "" }
        );
    }
    let _lock = Lock::acquire(out)?;
    std::fs::create_dir_all(out.join("jobs")).map_err(|e| Error::io(out.join("jobs"), e))?;
    if let Some(text) = &manifest_text {
        write_atomic(&out.join("manifest.toml"), text.as_bytes())?;
    }
    for (name, src) in &found {
        let dst = out.join("jobs").join(name);
        if src.canonicalize().ok() == dst.canonicalize().ok() {
            continue;
        }
        std::fs::create_dir_all(&dst).map_err(|e| Error::io(&dst, e))?;
        for f in std::fs::read_dir(src)
            .map_err(|e| Error::io(src, e))?
            .flatten()
        {
            if f.path().is_file() {
                std::fs::copy(f.path(), dst.join(f.file_name()))
                    .map_err(|e| Error::io(f.path(), e))?;
            }
        }
    }
    aggregate(&[out.to_path_buf()], out)?;
    Ok(MergeReport {
        folders: dirs.len(),
        expected: expected.len(),
        merged: found.len(),
        missing,
    })
}
