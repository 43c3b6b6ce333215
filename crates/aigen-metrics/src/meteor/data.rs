//! METEOR's resources, read from the user's own copies: `meteor-1.5.jar` (a zip holding the
//! function words, non-breaking prefixes and WordNet synonym tables) and `paraphrase-en.gz`.
//!
//! The paraphrase table is 5.3 M pairs (270 MB of text behind 62 MB of gzip): inflating it alone
//! takes longer than scoring. The first load therefore writes a binary copy (word ids) to a cache
//! directory, grouped by the phrase's first word, and every load reads only the groups of the
//! words being scored and keeps the pairs whose words all occur in that text, since no other
//! pair can ever match.

use super::normalize::{parse_prefixes, Prefix, JAVA_DELIMS};
use crate::fxhash::FxHashMap;
use flate2::read::{DeflateDecoder, GzDecoder};
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};

/// Why the METEOR data could not be used.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    Format { path: PathBuf, message: String },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> DataError + '_ {
    move |source| DataError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Reads named entries of a zip archive (stored or deflated), enough for the jar's resources.
pub fn read_zip_entries(
    path: &Path,
    names: &[&str],
) -> Result<HashMap<String, Vec<u8>>, DataError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let bad = |message: &str| DataError::Format {
        path: path.to_path_buf(),
        message: format!("not a readable zip/jar: {message}"),
    };
    let u16_at = |o: usize| -> Result<usize, DataError> {
        bytes
            .get(o..o + 2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]) as usize)
            .ok_or_else(|| bad("truncated"))
    };
    let u32_at = |o: usize| -> Result<usize, DataError> {
        bytes
            .get(o..o + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
            .ok_or_else(|| bad("truncated"))
    };
    let tail_start = bytes.len().saturating_sub(65_557);
    let eocd = (tail_start..bytes.len().saturating_sub(21))
        .rev()
        .find(|&i| bytes[i..i + 4] == [0x50, 0x4b, 0x05, 0x06])
        .ok_or_else(|| bad("no end of central directory"))?;
    let count = u16_at(eocd + 10)?;
    let mut at = u32_at(eocd + 16)?;
    let mut out = HashMap::new();
    for _ in 0..count {
        if u32_at(at)? != 0x0201_4b50 {
            return Err(bad("bad central directory entry"));
        }
        let method = u16_at(at + 10)?;
        let csize = u32_at(at + 20)?;
        let usize_ = u32_at(at + 24)?;
        let (nlen, elen, clen) = (u16_at(at + 28)?, u16_at(at + 30)?, u16_at(at + 32)?);
        let local = u32_at(at + 42)?;
        let name = String::from_utf8_lossy(
            bytes
                .get(at + 46..at + 46 + nlen)
                .ok_or_else(|| bad("truncated"))?,
        )
        .into_owned();
        at += 46 + nlen + elen + clen;
        if !names.contains(&name.as_str()) {
            continue;
        }
        let data_start = local + 30 + u16_at(local + 26)? + u16_at(local + 28)?;
        let raw = bytes
            .get(data_start..data_start + csize)
            .ok_or_else(|| bad("truncated entry"))?;
        let data = match method {
            0 => raw.to_vec(),
            8 => {
                let mut v = Vec::with_capacity(usize_);
                DeflateDecoder::new(raw)
                    .read_to_end(&mut v)
                    .map_err(io_err(path))?;
                v
            }
            m => return Err(bad(&format!("entry {name} uses compression method {m}"))),
        };
        out.insert(name, data);
    }
    for n in names {
        if !out.contains_key(*n) {
            return Err(DataError::Format {
                path: path.to_path_buf(),
                message: format!("has no `{n}` (is it meteor-1.5.jar?)"),
            });
        }
    }
    Ok(out)
}

/// WordNet synonyms as METEOR 1.5 uses them (`SynonymDictionary`): synset ids per word, and
/// base forms from the morphological exception list or from WordNet-style suffix rules.
#[derive(Debug, Default)]
pub struct Synonyms {
    word_to_bases: HashMap<String, Vec<String>>,
    word_to_synsets: HashMap<String, Vec<u32>>,
}

