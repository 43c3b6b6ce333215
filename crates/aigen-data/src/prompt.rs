//! What a prompt told the generator, in words: written by `aigen generate --explain` (one JSON
//! line per trajectory, `<out>.prompts.jsonl`) and shown by `aigen report --prompts` beside the
//! generated and human instructions, so a wrong object can be traced to the prompt or the model.

use crate::error::{DataError, Result};
use crate::json;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// One trajectory's prompt in words.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PromptExplanation {
    /// The trajectory's id (as in the generated output).
    pub id: String,
    /// `benchmark` (target not given) or `known_goal` (target name first).
    pub setting: String,
    /// Object names in prompt order, after the `prefix.max_objects` cap.
    pub objects: Vec<String>,
    pub steps: Vec<StepExplanation>,
}

/// One step's geometry as the prompt encodes it (angles in degrees, rounded for reading).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepExplanation {
    pub viewpoint: String,
    /// The frontal view (36-view convention) whose objects the step contributes.
    pub view_index: usize,
    pub turn_deg: f64,
    pub elevation_deg: f64,
    pub distance_m: f64,
    pub level: usize,
}

/// Reads a prompts file into a map by trajectory id; a malformed or repeated record is an
/// error naming the file and line.
pub fn load_prompts_jsonl(path: &Path) -> Result<BTreeMap<String, PromptExplanation>> {
    let mut out = BTreeMap::new();
    for item in json::jsonl_values(path)? {
        let (line_no, value) = item?;
        let p: PromptExplanation = serde_json::from_value(value).map_err(|e| DataError::Field {
            path: path.to_owned(),
            record: format!("line {line_no}"),
            field: "<record>".into(),
            message: e.to_string(),
        })?;
        if out.contains_key(&p.id) {
            return Err(DataError::Field {
                path: path.to_owned(),
                record: format!("line {line_no}"),
                field: "id".into(),
                message: format!("`{}` appears twice", p.id),
            });
        }
        out.insert(p.id.clone(), p);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = PromptExplanation {
            id: "7_1".into(),
            setting: "benchmark".into(),
            objects: vec!["mirror".into(), "bath cabinet".into()],
            steps: vec![StepExplanation {
                viewpoint: "abc".into(),
                view_index: 13,
                turn_deg: -30.0,
                elevation_deg: 0.0,
                distance_m: 2.25,
                level: 1,
            }],
        };
        let f = dir.path().join("p.jsonl");
        std::fs::write(&f, format!("{}\n", serde_json::to_string(&p).unwrap())).unwrap();
        assert_eq!(load_prompts_jsonl(&f).unwrap()["7_1"], p);
        let line = serde_json::to_string(&p).unwrap();
        std::fs::write(&f, format!("{line}\n{line}\n")).unwrap();
        let e = load_prompts_jsonl(&f).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("twice"), "{e}");
        std::fs::write(&f, "{\"id\": \"x\", \"objects\": 3}\n").unwrap();
        let e = load_prompts_jsonl(&f).unwrap_err().to_string();
        assert!(e.contains("p.jsonl") && e.contains("line 1"), "{e}");
    }
}
