//! Helpers for aigen's tests, shared instead of copied into every crate. A dev-dependency
//! only: nothing here ships.

pub mod fuzz;

use std::path::PathBuf;

/// The directory named by the environment variable `var` (`AIGEN_DATA`, `AIGEN_MODELS`), or
/// `None` after saying loudly on stderr that the test `what` is skipped: a real-data test
/// passes without its data, but never silently.
pub fn env_dir(var: &str, what: &str) -> Option<PathBuf> {
    let dir = std::env::var_os(var).map(PathBuf::from);
    if dir.is_none() {
        eprintln!("SKIPPED: {var} not set ({what} not run)");
    }
    dir
}

/// [`env_dir`] of `AIGEN_DATA`.
pub fn real_data(what: &str) -> Option<PathBuf> {
    env_dir("AIGEN_DATA", what)
}

/// A BERT-style WordPiece `tokenizer.json` (lower-casing, `[CLS] … [SEP]` around a text) whose
/// vocabulary is the five specials (`[PAD]` = 0, `[UNK]`, `[CLS]`, `[SEP]`, `[MASK]`), then
/// `words`, then every ASCII letter, digit and `,.'` with and without `##`, so any such text
/// tokenizes.
pub fn wordpiece_json(words: &[&str]) -> serde_json::Value {
    let specials = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]"];
    let mut vocab: Vec<String> = specials
        .iter()
        .chain(words)
        .map(|t| t.to_string())
        .collect();
    for c in ('a'..='z').chain('0'..='9').chain(",.'".chars()) {
        vocab.push(c.to_string());
        vocab.push(format!("##{c}"));
    }
    let vocab: serde_json::Map<String, serde_json::Value> = vocab
        .iter()
        .enumerate()
        .map(|(i, t)| (t.clone(), (i as i64).into()))
        .collect();
    let added: Vec<serde_json::Value> = specials
        .iter()
        .enumerate()
        .map(|(id, t)| {
            serde_json::json!({"id": id, "content": t, "single_word": false, "lstrip": false,
                "rstrip": false, "normalized": false, "special": true})
        })
        .collect();
    serde_json::json!({
        "version": "1.0", "truncation": null, "padding": null, "added_tokens": added,
        "normalizer": {"type": "BertNormalizer", "clean_text": true,
            "handle_chinese_chars": true, "strip_accents": null, "lowercase": true},
        "pre_tokenizer": {"type": "BertPreTokenizer"},
        "post_processor": {"type": "TemplateProcessing",
            "single": [{"SpecialToken": {"id": "[CLS]", "type_id": 0}},
                {"Sequence": {"id": "A", "type_id": 0}},
                {"SpecialToken": {"id": "[SEP]", "type_id": 0}}],
            "pair": [{"Sequence": {"id": "A", "type_id": 0}},
                {"Sequence": {"id": "B", "type_id": 1}}],
            "special_tokens": {
                "[CLS]": {"id": "[CLS]", "ids": [2], "tokens": ["[CLS]"]},
                "[SEP]": {"id": "[SEP]", "ids": [3], "tokens": ["[SEP]"]}}},
        "decoder": {"type": "WordPiece", "prefix": "##", "cleanup": true},
        "model": {"type": "WordPiece", "unk_token": "[UNK]", "continuing_subword_prefix": "##",
            "max_input_chars_per_word": 100, "vocab": vocab}
    })
}
