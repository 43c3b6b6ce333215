//! Continuous batching: a fixed number of decoding rows ("slots") over a [`SlotCache`]. When a
//! row emits EOS or reaches its limit, its slot takes the next waiting prompt, prefilled in the
//! same iteration as the other rows' decode step, so no row computes for an instruction that has
//! already ended (a static batch runs every row until its longest one ends, as HF `generate`
//! does).
//!
//! Results do not depend on the slot count, the admission order or on which rows share a
//! step, up to floating-point rounding: every operation is row-wise (a row's prompt positions
//! count from 0 whatever its padding, sampling draws from the item's own seeded stream), so an
//! item decodes to the tokens [`crate::decode::decode`] gives it in any static batch (matrix
//! products over other row counts may round differently, which can flip a near-tied token). Greedy and sampling only;
//! beam search keeps its own batches (an item's hypotheses reorder together every step), from
//! which finished items leave.

use crate::copy::CopyHead;
use crate::decode::{ban, choose, to_vec_i64, DecodeOptions, DecodeStart, Head, Strategy};
use crate::error::{ModelError, Result};
use crate::gpt2::{Gpt2Input, Gpt2Model, KvCache, SlotCache};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

/// What the decoder needs to know of one item before its prompt is built.
#[derive(Clone, Debug, PartialEq)]
pub struct Request {
    /// Prompt positions, BOS included (the unpadded length its [`DecodeStart`] row has).
    pub prompt_len: usize,
    /// Seed of the item's sampling stream (unused by greedy decoding).
    pub seed: u64,
    /// Forbid EOS before this many tokens and force it then: the output lengths of a
    /// benchmark with random weights. `None`: the model's own EOS.
    pub force_length: Option<usize>,
}

/// How rows are scheduled (never what they decode to).
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    /// Decoding rows.
    pub slots: usize,
    /// Admit waiting prompts only once this many slots are free (or nothing else is running),
    /// so prefills come in groups rather than one row at a time.
    pub admit_at: usize,
    /// Static batches instead: admit `slots` prompts only when every row has finished, and keep
    /// finished rows computing until the longest ends (HF `generate`'s schedule; benchmarks).
    pub static_batches: bool,
}

impl Schedule {
    /// Continuous batching over `slots` rows, refilling once an eighth of them are free.
    pub fn continuous(slots: usize) -> Self {
        Schedule {
            slots,
            admit_at: (slots / 8).max(1),
            static_batches: false,
        }
    }

    pub fn static_batches(slots: usize) -> Self {
        Schedule {
            slots,
            admit_at: slots,
            static_batches: true,
        }
    }
}

/// One decoded item: tokens before EOS and the sum of token log-probabilities (EOS included).
#[derive(Clone, Debug, PartialEq)]
pub struct Item {
    pub tokens: Vec<i64>,
    pub score: f64,
}

/// Where the work went, for `aigen bench generate`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stats {
    /// Decode iterations (token selections).
    pub steps: usize,
    /// Row-steps computed (rows in each selection, idle ones included).
    pub computed_row_steps: usize,
    /// Row-steps that produced an item's token (EOS included).
    pub useful_row_steps: usize,
    pub prefills: usize,
    /// Prompt positions prefilled, padding included / real.
    pub prefill_positions: usize,
    pub prefill_real_positions: usize,
}

impl Stats {
    /// Share of computed row-steps that produced nothing.
    pub fn padded_waste(&self) -> f64 {
        if self.computed_row_steps == 0 {
            0.0
        } else {
            1.0 - self.useful_row_steps as f64 / self.computed_row_steps as f64
        }
    }
}

/// A busy slot.
struct Row {
    item: usize,
    tokens: Vec<i64>,
    score: f64,
    /// Next position id.
    position: i64,
    rng: ChaCha8Rng,
}

