//! A graph follower (speaker-follower loop, Fried et al. 2018): at each step it reads the
//! instruction and the navigable neighbours of its viewpoint, each described by its direction,
//! the object names visible towards it and (optionally) an image feature of that view, and picks
//! a neighbour or STOP; at the stop it points at one object (REVERIE's RGS).
//!
//! - Instruction: a BERT-architecture encoder ([`BertModel`]: a small random one, or a Hugging
//!   Face directory such as MiniLM), projected to the state width.
//! - Candidates: `LN(W_a angle + W_o mean(name-token embeddings) [+ W_i image])`; the STOP
//!   candidate has its own flag in the angle features and the panorama's names as its bag.
//! - State: a GRU cell over the chosen candidate's embedding plus a step embedding, started
//!   from the mean instruction; the state attends to the instruction (`ctx`), and every
//!   candidate attends to the instruction from `candidate + state` (cross-attention), so each
//!   direction can find the words about it.
//! - Scores: an MLP over `[candidate; its attended words; state; candidate * state]`; the
//!   grounding head is the same shape over the objects at the stop.

use crate::bert::{BertInput, BertModel};
use crate::config::BertConfig;
use crate::error::{ModelError, Result};
use crate::layers::{embedding, merge_heads, split_heads, AttnMask, LayerNorm, Linear};
use serde::{Deserialize, Serialize};
use tch::nn::{Path, VarStore};
use tch::{Device, Kind, Tensor};

/// Features of a seen thing: `sin Δh, cos Δh, sin e, cos e, metres / 5, is_stop` (`Δh`
/// relative to the agent's heading), then how many of its object-name words the instruction
/// uses, from here and at the neighbour (each `min(n, 3) / 3`): an exact-word cue that carries
/// over to unseen buildings, where learned embeddings of rare names do not.
pub const ANGLE_FEATURES: usize = 8;

/// The follower's architecture; stored as `aigen_follower.json` in a model directory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FollowerConfig {
    /// The instruction encoder (its `vocab_size` is the tokenizer's).
    pub encoder: BertConfig,
    /// Width of the state, candidate and object embeddings.
    pub hidden: i64,
    /// Heads of the state's and candidates' attention over the instruction.
    pub heads: i64,
    /// Image feature width per view; 0 = the follower uses no images.
    pub image_width: i64,
    /// Decisions per episode before a forced stop (sizes the step embedding).
    pub max_steps: i64,
    /// Dropout on candidate, object and instruction embeddings while training.
    pub dropout: f64,
    /// Candidates also carry the names listed at the neighbour itself: REVERIE lists objects
    /// within 3 m of a viewpoint, while a view's image shows what lies beyond, so the
    /// neighbour's list stands in for the far part of the view.
    pub lookahead: bool,
}

impl FollowerConfig {
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, message: String| {
            Err(ModelError::Config {
                field: field.into(),
                message,
            })
        };
        self.encoder.validate()?;
        if self.hidden <= 0 || self.heads <= 0 || self.hidden % self.heads != 0 {
            return bad(
                "hidden",
                format!(
                    "{} must be a positive multiple of heads = {}",
                    self.hidden, self.heads
                ),
            );
        }
        if self.image_width < 0 {
            return bad("image_width", format!("{} is negative", self.image_width));
        }
        if self.max_steps <= 0 {
            return bad("max_steps", format!("{} must be positive", self.max_steps));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad("dropout", format!("{} is outside [0, 1)", self.dropout));
        }
        Ok(())
    }
}

/// Multi-head attention from queries of width `hidden` to the projected instruction.
#[derive(Debug)]
struct CrossAttention {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    heads: i64,
}

impl CrossAttention {
    fn new(p: Path, hidden: i64, heads: i64) -> Self {
        CrossAttention {
            q: Linear::new(&p / "q", hidden, hidden, 0.02),
            k: Linear::new(&p / "k", hidden, hidden, 0.02),
            v: Linear::new(&p / "v", hidden, hidden, 0.02),
            o: Linear::new(&p / "o", hidden, hidden, 0.02),
            heads,
        }
    }

