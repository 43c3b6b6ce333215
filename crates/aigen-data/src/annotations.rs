//! R2R and REVERIE annotation files (REVERIE v1 and data_v2, test splits included) read into one
//! [`Episode`] type.
//!
//! The dataset is recognised per record: REVERIE records carry a string `id`
//! (`<path_id>_<objId>`, or a bare number on test splits), R2R records only an integer `path_id`.
//! Instruction ids are built exactly as DUET builds them: `<path_id>_<k>` for R2R,
//! `<path_id>_<objId>_<k>` for REVERIE items with an object, `<id>_<k>` otherwise.

use crate::error::{DataError, Result};
use crate::ids::{InstrId, ScanId, ViewpointId};
use crate::json::{self, Record};
use serde_json::Value;
use std::collections::HashMap;
use std::path::Path;

/// Which benchmark a record follows; it decides the instruction-id recipe and the default
/// reference grouping.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Dataset {
    R2r,
    Reverie,
}

impl Dataset {
    /// The grouping of references for caption metrics (metrics-protocol.md): R2R by `path_id`,
    /// REVERIE by `id`, because one REVERIE path carries instructions about several objects.
    pub fn default_grouping(self) -> Grouping {
        match self {
            Dataset::R2r => Grouping::PathId,
            Dataset::Reverie => Grouping::ItemId,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Dataset::R2r => "R2R",
            Dataset::Reverie => "REVERIE",
        }
    }
}

/// How instructions are grouped into one item of references.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Grouping {
    /// One item per `path_id` (R2R's default).
    PathId,
    /// One item per record id (`<path_id>_<objId>` on REVERIE; `path_id` on R2R).
    ItemId,
}

impl std::str::FromStr for Grouping {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "path_id" | "path" => Ok(Grouping::PathId),
            "id" | "item" => Ok(Grouping::ItemId),
            other => Err(format!(
                "unknown grouping `{other}` (expected `path_id` or `id`)"
            )),
        }
    }
}

/// One annotated navigation episode: a path in a scan with its instructions.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    pub dataset: Dataset,
    pub scan: ScanId,
    /// The R2R path id (REVERIE items reuse it); absent on REVERIE test items.
    pub path_id: Option<u64>,
    /// The record's own id: REVERIE `id`, or the R2R `path_id` as text.
    pub item_id: String,
    /// The REVERIE target object id, unique within the scan.
    pub obj_id: Option<u64>,
    /// The viewpoints of the path; test splits give only the start.
    pub path: Vec<ViewpointId>,
    /// Start heading in radians (clockwise from +y).
    pub heading_rad: f64,
    /// The R2R/REVERIE v1 `distance` field (metres), when present.
    pub distance_m: Option<f64>,
    /// Raw instruction text as published (trailing spaces, `\r\n` kept).
    pub instructions: Vec<String>,
    /// One id per instruction, DUET's recipe.
    pub instr_ids: Vec<InstrId>,
}

impl Episode {
    /// The key under which this episode's instructions are references (metrics-protocol.md).
    pub fn reference_key(&self, grouping: Grouping) -> String {
        match (grouping, self.path_id) {
            (Grouping::PathId, Some(p)) => p.to_string(),
            _ => self.item_id.clone(),
        }
    }

    /// True for test-split records that give only the start viewpoint.
    pub fn is_start_only(&self) -> bool {
        self.path.len() == 1
    }

    pub fn start(&self) -> &ViewpointId {
        &self.path[0]
    }

    pub fn goal(&self) -> &ViewpointId {
        &self.path[self.path.len() - 1]
    }
}

/// Builds an instruction id exactly as DUET's `construct_instrs` does.
pub fn instr_id(
    dataset: Dataset,
    item_id: &str,
    path_id: Option<u64>,
    obj_id: Option<u64>,
    k: usize,
) -> InstrId {
    InstrId(match (dataset, path_id, obj_id) {
        (Dataset::Reverie, Some(p), Some(o)) => format!("{p}_{o}_{k}"),
        (Dataset::R2r, Some(p), _) => format!("{p}_{k}"),
        _ => format!("{item_id}_{k}"),
    })
}

/// Loads one annotation file (a JSON list of R2R or REVERIE records).
///
/// Every record is checked; the first problem is returned as an error naming the file, the
/// record (by its id, or its index when the id itself is broken) and the field. Duplicate ids
/// are an error: an output keyed by a non-unique id would silently keep one of them.
pub fn load_episodes(path: &Path) -> Result<Vec<Episode>> {
    let value = json::read_json(path);
    if !matches!(value, Ok(Value::Array(_))) {
        // Said before serde's "trailing characters": a JSON-lines file given where an
        // annotation file is expected.
        if let json::JsonShape::Lines { .. } = json::json_shape(path)? {
            return Err(DataError::field(
                path,
                "<file>",
                "<root>",
                "holds JSON lines (one object per line); expected an annotation file: a JSON \
                 list of R2R/REVERIE records",
            ));
        }
    }
    episodes_from_value(path, &value?)
}

/// Parses already-read JSON (see [`load_episodes`]); `path` is used in errors only.
pub fn episodes_from_value(path: &Path, value: &Value) -> Result<Vec<Episode>> {
    let records = value.as_array().ok_or_else(|| {
        DataError::field(
            path,
            "<file>",
            "<root>",
            format!(
                "expected a JSON list of records, found {}",
                json::kind(value)
            ),
        )
    })?;
    let mut out = Vec::with_capacity(records.len());
    let mut seen: HashMap<String, usize> = HashMap::new();
    for (index, value) in records.iter().enumerate() {
        let episode = parse_record(path, index, value)?;
        if let Some(first) = seen.insert(episode.item_id.clone(), index) {
            return Err(DataError::field(
                path,
                episode.item_id.clone(),
                if episode.dataset == Dataset::Reverie {
                    "id"
                } else {
                    "path_id"
                },
                format!("duplicate id (records #{first} and #{index})"),
            ));
        }
        out.push(episode);
    }
    Ok(out)
}

