//! The data root's layout (`../shared/data`, `AIGEN_DATA`, what `aigen demo --out` writes): the
//! one place its paths are spelled. Relative names (`REVERIE/data_v2/REVERIE_train.json`) are
//! what configurations and logs record; [`DataRoot`] joins them to a root.

use crate::annotations::Dataset;
use std::path::{Path, PathBuf};

/// The Matterport3D navigation graphs, one `<scan>_connectivity.json` each.
pub const CONNECTIVITY: &str = "Matterport3D/connectivity";
/// REVERIE's object boxes per viewpoint (the object table).
pub const REVERIE_BOXES: &str = "REVERIE/BBoxes.json";

/// A split's annotation file as the trainers read it by default: REVERIE's `data_v2` files
/// (which hold the training split), R2R's own.
pub fn split_file(dataset: Dataset, split: &str) -> String {
    match dataset {
        Dataset::Reverie => format!("REVERIE/data_v2/REVERIE_{split}.json"),
        Dataset::R2r => format!("R2R/R2R_{split}.json"),
    }
}

/// A REVERIE v1 split file (val and test only upstream; the benchmark's evaluation files).
pub fn reverie_v1_file(split: &str) -> String {
    format!("REVERIE/REVERIE_{split}.json")
}

/// A data root directory.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DataRoot(PathBuf);

impl DataRoot {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        DataRoot(root.into())
    }

    pub fn path(&self) -> &Path {
        &self.0
    }

    /// A file or directory under the root, by its relative name.
    pub fn join(&self, relative: impl AsRef<Path>) -> PathBuf {
        self.0.join(relative)
    }

    pub fn connectivity(&self) -> PathBuf {
        self.join(CONNECTIVITY)
    }

    pub fn reverie_boxes(&self) -> PathBuf {
        self.join(REVERIE_BOXES)
    }

    /// [`split_file`] under the root.
    pub fn split(&self, dataset: Dataset, split: &str) -> PathBuf {
        self.join(split_file(dataset, split))
    }

    /// [`reverie_v1_file`] under the root.
    pub fn reverie_v1(&self, split: &str) -> PathBuf {
        self.join(reverie_v1_file(split))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The names are the real data's (`../shared/data`), which the demo world copies.
    #[test]
    fn names_follow_the_real_layout() {
        let root = DataRoot::new("/d");
        assert_eq!(
            root.split(Dataset::Reverie, "train"),
            Path::new("/d/REVERIE/data_v2/REVERIE_train.json")
        );
        assert_eq!(
            root.split(Dataset::R2r, "val_unseen"),
            Path::new("/d/R2R/R2R_val_unseen.json")
        );
        assert_eq!(
            root.reverie_v1("val_unseen"),
            Path::new("/d/REVERIE/REVERIE_val_unseen.json")
        );
        assert_eq!(
            root.connectivity(),
            Path::new("/d/Matterport3D/connectivity")
        );
        assert_eq!(root.reverie_boxes(), Path::new("/d/REVERIE/BBoxes.json"));
    }
}
