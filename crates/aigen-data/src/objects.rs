//! Objects seen from viewpoints: REVERIE's boxes (the merged `BBoxes.json` that DUET reads, or
//! the original one-file-per-viewpoint layout) and detector output ([`crate::detections`]), all
//! behind one [`ObjectSource`] trait.
//!
//! A view index follows the 36-view convention (`ix = 12*e + k`, formats.md). REVERIE lists the
//! objects within 3 m of each viewpoint; an object with no visible view is kept (it is "near")
//! but never reported as visible.

use crate::detections::{self, DetectionOptions, DetectionReport};
use crate::error::{DataError, Result};
use crate::ids::{scan_viewpoint_key, ScanId, ViewpointId};
use crate::json::{self, Record};
use serde_json::Value;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// Number of discrete views of a panorama.
pub const VIEWS: usize = 36;

/// One object near a viewpoint, with the views it appears in.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewpointObject {
    /// Object id: REVERIE's `objId` (unique within a scan), or a detector's id.
    pub obj_id: String,
    /// Class name as the source spells it (REVERIE joins compound names with `#`).
    pub name: String,
    /// View indices (0..36) in which the object is visible, each with its box
    /// `[x, y, w, h]` in pixels of the view when known.
    pub views: Vec<(usize, Option<[f64; 4]>)>,
}

impl ViewpointObject {
    /// The name as words: `window#frame` -> `window frame`, `_` -> space.
    pub fn display_name(&self) -> String {
        display_name(&self.name)
    }

    pub fn visible_in(&self, view: usize) -> bool {
        self.views.iter().any(|&(v, _)| v == view)
    }
}

pub fn display_name(name: &str) -> String {
    name.replace(['#', '_'], " ")
}

/// What every object source can answer. Results are sorted (by object id) so they never
/// depend on file order or hashing.
pub trait ObjectSource {
    /// All objects listed at a viewpoint (visible or not); empty if the viewpoint has none.
    fn viewpoint_objects(&self, scan: &ScanId, vp: &ViewpointId) -> &[ViewpointObject];

    /// Objects visible in one view of a viewpoint.
    fn view_objects(&self, scan: &ScanId, vp: &ViewpointId, view: usize) -> Vec<&ViewpointObject> {
        self.viewpoint_objects(scan, vp)
            .iter()
            .filter(|o| o.visible_in(view))
            .collect()
    }

    /// Objects visible in any view of the viewpoint's panorama.
    fn panorama_objects(&self, scan: &ScanId, vp: &ViewpointId) -> Vec<&ViewpointObject> {
        self.viewpoint_objects(scan, vp)
            .iter()
            .filter(|o| !o.views.is_empty())
            .collect()
    }
}

/// An in-memory table of objects per `<scan>_<viewpoint>`.
#[derive(Clone, Debug, Default)]
pub struct ObjectTable {
    by_viewpoint: HashMap<String, Vec<ViewpointObject>>,
}

impl ObjectSource for ObjectTable {
    fn viewpoint_objects(&self, scan: &ScanId, vp: &ViewpointId) -> &[ViewpointObject] {
        self.by_viewpoint
            .get(&scan_viewpoint_key(scan, vp))
            .map(Vec::as_slice)
            .unwrap_or(&[])
    }
}

impl ObjectTable {
    /// SHA-256 of the table's contents (viewpoints in sorted order; ids, names, views and box
    /// coordinates bit for bit), whatever file or format it was read from: what a generation
    /// job records so that a resume with other boxes is refused.
    pub fn digest(&self) -> String {
        let mut keys: Vec<&String> = self.by_viewpoint.keys().collect();
        keys.sort();
        let mut text = String::new();
        for k in keys {
            text.push_str(k);
            text.push('\n');
            for o in &self.by_viewpoint[k] {
                text.push_str(&format!("\t{}\t{}", o.obj_id, o.name));
                for (view, bbox) in &o.views {
                    text.push_str(&format!("\t{view}"));
                    if let Some(b) = bbox {
                        for x in b {
                            text.push_str(&format!(",{:016x}", x.to_bits()));
                        }
                    }
                }
                text.push('\n');
            }
        }
        crate::digest::sha256_hex(text.as_bytes())
    }

    pub fn len(&self) -> usize {
        self.by_viewpoint.len()
    }

    pub fn is_empty(&self) -> bool {
        self.by_viewpoint.is_empty()
    }

