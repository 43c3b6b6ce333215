//! What the follower trains and runs on: one [`FollowItem`] per instruction, from annotation
//! files (human instructions) or from `aigen generate` output (generated ones), each resolved
//! against the graphs and tokenized, with errors naming the file, the record and the field.

use super::env::NavEnv;
use crate::error::{InferError, Result};
use aigen_data::json::{self, Record};
use aigen_data::{DataError, Episode};
use aigen_metrics::protocol::clean_instruction;
use aigen_model::tokenize::TextTokenizer;
use serde_json::Value;
use std::collections::BTreeSet;
use std::path::Path;

/// One instruction to follow.
#[derive(Clone, Debug, PartialEq)]
pub struct FollowItem {
    pub instr_id: String,
    pub scan: String,
    pub start: usize,
    /// Start heading, radians.
    pub heading: f64,
    /// The annotated path's last viewpoint (what the teacher walks to); `None` on test splits.
    pub goal: Option<usize>,
    /// REVERIE's target object id.
    pub target: Option<String>,
    pub tokens: Vec<i64>,
    /// Its object-name words ([`super::env::Words`] ids).
    pub words: Vec<u32>,
    /// From generated instructions (augmentation) rather than a human.
    pub generated: bool,
}

/// Text as the follower reads it: line breaks as spaces, trimmed, lower-cased.
pub fn follower_text(text: &str) -> String {
    clean_instruction(text).to_lowercase()
}

/// Tokenizes one instruction: empty results and overlong ones are errors naming the record.
pub fn tokenize(
    tokenizer: &TextTokenizer,
    text: &str,
    limit: TokenLimit,
    file: &Path,
    record: &str,
    field: &str,
) -> Result<(Vec<i64>, bool)> {
    let mut ids = tokenizer.encode(&follower_text(text))?;
    if ids.is_empty() {
        return Err(
            DataError::field(file, record, field, "the instruction tokenizes to nothing").into(),
        );
    }
    match limit {
        TokenLimit::Refuse(max) if ids.len() > max => Err(DataError::field(
            file,
            record,
            field,
            format!(
                "{} tokens exceed the encoder's {max} positions (raise model.encoder.positions)",
                ids.len()
            ),
        )
        .into()),
        TokenLimit::Cut(max) if ids.len() > max => {
            ids.truncate(max);
            Ok((ids, true))
        }
        _ => Ok((ids, false)),
    }
}

/// What an instruction longer than the encoder's positions does: refused when training (a
/// model would learn from a cut text), cut to the first positions when walking (as DUET cuts
/// its encodings to `max_instr_len`), counted and said once.
#[derive(Clone, Copy, Debug)]
pub enum TokenLimit {
    Refuse(usize),
    Cut(usize),
}

/// Says how many instructions of `file` were cut (a walk goes on with the rest of each).
fn warn_cut(file: &Path, cut: &[String], total: usize, limit: TokenLimit) {
    if let (Some(first), TokenLimit::Cut(max)) = (cut.first(), limit) {
        tracing::warn!(
            "{}: {} of {total} instructions are longer than the follower's {max} positions and \
             were cut to their first {max} tokens (first: {first})",
            file.display(),
            cut.len()
        );
    }
}

/// Start, goal and path of a trajectory, checked against the graph (every viewpoint known,
/// consecutive ones joined by an edge).
fn resolve_path(
    env: &NavEnv,
    scan: &str,
    path: &[aigen_data::ViewpointId],
    context: &str,
) -> Result<(usize, Option<usize>)> {
    let s = env.scan(scan, context)?;
    let nodes = s.graph.resolve(path, context)?;
    s.graph.path_length(&nodes, context)?;
    let goal = (nodes.len() > 1).then(|| nodes[nodes.len() - 1]);
    Ok((nodes[0], goal))
}

