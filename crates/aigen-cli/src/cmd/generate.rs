//! `aigen generate` and `aigen merge`: instructions for many trajectories, resumable, shardable.
//!
//! Output goes through `<out>.shards/` (chunk files written by temp + rename, and `plan.json`
//! with a fingerprint of model, input and settings): a run killed at any moment and started
//! again with the same arguments redoes only unfinished chunks and ends with the same bytes.
//! `--shard K/N` does every N-th chunk (a Slurm array index), and `aigen merge` joins them.
//! The work itself is [`aigen_infer::Job`]; this module maps arguments onto it and prints.

use crate::Outcome;
use aigen_data::json::write_atomic;
use aigen_data::sample::load_trajectories;
use aigen_data::shard::ShardSpec;
use aigen_data::GraphSet;
use aigen_infer::conditioning::Conditioning;
use aigen_infer::job::ChunkedJob;
use aigen_infer::{GenerateOptions, Job, JobSettings, Model, Summary};
use aigen_model::decode::{DecodeOptions, Strategy};
use anyhow::bail;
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
    #[command(flatten)]
    pub data: super::DataArgs,
    /// Panorama features, when the model reads visual features.
    #[arg(long)]
    pub features: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = StrategyKind::Greedy)]
    pub strategy: StrategyKind,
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
    /// Rows decoded at once: the slots of continuous batching (greedy, sampling; a row whose
    /// instruction ended takes the next trajectory), or items per batch for beam search. Changes
    /// speed and memory (docs/benchmarks.md: 64-256 is fastest on a CPU), the output only by
    /// floating-point rounding of larger products (a near-tied token of a paper-size model).
    #[arg(long, default_value_t = 64)]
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
    /// Score with this critic directory (`aigen critic train`'s `best/`) instead of the model's
    /// discriminator: `--score`, `--min-score` and `--candidates` then use it. It builds its
    /// own prompts of the same trajectories and reads the instructions as text.
    #[arg(long)]
    pub critic: Option<PathBuf>,
    /// Candidates per trajectory from which the discriminator's favourite is kept: this many
    /// samples (`--strategy sample`) or the top of the beam's n-best list (`--strategy beam`,
    /// at most `--beam-width`).
    #[arg(long, default_value_t = 1)]
    pub candidates: usize,
    /// Rerank by `ln(critic score) + W * the candidate's length-normalised log-probability`
    /// instead of the critic's score alone (0): the generator's own ranking counts too.
    #[arg(long, default_value_t = 0.0, value_name = "W")]
    pub lm_weight: f64,
    /// Keep the candidate most like the other candidates (minimum Bayes risk: mean ROUGE-L F
    /// against them) instead of the discriminator's favourite; needs no discriminator.
    #[arg(long)]
    pub mbr: bool,
    /// Redo finished chunks that no longer match what was recorded when they were written
    /// (without it they are an error naming them).
    #[arg(long)]
    pub redo_damaged: bool,
    /// `cpu`, `cuda`, `cuda:N` or `mps`.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// The generator's weights and KV cache: `f32`, `bf16` (CPUs with AMX-BF16 or
    /// AVX512-BF16, and GPUs) or `auto` (bf16 where the device has it). Logits, softmax and
    /// sampling stay f32; the discriminator stays f32.
    #[arg(long, default_value = "f32")]
    pub dtype: String,
}

#[derive(clap::Args)]
pub struct MergeArgs {
    /// The shard directory (`<out>.shards`).
    #[arg(long)]
    pub shards: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
}

/// `--strategy`: which decoder; its numbers come from their own flags.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum StrategyKind {
    Greedy,
    Beam,
    Sample,
}

/// Flags that hold a number are checked even when the strategy ignores them: a NaN typed for
/// one strategy is a mistake the user wants to hear about.
fn check_numbers(args: &Args) -> anyhow::Result<()> {
    for (flag, value, ok) in [
        ("--temperature", args.temperature, args.temperature > 0.0),
        ("--top-p", args.top_p, args.top_p > 0.0 && args.top_p <= 1.0),
        ("--length-penalty", args.length_penalty, true),
        ("--min-score", args.min_score.unwrap_or(0.0), true),
    ] {
        if !value.is_finite() || !ok {
            bail!(
                "{flag} {value}: expected a finite number{}",
                match flag {
                    "--temperature" => " above 0",
                    "--top-p" => " in (0, 1]",
                    _ => "",
                }
            );
        }
    }
    Ok(())
}

/// The command that redoes damaged chunks: the recorded generate command (`command.json` in
/// the shard directory, so `aigen merge` can say it too) without `--shard`, since the last
/// recorded job need not own the damaged chunks, and with `--redo-damaged`. Every other chunk
/// is finished, so it redoes only the damaged ones and then writes the output.
fn redo_hint(shard_dir: &Path) -> Option<String> {
    let text = std::fs::read_to_string(shard_dir.join("command.json")).ok()?;
    let argv: Vec<String> = serde_json::from_str(&text).ok()?;
    let mut kept = Vec::new();
    let mut skip_value = false;
    for a in argv {
        if std::mem::take(&mut skip_value) {
            continue;
        }
        match a.as_str() {
            "--shard" => skip_value = true,
            "--redo-damaged" => {}
            s if s.starts_with("--shard=") => {}
            _ => kept.push(a),
        }
    }
    kept.push("--redo-damaged".into());
    Some(kept.join(" "))
}

