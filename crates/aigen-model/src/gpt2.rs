//! GPT-2 decoder (Radford et al. 2019) with Hugging Face parameter names
//! (`transformer.wte`, `transformer.h.N.attn.c_attn`, ...), so HF `GPT2LMHeadModel` safetensors
//! load directly. Pre-LN blocks: `x += attn(ln_1(x)); x += mlp(ln_2(x))`, causal attention
//! `softmax(q k^T / sqrt(hd)) v`, tied LM head `logits = ln_f(x) wte^T`.
//!
//! Inputs are embeddings, not ids, so the trajectory prefix can be spliced in front of the text;
//! `embed_ids` gives the usual token path. Incremental decoding writes into a preallocated
//! [`KvCache`] owned by the caller (never shared with training, which passes `None`).

use crate::config::{Activation, Gpt2Config};
use crate::error::{ModelError, Result};
use crate::layers::{embedding, merge_heads, split_heads, AttnMask, Conv1D, LayerNorm};
use tch::nn::Path;
use tch::{Device, Kind, Tensor};

/// Keys and values of every layer for `capacity` positions, filled left to right.
#[derive(Debug)]
pub struct KvCache {
    keys: Vec<Tensor>,
    values: Vec<Tensor>,
    /// Per tensor of `keys` then `values`, the one it replaced at the last [`Self::select_rows`]:
    /// the next reordering gathers the written columns into it (rows only shrink after the
    /// beam's expansion), so beam search allocates nothing per step and copies no unused column.
    spare: Vec<Option<Tensor>>,
    /// `(B, capacity)` int64, 1 where the position holds a real token.
    valid: Tensor,
    any_padding: bool,
    len: i64,
    capacity: i64,
}

impl KvCache {
    /// Allocates `(B, nh, capacity, hd)` per layer on `device` in `kind`.
    pub fn new(cfg: &Gpt2Config, batch: i64, capacity: i64, kind: Kind, device: Device) -> Self {
        let hd = cfg.n_embd / cfg.n_head;
        let shape = [batch, cfg.n_head, capacity, hd];
        let layers = cfg.n_layer as usize;
        KvCache {
            keys: zeros(layers, shape, kind, device),
            values: zeros(layers, shape, kind, device),
            spare: (0..2 * layers).map(|_| None).collect(),
            valid: Tensor::ones([batch, capacity], (Kind::Int64, device)),
            any_padding: false,
            len: 0,
            capacity,
        }
    }

