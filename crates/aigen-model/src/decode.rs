//! Incremental decoding over a preallocated [`KvCache`]: batched greedy, beam search (width,
//! length penalty), sampling (temperature, top-k, top-p), all with optional no-repeat-n-gram.
//! Runs without autograd. Sampling draws from an explicit seeded ChaCha RNG on the CPU, so a
//! seed gives the same instructions on every device and thread count.

use crate::copy::{CopyHead, CopyMemory};
use crate::error::{ModelError, Result};
use crate::gpt2::{Gpt2Input, Gpt2Model, KvCache};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

/// Serialised internally tagged (`{"kind": "beam", "width": 4, ...}`), as job provenance
/// records it: settings compared key by key, not as Debug text.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Strategy {
    Greedy,
    /// Beam search; hypotheses are ranked by `sum log p / length^length_penalty` (length counts
    /// the EOS), and a batch row stops once `width` hypotheses finished and no running beam
    /// can beat the worst of them (HF's `early_stopping=False` rule).
    Beam {
        width: usize,
        length_penalty: f64,
    },
    /// Ancestral sampling from `softmax(logits / temperature)` restricted to the `top_k` most
    /// likely tokens (0 = all) and the smallest set with mass >= `top_p` (1.0 = all).
    Sample {
        temperature: f64,
        top_k: usize,
        top_p: f64,
    },
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DecodeOptions {
    pub strategy: Strategy,
    pub max_new_tokens: usize,
    /// Forbid repeating any n-gram of this size within an instruction (0 = off).
    pub no_repeat_ngram: usize,
    pub seed: u64,
}

impl DecodeOptions {
    pub fn greedy(max_new_tokens: usize) -> Self {
        DecodeOptions {
            strategy: Strategy::Greedy,
            max_new_tokens,
            no_repeat_ngram: 0,
            seed: 0,
        }
    }

    pub(crate) fn validate(&self) -> Result<()> {
        if self.max_new_tokens == 0 {
            return Err(ModelError::input("max_new_tokens", "must be at least 1"));
        }
        match self.strategy {
            Strategy::Beam { width: 0, .. } => {
                Err(ModelError::input("beam.width", "must be at least 1"))
            }
            Strategy::Sample { temperature, .. }
                if temperature <= 0.0 || !temperature.is_finite() =>
            {
                Err(ModelError::input(
                    "sample.temperature",
                    format!("must be positive, got {temperature}"),
                ))
            }
            Strategy::Sample { top_p, .. } if !(top_p > 0.0 && top_p <= 1.0) => Err(
                ModelError::input("sample.top_p", format!("must be in (0, 1], got {top_p}")),
            ),
            _ => Ok(()),
        }
    }
}

/// One generated instruction per batch row (EOS stripped) and its score: the sum of token
/// log-probabilities (EOS included) for greedy and sampling, the length-normalised score for beam.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    pub tokens: Vec<Vec<i64>>,
    pub scores: Vec<f64>,
    /// Beam search only (empty otherwise): per row, the n-best list `(score, tokens)`, best
    /// first, up to `width` distinct hypotheses (finished ones, then the running ones if the row
    /// did not stop), so a critic can rerank them. `nbest[r][0]` is `(scores[r], tokens[r])`.
    pub nbest: Vec<Vec<(f64, Vec<i64>)>>,
}

/// Where decoding starts: the embedded prompt, ending with the token that predicts the first
/// new one (BOS). Rows may be left-padded.
pub struct DecodeStart {
    /// `(B, P, H)`.
    pub embeds: Tensor,
    /// `(B, P)` int64, 1 = real.
    pub mask: Tensor,
    /// `(B, P)` int64 positions.
    pub positions: Tensor,
    /// `(B, P)` int64: the object-name token at each prompt position, -1 elsewhere
    /// ([`crate::copy::object_ids`]); what a copying head may point at. `None` without one.
    pub objects: Option<Tensor>,
}

/// Next-token scores of the rows being decoded: the tied LM head's logits, or with a copying
/// head the log-probabilities of its mixture. Its rows follow the cache's reorderings.
///
/// With a head that copies whole names ([`crate::copy::CopyUnit::Name`]) it also keeps, per
/// row, the pieces still owed to a name being copied: a decoder calls [`Self::force`] after its
/// bans (those pieces are the only choice, at log-probability 0) and [`Self::push`] with the
/// tokens it took. A token is a copy when its copied mass exceeds its generated mass (the more
/// likely of the two ways the mixture made it); the copied name is the slot of most mass among
/// the names starting with it.
pub(crate) struct Head<'a> {
    lm: &'a Gpt2Model,
    copy: Option<(&'a CopyHead, CopyMemory)>,
    /// Per row, the rest of the name being copied, next piece first.
    owed: Vec<std::collections::VecDeque<i64>>,
    /// The last [`Self::scores`] call's mixture parts: generated `(R, V)`, copied `(R, M)`.
    parts: Option<(Tensor, Tensor)>,
}

