//! Training configuration: a TOML file with `deny_unknown_fields`, optionally starting from a
//! named preset (`preset = "cpu"`) whose values the file's keys override. Every paper
//! hyperparameter is written out; the resolved configuration is saved in the run directory.
//!
//! Presets:
//! - `paper`: GPT-2 12 layers / 768 / 12 heads, BERT 12 layers / 768 / 3072, Adam lr 2e-4 with
//!   no weight decay, batch 6, GPT-2's BPE.
//! - `cpu`: a small model with a domain BPE trained on the training instructions, sized to reach
//!   useful quality on REVERIE on a 2-core machine in under an hour.
//! - `demo`: a tiny model for the synthetic demo world (quickstart, tests): a couple of minutes.

use crate::error::{Result, TrainError};
pub use aigen_infer::conditioning::{ObjectMode, PrefixOptions, Setting};
pub use aigen_infer::task::DatasetKind;
pub use aigen_model::discriminator::Pooling;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The preset this configuration started from (informational once resolved).
    #[serde(default)]
    pub preset: Option<String>,
    /// Seeds data order, initialisation, dropout, Gumbel noise and sampling.
    pub seed: u64,
    /// `cpu` or `cuda:N`.
    pub device: String,
    /// libtorch intra-op threads (0 = libtorch's default).
    pub threads: usize,
    pub data: DataConfig,
    pub tokenizer: TokenizerConfig,
    pub generator: GeneratorSize,
    pub discriminator: DiscriminatorSize,
    pub prefix: PrefixOptions,
    pub mle: MleConfig,
    pub adversarial: AdversarialConfig,
    pub eval: EvalConfig,
    /// `aigen critic train`: the discriminator trained alone as a trajectory–instruction
    /// critic. Left out of a written configuration while it has its defaults, so speaker runs
    /// record what they did before.
    #[serde(default, skip_serializing_if = "CriticSettings::is_default")]
    pub critic: CriticSettings,
}

/// The critic's training (`aigen critic train`): batches of real instructions, each beside a
/// negative of a kind drawn by `negatives` (see `crate::critic::negatives`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CriticSettings {
    pub steps: u64,
    /// Items per batch: half real instructions, half their negatives.
    pub batch_size: usize,
    pub lr: f64,
    pub warmup_steps: u64,
    pub decay: Decay,
    pub min_lr_ratio: f64,
    pub weight_decay: f64,
    pub grad_clip: f64,
    /// Evaluate (ROC-AUC per negative kind on the validation items), keep the best model by
    /// the mean AUC over kinds, and checkpoint, every N steps.
    pub eval_every: u64,
    /// Longest instruction read (tokens, EOS included); longer ones are cut and counted.
    pub max_instruction_tokens: usize,
    /// Weight of each negative kind (`other_scan`, `same_scan`, `goal_swap`, `object_shown`,
    /// `object_unseen`, `left_right`, `level`, `reorder`, `generated`); a kind that does not
    /// apply to an instruction is redrawn among the others.
    pub negatives: std::collections::BTreeMap<String, f64>,
    /// Files of generated instructions (`{"id": <item id>, "instruction": ...}`, a list or
    /// JSON lines, as `aigen generate` writes them) for training or validation items: the
    /// `generated` negatives (and, for validation items, a kind of the evaluation). An id of
    /// neither split is an error.
    pub generated: Vec<PathBuf>,
}

impl Default for CriticSettings {
    fn default() -> Self {
        let negatives = [
            ("other_scan", 1.0),
            ("same_scan", 1.0),
            ("goal_swap", 1.0),
            ("object_shown", 1.0),
            ("object_unseen", 1.0),
            ("left_right", 0.5),
            ("level", 0.5),
            ("reorder", 0.5),
            ("generated", 1.0),
        ]
        .into_iter()
        .map(|(k, w)| (k.to_string(), w))
        .collect();
        CriticSettings {
            steps: 3000,
            batch_size: 32,
            lr: 5e-4,
            warmup_steps: 200,
            decay: Decay::Linear,
            min_lr_ratio: 0.1,
            weight_decay: 0.0,
            grad_clip: 1.0,
            eval_every: 250,
            max_instruction_tokens: 128,
            negatives,
            generated: Vec::new(),
        }
    }
}

impl CriticSettings {
    pub fn is_default(&self) -> bool {
        *self == CriticSettings::default()
    }

