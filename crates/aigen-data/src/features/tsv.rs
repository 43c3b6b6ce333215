//! Matterport3DSimulator image-feature TSV (`img_features/ResNet-152-imagenet.tsv`).
//!
//! Tab-separated, no header, one line per viewpoint:
//! `scanId, viewpointId, image_w, image_h, vfov, features`, where `features` is base64 (standard
//! alphabet, padded) of `36 x D` little-endian float32 in view-index order; `D` = 2048 for
//! ResNet-152, 512 for CLIP variants. Lines end in `\n` or `\r\n` (Python's csv default).
//!
//! The real file is 4 GB (10,567 lines of 393,216 base64 characters), so [`TsvStore::open`]
//! makes one streaming pass that copies only the five short fields of each line and measures
//! the features field, recording its byte offset; [`FeatureStore::get`] then reads and decodes
//! one field with a positioned read. Because `36 x 4 x D` bytes are always a multiple of 3, a
//! valid field is unpadded base64 of exactly `192 * D` characters: `D` is known (and checked
//! for every line) without decoding. The offsets can be persisted beside the file
//! ([`TsvIndex::File`]) and are reused while the TSV's size and modification time match.

use super::{
    display_path, feature_error, io_error, missing_key, DimCheck, FeatureFormat, FeatureKey,
    FeatureStore, StoreInfo, StoredDtype, ViewFeatures, VIEWS_PER_PANORAMA,
};
use crate::error::{DataError, Result};
use crate::ids::{ScanId, ViewpointId};
use base64::Engine as _;
use std::collections::HashMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

/// Base64 characters per view-row float group: 36 floats x 4 bytes = 144 bytes = 192 chars.
const CHARS_PER_DIM: u64 = (VIEWS_PER_PANORAMA as u64 * 4) / 3 * 4;
/// The five leading fields are short; anything longer means this is not a feature TSV, and the
/// bound keeps a file without tabs from being read into memory.
const MAX_SHORT_FIELD: usize = 4096;
const COLUMNS: [&str; 6] = [
    "scanId",
    "viewpointId",
    "image_w",
    "image_h",
    "vfov",
    "features",
];
const INDEX_MAGIC: &[u8; 12] = b"AIGENTSVIDX\0";
const INDEX_VERSION: u32 = 1;

/// Where the byte-offset index of a TSV lives.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum TsvIndex {
    /// Build it in memory on every open (one streaming pass over the file).
    #[default]
    InMemory,
    /// Reuse the index at this path when it matches the TSV's size and modification time;
    /// otherwise build it and write it there. A failed write is a warning, not an error,
    /// because the TSV often lives on a read-only mount.
    File(PathBuf),
}

impl TsvIndex {
    /// The conventional index path: `<tsv>.aigen-index` beside the file.
    pub fn beside(tsv: &Path) -> Self {
        let mut p = tsv.as_os_str().to_owned();
        p.push(".aigen-index");
        TsvIndex::File(PathBuf::from(p))
    }
}

#[derive(Clone, Debug, PartialEq, Eq)]
struct Entry {
    /// 1-based line number, for error messages.
    line: u64,
    /// Byte offset of the features field.
    offset: u64,
    /// Length of the features field in bytes (without the line end).
    len: u64,
}

/// A feature TSV opened through its byte-offset index.
#[derive(Debug)]
pub struct TsvStore {
    source: String,
    file: File,
    dim: usize,
    keys: Vec<FeatureKey>,
    entries: Vec<Entry>,
    by_key: HashMap<FeatureKey, usize>,
}

