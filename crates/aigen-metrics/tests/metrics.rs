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
