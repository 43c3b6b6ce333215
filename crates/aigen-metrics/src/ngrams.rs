//! N-gram counting shared by BLEU and CIDEr-D, keeping the toolkit's insertion order
//! (n = 1 first, then by position) because CIDEr-D's float sums follow it.

use std::collections::HashMap;

/// Interns words so n-grams are small fixed-size keys.
#[derive(Default)]
pub struct Vocabulary {
    ids: HashMap<String, u32>,
}

impl Vocabulary {
    pub fn id(&mut self, word: &str) -> u32 {
        if let Some(&i) = self.ids.get(word) {
            return i;
        }
        let i = self.ids.len() as u32;
        self.ids.insert(word.to_string(), i);
        i
    }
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
    /// Splits on whitespace like Python's `str.split()`.
    pub fn new(vocab: &mut Vocabulary, sentence: &str, n: usize) -> Self {
        let words: Vec<u32> = sentence.split_whitespace().map(|w| vocab.id(w)).collect();
        let mut index: HashMap<Ngram, usize> = HashMap::new();
        let mut order: Vec<(Ngram, usize)> = Vec::new();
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
