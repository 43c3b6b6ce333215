//! METEOR 1.5's aligner and scorer (`edu.cmu.meteor.aligner.Aligner`, `MeteorScorer`), with the
//! jar's exact behaviour, quirks included, because each changes scores:
//! - words are compared by Java `String.hashCode` (a collision is an "exact" match);
//! - the beam search (40 paths) ranks partial alignments by `int` match totals that are updated
//!   as `(int)(total + length * weight)` with the search weights 1, 0.5, 0.5, 0.5, so a one-word
//!   non-exact match adds nothing to the ranking;
//! - when a path branches, the distance of each chosen match is added to the *parent* path
//!   (so to every later sibling and to the skip path), not to the child;
//! - one-to-one matches whose words no other match touches are fixed before the search.

use std::cmp::Ordering;

/// Per-word facts the matchers need, computed once per distinct word.
#[derive(Clone, Debug)]
pub struct Word {
    pub hash: i32,
    pub stem_hash: i32,
    /// Sorted synset ids of the word and of its base forms.
    pub synsets: Vec<u32>,
    /// Paraphrase-table id, or [`NO_PARAPHRASE`].
    pub para_id: u32,
    pub function: bool,
}

/// [`Word::para_id`] of a word the paraphrase table does not contain.
pub const NO_PARAPHRASE: u32 = u32::MAX;

/// Java's `String.hashCode`.
pub fn java_hash(s: &str) -> i32 {
    s.encode_utf16()
        .fold(0i32, |h, u| h.wrapping_mul(31).wrapping_add(u as i32))
}

#[derive(Clone, Copy, Debug)]
struct Match {
    /// Position and length in the reference (line 2).
    start: usize,
    length: usize,
    /// Position and length in the hypothesis (line 1).
    match_start: usize,
    match_length: usize,
    module: usize,
}

pub const MODULES: usize = 4;
const SEARCH_WEIGHTS: [f64; MODULES] = [1.0, 0.5, 0.5, 0.5];
const BEAM: usize = 40;

/// The words being scored and, when small enough, their synonym relation as a bit matrix.
pub struct Lexicon {
    pub words: Vec<Word>,
    /// Row `b`, bit `a`: words `a` and `b` share a synset (`words.len()` bits per row).
    synonyms: Option<(Vec<u64>, usize)>,
}

/// Above this many distinct words the synonym matrix (`n^2 / 8` bytes) is not built and pairs
/// are intersected one by one instead.
const MATRIX_MAX_WORDS: usize = 24_000;

impl Lexicon {
    /// Builds the synonym matrix from an inverted index (synset -> words), so a word pair is
    /// one bit test in the aligner's `n1 * n2` loop instead of a sorted-list intersection.
    pub fn new(words: Vec<Word>) -> Lexicon {
        let n = words.len();
        if n > MATRIX_MAX_WORDS {
            return Lexicon {
                words,
                synonyms: None,
            };
        }
        let mut by_synset: crate::fxhash::FxHashMap<u32, Vec<u32>> = Default::default();
        for (i, w) in words.iter().enumerate() {
            for &s in &w.synsets {
                by_synset.entry(s).or_default().push(i as u32);
            }
        }
        let row = n.div_ceil(64);
        let mut bits = vec![0u64; row * n];
        for list in by_synset.values() {
            for &b in list {
                for &a in list {
                    bits[b as usize * row + a as usize / 64] |= 1 << (a % 64);
                }
            }
        }
        Lexicon {
            words,
            synonyms: Some((bits, row)),
        }
    }

    fn synonyms(&self, a: u32, b: u32) -> bool {
        match &self.synonyms {
            Some((bits, row)) => bits[b as usize * row + a as usize / 64] >> (a % 64) & 1 != 0,
            None => intersects(
                &self.words[a as usize].synsets,
                &self.words[b as usize].synsets,
            ),
        }
    }
}

