//! `aigen bench decode`: greedy decoding speed of a randomly initialised GPT-2 with the KV cache,
//! the Rust side of `scripts/bench/model_decode_hf.py` (HF `generate`). Needs the `model` feature.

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
}

#[derive(clap::Args)]
pub struct DecodeArgs {
    #[arg(long, default_value_t = 12)]
    layers: i64,
    #[arg(long, default_value_t = 768)]
    hidden: i64,
    #[arg(long, default_value_t = 12)]
    heads: i64,
    #[arg(long, default_value_t = 50257)]
    vocab: i64,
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
    /// libtorch intra-op threads (0 = libtorch's default).
    #[arg(long, default_value_t = 0)]
    threads: i32,
    /// `cpu`, `cuda` or `cuda:N`.
    #[arg(long, default_value = "cpu")]
    device: String,
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(c: BenchCommand) -> anyhow::Result<Outcome> {
    match c {
        BenchCommand::Decode(a) => decode(a),
    }
}

pub(crate) fn parse_device(s: &str) -> anyhow::Result<Device> {
    Ok(match s {
        "cpu" => Device::Cpu,
        "cuda" => Device::Cuda(0),
        other => match other.strip_prefix("cuda:").map(str::parse::<usize>) {
            Some(Ok(i)) => Device::Cuda(i),
            _ => bail!("--device: expected cpu, cuda or cuda:N, got `{other}`"),
        },
    })
}

/// Peak resident memory of this process so far (VmHWM), bytes.
fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

fn decode(a: DecodeArgs) -> anyhow::Result<Outcome> {
    let device = parse_device(&a.device)?;
    if matches!(device, Device::Cuda(_)) && !tch::Cuda::is_available() {
        bail!("--device {}: libtorch sees no CUDA device (see crates/aigen-model/README.md, CUDA build)", a.device);
    }
    if a.threads > 0 {
        tch::set_num_threads(a.threads);
    }
    let kind = match a.dtype.as_str() {
        "f32" => Kind::Float,
        "bf16" => Kind::BFloat16,
        other => bail!("--dtype: expected f32 or bf16, got `{other}`"),
    };
    if a.rounds == 0 {
        bail!("--rounds must be at least 1");
    }
    tch::manual_seed(a.seed as i64);
    let positions = (a.prompt + a.new_tokens as i64).max(1024);
    let config = Gpt2Config::sized(a.vocab, positions, a.hidden, a.layers, a.heads);
    let mut lm = Gpt2Lm::new(&config, device).context("building the model")?;
    if kind == Kind::BFloat16 {
        lm.vs.bfloat16();
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed);
    let ids: Vec<i64> = (0..a.batch * a.prompt)
        .map(|_| rng.gen_range(0..a.vocab))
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
    let peak = peak_rss_bytes().map(|b| b as f64 / 1e9);
    let result = serde_json::json!({
        "impl": "aigen (tch)",
        "device": a.device,
        "dtype": a.dtype,
        "threads": tch::get_num_threads(),
        "layers": a.layers, "hidden": a.hidden, "heads": a.heads, "vocab": a.vocab,
        "batch": a.batch, "prompt": a.prompt, "new_tokens": a.new_tokens,
        "rounds": a.rounds,
        "median_s": median,
        "tokens_per_s": tokens / median,
        "peak_rss_gb": peak,
    });
    println!("{result}");
    Ok(Outcome::Ok)
}
