//! Navigation metrics: how well an agent's trajectories follow R2R or REVERIE instructions.
//!
//! R2R, as the Matterport3DSimulator evaluation (`tasks/R2R/eval.py`) defines it, with
//! `d` the geodesic (shortest-path) distance over the navigation graph:
//! - TL: metres travelled, the sum of `d` between consecutive trajectory viewpoints;
//! - NE: `d(final, goal)`; SR: NE < 3 m; OSR: `min over visited v of d(v, goal)` < 3 m;
//! - SPL: `SR · d(start, goal) / max(TL, d(start, goal))`;
//! - nDTW and SDTW (Ilharco et al. 2019, VLN-DUET's `cal_dtw`): see [`dtw`]; the walked path is
//!   taken with consecutive repeats collapsed (an R2R agent turning in place has not moved), so
//!   both result formats give the same number for the same walk.
//!
//! REVERIE, as VLN-DUET's `reverie/env.py` defines it, with the goal set = the viewpoints from
//! which the target object is visible in some view (REVERIE's `obj2vps`):
//! - SR: final viewpoint in the goal set; OSR: some visited viewpoint in the goal set;
//! - SPL: `SR · L / max(TL, L, 0.01)` where `L` is the length of the annotated path (not the
//!   distance to the nearest goal viewpoint);
//! - RGS: `pred_objid` equals the target at a successful stop; RGSPL: `RGS · L / max(TL, L, 0.01)`.
//!   DUET compares the ids without the success condition; the two agree whenever the agent
//!   grounds an object visible where it stopped, and [`NavSummary::rgs_without_success`] counts
//!   the items where they do not.
//!
//! Rates are fractions (0-1; papers print them ×100). Means are taken over instructions in the
//! order of the result file, with numpy's summation order, as the references do.
//!
//! Every trajectory must start at the episode's start, and consecutive viewpoints must be equal
//! or joined by an edge: a trajectory that teleports is an error naming the item, not a score.

pub mod dtw;
pub mod predictions;

pub use predictions::{load_predictions, predictions_from_value, Prediction, TrajectoryIndex};

use crate::numpy;
use aigen_data::{DataError, Dataset, Episode, GraphSet, InstrId, NavGraph, ViewpointId};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// Success radius of R2R (`error_margin`) and the DTW threshold `d_th`.
pub const SUCCESS_THRESHOLD_M: f64 = 3.0;
/// DUET's floor on the SPL denominator of REVERIE.
pub const REVERIE_MIN_LENGTH_M: f64 = 0.01;

/// REVERIE's `obj2vps`: `(scan, objId)` -> viewpoints where the object is visible, as
/// [`aigen_data::objects::ObjectTable::object_viewpoints`] builds it.
pub type ObjectViewpoints = BTreeMap<(String, String), Vec<ViewpointId>>;

pub type Result<T, E = NavError> = std::result::Result<T, E>;

