//! Text tokenizers, pure Rust (no tensors): GPT-2's byte-level BPE from `vocab.json` +
//! `merges.txt`, any HF `tokenizer.json` (BERT WordPiece for the DUET export, a trained domain
//! BPE), and training a byte-level BPE on an instruction corpus. Built on the HF `tokenizers`
//! crate, so ids match Python's fast tokenizers exactly.

use crate::error::{ModelError, Result};
use std::path::{Path, PathBuf};
use tokenizers::decoders::byte_level::ByteLevel as ByteLevelDecoder;
use tokenizers::models::bpe::{BpeTrainer, BPE};
use tokenizers::models::TrainerWrapper;
use tokenizers::pre_tokenizers::byte_level::ByteLevel;
use tokenizers::{AddedToken, Tokenizer};

/// GPT-2's end-of-text token, its BOS and EOS.
pub const GPT2_END_OF_TEXT: &str = "<|endoftext|>";

/// A tokenizer plus where it came from (for error messages).
pub struct TextTokenizer {
    inner: Tokenizer,
    source: PathBuf,
}

/// A BPE merge's second part keeps what follows `continuing_subword_prefix`, so it must be at
/// least that long: the tokenizers library slices it without checking and panics otherwise.
fn check_merges(path: &Path, model: &serde_json::Map<String, serde_json::Value>) -> Result<()> {
    let Some(prefix) = model
        .get("continuing_subword_prefix")
        .and_then(|p| p.as_str())
    else {
        return Ok(());
    };
    let Some(merges) = model.get("merges").and_then(|m| m.as_array()) else {
        return Ok(());
    };
    for (i, merge) in merges.iter().enumerate() {
        let second = match merge {
            serde_json::Value::String(s) => s.split_once(' ').map(|(_, b)| b.to_owned()),
            serde_json::Value::Array(parts) => {
                parts.get(1).and_then(|b| b.as_str()).map(str::to_owned)
            }
            _ => None,
        };
        if let Some(b) = second {
            if b.len() < prefix.len() || !b.is_char_boundary(prefix.len()) {
                return Err(tok_err(
                    path,
                    format!(
                        "model.merges[{i}]: `{b}` is shorter than model.continuing_subword_prefix \
                         `{prefix}` (or cuts a character of it)"
                    ),
                ));
            }
        }
    }
    Ok(())
}

impl TextTokenizer {
    /// GPT-2 byte-level BPE from `vocab.json` (encoder.json upstream) and `merges.txt`
    /// (vocab.bpe upstream), with `<|endoftext|>` as a special token.
    pub fn gpt2_from_files(vocab: &Path, merges: &Path) -> Result<Self> {
        let (v, m) = (path_str(vocab)?, path_str(merges)?);
        let bpe = BPE::from_file(v, m)
            .build()
            .map_err(|e| tok_err(vocab, e))?;
        let mut inner = Tokenizer::new(bpe);
        inner.with_pre_tokenizer(Some(ByteLevel::default().add_prefix_space(false)));
        inner.with_decoder(Some(ByteLevelDecoder::default()));
        inner.add_special_tokens(&[AddedToken::from(GPT2_END_OF_TEXT, true)]);
        let t = TextTokenizer {
            inner,
            source: vocab.to_path_buf(),
        };
        if t.token_id(GPT2_END_OF_TEXT).is_none() {
            return Err(tok_err(
                vocab,
                format!("vocabulary has no `{GPT2_END_OF_TEXT}`"),
            ));
        }
        Ok(t)
    }

    /// A HF `tokenizer.json` (e.g. MiniLM's bert-base-uncased WordPiece). Its padding and
    /// truncation settings are dropped: one text gives its full ids, and length limits are the
    /// caller's explicit decision, never a silent cut.
    pub fn from_json(path: &Path) -> Result<Self> {
        // The tokenizers crate reports a wrong file as a serde message about its internal enums
        // ("data did not match any variant of untagged enum ModelWrapper"): check the shape
        // first and say what is wrong in the file's terms.
        let text = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
        let value: serde_json::Value = serde_json::from_slice(&text).map_err(|e| {
            tok_err(
                path,
                format!("not JSON (line {}, column {}): {e}", e.line(), e.column()),
            )
        })?;
        let model = value.get("model").and_then(|m| m.as_object());
        let Some(model) = model else {
            return Err(tok_err(
                path,
                "not a Hugging Face tokenizer.json: no `model` object",
            ));
        };
        if !model.contains_key("vocab") {
            return Err(tok_err(
                path,
                "not a Hugging Face tokenizer.json: `model` has no `vocab`",
            ));
        }
        check_merges(path, model)?;
        // The tokenizers library panics on some malformed files (fuzzing found one kind, checked
        // above); any other is an error naming the file too, not a crash.
        let parsed =
            std::panic::catch_unwind(|| Tokenizer::from_bytes(&text)).map_err(|panic| {
                let why = panic
                    .downcast_ref::<String>()
                    .map(String::as_str)
                    .or_else(|| panic.downcast_ref::<&str>().copied())
                    .unwrap_or("a panic");
                tok_err(
                    path,
                    format!(
                        "the tokenizers library failed on it ({why}): not a usable tokenizer.json"
                    ),
                )
            })?;
        let mut inner = parsed.map_err(|e| {
            tok_err(
                path,
                format!("a tokenizer.json that the tokenizers library cannot read: {e}"),
            )
        })?;
        inner.with_padding(None);
        inner.with_truncation(None).map_err(|e| tok_err(path, e))?;
        Ok(TextTokenizer {
            inner,
            source: path.to_path_buf(),
        })
    }