    fn validate(&self, path: &Path) -> Result<()> {
        let bad = |key: &str, message: String| config_error(path, key, &message);
        if self.steps == 0 {
            return bad("critic.steps", "must be at least 1".into());
        }
        if self.batch_size < 2 || !self.batch_size.is_multiple_of(2) {
            return bad(
                "critic.batch_size",
                format!(
                    "{} is not an even number of at least 2 (half real, half negative)",
                    self.batch_size
                ),
            );
        }
        for (key, v) in [
            ("critic.lr", self.lr),
            ("critic.min_lr_ratio", self.min_lr_ratio),
            ("critic.weight_decay", self.weight_decay),
            ("critic.grad_clip", self.grad_clip),
        ] {
            let positive = key == "critic.lr";
            if !v.is_finite() || v < 0.0 || (positive && v == 0.0) {
                let want = if positive { "above 0" } else { ">= 0" };
                return bad(key, format!("{v} is not a finite value {want}"));
            }
        }
        if self.eval_every == 0 {
            return bad("critic.eval_every", "must be at least 1".into());
        }
        if self.max_instruction_tokens < 2 {
            return bad("critic.max_instruction_tokens", "must be at least 2".into());
        }
        let mut total = 0.0;
        for (name, &w) in &self.negatives {
            if crate::critic::NegativeKind::parse(name).is_none() {
                return bad(
                    &format!("critic.negatives.{name}"),
                    format!(
                        "no such kind (kinds: {})",
                        crate::critic::NegativeKind::ALL
                            .map(|k| k.name())
                            .join(", ")
                    ),
                );
            }
            if !w.is_finite() || w < 0.0 {
                return bad(
                    &format!("critic.negatives.{name}"),
                    format!("{w} is not a weight >= 0"),
                );
            }
            if name != "generated" || !self.generated.is_empty() {
                total += w;
            }
        }
        if total <= 0.0 {
            return bad(
                "critic.negatives",
                "no kind with a weight above 0 (generated counts only with critic.generated)"
                    .into(),
            );
        }
        Ok(())
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    pub dataset: DatasetKind,
    /// Data root laid out like `../shared/data` (`AIGEN_DATA` when absent); unused for `demo`.
    #[serde(default)]
    pub root: Option<PathBuf>,
    /// Training and validation files relative to the root (defaults per dataset).
    #[serde(default)]
    pub train: Option<String>,
    #[serde(default)]
    pub val: Option<String>,
    /// Seed of the demo world.
    #[serde(default)]
    pub demo_seed: u64,
    /// Precomputed panorama features (TSV, HDF5, safetensors), required when `prefix.use_visual`.
    #[serde(default)]
    pub features: Option<PathBuf>,
    /// Cap on validation items a speaker decodes at each evaluation (0 = all). The critic's
    /// evaluations decode nothing and score every validation item.
    pub val_limit: usize,
    /// What model selection (early stopping, the best checkpoint) is judged on.
    #[serde(default)]
    pub selection: Selection,
    /// The form of the instructions the speaker learns to write. Left out of a written
    /// configuration while it is `as_written`.
    #[serde(default, skip_serializing_if = "InstructionText::is_as_written")]
    pub text: InstructionText,
}

/// How training instructions are given to the speaker.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InstructionText {
    /// As the annotators wrote them (line breaks and outer spaces cleaned).
    #[default]
    AsWritten,
    /// As coco-caption tokens (lower case, no punctuation): the form a critic reads, so a
    /// speaker trained on it can face that critic as its discriminator
    /// (`adversarial.critic`). Metrics tokenize this way anyway.
    Coco,
}

impl InstructionText {
    fn is_as_written(&self) -> bool {
        *self == InstructionText::AsWritten
    }
}

/// Where a model is chosen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// The `data.val` file (by default the dataset's `val_seen`: paths in the training scans).
    #[default]
    Val,
    /// The training file's records in the held-out selection scans
    /// (`aigen_data::selection::SELECTION_SCANS`; the demo world holds out its first training
    /// building by the same rule), which then leave training: unseen environments.
    HeldoutScans,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "snake_case")]
pub enum TokenizerConfig {
    /// GPT-2's byte-level BPE from `<dir>/vocab.json` + `merges.txt` (default
    /// `$AIGEN_MODELS/gpt2-tokenizer`).
    Gpt2 {
        #[serde(default)]
        dir: Option<PathBuf>,
    },
    /// A byte-level BPE trained on the training instructions (and object names).
    Bpe {
        vocab_size: usize,
        min_frequency: u64,
    },
    /// A Hugging Face `tokenizer.json` as it is (e.g. MiniLM's WordPiece: a critic with
    /// `discriminator.init_from` that directory then starts from its word embeddings too).
    Pretrained { path: PathBuf },
}

/// `generator.copy_unit`: the copy head's [`aigen_model::copy::CopyUnit`], named without the
/// separator token (the trainer takes it from the tokenizer).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CopyUnitKey {
    #[default]
    Piece,
    Name,
}

