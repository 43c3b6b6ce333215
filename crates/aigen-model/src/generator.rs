//! AIGeN's instruction generator: a GPT-2 decoder reading `[prefix | BOS | instruction]` and
//! predicting `instruction + EOS` (paper §3.1). Teacher forcing computes the LM head only on the
//! text positions; decoding lives in [`crate::decode`].

use crate::batch::{positions_from_mask, PrefixTensors, TextBatch};
use crate::batch::{PrefixBatch, TrajectoryInput};
use crate::config::Gpt2Config;
use crate::continuous::{decode_continuous, Item, Request, Schedule, Stats};
use crate::copy::{object_ids, CopyHead, CopyMemory, CopyUnit};
use crate::decode::{decode, DecodeOptions, DecodeStart, Decoded};
use crate::error::{ModelError, Result};
use crate::gpt2::{Gpt2Input, Gpt2Model, GrowingCache};
use crate::prefix::{PrefixConfig, TrajectoryPrefix};
use serde::{Deserialize, Serialize};
use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

/// A differentiable rollout in progress ([`Generator::rollout_start`]).
pub struct RolloutState {
    cache: GrowingCache,
    /// `(B, 1)` position of the next token.
    next_position: Tensor,
    copy: Option<CopyMemory>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeneratorConfig {
    /// The language model, as a HF GPT-2 config (exported verbatim with the LM).
    pub gpt2: Gpt2Config,
    pub prefix: PrefixConfig,
    pub bos_token_id: i64,
    pub eos_token_id: i64,
    /// A pointer-generator head over the prompt's object names ([`crate::copy`]); absent from
    /// the file when off, so directories written before it read and write back unchanged.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub copy: bool,
    /// What the copy head points at ([`CopyUnit`]); absent from the file for `piece`, the unit
    /// of every directory written before names existed.
    #[serde(default, skip_serializing_if = "CopyUnit::is_piece")]
    pub copy_unit: CopyUnit,
}

impl GeneratorConfig {
    /// GPT-2 medium-sized as in the paper (L=12, d=768, H=12), GPT-2's `<|endoftext|>` as BOS/EOS.
    pub fn paper() -> Self {
        GeneratorConfig {
            gpt2: Gpt2Config::paper(),
            prefix: PrefixConfig::paper(),
            bos_token_id: 50256,
            eos_token_id: 50256,
            copy: false,
            copy_unit: CopyUnit::Piece,
        }
    }