/// Decodes `requests` (item `i` is `requests[i]`), admitting them in `order` (a permutation
/// of the items; it changes speed, never results). `prompt(items)` builds the left-padded
/// prompts of a group of items, as for [`crate::decode::decode`]; `embed` turns `(R, 1)` token
/// ids into `(R, 1, H)` inputs. `opts.seed` is not used: each request carries its own.
#[allow(clippy::too_many_arguments)]
pub fn decode_continuous(
    lm: &Gpt2Model,
    copy: Option<&CopyHead>,
    requests: &[Request],
    order: &[usize],
    prompt: &mut dyn FnMut(&[usize]) -> Result<DecodeStart>,
    embed: &dyn Fn(&Tensor) -> Tensor,
    eos: i64,
    opts: &DecodeOptions,
    schedule: &Schedule,
) -> Result<(Vec<Item>, Stats)> {
    opts.validate()?;
    if matches!(opts.strategy, Strategy::Beam { .. }) {
        return Err(ModelError::input(
            "strategy",
            "continuous batching decodes greedy or sampling; beam search uses static batches",
        ));
    }
    if schedule.slots == 0 {
        return Err(ModelError::input("slots", "must be at least 1"));
    }
    let mut seen = vec![false; requests.len()];
    for &i in order {
        if i >= requests.len() || std::mem::replace(&mut seen[i], true) {
            return Err(ModelError::input(
                "order",
                format!("not a permutation of the {} items", requests.len()),
            ));
        }
    }
    if seen.iter().any(|s| !s) {
        return Err(ModelError::input(
            "order",
            format!("not a permutation of the {} items", requests.len()),
        ));
    }
    let _guard = tch::no_grad_guard();
    let mut results: Vec<Option<Item>> = vec![None; requests.len()];
    let mut stats = Stats::default();
    let Some(max_prompt) = requests.iter().map(|r| r.prompt_len).max() else {
        return Ok((Vec::new(), stats));
    };
    let capacity = (max_prompt + opts.max_new_tokens) as i64;
    if capacity > lm.config.n_positions {
        return Err(ModelError::input(
            "max_new_tokens",
            format!(
                "prompt {max_prompt} + {} new tokens exceed n_positions {}",
                opts.max_new_tokens, lm.config.n_positions
            ),
        ));
    }
    let sampling = matches!(opts.strategy, Strategy::Sample { .. });
    let device = lm.wte.device();
    let kind = lm.wte.kind();
    let h = lm.config.n_embd;
    let mut slots = schedule.slots.min(requests.len());
    let mut cache = SlotCache::new(&lm.config, slots as i64, capacity, kind, device);
    let mut head = Head::slots(lm, copy, slots as i64, max_prompt as i64);
    let mut rows: Vec<Option<Row>> = (0..slots).map(|_| None).collect();
    // Per slot: the hidden state that predicts its next token, and that token once chosen.
    let mut last = Tensor::zeros([slots as i64, h], (kind, device));
    let mut next_ids = vec![eos; slots];
    let mut queue = order.iter().copied().peekable();
    loop {
        let busy = rows.iter().filter(|r| r.is_some()).count();
        let free = slots - busy;
        let admit = queue.peek().is_some()
            && if schedule.static_batches {
                busy == 0
            } else {
                free >= schedule.admit_at.min(slots) || busy == 0
            };
        if admit {
            let free_rows: Vec<usize> = (0..slots).filter(|&s| rows[s].is_none()).collect();
            let group: Vec<usize> = queue.by_ref().take(free_rows.len()).collect();
            let targets = &free_rows[..group.len()];
            let start = prompt(&group)?;
            let (k, p, _) = start.embeds.size3().map_err(|_| {
                ModelError::input(
                    "embeds",
                    format!("expected (k, P, H), got {:?}", start.embeds.size()),
                )
            })?;
            if k != group.len() as i64 {
                return Err(ModelError::input(
                    "embeds",
                    format!("{k} prompts built for {} items", group.len()),
                ));
            }
            let real = to_vec_i64(&start.mask.sum_dim_intlist(1, false, Kind::Int64));
            for (j, &i) in group.iter().enumerate() {
                if real[j] as usize != requests[i].prompt_len {
                    return Err(ModelError::input(
                        "prompt_len",
                        format!(
                            "item {i}: the request says {} prompt positions, its prompt has {}",
                            requests[i].prompt_len, real[j]
                        ),
                    ));
                }
            }
            let mut scratch = KvCache::new(&lm.config, k, p, kind, device);
            let padded = start.mask.min().int64_value(&[]) == 0;
            let hidden = lm.forward(
                &Gpt2Input {
                    embeds: &start.embeds,
                    position_ids: &start.positions,
                    attention_mask: padded.then_some(&start.mask),
                },
                Some(&mut scratch),
                false,
            )?;
            let target_rows: Vec<i64> = targets.iter().map(|&s| s as i64).collect();
            cache.admit(&target_rows, &scratch, &start.mask)?;
            let index = Tensor::from_slice(&target_rows).to_device(device);
            head.admit(
                &index,
                &Head::new(lm, copy, &hidden, start.objects.as_ref())?,
            )?;
            let _ = last.index_copy_(0, &index, &hidden.select(1, p - 1));
            for (j, (&i, &s)) in group.iter().zip(targets).enumerate() {
                rows[s] = Some(Row {
                    item: i,
                    tokens: Vec::new(),
                    score: 0.0,
                    position: real[j],
                    rng: ChaCha8Rng::seed_from_u64(requests[i].seed),
                });
            }
            stats.prefills += 1;
            stats.prefill_positions += (k * p) as usize;
            stats.prefill_real_positions += real.iter().sum::<i64>() as usize;
        }
        if rows.iter().all(Option::is_none) {
            break;
        }
        // Select one token per busy row (idle rows are computed and ignored).
        let mut logits = head.scores(&last)?;
        let histories: Vec<Vec<i64>> = rows
            .iter()
            .map(|r| r.as_ref().map(|r| r.tokens.clone()).unwrap_or_default())
            .collect();
        ban(&mut logits, &histories, opts.no_repeat_ngram);
        force_lengths(&mut logits, &rows, requests, eos);
        let u: Vec<f64> = if sampling {
            rows.iter_mut()
                .map(|r| r.as_mut().map_or(0.5, |r| r.rng.gen::<f64>()))
                .collect()
        } else {
            Vec::new()
        };
        let (idv, lpv) = choose(&logits, &opts.strategy, &u);
        stats.steps += 1;
        stats.computed_row_steps += slots;
        let mut advance = vec![false; slots];
        for s in 0..slots {
            let Some(row) = rows[s].as_mut() else {
                continue;
            };
            stats.useful_row_steps += 1;
            row.score += lpv[s];
            let ended = idv[s] == eos;
            if !ended {
                row.tokens.push(idv[s]);
            }
            if ended || row.tokens.len() == opts.max_new_tokens {
                let row = rows[s].take().expect("busy row");
                results[row.item] = Some(Item {
                    tokens: row.tokens,
                    score: row.score,
                });
            } else {
                next_ids[s] = idv[s];
                advance[s] = true;
            }
        }
        let busy: Vec<usize> = (0..slots).filter(|&s| rows[s].is_some()).collect();
        if busy.is_empty() && queue.peek().is_none() {
            break;
        }
        // Once nothing waits, drop idle rows when at most half are busy (amortised copies).
        if !schedule.static_batches && queue.peek().is_none() && busy.len() * 2 <= slots {
            let keep: Vec<i64> = busy.iter().map(|&s| s as i64).collect();
            cache.keep(&keep);
            let index = Tensor::from_slice(&keep).to_device(device);
            head.select_rows(&index);
            last = last.index_select(0, &index);
            rows = busy.iter().map(|&s| rows[s].take()).collect();
            next_ids = busy.iter().map(|&s| next_ids[s]).collect();
            advance = busy.iter().map(|&s| advance[s]).collect();
            slots = busy.len();
        }
        if busy.is_empty() {
            continue;
        }
        let positions: Vec<i64> = rows
            .iter()
            .map(|r| r.as_ref().map_or(0, |r| r.position))
            .collect();
        let x = embed(
            &Tensor::from_slice(&next_ids)
                .to_device(device)
                .view([-1, 1]),
        );
        let pos = Tensor::from_slice(&positions)
            .to_device(device)
            .view([-1, 1]);
        let hidden = lm.forward_slots(
            &Gpt2Input {
                embeds: &x,
                position_ids: &pos,
                attention_mask: None,
            },
            &mut cache,
            &advance,
        )?;
        last = hidden.select(1, 0);
        for row in rows.iter_mut().flatten() {
            row.position += 1;
        }
    }
    let items = results
        .into_iter()
        .enumerate()
        .map(|(i, r)| {
            r.ok_or_else(|| ModelError::input("order", format!("item {i} was never decoded")))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((items, stats))
}

/// Applies each busy row's forced length: EOS banned before it, the only choice at it.
fn force_lengths(logits: &mut Tensor, rows: &[Option<Row>], requests: &[Request], eos: i64) {
    let (mut ban_rows, mut force_rows) = (Vec::new(), Vec::new());
    for (s, row) in rows.iter().enumerate() {
        let Some(row) = row else { continue };
        match requests[row.item].force_length {
            Some(n) if row.tokens.len() < n => ban_rows.push(s as i64),
            Some(_) => force_rows.push(s as i64),
            None => {}
        }
    }
    let device = logits.device();
    if !ban_rows.is_empty() {
        let r = Tensor::from_slice(&ban_rows).to_device(device);
        let e = Tensor::full([ban_rows.len() as i64], eos, (Kind::Int64, device));
        let _ = logits.index_put_(
            &[Some(r), Some(e)],
            &Tensor::from(f32::NEG_INFINITY).to_device(device),
            false,
        );
    }
    if !force_rows.is_empty() {
        let r = Tensor::from_slice(&force_rows).to_device(device);
        let v = logits.size()[1];
        let forced = Tensor::full(
            [force_rows.len() as i64, v],
            f64::NEG_INFINITY,
            (Kind::Float, device),
        );
        let _ = forced.narrow(1, eos, 1).fill_(0.0);
        let _ = logits.index_copy_(0, &r, &forced);
    }
}
