//! Common detector outputs converted into the detections format (flat layout, one line per
//! viewpoint, sorted): COCO detection results and COCO-panoptic segment lists. Images are
//! found by their file names in `aigen features extract`'s layout,
//! `<scan>/<viewpoint>_rgb/<ix>.<ext>`, so each box lands on its viewpoint and view.

use super::LabelMap;
use crate::error::{DataError, Result};
use crate::json::{self, Record};
use crate::objects::VIEWS;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;

/// `(scan, viewpoint, view)` of an image file name in the views layout.
pub fn parse_view_path(name: &str) -> Option<(String, String, usize)> {
    let parts: Vec<&str> = name.split(['/', '\\']).filter(|p| !p.is_empty()).collect();
    let [.., scan, vp, file] = parts.as_slice() else {
        return None;
    };
    let vp = vp.strip_suffix("_rgb").unwrap_or(vp);
    let stem = file.rsplit_once('.').map_or(*file, |(s, _)| s);
    let view: usize = stem.parse().ok().filter(|&v| v < VIEWS)?;
    if scan.contains('_') || vp.is_empty() || vp.contains('_') {
        return None;
    }
    Some((scan.to_string(), vp.to_string(), view))
}

const LAYOUT: &str = "expected `<scan>/<viewpoint>_rgb/<ix>.<ext>` with ix 0..35";

/// Boxes gathered per `<scan>_<viewpoint>` and view, in input order within a view.
#[derive(Default)]
struct Gathered {
    by_vp: BTreeMap<String, BTreeMap<usize, Vec<Value>>>,
}

impl Gathered {
    fn touch(&mut self, scanvp: &str) {
        self.by_vp.entry(scanvp.to_owned()).or_default();
    }

    fn push(&mut self, scanvp: &str, view: usize, b: Value) {
        self.by_vp
            .entry(scanvp.to_owned())
            .or_default()
            .entry(view)
            .or_default()
            .push(b);
    }

    fn lines(self) -> Vec<Value> {
        self.by_vp
            .into_iter()
            .map(|(scanvp, views)| {
                let boxes: Vec<Value> = views.into_values().flatten().collect();
                json!({"scanvp": scanvp, "bboxes": boxes})
            })
            .collect()
    }
}

/// The `images` of a COCO file: id (as text) to `(scan_viewpoint, view)`; every viewpoint
/// named is touched so that one with no detections still gets its (empty) line.
fn images(
    path: &Path,
    root: &Value,
    out: &mut Gathered,
) -> Result<BTreeMap<String, (String, usize)>> {
    let list = root_list(path, root, "images", "expected a list of {id, file_name}")?;
    let mut by_id = BTreeMap::new();
    for (i, v) in list.iter().enumerate() {
        let rec = Record::new(path, format!("images[{i}]"), v)?;
        let id = id_text(&rec, "id")?;
        let name = rec.str("file_name")?;
        let (scan, vp, view) = parse_view_path(name)
            .ok_or_else(|| rec.err("file_name", format!("`{name}`: {LAYOUT}")))?;
        let scanvp = format!("{scan}_{vp}");
        out.touch(&scanvp);
        if by_id.insert(id.clone(), (scanvp, view)).is_some() {
            return Err(rec.err("id", format!("image id {id} listed twice")));
        }
    }
    Ok(by_id)
}

/// The list under `key` at the top of a COCO file.
fn root_list<'v>(
    path: &Path,
    root: &'v Value,
    key: &str,
    expected: &str,
) -> Result<&'v Vec<Value>> {
    root.get(key)
        .and_then(Value::as_array)
        .ok_or_else(|| DataError::field(path, "<root>", key, expected))
}

/// `categories` of a COCO file as a label map, if it has them.
fn categories(path: &Path, root: &Value) -> Result<Option<LabelMap>> {
    let Some(list) = root.get("categories").and_then(Value::as_array) else {
        return Ok(None);
    };
    let mut map = serde_json::Map::new();
    for (i, v) in list.iter().enumerate() {
        let rec = Record::new(path, format!("categories[{i}]"), v)?;
        map.insert(
            rec.u64("id")?.to_string(),
            Value::String(rec.str("name")?.to_owned()),
        );
    }
    let mut labels = LabelMap::from_value(path, &Value::Object(map))?;
    labels.source = format!("{} categories", path.display());
    Ok(Some(labels))
}

fn id_text(rec: &Record, field: &str) -> Result<String> {
    match rec.get(field)? {
        Value::Number(n) if n.is_u64() => Ok(n.to_string()),
        Value::String(s) => Ok(s.clone()),
        other => Err(rec.err(
            field,
            format!("expected an image id, found {}", json::kind(other)),
        )),
    }
}

fn class_name(rec: &Record, field: &str, id: u64, labels: &LabelMap) -> Result<String> {
    labels.name(id).map(str::to_owned).ok_or_else(|| {
        rec.err(
            field,
            format!(
                "category {id} is not in the label map {} ({} classes)",
                labels.source,
                labels.len()
            ),
        )
    })
}

