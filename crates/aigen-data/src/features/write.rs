//! Writers for the three feature-file layouts the stores of this module read, so that features
//! extracted here open in [`super::open_store`] and in the Python code the layouts come from.
//!
//! A [`FeatureWriter`] is created with the full, ordered key list and the width `D`, takes one
//! `36 x D` entry per key in that order, and writes to a temp file beside the target that only
//! [`FeatureWriter::finish`] fsyncs and renames into place: a crash never leaves a truncated file
//! under the final name. Entries stream to disk (the safetensors header is computable up front
//! because every entry has the same size), so memory stays at one entry whatever the count.
//!
//! - TSV: Matterport3DSimulator's rows `scanId, viewpointId, image_w, image_h, vfov, features`
//!   (base64 of little-endian float32, `\n` line ends), see [`super::tsv`].
//! - HDF5: one float32 `(36, D)` dataset per `<scan>_<viewpoint>` key in the root group with
//!   HAMT's attributes `scanId, viewpointId, image_w, image_h, vfov` (needs the `hdf5` feature).
//! - safetensors: one F32 `(36, D)` tensor per key, in key order, `{"format": "pt"}` metadata.

use super::{FeatureFormat, FeatureKey, ViewFeatures, VIEWS_PER_PANORAMA};
use crate::error::{DataError, Result};
use base64::Engine as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The camera of the views, recorded in TSV rows and HDF5 attributes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewGeometry {
    pub image_w: u32,
    pub image_h: u32,
    /// Vertical field of view in degrees.
    pub vfov: f64,
}

impl ViewGeometry {
    /// The Matterport3D simulator's discretised views: 640x480, 60 degrees vertical.
    pub const MATTERPORT: ViewGeometry = ViewGeometry {
        image_w: 640,
        image_h: 480,
        vfov: 60.0,
    };
}