impl<'a> Head<'a> {
    /// The head of a prefilled prompt (`hidden: (B, P, H)` at the prompt's positions).
    pub(crate) fn new(
        lm: &'a Gpt2Model,
        copy: Option<&'a CopyHead>,
        hidden: &Tensor,
        objects: Option<&Tensor>,
    ) -> Result<Self> {
        let copy = match (copy, objects) {
            (None, _) => None,
            (Some(head), Some(objects)) => Some((head, head.memory(hidden, objects)?)),
            (Some(_), None) => {
                return Err(ModelError::input(
                    "objects",
                    "a copying generator needs the prompt's object positions",
                ))
            }
        };
        let rows = hidden.size()[0] as usize;
        Ok(Head {
            lm,
            copy,
            owed: vec![Default::default(); rows],
            parts: None,
        })
    }

    /// A copying head whose `rows` hold nothing yet ([`Self::admit`] fills them).
    pub(crate) fn slots(
        lm: &'a Gpt2Model,
        copy: Option<&'a CopyHead>,
        rows: i64,
        width: i64,
    ) -> Self {
        let (kind, device, h) = (lm.wte.kind(), lm.wte.device(), lm.config.n_embd);
        Head {
            lm,
            copy: copy.map(|c| (c, CopyMemory::empty(rows, width, h, kind, device))),
            owed: vec![Default::default(); rows as usize],
            parts: None,
        }
    }

    /// Whether copies are whole names (the state [`Self::force`] and [`Self::push`] keep).
    fn copies_names(&self) -> bool {
        matches!(&self.copy, Some((head, _)) if !head.unit().is_piece())
    }

    /// `(R, H) -> (R, V)` float32 scores.
    pub(crate) fn scores(&mut self, last: &Tensor) -> Result<Tensor> {
        let logits = self.lm.logits(last);
        let names = self.copies_names();
        match &self.copy {
            None => Ok(logits.to_kind(Kind::Float)),
            Some((head, memory)) if names => {
                let mix = head.mixture(last, &logits, memory)?;
                self.parts = Some((mix.generated, mix.copied));
                Ok(mix.log_probs)
            }
            Some((head, memory)) => head.log_probs(last, &logits, memory),
        }
    }

    /// Makes the next piece of a name being copied the only choice of its row (after the
    /// decoder's bans, which a name's own pieces are exempt from).
    pub(crate) fn force(&self, scores: &mut Tensor) {
        let (mut rows, mut toks) = (Vec::new(), Vec::new());
        for (r, owed) in self.owed.iter().enumerate() {
            if let Some(&t) = owed.front() {
                rows.push(r as i64);
                toks.push(t);
            }
        }
        if rows.is_empty() {
            return;
        }
        let device = scores.device();
        let v = scores.size()[1];
        let r = Tensor::from_slice(&rows).to_device(device);
        let t = Tensor::from_slice(&toks).to_device(device);
        let only = Tensor::full(
            [rows.len() as i64, v],
            f64::NEG_INFINITY,
            (scores.kind(), device),
        )
        .scatter_value(1, &t.unsqueeze(1), 0.0);
        let _ = scores.index_copy_(0, &r, &only);
    }