    /// `query: (B, Q, H)` over `keys: (B, L, H)` with `mask: (B, L)` -> `(B, Q, H)`.
    fn forward(&self, query: &Tensor, keys: &Tensor, mask: &AttnMask) -> Tensor {
        let q = split_heads(&self.q.forward(query), self.heads);
        let k = split_heads(&self.k.forward(keys), self.heads);
        let v = split_heads(&self.v.forward(keys), self.heads);
        self.o.forward(&merge_heads(&mask.attend(&q, &k, &v, 0.0)))
    }
}

/// `[x; a; s; x * s] -> H -> 1`.
#[derive(Debug)]
struct Scorer {
    hidden: Linear,
    out: Linear,
}

impl Scorer {
    fn new(p: Path, h: i64) -> Self {
        Scorer {
            hidden: Linear::new(&p / "hidden", 4 * h, h, 0.02),
            out: Linear::new(&p / "out", h, 1, 0.02),
        }
    }

    /// `x, a: (B, N, H)`, `s: (B, H)` -> `(B, N)`.
    fn forward(&self, x: &Tensor, a: &Tensor, s: &Tensor) -> Tensor {
        let s = s.unsqueeze(1).expand_as(x);
        let joint = Tensor::cat(&[x, a, &s, &(x * &s)], -1);
        self.out
            .forward(&self.hidden.forward(&joint).gelu("none"))
            .squeeze_dim(-1)
    }
}

/// Bags of name tokens, one per seen thing, for `embedding_bag` (mean mode; an empty bag is
/// a zero vector): `ids: (T,)` int64 all tokens, `offsets: (B * N,)` int64 where each bag starts.
pub struct Bag {
    pub ids: Tensor,
    pub offsets: Tensor,
}

/// Things seen from a viewpoint, batched: candidates (STOP first) or objects.
///
/// # Shapes
/// `angles: (B, N, ANGLE_FEATURES)` f32, `names`: the names seen in that direction from
/// here, `ahead`: the names listed at the neighbour (followers with `lookahead`), `valid:
/// (B, N)` bool, `images: (B, N, F)` f32 when the follower uses images.
pub struct Seen {
    pub angles: Tensor,
    pub names: Bag,
    pub ahead: Option<Bag>,
    pub valid: Tensor,
    pub images: Option<Tensor>,
}

/// The encoded instruction of a batch.
pub struct Encoded {
    /// `(B, L, H)` projected token states.
    pub tokens: Tensor,
    /// `(B, L)` real tokens.
    pub mask: Tensor,
    /// `(B, H)` masked mean.
    pub pooled: Tensor,
}

/// One decision's outputs.
pub struct StepOut {
    /// `(B, C)` candidate scores, invalid candidates at `-1e9`.
    pub logits: Tensor,
    /// `(B, C, H)` candidate embeddings (the chosen one feeds the next step).
    pub candidates: Tensor,
    /// `(B, H)` the new recurrent state.
    pub state: Tensor,
    /// `(B, H)` the state after reading the instruction (what grounding scores against).
    pub reading: Tensor,
}

#[derive(Debug)]
pub struct Follower {
    pub config: FollowerConfig,
    pub vs: VarStore,
    encoder: BertModel,
    text_proj: Linear,
    angle_proj: Linear,
    name_proj: Linear,
    ahead_proj: Option<Linear>,
    image_proj: Option<Linear>,
    cand_ln: LayerNorm,
    obj_angle_proj: Linear,
    obj_ln: LayerNorm,
    start: Tensor,
    step_emb: Tensor,
    init: Linear,
    gru_x: Linear,
    gru_h: Linear,
    read: CrossAttention,
    reading: Linear,
    cand_attn: CrossAttention,
    cand_score: Scorer,
    obj_attn: CrossAttention,
    obj_score: Scorer,
}