/// `[x, y, w, h]` as `[x1, y1, x2, y2]`.
fn xyxy(rec: &Record, field: &str) -> Result<[f64; 4]> {
    let v = rec.f64_array(field)?;
    match v.as_slice() {
        &[x, y, w, h] if w >= 0.0 && h >= 0.0 => Ok([x, y, x + w, y + h]),
        _ => Err(rec.err(
            field,
            "expected [x, y, width, height] with width, height >= 0",
        )),
    }
}

fn score(rec: &Record) -> Result<Option<f64>> {
    match rec.opt_f64("score")? {
        Some(s) if !(0.0..=1.0).contains(&s) => Err(rec.err(
            "score",
            format!("a detection score must lie in [0, 1]: {s}"),
        )),
        s => Ok(s),
    }
}

/// COCO detection results (`[{image_id, category_id, bbox: [x, y, w, h], score}]`) with the
/// COCO file naming the images (and, unless `labels`, the categories). Object ids are
/// `1000*view + k`, k the box's place among its view's results.
pub fn coco(results: &Path, images_file: &Path, labels: Option<&LabelMap>) -> Result<Vec<Value>> {
    let root = json::read_json(images_file)?;
    let mut out = Gathered::default();
    let by_id = images(images_file, &root, &mut out)?;
    let own = categories(images_file, &root)?;
    let labels = labels.or(own.as_ref()).ok_or_else(|| {
        DataError::field(
            images_file,
            "<root>",
            "categories",
            "missing: give the categories or --labels FILE",
        )
    })?;
    let list = json::read_json(results)?;
    let list = list.as_array().ok_or_else(|| {
        DataError::field(
            results,
            "<root>",
            "<list>",
            "expected a list of {image_id, category_id, bbox, score}",
        )
    })?;
    let mut per_view: BTreeMap<(String, usize), u64> = BTreeMap::new();
    for (i, v) in list.iter().enumerate() {
        let rec = Record::new(results, format!("[{i}]"), v)?;
        let image = id_text(&rec, "image_id")?;
        let (scanvp, view) = by_id
            .get(&image)
            .ok_or_else(|| {
                rec.err(
                    "image_id",
                    format!("image {image} is not in {}", images_file.display()),
                )
            })?
            .clone();
        let class = rec.u64("category_id")?;
        let name = class_name(&rec, "category_id", class, labels)?;
        let k = per_view.entry((scanvp.clone(), view)).or_default();
        if *k >= 1000 {
            return Err(rec.err("image_id", "more than 1000 boxes in one view"));
        }
        let mut b = json!({"view_id": view, "obj_id": 1000 * view as u64 + *k, "class": class, "name": name,
            "xyxy": xyxy(&rec, "bbox")?});
        *k += 1;
        if let Some(s) = score(&rec)? {
            b["score"] = json!(s);
        }
        out.push(&scanvp, view, b);
    }
    Ok(out.lines())
}