    /// Records the token each row took after the last [`Self::scores`]: a row owing pieces pays
    /// one; a row whose token is a copy of a name of several pieces now owes the rest.
    pub(crate) fn push(&mut self, tokens: &[i64]) -> Result<()> {
        if !self.copies_names() {
            return Ok(());
        }
        let Some((generated, copied)) = &self.parts else {
            return Err(ModelError::input("copy", "push before scores"));
        };
        let Some((_, memory)) = &self.copy else {
            return Ok(());
        };
        let device = generated.device();
        let ids = Tensor::from_slice(tokens).to_device(device).unsqueeze(1);
        let gen = to_vec_f64(&generated.gather(1, &ids, false));
        let m = copied.size()[1] as usize;
        let slots = to_vec_f64(copied);
        for (r, &tok) in tokens.iter().enumerate() {
            let owed = &mut self.owed[r];
            if let Some(next) = owed.pop_front() {
                if next != tok {
                    owed.clear(); // a forced length cut the name: the row is ending anyway
                }
                continue;
            }
            let mut best: Option<(f64, usize)> = None;
            let mut mass = 0.0;
            for (j, name) in memory.names(r).iter().enumerate() {
                if name.first() == Some(&tok) {
                    let a = slots[r * m + j];
                    mass += a;
                    if best.is_none_or(|(b, _)| a > b) {
                        best = Some((a, j));
                    }
                }
            }
            if let Some((_, j)) = best {
                if mass > gen[r] {
                    owed.extend(memory.names(r)[j][1..].iter().copied());
                }
            }
        }
        Ok(())
    }

    pub(crate) fn select_rows(&mut self, index: &Tensor) {
        if let Some((_, memory)) = &mut self.copy {
            memory.select_rows(index);
        }
        if self.copies_names() {
            let rows = to_vec_i64(index);
            self.owed = rows
                .iter()
                .map(|&r| self.owed[r as usize].clone())
                .collect();
            if let Some((g, c)) = &self.parts {
                self.parts = Some((g.index_select(0, index), c.index_select(0, index)));
            }
        }
    }

    /// Rows `index` take the prompts of `group` (a head built by [`Self::new`]).
    pub(crate) fn admit(&mut self, index: &Tensor, group: &Head) -> Result<()> {
        if let (Some((_, memory)), Some((_, new))) = (&mut self.copy, &group.copy) {
            memory.admit(index, new)?;
        }
        if self.copies_names() {
            for r in to_vec_i64(index) {
                self.owed[r as usize].clear();
            }
        }
        Ok(())
    }
}

/// Tokens that would complete an n-gram already present in `seq`.
fn banned_tokens(seq: &[i64], n: usize) -> Vec<i64> {
    if n == 0 || seq.len() + 1 < n {
        return Vec::new();
    }
    let tail = &seq[seq.len() + 1 - n..];
    seq.windows(n)
        .filter(|w| &w[..n - 1] == tail)
        .map(|w| w[n - 1])
        .collect()
}

pub(crate) fn ban(logits: &mut Tensor, seqs: &[Vec<i64>], n: usize) {
    let (mut rows, mut toks) = (Vec::new(), Vec::new());
    for (r, s) in seqs.iter().enumerate() {
        for t in banned_tokens(s, n) {
            rows.push(r as i64);
            toks.push(t);
        }
    }
    if !rows.is_empty() {
        let d = logits.device();
        let idx = [
            Some(Tensor::from_slice(&rows).to_device(d)),
            Some(Tensor::from_slice(&toks).to_device(d)),
        ];
        let _ = logits.index_put_(
            &idx,
            &Tensor::from(f32::NEG_INFINITY)
                .to_device(d)
                .to_kind(logits.kind()),
            false,
        );
    }
}

pub(crate) fn to_vec_i64(t: &Tensor) -> Vec<i64> {
    Vec::<i64>::try_from(
        t.to_kind(Kind::Int64)
            .to_device(tch::Device::Cpu)
            .view([-1]),
    )
    .unwrap_or_default()
}

pub(crate) fn to_vec_f64(t: &Tensor) -> Vec<f64> {
    Vec::<f64>::try_from(
        t.to_kind(Kind::Double)
            .to_device(tch::Device::Cpu)
            .view([-1]),
    )
    .unwrap_or_default()
}

/// Samples one token per row of `probs: (B, V)` (unnormalised allowed) by inverse CDF, row `r`
/// with the uniform `u[r]`.
fn sample_rows(probs: &Tensor, u: &[f64]) -> Tensor {
    let probs = probs.to_kind(Kind::Double);
    let cum = probs.cumsum(-1, Kind::Double);
    let total = cum.select(1, -1).unsqueeze(1);
    let threshold = Tensor::from_slice(u).to_device(probs.device()).unsqueeze(1) * &total;
    let last = probs.size()[1] - 1;
    cum.lt_tensor(&threshold)
        .sum_dim_intlist(-1, false, Kind::Int64)
        .clamp_max(last)
}

