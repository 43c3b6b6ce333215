//! Integration tests: committed fixtures made by pycocoevalcap 1.2 (scripts/fixtures/) and,
//! through `AIGEN_DATA`, the golden leave-one-out sets and the real annotation files.

use aigen_metrics::{bleu::bleu, cider_d::cider_d, rouge_l::rouge_l, TokenizedItem};
use serde_json::Value;
use std::path::PathBuf;

fn data_dir() -> Option<PathBuf> {
    match std::env::var_os("AIGEN_DATA") {
        Some(d) => Some(PathBuf::from(d)),
        None => {
            eprintln!("SKIPPED: AIGEN_DATA not set");
            None
        }
    }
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
