//! One module per subcommand: each has an `Args` struct (clap) and a `run` that turns it into
//! library calls. Libraries never see clap types.

#[cfg(feature = "model")]
pub mod bench;
pub mod data;
pub mod demo;
pub mod eval;
#[cfg(feature = "model")]
pub mod eval_follower;
pub mod export;
pub mod features;
#[cfg(feature = "model")]
pub mod features_extract;
#[cfg(feature = "model")]
pub mod follower;
#[cfg(feature = "model")]
pub mod generate;
pub mod nav_eval;
pub mod plot;
pub mod quickstart;
pub mod report;
pub mod sample_paths;
#[cfg(feature = "model")]
pub mod tokenizer;
#[cfg(feature = "model")]
pub mod train;

use aigen_data::objects::ObjectTable;
use anyhow::{bail, Context};
use std::path::{Path, PathBuf};

/// The connectivity directory: `--connectivity`, else `<data-root>/Matterport3D/connectivity`.
pub fn connectivity_dir(
    explicit: Option<&Path>,
    data_root: Option<&Path>,
) -> anyhow::Result<PathBuf> {
    let dir = match (explicit, data_root) {
        (Some(d), _) => d.to_owned(),
        (None, Some(root)) => root.join("Matterport3D/connectivity"),
        (None, None) => bail!("no connectivity graphs: give --connectivity <dir> or --data-root <dir> (or set AIGEN_DATA)"),
    };
    if !dir.is_dir() {
        bail!("connectivity directory {} does not exist", dir.display());
    }
    Ok(dir)
}

/// The object boxes: `--bboxes`, else `<data-root>/REVERIE/BBoxes.json` when it exists.
pub fn bboxes_path(explicit: Option<&Path>, data_root: Option<&Path>) -> Option<PathBuf> {
    explicit.map(Path::to_owned).or_else(|| {
        data_root
            .map(|r| r.join("REVERIE/BBoxes.json"))
            .filter(|p| p.exists())
    })
}

/// Reads an object source by its shape ([`ObjectTable::load`]).
pub fn load_objects(path: &Path) -> anyhow::Result<ObjectTable> {
    ObjectTable::load(path).with_context(|| format!("reading objects {}", path.display()))
}