impl CopyUnitKey {
    pub fn is_piece(&self) -> bool {
        matches!(self, CopyUnitKey::Piece)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeneratorSize {
    pub layers: i64,
    pub hidden: i64,
    pub heads: i64,
    pub positions: i64,
    pub dropout: f64,
    /// A pointer-generator head that copies object names from the prompt
    /// (`aigen_model::copy`); recorded in the model directory.
    #[serde(default)]
    pub copy: bool,
    /// What the copy head points at: `piece` (any object token, the default and the first
    /// speakers' unit) or `name` (a whole object name of the prompt, written whole: no partial
    /// or looping copies). `name` needs `copy = true`.
    #[serde(default, skip_serializing_if = "CopyUnitKey::is_piece")]
    pub copy_unit: CopyUnitKey,
    /// Start the language model from a Hugging Face GPT-2 directory (`config.json`,
    /// `GPT2LMHeadModel` `model.safetensors`, `tokenizer.json`; the paper fine-tunes `gpt2`):
    /// its sizes replace `layers`/`hidden`/`heads`/`positions` and its tokenizer replaces
    /// `[tokenizer]`; the prefix module starts fresh. Only a fresh run reads it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<PathBuf>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiscriminatorSize {
    pub layers: i64,
    pub hidden: i64,
    pub heads: i64,
    pub intermediate: i64,
    pub positions: i64,
    pub dropout: f64,
    /// Initialise the encoder layers from a pretrained BERT directory (e.g. MiniLM); its sizes
    /// then replace the ones above.
    #[serde(default)]
    pub init_from: Option<PathBuf>,
    /// With `init_from`: keep only the checkpoint's first N encoder layers (a smaller critic
    /// that still starts pretrained); absent keeps them all.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_layers: Option<i64>,
    /// Mean pooling over `all` positions (prefix + instruction, the original) or `text` only,
    /// so that a short fake's few positions are not averaged with the prefix.
    #[serde(default)]
    pub pooling: Pooling,
    /// Minibatch-discrimination kernels (0 = off): D sees how alike the batch's items are.
    #[serde(default)]
    pub minibatch_features: i64,
    /// Match cues (`aigen critic train`): each instruction token is told whether it is a token
    /// of the trajectory's object names or of the goal's name.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub match_cues: bool,
}

/// Learning-rate schedule: linear warm-up, then `decay` to `min_lr_ratio * lr` at `steps`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Decay {
    Constant,
    Linear,
    Cosine,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MleConfig {
    pub steps: u64,
    pub batch_size: usize,
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
    pub warmup_steps: u64,
    pub decay: Decay,
    pub min_lr_ratio: f64,
    /// Global gradient-norm clip (0 = off).
    pub grad_clip: f64,
    /// Longest instruction (tokens + EOS); longer ones are an error naming them.
    pub max_instruction_tokens: usize,
    /// Stop when validation CIDEr has not improved for this many evaluations (0 = never).
    pub early_stopping_patience: usize,
    /// Label smoothing of the teacher-forced cross-entropy (0 = off).
    #[serde(default)]
    pub label_smoothing: f64,
    /// Chance per training example of renaming one prompt object that the instruction names to
    /// another name of the prompts' object vocabulary, in the prompt and the instruction alike:
    /// copying the prompt pays, reciting a scan's objects does not.
    #[serde(default)]
    pub object_substitution: f64,
    /// Chance to drop each prompt object the instruction does not name (never the known goal).
    #[serde(default)]
    pub object_dropout: f64,
    /// Weight of token-level unlikelihood (Welleck et al., ICLR 2020) beside the cross-entropy:
    /// at each position, `-sum log(1 - p(c))` over the instruction's earlier tokens `c` other
    /// than the target, so repeating what was already written costs (0 = off; absent from the
    /// file when 0, so runs from before it read and write back unchanged).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub unlikelihood: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdversarialConfig {
    pub enabled: bool,
    pub steps: u64,
    pub batch_size: usize,
    pub lr_generator: f64,
    pub lr_discriminator: f64,
    /// Discriminator-only steps before the generator joins.
    pub discriminator_warmup_steps: u64,
    /// Discriminator updates per generator update.
    pub d_steps_per_g_step: u64,
    /// Gumbel temperature, annealed linearly from start to end over the stage.
    pub gumbel_temperature_start: f64,
    pub gumbel_temperature_end: f64,
    pub straight_through: bool,
    /// Weight of the cross-entropy term kept in `L_G = -log D(G(x), x) + lambda * CE`.
    pub lambda_ce: f64,
    /// Weight of the adversarial term in `L_G` (0 = the CE-only control: the same steps,
    /// batches and optimiser with no signal from D).
    #[serde(default = "one")]
    pub lambda_adv: f64,
    /// Longest generated rollout (tokens, EOS included).
    pub max_rollout_tokens: usize,
    pub grad_clip: f64,
    /// Start the stage from this trained model directory (generator weights and tokenizer;
    /// `mle.steps` must be 0), so a variant costs the adversarial steps only.
    #[serde(default)]
    pub init_from: Option<PathBuf>,
    /// Evaluate every N adversarial steps (0 = `eval.every`); the stage also evaluates its
    /// starting point, so every curve begins at the MLE model.
    #[serde(default)]
    pub eval_every: u64,
    /// Dropout in the generator's differentiable rollout (MLE never saw its own soft history
    /// with dropout; off keeps the rollout the model that is evaluated).
    #[serde(default = "yes")]
    pub rollout_dropout: bool,
    /// Keep fakes that hit `max_rollout_tokens` without EOS, and reals longer than it, out of
    /// both losses, so length cannot separate them.
    #[serde(default)]
    pub exclude_capped: bool,
    /// `[low, high]` discriminator accuracy on the step's batch: above `high` its update is
    /// skipped, below `low` it gets up to `d_extra_updates` more on the same batch.
    #[serde(default = "full_band")]
    pub d_accuracy_band: [f64; 2],
    #[serde(default = "two")]
    pub d_extra_updates: u64,
    /// Linear warm-up of the generator's learning rate over its first N updates (0 = none).
    #[serde(default)]
    pub lr_generator_warmup_steps: u64,
    /// Adam beta1 of both optimisers in this stage (default: `mle.beta1`; GANs often use 0.5).
    #[serde(default)]
    pub adam_beta1: Option<f64>,
    /// Target of real instructions in `L_D` (one-sided label smoothing below 1).
    #[serde(default = "one")]
    pub real_label: f64,
    /// Weight in `L_D` of mismatched pairs: another trajectory's real instruction labelled
    /// fake, so D must judge whether an instruction matches its trajectory (0 = off).
    #[serde(default)]
    pub mismatched_negatives: f64,
    /// Weight in `L_G` of `|mean pooled D features (real) - (fake)|^2` (0 = off).
    #[serde(default)]
    pub feature_matching: f64,
    /// Rollouts per trajectory in each step (with minibatch features, D sees their spread).
    #[serde(default = "one_usize")]
    pub samples_per_item: usize,
    /// `standard` (`L_D = -log(1-D(fake)) - log D(real)`, the paper's) or `relativistic`
    /// (RSGAN: `-log sigmoid(z_real - z_fake)` and its mirror for G).
    #[serde(default)]
    pub loss: AdversarialLoss,
    /// The rollout samples from `softmax(logits / rollout_temperature)` before the Gumbel
    /// relaxation (below 1 sharpens toward the greedy decoder that is evaluated).
    #[serde(default = "one")]
    pub rollout_temperature: f64,
    /// Start the discriminator from this critic directory (`aigen critic train`'s `best/`):
    /// its encoder, head and match cues, reading this run's prompts and tokens (same
    /// tokenizer, same `[prefix]`, `data.text = "coco"`). Left out of a written configuration
    /// while unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub critic: Option<PathBuf>,
}

/// The adversarial objective.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AdversarialLoss {
    #[default]
    Standard,
    Relativistic,
}

fn yes() -> bool {
    true
}
fn one() -> f64 {
    1.0
}
fn one_usize() -> usize {
    1
}
fn two() -> u64 {
    2
}
fn full_band() -> [f64; 2] {
    [0.0, 1.0]
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// Evaluate (greedy-decode the validation split and score it) every N steps of each stage.
    pub every: u64,
    pub max_new_tokens: usize,
    /// Validation decoding bans repeating any n-gram of this length (0 = off), as `aigen
    /// generate` does by default: greedy decoding of long prompts otherwise loops on object
    /// names, and model selection should see the decoder users run.
    #[serde(default = "default_no_repeat_ngram")]
    pub no_repeat_ngram: usize,
    pub batch_size: usize,
    /// Checkpoint every N steps (and at each evaluation and at the end).
    pub checkpoint_every: u64,
    /// Optional `meteor-1.5.jar` (found automatically where pycocoevalcap is installed).
    #[serde(default)]
    pub meteor_jar: Option<PathBuf>,
    pub meteor: bool,
}

fn default_no_repeat_ngram() -> usize {
    3
}

/// A configuration that TOML files layer over named presets (the speaker's and the follower's
/// trainers, `aigen critic train`).
pub trait Layered: Serialize + serde::de::DeserializeOwned {
    const NAMES: &'static [&'static str];
    fn named(name: &str) -> Option<Self>;
}

