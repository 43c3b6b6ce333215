//! `aigen bench decode`: greedy decoding speed of a randomly initialised GPT-2 with the KV cache,
//! the Rust side of `scripts/bench/model_decode_hf.py` (HF `generate`); `aigen bench train`: one
//! MLE training step of the generator's language model, the Rust side of
//! `scripts/bench/train_step_hf.py`. Needs the `model` feature.

use crate::Outcome;
use aigen_model::config::Gpt2Config;
use aigen_model::decode::{decode_ids, DecodeOptions};
use aigen_model::hf::Gpt2Lm;
use anyhow::{bail, Context};
use rand::{Rng, SeedableRng};
use std::time::Instant;
use tch::{Device, Kind, Tensor};

#[derive(clap::Subcommand)]
pub enum BenchCommand {
    /// Tokens/s of batched greedy decoding (random weights, EOS never stops a row).
    Decode(DecodeArgs),
    /// Seconds per MLE training step (forward over prefix + instruction, cross-entropy on the
    /// instruction, backward, clipping, Adam), random weights and inputs.
    Train(TrainArgs),
    /// The real bulk job: trajectories/s of `aigen generate`'s decoding on prompts built from an
    /// annotation file (continuous or static batches, f32 or bf16), beside
    /// scripts/bench/generate_hf.py.
    Generate(Box<super::bench_generate::GenerateBenchArgs>),
}

