//! Grounding: does an instruction speak of the place it was written for?
//!
//! Three measures, each computed for the candidates and, the same way, for a human row (each
//! item's first reference scored against its other references):
//!
//! - **Object mentions** (in the style of CHAIR, Rohrbach et al. 2018): the object names of the
//!   object table found in the instruction, and the share of them that no panorama of the path
//!   shows (`off_path`) or that the final panorama does not show (`off_goal`), per mention and
//!   per instruction (an instruction with at least one such mention).
//! - **Recitation**: the share of instructions holding a phrase (an n-gram of tokens) that the
//!   training instructions hold for exactly one scan, another than the item's, and that no
//!   reference of the item holds: a training scene recited where it is not.
//! - **REVERIE target naming**: the share of items whose instruction names the item's target,
//!   per item and per path, beside the ceiling of one instruction per path (the share of items
//!   whose target carries their path's most frequent target name).
//!
//! Matching works on the toolkit's tokens (coco-caption's PTB tokens, lower case). Words are
//! compared in a canonical form: plurals become the singular the object vocabulary holds
//! (`shelves` -> `shelf`, `stairs` -> `stair`), and a few synonyms share one head
//! ([`SYNONYMS`]). A run of adjacent names is one mention whose head is its last name
//! (`glass door`, `bathroom sink`); a mention whose head names a room or a storey
//! ([`ROOM_WORDS`]) is no object mention, and a lone word that is more often a verb or a place
//! than an object ([`AMBIGUOUS`]) counts only inside a longer mention. Two mentions ground each
//! other when their heads are equal.

use crate::TokenizedItem;
use aigen_data::annotations::{Episode, Grouping};
use aigen_data::objects::{ObjectSource, ObjectTable};
use aigen_data::{ScanId, ViewpointId};
use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};

/// Words that name rooms, regions, storeys or the surfaces of a room (where to go, not an object
/// to find), and the object table's catch-all labels.
pub const ROOM_WORDS: &[&str] = &[
    "room", "bathroom", "bedroom", "kitchen", "hallway", "hall", "corridor", "closet", "office",
    "lounge", "lobby", "foyer", "entryway", "entrance", "porch", "patio", "terrace", "deck",
    "balcony", "garage", "gym", "library", "den", "spa", "sauna", "laundry", "landing", "level",
    "floor", "storey", "story", "area", "corner", "wall", "ceiling", "outdoor", "outside", "yard",
    "garden", "basement", "attic", "loft", "nursery", "study", "pantry", "washroom", "restroom",
    "door", "doorway", "arch", "archway", "objects", "object", "misc", "unknown",
];

/// Words that end some of the object table's labels but name no object (`shelf#behind`): a
/// label whose head is one of them is not in the vocabulary.
const FUNCTION_WORDS: &[&str] = &[
    "a", "an", "the", "of", "on", "in", "at", "to", "by", "for", "with", "and", "or", "behind",
    "near", "next", "above", "below", "under", "over", "left", "right", "other", "another",
    "ground", "up", "down", "off", "out",
];

/// Object names that, alone, are more often a verb or a position than an object ("you can",
/// "stand by", "cross the room", "step inside", "the top of the stairs").
pub const AMBIGUOUS: &[&str] = &[
    "can", "stand", "cross", "step", "switch", "handle", "display", "top", "side", "end", "front",
    "back", "middle", "bottom", "center", "centre", "set", "case", "rest", "stop", "way",
];

/// Groups of words that name the same kind of object; the first is the head all of them share.
pub const SYNONYMS: &[&[&str]] = &[
    &["couch", "sofa", "settee"],
    &[
        "picture",
        "painting",
        "photo",
        "photograph",
        "portrait",
        "artwork",
    ],
    &["tv", "television"],
    &["refrigerator", "fridge"],
    &["rug", "carpet"],
    &["sink", "washbasin", "basin"],
    &["bathtub", "tub"],
    &["stair", "staircase", "stairway", "stairwell"],
    &["cabinet", "cupboard"],
    &["trashcan", "wastebasket", "bin"],
];

/// Irregular plurals the suffix rules cannot undo.
const IRREGULAR: &[(&str, &str)] = &[
    ("people", "person"),
    ("men", "man"),
    ("women", "woman"),
    ("children", "child"),
    ("feet", "foot"),
    ("teeth", "tooth"),
    ("mice", "mouse"),
];