/// The one loader of every trainer's configuration: `preset = "..."` (optional) gives the
/// starting values and every other key of `text` (the file at `path`) overrides them; `check`
/// sees the file's own table first (retired keys). One error format: a TOML syntax error gives
/// its line and column, unknown keys and wrong types name the key.
pub fn parse_layered<T: Layered>(
    path: &Path,
    text: &str,
    check: impl FnOnce(&toml::Table) -> Result<()>,
) -> Result<T> {
    let cfg_err = |key: String, message: String| TrainError::Config {
        path: path.to_owned(),
        key,
        message,
    };
    let user: toml::Table = toml::from_str(text).map_err(|e| {
        let at = e.span().map_or(String::new(), |span| {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            format!("line {line}, column {column}: ")
        });
        cfg_err("<file>".into(), format!("{at}{}", e.message()))
    })?;
    check(&user)?;
    let merged = match user.get("preset") {
        Some(toml::Value::String(name)) => {
            let preset = T::named(name).ok_or_else(|| {
                cfg_err(
                    "preset".into(),
                    format!("unknown preset `{name}` (one of {})", T::NAMES.join(", ")),
                )
            })?;
            let mut base = toml::Table::try_from(&preset)
                .map_err(|e| cfg_err("preset".into(), e.to_string()))?;
            merge(&mut base, user);
            base
        }
        Some(_) => return Err(cfg_err("preset".into(), "expected a string".into())),
        None => user,
    };
    serde_path_to_error::deserialize(toml::Value::Table(merged))
        .map_err(|e| cfg_err(e.path().to_string(), e.into_inner().to_string()))
}

impl Layered for TrainConfig {
    const NAMES: &'static [&'static str] = &TrainConfig::PRESETS;
    fn named(name: &str) -> Option<Self> {
        Self::preset(name)
    }
}

impl TrainConfig {
    /// The named preset.
    pub fn preset(name: &str) -> Option<TrainConfig> {
        let base = Self::paper_preset(name);
        match name {
            // The paper fine-tunes GPT-2: `generator.init_from = "<HF gpt2 dir>"` on this preset
            // (weights cannot ship here, so the preset itself starts from random weights).
            "paper" => Some(base),
            "cpu" => Some(Self::cpu_preset(base)),
            "demo" => Some(Self::demo_preset(base)),
            _ => None,
        }
    }

