//! The follower's training configuration: TOML with `deny_unknown_fields`, starting from a
//! preset (`cpu`, `demo`) whose values the file's keys override, exactly as the speaker's
//! configuration does ([`crate::config`]).

use crate::config::Decay;
use crate::error::{Result, TrainError};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FollowerTrainConfig {
    #[serde(default)]
    pub preset: Option<String>,
    /// Seeds initialisation, data order, dropout and the student's sampled actions.
    pub seed: u64,
    /// `cpu` or `cuda:N`.
    pub device: String,
    /// libtorch intra-op threads (0 = libtorch's default).
    pub threads: usize,
    pub data: FollowerData,
    pub tokenizer: FollowerTokenizer,
    pub model: FollowerModel,
    pub train: FollowerOptim,
    pub eval: FollowerEvalConfig,
}

/// The follower trains on the speaker's datasets: one enum for both trainers.
pub use crate::config::DatasetKind as FollowerDataset;
pub use aigen_infer::follower::walk::Feedback;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FollowerData {
    pub dataset: FollowerDataset,
    /// Data root laid out like `../shared/data` (`AIGEN_DATA` when absent).
    #[serde(default)]
    pub root: Option<PathBuf>,
    /// Human-annotated training files relative to the root (default per dataset); an empty
    /// list trains on the generated instructions alone.
    #[serde(default)]
    pub train: Option<Vec<String>>,
    /// Validation splits relative to the root (default val_seen, val_unseen); the first one
    /// chooses the best model (by SPL).
    #[serde(default)]
    pub val: Option<Vec<String>>,
    /// Generated instructions (`aigen generate` JSON lines) to train on beside the human ones.
    #[serde(default)]
    pub augment: Vec<PathBuf>,
    /// Use only the first N generated records (0 = all of them).
    #[serde(default)]
    pub augment_limit: usize,
    /// Share of each batch drawn from the generated instructions (0 = none, 1 = only them).
    #[serde(default)]
    pub augment_ratio: f64,
    /// Panorama image features (TSV, HDF5, safetensors) for `model.use_images`.
    #[serde(default)]
    pub features: Option<PathBuf>,
    /// Object boxes (REVERIE `BBoxes.json`); default `<root>/REVERIE/BBoxes.json`.
    #[serde(default)]
    pub objects: Option<PathBuf>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "snake_case")]
pub enum FollowerTokenizer {
    /// A byte-level BPE trained on the (lower-cased) human training instructions and the object
    /// names.
    Bpe {
        vocab_size: usize,
        min_frequency: u64,
    },
    /// An existing `tokenizer.json` (a speaker's, or a BERT directory's).
    File { path: PathBuf },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "snake_case")]