/// The object vocabulary: every name of the object table (and the synonyms) as canonical word
/// sequences, each with its head.
pub struct Vocabulary {
    words: HashSet<String>,
    synonyms: HashMap<&'static str, &'static str>,
    rooms: HashSet<&'static str>,
    ambiguous: HashSet<&'static str>,
    /// Canonical word sequence -> canonical head.
    names: HashMap<Vec<String>, String>,
    longest: usize,
}

/// One object mention found in an instruction.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Mention {
    /// The instruction's words, as written (tokens).
    pub phrase: String,
    /// The canonical head compared with the objects the trajectory shows.
    pub head: String,
}

impl Vocabulary {
    /// The vocabulary of an object table: all its names, as the toolkit displays them.
    pub fn from_table(table: &ObjectTable) -> Self {
        let mut names: BTreeSet<String> = BTreeSet::new();
        for (_, objects) in table.iter() {
            for o in objects {
                names.insert(o.display_name().to_lowercase());
            }
        }
        Self::from_names(names.iter().map(String::as_str))
    }

    /// A vocabulary of display names (`window frame`, `couch`).
    pub fn from_names<'a>(names: impl IntoIterator<Item = &'a str>) -> Self {
        let names: Vec<Vec<String>> = names
            .into_iter()
            .map(|n| n.split_whitespace().map(str::to_owned).collect::<Vec<_>>())
            .filter(|w| !w.is_empty())
            .collect();
        let mut synonyms = HashMap::new();
        for group in SYNONYMS {
            for w in *group {
                synonyms.insert(*w, group[0]);
            }
        }
        let mut words: HashSet<String> = names.iter().flatten().cloned().collect();
        words.extend(synonyms.keys().map(|w| w.to_string()));
        let mut v = Vocabulary {
            words,
            synonyms,
            rooms: ROOM_WORDS.iter().copied().collect(),
            ambiguous: AMBIGUOUS.iter().copied().collect(),
            names: HashMap::new(),
            longest: 1,
        };
        let all: Vec<Vec<String>> = names
            .into_iter()
            .chain(
                SYNONYMS
                    .iter()
                    .flat_map(|g| g.iter())
                    .map(|w| vec![w.to_string()]),
            )
            .collect();
        for name in all {
            let canon: Vec<String> = name.iter().map(|w| v.canonical(w)).collect();
            let head = v.head_of_words(&canon);
            if FUNCTION_WORDS.contains(&head.as_str()) {
                continue;
            }
            v.longest = v.longest.max(canon.len());
            v.names.insert(canon, head);
        }
        v
    }

    /// A word's canonical form: the singular the vocabulary holds, then its synonym group's head.
    pub fn canonical(&self, word: &str) -> String {
        let single = self.singular(word);
        match self.synonyms.get(single.as_str()) {
            Some(head) => head.to_string(),
            None => single,
        }
    }

    fn singular(&self, word: &str) -> String {
        if let Some((_, s)) = IRREGULAR.iter().find(|(p, _)| *p == word) {
            return s.to_string();
        }
        [
            word.strip_suffix("ies").map(|s| format!("{s}y")),
            word.strip_suffix("ves").map(|s| format!("{s}f")),
            word.strip_suffix("ves").map(|s| format!("{s}fe")),
            word.strip_suffix("es").map(str::to_owned),
            word.strip_suffix('s').map(str::to_owned),
        ]
        .into_iter()
        .flatten()
        .find(|c| c.len() >= 2 && self.words.contains(c))
        .unwrap_or_else(|| word.to_owned())
    }

    /// The head of a name's canonical words: the words written as one when the vocabulary
    /// holds that (`trash can` -> `trashcan`, `night stand` -> `nightstand`), else the last.
    fn head_of_words(&self, words: &[String]) -> String {
        let joined: String = words.concat();
        if words.len() > 1 && self.words.contains(&joined) {
            return self.canonical(&joined);
        }
        words[words.len() - 1].clone()
    }

    /// The canonical head of an object name (`window#frame` or `window frame` -> `frame`).
    pub fn head_of(&self, name: &str) -> Option<String> {
        let words: Vec<String> = aigen_data::objects::display_name(name)
            .to_lowercase()
            .split_whitespace()
            .map(|w| self.canonical(w))
            .collect();
        if words.is_empty() {
            return None;
        }
        let head = self.head_of_words(&words);
        (!self.rooms.contains(head.as_str())).then_some(head)
    }

    /// The object mentions of a tokenized instruction, in order.
    pub fn mentions(&self, tokens: &str) -> Vec<Mention> {
        let words: Vec<&str> = tokens.split_whitespace().collect();
        self.mention_spans(&words)
            .into_iter()
            .map(|m| Mention {
                phrase: words[m.start..m.end].join(" "),
                head: m.head,
            })
            .collect()
    }

    /// [`Self::mentions`] as word ranges of `words` (what a perturbation rewrites).
    pub fn mention_spans(&self, words: &[&str]) -> Vec<MentionSpan> {
        let canon: Vec<String> = words.iter().map(|w| self.canonical(w)).collect();
        // Longest names first, left to right; adjacent names join one compound.
        let mut units: Vec<(usize, usize, String)> = Vec::new();
        let mut i = 0;
        while i < canon.len() {
            let found = (1..=self.longest.min(canon.len() - i))
                .rev()
                .find_map(|k| self.names.get(&canon[i..i + k]).map(|h| (k, h.clone())));
            match found {
                Some((k, head)) => {
                    units.push((i, i + k, head));
                    i += k;
                }
                None => i += 1,
            }
        }
        let mut out = Vec::new();
        let mut j = 0;
        while j < units.len() {
            let start = units[j].0;
            let mut end = units[j].1;
            let mut last = j;
            while last + 1 < units.len() && units[last + 1].0 == end {
                last += 1;
                end = units[last].1;
            }
            // An ambiguous word ends a mention only inside one longer name (`trash can`); after
            // other names (`table top`) the mention ends at the name before it, alone it is none.
            let mut end_unit = last;
            while units[end_unit].1 - units[end_unit].0 == 1
                && self.ambiguous.contains(units[end_unit].2.as_str())
                && end_unit > j
            {
                end_unit -= 1;
            }
            let head = &units[end_unit].2;
            let lone_ambiguous = units[end_unit].1 - units[end_unit].0 == 1
                && self.ambiguous.contains(head.as_str());
            if !self.rooms.contains(head.as_str()) && !lone_ambiguous {
                out.push(MentionSpan {
                    start,
                    end: units[end_unit].1,
                    head: head.clone(),
                });
            }
            j = last + 1;
        }
        out
    }
}

