//! Model configurations. GPT-2 and BERT configs use Hugging Face `config.json` field names, so a
//! HF checkpoint's config deserialises directly; fields we do not interpret are kept in `extra`
//! and written back unchanged, so a config round-trips.

use crate::error::{ModelError, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

type Extra = serde_json::Map<String, serde_json::Value>;

/// Feed-forward activation named as in HF configs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// Exact (erf) GELU: HF `gelu`.
    Gelu,
    /// Tanh-approximated GELU: HF `gelu_new` / `gelu_pytorch_tanh` (GPT-2's).
    GeluTanh,
    Relu,
    Silu,
}

impl Activation {
    pub fn parse(field: &str, name: &str) -> Result<Self> {
        match name {
            "gelu" => Ok(Activation::Gelu),
            "gelu_new" | "gelu_pytorch_tanh" | "gelu_fast" => Ok(Activation::GeluTanh),
            "relu" => Ok(Activation::Relu),
            "silu" | "swish" => Ok(Activation::Silu),
            other => Err(ModelError::config(
                field,
                format!("unsupported activation `{other}`"),
            )),
        }
    }

    pub fn apply(self, x: &tch::Tensor) -> tch::Tensor {
        match self {
            Activation::Gelu => x.gelu("none"),
            Activation::GeluTanh => x.gelu("tanh"),
            Activation::Relu => x.relu(),
            Activation::Silu => x.silu(),
        }
    }
}

fn default_true() -> bool {
    true
}

/// GPT-2 (`GPT2Config`) with HF field names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gpt2Config {
    pub vocab_size: i64,
    pub n_positions: i64,
    pub n_embd: i64,
    pub n_layer: i64,
    pub n_head: i64,
    #[serde(default)]
    pub n_inner: Option<i64>,
    #[serde(default = "gpt2_activation")]
    pub activation_function: String,
    #[serde(default = "dropout_default")]
    pub resid_pdrop: f64,
    #[serde(default = "dropout_default")]
    pub embd_pdrop: f64,
    #[serde(default = "dropout_default")]
    pub attn_pdrop: f64,
    #[serde(default = "gpt2_eps")]
    pub layer_norm_epsilon: f64,
    #[serde(default = "init_range")]
    pub initializer_range: f64,
    #[serde(default)]
    pub bos_token_id: Option<i64>,
    #[serde(default)]
    pub eos_token_id: Option<i64>,
    #[serde(default = "default_true")]
    pub scale_attn_weights: bool,
    #[serde(default)]
    pub scale_attn_by_inverse_layer_idx: bool,
    #[serde(default)]
    pub reorder_and_upcast_attn: bool,
    #[serde(default = "default_true")]
    pub tie_word_embeddings: bool,
    #[serde(flatten)]
    pub extra: Extra,
}

fn gpt2_activation() -> String {
    "gelu_new".into()
}
fn dropout_default() -> f64 {
    0.1
}
fn gpt2_eps() -> f64 {
    1e-5
}
fn init_range() -> f64 {
    0.02
}

impl Gpt2Config {
    /// The paper's "medium" generator: L=12, d=768, H=12 over GPT-2's 50257-token vocabulary.
    pub fn paper() -> Self {
        Self::sized(50257, 1024, 768, 12, 12)
    }

    /// A config with the given sizes and GPT-2's defaults elsewhere.
    pub fn sized(vocab: i64, positions: i64, hidden: i64, layers: i64, heads: i64) -> Self {
        let mut extra = Extra::new();
        extra.insert("model_type".into(), "gpt2".into());
        extra.insert(
            "architectures".into(),
            serde_json::json!(["GPT2LMHeadModel"]),
        );
        Gpt2Config {
            vocab_size: vocab,
            n_positions: positions,
            n_embd: hidden,
            n_layer: layers,
            n_head: heads,
            n_inner: None,
            activation_function: gpt2_activation(),
            resid_pdrop: 0.1,
            embd_pdrop: 0.1,
            attn_pdrop: 0.1,
            layer_norm_epsilon: 1e-5,
            initializer_range: 0.02,
            bos_token_id: Some(vocab - 1),
            eos_token_id: Some(vocab - 1),
            scale_attn_weights: true,
            scale_attn_by_inverse_layer_idx: false,
            reorder_and_upcast_attn: false,
            tie_word_embeddings: true,
            extra,
        }
    }

    pub fn inner(&self) -> i64 {
        self.n_inner.unwrap_or(4 * self.n_embd)
    }

    pub fn activation(&self) -> Result<Activation> {
        Activation::parse("activation_function", &self.activation_function)
    }

