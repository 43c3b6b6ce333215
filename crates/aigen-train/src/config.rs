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
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DatasetKind {
    /// The embedded synthetic demo world (generated from `demo_seed`, nothing to read).
    Demo,
    R2r,
    Reverie,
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
    /// Cap on validation items decoded at each evaluation (0 = all).
    pub val_limit: usize,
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
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeneratorSize {
    pub layers: i64,
    pub hidden: i64,
    pub heads: i64,
    pub positions: i64,
    pub dropout: f64,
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
}

/// Which object names enter the prompt.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectMode {
    /// Objects visible in each step's frontal view, in step order.
    PerStep,
    /// Objects visible anywhere in the final viewpoint's panorama.
    Final,
    /// Per-step objects, then the final panorama's.
    Both,
}

/// The two tasks a REVERIE speaker can be trained for; every REVERIE number names one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Setting {
    /// The paper's task: the target is not given. The prompt lists what a detector would: the
    /// final panorama's objects, nearest the final heading first (ties: larger box, then name),
    /// then each step's frontal-view objects; nothing in that order depends on which object is
    /// the target.
    Benchmark,
    /// Augmentation (HM3D-AutoVLN's sampled paths): the goal object is known and its name goes
    /// first, then the per-step and final-panorama objects.
    KnownGoal,
}

impl Setting {
    pub fn name(self) -> &'static str {
        match self {
            Setting::Benchmark => "benchmark",
            Setting::KnownGoal => "known_goal",
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrefixOptions {
    pub use_visual: bool,
    pub use_objects: bool,
    pub use_geometry: bool,
    pub objects: ObjectMode,
    /// What the generator is told about the goal: `benchmark` (the paper's task) or
    /// `known_goal` (augmentation). See [`Setting`].
    pub setting: Setting,
    /// At most this many distinct object names, kept in prompt order.
    pub max_objects: usize,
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
    /// Longest generated rollout (tokens, EOS included).
    pub max_rollout_tokens: usize,
    pub grad_clip: f64,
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

impl TrainConfig {
    /// The named preset.
    pub fn preset(name: &str) -> Option<TrainConfig> {
        let base = TrainConfig {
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
            },
            tokenizer: TokenizerConfig::Gpt2 { dir: None },
            generator: GeneratorSize {
                layers: 12,
                hidden: 768,
                heads: 12,
                positions: 1024,
                dropout: 0.1,
            },
            discriminator: DiscriminatorSize {
                layers: 12,
                hidden: 768,
                heads: 12,
                intermediate: 3072,
                positions: 512,
                dropout: 0.1,
                init_from: None,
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
                max_rollout_tokens: 48,
                grad_clip: 1.0,
            },
            eval: EvalConfig {
                every: 1_000,
                max_new_tokens: 60,
                no_repeat_ngram: default_no_repeat_ngram(),
                batch_size: 32,
                checkpoint_every: 1_000,
                meteor_jar: None,
                meteor: true,
            },
        };
        match name {
            "paper" => Some(base),
            "cpu" => Some(TrainConfig {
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
                },
                discriminator: DiscriminatorSize {
                    layers: 2,
                    hidden: 256,
                    heads: 4,
                    intermediate: 1024,
                    positions: 256,
                    dropout: 0.1,
                    init_from: None,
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
                eval: EvalConfig {
                    every: 1_000,
                    checkpoint_every: 500,
                    ..base.eval.clone()
                },
                ..base.clone()
            }),
            "demo" => Some(TrainConfig {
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
                },
                discriminator: DiscriminatorSize {
                    layers: 1,
                    hidden: 64,
                    heads: 2,
                    intermediate: 128,
                    positions: 128,
                    dropout: 0.0,
                    init_from: None,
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
                eval: EvalConfig {
                    every: 200,
                    max_new_tokens: 32,
                    batch_size: 48,
                    checkpoint_every: 100,
                    meteor: false,
                    ..base.eval.clone()
                },
                ..base.clone()
            }),
            _ => None,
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
        let cfg_err = |key: String, message: String| TrainError::Config {
            path: path.to_owned(),
            key,
            message,
        };
        let user: toml::Table =
            toml::from_str(text).map_err(|e| cfg_err("<file>".into(), e.message().to_owned()))?;
        if let Some(toml::Value::Table(prefix)) = user.get("prefix") {
            if prefix.contains_key("target_first") {
                return Err(cfg_err(
                    "prefix.target_first".into(),
                    "replaced by prefix.setting: \"known_goal\" (target_first = true) or \"benchmark\" (target_first = false)".into(),
                ));
            }
        }
        let merged = match user.get("preset") {
            Some(toml::Value::String(name)) => {
                let preset = Self::preset(name).ok_or_else(|| {
                    cfg_err(
                        "preset".into(),
                        format!(
                            "unknown preset `{name}` (one of {})",
                            Self::PRESETS.join(", ")
                        ),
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
        let de = toml::Value::Table(merged);
        let config: TrainConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            cfg_err(key, e.into_inner().to_string())
        })?;
        config.validate(path)?;
        Ok(config)
    }

    /// Range checks that serde cannot express.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let bad = |key: &str, message: &str| -> Result<()> {
            Err(TrainError::Config {
                path: path.to_owned(),
                key: key.into(),
                message: message.into(),
            })
        };
        if self.generator.hidden % self.generator.heads != 0 {
            return bad("generator.hidden", "must be a multiple of generator.heads");
        }
        if self.discriminator.hidden % self.discriminator.heads != 0 {
            return bad(
                "discriminator.hidden",
                "must be a multiple of discriminator.heads",
            );
        }
        if self.mle.batch_size == 0 || self.adversarial.batch_size == 0 || self.eval.batch_size == 0
        {
            return bad("mle.batch_size", "batch sizes must be positive");
        }
        if self.mle.lr.is_nan()
            || self.mle.lr <= 0.0
            || self.adversarial.lr_generator.is_nan()
            || self.adversarial.lr_generator <= 0.0
            || self.adversarial.lr_discriminator.is_nan()
            || self.adversarial.lr_discriminator <= 0.0
        {
            return bad("mle.lr", "learning rates must be positive");
        }
        if self.adversarial.gumbel_temperature_start <= 0.0
            || self.adversarial.gumbel_temperature_end <= 0.0
        {
            return bad(
                "adversarial.gumbel_temperature_start",
                "temperatures must be positive",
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
        if self.device != "cpu" && !self.device.starts_with("cuda") && self.device != "mps" {
            return bad("device", "expected `cpu`, `cuda`, `cuda:N` or `mps`");
        }
        Ok(())
    }

    /// The resolved configuration as TOML (saved in the run directory).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("configs serialise to TOML")
    }

    pub fn tch_device(&self) -> tch::Device {
        match self.device.as_str() {
            "cpu" => tch::Device::Cpu,
            "mps" => tch::Device::Mps,
            "cuda" => tch::Device::Cuda(0),
            d => d
                .strip_prefix("cuda:")
                .and_then(|n| n.parse().ok())
                .map(tch::Device::Cuda)
                .unwrap_or(tch::Device::Cpu),
        }
    }
}

/// Deep merge: tables merge key by key, everything else is replaced.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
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
        let e = parse("preset = \"demo\"\n[prefix]\nuse_visual = true\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("data.features"), "{e}");
    }
}