    /// Number of (viewpoint, object) entries.
    pub fn entry_count(&self) -> usize {
        self.by_viewpoint.values().map(Vec::len).sum()
    }

    /// Adds the objects of one viewpoint (sorted by id; an existing entry is an error).
    pub fn insert(
        &mut self,
        key: String,
        mut objects: Vec<ViewpointObject>,
        context: &str,
    ) -> Result<()> {
        objects.sort_by(|a, b| natural_id_cmp(&a.obj_id, &b.obj_id));
        if self.by_viewpoint.insert(key.clone(), objects).is_some() {
            return Err(DataError::invalid(
                context,
                format!("viewpoint `{key}` listed twice"),
            ));
        }
        Ok(())
    }

    /// Iterates `(scan_viewpoint key, objects)` in key order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &[ViewpointObject])> {
        let mut keys: Vec<&String> = self.by_viewpoint.keys().collect();
        keys.sort();
        keys.into_iter()
            .map(|k| (k.as_str(), self.by_viewpoint[k].as_slice()))
    }

    /// REVERIE's `obj2vps`: for each `(scan, objId)`, the viewpoints from which the object is
    /// visible in at least one view (sorted).
    pub fn object_viewpoints(&self) -> BTreeMap<(String, String), Vec<ViewpointId>> {
        let mut out: BTreeMap<(String, String), Vec<ViewpointId>> = BTreeMap::new();
        for (key, objects) in &self.by_viewpoint {
            let Some((scan, vp)) = split_key(key) else {
                continue;
            };
            for o in objects.iter().filter(|o| !o.views.is_empty()) {
                out.entry((scan.to_owned(), o.obj_id.clone()))
                    .or_default()
                    .push(ViewpointId::from(vp));
            }
        }
        for v in out.values_mut() {
            v.sort();
        }
        out
    }

    /// The name of a REVERIE target object as listed at a viewpoint.
    pub fn object_name(&self, scan: &ScanId, vp: &ViewpointId, obj_id: &str) -> Option<&str> {
        self.viewpoint_objects(scan, vp)
            .iter()
            .find(|o| o.obj_id == obj_id)
            .map(|o| o.name.as_str())
    }

    /// Reads an object source by its shape, detections with the default
    /// [`DetectionOptions`] (see [`Self::load_with`]).
    pub fn load(path: &Path) -> Result<ObjectTable> {
        Ok(Self::load_with(path, &DetectionOptions::default())?.0)
    }

    /// Reads an object source by its shape: detections ([`crate::detections`]: a directory
    /// of `*.jsonl` or of HM3D-AutoVLN per-scan folders, JSON lines whose first record has
    /// `scanvp`, or any file named `.jsonl` in any case), a directory of per-viewpoint REVERIE
    /// files ([`Self::load_reverie_dir`]), else REVERIE's merged `BBoxes.json`. Detections come
    /// with the report of what their filters dropped.
    pub fn load_with(
        path: &Path,
        options: &DetectionOptions,
    ) -> Result<(ObjectTable, Option<DetectionReport>)> {
        if path.is_dir() {
            let files = detections::detection_files(path)?;
            if files.is_empty() {
                return Ok((Self::load_reverie_dir(path)?, None));
            }
            let (t, r) = detections::load_detection_files(&files, options)?;
            return Ok((t, Some(r)));
        }
        let named = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("jsonl"));
        let detections = match json::json_shape(path)? {
            json::JsonShape::Lines { first_keys } => {
                named || first_keys.iter().any(|k| k == "scanvp")
            }
            _ => named,
        };
        if detections {
            let (t, r) = detections::load_detections(path, options)?;
            Ok((t, Some(r)))
        } else {
            Ok((Self::load_reverie_merged(path)?, None))
        }
    }

    /// Reads REVERIE's merged `BBoxes.json`: `{"<scan>_<vp>": {objId: {name, visible_pos, bbox2d}}}`.
    pub fn load_reverie_merged(path: &Path) -> Result<ObjectTable> {
        let value = json::read_json(path)?;
        let map = value.as_object().ok_or_else(|| {
            DataError::field(
                path,
                "<file>",
                "<root>",
                "expected an object keyed by `<scan>_<viewpoint>`",
            )
        })?;
        let mut table = ObjectTable::default();
        for (key, objects) in map {
            if split_key(key).is_none() {
                return Err(DataError::field(
                    path,
                    key.clone(),
                    "<key>",
                    "expected `<scan>_<viewpoint>`",
                ));
            }
            let parsed = parse_reverie_objects(path, key, objects)?;
            table.insert(key.clone(), parsed, &path.display().to_string())?;
        }
        Ok(table)
    }

    /// Reads the original REVERIE layout: a directory of `<scan>_<vp>.json`, each
    /// `{vp: {objId: {...}}}`.
    pub fn load_reverie_dir(dir: &Path) -> Result<ObjectTable> {
        let entries = std::fs::read_dir(dir).map_err(|source| DataError::Io {
            path: dir.to_owned(),
            source,
        })?;
        let mut files: Vec<_> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        files.sort();
        let mut table = ObjectTable::default();
        for file in files {
            let stem = file
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let Some((scan, vp)) = split_key(&stem) else {
                return Err(DataError::field(
                    &file,
                    stem,
                    "<file name>",
                    "expected `<scan>_<viewpoint>.json`",
                ));
            };
            let value = json::read_json(&file)?;
            let inner = value
                .as_object()
                .filter(|m| m.len() == 1)
                .and_then(|m| m.get(vp))
                .ok_or_else(|| {
                    DataError::field(
                        &file,
                        stem.clone(),
                        vp,
                        "expected `{viewpoint: {objId: ...}}`",
                    )
                })?;
            let parsed = parse_reverie_objects(&file, &stem, inner)?;
            table.insert(
                scan_viewpoint_key(&ScanId::from(scan), &ViewpointId::from(vp)),
                parsed,
                &file.display().to_string(),
            )?;
        }
        Ok(table)
    }

    /// Serialises in the merged REVERIE layout (used by the demo world).
    pub fn to_reverie_merged_json(&self) -> Value {
        let mut root = serde_json::Map::new();
        for (key, objects) in self.iter() {
            let mut m = serde_json::Map::new();
            for o in objects {
                let pos: Vec<usize> = o.views.iter().map(|v| v.0).collect();
                let boxes: Vec<Value> = o
                    .views
                    .iter()
                    .map(|v| {
                        v.1.map(|b| serde_json::json!([b[0], b[1], b[2], b[3]]))
                            .unwrap_or(Value::Null)
                    })
                    .collect();
                m.insert(
                    o.obj_id.clone(),
                    serde_json::json!({"name": o.name, "visible_pos": pos, "bbox2d": boxes}),
                );
            }
            root.insert(key.to_owned(), Value::Object(m));
        }
        Value::Object(root)
    }
}

