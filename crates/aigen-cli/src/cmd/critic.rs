//! `aigen critic`: the trajectory–instruction critic (issue #29). `train` fits the
//! discriminator alone on labelled negatives; `eval` reports ROC-AUC per negative kind on a
//! split beside two rules with no learning; `score` scores any instructions against a split's
//! trajectories.

use crate::Outcome;
use aigen_data::annotations::load_episodes;
use aigen_data::GraphSet;
use aigen_infer::conditioning::{Conditioning, Setting};
use aigen_metrics::grounding::Vocabulary;
use aigen_train::config::{DatasetKind, InstructionText};
use aigen_train::critic::data::{critic_data, generated_by_item, read_instructions};
use aigen_train::critic::eval::{eval_set, report};
use aigen_train::critic::{Critic, NegativeKind, NegativePool, PoolIndex, Row};
use aigen_train::{Limits, TrainConfig};
use anyhow::{bail, Context};
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(clap::Subcommand)]
pub enum CriticCommand {
    /// Train a critic: the discriminator alone, on real instructions against negatives of
    /// several kinds; the best model by mean ROC-AUC on the validation items is `<out>/best`.
    Train(TrainArgs),
    /// ROC-AUC of a critic per kind of negative on a split (each item's first instruction
    /// against one negative of each kind), beside two rules with no learning.
    Eval(EvalArgs),
    /// Score instructions against a split's trajectories: one `{"id", "instruction",
    /// "score"}` line per instruction.
    Score(ScoreArgs),
    /// A smaller copy of a critic: only the word pieces of the given texts and of the object
    /// table's names, optionally in half precision (how `models/` ships one under 16 MB).
    Shrink(ShrinkArgs),
}

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Run directory (config, tokenizer, log.jsonl, checkpoints, best/).
    #[arg(long)]
    out: PathBuf,
    /// TOML configuration (`preset = "cpu"` plus `[critic]`, `[discriminator]`, `[prefix]`...).
    #[arg(long, conflicts_with = "preset")]
    config: Option<PathBuf>,
    /// A named preset instead of a file: paper, cpu, demo.
    #[arg(long)]
    preset: Option<String>,
    /// Continue from the run directory's newest checkpoint (same configuration required).
    #[arg(long)]
    resume: bool,
    #[arg(long, value_enum)]
    dataset: Option<DatasetKind>,
    /// Data root laid out like `../shared/data`: over the file's `data.root`, which is over
    /// `AIGEN_DATA`.
    #[arg(long)]
    data_root: Option<PathBuf>,
    #[arg(long)]
    seed: Option<u64>,
    /// `cpu` or `cuda:N`.
    #[arg(long)]
    device: Option<String>,
    /// Override `critic.steps`.
    #[arg(long)]
    steps: Option<u64>,
    /// Prompts in the `benchmark` or `known-goal` setting (the critic judges in the known-goal
    /// one: the goal object is part of the trajectory it reads).
    #[arg(long, value_enum)]
    setting: Option<Setting>,
    /// Tell each instruction token whether it is a token of the path's object names or of the
    /// goal's name (`discriminator.match_cues`).
    #[arg(long)]
    match_cues: bool,
    /// Stop (with a checkpoint) after this many steps, to be resumed later.
    #[arg(long)]
    stop_after: Option<u64>,
    /// Panorama features (.tsv, .hdf5/.h5, .safetensors) the critic reads beside object names
    /// and geometry: sets `data.features` and turns `prefix.use_visual` on.
    #[arg(long)]
    features: Option<PathBuf>,
}

