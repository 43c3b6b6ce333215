//! Generated instructions written in the formats VLN agents train on (formats.md §5-6):
//! R2R/REVERIE-style annotation JSON, DUET's fine-tuning `*_enc.json` (the item plus
//! `instr_encodings`) and DUET's pre-training / augmentation `*_enc.jsonl` (one record per
//! instruction: `instr_id, scan, path, heading, instr_encoding, pos_vps, objid, instruction`).
//!
//! Generated trajectories have string ids, while R2R needs an integer `path_id`: each
//! trajectory gets `path_id_offset + its index` (the offset keeps them clear of the real
//! R2R ids) and keeps its own id as `aigen_id`. DUET reads the object id of a pre-training
//! record as `instr_id.split('_')[1]`, so object ids containing `_` are refused. Encodings are
//! written whole; DUET truncates to its `max_instr_len` when it loads them.

use crate::error::{DataError, Result};
use crate::ids::{ScanId, ViewpointId};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

/// One generated instruction for one trajectory (the line format of `aigen generate`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeneratedInstruction {
    /// The trajectory's id.
    pub id: String,
    pub scan: ScanId,
    pub path: Vec<ViewpointId>,
    pub heading: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub objid: Option<String>,
    #[serde(default)]
    pub pos_vps: Vec<ViewpointId>,
    pub instruction: String,
    /// The discriminator's probability that the instruction is real, when scored.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
}

/// Turns an instruction into token ids (BERT WordPiece for DUET: `[CLS] ... [SEP]`).
pub trait InstructionEncoder {
    fn encode(&self, text: &str) -> std::result::Result<Vec<u32>, String>;
}

/// Which annotation style to write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    R2r,
    Reverie,
}

/// Groups instructions by trajectory (several per trajectory with beam or sampling), keeping
/// the order of first appearance. A trajectory id with two different paths is an error.
fn group(items: &[GeneratedInstruction]) -> Result<Vec<(&GeneratedInstruction, Vec<&str>)>> {
    let mut order: Vec<(&GeneratedInstruction, Vec<&str>)> = Vec::new();
    let mut index = std::collections::HashMap::new();
    for item in items {
        match index.get(&item.id) {
            Some(&i) => {
                let (first, texts): &mut (&GeneratedInstruction, Vec<&str>) = &mut order[i];
                if first.path != item.path || first.scan != item.scan {
                    return Err(DataError::invalid(
                        format!("trajectory {}", item.id),
                        "listed twice with different paths",
                    ));
                }
                texts.push(&item.instruction);
            }
            None => {
                index.insert(item.id.clone(), order.len());
                order.push((item, vec![&item.instruction]));
            }
        }
    }
    Ok(order)
}

fn check_objid(item: &GeneratedInstruction) -> Result<Option<&str>> {
    match item.objid.as_deref() {
        Some(o) if o.contains('_') || o.is_empty() => Err(DataError::invalid(
            format!("trajectory {}", item.id),
            format!("object id `{o}` is empty or contains `_` (DUET splits instr_id on `_`)"),
        )),
        o => Ok(o),
    }
}

fn annotation_record(
    item: &GeneratedInstruction,
    texts: &[&str],
    path_id: u64,
    style: Style,
) -> Result<Value> {
    let mut rec = json!({
        "path_id": path_id,
        "scan": item.scan,
        "path": item.path,
        "heading": item.heading,
        "instructions": texts,
        "aigen_id": item.id,
    });
    if style == Style::Reverie {
        let obj = check_objid(item)?.ok_or_else(|| {
            DataError::invalid(
                format!("trajectory {}", item.id),
                "REVERIE style needs an object id (`objid`)",
            )
        })?;
        rec["objId"] = match obj.parse::<u64>() {
            Ok(n) => json!(n),
            Err(_) => json!(obj),
        };
        rec["id"] = json!(format!("{path_id}_{obj}"));
    }
    Ok(rec)
}

/// R2R- or REVERIE-style annotation JSON (a list of items, one per trajectory).
pub fn annotations(
    items: &[GeneratedInstruction],
    style: Style,
    path_id_offset: u64,
) -> Result<Value> {
    let mut out = Vec::new();
    for (k, (item, texts)) in group(items)?.into_iter().enumerate() {
        out.push(annotation_record(
            item,
            &texts,
            path_id_offset + k as u64,
            style,
        )?);
    }
    Ok(Value::Array(out))
}

