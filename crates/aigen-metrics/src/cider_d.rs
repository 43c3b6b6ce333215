//! CIDEr-D as coco-caption computes it (what the toolkit calls "CIDEr"; `cider_scorer.py`,
//! n = 1..4, sigma = 6):
//!
//! `CIDEr-D(c, S) = 10/4 * sum_n 1/|S| sum_{s in S} [sum_g min(v_c(g), v_s(g)) v_s(g)]
//!                  / (|v_c| |v_s|) * exp(-d^2 / 2 sigma^2)`
//!
//! with tf-idf weights `tf * (log N - log max(1, df))`, df counted over the references of the
//! items scored together (so a score depends on the set), and `d` the difference of the BIGRAM
//! counts (`max(len - 1, 0)`), not of word counts. Sums follow the toolkit's order so results
//! match to the last bits; the corpus score is numpy's mean.

use crate::fxhash::{FxHashMap, FxHashSet};
use crate::ngrams::{count_items, Ngram, NgramCounts};
use crate::{numpy, MetricScore, TokenizedItem};
use rayon::prelude::*;

const N: usize = 4;
const SIGMA: f64 = 6.0;

pub fn cider_d(items: &[TokenizedItem]) -> MetricScore {
    cider_d_counted(&count_items(items, N))
}

/// [`cider_d`] from n-gram counts (n = 1..4) shared with BLEU.
pub(crate) fn cider_d_counted(counted: &[(NgramCounts, Vec<NgramCounts>)]) -> MetricScore {
    // Document frequency: a float count per n-gram, so the order of additions cannot matter.
    let mut df: FxHashMap<Ngram, f64> = FxHashMap::default();
    let mut seen: FxHashSet<Ngram> = FxHashSet::default();
    for (_, item_refs) in counted {
        seen.clear();
        for r in item_refs {
            for (g, _) in r.iter() {
                if seen.insert(*g) {
                    *df.entry(*g).or_insert(0.0) += 1.0;
                }
            }
        }
    }
    let ref_len = (counted.len() as f64).ln();
    let vectorize = |counts: &NgramCounts| -> Vector {
        let mut weights: [Vec<(Ngram, f64)>; N] = Default::default();
        let mut norm = [0.0f64; N];
        let mut length = 0usize;
        for (g, tf) in counts.iter() {
            let d = df.get(g).copied().unwrap_or(0.0).max(1.0).ln();
            let n = g.len() - 1;
            let w = tf as f64 * (ref_len - d);
            weights[n].push((*g, w));
            norm[n] += w.powi(2);
            if n == 1 {
                length += tf;
            }
        }
        Vector {
            lookup: weights
                .iter()
                .map(|ws| ws.iter().copied().collect())
                .collect(),
            weights,
            norm: norm.map(f64::sqrt),
            length,
        }
    };

    let per_item: Vec<f64> = counted
        .par_iter()
        .map(|(c, item_refs)| {
            let vc = vectorize(c);
            let mut score = [0.0f64; N];
            for r in item_refs {
                let vr = vectorize(r);
                let s = similarity(&vc, &vr);
                for n in 0..N {
                    score[n] += s[n];
                }
            }
            let mut avg = numpy::mean(&score);
            avg /= item_refs.len() as f64;
            avg * 10.0
        })
        .collect();
    MetricScore {
        corpus: numpy::mean(&per_item),
        per_item,
    }
}

struct Vector {
    /// Per n, the weights in the toolkit's insertion order.
    weights: [Vec<(Ngram, f64)>; N],
    lookup: Vec<FxHashMap<Ngram, f64>>,
    norm: [f64; N],
    /// Number of bigrams (the toolkit's "length").
    length: usize,
}

#[allow(clippy::needless_range_loop)] // parallel per-n arrays, as in the reference
fn similarity(hyp: &Vector, reference: &Vector) -> [f64; N] {
    let delta = hyp.length as f64 - reference.length as f64;
    let penalty = std::f64::consts::E.powf(-(delta.powi(2)) / (2.0 * SIGMA.powi(2)));
    let mut val = [0.0f64; N];
    for n in 0..N {
        for (g, wh) in &hyp.weights[n] {
            let wr = reference.lookup[n].get(g).copied().unwrap_or(0.0);
            val[n] += wh.min(wr) * wr;
        }
        if hyp.norm[n] != 0.0 && reference.norm[n] != 0.0 {
            val[n] /= hyp.norm[n] * reference.norm[n];
        }
        val[n] *= penalty;
    }
    val
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_single_item_scores_zero() {
        let s = cider_d(&[TokenizedItem::new("a b c", vec!["a b c"])]);
        assert_eq!(s.corpus, 0.0);
    }

    #[test]
    fn scores_depend_on_the_set() {
        let a = TokenizedItem::new(
            "walk to the door",
            vec!["walk to the door", "go to the door"],
        );
        let b = TokenizedItem::new("turn left", vec!["turn left now"]);
        let c = TokenizedItem::new("stop", vec!["go to the stairs"]);
        let two = cider_d(&[a.clone(), b.clone()]);
        let three = cider_d(&[a, b, c]);
        assert!(two.per_item[0] > 0.0);
        assert_ne!(two.per_item[0], three.per_item[0]);
    }
}
