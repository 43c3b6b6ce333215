//! The navigator's filter of generated instructions (SRDF, Wang et al., ICLR 2025): a trained
//! follower walks each instruction from its path's start, and the instruction is kept when the
//! walk retraces the path it was written for, `nDTW >= min_ndtw` (SRDF keeps 0.9). A
//! generated instruction no navigator can follow teaches a follower nothing but noise.

use super::env::NavEnv;
use super::items::{items_from_generated, TokenLimit};
use super::model::FollowerModelDir;
use crate::error::{InferError, Result};
use aigen_data::json::{jsonl_values, Record};
use aigen_data::ViewpointId;
use aigen_metrics::nav::dtw::{dtw, normalized_dtw};
use aigen_metrics::nav::{collapse_repeats, SUCCESS_THRESHOLD_M as SUCCESS_M};
use serde::Serialize;
use std::path::Path;

/// How one generated instruction was walked.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WalkCheck {
    pub id: String,
    /// nDTW of the walk against the record's path.
    pub ndtw: f64,
    /// The walk stopped within 3 m of the path's end.
    pub success: bool,
    pub kept: bool,
}

/// A generated record as the filter reads it: its line, id, scan and path.
struct Generated {
    line: String,
    id: String,
    scan: String,
    path: Vec<ViewpointId>,
}

fn read_generated(path: &Path) -> Result<Vec<Generated>> {
    let mut out = Vec::new();
    let text = std::fs::read_to_string(path)
        .map_err(|e| InferError::Input(format!("cannot read {}: {e}", path.display())))?;
    let lines: Vec<&str> = text.lines().collect();
    for item in jsonl_values(path)? {
        let (line_no, value) = item?;
        let rec = Record::new(path, format!("line {line_no}"), &value)?;
        out.push(Generated {
            line: lines[line_no - 1].to_owned(),
            id: rec.item_id()?,
            scan: rec.str("scan")?.to_owned(),
            path: rec
                .str_array("path")?
                .into_iter()
                .map(ViewpointId::from)
                .collect(),
        });
    }
    Ok(out)
}

/// Walks every record of `generated` (`aigen generate` JSON lines) with `model` and judges each
/// walk against the record's path; returns the checks (file order) and the kept records'
/// lines, verbatim.
pub fn filter_generated(
    model: &FollowerModelDir,
    env: &NavEnv,
    generated: &Path,
    min_ndtw: f64,
    batch_size: usize,
) -> Result<(Vec<WalkCheck>, Vec<String>)> {
    if !(0.0..=1.0).contains(&min_ndtw) {
        return Err(InferError::Input(format!(
            "min_ndtw = {min_ndtw}: nDTW lies in [0, 1]"
        )));
    }
    // Walking, an over-long instruction is cut (and counted), as `aigen follower run` does.
    let limit = TokenLimit::Cut(model.max_tokens());
    let items = items_from_generated(generated, 0, env, &model.tokenizer, limit)?;
    let records = read_generated(generated)?;
    let walks = model.walk(env, &items, batch_size)?;
    let mut checks = Vec::with_capacity(records.len());
    let mut kept = Vec::new();
    for ((rec, item), walk) in records.iter().zip(&items).zip(&walks) {
        let context = format!("{} record {}", generated.display(), rec.id);
        if item.instr_id != rec.id || walk.instr_id != item.instr_id {
            return Err(InferError::Input(format!(
                "{context}: walks out of order ({} / {})",
                item.instr_id, walk.instr_id
            )));
        }
        let graph = &env.scan(&rec.scan, &context)?.graph;
        let reference = graph.resolve(&rec.path, &context)?;
        let walked: Vec<ViewpointId> = walk.trajectory.iter().map(|(v, _)| v.clone()).collect();
        let walked = collapse_repeats(&graph.resolve(&walked, &context)?);
        let cost = dtw(&walked, &reference, |a, b| graph.distance(a, b));
        let ndtw = normalized_dtw(cost, reference.len(), SUCCESS_M);
        let end = *walked.last().expect("a walk starts somewhere");
        let goal = *reference.last().expect("a path has viewpoints");
        let check = WalkCheck {
            id: rec.id.clone(),
            ndtw,
            success: graph.distance(end, goal) < SUCCESS_M,
            kept: ndtw >= min_ndtw,
        };
        if check.kept {
            kept.push(rec.line.clone());
        }
        checks.push(check);
    }
    Ok((checks, kept))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retracing_scores_one_and_straying_less() {
        // Nodes on a line, 1 m apart.
        let d = |a: usize, b: usize| (a as f64 - b as f64).abs();
        let path = [0, 1, 2, 3];
        let same = normalized_dtw(dtw(&path, &path, d), path.len(), SUCCESS_M);
        assert_eq!(same, 1.0);
        let short = normalized_dtw(dtw(&[0, 1], &path, d), path.len(), SUCCESS_M);
        let shorter = normalized_dtw(dtw(&[0], &path, d), path.len(), SUCCESS_M);
        assert!(1.0 > short && short > shorter, "{short} {shorter}");
        // exp(-(0 + 0 + 1 + 2) / (4 * 3)) for stopping after one step.
        assert!((short - (-3.0f64 / 12.0).exp()).abs() < 1e-12);
    }
}