/// What can go wrong evaluating trajectories; every variant names the file, the item and the
/// field.
#[derive(Debug, thiserror::Error)]
pub enum NavError {
    #[error(transparent)]
    Data(#[from] DataError),
    /// A result record is readable JSON with a missing or wrong field.
    #[error("{}: record {record}: field `{field}`: {message}", path.display())]
    Prediction {
        path: PathBuf,
        record: String,
        field: String,
        message: String,
    },
    /// A trajectory that cannot be scored: unknown viewpoint, wrong start, a teleport.
    #[error("{}: record {instr_id}: field `{field}`: {message}", path.display())]
    Trajectory {
        path: PathBuf,
        instr_id: String,
        field: String,
        message: String,
    },
    #[error("{}: field `instr_id`: {} id(s) are not instructions of {}: {}", path.display(), ids.len(), split.display(), show(ids))]
    UnknownInstructions {
        path: PathBuf,
        split: PathBuf,
        ids: Vec<String>,
    },
    #[error("{}: {} of {total} instruction id(s) of {} have no trajectory: {}", path.display(), ids.len(), split.display(), show(ids))]
    MissingInstructions {
        path: PathBuf,
        split: PathBuf,
        total: usize,
        ids: Vec<String>,
    },
    /// An annotation item that cannot be a reference (a test split, an invisible target).
    #[error("{}: record {item}: field `{field}`: {message}", path.display())]
    Episode {
        path: PathBuf,
        item: String,
        field: String,
        message: String,
    },
    #[error("{}: {message}", path.display())]
    Split { path: PathBuf, message: String },
}

fn show(ids: &[String]) -> String {
    let head: Vec<&str> = ids.iter().take(10).map(String::as_str).collect();
    if ids.len() > 10 {
        format!("{} and {} more", head.join(", "), ids.len() - 10)
    } else {
        head.join(", ")
    }
}

/// The scores of one instruction. Optional fields belong to one dataset only.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct NavItem {
    pub instr_id: String,
    pub scan: String,
    /// TL, metres.
    #[serde(rename = "TL")]
    pub trajectory_length_m: f64,
    /// NE, metres (R2R).
    #[serde(rename = "NE", skip_serializing_if = "Option::is_none")]
    pub navigation_error_m: Option<f64>,
    /// Distance from the nearest visited viewpoint to the goal, metres (R2R).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oracle_error_m: Option<f64>,
    pub success: bool,
    pub oracle_success: bool,
    #[serde(rename = "SPL")]
    pub spl: f64,
    /// SPL's reference length: `d(start, goal)` on R2R, the annotated path's length on REVERIE.
    pub reference_length_m: f64,
    #[serde(rename = "nDTW", skip_serializing_if = "Option::is_none")]
    pub ndtw: Option<f64>,
    #[serde(rename = "SDTW", skip_serializing_if = "Option::is_none")]
    pub sdtw: Option<f64>,
    #[serde(rename = "RGS", skip_serializing_if = "Option::is_none")]
    pub rgs: Option<bool>,
    #[serde(rename = "RGSPL", skip_serializing_if = "Option::is_none")]
    pub rgspl: Option<f64>,
    /// Number of viewpoints written (repeats included) minus one.
    pub steps: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pred_objid: Option<String>,
    /// The REVERIE target object.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_obj_id: Option<String>,
}

/// Means over all instructions. Optional fields belong to one dataset only.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct NavSummary {
    #[serde(serialize_with = "dataset_name")]
    pub dataset: Dataset,
    pub items: usize,
    #[serde(rename = "TL")]
    pub trajectory_length_m: f64,
    #[serde(rename = "NE", skip_serializing_if = "Option::is_none")]
    pub navigation_error_m: Option<f64>,
    #[serde(rename = "SR")]
    pub success_rate: f64,
    #[serde(rename = "OSR")]
    pub oracle_success_rate: f64,
    #[serde(rename = "SPL")]
    pub spl: f64,
    #[serde(rename = "nDTW", skip_serializing_if = "Option::is_none")]
    pub ndtw: Option<f64>,
    #[serde(rename = "SDTW", skip_serializing_if = "Option::is_none")]
    pub sdtw: Option<f64>,
    #[serde(rename = "RGS", skip_serializing_if = "Option::is_none")]
    pub rgs: Option<f64>,
    #[serde(rename = "RGSPL", skip_serializing_if = "Option::is_none")]
    pub rgspl: Option<f64>,
    /// REVERIE: items with the right `pred_objid` but an unsuccessful stop (RGS 0 here, 1 in
    /// DUET's evaluator).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rgs_without_success: Option<usize>,
    /// REVERIE: items without a `pred_objid` (they score RGS 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub without_pred_objid: Option<usize>,
}

fn dataset_name<S: serde::Serializer>(d: &Dataset, s: S) -> std::result::Result<S::Ok, S::Error> {
    s.serialize_str(d.name())
}

/// How a metric is shown.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unit {
    Metres,
    /// A fraction in 0..=1.
    Rate,
}