/// One token per row of f32 `logits: (B, V)` and its log-probability: sampled (row `r` drawing
/// with `u[r]`) or the argmax. The one selection rule of the static and the continuous decoders;
/// every operation is row-wise, so a row's token does not depend on the other rows. The
/// follower's student forcing samples its moves with it too.
pub fn choose(logits: &Tensor, strategy: &Strategy, u: &[f64]) -> (Vec<i64>, Vec<f64>) {
    let ids = match *strategy {
        Strategy::Sample {
            temperature,
            top_k,
            top_p,
        } => sample_step(logits, temperature, top_k, top_p, u),
        _ => logits.argmax(-1, false),
    };
    let logp = logits
        .log_softmax(-1, Kind::Float)
        .gather(1, &ids.unsqueeze(1), false);
    (to_vec_i64(&ids), to_vec_f64(&logp))
}

/// One sampled token per row of `logits: (B, V)`, row `r` drawing with `u[r]`.
fn sample_step(logits: &Tensor, temperature: f64, top_k: usize, top_p: f64, u: &[f64]) -> Tensor {
    let v = logits.size()[1];
    let mut l = logits.to_kind(Kind::Float) / temperature;
    if top_k > 0 && (top_k as i64) < v {
        let (vals, _) = l.topk(top_k as i64, -1, true, true);
        let kth = vals.narrow(1, top_k as i64 - 1, 1);
        l = l.masked_fill(&l.lt_tensor(&kth), f64::NEG_INFINITY);
    }
    let probs = l.softmax(-1, Kind::Float);
    if top_p < 1.0 {
        let (sorted, order) = probs.sort(-1, true);
        let before = sorted.cumsum(-1, Kind::Float) - &sorted;
        let kept = sorted.masked_fill(&before.ge(top_p), 0.0);
        order
            .gather(1, &sample_rows(&kept, u).unsqueeze(1), false)
            .squeeze_dim(1)
    } else {
        sample_rows(&probs, u)
    }
}

/// The positions a decode of prompts up to `prompt` long needs (`prompt + max_new_tokens`),
/// refused when the model has fewer.
pub(crate) fn check_capacity(lm: &Gpt2Model, prompt: usize, max_new_tokens: usize) -> Result<i64> {
    let capacity = (prompt + max_new_tokens) as i64;
    if capacity > lm.config.n_positions {
        return Err(ModelError::input(
            "max_new_tokens",
            format!(
                "prompt {prompt} + {max_new_tokens} new tokens exceed n_positions {}",
                lm.config.n_positions
            ),
        ));
    }
    Ok(capacity)
}

/// Decodes from `start`; `embed` turns `(B, 1)` new token ids into `(B, 1, H)` inputs.
pub fn decode(
    lm: &Gpt2Model,
    copy: Option<&CopyHead>,
    start: &DecodeStart,
    embed: &dyn Fn(&Tensor) -> Tensor,
    eos: i64,
    opts: &DecodeOptions,
) -> Result<Decoded> {
    opts.validate()?;
    let _guard = tch::no_grad_guard();
    let (b, p, _) = start.embeds.size3().map_err(|_| {
        ModelError::input(
            "embeds",
            format!("expected (B, P, H), got {:?}", start.embeds.size()),
        )
    })?;
    let capacity = check_capacity(lm, p as usize, opts.max_new_tokens)?;
    let padded = start.mask.min().int64_value(&[]) == 0;
    let width = match opts.strategy {
        Strategy::Beam { width, .. } => width as i64,
        _ => 1,
    };
    let mut cache = KvCache::new(
        &lm.config,
        b,
        capacity,
        start.embeds.kind(),
        start.embeds.device(),
    );
    let input = Gpt2Input {
        embeds: &start.embeds,
        position_ids: &start.positions,
        attention_mask: padded.then_some(&start.mask),
    };
    let hidden = lm.forward(&input, Some(&mut cache), false)?;
    let mut head = Head::new(lm, copy, &hidden, start.objects.as_ref())?;
    let last = hidden.select(1, p - 1);
    let next_pos = start.positions.select(1, p - 1) + 1;
    let mut step_fn = |cache: &mut KvCache, ids: &Tensor, pos: &Tensor| -> Result<Tensor> {
        let x = embed(&ids.view([-1, 1]));
        let pos = pos.view([-1, 1]);
        let h = lm.forward(
            &Gpt2Input {
                embeds: &x,
                position_ids: &pos,
                attention_mask: None,
            },
            Some(cache),
            false,
        )?;
        Ok(h.select(1, 0))
    };
    match opts.strategy {
        Strategy::Beam { length_penalty, .. } => beam(
            &mut head,
            &mut cache,
            last,
            next_pos,
            &mut step_fn,
            eos,
            b,
            width,
            length_penalty,
            opts,
        ),
        _ => {
            let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
            let mut tokens = vec![Vec::new(); b as usize];
            let mut scores = vec![0.0; b as usize];
            let mut done = vec![false; b as usize];
            let mut last = last;
            let mut pos = next_pos;
            for step in 0..opts.max_new_tokens {
                let mut logits = head.scores(&last)?;
                ban(&mut logits, &tokens, opts.no_repeat_ngram);
                head.force(&mut logits);
                let u: Vec<f64> = match opts.strategy {
                    Strategy::Sample { .. } => (0..b).map(|_| rng.gen::<f64>()).collect(),
                    _ => Vec::new(),
                };
                let (idv, lpv) = choose(&logits, &opts.strategy, &u);
                head.push(&idv)?;
                for r in 0..b as usize {
                    if done[r] {
                        continue;
                    }
                    scores[r] += lpv[r];
                    if idv[r] == eos {
                        done[r] = true;
                    } else {
                        tokens[r].push(idv[r]);
                    }
                }
                if done.iter().all(|&d| d) || step + 1 == opts.max_new_tokens {
                    break;
                }
                let ids = Tensor::from_slice(&idv).to_device(start.embeds.device());
                last = step_fn(&mut cache, &ids, &pos)?;
                pos += 1;
            }
            Ok(Decoded {
                tokens,
                scores,
                nbest: Vec::new(),
            })
        }
    }
}

