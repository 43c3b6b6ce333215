//! `aigen follower train|run`: the follower of the speaker-follower loop, trained on human
//! and/or generated instructions, and its trajectories in the R2R results format.

use crate::Outcome;
use aigen_data::shard::ShardSpec;
use aigen_infer::follower::env::NavEnv;
use aigen_infer::follower::items::{
    generated_scans, items_from_episodes, items_from_generated, TokenLimit,
};
use aigen_infer::follower::job::{merge_walks, WalkInputs, WalkJob, WalkSettings, WalkSummary};
use aigen_infer::follower::FollowerModelDir;
use aigen_infer::job::ChunkedJob;
use aigen_train::follower::config::{FollowerDataset, FollowerTrainConfig};
use aigen_train::follower::FollowerTrainer;
use anyhow::{bail, Context};
use std::collections::BTreeSet;
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum FollowerCommand {
    /// Train a follower by imitation of the shortest path (teacher, then student forcing).
    Train(TrainArgs),
    /// Walk every instruction of a split (or of generated JSON lines) with a trained follower;
    /// resumable and shardable like `aigen generate`.
    Run(RunArgs),
    /// Join the chunks of sharded `follower run` jobs into one results file.
    Merge(super::generate::MergeArgs),
    /// Keep the generated instructions a trained follower retraces (SRDF's filter: the walk's
    /// nDTW against the record's path at least `--min-ndtw`).
    Filter(FilterArgs),
}

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Run directory (config, tokenizer, log.jsonl, checkpoints, best/ and final/ models).
    #[arg(long)]
    out: PathBuf,
    /// TOML configuration (may start with `preset = "..."` and override keys).
    #[arg(long, conflicts_with = "preset")]
    config: Option<PathBuf>,
    /// A named preset instead of a file: cpu, demo.
    #[arg(long)]
    preset: Option<String>,
    /// Continue from the run directory's newest checkpoint (same configuration required).
    #[arg(long)]
    resume: bool,
    /// Override the dataset.
    #[arg(long, value_enum)]
    dataset: Option<FollowerDataset>,
    /// Data root laid out like `../shared/data`: over the file's `data.root`, which is over
    /// `AIGEN_DATA` (as for `aigen train`).
    #[arg(long)]
    data_root: Option<PathBuf>,
    #[arg(long)]
    seed: Option<u64>,
    /// Generated instructions (`aigen generate` JSON lines) to train on; repeatable.
    #[arg(long)]
    augment: Vec<PathBuf>,
    /// Share of each batch drawn from `--augment` files.
    #[arg(long)]
    augment_ratio: Option<f64>,
    /// Use only the first N generated records.
    #[arg(long)]
    augment_limit: Option<usize>,
    /// libtorch threads.
    #[arg(long)]
    threads: Option<usize>,
    /// Stop (with a checkpoint) after this many steps, to be resumed later.
    #[arg(long)]
    stop_after: Option<u64>,
}

impl TrainArgs {
    pub(crate) fn resolve(&self) -> anyhow::Result<FollowerTrainConfig> {
        let mut c = match (&self.config, &self.preset) {
            // Validated once the flags have completed it: `--augment` may supply what the
            // file's `augment_ratio` needs.
            (Some(path), _) => FollowerTrainConfig::from_toml_file_unvalidated(path)?,
            (None, Some(name)) => FollowerTrainConfig::preset(name).with_context(|| {
                format!(
                    "unknown preset `{name}` (one of {})",
                    FollowerTrainConfig::PRESETS.join(", ")
                )
            })?,
            (None, None) => bail!("give --config <file.toml> or --preset <cpu|demo>"),
        };
        if let Some(d) = self.dataset {
            c.data.dataset = d;
        }
        if self.data_root.is_some() {
            c.data.root = self.data_root.clone();
        }
        if let Some(s) = self.seed {
            c.seed = s;
        }
        if !self.augment.is_empty() {
            c.data.augment = self.augment.clone();
        }
        if let Some(r) = self.augment_ratio {
            c.data.augment_ratio = r;
        }
        if let Some(n) = self.augment_limit {
            c.data.augment_limit = n;
        }
        if let Some(t) = self.threads {
            c.threads = t;
        }
        let flags = self.dataset.is_some()
            || self.data_root.is_some()
            || self.seed.is_some()
            || !self.augment.is_empty()
            || self.augment_ratio.is_some()
            || self.augment_limit.is_some()
            || self.threads.is_some();
        // An error is blamed on what set the key: the file, the flags, or both together.
        let origin = match (&self.config, flags) {
            (Some(file), false) => file.clone(),
            (Some(file), true) => {
                PathBuf::from(format!("{} with the command-line flags", file.display()))
            }
            (None, _) => PathBuf::from("<command line>"),
        };
        c.validate(&origin)?;
        Ok(c)
    }
}

