//! ROUGE-L as coco-caption computes it (`rouge.py`, beta 1.2): tokens split on single spaces
//! (so an empty string is one empty token), per reference LCS precision and recall, the maximum
//! precision and the maximum recall taken independently, and the corpus score the numpy mean of
//! item scores.

use crate::{numpy, MetricScore, TokenizedItem};
use rayon::prelude::*;

const BETA: f64 = 1.2;

pub fn rouge_l(items: &[TokenizedItem]) -> MetricScore {
    let per_item: Vec<f64> = items.par_iter().map(item_score).collect();
    MetricScore {
        corpus: numpy::mean(&per_item),
        per_item,
    }
}

/// ROUGE-L F of one tokenized candidate against one tokenized reference (coco's item score
/// with a single reference): the similarity minimum-Bayes-risk selection averages.
pub fn pair_score(candidate: &str, reference: &str) -> f64 {
    item_score(&TokenizedItem::new(candidate, vec![reference]))
}

fn item_score(item: &TokenizedItem) -> f64 {
    let cand: Vec<&str> = item.candidate.split(' ').collect();
    let mut prec_max = f64::NEG_INFINITY;
    let mut rec_max = f64::NEG_INFINITY;
    for r in &item.references {
        let reference: Vec<&str> = r.split(' ').collect();
        let lcs = lcs_len(&reference, &cand) as f64;
        prec_max = prec_max.max(lcs / cand.len() as f64);
        rec_max = rec_max.max(lcs / reference.len() as f64);
    }
    if prec_max != 0.0 && rec_max != 0.0 {
        let b2 = BETA.powi(2);
        ((1.0 + b2) * prec_max * rec_max) / (rec_max + b2 * prec_max)
    } else {
        0.0
    }
}

fn lcs_len(a: &[&str], b: &[&str]) -> usize {
    let (long, short) = if a.len() < b.len() { (b, a) } else { (a, b) };
    let mut prev = vec![0usize; short.len() + 1];
    let mut cur = vec![0usize; short.len() + 1];
    for x in long {
        for (j, y) in short.iter().enumerate() {
            cur[j + 1] = if x == y {
                prev[j] + 1
            } else {
                prev[j + 1].max(cur[j])
            };
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[short.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_against_empty_scores_one() {
        let s = rouge_l(&[TokenizedItem::new("", vec![""])]);
        assert_eq!(s.corpus, 1.0);
    }

    #[test]
    fn lcs_is_order_aware() {
        assert_eq!(lcs_len(&["a", "b", "c", "d"], &["b", "d", "a"]), 2);
    }
}
