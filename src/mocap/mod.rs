//! Motion capture in: readers (C3D, ASF/AMC, BVH), gap filling, marker sets and the
//! features the optimiser consumes (§1–§5).

pub mod asf;
pub mod bvh;
pub mod c3d;
pub mod features;
pub mod filter;
pub mod gaps;
pub mod markerset;
pub mod motion;
pub mod skeleton;
pub mod synth;
pub mod write;

use std::path::Path;

use crate::error::{Error, Result};
pub use features::{AngleMode, FeatureOptions, Features, RootMode, Scale};
pub use gaps::GapReport;
pub use markerset::MarkerSet;
pub use motion::{Format, Motion, UpAxis};

/// Options for [`load`].
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LoadOptions {
    /// Overrides the detected vertical axis (`--up`).
    pub up: Option<UpAxis>,
    /// Frame rate for AMC files, which store none.
    pub fps: Option<f64>,
    /// Skeleton file for an AMC motion (default: found beside it).
    pub asf: Option<std::path::PathBuf>,
    /// Units for BVH files (default: guessed from the skeleton's height).
    pub units: Option<String>,
}

/// The frame rates a motion may have, Hz (`--fps`, and what files state).
pub const FPS_RANGE: std::ops::RangeInclusive<f64> = 1.0..=100_000.0;

impl LoadOptions {
    /// Checks the options that are numbers: `--fps` within [`FPS_RANGE`].
    pub fn validate(&self) -> Result<()> {
        if let Some(f) = self.fps {
            if !FPS_RANGE.contains(&f) {
                return Err(Error::param(
                    "fps",
                    f,
                    format!(
                        "must lie in [{}, {}] Hz",
                        FPS_RANGE.start(),
                        FPS_RANGE.end()
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Reads a motion file of any supported format, in metres and z-up.
pub fn load(path: &Path, opts: &LoadOptions) -> Result<Motion> {
    opts.validate()?;
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "c3d" => c3d::read_c3d(path, opts.up),
        "amc" => {
            let asf = match &opts.asf {
                Some(a) => a.clone(),
                None => asf::find_asf_for(path).ok_or_else(|| {
                    Error::format(
                        path,
                        "no ASF skeleton found beside this AMC file (pass --asf FILE)",
                    )
                })?,
            };
            y_up(asf::read_asf_amc(&asf, path, opts.fps)?, opts.up)
        }
        "bvh" => y_up(bvh::read_bvh(path, opts.units.as_deref())?, opts.up),
        "asf" => Err(Error::format(
            path,
            "an ASF file is a skeleton without motion; give its AMC motion file instead (the ASF \
             beside it is found, or pass --asf FILE)",
        )),
        _ => {
            if !path.exists() {
                return Err(Error::io(
                    path,
                    std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
                ));
            }
            Err(Error::UnknownFormat {
                path: path.to_path_buf(),
            })
        }
    }
}

/// Applies the y-up → z-up rotation of §1.4 to a reader's output (unless `--up z` says the
/// file is z-up already).
fn y_up(mut motion: Motion, up: Option<UpAxis>) -> Result<Motion> {
    motion.file_up = up.unwrap_or(motion.file_up);
    if motion.file_up == UpAxis::Y {
        motion.rotate_y_up_to_z_up();
    }
    Ok(motion)
}

/// A loaded, gap-filled motion with its gap report and which markers are usable.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub motion: Motion,
    pub gaps: Vec<GapReport>,
}

impl Prepared {
    /// Loads and gap-fills a motion.
    pub fn load(path: &Path, opts: &LoadOptions) -> Result<Prepared> {
        let mut motion = load(path, opts)?;
        let gaps = gaps::fill_gaps(&mut motion);
        Ok(Prepared { motion, gaps })
    }

    /// Per marker: has at least one valid sample.
    pub fn usable(&self) -> Vec<bool> {
        self.gaps.iter().map(|g| !g.empty).collect()
    }

    /// Features of this motion under a marker set.
    pub fn features(&self, set: &MarkerSet, opts: &FeatureOptions, reach: f64) -> Result<Features> {
        opts.validate()?;
        let resolved = set.resolve(&self.motion, &self.usable())?;
        Features::compute(&self.motion, &resolved, opts, reach)
    }
}