/// Adds the redo command to a damaged-chunk error.
fn with_redo_hint<T>(result: aigen_infer::Result<T>, shard_dir: &Path) -> anyhow::Result<T> {
    result.map_err(|e| {
        let damaged = matches!(
            &e,
            aigen_infer::InferError::Data(aigen_data::DataError::DamagedChunks { .. })
        );
        match redo_hint(shard_dir).filter(|_| damaged) {
            Some(cmd) => anyhow::Error::new(e).context(format!("to redo them: {cmd}")),
            None => e.into(),
        }
    })
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    check_numbers(&args)?;
    let strategy = match args.strategy {
        StrategyKind::Beam => Strategy::Beam {
            width: args.beam_width,
            length_penalty: args.length_penalty,
        },
        StrategyKind::Sample => Strategy::Sample {
            temperature: args.temperature,
            top_k: args.top_k,
            top_p: args.top_p,
        },
        StrategyKind::Greedy => Strategy::Greedy,
    };
    let settings = JobSettings {
        generate: GenerateOptions {
            decode: DecodeOptions {
                strategy,
                max_new_tokens: args.max_new_tokens,
                no_repeat_ngram: args.no_repeat_ngram,
                seed: args.seed,
            },
            batch_size: args.batch_size,
            score: args.score,
            candidates: args.candidates,
            lm_weight: args.lm_weight,
            mbr: args.mbr,
        },
        min_score: args.min_score,
        chunk_size: args.chunk_size,
    };
    settings.validate()?;
    let device = aigen_model::device::open_device(&args.device)?;
    let dtype = aigen_model::device::InferDtype::parse(&args.dtype, device)?;
    let mut model = Model::load(
        &args.model,
        device,
        settings.needs_discriminator() && args.critic.is_none(),
    )?;
    if let Some(dir) = &args.critic {
        if !settings.needs_discriminator() {
            bail!(
                "--critic scores instructions: give --score, --min-score or --candidates with it"
            );
        }
        model.attach_critic(dir)?;
    }
    model.set_dtype(dtype);
    let prefix = model.prefix.clone();
    let connectivity = args.data.connectivity_dir()?;
    let objects = match args.data.bboxes_path() {
        Some(p) => Some(super::load_objects(&p, &args.data.detections)?),
        None if prefix.use_objects => {
            bail!("this model reads object names: give --bboxes <file> (or --data-root)")
        }
        None => None,
    };
    // One store serves the speaker and the critic: each that reads it fixes its width.
    let speaker_width = prefix
        .use_visual
        .then_some(model.generator.config.prefix.visual_width as usize);
    let critic_width = model.critic.as_ref().and_then(|c| c.visual_width());
    let width = match (speaker_width, critic_width) {
        (Some(s), Some(c)) if s != c => bail!(
            "the speaker reads image features of width {s}, the critic of width {c}: one --features file cannot serve both"
        ),
        (s, c) => s.or(c),
    };
    let reader = match speaker_width {
        Some(_) => "this model",
        None => "the critic",
    };
    let features = super::features_for(
        args.features.as_deref(),
        width,
        reader,
        "neither the speaker nor a critic reads image features",
    )?;
    let items = load_trajectories(&args.input, objects.as_ref())?;
    let conditioning = Conditioning {
        graphs: GraphSet::new(connectivity),
        objects,
        features,
        options: prefix,
    };
    let mut job = Job::plan(
        &model,
        &args.model,
        &args.input,
        items,
        conditioning,
        settings,
        &args.out,
    )?;
    let shard_dir = job.shard_dir().to_owned();
    let argv: Vec<String> = std::env::args().collect();
    write_atomic(
        &shard_dir.join("command.json"),
        serde_json::to_string(&argv)?.as_bytes(),
    )?;
    if args.explain {
        let path = job.explain()?;
        eprintln!(
            "wrote {} (each trajectory's prompt in words)",
            path.display()
        );
    }
    let pending = with_redo_hint(job.pending(args.shard, args.redo_damaged), &shard_dir)?;
    super::run_chunks(&mut job, pending, "generate", "trajectories")?;
    if args.shard.is_some() {
        super::say_shard_done(&job, "aigen merge", &args.out);
        return Ok(Outcome::Ok);
    }
    report(with_redo_hint(job.finish(), &shard_dir)?)
}

/// Prints what finishing wrote; trajectories without an instruction are findings (exit 1).
fn report(s: Summary) -> anyhow::Result<Outcome> {
    if let Some(min) = s.min_score {
        eprintln!(
            "kept {} of {} instructions ({} scored below --min-score {min})",
            s.kept,
            s.total,
            s.total - s.kept
        );
    }
    eprintln!(
        "wrote {} ({} trajectories) and {}",
        s.out.display(),
        s.total,
        s.provenance.display()
    );
    if s.empty.is_empty() {
        return Ok(Outcome::Ok);
    }
    let shown: Vec<&str> = s.empty.iter().take(5).map(String::as_str).collect();
    eprintln!(
        "{} of {} trajectories got an empty instruction (the model produced no tokens), e.g. {}: \
         check the model (its weights, its tokenizer)",
        s.empty.len(),
        s.total,
        shown.join(", ")
    );
    Ok(Outcome::Findings)
}

pub fn merge(args: MergeArgs) -> anyhow::Result<Outcome> {
    report(with_redo_hint(
        aigen_infer::job::merge(&args.shards, &args.out),
        &args.shards,
    )?)
}
