//! The trajectory–instruction critic (`aigen critic train`) as a model directory: the
//! discriminator (`aigen_discriminator.json`, `model.safetensors`), its tokenizer, and the
//! `train_config.toml` it was trained with (its `[prefix]` says how prompts are built,
//! `[critic]` how long an instruction may be), marked by `aigen_critic.json`. It reads
//! instructions as coco-caption tokens, so any text can be scored, whatever wrote it.

use crate::conditioning::{Conditioning, PrefixOptions, Setting, TrajectoryRef};
use crate::error::{InferError, Result};
use crate::model::{read_prefix_options, TRAIN_CONFIG};
use aigen_data::objects::display_name;
use aigen_model::batch::{PrefixBatch, TextBatch, TrajectoryInput};
use aigen_model::discriminator::{Discriminator, Instruction};
use aigen_model::model_dir;
use aigen_model::tokenize::TextTokenizer;
use std::path::Path;
use tch::{Device, Tensor};

/// A trajectory's critic prompt and cue sets, built with `conditioning`'s options (the caller
/// sets the critic's): the goal channel holds the target's name where the prompt puts it
/// first (known-goal prompts of a trajectory whose target the objects name).
pub fn prompt_and_cues(
    conditioning: &mut Conditioning,
    tokenizer: &TextTokenizer,
    t: &TrajectoryRef,
) -> Result<CriticPrompt> {
    let (input, _, cues) = prompt_names_and_cues(conditioning, tokenizer, t)?;
    Ok((input, cues))
}

/// [`prompt_and_cues`] with the prompt's object names (prompt order), for a trainer that
/// rewrites them.
pub fn prompt_names_and_cues(
    conditioning: &mut Conditioning,
    tokenizer: &TextTokenizer,
    t: &TrajectoryRef,
) -> Result<(TrajectoryInput, Vec<String>, CueSets)> {
    let (input, names) = conditioning.input_and_names(t, tokenizer)?;
    let target = t.obj_name.clone().or_else(|| {
        let objects = conditioning.objects.as_ref()?;
        let goal = t.path.last()?;
        let objid = t.objid.as_deref()?;
        objects.object_name(t.scan, goal, objid).map(display_name)
    });
    let goal_first = conditioning.options.setting == Setting::KnownGoal
        && target.is_some_and(|n| names.first().is_some_and(|f| f.eq_ignore_ascii_case(&n)));
    let cues = cue_tokens(tokenizer, &names, goal_first)?;
    Ok((input, names, cues))
}

/// A prompt's match-cue token sets: (tokens of its object names, tokens of its goal's name).
pub type CueSets = (Vec<i64>, Vec<i64>);
/// A trajectory as the critic reads it: its prompt and cue sets.
pub type CriticPrompt = (TrajectoryInput, CueSets);

/// The file that marks a critic directory.
pub const CRITIC_MARKER: &str = "aigen_critic.json";
/// `[critic] max_instruction_tokens` when the configuration does not say.
pub const DEFAULT_MAX_TOKENS: usize = 128;

/// Tokens that name no object however often object names hold them (`chest of drawers`):
/// no match cue.
const UNCUED: &[&str] = &[
    "a", "an", "the", "of", "on", "in", "at", "to", "by", "for", "with", "and", "or", "s",
];

/// The match-cue sets of a prompt's object names: every token of every name (function words
/// apart), and, where the prompt's first name is the goal's (known-goal prompts), that name's
/// tokens.
pub fn cue_tokens(
    tokenizer: &TextTokenizer,
    names: &[String],
    goal_first: bool,
) -> Result<CueSets> {
    let cued = |ids: Vec<i64>| -> Result<Vec<i64>> {
        let mut out = Vec::new();
        for id in ids {
            let piece = tokenizer.decode(&[id])?;
            if !UNCUED.contains(&piece.trim().to_lowercase().as_str()) && !out.contains(&id) {
                out.push(id);
            }
        }
        Ok(out)
    };
    let mut path = Vec::new();
    for n in names {
        for id in cued(tokenizer.object_tokens(&[n.as_str()])?)? {
            if !path.contains(&id) {
                path.push(id);
            }
        }
    }
    let goal = match names.first() {
        Some(n) if goal_first => cued(tokenizer.object_tokens(&[n.as_str()])?)?,
        _ => Vec::new(),
    };
    Ok((path, goal))
}