/// Paraphrase lookup over word ids: phrase -> paraphrases in table order.
pub trait ParaphraseLookup: Sync {
    /// The paraphrases of `phrase` in table order, flattened as `[len, ids.., len, ids..]`.
    fn paraphrases(&self, phrase: &[u32]) -> Option<&[u32]>;
    /// The longest phrase starting with word `first` (0 if none): longer spans cannot match.
    fn max_len_from(&self, first: u32) -> usize;
}

/// A sentence's word positions sorted by word id (`words[k]` is the word at `positions[k]`),
/// so a paraphrase is only tried where its first word occurs.
struct Positions {
    words: Vec<u32>,
    positions: Vec<usize>,
    every: Vec<usize>,
}

/// Sufficient statistics of one hypothesis-reference pair (or of a corpus, summed).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stats {
    pub test_length: f64,
    pub reference_length: f64,
    pub test_function_words: f64,
    pub reference_function_words: f64,
    pub test_total_matches: f64,
    pub reference_total_matches: f64,
    pub test_content: [f64; MODULES],
    pub reference_content: [f64; MODULES],
    pub test_function: [f64; MODULES],
    pub reference_function: [f64; MODULES],
    pub chunks: f64,
    pub test_word_matches: f64,
    pub reference_word_matches: f64,
}

/// METEOR's parameters (`-l en`, task default: alpha, beta, gamma, delta; module weights).
#[derive(Clone, Copy, Debug)]
pub struct Params {
    pub alpha: f64,
    pub beta: f64,
    pub gamma: f64,
    pub delta: f64,
    pub weights: [f64; MODULES],
}

pub const EN: Params = Params {
    alpha: 0.85,
    beta: 0.2,
    gamma: 0.6,
    delta: 0.75,
    weights: [1.0, 0.6, 0.8, 0.6],
};

impl Stats {
    fn perfect(&self) -> bool {
        self.test_total_matches == self.test_length
            && self.reference_total_matches == self.reference_length
            && self.chunks == 1.0
    }

    /// The jar's `addStats`: a perfect pair adds no chunk.
    pub fn add(&mut self, o: &Stats) {
        self.test_length += o.test_length;
        self.reference_length += o.reference_length;
        self.test_function_words += o.test_function_words;
        self.reference_function_words += o.reference_function_words;
        self.test_total_matches += o.test_total_matches;
        self.reference_total_matches += o.reference_total_matches;
        for i in 0..MODULES {
            self.test_content[i] += o.test_content[i];
            self.reference_content[i] += o.reference_content[i];
            self.test_function[i] += o.test_function[i];
            self.reference_function[i] += o.reference_function[i];
        }
        if !o.perfect() {
            self.chunks += o.chunks;
        }
        self.test_word_matches += o.test_word_matches;
        self.reference_word_matches += o.reference_word_matches;
    }

    /// The jar's `computeMetrics`, operation for operation (so the last bits agree).
    pub fn score(&self, p: &Params) -> f64 {
        let d = p.delta;
        let test_wlen = d * (self.test_length - self.test_function_words)
            + (1.0 - d) * self.test_function_words;
        let ref_wlen = d * (self.reference_length - self.reference_function_words)
            + (1.0 - d) * self.reference_function_words;
        let mut test_w = 0.0;
        let mut ref_w = 0.0;
        for i in 0..MODULES {
            test_w += self.test_content[i] * p.weights[i] * d;
        }
        for i in 0..MODULES {
            ref_w += self.reference_content[i] * p.weights[i] * d;
        }
        for i in 0..MODULES {
            test_w += self.test_function[i] * p.weights[i] * (1.0 - d);
        }
        for i in 0..MODULES {
            ref_w += self.reference_function[i] * p.weights[i] * (1.0 - d);
        }
        let precision = test_w / test_wlen;
        let recall = ref_w / ref_wlen;
        let fmean = 1.0 / (((1.0 - p.alpha) / precision) + (p.alpha / recall));
        let frag = if self.perfect() {
            0.0
        } else {
            self.chunks / ((self.test_word_matches + self.reference_word_matches) / 2.0)
        };
        let penalty = p.gamma * frag.powf(p.beta);
        let score = fmean * (1.0 - penalty);
        if score.is_nan() {
            0.0
        } else {
            score.max(0.0)
        }
    }
}