type StepFn<'a> = dyn FnMut(&mut KvCache, &Tensor, &Tensor) -> Result<Tensor> + 'a;

#[allow(clippy::too_many_arguments)]
fn beam(
    head: &mut Head,
    cache: &mut KvCache,
    last: Tensor,
    next_pos: Tensor,
    step_fn: &mut StepFn,
    eos: i64,
    b: i64,
    w: i64,
    length_penalty: f64,
    opts: &DecodeOptions,
) -> Result<Decoded> {
    let device = last.device();
    let expand =
        Tensor::arange(b, (Kind::Int64, device)).repeat_interleave_self_int(w, Some(0), None);
    cache.select_rows(&expand);
    head.select_rows(&expand);
    let mut last = last.index_select(0, &expand);
    let mut pos = next_pos.index_select(0, &expand);
    let (bu, wu) = (b as usize, w as usize);
    // The items still searching, in batch order: item `active[j]` owns rows `j*w..(j+1)*w`.
    // A finished item's rows leave the batch at the reordering every step does anyway, so the
    // others no longer carry them (each row's numbers do not depend on the rest of the batch).
    let mut active: Vec<usize> = (0..bu).collect();
    let mut running: Vec<Vec<i64>> = vec![Vec::new(); bu * wu];
    // Only beam 0 is live at the start, so the first step does not pick w copies of one token.
    let mut beam_scores: Vec<f64> = (0..bu * wu)
        .map(|i| if i % wu == 0 { 0.0 } else { -1e9 })
        .collect();
    let mut finished: Vec<Vec<(f64, Vec<i64>)>> = vec![Vec::new(); bu];
    let mut done = vec![false; bu];
    let norm = |score: f64, len: usize| score / (len as f64).powf(length_penalty);
    for step in 0..opts.max_new_tokens {
        let n = active.len();
        let mut logp = head.scores(&last)?.log_softmax(-1, Kind::Float);
        ban(&mut logp, &running, opts.no_repeat_ngram);
        head.force(&mut logp);
        let v = logp.size()[1];
        let total = logp
            + Tensor::from_slice(&beam_scores)
                .to_kind(Kind::Float)
                .to_device(device)
                .unsqueeze(1);
        let (vals, idx) = total.view([n as i64, w * v]).topk(2 * w, -1, true, true);
        let (vals, idx) = (to_vec_f64(&vals), to_vec_i64(&idx));
        let mut src = Vec::with_capacity(n * wu);
        let mut next_tok = Vec::with_capacity(n * wu);
        let mut next_scores = Vec::with_capacity(n * wu);
        let mut still = Vec::with_capacity(n);
        for (j, &bi) in active.iter().enumerate() {
            let first = src.len();
            let mut chosen = 0;
            for rank in 0..2 * wu {
                let (score, flat) = (vals[j * 2 * wu + rank], idx[j * 2 * wu + rank]);
                let (beam, tok) = ((flat / v) as usize, flat % v);
                let row = j * wu + beam;
                if tok == eos {
                    if rank < wu {
                        let hyp = &mut finished[bi];
                        hyp.push((norm(score, step + 1), running[row].clone()));
                        hyp.sort_by(|a, b| b.0.total_cmp(&a.0));
                        hyp.truncate(wu);
                    }
                } else {
                    src.push(row as i64);
                    next_tok.push(tok);
                    next_scores.push(score);
                    chosen += 1;
                }
                if chosen == wu {
                    break;
                }
            }
            let best_running = next_scores[first];
            if finished[bi].len() >= wu && finished[bi][wu - 1].0 >= norm(best_running, step + 1) {
                done[bi] = true;
                src.truncate(first);
                next_tok.truncate(first);
                next_scores.truncate(first);
            } else {
                still.push(bi);
            }
        }
        if still.is_empty() {
            break;
        }
        running = src
            .iter()
            .zip(&next_tok)
            .map(|(&s, &t)| {
                let mut seq = running[s as usize].clone();
                seq.push(t);
                seq
            })
            .collect();
        beam_scores = next_scores;
        active = still;
        if step + 1 == opts.max_new_tokens {
            break;
        }
        let src_t = Tensor::from_slice(&src).to_device(device);
        cache.select_rows(&src_t);
        head.select_rows(&src_t);
        head.push(&next_tok)?;
        pos = pos.index_select(0, &src_t);
        last = step_fn(
            cache,
            &Tensor::from_slice(&next_tok).to_device(device),
            &pos,
        )?;
        pos += 1;
    }
    // Items the step limit stopped: their live rows become hypotheses too.
    let mut live: Vec<Vec<(f64, Vec<i64>)>> = vec![Vec::new(); bu];
    for (j, &bi) in active.iter().enumerate() {
        if done[bi] {
            continue;
        }
        for k in 0..wu {
            let row = j * wu + k;
            if beam_scores[row] > -1e8 {
                live[bi].push((
                    norm(beam_scores[row], running[row].len().max(1)),
                    running[row].clone(),
                ));
            }
        }
    }
    let mut tokens = Vec::with_capacity(bu);
    let mut scores = Vec::with_capacity(bu);
    let mut nbest = Vec::with_capacity(bu);
    for bi in 0..bu {
        let mut hyps = std::mem::take(&mut finished[bi]);
        hyps.append(&mut live[bi]);
        hyps.sort_by(|a, b| b.0.total_cmp(&a.0));
        hyps.truncate(wu);
        if hyps.is_empty() {
            hyps.push((f64::NEG_INFINITY, Vec::new()));
        }
        tokens.push(hyps[0].1.clone());
        scores.push(hyps[0].0);
        nbest.push(hyps);
    }
    Ok(Decoded {
        tokens,
        scores,
        nbest,
    })
}