/// One row to judge: a prompt, its cue sets and an instruction (coco tokens).
pub struct Row<'a> {
    pub input: &'a TrajectoryInput,
    pub cues: &'a CueSets,
    pub text: &'a str,
}

pub struct Critic {
    pub discriminator: Discriminator,
    pub tokenizer: TextTokenizer,
    /// How its prompts are built (the `[prefix]` it was trained with).
    pub prefix: PrefixOptions,
    /// Longest instruction read (tokens, EOS included); longer ones are cut and counted.
    pub max_tokens: usize,
    pub device: Device,
}

impl Critic {
    /// The width of the image features the critic reads, if it reads any: the feature store
    /// its prompts are built from must have exactly this width.
    pub fn visual_width(&self) -> Option<usize> {
        self.prefix
            .use_visual
            .then_some(self.discriminator.config.prefix.visual_width as usize)
    }

    /// The critic's prompts and cue sets of `items` (built with its own prompt settings, which
    /// `conditioning` has again afterwards).
    pub fn rows_for(
        &self,
        conditioning: &mut Conditioning,
        items: &[TrajectoryRef],
    ) -> Result<Vec<CriticPrompt>> {
        let theirs = std::mem::replace(&mut conditioning.options, self.prefix.clone());
        let rows = items
            .iter()
            .map(|t| prompt_and_cues(conditioning, &self.tokenizer, t))
            .collect();
        conditioning.options = theirs;
        rows
    }

    /// Scores instructions written in any tokenizer's text against `rows` (one per text).
    pub fn score_texts(&self, rows: &[&CriticPrompt], texts: &[String]) -> Result<Vec<f64>> {
        let tokens = aigen_metrics::tokenize::tokenize_call(texts);
        let rows: Vec<Row> = rows
            .iter()
            .zip(&tokens)
            .map(|(r, t)| Row {
                input: &r.0,
                cues: &r.1,
                text: t,
            })
            .collect();
        Ok(self.score(&rows, rows.len())?.0)
    }

    /// Loads a directory written by [`Critic::save`].
    pub fn load(dir: &Path, device: Device) -> Result<Critic> {
        if !dir.join(CRITIC_MARKER).exists() {
            let what = if dir.join(model_dir::GENERATOR_CONFIG).exists() {
                "a speaker directory"
            } else {
                "not a critic directory"
            };
            return Err(InferError::ModelDir {
                path: dir.to_owned(),
                message: format!(
                    "{what} (no {CRITIC_MARKER}); a critic directory is written by `aigen critic train` (its best/)"
                ),
            });
        }
        let config_path = dir.join(TRAIN_CONFIG);
        let prefix = read_prefix_options(&config_path)?;
        let max_tokens = read_max_tokens(&config_path)?;
        let discriminator = model_dir::load_discriminator(dir, device)?;
        let tokenizer = TextTokenizer::from_json(&dir.join(model_dir::TOKENIZER))?;
        if tokenizer.vocab_size() as i64 != discriminator.config.bert.vocab_size {
            return Err(InferError::ModelDir {
                path: dir.to_owned(),
                message: format!(
                    "{} has {} tokens, the critic's encoder {}",
                    model_dir::TOKENIZER,
                    tokenizer.vocab_size(),
                    discriminator.config.bert.vocab_size
                ),
            });
        }
        Ok(Critic {
            discriminator,
            tokenizer,
            prefix,
            max_tokens,
            device,
        })
    }

    /// Writes the directory's files into `dir` (which the caller stages and publishes).
    pub fn save(&self, dir: &Path, config_toml: &str, summary: &serde_json::Value) -> Result<()> {
        self.save_as(dir, config_toml, summary, tch::Kind::Float)
    }

    /// [`Critic::save`] with the weights stored as `kind` (`Half` for a shipped critic).
    pub fn save_as(
        &self,
        dir: &Path,
        config_toml: &str,
        summary: &serde_json::Value,
        kind: tch::Kind,
    ) -> Result<()> {
        model_dir::save_discriminator_as(&self.discriminator, dir, kind)?;
        self.tokenizer.save(&dir.join(model_dir::TOKENIZER))?;
        aigen_data::json::write_atomic(&dir.join(TRAIN_CONFIG), config_toml.as_bytes())?;
        let marker = serde_json::to_string_pretty(summary).expect("summary serialises");
        aigen_data::json::write_atomic(&dir.join(CRITIC_MARKER), marker.as_bytes())?;
        Ok(())
    }