/// An object mention as a word range `start..end` of an instruction, with its canonical head.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MentionSpan {
    pub start: usize,
    pub end: usize,
    pub head: String,
}

/// What a trajectory shows: the canonical heads of the objects visible along it.
#[derive(Clone, Debug, Default)]
pub struct Shown {
    /// Visible in any view of any panorama of the path.
    pub path: HashSet<String>,
    /// Visible in the final viewpoint's panorama.
    pub goal: HashSet<String>,
}

impl Shown {
    pub fn of(
        vocab: &Vocabulary,
        table: &ObjectTable,
        scan: &ScanId,
        path: &[ViewpointId],
    ) -> Self {
        let heads = |vp: &ViewpointId| -> Vec<String> {
            table
                .panorama_objects(scan, vp)
                .iter()
                .filter_map(|o| vocab.head_of(&o.name))
                .collect()
        };
        let mut shown = Shown::default();
        for vp in path {
            shown.path.extend(heads(vp));
        }
        if let Some(goal) = path.last() {
            shown.goal.extend(heads(goal));
        }
        shown
    }
}

/// The phrases of the training instructions that belong to one scan only: held by at least
/// `min_count` training instructions, all of one scan (a scene the training data repeats, which
/// a model can learn by heart; a phrase written once is just a rare phrase).
pub struct TrainingPhrases {
    n: usize,
    min_count: usize,
    /// n-gram -> its one scan and how many instructions hold it (`None`: several scans).
    owner: HashMap<Vec<String>, Option<(String, usize)>>,
}

/// Recitation's defaults: 4-token phrases ("picture of a man") held by 3 or more instructions.
pub const DEFAULT_PHRASE_LEN: usize = 4;
pub const DEFAULT_MIN_COUNT: usize = 3;

