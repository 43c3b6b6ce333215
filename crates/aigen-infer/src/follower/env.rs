//! The follower's world without a simulator: the connectivity graphs say where the agent can
//! go, the object boxes what it sees in each direction, and the shortest paths what the
//! teacher would do. Everything a decision needs is precomputed per viewpoint once, with the
//! object names already tokenized, so a training step only gathers it.
//!
//! Conventions (formats.md §4): a neighbour's direction is the heading and elevation of the line
//! between the two camera positions; its view is the one of the 36 whose centre is nearest; the
//! names seen towards it are those of the objects visible in that view's heading column (the
//! three elevations), because a target may sit above or below the line of travel. The STOP
//! choice sees the whole panorama. REVERIE lists objects within 3 m of a viewpoint, so this is
//! what the agent sees nearby, not beyond.

use aigen_data::features::FeatureStore;
use aigen_data::objects::{display_name, ObjectSource, ObjectTable, VIEWS};
use aigen_data::trajectory::{view_angles, view_index};
use aigen_data::{DataError, NavGraph};
use aigen_model::tokenize::TextTokenizer;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;

/// A navigable neighbour seen from a viewpoint.
#[derive(Clone, Debug)]
pub struct Candidate {
    pub node: usize,
    /// Absolute heading (clockwise from +y) and elevation of the move, radians.
    pub heading: f64,
    pub elevation: f64,
    pub distance_m: f64,
    /// The view (0..36) nearest to the move's direction.
    pub view: usize,
    /// Token ids of the distinct object names visible in the view's heading column.
    pub names: Vec<i64>,
    /// Their words ([`Words`] ids, sorted, distinct).
    pub words: Vec<u32>,
}

/// An object visible from a viewpoint (a grounding choice).
#[derive(Clone, Debug)]
pub struct SeenObject {
    pub obj_id: String,
    /// Centre of the first view it is visible in.
    pub heading: f64,
    pub elevation: f64,
    pub names: Vec<i64>,
    pub words: Vec<u32>,
}

/// Everything the follower sees at one viewpoint.
#[derive(Clone, Debug, Default)]
pub struct Viewpoint {
    pub candidates: Vec<Candidate>,
    /// Token ids of every distinct object name visible in the panorama (the STOP choice).
    pub panorama: Vec<i64>,
    pub panorama_words: Vec<u32>,
    pub objects: Vec<SeenObject>,
}

pub struct ScanEnv {
    pub graph: NavGraph,
    pub viewpoints: Vec<Viewpoint>,
}

pub struct NavEnv {
    pub scans: BTreeMap<String, ScanEnv>,
    pub features: Option<Box<dyn FeatureStore>>,
    /// The words of every object name, for matching instructions against what is seen.
    pub words: Words,
    /// Whether an object table was given (else every viewpoint lists no objects).
    pub with_objects: bool,
}

/// Object-name words by id. Words are lower-cased alphanumeric runs with a plural `s`
/// dropped, on both sides of a match, so "chairs" in an instruction finds a `chair`.
#[derive(Default)]
pub struct Words {
    ids: HashMap<String, u32>,
}

/// The normalised words of a text.
pub fn words_of(text: &str) -> impl Iterator<Item = String> + '_ {
    text.split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .map(|w| {
            let w = w.to_lowercase();
            match w.strip_suffix('s') {
                Some(stem) if stem.len() >= 3 && !stem.ends_with('s') => stem.to_owned(),
                _ => w,
            }
        })
}

impl Words {
    fn add<'a>(&mut self, names: impl IntoIterator<Item = &'a str>) -> Vec<u32> {
        let mut out: Vec<u32> = Vec::new();
        for name in names {
            for w in words_of(&display_name(name)) {
                let n = self.ids.len() as u32;
                out.push(*self.ids.entry(w).or_insert(n));
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    /// The ids of a text's words that are object-name words (sorted, distinct).
    pub fn lookup(&self, text: &str) -> Vec<u32> {
        let mut out: Vec<u32> = words_of(text)
            .filter_map(|w| self.ids.get(&w).copied())
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }
}

/// How many ids two sorted distinct lists share.
pub fn shared(a: &[u32], b: &[u32]) -> usize {
    let (mut i, mut j, mut n) = (0, 0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                n += 1;
                i += 1;
                j += 1;
            }
        }
    }
    n
}

/// A match count as a feature: `min(n, 3) / 3`.
pub fn match_feature(n: usize) -> f32 {
    n.min(3) as f32 / 3.0
}

/// Token ids of names, each encoded once (lower-cased words, as the follower reads text).
pub struct NameTokens<'t> {
    tokenizer: &'t TextTokenizer,
    cache: HashMap<String, Vec<i64>>,
}

impl<'t> NameTokens<'t> {
    pub fn new(tokenizer: &'t TextTokenizer) -> Self {
        NameTokens {
            tokenizer,
            cache: HashMap::new(),
        }
    }

