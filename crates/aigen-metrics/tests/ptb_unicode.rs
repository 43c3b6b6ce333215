//! The PTB tokenizer against pycocoevalcap 1.2's own (the CoreNLP 3.4.1 jar plus its punctuation
//! filter) on seeded strings drawn over every Unicode general category
//! (`scripts/fixtures/ptb_unicode_fixtures.py`, issue 28): every token of every string must agree.

use aigen_metrics::tokenize::tokenize_call;

fn code_points(s: &str) -> String {
    s.chars()
        .map(|c| format!("U+{:04X}", c as u32))
        .collect::<Vec<_>>()
        .join(" ")
}

#[test]
fn tokens_agree_with_pycocoevalcap_on_every_general_category() {
    let text = include_str!("fixtures/ptb_unicode.jsonl");
    let cases: Vec<(String, String)> = text
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("a JSON line");
            let s = v["s"].as_str().expect("s").to_string();
            let t = v["t"].as_str().expect("t").to_string();
            (s, t)
        })
        .collect();
    assert!(cases.len() > 4000, "{} cases", cases.len());
    // One call, in file order, as the fixture was made (the last caption lexes at end of input).
    let inputs: Vec<&str> = cases.iter().map(|(s, _)| s.as_str()).collect();
    let ours = tokenize_call(&inputs);
    let bad: Vec<String> = cases
        .iter()
        .zip(&ours)
        .filter(|((_, want), got)| want.split(' ').ne(got.split(' ')))
        .map(|((s, want), got)| {
            format!(
                "{s:?} [{}]\n  pycocoevalcap {want:?} [{}]\n  ours          {got:?} [{}]",
                code_points(s),
                code_points(want),
                code_points(got)
            )
        })
        .collect();
    assert!(
        bad.is_empty(),
        "{} of {} strings differ; the first:\n{}",
        bad.len(),
        cases.len(),
        bad.iter().take(8).cloned().collect::<Vec<_>>().join("\n")
    );
}
