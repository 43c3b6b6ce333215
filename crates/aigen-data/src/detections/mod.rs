//! Detector output as objects: the detections JSON-lines format (docs/formats.md,
//! "Detections") in the three layouts HM3D-AutoVLN released, a label map for integer classes,
//! and the depth and score filters, whose drops are counted in a [`DetectionReport`] so that
//! nothing is dropped without a number saying so.

use crate::error::{DataError, Result};
use crate::json::{self, Record};
use crate::objects::{split_key, ObjectTable, ViewpointObject, VIEWS};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub mod import;
mod labels;

pub use labels::{first_synonym, LabelMap};

/// REVERIE lists the objects within 3 m of a viewpoint; detections farther away are walls and
/// furniture of other rooms, which must not become goals.
pub const DEFAULT_MAX_DEPTH_M: f64 = 3.0;
/// Mask2Former keeps segments of confidence 0.8 by default; 0.5 drops only the clearly unsure.
pub const DEFAULT_MIN_SCORE: f64 = 0.5;

/// The file of a scan in HM3D-AutoVLN's per-scan layout, by preference: merged by 3D object
/// (ids shared across views) before the raw per-view detections.
pub const AUTOVLN_FILES: [&str; 2] = ["view_bboxes_merged_by_3d.jsonl", "view_bboxes.jsonl"];

/// How detections are read: the label map and the two filters (`None` keeps every box).
#[derive(Clone, Debug, PartialEq)]
pub struct DetectionOptions {
    pub labels: LabelMap,
    pub max_depth_m: Option<f64>,
    pub min_score: Option<f64>,
}

impl Default for DetectionOptions {
    fn default() -> Self {
        DetectionOptions {
            labels: LabelMap::ade20k(),
            max_depth_m: Some(DEFAULT_MAX_DEPTH_M),
            min_score: Some(DEFAULT_MIN_SCORE),
        }
    }
}

/// What reading detections kept and dropped, box by box.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct DetectionReport {
    pub files: usize,
    pub viewpoints: usize,
    pub boxes: usize,
    pub kept: usize,
    /// Dropped: farther than the depth limit (checked first).
    pub too_far: usize,
    /// Dropped: under the score limit.
    pub low_score: usize,
    /// Kept without a depth (the depth filter could not judge them).
    pub no_depth: usize,
    /// Kept without a score.
    pub no_score: usize,
    /// Objects after merging boxes of one object id.
    pub objects: usize,
    pub max_depth_m: Option<f64>,
    pub min_score: Option<f64>,
}

impl std::fmt::Display for DetectionReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} file(s), {} viewpoint(s), {} box(es): kept {} as {} object(s)",
            self.files, self.viewpoints, self.boxes, self.kept, self.objects
        )?;
        match self.max_depth_m {
            Some(d) => write!(f, "; dropped {} farther than {d} m", self.too_far)?,
            None => write!(f, "; no depth limit")?,
        }
        match self.min_score {
            Some(s) => write!(f, ", {} scored under {s}", self.low_score)?,
            None => write!(f, ", no score limit")?,
        }
        write!(
            f,
            "; kept without depth: {}, without score: {}",
            self.no_depth, self.no_score
        )
    }
}

/// The detection files under `dir`: its `*.jsonl` files, else HM3D-AutoVLN's per-scan
/// subdirectories (`<dir>/<scan>/` + the first of [`AUTOVLN_FILES`] present). Empty when the
/// directory holds neither (it may be REVERIE's per-viewpoint layout).
pub fn detection_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let io = |source| DataError::Io {
        path: dir.to_owned(),
        source,
    };
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io)?
        .map(|e| e.map(|e| e.path()))
        .collect::<std::io::Result<_>>()
        .map_err(io)?;
    entries.sort();
    let is_jsonl = |p: &Path| {
        p.is_file()
            && p.extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("jsonl"))
    };
    let direct: Vec<PathBuf> = entries.iter().filter(|p| is_jsonl(p)).cloned().collect();
    if !direct.is_empty() {
        return Ok(direct);
    }
    Ok(entries
        .iter()
        .filter(|p| p.is_dir())
        .filter_map(|d| {
            AUTOVLN_FILES
                .iter()
                .map(|f| d.join(f))
                .find(|f| f.is_file())
        })
        .collect())
}

