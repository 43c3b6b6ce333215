//! The evaluation protocol around the metrics (metrics-protocol.md): loading references with an
//! explicit grouping, loading predictions, matching them by id, line-break handling, and
//! tokenizing as the toolkit does (references in one tokenizer call, candidates in another).

use crate::error::{MetricsError, Result};
use crate::tokenize::tokenize_call;
use crate::TokenizedItem;
use aigen_data::annotations::{episodes_from_value, Grouping};
use serde_json::Value;
use std::collections::HashMap;
use std::path::Path;

/// References per item, in a fixed order (annotation-file order, or sorted ids for a JSON map).
#[derive(Clone, Debug, PartialEq)]
pub struct References {
    pub keys: Vec<String>,
    pub texts: Vec<Vec<String>>,
}

/// One candidate per item, keyed like [`References`].
#[derive(Clone, Debug, PartialEq)]
pub struct Candidates {
    /// `(item key, original id as written in the file, text)`, in file order.
    pub entries: Vec<(String, String, String)>,
}

/// Candidates and references matched by id, in reference order, raw text.
#[derive(Clone, Debug, PartialEq)]
pub struct MatchedSet {
    pub keys: Vec<String>,
    pub candidates: Vec<String>,
    pub references: Vec<Vec<String>>,
}

pub(crate) fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|source| MetricsError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    String::from_utf8(bytes).map_err(|e| MetricsError::Utf8 {
        path: path.to_path_buf(),
        offset: e.utf8_error().valid_up_to(),
    })
}

fn json_err(path: &Path, e: serde_json::Error) -> MetricsError {
    MetricsError::Json {
        path: path.to_path_buf(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    }
}

/// A top-level JSON object's entries in file order. The order matters: it is the order the
/// toolkit sees (Python dicts keep insertion order), and the last caption of a tokenizer call
/// is lexed differently.
struct OrderedObject(Vec<(String, Value)>);

impl<'de> serde::Deserialize<'de> for OrderedObject {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = OrderedObject;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> std::result::Result<OrderedObject, A::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = map.next_entry::<String, Value>()? {
                    out.push((k, v));
                }
                Ok(OrderedObject(out))
            }
        }
        d.deserialize_map(V)
    }
}

/// The entries of a top-level object in file order (duplicate keys are an error).
fn ordered_entries(path: &Path, text: &str) -> Result<Vec<(String, Value)>> {
    let OrderedObject(entries) = serde_json::from_str(text).map_err(|e| json_err(path, e))?;
    let mut seen = std::collections::HashSet::new();
    for (k, _) in &entries {
        if !seen.insert(k.as_str()) {
            return Err(MetricsError::DuplicateId {
                path: path.to_path_buf(),
                id: k.clone(),
            });
        }
    }
    Ok(entries)
}

fn format_err(path: &Path, record: impl Into<String>, message: impl Into<String>) -> MetricsError {
    MetricsError::Format {
        path: path.to_path_buf(),
        record: record.into(),
        message: message.into(),
    }
}

/// Loads references from an R2R/REVERIE annotation file (a JSON list of records; grouped by
/// `grouping`, default per dataset: R2R by `path_id`, REVERIE by `id`) or from a JSON object
/// `{id: [reference, ...]}`.
pub fn load_references(path: &Path, grouping: Option<Grouping>) -> Result<References> {
    parse_references(path, &read_text(path)?, grouping)
}

/// [`load_references`] from JSON text already in memory; `path` names it in errors.
pub fn parse_references(path: &Path, text: &str, grouping: Option<Grouping>) -> Result<References> {
    let value: Value = serde_json::from_str(text).map_err(|e| json_err(path, e))?;
    match &value {
        Value::Array(_) => {
            let episodes = episodes_from_value(path, &value)?;
            let mut keys: Vec<String> = Vec::new();
            let mut texts: Vec<Vec<String>> = Vec::new();
            let mut index: HashMap<String, usize> = HashMap::new();
            for ep in &episodes {
                let g = grouping.unwrap_or_else(|| ep.dataset.default_grouping());
                let key = ep.reference_key(g);
                let at = *index.entry(key.clone()).or_insert_with(|| {
                    keys.push(key.clone());
                    texts.push(Vec::new());
                    keys.len() - 1
                });
                texts[at].extend(ep.instructions.iter().cloned());
            }
            for (k, t) in keys.iter().zip(&texts) {
                if t.is_empty() {
                    return Err(format_err(path, format!("item `{k}`"), "no instructions"));
                }
            }
            Ok(References { keys, texts })
        }
        Value::Object(_) => {
            let mut keys = Vec::new();
            let mut texts = Vec::new();
            for (k, v) in &ordered_entries(path, text)? {
                let list = v.as_array().ok_or_else(|| {
                    format_err(
                        path,
                        format!("id `{k}`"),
                        "expected a list of reference strings",
                    )
                })?;
                let mut refs = Vec::new();
                for (j, r) in list.iter().enumerate() {
                    let s = r.as_str().ok_or_else(|| {
                        format_err(
                            path,
                            format!("id `{k}`"),
                            format!("reference {j} is not a string"),
                        )
                    })?;
                    refs.push(s.to_string());
                }
                if refs.is_empty() {
                    return Err(MetricsError::NoReferences { id: k.clone() });
                }
                keys.push(k.clone());
                texts.push(refs);
            }
            Ok(References { keys, texts })
        }
        _ => Err(format_err(
            path,
            "<file>",
            "expected an annotation list or an object {id: [references]}",
        )),
    }
}