    /// Rejects configs this implementation would compute differently from HF.
    pub fn validate(&self) -> Result<()> {
        positive("vocab_size", self.vocab_size)?;
        positive("n_positions", self.n_positions)?;
        positive("n_layer", self.n_layer)?;
        positive("n_head", self.n_head)?;
        if self.n_embd <= 0 || self.n_embd % self.n_head != 0 {
            return Err(ModelError::config(
                "n_embd",
                format!(
                    "{} is not a positive multiple of n_head {}",
                    self.n_embd, self.n_head
                ),
            ));
        }
        if !self.scale_attn_weights
            || self.scale_attn_by_inverse_layer_idx
            || self.reorder_and_upcast_attn
        {
            return Err(ModelError::config(
                "scale_attn_weights",
                "only standard scaled attention (scale_attn_weights=true, no inverse-layer scaling, no reorder/upcast) is implemented",
            ));
        }
        if !self.tie_word_embeddings {
            return Err(ModelError::config(
                "tie_word_embeddings",
                "GPT-2's LM head is tied to wte; untied heads are not supported",
            ));
        }
        self.activation()?;
        Ok(())
    }
}

/// BERT (`BertConfig`) with HF field names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BertConfig {
    pub vocab_size: i64,
    pub hidden_size: i64,
    pub num_hidden_layers: i64,
    pub num_attention_heads: i64,
    pub intermediate_size: i64,
    #[serde(default = "bert_activation")]
    pub hidden_act: String,
    #[serde(default = "dropout_default")]
    pub hidden_dropout_prob: f64,
    #[serde(default = "dropout_default")]
    pub attention_probs_dropout_prob: f64,
    #[serde(default = "bert_positions")]
    pub max_position_embeddings: i64,
    #[serde(default = "bert_types")]
    pub type_vocab_size: i64,
    #[serde(default = "init_range")]
    pub initializer_range: f64,
    #[serde(default = "bert_eps")]
    pub layer_norm_eps: f64,
    #[serde(default)]
    pub pad_token_id: Option<i64>,
    #[serde(default = "absolute")]
    pub position_embedding_type: String,
    #[serde(flatten)]
    pub extra: Extra,
}

fn bert_activation() -> String {
    "gelu".into()
}
fn bert_positions() -> i64 {
    512
}
fn bert_types() -> i64 {
    2
}
fn bert_eps() -> f64 {
    1e-12
}
fn absolute() -> String {
    "absolute".into()
}

impl BertConfig {
    /// The paper's discriminator: BERT-base sizes (12 layers, 768 hidden, 3072 intermediate).
    pub fn paper() -> Self {
        Self::sized(30522, 768, 12, 12, 3072)
    }

    pub fn sized(vocab: i64, hidden: i64, layers: i64, heads: i64, intermediate: i64) -> Self {
        let mut extra = Extra::new();
        extra.insert("model_type".into(), "bert".into());
        BertConfig {
            vocab_size: vocab,
            hidden_size: hidden,
            num_hidden_layers: layers,
            num_attention_heads: heads,
            intermediate_size: intermediate,
            hidden_act: bert_activation(),
            hidden_dropout_prob: 0.1,
            attention_probs_dropout_prob: 0.1,
            max_position_embeddings: 512,
            type_vocab_size: 2,
            initializer_range: 0.02,
            layer_norm_eps: 1e-12,
            pad_token_id: Some(0),
            position_embedding_type: absolute(),
            extra,
        }
    }

    pub fn activation(&self) -> Result<Activation> {
        Activation::parse("hidden_act", &self.hidden_act)
    }

    pub fn validate(&self) -> Result<()> {
        positive("vocab_size", self.vocab_size)?;
        positive("num_hidden_layers", self.num_hidden_layers)?;
        positive("num_attention_heads", self.num_attention_heads)?;
        positive("intermediate_size", self.intermediate_size)?;
        positive("max_position_embeddings", self.max_position_embeddings)?;
        positive("type_vocab_size", self.type_vocab_size)?;
        if self.hidden_size <= 0 || self.hidden_size % self.num_attention_heads != 0 {
            return Err(ModelError::config(
                "hidden_size",
                format!(
                    "{} is not a positive multiple of num_attention_heads {}",
                    self.hidden_size, self.num_attention_heads
                ),
            ));
        }
        if self.position_embedding_type != "absolute" {
            return Err(ModelError::config(
                "position_embedding_type",
                format!(
                    "`{}` is not supported (only `absolute`)",
                    self.position_embedding_type
                ),
            ));
        }
        if self.extra.get("is_decoder").and_then(|v| v.as_bool()) == Some(true) {
            return Err(ModelError::config(
                "is_decoder",
                "decoder BERT is not supported",
            ));
        }
        self.activation()?;
        Ok(())
    }
}

fn positive(field: &str, v: i64) -> Result<()> {
    if v <= 0 {
        return Err(ModelError::config(
            field,
            format!("must be positive, got {v}"),
        ));
    }
    Ok(())
}

/// Reads a JSON config file, naming the file in errors.
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| ModelError::io(path, e))?;
    serde_json::from_str(&text).map_err(|source| ModelError::Json {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes a JSON config file (pretty, trailing newline).
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value).map_err(|source| ModelError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    text.push('\n');
    std::fs::write(path, text).map_err(|e| ModelError::io(path, e))
}