impl NavSummary {
    /// The dataset's metrics in the order papers print them, with their names as spelled there.
    pub fn metrics(&self) -> Vec<(&'static str, f64, Unit)> {
        let mut out = vec![("TL", self.trajectory_length_m, Unit::Metres)];
        if let Some(ne) = self.navigation_error_m {
            out.push(("NE", ne, Unit::Metres));
        }
        out.push(("SR", self.success_rate, Unit::Rate));
        out.push(("OSR", self.oracle_success_rate, Unit::Rate));
        out.push(("SPL", self.spl, Unit::Rate));
        for (name, v) in [
            ("nDTW", self.ndtw),
            ("SDTW", self.sdtw),
            ("RGS", self.rgs),
            ("RGSPL", self.rgspl),
        ] {
            if let Some(v) = v {
                out.push((name, v, Unit::Rate));
            }
        }
        out
    }
}

impl NavItem {
    /// The same metrics as [`NavSummary::metrics`], for this item (successes as 0 or 1).
    pub fn metrics(&self) -> Vec<(&'static str, f64, Unit)> {
        let rate = |b: bool| if b { 1.0 } else { 0.0 };
        let mut out = vec![("TL", self.trajectory_length_m, Unit::Metres)];
        if let Some(ne) = self.navigation_error_m {
            out.push(("NE", ne, Unit::Metres));
        }
        out.push(("SR", rate(self.success), Unit::Rate));
        out.push(("OSR", rate(self.oracle_success), Unit::Rate));
        out.push(("SPL", self.spl, Unit::Rate));
        for (name, v) in [
            ("nDTW", self.ndtw),
            ("SDTW", self.sdtw),
            ("RGS", self.rgs.map(rate)),
            ("RGSPL", self.rgspl),
        ] {
            if let Some(v) = v {
                out.push((name, v, Unit::Rate));
            }
        }
        out
    }
}

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct NavReport {
    pub summary: NavSummary,
    /// One entry per prediction, in the result file's order.
    pub per_item: Vec<NavItem>,
}

/// The JSON report of `aigen nav-eval --json` (and `aigen.nav.evaluate` in Python), fields in
/// this order: the split and predictions as named by the caller, the summary, and the items
/// when asked for.
#[derive(Clone, Debug, serde::Serialize)]
pub struct NavJsonReport<'a> {
    pub split: String,
    pub predictions: String,
    pub summary: &'a NavSummary,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub per_item: Option<&'a [NavItem]>,
}

/// A split ready to score result files against: episodes indexed by instruction id, REVERIE
/// targets resolved to their goal viewpoints.
pub struct NavEvaluator<'a> {
    split: PathBuf,
    dataset: Dataset,
    episodes: &'a [Episode],
    /// Instruction id -> episode index, and all ids in split order (for the missing list).
    by_instr: HashMap<&'a InstrId, usize>,
    order: Vec<&'a InstrId>,
    /// REVERIE: goal viewpoints of each episode.
    goals: Vec<Vec<ViewpointId>>,
}

