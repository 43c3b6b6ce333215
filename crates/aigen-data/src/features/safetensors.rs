//! safetensors feature files: one `(36, D)` tensor per `<scan>_<viewpoint>` key, in f32, f64,
//! f16 or bf16 (converted to f32 on read), memory-mapped so that opening a large file reads
//! only its JSON header.

use super::{
    display_path, feature_error, io_error, missing_key, DimCheck, FeatureFormat, FeatureKey,
    FeatureStore, StoreInfo, StoredDtype, ViewFeatures,
};
use crate::error::{DataError, Result};
use crate::ids::{ScanId, ViewpointId};
use ::safetensors::tensor::{Dtype, SafeTensors};
use memmap2::Mmap;
use std::collections::HashMap;
use std::fs::File;
use std::ops::Range;
use std::path::Path;

#[derive(Debug)]
struct Entry {
    dtype: StoredDtype,
    /// Byte range of the tensor inside the mapped file.
    bytes: Range<usize>,
}

/// A memory-mapped safetensors feature file.
#[derive(Debug)]
pub struct SafetensorsStore {
    source: String,
    map: Mmap,
    dim: usize,
    keys: Vec<FeatureKey>,
    entries: Vec<Entry>,
    by_key: HashMap<FeatureKey, usize>,
}

impl SafetensorsStore {
    /// Open `path` and check every tensor's key, dtype and shape (the header has them all).
    pub fn open(path: &Path, expected_dim: Option<usize>) -> Result<Self> {
        let source = display_path(path);
        let file = File::open(path).map_err(|e| io_error(path, e))?;
        // SAFETY: the map is read-only and private to this store. Like every memory-mapped
        // reader (safetensors' own included) it relies on the file not being truncated or
        // rewritten while open; feature files are written once and then only read.
        let map = unsafe { Mmap::map(&file) }.map_err(|e| io_error(path, e))?;
        let (header_len, metadata) = SafeTensors::read_metadata(&map).map_err(|e| {
            let why = explain_invalid(&map).unwrap_or_else(|| e.to_string());
            DataError::invalid(&source, format!("not a valid safetensors file: {why}"))
        })?;
        let data_start = header_len + 8;
        let mut named: Vec<_> = metadata.tensors().into_iter().collect();
        // The header is a JSON map: order the store by data offset, i.e. the writer's order.
        named.sort_by_key(|(_, info)| info.data_offsets);
        let mut dims = DimCheck::new(&source, expected_dim);
        let mut keys = Vec::with_capacity(named.len());
        let mut entries = Vec::with_capacity(named.len());
        let mut by_key = HashMap::with_capacity(named.len());
        for (name, info) in named {
            let key = FeatureKey::parse(&name).ok_or_else(|| {
                feature_error(&source, &name, "tensor name is not `<scan>_<viewpoint>`")
            })?;
            let dtype = match info.dtype {
                Dtype::F32 => StoredDtype::F32,
                Dtype::F64 => StoredDtype::F64,
                Dtype::F16 => StoredDtype::F16,
                Dtype::BF16 => StoredDtype::BF16,
                other => {
                    return Err(feature_error(
                        &source,
                        &name,
                        format!("dtype {other:?}, expected a float type (F32, F64, F16, BF16)"),
                    ))
                }
            };
            match info.shape[..] {
                [rows, dim] => dims.check(&name, rows, dim)?,
                _ => {
                    return Err(feature_error(
                        &source,
                        &name,
                        format!("shape {:?}, expected [36, D]", info.shape),
                    ))
                }
            }
            let (start, end) = info.data_offsets;
            by_key.insert(key.clone(), keys.len());
            keys.push(key);
            entries.push(Entry {
                dtype,
                bytes: data_start + start..data_start + end,
            });
        }
        let dim = dims.finish()?;
        Ok(Self {
            source,
            map,
            dim,
            keys,
            entries,
            by_key,
        })
    }
}

/// Which tensor of a safetensors file the `safetensors` crate refused, and why: its errors
/// (`TensorInvalidInfo`, `InvalidOffset`) do not say. Reads the header as the format defines
/// it (8-byte little-endian length, then a JSON map of name -> dtype, shape, data_offsets) and
/// checks each entry; `None` when it finds nothing (the caller keeps the crate's message).
pub fn explain_invalid(bytes: &[u8]) -> Option<String> {
    let len = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?) as usize;
    let header = bytes.get(8..8usize.checked_add(len)?)?;
    let data_len = bytes.len() - 8 - len;
    let map: serde_json::Map<String, serde_json::Value> = serde_json::from_slice(header).ok()?;
    for (name, info) in &map {
        if name == "__metadata__" {
            continue;
        }
        let bad = |why: String| Some(format!("tensor `{name}`: {why}"));
        let dtype = info.get("dtype").and_then(|d| d.as_str()).unwrap_or("");
        let size = match dtype {
            "BOOL" | "U8" | "I8" | "F8_E5M2" | "F8_E4M3" => 1,
            "I16" | "U16" | "F16" | "BF16" => 2,
            "I32" | "U32" | "F32" => 4,
            "I64" | "U64" | "F64" => 8,
            other => return bad(format!("unknown dtype `{other}`")),
        };
        let shape: Option<Vec<u64>> = info
            .get("shape")
            .and_then(|s| s.as_array())
            .and_then(|a| a.iter().map(|d| d.as_u64()).collect());
        let Some(shape) = shape else {
            return bad("`shape` is not a list of sizes".into());
        };
        let offsets: Option<Vec<u64>> = info
            .get("data_offsets")
            .and_then(|s| s.as_array())
            .and_then(|a| a.iter().map(|d| d.as_u64()).collect());
        let Some(&[start, end]) = offsets.as_deref() else {
            return bad("`data_offsets` is not [start, end]".into());
        };
        if start > end || end as usize > data_len {
            return bad(format!(
                "data_offsets [{start}, {end}] outside the {data_len} data bytes"
            ));
        }
        let elements = shape.iter().try_fold(1u64, |n, &d| n.checked_mul(d));
        if elements.and_then(|n| n.checked_mul(size)) != Some(end - start) {
            return bad(format!(
                "shape {shape:?} of {dtype} needs {} bytes, data_offsets give {}",
                elements
                    .and_then(|n| n.checked_mul(size))
                    .map_or("too many".into(), |n| n.to_string()),
                end - start
            ));
        }
    }
    None
}