impl TrainArgs {
    fn resolve(&self) -> anyhow::Result<TrainConfig> {
        let mut c = super::train::base_config(
            self.config.as_deref(),
            self.preset.as_deref(),
            &super::train::CommonFlags {
                dataset: self.dataset,
                data_root: self.data_root.clone(),
                seed: self.seed,
                device: self.device.clone(),
            },
        )?;
        if let Some(s) = self.steps {
            c.critic.steps = s;
        }
        if let Some(s) = self.setting {
            c.prefix.setting = s;
        }
        c.discriminator.match_cues |= self.match_cues;
        if let Some(f) = &self.features {
            c.data.features = Some(f.clone());
            c.prefix.use_visual = true;
        }
        // The critic trains alone: the speaker's stages do not run.
        c.adversarial.enabled = false;
        let origin = match &self.config {
            Some(p)
                if self.dataset.is_some()
                    || self.steps.is_some()
                    || self.match_cues
                    || self.features.is_some() =>
            {
                PathBuf::from(format!("{} with the command-line flags", p.display()))
            }
            Some(p) => p.clone(),
            None => PathBuf::from("<command line>"),
        };
        c.validate(&origin)?;
        Ok(c)
    }
}

#[derive(clap::Args)]
pub struct EvalArgs {
    /// A critic directory (`<run>/best`); without one, only the two rules are reported.
    #[arg(long)]
    model: Option<PathBuf>,
    /// The split to evaluate on (full paths with instructions), e.g. REVERIE/REVERIE_val_unseen.json.
    #[arg(long)]
    split: PathBuf,
    /// Generated instructions for the split's items (`{"id", "instruction"}` records): the
    /// `generated` kind.
    #[arg(long)]
    generated: Vec<PathBuf>,
    /// Seed of the negatives drawn for each item (the same seed gives the same pairs).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the report (JSON) here as well as to standard output.
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long, default_value_t = 64)]
    batch_size: usize,
    /// `cpu` or `cuda:N`.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Panorama features, required when the critic reads image features (width checked).
    #[arg(long)]
    features: Option<PathBuf>,
    #[command(flatten)]
    data: super::DataArgs,
}

#[derive(clap::Args)]
pub struct ScoreArgs {
    /// A critic directory (`<run>/best`).
    #[arg(long)]
    model: PathBuf,
    /// The split whose trajectories the instructions are scored against.
    #[arg(long)]
    input: PathBuf,
    /// Instructions: `[{"id", "instruction"}]` or JSON lines, ids of the split's items
    /// (several instructions per id allowed).
    #[arg(long)]
    instructions: PathBuf,
    /// Output JSON lines `{"id", "instruction", "score"}`, in the order of --instructions.
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 64)]
    batch_size: usize,
    /// `cpu` or `cuda:N`.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Panorama features, required when the critic reads image features (width checked).
    #[arg(long)]
    features: Option<PathBuf>,
    #[command(flatten)]
    data: super::DataArgs,
}

#[derive(clap::Args)]
pub struct ShrinkArgs {
    /// A critic directory (`<run>/best`) with a WordPiece tokenizer.
    #[arg(long)]
    model: PathBuf,
    /// Splits whose instructions' word pieces are kept (its training split, e.g.
    /// REVERIE/data_v2/REVERIE_train.json); repeatable.
    #[arg(long, required = true)]
    texts: Vec<PathBuf>,
    /// The new critic directory (must not exist).
    #[arg(long)]
    out: PathBuf,
    /// Store the weights in half precision (read back as float; half the size).
    #[arg(long)]
    half: bool,
    #[command(flatten)]
    data: super::DataArgs,
}

pub fn run(c: CriticCommand) -> anyhow::Result<Outcome> {
    match c {
        CriticCommand::Train(a) => train(a),
        CriticCommand::Eval(a) => eval(a),
        CriticCommand::Score(a) => score(a),
        CriticCommand::Shrink(a) => shrink(a),
    }
}

