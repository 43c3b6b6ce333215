//! Agent result files: the R2R format `[{instr_id, trajectory: [[viewpoint, heading,
//! elevation], ...]}]` and DUET's submission format `[{instr_id, trajectory: [[viewpoints of one
//! step], ...], pred_objid}]`, read into one [`Prediction`] per instruction.
//!
//! The format is told per trajectory entry, so both may be mixed: an entry whose first element
//! is a viewpoint followed only by numbers is an R2R point; an entry of strings only is a DUET
//! step (its viewpoints are walked in order); a bare string is one viewpoint.

use super::{NavError, Result};
use aigen_data::json::{self, kind};
use aigen_data::{InstrId, ViewpointId};
use serde_json::Value;
use std::fmt;
use std::path::Path;

/// Where a viewpoint sits in the file's `trajectory`, for error messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrajectoryIndex {
    /// `trajectory[i]` (an R2R point or a bare viewpoint).
    Point(usize),
    /// `trajectory[i][k]` (viewpoint `k` of DUET step `i`).
    Step(usize, usize),
}

impl fmt::Display for TrajectoryIndex {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TrajectoryIndex::Point(i) => write!(f, "trajectory[{i}]"),
            TrajectoryIndex::Step(i, k) => write!(f, "trajectory[{i}][{k}]"),
        }
    }
}

/// One agent trajectory as written.
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    pub instr_id: InstrId,
    /// Viewpoints in visiting order, DUET steps flattened; consecutive repeats (an R2R agent
    /// turning in place) are kept as written.
    pub viewpoints: Vec<ViewpointId>,
    /// Where each viewpoint came from, parallel to `viewpoints`.
    pub positions: Vec<TrajectoryIndex>,
    /// The grounded REVERIE object, as Python's `str()` would print it (`5`, `"5"` -> `5`);
    /// `None` when absent or null.
    pub pred_objid: Option<String>,
}

/// Reads a result file (see the module doc). Errors name the file, the `instr_id` (or the
/// record index when the id itself is broken) and the field.
pub fn load_predictions(path: &Path) -> Result<Vec<Prediction>> {
    let value = json::read_json(path)?;
    predictions_from_value(path, &value)
}

/// Parses an already-read result file; `path` is used in errors only. Duplicate ids are an
/// error: which of two trajectories to score would be a silent choice.
pub fn predictions_from_value(path: &Path, value: &Value) -> Result<Vec<Prediction>> {
    let records = value.as_array().ok_or_else(|| NavError::Prediction {
        path: path.to_owned(),
        record: "<file>".into(),
        field: "<root>".into(),
        message: format!("expected a JSON list of predictions, found {}", kind(value)),
    })?;
    let mut out = Vec::with_capacity(records.len());
    let mut seen = std::collections::HashMap::with_capacity(records.len());
    for (index, record) in records.iter().enumerate() {
        let p = parse_record(path, index, record)?;
        if let Some(first) = seen.insert(p.instr_id.clone(), index) {
            return Err(NavError::Prediction {
                path: path.to_owned(),
                record: p.instr_id.0,
                field: "instr_id".into(),
                message: format!("duplicate id (records #{first} and #{index})"),
            });
        }
        out.push(p);
    }
    Ok(out)
}

fn parse_record(path: &Path, index: usize, value: &Value) -> Result<Prediction> {
    let err = |record: String, field: String, message: String| NavError::Prediction {
        path: path.to_owned(),
        record,
        field,
        message,
    };
    let map = value.as_object().ok_or_else(|| {
        err(
            format!("#{index}"),
            "<record>".into(),
            format!("expected a JSON object, found {}", kind(value)),
        )
    })?;
    let instr_id = match map.get("instr_id") {
        Some(Value::String(s)) if !s.is_empty() => s.clone(),
        Some(Value::String(_)) => {
            return Err(err(format!("#{index}"), "instr_id".into(), "empty".into()))
        }
        Some(other) => {
            return Err(err(
                format!("#{index}"),
                "instr_id".into(),
                format!("expected a string, found {}", kind(other)),
            ))
        }
        None => {
            return Err(err(
                format!("#{index}"),
                "instr_id".into(),
                "missing".into(),
            ))
        }
    };
    let id = || instr_id.clone();
    let trajectory = match map.get("trajectory") {
        Some(Value::Array(a)) => a,
        Some(other) => {
            return Err(err(
                id(),
                "trajectory".into(),
                format!("expected an array, found {}", kind(other)),
            ))
        }
        None => return Err(err(id(), "trajectory".into(), "missing".into())),
    };
    if trajectory.is_empty() {
        return Err(err(
            id(),
            "trajectory".into(),
            "empty trajectory (it must start at the episode's start viewpoint)".into(),
        ));
    }
    let mut viewpoints = Vec::with_capacity(trajectory.len());
    let mut positions = Vec::with_capacity(trajectory.len());
    for (i, entry) in trajectory.iter().enumerate() {
        let field = || format!("trajectory[{i}]");
        match entry {
            Value::String(vp) => {
                push_viewpoint(
                    vp,
                    TrajectoryIndex::Point(i),
                    &mut viewpoints,
                    &mut positions,
                )
                .map_err(|m| err(id(), field(), m))?;
            }
            Value::Array(items) if items.is_empty() => {
                return Err(err(id(), field(), "empty step".into()));
            }
            Value::Array(items) if items.iter().all(Value::is_string) => {
                for (k, vp) in items.iter().enumerate() {
                    let vp = vp.as_str().unwrap_or_default();
                    push_viewpoint(
                        vp,
                        TrajectoryIndex::Step(i, k),
                        &mut viewpoints,
                        &mut positions,
                    )
                    .map_err(|m| err(id(), format!("trajectory[{i}][{k}]"), m))?;
                }
            }
            Value::Array(items) => {
                // An R2R point: [viewpoint, heading, elevation].
                let Some(Value::String(vp)) = items.first() else {
                    return Err(err(
                        id(),
                        format!("trajectory[{i}][0]"),
                        format!("expected a viewpoint id, found {}", kind(&items[0])),
                    ));
                };
                if let Some(k) = items.iter().skip(1).position(|v| !v.is_number()) {
                    return Err(err(
                        id(),
                        format!("trajectory[{i}][{}]", k + 1),
                        format!(
                            "expected a number (heading or elevation) or only viewpoint ids, found {}",
                            kind(&items[k + 1])
                        ),
                    ));
                }
                push_viewpoint(
                    vp,
                    TrajectoryIndex::Point(i),
                    &mut viewpoints,
                    &mut positions,
                )
                .map_err(|m| err(id(), field(), m))?;
            }
            other => {
                return Err(err(
                    id(),
                    field(),
                    format!(
                    "expected [viewpoint, heading, elevation] or a list of viewpoints, found {}",
                    kind(other)
                ),
                ))
            }
        }
    }
    let pred_objid = match map.get("pred_objid") {
        None | Some(Value::Null) => None,
        Some(Value::String(s)) => Some(s.clone()),
        Some(Value::Number(n)) => Some(n.to_string()),
        Some(other) => {
            return Err(err(
                id(),
                "pred_objid".into(),
                format!(
                    "expected an object id (number or string), found {}",
                    kind(other)
                ),
            ))
        }
    };
    Ok(Prediction {
        instr_id: InstrId(instr_id),
        viewpoints,
        positions,
        pred_objid,
    })
}