    /// The paper's sizes and optimiser (GPT-2 12 x 768, BERT 12 x 768 x 3072, Adam 2e-4,
    /// batch 6), recorded under the preset `name`; the other presets start from it.
    fn paper_preset(name: &str) -> TrainConfig {
        TrainConfig {
            preset: Some(name.to_owned()),
            seed: 0,
            device: "cpu".into(),
            threads: 0,
            data: DataConfig {
                dataset: DatasetKind::Reverie,
                root: None,
                train: None,
                val: None,
                demo_seed: 7,
                features: None,
                val_limit: 0,
                selection: Selection::Val,
                text: InstructionText::AsWritten,
            },
            tokenizer: TokenizerConfig::Gpt2 { dir: None },
            generator: GeneratorSize {
                layers: 12,
                hidden: 768,
                heads: 12,
                positions: 1024,
                dropout: 0.1,
                copy: false,
                copy_unit: CopyUnitKey::Piece,
                init_from: None,
            },
            discriminator: DiscriminatorSize {
                layers: 12,
                hidden: 768,
                heads: 12,
                intermediate: 3072,
                positions: 512,
                dropout: 0.1,
                init_from: None,
                init_layers: None,
                pooling: Pooling::All,
                minibatch_features: 0,
                match_cues: false,
            },
            prefix: PrefixOptions {
                use_visual: false,
                use_objects: true,
                use_geometry: true,
                objects: ObjectMode::Both,
                setting: Setting::KnownGoal,
                max_objects: 24,
            },
            mle: MleConfig {
                steps: 20_000,
                batch_size: 6,
                lr: 2e-4,
                beta1: 0.9,
                beta2: 0.999,
                eps: 1e-8,
                weight_decay: 0.0,
                warmup_steps: 500,
                decay: Decay::Linear,
                min_lr_ratio: 0.1,
                grad_clip: 1.0,
                max_instruction_tokens: 256,
                early_stopping_patience: 0,
                label_smoothing: 0.0,
                object_substitution: 0.0,
                object_dropout: 0.0,
                unlikelihood: 0.0,
            },
            adversarial: AdversarialConfig {
                enabled: true,
                steps: 2_000,
                batch_size: 6,
                lr_generator: 2e-5,
                lr_discriminator: 2e-4,
                discriminator_warmup_steps: 200,
                d_steps_per_g_step: 1,
                gumbel_temperature_start: 1.0,
                gumbel_temperature_end: 0.5,
                straight_through: false,
                lambda_ce: 1.0,
                lambda_adv: 1.0,
                max_rollout_tokens: 48,
                grad_clip: 1.0,
                init_from: None,
                eval_every: 0,
                rollout_dropout: true,
                exclude_capped: false,
                d_accuracy_band: full_band(),
                d_extra_updates: 2,
                lr_generator_warmup_steps: 0,
                adam_beta1: None,
                real_label: 1.0,
                mismatched_negatives: 0.0,
                feature_matching: 0.0,
                samples_per_item: 1,
                loss: AdversarialLoss::Standard,
                rollout_temperature: 1.0,
                critic: None,
            },
            critic: CriticSettings::default(),
            eval: EvalConfig {
                every: 1_000,
                max_new_tokens: 60,
                no_repeat_ngram: default_no_repeat_ngram(),
                batch_size: 32,
                checkpoint_every: 1_000,
                meteor_jar: None,
                meteor: true,
            },
        }
    }

    /// A model this 2-core CPU trains in hours: GPT-2 4 x 256, a 2,000-token BPE.
    fn cpu_preset(base: TrainConfig) -> TrainConfig {
        TrainConfig {
            tokenizer: TokenizerConfig::Bpe {
                vocab_size: 2_000,
                min_frequency: 2,
            },
            generator: GeneratorSize {
                layers: 4,
                hidden: 256,
                heads: 4,
                positions: 256,
                dropout: 0.1,
                copy: false,
                copy_unit: CopyUnitKey::Piece,
                init_from: None,
            },
            discriminator: DiscriminatorSize {
                layers: 2,
                hidden: 256,
                heads: 4,
                intermediate: 1024,
                positions: 256,
                dropout: 0.1,
                ..base.discriminator.clone()
            },
            mle: MleConfig {
                steps: 6_000,
                batch_size: 32,
                lr: 1e-3,
                warmup_steps: 300,
                max_instruction_tokens: 128,
                ..base.mle.clone()
            },
            adversarial: AdversarialConfig {
                steps: 300,
                batch_size: 16,
                lr_generator: 1e-4,
                lr_discriminator: 5e-4,
                discriminator_warmup_steps: 50,
                max_rollout_tokens: 32,
                ..base.adversarial.clone()
            },
            critic: CriticSettings::default(),
            eval: EvalConfig {
                every: 1_000,
                checkpoint_every: 500,
                ..base.eval.clone()
            },
            ..base.clone()
        }
    }

    /// The demo world at toy sizes, for the quickstart and the tests (seconds).
    fn demo_preset(base: TrainConfig) -> TrainConfig {
        TrainConfig {
            data: DataConfig {
                dataset: DatasetKind::Demo,
                val_limit: 48,
                ..base.data.clone()
            },
            tokenizer: TokenizerConfig::Bpe {
                vocab_size: 400,
                min_frequency: 2,
            },
            generator: GeneratorSize {
                layers: 2,
                hidden: 64,
                heads: 2,
                positions: 128,
                dropout: 0.0,
                copy: false,
                copy_unit: CopyUnitKey::Piece,
                init_from: None,
            },
            discriminator: DiscriminatorSize {
                layers: 1,
                hidden: 64,
                heads: 2,
                intermediate: 128,
                positions: 128,
                dropout: 0.0,
                ..base.discriminator.clone()
            },
            prefix: PrefixOptions {
                max_objects: 12,
                ..base.prefix.clone()
            },
            mle: MleConfig {
                steps: 400,
                batch_size: 16,
                lr: 3e-3,
                warmup_steps: 20,
                max_instruction_tokens: 64,
                ..base.mle.clone()
            },
            adversarial: AdversarialConfig {
                steps: 30,
                batch_size: 8,
                lr_generator: 1e-4,
                lr_discriminator: 1e-3,
                discriminator_warmup_steps: 10,
                max_rollout_tokens: 24,
                ..base.adversarial.clone()
            },
            critic: CriticSettings::default(),
            eval: EvalConfig {
                every: 200,
                max_new_tokens: 32,
                batch_size: 48,
                checkpoint_every: 100,
                meteor: false,
                ..base.eval.clone()
            },
            ..base.clone()
        }
    }