const SUFFIXES: [&str; 20] = [
    "s", "ses", "xes", "zes", "ches", "shes", "men", "ies", "s", "ies", "es", "es", "ed", "ed",
    "ing", "ing", "er", "est", "er", "est",
];
const ENDINGS: [&str; 20] = [
    "", "s", "x", "z", "ch", "sh", "man", "y", "", "y", "e", "", "e", "", "e", "", "", "", "e", "e",
];

impl Synonyms {
    /// Parses `english.exceptions` and `english.synsets` (alternating lines: word, then its
    /// inflections or synset ids). The relations file is loaded by the jar but never used.
    pub fn parse(exceptions: &str, synsets: &str) -> Synonyms {
        let mut word_to_bases: HashMap<String, Vec<String>> = HashMap::new();
        let mut lines = exceptions.lines();
        while let (Some(base), Some(forms)) = (lines.next(), lines.next()) {
            for form in forms.split(JAVA_DELIMS).filter(|t| !t.is_empty()) {
                word_to_bases
                    .entry(form.to_string())
                    .or_default()
                    .push(base.to_string());
            }
        }
        let mut word_to_synsets = HashMap::with_capacity(160_000);
        let mut lines = synsets.lines();
        while let (Some(word), Some(ids)) = (lines.next(), lines.next()) {
            let mut v: Vec<u32> = ids
                .split(JAVA_DELIMS)
                .filter_map(|t| t.parse::<u32>().ok())
                .collect();
            v.sort_unstable();
            v.dedup();
            word_to_synsets.insert(word.to_string(), v);
        }
        Synonyms {
            word_to_bases,
            word_to_synsets,
        }
    }

    fn synsets(&self, word: &str) -> &[u32] {
        self.word_to_synsets.get(word).map_or(&[], |v| v.as_slice())
    }

    /// The jar's `morph`: the first suffix rule giving a WordNet word, with its quirks kept
    /// (a `-ful` word gets `ful` appended back to the base; no rule gives "").
    fn morph(&self, word: &str) -> String {
        let suffix = if word.ends_with("ful") { "ful" } else { "" };
        if word.ends_with("ss") || word.encode_utf16().count() <= 2 {
            return word.to_string();
        }
        for (suf, end) in SUFFIXES.iter().zip(ENDINGS) {
            if let Some(stem) = word.strip_suffix(suf) {
                let cand = format!("{stem}{end}");
                if self.word_to_synsets.contains_key(&cand) {
                    return cand + suffix;
                }
            }
        }
        String::new()
    }

    /// Sorted synset ids of a word and of its base forms: METEOR's synonym match is a
    /// non-empty intersection of these.
    pub fn synset_union(&self, word: &str) -> Vec<u32> {
        let mut v = self.synsets(word).to_vec();
        match self.word_to_bases.get(word) {
            Some(bases) => {
                for b in bases {
                    v.extend_from_slice(self.synsets(b));
                }
            }
            None => v.extend_from_slice(self.synsets(&self.morph(word))),
        }
        v.sort_unstable();
        v.dedup();
        v
    }
}

/// The jar's resources other than paraphrases.
#[derive(Debug)]
pub struct JarData {
    pub function_words: HashSet<String>,
    pub prefixes: HashMap<String, Prefix>,
    pub synonyms: Synonyms,
}

impl JarData {
    pub fn load(jar: &Path) -> Result<JarData, DataError> {
        let names = [
            "function/english.words",
            "nonbreaking/english.prefixes",
            "synonym/english.exceptions",
            "synonym/english.synsets",
        ];
        let entries = read_zip_entries(jar, &names)?;
        let text = |n: &str| String::from_utf8_lossy(&entries[n]).into_owned();
        Ok(JarData {
            function_words: text(names[0]).lines().map(String::from).collect(),
            prefixes: parse_prefixes(&text(names[1])),
            synonyms: Synonyms::parse(&text(names[2]), &text(names[3])),
        })
    }
}

