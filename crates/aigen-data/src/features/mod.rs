//! Precomputed panorama features behind one trait, [`FeatureStore`].
//!
//! Every store answers `(scan, viewpoint)` with the 36 view rows of that panorama, in the
//! simulator's view-index order (`ix = 12*e + k`, `formats.md` §4), as `f32`. Shapes are checked
//! when a store is opened (every entry must be `36 x D`, one `D` for the whole store, and equal
//! to the caller's expected `D` when one is given); values are decoded on demand. A wrong shape,
//! a missing key or an undecodable entry is a [`DataError::Feature`] naming the file and the
//! `<scan>_<viewpoint>` key; nothing is ever padded, truncated or skipped.
//!
//! Formats (one file each):
//! - [`tsv`]: Matterport3DSimulator's `ResNet-152-imagenet.tsv` (and CLIP variants of other
//!   widths). The real file is 4 GB, so opening it is one streaming pass that records byte
//!   offsets (optionally persisted beside it), and `get` reads and decodes one row.
//! - [`hdf5`]: DUET/HAMT `.hdf5` (one `(36, D)` float32 or float64 dataset per key, often gzip).
//!   Read with the pure-Rust `hdf5-pure` crate, behind the non-default cargo feature `hdf5`.
//!   Why: libhdf5 is not on a fresh machine and the C bindings (`hdf5-metno`) need it plus a
//!   build script; `hdf5-pure` needs nothing, reads h5py's gzip-chunked and float64 files
//!   (checked against h5py-written fixtures) and can read lazily from disk, but it is large
//!   (about 90 s to compile optimised on 2 cores), so the data crate keeps building in seconds
//!   without it and the CLI turns it on. Without the feature, opening an HDF5 file is an error
//!   that says so.
//! - [`safetensors`]: one `(36, D)` tensor per key, f32/f64/f16/bf16, memory-mapped.
//! - [`synthetic`]: deterministic values from a seed and the key, for tests and the demo world.

pub mod hdf5;
pub mod safetensors;
pub mod synthetic;
pub mod tsv;
pub mod write;

use crate::error::{DataError, Result};
use crate::ids::{ScanId, ViewpointId};
use std::fmt;
use std::path::{Path, PathBuf};

pub use self::hdf5::Hdf5Store;
pub use self::safetensors::SafetensorsStore;
pub use self::synthetic::SyntheticStore;
pub use self::tsv::{TsvIndex, TsvStore};

/// Views per panorama: 12 headings x 3 elevations, the simulator's standard sweep.
pub const VIEWS_PER_PANORAMA: usize = 36;

/// The `(scan, viewpoint)` of one store entry.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct FeatureKey {
    pub scan: ScanId,
    pub viewpoint: ViewpointId,
}

impl FeatureKey {
    pub fn new(scan: impl Into<ScanId>, viewpoint: impl Into<ViewpointId>) -> Self {
        Self {
            scan: scan.into(),
            viewpoint: viewpoint.into(),
        }
    }

    /// Split a `<scan>_<viewpoint>` key at its first `_`. Neither Matterport3D nor HM3D scan
    /// ids contain `_`, so the first one is the separator; an empty part is rejected.
    pub fn parse(key: &str) -> Option<Self> {
        let (scan, viewpoint) = key.split_once('_')?;
        if scan.is_empty() || viewpoint.is_empty() {
            return None;
        }
        Some(Self::new(scan, viewpoint))
    }
}

impl fmt::Display for FeatureKey {
    /// The `<scan>_<viewpoint>` spelling every feature file uses.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}_{}", self.scan, self.viewpoint)
    }
}

/// The 36 view rows of one panorama, `36 x dim` row-major `f32`. The constructor enforces the
/// shape, so holders never re-check it.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewFeatures {
    dim: usize,
    data: Vec<f32>,
}