impl Follower {
    /// A randomly initialised follower on `device` (libtorch's generator: seed it first).
    pub fn new(config: &FollowerConfig, device: Device) -> Result<Self> {
        config.validate()?;
        let vs = VarStore::new(device);
        let root = vs.root();
        let h = config.hidden;
        let he = config.encoder.hidden_size;
        let a = ANGLE_FEATURES as i64;
        let f = &root / "follower";
        let follower = Follower {
            encoder: BertModel::new(&root / "encoder", &config.encoder)?,
            text_proj: Linear::new(&f / "text_proj", he, h, 0.02),
            angle_proj: Linear::new(&f / "angle_proj", a, h, 0.02),
            name_proj: Linear::new(&f / "name_proj", he, h, 0.02),
            ahead_proj: config
                .lookahead
                .then(|| Linear::new(&f / "ahead_proj", he, h, 0.02)),
            image_proj: (config.image_width > 0)
                .then(|| Linear::new(&f / "image_proj", config.image_width, h, 0.02)),
            cand_ln: LayerNorm::new(&f / "cand_ln", h, 1e-5),
            obj_angle_proj: Linear::new(&f / "obj_angle_proj", a, h, 0.02),
            obj_ln: LayerNorm::new(&f / "obj_ln", h, 1e-5),
            start: embedding(&f / "start", 1, h, 0.02),
            step_emb: embedding(&f / "step_emb", config.max_steps + 1, h, 0.02),
            init: Linear::new(&f / "init", h, h, 0.02),
            gru_x: Linear::new(&f / "gru_x", h, 3 * h, 0.02),
            gru_h: Linear::new(&f / "gru_h", h, 3 * h, 0.02),
            read: CrossAttention::new(&f / "read", h, config.heads),
            reading: Linear::new(&f / "reading", 2 * h, h, 0.02),
            cand_attn: CrossAttention::new(&f / "cand_attn", h, config.heads),
            cand_score: Scorer::new(&f / "cand_score", h),
            obj_attn: CrossAttention::new(&f / "obj_attn", h, config.heads),
            obj_score: Scorer::new(&f / "obj_score", h),
            config: config.clone(),
            vs,
        };
        Ok(follower)
    }

    /// The encoder's variable-name prefix (`encoder.`), for loading a HF BERT into it.
    pub const ENCODER_PREFIX: &'static str = "encoder.";

    pub fn device(&self) -> Device {
        self.vs.device()
    }

    /// Encodes instructions. `ids, mask: (B, L)` int64 (mask 1 = token).
    pub fn encode(&self, ids: &Tensor, mask: &Tensor, train: bool) -> Result<Encoded> {
        let (b, l) = ids.size2().map_err(|_| {
            ModelError::input(
                "instruction ids",
                format!("expected (B, L), got {:?}", ids.size()),
            )
        })?;
        if l > self.config.encoder.max_position_embeddings {
            return Err(ModelError::input(
                "instruction ids",
                format!(
                    "{l} tokens exceed the encoder's {} positions",
                    self.config.encoder.max_position_embeddings
                ),
            ));
        }
        let positions = Tensor::arange(l, (Kind::Int64, ids.device()))
            .unsqueeze(0)
            .expand([b, l], false);
        let embeds = self.encoder.embed_ids(ids);
        let hidden = self.encoder.forward(
            &BertInput {
                embeds: &embeds,
                position_ids: &positions,
                token_type_ids: None,
                attention_mask: Some(mask),
            },
            train,
        )?;
        let tokens = self
            .text_proj
            .forward(&hidden)
            .dropout(self.config.dropout, train);
        let m = mask.to_kind(Kind::Float).unsqueeze(-1);
        let pooled = (&tokens * &m).sum_dim_intlist(1, false, Kind::Float)
            / m.sum_dim_intlist(1, false, Kind::Float).clamp_min(1.0);
        Ok(Encoded {
            tokens,
            mask: mask.shallow_clone(),
            pooled,
        })
    }

    /// The state before the first decision and the "previous action" input of step 0.
    pub fn initial(&self, encoded: &Encoded) -> (Tensor, Tensor) {
        let b = encoded.pooled.size()[0];
        let state = self.init.forward(&encoded.pooled).tanh();
        let prev = self.start.expand([b, self.config.hidden], false);
        (state, prev)
    }