/// The paraphrase table as word ids, grouped by each pair's rarest word: group `w` holds every
/// pair whose least frequent word (over the table; ties to the lower id) is `w`, flattened as
/// `[ordinal, len1, ids1.., len2, ids2..]` (`ordinal`: the pair's position in the file).
///
/// Only pairs made entirely of the scored words can ever match, and such a pair's rarest word
/// is a scored word, so [`RawParaphrases::restrict`] reads only the groups of the scored words.
/// Keying by the rarest word (not, say, the first) keeps those groups small: a pair with "the"
/// and a word the text lacks is never read. The ordinals restore the file order per phrase.
pub struct RawParaphrases {
    pub vocab: Vec<String>,
    /// `offsets[w]..offsets[w + 1]`: group `w` in the pairs.
    offsets: Vec<u64>,
    pairs: Pairs,
}

/// Where the grouped pairs are: parsed in memory, or in the cache file, read group by group.
enum Pairs {
    Memory(Vec<u32>),
    File { file: std::fs::File, base: u64 },
}

/// Paraphrase pairs restricted to a vocabulary: phrase (ids) -> its paraphrases, in file order.
#[derive(Debug, Default)]
pub struct Paraphrases {
    pub ids: HashMap<String, u32>,
    /// Phrase -> its paraphrases in file order, flattened as `[len, ids.., len, ids..]`.
    pub table: FxHashMap<Vec<u32>, Vec<u32>>,
    /// Per word id: the longest kept phrase starting with it (0 if none).
    pub first_max_len: Vec<u32>,
}

impl RawParaphrases {
    /// Parses `paraphrase-en.gz`: triples of lines (probability, phrase, paraphrase). The
    /// probability is ignored, as in the jar.
    pub fn parse_gz(path: &Path) -> Result<RawParaphrases, DataError> {
        let file = std::fs::File::open(path).map_err(io_err(path))?;
        Self::parse_reader(
            BufReader::with_capacity(1 << 20, GzDecoder::new(file)),
            path,
        )
    }

    /// Parses the table's text (`path` only names it in errors).
    pub fn parse_reader(
        mut reader: impl BufRead,
        path: &Path,
    ) -> Result<RawParaphrases, DataError> {
        let mut ids: HashMap<String, u32> = HashMap::with_capacity(1 << 16);
        let mut vocab = Vec::new();
        let mut flat = Vec::with_capacity(1 << 20);
        let mut line = String::new();
        let mut n = 0usize;
        loop {
            line.clear();
            if reader.read_line(&mut line).map_err(io_err(path))? == 0 {
                break;
            }
            n += 1;
            if n % 3 == 1 {
                continue;
            }
            let len_at = flat.len();
            flat.push(0);
            for w in line.split(JAVA_DELIMS).filter(|t| !t.is_empty()) {
                let id = match ids.get(w) {
                    Some(&id) => id,
                    None => {
                        let id = vocab.len() as u32;
                        vocab.push(w.to_string());
                        ids.insert(w.to_string(), id);
                        id
                    }
                };
                flat.push(id);
            }
            flat[len_at] = (flat.len() - len_at - 1) as u32;
        }
        if !n.is_multiple_of(3) {
            return Err(DataError::Format {
                path: path.to_path_buf(),
                message: format!(
                    "{n} lines, not a multiple of 3 (probability, phrase, paraphrase)"
                ),
            });
        }
        Ok(Self::grouped(vocab, &flat))
    }