impl ViewFeatures {
    /// `data` must hold exactly `36 * dim` values, `dim > 0`; the error says what it got.
    pub fn new(dim: usize, data: Vec<f32>) -> std::result::Result<Self, String> {
        if dim == 0 {
            return Err("feature width D is 0".to_owned());
        }
        if data.len() != VIEWS_PER_PANORAMA * dim {
            return Err(format!(
                "{} values, expected {VIEWS_PER_PANORAMA} x {dim} = {}",
                data.len(),
                VIEWS_PER_PANORAMA * dim
            ));
        }
        Ok(Self { dim, data })
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The feature of view `ix` (0..36), or `None` past the panorama.
    pub fn view(&self, ix: usize) -> Option<&[f32]> {
        (ix < VIEWS_PER_PANORAMA).then(|| &self.data[ix * self.dim..(ix + 1) * self.dim])
    }

    /// The 36 rows in view-index order.
    pub fn rows(&self) -> std::slice::ChunksExact<'_, f32> {
        self.data.chunks_exact(self.dim)
    }

    /// All values, row-major.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    pub fn into_vec(self) -> Vec<f32> {
        self.data
    }
}

/// The element type as stored in the file (values are always returned as `f32`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum StoredDtype {
    F16,
    BF16,
    F32,
    F64,
}

impl fmt::Display for StoredDtype {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            StoredDtype::F16 => "float16",
            StoredDtype::BF16 => "bfloat16",
            StoredDtype::F32 => "float32",
            StoredDtype::F64 => "float64",
        })
    }
}

/// Which reader serves a store.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FeatureFormat {
    Tsv,
    Hdf5,
    Safetensors,
    Synthetic,
}

impl FeatureFormat {
    /// Guess the format from the file extension: `.tsv`, `.hdf5`/`.h5`, `.safetensors`.
    pub fn from_path(path: &Path) -> Option<Self> {
        match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
            "tsv" => Some(Self::Tsv),
            "hdf5" | "h5" => Some(Self::Hdf5),
            "safetensors" => Some(Self::Safetensors),
            _ => None,
        }
    }
}

impl fmt::Display for FeatureFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FeatureFormat::Tsv => "tsv",
            FeatureFormat::Hdf5 => "hdf5",
            FeatureFormat::Safetensors => "safetensors",
            FeatureFormat::Synthetic => "synthetic",
        })
    }
}

/// A summary of a store, for `aigen features inspect` and logs.
#[derive(Clone, Debug, PartialEq)]
pub struct StoreInfo {
    pub format: FeatureFormat,
    /// The file (or a description for the synthetic store), as errors name it.
    pub source_name: String,
    pub count: usize,
    pub dim: usize,
    /// Distinct stored element types (one for every file seen so far; more would be unusual).
    pub dtypes: Vec<StoredDtype>,
}

/// SHA-256 of a feature store as a job reads it: its width, its sorted keys and the features
/// of the panoramas `probe` (bit for bit), not its file name or format, so a store converted
/// to another format digests the same and one of other features (another network, other
/// views) does not. Every value is not read: that would cost what the job costs.
pub fn store_digest(store: &dyn FeatureStore, probe: &[(ScanId, ViewpointId)]) -> Result<String> {
    let mut keys: Vec<String> = store
        .keys()
        .iter()
        .map(|k| format!("{} {}", k.scan.0, k.viewpoint.0))
        .collect();
    keys.sort();
    let mut text = format!("dim {}\n{}\n", store.dim(), keys.join("\n"));
    for (scan, vp) in probe {
        text.push_str(&format!("probe {} {}\n", scan.0, vp.0));
        let f = store.get(scan, vp)?;
        for x in f.as_slice() {
            text.push_str(&format!("{:08x}", x.to_bits()));
        }
        text.push('\n');
    }
    Ok(crate::digest::sha256_hex(text.as_bytes()))
}

/// Precomputed features of panoramas, keyed by `(scan, viewpoint)`.
///
/// `Send + Sync` so that data loaders can share one store across threads; implementations read
/// with positioned reads or memory maps, never a shared cursor.
pub trait FeatureStore: Send + Sync {
    /// The 36 view rows of the panorama at `viewpoint` of `scan`, in view-index order.
    /// A key that is not in the store is an error, never zeros.
    fn get(&self, scan: &ScanId, viewpoint: &ViewpointId) -> Result<ViewFeatures>;

    /// The feature width `D`, the same for every entry.
    fn dim(&self) -> usize;

    /// Every key, in the file's order.
    fn keys(&self) -> &[FeatureKey];

    fn contains(&self, scan: &ScanId, viewpoint: &ViewpointId) -> bool;