impl TsvStore {
    /// Open `path`, indexing it (or loading a matching persisted index) and checking that every
    /// line is `36 x D` with one `D`, equal to `expected_dim` when given.
    pub fn open(path: &Path, expected_dim: Option<usize>, index: &TsvIndex) -> Result<Self> {
        let source = display_path(path);
        let file = File::open(path).map_err(|e| io_error(path, e))?;
        let stamp = FileStamp::of(&file);
        let loaded = match (index, stamp) {
            (TsvIndex::File(ip), Some(stamp)) => load_index(ip, stamp),
            _ => None,
        };
        let (keys, entries, from_disk) = match loaded {
            Some((keys, entries)) => (keys, entries, true),
            None => {
                let (keys, entries) = scan_file(path, &source, &file)?;
                (keys, entries, false)
            }
        };
        let mut dims = DimCheck::new(&source, expected_dim);
        let mut by_key = HashMap::with_capacity(keys.len());
        for (i, (key, e)) in keys.iter().zip(&entries).enumerate() {
            dims.check(
                &key.to_string(),
                VIEWS_PER_PANORAMA,
                (e.len / CHARS_PER_DIM) as usize,
            )?;
            if let Some(j) = by_key.insert(key.clone(), i) {
                let first: &Entry = &entries[j];
                return Err(feature_error(
                    &source,
                    key,
                    format!("line {} repeats the key of line {}", e.line, first.line),
                ));
            }
        }
        let dim = dims.finish()?;
        if let (TsvIndex::File(ip), Some(stamp), false) = (index, stamp, from_disk) {
            if let Err(e) = write_index(ip, stamp, &keys, &entries) {
                tracing::warn!("{}: index not saved: {e}", ip.display());
            }
        }
        Ok(Self {
            source,
            file,
            dim,
            keys,
            entries,
            by_key,
        })
    }

    fn decode(&self, i: usize) -> Result<ViewFeatures> {
        let e = &self.entries[i];
        let key = &self.keys[i];
        let len = usize::try_from(e.len)
            .map_err(|_| feature_error(&self.source, key, "features field too large"))?;
        let mut text = vec![0u8; len];
        read_exact_at(&self.file, &mut text, e.offset).map_err(|err| {
            feature_error(
                &self.source,
                key,
                format!(
                    "line {}: cannot read features at byte {}: {err}",
                    e.line, e.offset
                ),
            )
        })?;
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(&text)
            .map_err(|err| {
                feature_error(
                    &self.source,
                    key,
                    format!("line {}: features are not valid base64: {err}", e.line),
                )
            })?;
        let want = VIEWS_PER_PANORAMA * self.dim * 4;
        if bytes.len() != want {
            return Err(feature_error(
                &self.source,
                key,
                format!(
                    "line {}: features decode to {} bytes, expected 36 x {} x 4 = {want}",
                    e.line,
                    bytes.len(),
                    self.dim
                ),
            ));
        }
        let data = bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        ViewFeatures::new(self.dim, data).map_err(|m| feature_error(&self.source, key, m))
    }
}

impl FeatureStore for TsvStore {
    fn get(&self, scan: &ScanId, viewpoint: &ViewpointId) -> Result<ViewFeatures> {
        let key = FeatureKey::new(scan.clone(), viewpoint.clone());
        match self.by_key.get(&key) {
            Some(&i) => self.decode(i),
            None => Err(missing_key(&self.source, scan, viewpoint, self.keys.len())),
        }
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
        StoreInfo {
            format: FeatureFormat::Tsv,
            source_name: self.source.clone(),
            count: self.keys.len(),
            dim: self.dim,
            dtypes: vec![StoredDtype::F32],
        }
    }
}

/// How a field ended.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum End {
    Tab,
    Newline,
    Eof,
}

