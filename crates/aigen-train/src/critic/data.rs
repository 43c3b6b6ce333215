//! From annotation records to what the critic reads: each trajectory's prompt (the speaker's
//! [`Conditioning`]), its match-cue token sets, and the facts the negatives need
//! ([`CriticItem`]). Instructions are coco-caption tokens (lower case, no punctuation).

use super::negatives::CriticItem;
use crate::dataset::episode_ref;
use crate::error::{Result, TrainError};
use aigen_data::annotations::Episode;
use aigen_data::objects::{display_name, ObjectSource};
use aigen_infer::conditioning::Conditioning;
pub use aigen_infer::critic::{cue_tokens, prompt_and_cues, CueSets};
use aigen_metrics::grounding::{Shown, Vocabulary};
use aigen_metrics::tokenize::tokenize_call;
use aigen_model::batch::TrajectoryInput;
use aigen_model::tokenize::TextTokenizer;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The items of one split, with their prompts and cue sets.
pub struct CriticData {
    pub items: Vec<CriticItem>,
    pub inputs: Vec<TrajectoryInput>,
    /// Per item: (tokens of its object names, tokens of its goal's name).
    pub cues: Vec<CueSets>,
    /// The split's file, for messages.
    pub file: String,
}

impl CriticData {
    /// Index of each item id.
    pub fn index(&self) -> BTreeMap<&str, usize> {
        self.items
            .iter()
            .enumerate()
            .map(|(i, it)| (it.id.as_str(), i))
            .collect()
    }
}

/// Builds the critic's items for `episodes` (full paths with instructions). Without a
/// tokenizer only the facts the negatives and the rules need are built (no prompts).
pub fn critic_data(
    conditioning: &mut Conditioning,
    tokenizer: Option<&TextTokenizer>,
    vocab: &Vocabulary,
    episodes: &[Episode],
    file: &str,
) -> Result<CriticData> {
    let texts: Vec<&str> = episodes
        .iter()
        .flat_map(|e| e.instructions.iter().map(String::as_str))
        .collect();
    let mut tokens = tokenize_call(&texts).into_iter();
    let mut data = CriticData {
        items: Vec::with_capacity(episodes.len()),
        inputs: Vec::with_capacity(episodes.len()),
        cues: Vec::with_capacity(episodes.len()),
        file: file.to_owned(),
    };
    for ep in episodes {
        let instructions: Vec<String> = tokens.by_ref().take(ep.instructions.len()).collect();
        if ep.is_start_only() || instructions.is_empty() {
            return Err(TrainError::Dataset(format!(
                "{file} record {}: the critic needs full paths with instructions",
                ep.item_id
            )));
        }
        let context = format!("{file} record {}", ep.item_id);
        let (input, cues) = match tokenizer {
            Some(t) => prompt_and_cues(conditioning, t, &episode_ref(ep, &context))?,
            None => (TrajectoryInput::default(), (Vec::new(), Vec::new())),
        };
        let goal = ep.goal();
        let mut item = CriticItem {
            id: ep.reference_key(ep.dataset.default_grouping()),
            scan: ep.scan.0.clone(),
            goal: goal.0.clone(),
            path_id: ep.path_id,
            instructions,
            target_head: None,
            shown: Shown::default(),
            goal_names: Vec::new(),
            path_names: Vec::new(),
        };
        if let Some(objects) = &conditioning.objects {
            let target_name = ep
                .obj_id
                .and_then(|o| objects.object_name(&ep.scan, goal, &o.to_string()))
                .map(|n| display_name(n).to_lowercase());
            item.target_head = target_name.as_deref().and_then(|n| vocab.head_of(n));
            item.shown = Shown::of(vocab, objects, &ep.scan, &ep.path);
            let names_at = |vp| -> BTreeSet<String> {
                objects
                    .panorama_objects(&ep.scan, vp)
                    .iter()
                    .map(|o| o.display_name().to_lowercase())
                    .collect()
            };
            item.goal_names = names_at(goal).into_iter().collect();
            let mut along = BTreeSet::new();
            for vp in &ep.path {
                along.extend(names_at(vp));
            }
            item.path_names = along.into_iter().collect();
        }
        data.cues.push(cues);
        data.inputs.push(input);
        data.items.push(item);
    }
    Ok(data)
}

/// Reads instructions to score or to use as negatives: a JSON list or JSON lines of
/// `{"id", "instruction"}` (`id` a string or an integer naming a key of `known`; several
/// records per id allowed). Returns (item id, instruction) in file order.
pub fn read_instructions(
    path: &Path,
    known: &BTreeMap<&str, usize>,
) -> Result<Vec<(String, String)>> {
    let records: Vec<(String, Value)> = match aigen_data::json::json_shape(path)? {
        aigen_data::json::JsonShape::Lines { .. } => aigen_data::json::jsonl_values(path)?
            .map(|r| r.map(|(line, v)| (format!("line {line}"), v)))
            .collect::<std::result::Result<_, _>>()?,
        _ => match aigen_data::json::read_json(path)? {
            Value::Array(list) => list
                .into_iter()
                .enumerate()
                .map(|(i, v)| (format!("record {i}"), v))
                .collect(),
            other => {
                return Err(aigen_data::DataError::field(
                    path,
                    "<file>",
                    "<file>",
                    format!(
                        "expected a list (or JSON lines) of {{\"id\", \"instruction\"}}, found {}",
                        aigen_data::json::kind(&other)
                    ),
                )
                .into())
            }
        },
    };
    let mut out = Vec::with_capacity(records.len());
    for (at, v) in records {
        let field = |name: &str, message: String| -> TrainError {
            aigen_data::DataError::field(path, at.clone(), name, message).into()
        };
        let id = match v.get("id") {
            Some(Value::String(s)) => s.clone(),
            Some(Value::Number(n)) if n.is_u64() => n.to_string(),
            Some(other) => {
                return Err(field(
                    "id",
                    format!("a {}, expected a string", aigen_data::json::kind(other)),
                ))
            }
            None => return Err(field("id", "missing".into())),
        };
        if !known.contains_key(id.as_str()) {
            return Err(field(
                "id",
                format!("`{id}` is no item of the split (ids are the items' reference keys)"),
            ));
        }
        let text = match v.get("instruction") {
            Some(Value::String(s)) => s.clone(),
            Some(other) => {
                return Err(field(
                    "instruction",
                    format!("a {}, expected a string", aigen_data::json::kind(other)),
                ))
            }
            None => return Err(field("instruction", "missing".into())),
        };
        out.push((id, text));
    }
    Ok(out)
}

/// Generated instructions by item id, as coco tokens (the `generated` negatives), for the
/// items of `splits` (an id of none of them is an error): one map per split.
pub fn generated_by_item(
    files: &[std::path::PathBuf],
    splits: &[&CriticData],
) -> Result<Vec<BTreeMap<String, Vec<String>>>> {
    let mut known: BTreeMap<&str, usize> = BTreeMap::new();
    for (s, data) in splits.iter().enumerate() {
        for it in &data.items {
            known.insert(it.id.as_str(), s);
        }
    }
    let mut pairs = Vec::new();
    for f in files {
        pairs.extend(read_instructions(f, &known)?);
    }
    let texts: Vec<&str> = pairs.iter().map(|(_, t)| t.as_str()).collect();
    let tokens = tokenize_call(&texts);
    let mut out: Vec<BTreeMap<String, Vec<String>>> = vec![BTreeMap::new(); splits.len()];
    for ((id, _), t) in pairs.into_iter().zip(tokens) {
        let s = known[id.as_str()];
        out[s].entry(id).or_default().push(t);
    }
    Ok(out)
}