impl TrainingPhrases {
    /// `instructions`: (scan, tokenized instruction) pairs; `n`: phrase length in tokens.
    pub fn new<'a>(
        n: usize,
        min_count: usize,
        instructions: impl IntoIterator<Item = (&'a str, &'a str)>,
    ) -> Self {
        let n = n.max(1);
        let mut owner: HashMap<Vec<String>, Option<(String, usize)>> = HashMap::new();
        for (scan, text) in instructions {
            let words: Vec<String> = text.split_whitespace().map(str::to_owned).collect();
            let grams: HashSet<&[String]> = words.windows(n).collect();
            for g in grams {
                owner
                    .entry(g.to_vec())
                    .and_modify(|o| match o {
                        Some((s, count)) if s == scan => *count += 1,
                        _ => *o = None,
                    })
                    .or_insert_with(|| Some((scan.to_owned(), 1)));
            }
        }
        TrainingPhrases {
            n,
            min_count: min_count.max(1),
            owner,
        }
    }

    pub fn phrase_len(&self) -> usize {
        self.n
    }

    pub fn min_count(&self) -> usize {
        self.min_count
    }

    /// The recited phrases of an instruction (with the scan each belongs to): held by one other
    /// training scan and by none of the references.
    pub fn recited(
        &self,
        scan: &str,
        candidate: &str,
        references: &[String],
    ) -> Vec<(String, String)> {
        let grams = |t: &str| -> Vec<Vec<String>> {
            let w: Vec<String> = t.split_whitespace().map(str::to_owned).collect();
            w.windows(self.n).map(<[String]>::to_vec).collect()
        };
        let in_refs: HashSet<Vec<String>> = references.iter().flat_map(|r| grams(r)).collect();
        let mut out: Vec<(String, String)> = Vec::new();
        for g in grams(candidate) {
            if let Some(Some((owner, count))) = self.owner.get(&g) {
                if *count >= self.min_count && owner != scan && !in_refs.contains(&g) {
                    let phrase = g.join(" ");
                    if !out.iter().any(|(p, _)| *p == phrase) {
                        out.push((phrase, owner.clone()));
                    }
                }
            }
        }
        out
    }
}

/// The share of mentions, and of instructions, naming an object not shown.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct OffShare {
    pub per_mention: f64,
    pub per_instruction: f64,
}

/// REVERIE target naming.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct TargetNaming {
    /// Items whose instruction names the item's target.
    pub per_item: f64,
    /// Paths on which at least one item's instruction names that item's target.
    pub per_path: f64,
    pub items: usize,
    pub paths: usize,
}

/// One row of the grounding table (the model's, or the human one).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct GroundingRow {
    pub instructions: usize,
    pub mentions_per_instruction: f64,
    pub off_path: OffShare,
    pub off_goal: OffShare,
    /// `None` without training instructions with scans.
    pub recitation: Option<f64>,
    /// `None` when the items have no REVERIE targets.
    pub target: Option<TargetNaming>,
}

/// What grounding found in one item's candidate.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ItemGrounding {
    pub mentions: Vec<ItemMention>,
    /// `(phrase, the training scan it comes from)`.
    pub recited: Vec<(String, String)>,
    /// Whether it names its target (REVERIE items only).
    pub names_target: Option<bool>,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ItemMention {
    pub phrase: String,
    pub head: String,
    pub on_path: bool,
    pub at_goal: bool,
}

/// The grounding report: the model's row, the human row, the ceiling, and per-item details.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Grounding {
    pub model: GroundingRow,
    /// Each item's first reference against its other references (items with two or more).
    pub human: GroundingRow,
    /// REVERIE: the share of items one instruction per path can name (its most frequent target
    /// name); `None` without targets.
    pub one_per_path_ceiling: Option<f64>,
    /// Recitation's phrase length in tokens (`None` without training scans).
    pub phrase_len: Option<usize>,
    /// Recitation's least number of training instructions holding a phrase.
    pub phrase_min_count: Option<usize>,
    pub per_item: Vec<ItemGrounding>,
}

