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
    /// Paraphrase-table id, or -1.
    pub para_id: i64,
    pub function: bool,
}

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

/// Paraphrase lookup over word ids: phrase -> paraphrases in table order.
pub trait ParaphraseLookup: Sync {
    fn paraphrases(&self, phrase: &[u32]) -> Option<&[Vec<u32>]>;
    fn max_len(&self) -> usize;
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

#[derive(Clone)]
struct Path {
    matches: Vec<Option<Match>>,
    matches1: i32,
    matches2: i32,
    chunks: i32,
    idx: usize,
    last_match_end: i64,
    distance: i32,
    used1: Vec<bool>,
    used2: Vec<bool>,
}

impl Path {
    fn is_used(&self, m: &Match) -> bool {
        self.used2[m.start..m.start + m.length].iter().any(|&u| u)
            || self.used1[m.match_start..m.match_start + m.match_length]
                .iter()
                .any(|&u| u)
    }

    fn set_used(&mut self, m: &Match) {
        self.used2[m.start..m.start + m.length].fill(true);
        self.used1[m.match_start..m.match_start + m.match_length].fill(true);
    }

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

fn compare(x: &Path, y: &Path) -> Ordering {
    let diff = (y.matches1 + y.matches2) - (x.matches1 + x.matches2);
    if diff != 0 {
        return if diff > 0 {
            Ordering::Greater
        } else {
            Ordering::Less
        };
    }
    x.chunks
        .cmp(&y.chunks)
        .then_with(|| x.distance.cmp(&y.distance))
}

/// Aligns hypothesis `h` with reference `r` (words as indices into `lex`) and returns the pair's
/// statistics.
pub fn align(h: &[u32], r: &[u32], lex: &[Word], para: &dyn ParaphraseLookup) -> Stats {
    let (n1, n2) = (h.len(), r.len());
    let mut stage: Vec<Vec<Match>> = vec![Vec::new(); n2];
    let mut cov1 = vec![0u32; n1];
    let mut cov2 = vec![0u32; n2];
    let mut add = |m: Match, stage: &mut Vec<Vec<Match>>| {
        cov1[m.match_start..m.match_start + m.match_length]
            .iter_mut()
            .for_each(|c| *c += 1);
        cov2[m.start..m.start + m.length]
            .iter_mut()
            .for_each(|c| *c += 1);
        stage[m.start].push(m);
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
                add(one(j, i, 0), &mut stage);
            }
        }
    }
    if !identical {
        for j in 0..n2 {
            let b = &lex[r[j] as usize];
            for i in 0..n1 {
                let a = &lex[h[i] as usize];
                if a.stem_hash == b.stem_hash && a.hash != b.hash {
                    add(one(j, i, 1), &mut stage);
                }
            }
        }
        for j in 0..n2 {
            let b = &lex[r[j] as usize];
            for i in 0..n1 {
                let a = &lex[h[i] as usize];
                if a.hash != b.hash && intersects(&a.synsets, &b.synsets) {
                    add(one(j, i, 2), &mut stage);
                }
            }
        }
        let t1: Vec<i64> = h.iter().map(|&w| lex[w as usize].para_id).collect();
        let t2: Vec<i64> = r.iter().map(|&w| lex[w as usize].para_id).collect();
        // Reference phrases paraphrased into the hypothesis, then the other way round.
        for (from, to, forward) in [(&t2, &t1, true), (&t1, &t2, false)] {
            for s in 0..from.len() {
                for len in 1..=para.max_len().min(from.len() - s) {
                    let phrase = &from[s..s + len];
                    if phrase.iter().any(|&id| id < 0) {
                        break;
                    }
                    let key: Vec<u32> = phrase.iter().map(|&id| id as u32).collect();
                    let Some(list) = para.paraphrases(&key) else {
                        continue;
                    };
                    for p in list {
                        for o in 0..to.len() {
                            if o + p.len() <= to.len()
                                && to[o..o + p.len()]
                                    .iter()
                                    .zip(p)
                                    .all(|(&a, &b)| a == b as i64)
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
                                add(m, &mut stage);
                            }
                        }
                    }
                }
            }
        }
    }

    let mut start = Path {
        matches: vec![None; n2],
        matches1: 0,
        matches2: 0,
        chunks: 0,
        idx: 0,
        last_match_end: -1,
        distance: 0,
        used1: vec![false; n1],
        used2: vec![false; n2],
    };
    for (i, ms) in stage.iter().enumerate() {
        if let [m] = ms.as_slice() {
            let overlap = cov2[i..i + m.length].iter().any(|&c| c != 1)
                || cov1[m.match_start..m.match_start + m.match_length]
                    .iter()
                    .any(|&c| c != 1);
            if !overlap {
                start.matches[i] = Some(*m);
                start.set_used(m);
            }
        }
    }
    let best = resolve(&stage, start);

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
        match best.matches[idx] {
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
    s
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

#[allow(clippy::needless_range_loop)] // `current` runs one past the end, as in the jar
fn resolve(stage: &[Vec<Match>], start: Path) -> Path {
    let n2 = stage.len();
    let mut next = vec![start];
    for current in 0..=n2 {
        let mut paths = std::mem::take(&mut next);
        paths.sort_by(compare);
        let fallback = paths[0].clone();
        for mut path in paths.into_iter().take(BEAM) {
            if current == n2 {
                if path.last_match_end != -1 {
                    path.chunks += 1;
                }
                next.push(path);
                continue;
            }
            if path.used2[current] {
                if current < path.idx {
                    next.push(path);
                } else if let Some(m) = path.matches[path.idx] {
                    path.count(&m);
                    path.distance += (m.start as i32 - m.match_start as i32).abs();
                    next.push(path);
                }
                continue;
            }
            for m in &stage[current] {
                if path.is_used(m) {
                    continue;
                }
                let mut child = path.clone();
                child.set_used(m);
                child.matches[current] = Some(*m);
                child.count(m);
                path.distance += (m.start as i32 - m.match_start as i32).abs();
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
            next.push(fallback);
        }
    }
    next.sort_by(compare);
    next.swap_remove(0)
}