    /// Trains a byte-level BPE of `vocab_size` entries (`<|endoftext|>` included, id 0) on
    /// `lines`, keeping merges seen at least `min_frequency` times.
    pub fn train_bpe<I, S>(lines: I, vocab_size: usize, min_frequency: u64) -> Result<Self>
    where
        I: Iterator<Item = S> + Send,
        S: AsRef<str> + Send,
    {
        let source = PathBuf::from("<trained BPE>");
        let alphabet = ByteLevel::alphabet().into_iter().collect();
        if vocab_size <= 257 {
            return Err(tok_err(
                &source,
                format!("vocab_size {vocab_size} must exceed the 256-byte alphabet + 1"),
            ));
        }
        let mut trainer: TrainerWrapper = BpeTrainer::builder()
            .vocab_size(vocab_size)
            .min_frequency(min_frequency)
            .show_progress(false)
            .special_tokens(vec![AddedToken::from(GPT2_END_OF_TEXT, true)])
            .initial_alphabet(alphabet)
            .build()
            .into();
        let mut inner = Tokenizer::new(BPE::default());
        inner.with_pre_tokenizer(Some(ByteLevel::default().add_prefix_space(false)));
        inner.with_decoder(Some(ByteLevelDecoder::default()));
        inner
            .train(&mut trainer, lines)
            .map_err(|e| tok_err(&source, e))?;
        Ok(TextTokenizer { inner, source })
    }

    /// Ids of `text` without special tokens.
    pub fn encode(&self, text: &str) -> Result<Vec<i64>> {
        self.encode_impl(text, false)
    }

    /// Ids with the tokenizer's own specials (BERT: `[CLS] … [SEP]`, DUET's `instr_encoding`).
    pub fn encode_with_specials(&self, text: &str) -> Result<Vec<i64>> {
        self.encode_impl(text, true)
    }

    fn encode_impl(&self, text: &str, specials: bool) -> Result<Vec<i64>> {
        let enc = self
            .inner
            .encode(text, specials)
            .map_err(|e| tok_err(&self.source, e))?;
        Ok(enc.get_ids().iter().map(|&i| i as i64).collect())
    }

    /// Text of `ids`, special tokens skipped.
    pub fn decode(&self, ids: &[i64]) -> Result<String> {
        let ids: Vec<u32> = ids
            .iter()
            .map(|&i| {
                u32::try_from(i)
                    .map_err(|_| tok_err(&self.source, format!("negative token id {i}")))
            })
            .collect::<Result<_>>()?;
        self.inner
            .decode(&ids, true)
            .map_err(|e| tok_err(&self.source, e))
    }

    /// Object names as prompt tokens: `" sofa, table, lamp"` (leading space so each name is a
    /// word-initial BPE token, comma-separated so multi-word names stay apart).
    pub fn object_tokens(&self, names: &[&str]) -> Result<Vec<i64>> {
        if names.is_empty() {
            return Ok(Vec::new());
        }
        self.encode(&format!(" {}", names.join(", ")))
    }

    /// The token between two names of [`Self::object_tokens`] (the `,`), which a copy head of
    /// whole names splits the prompt's object tokens on; refused unless it is one token.
    pub fn name_separator(&self) -> Result<i64> {
        match self.encode(",")?.as_slice() {
            [id] => Ok(*id),
            other => Err(tok_err(
                &self.source,
                format!(
                    "\",\" is {} tokens, not one: names cannot be told apart",
                    other.len()
                ),
            )),
        }
    }

    /// Entries including added (special) tokens.
    pub fn vocab_size(&self) -> usize {
        self.inner.get_vocab_size(true)
    }

    pub fn token_id(&self, token: &str) -> Option<i64> {
        self.inner.token_to_id(token).map(i64::from)
    }