/// One TSV row (without its line end). `vfov` prints as `60` for 60.0, as the simulator's
/// integer constant does.
pub fn tsv_line(key: &FeatureKey, geometry: &ViewGeometry, features: &ViewFeatures) -> String {
    let mut bytes = Vec::with_capacity(features.as_slice().len() * 4);
    for v in features.as_slice() {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    format!(
        "{}\t{}\t{}\t{}\t{}\t{}",
        key.scan,
        key.viewpoint,
        geometry.image_w,
        geometry.image_h,
        geometry.vfov,
        base64::engine::general_purpose::STANDARD.encode(bytes)
    )
}

/// Parses one row written by [`tsv_line`] (or the simulator). `source` and `line` name it in
/// errors.
pub fn parse_tsv_line(source: &str, line: usize, text: &str) -> Result<(FeatureKey, ViewFeatures)> {
    let text = text.trim_end_matches(['\r', '\n']);
    let fields: Vec<&str> = text.split('\t').collect();
    let bad = |key: String, m: String| DataError::Feature {
        source_name: source.to_owned(),
        key,
        message: format!("line {line}: {m}"),
    };
    if fields.len() != 6 {
        return Err(bad(
            "?".into(),
            format!("{} tab-separated fields, expected 6", fields.len()),
        ));
    }
    let key = FeatureKey::new(fields[0], fields[1]);
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(fields[5])
        .map_err(|e| bad(key.to_string(), format!("features: invalid base64: {e}")))?;
    if bytes.len() % (4 * VIEWS_PER_PANORAMA) != 0 {
        return Err(bad(
            key.to_string(),
            format!("features: {} bytes is not 36 x D float32", bytes.len()),
        ));
    }
    let values: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    let dim = values.len() / VIEWS_PER_PANORAMA;
    let features = ViewFeatures::new(dim, values).map_err(|m| bad(key.to_string(), m))?;
    Ok((key, features))
}

enum Sink {
    Stream(BufWriter<File>),
    #[cfg(feature = "hdf5")]
    Hdf5(Box<hdf5_pure::File>),
}

/// A feature file being written; see the module doc.
pub struct FeatureWriter {
    path: PathBuf,
    tmp: PathBuf,
    format: FeatureFormat,
    geometry: ViewGeometry,
    keys: Vec<FeatureKey>,
    dim: usize,
    written: usize,
    sink: Option<Sink>,
}

/// How many HDF5 datasets are staged between commits (bounds memory, amortises metadata writes).
#[cfg(feature = "hdf5")]
const HDF5_COMMIT_EVERY: usize = 64;

impl FeatureWriter {
    /// Starts writing `keys` (in this order, no repeats), each `36 x dim`, to `path`.
    pub fn create(
        path: &Path,
        format: FeatureFormat,
        geometry: ViewGeometry,
        keys: Vec<FeatureKey>,
        dim: usize,
    ) -> Result<Self> {
        let source = path.display().to_string();
        if dim == 0 {
            return Err(DataError::invalid(source, "feature width D is 0"));
        }
        let mut seen = std::collections::HashSet::with_capacity(keys.len());
        if let Some(k) = keys.iter().find(|k| !seen.insert(*k)) {
            return Err(DataError::Feature {
                source_name: source,
                key: k.to_string(),
                message: "appears twice in the key list".into(),
            });
        }
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(format!(".{}.tmp", std::process::id()));
        let tmp = PathBuf::from(tmp);
        let werr = |e| DataError::Write {
            path: tmp.clone(),
            source: e,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(werr)?;
        }
        let sink = match format {
            FeatureFormat::Tsv => Sink::Stream(BufWriter::new(File::create(&tmp).map_err(werr)?)),
            FeatureFormat::Safetensors => {
                let mut w = BufWriter::new(File::create(&tmp).map_err(werr)?);
                let header = safetensors_header(&keys, dim);
                w.write_all(&(header.len() as u64).to_le_bytes())
                    .and_then(|_| w.write_all(header.as_bytes()))
                    .map_err(werr)?;
                Sink::Stream(w)
            }
            FeatureFormat::Hdf5 => hdf5_create(&tmp)?,
            FeatureFormat::Synthetic => {
                return Err(DataError::invalid(
                    source,
                    "the synthetic store cannot be written to a file",
                ))
            }
        };
        Ok(FeatureWriter {
            path: path.to_owned(),
            tmp,
            format,
            geometry,
            keys,
            dim,
            written: 0,
            sink: Some(sink),
        })
    }

    /// The key the next [`push`](Self::push) must carry, or `None` when all are written.
    pub fn next_key(&self) -> Option<&FeatureKey> {
        self.keys.get(self.written)
    }

    /// Writes the next entry; its key and width must be the expected ones.
    pub fn push(&mut self, key: &FeatureKey, features: &ViewFeatures) -> Result<()> {
        let source = self.path.display().to_string();
        let fail = |m: String| DataError::Feature {
            source_name: source.clone(),
            key: key.to_string(),
            message: m,
        };
        match self.keys.get(self.written) {
            Some(k) if k == key => {}
            Some(k) => return Err(fail(format!("written out of order: expected `{k}` next"))),
            None => return Err(fail("more entries than declared keys".into())),
        }
        if features.dim() != self.dim {
            return Err(fail(format!(
                "feature width {}, the file holds {}",
                features.dim(),
                self.dim
            )));
        }
        let werr = |e| DataError::Write {
            path: self.tmp.clone(),
            source: e,
        };
        match self.sink.as_mut().expect("sink present until finish") {
            Sink::Stream(w) => match self.format {
                FeatureFormat::Tsv => {
                    let line = tsv_line(key, &self.geometry, features);
                    w.write_all(line.as_bytes())
                        .and_then(|_| w.write_all(b"\n"))
                        .map_err(werr)?;
                }
                _ => {
                    let mut bytes = Vec::with_capacity(features.as_slice().len() * 4);
                    for v in features.as_slice() {
                        bytes.extend_from_slice(&v.to_le_bytes());
                    }
                    w.write_all(&bytes).map_err(werr)?;
                }
            },
            #[cfg(feature = "hdf5")]
            Sink::Hdf5(file) => {
                hdf5_push(file, &self.tmp, key, &self.geometry, features)?;
                if self.written % HDF5_COMMIT_EVERY == HDF5_COMMIT_EVERY - 1 {
                    file.commit().map_err(|e| hdf5_error(&self.tmp, e))?;
                }
            }
        }
        self.written += 1;
        Ok(())
    }

    /// Checks that every declared key was written, makes the file durable and renames it into
    /// place. Without this the temp file is removed and the target is untouched.
    pub fn finish(mut self) -> Result<PathBuf> {
        if self.written != self.keys.len() {
            return Err(DataError::invalid(
                self.path.display().to_string(),
                format!(
                    "{} of {} entries written (next `{}`)",
                    self.written,
                    self.keys.len(),
                    self.keys[self.written]
                ),
            ));
        }
        let werr = |e| DataError::Write {
            path: self.tmp.clone(),
            source: e,
        };
        match self.sink.take().expect("sink present until finish") {
            Sink::Stream(w) => {
                let f = w.into_inner().map_err(|e| werr(e.into_error()))?;
                f.sync_all().map_err(werr)?;
            }
            #[cfg(feature = "hdf5")]
            Sink::Hdf5(file) => {
                file.commit().map_err(|e| hdf5_error(&self.tmp, e))?;
                file.close().map_err(|e| hdf5_error(&self.tmp, e))?;
                File::open(&self.tmp)
                    .and_then(|f| f.sync_all())
                    .map_err(werr)?;
            }
        }
        std::fs::rename(&self.tmp, &self.path).map_err(|e| DataError::Write {
            path: self.path.clone(),
            source: e,
        })?;
        Ok(self.path.clone())
    }
}

impl Drop for FeatureWriter {
    fn drop(&mut self) {
        if self.sink.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// The safetensors header for `keys` in order, each F32 `[36, dim]`, padded with spaces to a
/// multiple of 8 bytes as the reference serializer does.
fn safetensors_header(keys: &[FeatureKey], dim: usize) -> String {
    let size = VIEWS_PER_PANORAMA * dim * 4;
    let mut map = serde_json::Map::new();
    map.insert("__metadata__".into(), serde_json::json!({ "format": "pt" }));
    for (i, k) in keys.iter().enumerate() {
        map.insert(
            k.to_string(),
            serde_json::json!({
                "dtype": "F32",
                "shape": [VIEWS_PER_PANORAMA, dim],
                "data_offsets": [i * size, (i + 1) * size],
            }),
        );
    }
    let mut header = serde_json::Value::Object(map).to_string();
    let pad = (8 - header.len() % 8) % 8;
    header.extend(std::iter::repeat_n(' ', pad));
    header
}

#[cfg(feature = "hdf5")]
fn hdf5_error(path: &Path, e: hdf5_pure::Error) -> DataError {
    DataError::invalid(
        path.display().to_string(),
        format!("cannot write HDF5: {e}"),
    )
}

#[cfg(feature = "hdf5")]
fn hdf5_create(tmp: &Path) -> Result<Sink> {
    let file = hdf5_pure::File::create(tmp).map_err(|e| hdf5_error(tmp, e))?;
    Ok(Sink::Hdf5(Box::new(file)))
}

#[cfg(not(feature = "hdf5"))]
fn hdf5_create(tmp: &Path) -> Result<Sink> {
    Err(DataError::invalid(
        tmp.display().to_string(),
        "HDF5 output needs aigen-data built with the `hdf5` feature",
    ))
}

#[cfg(feature = "hdf5")]
fn hdf5_push(
    file: &hdf5_pure::File,
    tmp: &Path,
    key: &FeatureKey,
    geometry: &ViewGeometry,
    features: &ViewFeatures,
) -> Result<()> {
    use hdf5_pure::AttrValue;
    let dim = features.dim() as u64;
    file.root()
        .create_dataset(&key.to_string(), |b| {
            b.with_f32_data(features.as_slice())
                .with_shape(&[VIEWS_PER_PANORAMA as u64, dim])
                .set_attr("scanId", AttrValue::AsciiString(key.scan.to_string()))
                .set_attr(
                    "viewpointId",
                    AttrValue::AsciiString(key.viewpoint.to_string()),
                )
                .set_attr("image_w", AttrValue::I64(geometry.image_w as i64))
                .set_attr("image_h", AttrValue::I64(geometry.image_h as i64))
                .set_attr("vfov", AttrValue::F64(geometry.vfov));
        })
        .map_err(|e| hdf5_error(tmp, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::{open_store, OpenOptions};

    fn entries(dim: usize) -> Vec<(FeatureKey, ViewFeatures)> {
        ["aaa_v1", "aaa_v0", "bbb_v2"]
            .iter()
            .enumerate()
            .map(|(i, k)| {
                let data = (0..36 * dim)
                    .map(|j| (i * 1000 + j) as f32 * 0.25 - 7.0)
                    .collect();
                (
                    FeatureKey::parse(k).unwrap(),
                    ViewFeatures::new(dim, data).unwrap(),
                )
            })
            .collect()
    }

    fn write(path: &Path, format: FeatureFormat, e: &[(FeatureKey, ViewFeatures)]) {
        let keys = e.iter().map(|(k, _)| k.clone()).collect();
        let mut w =
            FeatureWriter::create(path, format, ViewGeometry::MATTERPORT, keys, e[0].1.dim())
                .unwrap();
        for (k, f) in e {
            w.push(k, f).unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn written_files_open_in_the_stores() {
        let dir = tempfile::tempdir().unwrap();
        let e = entries(5);
        let mut formats = vec![("x.tsv", FeatureFormat::Tsv)];
        formats.push(("x.safetensors", FeatureFormat::Safetensors));
        if cfg!(feature = "hdf5") {
            formats.push(("x.hdf5", FeatureFormat::Hdf5));
        }
        for (name, format) in formats {
            let path = dir.path().join(name);
            write(&path, format, &e);
            let store = open_store(&path, &OpenOptions::default()).unwrap();
            assert_eq!(store.dim(), 5, "{name}");
            let keys: Vec<_> = e.iter().map(|(k, _)| k.clone()).collect();
            assert_eq!(store.keys(), &keys[..], "{name}");
            for (k, f) in &e {
                assert_eq!(&store.get_key(k).unwrap(), f, "{name} {k}");
            }
            // No temp file is left beside the output.
            let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
            assert!(names.iter().all(|n| !n
                .as_ref()
                .unwrap()
                .path()
                .to_string_lossy()
                .ends_with(".tmp")));
        }
        let text = std::fs::read_to_string(dir.path().join("x.tsv")).unwrap();
        let first = text.lines().next().unwrap();
        assert!(first.starts_with("aaa\tv1\t640\t480\t60\t"), "{first}");
        let (k, f) = parse_tsv_line("x.tsv", 1, first).unwrap();
        assert_eq!((k, f), e[0].clone());
    }

    /// More entries than one HDF5 commit batch: the staged commits in between lose nothing.
    #[cfg(feature = "hdf5")]
    #[test]
    fn hdf5_across_commit_batches() {
        let dir = tempfile::tempdir().unwrap();
        let e: Vec<_> = (0..HDF5_COMMIT_EVERY * 2 + 3)
            .map(|i| {
                let data = (0..72).map(|j| (i * 72 + j) as f32).collect();
                (
                    FeatureKey::new("scan", format!("vp{i:03}")),
                    ViewFeatures::new(2, data).unwrap(),
                )
            })
            .collect();
        let path = dir.path().join("many.hdf5");
        write(&path, FeatureFormat::Hdf5, &e);
        let store = open_store(&path, &OpenOptions::default()).unwrap();
        assert_eq!(store.len(), e.len());
        for (k, f) in &e {
            assert_eq!(&store.get_key(k).unwrap(), f, "{k}");
        }
    }

    #[test]
    fn wrong_order_width_and_count_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("y.tsv");
        let e = entries(3);
        let keys: Vec<_> = e.iter().map(|(k, _)| k.clone()).collect();
        let mut w = FeatureWriter::create(
            &path,
            FeatureFormat::Tsv,
            ViewGeometry::MATTERPORT,
            keys.clone(),
            3,
        )
        .unwrap();
        let msg = w.push(&e[1].0, &e[1].1).unwrap_err().to_string();
        assert!(
            msg.contains("`aaa_v0`") && msg.contains("expected `aaa_v1`"),
            "{msg}"
        );
        let narrow = ViewFeatures::new(2, vec![0.0; 72]).unwrap();
        let msg = w.push(&e[0].0, &narrow).unwrap_err().to_string();
        assert!(msg.contains("feature width 2"), "{msg}");
        w.push(&e[0].0, &e[0].1).unwrap();
        let msg = w.finish().unwrap_err().to_string();
        assert!(
            msg.contains("1 of 3 entries") && msg.contains("aaa_v0"),
            "{msg}"
        );
        assert!(!path.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        let mut dup = keys.clone();
        dup.push(keys[0].clone());
        let msg =
            FeatureWriter::create(&path, FeatureFormat::Tsv, ViewGeometry::MATTERPORT, dup, 3)
                .err()
                .unwrap()
                .to_string();
        assert!(msg.contains("appears twice"), "{msg}");
        let msg = parse_tsv_line("z.tsv", 4, "a\tb\t1\t2\t3\t!!!")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("z.tsv: key `a_b`: line 4"), "{msg}");
    }
}