/// Little-endian elements of `bytes` as f32 (f64 is rounded to nearest, as numpy's astype).
fn to_f32(dtype: StoredDtype, bytes: &[u8]) -> Vec<f32> {
    match dtype {
        StoredDtype::F32 => bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
        StoredDtype::F64 => bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32)
            .collect(),
        StoredDtype::F16 => bytes
            .chunks_exact(2)
            .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
            .collect(),
        StoredDtype::BF16 => bytes
            .chunks_exact(2)
            .map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32())
            .collect(),
    }
}

impl FeatureStore for SafetensorsStore {
    fn get(&self, scan: &ScanId, viewpoint: &ViewpointId) -> Result<ViewFeatures> {
        let key = FeatureKey::new(scan.clone(), viewpoint.clone());
        let Some(&i) = self.by_key.get(&key) else {
            return Err(missing_key(&self.source, scan, viewpoint, self.keys.len()));
        };
        let e = &self.entries[i];
        // In range: read_metadata checked that the offsets tile the file's data section.
        let data = to_f32(e.dtype, &self.map[e.bytes.clone()]);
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
        let mut dtypes: Vec<_> = self.entries.iter().map(|e| e.dtype).collect();
        dtypes.sort();
        dtypes.dedup();
        StoreInfo {
            format: FeatureFormat::Safetensors,
            source_name: self.source.clone(),
            count: self.keys.len(),
            dim: self.dim,
            dtypes,
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn invalid_headers_name_the_tensor() {
        let file = |header: &str, data: usize| {
            let mut b = (header.len() as u64).to_le_bytes().to_vec();
            b.extend_from_slice(header.as_bytes());
            b.extend(std::iter::repeat_n(0u8, data));
            b
        };
        let good = r#"{"s_v":{"dtype":"F32","shape":[36,2],"data_offsets":[0,288]}}"#;
        assert_eq!(super::explain_invalid(&file(good, 288)), None);
        for (header, data, says) in [
            (
                r#"{"s_v":{"dtype":"F32","shape":[36,2],"data_offsets":[0,280]}}"#,
                288,
                "needs 288 bytes",
            ),
            (
                r#"{"s_v":{"dtype":"F32","shape":[36,2],"data_offsets":[8,296]}}"#,
                288,
                "outside the 288",
            ),
            (
                r#"{"s_v":{"dtype":"Q4","shape":[36,2],"data_offsets":[0,288]}}"#,
                288,
                "unknown dtype `Q4`",
            ),
            (
                r#"{"s_v":{"dtype":"F32","shape":[-1],"data_offsets":[0,288]}}"#,
                288,
                "`shape`",
            ),
        ] {
            let why = super::explain_invalid(&file(header, data)).unwrap();
            assert!(why.contains("tensor `s_v`") && why.contains(says), "{why}");
        }
        assert_eq!(super::explain_invalid(b"junk"), None);
    }

    use super::*;

    #[test]
    fn conversions_are_exact_where_they_should_be() {
        let f16: Vec<u8> = [0x3c00u16, 0xc000, 0x0001, 0x7c00, 0xfc00]
            .iter()
            .flat_map(|b| b.to_le_bytes())
            .collect();
        let got = to_f32(StoredDtype::F16, &f16);
        assert_eq!(&got[..2], &[1.0, -2.0]);
        assert_eq!(got[2], 2f32.powi(-24), "smallest f16 subnormal");
        assert_eq!(got[3], f32::INFINITY);
        assert_eq!(got[4], f32::NEG_INFINITY);
        let bf16: Vec<u8> = [0x3f80u16, 0xc0a0]
            .iter()
            .flat_map(|b| b.to_le_bytes())
            .collect();
        assert_eq!(to_f32(StoredDtype::BF16, &bf16), vec![1.0, -5.0]);
        let f64s: Vec<u8> = [0.1f64, -3.5]
            .iter()
            .flat_map(|b| b.to_le_bytes())
            .collect();
        assert_eq!(to_f32(StoredDtype::F64, &f64s), vec![0.1f32, -3.5]);
    }

    #[test]
    fn rejects_files_that_are_not_safetensors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.safetensors");
        std::fs::write(&p, b"\x10\0\0\0\0\0\0\0{\"a\":").unwrap();
        let e = SafetensorsStore::open(&p, None).unwrap_err().to_string();
        assert!(e.contains("not a valid safetensors file"), "{e}");
        assert!(e.starts_with(&p.display().to_string()), "{e}");
    }
}
