//! The two-stage benchmark speaker's first stage: which object to send a person to.
//!
//! In the benchmark setting the speaker is not told the target; it sees what a detector gives.
//! The chooser scores each distinct name visible in the final panorama from four things a
//! detector reports (the name, the smallest heading offset in 30° view columns between a view
//! showing it and the final heading, its box size as a rank within the panorama, how many views
//! show it) with counts taken on a training file (naive Bayes, add-one smoothing: nothing is
//! fitted to an evaluation split), and the known-goal speaker then writes the instruction for
//! the chosen name. A model directory holding `two_stage.json` (`{"speaker": DIR}`, relative to
//! it) and `chooser.json` is such a speaker; `aigen generate` loads it like any other.

use crate::conditioning::{where_seen, Conditioning};
use crate::error::{InferError, Result};
use aigen_data::objects::{display_name, ObjectSource, ObjectTable};
use aigen_data::{ScanId, ViewpointId};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The file of a two-stage model directory that names its speaker.
pub const TWO_STAGE: &str = "two_stage.json";
/// The chooser's counts.
pub const CHOOSER: &str = "chooser.json";

/// `two_stage.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TwoStage {
    /// The known-goal speaker's model directory, relative to the two-stage directory.
    pub speaker: String,
}

/// A name the final panorama shows, as a detector reports it.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub name: String,
    /// Smallest offset (0..=6 view columns) from the final heading.
    pub offset: usize,
    /// Rank of its largest box among the panorama's names (0 = largest), capped at 5.
    pub area_rank: usize,
    /// Views showing it, in bins of three, capped at 4.
    pub views_bin: usize,
}

const OFFSETS: usize = 7;
const AREA_RANKS: usize = 6;
const VIEW_BINS: usize = 5;

/// Counts of the training file: per name, `[times it was the target, times it was shown]`;
/// per feature value, `[target candidates, other candidates]`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Chooser {
    pub names: BTreeMap<String, [u64; 2]>,
    pub offset: [[u64; OFFSETS]; 2],
    pub area_rank: [[u64; AREA_RANKS]; 2],
    pub views_bin: [[u64; VIEW_BINS]; 2],
    /// Training items counted (their target among the final panorama's names).
    pub items: u64,
}

/// The final panorama's visible names with their features, sorted by name.
pub fn candidates(
    objects: &ObjectTable,
    scan: &ScanId,
    goal: &ViewpointId,
    heading_bin: usize,
) -> Vec<Candidate> {
    let mut by_name: BTreeMap<String, (usize, f64, usize)> = BTreeMap::new();
    for o in objects.panorama_objects(scan, goal) {
        let (near, area) = where_seen(o, heading_bin);
        let e = by_name
            .entry(display_name(&o.name))
            .or_insert((OFFSETS - 1, 0.0, 0));
        e.0 = e.0.min(near);
        e.1 = e.1.max(area);
        e.2 = e.2.max(o.views.len());
    }
    let mut by_area: Vec<(&String, f64)> = by_name.iter().map(|(n, f)| (n, f.1)).collect();
    by_area.sort_by(|a, b| b.1.total_cmp(&a.1).then_with(|| a.0.cmp(b.0)));
    let rank: BTreeMap<&String, usize> = by_area
        .iter()
        .enumerate()
        .map(|(r, (n, _))| (*n, r.min(AREA_RANKS - 1)))
        .collect();
    by_name
        .iter()
        .map(|(n, f)| Candidate {
            name: n.clone(),
            offset: f.0.min(OFFSETS - 1),
            area_rank: rank[n],
            views_bin: (f.2 / 3).min(VIEW_BINS - 1),
        })
        .collect()
}

impl Chooser {
    /// Adds one training item: its final panorama's names and its target's name. An item
    /// whose target is not among them teaches nothing about choosing and is not counted.
    pub fn count(&mut self, cands: &[Candidate], target: &str) {
        if !cands.iter().any(|c| c.name == target) {
            return;
        }
        self.items += 1;
        for c in cands {
            let k = usize::from(c.name != target);
            let e = self.names.entry(c.name.clone()).or_default();
            e[1] += 1;
            e[0] += u64::from(k == 0);
            self.offset[k][c.offset] += 1;
            self.area_rank[k][c.area_rank] += 1;
            self.views_bin[k][c.views_bin] += 1;
        }
    }

    /// Log-odds that a candidate is the target.
    pub fn score(&self, c: &Candidate) -> f64 {
        let [t, all] = self.names.get(&c.name).copied().unwrap_or([0, 0]);
        ((t as f64 + 1.0) / ((all - t) as f64 + 1.0)).ln()
            + feature(&self.offset, c.offset)
            + feature(&self.area_rank, c.area_rank)
            + feature(&self.views_bin, c.views_bin)
    }

    /// The best-scoring name (ties: the first by name), or `None` for an empty panorama.
    pub fn choose(&self, cands: &[Candidate]) -> Option<String> {
        let mut best: Option<(&Candidate, f64)> = None;
        for c in cands {
            let s = self.score(c);
            if best.is_none_or(|(_, b)| s > b) {
                best = Some((c, s));
            }
        }
        best.map(|(c, _)| c.name.clone())
    }

    pub fn load(path: &Path) -> Result<Chooser> {
        let text = std::fs::read_to_string(path).map_err(|e| InferError::ModelDir {
            path: path.to_owned(),
            message: format!("cannot read: {e}"),
        })?;
        serde_json::from_str(&text).map_err(|e| InferError::ModelDir {
            path: path.to_owned(),
            message: format!("not a chooser file: {e}"),
        })
    }
}

/// A feature value's log-likelihood ratio, target against other candidates (add-one).
fn feature<const N: usize>(table: &[[u64; N]; 2], v: usize) -> f64 {
    let p = |row: &[u64; N]| (row[v] as f64 + 1.0) / (row.iter().sum::<u64>() as f64 + N as f64);
    p(&table[0]).ln() - p(&table[1]).ln()
}

/// The final heading's view column of a trajectory, as the prompt's object order uses it.
pub fn final_heading_bin(
    conditioning: &mut Conditioning,
    scan: &ScanId,
    path: &[ViewpointId],
    heading: f64,
    context: &str,
) -> Result<usize> {
    let graph = conditioning.graphs.get(scan, context)?;
    let views = aigen_data::trajectory::trajectory_views(graph, path, heading, context)?;
    Ok(views.steps.last().map(|s| s.view_index % 12).unwrap_or(0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cand(name: &str, offset: usize, area_rank: usize) -> Candidate {
        Candidate {
            name: name.into(),
            offset,
            area_rank,
            views_bin: 0,
        }
    }

    #[test]
    fn counts_decide_the_choice() {
        let mut c = Chooser::default();
        // "towel" is the target whenever it is shown; "wall art" never is.
        for _ in 0..5 {
            c.count(&[cand("towel", 3, 2), cand("wall art", 0, 0)], "towel");
        }
        // An item whose target is not shown is not counted.
        c.count(&[cand("towel", 0, 0)], "lamp");
        assert_eq!(c.items, 5);
        assert_eq!(c.names["towel"], [5, 5]);
        assert_eq!(c.names["wall art"], [0, 5]);
        let pick = c.choose(&[cand("wall art", 0, 0), cand("towel", 3, 2)]);
        assert_eq!(pick.as_deref(), Some("towel"));
        assert_eq!(c.choose(&[]), None);
        let json = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<Chooser>(&json).unwrap(), c);
    }
}