/// Splits `<scan>_<viewpoint>` at the last underscore (scan ids of HM3D contain `-`, not `_`).
pub fn split_key(key: &str) -> Option<(&str, &str)> {
    key.rsplit_once('_')
        .filter(|(s, v)| !s.is_empty() && !v.is_empty())
}

fn parse_reverie_objects(path: &Path, key: &str, value: &Value) -> Result<Vec<ViewpointObject>> {
    let map = value.as_object().ok_or_else(|| {
        DataError::field(path, key, "<objects>", "expected an object keyed by objId")
    })?;
    let mut out = Vec::with_capacity(map.len());
    for (obj_id, entry) in map {
        let rec = Record::new(path, format!("{key} object {obj_id}"), entry)?;
        let name = rec.str("name")?.to_owned();
        let pos = rec.array("visible_pos")?;
        let boxes = rec.array("bbox2d")?;
        if boxes.len() != pos.len() {
            return Err(rec.err(
                "bbox2d",
                format!("{} boxes for {} visible views", boxes.len(), pos.len()),
            ));
        }
        let mut views = Vec::with_capacity(pos.len());
        for (i, (p, b)) in pos.iter().zip(boxes).enumerate() {
            let view = p
                .as_u64()
                .filter(|&v| (v as usize) < VIEWS)
                .ok_or_else(|| {
                    rec.err(
                        &format!("visible_pos[{i}]"),
                        format!("not a view index 0..35: {p}"),
                    )
                })?;
            let bbox = match b {
                Value::Null => None,
                Value::Array(a) if a.len() == 4 && a.iter().all(Value::is_number) => {
                    let f: Vec<f64> = a.iter().filter_map(Value::as_f64).collect();
                    Some([f[0], f[1], f[2], f[3]])
                }
                _ => return Err(rec.err(&format!("bbox2d[{i}]"), "expected [x, y, w, h]")),
            };
            views.push((view as usize, bbox));
        }
        out.push(ViewpointObject {
            obj_id: obj_id.clone(),
            name,
            views,
        });
    }
    Ok(out)
}

