//! AIGeN's instruction discriminator (paper §3.2): a BERT encoder over
//! `[prefix | BOS | instruction]`, masked mean pooling, a linear head and a sigmoid;
//! `D(I, x) = sigmoid(w · mean_t h_t + b)`. Its token embedding
//! (`bert.embeddings.word_embeddings`) is over the *generator's* vocabulary, so an instruction
//! may arrive as ids or as distributions (`probs x E`, Gumbel-softmax samples) and gradients
//! flow back into the generator. Its transformer layers can start from a pretrained BERT.
//!
//! Two options exist for the adversarial stage's diagnosis: pooling over the instruction's
//! positions only (so a short fake does not dilute its text among prefix positions), and
//! minibatch discrimination (Salimans et al. 2016): each item's closeness to the other items of
//! its batch joins the head's input, so a generator that writes one template for every
//! trajectory is visible to D.

use crate::batch::{positions_from_mask, PrefixTensors};
use crate::bert::{self, BertInput, BertModel};
use crate::config::{read_json, BertConfig};
use crate::error::{ModelError, Result};
use crate::layers::Linear;
use crate::prefix::{PrefixConfig, TrajectoryPrefix};
use crate::weights::{self, KeyUse, LoadReport};
use serde::{Deserialize, Serialize};
use std::path::Path;
use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiscriminatorConfig {
    /// The encoder; `vocab_size` is the generator's vocabulary.
    pub bert: BertConfig,
    pub prefix: PrefixConfig,
    /// BOS of the generator vocabulary, separating prefix and instruction.
    pub bos_token_id: i64,
    /// Which positions the head's mean pools over.
    #[serde(default)]
    pub pooling: Pooling,
    /// Minibatch-discrimination kernels (0 = off).
    #[serde(default)]
    pub minibatch_features: i64,
    /// Match cues (the critic): each instruction token learns whether it is a token of the
    /// trajectory's object names and of its goal's name ([`MATCH_CUES`] channels), so that
    /// "names what the path shows" need not be learnt from co-occurrence. Absent when off, so
    /// older directories read and write back unchanged.
    #[serde(default, skip_serializing_if = "is_false")]
    pub match_cues: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// Cue channels: a token of the trajectory's object names; a token of the goal's name.
pub const MATCH_CUES: i64 = 2;

/// Positions the discriminator's mean pooling reads.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pooling {
    /// Prefix, BOS and instruction (the original discriminator).
    #[default]
    All,
    /// The instruction's positions only.
    Text,
}

/// Width of each minibatch-discrimination kernel's projection.
const MINIBATCH_KERNEL_DIMS: i64 = 8;

impl DiscriminatorConfig {
    pub fn validate(&self) -> Result<()> {
        self.bert.validate()?;
        self.prefix.validate()?;
        if self.bos_token_id < 0 || self.bos_token_id >= self.bert.vocab_size {
            return Err(ModelError::config(
                "bos_token_id",
                format!(
                    "{} outside vocabulary of {}",
                    self.bos_token_id, self.bert.vocab_size
                ),
            ));
        }
        if self.minibatch_features < 0 {
            return Err(ModelError::config(
                "minibatch_features",
                format!("{} is negative", self.minibatch_features),
            ));
        }
        Ok(())
    }
}

/// An instruction as the discriminator reads it.
pub enum Instruction<'a> {
    /// `ids: (B, T)` int64, `mask: (B, T)`.
    Ids { ids: &'a Tensor, mask: &'a Tensor },
    /// `probs: (B, T, V)` rows summing to 1, `mask: (B, T)`.
    Soft { probs: &'a Tensor, mask: &'a Tensor },
}

/// For each item and kernel, the mean over the *other* items of the batch of
/// `exp(-|T_i - T_j|_1)` with `T = pooled W` split into kernels: near 1 when the batch's items
/// look alike. A batch of one has nothing to compare with and gets zeros.
///
/// # Shapes
/// `pooled: (B, H)`, `w: (H, K * C)` -> `(B, K)`.
fn minibatch_closeness(pooled: &Tensor, w: &Tensor) -> Tensor {
    let b = pooled.size()[0];
    let k = w.size()[1] / MINIBATCH_KERNEL_DIMS;
    let t = pooled.matmul(w).view([b, k, MINIBATCH_KERNEL_DIMS]);
    let diff = (t.unsqueeze(1) - t.unsqueeze(0))
        .abs()
        .sum_dim_intlist(-1i64, false, t.kind());
    let close = (-diff).exp();
    let eye = Tensor::eye(b, (t.kind(), t.device())).unsqueeze(-1);
    let off_diagonal: Tensor = eye.ones_like() - &eye;
    let others = (close * off_diagonal).sum_dim_intlist(1i64, false, t.kind());
    others / ((b - 1).max(1) as f64)
}