pub fn run(command: FollowerCommand) -> anyhow::Result<Outcome> {
    super::tune_allocator_for_training();
    match command {
        FollowerCommand::Train(args) => train(args),
        FollowerCommand::Run(args) => walk(args),
        FollowerCommand::Filter(args) => filter(args),
        FollowerCommand::Merge(args) => report(merge_walks(&args.shards, &args.out)?),
    }
}

fn train(args: TrainArgs) -> anyhow::Result<Outcome> {
    let config = args.resolve()?;
    let mut trainer = FollowerTrainer::new(config, &args.out, args.resume)?;
    eprintln!(
        "follower: {} human + {} generated training instructions (ratio {}), validating on {}; run directory {}",
        trainer.data.human.len(),
        trainer.data.generated.len(),
        trainer.config.data.augment_ratio,
        trainer
            .data
            .val
            .iter()
            .map(|v| format!("{} ({})", v.name, v.items.len()))
            .collect::<Vec<_>>()
            .join(", "),
        args.out.display()
    );
    let mut progress = super::progress::Progress::new();
    trainer.run(
        &mut progress,
        aigen_train::Limits {
            stop_at_global_step: args.stop_after,
        },
    )?;
    drop(progress);
    if args.out.join("final").exists() {
        eprintln!(
            "best {} SPL {:.4} at step {}; models in {} and {}",
            trainer.data.val[0].name,
            trainer.state.best_spl,
            trainer.state.best_step,
            args.out.join("best").display(),
            args.out.join("final").display()
        );
    } else {
        eprintln!(
            "stopped at step {} with a checkpoint (continue with --resume); no final model yet",
            trainer.state.step
        );
    }
    Ok(Outcome::Ok)
}

/// What walking with a trained follower needs, whatever is walked.
#[derive(clap::Args)]
pub struct WalkerArgs {
    /// A follower model directory (`<run>/best`).
    #[arg(long)]
    model: PathBuf,
    #[command(flatten)]
    data: crate::cmd::DataArgs,
    /// Image features, for a follower trained with them.
    #[arg(long)]
    features: Option<PathBuf>,
    /// Instructions walked at once (at least 1).
    #[arg(long, default_value_t = 128, value_parser = clap::value_parser!(u64).range(1..))]
    batch_size: u64,
    /// `cpu` or `cuda:N`.
    #[arg(long, default_value = "cpu")]
    device: String,
}

impl WalkerArgs {
    /// The model and its environment over `scans`: graphs, objects where it grounds,
    /// features where it reads them.
    fn open(&self, scans: &BTreeSet<String>) -> anyhow::Result<Walker> {
        let device = aigen_model::device::open_device(&self.device)?;
        let model = FollowerModelDir::load(&self.model, device)?;
        let connectivity = self.data.connectivity_dir()?;
        let objects = match self.data.bboxes_path() {
            Some(p) => Some(crate::cmd::load_objects(&p, &self.data.detections)?),
            None if model.task.grounding => {
                bail!("this follower points at REVERIE objects: give --bboxes or --data-root")
            }
            None => None,
        };
        let features = match &self.features {
            Some(p) => Some(aigen_data::features::open_store(p, &Default::default())?),
            None => None,
        };
        let env = model.env(&connectivity, scans, objects.as_ref(), features)?;
        Ok(Walker {
            model,
            env,
            connectivity,
            objects_sha256: objects.as_ref().map(|o| o.digest()),
        })
    }
}

/// An opened follower, its environment and what the environment was built from.
struct Walker {
    model: FollowerModelDir,
    env: NavEnv,
    connectivity: PathBuf,
    objects_sha256: Option<String>,
}

#[derive(clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    walker: WalkerArgs,
    /// An R2R/REVERIE annotation file (test splits too), or generated JSON lines (`.jsonl`).
    #[arg(long)]
    input: PathBuf,
    /// Where to write the trajectories (R2R results format, which `aigen nav-eval` reads),
    /// through `<out>.shards/`: a killed run started again walks only what is missing.
    #[arg(long)]
    out: PathBuf,
    /// Instructions per chunk file (the unit of resumption and sharding).
    #[arg(long, default_value_t = 1024, value_parser = clap::value_parser!(u64).range(1..))]
    chunk_size: u64,
    /// Walk only the chunks of job K of N; then `aigen follower merge`.
    #[arg(long)]
    shard: Option<ShardSpec>,
    /// Walk again finished chunks that no longer match their records.
    #[arg(long)]
    redo_damaged: bool,
}

