//! ROC-AUC of a scorer that should rank positives above negatives: the probability that a
//! random positive scores above a random negative, ties counting one half (the Mann-Whitney
//! statistic over `n_pos * n_neg`, which is what `sklearn.metrics.roc_auc_score` computes).

use crate::error::{MetricsError, Result};

/// ROC-AUC of `positives` against `negatives`. Both must be non-empty and free of NaN (a NaN
/// has no rank: an error, never a silent half).
pub fn roc_auc(positives: &[f64], negatives: &[f64]) -> Result<f64> {
    if positives.is_empty() || negatives.is_empty() {
        return Err(MetricsError::Data {
            what: "ROC-AUC".into(),
            message: format!(
                "needs positives and negatives ({} and {})",
                positives.len(),
                negatives.len()
            ),
        });
    }
    if positives.iter().chain(negatives).any(|x| x.is_nan()) {
        return Err(MetricsError::Data {
            what: "ROC-AUC".into(),
            message: "a score is NaN".into(),
        });
    }
    // (score, is positive), sorted; a run of equal scores shares its mean rank.
    let mut all: Vec<(f64, bool)> = positives
        .iter()
        .map(|&s| (s, true))
        .chain(negatives.iter().map(|&s| (s, false)))
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut rank_sum = 0.0;
    let mut i = 0;
    while i < all.len() {
        let mut j = i;
        while j + 1 < all.len() && all[j + 1].0 == all[i].0 {
            j += 1;
        }
        // Ranks i+1 ..= j+1, mean (i + j + 2) / 2.
        let mean_rank = (i + j + 2) as f64 / 2.0;
        rank_sum += mean_rank * all[i..=j].iter().filter(|x| x.1).count() as f64;
        i = j + 1;
    }
    let (p, n) = (positives.len() as f64, negatives.len() as f64);
    Ok((rank_sum - p * (p + 1.0) / 2.0) / (p * n))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition, pair by pair.
    fn pairwise(pos: &[f64], neg: &[f64]) -> f64 {
        let mut s = 0.0;
        for &p in pos {
            for &n in neg {
                s += if p > n {
                    1.0
                } else if p == n {
                    0.5
                } else {
                    0.0
                };
            }
        }
        s / (pos.len() * neg.len()) as f64
    }

    #[test]
    fn hand_made_cases() {
        assert_eq!(roc_auc(&[1.0, 2.0], &[0.0, -1.0]).unwrap(), 1.0);
        assert_eq!(roc_auc(&[0.0], &[1.0]).unwrap(), 0.0);
        assert_eq!(roc_auc(&[0.5, 0.5], &[0.5]).unwrap(), 0.5);
        // sklearn.metrics.roc_auc_score([1, 1, 0, 0, 1], [0.9, 0.4, 0.4, 0.2, 0.1]) = 0.5833...
        let got = roc_auc(&[0.9, 0.4, 0.1], &[0.4, 0.2]).unwrap();
        assert!((got - 3.5 / 6.0).abs() < 1e-15, "{got}");
    }

    #[test]
    fn equals_the_pairwise_definition_with_ties() {
        let mut x = 12345u64;
        let mut next = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((x >> 33) % 7) as f64 / 2.0
        };
        for _ in 0..20 {
            let pos: Vec<f64> = (0..13).map(|_| next()).collect();
            let neg: Vec<f64> = (0..9).map(|_| next()).collect();
            let a = roc_auc(&pos, &neg).unwrap();
            assert!((a - pairwise(&pos, &neg)).abs() < 1e-12);
        }
    }

    #[test]
    fn empty_or_nan_is_an_error() {
        assert!(roc_auc(&[], &[1.0]).is_err());
        assert!(roc_auc(&[1.0], &[]).is_err());
        assert!(roc_auc(&[f64::NAN], &[1.0]).is_err());
    }
}