impl<'a> NavEvaluator<'a> {
    /// Checks the split: one dataset, ground truth present (not a test split), and on REVERIE a
    /// target visible from at least one viewpoint (`objects` is required there).
    pub fn new(
        split: &Path,
        episodes: &'a [Episode],
        objects: Option<&ObjectViewpoints>,
    ) -> Result<Self> {
        let split_err = |message: String| NavError::Split {
            path: split.to_owned(),
            message,
        };
        let episode_err = |e: &Episode, field: &str, message: String| NavError::Episode {
            path: split.to_owned(),
            item: e.item_id.clone(),
            field: field.to_owned(),
            message,
        };
        let first = episodes
            .first()
            .ok_or_else(|| split_err("no episodes".into()))?;
        let dataset = first.dataset;
        let mut by_instr = HashMap::new();
        let mut order = Vec::new();
        let mut goals = Vec::with_capacity(episodes.len());
        for (i, e) in episodes.iter().enumerate() {
            if e.dataset != dataset {
                return Err(split_err(format!(
                    "mixes {} and {} records (record {} is {})",
                    dataset.name(),
                    e.dataset.name(),
                    e.item_id,
                    e.dataset.name()
                )));
            }
            match dataset {
                Dataset::R2r => {
                    if e.is_start_only() {
                        return Err(episode_err(
                            e,
                            "path",
                            "only a start viewpoint: no ground truth to score against (a test split?)"
                                .into(),
                        ));
                    }
                    goals.push(Vec::new());
                }
                Dataset::Reverie => {
                    let obj = e.obj_id.ok_or_else(|| {
                        episode_err(
                            e,
                            "objId",
                            "missing: no target to score against (a test split?)".into(),
                        )
                    })?;
                    let objects = objects.ok_or_else(|| {
                        split_err(
                            "REVERIE scores need the object visibility (REVERIE BBoxes.json)"
                                .into(),
                        )
                    })?;
                    let vps = objects
                        .get(&(e.scan.0.clone(), obj.to_string()))
                        .filter(|v| !v.is_empty())
                        .ok_or_else(|| {
                            episode_err(
                                e,
                                "objId",
                                format!(
                                    "object {obj} is visible from no viewpoint of scan `{}` in the boxes",
                                    e.scan
                                ),
                            )
                        })?;
                    goals.push(vps.clone());
                }
            }
            for id in &e.instr_ids {
                if by_instr.insert(id, i).is_some() {
                    return Err(episode_err(
                        e,
                        "instructions",
                        format!("instruction id `{id}` is built twice"),
                    ));
                }
                order.push(id);
            }
        }
        Ok(NavEvaluator {
            split: split.to_owned(),
            dataset,
            episodes,
            by_instr,
            order,
            goals,
        })
    }

    pub fn dataset(&self) -> Dataset {
        self.dataset
    }

    /// Number of instructions a result file must cover.
    pub fn instruction_count(&self) -> usize {
        self.order.len()
    }

    /// Scores a result file: every instruction of the split exactly once, no other ids.
    /// `source` is the result file's path, for errors.
    pub fn evaluate(
        &self,
        source: &Path,
        predictions: &[Prediction],
        graphs: &mut GraphSet,
    ) -> Result<NavReport> {
        let unknown: Vec<String> = predictions
            .iter()
            .filter(|p| !self.by_instr.contains_key(&p.instr_id))
            .map(|p| p.instr_id.0.clone())
            .collect();
        if !unknown.is_empty() {
            return Err(NavError::UnknownInstructions {
                path: source.to_owned(),
                split: self.split.clone(),
                ids: unknown,
            });
        }
        let given: std::collections::HashSet<&InstrId> =
            predictions.iter().map(|p| &p.instr_id).collect();
        let missing: Vec<String> = self
            .order
            .iter()
            .filter(|id| !given.contains(**id))
            .map(|id| id.0.clone())
            .collect();
        if !missing.is_empty() {
            return Err(NavError::MissingInstructions {
                path: source.to_owned(),
                split: self.split.clone(),
                total: self.order.len(),
                ids: missing,
            });
        }
        if given.len() != predictions.len() {
            // predictions_from_value rejects duplicates; a caller-built list may not.
            return Err(NavError::Prediction {
                path: source.to_owned(),
                record: "<file>".into(),
                field: "instr_id".into(),
                message: "duplicate instruction ids".into(),
            });
        }
        let mut per_item = Vec::with_capacity(predictions.len());
        for p in predictions {
            let e = self.by_instr[&p.instr_id];
            let episode = &self.episodes[e];
            let graph = graphs.get(
                &episode.scan,
                &format!("{} record {}", self.split.display(), episode.item_id),
            )?;
            let walk = Walk::resolve(source, p, episode, graph)?;
            let reference = graph.resolve(
                &episode.path,
                &format!("{} record {} path", self.split.display(), episode.item_id),
            )?;
            per_item.push(match self.dataset {
                Dataset::R2r => self.score_r2r(p, episode, graph, &walk, &reference)?,
                Dataset::Reverie => {
                    self.score_reverie(p, episode, graph, &walk, &reference, &self.goals[e])?
                }
            });
        }
        Ok(NavReport {
            summary: self.summarise(&per_item),
            per_item,
        })
    }

