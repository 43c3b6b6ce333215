//! DUET/HAMT HDF5 feature files: one dataset per `<scan>_<viewpoint>` key in the root group,
//! shape `(36, D)`, float32 (DUET) or float64 (HAMT's `dtype='float'`), usually gzip-chunked;
//! float64 is rounded to f32 on read, as the readers' `astype(np.float32)` does.
//!
//! Read with `hdf5-pure` (pure Rust, no libhdf5) when aigen-data is built with the cargo
//! feature `hdf5`; the module doc of [`super`] says why. The file is opened for streaming
//! reads, so only object headers are read at open time and one dataset per `get`.

use super::{FeatureKey, FeatureStore, StoreInfo, ViewFeatures};
use crate::error::Result;
use crate::ids::{ScanId, ViewpointId};
use std::path::Path;

#[cfg(feature = "hdf5")]
pub use enabled::Hdf5Store;

#[cfg(not(feature = "hdf5"))]
pub use disabled::Hdf5Store;

#[cfg(feature = "hdf5")]
mod enabled {
    use super::super::{display_path, feature_error, missing_key, DimCheck, FeatureFormat};
    use super::*;
    use crate::error::DataError;
    use crate::features::StoredDtype;
    use hdf5_pure::{ChunkCacheConfig, DType, Dataset, File, FileAccessProperties};
    use std::collections::HashMap;

    /// An HDF5 feature file, opened for lazy reads.
    pub struct Hdf5Store {
        source: String,
        dim: usize,
        keys: Vec<FeatureKey>,
        /// Handles in `keys` order, each with its stored dtype.
        datasets: Vec<(Dataset, StoredDtype)>,
        by_key: HashMap<FeatureKey, usize>,
    }

    impl std::fmt::Debug for Hdf5Store {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("Hdf5Store")
                .field("source", &self.source)
                .field("dim", &self.dim)
                .field("count", &self.keys.len())
                .finish()
        }
    }

    impl Hdf5Store {
        /// Open `path` and check every dataset's name, dtype and shape (object headers only).
        pub fn open(path: &Path, expected_dim: Option<usize>) -> Result<Self> {
            let source = display_path(path);
            let file_error =
                |e: hdf5_pure::Error| DataError::invalid(&source, format!("cannot read HDF5: {e}"));
            if let Err(e) = std::fs::metadata(path) {
                return Err(super::super::io_error(path, e));
            }
            // No chunk cache: the store keeps a handle per key, and a per-dataset cache would
            // end up retaining every decoded panorama (the whole file) after one epoch.
            let access = FileAccessProperties::new().with_chunk_cache(ChunkCacheConfig::disabled());
            let file = File::open_streaming_with_options(path, access).map_err(file_error)?;
            let root = file.root();
            if let Some(g) = root.groups().map_err(file_error)?.first() {
                return Err(feature_error(
                    &source,
                    g,
                    "is a group; a feature file holds one (36, D) dataset per key in its root",
                ));
            }
            let members = root.iter_datasets().map_err(file_error)?;
            let mut dims = DimCheck::new(&source, expected_dim);
            let mut keys = Vec::with_capacity(members.len());
            let mut datasets = Vec::with_capacity(members.len());
            let mut by_key = HashMap::with_capacity(members.len());
            for (name, ds) in members {
                let entry_error =
                    |e: hdf5_pure::Error| feature_error(&source, &name, e.to_string());
                let key = FeatureKey::parse(&name).ok_or_else(|| {
                    feature_error(&source, &name, "dataset name is not `<scan>_<viewpoint>`")
                })?;
                let dtype = match ds.dtype().map_err(entry_error)? {
                    DType::F32 => StoredDtype::F32,
                    DType::F64 => StoredDtype::F64,
                    other => {
                        return Err(feature_error(
                            &source,
                            &name,
                            format!("dtype {other}, expected float32 or float64"),
                        ))
                    }
                };
                let shape = ds.shape().map_err(entry_error)?;
                match shape[..] {
                    [rows, dim] => dims.check(
                        &name,
                        usize::try_from(rows).unwrap_or(usize::MAX),
                        usize::try_from(dim).unwrap_or(usize::MAX),
                    )?,
                    _ => {
                        return Err(feature_error(
                            &source,
                            &name,
                            format!("shape {shape:?}, expected [36, D]"),
                        ))
                    }
                }
                by_key.insert(key.clone(), keys.len());
                keys.push(key);
                datasets.push((ds, dtype));
            }
            let dim = dims.finish()?;
            Ok(Self {
                source,
                dim,
                keys,
                datasets,
                by_key,
            })
        }
    }

    impl FeatureStore for Hdf5Store {
        fn get(&self, scan: &ScanId, viewpoint: &ViewpointId) -> Result<ViewFeatures> {
            let key = FeatureKey::new(scan.clone(), viewpoint.clone());
            let Some(&i) = self.by_key.get(&key) else {
                return Err(missing_key(&self.source, scan, viewpoint, self.keys.len()));
            };
            let (ds, dtype) = &self.datasets[i];
            let read_error = |e: hdf5_pure::Error| {
                feature_error(&self.source, &key, format!("cannot read dataset: {e}"))
            };
            let data = match dtype {
                StoredDtype::F64 => ds
                    .read_f64()
                    .map_err(read_error)?
                    .into_iter()
                    .map(|v| v as f32)
                    .collect(),
                _ => ds.read_f32().map_err(read_error)?,
            };
            ViewFeatures::new(self.dim, data).map_err(|m| feature_error(&self.source, &key, m))
        }

        fn dim(&self) -> usize {
            self.dim
        }

        fn keys(&self) -> &[FeatureKey] {
            &self.keys
        }

        fn contains(&self, scan: &ScanId, viewpoint: &ViewpointId) -> bool {
            self.by_key
                .contains_key(&FeatureKey::new(scan.clone(), viewpoint.clone()))
        }

        fn info(&self) -> StoreInfo {
            let mut dtypes: Vec<_> = self.datasets.iter().map(|(_, d)| *d).collect();
            dtypes.sort();
            dtypes.dedup();
            StoreInfo {
                format: FeatureFormat::Hdf5,
                source_name: self.source.clone(),
                count: self.keys.len(),
                dim: self.dim,
                dtypes,
            }
        }
    }
}

#[cfg(not(feature = "hdf5"))]
mod disabled {
    use super::*;
    use crate::error::DataError;

    /// Stand-in when aigen-data is built without the `hdf5` feature: opening always fails
    /// with an error that says how to get HDF5 support, so nothing silently reads nothing.
    #[derive(Debug)]
    pub struct Hdf5Store {
        never: std::convert::Infallible,
    }

    impl Hdf5Store {
        pub fn open(path: &Path, _expected_dim: Option<usize>) -> Result<Self> {
            Err(DataError::invalid(
                path.display().to_string(),
                "HDF5 feature files need aigen-data built with the cargo feature `hdf5` \
                 (the aigen CLI enables it)",
            ))
        }
    }

    impl FeatureStore for Hdf5Store {
        fn get(&self, _: &ScanId, _: &ViewpointId) -> Result<ViewFeatures> {
            match self.never {}
        }
        fn dim(&self) -> usize {
            match self.never {}
        }
        fn keys(&self) -> &[FeatureKey] {
            match self.never {}
        }
        fn contains(&self, _: &ScanId, _: &ViewpointId) -> bool {
            match self.never {}
        }
        fn info(&self) -> StoreInfo {
            match self.never {}
        }
    }
}