/// Parameters: `bert.*` (HF names), `prefix.*`, `head.*`.
pub struct Discriminator {
    pub vs: VarStore,
    pub bert: BertModel,
    pub prefix: TrajectoryPrefix,
    head: Linear,
    /// Minibatch-discrimination projection `(H, K * C)`, when enabled.
    minibatch: Option<Tensor>,
    /// Match-cue embeddings `(MATCH_CUES, H)`, when enabled.
    cues: Option<Tensor>,
    pub config: DiscriminatorConfig,
}

/// The head's logits and the pooled features they were computed from (for feature matching).
pub struct Judgement {
    /// `(B)`.
    pub logits: Tensor,
    /// `(B, H)`.
    pub pooled: Tensor,
}

impl Discriminator {
    pub fn new(config: &DiscriminatorConfig, device: Device) -> Result<Self> {
        config.validate()?;
        let vs = VarStore::new(device);
        let c = &config.bert;
        let bert = BertModel::new(vs.root() / "bert", c)?;
        let prefix = TrajectoryPrefix::new(
            vs.root() / "prefix",
            &config.prefix,
            c.hidden_size,
            c.initializer_range,
            c.layer_norm_eps,
        )?;
        let k = config.minibatch_features;
        let head = Linear::new(
            vs.root() / "head",
            c.hidden_size + k,
            1,
            c.initializer_range,
        );
        let minibatch = (k > 0).then(|| {
            (vs.root() / "minibatch").var(
                "weight",
                &[c.hidden_size, k * MINIBATCH_KERNEL_DIMS],
                tch::nn::Init::Randn {
                    mean: 0.0,
                    stdev: c.initializer_range,
                },
            )
        });
        // Built last, so a discriminator without cues initialises exactly as before.
        let cues = config.match_cues.then(|| {
            (vs.root() / "cues").var(
                "weight",
                &[MATCH_CUES, c.hidden_size],
                tch::nn::Init::Randn {
                    mean: 0.0,
                    stdev: c.initializer_range,
                },
            )
        });
        Ok(Discriminator {
            vs,
            bert,
            prefix,
            head,
            minibatch,
            cues,
            config: config.clone(),
        })
    }

    /// Real-vs-fake logits (use with BCE-with-logits; `sigmoid` gives `D`).
    ///
    /// # Shapes
    /// `prefix: (B, P)`, instruction `(B, T)` or `(B, T, V)` -> `(B)`.
    pub fn logits(
        &self,
        prefix: &PrefixTensors,
        instruction: Instruction,
        train: bool,
    ) -> Result<Tensor> {
        Ok(self.judge(prefix, instruction, train)?.logits)
    }

    /// [`Self::logits`] with the pooled features.
    pub fn judge(
        &self,
        prefix: &PrefixTensors,
        instruction: Instruction,
        train: bool,
    ) -> Result<Judgement> {
        self.judge_with_cues(prefix, instruction, None, train)
    }

