//! BLEU-1..4 as coco-caption's `Bleu(4)` computes it (`bleu_scorer.py`, option `closest`):
//! clipped n-gram counts against the per-n-gram maximum over references, the reference length
//! closest to the hypothesis (ties to the shorter), and the toolkit's smoothing constants
//! `(correct + 1e-15) / (guess + 1e-9)` applied at both the sentence and corpus level.
//! Corpus BLEU comes from summed statistics, not from the mean of sentence scores.

use crate::fxhash::FxHashMap;
use crate::ngrams::{count_items, Ngram, NgramCounts};
use crate::{MetricScore, TokenizedItem};
use rayon::prelude::*;

const SMALL: f64 = 1e-9;
const TINY: f64 = 1e-15;

/// The exponent `1 / (k + 1)`, hidden from the optimiser: once a loop is unrolled, LLVM turns
/// `pow(x, 0.5)` into `sqrt(x)`, which differs from the libm `pow` Python calls in the last bit
/// now and then (seen on a REVERIE item's BLEU-2).
fn root(k: usize) -> f64 {
    std::hint::black_box(1.0 / (k as f64 + 1.0))
}

/// The corpus statistics behind corpus BLEU, named as `bleu_scorer.py` prints them with
/// `verbose=1` (`testlen`, `reflen`, `guess`, `correct`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BleuTotals {
    pub test_len: usize,
    /// Sum of each item's closest reference length.
    pub ref_len: usize,
    /// Candidate n-grams, n = 1..4.
    pub guess: [usize; 4],
    /// Clipped matching n-grams, n = 1..4.
    pub correct: [usize; 4],
}

/// BLEU-1..BLEU-4 (index 0..3), corpus and per item.
pub fn bleu(items: &[TokenizedItem]) -> [MetricScore; 4] {
    bleu_counted(&count_items(items, 4)).0
}

/// [`bleu`] and the corpus statistics it came from.
pub fn bleu_with_totals(items: &[TokenizedItem]) -> ([MetricScore; 4], BleuTotals) {
    bleu_counted(&count_items(items, 4))
}

/// [`bleu_with_totals`] from n-gram counts (n = 1..4) shared with CIDEr-D.
// Index loops mirror the reference's parallel per-n arrays.
#[allow(clippy::needless_range_loop)]
pub(crate) fn bleu_counted(
    counted: &[(NgramCounts, Vec<NgramCounts>)],
) -> ([MetricScore; 4], BleuTotals) {
    struct ItemStats {
        test_len: usize,
        ref_len: usize,
        guess: [usize; 4],
        correct: [usize; 4],
        scores: [f64; 4],
    }
    // Items are independent; the corpus totals are integer sums (order-free).
    let stats: Vec<ItemStats> = counted
        .par_iter()
        .map(|(test, refs)| {
            let mut max_ref: FxHashMap<Ngram, usize> = FxHashMap::default();
            let mut ref_lens = Vec::with_capacity(refs.len());
            for counts in refs {
                ref_lens.push(counts.len);
                for (g, c) in counts.iter() {
                    let e = max_ref.entry(*g).or_insert(0);
                    *e = (*e).max(c);
                }
            }
            let test_len = test.len;
            // min over (|l - testlen|, l): closest, ties to the shorter.
            let ref_len = ref_lens
                .iter()
                .copied()
                .min_by_key(|&l| (l.abs_diff(test_len), l))
                .unwrap_or(0);
            let mut guess = [0usize; 4];
            let mut correct = [0usize; 4];
            for k in 0..4 {
                guess[k] = (test_len + 1).saturating_sub(k + 1);
            }
            for (g, c) in test.iter() {
                correct[g.len() - 1] += c.min(max_ref.get(g).copied().unwrap_or(0));
            }
            let mut b = 1.0f64;
            let ratio = (test_len as f64 + TINY) / (ref_len as f64 + SMALL);
            let mut scores = [0.0f64; 4];
            for k in 0..4 {
                b *= (correct[k] as f64 + TINY) / (guess[k] as f64 + SMALL);
                let mut s = b.powf(root(k));
                if ratio < 1.0 {
                    s *= (1.0 - 1.0 / ratio).exp();
                }
                scores[k] = s;
            }
            ItemStats {
                test_len,
                ref_len,
                guess,
                correct,
                scores,
            }
        })
        .collect();

    let mut per_item: [Vec<f64>; 4] = Default::default();
    let mut total_test = 0usize;
    let mut total_ref = 0usize;
    let mut total_guess = [0usize; 4];
    let mut total_correct = [0usize; 4];
    for s in &stats {
        total_test += s.test_len;
        total_ref += s.ref_len;
        for k in 0..4 {
            total_guess[k] += s.guess[k];
            total_correct[k] += s.correct[k];
            per_item[k].push(s.scores[k]);
        }
    }

    let ratio = (total_test as f64 + TINY) / (total_ref as f64 + SMALL);
    let mut b = 1.0f64;
    let mut corpus = [0.0f64; 4];
    for k in 0..4 {
        b *= (total_correct[k] as f64 + TINY) / (total_guess[k] as f64 + SMALL);
        corpus[k] = b.powf(root(k));
        if ratio < 1.0 {
            corpus[k] *= (1.0 - 1.0 / ratio).exp();
        }
    }
    let totals = BleuTotals {
        test_len: total_test,
        ref_len: total_ref,
        guess: total_guess,
        correct: total_correct,
    };
    let [p0, p1, p2, p3] = per_item;
    let scores = [
        MetricScore {
            corpus: corpus[0],
            per_item: p0,
        },
        MetricScore {
            corpus: corpus[1],
            per_item: p1,
        },
        MetricScore {
            corpus: corpus[2],
            per_item: p2,
        },
        MetricScore {
            corpus: corpus[3],
            per_item: p3,
        },
    ];
    (scores, totals)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_sentence_scores_one() {
        let items = vec![TokenizedItem::new("a b c d e", vec!["a b c d e"])];
        let s = bleu(&items);
        for m in &s {
            assert!((m.corpus - 1.0).abs() < 1e-8, "{}", m.corpus);
        }
    }

    #[test]
    fn closest_reference_length_ties_to_shorter() {
        // hypothesis of 3 words, references of 2 and 4 words: closest ties, the shorter (2) wins,
        // so there is no brevity penalty.
        let items = vec![TokenizedItem::new("a b c", vec!["a b c d", "a b"])];
        let s = bleu(&items);
        assert!((s[0].corpus - 1.0).abs() < 1e-8);
    }

    #[test]
    fn totals_are_the_summed_statistics() {
        let items = vec![
            TokenizedItem::new("a b c", vec!["a b c d", "a b"]),
            TokenizedItem::new("x y", vec!["x z"]),
        ];
        let (_, t) = bleu_with_totals(&items);
        assert_eq!(t.test_len, 5);
        assert_eq!(t.ref_len, 2 + 2);
        assert_eq!(t.guess, [5, 3, 1, 0]);
        assert_eq!(t.correct, [4, 2, 1, 0]);
    }
}
