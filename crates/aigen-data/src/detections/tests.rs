//! Tests of the detections reader: the three HM3D-AutoVLN layouts, label maps, filters, errors.

use super::*;
use crate::ids::{ScanId, ViewpointId};
use crate::objects::ObjectSource;

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(&p, text).unwrap();
    p
}

fn per_view_line(scanvp: &str, view_boxes: &[(usize, &str)]) -> String {
    let mut views = vec![Vec::new(); VIEWS];
    for (v, b) in view_boxes {
        views[*v].push(b.to_string());
    }
    let views: Vec<String> = views.iter().map(|b| format!("[{}]", b.join(","))).collect();
    format!(
        r#"{{"scanvp": "{scanvp}", "bboxes": [{}]}}"#,
        views.join(",")
    )
}

fn objects<'a>(t: &'a ObjectTable, vp: &str) -> &'a [ViewpointObject] {
    t.viewpoint_objects(&ScanId::from("00800-TEEsavR23oF"), &ViewpointId::from(vp))
}

#[test]
fn autovln_per_view_layout_maps_classes_and_numbers_segments() {
    let d = tempfile::tempdir().unwrap();
    let line = per_view_line(
        "00800-TEEsavR23oF_a1",
        &[
            (
                4,
                r#"{"id": 2, "score": 0.93, "class": 23, "xyxy": [0, 0, 10, 20]}"#,
            ),
            (
                4,
                r#"{"id": 5, "score": 0.2, "class": 8, "xyxy": [0, 0, 1, 1]}"#,
            ),
            (
                17,
                r#"{"id": 2, "score": 0.88, "class": 65, "xyxy": [3, 4, 5, 6]}"#,
            ),
        ],
    );
    let p = write(d.path(), "view_bboxes.jsonl", &format!("{line}\n"));
    let (t, r) = load_detections(&p, &DetectionOptions::default()).unwrap();
    let o = objects(&t, "a1");
    // Segment 2 of view 4 and segment 2 of view 17 are different objects.
    let ids: Vec<(&str, &str)> = o
        .iter()
        .map(|o| (o.obj_id.as_str(), o.name.as_str()))
        .collect();
    assert_eq!(ids, [("4002", "sofa"), ("17002", "toilet")]);
    assert_eq!(o[0].views, [(4, Some([0.0, 0.0, 10.0, 20.0]))]);
    assert_eq!((r.boxes, r.kept, r.low_score, r.no_depth), (3, 2, 1, 2));
    // Without the score filter the window (class 8) stays, under the first synonym.
    let all = DetectionOptions {
        min_score: None,
        ..DetectionOptions::default()
    };
    let (t, _) = load_detections(&p, &all).unwrap();
    assert_eq!(objects(&t, "a1")[1].name, "window");
}

#[test]
fn autovln_merged_layouts_keep_3d_ids_and_filter_by_depth() {
    let d = tempfile::tempdir().unwrap();
    let flat = r#"{"scanvp": "00800-TEEsavR23oF_b2", "bboxes": [
        {"view_id": 3, "obj_id": "12", "xyxy": [0, 0, 4, 4], "depth": 1.5, "score": 0.9, "class": 7, "name": "chest of drawers, chest", "center": [0.1, 0.2], "3d_center": [1, 2, 3], "3d_size": [1, 1, 1], "inst_id": 4},
        {"view_id": 5, "obj_id": "12", "xyxy": [0, 0, 2, 2], "depth": 1.7, "score": 0.9, "name": "chest of drawers"},
        {"view_id": 5, "obj_id": "12", "xyxy": [0, 0, 8, 8], "depth": 1.7, "score": 0.9, "name": "chest of drawers"},
        {"view_id": 5, "obj_id": "12", "xyxy": [0, 0, 4, 4], "depth": 1.7, "score": 0.9, "name": "chest of drawers"},
        {"view_id": 9, "obj_id": 40, "xyxy": [0, 0, 4, 4], "depth": 7.5, "score": 0.99, "name": "wall"}]}"#
        .replace('\n', " ");
    let grouped = r#"{"scanvp": "00800-TEEsavR23oF_c3", "bboxes": {"7": [{"view_id": 0, "name": "lamp", "score": 0.6}, {"view_id": 35, "name": "lamp", "score": 0.7}]}}"#;
    let p = write(d.path(), "m.jsonl", &format!("{flat}\n{grouped}\n"));
    let (t, r) = load_detections(&p, &DetectionOptions::default()).unwrap();
    let b = objects(&t, "b2");
    assert_eq!(b.len(), 1, "the wall 7.5 m away is dropped");
    assert_eq!(
        (b[0].obj_id.as_str(), b[0].name.as_str()),
        ("12", "chest of drawers")
    );
    // Three segments of object 12 in view 5: the largest box stands for it, wherever it comes.
    assert_eq!(
        b[0].views,
        [
            (3, Some([0.0, 0.0, 4.0, 4.0])),
            (5, Some([0.0, 0.0, 8.0, 8.0]))
        ]
    );
    let c = objects(&t, "c3");
    assert_eq!((c[0].obj_id.as_str(), c[0].views.len()), ("7", 2));
    assert_eq!(
        (r.viewpoints, r.boxes, r.too_far, r.kept, r.objects),
        (2, 7, 1, 6, 2)
    );
    assert!(r.to_string().contains("dropped 1 farther than 3 m"), "{r}");
    let far = DetectionOptions {
        max_depth_m: Some(10.0),
        ..DetectionOptions::default()
    };
    assert_eq!(
        objects(&load_detections(&p, &far).unwrap().0, "b2").len(),
        2
    );
}

