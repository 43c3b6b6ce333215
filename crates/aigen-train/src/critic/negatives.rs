//! Labelled negatives for the trajectory–instruction critic: instructions that do not describe
//! the trajectory they are paired with, each of a named kind so the critic's ROC-AUC can be read
//! kind by kind.
//!
//! Texts are coco-caption tokens (lower case, punctuation removed), the form every instruction
//! takes before the critic reads it, so a rewritten instruction differs from a real one only in
//! what it says. Every perturbation returns `None` where it does not apply (no `left` to swap,
//! no mention of the target), and the caller counts those.

use aigen_metrics::grounding::{Shown, Vocabulary};
use rand::seq::SliceRandom;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};

/// The kinds of negative, easiest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NegativeKind {
    /// An instruction of a path in another scan.
    OtherScan,
    /// An instruction of another path (another goal viewpoint) in the same scan, one ending in
    /// the same kind of room where the scan has one.
    SameScan,
    /// The real instruction with the target's name swapped for another object visible at the
    /// goal (REVERIE).
    GoalSwap,
    /// The real instruction with another object mention swapped for an object the trajectory
    /// shows.
    ObjectShown,
    /// ... swapped for an object no panorama of the trajectory shows.
    ObjectUnseen,
    /// `left` and `right` exchanged.
    LeftRight,
    /// The storey changed (`upstairs`/`downstairs`, `level 2` -> `level 3`, ordinals of floors).
    Level,
    /// The instruction's clauses (split at `and` / `then`) in another order.
    Reorder,
    /// An instruction a speaker wrote for this trajectory (a file of generated instructions).
    Generated,
}

impl NegativeKind {
    pub const ALL: [NegativeKind; 9] = [
        NegativeKind::OtherScan,
        NegativeKind::SameScan,
        NegativeKind::GoalSwap,
        NegativeKind::ObjectShown,
        NegativeKind::ObjectUnseen,
        NegativeKind::LeftRight,
        NegativeKind::Level,
        NegativeKind::Reorder,
        NegativeKind::Generated,
    ];

    pub fn name(self) -> &'static str {
        match self {
            NegativeKind::OtherScan => "other_scan",
            NegativeKind::SameScan => "same_scan",
            NegativeKind::GoalSwap => "goal_swap",
            NegativeKind::ObjectShown => "object_shown",
            NegativeKind::ObjectUnseen => "object_unseen",
            NegativeKind::LeftRight => "left_right",
            NegativeKind::Level => "level",
            NegativeKind::Reorder => "reorder",
            NegativeKind::Generated => "generated",
        }
    }

    pub fn parse(name: &str) -> Option<NegativeKind> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// Words naming the kind of room a path ends in (the first one an instruction uses).
const ROOM_KINDS: &[&str] = &[
    "bathroom",
    "bedroom",
    "kitchen",
    "living",
    "dining",
    "family",
    "hallway",
    "hall",
    "corridor",
    "closet",
    "office",
    "lounge",
    "lobby",
    "foyer",
    "entryway",
    "porch",
    "patio",
    "terrace",
    "balcony",
    "garage",
    "gym",
    "library",
    "den",
    "spa",
    "sauna",
    "laundry",
    "nursery",
    "study",
    "pantry",
    "washroom",
    "restroom",
    "toilet",
    "stairs",
    "staircase",
];

/// The first room word of an instruction.
pub fn room_kind(text: &str) -> Option<&str> {
    text.split_whitespace().find(|w| ROOM_KINDS.contains(w))
}

/// What the negatives need to know of one trajectory.
#[derive(Clone, Debug)]
pub struct CriticItem {
    /// The item's id (its reference key).
    pub id: String,
    pub scan: String,
    /// The goal viewpoint: two items with the same one describe the same place.
    pub goal: String,
    /// The R2R path id, where there is one: items sharing it share the path.
    pub path_id: Option<u64>,
    /// Its instructions as coco tokens.
    pub instructions: Vec<String>,
    /// The canonical head of the REVERIE target's name.
    pub target_head: Option<String>,
    /// What the trajectory shows (canonical heads).
    pub shown: Shown,
    /// Object names (display form, lower case) visible at the goal and along the path.
    pub goal_names: Vec<String>,
    pub path_names: Vec<String>,
}