fn train(a: TrainArgs) -> anyhow::Result<Outcome> {
    super::tune_allocator_for_training();
    let config = a.resolve()?;
    let mut trainer = aigen_train::critic::CriticTrainer::new(config, &a.out, a.resume)?;
    eprintln!(
        "critic: {} validation rows; run directory {}",
        trainer.validation_rows(),
        a.out.display()
    );
    let mut progress = super::progress::Progress::new();
    trainer.run(
        &mut progress,
        Limits {
            stop_at_global_step: a.stop_after,
        },
    )?;
    println!(
        "best mean ROC-AUC {:.4} at step {}; model {}",
        trainer.state.best_mean_auc,
        trainer.state.best_step,
        a.out.join("best").display()
    );
    Ok(Outcome::Ok)
}

/// The split's conditioning for a critic (or, without one, for the rules alone).
fn conditioning(
    data: &super::DataArgs,
    features: Option<&Path>,
    critic: Option<&Critic>,
) -> anyhow::Result<(Conditioning, Vocabulary)> {
    let objects = data
        .objects()?
        .context("the critic needs the object boxes: give --bboxes or --data-root")?;
    let vocab = Vocabulary::from_table(&objects);
    let options = match critic {
        Some(c) => c.prefix.clone(),
        None => TrainConfig::preset("cpu").expect("the cpu preset").prefix,
    };
    let width = critic.and_then(Critic::visual_width);
    let nobody = match critic {
        Some(_) => "this critic reads no image features",
        None => "the rules read no image features",
    };
    let features = super::features_for(features, width, "this critic", nobody)?;
    Ok((
        Conditioning {
            graphs: GraphSet::new(data.connectivity_dir()?),
            objects: Some(objects),
            features,
            options,
        },
        vocab,
    ))
}

fn open_critic(dir: Option<&Path>, device: &str) -> anyhow::Result<Option<Critic>> {
    dir.map(|d| {
        let device = aigen_model::device::open_device(device)?;
        Critic::load(d, device).with_context(|| format!("--model {}", d.display()))
    })
    .transpose()
}

fn eval(a: EvalArgs) -> anyhow::Result<Outcome> {
    let critic = open_critic(a.model.as_deref(), &a.device)?;
    let (mut cond, vocab) = conditioning(&a.data, a.features.as_deref(), critic.as_ref())?;
    let episodes = load_episodes(&a.split)?;
    let file = a.split.display().to_string();
    let data = critic_data(
        &mut cond,
        critic.as_ref().map(|c| &c.tokenizer),
        &vocab,
        &episodes,
        &file,
    )?;
    let generated = generated_by_item(&a.generated, &[&data])?
        .pop()
        .unwrap_or_default();
    let index = PoolIndex::new(&data.items, generated);
    let mut kinds: Vec<NegativeKind> = NegativeKind::ALL
        .into_iter()
        .filter(|k| *k != NegativeKind::Generated)
        .collect();
    if index.has_generated() {
        kinds.push(NegativeKind::Generated);
    }
    let set = eval_set(
        &NegativePool::new(&data.items, &vocab, &index),
        data.items.len(),
        &kinds,
        a.seed,
    );
    let r = report(critic.as_ref(), &vocab, &data, &set, a.batch_size)?;
    let text = serde_json::to_string_pretty(&r)?;
    if let Some(out) = &a.out {
        aigen_data::json::write_atomic(out, format!("{text}\n").as_bytes())?;
    }
    println!("{text}");
    Ok(Outcome::Ok)
}