#[test]
fn label_maps_from_files() {
    let d = tempfile::tempdir().unwrap();
    let list = write(d.path(), "l.json", r#"["bg", "arm chair, armchair"]"#);
    assert_eq!(
        LabelMap::from_file(&list).unwrap().name(1),
        Some("arm chair")
    );
    let hf = write(
        d.path(),
        "config.json",
        r#"{"model_type": "x", "id2label": {"0": "wall", "3": "floor"}}"#,
    );
    let m = LabelMap::from_file(&hf).unwrap();
    assert_eq!((m.name(3), m.name(1), m.len()), (Some("floor"), None, 2));
    let bad = write(d.path(), "b.json", r#"{"x": "wall"}"#);
    assert!(LabelMap::from_file(&bad)
        .unwrap_err()
        .to_string()
        .contains("non-negative integer"));
    assert_eq!(LabelMap::ade20k().name(149), Some("flag"));
    assert_eq!(LabelMap::ade20k().name(150), None);
    // A class the map lacks names the field and the map.
    let line = per_view_line("00800-TEEsavR23oF_a1", &[(2, r#"{"class": 1}"#)]);
    let p = write(d.path(), "d.jsonl", &line);
    let opts = DetectionOptions {
        labels: m,
        ..DetectionOptions::default()
    };
    let e = load_detections(&p, &opts).unwrap_err().to_string();
    assert!(
        e.contains("line 1") && e.contains("bboxes[2][0].class") && e.contains("config.json"),
        "{e}"
    );
}

#[test]
fn bad_boxes_name_line_and_field() {
    let d = tempfile::tempdir().unwrap();
    for (box_, field, says) in [
        (
            r#"{"view_id": 1, "obj_id": "3_1", "name": "x"}"#,
            "bboxes[0].obj_id",
            "contains `_`",
        ),
        (
            r#"{"view_id": 1, "obj_id": -3, "name": "x"}"#,
            "bboxes[0].obj_id",
            "non-negative",
        ),
        (
            r#"{"view_id": 36, "name": "x"}"#,
            "bboxes[0].view_id",
            "0..35",
        ),
        (
            r#"{"view_id": 1, "name": "x", "score": 1.5}"#,
            "bboxes[0].score",
            "[0, 1]",
        ),
        (
            r#"{"view_id": 1, "name": "x", "depth": "far"}"#,
            "bboxes[0].depth",
            "finite number",
        ),
        (
            r#"{"view_id": 1, "name": "x", "xyxy": [4, 0, 1, 1]}"#,
            "bboxes[0].xyxy",
            "x2 < x1",
        ),
        (r#"{"view_id": 1}"#, "bboxes[0].name", "missing"),
        (
            r#"{"view_id": 1, "class": 2.5}"#,
            "bboxes[0].class",
            "non-negative integer",
        ),
    ] {
        let p = write(
            d.path(),
            "bad.jsonl",
            &format!("\n{{\"scanvp\": \"s_v\", \"bboxes\": [{box_}]}}\n"),
        );
        let e = load_detections(&p, &DetectionOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 2") && e.contains(field) && e.contains(says),
            "{field}: {e}"
        );
    }
    let p = write(d.path(), "two.jsonl", "{\"scanvp\": \"s_v\", \"bboxes\": [{\"view_id\": 1, \"obj_id\": 4, \"name\": \"a\"}, {\"view_id\": 2, \"obj_id\": 4, \"name\": \"b\"}]}\n");
    let e = load_detections(&p, &DetectionOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("named both `a` and `b`"), "{e}");
}

#[test]
fn directories_of_files_and_of_autovln_scans() {
    let d = tempfile::tempdir().unwrap();
    let line = |vp: &str| {
        format!("{{\"scanvp\": \"{vp}\", \"bboxes\": [{{\"view_id\": 1, \"obj_id\": 4, \"name\": \"sofa\"}}]}}\n")
    };
    // AutoVLN per-scan folders: the merged file wins over the per-view one.
    write(
        d.path(),
        "scans/00800-A/view_bboxes_merged_by_3d.jsonl",
        &line("00800-A_v1"),
    );
    write(d.path(), "scans/00800-A/view_bboxes.jsonl", "not read");
    write(
        d.path(),
        "scans/00801-B/view_bboxes.jsonl",
        &per_view_line("00801-B_v2", &[(0, r#"{"class": 23}"#)]),
    );
    let (t, r) =
        ObjectTable::load_with(&d.path().join("scans"), &DetectionOptions::default()).unwrap();
    assert_eq!((t.len(), r.unwrap().files), (2, 2));
    write(d.path(), "flat/a.jsonl", &line("s_a"));
    write(d.path(), "flat/b.JSONL", &line("s_a"));
    let e =
        ObjectTable::load_with(&d.path().join("flat"), &DetectionOptions::default()).unwrap_err();
    assert!(e.to_string().contains("listed twice"), "{e}");
    std::fs::create_dir_all(d.path().join("empty/sub")).unwrap();
    let e = load_detections(&d.path().join("empty"), &DetectionOptions::default()).unwrap_err();
    assert!(e.to_string().contains("no detections here"), "{e}");
}
