//! METEOR 1.5 exactly as coco-caption runs it (`java -jar meteor-1.5.jar - - -stdio -l en -norm`:
//! modules exact, stem, synonym, paraphrase), natively, reading the synonym and paraphrase data
//! from the user's `meteor-1.5.jar` and `paraphrase-en.gz`; the jar route stays available for
//! comparison. Without the data METEOR is unavailable with the reason, never estimated.
//!
//! The corpus score is the jar's EVAL: `computeMetrics` over the summed statistics of every
//! item's best reference, not the mean of item scores.

pub mod align;
pub mod data;
mod jar;
pub mod normalize;
pub mod stem;

pub use jar::{installed_jar, locate_jar, meteor_with_jar, pycocoevalcap_dir};

use crate::{MetricScore, TokenizedItem};
use align::{
    align, java_hash, Lexicon, Params, ParaphraseLookup, Stats, TooManyMatches, Word, EN,
    NO_PARAPHRASE,
};
use data::{default_cache_dir, JarData, Paraphrases, RawParaphrases};
use normalize::{java_trim, normalize_words};
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

/// Where the METEOR data files are.
#[derive(Clone, Debug)]
pub struct DataPaths {
    pub jar: PathBuf,
    pub paraphrase: PathBuf,
}

/// Finds the jar (explicit path, `AIGEN_METEOR_JAR`, the set-up's copy in the per-user cache, or
/// an installed pycocoevalcap's) and the
/// paraphrase table (explicit, `AIGEN_METEOR_PARAPHRASE`, or `data/paraphrase-en.gz` beside the
/// jar, where pycocoevalcap ships it). `Err` is the reason METEOR is unavailable.
pub fn locate_data(jar: Option<&Path>, paraphrase: Option<&Path>) -> Result<DataPaths, String> {
    let jar = locate_jar(jar)?;
    let paraphrase = match paraphrase
        .map(Path::to_path_buf)
        .or_else(|| std::env::var_os("AIGEN_METEOR_PARAPHRASE").map(PathBuf::from))
    {
        Some(p) => p,
        None => jar
            .parent()
            .unwrap_or(Path::new("."))
            .join("data")
            .join("paraphrase-en.gz"),
    };
    if !paraphrase.is_file() {
        return Err(format!(
            "{}: no such file (the paraphrase table; pass --meteor-paraphrase)",
            paraphrase.display()
        ));
    }
    Ok(DataPaths { jar, paraphrase })
}

impl ParaphraseLookup for Paraphrases {
    fn paraphrases(&self, phrase: &[u32]) -> Option<&[u32]> {
        self.table.get(phrase).map(Vec::as_slice)
    }
    fn max_len_from(&self, first: u32) -> usize {
        self.first_max_len.get(first as usize).copied().unwrap_or(0) as usize
    }
}

/// The hypothesis and references of one item as the jar receives them from pycocoevalcap:
/// `SCORE ||| ref1 ||| ... ||| hyp` split on `|||` (Java's `split`, trailing empties dropped),
/// each part trimmed.
fn stdio_parts(item: &TokenizedItem) -> (String, Vec<String>) {
    let hyp = item.candidate.replace("|||", "").replace("  ", " ");
    let line = format!("SCORE ||| {} ||| {}", item.references.join(" ||| "), hyp);
    let mut parts: Vec<&str> = line.split("|||").collect();
    while parts.last().is_some_and(|p| p.is_empty()) {
        parts.pop();
    }
    let hyp = parts.last().map_or("", |p| java_trim(p)).to_string();
    let refs = parts[1..parts.len().saturating_sub(1)]
        .iter()
        .map(|p| java_trim(p).to_string())
        .collect();
    (hyp, refs)
}

/// Loaded METEOR data: everything but the paraphrase table, which is restricted per call to the
/// words being scored.
pub struct Meteor {
    jar: JarData,
    raw: RawParaphrases,
}

impl Meteor {
    /// Loads the jar's tables and the paraphrase table (through the binary cache in
    /// `AIGEN_METEOR_CACHE` or `~/.cache/aigen/meteor`, built on first use).
    pub fn load(paths: &DataPaths) -> Result<Meteor, String> {
        let cache = default_cache_dir();
        let (jar, raw) = std::thread::scope(|s| {
            let raw = s.spawn(|| RawParaphrases::load(&paths.paraphrase, cache.as_deref()));
            let jar = JarData::load(&paths.jar);
            (jar, raw.join().expect("paraphrase loader panicked"))
        });
        Ok(Meteor {
            jar: jar.map_err(|e| e.to_string())?,
            raw: raw.map_err(|e| e.to_string())?,
        })
    }