    /// Errors unless every id this tokenizer can produce is below `model_vocab` (the model's
    /// embedding rows), naming the model field.
    pub fn check_fits(&self, model_vocab: i64, field: &str) -> Result<()> {
        let n = self.vocab_size() as i64;
        if n > model_vocab {
            return Err(ModelError::config(
                field,
                format!(
                    "{}: tokenizer has {n} tokens, the model's vocabulary only {model_vocab}",
                    self.source.display()
                ),
            ));
        }
        Ok(())
    }

    /// Writes `tokenizer.json` (HF format; Python `tokenizers.Tokenizer.from_file` reads it).
    pub fn save(&self, path: &Path) -> Result<()> {
        self.inner.save(path, true).map_err(|e| tok_err(path, e))
    }

    /// This WordPiece tokenizer reduced to the tokens `keep`, its special tokens and every
    /// one-character ASCII piece (with and without the continuation prefix, so any ASCII word
    /// still splits into pieces instead of becoming the unknown token); also, per new id, the
    /// old id it came from. Greedy longest-match WordPiece on a subset of the vocabulary splits
    /// a word the same way whenever all of its pieces were kept, so texts made of kept tokens
    /// get the same ids, renumbered: a smaller embedding table for a model that never reads the
    /// rest (`aigen critic shrink`).
    pub fn pruned(&self, keep: &[i64]) -> Result<(TextTokenizer, Vec<i64>)> {
        let text = self
            .inner
            .to_string(false)
            .map_err(|e| tok_err(&self.source, e))?;
        let mut value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| tok_err(&self.source, e))?;
        let model = &value["model"];
        if model["type"] != "WordPiece" {
            return Err(tok_err(
                &self.source,
                format!(
                    "pruning keeps WordPiece vocabularies only (this model is {})",
                    model["type"]
                ),
            ));
        }
        let prefix = model["continuing_subword_prefix"]
            .as_str()
            .unwrap_or("##")
            .to_owned();
        let vocab = model["vocab"].as_object().cloned().unwrap_or_default();
        let mut kept: std::collections::BTreeSet<i64> = keep.iter().copied().collect();
        for added in value["added_tokens"].as_array().into_iter().flatten() {
            kept.extend(added["id"].as_i64());
        }
        if let Some(unk) = model["unk_token"].as_str().and_then(|u| self.token_id(u)) {
            kept.insert(unk);
        }
        // The post-processor's specials too, so renumbering them below cannot miss.
        let processor = value
            .get("post_processor")
            .and_then(|p| p.get("special_tokens"));
        for special in processor
            .and_then(|s| s.as_object())
            .into_iter()
            .flat_map(|m| m.values())
        {
            kept.extend(
                special["ids"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(|i| i.as_i64()),
            );
        }
        for (token, id) in &vocab {
            let bare = token.strip_prefix(prefix.as_str()).unwrap_or(token);
            let mut chars = bare.chars();
            if let (Some(c), None) = (chars.next(), chars.next()) {
                if c.is_ascii() {
                    kept.extend(id.as_i64());
                }
            }
        }
        let n = self.vocab_size() as i64;
        if let Some(bad) = kept.iter().find(|&&i| i < 0 || i >= n) {
            return Err(tok_err(
                &self.source,
                format!("token id {bad} to keep is outside the vocabulary of {n}"),
            ));
        }
        let old_ids: Vec<i64> = kept.into_iter().collect();
        let new_id = |old: i64| old_ids.binary_search(&old).ok().map(|i| i as i64);
        let renumber = |v: &mut serde_json::Value| {
            let old = v.as_i64().expect("ids are integers");
            *v = new_id(old).expect("specials are kept").into();
        };
        let mut pruned = serde_json::Map::new();
        for (token, id) in vocab {
            if let Some(new) = id.as_i64().and_then(new_id) {
                pruned.insert(token, new.into());
            }
        }
        value["model"]["vocab"] = pruned.into();
        let added_tokens = value.get_mut("added_tokens").and_then(|a| a.as_array_mut());
        for added in added_tokens.into_iter().flatten() {
            renumber(&mut added["id"]);
        }
        let specials = value
            .get_mut("post_processor")
            .and_then(|p| p.get_mut("special_tokens"))
            .and_then(|s| s.as_object_mut());
        for special in specials.into_iter().flat_map(|m| m.values_mut()) {
            for id in special["ids"].as_array_mut().into_iter().flatten() {
                renumber(id);
            }
        }
        let inner = Tokenizer::from_bytes(value.to_string().as_bytes())
            .map_err(|e| tok_err(&self.source, format!("pruned tokenizer: {e}")))?;
        let source = PathBuf::from(format!("{} (pruned)", self.source.display()));
        Ok((TextTokenizer { inner, source }, old_ids))
    }

    /// Whether both tokenize alike: the same vocabulary, merges, normalisation and specials
    /// (their serialised forms are equal).
    pub fn same_as(&self, other: &TextTokenizer) -> bool {
        match (self.inner.to_string(false), other.inner.to_string(false)) {
            (Ok(a), Ok(b)) => a == b,
            _ => false,
        }
    }
}

