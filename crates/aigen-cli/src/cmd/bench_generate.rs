//! `aigen bench generate`: the real bulk job as a benchmark. Prompts are built from an annotation
//! file exactly as `aigen generate` builds them (the model directory's tokenizer and prompt
//! settings); a trained model stops at its own EOS, random weights (`--random-weights`) stop
//! where the item's human instruction does, with the same forcing on HF's side
//! (`scripts/bench/generate_hf.py`, which reads what `--export` writes). One configuration per
//! run, so the peak RSS is that configuration's.

use crate::Outcome;
use aigen_data::annotations::load_episodes;
use aigen_data::GraphSet;
use aigen_infer::conditioning::Conditioning;
use aigen_infer::Model;
use aigen_model::continuous::{Request, Schedule};
use aigen_model::decode::DecodeOptions;
use aigen_model::device::InferDtype;
use aigen_model::generator::{Generator, GeneratorConfig};
use anyhow::{bail, Context};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tch::Tensor;

/// `--lengths`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Lengths {
    Auto,
    Human,
    Eos,
}

/// `--schedule`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ScheduleArg {
    Continuous,
    Static,
}

#[derive(clap::Args)]
pub struct GenerateBenchArgs {
    /// Model directory: its tokenizer and `[prefix]` settings build the prompts, its weights
    /// decode (unless `--random-weights`).
    #[arg(long)]
    pub model: PathBuf,
    /// An R2R/REVERIE annotation file (trajectories with full paths).
    #[arg(long)]
    pub input: PathBuf,
    #[command(flatten)]
    pub data: super::DataArgs,
    /// Replace the weights by random ones: `paper` (GPT-2 12 x 768, vocabulary 50257) or
    /// `model` (the model's own sizes). Output lengths are then forced to the human ones.
    #[arg(long)]
    pub random_weights: Option<String>,
    /// Output lengths: `auto` (the human instruction's token count with random weights, the
    /// model's own EOS otherwise), `human` or `eos`.
    #[arg(long, value_enum, default_value_t = Lengths::Auto)]
    pub lengths: Lengths,
    /// Trajectories to generate: the file's, repeated in order as often as needed
    /// (default: each once).
    #[arg(long)]
    pub items: Option<usize>,
    /// Rows decoded at once (slots of continuous batching, or the static batch size).
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// `continuous` (aigen generate's schedule) or `static` (HF generate's: a batch runs until
    /// its longest row ends).
    #[arg(long, value_enum, default_value_t = ScheduleArg::Continuous)]
    pub schedule: ScheduleArg,
    /// `f32`, `bf16` or `auto`.
    #[arg(long, default_value = "f32")]
    pub dtype: String,
    #[arg(long, default_value_t = 60)]
    pub max_new_tokens: usize,
    #[arg(long, default_value_t = 3)]
    pub no_repeat_ngram: usize,
    /// libtorch intra-op threads (0 = libtorch's default); a negative count is refused.
    #[arg(long, default_value_t = 0)]
    pub threads: u16,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also write, for scripts/bench/generate_hf.py: `hf/` (the GPT-2 as a transformers
    /// directory), `prompts.safetensors` (f32 prompt embeddings, lengths, forced lengths),
    /// `meta.json` and `aigen_tokens.jsonl` (this run's tokens).
    #[arg(long)]
    pub export: Option<PathBuf>,
    /// `cpu`, `cuda` or `cuda:N`.
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

pub fn run(a: GenerateBenchArgs) -> anyhow::Result<Outcome> {
    if a.batch == 0 {
        bail!("--batch must be at least 1");
    }
    if a.threads > 0 {
        tch::set_num_threads(a.threads.into());
    }
    let device = aigen_model::device::open_device(&a.device)?;
    let dtype = InferDtype::parse(&a.dtype, device)?;
    let mut model = bench_model(&a, device)?;
    let random = a.random_weights.is_some();
    let human = match a.lengths {
        Lengths::Human => true,
        Lengths::Eos => false,
        Lengths::Auto => random,
    };

    // Trajectories and their human instructions' lengths, as `aigen generate` reads them.
    let objects = match a.data.bboxes_path() {
        Some(p) => Some(super::load_objects(&p, &a.data.detections)?),
        None if model.prefix.use_objects => {
            bail!("this model reads object names: give --bboxes <file> (or --data-root)")
        }
        None => None,
    };
    if model.prefix.use_visual {
        bail!("this model reads visual features, which the benchmark does not load: use a model without them");
    }
    let base = aigen_data::sample::load_trajectories(&a.input, objects.as_ref())?;
    if base.is_empty() {
        bail!("{}: no trajectories", a.input.display());
    }
    let human_lengths = if human {
        human_lengths(&a, &model)?
    } else {
        Vec::new()
    };
    let n = a.items.unwrap_or(base.len());
    if n == 0 {
        bail!("--items must be at least 1");
    }
    let items: Vec<_> = (0..n).map(|i| base[i % base.len()].clone()).collect();
    let mut conditioning = Conditioning {
        graphs: GraphSet::new(a.data.connectivity_dir()?),
        objects,
        features: None,
        options: model.prefix.clone(),
    };
    let started = Instant::now();
    let inputs = model.inputs(&mut conditioning, &items, &a.input.display().to_string())?;
    let prompt_s = started.elapsed().as_secs_f64();

    let config = model.generator.config.prefix.clone();
    let requests: Vec<Request> = inputs
        .iter()
        .enumerate()
        .map(|(i, x)| Request {
            prompt_len: x.prompt_len(&config),
            seed: i as u64,
            force_length: human.then(|| human_lengths[i % base.len()].min(a.max_new_tokens)),
        })
        .collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| (requests[i].prompt_len, i));
    let options = DecodeOptions {
        no_repeat_ngram: a.no_repeat_ngram,
        ..DecodeOptions::greedy(a.max_new_tokens)
    };
    let schedule = match a.schedule {
        ScheduleArg::Static => Schedule::static_batches(a.batch),
        ScheduleArg::Continuous => Schedule::continuous(a.batch),
    };
    if let Some(dir) = &a.export {
        export_prompts(&model, &inputs, &requests, &options, dir)?;
    }
    model.set_dtype(dtype);
    let g = &model.generator;
    // Warm-up: the first batch of the job.
    let warm: Vec<usize> = (0..a.batch.min(n)).collect();
    let sub = |idx: &[usize]| -> (Vec<_>, Vec<Request>) {
        (
            idx.iter().map(|&i| inputs[i].clone()).collect(),
            idx.iter().map(|&i| requests[i].clone()).collect(),
        )
    };
    let (wi, wr) = sub(&warm);
    g.generate_continuous(&wi, &wr, &warm, &options, &schedule)?;
    let started = Instant::now();
    let (decoded, stats) =
        g.generate_continuous(&inputs, &requests, &order, &options, &schedule)?;
    if let tch::Device::Cuda(i) = device {
        tch::Cuda::synchronize(i as i64);
    }
    let wall = started.elapsed().as_secs_f64();
    if let Some(dir) = &a.export {
        let mut text = String::new();
        for (i, d) in decoded.iter().enumerate() {
            text.push_str(&serde_json::json!({"i": i, "tokens": d.tokens}).to_string());
            text.push('\n');
        }
        aigen_data::json::write_atomic(&dir.join("aigen_tokens.jsonl"), text.as_bytes())?;
    }
    let generated = stats.useful_row_steps;
    let prompt_mean = requests.iter().map(|r| r.prompt_len).sum::<usize>() as f64 / n as f64;
    let gcfg = &g.config.gpt2;
    let result = serde_json::json!({
        "impl": "aigen",
        "schedule": super::value_name(&a.schedule),
        "dtype": dtype.name(),
        // The rows that could run at once: never more than the items.
        "batch": a.batch.min(n),
        "batch_requested": a.batch,
        "threads": tch::get_num_threads(),
        "device": a.device,
        "weights": if random { format!("random ({})", a.random_weights.as_deref().unwrap_or("")) } else { a.model.display().to_string() },
        "layers": gcfg.n_layer, "hidden": gcfg.n_embd, "vocab": gcfg.vocab_size,
        "lengths": if human { "human (forced)" } else { "model EOS" },
        "items": n,
        "prompt_mean": prompt_mean,
        "prompt_build_s": prompt_s,
        "wall_s": wall,
        "trajectories_per_s": n as f64 / wall,
        "generated_tokens": generated,
        "tokens_per_s": generated as f64 / wall,
        "padded_waste": stats.padded_waste(),
        "decode_steps": stats.steps,
        "prefills": stats.prefills,
        "prefill_padding": 1.0 - stats.prefill_real_positions as f64 / stats.prefill_positions.max(1) as f64,
        "peak_rss_gb": super::peak_rss_bytes().map(|b| b as f64 / 1e9),
        "export": a.export.is_some(),
    });
    println!("{result}");
    Ok(Outcome::Ok)
}

/// The model of `--model`, or with seeded random weights of its own or the paper's sizes.
fn bench_model(a: &GenerateBenchArgs, device: tch::Device) -> anyhow::Result<Model> {
    let mut model = Model::load(&a.model, device, false)?;
    if let Some(size) = &a.random_weights {
        tch::manual_seed(a.seed as i64);
        let own = &model.generator.config;
        let config = match size.as_str() {
            // The paper's GPT-2 as it is: no copy head, so it exports to Hugging Face.
            "paper" => GeneratorConfig {
                prefix: own.prefix.clone(),
                ..GeneratorConfig::paper()
            },
            "model" => own.clone(),
            other => bail!("--random-weights: expected paper or model, got `{other}`"),
        };
        model.generator = Generator::new(&config, device).context("building the model")?;
    }
    Ok(model)
}

/// The token length of each record's first human instruction (the lengths forced with
/// random weights).
fn human_lengths(a: &GenerateBenchArgs, model: &Model) -> anyhow::Result<Vec<usize>> {
    let episodes = load_episodes(&a.input)?;
    episodes
        .iter()
        .map(|e| {
            let text = e.instructions.first().ok_or_else(|| {
                anyhow::anyhow!(
                    "{}: record {}: field `instructions`: empty, so there is no human length to force",
                    a.input.display(),
                    e.item_id
                )
            })?;
            Ok(model.tokenizer.encode(text)?.len())
        })
        .collect()
}

/// Writes what scripts/bench/generate_hf.py reads (f32, before any cast).
fn export_prompts(
    model: &Model,
    inputs: &[aigen_model::batch::TrajectoryInput],
    requests: &[Request],
    options: &DecodeOptions,
    dir: &Path,
) -> anyhow::Result<()> {
    let g = &model.generator;
    if g.copy.is_some() {
        bail!(
            "--export: this generator copies object names from its prompt (a pointer-generator \
             head), which a Hugging Face GPT2LMHeadModel cannot represent"
        );
    }
    let _guard = tch::no_grad_guard();
    // The decoder as an untied GPT2LMHeadModel that computes exactly what aigen's does: text
    // tokens enter as `wte + segment[text]` (the input table), logits come from `wte` alone.
    let hf = dir.join("hf");
    std::fs::create_dir_all(&hf).with_context(|| format!("creating {}", hf.display()))?;
    let text_segment = g.prefix.segment.get(aigen_model::batch::SEGMENT_TEXT);
    let mut tensors: Vec<(String, Tensor)> = Vec::new();
    for (name, t) in aigen_model::weights::named_vars(&g.vs) {
        if name == "transformer.wte.weight" {
            tensors.push(("lm_head.weight".into(), t.shallow_clone()));
            tensors.push((name, &t + text_segment.unsqueeze(0)));
        } else if name.starts_with("transformer.") {
            tensors.push((name, t));
        }
    }
    let mut config = g.config.gpt2.clone();
    config.tie_word_embeddings = false;
    config.bos_token_id = Some(g.config.bos_token_id);
    config.eos_token_id = Some(g.config.eos_token_id);
    aigen_data::json::write_atomic(
        &hf.join("config.json"),
        serde_json::to_string_pretty(&config)?.as_bytes(),
    )?;
    aigen_model::weights::save(&hf.join("model.safetensors"), &tensors)?;
    let vocab = g.config.gpt2.vocab_size;
    let pmax = requests.iter().map(|r| r.prompt_len).max().unwrap_or(1) as i64;
    let h = g.config.gpt2.n_embd;
    let n = inputs.len() as i64;
    let embeds = Tensor::zeros([n, pmax, h], (tch::Kind::Float, tch::Device::Cpu));
    for (i, x) in inputs.iter().enumerate() {
        let prefix =
            aigen_model::batch::PrefixBatch::new(std::slice::from_ref(x), &g.config.prefix, vocab)?
                .to_device(g.device());
        let (e, _, _) = g.prefix_state(&prefix)?;
        let p = e.size()[1];
        embeds.get(i as i64).narrow(0, 0, p).copy_(
            &e.get(0)
                .to_kind(tch::Kind::Float)
                .to_device(tch::Device::Cpu),
        );
    }
    let lens: Vec<i64> = requests.iter().map(|r| r.prompt_len as i64).collect();
    let forced: Vec<i64> = requests
        .iter()
        .map(|r| r.force_length.map_or(-1, |l| l as i64))
        .collect();
    aigen_model::weights::save(
        &dir.join("prompts.safetensors"),
        &[
            ("embeds".to_string(), embeds),
            ("prompt_len".to_string(), Tensor::from_slice(&lens)),
            ("new_tokens".to_string(), Tensor::from_slice(&forced)),
        ],
    )?;
    let meta = serde_json::json!({
        "eos_token_id": g.config.eos_token_id,
        "max_new_tokens": options.max_new_tokens,
        "no_repeat_ngram": options.no_repeat_ngram,
        "n_items": n,
    });
    aigen_data::json::write_atomic(&dir.join("meta.json"), meta.to_string().as_bytes())?;
    Ok(())
}
