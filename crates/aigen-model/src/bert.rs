//! BERT encoder (Devlin et al. 2019) with Hugging Face parameter names (`embeddings.*`,
//! `encoder.layer.N.attention.self.query`, ...), so HF `BertModel` safetensors (e.g. MiniLM) load
//! directly. Post-LN layers: `x = LN(x + attn(x)); x = LN(x + W2 act(W1 x))`, bidirectional
//! attention over non-padding keys. Embeddings: `LN(inputs + position + token_type)`.

use crate::config::{Activation, BertConfig};
use crate::error::{ModelError, Result};
use crate::layers::{embedding, merge_heads, split_heads, AttnMask, LayerNorm, Linear};
use tch::nn::Path;
use tch::Tensor;

#[derive(Debug)]
struct Layer {
    query: Linear,
    key: Linear,
    value: Linear,
    attn_out: Linear,
    attn_ln: LayerNorm,
    intermediate: Linear,
    output: Linear,
    output_ln: LayerNorm,
    heads: i64,
    act: Activation,
    attn_dropout: f64,
    dropout: f64,
}

impl Layer {
    fn new(p: Path, cfg: &BertConfig, act: Activation) -> Self {
        let (h, i, std) = (
            cfg.hidden_size,
            cfg.intermediate_size,
            cfg.initializer_range,
        );
        let att = &p / "attention";
        let s = &att / "self";
        let o = &att / "output";
        Layer {
            query: Linear::new(&s / "query", h, h, std),
            key: Linear::new(&s / "key", h, h, std),
            value: Linear::new(&s / "value", h, h, std),
            attn_out: Linear::new(&o / "dense", h, h, std),
            attn_ln: LayerNorm::new(&o / "LayerNorm", h, cfg.layer_norm_eps),
            intermediate: Linear::new(&p / "intermediate" / "dense", h, i, std),
            output: Linear::new(&p / "output" / "dense", i, h, std),
            output_ln: LayerNorm::new(&p / "output" / "LayerNorm", h, cfg.layer_norm_eps),
            heads: cfg.num_attention_heads,
            act,
            attn_dropout: cfg.attention_probs_dropout_prob,
            dropout: cfg.hidden_dropout_prob,
        }
    }

    fn forward(&self, x: &Tensor, mask: &AttnMask, train: bool) -> Tensor {
        let q = split_heads(&self.query.forward(x), self.heads);
        let k = split_heads(&self.key.forward(x), self.heads);
        let v = split_heads(&self.value.forward(x), self.heads);
        let p = if train { self.attn_dropout } else { 0.0 };
        let a = merge_heads(&mask.attend(&q, &k, &v, p));
        let a = self.attn_out.forward(&a).dropout(self.dropout, train);
        let x = self.attn_ln.forward(&(a + x));
        let h = self.act.apply(&self.intermediate.forward(&x));
        let h = self.output.forward(&h).dropout(self.dropout, train);
        self.output_ln.forward(&(h + x))
    }
}

/// Inputs to [`BertModel::forward`].
pub struct BertInput<'a> {
    /// `(B, T, H)` input embeddings (word embeddings, or a prefix spliced with text).
    pub embeds: &'a Tensor,
    /// `(B, T)` int64 positions.
    pub position_ids: &'a Tensor,
    /// `(B, T)` int64 token types; `None` = all 0.
    pub token_type_ids: Option<&'a Tensor>,
    /// `(B, T)` 1 for real tokens, 0 for padding; `None` = no padding.
    pub attention_mask: Option<&'a Tensor>,
}

/// `BertModel` without the pooler (AIGeN's discriminator pools itself); a checkpoint's
/// `pooler.*` tensors are reported as unused by the loader.
#[derive(Debug)]
pub struct BertModel {
    pub config: BertConfig,
    pub word_embeddings: Tensor,
    position_embeddings: Tensor,
    token_type_embeddings: Tensor,
    embed_ln: LayerNorm,
    layers: Vec<Layer>,
}