/// A partial alignment in the beam. Paths are cloned at every branch, so they hold no heap
/// data: the matches chosen by the search form a linked list in [`Arena::nodes`] (a child only
/// appends), and the used-word bitsets live in a slot of [`Arena::bits`] recycled on drop.
/// Fixed one-to-one matches are shared by every path and read from [`Arena::fixed`].
#[derive(Clone, Copy)]
struct Path {
    matches1: i32,
    matches2: i32,
    chunks: i32,
    idx: usize,
    last_match_end: i64,
    distance: i32,
    /// Last match chosen by the search (index into `Arena::nodes`), or `NONE`.
    chain: u32,
    /// Bitset slot: `used2` (reference) words first, then `used1` (hypothesis). For a
    /// pending child this is its parent's slot, borrowed until [`Beam::materialize`].
    slot: u32,
    /// A child not yet given bits of its own: the match that extends its parent, else `None`.
    pending: Option<Match>,
}

const NONE: u32 = u32::MAX;

struct Arena {
    fixed: Vec<Option<Match>>,
    nodes: Vec<(Match, u32)>,
    bits: Vec<u64>,
    free: Vec<u32>,
    /// `u64`s per slot for the reference bits (the hypothesis bits follow).
    w2: usize,
    /// `u64`s per slot (at least 1, so slots stay distinct for empty sentences).
    slot_words: usize,
}

impl Arena {
    fn slot(&self, slot: u32) -> std::ops::Range<usize> {
        let at = slot as usize * self.slot_words;
        at..at + self.slot_words
    }

    fn new_slot(&mut self) -> u32 {
        if let Some(s) = self.free.pop() {
            return s;
        }
        let s = (self.bits.len() / self.slot_words) as u32;
        self.bits.resize(self.bits.len() + self.slot_words, 0);
        s
    }

    fn copy_slot(&mut self, from: u32) -> u32 {
        let to = self.new_slot();
        let src = self.slot(from);
        let dst = self.slot(to).start;
        self.bits.copy_within(src, dst);
        to
    }

    fn any(&self, base: usize, from: usize, len: usize) -> bool {
        (from..from + len).any(|i| self.bits[base + i / 64] >> (i % 64) & 1 != 0)
    }

    fn set(&mut self, base: usize, from: usize, len: usize) {
        for i in from..from + len {
            self.bits[base + i / 64] |= 1 << (i % 64);
        }
    }

    fn used2(&self, p: &Path, i: usize) -> bool {
        self.any(self.slot(p.slot).start, i, 1)
    }

    fn is_used(&self, p: &Path, m: &Match) -> bool {
        let base = self.slot(p.slot).start;
        self.any(base, m.start, m.length) || self.any(base + self.w2, m.match_start, m.match_length)
    }

    fn set_used(&mut self, slot: u32, m: &Match) {
        let base = self.slot(slot).start;
        self.set(base, m.start, m.length);
        self.set(base + self.w2, m.match_start, m.match_length);
    }
}

impl Path {
    /// Counts `m` into the search totals (Java's implicit `(int)` narrowing included).
    fn count(&mut self, m: &Match) {
        let w = SEARCH_WEIGHTS[m.module];
        self.matches1 = (self.matches1 as f64 + m.match_length as f64 * w) as i32;
        self.matches2 = (self.matches2 as f64 + m.length as f64 * w) as i32;
        if self.last_match_end != -1 && m.match_start as i64 != self.last_match_end {
            self.chunks += 1;
        }
        self.idx = m.start + m.length;
        self.last_match_end = (m.match_start + m.match_length) as i64;
    }
}

/// Most candidate matches (word pairs and paraphrase spans) one hypothesis-reference pair may
/// have. The matches are stored and the search visits each once per beam path, so memory and
/// time are linear in this count; it is quadratic in the sentence lengths only when both
/// sentences repeat the same words (a 1 MB looping candidate against a normal reference has
/// about 0.3 million). At the cap a pair takes about 340 MB and 4 s (2-core AMD EPYC).
pub const MAX_MATCHES: usize = 1 << 23;