/// Reads detections from a file or a directory of them ([`detection_files`]).
pub fn load_detections(
    path: &Path,
    options: &DetectionOptions,
) -> Result<(ObjectTable, DetectionReport)> {
    if !path.is_dir() {
        return load_detection_files(&[path.to_owned()], options);
    }
    let files = detection_files(path)?;
    if files.is_empty() {
        return Err(DataError::invalid(
            path.display().to_string(),
            format!(
                "no detections here: expected *.jsonl files or <scan>/{} (or {}) subdirectories",
                AUTOVLN_FILES[0], AUTOVLN_FILES[1]
            ),
        ));
    }
    load_detection_files(&files, options)
}

/// Reads detection files into one table (a viewpoint listed twice is an error).
pub fn load_detection_files(
    files: &[PathBuf],
    options: &DetectionOptions,
) -> Result<(ObjectTable, DetectionReport)> {
    let mut table = ObjectTable::default();
    let mut report = DetectionReport {
        max_depth_m: options.max_depth_m,
        min_score: options.min_score,
        ..DetectionReport::default()
    };
    for file in files {
        read_file(file, options, &mut table, &mut report)?;
        report.files += 1;
    }
    report.objects = table.entry_count();
    Ok((table, report))
}

fn read_file(
    path: &Path,
    options: &DetectionOptions,
    table: &mut ObjectTable,
    report: &mut DetectionReport,
) -> Result<()> {
    for item in json::jsonl_values(path)? {
        let (line_no, value) = item?;
        let rec = Record::new(path, format!("line {line_no}"), &value)?;
        let key = rec.str("scanvp")?.to_owned();
        if split_key(&key).is_none() {
            return Err(rec.err("scanvp", "expected `<scan>_<viewpoint>`"));
        }
        let rec = Record {
            id: format!("line {line_no} ({key})"),
            ..rec
        };
        let mut reader = BoxReader {
            rec: &rec,
            options,
            report,
            objects: BTreeMap::new(),
        };
        match rec.get("bboxes")? {
            Value::Array(list)
                if list.len() == VIEWS && list.iter().all(Value::is_array) =>
            {
                for (view, boxes) in list.iter().enumerate() {
                    for (k, b) in boxes.as_array().into_iter().flatten().enumerate() {
                        reader.read(b, Some(view), None, k, &format!("bboxes[{view}][{k}]"))?;
                    }
                }
            }
            Value::Array(list) => {
                for (k, b) in list.iter().enumerate() {
                    reader.read(b, None, None, k, &format!("bboxes[{k}]"))?;
                }
            }
            Value::Object(groups) => {
                for (obj_id, boxes) in groups {
                    let field = format!("bboxes.{obj_id}");
                    let boxes = boxes
                        .as_array()
                        .ok_or_else(|| rec.err(&field, "expected a list of boxes"))?;
                    for (k, b) in boxes.iter().enumerate() {
                        reader.read(b, None, Some(obj_id), k, &format!("{field}[{k}]"))?;
                    }
                }
            }
            other => {
                return Err(rec.err(
                    "bboxes",
                    format!(
                        "expected 36 per-view lists, a list of boxes with view_id, or an object of boxes by obj_id; found {}",
                        json::kind(other)
                    ),
                ))
            }
        }
        let objects = reader.objects.into_values().collect();
        table.insert(key, objects, &rec.id)?;
        report.viewpoints += 1;
    }
    Ok(())
}

/// Reads the boxes of one viewpoint into objects, filtering and counting as it goes.
struct BoxReader<'a, 'r> {
    rec: &'a Record<'r>,
    options: &'a DetectionOptions,
    report: &'a mut DetectionReport,
    objects: BTreeMap<String, ViewpointObject>,
}

