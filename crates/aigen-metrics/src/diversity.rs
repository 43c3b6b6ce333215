//! Diversity of a generated set (AIGeN's table), on the same PTB tokens the caption metrics use:
//! %novel (share of generated sentences not found verbatim, after tokenization, among the
//! training instructions), distinct unigrams and bigrams over the whole set, Div-1/Div-2 (distinct
//! unigrams/bigrams over the total number of words) both whole-set and averaged per sentence,
//! mean length and vocabulary size.

use std::collections::HashSet;

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Diversity {
    pub sentences: usize,
    /// Fraction (0-1) of sentences absent from the training set; `None` without a training set.
    pub novel: Option<f64>,
    pub distinct_unigrams: usize,
    pub distinct_bigrams: usize,
    /// Whole set: distinct unigrams / total words (falls as the set grows).
    pub div1: f64,
    /// Whole set: distinct bigrams / total words.
    pub div2: f64,
    /// Mean over non-empty sentences of distinct unigrams / words of that sentence.
    pub div1_per_sentence: f64,
    /// Mean over non-empty sentences of distinct bigrams / words of that sentence.
    pub div2_per_sentence: f64,
    /// Words per sentence.
    pub mean_length: f64,
    /// Distinct words over the whole set (equal to `distinct_unigrams`, named as papers do).
    pub vocabulary_size: usize,
}

/// `generated` and `training` are tokenized sentences (space-joined tokens).
pub fn diversity(generated: &[String], training: Option<&[String]>) -> Diversity {
    let mut unigrams: HashSet<&str> = HashSet::new();
    let mut bigrams: HashSet<(&str, &str)> = HashSet::new();
    let mut words = 0usize;
    let (mut d1_sum, mut d2_sum, mut nonempty) = (0.0f64, 0.0f64, 0usize);
    for s in generated {
        let toks: Vec<&str> = s.split_whitespace().collect();
        words += toks.len();
        unigrams.extend(toks.iter().copied());
        bigrams.extend(toks.windows(2).map(|w| (w[0], w[1])));
        if !toks.is_empty() {
            let u: HashSet<&str> = toks.iter().copied().collect();
            let b: HashSet<(&str, &str)> = toks.windows(2).map(|w| (w[0], w[1])).collect();
            d1_sum += u.len() as f64 / toks.len() as f64;
            d2_sum += b.len() as f64 / toks.len() as f64;
            nonempty += 1;
        }
    }
    let ratio = |a: f64, b: usize| if b == 0 { 0.0 } else { a / b as f64 };
    let novel = training.map(|train| {
        let known: HashSet<&str> = train.iter().map(String::as_str).collect();
        let new = generated
            .iter()
            .filter(|s| !known.contains(s.as_str()))
            .count();
        ratio(new as f64, generated.len())
    });
    Diversity {
        sentences: generated.len(),
        novel,
        distinct_unigrams: unigrams.len(),
        distinct_bigrams: bigrams.len(),
        div1: ratio(unigrams.len() as f64, words),
        div2: ratio(bigrams.len() as f64, words),
        div1_per_sentence: ratio(d1_sum, nonempty),
        div2_per_sentence: ratio(d2_sum, nonempty),
        mean_length: ratio(words as f64, generated.len()),
        vocabulary_size: unigrams.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_by_hand() {
        let g = vec!["go left go".to_string(), "go right".to_string()];
        let train = vec!["go right".to_string()];
        let d = diversity(&g, Some(&train));
        assert_eq!(d.distinct_unigrams, 3);
        assert_eq!(d.distinct_bigrams, 3); // go-left, left-go, go-right
        assert_eq!(d.div1, 3.0 / 5.0);
        assert_eq!(d.div2, 3.0 / 5.0);
        assert_eq!(d.novel, Some(0.5));
        assert_eq!(d.mean_length, 2.5);
        assert!((d.div1_per_sentence - (2.0 / 3.0 + 1.0) / 2.0).abs() < 1e-15);
    }
}