/// A pair whose candidate matches exceed [`MAX_MATCHES`] (the count when the cap was passed).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TooManyMatches(pub usize);

/// Aligns hypothesis `h` with reference `r` (words as indices into `lex`) and returns the pair's
/// statistics.
pub fn align(
    h: &[u32],
    r: &[u32],
    lexicon: &Lexicon,
    para: &dyn ParaphraseLookup,
) -> Result<Stats, TooManyMatches> {
    align_capped(h, r, lexicon, para, MAX_MATCHES)
}

fn align_capped(
    h: &[u32],
    r: &[u32],
    lexicon: &Lexicon,
    para: &dyn ParaphraseLookup,
    cap: usize,
) -> Result<Stats, TooManyMatches> {
    let lex = &lexicon.words[..];
    let (n1, n2) = (h.len(), r.len());
    // Every candidate match, in the jar's insertion order; bucketed by reference start below.
    let mut found: Vec<Match> = Vec::new();
    let add = |m: Match, found: &mut Vec<Match>| found.push(m);
    // Checked once per outer step, so the count passes the cap by at most one sentence.
    let check = |found: &Vec<Match>| match found.len() > cap {
        true => Err(TooManyMatches(found.len())),
        false => Ok(()),
    };
    let one = |j: usize, i: usize, module: usize| Match {
        start: j,
        length: 1,
        match_start: i,
        match_length: 1,
        module,
    };
    let identical = n1 == n2
        && h.iter()
            .zip(r)
            .all(|(&a, &b)| lex[a as usize].hash == lex[b as usize].hash);
    for j in 0..n2 {
        for i in 0..n1 {
            if lex[h[i] as usize].hash == lex[r[j] as usize].hash {
                add(one(j, i, 0), &mut found);
            }
        }
        check(&found)?;
    }
    if !identical {
        for j in 0..n2 {
            let b = &lex[r[j] as usize];
            for i in 0..n1 {
                let a = &lex[h[i] as usize];
                if a.stem_hash == b.stem_hash && a.hash != b.hash {
                    add(one(j, i, 1), &mut found);
                }
            }
            check(&found)?;
        }
        for j in 0..n2 {
            let b = &lex[r[j] as usize];
            for i in 0..n1 {
                let a = &lex[h[i] as usize];
                if a.hash != b.hash && lexicon.synonyms(h[i], r[j]) {
                    add(one(j, i, 2), &mut found);
                }
            }
            check(&found)?;
        }
        let t1: Vec<u32> = h.iter().map(|&w| lex[w as usize].para_id).collect();
        let t2: Vec<u32> = r.iter().map(|&w| lex[w as usize].para_id).collect();
        // Reference phrases paraphrased into the hypothesis, then the other way round.
        let positions = |t: &[u32]| {
            let mut v: Vec<(u32, usize)> = t.iter().enumerate().map(|(o, &w)| (w, o)).collect();
            v.sort_unstable();
            Positions {
                words: v.iter().map(|&(w, _)| w).collect(),
                positions: v.iter().map(|&(_, o)| o).collect(),
                every: (0..t.len()).collect(),
            }
        };
        let (p1, p2) = (positions(&t1), positions(&t2));
        for (from, to, to_pos, forward) in [(&t2, &t1, &p1, true), (&t1, &t2, &p2, false)] {
            for s in 0..from.len() {
                check(&found)?;
                if from[s] == NO_PARAPHRASE {
                    continue;
                }
                for len in 1..=para.max_len_from(from[s]).min(from.len() - s) {
                    let phrase = &from[s..s + len];
                    if phrase.contains(&NO_PARAPHRASE) {
                        break;
                    }
                    let Some(list) = para.paraphrases(phrase) else {
                        continue;
                    };
                    let mut at = 0;
                    while at < list.len() {
                        let n = list[at] as usize;
                        let p = &list[at + 1..at + 1 + n];
                        at += 1 + n;
                        // The positions where `p` can start, ascending (every position for an
                        // empty paraphrase, which matches everywhere, as in the jar).
                        let starts = match p.first() {
                            None => &to_pos.every[..],
                            Some(&w) => {
                                let lo = to_pos.words.partition_point(|&x| x < w);
                                let hi = lo + to_pos.words[lo..].partition_point(|&x| x == w);
                                &to_pos.positions[lo..hi]
                            }
                        };
                        for &o in starts {
                            if o + p.len() <= to.len()
                                && to[o..o + p.len()].iter().zip(p).all(|(&a, &b)| a == b)
                            {
                                let m = if forward {
                                    Match {
                                        start: s,
                                        length: len,
                                        match_start: o,
                                        match_length: p.len(),
                                        module: 3,
                                    }
                                } else {
                                    Match {
                                        start: o,
                                        length: p.len(),
                                        match_start: s,
                                        match_length: len,
                                        module: 3,
                                    }
                                };
                                add(m, &mut found);
                            }
                        }
                    }
                }
            }
        }
    }
    check(&found)?;

    let mut cov1 = vec![0u32; n1];
    let mut cov2 = vec![0u32; n2];
    for m in &found {
        cov1[m.match_start..m.match_start + m.match_length]
            .iter_mut()
            .for_each(|c| *c += 1);
        cov2[m.start..m.start + m.length]
            .iter_mut()
            .for_each(|c| *c += 1);
    }
    // Stable: each start keeps its matches in insertion order.
    found.sort_by_key(|m| m.start);
    let mut bounds = vec![0usize; n2 + 1];
    for m in &found {
        bounds[m.start + 1] += 1;
    }
    for j in 0..n2 {
        bounds[j + 1] += bounds[j];
    }
    let stage: Vec<&[Match]> = (0..n2).map(|j| &found[bounds[j]..bounds[j + 1]]).collect();

    let (w1, w2) = (n1.div_ceil(64), n2.div_ceil(64));
    let mut arena = Arena {
        fixed: vec![None; n2],
        nodes: Vec::new(),
        bits: Vec::new(),
        free: Vec::new(),
        w2,
        slot_words: (w1 + w2).max(1),
    };
    let start = Path {
        matches1: 0,
        matches2: 0,
        chunks: 0,
        idx: 0,
        last_match_end: -1,
        distance: 0,
        chain: NONE,
        slot: arena.new_slot(),
        pending: None,
    };
    for (i, ms) in stage.iter().enumerate() {
        if let [m] = ms {
            let overlap = cov2[i..i + m.length].iter().any(|&c| c != 1)
                || cov1[m.match_start..m.match_start + m.match_length]
                    .iter()
                    .any(|&c| c != 1);
            if !overlap {
                arena.fixed[i] = Some(*m);
                arena.set_used(start.slot, m);
            }
        }
    }
    let best = resolve(&stage, start, &mut arena);
    let mut best_matches = std::mem::take(&mut arena.fixed);
    let mut node = best.chain;
    while node != NONE {
        let (m, prev) = arena.nodes[node as usize];
        best_matches[m.start] = Some(m);
        node = prev;
    }

    let mut s = Stats {
        test_length: n1 as f64,
        reference_length: n2 as f64,
        test_function_words: h.iter().filter(|&&w| lex[w as usize].function).count() as f64,
        reference_function_words: r.iter().filter(|&&w| lex[w as usize].function).count() as f64,
        ..Stats::default()
    };
    let mut chunks = 0;
    let mut last_end: i64 = -1;
    let mut idx = 0;
    while idx < n2 {
        match best_matches[idx] {
            None => {
                if last_end != -1 {
                    chunks += 1;
                    last_end = -1;
                }
                idx += 1;
            }
            Some(m) => {
                for k in 0..m.match_length {
                    if lex[h[m.match_start + k] as usize].function {
                        s.test_function[m.module] += 1.0;
                    } else {
                        s.test_content[m.module] += 1.0;
                    }
                }
                for k in 0..m.length {
                    if lex[r[m.start + k] as usize].function {
                        s.reference_function[m.module] += 1.0;
                    } else {
                        s.reference_content[m.module] += 1.0;
                    }
                }
                if last_end != -1 && m.match_start as i64 != last_end {
                    chunks += 1;
                }
                idx = m.start + m.length;
                last_end = (m.match_start + m.match_length) as i64;
            }
        }
    }
    if last_end != -1 {
        chunks += 1;
    }
    s.chunks = chunks as f64;
    for i in 0..MODULES {
        s.test_total_matches += s.test_content[i] + s.test_function[i];
        s.reference_total_matches += s.reference_content[i] + s.reference_function[i];
    }
    s.test_word_matches = s.test_total_matches;
    s.reference_word_matches = s.reference_total_matches;
    Ok(s)
}