    pub const PRESETS: [&'static str; 3] = ["paper", "cpu", "demo"];

    /// Reads a TOML file: `preset = "..."` (optional) gives the starting values, every other
    /// key overrides them. Unknown keys, wrong types and bad values are errors naming the key.
    pub fn from_toml_file(path: &Path) -> Result<TrainConfig> {
        let text = std::fs::read_to_string(path).map_err(TrainError::io(path))?;
        Self::from_toml_str(path, &text)
    }

    pub fn from_toml_str(path: &Path, text: &str) -> Result<TrainConfig> {
        let config: TrainConfig = parse_layered(path, text, |user| {
            if let Some(toml::Value::Table(prefix)) = user.get("prefix") {
                if prefix.contains_key("target_first") {
                    return config_error(
                        path,
                        "prefix.target_first",
                        "replaced by prefix.setting: \"known_goal\" (target_first = true) or \"benchmark\" (target_first = false)",
                    );
                }
            }
            Ok(())
        })?;
        config.validate(path)?;
        Ok(config)
    }

    /// Range checks that serde cannot express, then the rules between keys.
    pub fn validate(&self, path: &Path) -> Result<()> {
        self.validate_values(path)?;
        self.validate_combinations(path)
    }

    /// Each key's own range.
    fn validate_values(&self, path: &Path) -> Result<()> {
        let bad = |key: &str, message: &str| config_error(path, key, message);
        for (key, positions) in [
            ("generator.positions", self.generator.positions),
            ("discriminator.positions", self.discriminator.positions),
        ] {
            let text = self.mle.max_instruction_tokens as i64;
            // Not a full check (prompts vary by item; the trainer checks those before the run
            // directory exists), but it names the key for the clear mistakes.
            if positions < text {
                return bad(
                    key,
                    &format!(
                        "{positions} positions cannot hold an instruction of up to \
                         mle.max_instruction_tokens = {text} tokens, let alone a prompt"
                    ),
                );
            }
        }
        if self.generator.hidden % self.generator.heads != 0 {
            return bad("generator.hidden", "must be a multiple of generator.heads");
        }
        if self.discriminator.hidden % self.discriminator.heads != 0 {
            return bad(
                "discriminator.hidden",
                "must be a multiple of discriminator.heads",
            );
        }
        for (key, size) in [
            ("mle.batch_size", self.mle.batch_size),
            ("adversarial.batch_size", self.adversarial.batch_size),
            ("eval.batch_size", self.eval.batch_size),
            (
                "adversarial.samples_per_item",
                self.adversarial.samples_per_item,
            ),
            (
                "adversarial.max_rollout_tokens",
                self.adversarial.max_rollout_tokens,
            ),
        ] {
            if size == 0 {
                return bad(key, "must be at least 1");
            }
        }
        let a = &self.adversarial;
        for (key, value) in [
            ("mle.lr", self.mle.lr),
            ("adversarial.lr_generator", a.lr_generator),
            ("adversarial.lr_discriminator", a.lr_discriminator),
            (
                "adversarial.gumbel_temperature_start",
                a.gumbel_temperature_start,
            ),
            (
                "adversarial.gumbel_temperature_end",
                a.gumbel_temperature_end,
            ),
            ("adversarial.rollout_temperature", a.rollout_temperature),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return bad(key, &format!("must be a positive number, not {value}"));
            }
        }
        for (key, value) in [
            ("adversarial.lambda_ce", a.lambda_ce),
            ("adversarial.lambda_adv", a.lambda_adv),
            ("adversarial.mismatched_negatives", a.mismatched_negatives),
            ("adversarial.feature_matching", a.feature_matching),
            ("adversarial.grad_clip", a.grad_clip),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return bad(key, &format!("must be a number >= 0, not {value}"));
            }
        }
        if !(a.real_label.is_finite() && a.real_label > 0.5 && a.real_label <= 1.0) {
            return bad("adversarial.real_label", "must be in (0.5, 1]");
        }
        if let Some(b1) = a.adam_beta1 {
            if !(0.0..1.0).contains(&b1) {
                return bad("adversarial.adam_beta1", "must be in [0, 1)");
            }
        }
        let [lo, hi] = a.d_accuracy_band;
        if !(0.0 <= lo && lo <= hi && hi <= 1.0) {
            return bad(
                "adversarial.d_accuracy_band",
                "must be [low, high] with 0 <= low <= high <= 1",
            );
        }
        for (key, value) in [
            ("mle.label_smoothing", self.mle.label_smoothing),
            ("mle.object_substitution", self.mle.object_substitution),
            ("mle.object_dropout", self.mle.object_dropout),
        ] {
            if !(value.is_finite() && (0.0..1.0).contains(&value)) {
                return bad(key, &format!("must be in [0, 1), not {value}"));
            }
        }
        let ul = self.mle.unlikelihood;
        if !(ul.is_finite() && ul >= 0.0) {
            return bad(
                "mle.unlikelihood",
                &format!("must be a number of at least 0, not {ul}"),
            );
        }
        if self.discriminator.minibatch_features < 0 {
            return bad("discriminator.minibatch_features", "must be >= 0");
        }
        if let Some(n) = self.discriminator.init_layers {
            if n < 1 {
                return bad("discriminator.init_layers", "must be >= 1");
            }
            if self.discriminator.init_from.is_none() {
                return bad(
                    "discriminator.init_layers",
                    "keeps the first layers of discriminator.init_from: give that too",
                );
            }
        }
        self.critic.validate(path)
    }

    /// What keys require of each other (stages, starts, inputs, device).
    fn validate_combinations(&self, path: &Path) -> Result<()> {
        let bad = |key: &str, message: &str| config_error(path, key, message);
        let a = &self.adversarial;
        if !self.generator.copy_unit.is_piece() && !self.generator.copy {
            return bad(
                "generator.copy_unit",
                "\"name\" is what the copy head points at: needs generator.copy = true",
            );
        }
        if self.generator.init_from.is_some() && a.init_from.is_some() {
            return bad(
                "generator.init_from",
                "conflicts with adversarial.init_from, whose model brings its own generator",
            );
        }
        if a.init_from.is_some() && self.mle.steps > 0 {
            return bad(
                "adversarial.init_from",
                "starts from a trained model: set mle.steps = 0",
            );
        }
        if a.init_from.is_some() && !(a.enabled && a.steps > 0) {
            return bad(
                "adversarial.init_from",
                "needs adversarial.enabled = true and adversarial.steps > 0",
            );
        }
        if let Some(dir) = &a.critic {
            if !(a.enabled && a.steps > 0) {
                return bad(
                    "adversarial.critic",
                    "is the adversarial stage's discriminator: needs adversarial.enabled = true and adversarial.steps > 0",
                );
            }
            if self.discriminator.init_from.is_some() {
                return bad(
                    "adversarial.critic",
                    "conflicts with discriminator.init_from: the critic brings its own encoder",
                );
            }
            if self.data.text != InstructionText::Coco {
                return bad(
                    "adversarial.critic",
                    &format!(
                        "{} reads coco-caption tokens: the speaker facing it must write them (data.text = \"coco\")",
                        dir.display()
                    ),
                );
            }
        }
        if self.mle.steps == 0 && a.init_from.is_none() {
            return bad(
                "mle.steps",
                "0 would train from random weights: give adversarial.init_from = \"<model dir>\" or steps > 0",
            );
        }
        if self.eval.every == 0 || self.eval.checkpoint_every == 0 {
            return bad("eval.every", "must be at least 1");
        }
        if self.adversarial.d_steps_per_g_step == 0 {
            return bad("adversarial.d_steps_per_g_step", "must be at least 1");
        }
        if self.prefix.use_visual && self.data.features.is_none() {
            return bad(
                "data.features",
                "prefix.use_visual needs a feature file (or set prefix.use_visual = false)",
            );
        }
        if !self.prefix.use_visual && !self.prefix.use_objects && !self.prefix.use_geometry {
            return bad(
                "prefix",
                "at least one of use_visual, use_objects, use_geometry must be on",
            );
        }
        if let Err(aigen_model::ModelError::Config { message, .. }) =
            aigen_model::device::parse_device(&self.device)
        {
            return bad("device", &message);
        }
        Ok(())
    }

    /// The resolved configuration as TOML (saved in the run directory).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("configs serialise to TOML")
    }

    /// The configured device, checked against what this libtorch can use.
    pub fn tch_device(&self) -> Result<tch::Device> {
        Ok(aigen_model::device::open_device(&self.device)?)
    }
}

