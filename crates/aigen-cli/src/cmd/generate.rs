//! `aigen generate` and `aigen merge`: instructions for many trajectories, resumable, shardable.
//!
//! Output goes through `<out>.shards/` (chunk files written by temp + rename, and `plan.json`
//! with a fingerprint of model, input and settings): a run killed at any moment and started
//! again with the same arguments redoes only unfinished chunks and ends with the same bytes.
//! `--shard K/N` does every N-th chunk (a Slurm array index), and `aigen merge` joins them.

use crate::Outcome;
use aigen_data::annotations::load_episodes;
use aigen_data::export::GeneratedInstruction;
use aigen_data::features::{open_store, OpenOptions};
use aigen_data::json::write_atomic;
use aigen_data::objects::ObjectTable;
use aigen_data::sample::{load_trajectories_jsonl, Trajectory};
use aigen_data::shard::{ShardDir, ShardPlan, ShardSpec};
use aigen_data::GraphSet;
use aigen_model::decode::{DecodeOptions, Strategy};
use aigen_train::dataset::{Conditioning, TrajectoryRef};
use aigen_train::generate::{GenerateOptions, Model};
use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// Model directory written by `aigen train` (`<run>/best` or `<run>/final`).
    #[arg(long)]
    pub model: PathBuf,
    /// Trajectories: an R2R/REVERIE annotation file, or JSON lines from `aigen sample-paths`
    /// (or HM3D-AutoVLN's augmentation format).
    #[arg(long)]
    pub input: PathBuf,
    /// Output JSON lines, one generated instruction per trajectory, in input order.
    #[arg(long)]
    pub out: PathBuf,
    /// Data root laid out like `../shared/data` (default `AIGEN_DATA`).
    #[arg(long, env = "AIGEN_DATA")]
    pub data_root: Option<PathBuf>,
    /// Connectivity directory [default: <data-root>/Matterport3D/connectivity].
    #[arg(long)]
    pub connectivity: Option<PathBuf>,
    /// Object boxes [default: <data-root>/REVERIE/BBoxes.json]; needed when the model reads objects.
    #[arg(long)]
    pub bboxes: Option<PathBuf>,
    /// Panorama features, when the model reads visual features.
    #[arg(long)]
    pub features: Option<PathBuf>,
    #[arg(long, default_value = "greedy", value_parser = ["greedy", "beam", "sample"])]
    pub strategy: String,
    #[arg(long, default_value_t = 4)]
    pub beam_width: usize,
    #[arg(long, default_value_t = 1.0)]
    pub length_penalty: f64,
    #[arg(long, default_value_t = 1.0)]
    pub temperature: f64,
    #[arg(long, default_value_t = 0)]
    pub top_k: usize,
    #[arg(long, default_value_t = 1.0)]
    pub top_p: f64,
    /// Never repeat an n-gram of this length (0 = off). On by default: greedy decoding of long
    /// prompts otherwise loops on object names; training's validation uses the same default.
    #[arg(long, default_value_t = 3)]
    pub no_repeat_ngram: usize,
    /// Also write `<out>.prompts.jsonl`: each trajectory's prompt in words (object names in
    /// prompt order, per-step geometry), which `aigen report --prompts` shows per item.
    #[arg(long)]
    pub explain: bool,
    #[arg(long, default_value_t = 60)]
    pub max_new_tokens: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 32)]
    pub batch_size: usize,
    /// Trajectories per chunk file (the unit of resumption and sharding).
    #[arg(long, default_value_t = 256)]
    pub chunk_size: usize,
    /// Do only the chunks of job K of N (e.g. `$SLURM_ARRAY_TASK_ID/$N`); then `aigen merge`.
    #[arg(long)]
    pub shard: Option<ShardSpec>,
    /// Score each instruction with the model's discriminator (`score` field).
    #[arg(long)]
    pub score: bool,
    /// Drop instructions the discriminator scores below this (implies --score); the count is reported.
    #[arg(long)]
    pub min_score: Option<f64>,
    /// Candidates per trajectory from which the discriminator's favourite is kept: this many
    /// samples (`--strategy sample`) or the top of the beam's n-best list (`--strategy beam`,
    /// at most `--beam-width`).
    #[arg(long, default_value_t = 1)]
    pub candidates: usize,
    /// `cpu` or `cuda:N`.
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

#[derive(clap::Args)]
pub struct MergeArgs {
    /// The shard directory (`<out>.shards`).
    #[arg(long)]
    pub shards: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
}