    /// Regroups pairs given in file order by their rarest word. Pairs with an empty phrase are
    /// dropped: no lookup asks for one.
    fn grouped(vocab: Vec<String>, flat: &[u32]) -> RawParaphrases {
        let pair_at = |at: usize| {
            let n1 = flat[at] as usize;
            let n2 = flat[at + 1 + n1] as usize;
            (n1, 2 + n1 + n2)
        };
        let words_of = |at: usize, n1: usize, len: usize| {
            flat[at + 1..at + 1 + n1]
                .iter()
                .chain(&flat[at + 2 + n1..at + len])
        };
        let mut freq = vec![0u64; vocab.len()];
        let mut at = 0;
        while at < flat.len() {
            let (n1, len) = pair_at(at);
            for &w in words_of(at, n1, len) {
                freq[w as usize] += 1;
            }
            at += len;
        }
        let mut keys = Vec::new();
        let mut sizes = vec![0u64; vocab.len() + 1];
        let mut at = 0;
        while at < flat.len() {
            let (n1, len) = pair_at(at);
            if n1 > 0 {
                let key = words_of(at, n1, len)
                    .copied()
                    .min_by_key(|&w| (freq[w as usize], w))
                    .expect("a non-empty phrase");
                sizes[key as usize + 1] += len as u64 + 1;
                keys.push(key);
            }
            at += len;
        }
        for w in 0..vocab.len() {
            sizes[w + 1] += sizes[w];
        }
        let offsets = sizes;
        let mut fill: Vec<u64> = offsets.clone();
        let mut pairs = vec![0u32; *offsets.last().unwrap_or(&0) as usize];
        let (mut at, mut ordinal, mut k) = (0, 0u32, 0);
        while at < flat.len() {
            let (n1, len) = pair_at(at);
            if n1 > 0 {
                let w = keys[k] as usize;
                k += 1;
                let to = fill[w] as usize;
                pairs[to] = ordinal;
                pairs[to + 1..to + 1 + len].copy_from_slice(&flat[at..at + len]);
                fill[w] += len as u64 + 1;
            }
            ordinal += 1;
            at += len;
        }
        RawParaphrases {
            vocab,
            offsets,
            pairs: Pairs::Memory(pairs),
        }
    }

    const MAGIC: &'static [u8; 8] = b"AGMPAR03";

    /// Cache layout (little-endian): magic, vocab blob length + blob (`\n`-joined), number of
    /// groups + 1 and the `u64` group offsets, then the grouped `u32` pairs.
    fn write_cache(&self, path: &Path) -> std::io::Result<()> {
        let Pairs::Memory(pairs) = &self.pairs else {
            return Ok(());
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        f.write_all(Self::MAGIC)?;
        let blob = self.vocab.join("\n");
        f.write_all(&(blob.len() as u64).to_le_bytes())?;
        f.write_all(blob.as_bytes())?;
        f.write_all(&(self.offsets.len() as u64).to_le_bytes())?;
        let bytes: Vec<u8> = self.offsets.iter().flat_map(|v| v.to_le_bytes()).collect();
        f.write_all(&bytes)?;
        for chunk in pairs.chunks(1 << 16) {
            let bytes: Vec<u8> = chunk.iter().flat_map(|v| v.to_le_bytes()).collect();
            f.write_all(&bytes)?;
        }
        f.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        std::fs::rename(&tmp, path)
    }

    /// Opens the cache, reading only the vocabulary and the group offsets; groups are read
    /// when [`RawParaphrases::restrict`] needs them.
    fn read_cache(path: &Path) -> Option<RawParaphrases> {
        use std::io::Seek;
        let mut file = std::fs::File::open(path).ok()?;
        let total = file.metadata().ok()?.len();
        let mut head = [0u8; 16];
        file.read_exact(&mut head).ok()?;
        if &head[..8] != Self::MAGIC {
            return None;
        }
        let blob_len = u64::from_le_bytes(head[8..16].try_into().ok()?);
        let mut blob = vec![0u8; usize::try_from(blob_len).ok()?];
        file.read_exact(&mut blob).ok()?;
        let vocab = String::from_utf8(blob)
            .ok()?
            .split('\n')
            .map(String::from)
            .collect::<Vec<_>>();
        let mut n = [0u8; 8];
        file.read_exact(&mut n).ok()?;
        let n = u64::from_le_bytes(n) as usize;
        if n != vocab.len() + 1 {
            return None;
        }
        let mut raw = vec![0u8; 8 * n];
        file.read_exact(&mut raw).ok()?;
        let offsets: Vec<u64> = raw
            .chunks_exact(8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
            .collect();
        let base = file.stream_position().ok()?;
        if base + 4 * offsets.last()? != total {
            return None;
        }
        Some(RawParaphrases {
            vocab,
            offsets,
            pairs: Pairs::File { file, base },
        })
    }

    /// Loads through the binary cache in `cache_dir` (written on first use; a cache that cannot
    /// be written only costs speed).
    pub fn load(path: &Path, cache_dir: Option<&Path>) -> Result<RawParaphrases, DataError> {
        let meta = std::fs::metadata(path).map_err(io_err(path))?;
        let mtime = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos());
        let cache = cache_dir.map(|d| d.join(format!("paraphrase-v3-{}-{mtime}.bin", meta.len())));
        if let Some(raw) = cache.as_deref().and_then(Self::read_cache) {
            return Ok(raw);
        }
        let raw = Self::parse_gz(path)?;
        if let Some(c) = &cache {
            let _ = raw.write_cache(c);
        }
        Ok(raw)
    }

    /// The pairs of group `w` (read from the cache file when not in memory).
    fn group(&self, w: usize) -> std::io::Result<std::borrow::Cow<'_, [u32]>> {
        let (from, to) = (self.offsets[w], self.offsets[w + 1]);
        match &self.pairs {
            Pairs::Memory(p) => Ok(std::borrow::Cow::Borrowed(&p[from as usize..to as usize])),
            Pairs::File { file, base } => {
                use std::os::unix::fs::FileExt;
                let mut bytes = vec![0u8; 4 * (to - from) as usize];
                file.read_exact_at(&mut bytes, base + 4 * from)?;
                Ok(std::borrow::Cow::Owned(
                    bytes
                        .chunks_exact(4)
                        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                        .collect(),
                ))
            }
        }
    }