    pub fn validate(&self) -> Result<()> {
        self.gpt2.validate()?;
        self.prefix.validate()?;
        for (field, id) in [
            ("bos_token_id", self.bos_token_id),
            ("eos_token_id", self.eos_token_id),
        ] {
            if id < 0 || id >= self.gpt2.vocab_size {
                return Err(ModelError::config(
                    field,
                    format!("{id} outside vocabulary of {}", self.gpt2.vocab_size),
                ));
            }
        }
        if let CopyUnit::Name { separator } = self.copy_unit {
            if !self.copy {
                return Err(ModelError::config(
                    "copy_unit",
                    "copying whole names needs the copy head (copy = true)",
                ));
            }
            if separator < 0 || separator >= self.gpt2.vocab_size {
                return Err(ModelError::config(
                    "copy_unit.separator",
                    format!("{separator} outside vocabulary of {}", self.gpt2.vocab_size),
                ));
            }
        }
        Ok(())
    }
}

/// Parameters: `transformer.*` (HF GPT-2 names), `prefix.*` and, when copying, `copy.*`.
pub struct Generator {
    pub vs: VarStore,
    pub lm: Gpt2Model,
    pub prefix: TrajectoryPrefix,
    pub copy: Option<CopyHead>,
    pub config: GeneratorConfig,
}

/// Soft or hard instruction tokens fed to the generator's text positions.
pub enum TextInput<'a> {
    /// `(B, T)` ids.
    Ids(&'a Tensor),
    /// `(B, T, V)` distributions (Gumbel-softmax samples) multiplied into `wte`.
    Soft(&'a Tensor),
}

impl Generator {
    pub fn new(config: &GeneratorConfig, device: Device) -> Result<Self> {
        config.validate()?;
        let vs = VarStore::new(device);
        let lm = Gpt2Model::new(vs.root() / "transformer", &config.gpt2)?;
        let g = &config.gpt2;
        let prefix = TrajectoryPrefix::new(
            vs.root() / "prefix",
            &config.prefix,
            g.n_embd,
            g.initializer_range,
            g.layer_norm_epsilon,
        )?;
        // Built last, so a model without it draws the same initialisation as before it existed.
        let copy = config.copy.then(|| {
            CopyHead::new(
                vs.root() / "copy",
                g.n_embd,
                g.initializer_range,
                config.copy_unit,
            )
        });
        Ok(Generator {
            vs,
            lm,
            prefix,
            copy,
            config: config.clone(),
        })
    }

    /// Loads the language model of a Hugging Face GPT-2 directory (`config.json` +
    /// `GPT2LMHeadModel` `model.safetensors`) into `transformer.*`, strictly: every LM tensor
    /// must be there with its shape, nothing else may be; the prefix (and copy head) keep their
    /// fresh values. The architecture must be this generator's, field by field.
    pub fn load_hf_language_model(
        &mut self,
        dir: &std::path::Path,
    ) -> Result<crate::weights::LoadReport> {
        let theirs: Gpt2Config = crate::config::read_json(&dir.join("config.json"))?;
        let ours = &self.config.gpt2;
        let fields = |c: &Gpt2Config| {
            [
                ("vocab_size", c.vocab_size.to_string()),
                ("n_positions", c.n_positions.to_string()),
                ("n_embd", c.n_embd.to_string()),
                ("n_layer", c.n_layer.to_string()),
                ("n_head", c.n_head.to_string()),
                ("n_inner", format!("{:?}", c.n_inner)),
                ("activation_function", c.activation_function.clone()),
                ("layer_norm_epsilon", c.layer_norm_epsilon.to_string()),
                (
                    "scale_attn_by_inverse_layer_idx",
                    c.scale_attn_by_inverse_layer_idx.to_string(),
                ),
            ]
        };
        for ((field, a), (_, b)) in fields(ours).into_iter().zip(fields(&theirs)) {
            if a != b {
                return Err(ModelError::config(
                    field,
                    format!(
                        "{}: the checkpoint has {b}, the generator {a}",
                        dir.display()
                    ),
                ));
            }
        }
        crate::weights::load(
            &self.vs,
            &dir.join("model.safetensors"),
            |k| crate::gpt2::hf_key_use(k, ""),
            |name| !name.starts_with("transformer."),
        )
    }

    pub fn device(&self) -> Device {
        self.vs.device()
    }

    /// The prefix embeddings, their mask and positions: the decoder's starting state.
    ///
    /// # Shapes
    /// -> `embeds: (B, P, H)`, `mask: (B, P)`, `positions: (B, P)`.
    pub fn prefix_state(&self, prefix: &PrefixTensors) -> Result<(Tensor, Tensor, Tensor)> {
        let embeds = self
            .prefix
            .forward(prefix, &self.lm.wte, self.config.bos_token_id)?;
        let positions = positions_from_mask(&prefix.mask);
        Ok((embeds, prefix.mask.shallow_clone(), positions))
    }

    /// Hidden states at `BOS, x_1, …, x_{T-1}`: row `j` predicts text token `j`.
    ///
    /// # Shapes
    /// `prefix: (B, P)`, text `(B, T)` or `(B, T, V)`, `text_mask: (B, T)` -> `(B, T, H)`;
    /// only the first `T - 1` text inputs are read (the last target has no successor).
    pub fn forward_text(
        &self,
        prefix: &PrefixTensors,
        text: TextInput,
        text_mask: &Tensor,
        train: bool,
    ) -> Result<Tensor> {
        Ok(self.forward_all(prefix, text, text_mask, train)?.0)
    }

    /// [`Self::forward_text`] and, for a copying generator, the prompt's copy memory.
    fn forward_all(
        &self,
        prefix: &PrefixTensors,
        text: TextInput,
        text_mask: &Tensor,
        train: bool,
    ) -> Result<(Tensor, Option<CopyMemory>)> {
        let (pe, pmask, _) = self.prefix_state(prefix)?;
        let (b, p) = (prefix.batch(), prefix.len());
        let t = text_mask.size()[1];
        let te = match text {
            TextInput::Ids(ids) => self
                .prefix
                .embed_text(&ids.narrow(1, 0, t - 1), &self.lm.wte),
            TextInput::Soft(probs) => {
                if probs.size().len() != 3 || probs.size()[2] != self.config.gpt2.vocab_size {
                    return Err(ModelError::input(
                        "text",
                        format!(
                            "soft tokens {:?} are not (B, T, V={})",
                            probs.size(),
                            self.config.gpt2.vocab_size
                        ),
                    ));
                }
                self.prefix
                    .embed_soft_text(&probs.narrow(1, 0, t - 1), &self.lm.wte)
            }
        };
        if te.size()[0] != b {
            return Err(ModelError::input(
                "text",
                format!("batch {} != prefix batch {b}", te.size()[0]),
            ));
        }
        let total = p + t - 1;
        if total > self.config.gpt2.n_positions {
            return Err(ModelError::input(
                "text",
                format!(
                    "prefix {p} + text {t} positions exceed n_positions {}",
                    self.config.gpt2.n_positions
                ),
            ));
        }
        let embeds = Tensor::cat(&[pe, te], 1);
        let mask = Tensor::cat(
            &[pmask, text_mask.narrow(1, 0, t - 1).to_kind(Kind::Int64)],
            1,
        );
        let positions = positions_from_mask(&mask);
        let padded = mask.min().int64_value(&[]) == 0;
        let input = Gpt2Input {
            embeds: &embeds,
            position_ids: &positions,
            attention_mask: padded.then_some(&mask),
        };
        let hidden = self.lm.forward(&input, None, train)?;
        let memory = self.memory(&hidden.narrow(1, 0, p), prefix)?;
        Ok((hidden.narrow(1, p - 1, t), memory))
    }

    /// The copy memory of a prompt whose prefix positions gave `hidden: (B, P, H)`.
    fn memory(&self, hidden: &Tensor, prefix: &PrefixTensors) -> Result<Option<CopyMemory>> {
        match &self.copy {
            None => Ok(None),
            Some(head) => Ok(Some(head.memory(hidden, &object_ids(prefix))?)),
        }
    }

    /// Next-token scores of decoder states `(.., H)`: the tied LM head's logits, or with
    /// copying the mixture's log-probabilities (the same to softmax and cross-entropy).
    pub fn scores(&self, hidden: &Tensor, memory: Option<&CopyMemory>) -> Result<Tensor> {
        let logits = self.lm.logits(hidden);
        match (&self.copy, memory) {
            (None, _) => Ok(logits),
            (Some(head), Some(memory)) => head.log_probs(hidden, &logits, memory),
            (Some(_), None) => Err(ModelError::input(
                "copy",
                "a copying generator scores with its prompt's copy memory",
            )),
        }
    }

    /// Teacher-forced next-token scores for `text.targets` (logits, or log-probabilities with
    /// copying: see [`Self::scores`]).
    ///
    /// # Shapes
    /// `prefix: (B, P)`, `text.targets: (B, T)` -> `(B, T, V)`; row `j` scores target `j`.
    pub fn teacher_forced_logits(
        &self,
        prefix: &PrefixTensors,
        text: &TextBatch,
        train: bool,
    ) -> Result<Tensor> {
        let (h, memory) =
            self.forward_all(prefix, TextInput::Ids(&text.targets), &text.mask, train)?;
        self.scores(&h, memory.as_ref())
    }

    /// Like [`Self::teacher_forced_logits`] with soft inputs `(B, T, V)` (differentiable rollouts).
    pub fn soft_logits(
        &self,
        prefix: &PrefixTensors,
        probs: &Tensor,
        mask: &Tensor,
        train: bool,
    ) -> Result<Tensor> {
        let (h, memory) = self.forward_all(prefix, TextInput::Soft(probs), mask, train)?;
        self.scores(&h, memory.as_ref())
    }

    /// Starts a differentiable rollout: the prefix through the decoder, returning the state
    /// and the next-token logits at BOS.
    ///
    /// # Shapes
    /// `prefix: (B, P)` -> logits `(B, V)`.
    pub fn rollout_start(
        &self,
        prefix: &PrefixTensors,
        train: bool,
    ) -> Result<(RolloutState, Tensor)> {
        let (embeds, mask, positions) = self.prefix_state(prefix)?;
        let mut cache = GrowingCache::new(&self.config.gpt2);
        let padded = mask.min().int64_value(&[]) == 0;
        let input = Gpt2Input {
            embeds: &embeds,
            position_ids: &positions,
            attention_mask: padded.then_some(&mask),
        };
        let hidden = self.lm.forward_growing(&input, &mut cache, train)?;
        let last = hidden.select(1, hidden.size()[1] - 1);
        let next_position = mask.sum_dim_intlist(1, true, Kind::Int64);
        let copy = self.memory(&hidden, prefix)?;
        let logits = self.scores(&last, copy.as_ref())?;
        Ok((
            RolloutState {
                cache,
                next_position,
                copy,
            },
            logits,
        ))
    }

    /// Feeds one soft (or one-hot) token per row and returns the next-token logits; equal to
    /// [`Self::soft_logits`] over the whole history, at one position's cost.
    ///
    /// # Shapes
    /// `probs: (B, V)` -> `(B, V)`.
    pub fn rollout_next(
        &self,
        state: &mut RolloutState,
        probs: &Tensor,
        train: bool,
    ) -> Result<Tensor> {
        let v = self.config.gpt2.vocab_size;
        if probs.size().len() != 2 || probs.size()[1] != v {
            return Err(ModelError::input(
                "probs",
                format!("soft tokens {:?} are not (B, V={v})", probs.size()),
            ));
        }
        let embeds = self
            .prefix
            .embed_soft_text(&probs.unsqueeze(1), &self.lm.wte);
        let input = Gpt2Input {
            embeds: &embeds,
            position_ids: &state.next_position,
            attention_mask: None,
        };
        let hidden = self.lm.forward_growing(&input, &mut state.cache, train)?;
        state.next_position = &state.next_position + 1;
        self.scores(&hidden.select(1, 0), state.copy.as_ref())
    }

    /// Decodes one instruction per trajectory (no autograd; see [`crate::decode`]).
    ///
    /// # Shapes
    /// `prefix: (B, P)` -> `B` token lists without EOS.
    pub fn generate(&self, prefix: &PrefixTensors, options: &DecodeOptions) -> Result<Decoded> {
        let _guard = tch::no_grad_guard();
        let (embeds, mask, positions) = self.prefix_state(prefix)?;
        let start = DecodeStart {
            embeds,
            mask,
            positions,
            objects: self.copy.is_some().then(|| object_ids(prefix)),
        };
        let embed = |ids: &Tensor| self.prefix.embed_text(ids, &self.lm.wte);
        decode(
            &self.lm,
            self.copy.as_ref(),
            &start,
            &embed,
            self.config.eos_token_id,
            options,
        )
    }

    /// Decodes `requests[i]` for `inputs[i]` by continuous batching ([`crate::continuous`]):
    /// prompts are built and prefilled group by group as slots free up, in `order`.
    pub fn generate_continuous(
        &self,
        inputs: &[TrajectoryInput],
        requests: &[Request],
        order: &[usize],
        options: &DecodeOptions,
        schedule: &Schedule,
    ) -> Result<(Vec<Item>, Stats)> {
        if inputs.len() != requests.len() {
            return Err(ModelError::input(
                "requests",
                format!("{} requests for {} inputs", requests.len(), inputs.len()),
            ));
        }
        let _guard = tch::no_grad_guard();
        let vocab = self.config.gpt2.vocab_size;
        let device = self.device();
        let mut prompt = |group: &[usize]| -> Result<DecodeStart> {
            let batch: Vec<TrajectoryInput> = group.iter().map(|&i| inputs[i].clone()).collect();
            let prefix = PrefixBatch::new(&batch, &self.config.prefix, vocab)?.to_device(device);
            let (embeds, mask, positions) = self.prefix_state(&prefix)?;
            Ok(DecodeStart {
                embeds,
                mask,
                positions,
                objects: self.copy.is_some().then(|| object_ids(&prefix)),
            })
        };
        let embed = |ids: &Tensor| self.prefix.embed_text(ids, &self.lm.wte);
        decode_continuous(
            &self.lm,
            self.copy.as_ref(),
            requests,
            order,
            &mut prompt,
            &embed,
            self.config.eos_token_id,
            options,
            schedule,
        )
    }
}