impl BoxReader<'_, '_> {
    /// One box: `view` is known in the per-view layout, `group_id` in the grouped one; `k` is
    /// the box's position in its list.
    fn read(
        &mut self,
        value: &Value,
        view: Option<usize>,
        group_id: Option<&str>,
        k: usize,
        field: &str,
    ) -> Result<()> {
        let rec = self.rec;
        let sub = |name: &str| format!("{field}.{name}");
        // `id` is the object id where a box names its own view (flat and grouped layouts), a
        // segment id within its view in the per-view layout.
        let id_names_object = view.is_none();
        let b = match value {
            Value::Object(map) => map,
            other => {
                return Err(rec.err(
                    field,
                    format!("expected a box object, found {}", json::kind(other)),
                ))
            }
        };
        let view = match (view, b.get("view_id")) {
            (Some(v), _) => v,
            (None, Some(v)) => v
                .as_u64()
                .filter(|&v| (v as usize) < VIEWS)
                .ok_or_else(|| rec.err(&sub("view_id"), format!("not a view index 0..35: {v}")))?
                as usize,
            (None, None) => {
                return Err(rec.err(
                    &sub("view_id"),
                    "missing (a flat list of boxes needs each box's view)",
                ))
            }
        };
        self.report.boxes += 1;
        let depth = number(rec, b, &sub("depth"), "depth")?;
        let score = number(rec, b, &sub("score"), "score")?;
        if let Some(d) = depth {
            if d < 0.0 {
                return Err(rec.err(
                    &sub("depth"),
                    format!("a depth in metres must not be negative: {d}"),
                ));
            }
        }
        if let Some(s) = score {
            if !(0.0..=1.0).contains(&s) {
                return Err(rec.err(
                    &sub("score"),
                    format!("a detection score must lie in [0, 1]: {s}"),
                ));
            }
        }
        let name = self.name(b, field)?;
        let id_field = ["obj_id", "id"]
            .into_iter()
            .find(|&k| b.contains_key(k) && (k == "obj_id" || id_names_object));
        let obj_id = match (group_id, id_field) {
            (Some(g), _) => object_id(
                rec,
                &format!("{field} (its group)"),
                &Value::String(g.to_owned()),
            )?,
            (None, Some(k)) => object_id(rec, &sub(k), &b[k])?,
            (None, None) => {
                let local = match b.get("id") {
                    Some(v) => v.as_u64().filter(|&i| i < 1000).ok_or_else(|| {
                        rec.err(
                            &sub("id"),
                            format!("a segment id must be an integer 0..999: {v}"),
                        )
                    })?,
                    None => k as u64,
                };
                (1000 * view as u64 + local).to_string()
            }
        };
        let bbox = match b.get("xyxy") {
            None | Some(Value::Null) => None,
            Some(Value::Array(a)) if a.len() == 4 && a.iter().all(Value::is_number) => {
                let v: Vec<f64> = a.iter().filter_map(Value::as_f64).collect();
                if v[2] < v[0] || v[3] < v[1] {
                    return Err(rec.err(&sub("xyxy"), "x2 < x1 or y2 < y1"));
                }
                Some([v[0], v[1], v[2] - v[0], v[3] - v[1]])
            }
            Some(_) => return Err(rec.err(&sub("xyxy"), "expected [x1, y1, x2, y2]")),
        };
        // Filters after validation, so a bad box is an error even when it would be dropped.
        if let (Some(limit), Some(d)) = (self.options.max_depth_m, depth) {
            if d > limit {
                self.report.too_far += 1;
                return Ok(());
            }
        }
        if let (Some(limit), Some(s)) = (self.options.min_score, score) {
            if s < limit {
                self.report.low_score += 1;
                return Ok(());
            }
        }
        self.report.kept += 1;
        self.report.no_depth += usize::from(depth.is_none());
        self.report.no_score += usize::from(score.is_none());
        let area = |b: &Option<[f64; 4]>| b.map_or(0.0, |b| b[2] * b[3]);
        match self.objects.get_mut(&obj_id) {
            Some(o) => {
                if o.name != name {
                    return Err(rec.err(
                        field,
                        format!("object {obj_id} is named both `{}` and `{name}`", o.name),
                    ));
                }
                // Several segments of one object in one view: the largest box stands for it.
                match o.views.iter().position(|&(v, _)| v == view) {
                    Some(i) if area(&o.views[i].1) >= area(&bbox) => {}
                    Some(i) => o.views[i] = (view, bbox),
                    None => o.views.push((view, bbox)),
                }
            }
            None => {
                let o = ViewpointObject {
                    obj_id: obj_id.clone(),
                    name,
                    views: vec![(view, bbox)],
                };
                self.objects.insert(obj_id, o);
            }
        }
        Ok(())
    }

