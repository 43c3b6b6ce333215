//! `aigen train`: MLE pretraining then adversarial fine-tuning, resumable.

use crate::Outcome;
use aigen_train::config::{DatasetKind, Setting};
use aigen_train::{Limits, TrainConfig, Trainer};
use anyhow::{bail, Context};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Run directory (config, tokenizer, log.jsonl, checkpoints, best/ and final/ models).
    #[arg(long)]
    pub out: PathBuf,
    /// TOML configuration (may start with `preset = "..."` and override keys).
    #[arg(long, conflicts_with = "preset")]
    pub config: Option<PathBuf>,
    /// A named preset instead of a file: paper, cpu, demo.
    #[arg(long)]
    pub preset: Option<String>,
    /// Continue from the run directory's newest checkpoint (same configuration required).
    #[arg(long)]
    pub resume: bool,
    /// Override the dataset.
    #[arg(long, value_enum)]
    pub dataset: Option<DatasetKind>,
    /// Data root laid out like `../shared/data`: over the file's `data.root`, which is over
    /// `AIGEN_DATA` (as for `aigen follower train`).
    #[arg(long)]
    pub data_root: Option<PathBuf>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// `cpu` or `cuda:N`.
    #[arg(long)]
    pub device: Option<String>,
    #[arg(long)]
    pub mle_steps: Option<u64>,
    #[arg(long)]
    pub adversarial_steps: Option<u64>,
    /// What the generator is told about a REVERIE goal: `benchmark` (the paper's task: the
    /// target is one of the listed objects) or `known-goal` (augmentation: its name goes first).
    #[arg(long, value_enum)]
    pub setting: Option<Setting>,
    /// Ablation: no object names in the prompt.
    #[arg(long)]
    pub no_objects: bool,
    /// Ablation: no visual features.
    #[arg(long)]
    pub no_visual: bool,
    /// Ablation: no per-step geometry.
    #[arg(long)]
    pub no_geometry: bool,
    /// Ablation: skip the adversarial stage.
    #[arg(long)]
    pub no_adversarial: bool,
    /// Stop (with a checkpoint) after this many steps in total, to be resumed later.
    #[arg(long)]
    pub stop_after: Option<u64>,
}

impl Args {
    pub fn resolve(&self) -> anyhow::Result<TrainConfig> {
        let mut c = base_config(
            self.config.as_deref(),
            self.preset.as_deref(),
            &CommonFlags {
                dataset: self.dataset,
                data_root: self.data_root.clone(),
                seed: self.seed,
                device: self.device.clone(),
            },
        )?;
        if let Some(s) = self.mle_steps {
            c.mle.steps = s;
        }
        if let Some(s) = self.adversarial_steps {
            c.adversarial.steps = s;
        }
        if let Some(s) = self.setting {
            c.prefix.setting = s;
        }
        c.prefix.use_objects &= !self.no_objects;
        c.prefix.use_visual &= !self.no_visual;
        c.prefix.use_geometry &= !self.no_geometry;
        c.adversarial.enabled &= !self.no_adversarial;
        let origin = self
            .config
            .clone()
            .unwrap_or_else(|| PathBuf::from("<command line>"));
        c.validate(&origin)?;
        Ok(c)
    }
}

/// The flags both trainers of the speaker's configuration take (`aigen train`, `aigen critic
/// train`).
pub(crate) struct CommonFlags {
    pub dataset: Option<DatasetKind>,
    pub data_root: Option<PathBuf>,
    pub seed: Option<u64>,
    pub device: Option<String>,
}

/// The configuration of `--config FILE` or `--preset NAME`, with the common flags applied
/// (not validated yet: the caller applies its own flags first).
pub(crate) fn base_config(
    config: Option<&std::path::Path>,
    preset: Option<&str>,
    flags: &CommonFlags,
) -> anyhow::Result<TrainConfig> {
    let mut c = match (config, preset) {
        (Some(path), _) => TrainConfig::from_toml_file(path)?,
        (None, Some(name)) => TrainConfig::preset(name).with_context(|| {
            format!(
                "unknown preset `{name}` (one of {})",
                TrainConfig::PRESETS.join(", ")
            )
        })?,
        (None, None) => bail!("give --config <file.toml> or --preset <paper|cpu|demo>"),
    };
    if let Some(d) = flags.dataset {
        c.data.dataset = d;
    }
    if flags.data_root.is_some() {
        c.data.root = flags.data_root.clone();
    }
    if let Some(s) = flags.seed {
        c.seed = s;
    }
    if let Some(d) = &flags.device {
        c.device = d.clone();
    }
    Ok(c)
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    super::tune_allocator_for_training();
    let config = args.resolve()?;
    let mut trainer = Trainer::new(config, &args.out, args.resume)?;
    eprintln!(
        "training on {} ({} examples), validating on {} ({} items); run directory {}",
        trainer.data.train_file,
        trainer.data.train.len(),
        trainer.data.val_file,
        trainer.data.val.len(),
        args.out.display()
    );
    let mut progress = super::progress::Progress::new();
    trainer.run(
        &mut progress,
        Limits {
            stop_at_global_step: args.stop_after,
        },
    )?;
    drop(progress);
    let models: Vec<String> = ["best", "final"]
        .iter()
        .map(|m| args.out.join(m))
        .filter(|d| d.join("model.safetensors").exists())
        .map(|d| d.display().to_string())
        .collect();
    let models = match models.is_empty() {
        true => format!(
            "no model yet: stopped at step {} (continue with --resume)",
            trainer.state.global_step
        ),
        false => format!("models in {}", models.join(" and ")),
    };
    if trainer.state.best_cider >= 0.0 {
        eprintln!(
            "best validation CIDEr {:.4} at step {}; {models}",
            trainer.state.best_cider, trainer.state.best_global_step
        );
    } else {
        eprintln!("{models}");
    }
    Ok(Outcome::Ok)
}

#[cfg(test)]
mod tests {
    /// `--data-root` is over the file's `data.root` for both trainers (flags over file over
    /// `AIGEN_DATA`, which applies only where neither sets it).
    #[test]
    fn the_data_root_flag_is_over_the_file_for_both_trainers() {
        #[derive(clap::Parser)]
        struct Speaker {
            #[command(flatten)]
            a: super::Args,
        }
        #[derive(clap::Parser)]
        struct Follower {
            #[command(flatten)]
            a: crate::cmd::follower::TrainArgs,
        }
        use clap::Parser;
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("c.toml");
        std::fs::write(&file, "preset = \"demo\"\n[data]\nroot = \"/from/file\"\n").unwrap();
        let f = file.to_str().unwrap();
        let flag = ["--data-root", "/from/flag"];
        let argv = |extra: &[&'static str]| {
            let mut a = vec!["x", "--config", f, "--out", "run"];
            a.extend(extra);
            a
        };
        let speaker = |extra| {
            Speaker::try_parse_from(argv(extra))
                .unwrap()
                .a
                .resolve()
                .unwrap()
                .data
                .root
        };
        let follower = |extra| {
            Follower::try_parse_from(argv(extra))
                .unwrap()
                .a
                .resolve()
                .unwrap()
                .data
                .root
        };
        for root in [speaker(&flag), follower(&flag)] {
            assert_eq!(root.as_deref(), Some(std::path::Path::new("/from/flag")));
        }
        for root in [speaker(&[]), follower(&[])] {
            assert_eq!(root.as_deref(), Some(std::path::Path::new("/from/file")));
        }
    }
}
