//! Copying from the prompt: a pointer-generator head (See et al., ACL 2017) over the object-name
//! tokens of the trajectory prefix. A speaker that has to name what it is shown can then put an
//! object name of *this* prompt into the instruction by pointing at it, instead of having to
//! have learnt the name as a likely word of the scene, which is what reciting training scenes is.
//!
//! At each text position with decoder state `h`, attention over the prompt's object positions
//! (keys and values: the decoder's final hidden states there) gives weights `a` and a context
//! `c`; a gate `g = sigmoid(w [h; c] + b)` mixes
//!
//! ```text
//! p(w) = g softmax(logits)_w + (1 - g) sum_{j: id_j = w} a_j
//! ```
//!
//! and the head returns `log p`, which every consumer of logits reads unchanged
//! (`log_softmax(log p) = log p`). A row whose prompt has no object tokens generates only.

use crate::batch::{PrefixTensors, SEGMENT_OBJECT};
use crate::error::{ModelError, Result};
use crate::layers::Linear;
use tch::nn::Path;
use tch::{Device, Kind, Tensor};

/// Probabilities below this are written as it before the log (float32's normal range).
const FLOOR: f64 = 1e-30;

/// Parameters `copy.query`, `copy.key`, `copy.gate`.
#[derive(Debug)]
pub struct CopyHead {
    query: Linear,
    key: Linear,
    gate: Linear,
    hidden: i64,
}

/// What a row can copy from: its prompt's positions, object ones marked.
#[derive(Debug)]
pub struct CopyMemory {
    /// `(B, P, H)` projected keys.
    keys: Tensor,
    /// `(B, P, H)` final hidden states.
    values: Tensor,
    /// `(B, P)` int64 token ids (0 where not an object).
    ids: Tensor,
    /// `(B, P)` float32, 1 on object positions.
    weight: Tensor,
}

impl CopyHead {
    pub fn new(p: Path, hidden: i64, std: f64) -> Self {
        CopyHead {
            query: Linear::new(&p / "query", hidden, hidden, std),
            key: Linear::new(&p / "key", hidden, hidden, std),
            gate: Linear::new(&p / "gate", 2 * hidden, 1, std),
            hidden,
        }
    }

    /// The memory of a prefilled prompt: `hidden: (B, P, H)` at the prefix positions, `objects:
    /// (B, P)` the token id at each object position and -1 elsewhere ([`object_ids`]).
    pub fn memory(&self, hidden: &Tensor, objects: &Tensor) -> Result<CopyMemory> {
        let (b, p, h) = hidden.size3().map_err(|_| {
            ModelError::input(
                "copy",
                format!("hidden {:?} is not (B, P, H)", hidden.size()),
            )
        })?;
        if objects.size() != [b, p] || h != self.hidden {
            return Err(ModelError::input(
                "copy",
                format!(
                    "object ids {:?} do not match hidden states {:?} of width {}",
                    objects.size(),
                    hidden.size(),
                    self.hidden
                ),
            ));
        }
        let present = objects.ge(0);
        Ok(CopyMemory {
            keys: self.key.forward(hidden),
            values: hidden.shallow_clone(),
            ids: objects.clamp_min(0),
            weight: present.to_kind(Kind::Float),
        })
    }

