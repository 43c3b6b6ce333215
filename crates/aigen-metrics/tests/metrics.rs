//! Integration tests: committed fixtures made by pycocoevalcap 1.2 (scripts/fixtures/) and,
//! through `AIGEN_DATA`, the golden leave-one-out sets and the real annotation files.

use aigen_metrics::{bleu::bleu, cider_d::cider_d, rouge_l::rouge_l, TokenizedItem};
use serde_json::Value;
use std::path::PathBuf;

fn data_dir() -> Option<PathBuf> {
    aigen_testutil::real_data("real-data metrics test")
}

fn read_json(path: &std::path::Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The golden file's items in the source file's order (the order the toolkit saw).
fn golden_items(data: &std::path::Path, name: &str) -> (Value, Vec<String>, Vec<TokenizedItem>) {
    let golden = read_json(
        &data
            .join("metrics_reference/pycocoevalcap_golden")
            .join(name),
    );
    let source = read_json(&data.join(golden["source_file"].as_str().expect("source_file")));
    let tokenized = &golden["coco_ptb"]["tokenized"];
    let mut keys = Vec::new();
    for rec in source.as_array().expect("list") {
        let key = match rec.get("id") {
            Some(Value::String(s)) => s.clone(),
            _ => rec["path_id"].to_string(),
        };
        if tokenized.get(&key).is_some() && !keys.contains(&key) {
            keys.push(key);
        }
    }
    assert_eq!(
        keys.len(),
        golden["num_items"].as_u64().expect("num_items") as usize
    );
    let items = keys
        .iter()
        .map(|k| {
            let t = &tokenized[k];
            TokenizedItem::new(
                t["candidate"].as_str().expect("candidate"),
                t["references"]
                    .as_array()
                    .expect("references")
                    .iter()
                    .map(|r| r.as_str().expect("reference").to_string())
                    .collect(),
            )
        })
        .collect();
    (golden, keys, items)
}

fn assert_close(what: &str, ours: f64, theirs: f64, tol: f64) {
    assert!(
        (ours - theirs).abs() <= tol,
        "{what}: ours {ours:.17} toolkit {theirs:.17} (diff {:e})",
        ours - theirs
    );
}

const GOLDEN: [&str; 3] = [
    "reverie_val_seen_loo_scores.json",
    "reverie_val_unseen_loo_scores.json",
    "r2r_val_unseen_loo_scores.json",
];

#[test]
fn bleu_rouge_cider_match_the_toolkit_on_golden_sets() {
    let Some(data) = data_dir() else { return };
    for name in GOLDEN {
        let (golden, keys, items) = golden_items(&data, name);
        let corpus = &golden["coco_ptb"]["corpus"];
        let per_item = &golden["coco_ptb"]["per_item"];
        let b = bleu(&items);
        let r = rouge_l(&items);
        let c = cider_d(&items);
        let mut checks: Vec<(&str, &aigen_metrics::MetricScore)> =
            vec![("ROUGE_L", &r), ("CIDEr", &c)];
        let names = ["Bleu_1", "Bleu_2", "Bleu_3", "Bleu_4"];
        for (n, s) in names.iter().zip(&b) {
            checks.push((n, s));
        }
        for (metric, score) in checks {
            let want = corpus[metric].as_f64().expect("corpus score");
            assert_close(&format!("{name} {metric} corpus"), score.corpus, want, 0.0);
            for (k, ours) in keys.iter().zip(&score.per_item) {
                let want = per_item[k][metric].as_f64().expect("per-item score");
                assert_close(&format!("{name} {metric} item {k}"), *ours, want, 0.0);
            }
        }
    }
}

fn fixture(name: &str) -> Value {
    read_json(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(name),
    )
}

/// Made by scripts/fixtures/caption_metrics_fixtures.py (Stanford PTBTokenizer 3.4.1).
#[test]
fn tokenizer_matches_stanford_ptb_on_golden_lines() {
    let golden = fixture("ptb_golden.json");
    let filter = |line: &str| {
        line.split(' ')
            .filter(|t| !aigen_metrics::tokenize::PUNCTUATION_FILTER.contains(t))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut bad = Vec::new();
    let cases = golden["cases"].as_array().expect("cases");
    for case in cases {
        let input = case["input"].as_str().expect("input");
        let want = filter(case["tokens"].as_str().expect("tokens"));
        let got = if case["last_line"].as_bool().expect("last_line") {
            aigen_metrics::tokenize::tokenize_call(&[input]).remove(0)
        } else {
            aigen_metrics::tokenize::tokenize_call(&[input, "x"]).remove(0)
        };
        if got != want {
            bad.push(format!("{input:?}\n  ours {got:?}\n  ptb  {want:?}"));
        }
    }
    assert!(cases.len() > 500);
    assert!(
        bad.is_empty(),
        "{} of {} lines differ:\n{}",
        bad.len(),
        cases.len(),
        bad.join("\n")
    );
}

/// Raw inputs through our protocol (CR/LF rule, two tokenizer calls) against the toolkit.
#[test]
fn protocol_and_scores_match_the_toolkit_on_fixture_sets() {
    let sets = fixture("caption_scores.json");
    for (name, set) in sets.as_object().expect("sets") {
        let keys: Vec<String> = set["keys"]
            .as_array()
            .expect("keys")
            .iter()
            .map(|k| k.as_str().expect("key").to_string())
            .collect();
        let matched = aigen_metrics::protocol::MatchedSet {
            candidates: keys
                .iter()
                .map(|k| {
                    set["candidates"][k]
                        .as_str()
                        .expect("candidate")
                        .to_string()
                })
                .collect(),
            references: keys
                .iter()
                .map(|k| {
                    set["references"][k]
                        .as_array()
                        .expect("refs")
                        .iter()
                        .map(|r| r.as_str().expect("ref").to_string())
                        .collect()
                })
                .collect(),
            keys: keys.clone(),
        };
        let items = aigen_metrics::protocol::tokenize_set(&matched);
        for (k, item) in keys.iter().zip(&items) {
            let t = &set["tokenized"][k];
            assert_eq!(
                item.candidate,
                t["candidate"].as_str().expect("c"),
                "{name} {k} candidate"
            );
            let refs: Vec<&str> = t["references"]
                .as_array()
                .expect("r")
                .iter()
                .map(|r| r.as_str().expect("r"))
                .collect();
            assert_eq!(item.references, refs, "{name} {k} references");
        }
        let b = bleu(&items);
        let mut checks = vec![("ROUGE_L", rouge_l(&items)), ("CIDEr", cider_d(&items))];
        for (n, s) in ["Bleu_1", "Bleu_2", "Bleu_3", "Bleu_4"].into_iter().zip(b) {
            checks.push((n, s));
        }
        for (metric, score) in checks {
            assert_close(
                &format!("{name} {metric}"),
                score.corpus,
                set["corpus"][metric].as_f64().expect("corpus"),
                1e-12,
            );
            for (k, ours) in keys.iter().zip(&score.per_item) {
                let want = set["per_item"][k][metric].as_f64().expect("item");
                assert_close(&format!("{name} {metric} {k}"), *ours, want, 1e-12);
            }
        }
    }
}

/// The human leave-one-out ceiling of metrics-protocol.md for R2R (each instruction against the
/// item's other two, averaged over which one is left out). The REVERIE rows of that table use an
/// averaging over variable-size items that the doc does not spell out; REVERIE is checked
/// bit-exactly against the golden sets above instead.
#[test]
#[allow(clippy::approx_constant)] // 0.318 is a CIDEr value, not 1/pi
fn human_leave_one_out_table() {
    let Some(data) = data_dir() else { return };
    use aigen_data::annotations::Grouping;
    use aigen_metrics::protocol::{load_references, tokenize_set, MatchedSet};
    let cases = [
        (
            "R2R/R2R_val_unseen.json",
            Grouping::PathId,
            [0.544, 0.143, 0.387, 0.318],
        ),
        (
            "R2R/R2R_val_seen.json",
            Grouping::PathId,
            [0.551, 0.145, 0.385, 0.333],
        ),
    ];
    for (file, grouping, want) in cases {
        let refs = load_references(&data.join(file), Some(grouping)).expect("references");
        let max_refs = refs.texts.iter().map(Vec::len).max().unwrap_or(0);
        let mut sums = [0.0f64; 4];
        let mut rounds = 0.0;
        for leave in 0..max_refs.min(3) {
            let mut set = MatchedSet {
                keys: vec![],
                candidates: vec![],
                references: vec![],
            };
            for (k, texts) in refs.keys.iter().zip(&refs.texts) {
                if texts.len() >= 2 && leave < texts.len() {
                    set.keys.push(k.clone());
                    set.candidates.push(texts[leave].clone());
                    set.references.push(
                        texts
                            .iter()
                            .enumerate()
                            .filter(|(j, _)| *j != leave)
                            .map(|(_, t)| t.clone())
                            .collect(),
                    );
                }
            }
            if set.keys.len() < 100 {
                continue;
            }
            let items = tokenize_set(&set);
            let b = bleu(&items);
            let got = [
                b[0].corpus,
                b[3].corpus,
                rouge_l(&items).corpus,
                cider_d(&items).corpus,
            ];
            for (s, g) in sums.iter_mut().zip(got) {
                *s += g;
            }
            rounds += 1.0;
        }
        for ((name, s), w) in ["BLEU-1", "BLEU-4", "ROUGE-L", "CIDEr"]
            .iter()
            .zip(sums)
            .zip(want)
        {
            let got = s / rounds;
            assert!(
                (got - w).abs() <= 0.0015,
                "{file} {name}: ours {got:.4}, protocol table {w}"
            );
        }
    }
}

/// The METEOR data (jar + paraphrase table), or a loud skip.
fn meteor_data() -> Option<aigen_metrics::meteor::DataPaths> {
    match aigen_metrics::meteor::locate_data(None, None) {
        Ok(p) => Some(p),
        Err(reason) => {
            eprintln!(
                "SKIPPED: METEOR data not found ({reason}); set AIGEN_METEOR_JAR or AIGEN_PYTHON"
            );
            None
        }
    }
}

/// A JSON array of strings.
fn strings(v: &Value) -> Vec<String> {
    v.as_array()
        .expect("an array")
        .iter()
        .map(|s| s.as_str().expect("a string").to_string())
        .collect()
}

/// A fixture set's items as the toolkit tokenized them.
fn fixture_items(set: &Value, keys: &[String]) -> Vec<TokenizedItem> {
    keys.iter()
        .map(|k| {
            let t = &set["tokenized"][k];
            TokenizedItem::new(t["candidate"].as_str().unwrap(), strings(&t["references"]))
        })
        .collect()
}

#[test]
fn native_meteor_matches_the_jar_on_fixture_sets() {
    let Some(paths) = meteor_data() else { return };
    let meteor = aigen_metrics::meteor::Meteor::load(&paths).expect("METEOR data loads");
    let sets = fixture("caption_scores.json");
    let mut worst = 0.0f64;
    for (name, set) in sets.as_object().unwrap() {
        let keys = strings(&set["keys"]);
        let items = fixture_items(set, &keys);
        let s = meteor.score(&items).unwrap();
        for (i, k) in keys.iter().enumerate() {
            let theirs = set["per_item"][k]["METEOR"].as_f64().unwrap();
            let gap = (s.per_item[i] - theirs).abs();
            if gap > 1e-9 {
                eprintln!(
                    "{name} {k}: native {} jar {theirs} ({:?})",
                    s.per_item[i], items[i]
                );
            }
            worst = worst.max(gap);
        }
        let theirs = set["corpus"]["METEOR"].as_f64().unwrap();
        eprintln!("{name}: corpus native {} jar {theirs}", s.corpus);
        assert_close(&format!("{name} METEOR corpus"), s.corpus, theirs, 1e-4);
    }
    eprintln!("worst per-item METEOR gap {worst:e}");
    assert!(worst < 1e-3, "worst per-item gap {worst}");
}

/// Looping candidates (issue 28), where the beam search has thousands of equal-ranked paths per
/// step: the bounded beam must keep exactly the paths the jar's full sort keeps, so the native
/// engine gives the jar's doubles on them (kept small enough for the jar's own memory).
#[test]
fn native_meteor_matches_the_jar_on_looping_candidates() {
    let Some(paths) = meteor_data() else { return };
    let meteor = aigen_metrics::meteor::Meteor::load(&paths).expect("METEOR data loads");
    let items: Vec<TokenizedItem> = [
        (
            "walk down the hall ",
            400,
            "walk down the hall and turn left at the door",
        ),
        (
            "go up the stairs and ",
            150,
            "go up the stairs and wait near the stairs",
        ),
        ("the ", 900, "walk past the table to the door of the room"),
        (
            "turn left turn right ",
            250,
            "turn right and then turn left into the bedroom",
        ),
    ]
    .iter()
    .map(|(unit, k, r)| TokenizedItem::new(unit.repeat(*k).trim_end(), vec![*r, "stop"]))
    .collect();
    let ours = meteor.score(&items).unwrap();
    let theirs = aigen_metrics::meteor::meteor_with_jar(&paths.jar, &items).unwrap();
    assert_eq!(ours.per_item, theirs.per_item, "per-item METEOR");
    assert_eq!(ours.corpus, theirs.corpus, "corpus METEOR");
}

/// The fixture's dedicated METEOR set (stems, synonyms, paraphrases, the `-norm` path,
/// punctuation-only, empty and very long sentences): the native engine must give the jar's
/// doubles exactly, per item and for the corpus, since it reproduces every step.
#[test]
fn native_meteor_is_bit_exact_on_the_dedicated_cases() {
    let Some(paths) = meteor_data() else { return };
    let meteor = aigen_metrics::meteor::Meteor::load(&paths).expect("METEOR data loads");
    let set = &fixture("caption_scores.json")["meteor_cases"];
    let keys = strings(&set["keys"]);
    assert!(keys.len() >= 50, "{} cases", keys.len());
    let items = fixture_items(set, &keys);
    // The set must really reach past the aligner's 64- and 128-word bitset boundaries.
    let longest = items
        .iter()
        .flat_map(|i| std::iter::once(&i.candidate).chain(&i.references))
        .map(|s| s.split(' ').count())
        .max()
        .unwrap();
    assert!(longest > 128, "longest sentence {longest} words");
    let s = meteor.score(&items).unwrap();
    let mut wrong = Vec::new();
    for (i, k) in keys.iter().enumerate() {
        let theirs = set["per_item"][k.as_str()]["METEOR"].as_f64().unwrap();
        if s.per_item[i] != theirs {
            wrong.push(format!("{k}: native {} jar {theirs}", s.per_item[i]));
        }
    }
    assert!(
        wrong.is_empty(),
        "per-item differences:\n{}",
        wrong.join("\n")
    );
    let theirs = set["corpus"]["METEOR"].as_f64().unwrap();
    assert_eq!(s.corpus, theirs, "corpus METEOR");
}

/// A tiny synthetic synonym/paraphrase table (no jar needed): checks the matchers and the
/// scorer against values derived by hand from METEOR 1.5's formulas.
#[test]
fn native_meteor_on_synthetic_tables_matches_hand_computed_scores() {
    use aigen_metrics::meteor::data::{JarData, RawParaphrases, Synonyms};
    use aigen_metrics::meteor::Meteor;
    let function_words = ["the", "to", "and", "a", "of"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let synonyms = Synonyms::parse("go\nwent goes\n", "couch\n1\nsofa\n1\ngo\n5\n");
    let jar = JarData {
        function_words,
        prefixes: Default::default(),
        synonyms,
    };
    let table = "0.5\nwalk up\nclimb\n0.4\nclimb\nwalk up\n";
    let raw =
        RawParaphrases::parse_reader(table.as_bytes(), std::path::Path::new("synthetic")).unwrap();
    let meteor = Meteor::from_parts(jar, raw);
    let (alpha, beta, gamma, delta) = (0.85f64, 0.2f64, 0.6f64, 0.75f64);
    let fmean = |p: f64, r: f64| 1.0 / ((1.0 - alpha) / p + alpha / r);

    // Identical: P = R = 1, one chunk covering everything -> no penalty.
    let same = TokenizedItem::new("walk up the stairs", vec!["walk up the stairs"]);
    // Synonyms (couch/sofa by synset, went -> base go by the exception list) and exact
    // function words; everything one-to-one and in order -> one chunk, no penalty.
    let syn = TokenizedItem::new("go to the sofa", vec!["went to the couch"]);
    let syn_expected = {
        let wlen = delta * 2.0 + (1.0 - delta) * 2.0;
        let w = 2.0 * 0.8 * delta + 2.0 * 1.0 * (1.0 - delta);
        fmean(w / wlen, w / wlen)
    };
    // Paraphrase "walk up" -> "climb" (2 reference words, 1 hypothesis word), exact the,
    // stairs, and; "stop"/"wait" unmatched -> one chunk over 4 + 5 matched words.
    let para = TokenizedItem::new(
        "climb the stairs and stop",
        vec!["a b c", "walk up the stairs and wait"],
    );
    let para_expected = {
        let tlen = delta * 3.0 + (1.0 - delta) * 2.0;
        let rlen = delta * 4.0 + (1.0 - delta) * 2.0;
        let tw = (1.0 + 1.0 * 0.6) * delta + 2.0 * (1.0 - delta);
        let rw = (1.0 + 2.0 * 0.6) * delta + 2.0 * (1.0 - delta);
        fmean(tw / tlen, rw / rlen) * (1.0 - gamma * (1.0f64 / 4.5).powf(beta))
    };
    // Stem: turning/turn (Snowball), exact left; "now" unmatched in the reference.
    let stem = TokenizedItem::new("turning left", vec!["turn left now"]);
    let stem_expected = {
        let tw = (1.0 + 0.6) * delta;
        let rw = (1.0 + 0.6) * delta;
        fmean(tw / (2.0 * delta), rw / (3.0 * delta)) * (1.0 - gamma * (1.0f64 / 2.0).powf(beta))
    };
    let empty = TokenizedItem::new("", vec!["walk"]);
    let items = vec![same, syn, para, stem, empty];
    let s = meteor.score(&items).unwrap();
    let expected = [1.0, syn_expected, para_expected, stem_expected, 0.0];
    for (i, (ours, want)) in s.per_item.iter().zip(expected).enumerate() {
        assert_close(&format!("synthetic item {i}"), *ours, want, 1e-12);
    }
    // Corpus: summed statistics (the perfect item adds no chunk), not the mean of items.
    let corpus = {
        // Lengths 15 / 18 words with 5 / 5 function words.
        let tlen = delta * 10.0 + (1.0 - delta) * 5.0;
        let rlen = delta * 13.0 + (1.0 - delta) * 5.0;
        // Matched content words per module (exact 5, stem 1, synonym 2, paraphrase 1 / 2),
        // and 5 exact function words on each side.
        let tw = (5.0 + 0.6 + 2.0 * 0.8 + 0.6) * delta + 5.0 * (1.0 - delta);
        let rw = (5.0 + 0.6 + 2.0 * 0.8 + 2.0 * 0.6) * delta + 5.0 * (1.0 - delta);
        // Two chunks (the two perfect items add none) over 14 + 15 matched words.
        let frag: f64 = 2.0 / ((14.0 + 15.0) / 2.0);
        fmean(tw / tlen, rw / rlen) * (1.0 - gamma * frag.powf(beta))
    };
    assert_close("synthetic corpus", s.corpus, corpus, 1e-12);
    let mean = s.per_item.iter().sum::<f64>() / s.per_item.len() as f64;
    assert!(
        (s.corpus - mean).abs() > 1e-3,
        "corpus must not be the item mean"
    );
}

#[test]
fn snowball_english_stems_as_the_jar() {
    use aigen_metrics::meteor::stem::stem;
    for (w, s) in [
        ("consolingly", "consol"),
        ("consolatory", "consolatori"),
        ("conspicuously", "conspicu"),
        ("generously", "generous"),
        ("skies", "sky"),
        ("dying", "die"),
        ("news", "news"),
        ("running", "run"),
        ("hoped", "hope"),
        ("caresses", "caress"),
        ("ponies", "poni"),
        ("ties", "tie"),
        ("agreed", "agre"),
        ("happy", "happi"),
        ("relational", "relat"),
        ("stairs", "stair"),
        ("hallway", "hallway"),
        ("walking", "walk"),
        ("turned", "turn"),
        ("exceed", "exceed"),
        ("'s", "'s"),
    ] {
        assert_eq!(stem(w), s, "stem({w})");
    }
}

/// Property test (#18 item 4): the predictions reader returns an error or predictions, never
/// panics, on byte edits and JSON mutations of both result formats.
mod fuzz {
    use aigen_metrics::nav::{load_predictions, predictions_from_value};
    use aigen_testutil::fuzz::{apply, edits, json_mutation, mutate_json};
    use proptest::prelude::*;
    use std::path::Path;

    const SEED: &str = r#"[{"instr_id":"7_0","trajectory":[["a",0.5,0],["a",1.0,0.0],["b",1,0]]},
        {"instr_id":"7_15_1","trajectory":[["a"],["b","c"]],"pred_objid":15},
        {"instr_id":"7_15_2","trajectory":["a","b"],"pred_objid":"15"}]"#;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn predictions_never_panic(e in edits(), m in json_mutation()) {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("preds.json");
            std::fs::write(&p, apply(SEED.as_bytes(), &e)).unwrap();
            let _ = load_predictions(&p);
            let mut v: serde_json::Value = serde_json::from_str(SEED).unwrap();
            mutate_json(&mut v, &m.0, m.1);
            let _ = predictions_from_value(Path::new("preds.json"), &v);
        }
    }
}

/// `aigen eval` refuses an instruction index the item does not have (`4332_7` for a path of
/// three instructions: issue #28, item 12), as `nav-eval` does; an index it has is the item.
#[test]
fn an_instruction_index_beyond_the_item_is_refused() {
    use aigen_metrics::protocol::{parse_candidates, parse_references};
    let p = std::path::Path::new("refs.json");
    let refs = parse_references(p, r#"{"4332": ["a b", "c d", "e f"]}"#, None).unwrap();
    let ok =
        parse_candidates(p, r#"[{"instr_id": "4332_2", "instruction": "go"}]"#, &refs).unwrap();
    assert_eq!(ok.entries[0].0, "4332");
    let e = parse_candidates(p, r#"[{"instr_id": "4332_7", "instruction": "go"}]"#, &refs)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("4332_7") && e.contains("has 3 instruction(s)"),
        "{e}"
    );
}
