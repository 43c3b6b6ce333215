//! A synthetic feature store: each panorama's values are a pure function of `(seed, key)`, so
//! tests and the demo world get stable features without any file, and a missing key is still
//! an error as with real stores. Values are uniform in `[-1, 1)`; they carry no visual meaning.

use super::{
    feature_error, missing_key, FeatureFormat, FeatureKey, FeatureStore, StoreInfo, StoredDtype,
    ViewFeatures, VIEWS_PER_PANORAMA,
};
use crate::digest::fnv1a64;
use crate::error::{DataError, Result};
use crate::ids::{ScanId, ViewpointId};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashSet;

/// Deterministic features for a fixed key set.
#[derive(Clone, Debug)]
pub struct SyntheticStore {
    source: String,
    dim: usize,
    seed: u64,
    keys: Vec<FeatureKey>,
    set: HashSet<FeatureKey>,
}

impl SyntheticStore {
    /// A store of width `dim` answering exactly `keys` (in that order); a repeated key is an
    /// error because it almost always means two panoramas were given the same id.
    pub fn new(dim: usize, seed: u64, keys: impl IntoIterator<Item = FeatureKey>) -> Result<Self> {
        let source = format!("synthetic features (D={dim}, seed={seed})");
        if dim == 0 {
            return Err(DataError::invalid(source, "feature width D is 0"));
        }
        let keys: Vec<FeatureKey> = keys.into_iter().collect();
        let mut set = HashSet::with_capacity(keys.len());
        for k in &keys {
            if !set.insert(k.clone()) {
                return Err(feature_error(&source, k, "key given twice"));
            }
        }
        Ok(Self {
            source,
            dim,
            seed,
            keys,
            set,
        })
    }

    fn values(&self, key: &FeatureKey) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ fnv1a64(key.to_string().as_bytes()));
        (0..VIEWS_PER_PANORAMA * self.dim)
            .map(|_| rng.gen::<f32>() * 2.0 - 1.0)
            .collect()
    }
}

impl FeatureStore for SyntheticStore {
    fn get(&self, scan: &ScanId, viewpoint: &ViewpointId) -> Result<ViewFeatures> {
        let key = FeatureKey::new(scan.clone(), viewpoint.clone());
        if !self.set.contains(&key) {
            return Err(missing_key(&self.source, scan, viewpoint, self.keys.len()));
        }
        ViewFeatures::new(self.dim, self.values(&key))
            .map_err(|m| feature_error(&self.source, &key, m))
    }

    fn dim(&self) -> usize {
        self.dim
    }

    fn keys(&self) -> &[FeatureKey] {
        &self.keys
    }

    fn contains(&self, scan: &ScanId, viewpoint: &ViewpointId) -> bool {
        self.set
            .contains(&FeatureKey::new(scan.clone(), viewpoint.clone()))
    }

    fn info(&self) -> StoreInfo {
        StoreInfo {
            format: FeatureFormat::Synthetic,
            source_name: self.source.clone(),
            count: self.keys.len(),
            dim: self.dim,
            dtypes: vec![StoredDtype::F32],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keys() -> Vec<FeatureKey> {
        vec![FeatureKey::new("S", "a"), FeatureKey::new("S", "b")]
    }

    #[test]
    fn deterministic_per_seed_and_key() {
        let s = SyntheticStore::new(4, 7, keys()).unwrap();
        let a = s.get(&"S".into(), &"a".into()).unwrap();
        assert_eq!(
            a,
            SyntheticStore::new(4, 7, keys())
                .unwrap()
                .get(&"S".into(), &"a".into())
                .unwrap()
        );
        assert_ne!(a, s.get(&"S".into(), &"b".into()).unwrap());
        assert_ne!(
            a,
            SyntheticStore::new(4, 8, keys())
                .unwrap()
                .get(&"S".into(), &"a".into())
                .unwrap()
        );
        assert_eq!(a.dim(), 4);
        assert!(a.as_slice().iter().all(|v| (-1.0..1.0).contains(v)));
        // Pinned so that a change of generator (which would silently change every demo run)
        // fails here.
        assert_eq!(fnv1a64(b"S_a"), 0x9822_9e19_fa7e_24d2);
    }

    #[test]
    fn missing_keys_duplicates_and_zero_width_are_errors() {
        let s = SyntheticStore::new(4, 7, keys()).unwrap();
        let e = s.get(&"S".into(), &"c".into()).unwrap_err().to_string();
        assert!(
            e.contains("key `S_c`: not in this feature store (2 keys)"),
            "{e}"
        );
        assert!(!s.contains(&"S".into(), &"c".into()));
        assert!(SyntheticStore::new(0, 7, keys()).is_err());
        let mut dup = keys();
        dup.push(FeatureKey::new("S", "a"));
        let e = SyntheticStore::new(4, 7, dup).unwrap_err().to_string();
        assert!(e.contains("key `S_a`: key given twice"), "{e}");
    }
}