    fn info(&self) -> StoreInfo;

    /// How many entries the store holds.
    fn len(&self) -> usize {
        self.keys().len()
    }

    fn is_empty(&self) -> bool {
        self.keys().is_empty()
    }

    /// Fetch by key.
    fn get_key(&self, key: &FeatureKey) -> Result<ViewFeatures> {
        self.get(&key.scan, &key.viewpoint)
    }
}

/// How to open a feature file.
#[derive(Clone, Debug, Default)]
pub struct OpenOptions {
    /// Reject the file unless every entry is `36 x expected_dim` (a model's input width).
    pub expected_dim: Option<usize>,
    /// Where a TSV's byte-offset index lives (ignored by other formats).
    pub tsv_index: TsvIndex,
    /// Override the extension-based format guess.
    pub format: Option<FeatureFormat>,
}

/// Open a feature file, choosing the reader from `options.format` or the extension.
pub fn open_store(path: &Path, options: &OpenOptions) -> Result<Box<dyn FeatureStore>> {
    let format = match options.format.or_else(|| FeatureFormat::from_path(path)) {
        Some(f) => f,
        None => {
            return Err(DataError::invalid(
                path.display().to_string(),
                "unknown feature file type: expected .tsv, .hdf5/.h5 or .safetensors \
                 (or name the format explicitly)",
            ))
        }
    };
    Ok(match format {
        FeatureFormat::Tsv => Box::new(TsvStore::open(
            path,
            options.expected_dim,
            &options.tsv_index,
        )?),
        FeatureFormat::Hdf5 => Box::new(Hdf5Store::open(path, options.expected_dim)?),
        FeatureFormat::Safetensors => Box::new(SafetensorsStore::open(path, options.expected_dim)?),
        FeatureFormat::Synthetic => return Err(DataError::invalid(
            path.display().to_string(),
            "the synthetic store is built in code (SyntheticStore::new), not opened from a file",
        )),
    })
}

/// The error for one entry of one file.
pub(crate) fn feature_error(
    source: &str,
    key: impl fmt::Display,
    message: impl Into<String>,
) -> DataError {
    DataError::Feature {
        source_name: source.to_owned(),
        key: key.to_string(),
        message: message.into(),
    }
}

pub(crate) fn missing_key(
    source: &str,
    scan: &ScanId,
    viewpoint: &ViewpointId,
    n: usize,
) -> DataError {
    feature_error(
        source,
        FeatureKey::new(scan.clone(), viewpoint.clone()),
        format!("not in this feature store ({n} keys)"),
    )
}

/// Shape bookkeeping shared by the file readers: every entry `36 x D`, one `D` per store,
/// equal to the expected one when given. The first entry fixes `D`.
pub(crate) struct DimCheck {
    source: String,
    expected: Option<usize>,
    seen: Option<(usize, String)>,
}

impl DimCheck {
    pub(crate) fn new(source: &str, expected: Option<usize>) -> Self {
        Self {
            source: source.to_owned(),
            expected,
            seen: None,
        }
    }

    /// Check a `rows x dim` entry.
    pub(crate) fn check(&mut self, key: &str, rows: usize, dim: usize) -> Result<()> {
        if rows != VIEWS_PER_PANORAMA {
            return Err(feature_error(
                &self.source,
                key,
                format!("{rows} view rows, expected {VIEWS_PER_PANORAMA}"),
            ));
        }
        if dim == 0 {
            return Err(feature_error(&self.source, key, "feature width D is 0"));
        }
        if let Some(e) = self.expected {
            if dim != e {
                return Err(feature_error(
                    &self.source,
                    key,
                    format!("feature width {dim}, expected {e}"),
                ));
            }
        }
        match &self.seen {
            Some((d, first)) if *d != dim => Err(feature_error(
                &self.source,
                key,
                format!("feature width {dim} differs from {d} of the first entry `{first}`"),
            )),
            Some(_) => Ok(()),
            None => {
                self.seen = Some((dim, key.to_owned()));
                Ok(())
            }
        }
    }

    /// The store's `D`; an empty store is an error because its width is unknowable.
    pub(crate) fn finish(self) -> Result<usize> {
        match self.seen {
            Some((d, _)) => Ok(d),
            None => Err(DataError::invalid(
                self.source,
                "feature file has no entries",
            )),
        }
    }
}