    /// `name`, else `class` as a name or as an id in the label map.
    fn name(&self, b: &serde_json::Map<String, Value>, field: &str) -> Result<String> {
        let rec = self.rec;
        let name = match (b.get("name"), b.get("class")) {
            (Some(Value::String(n)), _) => first_synonym(n).to_owned(),
            (Some(other), _) => {
                return Err(rec.err(
                    &format!("{field}.name"),
                    format!("expected a string, found {}", json::kind(other)),
                ))
            }
            (None, Some(Value::String(n))) => first_synonym(n).to_owned(),
            (None, Some(v @ Value::Number(_))) => {
                let id = v.as_u64().ok_or_else(|| {
                    rec.err(
                        &format!("{field}.class"),
                        format!("a class id must be a non-negative integer: {v}"),
                    )
                })?;
                self.options
                    .labels
                    .name(id)
                    .ok_or_else(|| {
                        rec.err(
                            &format!("{field}.class"),
                            format!(
                                "class {id} is not in the label map {} ({} classes; give another with --labels FILE)",
                                self.options.labels.source,
                                self.options.labels.len()
                            ),
                        )
                    })?
                    .to_owned()
            }
            (None, Some(other)) => {
                return Err(rec.err(
                    &format!("{field}.class"),
                    format!("expected a name or a class id, found {}", json::kind(other)),
                ))
            }
            (None, None) => {
                return Err(rec.err(
                    &format!("{field}.name"),
                    "missing (give `name`, or `class`)",
                ))
            }
        };
        if name.is_empty() {
            return Err(rec.err(&format!("{field}.name"), "empty class name"));
        }
        Ok(name)
    }
}

fn number(
    rec: &Record,
    b: &serde_json::Map<String, Value>,
    field: &str,
    key: &str,
) -> Result<Option<f64>> {
    match b.get(key) {
        None | Some(Value::Null) => Ok(None),
        Some(v) => v
            .as_f64()
            .filter(|x| x.is_finite())
            .map(Some)
            .ok_or_else(|| rec.err(field, format!("expected a finite number, found {v}"))),
    }
}

/// An object id as DUET takes it: a non-negative integer, or a string that is a usable id and
/// holds no `_` (DUET splits `instr_id` on `_`).
fn object_id(rec: &Record, field: &str, v: &Value) -> Result<String> {
    let id = match v {
        Value::Number(n) => n.as_u64().map(|n| n.to_string()).ok_or_else(|| {
            rec.err(
                field,
                format!("an object id must be a non-negative integer or a string: {n}"),
            )
        })?,
        Value::String(s) => s.clone(),
        other => {
            return Err(rec.err(
                field,
                format!("expected an object id, found {}", json::kind(other)),
            ))
        }
    };
    json::check_id(&id).map_err(|m| rec.err(field, format!("{m}: `{id}`")))?;
    if id.contains('_') {
        return Err(rec.err(
            field,
            format!("object id `{id}` contains `_` (DUET splits instr_id on `_`)"),
        ));
    }
    Ok(id)
}

#[cfg(test)]
mod tests;