    /// `log p(w)` of the mixture for decoder states `hidden: (B, T, H)` or `(B, H)` whose tied
    /// LM head gave `logits` of the same leading shape; float32.
    pub fn log_probs(
        &self,
        hidden: &Tensor,
        logits: &Tensor,
        memory: &CopyMemory,
    ) -> Result<Tensor> {
        let flat = hidden.dim() == 2;
        let (h, logits) = if flat {
            (hidden.unsqueeze(1), logits.unsqueeze(1))
        } else {
            (hidden.shallow_clone(), logits.shallow_clone())
        };
        let (b, t, _) = h.size3().map_err(|_| {
            ModelError::input(
                "copy",
                format!("hidden {:?} is not (B, T, H)", hidden.size()),
            )
        })?;
        let rows = memory.ids.size()[0];
        if rows != b {
            return Err(ModelError::input(
                "copy",
                format!("{b} decoder rows for a copy memory of {rows}"),
            ));
        }
        let p = memory.ids.size()[1];
        let v = logits.size()[2];
        let q = self.query.forward(&h);
        let scores = q.matmul(&memory.keys.transpose(1, 2)).to_kind(Kind::Float)
            / (self.hidden as f64).sqrt();
        let absent = memory.weight.eq(0.0).unsqueeze(1);
        let attn = scores.masked_fill(&absent, -1e30).softmax(-1, Kind::Float)
            * memory.weight.unsqueeze(1);
        let context = attn.to_kind(h.kind()).matmul(&memory.values);
        let gate = self
            .gate
            .forward(&Tensor::cat(&[&h, &context], -1))
            .to_kind(Kind::Float)
            .sigmoid();
        // A row without objects has nothing to copy: it generates with weight 1.
        let has = memory.weight.sum_dim_intlist(1, false, Kind::Float).gt(0.0);
        let gate = 1.0 - (1.0 - gate) * has.to_kind(Kind::Float).view([b, 1, 1]);
        let copied = Tensor::zeros([b, t, v], (Kind::Float, logits.device())).scatter_add(
            2,
            &memory.ids.unsqueeze(1).expand([b, t, p], false),
            &attn,
        );
        let generated = logits.to_kind(Kind::Float).softmax(-1, Kind::Float);
        let mixed: Tensor = &gate * generated + (1.0 - &gate) * copied;
        let out = mixed.clamp_min(FLOOR).log();
        Ok(if flat { out.squeeze_dim(1) } else { out })
    }
}

impl CopyMemory {
    /// Empty rows (nothing to copy) of width `p`, for slots not yet admitted.
    pub fn empty(rows: i64, p: i64, hidden: i64, kind: Kind, device: Device) -> Self {
        CopyMemory {
            keys: Tensor::zeros([rows, p, hidden], (kind, device)),
            values: Tensor::zeros([rows, p, hidden], (kind, device)),
            ids: Tensor::zeros([rows, p], (Kind::Int64, device)),
            weight: Tensor::zeros([rows, p], (Kind::Float, device)),
        }
    }

    /// Keeps (or repeats) rows `index`, as the KV cache's rows are reordered.
    pub fn select_rows(&mut self, index: &Tensor) {
        self.keys = self.keys.index_select(0, index);
        self.values = self.values.index_select(0, index);
        self.ids = self.ids.index_select(0, index);
        self.weight = self.weight.index_select(0, index);
    }

    /// Writes `group`'s rows into rows `index`; its width may be smaller (the rest is cleared).
    pub fn admit(&mut self, index: &Tensor, group: &CopyMemory) -> Result<()> {
        let (width, p) = (self.ids.size()[1], group.ids.size()[1]);
        if p > width {
            return Err(ModelError::input(
                "copy",
                format!("prompts of {p} positions do not fit a copy memory of {width}"),
            ));
        }
        let pad = |t: &Tensor| -> Tensor {
            let mut shape = t.size();
            shape[1] = width - p;
            Tensor::cat(&[t, &Tensor::zeros(&shape, (t.kind(), t.device()))], 1)
        };
        let _ = self.keys.index_copy_(0, index, &pad(&group.keys));
        let _ = self.values.index_copy_(0, index, &pad(&group.values));
        let _ = self.ids.index_copy_(0, index, &pad(&group.ids));
        let _ = self.weight.index_copy_(0, index, &pad(&group.weight));
        Ok(())
    }
}

/// `(B, P)`: the token id at each real object position of the prefix, -1 elsewhere.
pub fn object_ids(prefix: &PrefixTensors) -> Tensor {
    let device = prefix.slot.device();
    let none = Tensor::full(prefix.slot.size(), -1, (Kind::Int64, device));
    let n = prefix.object_tokens.size()[0];
    if n == 0 {
        return none;
    }
    // Table rows: 0 padding, then visual, geometry, object rows, BOS (see `PrefixBatch`).
    let offset = 1 + prefix.visual.size()[0] + prefix.geometry.size()[0];
    let at = (&prefix.slot - offset).clamp(0, n - 1);
    let ids = prefix
        .object_tokens
        .index_select(0, &at.view([-1]))
        .view(prefix.slot.size().as_slice());
    let is_object = prefix
        .segment
        .eq(SEGMENT_OBJECT)
        .logical_and(&prefix.mask.ne(0));
    ids.where_self(&is_object, &none)
}
