//! Feature stores against files written by the reference Python tools
//! (`scripts/fixtures/features_fixtures.py`): the values must be bit-identical to what numpy
//! wrote (after its own cast to float32), and every bad file must be rejected by name.

use aigen_data::features::{
    open_store, FeatureFormat, FeatureKey, FeatureStore, OpenOptions, StoredDtype, SyntheticStore,
    TsvIndex, TsvStore,
};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/features")
        .join(name)
}

struct Expected {
    dim: usize,
    count: Option<usize>,
    /// key -> float32 bit patterns, row-major 36 x dim.
    keys: BTreeMap<String, Vec<u32>>,
}

fn expected(file: &str) -> Expected {
    let text = std::fs::read_to_string(fixture("expected.json")).unwrap();
    let all: serde_json::Value = serde_json::from_str(&text).unwrap();
    let e = &all[file];
    Expected {
        dim: e["dim"].as_u64().unwrap() as usize,
        count: e["count"].as_u64().map(|c| c as usize),
        keys: e["keys"]
            .as_object()
            .unwrap()
            .iter()
            .map(|(k, v)| {
                let bits = v
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|b| b.as_u64().unwrap() as u32);
                (k.clone(), bits.collect())
            })
            .collect(),
    }
}

/// Open `file` and compare every expected key bit for bit.
fn check_against_python(file: &str, dtype: StoredDtype) -> Box<dyn FeatureStore> {
    let want = expected(file);
    let store = open_store(&fixture(file), &OpenOptions::default()).unwrap();
    assert_eq!(store.dim(), want.dim, "{file}");
    assert_eq!(store.len(), want.count.unwrap_or(want.keys.len()), "{file}");
    let info = store.info();
    assert_eq!(info.dtypes, vec![dtype], "{file}");
    assert_eq!((info.count, info.dim), (store.len(), store.dim()));
    for (key, bits) in &want.keys {
        let k = FeatureKey::parse(key).unwrap();
        assert!(store.contains(&k.scan, &k.viewpoint), "{file} {key}");
        let got = store.get(&k.scan, &k.viewpoint).unwrap();
        assert_eq!(got.dim(), want.dim);
        let got_bits: Vec<u32> = got.as_slice().iter().map(|v| v.to_bits()).collect();
        assert_eq!(&got_bits, bits, "{file} {key}");
    }
    let e = store
        .get(&"FixScanA001".into(), &"absent".into())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(file) && e.contains("key `FixScanA001_absent`: not in this feature store"),
        "{e}"
    );
    store
}

fn open_err(file: &str, options: &OpenOptions) -> String {
    open_store(&fixture(file), options)
        .err()
        .unwrap()
        .to_string()
}

#[test]
fn tsv_matches_python_csv_output() {
    let s = check_against_python("resnet_d8.tsv", StoredDtype::F32);
    assert_eq!(s.info().format, FeatureFormat::Tsv);
    // File order, not sorted order.
    let first_line = std::fs::read_to_string(fixture("resnet_d8.tsv")).unwrap();
    let (scan, rest) = first_line.split_once('\t').unwrap();
    let vp = rest.split('\t').next().unwrap();
    assert_eq!(s.keys()[0], FeatureKey::new(scan, vp));
    check_against_python("clip_d12_lf.tsv", StoredDtype::F32);
}

#[test]
fn tsv_expected_dim_and_persisted_index() {
    let e = open_err(
        "resnet_d8.tsv",
        &OpenOptions {
            expected_dim: Some(2048),
            ..Default::default()
        },
    );
    assert!(
        e.contains("resnet_d8.tsv: key `FixScanA001_")
            && e.contains("feature width 8, expected 2048"),
        "{e}"
    );
    let dir = tempfile::tempdir().unwrap();
    let index = TsvIndex::File(dir.path().join("resnet.idx"));
    let a = TsvStore::open(&fixture("resnet_d8.tsv"), Some(8), &index).unwrap();
    let b = TsvStore::open(&fixture("resnet_d8.tsv"), Some(8), &index).unwrap();
    assert!(dir.path().join("resnet.idx").exists());
    assert_eq!(a.keys(), b.keys());
    let k = &a.keys()[1];
    assert_eq!(a.get_key(k).unwrap(), b.get_key(k).unwrap());
}