fn device(name: &str) -> anyhow::Result<tch::Device> {
    Ok(match name {
        "cpu" => tch::Device::Cpu,
        "cuda" => tch::Device::Cuda(0),
        d => match d.strip_prefix("cuda:").and_then(|n| n.parse().ok()) {
            Some(n) => tch::Device::Cuda(n),
            None => bail!("unknown device `{d}` (cpu, cuda, cuda:N)"),
        },
    })
}

fn sha256_file(path: &Path) -> anyhow::Result<String> {
    use sha2::Digest;
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(sha2::Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

/// Trajectories of an annotation file (full paths needed) or of a JSON-lines file.
fn load_trajectories(
    path: &Path,
    objects: Option<&ObjectTable>,
) -> anyhow::Result<Vec<Trajectory>> {
    if path.extension().is_some_and(|e| e == "jsonl") {
        return Ok(load_trajectories_jsonl(path)?);
    }
    let obj2vps = objects.map(|o| o.object_viewpoints());
    let mut out = Vec::new();
    for ep in load_episodes(path)? {
        if ep.is_start_only() {
            bail!("{}: record {}: field `path`: only the start viewpoint is given (a test split?): there is no trajectory to describe", path.display(), ep.item_id);
        }
        out.push(Trajectory::from_episode(&ep, obj2vps.as_ref()));
    }
    Ok(out)
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let score = args.score || args.min_score.is_some();
    let model = Model::load(
        &args.model,
        device(&args.device)?,
        score || args.candidates > 1,
    )?;
    let prefix = model.train_config.prefix.clone();
    let connectivity =
        super::connectivity_dir(args.connectivity.as_deref(), args.data_root.as_deref())?;

    let objects = match super::bboxes_path(args.bboxes.as_deref(), args.data_root.as_deref()) {
        Some(p) => Some(super::load_objects(&p)?),
        None if prefix.use_objects => {
            bail!("this model reads object names: give --bboxes <file> (or --data-root)")
        }
        None => None,
    };
    let features = match &args.features {
        Some(p) => Some(open_store(
            p,
            &OpenOptions {
                expected_dim: Some(model.generator.config.prefix.visual_width as usize),
                ..Default::default()
            },
        )?),
        None if prefix.use_visual => {
            bail!("this model reads visual features: give --features <file>")
        }
        None => None,
    };
    let items = load_trajectories(&args.input, objects.as_ref())?;
    if items.is_empty() {
        bail!("{}: no trajectories", args.input.display());
    }
    let strategy = match args.strategy.as_str() {
        "beam" => Strategy::Beam {
            width: args.beam_width,
            length_penalty: args.length_penalty,
        },
        "sample" => Strategy::Sample {
            temperature: args.temperature,
            top_k: args.top_k,
            top_p: args.top_p,
        },
        _ => Strategy::Greedy,
    };
    match strategy {
        Strategy::Greedy if args.candidates > 1 => {
            bail!("--candidates needs --strategy sample or beam (greedy gives one answer)")
        }
        Strategy::Beam { width, .. } if args.candidates > width => bail!(
            "--candidates {} exceeds --beam-width {width}: the beam's n-best list has at most \
             {width} hypotheses",
            args.candidates
        ),
        _ => {}
    }
    let options = GenerateOptions {
        decode: DecodeOptions {
            strategy,
            max_new_tokens: args.max_new_tokens,
            no_repeat_ngram: args.no_repeat_ngram,
            seed: args.seed,
        },
        batch_size: args.batch_size,
        score,
        candidates: args.candidates,
    };
    let provenance = json!({
        "aigen_version": env!("CARGO_PKG_VERSION"),
        "model": args.model.display().to_string(),
        "model_weights_sha256": model.weights_sha256,
        "setting": model.train_config.prefix.setting.name(),
        "input": args.input.display().to_string(),
        "input_sha256": sha256_file(&args.input)?,
        "decoding": format!("{:?}", options.decode),
        "seed": args.seed,
        "score": score,
        "candidates": args.candidates,
        "chunk_size": args.chunk_size,
    });
    use sha2::Digest;
    let fingerprint: String = sha2::Sha256::digest(provenance.to_string().as_bytes())
        .iter()
        .take(16)
        .map(|b| format!("{b:02x}"))
        .collect();
    let shard_dir = PathBuf::from(format!("{}.shards", args.out.display()));
    let shards = ShardDir::open(
        &shard_dir,
        ShardPlan {
            fingerprint,
            total_items: items.len(),
            chunk_size: args.chunk_size,
        },
    )?;
    write_atomic(
        &shard_dir.join("provenance.json"),
        serde_json::to_string_pretty(&provenance)?.as_bytes(),
    )?;
    let pending = shards.pending(args.shard);
    let todo: u64 = pending
        .iter()
        .map(|&c| shards.plan().chunk_range(c).len() as u64)
        .sum();
    let bar = ProgressBar::new(todo).with_style(
        ProgressStyle::with_template(
            "generate {bar:30} {pos}/{len} trajectories [{elapsed} < {eta}, {per_sec}]",
        )
        .expect("valid template"),
    );
    let mut conditioning = Conditioning {
        graphs: GraphSet::new(connectivity),
        objects,
        features,
        options: prefix,
    };
    let context = args.input.display().to_string();
    if args.explain {
        let path = PathBuf::from(format!("{}.prompts.jsonl", args.out.display()));
        write_prompts(&mut conditioning, &items, &context, &path)?;
        eprintln!(
            "wrote {} (each trajectory's prompt in words)",
            path.display()
        );
    }
    for c in pending {
        let range = shards.plan().chunk_range(c);
        let generated = model.generate(
            &mut conditioning,
            &items[range.clone()],
            range.start as u64,
            &options,
            &context,
        )?;
        let lines: Vec<String> = generated
            .iter()
            .map(|g| serde_json::to_string(g).expect("serialises"))
            .collect();
        shards.write_chunk(c, &lines)?;
        bar.inc(range.len() as u64);
    }
    bar.finish_and_clear();
    if args.shard.is_some() {
        let missing = shards.missing().len();
        eprintln!(
            "shard done; {missing} chunk(s) of {} still missing overall; when all shards are done: aigen merge --shards {} --out {}",
            shards.plan().chunk_count(),
            shard_dir.display(),
            args.out.display()
        );
        return Ok(Outcome::Ok);
    }
    finish(&shards, &shard_dir, &args.out, args.min_score)
}

/// `--explain`: every trajectory's prompt in words, one JSON line each, in input order.
fn write_prompts(
    conditioning: &mut Conditioning,
    items: &[Trajectory],
    context: &str,
    path: &Path,
) -> anyhow::Result<()> {
    let mut text = String::new();
    for t in items {
        let ctx = format!("{context} trajectory {}", t.id);
        let mut p = conditioning.explain(&TrajectoryRef::of(t, &ctx))?;
        p.id = t.id.clone();
        text.push_str(&serde_json::to_string(&p)?);
        text.push('\n');
    }
    write_atomic(path, text.as_bytes())?;
    Ok(())
}

/// Merges the chunks into `out`, applies `min_score`, writes `<out>.provenance.json`.
fn finish(
    shards: &ShardDir,
    shard_dir: &Path,
    out: &Path,
    min_score: Option<f64>,
) -> anyhow::Result<Outcome> {
    let total = shards.merge(out)?;
    let mut provenance: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(shard_dir.join("provenance.json"))?)?;
    if let Some(min) = min_score {
        let text = std::fs::read_to_string(out)?;
        let mut kept = String::new();
        let mut dropped = 0;
        for line in text.lines() {
            let g: GeneratedInstruction = serde_json::from_str(line)?;
            if g.score.is_some_and(|s| s >= min) {
                kept.push_str(line);
                kept.push('\n');
            } else {
                dropped += 1;
            }
        }
        write_atomic(out, kept.as_bytes())?;
        provenance["min_score"] = json!(min);
        provenance["dropped_below_min_score"] = json!(dropped);
        eprintln!(
            "kept {} of {total} instructions ({dropped} scored below --min-score {min})",
            total - dropped
        );
    }
    let prov_path = PathBuf::from(format!("{}.provenance.json", out.display()));
    write_atomic(
        &prov_path,
        serde_json::to_string_pretty(&provenance)?.as_bytes(),
    )?;
    eprintln!(
        "wrote {} ({} trajectories) and {}",
        out.display(),
        total,
        prov_path.display()
    );
    Ok(Outcome::Ok)
}

pub fn merge(args: MergeArgs) -> anyhow::Result<Outcome> {
    let shards = ShardDir::open_existing(&args.shards)?;
    let provenance: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(
        args.shards.join("provenance.json"),
    )?)?;
    let min_score = provenance.get("min_score").and_then(|v| v.as_f64());
    finish(&shards, &args.shards, &args.out, min_score)
}