/// What the negatives of one split draw from, computed once.
pub struct PoolIndex {
    /// Scan -> indices of its items.
    by_scan: BTreeMap<String, Vec<usize>>,
    /// Every name any item's path shows, once per item showing it: the unseen-object
    /// replacements are drawn from it, so their frequency is what trajectories show.
    names: Vec<String>,
    /// Item id -> generated instructions (coco tokens).
    generated: BTreeMap<String, Vec<String>>,
}

impl PoolIndex {
    pub fn new(items: &[CriticItem], generated: BTreeMap<String, Vec<String>>) -> Self {
        let mut by_scan: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        for (i, it) in items.iter().enumerate() {
            by_scan.entry(it.scan.clone()).or_default().push(i);
        }
        PoolIndex {
            by_scan,
            names: items.iter().flat_map(|it| it.path_names.clone()).collect(),
            generated,
        }
    }

    /// Whether any item has generated instructions.
    pub fn has_generated(&self) -> bool {
        !self.generated.is_empty()
    }
}

/// Makes negatives for the items of one split (a view, cheap to build).
pub struct NegativePool<'a> {
    items: &'a [CriticItem],
    vocab: &'a Vocabulary,
    index: &'a PoolIndex,
}

impl<'a> NegativePool<'a> {
    pub fn new(items: &'a [CriticItem], vocab: &'a Vocabulary, index: &'a PoolIndex) -> Self {
        NegativePool {
            items,
            vocab,
            index,
        }
    }

    /// Instruction `k` of item `i`.
    pub fn text(&self, i: usize, k: usize) -> &str {
        &self.items[i].instructions[k]
    }

    /// A negative of `kind` for instruction `k` of item `i`, or `None` where the kind does not
    /// apply to it.
    pub fn make<R: Rng>(
        &self,
        kind: NegativeKind,
        i: usize,
        k: usize,
        rng: &mut R,
    ) -> Option<String> {
        let item = &self.items[i];
        let text = item.instructions.get(k)?;
        match kind {
            NegativeKind::OtherScan => {
                let others: Vec<usize> = (0..self.items.len())
                    .filter(|&j| self.items[j].scan != item.scan)
                    .collect();
                self.any_instruction(&others, rng)
            }
            NegativeKind::SameScan => self.same_scan(i, text, rng),
            NegativeKind::GoalSwap => {
                let target = item.target_head.as_deref()?;
                let alternatives: Vec<&String> = item
                    .goal_names
                    .iter()
                    .filter(|n| {
                        self.vocab
                            .head_of(n)
                            .is_some_and(|h| h != target && !mentioned(self.vocab, text, &h))
                    })
                    .collect();
                swap_mention(self.vocab, text, |h| h == target, &alternatives, rng)
            }
            NegativeKind::ObjectShown => {
                let target = item.target_head.as_deref();
                let alternatives: Vec<&String> = item
                    .path_names
                    .iter()
                    .filter(|n| {
                        self.vocab.head_of(n).is_some_and(|h| {
                            Some(h.as_str()) != target && !mentioned(self.vocab, text, &h)
                        })
                    })
                    .collect();
                swap_mention(self.vocab, text, |h| Some(h) != target, &alternatives, rng)
            }
            NegativeKind::ObjectUnseen => {
                let target = item.target_head.as_deref();
                let alternatives: Vec<&String> = self
                    .index
                    .names
                    .iter()
                    .filter(|n| {
                        self.vocab
                            .head_of(n)
                            .is_some_and(|h| !item.shown.path.contains(&h))
                    })
                    .collect();
                swap_mention(self.vocab, text, |h| Some(h) != target, &alternatives, rng)
            }
            NegativeKind::LeftRight => swap_left_right(text),
            NegativeKind::Level => change_level(text),
            NegativeKind::Reorder => reorder(text),
            NegativeKind::Generated => self.index.generated.get(&item.id)?.choose(rng).cloned(),
        }
    }

    fn any_instruction<R: Rng>(&self, among: &[usize], rng: &mut R) -> Option<String> {
        let j = *among.choose(rng)?;
        self.items[j].instructions.choose(rng).cloned()
    }

    /// Another path of the scan (another goal viewpoint, not the same R2R path), preferring
    /// one whose instruction names the same kind of room.
    fn same_scan<R: Rng>(&self, i: usize, text: &str, rng: &mut R) -> Option<String> {
        let item = &self.items[i];
        let others: Vec<usize> = self.index.by_scan[&item.scan]
            .iter()
            .copied()
            .filter(|&j| {
                let o = &self.items[j];
                o.goal != item.goal && (o.path_id.is_none() || o.path_id != item.path_id)
            })
            .collect();
        if let Some(room) = room_kind(text) {
            let alike: Vec<(usize, usize)> = others
                .iter()
                .flat_map(|&j| {
                    self.items[j]
                        .instructions
                        .iter()
                        .enumerate()
                        .filter(|(_, t)| room_kind(t) == Some(room))
                        .map(move |(k, _)| (j, k))
                })
                .collect();
            if let Some(&(j, k)) = alike.choose(rng) {
                return Some(self.items[j].instructions[k].clone());
            }
        }
        self.any_instruction(&others, rng)
    }
}