#[derive(clap::Args)]
pub struct FilterArgs {
    #[command(flatten)]
    walker: WalkerArgs,
    /// Generated instructions (`aigen generate` JSON lines).
    #[arg(long)]
    input: PathBuf,
    /// The kept records, verbatim (JSON lines, as `follower train --augment` reads them).
    #[arg(long)]
    out: PathBuf,
    /// Keep a record when the walk's nDTW against its path is at least this (SRDF: 0.9).
    #[arg(long, default_value_t = 0.9)]
    min_ndtw: f64,
    /// Also write every record's check (`{"id", "ndtw", "success", "kept"}` lines) here.
    #[arg(long)]
    scores: Option<PathBuf>,
}

fn filter(args: FilterArgs) -> anyhow::Result<Outcome> {
    if !(0.0..=1.0).contains(&args.min_ndtw) {
        bail!("--min-ndtw {}: nDTW lies in [0, 1]", args.min_ndtw);
    }
    let scans = generated_scans(&args.input, 0)?;
    let w = args.walker.open(&scans)?;
    let (checks, kept) = aigen_infer::follower::filter::filter_generated(
        &w.model,
        &w.env,
        &args.input,
        args.min_ndtw,
        args.walker.batch_size as usize,
    )?;
    let mut text = kept.join("\n");
    if !text.is_empty() {
        text.push('\n');
    }
    aigen_data::json::write_atomic(&args.out, text.as_bytes())?;
    if let Some(path) = &args.scores {
        let mut lines = String::new();
        for c in &checks {
            lines.push_str(&serde_json::to_string(c)?);
            lines.push('\n');
        }
        aigen_data::json::write_atomic(path, lines.as_bytes())?;
    }
    let n = checks.len().max(1) as f64;
    let mean_ndtw = checks.iter().map(|c| c.ndtw).sum::<f64>() / n;
    let sr = checks.iter().filter(|c| c.success).count() as f64 / n;
    eprintln!(
        "{} walked: mean nDTW {:.3}, SR {:.1}%; {} kept (nDTW >= {}) in {}",
        checks.len(),
        mean_ndtw,
        100.0 * sr,
        kept.len(),
        args.min_ndtw,
        args.out.display()
    );
    Ok(Outcome::Ok)
}

fn walk(args: RunArgs) -> anyhow::Result<Outcome> {
    // Generated instructions (JSON lines) or an annotation file, told apart by content.
    let generated = matches!(
        aigen_data::json::json_shape(&args.input)?,
        aigen_data::json::JsonShape::Lines { .. }
    );
    let episodes = if generated {
        Vec::new()
    } else {
        aigen_data::annotations::load_episodes(&args.input)?
    };
    let scans: BTreeSet<String> = if generated {
        generated_scans(&args.input, 0)?
    } else {
        episodes.iter().map(|e| e.scan.0.clone()).collect()
    };
    let w = args.walker.open(&scans)?;
    // Walking, an over-long instruction is cut (and counted), not a stop for the whole file.
    let limit = TokenLimit::Cut(w.model.max_tokens());
    let items = if generated {
        items_from_generated(&args.input, 0, &w.env, &w.model.tokenizer, limit)?
    } else {
        items_from_episodes(
            &args.input,
            &episodes,
            &w.env,
            &w.model.tokenizer,
            limit,
            false,
        )?
    };
    let inputs = WalkInputs {
        model_dir: &args.walker.model,
        input: &args.input,
        connectivity: &w.connectivity,
        objects_sha256: w.objects_sha256.clone(),
    };
    let settings = WalkSettings {
        batch_size: args.walker.batch_size as usize,
        chunk_size: args.chunk_size as usize,
    };
    let mut job = WalkJob::plan(&w.model, &w.env, items, &inputs, settings, &args.out)?;
    let pending = job.pending(args.shard, args.redo_damaged)?;
    super::run_chunks(&mut job, pending, "follower run", "instructions")?;
    if args.shard.is_some() {
        super::say_shard_done(&job, "aigen follower merge", &args.out);
        return Ok(Outcome::Ok);
    }
    report(job.finish()?)
}

fn report(s: WalkSummary) -> anyhow::Result<Outcome> {
    eprintln!(
        "{} trajectories written to {} (provenance {})",
        s.walked,
        s.out.display(),
        s.provenance.display()
    );
    Ok(Outcome::Ok)
}
