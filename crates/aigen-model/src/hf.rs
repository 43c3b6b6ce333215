//! Hugging Face directories (`config.json` + `model.safetensors`) for the bare language models:
//! load a GPT-2 LM or BERT encoder written by `transformers`, and write one it loads back.

use crate::bert::{self, BertModel};
use crate::config::{read_json, write_json, BertConfig, Gpt2Config};
use crate::error::{ModelError, Result};
use crate::gpt2::{self, Gpt2Model};
use crate::weights::{self, LoadReport};
use std::path::Path;
use tch::nn::VarStore;
use tch::Device;

/// A GPT-2 LM head model owning its parameters (`transformer.*`, HF names).
pub struct Gpt2Lm {
    pub vs: VarStore,
    pub model: Gpt2Model,
}

impl Gpt2Lm {
    /// Randomly initialised (HF's scheme) from `config` on `device`.
    pub fn new(config: &Gpt2Config, device: Device) -> Result<Self> {
        let vs = VarStore::new(device);
        let model = Gpt2Model::new(vs.root() / "transformer", config)?;
        Ok(Gpt2Lm { vs, model })
    }

    /// Loads `dir/config.json` and `dir/model.safetensors` (strict: see [`weights::load`]).
    pub fn from_hf_dir(dir: &Path, device: Device) -> Result<(Self, LoadReport)> {
        let config: Gpt2Config = read_json(&dir.join("config.json"))?;
        let lm = Self::new(&config, device)?;
        let report = weights::load(
            &lm.vs,
            &dir.join("model.safetensors"),
            |k| gpt2::hf_key_use(k, ""),
            |_| false,
        )?;
        Ok((lm, report))
    }

    /// Writes a `GPT2LMHeadModel` directory that `transformers` loads (`from_pretrained`).
    pub fn save_hf_dir(&self, dir: &Path) -> Result<()> {
        save_dir(dir, &self.model.config, &weights::named_vars(&self.vs))
    }
}

/// A BERT encoder owning its parameters (HF `BertModel` names, no pooler).
pub struct BertEncoder {
    pub vs: VarStore,
    pub model: BertModel,
}

impl BertEncoder {
    pub fn new(config: &BertConfig, device: Device) -> Result<Self> {
        let vs = VarStore::new(device);
        let model = BertModel::new(vs.root(), config)?;
        Ok(BertEncoder { vs, model })
    }

    /// Loads a HF BERT directory; its pooler and heads are reported as unused.
    pub fn from_hf_dir(dir: &Path, device: Device) -> Result<(Self, LoadReport)> {
        let config: BertConfig = read_json(&dir.join("config.json"))?;
        let enc = Self::new(&config, device)?;
        let report = weights::load(
            &enc.vs,
            &dir.join("model.safetensors"),
            |k| bert::hf_key_use(k, ""),
            |_| false,
        )?;
        Ok((enc, report))
    }

    pub fn save_hf_dir(&self, dir: &Path) -> Result<()> {
        save_dir(dir, &self.model.config, &weights::named_vars(&self.vs))
    }
}

pub(crate) fn save_dir<C: serde::Serialize>(
    dir: &Path,
    config: &C,
    tensors: &[(String, tch::Tensor)],
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| ModelError::io(dir, e))?;
    write_json(&dir.join("config.json"), config)?;
    weights::save(&dir.join("model.safetensors"), tensors)
}
