//! The argument groups of every command that reads graphs and objects (`DataArgs`,
//! `ObjectArgs`) and how they resolve against a data root. Shared with the `aigen-eval`
//! binary, which includes this file without libtorch.

use aigen_data::detections::{DetectionOptions, LabelMap, DEFAULT_MAX_DEPTH_M, DEFAULT_MIN_SCORE};
use aigen_data::objects::ObjectTable;
use anyhow::{bail, Context};
use std::path::{Path, PathBuf};

/// How detections are read: one argument group for every command that reads objects.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ObjectArgs {
    /// Class names for integer `class` ids of detections: a JSON list, an object
    /// {"<id>": name} or a Hugging Face config.json with id2label [default: ADE20K-150 in
    /// Mask2Former's order].
    #[arg(long, value_name = "FILE")]
    pub labels: Option<PathBuf>,
    /// Drop detections farther than this many metres (boxes without depth are kept and
    /// counted) [default: 3, REVERIE's radius].
    #[arg(long, value_name = "M")]
    pub max_depth_m: Option<f64>,
    /// Drop detections scored under this (boxes without score are kept and counted)
    /// [default: 0.5].
    #[arg(long, value_name = "S")]
    pub min_detection_score: Option<f64>,
    /// Keep every detection whatever its depth and score.
    #[arg(long, conflicts_with_all = ["max_depth_m", "min_detection_score"])]
    pub no_detection_filter: bool,
}

impl ObjectArgs {
    pub fn options(&self) -> anyhow::Result<DetectionOptions> {
        let labels = match &self.labels {
            Some(p) => LabelMap::from_file(p)?,
            None => LabelMap::ade20k(),
        };
        let check = |flag: &str, v: Option<f64>, ok: fn(f64) -> bool| match v {
            Some(x) if !ok(x) => anyhow::bail!("--{flag} {x} is out of range"),
            _ => Ok(()),
        };
        check("max-depth-m", self.max_depth_m, |x| {
            x.is_finite() && x > 0.0
        })?;
        check("min-detection-score", self.min_detection_score, |x| {
            (0.0..=1.0).contains(&x)
        })?;
        let (max_depth_m, min_score) = if self.no_detection_filter {
            (None, None)
        } else {
            (
                Some(self.max_depth_m.unwrap_or(DEFAULT_MAX_DEPTH_M)),
                Some(self.min_detection_score.unwrap_or(DEFAULT_MIN_SCORE)),
            )
        };
        Ok(DetectionOptions {
            labels,
            max_depth_m,
            min_score,
        })
    }
}

/// Reads an object source by its shape ([`ObjectTable::load_with`]); what the detection
/// filters dropped is logged.
pub fn load_objects(path: &Path, args: &ObjectArgs) -> anyhow::Result<ObjectTable> {
    let (table, report) = ObjectTable::load_with(path, &args.options()?)
        .with_context(|| format!("reading objects {}", path.display()))?;
    if let Some(r) = report {
        tracing::info!("detections {}: {r}", path.display());
    }
    Ok(table)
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
    pub detections: ObjectArgs,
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