/// One item per instruction of annotated episodes. `need_goal` refuses start-only records
/// (test splits) for training and scoring.
pub fn items_from_episodes(
    file: &Path,
    episodes: &[Episode],
    env: &NavEnv,
    tokenizer: &TextTokenizer,
    limit: TokenLimit,
    need_goal: bool,
) -> Result<Vec<FollowItem>> {
    let mut out = Vec::new();
    let mut cut = Vec::new();
    for ep in episodes {
        let context = format!("{} record {}", file.display(), ep.item_id);
        if need_goal && ep.is_start_only() {
            return Err(DataError::field(
                file,
                &ep.item_id,
                "path",
                "only a start viewpoint: no path to learn from or score against (a test split?)",
            )
            .into());
        }
        let (start, goal) = resolve_path(env, &ep.scan.0, &ep.path, &context)?;
        if ep.instructions.is_empty() {
            return Err(
                DataError::field(file, &ep.item_id, "instructions", "no instructions").into(),
            );
        }
        for (k, text) in ep.instructions.iter().enumerate() {
            let (tokens, was_cut) = tokenize(
                tokenizer,
                text,
                limit,
                file,
                &ep.item_id,
                &format!("instructions[{k}]"),
            )?;
            if was_cut {
                cut.push(ep.instr_ids[k].0.clone());
            }
            out.push(FollowItem {
                instr_id: ep.instr_ids[k].0.clone(),
                scan: ep.scan.0.clone(),
                start,
                heading: ep.heading_rad,
                goal,
                target: ep.obj_id.map(|o| o.to_string()),
                tokens,
                words: env.words.lookup(&follower_text(text)),
                generated: false,
            });
        }
    }
    warn_cut(file, &cut, out.len(), limit);
    Ok(out)
}

/// The scans named by a generated-instructions file (to load their graphs first).
pub fn generated_scans(path: &Path, limit: usize) -> Result<BTreeSet<String>> {
    let mut scans = BTreeSet::new();
    for (n, item) in json::jsonl_values(path)?.enumerate() {
        if limit > 0 && n >= limit {
            break;
        }
        let (line_no, value) = item?;
        let rec = Record::new(path, format!("line {line_no}"), &value)?;
        scans.insert(rec.str("scan")?.to_owned());
    }
    Ok(scans)
}

/// Items from `aigen generate` JSON lines (`id`, `scan`, `path`, `heading`, `objid`,
/// `instruction`); the first `limit` records when `limit > 0`; `tokens` says what an
/// over-long instruction does.
pub fn items_from_generated(
    path: &Path,
    limit: usize,
    env: &NavEnv,
    tokenizer: &TextTokenizer,
    tokens: TokenLimit,
) -> Result<Vec<FollowItem>> {
    let mut out = Vec::new();
    let mut ids = BTreeSet::new();
    let mut cut = Vec::new();
    for (n, item) in json::jsonl_values(path)?.enumerate() {
        if limit > 0 && n >= limit {
            break;
        }
        let (line_no, value) = item?;
        let rec = Record::new(path, format!("line {line_no}"), &value)?;
        let id = rec.item_id()?;
        let record = format!("{id} (line {line_no})");
        let rec = Record {
            id: record.clone(),
            ..rec
        };
        if !ids.insert(id.clone()) {
            return Err(rec.err("id", "duplicate id").into());
        }
        let scan = rec.str("scan")?.to_owned();
        let vps: Vec<aigen_data::ViewpointId> = rec
            .str_array("path")?
            .into_iter()
            .map(aigen_data::ViewpointId::from)
            .collect();
        if vps.len() < 2 {
            return Err(rec
                .err("path", "a path needs at least two viewpoints to learn from")
                .into());
        }
        let context = format!("{} record {record}", path.display());
        let (start, goal) = resolve_path(env, &scan, &vps, &context)?;
        let target = match rec.opt("objid") {
            Some(Value::String(s)) => Some(s.clone()),
            Some(Value::Number(n)) => Some(n.to_string()),
            Some(Value::Null) | None => None,
            Some(other) => {
                return Err(rec
                    .err(
                        "objid",
                        format!("expected a string or number, found {}", json::kind(other)),
                    )
                    .into())
            }
        };
        // A target the follower cannot see at the goal would silently lose the item's
        // grounding term: the file and the object table disagree.
        if let (Some(t), Some(g), true) = (&target, goal, env.with_objects) {
            let s = env.scan(&scan, &context)?;
            if !s.viewpoints[g].objects.iter().any(|o| &o.obj_id == t) {
                return Err(rec
                    .err(
                        "objid",
                        format!(
                            "no object `{t}` is visible at the path's last viewpoint `{}` of scan \
                             `{scan}` in the object table",
                            vps[vps.len() - 1].0
                        ),
                    )
                    .into());
            }
        }
        let text = rec.str("instruction")?;
        let (ids_of_text, was_cut) =
            tokenize(tokenizer, text, tokens, path, &record, "instruction")?;
        if was_cut {
            cut.push(id.clone());
        }
        out.push(FollowItem {
            instr_id: id,
            scan,
            start,
            heading: rec.opt_heading("heading")?.unwrap_or(0.0),
            goal,
            target,
            tokens: ids_of_text,
            words: env.words.lookup(&follower_text(text)),
            generated: true,
        });
    }
    if out.is_empty() {
        return Err(InferError::Input(format!(
            "{}: no generated instructions",
            path.display()
        )));
    }
    warn_cut(path, &cut, out.len(), tokens);
    Ok(out)
}