    /// Keeps the pairs whose words are all in `words`.
    pub fn restrict(&self, words: &HashSet<&str>) -> std::io::Result<Paraphrases> {
        let mut keep = vec![false; self.vocab.len()];
        let mut ids = HashMap::new();
        let mut scored = Vec::new();
        for (i, w) in self.vocab.iter().enumerate() {
            if words.contains(w.as_str()) {
                keep[i] = true;
                ids.insert(w.clone(), i as u32);
                scored.push(i);
            }
        }
        // Per group, the kept records `[ordinal, len1, ids1.., len2, ids2..]` in one buffer.
        let groups: Vec<std::io::Result<Vec<u32>>> = scored
            .par_iter()
            .map(|&w| {
                let p = self.group(w)?;
                let mut kept = Vec::new();
                let mut at = 0;
                while at < p.len() {
                    let n1 = p[at + 1] as usize;
                    let n2 = p[at + 2 + n1] as usize;
                    let record = &p[at..at + 3 + n1 + n2];
                    at += record.len();
                    if record[2..2 + n1]
                        .iter()
                        .chain(&record[3 + n1..])
                        .all(|&id| keep[id as usize])
                    {
                        kept.extend_from_slice(record);
                    }
                }
                Ok(kept)
            })
            .collect();
        let groups = groups.into_iter().collect::<std::io::Result<Vec<_>>>()?;
        // A phrase's pairs can sit in several groups: collect (ordinal, record) per phrase,
        // then restore file order.
        let mut by_phrase: FxHashMap<&[u32], Vec<(u32, &[u32])>> = FxHashMap::default();
        for g in &groups {
            let mut at = 0;
            while at < g.len() {
                let n1 = g[at + 1] as usize;
                let n2 = g[at + 2 + n1] as usize;
                let a = &g[at + 2..at + 2 + n1];
                let b = &g[at + 2 + n1..at + 3 + n1 + n2];
                by_phrase.entry(a).or_default().push((g[at], b));
                at += 3 + n1 + n2;
            }
        }
        let mut table: FxHashMap<Vec<u32>, Vec<u32>> = FxHashMap::default();
        table.reserve(by_phrase.len());
        let mut first_max_len = vec![0u32; self.vocab.len()];
        for (a, mut list) in by_phrase {
            list.sort_unstable_by_key(|&(ordinal, _)| ordinal);
            let m = &mut first_max_len[a[0] as usize];
            *m = (*m).max(a.len() as u32);
            // Each `b` slice starts with its length: the flattened layout as is.
            let flat: Vec<u32> = list.iter().flat_map(|(_, b)| b.iter().copied()).collect();
            table.insert(a.to_vec(), flat);
        }
        Ok(Paraphrases {
            ids,
            table,
            first_max_len,
        })
    }
}

