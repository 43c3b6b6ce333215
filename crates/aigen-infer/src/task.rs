//! What a model directory says it was trained for, beside its architecture: the dataset
//! enum both trainers parse (`--dataset`) and the follower's task file.

use serde::{Deserialize, Serialize};

/// What a trainer trains on (both trainers; `--dataset` parses it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum DatasetKind {
    /// The embedded synthetic demo world (generated from `demo_seed`, nothing to read; for the
    /// follower REVERIE-like).
    Demo,
    R2r,
    Reverie,
}

impl DatasetKind {
    /// The annotation files' dataset; `None` for the demo world, which reads none.
    pub fn annotations(self) -> Option<aigen_data::Dataset> {
        match self {
            DatasetKind::Demo => None,
            DatasetKind::R2r => Some(aigen_data::Dataset::R2r),
            DatasetKind::Reverie => Some(aigen_data::Dataset::Reverie),
        }
    }
}

/// What a follower was trained for (beside its architecture).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FollowerTask {
    pub dataset: DatasetKind,
    /// Points at an object at the stop (REVERIE).
    pub grounding: bool,
    /// Reads image features (the user must give the same feature file).
    pub use_images: bool,
}