    fn unreachable(&self, episode: &Episode, what: &str) -> NavError {
        NavError::Episode {
            path: self.split.clone(),
            item: episode.item_id.clone(),
            field: "path".into(),
            message: format!("{what} is not reachable from the start over the graph"),
        }
    }

    fn score_r2r(
        &self,
        p: &Prediction,
        episode: &Episode,
        graph: &NavGraph,
        walk: &Walk,
        reference: &[usize],
    ) -> Result<NavItem> {
        let (start, goal) = (reference[0], reference[reference.len() - 1]);
        let shortest = graph.distance(start, goal);
        if !shortest.is_finite() {
            return Err(self.unreachable(episode, "the goal"));
        }
        // The official evaluation sums left to right in a Python loop.
        let mut length = 0.0;
        for w in walk.nodes.windows(2) {
            length += graph.distance(w[0], w[1]);
        }
        let final_node = walk.nodes[walk.nodes.len() - 1];
        let error = graph.distance(final_node, goal);
        let oracle_error = walk
            .nodes
            .iter()
            .map(|&v| graph.distance(v, goal))
            .fold(f64::INFINITY, f64::min);
        let success = error < SUCCESS_THRESHOLD_M;
        let denominator = length.max(shortest);
        let spl = match (success, denominator > 0.0) {
            (false, _) => 0.0,
            (true, true) => shortest / denominator,
            // Start = goal and no move: a perfect episode (the reference divides 0 by 0).
            (true, false) => 1.0,
        };
        let path = collapse_repeats(&walk.nodes);
        let cost = dtw::dtw(&path, reference, |a, b| graph.distance(a, b));
        let ndtw = dtw::normalized_dtw(cost, reference.len(), SUCCESS_THRESHOLD_M);
        Ok(NavItem {
            instr_id: p.instr_id.0.clone(),
            scan: episode.scan.0.clone(),
            trajectory_length_m: length,
            navigation_error_m: Some(error),
            oracle_error_m: Some(oracle_error),
            success,
            oracle_success: oracle_error < SUCCESS_THRESHOLD_M,
            spl,
            reference_length_m: shortest,
            ndtw: Some(ndtw),
            sdtw: Some(if success { ndtw } else { 0.0 }),
            rgs: None,
            rgspl: None,
            steps: walk.nodes.len() - 1,
            pred_objid: None,
            target_obj_id: None,
        })
    }

    fn score_reverie(
        &self,
        p: &Prediction,
        episode: &Episode,
        graph: &NavGraph,
        walk: &Walk,
        reference: &[usize],
        goals: &[ViewpointId],
    ) -> Result<NavItem> {
        // DUET sums with np.sum over the consecutive distances.
        let legs = |nodes: &[usize]| -> Vec<f64> {
            nodes
                .windows(2)
                .map(|w| graph.distance(w[0], w[1]))
                .collect()
        };
        let length = numpy::sum(&legs(&walk.nodes));
        let annotated = numpy::sum(&legs(reference));
        if !annotated.is_finite() {
            return Err(self.unreachable(episode, "a viewpoint of the annotated path"));
        }
        let in_goals = |v: &ViewpointId| goals.binary_search(v).is_ok();
        let final_vp = &p.viewpoints[p.viewpoints.len() - 1];
        let success = in_goals(final_vp);
        let oracle_success = p.viewpoints.iter().any(in_goals);
        let weight = annotated / length.max(annotated).max(REVERIE_MIN_LENGTH_M);
        let target = episode.obj_id.map(|o| o.to_string());
        let grounded = p.pred_objid.is_some() && p.pred_objid == target;
        let rgs = success && grounded;
        Ok(NavItem {
            instr_id: p.instr_id.0.clone(),
            scan: episode.scan.0.clone(),
            trajectory_length_m: length,
            navigation_error_m: None,
            oracle_error_m: None,
            success,
            oracle_success,
            spl: if success { weight } else { 0.0 },
            reference_length_m: annotated,
            ndtw: None,
            sdtw: None,
            rgs: Some(rgs),
            rgspl: Some(if rgs { weight } else { 0.0 }),
            steps: walk.nodes.len() - 1,
            pred_objid: p.pred_objid.clone(),
            target_obj_id: target,
        })
    }