    /// Number of positions already written.
    pub fn len(&self) -> i64 {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn capacity(&self) -> i64 {
        self.capacity
    }

    pub fn batch(&self) -> i64 {
        self.valid.size()[0]
    }

    /// Keeps rows `index` (beam reordering, finished-row pruning); `index: (B')` int64.
    pub fn select_rows(&mut self, index: &Tensor) {
        let n = index.size()[0];
        let len = self.len;
        for (t, spare) in self
            .keys
            .iter_mut()
            .chain(self.values.iter_mut())
            .zip(&mut self.spare)
        {
            let buffer = match spare.take() {
                Some(s) if s.size()[0] >= n => s,
                // None yet, or more rows than it has (the beam's expansion): a new one. Columns
                // from `len` on are written before they are read, so they need no values.
                _ => {
                    let mut shape = t.size();
                    shape[0] = n;
                    Tensor::empty(shape, (t.kind(), t.device()))
                }
            };
            let out = buffer.narrow(0, 0, n);
            if len > 0 {
                let _ = t
                    .narrow(2, 0, len)
                    .index_select_out(&out.narrow(2, 0, len), 0, index);
            }
            *spare = Some(std::mem::replace(t, out));
        }
        self.valid = self.valid.index_select(0, index);
    }

    fn reserve(&mut self, t_new: i64, mask: Option<&Tensor>) -> Result<()> {
        if self.len + t_new > self.capacity {
            return Err(ModelError::input(
                "kv_cache",
                format!(
                    "{} + {} positions exceed capacity {}",
                    self.len, t_new, self.capacity
                ),
            ));
        }
        if let Some(m) = mask {
            self.valid.narrow(1, self.len, t_new).copy_(m);
            self.any_padding = true;
        }
        Ok(())
    }
}

/// One zero tensor of `shape` per layer.
fn zeros(layers: usize, shape: [i64; 4], kind: Kind, device: Device) -> Vec<Tensor> {
    (0..layers)
        .map(|_| Tensor::zeros(shape, (kind, device)))
        .collect()
}

/// Keys and values of `rows` independent sequences, each at its own length: the cache of
/// continuous batching ([`crate::continuous`]). A row is filled by [`Self::admit`] (a prompt
/// prefilled elsewhere) and then grows by one position per [`Gpt2Model::forward_slots`]; a
/// finished row is simply admitted over, so the others never wait for it.
#[derive(Debug)]
pub struct SlotCache {
    keys: Vec<Tensor>,
    values: Vec<Tensor>,
    /// `(rows, capacity)` bool, true where the column holds a key of the row's sequence.
    valid: Tensor,
    /// Per row, the column its next position is written to.
    lens: Vec<i64>,
    capacity: i64,
}

impl SlotCache {
    /// Allocates `(rows, nh, capacity, hd)` per layer on `device` in `kind`.
    pub fn new(cfg: &Gpt2Config, rows: i64, capacity: i64, kind: Kind, device: Device) -> Self {
        let hd = cfg.n_embd / cfg.n_head;
        let shape = [rows, cfg.n_head, capacity, hd];
        let layers = cfg.n_layer as usize;
        SlotCache {
            keys: zeros(layers, shape, kind, device),
            values: zeros(layers, shape, kind, device),
            valid: Tensor::zeros([rows, capacity], (Kind::Bool, device)),
            lens: vec![0; rows as usize],
            capacity,
        }
    }

    pub fn rows(&self) -> i64 {
        self.lens.len() as i64
    }

    pub fn capacity(&self) -> i64 {
        self.capacity
    }

    /// Columns in use by the longest row.
    pub fn width(&self) -> i64 {
        self.lens.iter().copied().max().unwrap_or(0)
    }

    /// Copies a prefilled group into `rows`: `prompt` holds `rows.len()` sequences of its
    /// capacity (left-padded prompts, `mask: (k, P)` 1 = real), which become columns `0..P`.
    pub fn admit(&mut self, rows: &[i64], prompt: &KvCache, mask: &Tensor) -> Result<()> {
        let p = prompt.len;
        if p > self.capacity || prompt.batch() != rows.len() as i64 {
            return Err(ModelError::input(
                "slot_cache",
                format!(
                    "{} prompts of {p} positions do not fit {} rows of capacity {}",
                    prompt.batch(),
                    rows.len(),
                    self.capacity
                ),
            ));
        }
        let device = self.valid.device();
        let index = Tensor::from_slice(rows).to_device(device);
        for (dst, src) in self
            .keys
            .iter_mut()
            .zip(&prompt.keys)
            .chain(self.values.iter_mut().zip(&prompt.values))
        {
            let _ = dst
                .narrow(2, 0, p)
                .index_copy_(0, &index, &src.narrow(2, 0, p));
        }
        let row_valid = Tensor::zeros([rows.len() as i64, self.capacity], (Kind::Bool, device));
        row_valid.narrow(1, 0, p).copy_(&mask.to_kind(Kind::Bool));
        let _ = self.valid.index_copy_(0, &index, &row_valid);
        for &r in rows {
            self.lens[r as usize] = p;
        }
        Ok(())
    }

