//! Text: does the writing read like people's?
//!
//! Seven measures of a set of instructions, each computed for the candidates and, the same way,
//! for a human row (each item's first reference as its output, compared where a measure needs
//! references against the item's remaining references; an item with one reference adds none):
//!
//! - **Distinct outputs** per item (distinct strings / items) and per path (the first item's
//!   output of each path, distinct / paths): REVERIE puts several targets on one path, and a
//!   speaker that ignores the target writes one string per path at best.
//! - **Top-k share**: the share of the outputs that the `k` most frequent strings cover.
//! - **Opening**: the most frequent first `n` tokens and their share.
//! - **Repeated content words**: outputs using one content word ([`STOP_WORDS`] are not)
//!   three or more times ("a mirror and a mirror above the mirror").
//! - **Unknown words**: outputs holding a word (a-z letters only, two or more) that is no
//!   English word (the pinned list `data/english-words.txt.gz`, made by
//!   `scripts/fixtures/english_words.sh` from Debian's wamerican-large and wbritish-large
//!   2020.12.07-2, SCOWL size 70; licence in `data/english-words.COPYRIGHT`), no word of an
//!   object name of the object table when one is given, and no plural of either.
//! - **Garbled copies**: outputs holding an unknown word close to a word of the item's prompt
//!   names (the objects the path's panoramas show) but not it: the copy head's sub-word pieces
//!   ("tapapap" for "tap", "fireuis" for "fireplace").
//! - **Over-produced phrases**: token n-grams `g` held by at least `m` outputs with
//!   `outputs(g) / N_out >= r * (references(g) + 1) / N_refs` (references counted over the
//!   comparison references, +1 so a phrase no reference holds needs `m` outputs, not one), and
//!   the share of outputs holding one.
//!
//! Everything works on the toolkit's tokens (coco-caption's PTB tokens, lower case); every
//! list is sorted (count descending, then text), so the same input gives the same bytes.

use crate::TokenizedItem;
use aigen_data::annotations::{Episode, Grouping};
use aigen_data::objects::{ObjectSource, ObjectTable};
use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};
use words::{is_checked, name_words, repeats_content_word, shared_prefix, Lexicon};

mod words;
pub use words::{resembles, STOP_WORDS};

/// The thresholds of the measures.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TextOptions {
    /// How many of the most frequent outputs the top-k share sums: 20 strings cover about 2% of
    /// people's REVERIE instructions and a third of a template speaker's.
    pub top_k: usize,
    /// Opening length in tokens: three holds the template's "go to the".
    pub opening_tokens: usize,
    /// Occurrences of one content word that make an output repetitive: a landmark is often
    /// named twice; three times, in REVERIE's short instructions, almost only by a decoding
    /// loop (people 0.5%).
    pub repeat_min: usize,
    /// Shortest word the unknown-word measure checks: single letters are list markers and
    /// abbreviations.
    pub word_min_len: usize,
    /// Shortest prompt name whose run-on continuation is a garbled copy ("tapapap" of "tap");
    /// shorter names ("tv") begin too many words.
    pub garbled_name_min_len: usize,
    /// Shortest shared prefix that makes an unknown word a garbled copy of a name ("fireuis" of
    /// "fireplace"): four letters name one word, three many.
    pub garbled_shared_prefix: usize,
    /// Shortest words compared by edit distance: one edit turns a short word into another one.
    pub garbled_edit_min_len: usize,
    /// Most edits (Levenshtein) between a garbled copy and its name.
    pub garbled_max_edits: usize,
    /// Over-produced phrases' length in tokens: four tokens hold a borrowed scene ("picture of
    /// a man") without being a template's whole clause.
    pub phrase_len: usize,
    /// Fewest outputs holding an over-produced phrase: below ten, chance.
    pub phrase_min_outputs: usize,
    /// How many times the references' rate (smoothed by +1) an over-produced phrase's output
    /// rate must be: a phrase people use as often is never flagged, and on val_unseen people's
    /// first instructions against their others hold one such phrase (REVERIE) or two (R2R).
    pub phrase_min_ratio: f64,
    /// How many of the most frequent unknown words a row lists.
    pub list_len: usize,
}