/// Decodes a plain LM from prompt ids `(B, P)` (no padding): the path `aigen bench decode` and
/// any bare GPT-2 use. `eos = None` never stops early.
pub fn decode_ids(
    lm: &Gpt2Model,
    prompt: &Tensor,
    eos: Option<i64>,
    opts: &DecodeOptions,
) -> Result<Decoded> {
    let (b, p) = prompt.size2().map_err(|_| {
        ModelError::input(
            "prompt",
            format!("expected (B, P) ids, got {:?}", prompt.size()),
        )
    })?;
    let start = {
        let _guard = tch::no_grad_guard();
        DecodeStart {
            embeds: lm.embed_ids(prompt),
            mask: prompt.ones_like(),
            positions: crate::gpt2::arange_positions(b, p, 0, prompt.device()),
            objects: None,
        }
    };
    decode(
        lm,
        None,
        &start,
        &|ids: &Tensor| lm.embed_ids(ids),
        eos.unwrap_or(-1),
        opts,
    )
}

#[cfg(test)]
mod tests {
    use super::banned_tokens;

    #[test]
    fn banned_tokens_complete_seen_ngrams() {
        // "a b c a b" with 3-grams: "a b c" seen, tail "a b" -> c banned.
        assert_eq!(banned_tokens(&[1, 2, 3, 1, 2], 3), vec![3]);
        assert_eq!(banned_tokens(&[1, 2, 3], 3), Vec::<i64>::new());
        assert_eq!(banned_tokens(&[5, 5], 2), vec![5]);
        assert!(banned_tokens(&[1, 2], 0).is_empty());
    }
}