/// Everything grounding needs beside the scored text.
pub struct GroundingInputs<'a> {
    /// The references' annotation records (paths, scans, REVERIE targets).
    pub episodes: &'a [Episode],
    pub grouping: Grouping,
    pub objects: &'a ObjectTable,
    /// Phrases of the training instructions by scan, for recitation.
    pub training: Option<&'a TrainingPhrases>,
}

/// Which text of an item is scored as the instruction, against which references.
type Pick = dyn Fn(&TokenizedItem) -> Option<(String, Vec<String>)>;

/// One item's trajectory facts.
struct ItemFacts {
    scan: String,
    path_key: String,
    shown: Shown,
    /// Canonical heads of the item's targets (empty without targets).
    targets: Vec<String>,
}

/// The annotation records of each of `keys` (the references' keys under `grouping`), in
/// file order; an error names the first key without one.
pub(crate) fn records_by_key<'a>(
    keys: &[String],
    episodes: &'a [Episode],
    grouping: Grouping,
) -> Result<Vec<Vec<&'a Episode>>, String> {
    let mut by_key: HashMap<String, Vec<&Episode>> = HashMap::new();
    for ep in episodes {
        by_key
            .entry(ep.reference_key(grouping))
            .or_default()
            .push(ep);
    }
    keys.iter()
        .map(|key| {
            by_key
                .remove(key)
                .ok_or_else(|| format!("item `{key}`: no annotation record (path, scan) for it"))
        })
        .collect()
}

/// Grounding of matched, tokenized items keyed by `keys` (the references' keys). Every key must
/// have an annotation record; it is an error naming the key otherwise.
pub fn grounding(
    keys: &[String],
    items: &[TokenizedItem],
    inputs: &GroundingInputs,
) -> Result<Grounding, String> {
    let vocab = Vocabulary::from_table(inputs.objects);
    let records = records_by_key(keys, inputs.episodes, inputs.grouping)?;
    let mut facts = Vec::with_capacity(keys.len());
    for (key, eps) in keys.iter().zip(records) {
        let ep = eps[0];
        if ep.is_start_only() {
            return Err(format!(
                "item `{key}`: the annotation gives only the start viewpoint (a test split): grounding needs the path"
            ));
        }
        let mut targets = Vec::new();
        for e in eps {
            if let Some(o) = e.obj_id {
                let name = inputs
                    .objects
                    .object_name(&e.scan, e.goal(), &o.to_string())
                    .ok_or_else(|| {
                        format!(
                            "item `{key}`: target object {o} is not listed at its goal viewpoint {} of scan {} in the object table",
                            e.goal(),
                            e.scan
                        )
                    })?;
                targets.extend(vocab.head_of(name));
            }
        }
        facts.push(ItemFacts {
            scan: ep.scan.0.clone(),
            path_key: format!(
                "{}/{}",
                ep.scan,
                ep.path_id
                    .map(|p| p.to_string())
                    .unwrap_or_else(|| key.clone())
            ),
            shown: Shown::of(&vocab, inputs.objects, &ep.scan, &ep.path),
            targets,
        });
    }
    let has_targets = facts.iter().any(|f| !f.targets.is_empty());
    let rows = |pick: &Pick| {
        let mut per_item = Vec::new();
        let mut used = Vec::new();
        for (i, (item, f)) in items.iter().zip(&facts).enumerate() {
            let Some((cand, refs)) = pick(item) else {
                continue;
            };
            let mentions: Vec<ItemMention> = vocab
                .mentions(&cand)
                .into_iter()
                .map(|m| ItemMention {
                    on_path: f.shown.path.contains(&m.head),
                    at_goal: f.shown.goal.contains(&m.head),
                    phrase: m.phrase,
                    head: m.head,
                })
                .collect();
            let recited = inputs
                .training
                .map(|t| t.recited(&f.scan, &cand, &refs))
                .unwrap_or_default();
            let names_target = (!f.targets.is_empty())
                .then(|| mentions.iter().any(|m| f.targets.contains(&m.head)));
            per_item.push(ItemGrounding {
                mentions,
                recited,
                names_target,
            });
            used.push(i);
        }
        let row = summarise(
            &per_item,
            &used,
            &facts,
            inputs.training.is_some(),
            has_targets,
        );
        (row, per_item)
    };
    let (model, per_item) = rows(&|it| Some((it.candidate.clone(), it.references.clone())));
    let (human, _) = rows(&|it| {
        (it.references.len() >= 2).then(|| (it.references[0].clone(), it.references[1..].to_vec()))
    });
    Ok(Grounding {
        model,
        human,
        one_per_path_ceiling: has_targets.then(|| one_per_path_ceiling(&facts)),
        phrase_len: inputs.training.map(TrainingPhrases::phrase_len),
        phrase_min_count: inputs.training.map(TrainingPhrases::min_count),
        per_item,
    })
}

