//! METEOR's resources, read from the user's own copies: `meteor-1.5.jar` (a zip holding the
//! function words, non-breaking prefixes and WordNet synonym tables) and `paraphrase-en.gz`.
//!
//! The paraphrase table is 5.3 M pairs (270 MB of text behind 62 MB of gzip): inflating it alone
//! takes longer than scoring. The first load therefore writes a binary copy (word ids) to a cache
//! directory, and every load keeps only the pairs whose words all occur in the text being scored,
//! since no other pair can ever match.

use super::normalize::{parse_prefixes, Prefix, JAVA_DELIMS};
use flate2::read::{DeflateDecoder, GzDecoder};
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

/// The paraphrase table as word ids: `vocab[id]` and, per pair in file order,
/// `[len1, ids1.., len2, ids2..]` flattened into `pairs`.
pub struct RawParaphrases {
    pub vocab: Vec<String>,
    pub pairs: Vec<u32>,
}

/// Paraphrase pairs restricted to a vocabulary: phrase (ids) -> its paraphrases, in file order.
#[derive(Debug, Default)]
pub struct Paraphrases {
    pub ids: HashMap<String, u32>,
    pub table: HashMap<Vec<u32>, Vec<Vec<u32>>>,
    pub max_len: usize,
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
        let mut ids: HashMap<String, u32> = HashMap::with_capacity(1 << 20);
        let mut vocab = Vec::new();
        let mut pairs = Vec::with_capacity(40_000_000);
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
            let len_at = pairs.len();
            pairs.push(0);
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
                pairs.push(id);
            }
            pairs[len_at] = (pairs.len() - len_at - 1) as u32;
        }
        if !n.is_multiple_of(3) {
            return Err(DataError::Format {
                path: path.to_path_buf(),
                message: format!(
                    "{n} lines, not a multiple of 3 (probability, phrase, paraphrase)"
                ),
            });
        }
        Ok(RawParaphrases { vocab, pairs })
    }

    const MAGIC: &'static [u8; 8] = b"AGMPAR01";

    fn write_cache(&self, path: &Path) -> std::io::Result<()> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        f.write_all(Self::MAGIC)?;
        let blob = self.vocab.join("\n");
        f.write_all(&(blob.len() as u64).to_le_bytes())?;
        f.write_all(blob.as_bytes())?;
        f.write_all(&(self.pairs.len() as u64).to_le_bytes())?;
        for chunk in self.pairs.chunks(1 << 16) {
            let bytes: Vec<u8> = chunk.iter().flat_map(|v| v.to_le_bytes()).collect();
            f.write_all(&bytes)?;
        }
        f.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        std::fs::rename(&tmp, path)
    }

    fn read_cache(path: &Path) -> Option<RawParaphrases> {
        let bytes = std::fs::read(path).ok()?;
        if bytes.get(..8)? != Self::MAGIC {
            return None;
        }
        let u64_at = |o: usize| -> Option<usize> {
            Some(u64::from_le_bytes(bytes.get(o..o + 8)?.try_into().ok()?) as usize)
        };
        let blob_len = u64_at(8)?;
        let blob = std::str::from_utf8(bytes.get(16..16 + blob_len)?).ok()?;
        let vocab = blob.split('\n').map(String::from).collect();
        let n = u64_at(16 + blob_len)?;
        let data = bytes.get(24 + blob_len..24 + blob_len + 4 * n)?;
        let pairs = data
            .chunks_exact(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        Some(RawParaphrases { vocab, pairs })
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
        let cache = cache_dir.map(|d| d.join(format!("paraphrase-{}-{mtime}.bin", meta.len())));
        if let Some(raw) = cache.as_deref().and_then(Self::read_cache) {
            return Ok(raw);
        }
        let raw = Self::parse_gz(path)?;
        if let Some(c) = &cache {
            let _ = raw.write_cache(c);
        }
        Ok(raw)
    }

    /// Keeps the pairs whose words are all in `words`.
    pub fn restrict(&self, words: &HashSet<&str>) -> Paraphrases {
        let mut keep = vec![false; self.vocab.len()];
        let mut ids = HashMap::new();
        for (i, w) in self.vocab.iter().enumerate() {
            if words.contains(w.as_str()) {
                keep[i] = true;
                ids.insert(w.clone(), i as u32);
            }
        }
        let mut table: HashMap<Vec<u32>, Vec<Vec<u32>>> = HashMap::new();
        let mut max_len = 0;
        let p = &self.pairs;
        let mut at = 0;
        while at < p.len() {
            let n1 = p[at] as usize;
            let a = &p[at + 1..at + 1 + n1];
            let n2 = p[at + 1 + n1] as usize;
            let b = &p[at + 2 + n1..at + 2 + n1 + n2];
            at += 2 + n1 + n2;
            if a.iter().chain(b).all(|&id| keep[id as usize]) {
                max_len = max_len.max(n1);
                table.entry(a.to_vec()).or_default().push(b.to_vec());
            }
        }
        Paraphrases {
            ids,
            table,
            max_len,
        }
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