    /// [`Self::judge`] for a discriminator with match cues: `cue_sets: (B, MATCH_CUES, V)`,
    /// 1 where a vocabulary token is of the row's object names (channel 0) or its goal's name
    /// (channel 1), from [`cue_sets`]. A soft token's cue is its probability mass on the set,
    /// so gradients still reach the generator.
    pub fn judge_with_cues(
        &self,
        prefix: &PrefixTensors,
        instruction: Instruction,
        cue_sets: Option<&Tensor>,
        train: bool,
    ) -> Result<Judgement> {
        let wte = &self.bert.word_embeddings;
        let v = self.config.bert.vocab_size;
        let (mut te, tmask) = match &instruction {
            Instruction::Ids { ids, mask } => (self.prefix.embed_text(ids, wte), *mask),
            Instruction::Soft { probs, mask } => {
                if probs.size().len() != 3 || probs.size()[2] != v {
                    return Err(ModelError::input(
                        "instruction",
                        format!("soft tokens {:?} are not (B, T, V={v})", probs.size()),
                    ));
                }
                (self.prefix.embed_soft_text(probs, wte), *mask)
            }
        };
        let cues = cue_sets.map(|sets| token_cues(sets, &instruction));
        match (&self.cues, cues) {
            (Some(w), Some(c)) => {
                let b = te.size()[0];
                if c.size() != [b, te.size()[1], MATCH_CUES] {
                    return Err(ModelError::input(
                        "cue_sets",
                        format!("cues {:?} do not fit the instruction batch", c.size()),
                    ));
                }
                te += c.to_kind(w.kind()).matmul(w);
            }
            (Some(_), None) => {
                return Err(ModelError::config(
                    "match_cues",
                    "this discriminator reads match cues: give the rows' cue sets",
                ))
            }
            (None, Some(_)) => {
                return Err(ModelError::config(
                    "match_cues",
                    "cue sets given to a discriminator without match cues",
                ))
            }
            (None, None) => {}
        }
        let b = prefix.batch();
        if te.size()[0] != b || tmask.size() != te.size()[..2] {
            return Err(ModelError::input(
                "instruction",
                format!(
                    "tokens {:?} / mask {:?} do not fit prefix batch {b}",
                    te.size(),
                    tmask.size()
                ),
            ));
        }
        let pe = self.prefix.forward(prefix, wte, self.config.bos_token_id)?;
        let embeds = Tensor::cat(&[pe, te], 1);
        let mask = Tensor::cat(
            &[prefix.mask.shallow_clone(), tmask.to_kind(Kind::Int64)],
            1,
        );
        let positions = positions_from_mask(&mask);
        let input = BertInput {
            embeds: &embeds,
            position_ids: &positions,
            token_type_ids: None,
            attention_mask: Some(&mask),
        };
        let hidden = self.bert.forward(&input, train)?;
        let pool_mask = match self.config.pooling {
            Pooling::All => mask,
            Pooling::Text => {
                Tensor::cat(&[prefix.mask.zeros_like(), tmask.to_kind(Kind::Int64)], 1)
            }
        };
        let m = pool_mask.to_kind(hidden.kind()).unsqueeze(-1);
        let pooled = (&hidden * &m).sum_dim_intlist(1, false, hidden.kind())
            / m.sum_dim_intlist(1, false, m.kind()).clamp_min(1.0);
        let features = match &self.minibatch {
            Some(w) => Tensor::cat(
                &[pooled.shallow_clone(), minibatch_closeness(&pooled, w)],
                1,
            ),
            None => pooled.shallow_clone(),
        };
        Ok(Judgement {
            logits: self.head.forward(&features).squeeze_dim(-1),
            pooled,
        })
    }

    /// `D(I, x) = sigmoid(logits)`.
    pub fn probability(
        &self,
        prefix: &PrefixTensors,
        instruction: Instruction,
        train: bool,
    ) -> Result<Tensor> {
        Ok(self.logits(prefix, instruction, train)?.sigmoid())
    }

    /// Initialises `bert.*` from a HF BERT directory (e.g. MiniLM). The checkpoint must match
    /// the encoder's sizes (a config mismatch names the field); its word embeddings are over a
    /// different vocabulary and are skipped, as are poolers and heads.
    pub fn init_from_bert(&mut self, dir: &Path) -> Result<LoadReport> {
        self.init_from_bert_with(dir, false)
    }