fn intersects(a: &[u32], b: &[u32]) -> bool {
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            Ordering::Less => i += 1,
            Ordering::Greater => j += 1,
            Ordering::Equal => return true,
        }
    }
    false
}

/// The paths of one search step, of which only the first [`BEAM`] in the jar's order (a stable
/// sort: more matches first, then fewer chunks, then less distance, then earlier) are ever
/// used. The jar keeps every path of a step, and a child copies its parent's used-word arrays,
/// so its memory grows with matches per step times sentence length (quadratic on looping
/// text). Here a child borrows its parent's bits until it is
/// known to be in the beam, and the step keeps at most `4 * BEAM` paths, trimming to the best
/// `BEAM` when full (and then refusing any path ranked below the `BEAM`-th): memory is bounded
/// by the beam, whatever the number of matches, and the chosen paths and their order are
/// those of the full sort.
struct Beam {
    /// Sort keys: the comparator's fields, then the insertion position, which makes the key a
    /// total order, so any sort by it is the stable sort. Packed in a `u128`, sorted with
    /// the path's index in `paths` in the low bits.
    keys: Vec<u128>,
    paths: Vec<Path>,
    /// Insertion count of this step (the stable sort's tie-break).
    seq: u64,
    /// Slots of paths trimmed from the beam: freed only once the survivors that borrow them
    /// have their own bits.
    trimmed: Vec<u32>,
    /// After a trim, the key of the `BEAM`-th best path: a path with a larger key can never
    /// be among the best `BEAM` (keys are unique), so it is dropped at once.
    worst_kept: Option<u128>,
}