/// COCO-panoptic segment lists: `annotations[]` of `{image_id | file_name, segments_info:
/// [{id, category_id | label_id, bbox, score?}]}`, images by id from `images[]` when given.
/// Class names: `labels`, else the file's `categories`, else ADE20K-150. Object ids are
/// `1000*view + segment id`.
pub fn panoptic(path: &Path, labels: Option<&LabelMap>) -> Result<Vec<Value>> {
    let root = json::read_json(path)?;
    let mut out = Gathered::default();
    let by_id = match root.get("images") {
        Some(_) => Some(images(path, &root, &mut out)?),
        None => None,
    };
    let own = categories(path, &root)?;
    let ade = LabelMap::ade20k();
    let labels = labels.or(own.as_ref()).unwrap_or(&ade);
    let anns = root_list(
        path,
        &root,
        "annotations",
        "expected a list of {file_name, segments_info}",
    )?;
    for (i, a) in anns.iter().enumerate() {
        let rec = Record::new(path, format!("annotations[{i}]"), a)?;
        let (scanvp, view) = match (&by_id, rec.opt("image_id")) {
            (Some(by_id), Some(_)) => {
                let image = id_text(&rec, "image_id")?;
                by_id
                    .get(&image)
                    .ok_or_else(|| {
                        rec.err("image_id", format!("image {image} is not in `images`"))
                    })?
                    .clone()
            }
            _ => {
                let name = rec.str("file_name")?;
                let (scan, vp, view) = parse_view_path(name)
                    .ok_or_else(|| rec.err("file_name", format!("`{name}`: {LAYOUT}")))?;
                (format!("{scan}_{vp}"), view)
            }
        };
        out.touch(&scanvp);
        let segments = rec.array("segments_info")?;
        let mut seen = std::collections::BTreeSet::new();
        for (k, s) in segments.iter().enumerate() {
            let seg = Record::new(path, format!("annotations[{i}].segments_info[{k}]"), s)?;
            let id = seg.u64("id")?;
            if id >= 1000 || !seen.insert(id) {
                return Err(seg.err("id", format!("segment id {id} repeated or not under 1000")));
            }
            let field = if seg.opt("category_id").is_some() {
                "category_id"
            } else {
                "label_id"
            };
            let class = seg.u64(field)?;
            let name = class_name(&seg, field, class, labels)?;
            if seg.opt("bbox").is_none() {
                return Err(seg.err(
                    "bbox",
                    "missing: these segments carry no boxes; compute them from the masks (scripts/detect/ writes detections directly)",
                ));
            }
            let mut b = json!({"view_id": view, "obj_id": 1000 * view as u64 + id, "class": class, "name": name,
                "xyxy": xyxy(&seg, "bbox")?});
            if let Some(sc) = score(&seg)? {
                b["score"] = json!(sc);
            }
            out.push(&scanvp, view, b);
        }
    }
    Ok(out.lines())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detections::{load_detections, DetectionOptions};

    fn write(dir: &Path, name: &str, v: &Value) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, v.to_string()).unwrap();
        p
    }

    fn to_file(dir: &Path, lines: &[Value]) -> std::path::PathBuf {
        let p = dir.join("det.jsonl");
        let text: String = lines.iter().map(|l| format!("{l}\n")).collect();
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn view_paths() {
        assert_eq!(
            parse_view_path("views/00800-TEEsavR23oF/abc_rgb/17.jpg"),
            Some(("00800-TEEsavR23oF".into(), "abc".into(), 17))
        );
        assert_eq!(
            parse_view_path("s/abc/3.png"),
            Some(("s".into(), "abc".into(), 3))
        );
        for bad in [
            "s/abc_rgb/36.jpg",
            "abc_rgb/3.jpg",
            "s_x/abc_rgb/1.jpg",
            "s/abc_rgb/x.jpg",
        ] {
            assert_eq!(parse_view_path(bad), None, "{bad}");
        }
    }

    #[test]
    fn coco_results_become_detections() {
        let d = tempfile::tempdir().unwrap();
        let images = write(
            d.path(),
            "images.json",
            &json!({
            "images": [{"id": 1, "file_name": "s/v1_rgb/4.jpg"}, {"id": 2, "file_name": "s/v1_rgb/5.jpg"},
                       {"id": 3, "file_name": "s/v2_rgb/0.jpg"}],
            "categories": [{"id": 62, "name": "chair"}, {"id": 70, "name": "toilet, can"}]}),
        );
        let results = write(
            d.path(),
            "r.json",
            &json!([
            {"image_id": 1, "category_id": 62, "bbox": [10, 20, 30, 40], "score": 0.9},
            {"image_id": 1, "category_id": 70, "bbox": [0, 0, 5, 5], "score": 0.4},
            {"image_id": 2, "category_id": 62, "bbox": [1, 1, 2, 2], "score": 0.8}]),
        );
        let lines = coco(&results, &images, None).unwrap();
        assert_eq!(lines.len(), 2, "v2 has no boxes but is listed");
        assert_eq!(lines[0]["bboxes"][1]["name"], "toilet");
        assert_eq!(
            lines[0]["bboxes"][0]["xyxy"],
            json!([10.0, 20.0, 40.0, 60.0])
        );
        assert_eq!(lines[0]["bboxes"][2]["obj_id"], 5000);
        let (t, r) =
            load_detections(&to_file(d.path(), &lines), &DetectionOptions::default()).unwrap();
        assert_eq!((t.len(), r.kept, r.low_score), (2, 2, 1));
        let bad = write(
            d.path(),
            "bad.json",
            &json!([{"image_id": 9, "category_id": 62, "bbox": [0, 0, 1, 1]}]),
        );
        let e = coco(&bad, &images, None).unwrap_err().to_string();
        assert!(
            e.contains("[0]") && e.contains("image_id") && e.contains("image 9"),
            "{e}"
        );
        let bad = write(
            d.path(),
            "bad2.json",
            &json!([{"image_id": 1, "category_id": 5, "bbox": [0, 0, 1, 1]}]),
        );
        assert!(coco(&bad, &images, None)
            .unwrap_err()
            .to_string()
            .contains("category 5"));
    }

    #[test]
    fn panoptic_segments_become_detections() {
        let d = tempfile::tempdir().unwrap();
        let p = write(
            d.path(),
            "pan.json",
            &json!({"annotations": [
            {"file_name": "s/v1_rgb/7.png", "segments_info": [
                {"id": 3, "category_id": 23, "bbox": [0, 0, 10, 10], "score": 0.95, "area": 80, "iscrowd": 0},
                {"id": 4, "label_id": 0, "bbox": [0, 0, 64, 64], "score": 0.99}]}]}),
        );
        let lines = panoptic(&p, None).unwrap();
        let b = &lines[0]["bboxes"];
        assert_eq!(
            (b[0]["obj_id"].as_u64(), b[0]["name"].as_str()),
            (Some(7003), Some("sofa"))
        );
        assert_eq!(b[1]["name"], "wall");
        let p = write(
            d.path(),
            "nobox.json",
            &json!({"annotations": [
            {"file_name": "s/v1_rgb/7.png", "segments_info": [{"id": 3, "category_id": 23}]}]}),
        );
        let e = panoptic(&p, None).unwrap_err().to_string();
        assert!(e.contains("segments_info[0]") && e.contains("bbox"), "{e}");
    }
}