fn path_str(p: &Path) -> Result<&str> {
    p.to_str().ok_or_else(|| tok_err(p, "path is not UTF-8"))
}

fn tok_err(path: &Path, e: impl std::fmt::Display) -> ModelError {
    ModelError::Tokenizer {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small WordPiece tokenizer with one piece of another script (`ж`).
    fn wordpiece(dir: &Path) -> TextTokenizer {
        let words = [
            "walk", "to", "the", "kitchen", "kit", "##chen", "table", "ж", "##ing",
        ];
        let path = dir.join("tokenizer.json");
        std::fs::write(&path, aigen_testutil::wordpiece_json(&words).to_string()).unwrap();
        TextTokenizer::from_json(&path).unwrap()
    }

    /// Pruning keeps what was asked, the specials and the one-letter pieces: texts of kept
    /// tokens get the same ids renumbered, other words split into letters, and a BPE is
    /// refused.
    #[test]
    fn pruned_wordpiece_renumbers_kept_tokens_and_spells_the_rest() {
        let d = tempfile::tempdir().unwrap();
        let full = wordpiece(d.path());
        let keep: Vec<i64> = ["walk", "to", "the", "kitchen", "##ing"]
            .iter()
            .map(|t| full.token_id(t).unwrap())
            .collect();
        let (small, old_ids) = full.pruned(&keep).unwrap();
        // 5 specials, 5 kept, 2 x 39 characters; "kit", "##chen", "table" and "ж" are gone.
        assert_eq!(small.vocab_size(), 5 + 5 + 78);
        assert_eq!(old_ids.len(), small.vocab_size());
        for gone in ["kit", "##chen", "table", "ж"] {
            assert_eq!(small.token_id(gone), None, "{gone}");
        }
        let back =
            |ids: Vec<i64>| -> Vec<i64> { ids.iter().map(|&i| old_ids[i as usize]).collect() };
        for text in ["walk to the kitchen", "Walking to the KITCHEN"] {
            assert_eq!(
                back(small.encode(text).unwrap()),
                full.encode(text).unwrap(),
                "{text}"
            );
            assert_eq!(
                back(small.encode_with_specials(text).unwrap()),
                full.encode_with_specials(text).unwrap()
            );
        }
        assert_eq!(small.token_id("[SEP]"), Some(3));
        // A word whose piece is gone is spelled; it does not become [UNK].
        let spelled = small.decode(&small.encode("the table").unwrap()).unwrap();
        assert_eq!(spelled, "the table");
        assert_eq!(small.encode("table").unwrap().len(), 5);
        let e = full.pruned(&[99]).err().unwrap().to_string();
        assert!(e.contains("token id 99"), "{e}");
        let bpe = TextTokenizer::train_bpe(["a b"].into_iter(), 300, 1).unwrap();
        let e = bpe.pruned(&[]).err().unwrap().to_string();
        assert!(e.contains("WordPiece"), "{e}");
    }

    #[test]
    fn wrong_files_say_what_is_wrong() {
        let d = tempfile::tempdir().unwrap();
        for (text, says) in [
            ("\u{0}garbage", "not JSON (line 1"),
            ("[1, 2]", "no `model` object"),
            ("{\"model\": {\"type\": \"BPE\"}}", "`model` has no `vocab`"),
            ("{\"model\": {\"vocab\": 3}}", "cannot read"),
        ] {
            let p = d.path().join("tokenizer.json");
            std::fs::write(&p, text).unwrap();
            let e = TextTokenizer::from_json(&p).err().unwrap().to_string();
            assert!(
                e.contains("tokenizer.json") && e.contains(says),
                "{text}: {e}"
            );
        }
    }

    #[test]
    fn trained_bpe_round_trips_and_saves() {
        let corpus = [
            "walk past the sofa and turn left",
            "turn left at the kitchen and stop",
            "walk up the stairs and turn right",
        ];
        let t = TextTokenizer::train_bpe(corpus.iter().cycle().take(60), 300, 2).unwrap();
        assert_eq!(t.token_id(GPT2_END_OF_TEXT), Some(0));
        let ids = t.encode("turn left and walk").unwrap();
        assert!(
            ids.len() < "turn left and walk".len(),
            "no merges learned: {ids:?}"
        );
        assert_eq!(t.decode(&ids).unwrap(), "turn left and walk");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("tokenizer.json");
        t.save(&p).unwrap();
        let back = TextTokenizer::from_json(&p).unwrap();
        assert_eq!(back.encode("turn left and walk").unwrap(), ids);
        assert!(t
            .check_fits(10, "gpt2.vocab_size")
            .unwrap_err()
            .to_string()
            .contains("gpt2.vocab_size"));
    }
}