/// What both benchmarks share: the GPT-2's size and where and how it runs.
#[derive(clap::Args)]
pub struct ModelArgs {
    #[arg(long, default_value_t = 12)]
    layers: i64,
    #[arg(long, default_value_t = 768)]
    hidden: i64,
    #[arg(long, default_value_t = 12)]
    heads: i64,
    #[arg(long, default_value_t = 50257)]
    vocab: i64,
    /// libtorch intra-op threads (0 = libtorch's default); a negative count is refused.
    #[arg(long, default_value_t = 0)]
    threads: u16,
    /// `cpu`, `cuda` or `cuda:N`.
    #[arg(long, default_value = "cpu")]
    device: String,
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

impl ModelArgs {
    /// Parses the device (refusing CUDA when libtorch sees none), sets the thread count and
    /// seeds libtorch.
    fn setup(&self) -> anyhow::Result<Device> {
        let device = aigen_model::device::open_device(&self.device)?;
        if self.threads > 0 {
            tch::set_num_threads(self.threads.into());
        }
        tch::manual_seed(self.seed as i64);
        Ok(device)
    }
}

#[derive(clap::Args)]
pub struct TrainArgs {
    #[command(flatten)]
    m: ModelArgs,
    #[arg(long, default_value_t = 6)]
    batch: i64,
    /// Prompt (trajectory prefix) positions per row.
    #[arg(long, default_value_t = 48)]
    prefix: i64,
    /// Instruction tokens per row (the positions the loss is on).
    #[arg(long, default_value_t = 40)]
    text: i64,
    /// Timed steps after one warm-up step; the median is reported.
    #[arg(long, default_value_t = 5)]
    steps: usize,
    #[arg(long, default_value_t = 0.1)]
    dropout: f64,
}

#[derive(clap::Args)]
pub struct DecodeArgs {
    #[command(flatten)]
    m: ModelArgs,
    #[arg(long, default_value_t = 1)]
    batch: i64,
    /// Prompt length in tokens.
    #[arg(long, default_value_t = 16)]
    prompt: i64,
    #[arg(long, default_value_t = 40)]
    new_tokens: usize,
    /// Timed rounds after one warm-up; the median is reported.
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    /// `f32` or `bf16`.
    #[arg(long, default_value = "f32")]
    dtype: String,
}

pub fn run(c: BenchCommand) -> anyhow::Result<Outcome> {
    match c {
        BenchCommand::Decode(a) => decode(a),
        BenchCommand::Train(a) => train(a),
        BenchCommand::Generate(a) => super::bench_generate::run(*a),
    }
}

fn decode(a: DecodeArgs) -> anyhow::Result<Outcome> {
    let device = a.m.setup()?;
    let kind = match a.dtype.as_str() {
        "f32" => Kind::Float,
        "bf16" => Kind::BFloat16,
        other => bail!("--dtype: expected f32 or bf16, got `{other}`"),
    };
    if a.rounds == 0 {
        bail!("--rounds must be at least 1");
    }
    let positions = (a.prompt + a.new_tokens as i64).max(1024);
    let config = Gpt2Config::sized(a.m.vocab, positions, a.m.hidden, a.m.layers, a.m.heads);
    let mut lm = Gpt2Lm::new(&config, device).context("building the model")?;
    if kind == Kind::BFloat16 {
        lm.vs.bfloat16();
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.m.seed);
    let ids: Vec<i64> = (0..a.batch * a.prompt)
        .map(|_| rng.gen_range(0..a.m.vocab))
        .collect();
    let prompt = Tensor::from_slice(&ids)
        .view([a.batch, a.prompt])
        .to_device(device);
    let options = DecodeOptions::greedy(a.new_tokens);
    let mut times = Vec::with_capacity(a.rounds);
    for round in 0..=a.rounds {
        let start = Instant::now();
        let out = decode_ids(&lm.model, &prompt, None, &options).context("decoding")?;
        if let Device::Cuda(_) = device {
            tch::Cuda::synchronize(0);
        }
        let dt = start.elapsed().as_secs_f64();
        let produced: usize = out.tokens.iter().map(Vec::len).sum();
        if produced != a.batch as usize * a.new_tokens {
            bail!(
                "expected {} tokens, decoded {produced}",
                a.batch as usize * a.new_tokens
            );
        }
        if round > 0 {
            times.push(dt);
        }
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let tokens = (a.batch as usize * a.new_tokens) as f64;
    let peak = super::peak_rss_bytes().map(|b| b as f64 / 1e9);
    let result = serde_json::json!({
        "impl": "aigen (tch)",
        "device": a.m.device,
        "dtype": a.dtype,
        "threads": tch::get_num_threads(),
        "layers": a.m.layers, "hidden": a.m.hidden, "heads": a.m.heads, "vocab": a.m.vocab,
        "batch": a.batch, "prompt": a.prompt, "new_tokens": a.new_tokens,
        "rounds": a.rounds,
        "median_s": median,
        "tokens_per_s": tokens / median,
        "peak_rss_gb": peak,
    });
    println!("{result}");
    Ok(Outcome::Ok)
}

/// The generator's MLE step on its language model: embeddings of prefix + instruction in, logits
/// on the instruction positions only (as `Generator::teacher_forced_logits` does), masked
/// cross-entropy, backward, global-norm clipping at 1, the trainer's Adam at lr 2e-4.
fn train(a: TrainArgs) -> anyhow::Result<Outcome> {
    super::tune_allocator_for_training();
    use aigen_train::optim::Adam;
    use aigen_train::trainer::{masked_cross_entropy, mle_update};
    let device = a.m.setup()?;
    if a.steps == 0 || a.text < 1 || a.prefix < 1 {
        bail!("--steps, --prefix and --text must be at least 1");
    }
    let t = a.prefix + a.text;
    let mut config = Gpt2Config::sized(a.m.vocab, t.max(1024), a.m.hidden, a.m.layers, a.m.heads);
    config.resid_pdrop = a.dropout;
    config.embd_pdrop = a.dropout;
    config.attn_pdrop = a.dropout;
    let lm = Gpt2Lm::new(&config, device).context("building the model")?;
    let mut opt = Adam::new(&lm.vs, 0.9, 0.999, 1e-8, 0.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.m.seed);
    let mut ids = |n: i64| -> Tensor {
        let v: Vec<i64> = (0..a.batch * n)
            .map(|_| rng.gen_range(0..a.m.vocab))
            .collect();
        Tensor::from_slice(&v).view([a.batch, n]).to_device(device)
    };
    let (prompt, targets) = (ids(a.prefix), ids(a.text));
    let mask = targets.ones_like();
    let positions = aigen_model::gpt2::arange_positions(a.batch, t, 0, device);
    let mut times = Vec::with_capacity(a.steps);
    for step in 0..=a.steps {
        let start = Instant::now();
        opt.zero_grad();
        let embeds = lm.model.embed_ids(&Tensor::cat(&[&prompt, &targets], 1));
        let hidden = lm.model.forward(
            &aigen_model::gpt2::Gpt2Input {
                embeds: &embeds,
                position_ids: &positions,
                attention_mask: None,
            },
            None,
            true,
        )?;
        let logits = lm.model.logits(&hidden.narrow(1, a.prefix - 1, a.text));
        let loss = masked_cross_entropy(&logits, &targets, &mask, 0.0);
        let _ = loss.double_value(&[]);
        mle_update(&mut opt, &loss, 1.0, 2e-4);
        if let Device::Cuda(_) = device {
            tch::Cuda::synchronize(0);
        }
        if step > 0 {
            times.push(start.elapsed().as_secs_f64());
        }
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let result = serde_json::json!({
        "impl": "aigen (tch)",
        "device": a.m.device,
        "threads": tch::get_num_threads(),
        "layers": a.m.layers, "hidden": a.m.hidden, "heads": a.m.heads, "vocab": a.m.vocab,
        "batch": a.batch, "prefix": a.prefix, "text": a.text, "steps": a.steps,
        "median_step_s": median,
        "peak_rss_gb": super::peak_rss_bytes().map(|b| b as f64 / 1e9),
    });
    println!("{result}");
    Ok(Outcome::Ok)
}