    /// [`Self::init_from_bert`], also loading the word embeddings when `words` (the caller has
    /// checked that this discriminator reads the checkpoint's own tokenizer; the vocabulary
    /// sizes must then agree).
    pub fn init_from_bert_with(&mut self, dir: &Path, words: bool) -> Result<LoadReport> {
        let theirs: BertConfig = read_json(&dir.join("config.json"))?;
        let ours = &self.config.bert;
        // Fewer layers than the checkpoint keeps its first ones (a smaller encoder that still
        // starts pretrained); more would leave layers random.
        if ours.num_hidden_layers > theirs.num_hidden_layers || ours.num_hidden_layers < 1 {
            return Err(ModelError::config(
                "num_hidden_layers",
                format!(
                    "{}: checkpoint has {}, discriminator has {} (it may keep fewer, not more)",
                    dir.display(),
                    theirs.num_hidden_layers,
                    ours.num_hidden_layers
                ),
            ));
        }
        let kept = ours.num_hidden_layers;
        for (field, a, b) in [
            ("hidden_size", ours.hidden_size, theirs.hidden_size),
            (
                "num_attention_heads",
                ours.num_attention_heads,
                theirs.num_attention_heads,
            ),
            (
                "intermediate_size",
                ours.intermediate_size,
                theirs.intermediate_size,
            ),
            (
                "max_position_embeddings",
                ours.max_position_embeddings,
                theirs.max_position_embeddings,
            ),
            (
                "type_vocab_size",
                ours.type_vocab_size,
                theirs.type_vocab_size,
            ),
        ] {
            if a != b {
                return Err(ModelError::config(
                    field,
                    format!(
                        "{}: checkpoint has {b}, discriminator has {a}",
                        dir.display()
                    ),
                ));
            }
        }
        if ours.hidden_act != theirs.hidden_act {
            return Err(ModelError::config(
                "hidden_act",
                format!(
                    "{}: checkpoint `{}` != `{}`",
                    dir.display(),
                    theirs.hidden_act,
                    ours.hidden_act
                ),
            ));
        }
        if words && ours.vocab_size != theirs.vocab_size {
            return Err(ModelError::config(
                "vocab_size",
                format!(
                    "{}: checkpoint has {}, discriminator has {}",
                    dir.display(),
                    theirs.vocab_size,
                    ours.vocab_size
                ),
            ));
        }
        let word = WORD_EMBEDDINGS;
        weights::load(
            &self.vs,
            &dir.join("model.safetensors"),
            |k| match bert::hf_key_use(k, "bert.") {
                KeyUse::Var(n) if n == word && !words => KeyUse::Unused,
                KeyUse::Var(n) if layer_of(&n).is_some_and(|l| l >= kept) => KeyUse::Unused,
                other => other,
            },
            |name| !name.starts_with("bert.") || (name == word && !words),
        )
    }
}

/// The encoder's word-embedding table, the only variable sized by the vocabulary.
const WORD_EMBEDDINGS: &str = "bert.embeddings.word_embeddings.weight";

impl Discriminator {
    /// This discriminator over a sub-vocabulary: new token `i` is old token `old_ids[i]`
    /// (ascending, as [`crate::tokenize::TextTokenizer::pruned`] gives them). The same weights,
    /// the word-embedding rows gathered, the pad and separator ids renumbered (both must be
    /// kept): texts of kept tokens judge exactly as before.
    pub fn with_tokens(&self, old_ids: &[i64]) -> Result<Discriminator> {
        let new_id = |id: i64, field: &str| {
            old_ids
                .binary_search(&id)
                .map(|i| i as i64)
                .map_err(|_| ModelError::config(field, format!("token {id} is not kept")))
        };
        let mut config = self.config.clone();
        config.bert.vocab_size = old_ids.len() as i64;
        if let Some(pad) = self.config.bert.pad_token_id {
            config.bert.pad_token_id = Some(new_id(pad, "pad_token_id")?);
        }
        config.bos_token_id = new_id(self.config.bos_token_id, "bos_token_id")?;
        let device = self.vs.device();
        let small = Discriminator::new(&config, device)?;
        let theirs = self.vs.variables();
        let rows = Tensor::from_slice(old_ids).to_device(device);
        let _guard = tch::no_grad_guard();
        for (name, mut var) in small.vs.variables() {
            let src = &theirs[&name];
            if name == WORD_EMBEDDINGS {
                var.copy_(&src.index_select(0, &rows));
            } else {
                var.copy_(src);
            }
        }
        Ok(small)
    }

    /// The cue sets of `rows` ([`cue_sets`], one `(object-name tokens, goal-name tokens)` per
    /// row) when this discriminator reads match cues; `None` when it does not.
    pub fn cues_for(&self, rows: &[(Vec<i64>, Vec<i64>)]) -> Result<Option<Tensor>> {
        if !self.config.match_cues {
            return Ok(None);
        }
        cue_sets(rows, self.config.bert.vocab_size, self.vs.device()).map(Some)
    }
}

/// The encoder layer a variable belongs to (`bert.encoder.layer.K.…`).
fn layer_of(name: &str) -> Option<i64> {
    name.strip_prefix("bert.encoder.layer.")?
        .split('.')
        .next()?
        .parse()
        .ok()
}