fn mentioned(vocab: &Vocabulary, text: &str, head: &str) -> bool {
    vocab.mentions(text).iter().any(|m| m.head == head)
}

/// Replaces the mentions whose head `pick` accepts (all of them, when they share one head: the
/// text keeps naming one object) by one name of `alternatives`.
fn swap_mention<R: Rng>(
    vocab: &Vocabulary,
    text: &str,
    pick: impl Fn(&str) -> bool,
    alternatives: &[&String],
    rng: &mut R,
) -> Option<String> {
    let words: Vec<&str> = text.split_whitespace().collect();
    let spans = vocab.mention_spans(&words);
    let heads: Vec<&str> = {
        let mut h: Vec<&str> = spans
            .iter()
            .map(|s| s.head.as_str())
            .filter(|h| pick(h))
            .collect();
        h.sort_unstable();
        h.dedup();
        h
    };
    let head = *heads.choose(rng)?;
    let name = alternatives.choose(rng)?;
    let mut out: Vec<&str> = Vec::with_capacity(words.len() + 2);
    let mut at = 0;
    for s in spans.iter().filter(|s| s.head == head) {
        out.extend_from_slice(&words[at..s.start]);
        out.extend(name.split_whitespace());
        at = s.end;
    }
    out.extend_from_slice(&words[at..]);
    Some(out.join(" "))
}

/// `left` <-> `right`.
pub fn swap_left_right(text: &str) -> Option<String> {
    let mut changed = false;
    let out: Vec<&str> = text
        .split_whitespace()
        .map(|w| match w {
            "left" => {
                changed = true;
                "right"
            }
            "right" => {
                changed = true;
                "left"
            }
            w => w,
        })
        .collect();
    changed.then(|| out.join(" "))
}

const ORDINALS: &[(&str, &str)] = &[
    ("first", "second"),
    ("second", "first"),
    ("third", "second"),
    ("fourth", "third"),
    ("1st", "2nd"),
    ("2nd", "1st"),
    ("3rd", "2nd"),
    ("top", "bottom"),
    ("bottom", "top"),
    ("ground", "second"),
];
const STOREYS: &[&str] = &["floor", "level", "story", "storey"];
const STAIRS: &[&str] = &["stairs", "stair", "staircase", "steps", "stairway"];

/// Moves the instruction to another storey: `upstairs`/`downstairs`, `up`/`down` the stairs,
/// `ascend`/`descend`, an ordinal before `floor`/`level` and a number after `level`/`floor`.
pub fn change_level(text: &str) -> Option<String> {
    let words: Vec<&str> = text.split_whitespace().collect();
    let mut out: Vec<String> = Vec::with_capacity(words.len());
    let mut changed = false;
    for (i, &w) in words.iter().enumerate() {
        let next = words.get(i + 1).copied().unwrap_or("");
        let near_stairs = words[i + 1..words.len().min(i + 4)]
            .iter()
            .any(|x| STAIRS.contains(x));
        let swapped: Option<String> = match w {
            "upstairs" => Some("downstairs".into()),
            "downstairs" => Some("upstairs".into()),
            "ascend" => Some("descend".into()),
            "descend" => Some("ascend".into()),
            "up" if near_stairs => Some("down".into()),
            "down" if near_stairs => Some("up".into()),
            _ if STOREYS.contains(&next) => ORDINALS
                .iter()
                .find(|(a, _)| *a == w)
                .map(|(_, b)| b.to_string()),
            _ => None,
        }
        .or_else(|| {
            let after_storey = i > 0 && STOREYS.contains(&words[i - 1]);
            match w.parse::<u32>() {
                Ok(n) if after_storey && n < 100 => {
                    Some(if n > 1 { n - 1 } else { n + 1 }.to_string())
                }
                _ => None,
            }
        });
        match swapped {
            Some(s) => {
                changed = true;
                out.push(s);
            }
            None => out.push(w.to_owned()),
        }
    }
    changed.then(|| out.join(" "))
}