impl Default for TextOptions {
    fn default() -> Self {
        TextOptions {
            top_k: 20,
            opening_tokens: 3,
            repeat_min: 3,
            word_min_len: 2,
            garbled_name_min_len: 3,
            garbled_shared_prefix: 4,
            garbled_edit_min_len: 5,
            garbled_max_edits: 1,
            phrase_len: 4,
            phrase_min_outputs: 10,
            phrase_min_ratio: 4.0,
            list_len: 20,
        }
    }
}

/// Everything the text measures may use beside the scored text.
#[derive(Clone, Debug, Default)]
pub struct TextInputs<'a> {
    /// The references' annotation records and their grouping: paths (scan and viewpoints) for
    /// distinct outputs per path, and the prompt names for garbled copies.
    pub episodes: Option<(&'a [Episode], Grouping)>,
    /// The object table: its names are words too, and the path's names are the prompt's.
    pub objects: Option<&'a ObjectTable>,
    pub options: TextOptions,
}

/// A string and how many outputs are (or hold) it.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Counted {
    pub text: String,
    pub count: usize,
}

/// The most frequent opening.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Opening {
    pub text: String,
    pub count: usize,
    pub share: f64,
}

/// A garbled copy: the word written, the prompt name it resembles, the outputs holding it.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct GarbledWord {
    pub word: String,
    pub name: String,
    pub count: usize,
}

/// An over-produced phrase with its counts of outputs and comparison references holding it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct OverProduced {
    pub phrase: String,
    pub outputs: usize,
    pub references: usize,
    /// The outputs' rate over the references' smoothed rate.
    pub ratio: f64,
}

/// One row of the text table (the model's, or the human one).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TextRow {
    pub outputs: usize,
    pub distinct_outputs: usize,
    pub distinct_per_item: f64,
    pub paths: usize,
    /// Distinct outputs among the first item of each path.
    pub distinct_path_outputs: usize,
    pub distinct_per_path: f64,
    /// The share of outputs that are one of the `top_k` most frequent strings.
    pub top_k_share: f64,
    pub top_k: Vec<Counted>,
    pub opening: Opening,
    pub repeated_content_words: f64,
    pub unknown_words: f64,
    /// The most frequent unknown words, by the outputs holding them.
    pub unknown: Vec<Counted>,
    /// `None` without the path's prompt names (see [`Text::garbled_unavailable`]).
    pub garbled: Option<f64>,
    pub garbled_words: Vec<GarbledWord>,
    /// Comparison references (model: all references; human: all but each item's first).
    pub references: usize,
    /// `None` without comparison references.
    pub over_produced: Option<f64>,
    pub over_produced_phrases: Vec<OverProduced>,
}

/// The text report.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Text {
    pub options: TextOptions,
    /// Whether unknown words were checked against the object table's names too (else English
    /// words only).
    pub object_names: bool,
    /// Whether paths are the annotation's (scan and viewpoints) or, without it, the reference
    /// keys.
    pub paths_from_annotations: bool,
    /// Why garbled copies are not measured, when they are not.
    pub garbled_unavailable: Option<String>,
    pub model: TextRow,
    /// Each item's first reference against the remaining references.
    pub human: TextRow,
}

/// What the text measures know of one item beside its text.
struct ItemFacts {
    path_key: String,
    /// Words of the object names the path's panoramas show (empty without a table).
    prompt_words: BTreeSet<String>,
}