/// Orders numeric ids numerically (`9` < `10`), others lexically after them.
fn natural_id_cmp(a: &str, b: &str) -> std::cmp::Ordering {
    match (a.parse::<u64>(), b.parse::<u64>()) {
        (Ok(x), Ok(y)) => x.cmp(&y),
        (Ok(_), Err(_)) => std::cmp::Ordering::Less,
        (Err(_), Ok(_)) => std::cmp::Ordering::Greater,
        _ => a.cmp(b),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn merged_layout_views_and_obj2vps() {
        let d = tempfile::tempdir().unwrap();
        let p = write(
            d.path(),
            "b.json",
            r#"{"s_a": {"10": {"name": "window#frame", "visible_pos": [3, 15], "bbox2d": [[1,2,3,4],[5,6,7,8]]},
            "9": {"name": "chair", "visible_pos": [], "bbox2d": []}}, "s_b": {"10": {"name": "window#frame", "visible_pos": [0], "bbox2d": [[0,0,1,1]]}}}"#,
        );
        let t = ObjectTable::load_reverie_merged(&p).unwrap();
        let (s, a) = (ScanId::from("s"), ViewpointId::from("a"));
        assert_eq!(t.viewpoint_objects(&s, &a)[0].obj_id, "9");
        assert_eq!(t.view_objects(&s, &a, 15)[0].display_name(), "window frame");
        assert!(t.view_objects(&s, &a, 4).is_empty());
        assert_eq!(t.panorama_objects(&s, &a).len(), 1);
        let o2v = t.object_viewpoints();
        assert_eq!(o2v[&("s".into(), "10".into())].len(), 2);
        assert!(!o2v.contains_key(&("s".into(), "9".into())));
        let back = ObjectTable::load_reverie_merged(&write(
            d.path(),
            "c.json",
            &t.to_reverie_merged_json().to_string(),
        ))
        .unwrap();
        assert_eq!(back.viewpoint_objects(&s, &a), t.viewpoint_objects(&s, &a));
    }

    #[test]
    fn bad_entries_name_the_key_and_field() {
        let d = tempfile::tempdir().unwrap();
        let p = write(
            d.path(),
            "b.json",
            r#"{"s_a": {"10": {"name": "x", "visible_pos": [36], "bbox2d": [[1,2,3,4]]}}}"#,
        );
        let e = ObjectTable::load_reverie_merged(&p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("s_a object 10") && e.contains("visible_pos[0]"),
            "{e}"
        );
        let p = write(
            d.path(),
            "c.json",
            r#"{"s_a": {"10": {"name": "x", "visible_pos": [3], "bbox2d": []}}}"#,
        );
        assert!(ObjectTable::load_reverie_merged(&p)
            .unwrap_err()
            .to_string()
            .contains("bbox2d"));
    }

    #[test]
    fn detections_nested_and_flat() {
        let d = tempfile::tempdir().unwrap();
        let mut views = vec!["[]".to_string(); 36];
        views[4] = r#"[{"class": "sofa", "xyxy": [0, 0, 10, 20], "score": 0.9}]"#.into();
        let line1 = format!(r#"{{"scanvp": "s_a", "bboxes": [{}]}}"#, views.join(","));
        let line2 = r#"{"scanvp": "s_b", "bboxes": [{"id": 7, "name": "lamp", "view_id": 3}, {"id": 7, "name": "lamp", "view_id": 4}]}"#;
        let p = write(d.path(), "det.jsonl", &format!("{line1}\n{line2}\n"));
        let t = detections::load_detections(&p, &DetectionOptions::default())
            .map(|(t, _)| t)
            .unwrap();
        let s = ScanId::from("s");
        let a = t.view_objects(&s, &ViewpointId::from("a"), 4);
        assert_eq!(
            (a[0].name.as_str(), a[0].views[0].1),
            ("sofa", Some([0.0, 0.0, 10.0, 20.0]))
        );
        let b = t.viewpoint_objects(&s, &ViewpointId::from("b"));
        assert_eq!(b.len(), 1);
        assert_eq!(b[0].views.len(), 2);
        let p = write(
            d.path(),
            "bad.jsonl",
            "{\"scanvp\": \"s_b\", \"bboxes\": [{\"class\": \"x\"}]}\n",
        );
        let e = detections::load_detections(&p, &DetectionOptions::default())
            .map(|(t, _)| t)
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 1") && e.contains("view_id"), "{e}");
    }
}