    /// Mean of the name-token embeddings of each bag: `(B, N, He)`.
    fn bag_mean(&self, bag: &Bag, b: i64, n: i64) -> Tensor {
        let (mean, _, _, _) = Tensor::embedding_bag::<Tensor>(
            &self.encoder.word_embeddings,
            &bag.ids,
            &bag.offsets,
            false,
            1,
            false,
            None,
            false,
        );
        mean.view([b, n, -1])
    }

    /// The projected names of each seen thing: `(B, N, H)`.
    fn names(&self, seen: &Seen) -> Tensor {
        let (b, n, _) = seen.angles.size3().unwrap_or((1, 1, 1));
        let mut x = self.name_proj.forward(&self.bag_mean(&seen.names, b, n));
        if let (Some(proj), Some(ahead)) = (&self.ahead_proj, &seen.ahead) {
            x += proj.forward(&self.bag_mean(ahead, b, n));
        }
        x
    }

    fn check_seen(&self, seen: &Seen, what: &str) -> Result<()> {
        let s = seen.angles.size();
        if s.len() != 3 || s[2] != ANGLE_FEATURES as i64 {
            return Err(ModelError::input(
                what,
                format!("angles must be (B, N, {ANGLE_FEATURES}), got {s:?}"),
            ));
        }
        if self.config.lookahead != seen.ahead.is_some() && what == "candidates" {
            return Err(ModelError::input(
                what,
                format!(
                    "lookahead names {} for a follower with lookahead = {}",
                    if seen.ahead.is_some() {
                        "given"
                    } else {
                        "missing"
                    },
                    self.config.lookahead
                ),
            ));
        }
        match (&seen.images, self.config.image_width) {
            (None, 0) => Ok(()),
            (Some(i), w) if w > 0 && i.size().last() == Some(&w) => Ok(()),
            (Some(i), w) => Err(ModelError::input(
                what,
                format!(
                    "image features {:?} for a follower of image_width {w}",
                    i.size()
                ),
            )),
            (None, w) => Err(ModelError::input(
                what,
                format!("no image features for a follower of image_width {w}"),
            )),
        }
    }

    /// One decision. `state, prev: (B, H)`, `step: (B,)` int64 (decisions taken so far).
    pub fn step(
        &self,
        encoded: &Encoded,
        state: &Tensor,
        prev: &Tensor,
        step: &Tensor,
        candidates: &Seen,
        train: bool,
    ) -> Result<StepOut> {
        self.check_seen(candidates, "candidates")?;
        let p = self.config.dropout;
        let mut c = self.angle_proj.forward(&candidates.angles) + self.names(candidates);
        if let (Some(proj), Some(img)) = (&self.image_proj, &candidates.images) {
            c += proj.forward(img);
        }
        let c = self.cand_ln.forward(&c).dropout(p, train);
        // GRU cell over the previous choice.
        let steps = step.clamp_max(self.config.max_steps);
        let x = prev + Tensor::embedding(&self.step_emb, &steps, -1, false, false);
        let gx = self.gru_x.forward(&x).chunk(3, -1);
        let gh = self.gru_h.forward(state).chunk(3, -1);
        let r = (&gx[0] + &gh[0]).sigmoid();
        let z = (&gx[1] + &gh[1]).sigmoid();
        let n = (&gx[2] + r * &gh[2]).tanh();
        let new_state: Tensor = (z.ones_like() - &z) * n + &z * state;
        let text_mask = AttnMask::padding(Some(&encoded.mask));
        let ctx = self
            .read
            .forward(&new_state.unsqueeze(1), &encoded.tokens, &text_mask)
            .squeeze_dim(1);
        let reading = self
            .reading
            .forward(&Tensor::cat(&[&new_state, &ctx], -1))
            .tanh();
        let attended =
            self.cand_attn
                .forward(&(&c + reading.unsqueeze(1)), &encoded.tokens, &text_mask);
        let logits = self
            .cand_score
            .forward(&c, &attended, &reading)
            .masked_fill(&candidates.valid.logical_not(), -1e9);
        Ok(StepOut {
            logits,
            candidates: c,
            state: new_state,
            reading,
        })
    }

