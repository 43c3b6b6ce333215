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
//!
//! What the pointer points at is the head's [`CopyUnit`]. With `piece` (the first speakers) it
//! is every object token, so a decoder can copy a name's pieces out of order or loop on one
//! ("tapapap"). With `name` it is each object *name* of the prompt: the names are the runs of
//! object tokens between separators, a name's key and value are the decoder's state at its last
//! piece (which has read the whole name), and pointing at it puts mass on its first piece. When
//! a decoder takes that piece as a copy (the copied mass of the token exceeds the generated
//! mass), the rest of the name is forced ([`crate::decode`]), so a copied name is always written
//! whole, as the prompt spells it.

use crate::batch::{PrefixTensors, SEGMENT_OBJECT};
use crate::error::{ModelError, Result};
use crate::layers::Linear;
use tch::nn::Path;
use tch::{Device, Kind, Tensor};

/// Probabilities below this are written as it before the log (float32's normal range).
const FLOOR: f64 = 1e-30;

/// What the copy head points at. Recorded in the generator's configuration as
/// `"copy_unit": "piece"` (absent: the default) or `{"name": {"separator": ID}}`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum CopyUnit {
    /// Any object token of the prompt (a sub-word piece).
    #[default]
    Piece,
    /// A whole object name: the object tokens between two `separator` tokens (the tokenizer's
    /// `,` in `" sofa, floor lamp"`).
    Name { separator: i64 },
}

impl CopyUnit {
    pub fn is_piece(&self) -> bool {
        matches!(self, CopyUnit::Piece)
    }
}

/// Parameters `copy.query`, `copy.key`, `copy.gate`.
#[derive(Debug)]
pub struct CopyHead {
    query: Linear,
    key: Linear,
    gate: Linear,
    hidden: i64,
    unit: CopyUnit,
}

/// The mixture's parts at decoder states `(.., H)`: what a decoder needs to tell a copied token
/// from a generated one.
pub struct Mixture {
    /// `(.., V)` float32 `log p(w)`.
    pub log_probs: Tensor,
    /// `(.., V)` float32 `g softmax(logits)`: the generated mass of each token.
    pub generated: Tensor,
    /// `(.., M)` float32 `(1 - g) a_j`: the copied mass of each memory slot.
    pub copied: Tensor,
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
    /// Per row, per memory slot, the tokens a copy of the slot writes: the whole name with
    /// [`CopyUnit::Name`]; empty with [`CopyUnit::Piece`] (a copy is its one token).
    names: Vec<Vec<Vec<i64>>>,
}

impl CopyHead {
    pub fn new(p: Path, hidden: i64, std: f64, unit: CopyUnit) -> Self {
        CopyHead {
            query: Linear::new(&p / "query", hidden, hidden, std),
            key: Linear::new(&p / "key", hidden, hidden, std),
            gate: Linear::new(&p / "gate", 2 * hidden, 1, std),
            hidden,
            unit,
        }
    }

    pub fn unit(&self) -> CopyUnit {
        self.unit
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
        if let CopyUnit::Name { separator } = self.unit {
            return self.name_memory(hidden, objects, separator);
        }
        let present = objects.ge(0);
        Ok(CopyMemory {
            keys: self.key.forward(hidden),
            values: hidden.shallow_clone(),
            ids: objects.clamp_min(0),
            weight: present.to_kind(Kind::Float),
            names: vec![Vec::new(); b as usize],
        })
    }