/// The one streaming pass: keys and feature-field offsets of every line.
fn scan_file(path: &Path, source: &str, file: &File) -> Result<(Vec<FeatureKey>, Vec<Entry>)> {
    let mut reader = BufReader::with_capacity(1 << 20, file);
    let mut pos: u64 = 0;
    let mut line: u64 = 0;
    let mut keys = Vec::new();
    let mut entries = Vec::new();
    let mut fields: Vec<Vec<u8>> = vec![Vec::new(); 5];
    let io = |e| io_error(path, e);
    loop {
        if reader.fill_buf().map_err(io)?.is_empty() {
            break;
        }
        line += 1;
        let record = || format!("line {line}");
        for (i, field) in fields.iter_mut().enumerate() {
            field.clear();
            let end = read_short_field(&mut reader, &mut pos, field).map_err(io)?;
            let Some(end) = end else {
                return Err(DataError::field(
                    path,
                    record(),
                    COLUMNS[i],
                    format!("longer than {MAX_SHORT_FIELD} bytes: not a feature TSV"),
                ));
            };
            if end != End::Tab {
                let message = if i == 0 && field.is_empty() && end == End::Newline {
                    "empty line".to_owned()
                } else {
                    format!(
                        "line has {} columns, expected 6 ({})",
                        i + 1,
                        COLUMNS.join(", ")
                    )
                };
                return Err(DataError::field(path, record(), COLUMNS[i], message));
            }
        }
        let text = |i: usize| -> Result<&str> {
            std::str::from_utf8(&fields[i])
                .map_err(|_| DataError::field(path, record(), COLUMNS[i], "not valid UTF-8"))
        };
        let (scan, viewpoint) = (text(0)?, text(1)?);
        if scan.is_empty() || viewpoint.is_empty() {
            let i = if scan.is_empty() { 0 } else { 1 };
            return Err(DataError::field(path, record(), COLUMNS[i], "empty"));
        }
        let key = FeatureKey::new(scan, viewpoint);
        for (i, column) in COLUMNS.iter().enumerate().take(5).skip(2) {
            let t = text(i)?;
            if t.trim().parse::<f64>().is_err() {
                return Err(feature_error(
                    source,
                    &key,
                    format!("line {line}: field `{column}` is `{t}`, not a number"),
                ));
            }
        }
        let offset = pos;
        let len = measure_last_field(&mut reader, &mut pos).map_err(io)?;
        let Some(len) = len else {
            return Err(feature_error(
                source,
                &key,
                format!("line {line}: more than 6 columns ({})", COLUMNS.join(", ")),
            ));
        };
        if len == 0 || len % CHARS_PER_DIM != 0 {
            return Err(feature_error(
                source,
                &key,
                format!(
                    "line {line}: features field has {len} base64 characters, which cannot \
                     decode to 36 x D float32 (needs 192 x D characters)"
                ),
            ));
        }
        keys.push(key);
        entries.push(Entry { line, offset, len });
    }
    Ok((keys, entries))
}

/// Append bytes up to the next tab or newline into `out` (which is consumed but not stored).
/// `None` when the field exceeds [`MAX_SHORT_FIELD`].
fn read_short_field<R: BufRead>(
    r: &mut R,
    pos: &mut u64,
    out: &mut Vec<u8>,
) -> std::io::Result<Option<End>> {
    loop {
        let buf = r.fill_buf()?;
        if buf.is_empty() {
            return Ok(Some(End::Eof));
        }
        let (take, end) = match memchr::memchr2(b'\t', b'\n', buf) {
            Some(i) => (
                i,
                Some(if buf[i] == b'\t' {
                    End::Tab
                } else {
                    End::Newline
                }),
            ),
            None => (buf.len(), None),
        };
        if out.len() + take > MAX_SHORT_FIELD {
            return Ok(None);
        }
        out.extend_from_slice(&buf[..take]);
        let consumed = take + usize::from(end.is_some());
        r.consume(consumed);
        *pos += consumed as u64;
        if let Some(end) = end {
            return Ok(Some(end));
        }
    }
}