pub enum FollowerEncoder {
    /// A small BERT-architecture encoder trained from scratch.
    Own {
        layers: i64,
        hidden: i64,
        heads: i64,
        ffn: i64,
        positions: i64,
    },
    /// A pretrained Hugging Face BERT directory (`config.json`, `model.safetensors`,
    /// `tokenizer.json`), e.g. MiniLM; its tokenizer replaces `[tokenizer]`.
    Bert { dir: PathBuf },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FollowerModel {
    pub encoder: FollowerEncoder,
    pub hidden: i64,
    pub heads: i64,
    pub dropout: f64,
    /// Decisions before a forced stop.
    pub max_steps: usize,
    /// Read image features of the candidates' views (needs `data.features`).
    #[serde(default)]
    pub use_images: bool,
    /// Candidates also carry the object names listed at the neighbour (REVERIE lists only
    /// objects within 3 m; an image would show the far part of the view).
    pub lookahead: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FollowerOptim {
    pub batch_size: usize,
    pub lr: f64,
    pub warmup_steps: u64,
    pub decay: Decay,
    pub min_lr_ratio: f64,
    pub weight_decay: f64,
    pub grad_clip: f64,
    /// Steps of teacher forcing (the agent walks the shortest path).
    pub teacher_steps: u64,
    /// Steps of student forcing after them (the agent walks its own actions; each decision is
    /// labelled with the next hop of the shortest path from where it is).
    pub student_steps: u64,
    pub feedback: Feedback,
    /// Share of each student-phase batch that still walks the shortest path (0 = all rows
    /// walk their own actions).
    pub student_teacher_share: f64,
    /// Weight of the object-grounding loss (REVERIE).
    pub grounding_weight: f64,
    /// Checkpoint every N steps (0 = only at evaluations and the end).
    pub checkpoint_every: u64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FollowerEvalConfig {
    /// Evaluate every N steps (and at the end).
    pub every: u64,
    /// Stop after this many evaluations without a better selection SPL (0 = never).
    pub patience: usize,
    /// Cap on instructions per validation split (0 = all).
    pub limit: usize,
    pub batch_size: usize,
}

impl crate::config::Layered for FollowerTrainConfig {
    const NAMES: &'static [&'static str] = &FollowerTrainConfig::PRESETS;
    fn named(name: &str) -> Option<Self> {
        Self::preset(name)
    }
}

impl FollowerTrainConfig {
    pub const PRESETS: [&'static str; 2] = ["cpu", "demo"];

    /// Presets: `cpu`, REVERIE data_v2 with a 2-layer x 128 encoder, batch 64, 200 steps of
    /// teacher forcing and 200 of student forcing (about 3 minutes on one core; the
    /// experiments of issue #16 found no gain from longer teacher forcing, whose val_seen SPL
    /// peaked at step 400 of 600); `demo`, the embedded demo world in seconds.
    pub fn preset(name: &str) -> Option<FollowerTrainConfig> {
        let cpu = FollowerTrainConfig {
            preset: Some("cpu".into()),
            seed: 0,
            device: "cpu".into(),
            threads: 0,
            data: FollowerData {
                dataset: FollowerDataset::Reverie,
                root: None,
                train: None,
                val: None,
                augment: Vec::new(),
                augment_limit: 0,
                augment_ratio: 0.0,
                features: None,
                objects: None,
            },
            tokenizer: FollowerTokenizer::Bpe {
                vocab_size: 2000,
                min_frequency: 2,
            },
            model: FollowerModel {
                encoder: FollowerEncoder::Own {
                    layers: 2,
                    hidden: 128,
                    heads: 4,
                    ffn: 512,
                    positions: 256,
                },
                hidden: 128,
                heads: 4,
                dropout: 0.1,
                max_steps: 15,
                use_images: false,
                lookahead: true,
            },
            train: FollowerOptim {
                batch_size: 64,
                lr: 1e-3,
                warmup_steps: 100,
                decay: Decay::Linear,
                min_lr_ratio: 0.1,
                weight_decay: 0.0,
                grad_clip: 5.0,
                teacher_steps: 200,
                student_steps: 200,
                feedback: Feedback::Sample,
                student_teacher_share: 0.5,
                grounding_weight: 1.0,
                checkpoint_every: 500,
            },
            eval: FollowerEvalConfig {
                every: 200,
                patience: 0,
                limit: 0,
                batch_size: 128,
            },
        };
        match name {
            "cpu" => Some(cpu),
            "demo" => Some(FollowerTrainConfig {
                preset: Some("demo".into()),
                data: FollowerData {
                    dataset: FollowerDataset::Demo,
                    ..cpu.data.clone()
                },
                tokenizer: FollowerTokenizer::Bpe {
                    vocab_size: 400,
                    min_frequency: 1,
                },
                model: FollowerModel {
                    encoder: FollowerEncoder::Own {
                        layers: 1,
                        hidden: 32,
                        heads: 2,
                        ffn: 64,
                        positions: 64,
                    },
                    hidden: 32,
                    heads: 2,
                    dropout: 0.1,
                    max_steps: 10,
                    use_images: false,
                    lookahead: true,
                },
                train: FollowerOptim {
                    batch_size: 8,
                    warmup_steps: 5,
                    teacher_steps: 20,
                    student_steps: 20,
                    checkpoint_every: 10,
                    ..cpu.train.clone()
                },
                eval: FollowerEvalConfig {
                    every: 10,
                    patience: 0,
                    limit: 0,
                    batch_size: 16,
                },
                ..cpu.clone()
            }),
            _ => None,
        }
    }

    pub fn from_toml_file(path: &Path) -> Result<FollowerTrainConfig> {
        let config = Self::from_toml_file_unvalidated(path)?;
        config.validate(path)?;
        Ok(config)
    }

    /// Parses a file without the range checks, for a caller that completes it (command-line
    /// flags) and then calls [`Self::validate`].
    pub fn from_toml_file_unvalidated(path: &Path) -> Result<FollowerTrainConfig> {
        let text = std::fs::read_to_string(path).map_err(TrainError::io(path))?;
        Self::parse(path, &text)
    }

    /// Parses `text` over its preset; unknown keys, wrong types and bad values are errors
    /// naming the key (a TOML syntax error gives its line).
    pub fn from_toml_str(path: &Path, text: &str) -> Result<FollowerTrainConfig> {
        let config = Self::parse(path, text)?;
        config.validate(path)?;
        Ok(config)
    }

    fn parse(path: &Path, text: &str) -> Result<FollowerTrainConfig> {
        crate::config::parse_layered(path, text, |_| Ok(()))
    }

    /// Range checks serde cannot express, each naming its key.
    pub fn validate(&self, path: &Path) -> Result<()> {
        self.validate_data(path)?;
        self.validate_model_and_training(path)
    }

    /// The device and what `[data]` names.
    fn validate_data(&self, path: &Path) -> Result<()> {
        let bad = |key: &str, message: String| config_error(path, key, message);
        if let Err(e) = aigen_model::device::parse_device(&self.device) {
            return bad("device", e.to_string());
        }
        if !(0.0..=1.0).contains(&self.data.augment_ratio) {
            return bad(
                "data.augment_ratio",
                format!("{} is outside [0, 1]", self.data.augment_ratio),
            );
        }
        if self.data.augment_ratio > 0.0 && self.data.augment.is_empty() {
            return bad(
                "data.augment_ratio",
                "is above 0 but data.augment names no file".into(),
            );
        }
        if !self.data.augment.is_empty() && self.data.augment_ratio == 0.0 {
            return bad(
                "data.augment",
                "names files but data.augment_ratio is 0 (they would never be drawn)".into(),
            );
        }
        if self.data.train.as_ref().is_some_and(|t| t.is_empty()) && self.data.augment_ratio < 1.0 {
            return bad(
                "data.train",
                "is empty: set data.augment_ratio = 1 to train on generated instructions alone"
                    .into(),
            );
        }
        if self.data.val.as_ref().is_some_and(|v| v.is_empty()) {
            return bad(
                "data.val",
                "needs at least one split (the first chooses the best model)".into(),
            );
        }
        if self.model.use_images && self.data.features.is_none() {
            return bad("model.use_images", "needs data.features".into());
        }
        Ok(())
    }

    /// The model's sizes and the optimisation's values.
    fn validate_model_and_training(&self, path: &Path) -> Result<()> {
        let bad = |key: &str, message: String| config_error(path, key, message);
        let finite_pos = |v: f64| v.is_finite() && v > 0.0;
        if let FollowerEncoder::Own {
            layers,
            hidden,
            heads,
            ffn,
            positions,
        } = self.model.encoder
        {
            for (key, v) in [
                ("layers", layers),
                ("hidden", hidden),
                ("heads", heads),
                ("ffn", ffn),
                ("positions", positions),
            ] {
                if v <= 0 {
                    return bad(
                        &format!("model.encoder.{key}"),
                        format!("{v} must be positive"),
                    );
                }
            }
            if hidden % heads != 0 {
                return bad(
                    "model.encoder.hidden",
                    format!("{hidden} is not a multiple of model.encoder.heads = {heads}"),
                );
            }
        }
        for (key, v) in [
            ("model.hidden", self.model.hidden),
            ("model.heads", self.model.heads),
        ] {
            if v <= 0 {
                return bad(key, format!("{v} must be positive"));
            }
        }
        if self.model.hidden % self.model.heads != 0 {
            return bad(
                "model.hidden",
                format!(
                    "{} must be a positive multiple of model.heads = {}",
                    self.model.hidden, self.model.heads
                ),
            );
        }
        if !(0.0..1.0).contains(&self.model.dropout) {
            return bad(
                "model.dropout",
                format!("{} is outside [0, 1)", self.model.dropout),
            );
        }
        if self.model.max_steps == 0 {
            return bad("model.max_steps", "must be positive".into());
        }
        if self.train.batch_size == 0 {
            return bad("train.batch_size", "must be positive".into());
        }
        if !finite_pos(self.train.lr) {
            return bad(
                "train.lr",
                format!("{} must be a positive number", self.train.lr),
            );
        }
        if !(0.0..=1.0).contains(&self.train.min_lr_ratio) {
            return bad(
                "train.min_lr_ratio",
                format!("{} is outside [0, 1]", self.train.min_lr_ratio),
            );
        }
        if !(self.train.weight_decay.is_finite() && self.train.weight_decay >= 0.0) {
            return bad(
                "train.weight_decay",
                format!("{} must be >= 0", self.train.weight_decay),
            );
        }
        if !(self.train.grad_clip.is_finite() && self.train.grad_clip >= 0.0) {
            return bad(
                "train.grad_clip",
                format!("{} must be >= 0 (0 = off)", self.train.grad_clip),
            );
        }
        if !(0.0..=1.0).contains(&self.train.student_teacher_share) {
            return bad(
                "train.student_teacher_share",
                format!("{} is outside [0, 1]", self.train.student_teacher_share),
            );
        }
        if !(self.train.grounding_weight.is_finite() && self.train.grounding_weight >= 0.0) {
            return bad(
                "train.grounding_weight",
                format!("{} must be >= 0", self.train.grounding_weight),
            );
        }
        if self.train.teacher_steps + self.train.student_steps == 0 {
            return bad(
                "train.teacher_steps",
                "teacher_steps + student_steps is 0: nothing to train".into(),
            );
        }
        if self.eval.every == 0 {
            return bad("eval.every", "must be positive".into());
        }
        if self.eval.batch_size == 0 {
            return bad("eval.batch_size", "must be positive".into());
        }
        Ok(())
    }

    pub fn total_steps(&self) -> u64 {
        self.train.teacher_steps + self.train.student_steps
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("configs serialise to TOML")
    }

    /// The configured device, checked against what this libtorch can use.
    pub fn tch_device(&self) -> Result<tch::Device> {
        Ok(aigen_model::device::open_device(&self.device)?)
    }
}

/// A configuration error naming the file and the key.
fn config_error(path: &Path, key: &str, message: String) -> Result<()> {
    Err(TrainError::Config {
        path: path.to_owned(),
        key: key.into(),
        message,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<FollowerTrainConfig> {
        FollowerTrainConfig::from_toml_str(Path::new("f.toml"), text)
    }

    #[test]
    fn presets_parse_and_override() {
        let c = parse("preset = \"cpu\"\nseed = 3\n[train]\nbatch_size = 32\n").unwrap();
        assert_eq!(c.seed, 3);
        assert_eq!(c.train.batch_size, 32);
        assert_eq!(c.train.lr, 1e-3);
        let back = parse(&c.to_toml()).unwrap();
        assert_eq!(back, c);
        assert!(parse("preset = \"demo\"").is_ok());
        // Another kind replaces the preset's table instead of inheriting its keys.
        let c = parse("preset = \"cpu\"\n[model.encoder]\nkind = \"bert\"\ndir = \"m\"\n").unwrap();
        assert_eq!(c.model.encoder, FollowerEncoder::Bert { dir: "m".into() });
        let c =
            parse("preset = \"cpu\"\n[tokenizer]\nkind = \"file\"\npath = \"t.json\"\n").unwrap();
        assert_eq!(
            c.tokenizer,
            FollowerTokenizer::File {
                path: "t.json".into()
            }
        );
    }

    #[test]
    fn errors_name_the_key() {
        let key = |text: &str| match parse(text) {
            Err(TrainError::Config { key, .. }) => key,
            other => panic!("{text}: {other:?}"),
        };
        assert_eq!(key("preset = \"cpu\"\n[train]\nlr = nan\n"), "train.lr");
        assert_eq!(key("preset = \"cpu\"\n[train]\nbogus = 1\n"), "train.bogus");
        assert_eq!(key("preset = \"cpu\"\ndevice = \"cuda:x\"\n"), "device");
        assert_eq!(
            key("preset = \"cpu\"\n[data]\naugment_ratio = 0.5\n"),
            "data.augment_ratio"
        );
        assert_eq!(
            key("preset = \"cpu\"\n[model.encoder]\nheads = 3\n"),
            "model.encoder.hidden"
        );
        assert_eq!(key("preset = \"cpu\"\n[model]\nheads = 0\n"), "model.heads");
        assert_eq!(
            key("preset = \"cpu\"\n[model]\nhidden = -4\n"),
            "model.hidden"
        );
        assert_eq!(key("preset = \"nope\""), "preset");
        // The speaker's loader and error format: where, then what.
        let msg = parse("preset = \"cpu\"\n[train\n").unwrap_err().to_string();
        assert!(msg.contains("config key `<file>`: line 2, column"), "{msg}");
        let a = FollowerTrainConfig::preset("cpu").unwrap();
        let mut b = a.clone();
        b.train.lr = 5e-4;
        let diff = crate::config::first_difference(&a.to_toml(), &b.to_toml()).unwrap();
        assert_eq!(diff.0, "train.lr");
    }
}
