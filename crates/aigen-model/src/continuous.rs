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
use crate::decode::{
    ban, check_capacity, choose, to_vec_i64, DecodeOptions, DecodeStart, Head, Strategy,
};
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
    check_inputs(requests, order, opts, schedule)?;
    let _guard = tch::no_grad_guard();
    let Some(max_prompt) = requests.iter().map(|r| r.prompt_len).max() else {
        return Ok((Vec::new(), Stats::default()));
    };
    let mut d = Slots::new(lm, copy, requests, eos, opts, schedule, max_prompt)?;
    let mut queue = order.iter().copied().peekable();
    loop {
        let busy = d.busy();
        let admit = queue.peek().is_some()
            && if schedule.static_batches {
                busy == 0
            } else {
                d.slots - busy >= schedule.admit_at.min(d.slots) || busy == 0
            };
        if admit {
            let free_rows: Vec<usize> = (0..d.slots).filter(|&s| d.rows[s].is_none()).collect();
            let group: Vec<usize> = queue.by_ref().take(free_rows.len()).collect();
            d.admit(&group, &free_rows[..group.len()], prompt(&group)?)?;
        }
        if d.busy() == 0 {
            break;
        }
        let mut advance = d.select()?;
        let busy: Vec<usize> = (0..d.slots).filter(|&s| d.rows[s].is_some()).collect();
        if busy.is_empty() && queue.peek().is_none() {
            break;
        }
        // Once nothing waits, drop idle rows when at most half are busy (amortised copies).
        if !schedule.static_batches && queue.peek().is_none() && busy.len() * 2 <= d.slots {
            advance = d.compact(&busy, &advance);
        }
        if !busy.is_empty() {
            d.step(embed, &advance)?;
        }
    }
    let items = d
        .results
        .into_iter()
        .enumerate()
        .map(|(i, r)| {
            r.ok_or_else(|| ModelError::input("order", format!("item {i} was never decoded")))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((items, d.stats))
}

/// The options and the admission order, checked before any work.
fn check_inputs(
    requests: &[Request],
    order: &[usize],
    opts: &DecodeOptions,
    schedule: &Schedule,
) -> Result<()> {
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
    Ok(())
}

/// The decoding rows and what they share: the slot KV cache, the output head, the hidden
/// state that predicts each row's next token and that token once chosen.
struct Slots<'a> {
    lm: &'a Gpt2Model,
    copy: Option<&'a CopyHead>,
    requests: &'a [Request],
    opts: &'a DecodeOptions,
    eos: i64,
    sampling: bool,
    device: tch::Device,
    slots: usize,
    cache: SlotCache,
    head: Head<'a>,
    rows: Vec<Option<Row>>,
    last: Tensor,
    next_ids: Vec<i64>,
    results: Vec<Option<Item>>,
    stats: Stats,
}

impl<'a> Slots<'a> {
    fn new(
        lm: &'a Gpt2Model,
        copy: Option<&'a CopyHead>,
        requests: &'a [Request],
        eos: i64,
        opts: &'a DecodeOptions,
        schedule: &Schedule,
        max_prompt: usize,
    ) -> Result<Self> {
        let capacity = check_capacity(lm, max_prompt, opts.max_new_tokens)?;
        let device = lm.wte.device();
        let kind = lm.wte.kind();
        let slots = schedule.slots.min(requests.len());
        Ok(Slots {
            lm,
            copy,
            requests,
            opts,
            eos,
            sampling: matches!(opts.strategy, Strategy::Sample { .. }),
            device,
            slots,
            cache: SlotCache::new(&lm.config, slots as i64, capacity, kind, device),
            head: Head::slots(lm, copy, slots as i64, max_prompt as i64),
            rows: (0..slots).map(|_| None).collect(),
            last: Tensor::zeros([slots as i64, lm.config.n_embd], (kind, device)),
            next_ids: vec![eos; slots],
            results: vec![None; requests.len()],
            stats: Stats::default(),
        })
    }

    fn busy(&self) -> usize {
        self.rows.iter().filter(|r| r.is_some()).count()
    }