fn push_viewpoint(
    vp: &str,
    at: TrajectoryIndex,
    viewpoints: &mut Vec<ViewpointId>,
    positions: &mut Vec<TrajectoryIndex>,
) -> std::result::Result<(), String> {
    if vp.is_empty() {
        return Err("empty viewpoint id".into());
    }
    viewpoints.push(ViewpointId::from(vp));
    positions.push(at);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<Prediction>> {
        let p = Path::new("preds.json");
        predictions_from_value(p, &json::parse_json(p, text)?)
    }

    #[test]
    fn both_formats_and_object_ids() {
        let p = parse(
            r#"[{"instr_id":"7_0","trajectory":[["a",0.5,0],["a",1.0,0.0],["b",1,0]]},
                {"instr_id":"7_15_1","trajectory":[["a"],["b","c"]],"pred_objid":15},
                {"instr_id":"7_15_2","trajectory":["a","b"],"pred_objid":"15"},
                {"instr_id":"7_15_3","trajectory":[["a"]],"pred_objid":null}]"#,
        )
        .unwrap();
        let ids = |p: &Prediction| p.viewpoints.iter().map(|v| v.0.clone()).collect::<Vec<_>>();
        assert_eq!(ids(&p[0]), ["a", "a", "b"]);
        assert_eq!(p[0].pred_objid, None);
        assert_eq!(ids(&p[1]), ["a", "b", "c"]);
        assert_eq!(p[1].positions[2], TrajectoryIndex::Step(1, 1));
        assert_eq!(p[1].pred_objid.as_deref(), Some("15"));
        assert_eq!(p[2].pred_objid.as_deref(), Some("15"));
        assert_eq!(p[3].pred_objid, None);
    }

    #[test]
    fn bad_input_names_id_and_field() {
        let msg = |t: &str| parse(t).unwrap_err().to_string();
        let m = msg(r#"[{"instr_id":"7_0","trajectory":[]}]"#);
        assert!(
            m.contains("7_0") && m.contains("`trajectory`") && m.contains("empty"),
            "{m}"
        );
        let m = msg(r#"[{"instr_id":"7_0","trajectory":[["a",0,0],[3,0,0]]}]"#);
        assert!(m.contains("`trajectory[1][0]`"), "{m}");
        let m = msg(r#"[{"instr_id":"7_0","trajectory":[["a","north",0]]}]"#);
        assert!(m.contains("`trajectory[0][1]`"), "{m}");
        let m = msg(r#"[{"instr_id":"7_0","trajectory":[["a"],[]]}]"#);
        assert!(
            m.contains("`trajectory[1]`") && m.contains("empty step"),
            "{m}"
        );
        let m = msg(r#"[{"trajectory":[["a"]]}]"#);
        assert!(
            m.contains("#0") && m.contains("`instr_id`") && m.contains("missing"),
            "{m}"
        );
        let m = msg(r#"[{"instr_id":7,"trajectory":[["a"]]}]"#);
        assert!(m.contains("`instr_id`") && m.contains("a number"), "{m}");
        let m = msg(
            r#"[{"instr_id":"7_0","trajectory":[["a"]]},{"instr_id":"7_0","trajectory":[["a"]]}]"#,
        );
        assert!(m.contains("duplicate"), "{m}");
        let m = msg(r#"[{"instr_id":"7_0","trajectory":[["a"]],"pred_objid":[1]}]"#);
        assert!(m.contains("`pred_objid`"), "{m}");
        let m = msg(r#"{"instr_id":"7_0"}"#);
        assert!(m.contains("JSON list"), "{m}");
        let m = msg(r#"[{"instr_id":"7_0","trajectory":[["a""#);
        assert!(m.contains("preds.json") && m.contains("line 1"), "{m}");
    }
}
