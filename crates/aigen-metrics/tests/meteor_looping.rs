//! METEOR on looping generator output (issue 28): the aligner's memory no longer grows with
//! the square of the repeated words. Its own test binary, so the process's peak RSS is this
//! test's alone.

use aigen_metrics::meteor::data::{JarData, RawParaphrases, Synonyms};
use aigen_metrics::meteor::Meteor;
use aigen_metrics::TokenizedItem;

/// The process's peak resident set (`VmHWM`), in MiB.
fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").expect("/proc/self/status");
    let kb: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .expect("VmHWM in /proc/self/status");
    kb / 1024.0
}

/// Small hand-made tables: the looping case exercises the aligner, not the data.
fn synthetic_meteor() -> Meteor {
    let function_words = ["the", "to", "and", "a", "at", "down"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let jar = JarData {
        function_words,
        prefixes: Default::default(),
        synonyms: Synonyms::parse("", "hall\n1\ncorridor\n1\n"),
    };
    let table = "0.5\nwalk down\ndescend\n";
    let raw =
        RawParaphrases::parse_reader(table.as_bytes(), std::path::Path::new("synthetic")).unwrap();
    Meteor::from_parts(jar, raw)
}

/// A 1 MB looping candidate (`"walk down the hall " * 55189`, 220,756 words) against a normal
/// reference scores in under 30 s with a peak RSS under 400 MiB (measured in the test profile
/// on a 2-core AMD EPYC: 0.8-1.3 s and 47 MiB; before the fix 200 KB asked for 5.5 GB). The
/// bounds leave room for a loaded CI machine; docs/reliability.md lists the case.
#[test]
fn a_1mb_looping_candidate_scores_in_bounded_time_and_memory() {
    let meteor = synthetic_meteor();
    let candidate = "walk down the hall ".repeat(55_189);
    assert!(candidate.len() >= 1_048_576);
    let reference = "walk down the hall and turn left at the corridor then walk to the door";
    let items = vec![
        TokenizedItem::new(candidate.trim_end(), vec![reference]),
        TokenizedItem::new("walk down the hall", vec![reference]),
    ];
    let t = std::time::Instant::now();
    let s = meteor.score(&items).expect("scores");
    let secs = t.elapsed().as_secs_f64();
    let rss = peak_rss_mib();
    eprintln!("1 MB looping candidate: {secs:.2} s, peak RSS {rss:.0} MiB");
    assert!(s.per_item[0] > 0.0 && s.per_item[0] < s.per_item[1]);
    assert!(secs < 30.0, "took {secs:.1} s");
    assert!(rss < 400.0, "peak RSS {rss:.0} MiB");
}
