//! CLIP's vision tower (ViT, Radford et al., 2021) with Hugging Face parameter names
//! (`vision_model.*`, `visual_projection`): the view features DUET and HAMT train on
//! (CLIP ViT-B/16, 512-d projected image embeddings). Loads `CLIPVisionModelWithProjection`
//! and whole `CLIPModel` directories (the text tower is reported as unused).

use crate::error::{ModelError, Result, TorchContext};
use crate::layers::{merge_heads, split_heads, AttnMask, LayerNorm, Linear};
use crate::weights::{self, KeyUse, LoadReport};
use serde::{Deserialize, Serialize};
use std::path::Path;
use tch::nn::{Init, Path as VarPath, VarStore};
use tch::{Device, Kind, Tensor};

/// The vision tower's sizes, as HF's `CLIPVisionConfig` names them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClipVisionConfig {
    pub hidden_size: i64,
    pub intermediate_size: i64,
    pub num_hidden_layers: i64,
    pub num_attention_heads: i64,
    pub image_size: i64,
    pub patch_size: i64,
    #[serde(default = "three")]
    pub num_channels: i64,
    #[serde(default = "eps")]
    pub layer_norm_eps: f64,
    #[serde(default = "quick_gelu")]
    pub hidden_act: String,
    /// Width of `visual_projection` (the image embedding).
    #[serde(default = "projection")]
    pub projection_dim: i64,
}

fn three() -> i64 {
    3
}
fn eps() -> f64 {
    1e-5
}
fn quick_gelu() -> String {
    "quick_gelu".into()
}
fn projection() -> i64 {
    512
}

impl ClipVisionConfig {
    /// OpenAI's CLIP ViT-B/16 (`openai/clip-vit-base-patch16`).
    pub fn vit_b16() -> Self {
        ClipVisionConfig {
            hidden_size: 768,
            intermediate_size: 3072,
            num_hidden_layers: 12,
            num_attention_heads: 12,
            image_size: 224,
            patch_size: 16,
            num_channels: 3,
            layer_norm_eps: 1e-5,
            hidden_act: quick_gelu(),
            projection_dim: 512,
        }
    }

    /// Reads `config.json` of a `CLIPVisionModelWithProjection` (vision fields at the top) or
    /// of a `CLIPModel` (`vision_config` inside, `projection_dim` at the top).
    pub fn from_hf_file(path: &Path) -> Result<Self> {
        let value: serde_json::Value = crate::config::read_json(path)?;
        let mut vision = value
            .get("vision_config")
            .cloned()
            .unwrap_or_else(|| value.clone());
        if let (Some(p), Some(map)) = (value.get("projection_dim"), vision.as_object_mut()) {
            map.entry("projection_dim").or_insert(p.clone());
        }
        let config: ClipVisionConfig = serde_json::from_value(vision)
            .map_err(|e| ModelError::config("config.json", format!("{}: {e}", path.display())))?;
        config.validate()?;
        Ok(config)
    }

    pub fn validate(&self) -> Result<()> {
        if self.hidden_act != "quick_gelu" && self.hidden_act != "gelu" {
            return Err(ModelError::config(
                "hidden_act",
                format!("`{}` is not supported (quick_gelu, gelu)", self.hidden_act),
            ));
        }
        if self.hidden_size % self.num_attention_heads != 0 {
            return Err(ModelError::config(
                "hidden_size",
                "must be a multiple of num_attention_heads",
            ));
        }
        if self.image_size % self.patch_size != 0 {
            return Err(ModelError::config(
                "image_size",
                "must be a multiple of patch_size",
            ));
        }
        Ok(())
    }

    fn patches(&self) -> i64 {
        (self.image_size / self.patch_size).pow(2)
    }
}

/// Which vector of the tower a view's feature is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClipOutput {
    /// `visual_projection(post_layernorm(CLS))`: CLIP's image embedding (512 for ViT-B/16), as
    /// HAMT and DUET's CLIP features.
    Projected,
    /// `post_layernorm(CLS)` before the projection (768 for ViT-B/16).
    Pooled,
}

struct Layer {
    q: Linear,
    k: Linear,
    v: Linear,
    out: Linear,
    ln1: LayerNorm,
    ln2: LayerNorm,
    fc1: Linear,
    fc2: Linear,
    heads: i64,
    quick: bool,
}

impl Layer {
    fn new(p: VarPath, c: &ClipVisionConfig) -> Self {
        let (h, i, std) = (c.hidden_size, c.intermediate_size, 0.02);
        let a = &p / "self_attn";
        Layer {
            q: Linear::new(&a / "q_proj", h, h, std),
            k: Linear::new(&a / "k_proj", h, h, std),
            v: Linear::new(&a / "v_proj", h, h, std),
            out: Linear::new(&a / "out_proj", h, h, std),
            ln1: LayerNorm::new(&p / "layer_norm1", h, c.layer_norm_eps),
            ln2: LayerNorm::new(&p / "layer_norm2", h, c.layer_norm_eps),
            fc1: Linear::new(&p / "mlp" / "fc1", h, i, std),
            fc2: Linear::new(&p / "mlp" / "fc2", i, h, std),
            heads: c.num_attention_heads,
            quick: c.hidden_act == "quick_gelu",
        }
    }

