//! `aigen tokenizer train`: a byte-level BPE trained on an instruction corpus.

use crate::Outcome;
use aigen_metrics::protocol::{clean_line_breaks, load_sentences};
use aigen_model::tokenize::TextTokenizer;
use anyhow::bail;
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum TokenizerCommand {
    /// Train a byte-level BPE (with `<|endoftext|>`) on the instructions of annotation files
    /// (or JSON lists / plain text, one sentence a line) and write a `tokenizer.json`.
    Train(TrainArgs),
}

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Corpus files: R2R/REVERIE annotation files, JSON lists of strings, or text lines.
    #[arg(required = true)]
    pub input: Vec<PathBuf>,
    #[arg(long, default_value_t = 2000)]
    pub vocab_size: usize,
    #[arg(long, default_value_t = 2)]
    pub min_frequency: u64,
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(c: TokenizerCommand) -> anyhow::Result<Outcome> {
    let TokenizerCommand::Train(a) = c;
    let mut corpus = Vec::new();
    for f in &a.input {
        corpus.extend(
            load_sentences(f)?
                .iter()
                .map(|s| clean_line_breaks(s).trim().to_owned()),
        );
    }
    if corpus.is_empty() {
        bail!("no sentences in the corpus files");
    }
    let n = corpus.len();
    let t = TextTokenizer::train_bpe(corpus.into_iter(), a.vocab_size, a.min_frequency)?;
    t.save(&a.out)?;
    eprintln!(
        "trained a {}-entry BPE on {n} sentences; wrote {}",
        t.vocab_size(),
        a.out.display()
    );
    Ok(Outcome::Ok)
}