/// DUET fine-tuning annotations: the annotation items plus `instr_encodings`.
pub fn duet_enc_json(
    items: &[GeneratedInstruction],
    style: Style,
    path_id_offset: u64,
    encoder: &dyn InstructionEncoder,
) -> Result<Value> {
    let mut out = Vec::new();
    for (k, (item, texts)) in group(items)?.into_iter().enumerate() {
        let mut rec = annotation_record(item, &texts, path_id_offset + k as u64, style)?;
        let enc: Vec<Vec<u32>> = texts
            .iter()
            .map(|t| {
                encoder
                    .encode(t)
                    .map_err(|e| DataError::invalid(format!("trajectory {}", item.id), e))
            })
            .collect::<Result<_>>()?;
        rec["instr_encodings"] = json!(enc);
        if !item.pos_vps.is_empty() {
            rec["end_vps"] = json!(item.pos_vps);
        }
        out.push(rec);
    }
    Ok(Value::Array(out))
}

/// DUET pre-training / augmentation lines, `instr_id = "<path_id>_<objid>_<k>"` (or
/// `"<path_id>_<k>"` without an object), one JSON object a line.
pub fn duet_enc_jsonl(
    items: &[GeneratedInstruction],
    path_id_offset: u64,
    encoder: &dyn InstructionEncoder,
) -> Result<String> {
    let mut out = String::new();
    for (k, (item, texts)) in group(items)?.into_iter().enumerate() {
        let path_id = path_id_offset + k as u64;
        let obj = check_objid(item)?;
        for (j, text) in texts.iter().enumerate() {
            let instr_id = match obj {
                Some(o) => format!("{path_id}_{o}_{j}"),
                None => format!("{path_id}_{j}"),
            };
            let enc = encoder
                .encode(text)
                .map_err(|e| DataError::invalid(format!("trajectory {}", item.id), e))?;
            let line = json!({
                "instr_id": instr_id,
                "scan": item.scan,
                "path": item.path,
                "heading": item.heading,
                "instr_encoding": enc,
                "pos_vps": if item.pos_vps.is_empty() { json!([item.path.last()]) } else { json!(item.pos_vps) },
                "objid": obj,
                "instruction": text,
                "aigen_id": item.id,
            });
            out.push_str(&line.to_string());
            out.push('\n');
        }
    }
    Ok(out)
}

/// Reads `aigen generate` output: one [`GeneratedInstruction`] a line.
pub fn load_generated_jsonl(path: &std::path::Path) -> Result<Vec<GeneratedInstruction>> {
    let text = crate::json::read_text(path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let record = format!("line {}", i + 1);
        let item: GeneratedInstruction = serde_json::from_str(line)
            .map_err(|e| DataError::field(path, &record, "<record>", e.to_string()))?;
        // The same checks as every reader of generated lines (`json::Record`).
        let value = serde_json::json!({"id": item.id, "heading": item.heading});
        let rec = crate::json::Record::new(path, record, &value)?;
        rec.item_id()?;
        rec.opt_heading("heading")?;
        out.push(item);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Chars;
    impl InstructionEncoder for Chars {
        fn encode(&self, text: &str) -> std::result::Result<Vec<u32>, String> {
            Ok(std::iter::once(101)
                .chain(text.bytes().map(u32::from))
                .chain([102])
                .collect())
        }
    }

    fn item(id: &str, obj: Option<&str>, text: &str) -> GeneratedInstruction {
        GeneratedInstruction {
            id: id.into(),
            scan: "s".into(),
            path: vec!["a".into(), "b".into()],
            heading: 1.5,
            objid: obj.map(str::to_owned),
            pos_vps: vec!["b".into()],
            instruction: text.into(),
            score: None,
        }
    }

    #[test]
    fn formats_follow_duet() {
        let items = vec![
            item("t0", Some("12"), "go"),
            item("t1", Some("7"), "walk"),
            item("t0", Some("12"), "run"),
        ];
        let r = annotations(&items, Style::Reverie, 100).unwrap();
        assert_eq!(r[0]["id"], "100_12");
        assert_eq!(r[0]["objId"], 12);
        assert_eq!(r[0]["instructions"], json!(["go", "run"]));
        assert_eq!(r[1]["path_id"], 101);
        let e = duet_enc_json(&items, Style::R2r, 0, &Chars).unwrap();
        assert_eq!(e[0]["instr_encodings"][1], json!([101, 114, 117, 110, 102]));
        assert!(e[0].get("id").is_none());
        let l = duet_enc_jsonl(&items, 0, &Chars).unwrap();
        let lines: Vec<Value> = l
            .lines()
            .map(|x| serde_json::from_str(x).unwrap())
            .collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[1]["instr_id"], "0_12_1");
        assert_eq!(lines[2]["instr_id"], "1_7_0");
        assert_eq!(lines[0]["pos_vps"], json!(["b"]));
        let bad = vec![item("t", Some("1_2"), "x")];
        assert!(duet_enc_jsonl(&bad, 0, &Chars)
            .unwrap_err()
            .to_string()
            .contains("contains `_`"));
        assert!(annotations(&[item("t", None, "x")], Style::Reverie, 0).is_err());
    }
}