/// The items' paths and prompt names, and why garbled copies cannot be measured if not.
fn item_facts(
    keys: &[String],
    inputs: &TextInputs,
) -> Result<(Vec<ItemFacts>, Option<String>), String> {
    let Some((episodes, grouping)) = inputs.episodes else {
        let facts = keys
            .iter()
            .map(|k| ItemFacts {
                path_key: k.clone(),
                prompt_words: BTreeSet::new(),
            })
            .collect();
        return Ok((
            facts,
            Some("needs the references' annotation records (paths, scans)".into()),
        ));
    };
    let records = crate::grounding::records_by_key(keys, episodes, grouping)?;
    let mut facts = Vec::with_capacity(keys.len());
    let mut start_only = false;
    for eps in records {
        let ep = eps[0];
        start_only |= ep.is_start_only();
        let viewpoints: Vec<String> = ep.path.iter().map(ToString::to_string).collect();
        let mut prompt_words = BTreeSet::new();
        if let Some(table) = inputs.objects {
            for vp in &ep.path {
                for o in table.panorama_objects(&ep.scan, vp) {
                    prompt_words.extend(name_words(&o.display_name()));
                }
            }
        }
        facts.push(ItemFacts {
            path_key: format!("{}:{}", ep.scan, viewpoints.join(",")),
            prompt_words,
        });
    }
    let unavailable = if inputs.objects.is_none() {
        Some("needs an object table, as grounding does (--grounding or --bboxes)".into())
    } else if start_only {
        Some(
            "the annotation gives only the start viewpoint (a test split): no path to show names"
                .into(),
        )
    } else {
        None
    };
    Ok((facts, unavailable))
}

fn share(count: usize, of: usize) -> f64 {
    if of == 0 {
        0.0
    } else {
        count as f64 / of as f64
    }
}

/// Counts sorted by count descending, then text; at most `limit`.
fn ranked(counts: HashMap<String, usize>, limit: usize) -> Vec<Counted> {
    let mut list: Vec<Counted> = counts
        .into_iter()
        .map(|(text, count)| Counted { text, count })
        .collect();
    list.sort_by(|a, b| b.count.cmp(&a.count).then_with(|| a.text.cmp(&b.text)));
    list.truncate(limit);
    list
}

/// One row's text: `(item index, output)` pairs and the comparison references.
struct RowText<'a> {
    outputs: Vec<(usize, &'a str)>,
    references: Vec<&'a str>,
}

/// What the word measures found in one row.
#[derive(Default)]
struct WordCounts {
    repeated: usize,
    unknown: usize,
    garbled: usize,
    unknown_words: HashMap<String, usize>,
    garbled_words: BTreeMap<(String, String), usize>,
}

/// Repeated content words, unknown words and garbled copies of a row's outputs.
fn word_counts(
    row: &RowText,
    facts: &[ItemFacts],
    lexicon: &Lexicon,
    stop: &HashSet<&str>,
    options: &TextOptions,
) -> WordCounts {
    let mut counts = WordCounts::default();
    for &(i, output) in &row.outputs {
        let tokens: Vec<&str> = output.split_whitespace().collect();
        counts.repeated += usize::from(repeats_content_word(&tokens, stop, options.repeat_min));
        let unknown: BTreeSet<&str> = tokens
            .iter()
            .copied()
            .filter(|t| is_checked(t, options.word_min_len) && !lexicon.knows(t))
            .collect();
        counts.unknown += usize::from(!unknown.is_empty());
        let mut garbled = false;
        for w in &unknown {
            *counts.unknown_words.entry(w.to_string()).or_default() += 1;
            // The closest name: the longest shared prefix, then the first in order.
            let name = facts[i]
                .prompt_words
                .iter()
                .filter(|n| resembles(w, n, options))
                .max_by_key(|n| (shared_prefix(w, n), std::cmp::Reverse(n.as_str())));
            if let Some(name) = name {
                garbled = true;
                *counts
                    .garbled_words
                    .entry((w.to_string(), name.clone()))
                    .or_default() += 1;
            }
        }
        counts.garbled += usize::from(garbled);
    }
    counts
}

