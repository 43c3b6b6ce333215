//! Annotations checked against navigation graphs (and, for REVERIE, object visibility): every
//! viewpoint exists, consecutive viewpoints are connected, the published `distance` equals the
//! path length, and the target object is visible from the last viewpoint.
//!
//! Findings are data, not errors: validation reports all of them. Input that cannot be read at
//! all is an error of the loaders instead.

use crate::annotations::{Dataset, Episode};
use crate::error::DataError;
use crate::graph::GraphSet;
use crate::objects::{ObjectSource, ObjectTable};
use std::fmt;

/// Published distances are rounded to centimetres: allow the rounding.
pub const DISTANCE_TOLERANCE_M: f64 = 0.005 + 1e-6;

/// One problem found in one record.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Finding {
    pub file: String,
    pub record: String,
    pub field: String,
    pub kind: FindingKind,
    pub message: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FindingKind {
    UnknownScan,
    UnknownViewpoint,
    NotConnected,
    DistanceMismatch,
    TargetNotListed,
    TargetNotVisible,
    NoInstructions,
    EmptyInstruction,
}

impl fmt::Display for Finding {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: record {}: field `{}`: {}",
            self.file, self.record, self.field, self.message
        )
    }
}

/// Validates the episodes of one file. `objects` enables the REVERIE visibility check.
pub fn validate_episodes(
    file: &str,
    episodes: &[Episode],
    graphs: &mut GraphSet,
    objects: Option<&ObjectTable>,
) -> Result<Vec<Finding>, DataError> {
    let mut findings = Vec::new();
    for ep in episodes {
        let finding = |field: &str, kind, message: String| Finding {
            file: file.to_owned(),
            record: ep.item_id.clone(),
            field: field.to_owned(),
            kind,
            message,
        };
        if ep.instructions.is_empty() {
            findings.push(finding(
                "instructions",
                FindingKind::NoInstructions,
                "no instructions".into(),
            ));
        }
        for (k, text) in ep.instructions.iter().enumerate() {
            if text.trim().is_empty() {
                findings.push(finding(
                    &format!("instructions[{k}]"),
                    FindingKind::EmptyInstruction,
                    "empty instruction".into(),
                ));
            }
        }
        let graph = match graphs.get(&ep.scan, file) {
            Ok(g) => g,
            Err(DataError::UnknownScan { .. }) => {
                findings.push(finding(
                    "scan",
                    FindingKind::UnknownScan,
                    format!("no connectivity graph for scan `{}`", ep.scan),
                ));
                continue;
            }
            Err(e) => return Err(e),
        };
        let mut nodes = Vec::with_capacity(ep.path.len());
        for (i, vp) in ep.path.iter().enumerate() {
            match graph.node_index(vp, file) {
                Ok(n) => nodes.push(n),
                Err(_) => findings.push(finding(
                    &format!("path[{i}]"),
                    FindingKind::UnknownViewpoint,
                    format!(
                        "viewpoint `{vp}` is not an included viewpoint of scan `{}`",
                        ep.scan
                    ),
                )),
            }
        }
        if nodes.len() != ep.path.len() {
            continue;
        }
        let mut connected = true;
        for (i, w) in nodes.windows(2).enumerate() {
            if graph.edge_length(w[0], w[1]).is_none() {
                connected = false;
                let geodesic = graph.distance(w[0], w[1]);
                findings.push(finding(
                    &format!("path[{}]", i + 1),
                    FindingKind::NotConnected,
                    format!(
                        "`{}` -> `{}` is not an edge (geodesic distance {:.2} m)",
                        ep.path[i],
                        ep.path[i + 1],
                        geodesic
                    ),
                ));
            }
        }
        if let (true, Some(d)) = (connected, ep.distance_m) {
            let length = graph.path_length(&nodes, file)?;
            if (length - d).abs() > DISTANCE_TOLERANCE_M {
                findings.push(finding(
                    "distance",
                    FindingKind::DistanceMismatch,
                    format!("distance is {d} m but the path is {length:.4} m long"),
                ));
            }
        }
        if let (Dataset::Reverie, Some(obj), Some(table), false) =
            (ep.dataset, ep.obj_id, objects, ep.is_start_only())
        {
            let goal = ep.goal();
            let obj = obj.to_string();
            match table.viewpoint_objects(&ep.scan, goal).iter().find(|o| o.obj_id == obj) {
                None => findings.push(finding(
                    "objId",
                    FindingKind::TargetNotListed,
                    format!("object {obj} is not listed at the final viewpoint `{goal}`"),
                )),
                Some(o) if o.views.is_empty() => findings.push(finding(
                    "objId",
                    FindingKind::TargetNotVisible,
                    format!("object {obj} (`{}`) is near but not visible from the final viewpoint `{goal}`", o.name),
                )),
                Some(_) => {}
            }
        }
    }
    Ok(findings)
}
