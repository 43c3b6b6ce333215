//! N-gram counting shared by BLEU and CIDEr-D, keeping the toolkit's insertion order
//! (n = 1 first, then by position) because CIDEr-D's float sums follow it.

use crate::fxhash::FxHashMap;
use rayon::prelude::*;

/// Interns words so n-grams are small fixed-size keys.
#[derive(Default)]
pub struct Vocabulary<'a> {
    ids: FxHashMap<&'a str, u32>,
}

impl<'a> Vocabulary<'a> {
    pub fn id(&mut self, word: &'a str) -> u32 {
        let next = self.ids.len() as u32;
        *self.ids.entry(word).or_insert(next)
    }

    /// Word ids of a sentence split on whitespace like Python's `str.split()`.
    pub fn sentence(&mut self, sentence: &'a str) -> Vec<u32> {
        python_split(sentence).map(|w| self.id(w)).collect()
    }
}

/// Python's `str.split()`: Rust's Unicode whitespace plus the four ASCII separators
/// U+001C..U+001F, which Python also splits on (a caller may pass untokenized text).
pub fn python_split(s: &str) -> impl Iterator<Item = &str> {
    s.split(|c: char| c.is_whitespace() || ('\u{1c}'..='\u{1f}').contains(&c))
        .filter(|w| !w.is_empty())
}

/// Each item's candidate and references as word ids. Interning is sequential (one shared
/// vocabulary; ids only need to be consistent, not ordered), the counting that follows is
/// per item and runs in parallel.
pub fn intern_items(items: &[crate::TokenizedItem]) -> Vec<(Vec<u32>, Vec<Vec<u32>>)> {
    let mut vocab = Vocabulary::default();
    items
        .iter()
        .map(|it| {
            (
                vocab.sentence(&it.candidate),
                it.references.iter().map(|r| vocab.sentence(r)).collect(),
            )
        })
        .collect()
}

/// Up to four word ids; unused slots are `u32::MAX`.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub struct Ngram([u32; 4]);

impl Ngram {
    pub fn len(&self) -> usize {
        self.0.iter().take_while(|&&w| w != u32::MAX).count()
    }
}

/// The n-gram counts of one sentence (`precook`), in first-occurrence order.
pub struct NgramCounts {
    /// Number of whitespace-separated words.
    pub len: usize,
    order: Vec<(Ngram, usize)>,
}

impl NgramCounts {
    /// Counts the n-grams (n = 1..=`n`) of a sentence given as word ids.
    pub fn from_ids(words: &[u32], n: usize) -> Self {
        let mut index: FxHashMap<Ngram, usize> = FxHashMap::default();
        index.reserve(words.len() * n);
        let mut order: Vec<(Ngram, usize)> = Vec::with_capacity(words.len() * n);
        for k in 1..=n {
            if words.len() < k {
                break;
            }
            for i in 0..=words.len() - k {
                let mut g = [u32::MAX; 4];
                g[..k].copy_from_slice(&words[i..i + k]);
                let g = Ngram(g);
                match index.get(&g) {
                    Some(&at) => order[at].1 += 1,
                    None => {
                        index.insert(g, order.len());
                        order.push((g, 1));
                    }
                }
            }
        }
        NgramCounts {
            len: words.len(),
            order,
        }
    }

    pub fn iter(&self) -> impl Iterator<Item = (&Ngram, usize)> {
        self.order.iter().map(|(g, c)| (g, *c))
    }
}

/// Candidate and reference n-gram counts of every item, counted in parallel.
pub fn count_items(
    items: &[crate::TokenizedItem],
    n: usize,
) -> Vec<(NgramCounts, Vec<NgramCounts>)> {
    intern_items(items)
        .par_iter()
        .map(|(c, rs)| {
            (
                NgramCounts::from_ids(c, n),
                rs.iter().map(|r| NgramCounts::from_ids(r, n)).collect(),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn splits_like_python() {
        // Python: "a\x1cb\u3000c  d\x85e".split() == ['a', 'b', 'c', 'd', 'e']
        let words: Vec<&str> = super::python_split(" a\u{1c}b\u{3000}c  d\u{85}e ").collect();
        assert_eq!(words, ["a", "b", "c", "d", "e"]);
        assert_eq!(super::python_split("").count(), 0);
    }
}