    fn summarise(&self, items: &[NavItem]) -> NavSummary {
        let mean = |f: &dyn Fn(&NavItem) -> f64| -> f64 {
            numpy::mean(&items.iter().map(f).collect::<Vec<f64>>())
        };
        let rate = |b: bool| if b { 1.0 } else { 0.0 };
        let r2r = self.dataset == Dataset::R2r;
        let reverie = !r2r;
        NavSummary {
            dataset: self.dataset,
            items: items.len(),
            trajectory_length_m: mean(&|i| i.trajectory_length_m),
            navigation_error_m: r2r.then(|| mean(&|i| i.navigation_error_m.unwrap_or(f64::NAN))),
            success_rate: mean(&|i| rate(i.success)),
            oracle_success_rate: mean(&|i| rate(i.oracle_success)),
            spl: mean(&|i| i.spl),
            ndtw: r2r.then(|| mean(&|i| i.ndtw.unwrap_or(f64::NAN))),
            sdtw: r2r.then(|| mean(&|i| i.sdtw.unwrap_or(f64::NAN))),
            rgs: reverie.then(|| mean(&|i| rate(i.rgs == Some(true)))),
            rgspl: reverie.then(|| mean(&|i| i.rgspl.unwrap_or(f64::NAN))),
            rgs_without_success: reverie.then(|| {
                items
                    .iter()
                    .filter(|i| {
                        !i.success && i.pred_objid.is_some() && i.pred_objid == i.target_obj_id
                    })
                    .count()
            }),
            without_pred_objid: reverie
                .then(|| items.iter().filter(|i| i.pred_objid.is_none()).count()),
        }
    }
}

/// A trajectory resolved to node indices and checked: starts at the episode's start, moves
/// only along edges.
struct Walk {
    nodes: Vec<usize>,
}

impl Walk {
    fn resolve(source: &Path, p: &Prediction, episode: &Episode, graph: &NavGraph) -> Result<Walk> {
        let err = |at: TrajectoryIndex, message: String| NavError::Trajectory {
            path: source.to_owned(),
            instr_id: p.instr_id.0.clone(),
            field: at.to_string(),
            message,
        };
        let mut nodes = Vec::with_capacity(p.viewpoints.len());
        for (vp, &at) in p.viewpoints.iter().zip(&p.positions) {
            let node = graph.node_index(vp, "").map_err(|_| {
                err(
                    at,
                    format!("unknown viewpoint `{vp}` in scan `{}`", episode.scan),
                )
            })?;
            if let Some(&previous) = nodes.last() {
                if previous != node && graph.edge_length(previous, node).is_none() {
                    return Err(err(
                        at,
                        format!(
                            "moves from `{}` to `{vp}`, which are not connected in scan `{}` \
                             (a trajectory must move along graph edges)",
                            graph.nodes()[previous].id,
                            episode.scan
                        ),
                    ));
                }
            } else if vp != episode.start() {
                return Err(err(
                    at,
                    format!(
                        "starts at `{vp}`, but the episode starts at `{}`",
                        episode.start()
                    ),
                ));
            }
            nodes.push(node);
        }
        if nodes.is_empty() {
            return Err(NavError::Trajectory {
                path: source.to_owned(),
                instr_id: p.instr_id.0.clone(),
                field: "trajectory".into(),
                message: "empty trajectory".into(),
            });
        }
        Ok(Walk { nodes })
    }
}

/// The path with consecutive repeats removed.
pub fn collapse_repeats(nodes: &[usize]) -> Vec<usize> {
    let mut out: Vec<usize> = Vec::with_capacity(nodes.len());
    for &n in nodes {
        if out.last() != Some(&n) {
            out.push(n);
        }
    }
    out
}

#[cfg(test)]
mod tests;
