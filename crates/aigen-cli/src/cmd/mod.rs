//! One module per subcommand: each has an `Args` struct (clap) and a `run` that turns it into
//! library calls. Libraries never see clap types.

#[cfg(feature = "model")]
pub mod bench;
#[cfg(feature = "model")]
pub mod bench_generate;
#[cfg(feature = "model")]
pub mod chooser;
#[cfg(feature = "model")]
pub mod critic;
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
pub mod objects;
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

/// Keeps freed memory in the process instead of handing it back to the kernel: libtorch
/// allocates and frees buffers of tens to hundreds of MB every step (logits, gradients,
/// activations), and with glibc's defaults each one is a fresh mmap whose pages the kernel must
/// fault in and zero again: 11% of a paper-size training step (docs/benchmarks.md). Training
/// commands only: generation gained nothing and kept more memory. Off when the user sets glibc's own `MALLOC_*` tuning or
/// `AIGEN_SYSTEM_MALLOC=1`.
#[cfg(feature = "model")]
pub(crate) fn tune_allocator_for_training() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let user_set = std::env::vars_os().any(|(k, _)| {
            let k = k.to_string_lossy();
            k.starts_with("MALLOC_") || k == "AIGEN_SYSTEM_MALLOC"
        });
        if !user_set {
            // SAFETY: mallopt only changes glibc's allocation thresholds; called before any
            // thread of ours exists.
            unsafe {
                libc::mallopt(libc::M_MMAP_MAX, 0);
                libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
            }
        }
    }
}

/// Where the navigation graphs and object boxes are: one argument group for every command
/// that reads them.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct DataArgs {
    /// Data root laid out like `../shared/data` (default `AIGEN_DATA`).
    #[arg(long, env = "AIGEN_DATA")]
    pub data_root: Option<PathBuf>,
    /// Connectivity directory [default: <data-root>/Matterport3D/connectivity].
    #[arg(long)]
    pub connectivity: Option<PathBuf>,
    /// Objects: REVERIE boxes (merged `BBoxes.json`, or a directory of per-viewpoint files)
    /// or detections (`.jsonl`, a directory of them, or HM3D-AutoVLN per-scan folders)
    /// [default: <data-root>/REVERIE/BBoxes.json when it exists].
    #[arg(long)]
    pub bboxes: Option<PathBuf>,
    #[command(flatten)]
    pub detections: objects::ObjectArgs,
}

impl DataArgs {
    pub fn connectivity_dir(&self) -> anyhow::Result<PathBuf> {
        connectivity_dir(self.connectivity.as_deref(), self.data_root.as_deref())
    }

    pub fn bboxes_path(&self) -> Option<PathBuf> {
        bboxes_path(self.bboxes.as_deref(), self.data_root.as_deref())
    }

    /// The object table of [`Self::bboxes_path`], if there is one.
    pub fn objects(&self) -> anyhow::Result<Option<ObjectTable>> {
        self.bboxes_path()
            .map(|p| load_objects(&p, &self.detections))
            .transpose()
    }
}

/// The connectivity directory: `--connectivity`, else `<data-root>/Matterport3D/connectivity`.
pub fn connectivity_dir(
    explicit: Option<&Path>,
    data_root: Option<&Path>,
) -> anyhow::Result<PathBuf> {
    let dir = match (explicit, data_root) {
        (Some(d), _) => d.to_owned(),
        (None, Some(root)) => aigen_data::DataRoot::new(root).connectivity(),
        (None, None) => bail!("no connectivity graphs: give --connectivity <dir> or --data-root <dir> (or set AIGEN_DATA)"),
    };
    if !dir.is_dir() {
        bail!("connectivity directory {} does not exist", dir.display());
    }
    // An empty directory would make every scan "unknown": a finding per record instead of
    // the one error that the input is unusable.
    let has_graph = std::fs::read_dir(&dir)
        .with_context(|| format!("reading connectivity directory {}", dir.display()))?
        .filter_map(|e| e.ok())
        .any(|e| {
            e.file_name()
                .to_string_lossy()
                .ends_with("_connectivity.json")
        });
    if !has_graph {
        bail!(
            "connectivity directory {} holds no <scan>_connectivity.json file",
            dir.display()
        );
    }
    Ok(dir)
}

/// The object boxes: `--bboxes`, else `<data-root>/REVERIE/BBoxes.json` when it exists.
pub fn bboxes_path(explicit: Option<&Path>, data_root: Option<&Path>) -> Option<PathBuf> {
    explicit.map(Path::to_owned).or_else(|| {
        data_root
            .map(|r| aigen_data::DataRoot::new(r).reverie_boxes())
            .filter(|p| p.exists())
    })
}

pub use objects::load_objects;