fn score(a: ScoreArgs) -> anyhow::Result<Outcome> {
    let critic = open_critic(Some(&a.model), &a.device)?.expect("a model");
    let (mut cond, vocab) = conditioning(&a.data, a.features.as_deref(), Some(&critic))?;
    let episodes = load_episodes(&a.input)?;
    let file = a.input.display().to_string();
    let data = critic_data(&mut cond, Some(&critic.tokenizer), &vocab, &episodes, &file)?;
    let index = data.index();
    let pairs = read_instructions(&a.instructions, &index)?;
    if pairs.is_empty() {
        bail!("{}: no instructions to score", a.instructions.display());
    }
    let texts: Vec<&str> = pairs.iter().map(|(_, t)| t.as_str()).collect();
    let tokens = aigen_metrics::tokenize::tokenize_call(&texts);
    let rows: Vec<Row> = pairs
        .iter()
        .zip(&tokens)
        .map(|((id, _), t)| {
            let i = index[id.as_str()];
            Row {
                input: &data.inputs[i],
                cues: &data.cues[i],
                text: t,
            }
        })
        .collect();
    let (scores, cut) = critic.score(&rows, a.batch_size)?;
    let mut out = Vec::new();
    for ((id, text), s) in pairs.iter().zip(&scores) {
        let line = serde_json::json!({"id": id, "instruction": text, "score": s});
        writeln!(out, "{line}")?;
    }
    aigen_data::json::write_atomic(&a.out, &out)?;
    let cut_note = if cut > 0 {
        format!(
            "; {cut} cut to critic.max_instruction_tokens = {}",
            critic.max_tokens
        )
    } else {
        String::new()
    };
    println!(
        "scored {} instructions of {} items into {}{cut_note}",
        scores.len(),
        index.len(),
        a.out.display()
    );
    Ok(Outcome::Ok)
}

fn shrink(a: ShrinkArgs) -> anyhow::Result<Outcome> {
    if a.out.exists() {
        bail!("--out {} exists: give a new directory", a.out.display());
    }
    let critic = open_critic(Some(&a.model), "cpu")?.expect("a model");
    let objects = a
        .data
        .objects()?
        .context("shrink keeps the object table's names: give --bboxes or --data-root")?;
    let mut names: Vec<String> = objects
        .iter()
        .flat_map(|(_, objs)| objs.iter().map(|o| o.display_name()))
        .collect();
    names.sort();
    names.dedup();
    let mut raw = Vec::new();
    for path in &a.texts {
        for e in load_episodes(path)? {
            raw.extend(e.instructions);
        }
    }
    // The critic reads coco-caption tokens; keep the pieces of that form.
    let texts = aigen_train::dataset::in_training_form(&raw, InstructionText::Coco);
    let small = critic
        .shrunk(&texts, &names)
        .with_context(|| format!("--model {}", a.model.display()))?;
    let read = |f: &str| {
        std::fs::read_to_string(a.model.join(f))
            .with_context(|| format!("--model {}: reading {f}", a.model.display()))
    };
    let mut summary: serde_json::Value =
        serde_json::from_str(&read(aigen_train::critic::CRITIC_MARKER)?)?;
    let (before, after) = (critic.tokenizer.vocab_size(), small.tokenizer.vocab_size());
    summary["shrunk"] = serde_json::json!({
        "from": a.model.display().to_string(),
        "texts": a.texts.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "instructions": texts.len(),
        "object_names": names.len(),
        "vocab_before": before,
        "vocab_after": after,
        "weights": if a.half { "f16" } else { "f32" },
    });
    let tmp = PathBuf::from(format!("{}.tmp", a.out.display()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).with_context(|| format!("removing {}", tmp.display()))?;
    }
    let kind = if a.half {
        tch::Kind::Half
    } else {
        tch::Kind::Float
    };
    let config = read(aigen_infer::model::TRAIN_CONFIG)?;
    // Written whole under `<out>.tmp`, then renamed; a failure on the way leaves neither.
    let written = std::fs::create_dir_all(&tmp)
        .with_context(|| format!("creating {}", tmp.display()))
        .and_then(|()| Ok(small.save_as(&tmp, &config, &summary, kind)?))
        .and_then(|()| {
            std::fs::rename(&tmp, &a.out)
                .with_context(|| format!("renaming {} to {}", tmp.display(), a.out.display()))
        });
    if let Err(e) = written {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    println!(
        "{}: {before} -> {after} tokens ({} instructions, {} object names){}",
        a.out.display(),
        texts.len(),
        names.len(),
        if a.half { ", half precision" } else { "" }
    );
    Ok(Outcome::Ok)
}