fn id_text(v: &Value) -> Option<String> {
    match v {
        Value::String(s) => Some(s.clone()),
        Value::Number(n) if n.is_u64() || n.is_i64() => Some(n.to_string()),
        _ => None,
    }
}

/// Loads predictions: `[{"instr_id"|"id"|"path_id": ..., "instruction": "..."}]` or
/// `{id: "text"}`. Keys are resolved against `refs`: an id that names an item is used as is; an
/// instruction id `<item>_<k>` is mapped to `<item>`. Duplicate ids, two candidates for one
/// item, and ids without references are errors naming the ids.
pub fn load_candidates(path: &Path, refs: &References) -> Result<Candidates> {
    parse_candidates(path, &read_text(path)?, refs)
}

/// [`load_candidates`] from JSON text already in memory; `path` names it in errors.
pub fn parse_candidates(path: &Path, text: &str, refs: &References) -> Result<Candidates> {
    let value: Value = serde_json::from_str(text).map_err(|e| json_err(path, e))?;
    let mut raw: Vec<(String, String)> = Vec::new();
    match &value {
        Value::Array(list) => {
            for (i, rec) in list.iter().enumerate() {
                let obj = rec
                    .as_object()
                    .ok_or_else(|| format_err(path, format!("record {i}"), "expected an object"))?;
                let id_field = ["instr_id", "id", "path_id"]
                    .into_iter()
                    .find(|f| obj.contains_key(*f))
                    .ok_or_else(|| {
                        format_err(
                            path,
                            format!("record {i}"),
                            "missing `instr_id`, `id` or `path_id`",
                        )
                    })?;
                let id = id_text(&obj[id_field]).ok_or_else(|| {
                    format_err(
                        path,
                        format!("record {i}"),
                        format!("field `{id_field}` must be a string or an integer"),
                    )
                })?;
                let candidate = obj
                    .get("instruction")
                    .ok_or_else(|| {
                        format_err(
                            path,
                            format!("record `{id}`"),
                            "missing field `instruction`",
                        )
                    })?
                    .as_str()
                    .ok_or_else(|| {
                        format_err(
                            path,
                            format!("record `{id}`"),
                            "field `instruction` must be a string",
                        )
                    })?;
                raw.push((id, candidate.to_string()));
            }
        }
        Value::Object(_) => {
            for (id, v) in &ordered_entries(path, text)? {
                let candidate = v
                    .as_str()
                    .ok_or_else(|| format_err(path, format!("id `{id}`"), "expected a string"))?;
                raw.push((id.clone(), candidate.to_string()));
            }
        }
        _ => {
            return Err(format_err(
                path,
                "<file>",
                "expected a list of {instr_id, instruction} or an object {id: text}",
            ))
        }
    }
    // Item key -> its reference count, which bounds an `<item>_<k>` instruction index.
    let known: HashMap<&str, usize> = refs
        .keys
        .iter()
        .zip(&refs.texts)
        .map(|(k, t)| (k.as_str(), t.len()))
        .collect();
    let mut seen_ids: HashMap<String, ()> = HashMap::new();
    let mut by_item: HashMap<String, String> = HashMap::new();
    let mut entries = Vec::new();
    let mut unknown = Vec::new();
    for (id, text) in raw {
        if seen_ids.insert(id.clone(), ()).is_some() {
            return Err(MetricsError::DuplicateId {
                path: path.to_path_buf(),
                id,
            });
        }
        let key = if known.contains_key(id.as_str()) {
            Some(id.clone())
        } else {
            match id.rsplit_once('_').filter(|(head, tail)| {
                !tail.is_empty()
                    && tail.bytes().all(|b| b.is_ascii_digit())
                    && known.contains_key(head)
            }) {
                Some((head, tail)) => {
                    // An instruction index the item does not have (`4332_7` for a path of three
                    // instructions) names no instruction: refused, as `nav-eval` refuses it.
                    let count = known[head];
                    if tail.parse::<usize>().map_or(true, |k| k >= count) {
                        return Err(format_err(
                            path,
                            format!("record `{id}`"),
                            format!(
                                "item `{head}` has {count} instruction(s) (indices 0-{}): `{tail}` is not one of them",
                                count - 1
                            ),
                        ));
                    }
                    Some(head.to_string())
                }
                None => None,
            }
        };
        let Some(key) = key else {
            unknown.push(id);
            continue;
        };
        if let Some(first) = by_item.insert(key.clone(), id.clone()) {
            return Err(format_err(
                path,
                format!("item `{key}`"),
                format!(
                    "two candidates (`{first}` and `{id}`); give exactly one candidate per item"
                ),
            ));
        }
        entries.push((key, id, text));
    }
    if !unknown.is_empty() {
        return Err(MetricsError::IdMismatch {
            missing_candidates: Vec::new(),
            missing_references: unknown,
        });
    }
    Ok(Candidates { entries })
}

