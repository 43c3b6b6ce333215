//! `aigen export`: generated instructions into the files VLN agents train on.

use crate::Outcome;
use aigen_data::export::{
    annotations, duet_enc_json, duet_enc_jsonl, load_generated_jsonl, InstructionEncoder, Style,
};
use aigen_data::json::write_atomic;
use anyhow::{bail, Context};
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Format {
    /// R2R-style annotation JSON (`path_id`, `instructions`, ...).
    R2r,
    /// REVERIE-style annotation JSON (`id = <path_id>_<objId>`, `objId`, ...).
    Reverie,
    /// DUET fine-tuning `*_enc.json`: annotation items plus `instr_encodings`.
    DuetEncJson,
    /// DUET pre-training / augmentation `*_enc.jsonl` (HM3D-AutoVLN's schema).
    DuetEncJsonl,
    /// `aigen eval`'s prediction list `[{"id": ..., "instruction": ...}]` (what pycocoevalcap-style
    /// scorers read; one record per line so diffs stay readable).
    Predictions,
}

/// `--style`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum StyleArg {
    R2r,
    Reverie,
}

#[derive(clap::Args)]
pub struct Args {
    /// `aigen generate` output (JSON lines).
    #[arg(long)]
    pub input: PathBuf,
    #[arg(long, value_enum)]
    pub format: Format,
    /// Item style inside `duet-enc-json` (REVERIE adds `id`/`objId`).
    #[arg(long, value_enum, default_value_t = StyleArg::Reverie)]
    pub style: StyleArg,
    /// BERT `tokenizer.json` (bert-base-uncased vocabulary) for the DUET formats.
    #[arg(long)]
    pub tokenizer: Option<PathBuf>,
    /// First `path_id` given to the generated trajectories (keeps clear of real R2R ids).
    #[arg(long, default_value_t = 1_000_000)]
    pub path_id_offset: u64,
    #[arg(long)]
    pub out: PathBuf,
}

/// Hugging Face's WordPiece from `tokenizer.json`, with `[CLS] ... [SEP]` and with the file's
/// truncation and padding switched off (sentence-transformers ships 128-token truncation and
/// padding, which would silently cut long instructions).
pub struct BertEncoder(tokenizers::Tokenizer);

impl BertEncoder {
    pub fn from_file(path: &Path) -> anyhow::Result<BertEncoder> {
        let mut t = tokenizers::Tokenizer::from_file(path)
            .map_err(|e| anyhow::anyhow!("{}: cannot load tokenizer: {e}", path.display()))?;
        t.with_truncation(None)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        t.with_padding(None);
        for special in ["[CLS]", "[SEP]"] {
            if t.token_to_id(special).is_none() {
                bail!(
                    "{}: not a BERT tokenizer (no `{special}` token)",
                    path.display()
                );
            }
        }
        Ok(BertEncoder(t))
    }
}

impl InstructionEncoder for BertEncoder {
    fn encode(&self, text: &str) -> Result<Vec<u32>, String> {
        self.0
            .encode(text, true)
            .map(|e| e.get_ids().to_vec())
            .map_err(|e| e.to_string())
    }
}

/// `[{"id", "instruction"}]`, one record per line, in input order.
fn predictions(items: &[aigen_data::export::GeneratedInstruction]) -> anyhow::Result<String> {
    let mut out = String::from("[\n");
    for (i, item) in items.iter().enumerate() {
        let rec = serde_json::json!({"id": item.id, "instruction": item.instruction});
        out.push_str(&serde_json::to_string(&rec)?);
        out.push_str(if i + 1 < items.len() { ",\n" } else { "\n" });
    }
    out.push_str("]\n");
    Ok(out)
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let items = load_generated_jsonl(&args.input)?;
    let style = match args.style {
        StyleArg::R2r => Style::R2r,
        StyleArg::Reverie => Style::Reverie,
    };
    let encoder = || -> anyhow::Result<BertEncoder> {
        let path = args
            .tokenizer
            .as_ref()
            .context("the DUET formats need --tokenizer <bert tokenizer.json>")?;
        BertEncoder::from_file(path)
    };
    let text = match args.format {
        Format::R2r => {
            serde_json::to_string_pretty(&annotations(&items, Style::R2r, args.path_id_offset)?)?
        }
        Format::Reverie => serde_json::to_string_pretty(&annotations(
            &items,
            Style::Reverie,
            args.path_id_offset,
        )?)?,
        Format::DuetEncJson => serde_json::to_string(&duet_enc_json(
            &items,
            style,
            args.path_id_offset,
            &encoder()?,
        )?)?,
        Format::DuetEncJsonl => duet_enc_jsonl(&items, args.path_id_offset, &encoder()?)?,
        Format::Predictions => predictions(&items)?,
    };
    write_atomic(&args.out, text.as_bytes())?;
    eprintln!(
        "wrote {} instructions to {}",
        items.len(),
        args.out.display()
    );
    Ok(Outcome::Ok)
}