/// The clauses between `and` / `then` in another order: the first clause moves to the end
/// (`go to the bathroom and clean the sink` -> `clean the sink and go to the bathroom`); the
/// separators stay where they were.
pub fn reorder(text: &str) -> Option<String> {
    let words: Vec<&str> = text.split_whitespace().collect();
    let mut clauses: Vec<Vec<&str>> = vec![Vec::new()];
    let mut separators: Vec<&str> = Vec::new();
    for &w in &words {
        if (w == "and" || w == "then") && !clauses.last().unwrap().is_empty() {
            separators.push(w);
            clauses.push(Vec::new());
        } else {
            clauses.last_mut().unwrap().push(w);
        }
    }
    // A trailing separator ("... and") belongs to the last clause again.
    if clauses.last().unwrap().is_empty() {
        clauses.pop();
        let s = separators.pop().unwrap();
        clauses.last_mut().unwrap().push(s);
    }
    if clauses.len() < 2 {
        return None;
    }
    clauses.rotate_left(1);
    let mut out: Vec<&str> = Vec::with_capacity(words.len());
    for (c, clause) in clauses.iter().enumerate() {
        if c > 0 {
            out.push(separators[c - 1]);
        }
        out.extend(clause);
    }
    let joined = out.join(" ");
    (joined != text.split_whitespace().collect::<Vec<_>>().join(" ")).then_some(joined)
}

/// Kinds and how many of their negatives could not be made (the perturbation did not apply).
pub type Applicable = BTreeMap<NegativeKind, (usize, usize)>;

