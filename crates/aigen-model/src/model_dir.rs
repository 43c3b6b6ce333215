//! The on-disk model directory. A generator directory holds `aigen_generator.json`
//! ([`GeneratorConfig`]), `model.safetensors` (every variable under its own name) and, when
//! given, `tokenizer.json`; a discriminator directory the same with `aigen_discriminator.json`.
//! Save -> load -> save reproduces every file byte for byte. [`export_lm`] writes the generator's
//! language model alone as a plain HF GPT-2 directory (`config.json` + `model.safetensors` with
//! `transformer.*` keys), which `transformers.GPT2LMHeadModel.from_pretrained` loads.

use crate::config::{read_json, write_json};
use crate::discriminator::{Discriminator, DiscriminatorConfig};
use crate::error::{ModelError, Result};
use crate::generator::{Generator, GeneratorConfig};
use crate::hf::save_dir;
use crate::weights::{self, KeyUse};
use std::path::Path;
use tch::Device;

pub const GENERATOR_CONFIG: &str = "aigen_generator.json";
pub const DISCRIMINATOR_CONFIG: &str = "aigen_discriminator.json";
pub const WEIGHTS: &str = "model.safetensors";
pub const TOKENIZER: &str = "tokenizer.json";

fn prepare(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| ModelError::io(dir, e))
}

/// Copies a tokenizer file into the directory (as `tokenizer.json`).
pub fn save_tokenizer(dir: &Path, tokenizer_json: &Path) -> Result<()> {
    prepare(dir)?;
    std::fs::copy(tokenizer_json, dir.join(TOKENIZER))
        .map_err(|e| ModelError::io(tokenizer_json, e))?;
    Ok(())
}

pub fn save_generator(generator: &Generator, dir: &Path) -> Result<()> {
    prepare(dir)?;
    write_json(&dir.join(GENERATOR_CONFIG), &generator.config)?;
    weights::save(&dir.join(WEIGHTS), &weights::named_vars(&generator.vs))
}

/// Builds a model whose random initialisation the loaded weights then replace. The
/// initialisation still draws from libtorch's global generator, so it holds
/// [`crate::torch_rng_lock`]: a load in one thread (a trainer entering its adversarial stage)
/// must not draw between another thread's seeding and its dropout.
fn new_under_rng_lock<T>(build: impl FnOnce() -> Result<T>) -> Result<T> {
    let _rng = crate::torch_rng_lock();
    build()
}

/// Loads a generator directory strictly (every variable present, nothing extra).
pub fn load_generator(dir: &Path, device: Device) -> Result<Generator> {
    let config: GeneratorConfig = read_json(&dir.join(GENERATOR_CONFIG))?;
    let generator = new_under_rng_lock(|| Generator::new(&config, device))?;
    weights::load(
        &generator.vs,
        &dir.join(WEIGHTS),
        |k| KeyUse::Var(k.to_string()),
        |_| false,
    )?;
    Ok(generator)
}

pub fn save_discriminator(discriminator: &Discriminator, dir: &Path) -> Result<()> {
    save_discriminator_as(discriminator, dir, tch::Kind::Float)
}

/// [`save_discriminator`] with the weights stored as `kind` (half precision halves a shipped
/// critic; loading casts back to the model's float).
pub fn save_discriminator_as(
    discriminator: &Discriminator,
    dir: &Path,
    kind: tch::Kind,
) -> Result<()> {
    prepare(dir)?;
    write_json(&dir.join(DISCRIMINATOR_CONFIG), &discriminator.config)?;
    let vars: Vec<(String, tch::Tensor)> = weights::named_vars(&discriminator.vs)
        .into_iter()
        .map(|(n, t)| (n, t.to_kind(kind)))
        .collect();
    weights::save(&dir.join(WEIGHTS), &vars)
}

pub fn load_discriminator(dir: &Path, device: Device) -> Result<Discriminator> {
    let config: DiscriminatorConfig = read_json(&dir.join(DISCRIMINATOR_CONFIG))?;
    let discriminator = new_under_rng_lock(|| Discriminator::new(&config, device))?;
    weights::load(
        &discriminator.vs,
        &dir.join(WEIGHTS),
        |k| KeyUse::Var(k.to_string()),
        |_| false,
    )?;
    Ok(discriminator)
}

/// Writes the generator's GPT-2 as a plain HF directory (the prefix is not part of it).
/// Refused for a copying generator: `GPT2LMHeadModel` has no copy head, so the exported model
/// would write other instructions than the one it came from.
pub fn export_lm(generator: &Generator, dir: &Path) -> Result<()> {
    if generator.copy.is_some() {
        return Err(ModelError::config(
            "copy",
            "this generator copies object names from its prompt (a pointer-generator head); a \
             Hugging Face GPT2LMHeadModel cannot represent that, so it is not exported",
        ));
    }
    let lm: Vec<_> = weights::named_vars(&generator.vs)
        .into_iter()
        .filter(|(n, _)| n.starts_with("transformer."))
        .collect();
    let mut config = generator.config.gpt2.clone();
    config.bos_token_id = Some(generator.config.bos_token_id);
    config.eos_token_id = Some(generator.config.eos_token_id);
    save_dir(dir, &config, &lm)
}

/// Reads a generator config without building the model (for tools that only inspect).
pub fn read_generator_config(dir: &Path) -> Result<GeneratorConfig> {
    read_json(&dir.join(GENERATOR_CONFIG))
}