impl Beam {
    fn new() -> Beam {
        Beam {
            keys: Vec::new(),
            paths: Vec::new(),
            seq: 0,
            trimmed: Vec::new(),
            worst_kept: None,
        }
    }

    fn is_empty(&self) -> bool {
        self.paths.is_empty()
    }

    fn key(p: &Path, seq: u64) -> u128 {
        let ordered = |x: i32| u128::from((x as u32) ^ 0x8000_0000);
        ordered(-(p.matches1 + p.matches2)) << 96
            | ordered(p.chunks) << 64
            | ordered(p.distance) << 32
            | u128::from(seq)
    }

    fn push(&mut self, p: Path) {
        // Ties beyond 2^32 insertions per step cannot be told apart; the match cap keeps a
        // step far below that (at most BEAM children per match).
        let key = Self::key(&p, self.seq & 0xffff_ffff);
        self.seq += 1;
        if self.worst_kept.is_some_and(|worst| key > worst) {
            if p.pending.is_none() {
                self.trimmed.push(p.slot);
            }
            return;
        }
        self.keys.push(key);
        self.paths.push(p);
        if self.paths.len() >= 4 * BEAM {
            self.trim();
        }
    }

    /// Keeps the best `BEAM` paths, in order.
    fn trim(&mut self) {
        let mut order: Vec<(u128, usize)> =
            self.keys.iter().copied().zip(0..self.paths.len()).collect();
        if order.len() > BEAM {
            order.select_nth_unstable(BEAM - 1);
        }
        let keep = order.len().min(BEAM);
        order[..keep].sort_unstable();
        for &(_, i) in &order[keep..] {
            let p = &self.paths[i];
            if p.pending.is_none() {
                self.trimmed.push(p.slot);
            }
        }
        let paths: Vec<Path> = order[..keep].iter().map(|&(_, i)| self.paths[i]).collect();
        self.keys = order[..keep].iter().map(|&(k, _)| k).collect();
        self.paths = paths;
        if keep == BEAM {
            self.worst_kept = self.keys.last().copied();
        }
    }

