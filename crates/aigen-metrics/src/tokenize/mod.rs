//! Tokenization as the coco-caption toolkit does it before scoring.

mod classes;
pub mod ptb;

pub use ptb::{tokenize_call, PUNCTUATION_FILTER};