impl BertModel {
    /// Creates the parameters under `p` (the HF root: `embeddings.*`, `encoder.*`).
    pub fn new(p: Path, config: &BertConfig) -> Result<Self> {
        config.validate()?;
        let act = config.activation()?;
        let e = &p / "embeddings";
        let l = &p / "encoder" / "layer";
        let std = config.initializer_range;
        let h = config.hidden_size;
        Ok(BertModel {
            word_embeddings: embedding(&e / "word_embeddings", config.vocab_size, h, std),
            position_embeddings: embedding(
                &e / "position_embeddings",
                config.max_position_embeddings,
                h,
                std,
            ),
            token_type_embeddings: embedding(
                &e / "token_type_embeddings",
                config.type_vocab_size,
                h,
                std,
            ),
            embed_ln: LayerNorm::new(&e / "LayerNorm", h, config.layer_norm_eps),
            layers: (0..config.num_hidden_layers)
                .map(|i| Layer::new(&l / i, config, act))
                .collect(),
            config: config.clone(),
        })
    }

    /// Word embeddings `(B, T) -> (B, T, H)`.
    pub fn embed_ids(&self, ids: &Tensor) -> Tensor {
        Tensor::embedding(&self.word_embeddings, ids, -1, false, false)
    }

    /// Last hidden states.
    ///
    /// # Shapes
    /// `embeds: (B, T, H)`, `position_ids`, `token_type_ids`, `attention_mask: (B, T)` -> `(B, T, H)`.
    pub fn forward(&self, input: &BertInput, train: bool) -> Result<Tensor> {
        let (b, t, h) = input.embeds.size3().map_err(|_| {
            ModelError::input(
                "embeds",
                format!("expected (B, T, H), got {:?}", input.embeds.size()),
            )
        })?;
        if h != self.config.hidden_size {
            return Err(ModelError::input(
                "embeds",
                format!("width {h} != hidden_size {}", self.config.hidden_size),
            ));
        }
        if t > self.config.max_position_embeddings {
            return Err(ModelError::input(
                "embeds",
                format!(
                    "{t} positions exceed max_position_embeddings {}",
                    self.config.max_position_embeddings
                ),
            ));
        }
        for (name, x) in [
            ("position_ids", Some(input.position_ids)),
            ("token_type_ids", input.token_type_ids),
            ("attention_mask", input.attention_mask),
        ] {
            if let Some(x) = x {
                if x.size() != [b, t] {
                    return Err(ModelError::input(
                        name,
                        format!("shape {:?} != (B, T) = {:?}", x.size(), [b, t]),
                    ));
                }
            }
        }
        let pos = Tensor::embedding(
            &self.position_embeddings,
            input.position_ids,
            -1,
            false,
            false,
        );
        let types = match input.token_type_ids {
            Some(ids) => Tensor::embedding(&self.token_type_embeddings, ids, -1, false, false),
            None => self.token_type_embeddings.get(0).view([1, 1, h]),
        };
        let mut x = self
            .embed_ln
            .forward(&(input.embeds + types + pos))
            .dropout(self.config.hidden_dropout_prob, train);
        let mask = AttnMask::padding(input.attention_mask);
        for layer in &self.layers {
            x = layer.forward(&x, &mask, train);
        }
        Ok(x)
    }
}

/// Maps a HF BERT checkpoint key (`BertModel`: bare, `BertFor*`: `bert.*`) to our variable
/// name under `var_prefix`; poolers, heads and the `position_ids` buffer are unused.
pub fn hf_key_use(key: &str, var_prefix: &str) -> crate::weights::KeyUse {
    use crate::weights::KeyUse;
    let bare = key.strip_prefix("bert.").unwrap_or(key);
    if bare.starts_with("pooler.") || bare.starts_with("cls.") || bare == "embeddings.position_ids"
    {
        return KeyUse::Unused;
    }
    KeyUse::Var(format!("{var_prefix}{bare}"))
}