/// Draws a kind by `weights` among those in `allowed`.
pub fn draw_kind<R: Rng>(
    weights: &BTreeMap<NegativeKind, f64>,
    allowed: &HashSet<NegativeKind>,
    rng: &mut R,
) -> Option<NegativeKind> {
    let total: f64 = weights
        .iter()
        .filter(|(k, _)| allowed.contains(k))
        .map(|(_, w)| *w)
        .sum();
    if total <= 0.0 {
        return None;
    }
    let mut x = rng.gen::<f64>() * total;
    for (k, w) in weights.iter().filter(|(k, _)| allowed.contains(k)) {
        if x < *w {
            return Some(*k);
        }
        x -= w;
    }
    weights.keys().rev().find(|k| allowed.contains(k)).copied()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn vocab() -> Vocabulary {
        Vocabulary::from_names(["sink", "towel", "picture", "chair", "bed", "lamp", "table"])
    }

    fn item(id: &str, scan: &str, goal: &str, text: &str, target: Option<&str>) -> CriticItem {
        let v = vocab();
        let mut shown = Shown::default();
        for n in ["sink", "towel", "picture"] {
            shown.path.insert(v.head_of(n).unwrap());
        }
        for n in ["sink", "towel"] {
            shown.goal.insert(v.head_of(n).unwrap());
        }
        CriticItem {
            id: id.into(),
            scan: scan.into(),
            goal: goal.into(),
            path_id: None,
            instructions: vec![text.into()],
            target_head: target.map(|t| v.head_of(t).unwrap()),
            shown,
            goal_names: vec!["sink".into(), "towel".into()],
            path_names: vec!["sink".into(), "towel".into(), "picture".into()],
        }
    }

    #[test]
    fn left_right_level_and_reorder() {
        assert_eq!(
            swap_left_right("turn left then right").as_deref(),
            Some("turn right then left")
        );
        assert_eq!(swap_left_right("go straight"), None);
        assert_eq!(
            change_level("go upstairs to level 2").as_deref(),
            Some("go downstairs to level 1")
        );
        assert_eq!(
            change_level("walk up the stairs to the second floor").as_deref(),
            Some("walk down the stairs to the first floor")
        );
        // `up` away from stairs and a number not after a storey stay.
        assert_eq!(change_level("pick up the 2 towels"), None);
        assert_eq!(
            reorder("go to the bathroom and clean the sink").as_deref(),
            Some("clean the sink and go to the bathroom")
        );
        assert_eq!(
            reorder("exit the room then turn left and stop").as_deref(),
            Some("turn left then stop and exit the room")
        );
        assert_eq!(reorder("clean the sink"), None);
        assert_eq!(reorder("and clean the sink and"), None);
    }

    #[test]
    fn goal_swap_replaces_every_mention_of_the_target_only() {
        let v = vocab();
        let items = vec![
            item(
                "a",
                "s1",
                "g1",
                "clean the sinks by the picture then the sink",
                Some("sink"),
            ),
            item("b", "s1", "g2", "fold the towel", Some("towel")),
        ];
        let index = PoolIndex::new(&items, BTreeMap::new());
        let pool = NegativePool::new(&items, &v, &index);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let got = pool.make(NegativeKind::GoalSwap, 0, 0, &mut rng).unwrap();
        assert_eq!(got, "clean the towel by the picture then the towel");
        // The target is not mentioned: no goal swap.
        let items = vec![item("a", "s1", "g1", "go to the bathroom", Some("sink"))];
        let index = PoolIndex::new(&items, BTreeMap::new());
        let pool = NegativePool::new(&items, &v, &index);
        assert_eq!(pool.make(NegativeKind::GoalSwap, 0, 0, &mut rng), None);
    }

    #[test]
    fn object_swaps_keep_the_target_and_respect_what_is_shown() {
        let v = vocab();
        let mut items = vec![
            item(
                "a",
                "s1",
                "g1",
                "walk past the picture to the sink",
                Some("sink"),
            ),
            item("b", "s2", "g2", "sit on the bed", None),
        ];
        items[1].path_names = vec!["bed".into(), "lamp".into(), "chair".into()];
        let index = PoolIndex::new(&items, BTreeMap::new());
        let pool = NegativePool::new(&items, &v, &index);
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let shown = pool
                .make(NegativeKind::ObjectShown, 0, 0, &mut rng)
                .unwrap();
            assert_eq!(shown, "walk past the towel to the sink");
            let unseen = pool
                .make(NegativeKind::ObjectUnseen, 0, 0, &mut rng)
                .unwrap();
            let m = v.mentions(&unseen);
            assert_eq!(m.len(), 2, "{unseen}");
            assert!(!items[0].shown.path.contains(&m[0].head), "{unseen}");
            assert_eq!(m[1].head, "sink");
        }
    }

    #[test]
    fn scan_negatives_come_from_the_right_scans() {
        let v = vocab();
        let mut items = vec![
            item(
                "a",
                "s1",
                "g1",
                "go to the bathroom and clean the sink",
                None,
            ),
            item("b", "s1", "g1", "same goal: never chosen", None),
            item("c", "s1", "g2", "in the bathroom fold the towel", None),
            item("d", "s1", "g3", "in the kitchen wipe the table", None),
            item("e", "s2", "g4", "another scan", None),
        ];
        items[3].path_id = Some(7);
        let index = PoolIndex::new(&items, BTreeMap::new());
        let pool = NegativePool::new(&items, &v, &index);
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            assert_eq!(
                pool.make(NegativeKind::SameScan, 0, 0, &mut rng).as_deref(),
                Some("in the bathroom fold the towel")
            );
            assert_eq!(
                pool.make(NegativeKind::OtherScan, 0, 0, &mut rng)
                    .as_deref(),
                Some("another scan")
            );
        }
        // Without a room word in common, any other goal of the scan.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let got = pool.make(NegativeKind::SameScan, 3, 0, &mut rng).unwrap();
        assert!(
            items[..3].iter().any(|it| it.instructions[0] == got),
            "{got}"
        );
        assert_eq!(pool.make(NegativeKind::Generated, 0, 0, &mut rng), None);
    }

    #[test]
    fn kinds_are_drawn_by_weight_among_the_allowed() {
        let weights: BTreeMap<NegativeKind, f64> = [
            (NegativeKind::OtherScan, 1.0),
            (NegativeKind::SameScan, 3.0),
            (NegativeKind::LeftRight, 0.0),
        ]
        .into_iter()
        .collect();
        let all: HashSet<NegativeKind> = NegativeKind::ALL.into_iter().collect();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut same = 0;
        for _ in 0..4000 {
            match draw_kind(&weights, &all, &mut rng).unwrap() {
                NegativeKind::SameScan => same += 1,
                NegativeKind::OtherScan => {}
                k => panic!("{k:?} has weight 0"),
            }
        }
        assert!((2850..3150).contains(&same), "{same}");
        let only: HashSet<NegativeKind> = [NegativeKind::OtherScan].into_iter().collect();
        assert_eq!(
            draw_kind(&weights, &only, &mut rng),
            Some(NegativeKind::OtherScan)
        );
        let none: HashSet<NegativeKind> = [NegativeKind::LeftRight].into_iter().collect();
        assert_eq!(draw_kind(&weights, &none, &mut rng), None);
    }
}