fn parse_record(path: &Path, index: usize, value: &Value) -> Result<Episode> {
    // Name the record by its id when it has a usable one, by its index otherwise.
    let provisional = value
        .get("id")
        .and_then(Value::as_str)
        .map(str::to_owned)
        .or_else(|| value.get("path_id").map(|v| v.to_string()))
        .map(|id| format!("{id} (#{index})"))
        .unwrap_or_else(|| format!("#{index}"));
    let rec = Record::new(path, provisional, value)?;
    let dataset = if rec.opt("id").is_some() {
        Dataset::Reverie
    } else {
        Dataset::R2r
    };
    let path_id = match (dataset, rec.opt("path_id")) {
        (_, Some(_)) => Some(rec.u64("path_id")?),
        (Dataset::R2r, None) => {
            return Err(rec.err(
                "path_id",
                "missing (R2R records need it; REVERIE records need `id`)",
            ))
        }
        (Dataset::Reverie, None) => None,
    };
    let item_id = match dataset {
        Dataset::Reverie => rec.str("id")?.to_owned(),
        Dataset::R2r => path_id.map(|p| p.to_string()).unwrap_or_default(),
    };
    let obj_id = match rec.opt("objId") {
        Some(_) => Some(rec.u64("objId")?),
        None => None,
    };
    if let (Dataset::Reverie, Some(p), Some(o)) = (dataset, path_id, obj_id) {
        if item_id != format!("{p}_{o}") {
            return Err(rec.err(
                "id",
                format!("`{item_id}` is not `<path_id>_<objId>` = `{p}_{o}`"),
            ));
        }
    }
    let scan = rec.str("scan")?;
    if scan.is_empty() {
        return Err(rec.err("scan", "empty"));
    }
    let vps = rec.str_array("path")?;
    if vps.is_empty() {
        return Err(rec.err("path", "empty path"));
    }
    if let Some(i) = vps.iter().position(|v| v.is_empty()) {
        return Err(rec.err(&format!("path[{i}]"), "empty viewpoint id"));
    }
    let heading_rad = rec.f64("heading")?;
    let distance_m = rec.opt_f64("distance")?;
    let instructions: Vec<String> = rec
        .str_array("instructions")?
        .into_iter()
        .map(str::to_owned)
        .collect();
    let instr_ids = (0..instructions.len())
        .map(|k| instr_id(dataset, &item_id, path_id, obj_id, k))
        .collect();
    Ok(Episode {
        dataset,
        scan: ScanId(scan.to_owned()),
        path_id,
        item_id,
        obj_id,
        path: vps.into_iter().map(ViewpointId::from).collect(),
        heading_rad,
        distance_m,
        instructions,
        instr_ids,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<Episode>> {
        let p = Path::new("mem.json");
        episodes_from_value(p, &json::parse_json(p, text)?)
    }

    #[test]
    fn r2r_and_reverie_ids_follow_duet() {
        let r2r = parse(r#"[{"scan":"s","path_id":7,"path":["a","b"],"heading":1.0,"distance":2.5,"instructions":["x","y"]}]"#).unwrap();
        assert_eq!(r2r[0].dataset, Dataset::R2r);
        assert_eq!(r2r[0].instr_ids[1].as_str(), "7_1");
        assert_eq!(r2r[0].reference_key(Grouping::PathId), "7");
        let rev = parse(r#"[{"id":"7_15","path_id":7,"objId":15,"scan":"s","path":["a"],"heading":0,"instructions":["x"]},
                            {"id":"2021","scan":"s","path":["a"],"heading":0,"instructions":["x","y"]}]"#).unwrap();
        assert_eq!(rev[0].instr_ids[0].as_str(), "7_15_0");
        assert_eq!(rev[0].reference_key(Grouping::ItemId), "7_15");
        assert_eq!(rev[0].reference_key(Grouping::PathId), "7");
        assert_eq!(rev[1].instr_ids[1].as_str(), "2021_1");
        assert!(rev[1].is_start_only());
    }

    #[test]
    fn errors_name_record_and_field() {
        let e =
            parse(r#"[{"scan":"s","path_id":7,"path":["a"],"heading":"north","instructions":[]}]"#)
                .unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("mem.json") && msg.contains("7 (#0)") && msg.contains("`heading`"),
            "{msg}"
        );
        let e = parse(r#"[{"id":"7_15","path_id":7,"objId":16,"scan":"s","path":["a"],"heading":0,"instructions":[]}]"#).unwrap_err();
        assert!(e.to_string().contains("`id`"), "{e}");
        let e = parse(
            r#"[{"scan":"s","path_id":7,"path":["a"],"heading":0,"instructions":[]},
                          {"scan":"s","path_id":7,"path":["a"],"heading":0,"instructions":[]}]"#,
        )
        .unwrap_err();
        assert!(e.to_string().contains("duplicate id"), "{e}");
        let e = parse(r#"[{"scan":"s","path_id":7,"path":["a"],"heading":0,"instructions":[3]}]"#)
            .unwrap_err();
        assert!(e.to_string().contains("instructions[0]"), "{e}");
        let e = parse(r#"[{"scan":"s","path_id":7,"path":["a"],"heading":0,"instr"#).unwrap_err();
        assert!(e.to_string().contains("line 1"), "{e}");
        let e = parse(r#"[{"scan":"s","path":["a"],"heading":0,"instructions":[]}]"#).unwrap_err();
        assert!(e.to_string().contains("`path_id`"), "{e}");
    }
}