fn share(count: usize, of: usize) -> f64 {
    if of == 0 {
        0.0
    } else {
        count as f64 / of as f64
    }
}

fn summarise(
    per_item: &[ItemGrounding],
    used: &[usize],
    facts: &[ItemFacts],
    with_training: bool,
    has_targets: bool,
) -> GroundingRow {
    let n = per_item.len();
    let mentions: usize = per_item.iter().map(|g| g.mentions.len()).sum();
    let off = |test: &dyn Fn(&ItemMention) -> bool| OffShare {
        per_mention: share(
            per_item
                .iter()
                .flat_map(|g| &g.mentions)
                .filter(|m| test(m))
                .count(),
            mentions,
        ),
        per_instruction: share(
            per_item
                .iter()
                .filter(|g| g.mentions.iter().any(test))
                .count(),
            n,
        ),
    };
    let target = has_targets.then(|| {
        let mut paths: BTreeMap<&str, bool> = BTreeMap::new();
        let mut named = 0;
        let mut items = 0;
        for (g, &i) in per_item.iter().zip(used) {
            if let Some(t) = g.names_target {
                items += 1;
                named += t as usize;
                *paths.entry(facts[i].path_key.as_str()).or_default() |= t;
            }
        }
        TargetNaming {
            per_item: share(named, items),
            per_path: share(paths.values().filter(|&&t| t).count(), paths.len()),
            items,
            paths: paths.len(),
        }
    });
    GroundingRow {
        instructions: n,
        mentions_per_instruction: share(mentions, n),
        off_path: off(&|m| !m.on_path),
        off_goal: off(&|m| !m.at_goal),
        recitation: with_training
            .then(|| share(per_item.iter().filter(|g| !g.recited.is_empty()).count(), n)),
        target,
    }
}

/// Per item, the best one instruction per path can do: name the path's most frequent target.
fn one_per_path_ceiling(facts: &[ItemFacts]) -> f64 {
    let mut by_path: BTreeMap<&str, BTreeMap<&str, usize>> = BTreeMap::new();
    let mut items = 0;
    for f in facts.iter().filter(|f| !f.targets.is_empty()) {
        items += 1;
        let names = by_path.entry(f.path_key.as_str()).or_default();
        let distinct: BTreeSet<&str> = f.targets.iter().map(String::as_str).collect();
        for t in distinct {
            *names.entry(t).or_default() += 1;
        }
    }
    let best: usize = by_path
        .values()
        .map(|names| names.values().copied().max().unwrap_or(0))
        .sum();
    share(best, items)
}