pub(crate) fn display_path(path: &Path) -> String {
    path.display().to_string()
}

pub(crate) fn io_error(path: &Path, source: std::io::Error) -> DataError {
    DataError::Io {
        path: PathBuf::from(path),
        source,
    }
}

#[cfg(test)]
mod tests {

    /// The store digest a generation job records: equal for the same features, different for
    /// other features under the same keys (another seed of the synthetic store) or another width.
    #[test]
    fn store_digest_follows_the_features_not_the_keys_alone() {
        use super::synthetic::SyntheticStore;
        let keys = || (0..4).map(|i| FeatureKey::new("s", format!("v{i}")));
        let probe = [(ScanId("s".into()), ViewpointId("v1".into()))];
        let digest = |dim, seed| {
            let store = SyntheticStore::new(dim, seed, keys()).unwrap();
            store_digest(&store, &probe).unwrap()
        };
        assert_eq!(digest(8, 1), digest(8, 1));
        assert_ne!(digest(8, 1), digest(8, 2));
        assert_ne!(digest(8, 1), digest(16, 1));
    }
    use super::*;

    #[test]
    fn key_splits_at_first_underscore() {
        let k = FeatureKey::parse("17DRP5sb8fy_0a1b").unwrap();
        assert_eq!(k.scan.as_str(), "17DRP5sb8fy");
        assert_eq!(k.viewpoint.as_str(), "0a1b");
        assert_eq!(k.to_string(), "17DRP5sb8fy_0a1b");
        let hm3d = FeatureKey::parse("00000-kfPV7w3FaU5_000012").unwrap();
        assert_eq!(hm3d.scan.as_str(), "00000-kfPV7w3FaU5");
        assert!(FeatureKey::parse("nounderscore").is_none());
        assert!(FeatureKey::parse("_vp").is_none());
        assert!(FeatureKey::parse("scan_").is_none());
    }

    #[test]
    fn view_features_enforce_shape() {
        assert!(ViewFeatures::new(2, vec![0.0; 71]).is_err());
        assert!(ViewFeatures::new(0, vec![]).is_err());
        let data: Vec<f32> = (0..72).map(|i| i as f32).collect();
        let v = ViewFeatures::new(2, data).unwrap();
        assert_eq!(v.view(35), Some(&[70.0, 71.0][..]));
        assert_eq!(v.view(36), None);
        assert_eq!(v.rows().count(), 36);
        assert_eq!(v.rows().nth(1), Some(&[2.0, 3.0][..]));
    }

    #[test]
    fn dim_check_rejects_each_shape_fault() {
        let mut c = DimCheck::new("f", Some(4));
        assert!(c.check("a_b", 36, 4).is_ok());
        let e = c.check("a_c", 35, 4).unwrap_err().to_string();
        assert!(e.contains("f: key `a_c`: 35 view rows"), "{e}");
        let e = c.check("a_d", 36, 5).unwrap_err().to_string();
        assert!(e.contains("feature width 5, expected 4"), "{e}");
        let mut c = DimCheck::new("f", None);
        c.check("a_b", 36, 4).unwrap();
        let e = c.check("a_c", 36, 3).unwrap_err().to_string();
        assert!(e.contains("differs from 4 of the first entry `a_b`"), "{e}");
        assert_eq!(c.finish().unwrap(), 4);
        assert!(DimCheck::new("f", None).finish().is_err());
    }

    #[test]
    fn format_from_extension() {
        assert_eq!(
            FeatureFormat::from_path(Path::new("a/x.TSV")),
            Some(FeatureFormat::Tsv)
        );
        assert_eq!(
            FeatureFormat::from_path(Path::new("x.h5")),
            Some(FeatureFormat::Hdf5)
        );
        assert_eq!(
            FeatureFormat::from_path(Path::new("x.safetensors")),
            Some(FeatureFormat::Safetensors)
        );
        assert_eq!(FeatureFormat::from_path(Path::new("x.json")), None);
        let e = open_store(Path::new("x.json"), &OpenOptions::default())
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("unknown feature file type"), "{e}");
    }
}