/// Matches candidates to references; every item needs exactly one candidate.
pub fn match_sets(refs: &References, cands: &Candidates) -> Result<MatchedSet> {
    let by_key: HashMap<&str, &str> = cands
        .entries
        .iter()
        .map(|(k, _, t)| (k.as_str(), t.as_str()))
        .collect();
    let missing: Vec<String> = refs
        .keys
        .iter()
        .filter(|k| !by_key.contains_key(k.as_str()))
        .cloned()
        .collect();
    if !missing.is_empty() {
        return Err(MetricsError::IdMismatch {
            missing_candidates: missing,
            missing_references: Vec::new(),
        });
    }
    if refs.keys.is_empty() {
        return Err(MetricsError::Empty);
    }
    Ok(MatchedSet {
        keys: refs.keys.clone(),
        candidates: refs
            .keys
            .iter()
            .map(|k| by_key[k.as_str()].to_string())
            .collect(),
        references: refs.texts.clone(),
    })
}

/// The protocol's line-break rule: `\r` and `\n` become spaces (the stock toolkit replaces only
/// `\n`, so a `\r\n` splits a caption in two and shifts every later one).
pub fn clean_line_breaks(text: &str) -> String {
    text.replace(['\r', '\n'], " ")
}

/// An instruction as the models read it: line breaks as spaces, trimmed.
pub fn clean_instruction(text: &str) -> String {
    clean_line_breaks(text).trim().to_owned()
}

/// Tokenizes a matched set as the toolkit does: all references in one tokenizer call (item
/// order, then reference order), all candidates in another.
pub fn tokenize_set(set: &MatchedSet) -> Vec<TokenizedItem> {
    let flat_refs: Vec<String> = set
        .references
        .iter()
        .flatten()
        .map(|r| clean_line_breaks(r))
        .collect();
    let cands: Vec<String> = set
        .candidates
        .iter()
        .map(|c| clean_line_breaks(c))
        .collect();
    let (tok_refs, tok_cands) = rayon::join(|| tokenize_call(&flat_refs), || tokenize_call(&cands));
    let mut tok_refs = tok_refs.into_iter();
    set.references
        .iter()
        .zip(tok_cands)
        .map(|(refs, candidate)| TokenizedItem {
            candidate,
            references: refs
                .iter()
                .map(|_| tok_refs.next().unwrap_or_default())
                .collect(),
        })
        .collect()
}

/// Plain sentences from a file: an annotation list (all instructions), a JSON list of strings,
/// a JSON object of strings or lists of strings, or otherwise one sentence per line.
pub fn load_sentences(path: &Path) -> Result<Vec<String>> {
    parse_sentences(path, &read_text(path)?)
}

/// [`load_sentences`] from text already in memory; `path` names it in errors.
pub fn parse_sentences(path: &Path, text: &str) -> Result<Vec<String>> {
    let Ok(value) = serde_json::from_str::<Value>(text) else {
        return Ok(text.lines().map(str::to_string).collect());
    };
    let mut out = Vec::new();
    match &value {
        Value::Array(list) if list.iter().all(Value::is_object) => {
            for ep in episodes_from_value(path, &value)? {
                out.extend(ep.instructions);
            }
        }
        Value::Array(list) => {
            for (i, v) in list.iter().enumerate() {
                out.push(
                    v.as_str()
                        .ok_or_else(|| format_err(path, format!("entry {i}"), "expected a string"))?
                        .to_string(),
                );
            }
        }
        Value::Object(map) => {
            for (k, v) in map {
                match v {
                    Value::String(s) => out.push(s.clone()),
                    Value::Array(l) => {
                        for s in l {
                            out.push(
                                s.as_str()
                                    .ok_or_else(|| {
                                        format_err(path, format!("id `{k}`"), "expected strings")
                                    })?
                                    .to_string(),
                            );
                        }
                    }
                    _ => {
                        return Err(format_err(
                            path,
                            format!("id `{k}`"),
                            "expected a string or a list",
                        ))
                    }
                }
            }
        }
        _ => {
            return Err(format_err(
                path,
                "<file>",
                "expected a list or an object of sentences",
            ))
        }
    }
    Ok(out)
}
