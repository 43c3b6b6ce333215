//! The trajectory prefix: AIGeN's prompt, shared in shape (not in weights) by the generator
//! and the discriminator. Each example is flattened into one token sequence
//!
//! ```text
//!  pad … pad | V1 G1  V2 G2  …  VS GS | O1 O2 … OK | BOS | instruction tokens …
//!  ^ left     ^ step s: visual token     ^ object-name    ^ text segment
//!    padding    then geometry token        tokens
//! ```
//!
//! `Vs = LN(W_v f_s)` projects the step's visual feature (any width F) to the model width;
//! `Gs = W_g [sin turn, cos turn, sin Δelev, cos Δelev, distance_m, level]`; `Ok` are object-name
//! token ids embedded with the model's own token embedding (so names share the text's
//! vocabulary). Every position adds a segment embedding (visual 0, object 1, geometry 2, text 3)
//! and the host model adds its position embeddings, counted from the first real token so
//! left padding does not shift them. A step's view and its motion sit side by side, so their
//! relative position does not depend on how many objects follow. Each of V, G, O can be switched
//! off (the paper's ablations); BOS is always there. Padding lives at the left so that every
//! row's BOS is at position P-1 and decoding starts in lockstep.

pub use crate::batch::PrefixConfig;
use crate::batch::{PrefixTensors, GEOMETRY_FEATURES, SEGMENTS, SEGMENT_TEXT};
use crate::error::{ModelError, Result};
use crate::layers::{embedding, LayerNorm, Linear};
use tch::nn::Path;
use tch::Tensor;

/// Parameters `visual_proj`, `visual_ln`, `geometry_proj`, `segment` (under the caller's path).
#[derive(Debug)]
pub struct TrajectoryPrefix {
    pub config: PrefixConfig,
    visual_proj: Linear,
    visual_ln: LayerNorm,
    geometry_proj: Linear,
    pub segment: Tensor,
    hidden: i64,
}

impl TrajectoryPrefix {
    pub fn new(p: Path, config: &PrefixConfig, hidden: i64, std: f64, eps: f64) -> Result<Self> {
        config.validate()?;
        Ok(TrajectoryPrefix {
            visual_proj: Linear::new(&p / "visual_proj", config.visual_width, hidden, std),
            visual_ln: LayerNorm::new(&p / "visual_ln", hidden, eps),
            geometry_proj: Linear::new(&p / "geometry_proj", GEOMETRY_FEATURES as i64, hidden, std),
            segment: embedding(&p / "segment", SEGMENTS, hidden, std),
            config: config.clone(),
            hidden,
        })
    }

    /// Prefix embeddings (content + segment; the host adds positions).
    ///
    /// # Shapes
    /// `x.slot, x.segment: (B, P)`; `token_embedding: (V, H)` -> `(B, P, H)`.
    /// `bos` is the BOS id looked up in `token_embedding`.
    pub fn forward(&self, x: &PrefixTensors, token_embedding: &Tensor, bos: i64) -> Result<Tensor> {
        let device = token_embedding.device();
        let kind = token_embedding.kind();
        let h = self.hidden;
        let nv = x.visual.size()[0];
        if nv > 0 && x.visual.size()[1] != self.config.visual_width {
            return Err(ModelError::input(
                "visual",
                format!(
                    "width {} != prefix.visual_width {}",
                    x.visual.size()[1],
                    self.config.visual_width
                ),
            ));
        }
        let mut parts = vec![Tensor::zeros([1, h], (kind, device))];
        if nv > 0 {
            let v = self.visual_proj.forward(&x.visual.to_kind(kind));
            parts.push(self.visual_ln.forward(&v));
        }
        if x.geometry.size()[0] > 0 {
            parts.push(self.geometry_proj.forward(&x.geometry.to_kind(kind)));
        }
        if x.object_tokens.size()[0] > 0 {
            parts.push(Tensor::embedding(
                token_embedding,
                &x.object_tokens,
                -1,
                false,
                false,
            ));
        }
        parts.push(token_embedding.get(bos).view([1, h]));
        let table = Tensor::cat(&parts, 0);
        let (b, p) = (x.batch(), x.len());
        let content = table.index_select(0, &x.slot.view([-1])).view([b, p, h]);
        let seg = Tensor::embedding(&self.segment, &x.segment, -1, false, false);
        Ok(content + seg)
    }

    /// Text-token embeddings with the text segment added: `(B, T) -> (B, T, H)`.
    pub fn embed_text(&self, ids: &Tensor, token_embedding: &Tensor) -> Tensor {
        Tensor::embedding(token_embedding, ids, -1, false, false) + self.text_segment()
    }

    /// Soft text embeddings `probs x E` with the text segment: `(B, T, V) -> (B, T, H)`.
    pub fn embed_soft_text(&self, probs: &Tensor, token_embedding: &Tensor) -> Tensor {
        probs
            .to_kind(token_embedding.kind())
            .matmul(token_embedding)
            + self.text_segment()
    }

    fn text_segment(&self) -> Tensor {
        self.segment.get(SEGMENT_TEXT).view([1, 1, self.hidden])
    }
}