    /// One slot per name of each row ([`name_spans`]): the mean of the decoder's states over
    /// the name's pieces (the last has read the whole name, the first anchors where it stands
    /// in the prompt), its first piece as the id the slot's mass goes to.
    fn name_memory(&self, hidden: &Tensor, objects: &Tensor, separator: i64) -> Result<CopyMemory> {
        let (b, p) = (objects.size()[0], objects.size()[1]);
        let flat = Vec::<i64>::try_from(objects.to_device(Device::Cpu).view([-1]))
            .map_err(|e| ModelError::input("copy", format!("object ids: {e}")))?;
        let spans: Vec<Vec<(usize, usize)>> = flat
            .chunks(p.max(1) as usize)
            .map(|row| name_spans(row, separator))
            .collect();
        let m = spans.iter().map(Vec::len).max().unwrap_or(0).max(1);
        let (mut pool, mut ids, mut weight) = (
            vec![0f32; b as usize * m * p as usize],
            Vec::new(),
            Vec::new(),
        );
        let mut names = Vec::with_capacity(b as usize);
        for (r, row) in spans.iter().enumerate() {
            let base = r * p as usize;
            let mut pieces = Vec::with_capacity(row.len());
            for j in 0..m {
                match row.get(j) {
                    Some(&(s, e)) => {
                        let at = (r * m + j) * p as usize;
                        pool[at + s..at + e].fill(1.0 / (e - s) as f32);
                        ids.push(flat[base + s]);
                        weight.push(1.0f32);
                        pieces.push(flat[base + s..base + e].to_vec());
                    }
                    None => {
                        ids.push(0);
                        weight.push(0.0);
                    }
                }
            }
            names.push(pieces);
        }
        let device = hidden.device();
        let m = m as i64;
        let pool = Tensor::from_slice(&pool)
            .view([b, m, p])
            .to_device(device)
            .to_kind(hidden.kind());
        let values = pool.bmm(hidden);
        Ok(CopyMemory {
            keys: self.key.forward(&values),
            values,
            ids: Tensor::from_slice(&ids).view([b, m]).to_device(device),
            weight: Tensor::from_slice(&weight).view([b, m]).to_device(device),
            names,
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
        Ok(self.mixture(hidden, logits, memory)?.log_probs)
    }

    /// [`Self::log_probs`] with the mixture's parts.
    pub fn mixture(
        &self,
        hidden: &Tensor,
        logits: &Tensor,
        memory: &CopyMemory,
    ) -> Result<Mixture> {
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
        let generated = &gate * logits.to_kind(Kind::Float).softmax(-1, Kind::Float);
        let slots = (1.0 - &gate) * attn;
        let mixed: Tensor = &generated + (1.0 - &gate) * copied;
        let out = mixed.clamp_min(FLOOR).log();
        let unflat = |t: Tensor| if flat { t.squeeze_dim(1) } else { t };
        Ok(Mixture {
            log_probs: unflat(out),
            generated: unflat(generated),
            copied: unflat(slots),
        })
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
            names: vec![Vec::new(); rows as usize],
        }
    }

    /// Row `row`'s slots, as the tokens a copy of each writes (none with [`CopyUnit::Piece`]).
    pub fn names(&self, row: usize) -> &[Vec<i64>] {
        self.names.get(row).map_or(&[], Vec::as_slice)
    }

    /// Whether no row holds a name: a piece memory (or one whose prompts named nothing).
    fn copies_pieces(&self) -> bool {
        self.names.iter().all(Vec::is_empty)
    }

    /// Keeps (or repeats) rows `index`, as the KV cache's rows are reordered.
    pub fn select_rows(&mut self, index: &Tensor) {
        self.keys = self.keys.index_select(0, index);
        self.values = self.values.index_select(0, index);
        self.ids = self.ids.index_select(0, index);
        self.weight = self.weight.index_select(0, index);
        self.names = if self.copies_pieces() {
            // Nothing to carry, and no index to read back from the device.
            vec![Vec::new(); index.size()[0] as usize]
        } else {
            let rows = crate::decode::to_vec_i64(index);
            rows.iter()
                .map(|&r| self.names[r as usize].clone())
                .collect()
        };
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
        if !(self.copies_pieces() && group.copies_pieces()) {
            for (j, &r) in crate::decode::to_vec_i64(index).iter().enumerate() {
                self.names[r as usize] = group.names[j].clone();
            }
        }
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

/// The names of one prompt row of object ids (-1 where not an object): the maximal runs of
/// object tokens other than `separator`, as `start..end` positions.
pub fn name_spans(row: &[i64], separator: i64) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut start = None;
    for (i, &id) in row.iter().enumerate() {
        let inside = id >= 0 && id != separator;
        match (inside, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                spans.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        spans.push((s, row.len()));
    }
    spans
}

#[cfg(test)]
mod tests {
    use super::name_spans;

    #[test]
    fn names_are_the_runs_between_separators() {
        // " sofa, floor lamp" as [-1 (visual), 5, 11, 7, 8, -1 (BOS)] with separator 11.
        assert_eq!(name_spans(&[-1, 5, 11, 7, 8, -1], 11), vec![(1, 2), (3, 5)]);
        assert_eq!(name_spans(&[5, 6], 11), vec![(0, 2)]);
        assert_eq!(name_spans(&[11, 11, -1], 11), Vec::<(usize, usize)>::new());
        assert_eq!(name_spans(&[], 11), Vec::<(usize, usize)>::new());
    }
}