    /// Keeps rows `keep` (in that order), e.g. once fewer rows are busy than allocated.
    pub fn keep(&mut self, keep: &[i64]) {
        let index = Tensor::from_slice(keep).to_device(self.valid.device());
        for t in self.keys.iter_mut().chain(self.values.iter_mut()) {
            *t = t.index_select(0, &index);
        }
        self.valid = self.valid.index_select(0, &index);
        self.lens = keep.iter().map(|&r| self.lens[r as usize]).collect();
    }

    /// Reserves each row's next column (`advance[r]`: whether row `r` keeps it; a row that
    /// does not, an idle one, writes scratch there and reuses the column next time). Returns
    /// the write columns `(rows,)` and the key mask `(rows, 1, 1, width)`.
    fn step(&mut self, advance: &[bool]) -> Result<(Tensor, Tensor)> {
        if self.width() >= self.capacity {
            return Err(ModelError::input(
                "slot_cache",
                format!("a row reached the capacity of {} positions", self.capacity),
            ));
        }
        let device = self.valid.device();
        let cols = Tensor::from_slice(&self.lens).to_device(device);
        let rows = Tensor::arange(self.rows(), (Kind::Int64, device));
        let idx = [Some(rows), Some(cols.shallow_clone())];
        let _ = self
            .valid
            .index_put_(&idx, &Tensor::from(true).to_device(device), false);
        let width = self.width() + 1;
        let mask = self.valid.narrow(1, 0, width).unsqueeze(1).unsqueeze(1);
        for (len, &keep) in self.lens.iter_mut().zip(advance) {
            if keep {
                *len += 1;
            }
        }
        Ok((cols, mask))
    }
}

/// Keys and values grown by concatenation, one entry per layer: each step allocates anew, so
/// unlike [`KvCache`] nothing is written in place and autograd can run through it (the
/// differentiable rollouts of adversarial training).
#[derive(Debug)]
pub struct GrowingCache {
    layers: Vec<Option<(Tensor, Tensor)>>,
    /// `(B, len)` key validity, kept once any input had padding.
    valid: Option<Tensor>,
    len: i64,
}

impl GrowingCache {
    pub fn new(cfg: &Gpt2Config) -> Self {
        GrowingCache {
            layers: (0..cfg.n_layer).map(|_| None).collect(),
            valid: None,
            len: 0,
        }
    }