/// Each instruction token's cues `(B, T, MATCH_CUES)` from the rows' cue sets: a token id's
/// membership, or a soft token's probability mass on each set.
fn token_cues(sets: &Tensor, instruction: &Instruction) -> Tensor {
    match instruction {
        Instruction::Ids { ids, .. } => {
            let (b, t) = (ids.size()[0], ids.size()[1]);
            sets.gather(
                2,
                &ids.unsqueeze(1).expand([b, MATCH_CUES, t], false),
                false,
            )
            .transpose(1, 2)
        }
        Instruction::Soft { probs, .. } => probs.to_kind(sets.kind()).matmul(&sets.transpose(1, 2)),
    }
}

/// The cue sets of a batch: row `i` marks `rows[i].0` (object-name tokens) in channel 0 and
/// `rows[i].1` (goal-name tokens) in channel 1; ids outside the vocabulary are an error.
///
/// # Shapes
/// -> `(B, MATCH_CUES, vocab)` float.
pub fn cue_sets(rows: &[(Vec<i64>, Vec<i64>)], vocab: i64, device: Device) -> Result<Tensor> {
    let b = rows.len() as i64;
    let mut flat = vec![0f32; (b * MATCH_CUES * vocab) as usize];
    for (i, (path, goal)) in rows.iter().enumerate() {
        for (c, ids) in [path, goal].into_iter().enumerate() {
            for &t in ids {
                if t < 0 || t >= vocab {
                    return Err(ModelError::input(
                        &format!("cue_sets[{i}]"),
                        format!("token id {t} outside vocabulary of {vocab}"),
                    ));
                }
                flat[((i as i64 * MATCH_CUES + c as i64) * vocab + t) as usize] = 1.0;
            }
        }
    }
    Ok(Tensor::from_slice(&flat)
        .view([b, MATCH_CUES, vocab])
        .to_device(device))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A discriminator of `bert` reading object names only, with match cues.
    fn tiny(bert: BertConfig) -> DiscriminatorConfig {
        DiscriminatorConfig {
            bert,
            prefix: PrefixConfig {
                visual_width: 1,
                use_visual: false,
                use_objects: true,
                use_geometry: true,
            },
            bos_token_id: 0,
            pooling: Pooling::All,
            minibatch_features: 0,
            match_cues: true,
        }
    }

    /// From a BERT checkpoint: the word embeddings are loaded only when asked (the critic reads
    /// the checkpoint's own tokenizer), and then the vocabulary sizes must agree.
    #[test]
    fn bert_start_loads_word_embeddings_only_when_asked() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bert_tiny");
        let bert: BertConfig = read_json(&dir.join("config.json")).unwrap();
        let config = |vocab: i64| {
            tiny(BertConfig {
                vocab_size: vocab,
                ..bert.clone()
            })
        };
        let theirs = weights::read_all(&dir.join("model.safetensors"), Device::Cpu).unwrap();
        let want = &theirs["embeddings.word_embeddings.weight"];
        for words in [false, true] {
            let mut d = Discriminator::new(&config(bert.vocab_size), Device::Cpu).unwrap();
            d.init_from_bert_with(&dir, words).unwrap();
            let got = &d.bert.word_embeddings;
            assert_eq!(got.equal(want), words, "words = {words}");
            // The layers come from the checkpoint either way.
            let q = &theirs["encoder.layer.0.attention.self.query.weight"];
            let ours = weights::named_vars(&d.vs)
                .into_iter()
                .find(|(n, _)| n == "bert.encoder.layer.0.attention.self.query.weight")
                .unwrap()
                .1;
            assert!(ours.equal(q));
        }
        let mut other = Discriminator::new(&config(50), Device::Cpu).unwrap();
        let e = other
            .init_from_bert_with(&dir, true)
            .unwrap_err()
            .to_string();
        assert!(e.contains("vocab_size"), "{e}");
        assert!(other.init_from_bert_with(&dir, false).is_ok());
    }

    /// An encoder with fewer layers keeps the checkpoint's first ones, tensor for tensor, and
    /// reports the rest unused; one with more layers is refused.
    #[test]
    fn bert_start_keeps_the_first_layers() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bert_tiny");
        let bert: BertConfig = read_json(&dir.join("config.json")).unwrap();
        let config = |layers: i64| {
            tiny(BertConfig {
                num_hidden_layers: layers,
                ..bert.clone()
            })
        };
        let theirs = weights::read_all(&dir.join("model.safetensors"), Device::Cpu).unwrap();
        let mut d = Discriminator::new(&config(1), Device::Cpu).unwrap();
        let report = d.init_from_bert_with(&dir, true).unwrap();
        let ours = weights::named_vars(&d.vs);
        for (name, t) in &ours {
            if let Some(key) = name.strip_prefix("bert.") {
                assert!(t.equal(&theirs[key]), "{name}");
            }
        }
        assert!(ours.iter().all(|(n, _)| layer_of(n).is_none_or(|l| l == 0)));
        let layer1 = theirs
            .keys()
            .filter(|k| k.starts_with("encoder.layer.1."))
            .count();
        assert!(layer1 > 0);
        assert_eq!(
            report
                .unused
                .iter()
                .filter(|k| k.starts_with("encoder.layer.1."))
                .count(),
            layer1
        );
        let e = Discriminator::new(&config(3), Device::Cpu)
            .unwrap()
            .init_from_bert_with(&dir, true)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("num_hidden_layers") && e.contains("has 2"),
            "{e}"
        );
    }

    /// A cue reaches only the marked tokens; a soft token gets its probability mass on the
    /// set, equal to the hard cue for a one-hot row.
    #[test]
    fn match_cues_mark_tokens_and_soft_tokens_alike() {
        let sets = cue_sets(&[(vec![2, 3], vec![3]), (vec![], vec![1])], 5, Device::Cpu).unwrap();
        let ids = Tensor::from_slice(&[3i64, 0, 2, 1, 1, 4]).view([2, 3]);
        let mask = ids.ones_like();
        let hard = token_cues(
            &sets,
            &Instruction::Ids {
                ids: &ids,
                mask: &mask,
            },
        );
        let want = Tensor::from_slice(&[
            1.0f32, 1.0, 0.0, 0.0, 1.0, 0.0, //
            0.0, 1.0, 0.0, 1.0, 0.0, 0.0,
        ])
        .view([2, 3, 2]);
        assert_eq!(hard, want);
        let one_hot = ids.one_hot(5).to_kind(Kind::Float);
        let soft = token_cues(
            &sets,
            &Instruction::Soft {
                probs: &one_hot,
                mask: &mask,
            },
        );
        assert_eq!(soft, want);
        // Half the mass on a goal-name token, half on an unmarked one: cues of one half.
        let half = (one_hot.get(0).get(0) + one_hot.get(0).get(1)) / 2.0;
        let mixed = token_cues(
            &sets.narrow(0, 0, 1),
            &Instruction::Soft {
                probs: &half.view([1, 1, 5]),
                mask: &mask,
            },
        );
        assert_eq!(mixed, Tensor::from_slice(&[0.5f32, 0.5]).view([1, 1, 2]));
        assert!(cue_sets(&[(vec![5], vec![])], 5, Device::Cpu).is_err());
    }

    /// Identical items are close (1 per kernel), distant ones not (0); a lone item has
    /// nothing to compare with.
    #[test]
    fn minibatch_closeness_sees_alike_items() {
        let pooled = Tensor::from_slice(&[
            1.0f32, 0.0, 0.0, 0.0, //
            1.0, 0.0, 0.0, 0.0, //
            50.0, -50.0, 50.0, -50.0,
        ])
        .view([3, 4]);
        let w = Tensor::arange(4 * 2 * MINIBATCH_KERNEL_DIMS, (Kind::Float, Device::Cpu))
            .view([4, 2 * MINIBATCH_KERNEL_DIMS])
            / 64.0;
        let c = minibatch_closeness(&pooled, &w);
        assert_eq!(c.size(), [3, 2]);
        let v: Vec<f32> = Vec::try_from(&c.view([-1])).unwrap();
        for (got, want) in v.iter().zip([0.5f32, 0.5, 0.5, 0.5, 0.0, 0.0]) {
            assert!((got - want).abs() < 1e-6, "{v:?}");
        }
        let lone = minibatch_closeness(&pooled.narrow(0, 0, 1), &w);
        assert_eq!(lone, Tensor::zeros([1, 2], (Kind::Float, Device::Cpu)));
    }
}