/// Skip over the last field without copying it; its length without a trailing `\r`.
/// `None` when another tab follows (too many columns).
fn measure_last_field<R: BufRead>(r: &mut R, pos: &mut u64) -> std::io::Result<Option<u64>> {
    let mut len: u64 = 0;
    let mut last = 0u8;
    loop {
        let buf = r.fill_buf()?;
        if buf.is_empty() {
            break;
        }
        match memchr::memchr2(b'\t', b'\n', buf) {
            Some(i) if buf[i] == b'\t' => return Ok(None),
            Some(i) => {
                if i > 0 {
                    last = buf[i - 1];
                }
                len += i as u64;
                r.consume(i + 1);
                *pos += i as u64 + 1;
                break;
            }
            None => {
                let n = buf.len();
                last = buf[n - 1];
                len += n as u64;
                r.consume(n);
                *pos += n as u64;
            }
        }
    }
    if last == b'\r' && len > 0 {
        len -= 1;
    }
    Ok(Some(len))
}

#[cfg(unix)]
fn read_exact_at(file: &File, buf: &mut [u8], offset: u64) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::read_exact_at(file, buf, offset)
}

#[cfg(windows)]
fn read_exact_at(file: &File, mut buf: &mut [u8], mut offset: u64) -> std::io::Result<()> {
    use std::os::windows::fs::FileExt;
    while !buf.is_empty() {
        match file.seek_read(buf, offset) {
            Ok(0) => return Err(std::io::ErrorKind::UnexpectedEof.into()),
            Ok(n) => {
                buf = &mut buf[n..];
                offset += n as u64;
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

/// What a persisted index must match to be reused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct FileStamp {
    len: u64,
    mtime_ns: u128,
}

impl FileStamp {
    fn of(file: &File) -> Option<Self> {
        let meta = file.metadata().ok()?;
        let mtime_ns = meta
            .modified()
            .ok()?
            .duration_since(UNIX_EPOCH)
            .ok()?
            .as_nanos();
        Some(Self {
            len: meta.len(),
            mtime_ns,
        })
    }
}

/// Layout (little-endian): magic, version u32, TSV length u64, mtime ns u128, count u64, then
/// per entry line u64, offset u64, len u64, scan (u32 length + bytes), viewpoint (likewise).
fn write_index(
    path: &Path,
    stamp: FileStamp,
    keys: &[FeatureKey],
    entries: &[Entry],
) -> std::io::Result<()> {
    let mut out = Vec::with_capacity(64 + keys.len() * 80);
    out.extend_from_slice(INDEX_MAGIC);
    out.extend_from_slice(&INDEX_VERSION.to_le_bytes());
    out.extend_from_slice(&stamp.len.to_le_bytes());
    out.extend_from_slice(&stamp.mtime_ns.to_le_bytes());
    out.extend_from_slice(&(keys.len() as u64).to_le_bytes());
    for (k, e) in keys.iter().zip(entries) {
        for v in [e.line, e.offset, e.len] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for s in [k.scan.as_str(), k.viewpoint.as_str()] {
            out.extend_from_slice(&(s.len() as u32).to_le_bytes());
            out.extend_from_slice(s.as_bytes());
        }
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".tmp{}", std::process::id()));
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, &out)?;
    std::fs::rename(&tmp, path).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

/// The persisted index, if it exists, parses completely and matches `stamp`; any doubt means
/// `None`, and the caller rebuilds.
fn load_index(path: &Path, stamp: FileStamp) -> Option<(Vec<FeatureKey>, Vec<Entry>)> {
    let mut bytes = Vec::new();
    File::open(path).ok()?.read_to_end(&mut bytes).ok()?;
    let mut c = Cursor {
        bytes: &bytes,
        at: 0,
    };
    if c.take(INDEX_MAGIC.len())? != INDEX_MAGIC
        || c.u32()? != INDEX_VERSION
        || c.u64()? != stamp.len
        || c.u128()? != stamp.mtime_ns
    {
        tracing::info!("{}: stale or foreign index, rebuilding", path.display());
        return None;
    }
    let count = usize::try_from(c.u64()?).ok()?;
    // Each entry takes at least 32 bytes: bound the allocation by the file, not the header.
    if count > bytes.len() / 32 {
        return None;
    }
    let mut keys = Vec::with_capacity(count);
    let mut entries = Vec::with_capacity(count);
    for _ in 0..count {
        let (line, offset, len) = (c.u64()?, c.u64()?, c.u64()?);
        if offset.checked_add(len)? > stamp.len {
            return None;
        }
        let scan = c.string()?;
        let viewpoint = c.string()?;
        keys.push(FeatureKey::new(scan, viewpoint));
        entries.push(Entry { line, offset, len });
    }
    (c.at == bytes.len()).then_some((keys, entries))
}

struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let s = self.bytes.get(self.at..self.at.checked_add(n)?)?;
        self.at += n;
        Some(s)
    }
    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }
    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    fn u128(&mut self) -> Option<u128> {
        Some(u128::from_le_bytes(self.take(16)?.try_into().ok()?))
    }
    fn string(&mut self) -> Option<String> {
        let n = self.u32()? as usize;
        String::from_utf8(self.take(n)?.to_vec()).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    /// A line as Matterport3DSimulator writes it.
    fn line(scan: &str, vp: &str, values: &[f32], end: &str) -> String {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let b64 = base64::engine::general_purpose::STANDARD.encode(bytes);
        format!("{scan}\t{vp}\t640\t480\t60\t{b64}{end}")
    }

    fn values(dim: usize, salt: f32) -> Vec<f32> {
        (0..36 * dim).map(|i| i as f32 * 0.5 - salt).collect()
    }

    fn write(dir: &tempfile::TempDir, name: &str, text: &str) -> PathBuf {
        let p = dir.path().join(name);
        std::fs::File::create(&p)
            .unwrap()
            .write_all(text.as_bytes())
            .unwrap();
        p
    }

    fn err(path: &Path, expected: Option<usize>) -> String {
        TsvStore::open(path, expected, &TsvIndex::InMemory)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn reads_crlf_lf_and_missing_final_newline() {
        let dir = tempfile::tempdir().unwrap();
        let text = line("S1", "a", &values(3, 1.0), "\r\n")
            + &line("S1", "b", &values(3, 2.0), "\n")
            + &line("S2", "c", &values(3, 3.0), "");
        let p = write(&dir, "f.tsv", &text);
        let s = TsvStore::open(&p, Some(3), &TsvIndex::InMemory).unwrap();
        assert_eq!(s.dim(), 3);
        assert_eq!(s.len(), 3);
        assert_eq!(s.keys()[2], FeatureKey::new("S2", "c"));
        for (vp, salt) in [("a", 1.0), ("b", 2.0), ("c", 3.0)] {
            let scan = if vp == "c" { "S2" } else { "S1" };
            let f = s.get(&scan.into(), &vp.into()).unwrap();
            assert_eq!(f.as_slice(), &values(3, salt)[..]);
        }
        assert!(s.contains(&"S1".into(), &"b".into()));
        assert!(!s.contains(&"S2".into(), &"a".into()));
        let e = s.get(&"S2".into(), &"a".into()).unwrap_err().to_string();
        assert!(
            e.contains("key `S2_a`: not in this feature store (3 keys)"),
            "{e}"
        );
    }

    #[test]
    fn rejects_each_malformed_line() {
        let dir = tempfile::tempdir().unwrap();
        let good = line("S1", "a", &values(2, 0.0), "\n");
        let cases: Vec<(String, &str)> = vec![
            (good.clone() + "\n", "line 2: field `scanId`: empty line"),
            (
                good.clone() + "S1\tb\t640\n",
                "line 2: field `image_w`: line has 3 columns",
            ),
            (
                good.clone() + &line("S1", "b", &values(2, 0.0), "\tx\n"),
                "key `S1_b`: line 2: more than 6 columns",
            ),
            (
                good.clone() + &line("S1", "a", &values(2, 0.0), "\n"),
                "key `S1_a`: line 2 repeats the key of line 1",
            ),
            (
                good.clone() + &line("S1", "b", &values(3, 0.0), "\n"),
                "key `S1_b`: feature width 3 differs from 2",
            ),
            (
                good.clone() + &line("S1", "b", &values(2, 0.0)[..71], "\n"),
                "key `S1_b`: line 2: features field has",
            ),
            (
                good.clone() + "S1\tb\t640\t480\tsixty\tAAAA\n",
                "key `S1_b`: line 2: field `vfov` is `sixty`, not a number",
            ),
            (
                good.clone() + "\tb\t640\t480\t60\tAAAA\n",
                "line 2: field `scanId`: empty",
            ),
            (
                format!("S1\t{}\t1\n", "v".repeat(5000)),
                "line 1: field `viewpointId`: longer than 4096",
            ),
            (String::new(), "feature file has no entries"),
        ];
        for (i, (text, want)) in cases.iter().enumerate() {
            let p = write(&dir, &format!("bad{i}.tsv"), text);
            let e = err(&p, None);
            assert!(e.contains(want), "case {i}: {e}");
            assert!(
                e.starts_with(&p.display().to_string()),
                "case {i} names the file: {e}"
            );
        }
        let p = write(&dir, "good.tsv", &good);
        let e = err(&p, Some(4));
        assert!(e.contains("key `S1_a`: feature width 2, expected 4"), "{e}");
    }

    #[test]
    fn bad_base64_is_an_error_at_get() {
        let dir = tempfile::tempdir().unwrap();
        // Right length (192 chars = D 1), wrong alphabet.
        let bad = format!("S1\ta\t640\t480\t60\t{}*\n", "A".repeat(191));
        // Right length with padding: decodes to 143 bytes.
        let padded = format!("S1\tb\t640\t480\t60\t{}=\n", "A".repeat(191));
        let p = write(&dir, "b.tsv", &(bad + &padded));
        let s = TsvStore::open(&p, Some(1), &TsvIndex::InMemory).unwrap();
        let e = s.get(&"S1".into(), &"a".into()).unwrap_err().to_string();
        assert!(
            e.contains("key `S1_a`: line 1: features are not valid base64"),
            "{e}"
        );
        let e = s.get(&"S1".into(), &"b".into()).unwrap_err().to_string();
        assert!(
            e.contains("key `S1_b`: line 2: features decode to 143 bytes"),
            "{e}"
        );
    }

    #[test]
    fn persisted_index_is_reused_and_invalidated() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(
            &dir,
            "f.tsv",
            &(line("S1", "a", &values(2, 0.0), "\n") + &line("S1", "b", &values(2, 1.0), "\n")),
        );
        let index = TsvIndex::beside(&p);
        let TsvIndex::File(ip) = &index else {
            unreachable!()
        };
        let s = TsvStore::open(&p, None, &index).unwrap();
        assert!(ip.exists());
        let stamp = FileStamp::of(&File::open(&p).unwrap()).unwrap();
        let (keys, entries) = load_index(ip, stamp).expect("index loads");
        assert_eq!(keys, s.keys);
        assert_eq!(entries, s.entries);
        let again = TsvStore::open(&p, None, &index).unwrap();
        assert_eq!(
            again.get(&"S1".into(), &"b".into()).unwrap().as_slice(),
            &values(2, 1.0)[..]
        );
        // A different file length invalidates it; a truncated index is ignored.
        assert!(load_index(
            ip,
            FileStamp {
                len: stamp.len + 1,
                ..stamp
            }
        )
        .is_none());
        let bytes = std::fs::read(ip).unwrap();
        std::fs::write(ip, &bytes[..bytes.len() - 1]).unwrap();
        assert!(load_index(ip, stamp).is_none());
        let rebuilt = TsvStore::open(&p, None, &index).unwrap();
        assert_eq!(rebuilt.len(), 2);
        assert_eq!(std::fs::read(ip).unwrap(), bytes, "rebuilt index rewritten");
        // An unwritable location only warns.
        let nowhere = TsvIndex::File(dir.path().join("missing-dir/x.idx"));
        assert_eq!(TsvStore::open(&p, None, &nowhere).unwrap().len(), 2);
    }
}