/// The over-produced phrases of a row, sorted, and the outputs holding one.
fn over_produced(row: &RowText, options: &TextOptions) -> (Vec<OverProduced>, usize) {
    let n = options.phrase_len.max(1);
    let tokens = |texts: &mut dyn Iterator<Item = &str>| -> Vec<Vec<String>> {
        texts
            .map(|t| t.split_whitespace().map(str::to_owned).collect())
            .collect()
    };
    let outputs = tokens(&mut row.outputs.iter().map(|(_, o)| *o));
    let references = tokens(&mut row.references.iter().copied());
    let grams_of = |words: &[String]| -> HashSet<Vec<String>> {
        words.windows(n).map(<[String]>::to_vec).collect()
    };
    let out_grams: Vec<HashSet<Vec<String>>> = outputs.iter().map(|w| grams_of(w)).collect();
    let mut in_outputs: HashMap<&Vec<String>, usize> = HashMap::new();
    for g in out_grams.iter().flatten() {
        *in_outputs.entry(g).or_default() += 1;
    }
    in_outputs.retain(|_, c| *c >= options.phrase_min_outputs);
    let mut in_refs: HashMap<&Vec<String>, usize> = HashMap::new();
    for grams in references.iter().map(|w| grams_of(w)) {
        for g in grams {
            if let Some((key, _)) = in_outputs.get_key_value(&g) {
                *in_refs.entry(*key).or_default() += 1;
            }
        }
    }
    let (n_out, n_refs) = (outputs.len() as f64, references.len() as f64);
    let mut phrases: Vec<OverProduced> = in_outputs
        .iter()
        .filter_map(|(g, &outs)| {
            let refs = in_refs.get(g).copied().unwrap_or(0);
            let ratio = (outs as f64 / n_out) / ((refs as f64 + 1.0) / n_refs);
            (ratio >= options.phrase_min_ratio).then(|| OverProduced {
                phrase: g.join(" "),
                outputs: outs,
                references: refs,
                ratio,
            })
        })
        .collect();
    phrases.sort_by(|a, b| {
        b.outputs
            .cmp(&a.outputs)
            .then_with(|| a.phrase.cmp(&b.phrase))
    });
    let flagged: HashSet<Vec<String>> = phrases
        .iter()
        .map(|p| p.phrase.split(' ').map(str::to_owned).collect())
        .collect();
    let holding = out_grams
        .iter()
        .filter(|grams| grams.iter().any(|g| flagged.contains(g)))
        .count();
    (phrases, holding)
}

/// One row of the table.
fn measure_row(
    row: &RowText,
    facts: &[ItemFacts],
    lexicon: &Lexicon,
    garbled_available: bool,
    options: &TextOptions,
) -> TextRow {
    let n = row.outputs.len();
    let mut frequency: HashMap<String, usize> = HashMap::new();
    let mut openings: HashMap<String, usize> = HashMap::new();
    let mut first_of_path: BTreeMap<&str, &str> = BTreeMap::new();
    for &(i, output) in &row.outputs {
        *frequency.entry(output.to_owned()).or_default() += 1;
        let opening: Vec<&str> = output
            .split_whitespace()
            .take(options.opening_tokens)
            .collect();
        *openings.entry(opening.join(" ")).or_default() += 1;
        first_of_path
            .entry(facts[i].path_key.as_str())
            .or_insert(output);
    }
    let distinct_outputs = frequency.len();
    let distinct_path_outputs = first_of_path.values().collect::<HashSet<_>>().len();
    let top_k = ranked(frequency, options.top_k);
    let opening = ranked(openings, 1)
        .pop()
        .map(|c| Opening {
            share: share(c.count, n),
            text: c.text,
            count: c.count,
        })
        .unwrap_or(Opening {
            text: String::new(),
            count: 0,
            share: 0.0,
        });
    let stop: HashSet<&str> = STOP_WORDS.iter().copied().collect();
    let words = word_counts(row, facts, lexicon, &stop, options);
    let (phrases, holding) = if row.references.is_empty() {
        (Vec::new(), None)
    } else {
        let (p, h) = over_produced(row, options);
        (p, Some(h))
    };
    let mut garbled_words: Vec<GarbledWord> = words
        .garbled_words
        .into_iter()
        .map(|((word, name), count)| GarbledWord { word, name, count })
        .collect();
    garbled_words.sort_by(|a, b| b.count.cmp(&a.count).then_with(|| a.word.cmp(&b.word)));
    TextRow {
        outputs: n,
        distinct_outputs,
        distinct_per_item: share(distinct_outputs, n),
        paths: first_of_path.len(),
        distinct_path_outputs,
        distinct_per_path: share(distinct_path_outputs, first_of_path.len()),
        top_k_share: share(top_k.iter().map(|c| c.count).sum(), n),
        top_k,
        opening,
        repeated_content_words: share(words.repeated, n),
        unknown_words: share(words.unknown, n),
        unknown: ranked(words.unknown_words, options.list_len),
        garbled: garbled_available.then(|| share(words.garbled, n)),
        garbled_words,
        references: row.references.len(),
        over_produced: holding.map(|h| share(h, n)),
        over_produced_phrases: phrases,
    }
}

