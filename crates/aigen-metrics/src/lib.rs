//! aigen-metrics: caption metrics that give coco-caption's numbers (pycocoevalcap 1.2) natively,
//! diversity metrics, and the evaluation protocol around them. No tensors.
//!
//! Every metric takes [`TokenizedItem`]s (one candidate and its references, already tokenized as
//! the toolkit does) and returns a [`MetricScore`]: the corpus score plus one score per item.

pub mod auc;
pub mod bleu;
pub mod cider_d;
pub mod diversity;
pub mod error;
pub mod evaluate;
mod fxhash;
pub mod grounding;
pub mod meteor;
pub mod nav;
mod ngrams;
pub mod numpy;
pub mod protocol;
pub mod rouge_l;
pub mod spice;
pub mod text;
pub mod tokenize;

pub use error::{MetricsError, Result};

/// One scored item: a candidate and its references, as space-joined tokens.
#[derive(Clone, Debug, PartialEq)]
pub struct TokenizedItem {
    pub candidate: String,
    pub references: Vec<String>,
}

impl TokenizedItem {
    pub fn new(candidate: impl Into<String>, references: Vec<impl Into<String>>) -> Self {
        TokenizedItem {
            candidate: candidate.into(),
            references: references.into_iter().map(Into::into).collect(),
        }
    }
}

/// A metric's corpus score and its per-item scores (in item order).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MetricScore {
    pub corpus: f64,
    pub per_item: Vec<f64>,
}