/// The cache directory: `AIGEN_METEOR_CACHE`, else `$XDG_CACHE_HOME/aigen/meteor`, else
/// `~/.cache/aigen/meteor`.
pub fn default_cache_dir() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("AIGEN_METEOR_CACHE") {
        return Some(PathBuf::from(d));
    }
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    Some(base.join("aigen").join("meteor"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// "a" has three paraphrases whose rarest words differ, so they land in three groups; the
    /// restricted table must still list them in file order, from memory and from the cache.
    const TABLE: &str = "0.1\na\nx y\n0.1\nb\nc\n0.1\na\nz\n0.1\na\nb\n0.1\nb c\nq\n0.1\nx\nz\n";

    fn restricted(raw: &RawParaphrases, words: &[&str]) -> Vec<(Vec<String>, Vec<Vec<String>>)> {
        let set: HashSet<&str> = words.iter().copied().collect();
        let p = raw.restrict(&set).unwrap();
        let name = |ids: &[u32]| -> Vec<String> {
            ids.iter().map(|&i| raw.vocab[i as usize].clone()).collect()
        };
        let mut out: Vec<(Vec<String>, Vec<Vec<String>>)> = p
            .table
            .iter()
            .map(|(a, flat)| {
                let mut list = Vec::new();
                let mut at = 0;
                while at < flat.len() {
                    let n = flat[at] as usize;
                    list.push(name(&flat[at + 1..at + 1 + n]));
                    at += 1 + n;
                }
                (name(a), list)
            })
            .collect();
        out.sort();
        out
    }

    #[test]
    fn restriction_keeps_file_order_from_memory_and_from_the_cache() {
        let raw = RawParaphrases::parse_reader(TABLE.as_bytes(), Path::new("t")).unwrap();
        let words = ["a", "b", "c", "x", "y", "z"];
        let s = |v: &[&str]| v.iter().map(|w| w.to_string()).collect::<Vec<_>>();
        let want = vec![
            (s(&["a"]), vec![s(&["x", "y"]), s(&["z"]), s(&["b"])]),
            (s(&["b"]), vec![s(&["c"])]),
            (s(&["x"]), vec![s(&["z"])]),
        ];
        assert_eq!(restricted(&raw, &words), want);
        // Dropping "y" drops exactly the pair that uses it; "q" was never there.
        let without_y = restricted(&raw, &["a", "b", "c", "x", "z", "q"]);
        assert_eq!(without_y[0].1, vec![s(&["z"]), s(&["b"])]);
        assert_eq!(without_y[1], (s(&["b"]), vec![s(&["c"])]));
        assert_eq!(without_y[2], (s(&["b", "c"]), vec![s(&["q"])]));

        let dir = std::env::temp_dir().join(format!("aigen-para-test-{}", std::process::id()));
        let path = dir.join("cache.bin");
        raw.write_cache(&path).unwrap();
        let cached = RawParaphrases::read_cache(&path).expect("cache reads back");
        assert!(matches!(cached.pairs, Pairs::File { .. }));
        assert_eq!(restricted(&cached, &words), want);
        // A truncated cache is rejected, not misread.
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 4]).unwrap();
        assert!(RawParaphrases::read_cache(&path).is_none());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