    /// The best `BEAM` paths in order, each with bits of its own (the slots of the others go
    /// back to the arena); the beam is left empty for the next step.
    fn take(&mut self, arena: &mut Arena) -> Vec<Path> {
        self.trim();
        let mut paths = std::mem::take(&mut self.paths);
        for p in &mut paths {
            if let Some(m) = p.pending.take() {
                p.slot = arena.copy_slot(p.slot);
                arena.set_used(p.slot, &m);
                arena.nodes.push((m, p.chain));
                p.chain = (arena.nodes.len() - 1) as u32;
            }
        }
        arena.free.append(&mut self.trimmed);
        self.keys.clear();
        self.seq = 0;
        self.worst_kept = None;
        paths
    }
}

#[allow(clippy::needless_range_loop)] // `current` runs one past the end, as in the jar
fn resolve(stage: &[&[Match]], start: Path, arena: &mut Arena) -> Path {
    let n2 = stage.len();
    let mut next = Beam::new();
    next.push(start);
    let mut dropped: Vec<u32> = Vec::new();
    for current in 0..=n2 {
        let paths = next.take(arena);
        // The fallback's bits are never written during a step (only children's are), so a
        // copy of the head is enough; its slot is released only if the fallback is not used.
        let fallback = paths[0];
        for &path in &paths {
            let mut path = path;
            if current == n2 {
                if path.last_match_end != -1 {
                    path.chunks += 1;
                }
                next.push(path);
                continue;
            }
            if arena.used2(&path, current) {
                if current < path.idx {
                    next.push(path);
                } else if let Some(m) = arena.fixed[path.idx] {
                    // Matches the search chose all end before `idx`, so the match at `idx`
                    // is a fixed one.
                    path.count(&m);
                    // Java `int` arithmetic: a long looping sentence wraps the sum, and so must we.
                    path.distance = path
                        .distance
                        .wrapping_add((m.start as i32 - m.match_start as i32).abs());
                    next.push(path);
                } else {
                    dropped.push(path.slot);
                }
                continue;
            }
            for m in stage[current] {
                if arena.is_used(&path, m) {
                    continue;
                }
                let mut child = path;
                child.pending = Some(*m);
                child.count(m);
                // Java `int` arithmetic: a long looping sentence wraps the sum, and so must we.
                path.distance = path
                    .distance
                    .wrapping_add((m.start as i32 - m.match_start as i32).abs());
                next.push(child);
            }
            if path.last_match_end != -1 {
                path.chunks += 1;
                path.last_match_end = -1;
            }
            path.idx += 1;
            next.push(path);
        }
        if next.is_empty() {
            dropped.retain(|&s| s != fallback.slot);
            next.push(fallback);
        }
        // Dropped paths have no children, so nothing borrows their slots.
        arena.free.append(&mut dropped);
    }
    let mut last = next.take(arena);
    last.swap_remove(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    struct NoParaphrases;
    impl ParaphraseLookup for NoParaphrases {
        fn paraphrases(&self, _: &[u32]) -> Option<&[u32]> {
            None
        }
        fn max_len_from(&self, _: u32) -> usize {
            0
        }
    }

    #[test]
    fn too_many_matches_is_an_error_not_an_allocation() {
        let word = |s: &str| Word {
            hash: java_hash(s),
            stem_hash: java_hash(s),
            synsets: Vec::new(),
            para_id: NO_PARAPHRASE,
            function: false,
        };
        let lex = Lexicon::new(vec![word("the"), word("door")]);
        let h = vec![0u32; 100];
        let r = vec![0u32, 1, 0];
        // 200 exact matches: under the cap it aligns, over it the count is reported.
        assert!(align_capped(&h, &r, &lex, &NoParaphrases, 200).is_ok());
        match align_capped(&h, &r, &lex, &NoParaphrases, 150) {
            Err(TooManyMatches(n)) => assert!(n > 150),
            Ok(_) => panic!("over the cap"),
        }
    }
}