    /// This critic reading only the word pieces of `texts` (coco tokens, as it reads them) and
    /// of `object_names` (as prompts spell them), plus its tokenizer's specials and one-letter
    /// pieces ([`TextTokenizer::pruned`]): the same weights with a smaller word-embedding
    /// table. Any text made of kept pieces scores exactly as before; a word with a piece that
    /// was dropped is spelled in smaller pieces instead. WordPiece tokenizers only.
    pub fn shrunk(&self, texts: &[String], object_names: &[String]) -> Result<Critic> {
        let mut keep = Vec::new();
        for t in texts {
            keep.extend(self.tokenizer.encode(t)?);
        }
        for n in object_names {
            keep.extend(self.tokenizer.object_tokens(&[n.as_str()])?);
        }
        let (tokenizer, old_ids) = self.tokenizer.pruned(&keep)?;
        let discriminator = self.discriminator.with_tokens(&old_ids)?;
        Ok(Critic {
            discriminator,
            tokenizer,
            prefix: self.prefix.clone(),
            max_tokens: self.max_tokens,
            device: self.device,
        })
    }

    /// An instruction's ids (EOS not included), cut to leave room for EOS within
    /// `critic.max_instruction_tokens` (the second value says whether it was cut).
    pub fn encode(&self, text: &str) -> Result<(Vec<i64>, bool)> {
        let mut ids = self.tokenizer.encode(text)?;
        let cut = ids.len() + 1 > self.max_tokens;
        ids.truncate(self.max_tokens - 1);
        Ok((ids, cut))
    }

    /// Logits of a batch of rows (`train` turns dropout on); also how many were cut.
    pub fn logits(&self, rows: &[Row], train: bool) -> Result<(Tensor, usize)> {
        let d = &self.discriminator;
        let vocab = d.config.bert.vocab_size;
        let inputs: Vec<TrajectoryInput> = rows.iter().map(|r| r.input.clone()).collect();
        let prefix = PrefixBatch::new(&inputs, &d.config.prefix, vocab)?.to_device(self.device);
        let mut encoded = Vec::with_capacity(rows.len());
        let mut cut = 0;
        for r in rows {
            let (ids, was_cut) = self.encode(r.text)?;
            cut += usize::from(was_cut);
            encoded.push(ids);
        }
        // EOS is the separator id, as in the speaker's scores.
        let text = TextBatch::new(
            &encoded,
            d.config.bos_token_id,
            vocab,
            self.max_tokens,
            self.device,
        )?;
        let cues: Vec<CueSets> = rows.iter().map(|r| r.cues.clone()).collect();
        let sets = d.cues_for(&cues)?;
        let j = d.judge_with_cues(
            &prefix,
            Instruction::Ids {
                ids: &text.targets,
                mask: &text.mask,
            },
            sets.as_ref(),
            train,
        )?;
        Ok((j.logits, cut))
    }

    /// Probabilities that each row's instruction was written for its trajectory, in batches
    /// of `batch`; also how many instructions were cut.
    pub fn score(&self, rows: &[Row], batch: usize) -> Result<(Vec<f64>, usize)> {
        let _guard = tch::no_grad_guard();
        let mut out = Vec::with_capacity(rows.len());
        let mut cut = 0;
        for chunk in rows.chunks(batch.max(1)) {
            let (logits, c) = self.logits(chunk, false)?;
            cut += c;
            out.extend(crate::model::probabilities(&logits.sigmoid(), "critic")?);
        }
        Ok((out, cut))
    }
}

/// `[critic] max_instruction_tokens` of a critic's `train_config.toml`.
fn read_max_tokens(path: &Path) -> Result<usize> {
    let bad = |message: String| InferError::ModelDir {
        path: path.to_owned(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| bad(format!("cannot read: {e}")))?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
    match table
        .get("critic")
        .and_then(|c| c.get("max_instruction_tokens"))
    {
        None => Ok(DEFAULT_MAX_TOKENS),
        Some(v) => v
            .as_integer()
            .filter(|&n| n >= 2)
            .map(|n| n as usize)
            .ok_or_else(|| {
                bad(format!(
                    "[critic] max_instruction_tokens = {v} is not an integer >= 2"
                ))
            }),
    }
}