/// The first key (dotted, in file order) whose value differs between two resolved
/// configurations, with both values: what `--resume` reports when the configuration changed.
pub fn first_difference(old_toml: &str, new_toml: &str) -> Option<(String, String, String)> {
    fn walk(prefix: &str, a: &toml::Table, b: &toml::Table) -> Option<(String, String, String)> {
        let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
        for k in keys {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match (a.get(k), b.get(k)) {
                (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => {
                    if let Some(d) = walk(&key, x, y) {
                        return Some(d);
                    }
                }
                (x, y) if x != y => {
                    let show =
                        |v: Option<&toml::Value>| v.map_or("(absent)".into(), |v| v.to_string());
                    return Some((key, show(x), show(y)));
                }
                _ => {}
            }
        }
        None
    }
    let a: toml::Table = toml::from_str(old_toml).ok()?;
    let b: toml::Table = toml::from_str(new_toml).ok()?;
    walk("", &a, &b)
}

/// Deep merge: tables merge key by key, everything else is replaced. A table that names
/// another `kind` than the preset's (`[tokenizer] kind = "gpt2"` over a BPE preset) replaces
/// it whole: the preset's keys belong to its kind, and the user never wrote them.
pub(crate) fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o))
                if o.get("kind").is_none_or(|kind| b.get("kind") == Some(kind)) =>
            {
                merge(b, o)
            }
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// A configuration error naming the file and the key.
fn config_error(path: &Path, key: &str, message: &str) -> Result<()> {
    Err(TrainError::Config {
        path: path.to_owned(),
        key: key.into(),
        message: message.into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<TrainConfig> {
        TrainConfig::from_toml_str(Path::new("t.toml"), text)
    }

    #[test]
    fn presets_round_trip_and_override() {
        for name in TrainConfig::PRESETS {
            let p = TrainConfig::preset(name).unwrap();
            let again = parse(&p.to_toml()).unwrap();
            assert_eq!(p, again, "{name}");
        }
        let c = parse("preset = \"cpu\"\nseed = 3\n[mle]\nsteps = 10\n").unwrap();
        assert_eq!((c.seed, c.mle.steps, c.mle.batch_size), (3, 10, 32));
        let paper = TrainConfig::preset("paper").unwrap();
        assert_eq!(
            (
                paper.generator.layers,
                paper.generator.hidden,
                paper.generator.heads
            ),
            (12, 768, 12)
        );
        assert_eq!(
            (
                paper.discriminator.layers,
                paper.discriminator.hidden,
                paper.discriminator.intermediate
            ),
            (12, 768, 3072)
        );
        assert_eq!(
            (paper.mle.lr, paper.mle.batch_size, paper.mle.weight_decay),
            (2e-4, 6, 0.0)
        );
    }

    #[test]
    fn errors_name_the_key() {
        let e = parse("preset = \"demo\"\n[mle]\nstepz = 10\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("t.toml") && e.contains("stepz"), "{e}");
        let e = parse("preset = \"demo\"\n[mle]\nsteps = \"many\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`mle.steps`"), "{e}");
        let e = parse("preset = \"nope\"\n").unwrap_err().to_string();
        assert!(e.contains("unknown preset"), "{e}");
        let e = parse("preset = \"demo\"\n[generator]\nheads = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("generator.hidden"), "{e}");
        let e = parse("preset = \"demo\"\n[prefix]\ntarget_first = false\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("prefix.target_first") && e.contains("benchmark"),
            "{e}"
        );
        let e = parse("preset = \"demo\"\n[prefix]\nsetting = \"paper\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("prefix.setting"), "{e}");
        let c = parse("preset = \"cpu\"\n[prefix]\nsetting = \"benchmark\"\n").unwrap();
        assert_eq!(c.prefix.setting, Setting::Benchmark);
        for (section, line, key) in [
            (
                "adversarial",
                "gumbel_temperature_end = 0.0",
                "adversarial.gumbel_temperature_end",
            ),
            (
                "adversarial",
                "lr_discriminator = -1.0",
                "adversarial.lr_discriminator",
            ),
            (
                "adversarial",
                "rollout_temperature = nan",
                "adversarial.rollout_temperature",
            ),
            ("adversarial", "real_label = 0.3", "adversarial.real_label"),
            ("adversarial", "adam_beta1 = 1.0", "adversarial.adam_beta1"),
            (
                "adversarial",
                "d_accuracy_band = [0.9, 0.5]",
                "adversarial.d_accuracy_band",
            ),
            (
                "adversarial",
                "mismatched_negatives = -1.0",
                "adversarial.mismatched_negatives",
            ),
            (
                "adversarial",
                "feature_matching = inf",
                "adversarial.feature_matching",
            ),
            (
                "adversarial",
                "samples_per_item = 0",
                "adversarial.samples_per_item",
            ),
            (
                "adversarial",
                "max_rollout_tokens = 0",
                "adversarial.max_rollout_tokens",
            ),
            ("adversarial", "loss = \"wasserstein\"", "adversarial.loss"),
            ("adversarial", "init_from = \"m\"", "adversarial.init_from"),
            ("adversarial", "critic = \"c\"", "adversarial.critic"),
            ("data", "text = \"lower\"", "data.text"),
            (
                "discriminator",
                "minibatch_features = -2",
                "discriminator.minibatch_features",
            ),
            (
                "discriminator",
                "pooling = \"max\"",
                "discriminator.pooling",
            ),
            (
                "discriminator",
                "init_layers = 0",
                "discriminator.init_layers",
            ),
            (
                "discriminator",
                "init_layers = 2",
                "discriminator.init_layers",
            ),
            ("mle", "steps = 0", "mle.steps"),
            ("generator", "positions = 8", "generator.positions"),
            ("discriminator", "positions = 8", "discriminator.positions"),
            ("mle", "lr = nan", "mle.lr"),
        ] {
            let e = parse(&format!("preset = \"demo\"\n[{section}]\n{line}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(key), "{line}: {e}");
        }
        let c = parse("preset = \"demo\"\n[mle]\nsteps = 0\n[adversarial]\ninit_from = \"m\"\nstraight_through = true\nd_accuracy_band = [0.6, 0.9]\nloss = \"relativistic\"\n[discriminator]\npooling = \"text\"\n").unwrap();
        assert_eq!(c.adversarial.loss, AdversarialLoss::Relativistic);
        assert_eq!(c.discriminator.pooling, Pooling::Text);
        let old = TrainConfig::preset("demo").unwrap().to_toml();
        let mut new = TrainConfig::preset("demo").unwrap();
        new.adversarial.lr_generator = 0.5;
        let (key, was, now) = first_difference(&old, &new.to_toml()).unwrap();
        assert_eq!(
            (key.as_str(), was.as_str(), now.as_str()),
            ("adversarial.lr_generator", "0.0001", "0.5")
        );
        assert!(first_difference(&old, &old).is_none());
        // A syntax error says where; another tokenizer kind replaces the preset's table.
        let e = parse("preset = \"demo\"\n[mle]\nsteps = = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 3, column"), "{e}");
        let c = parse("preset = \"cpu\"\n[tokenizer]\nkind = \"gpt2\"\n").unwrap();
        assert_eq!(c.tokenizer, TokenizerConfig::Gpt2 { dir: None });
        let c = parse("preset = \"cpu\"\n[tokenizer]\nvocab_size = 900\n").unwrap();
        assert!(matches!(
            c.tokenizer,
            TokenizerConfig::Bpe {
                vocab_size: 900,
                min_frequency: 2
            }
        ));
        let e = parse("preset = \"demo\"\ndevice = \"cuda:x\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`device`") && e.contains("cuda:x"), "{e}");
        // Configurations written before these keys existed keep their old meaning.
        let old = parse("preset = \"demo\"\n").unwrap().adversarial;
        assert!(old.rollout_dropout && !old.exclude_capped && old.samples_per_item == 1);
        let e = parse("preset = \"demo\"\n[prefix]\nuse_visual = true\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("data.features"), "{e}");
    }
}
