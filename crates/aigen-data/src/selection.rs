//! The selection split: whole Matterport3D training scans held out of training, for early
//! stopping and model choice on environments the model has not seen.
//!
//! REVERIE's and R2R's `val_seen` splits are paths in the *training* scans: choosing a model on
//! them rewards reciting those scans (docs/results.md). The selection split holds out
//! [`SELECTION_SCANS`], the first eight training scans in the order of the SHA-256 of their ids
//! (a rule that names no result), the same for every model, dataset and setting: their
//! training-file records become the selection items and leave training.

use crate::annotations::Episode;
use crate::digest::sha256_hex;

/// The first eight of the 61 R2R training scans (REVERIE trains on 60 of them, all eight
/// included) in SHA-256 order of the scan id.
pub const SELECTION_SCANS: [&str; 8] = [
    "B6ByNegPMKs",
    "gTV8FGcVJC9",
    "Pm6F8kyY3z2",
    "GdvgFV5R1Z5",
    "pRbA3pwrgk9",
    "ur6pFq6Qu1A",
    "82sE5b5pLXE",
    "b8cTxDM8gDG",
];

/// Whether a scan is held out for selection.
pub fn is_selection_scan(scan: &str) -> bool {
    SELECTION_SCANS.contains(&scan)
}

/// Training records split into (training, selection) by scan, order kept.
pub fn split_selection(episodes: Vec<Episode>) -> (Vec<Episode>, Vec<Episode>) {
    episodes
        .into_iter()
        .partition(|e| !is_selection_scan(&e.scan.0))
}

/// The held-out scans of a set of training scans by the rule above: the first `n` in SHA-256
/// order of their ids (what [`SELECTION_SCANS`] is for R2R's training scans, a tested fact).
pub fn selection_rule<'a>(scans: impl IntoIterator<Item = &'a str>, n: usize) -> Vec<String> {
    let mut all: Vec<(String, &str)> = scans
        .into_iter()
        .map(|s| (sha256_hex(s.as_bytes()), s))
        .collect();
    all.sort();
    all.dedup();
    all.into_iter().take(n).map(|(_, s)| s.to_owned()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_list_is_in_rule_order() {
        assert_eq!(selection_rule(SELECTION_SCANS, 8), SELECTION_SCANS);
        assert!(is_selection_scan("pRbA3pwrgk9"));
        assert!(!is_selection_scan("zsNo4HB9uLZ"));
    }
}