    pub fn len(&self) -> i64 {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// Where an attention layer keeps its keys and values across calls.
enum Cache<'a> {
    None,
    Fixed(&'a mut Tensor, &'a mut Tensor, i64),
    Growing(&'a mut Option<(Tensor, Tensor)>),
    /// One new position per row, written at each row's own column; attention over `width`.
    Slots(&'a mut Tensor, &'a mut Tensor, &'a Tensor, i64),
}

#[derive(Debug)]
struct Attention {
    c_attn: Conv1D,
    c_proj: Conv1D,
    heads: i64,
    dropout: f64,
}

impl Attention {
    fn forward(&self, x: &Tensor, mask: &AttnMask, cache: Cache, train: bool) -> Tensor {
        let qkv = self.c_attn.forward(x).chunk(3, 2);
        let q = split_heads(&qkv[0], self.heads);
        let k = split_heads(&qkv[1], self.heads);
        let v = split_heads(&qkv[2], self.heads);
        let p = if train { self.dropout } else { 0.0 };
        let y = match cache {
            Cache::None => mask.attend(&q, &k, &v, p),
            Cache::Growing(slot) => {
                let (keys, values) = match slot.take() {
                    Some((kp, vp)) => (Tensor::cat(&[kp, k], 2), Tensor::cat(&[vp, v], 2)),
                    None => (k, v),
                };
                let y = mask.attend(&q, &keys, &values, p);
                *slot = Some((keys, values));
                y
            }
            Cache::Fixed(kc, vc, past) => {
                let t = k.size()[2];
                kc.narrow(2, past, t).copy_(&k);
                vc.narrow(2, past, t).copy_(&v);
                let keys = kc.narrow(2, 0, past + t);
                let values = vc.narrow(2, 0, past + t);
                mask.attend(&q, &keys, &values, p)
            }
            Cache::Slots(kc, vc, cols, width) => {
                let rows = Tensor::arange(kc.size()[0], (Kind::Int64, kc.device()));
                let idx = [Some(rows), None, Some(cols.shallow_clone())];
                let _ = kc.index_put_(&idx, &k.squeeze_dim(2), false);
                let _ = vc.index_put_(&idx, &v.squeeze_dim(2), false);
                mask.attend(&q, &kc.narrow(2, 0, width), &vc.narrow(2, 0, width), p)
            }
        };
        self.c_proj
            .forward(&merge_heads(&y))
            .dropout(self.dropout, train)
    }
}

#[derive(Debug)]
struct Block {
    ln_1: LayerNorm,
    attn: Attention,
    ln_2: LayerNorm,
    c_fc: Conv1D,
    mlp_proj: Conv1D,
    act: Activation,
    dropout: f64,
}

impl Block {
    fn new(p: Path, cfg: &Gpt2Config, act: Activation) -> Self {
        let h = cfg.n_embd;
        let std = cfg.initializer_range;
        // HF scales residual projections by 1/sqrt(2 L) at init.
        let proj_std = std / (2.0 * cfg.n_layer as f64).sqrt();
        let a = &p / "attn";
        let m = &p / "mlp";
        Block {
            ln_1: LayerNorm::new(&p / "ln_1", h, cfg.layer_norm_epsilon),
            attn: Attention {
                c_attn: Conv1D::new(&a / "c_attn", h, 3 * h, std),
                c_proj: Conv1D::new(&a / "c_proj", h, h, proj_std),
                heads: cfg.n_head,
                dropout: cfg.attn_pdrop,
            },
            ln_2: LayerNorm::new(&p / "ln_2", h, cfg.layer_norm_epsilon),
            c_fc: Conv1D::new(&m / "c_fc", h, cfg.inner(), std),
            mlp_proj: Conv1D::new(&m / "c_proj", cfg.inner(), h, proj_std),
            act,
            dropout: cfg.resid_pdrop,
        }
    }

    fn forward(&self, x: &Tensor, mask: &AttnMask, cache: Cache, train: bool) -> Tensor {
        let x = x + self.attn.forward(&self.ln_1.forward(x), mask, cache, train);
        let h = self.act.apply(&self.c_fc.forward(&self.ln_2.forward(&x)));
        &x + self.mlp_proj.forward(&h).dropout(self.dropout, train)
    }
}

/// Inputs to [`Gpt2Model::forward`].
pub struct Gpt2Input<'a> {
    /// `(B, T, H)` token or feature embeddings, before position embeddings are added.
    pub embeds: &'a Tensor,
    /// `(B, T)` int64 positions looked up in `wpe`.
    pub position_ids: &'a Tensor,
    /// `(B, T)` 1 for real tokens, 0 for padding; `None` = no padding. With a cache it covers the
    /// new positions only (the cache remembers earlier ones).
    pub attention_mask: Option<&'a Tensor>,
}

/// `GPT2LMHeadModel`: the transformer under `transformer.` plus the tied LM head.
#[derive(Debug)]
pub struct Gpt2Model {
    pub config: Gpt2Config,
    pub wte: Tensor,
    pub wpe: Tensor,
    blocks: Vec<Block>,
    ln_f: LayerNorm,
}

impl Gpt2Model {
    /// Creates the parameters under `p` (pass `vs.root() / "transformer"` for HF layout).
    pub fn new(p: Path, config: &Gpt2Config) -> Result<Self> {
        config.validate()?;
        let act = config.activation()?;
        let h = &p / "h";
        Ok(Gpt2Model {
            wte: embedding(
                &p / "wte",
                config.vocab_size,
                config.n_embd,
                config.initializer_range,
            ),
            wpe: embedding(
                &p / "wpe",
                config.n_positions,
                config.n_embd,
                config.initializer_range,
            ),
            blocks: (0..config.n_layer)
                .map(|i| Block::new(&h / i, config, act))
                .collect(),
            ln_f: LayerNorm::new(&p / "ln_f", config.n_embd, config.layer_norm_epsilon),
            config: config.clone(),
        })
    }

    /// Token embeddings `(B, T) -> (B, T, H)`.
    pub fn embed_ids(&self, ids: &Tensor) -> Tensor {
        Tensor::embedding(&self.wte, ids, -1, false, false)
    }

    /// Shapes of an input: `embeds (B, T, n_embd)`, `position_ids (B, T)`, mask `(B, T)`.
    fn check_input(&self, input: &Gpt2Input) -> Result<(i64, i64)> {
        let (b, t, h) = input.embeds.size3().map_err(|_| {
            ModelError::input(
                "embeds",
                format!("expected (B, T, H), got {:?}", input.embeds.size()),
            )
        })?;
        if h != self.config.n_embd {
            return Err(ModelError::input(
                "embeds",
                format!("width {h} != n_embd {}", self.config.n_embd),
            ));
        }
        if input.position_ids.size() != [b, t] {
            return Err(ModelError::input(
                "position_ids",
                format!(
                    "shape {:?} != (B, T) = {:?}",
                    input.position_ids.size(),
                    [b, t]
                ),
            ));
        }
        if let Some(m) = input.attention_mask {
            if m.size() != [b, t] {
                return Err(ModelError::input(
                    "attention_mask",
                    format!("shape {:?} != {:?}", m.size(), [b, t]),
                ));
            }
        }
        Ok((b, t))
    }

    /// Final hidden states (after `ln_f`).
    ///
    /// # Shapes
    /// `embeds: (B, T, H)`, `position_ids: (B, T)`, `attention_mask: (B, T)` -> `(B, T, H)`.
    /// With a cache holding `past` positions, the new tokens are positions `past .. past + T`.
    pub fn forward(
        &self,
        input: &Gpt2Input,
        cache: Option<&mut KvCache>,
        train: bool,
    ) -> Result<Tensor> {
        let (b, t) = self.check_input(input)?;
        let positions = Tensor::embedding(&self.wpe, input.position_ids, -1, false, false);
        let mut x = (input.embeds + positions).dropout(self.config.embd_pdrop, train);
        match cache {
            None => {
                let mask = AttnMask::causal(input.attention_mask, 0, t);
                for block in &self.blocks {
                    x = block.forward(&x, &mask, Cache::None, train);
                }
            }
            Some(cache) => {
                if cache.batch() != b {
                    return Err(ModelError::input(
                        "kv_cache",
                        format!("batch {} != input batch {b}", cache.batch()),
                    ));
                }
                let past = cache.len;
                cache.reserve(t, input.attention_mask)?;
                let valid = cache
                    .any_padding
                    .then(|| cache.valid.narrow(1, 0, past + t));
                let mask = AttnMask::causal(valid.as_ref(), past, t);
                for (i, block) in self.blocks.iter().enumerate() {
                    let (k, v) = (&mut cache.keys[i], &mut cache.values[i]);
                    x = block.forward(&x, &mask, Cache::Fixed(k, v, past), train);
                }
                cache.len += t;
            }
        }
        Ok(self.ln_f.forward(&x))
    }

    /// One new position for every row of a [`SlotCache`], each at its own length: `embeds:
    /// (R, 1, H)`, `position_ids: (R, 1)` -> `(R, 1, H)`. `advance[r]` says whether row `r`
    /// keeps the position (an idle row computes on scratch, which the next occupant's
    /// [`SlotCache::admit`] overwrites). A row's result equals [`Self::forward`] over its own
    /// sequence alone.
    pub fn forward_slots(
        &self,
        input: &Gpt2Input,
        cache: &mut SlotCache,
        advance: &[bool],
    ) -> Result<Tensor> {
        let (b, t) = self.check_input(input)?;
        if t != 1 || b != cache.rows() || advance.len() as i64 != b {
            return Err(ModelError::input(
                "slot_cache",
                format!(
                    "one position per row expected: input ({b}, {t}), {} rows, {} flags",
                    cache.rows(),
                    advance.len()
                ),
            ));
        }
        let (cols, key_mask) = cache.step(advance)?;
        let width = key_mask.size()[3];
        let mask = AttnMask::Explicit(key_mask);
        let positions = Tensor::embedding(&self.wpe, input.position_ids, -1, false, false);
        let mut x = input.embeds + positions;
        for (i, block) in self.blocks.iter().enumerate() {
            let (k, v) = (&mut cache.keys[i], &mut cache.values[i]);
            x = block.forward(&x, &mask, Cache::Slots(k, v, &cols, width), false);
        }
        Ok(self.ln_f.forward(&x))
    }

    /// [`Self::forward`] through a [`GrowingCache`] (autograd-safe incremental decoding):
    /// the new tokens are positions `cache.len() .. cache.len() + T`.
    pub fn forward_growing(
        &self,
        input: &Gpt2Input,
        cache: &mut GrowingCache,
        train: bool,
    ) -> Result<Tensor> {
        let (b, t) = self.check_input(input)?;
        if let Some(Some((keys, _))) = cache.layers.first() {
            if keys.size()[0] != b {
                return Err(ModelError::input(
                    "growing_cache",
                    format!("batch {} != input batch {b}", keys.size()[0]),
                ));
            }
        }
        let past = cache.len;
        if past + t > self.config.n_positions {
            return Err(ModelError::input(
                "embeds",
                format!(
                    "{past} + {t} positions exceed n_positions {}",
                    self.config.n_positions
                ),
            ));
        }
        let device = input.embeds.device();
        if input.attention_mask.is_some() || cache.valid.is_some() {
            let old = cache
                .valid
                .take()
                .unwrap_or_else(|| Tensor::ones([b, past], (Kind::Int64, device)));
            let new = input.attention_mask.map_or_else(
                || Tensor::ones([b, t], (Kind::Int64, device)),
                |m| m.to_kind(Kind::Int64),
            );
            cache.valid = Some(Tensor::cat(&[old, new], 1));
        }
        let positions = Tensor::embedding(&self.wpe, input.position_ids, -1, false, false);
        let mut x = (input.embeds + positions).dropout(self.config.embd_pdrop, train);
        let mask = AttnMask::causal(cache.valid.as_ref(), past, t);
        for (block, slot) in self.blocks.iter().zip(cache.layers.iter_mut()) {
            x = block.forward(&x, &mask, Cache::Growing(slot), train);
        }
        cache.len += t;
        Ok(self.ln_f.forward(&x))
    }

    /// Tied LM head: `(.., H) -> (.., V)`.
    pub fn logits(&self, hidden: &Tensor) -> Tensor {
        hidden.matmul(&self.wte.tr())
    }
}

/// Positions `0 .. T` for every row: `(B, T)`.
pub fn arange_positions(batch: i64, t: i64, offset: i64, device: Device) -> Tensor {
    Tensor::arange_start(offset, offset + t, (Kind::Int64, device))
        .unsqueeze(0)
        .expand([batch, t], false)
}

/// Maps a HF GPT-2 checkpoint key (`GPT2LMHeadModel`: `transformer.*`, or `GPT2Model`: bare) to
/// our variable name under `var_prefix` (empty for a bare LM).
pub fn hf_key_use(key: &str, var_prefix: &str) -> crate::weights::KeyUse {
    use crate::weights::KeyUse;
    if key == "lm_head.weight" || key.ends_with(".attn.bias") || key.ends_with(".attn.masked_bias")
    {
        return KeyUse::Unused;
    }
    let bare = key.strip_prefix("transformer.").unwrap_or(key);
    KeyUse::Var(format!("{var_prefix}transformer.{bare}"))
}