    /// Scores the objects at the stop: `reading: (B, H)` from the stop decision -> `(B, O)`,
    /// invalid objects at `-1e9`.
    pub fn ground(
        &self,
        encoded: &Encoded,
        reading: &Tensor,
        objects: &Seen,
        train: bool,
    ) -> Result<Tensor> {
        let s = objects.angles.size();
        if s.len() != 3 || s[2] != ANGLE_FEATURES as i64 {
            return Err(ModelError::input(
                "objects",
                format!("angles must be (B, O, {ANGLE_FEATURES}), got {s:?}"),
            ));
        }
        let o = self
            .obj_ln
            .forward(&(self.obj_angle_proj.forward(&objects.angles) + self.names(objects)));
        let o = o.dropout(self.config.dropout, train);
        let text_mask = AttnMask::padding(Some(&encoded.mask));
        let attended =
            self.obj_attn
                .forward(&(&o + reading.unsqueeze(1)), &encoded.tokens, &text_mask);
        Ok(self
            .obj_score
            .forward(&o, &attended, reading)
            .masked_fill(&objects.valid.logical_not(), -1e9))
    }
}

/// Keeps rows of an [`Encoded`] (e.g. the rows still deciding).
pub fn select_rows(encoded: &Encoded, rows: &Tensor) -> Encoded {
    Encoded {
        tokens: encoded.tokens.index_select(0, rows),
        mask: encoded.mask.index_select(0, rows),
        pooled: encoded.pooled.index_select(0, rows),
    }
}

/// The follower's model-directory file (beside `model.safetensors` and `tokenizer.json`).
pub const FOLLOWER_CONFIG: &str = "aigen_follower.json";

impl Follower {
    /// Copies a pretrained BERT encoder (e.g. MiniLM from [`crate::hf::BertEncoder`]) into the
    /// follower's encoder; its configuration must be the follower's `encoder`.
    pub fn load_encoder(&mut self, pretrained: &crate::hf::BertEncoder) -> Result<()> {
        if pretrained.model.config != self.config.encoder {
            return Err(ModelError::Config {
                field: "encoder".into(),
                message: "the pretrained encoder's config.json differs from the follower's encoder"
                    .into(),
            });
        }
        let ours = self.vs.variables();
        let _guard = tch::no_grad_guard();
        for (name, t) in pretrained.vs.variables() {
            let key = format!("{}{name}", Self::ENCODER_PREFIX);
            let mut dst = ours
                .get(&key)
                .ok_or_else(|| ModelError::Config {
                    field: "encoder".into(),
                    message: format!("pretrained tensor `{name}` has no place in the follower"),
                })?
                .shallow_clone();
            dst.copy_(&t.to_device(dst.device()));
        }
        Ok(())
    }

    /// Writes `aigen_follower.json` and `model.safetensors` into `dir`.
    pub fn save_dir(&self, dir: &std::path::Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| ModelError::io(dir, e))?;
        crate::config::write_json(&dir.join(FOLLOWER_CONFIG), &self.config)?;
        crate::weights::save(
            &dir.join(crate::model_dir::WEIGHTS),
            &crate::weights::named_vars(&self.vs),
        )
    }

    /// Loads a follower directory strictly (every tensor present with its shape, nothing
    /// extra), refusing non-finite weights by name.
    pub fn load_dir(dir: &std::path::Path, device: Device) -> Result<Self> {
        let config: FollowerConfig = crate::config::read_json(&dir.join(FOLLOWER_CONFIG))?;
        let follower = {
            let _rng = crate::torch_rng_lock();
            Follower::new(&config, device)?
        };
        let weights = dir.join(crate::model_dir::WEIGHTS);
        crate::weights::load(
            &follower.vs,
            &weights,
            |k| crate::weights::KeyUse::Var(k.to_string()),
            |_| false,
        )?;
        for (name, t) in crate::weights::named_vars(&follower.vs) {
            let finite = t.isfinite().all().int64_value(&[]) == 1;
            if !finite {
                return Err(ModelError::Safetensors {
                    path: weights.clone(),
                    message: format!("tensor `{name}` holds NaN or infinite values"),
                });
            }
        }
        Ok(follower)
    }
}