impl TrainingPhrases {
    /// The phrases of training episodes, tokenized as the toolkit tokenizes (one call).
    pub fn from_episodes(n: usize, min_count: usize, episodes: &[Episode]) -> Self {
        let mut scans = Vec::new();
        let mut lines = Vec::new();
        for ep in episodes {
            for text in &ep.instructions {
                scans.push(ep.scan.0.as_str());
                lines.push(crate::protocol::clean_line_breaks(text));
            }
        }
        let tokens = crate::tokenize::tokenize_call(&lines);
        Self::new(
            n,
            min_count,
            scans.into_iter().zip(tokens.iter().map(String::as_str)),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aigen_data::annotations::Dataset;
    use aigen_data::objects::ViewpointObject;

    fn vocab() -> Vocabulary {
        Vocabulary::from_names([
            "pillow",
            "cabinet",
            "shelves",
            "shelf",
            "stair",
            "glass",
            "door",
            "bathroom",
            "sink",
            "trash can",
            "trashcan",
            "night stand",
            "nightstand",
            "window frame",
            "couch",
            "bench",
            "can",
            "picture",
            "top",
        ])
    }

    fn heads(v: &Vocabulary, text: &str) -> Vec<String> {
        v.mentions(text).into_iter().map(|m| m.head).collect()
    }

    #[test]
    fn plurals_become_the_vocabulary_singular() {
        let v = vocab();
        assert_eq!(
            heads(&v, "take the pillows off the shelves"),
            ["pillow", "shelf"]
        );
        assert_eq!(
            heads(&v, "go up the stairs to the benches"),
            ["stair", "bench"]
        );
        // A word that is not a plural of a vocabulary word stays itself ("glass", not "glas").
        assert_eq!(heads(&v, "the glass"), ["glass"]);
    }

    #[test]
    fn adjacent_names_are_one_mention_with_the_last_head() {
        let v = vocab();
        let m = v.mentions("open the glass cabinet near the bathroom sink");
        assert_eq!(m.len(), 2, "{m:?}");
        assert_eq!(
            (m[0].phrase.as_str(), m[0].head.as_str()),
            ("glass cabinet", "cabinet")
        );
        assert_eq!(
            (m[1].phrase.as_str(), m[1].head.as_str()),
            ("bathroom sink", "sink")
        );
        // The longest name wins over its parts: one mention, head `frame`.
        assert_eq!(heads(&v, "clean the window frame"), ["frame"]);
    }

    #[test]
    fn rooms_and_lone_ambiguous_words_are_not_objects() {
        let v = vocab();
        assert!(heads(&v, "walk to the bathroom").is_empty());
        assert_eq!(
            heads(&v, "you can stand at the top of the stairs"),
            ["stair"]
        );
        // Inside a longer name an ambiguous word is a head: `trash can` is the `trashcan`.
        assert_eq!(heads(&v, "empty the trash can"), ["trashcan"]);
        assert_eq!(heads(&v, "dust the night stand"), ["nightstand"]);
        // After another name an ambiguous word is dropped, not the mention.
        assert_eq!(heads(&v, "wipe the bench top"), ["bench"]);
        // Doors are the rooms' structure, like walls.
        assert!(heads(&v, "walk through the door").is_empty());
    }

    #[test]
    fn synonyms_share_a_head() {
        let v = vocab();
        assert_eq!(heads(&v, "sit on the sofa"), ["couch"]);
        assert_eq!(heads(&v, "look at the painting"), ["picture"]);
        assert_eq!(v.head_of("picture"), Some("picture".into()));
        assert_eq!(v.head_of("bathroom"), None);
    }

    fn object(id: &str, name: &str, visible: bool) -> ViewpointObject {
        ViewpointObject {
            obj_id: id.into(),
            name: name.into(),
            views: if visible { vec![(3, None)] } else { vec![] },
        }
    }

    fn table() -> ObjectTable {
        let mut t = ObjectTable::default();
        t.insert(
            "s1_a".into(),
            vec![object("1", "couch", true), object("2", "lamp", false)],
            "test",
        )
        .unwrap();
        t.insert(
            "s1_b".into(),
            vec![object("3", "sink", true), object("4", "picture", true)],
            "test",
        )
        .unwrap();
        t.insert("s2_c".into(), vec![object("5", "pillow", true)], "test")
            .unwrap();
        t
    }

    fn episode(
        scan: &str,
        path: &[&str],
        path_id: u64,
        obj: Option<u64>,
        refs: &[&str],
    ) -> Episode {
        let item_id = match obj {
            Some(o) => format!("{path_id}_{o}"),
            None => path_id.to_string(),
        };
        Episode {
            dataset: if obj.is_some() {
                Dataset::Reverie
            } else {
                Dataset::R2r
            },
            scan: ScanId::from(scan),
            path_id: Some(path_id),
            item_id,
            obj_id: obj,
            path: path.iter().map(|v| ViewpointId::from(*v)).collect(),
            heading_rad: 0.0,
            distance_m: None,
            instructions: refs.iter().map(|r| r.to_string()).collect(),
            instr_ids: vec![],
        }
    }

    #[test]
    fn off_path_and_off_goal_follow_what_the_path_shows() {
        let t = table();
        let eps = [
            episode(
                "s1",
                &["a", "b"],
                7,
                Some(3),
                &["clean the sink", "wash the sink"],
            ),
            episode(
                "s1",
                &["a", "b"],
                7,
                Some(4),
                &["fix the picture", "the picture please"],
            ),
        ];
        let items = [
            // couch: on the path (at a), not at the goal b; pillow: nowhere on this path; lamp:
            // listed at a but not visible, so not shown.
            TokenizedItem::new(
                "pass the couch and bring the pillow",
                vec!["clean the sink", "wash the sink"],
            ),
            TokenizedItem::new(
                "fix the picture by the lamp",
                vec!["fix the picture", "the picture please"],
            ),
        ];
        let keys = ["7_3".to_string(), "7_4".to_string()];
        let g = grounding(
            &keys,
            &items,
            &GroundingInputs {
                episodes: &eps,
                grouping: Grouping::ItemId,
                objects: &t,
                training: None,
            },
        )
        .unwrap();
        assert_eq!(g.model.instructions, 2);
        assert_eq!(g.model.mentions_per_instruction, 2.0);
        // Off the path: pillow and lamp (2 of 4 mentions), in both instructions.
        assert_eq!(
            g.model.off_path,
            OffShare {
                per_mention: 0.5,
                per_instruction: 1.0
            }
        );
        // Off the goal panorama: couch, pillow, lamp.
        assert_eq!(g.model.off_goal.per_mention, 0.75);
        let target = g.model.target.clone().unwrap();
        assert_eq!(
            (target.per_item, target.per_path, target.items, target.paths),
            (0.5, 1.0, 2, 1)
        );
        // Human row: the first reference of each item against the second.
        assert_eq!(g.human.off_path.per_mention, 0.0);
        assert_eq!(g.human.target.clone().unwrap().per_item, 1.0);
        // Two targets with distinct names on one path: one instruction names at most one.
        assert_eq!(g.one_per_path_ceiling, Some(0.5));
        assert_eq!(g.per_item[0].names_target, Some(false));
        assert!(g.recitation_is_none());
    }

    impl Grounding {
        fn recitation_is_none(&self) -> bool {
            self.model.recitation.is_none() && self.human.recitation.is_none()
        }
    }

    #[test]
    fn an_item_without_a_record_is_an_error_naming_it() {
        let t = table();
        let eps = [episode("s1", &["a", "b"], 7, None, &["x", "y"])];
        let err = grounding(
            &["8".to_string()],
            &[TokenizedItem::new("x", vec!["y"])],
            &GroundingInputs {
                episodes: &eps,
                grouping: Grouping::PathId,
                objects: &t,
                training: None,
            },
        )
        .unwrap_err();
        assert!(err.contains("item `8`"), "{err}");
    }

    #[test]
    fn recitation_needs_one_other_scan_and_no_reference() {
        let train = TrainingPhrases::new(
            4,
            2,
            [
                ("s9", "a picture of a man walking on a tightrope"),
                ("s9", "go to the picture of a man"),
                ("s9", "once: bring me the red towel"),
                ("s8", "walk to the kitchen and stop"),
                ("s7", "walk to the kitchen and wait"),
            ],
        );
        let cand = "go to the picture of a man and walk to the kitchen";
        let rec = train.recited("s1", cand, &["bring me the towel".to_string()]);
        let phrases: Vec<&str> = rec.iter().map(|(p, _)| p.as_str()).collect();
        // "walk to the kitchen" belongs to two scans: not a recitation.
        assert!(phrases.contains(&"picture of a man"), "{phrases:?}");
        assert!(
            !phrases.iter().any(|p| p.contains("kitchen")),
            "{phrases:?}"
        );
        // "go to the picture" is held by one instruction only: a rare phrase, not a recited one.
        assert!(!phrases.contains(&"go to the picture"), "{phrases:?}");
        let towel = train.recited("s1", "bring me the red towel", &[]);
        assert!(towel.is_empty(), "{towel:?}");
        assert!(rec.iter().all(|(_, s)| s == "s9"));
        // In the item's own scan it describes that scan; in a reference it is the place's.
        assert!(train.recited("s9", cand, &[]).is_empty());
        let refs = ["the picture of a man is here".to_string()];
        assert!(!train
            .recited("s1", cand, &refs)
            .iter()
            .any(|(p, _)| p == "picture of a man"));
    }
}
