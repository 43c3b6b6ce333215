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
    // `AIGEN_PTB_UNICODE_FIXTURE` names another draw (the script's count, seed and output
    // arguments), to check strings the tables were not fixed on.
    let text = match std::env::var_os("AIGEN_PTB_UNICODE_FIXTURE") {
        Some(path) => std::fs::read_to_string(&path).expect("AIGEN_PTB_UNICODE_FIXTURE reads"),
        None => include_str!("fixtures/ptb_unicode.jsonl").to_string(),
    };
    let cases: Vec<(String, String)> = text
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("a JSON line");
            let s = v["s"].as_str().expect("s").to_string();
            let t = v["t"].as_str().expect("t").to_string();
            (s, t)
        })
        .collect();
    assert!(cases.len() >= 1000, "{} cases", cases.len());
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

/// Issue 28's scoring case: with the combining tilde split off, a candidate that drops it
/// (`nin o`) matched the reference exactly; the values are pycocoevalcap 1.2's for this set
/// (its PTBTokenizer, Bleu(4) and Cider on the same dictionaries).
#[test]
fn combining_marks_score_as_in_pycocoevalcap() {
    use aigen_metrics::evaluate::{evaluate, Metric, Options, Outcome};
    use aigen_metrics::protocol::MatchedSet;
    let set = MatchedSet {
        keys: vec!["a".into(), "b".into()],
        candidates: vec![
            "walk to the nin o by the door".into(),
            "turn left at the cafe\u{301} and stop".into(),
        ],
        references: vec![
            vec![
                "walk to the nin\u{303}o by the door".into(),
                "go to the child near the door".into(),
            ],
            vec![
                "turn left at the cafe\u{301} and stop".into(),
                "stop by the cafe\u{301}".into(),
            ],
        ],
    };
    let options = Options {
        metrics: vec![Metric::Bleu, Metric::CiderD],
        meteor_jar: None,
        spice_jar: None,
        train: None,
    };
    let report = evaluate(&set, &options);
    let corpus = |name: &str| match &report.metrics[name] {
        Outcome::Available { corpus, .. } => *corpus,
        Outcome::Unavailable { reason } => panic!("{name}: {reason}"),
    };
    for (name, theirs) in [("Bleu_4", 0.6589582420590727), ("CIDEr", 4.405831838487215)] {
        let ours = corpus(name);
        assert!(
            (ours - theirs).abs() < 1e-12,
            "{name}: ours {ours}, pycocoevalcap {theirs}"
        );
    }
}