    /// Scores with tables given directly (tests on small synthetic data).
    pub fn from_parts(jar: JarData, raw: RawParaphrases) -> Meteor {
        Meteor { jar, raw }
    }

    /// METEOR of each item (best reference) and of the corpus (summed statistics). `Err` only
    /// when the paraphrase cache file cannot be read any more (METEOR is then unavailable).
    pub fn score(&self, items: &[TokenizedItem]) -> Result<MetricScore, String> {
        self.score_with(items, &EN)
    }

    pub fn score_with(
        &self,
        items: &[TokenizedItem],
        params: &Params,
    ) -> Result<MetricScore, String> {
        self.score_keyed(items, None, params)
    }

    /// [`Meteor::score_with`] naming items by `keys` (parallel to `items`) in errors; without
    /// keys an item is named by its position. `Err` also when a pair has more candidate
    /// matches than the aligner's cap ([`align::MAX_MATCHES`]).
    pub fn score_keyed(
        &self,
        items: &[TokenizedItem],
        keys: Option<&[String]>,
        params: &Params,
    ) -> Result<MetricScore, String> {
        let prefixes = &self.jar.prefixes;
        let texts: Vec<(Vec<String>, Vec<Vec<String>>)> = items
            .par_iter()
            .map(|item| {
                let (hyp, refs) = stdio_parts(item);
                (
                    normalize_words(&hyp, prefixes),
                    refs.iter().map(|r| normalize_words(r, prefixes)).collect(),
                )
            })
            .collect();
        let mut index: HashMap<&str, u32> = HashMap::new();
        let mut words: Vec<&str> = Vec::new();
        let mut ids: Vec<(Vec<u32>, Vec<Vec<u32>>)> = Vec::with_capacity(texts.len());
        fn intern<'a>(
            ws: &'a [String],
            index: &mut HashMap<&'a str, u32>,
            words: &mut Vec<&'a str>,
        ) -> Vec<u32> {
            ws.iter()
                .map(|w| {
                    *index.entry(w.as_str()).or_insert_with(|| {
                        words.push(w.as_str());
                        (words.len() - 1) as u32
                    })
                })
                .collect()
        }
        for (h, rs) in &texts {
            let h = intern(h, &mut index, &mut words);
            let rs = rs
                .iter()
                .map(|r| intern(r, &mut index, &mut words))
                .collect();
            ids.push((h, rs));
        }
        let vocab: HashSet<&str> = words.iter().copied().collect();
        let para = match self.raw.restrict(&vocab) {
            Ok(p) => p,
            Err(e) => return Err(format!("paraphrase cache: cannot read: {e}")),
        };
        let lex: Vec<Word> = words
            .par_iter()
            .map(|w| {
                let synsets = self.jar.synonyms.synset_union(w);
                Word {
                    hash: java_hash(w),
                    stem_hash: java_hash(&stem::stem(w)),
                    synsets,
                    para_id: para.ids.get(*w).copied().unwrap_or(NO_PARAPHRASE),
                    function: self.jar.function_words.contains(&w.to_lowercase()),
                }
            })
            .collect();
        let lex = Lexicon::new(lex);
        let best: Vec<Stats> = ids
            .par_iter()
            .enumerate()
            .map(|(k, (h, refs))| {
                let mut best = Stats::default();
                let mut best_score = -1.0;
                for (j, r) in refs.iter().enumerate() {
                    let s = align(h, r, &lex, &para).map_err(|TooManyMatches(n)| {
                        let item = match keys.and_then(|keys| keys.get(k)) {
                            Some(key) => format!("item `{key}`"),
                            None => format!("item {k} (0-based)"),
                        };
                        format!(
                            "METEOR: {item}: the candidate and reference {} share over {n} \
                             candidate word matches, more than the aligner's cap of {} \
                             (both repeat the same words thousands of times)",
                            j + 1,
                            align::MAX_MATCHES
                        )
                    })?;
                    let sc = s.score(params);
                    if sc > best_score {
                        best_score = sc;
                        best = s;
                    }
                }
                Ok(best)
            })
            .collect::<Result<_, String>>()?;
        let mut total = Stats::default();
        for s in &best {
            total.add(s);
        }
        Ok(MetricScore {
            corpus: total.score(params),
            per_item: best.iter().map(|s| s.score(params)).collect(),
        })
    }
}