    /// Pre-LayerNorm block: `x + attn(ln1(x))`, then `x + mlp(ln2(x))`.
    fn forward(&self, x: &Tensor) -> Tensor {
        let y = self.ln1.forward(x);
        let q = split_heads(&self.q.forward(&y), self.heads);
        let k = split_heads(&self.k.forward(&y), self.heads);
        let v = split_heads(&self.v.forward(&y), self.heads);
        let x = x + self
            .out
            .forward(&merge_heads(&AttnMask::Full.attend(&q, &k, &v, 0.0)));
        let h = self.fc1.forward(&self.ln2.forward(&x));
        let h = if self.quick {
            &h * (&h * 1.702).sigmoid()
        } else {
            h.gelu("none")
        };
        x + self.fc2.forward(&h)
    }
}

/// The vision tower with its projection, owning its variables on one device.
pub struct ClipVision {
    pub vs: VarStore,
    pub config: ClipVisionConfig,
    pub output: ClipOutput,
    class_embedding: Tensor,
    patch_embedding: Tensor,
    position_embedding: Tensor,
    pre_ln: LayerNorm,
    layers: Vec<Layer>,
    post_ln: LayerNorm,
    projection: Tensor,
}

impl ClipVision {
    /// Random weights (normal(0, 0.02), unit LayerNorms), seeded: for tests and benchmarks.
    pub fn random(
        config: &ClipVisionConfig,
        output: ClipOutput,
        device: Device,
        seed: i64,
    ) -> Result<Self> {
        config.validate()?;
        let _rng = crate::torch_rng_lock();
        tch::manual_seed(seed);
        let vs = VarStore::new(device);
        let root = vs.root() / "vision_model";
        let emb = &root / "embeddings";
        let c = config;
        let normal = Init::Randn {
            mean: 0.0,
            stdev: 0.02,
        };
        let class_embedding = emb.var("class_embedding", &[c.hidden_size], normal);
        let patch_embedding = (&emb / "patch_embedding").var(
            "weight",
            &[c.hidden_size, c.num_channels, c.patch_size, c.patch_size],
            normal,
        );
        let position_embedding =
            (&emb / "position_embedding").var("weight", &[c.patches() + 1, c.hidden_size], normal);
        let pre_ln = LayerNorm::new(&root / "pre_layrnorm", c.hidden_size, c.layer_norm_eps);
        let layers = (0..c.num_hidden_layers)
            .map(|i| Layer::new(&root / "encoder" / "layers" / i, c))
            .collect();
        let post_ln = LayerNorm::new(&root / "post_layernorm", c.hidden_size, c.layer_norm_eps);
        let projection = (vs.root() / "visual_projection").var(
            "weight",
            &[c.projection_dim, c.hidden_size],
            normal,
        );
        Ok(ClipVision {
            vs,
            config: config.clone(),
            output,
            class_embedding,
            patch_embedding,
            position_embedding,
            pre_ln,
            layers,
            post_ln,
            projection,
        })
    }

    /// Loads a Hugging Face CLIP directory (`config.json`, `model.safetensors`) strictly: every
    /// vision tensor must be there with its shape; the text tower, `text_projection`,
    /// `logit_scale` and `position_ids` buffers are the known-unused rest.
    pub fn load_hf_dir(
        dir: &Path,
        output: ClipOutput,
        device: Device,
    ) -> Result<(Self, LoadReport)> {
        let config = ClipVisionConfig::from_hf_file(&dir.join("config.json"))?;
        let clip = Self::random(&config, output, device, 0)?;
        let report = weights::load(
            &clip.vs,
            &dir.join("model.safetensors"),
            |k| {
                if k.starts_with("text_model.")
                    || k == "text_projection.weight"
                    || k == "logit_scale"
                    || k.ends_with("position_ids")
                {
                    KeyUse::Unused
                } else {
                    KeyUse::Var(k.to_string())
                }
            },
            |_| false,
        )?;
        Ok((clip, report))
    }

    pub fn feature_dim(&self) -> i64 {
        match self.output {
            ClipOutput::Projected => self.config.projection_dim,
            ClipOutput::Pooled => self.config.hidden_size,
        }
    }

    pub fn device(&self) -> Device {
        self.vs.device()
    }

    /// `(B, 3, S, S)` normalised pixels to `(B, D)` features, without gradients.
    pub fn features(&self, x: &Tensor) -> Result<Tensor> {
        let c = &self.config;
        let size = x.size();
        if size.len() != 4
            || size[1] != c.num_channels
            || size[2] != c.image_size
            || size[3] != c.image_size
        {
            return Err(ModelError::input(
                "pixels",
                format!(
                    "expected (B, {}, {s}, {s}), got {size:?}",
                    c.num_channels,
                    s = c.image_size
                ),
            ));
        }
        tch::no_grad(|| {
            let b = size[0];
            let patches = x
                .f_conv2d::<Tensor>(
                    &self.patch_embedding,
                    None,
                    [c.patch_size; 2],
                    [0, 0],
                    [1, 1],
                    1,
                )
                .ctx("clip patch embedding")?
                .flatten(2, -1)
                .transpose(1, 2);
            let cls = self
                .class_embedding
                .view([1, 1, -1])
                .expand([b, 1, c.hidden_size], false);
            let mut h = Tensor::cat(&[cls, patches], 1) + self.position_embedding.unsqueeze(0);
            h = self.pre_ln.forward(&h);
            for layer in &self.layers {
                h = layer.forward(&h);
            }
            let pooled = self.post_ln.forward(&h.select(1, 0));
            Ok(match self.output {
                ClipOutput::Pooled => pooled,
                ClipOutput::Projected => pooled.matmul(&self.projection.tr()),
            }
            .to_kind(Kind::Float))
        })
    }
}