    /// The concatenated tokens of the distinct names (sorted, so file order never matters).
    pub fn bag<'a>(&mut self, names: impl IntoIterator<Item = &'a str>) -> crate::Result<Vec<i64>> {
        let distinct: BTreeSet<String> = names
            .into_iter()
            .map(|n| display_name(n).to_lowercase())
            .collect();
        let mut out = Vec::new();
        for name in distinct {
            out.extend_from_slice(self.one(&name)?);
        }
        Ok(out)
    }

    fn one(&mut self, name: &str) -> crate::Result<&[i64]> {
        if !self.cache.contains_key(name) {
            let ids = self.tokenizer.encode(&format!(" {name}"))?;
            self.cache.insert(name.to_owned(), ids);
        }
        Ok(&self.cache[name])
    }
}

impl NavEnv {
    /// Precomputes every viewpoint of `graphs`.
    pub fn build(
        graphs: Vec<NavGraph>,
        objects: Option<&ObjectTable>,
        tokenizer: &TextTokenizer,
        features: Option<Box<dyn FeatureStore>>,
    ) -> crate::Result<NavEnv> {
        let mut names = NameTokens::new(tokenizer);
        let mut words = Words::default();
        let mut scans = BTreeMap::new();
        for graph in graphs {
            let mut viewpoints = Vec::with_capacity(graph.len());
            for (i, node) in graph.nodes().iter().enumerate() {
                let seen = objects.map(|o| o.viewpoint_objects(&graph.scan, &node.id));
                let seen = seen.unwrap_or(&[]);
                let in_views = |views: &[usize]| {
                    seen.iter()
                        .filter(|o| views.iter().any(|&v| o.visible_in(v)))
                        .map(|o| o.name.as_str())
                        .collect::<Vec<_>>()
                };
                let mut candidates = Vec::new();
                for &(n, d) in graph.neighbours(i) {
                    let (heading, elevation) = graph.heading_elevation(i, n);
                    let view = view_index(heading, elevation);
                    let column = [view % 12, 12 + view % 12, 24 + view % 12];
                    candidates.push(Candidate {
                        node: n,
                        heading,
                        elevation,
                        distance_m: d,
                        view,
                        names: names.bag(in_views(&column))?,
                        words: words.add(in_views(&column)),
                    });
                }
                let visible = || {
                    seen.iter()
                        .filter(|o| !o.views.is_empty())
                        .map(|o| o.name.as_str())
                };
                let panorama = names.bag(visible())?;
                let panorama_words = words.add(visible());
                let mut objs = Vec::new();
                for o in seen.iter().filter(|o| !o.views.is_empty()) {
                    let first = o.views.iter().map(|&(v, _)| v).min().unwrap_or(0);
                    let (heading, elevation) = view_angles(first.min(VIEWS - 1));
                    objs.push(SeenObject {
                        obj_id: o.obj_id.clone(),
                        heading,
                        elevation,
                        names: names.bag([o.name.as_str()])?,
                        words: words.add([o.name.as_str()]),
                    });
                }
                viewpoints.push(Viewpoint {
                    candidates,
                    panorama,
                    panorama_words,
                    objects: objs,
                });
            }
            scans.insert(graph.scan.0.clone(), ScanEnv { graph, viewpoints });
        }
        Ok(NavEnv {
            scans,
            features,
            words,
            with_objects: objects.is_some(),
        })
    }

    pub fn scan(&self, scan: &str, context: &str) -> crate::Result<&ScanEnv> {
        self.scans.get(scan).ok_or_else(|| {
            DataError::UnknownScan {
                scan: scan.to_owned(),
                context: context.to_owned(),
            }
            .into()
        })
    }

    /// The teacher's choice at `node` for `goal`: `None` = STOP (at the goal), else the next
    /// viewpoint of a shortest path. An unreachable goal is an error naming the item.
    pub fn next_hop(
        &self,
        scan: &str,
        node: usize,
        goal: usize,
        context: &str,
    ) -> crate::Result<Option<usize>> {
        if node == goal {
            return Ok(None);
        }
        let s = self.scan(scan, context)?;
        match s.graph.shortest_path(node, goal) {
            Some(p) => Ok(Some(p[1])),
            None => Err(crate::InferError::Input(format!(
                "{context}: goal `{}` is not reachable from `{}` in scan `{scan}`",
                s.graph.nodes()[goal].id,
                s.graph.nodes()[node].id
            ))),
        }
    }
}

/// The features of a direction relative to the agent's heading, with its two match counts
/// (see [`aigen_model::follower::ANGLE_FEATURES`]).
pub fn angle_features(
    agent_heading: f64,
    heading: f64,
    elevation: f64,
    distance_m: f64,
    matches: [usize; 2],
) -> [f32; 8] {
    let dh = heading - agent_heading;
    [
        dh.sin() as f32,
        dh.cos() as f32,
        elevation.sin() as f32,
        elevation.cos() as f32,
        (distance_m / 5.0) as f32,
        0.0,
        match_feature(matches[0]),
        match_feature(matches[1]),
    ]
}

/// The STOP choice's features: its flag and how many panorama words the instruction uses.
pub fn stop_features(panorama_matches: usize) -> [f32; 8] {
    [
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        1.0,
        match_feature(panorama_matches),
        0.0,
    ]
}

/// Loads the named scans' graphs from a connectivity directory.
pub fn load_graphs(dir: &Path, scans: &BTreeSet<String>) -> crate::Result<Vec<NavGraph>> {
    scans
        .iter()
        .map(|s| Ok(NavGraph::load(dir, &aigen_data::ScanId(s.clone()))?))
        .collect()
}