/// The text measures of matched, tokenized items keyed by `keys` (the references' keys). With
/// annotation records every key must have one; it is an error naming the key otherwise.
pub fn text(keys: &[String], items: &[TokenizedItem], inputs: &TextInputs) -> Result<Text, String> {
    let (facts, garbled_unavailable) = item_facts(keys, inputs)?;
    let lexicon = Lexicon::new(inputs.objects);
    let options = &inputs.options;
    let model = RowText {
        outputs: items
            .iter()
            .enumerate()
            .map(|(i, it)| (i, it.candidate.as_str()))
            .collect(),
        references: items
            .iter()
            .flat_map(|it| it.references.iter().map(String::as_str))
            .collect(),
    };
    let human = RowText {
        outputs: items
            .iter()
            .enumerate()
            .filter_map(|(i, it)| it.references.first().map(|r| (i, r.as_str())))
            .collect(),
        references: items
            .iter()
            .flat_map(|it| it.references.iter().skip(1).map(String::as_str))
            .collect(),
    };
    let available = garbled_unavailable.is_none();
    Ok(Text {
        options: options.clone(),
        object_names: inputs.objects.is_some(),
        paths_from_annotations: inputs.episodes.is_some(),
        garbled_unavailable,
        model: measure_row(&model, &facts, &lexicon, available, options),
        human: measure_row(&human, &facts, &lexicon, available, options),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use aigen_data::annotations::Dataset;
    use aigen_data::objects::ViewpointObject;
    use aigen_data::{ScanId, ViewpointId};

    fn items(cands: &[&str], refs: &[&[&str]]) -> Vec<TokenizedItem> {
        cands
            .iter()
            .zip(refs)
            .map(|(c, r)| TokenizedItem::new(*c, r.to_vec()))
            .collect()
    }

    fn keys(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("k{i}")).collect()
    }

    fn plain(items: &[TokenizedItem]) -> Text {
        text(&keys(items.len()), items, &TextInputs::default()).unwrap()
    }

    #[test]
    fn distinct_outputs_per_item_and_per_path() {
        let refs: &[&[&str]] = &[&["r a"], &["r b"], &["r c"], &["r d"]];
        let set = items(&["go left", "go left", "go right", "go right"], refs);
        let t = plain(&set);
        assert_eq!(
            (t.model.distinct_outputs, t.model.distinct_per_item),
            (2, 0.5)
        );
        // Without annotation records each key is its own path.
        assert_eq!((t.model.paths, t.model.distinct_per_path), (4, 0.5));
        assert_eq!(
            (t.human.distinct_per_item, t.human.distinct_per_path),
            (1.0, 1.0)
        );
        // With them, items 0 and 2 share a path, as do 1 and 3: the first item of each speaks.
        let eps = [
            episode("s", &["a", "b"], 1, &["r a"]),
            episode("s", &["a", "c"], 2, &["r b"]),
            episode("s", &["a", "b"], 3, &["r c"]),
            episode("s", &["a", "c"], 4, &["r d"]),
        ];
        let keys: Vec<String> = ["1", "2", "3", "4"].map(String::from).to_vec();
        let inputs = TextInputs {
            episodes: Some((&eps, Grouping::ItemId)),
            ..TextInputs::default()
        };
        let t = text(&keys, &set, &inputs).unwrap();
        assert!(t.paths_from_annotations);
        assert_eq!((t.model.paths, t.model.distinct_path_outputs), (2, 1));
        assert_eq!(t.model.distinct_per_path, 0.5);
    }

    #[test]
    fn top_k_share_and_opening() {
        let cands = [
            "go to the sink",
            "go to the sink",
            "go to the bed",
            "walk to the bed",
        ];
        let refs: &[&[&str]] = &[&["x"], &["x"], &["y"], &["z"]];
        let options = TextOptions {
            top_k: 1,
            ..TextOptions::default()
        };
        let set = items(&cands, refs);
        let inputs = TextInputs {
            options,
            ..TextInputs::default()
        };
        let t = text(&keys(4), &set, &inputs).unwrap();
        assert_eq!(t.model.top_k_share, 0.5);
        assert_eq!(
            t.model.top_k,
            [Counted {
                text: "go to the sink".into(),
                count: 2
            }]
        );
        assert_eq!(
            (t.model.opening.text.as_str(), t.model.opening.count),
            ("go to the", 3)
        );
        assert_eq!(t.model.opening.share, 0.75);
        // Humans: "x" twice of four.
        assert_eq!(t.human.top_k_share, 0.5);
    }

    #[test]
    fn a_content_word_three_times_repeats_a_navigation_word_does_not() {
        let set = items(
            &[
                "mirror and a mirror above the mirror",
                "turn left then turn left and turn left",
            ],
            &[&["x"], &["y"]],
        );
        assert_eq!(plain(&set).model.repeated_content_words, 0.5);
    }

    fn object(id: &str, name: &str) -> ViewpointObject {
        ViewpointObject {
            obj_id: id.into(),
            name: name.into(),
            views: vec![(3, None)],
        }
    }

    fn episode(scan: &str, path: &[&str], id: u64, refs: &[&str]) -> Episode {
        Episode {
            dataset: Dataset::R2r,
            scan: ScanId::from(scan),
            path_id: Some(id),
            item_id: id.to_string(),
            obj_id: None,
            path: path.iter().map(|v| ViewpointId::from(*v)).collect(),
            heading_rad: 0.0,
            distance_m: None,
            instructions: refs.iter().map(|r| r.to_string()).collect(),
            instr_ids: vec![],
        }
    }

    /// A scan whose path a-b shows a tap and a fireplace, and whose viewpoint c a toilet.
    fn world() -> (ObjectTable, Vec<Episode>) {
        let mut t = ObjectTable::default();
        t.insert("s_a".into(), vec![object("1", "tap")], "test")
            .unwrap();
        t.insert("s_b".into(), vec![object("2", "fireplace#screen")], "test")
            .unwrap();
        t.insert("s_c".into(), vec![object("3", "toilet")], "test")
            .unwrap();
        let eps = vec![
            episode("s", &["a", "b"], 1, &["turn on the tap"]),
            episode("s", &["a", "b"], 2, &["look at the fireplace"]),
        ];
        (t, eps)
    }

    #[test]
    fn garbled_copies_resemble_a_prompt_name_english_words_do_not() {
        let (table, eps) = world();
        let set = items(
            &[
                "turn on the tapapap and the tapestry",
                "look at the toiletister by the fireuis",
            ],
            &[&["turn on the tap"], &["look at the fireplace"]],
        );
        let inputs = TextInputs {
            episodes: Some((&eps, Grouping::PathId)),
            objects: Some(&table),
            ..TextInputs::default()
        };
        let t = text(&["1".into(), "2".into()], &set, &inputs).unwrap();
        assert!(t.object_names && t.garbled_unavailable.is_none());
        // "tapestry" is English; "tapapap" is no word and runs on "tap".
        assert_eq!(t.model.unknown_words, 1.0);
        let unknown: Vec<&str> = t.model.unknown.iter().map(|c| c.text.as_str()).collect();
        assert_eq!(unknown, ["fireuis", "tapapap", "toiletister"]);
        // "toiletister" runs on a name of the table, but no panorama of this path shows one.
        let garbled: Vec<(&str, &str)> = t
            .model
            .garbled_words
            .iter()
            .map(|g| (g.word.as_str(), g.name.as_str()))
            .collect();
        assert_eq!(garbled, [("fireuis", "fireplace"), ("tapapap", "tap")]);
        assert_eq!(t.model.garbled, Some(1.0));
        assert_eq!((t.human.unknown_words, t.human.garbled), (0.0, Some(0.0)));
    }

    #[test]
    fn without_a_table_words_are_english_and_garbled_copies_unavailable() {
        let set = items(&["wipe the countertops"], &[&["wipe the countertop"]]);
        let t = plain(&set);
        assert!(!t.object_names);
        assert_eq!(t.model.garbled, None);
        assert!(t.garbled_unavailable.unwrap().contains("annotation"));
        assert_eq!(t.model.unknown[0].text, "countertops");
        // With a table naming a countertop, its plural is a word too.
        let mut table = ObjectTable::default();
        table
            .insert(
                "s_a".into(),
                vec![object("1", "kitchen#counter/countertop")],
                "t",
            )
            .unwrap();
        let inputs = TextInputs {
            objects: Some(&table),
            ..TextInputs::default()
        };
        let t = text(&keys(1), &set, &inputs).unwrap();
        assert_eq!(t.model.unknown_words, 0.0);
        assert!(t.garbled_unavailable.unwrap().contains("annotation"));
    }

    /// `phrase_in` outputs of `total` hold "picture of a man", the rest distinct filler.
    fn outputs_with(phrase_in: usize, total: usize) -> Vec<String> {
        (0..total)
            .map(|i| {
                let filler = format!("w{i} x{i} y{i} z{i}");
                if i < phrase_in {
                    format!("see the picture of a man {filler}")
                } else {
                    filler
                }
            })
            .collect()
    }

    #[test]
    fn a_phrase_far_above_the_references_rate_is_over_produced() {
        let outs = outputs_with(12, 20);
        let refs = outputs_with(0, 40);
        let row = RowText {
            outputs: outs
                .iter()
                .enumerate()
                .map(|(i, o)| (i, o.as_str()))
                .collect(),
            references: refs.iter().map(String::as_str).collect(),
        };
        let (phrases, holding) = over_produced(&row, &TextOptions::default());
        let names: Vec<&str> = phrases.iter().map(|p| p.phrase.as_str()).collect();
        // 12/20 against (0+1)/40: 24 times the rate; sorted by outputs, then phrase.
        assert_eq!(
            names,
            ["picture of a man", "see the picture of", "the picture of a"]
        );
        assert_eq!((phrases[0].outputs, phrases[0].references), (12, 0));
        assert!(
            (phrases[0].ratio - 24.0).abs() < 1e-9,
            "{}",
            phrases[0].ratio
        );
        assert_eq!(holding, 12);
        // The same rate in the references (24 of 40): not over-produced.
        let refs = outputs_with(24, 40);
        let row = RowText {
            references: refs.iter().map(String::as_str).collect(),
            ..row
        };
        let (phrases, holding) = over_produced(&row, &TextOptions::default());
        assert!(phrases.is_empty(), "{phrases:?}");
        assert_eq!(holding, 0);
    }

    #[test]
    fn the_human_row_is_first_references_against_the_remaining_ones() {
        let outs = outputs_with(12, 20);
        let refs: Vec<Vec<String>> = (0..20)
            .map(|i| {
                // The first reference of each item holds the phrase where the model's does;
                // items 0-9 have a second reference, the rest only one.
                let mut r = vec![outs[i].clone()];
                if i < 10 {
                    r.push(format!("plain reference {i} here"));
                }
                r
            })
            .collect();
        let set: Vec<TokenizedItem> = (0..20)
            .map(|i| TokenizedItem::new(format!("model output {i}"), refs[i].clone()))
            .collect();
        let t = plain(&set);
        assert_eq!(t.human.outputs, 20);
        assert_eq!(t.human.references, 10);
        assert_eq!(t.model.references, 30);
        // 12/20 against (0+1)/10 is 6 times: over-produced by the first references.
        assert_eq!(t.human.over_produced, Some(0.6));
        assert_eq!(t.model.over_produced, Some(0.0));
        assert_eq!(t.human.distinct_per_item, 1.0);
        // A set whose items have one reference each has nothing to compare its humans with.
        let single = items(&["a b c d"], &[&["e f g h"]]);
        let t = plain(&single);
        assert_eq!((t.human.references, t.human.over_produced), (0, None));
    }

    #[test]
    fn an_item_without_a_record_is_an_error_naming_it() {
        let (table, eps) = world();
        let inputs = TextInputs {
            episodes: Some((&eps, Grouping::PathId)),
            objects: Some(&table),
            ..TextInputs::default()
        };
        let err = text(&["9".into()], &items(&["x"], &[&["y"]]), &inputs).unwrap_err();
        assert!(err.contains("item `9`"), "{err}");
    }
}