    /// Prefills the prompts of `group` into the free rows `targets`.
    fn admit(&mut self, group: &[usize], targets: &[usize], start: DecodeStart) -> Result<()> {
        let (lm, requests) = (self.lm, self.requests);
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
        let mut scratch = KvCache::new(&lm.config, k, p, lm.wte.kind(), self.device);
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
        self.cache.admit(&target_rows, &scratch, &start.mask)?;
        let index = Tensor::from_slice(&target_rows).to_device(self.device);
        self.head.admit(
            &index,
            &Head::new(lm, self.copy, &hidden, start.objects.as_ref())?,
        )?;
        let _ = self.last.index_copy_(0, &index, &hidden.select(1, p - 1));
        for (j, (&i, &s)) in group.iter().zip(targets).enumerate() {
            self.rows[s] = Some(Row {
                item: i,
                tokens: Vec::new(),
                score: 0.0,
                position: real[j],
                rng: ChaCha8Rng::seed_from_u64(requests[i].seed),
            });
        }
        self.stats.prefills += 1;
        self.stats.prefill_positions += (k * p) as usize;
        self.stats.prefill_real_positions += real.iter().sum::<i64>() as usize;
        Ok(())
    }

    /// Selects one token per busy row (idle rows are computed and ignored), finishes the rows
    /// that ended, and says which rows go on.
    fn select(&mut self) -> Result<Vec<bool>> {
        let mut logits = self.head.scores(&self.last)?;
        let histories: Vec<Vec<i64>> = self
            .rows
            .iter()
            .map(|r| r.as_ref().map(|r| r.tokens.clone()).unwrap_or_default())
            .collect();
        ban(&mut logits, &histories, self.opts.no_repeat_ngram);
        self.head.force(&mut logits);
        force_lengths(&mut logits, &self.rows, self.requests, self.eos);
        let u: Vec<f64> = if self.sampling {
            self.rows
                .iter_mut()
                .map(|r| r.as_mut().map_or(0.5, |r| r.rng.gen::<f64>()))
                .collect()
        } else {
            Vec::new()
        };
        let (idv, lpv) = choose(&logits, &self.opts.strategy, &u);
        self.head.push(&idv)?;
        self.stats.steps += 1;
        self.stats.computed_row_steps += self.slots;
        let mut advance = vec![false; self.slots];
        for s in 0..self.slots {
            let Some(row) = self.rows[s].as_mut() else {
                continue;
            };
            self.stats.useful_row_steps += 1;
            row.score += lpv[s];
            let ended = idv[s] == self.eos;
            if !ended {
                row.tokens.push(idv[s]);
            }
            if ended || row.tokens.len() == self.opts.max_new_tokens {
                let row = self.rows[s].take().expect("busy row");
                self.results[row.item] = Some(Item {
                    tokens: row.tokens,
                    score: row.score,
                });
            } else {
                self.next_ids[s] = idv[s];
                advance[s] = true;
            }
        }
        Ok(advance)
    }

    /// Keeps only the `busy` rows (in order); returns their `advance` flags.
    fn compact(&mut self, busy: &[usize], advance: &[bool]) -> Vec<bool> {
        let keep: Vec<i64> = busy.iter().map(|&s| s as i64).collect();
        self.cache.keep(&keep);
        let index = Tensor::from_slice(&keep).to_device(self.device);
        self.head.select_rows(&index);
        self.last = self.last.index_select(0, &index);
        self.rows = busy.iter().map(|&s| self.rows[s].take()).collect();
        self.next_ids = busy.iter().map(|&s| self.next_ids[s]).collect();
        self.slots = busy.len();
        busy.iter().map(|&s| advance[s]).collect()
    }

    /// Feeds each row's chosen token: one decode step over the slot cache.
    fn step(&mut self, embed: &dyn Fn(&Tensor) -> Tensor, advance: &[bool]) -> Result<()> {
        let positions: Vec<i64> = self
            .rows
            .iter()
            .map(|r| r.as_ref().map_or(0, |r| r.position))
            .collect();
        let x = embed(
            &Tensor::from_slice(&self.next_ids)
                .to_device(self.device)
                .view([-1, 1]),
        );
        let pos = Tensor::from_slice(&positions)
            .to_device(self.device)
            .view([-1, 1]);
        let hidden = self.lm.forward_slots(
            &Gpt2Input {
                embeds: &x,
                position_ids: &pos,
                attention_mask: None,
            },
            &mut self.cache,
            advance,
        )?;
        self.last = hidden.select(1, 0);
        for row in self.rows.iter_mut().flatten() {
            row.position += 1;
        }
        Ok(())
    }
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