#[test]
fn safetensors_all_float_widths_match_python() {
    check_against_python("st_f32.safetensors", StoredDtype::F32);
    check_against_python("st_f64.safetensors", StoredDtype::F64);
    check_against_python("st_f16.safetensors", StoredDtype::F16);
    check_against_python("st_bf16.safetensors", StoredDtype::BF16);
}

#[test]
fn safetensors_bad_files_name_the_key() {
    let none = OpenOptions::default();
    for (file, message) in [
        ("st_bad_rows.safetensors", "35 view rows, expected 36"),
        ("st_bad_mixed_dim.safetensors", "differs from"),
        (
            "st_bad_dtype.safetensors",
            "dtype I32, expected a float type",
        ),
    ] {
        let e = open_err(file, &none);
        assert!(
            e.contains(file) && e.contains("key `FixScanA001_") && e.contains(message),
            "{file}: {e}"
        );
    }
    let e = open_err(
        "st_f32.safetensors",
        &OpenOptions {
            expected_dim: Some(768),
            ..Default::default()
        },
    );
    assert!(e.contains("feature width 8, expected 768"), "{e}");
}

#[cfg(feature = "hdf5")]
#[test]
fn hdf5_float32_float64_gzip_and_many_keys_match_h5py() {
    let s = check_against_python("duet_f32_gzip.hdf5", StoredDtype::F32);
    assert_eq!(s.info().format, FeatureFormat::Hdf5);
    check_against_python("hamt_f64_gzip.hdf5", StoredDtype::F64);
    let many = check_against_python("many_f32_contiguous.hdf5", StoredDtype::F32);
    // h5py's root group lists names in byte order; every key must be reachable.
    let keys = many.keys().to_vec();
    assert!(keys.windows(2).all(|w| w[0].to_string() < w[1].to_string()));
    for k in &keys {
        assert_eq!(many.get_key(k).unwrap().as_slice().len(), 36 * 2);
    }
}

#[cfg(feature = "hdf5")]
#[test]
fn hdf5_bad_files_name_the_key() {
    let none = OpenOptions::default();
    for (file, key, message) in [
        (
            "bad_rows.hdf5",
            "key `FixScanA001_",
            "35 view rows, expected 36",
        ),
        ("bad_mixed_dim.hdf5", "key `FixScanA001_", "differs from"),
        (
            "bad_dtype.hdf5",
            "key `FixScanA001_",
            "dtype i32, expected float32 or float64",
        ),
        (
            "bad_rank.hdf5",
            "key `FixScanA001_",
            "shape [288], expected [36, D]",
        ),
        (
            "bad_key.hdf5",
            "key `no-underscore-key`",
            "not `<scan>_<viewpoint>`",
        ),
    ] {
        let e = open_err(file, &none);
        assert!(
            e.contains(file) && e.contains(key) && e.contains(message),
            "{file}: {e}"
        );
    }
    let e = open_err(
        "resnet_d8.tsv",
        &OpenOptions {
            format: Some(FeatureFormat::Hdf5),
            ..Default::default()
        },
    );
    assert!(
        e.contains("resnet_d8.tsv") && e.contains("cannot read HDF5"),
        "{e}"
    );
    let e = open_err("absent.hdf5", &none);
    assert!(e.contains("absent.hdf5: cannot read"), "{e}");
}

#[cfg(not(feature = "hdf5"))]
#[test]
fn hdf5_without_the_feature_says_how_to_enable_it() {
    eprintln!("SKIPPED: HDF5 value tests need `--features hdf5` (the workspace build enables it through aigen-cli)");
    let e = open_err("duet_f32_gzip.hdf5", &OpenOptions::default());
    assert!(
        e.contains("duet_f32_gzip.hdf5") && e.contains("cargo feature `hdf5`"),
        "{e}"
    );
}

#[test]
fn synthetic_store_behaves_like_a_file_store() {
    let keys = vec![
        FeatureKey::new("DemoScan", "v0"),
        FeatureKey::new("DemoScan", "v1"),
    ];
    let s = SyntheticStore::new(16, 42, keys.clone()).unwrap();
    let boxed: Box<dyn FeatureStore> = Box::new(s.clone());
    assert_eq!(boxed.keys(), &keys[..]);
    assert_eq!(
        boxed.get_key(&keys[1]).unwrap(),
        s.get_key(&keys[1]).unwrap()
    );
    assert_eq!(boxed.get_key(&keys[0]).unwrap().rows().count(), 36);
    assert!(boxed.get(&"DemoScan".into(), &"v2".into()).is_err());
}
