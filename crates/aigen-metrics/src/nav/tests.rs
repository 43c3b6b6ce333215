//! Hand-worked cases on a tiny graph, and the real shortest-path agent through `AIGEN_DATA`.

use super::*;
use aigen_data::annotations::{episodes_from_value, load_episodes};
use aigen_data::json::parse_json;
use aigen_data::objects::{ObjectTable, ViewpointObject};
use aigen_data::ScanId;
use serde_json::{json, Value};

/// Scan `t`, all at camera height 1.5 m:
/// ```text
///             g (6,3)
///             | 3
///  a --2-- b --2-- c --2-- d --2-- f      a (0,0) b (2,0) c (4,0) d (6,0) f (8,0)
///                  | 2
///                  e (4,2)
/// ```
fn graph() -> NavGraph {
    let nodes = [
        ("a", 0.0, 0.0),
        ("b", 2.0, 0.0),
        ("c", 4.0, 0.0),
        ("d", 6.0, 0.0),
        ("e", 4.0, 2.0),
        ("f", 8.0, 0.0),
        ("g", 6.0, 3.0),
    ];
    let edges = [
        ("a", "b"),
        ("b", "c"),
        ("c", "d"),
        ("d", "f"),
        ("c", "e"),
        ("d", "g"),
    ];
    let records: Vec<Value> = nodes
        .iter()
        .map(|&(id, x, y)| {
            let unobstructed: Vec<bool> = nodes
                .iter()
                .map(|&(other, _, _)| {
                    edges
                        .iter()
                        .any(|&(p, q)| (p, q) == (id, other) || (q, p) == (id, other))
                })
                .collect();
            json!({"image_id": id, "included": true, "height": 1.5,
                   "pose": [1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, 1.5, 0, 0, 0, 1],
                   "unobstructed": unobstructed})
        })
        .collect();
    NavGraph::from_value(
        Path::new("t_connectivity.json"),
        ScanId::from("t"),
        &Value::Array(records),
    )
    .unwrap()
}

fn graphs() -> GraphSet {
    GraphSet::from_graphs("<test>", [graph()])
}

fn episodes(text: &str) -> Vec<Episode> {
    let p = Path::new("split.json");
    episodes_from_value(p, &parse_json(p, text).unwrap()).unwrap()
}

fn predictions(text: &str) -> Vec<Prediction> {
    let p = Path::new("preds.json");
    predictions_from_value(p, &parse_json(p, text).unwrap()).unwrap()
}

const R2R_SPLIT: &str = r#"[{"scan":"t","path_id":1,"path":["a","b","c","d"],"heading":0,"distance":6,
    "instructions":["i0","i1","i2","i3","i4","i5"]}]"#;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-12
}

#[test]
fn r2r_hand_worked() {
    let split = episodes(R2R_SPLIT);
    let ev = NavEvaluator::new(Path::new("split.json"), &split, None).unwrap();
    assert_eq!(ev.instruction_count(), 6);
    let preds = predictions(
        r#"[
        {"instr_id":"1_0","trajectory":[["a",0,0],["a",0.5,0],["b",0.5,0],["c",0,0],["d",0,0]]},
        {"instr_id":"1_1","trajectory":[["a"],["b","c"],["e"]]},
        {"instr_id":"1_2","trajectory":[["a"],["b","c","d"],["f"],["d"]]},
        {"instr_id":"1_3","trajectory":[["a",1.0,0.0]]},
        {"instr_id":"1_4","trajectory":["a","b","c","d","f"]},
        {"instr_id":"1_5","trajectory":["a","b","c","d","g"]}]"#,
    );
    let report = ev
        .evaluate(Path::new("preds.json"), &preds, &mut graphs())
        .unwrap();
    let it = &report.per_item;
    // (TL, NE, oracle error, SR, OSR, SPL, DTW cost, SDTW counts)
    let expect = [
        // Exact path; the repeated `a` (turning in place) costs nothing.
        (6.0, 0.0, 0.0, true, true, 1.0, 0.0),
        // Stops at e, 4 m from d over c; passed c, 2 m away: oracle success only.
        (6.0, 4.0, 2.0, false, true, 0.0, 4.0),
        // Overshoots to f and comes back: SPL 6/10; f aligns with d (2 m).
        (10.0, 0.0, 0.0, true, true, 0.6, 2.0),
        // Never moves: a aligns with a, b, c, d: 0 + 2 + 4 + 6.
        (0.0, 6.0, 6.0, false, false, 0.0, 12.0),
        // Stops at f, 2 m past the goal: success, SPL 6/8.
        (8.0, 2.0, 0.0, true, true, 0.75, 2.0),
        // Stops at g, exactly 3 m away: not a success (NE < 3 is strict).
        (9.0, 3.0, 0.0, false, true, 0.0, 3.0),
    ];
    for (item, &(tl, ne, oe, sr, osr, spl, cost)) in it.iter().zip(&expect) {
        let id = &item.instr_id;
        assert!(close(item.trajectory_length_m, tl), "{id} TL {item:?}");
        assert!(
            close(item.navigation_error_m.unwrap(), ne),
            "{id} NE {item:?}"
        );
        assert!(close(item.oracle_error_m.unwrap(), oe), "{id} OE {item:?}");
        assert_eq!((item.success, item.oracle_success), (sr, osr), "{id}");
        assert!(close(item.spl, spl), "{id} SPL {item:?}");
        let ndtw = (-cost / 12.0f64).exp();
        assert!(close(item.ndtw.unwrap(), ndtw), "{id} nDTW {item:?}");
        let sdtw = if sr { ndtw } else { 0.0 };
        assert!(close(item.sdtw.unwrap(), sdtw), "{id} SDTW {item:?}");
        assert!(close(item.reference_length_m, 6.0));
        assert!(item.rgs.is_none());
    }
    assert_eq!(it[0].steps, 4);
    let s = &report.summary;
    assert_eq!(s.items, 6);
    assert!(close(s.trajectory_length_m, 39.0 / 6.0));
    assert!(close(s.navigation_error_m.unwrap(), 15.0 / 6.0));
    assert!(close(s.success_rate, 0.5));
    assert!(close(s.oracle_success_rate, 5.0 / 6.0));
    assert!(close(s.spl, 2.35 / 6.0));
    let e = |x: f64| x.exp();
    let ndtw = (1.0 + e(-1.0 / 3.0) + e(-1.0 / 6.0) + e(-1.0) + e(-1.0 / 6.0) + e(-0.25)) / 6.0;
    assert!(close(s.ndtw.unwrap(), ndtw), "{s:?}");
    assert!(
        close(s.sdtw.unwrap(), (1.0 + 2.0 * e(-1.0 / 6.0)) / 6.0),
        "{s:?}"
    );
    assert!(s.rgs.is_none() && s.rgs_without_success.is_none());
    let names: Vec<&str> = s.metrics().iter().map(|m| m.0).collect();
    assert_eq!(names, ["TL", "NE", "SR", "OSR", "SPL", "nDTW", "SDTW"]);
    let item_names: Vec<&str> = it[0].metrics().iter().map(|m| m.0).collect();
    assert_eq!(item_names, names);
    // The JSON spells the metrics as the references do.
    let v = serde_json::to_value(&report).unwrap();
    assert_eq!(v["summary"]["SR"], json!(0.5));
    assert_eq!(v["summary"]["dataset"], json!("R2R"));
    assert_eq!(v["per_item"][1]["NE"], json!(4.0));
    assert!(v["per_item"][1].get("RGS").is_none());
}

fn r2r_error(trajectories: &str) -> String {
    let split = episodes(R2R_SPLIT);
    let ev = NavEvaluator::new(Path::new("split.json"), &split, None).unwrap();
    let mut text = String::from("[");
    for k in 0..6 {
        let t = if k == 2 { trajectories } else { r#"["a"]"# };
        text.push_str(&format!(r#"{{"instr_id":"1_{k}","trajectory":{t}}}"#));
        text.push(if k == 5 { ']' } else { ',' });
    }
    ev.evaluate(Path::new("preds.json"), &predictions(&text), &mut graphs())
        .unwrap_err()
        .to_string()
}

#[test]
fn bad_trajectories_name_the_item_and_field() {
    let m = r2r_error(r#"["a","c"]"#);
    assert!(
        m.contains("preds.json")
            && m.contains("1_2")
            && m.contains("`trajectory[1]`")
            && m.contains("not connected"),
        "{m}"
    );
    let m = r2r_error(r#"[["a"],["b"],["d","f"]]"#);
    assert!(
        m.contains("`trajectory[2][0]`") && m.contains("not connected"),
        "{m}"
    );
    let m = r2r_error(r#"[["b",0,0],["c",0,0]]"#);
    assert!(
        m.contains("`trajectory[0]`") && m.contains("starts at `b`"),
        "{m}"
    );
    let m = r2r_error(r#"[["a",0,0],["zz",0,0]]"#);
    assert!(
        m.contains("`trajectory[1]`") && m.contains("unknown viewpoint `zz`"),
        "{m}"
    );
}

#[test]
fn missing_and_extra_ids_are_errors() {
    let split = episodes(R2R_SPLIT);
    let ev = NavEvaluator::new(Path::new("split.json"), &split, None).unwrap();
    let all: Vec<String> = (0..6)
        .map(|k| format!(r#"{{"instr_id":"1_{k}","trajectory":["a"]}}"#))
        .collect();
    let run = |records: &[String]| {
        ev.evaluate(
            Path::new("preds.json"),
            &predictions(&format!("[{}]", records.join(","))),
            &mut graphs(),
        )
    };
    assert!(run(&all).is_ok());
    let m = run(&all[1..]).unwrap_err().to_string();
    assert!(
        m.contains("1 of 6") && m.contains("1_0") && m.contains("split.json"),
        "{m}"
    );
    let mut extra = all.clone();
    extra.push(r#"{"instr_id":"1_99","trajectory":["a"]}"#.into());
    let m = run(&extra).unwrap_err().to_string();
    assert!(m.contains("`instr_id`") && m.contains("1_99"), "{m}");
    // A test split (start only) has nothing to score against.
    let test =
        episodes(r#"[{"scan":"t","path_id":1,"path":["a"],"heading":0,"instructions":["x"]}]"#);
    let m = NavEvaluator::new(Path::new("test.json"), &test, None)
        .err()
        .unwrap()
        .to_string();
    assert!(m.contains("test.json") && m.contains("`path`"), "{m}");
}

/// Object 7 is visible from d and e, listed at c without a visible view (near, not seen);
/// object 8 is visible from f.
fn objects() -> ObjectViewpoints {
    let mut table = ObjectTable::default();
    let obj = |id: &str, views: Vec<(usize, Option<[f64; 4]>)>| ViewpointObject {
        obj_id: id.into(),
        name: "lamp".into(),
        views,
    };
    table
        .insert("t_d".into(), vec![obj("7", vec![(13, None)])], "t")
        .unwrap();
    table
        .insert(
            "t_e".into(),
            vec![obj("7", vec![(2, None), (3, None)])],
            "t",
        )
        .unwrap();
    table
        .insert("t_c".into(), vec![obj("7", vec![])], "t")
        .unwrap();
    table
        .insert("t_f".into(), vec![obj("8", vec![(0, None)])], "t")
        .unwrap();
    table.object_viewpoints()
}

const REVERIE_SPLIT: &str = r#"[{"id":"1_7","path_id":1,"objId":7,"scan":"t","path":["a","b","c","d"],
    "heading":0,"instructions":["i0","i1","i2","i3","i4"]}]"#;

#[test]
fn reverie_hand_worked() {
    let split = episodes(REVERIE_SPLIT);
    let objects = objects();
    let ev = NavEvaluator::new(Path::new("rev.json"), &split, Some(&objects)).unwrap();
    let preds = predictions(
        r#"[
        {"instr_id":"1_7_0","trajectory":[["a"],["b","c"],["e"]],"pred_objid":7},
        {"instr_id":"1_7_1","trajectory":[["a"],["b","c","d"],["f"]],"pred_objid":7},
        {"instr_id":"1_7_2","trajectory":[["a"],["b","c"]],"pred_objid":"7"},
        {"instr_id":"1_7_3","trajectory":[["a"],["b","c","d"],["f"],["d"]],"pred_objid":8},
        {"instr_id":"1_7_4","trajectory":[["a",0,0],["b",0,0],["c",0,0],["d",0,0]]}]"#,
    );
    let report = ev
        .evaluate(Path::new("preds.json"), &preds, &mut graphs())
        .unwrap();
    // (TL, SR, OSR, SPL, RGS, RGSPL)
    let expect = [
        // Stops at e, off the annotated path but the lamp is visible: success; L = 6, TL = 6.
        (6.0, true, true, 1.0, true, 1.0),
        // Passes d (visible) and stops at f (not): oracle only; the right id does not count.
        (8.0, false, true, 0.0, false, 0.0),
        // Stops at c, where the lamp is near but in no view: no success.
        (4.0, false, false, 0.0, false, 0.0),
        // Back at d after a detour: SPL 6/10, but the wrong object.
        (10.0, true, true, 0.6, false, 0.0),
        // The annotated path, R2R format, without an object: RGS 0.
        (6.0, true, true, 1.0, false, 0.0),
    ];
    for (item, &(tl, sr, osr, spl, rgs, rgspl)) in report.per_item.iter().zip(&expect) {
        let id = &item.instr_id;
        assert!(close(item.trajectory_length_m, tl), "{id} {item:?}");
        assert_eq!((item.success, item.oracle_success), (sr, osr), "{id}");
        assert!(close(item.spl, spl), "{id} {item:?}");
        assert_eq!(item.rgs, Some(rgs), "{id}");
        assert!(close(item.rgspl.unwrap(), rgspl), "{id} {item:?}");
        assert!(item.ndtw.is_none() && item.navigation_error_m.is_none());
        assert!(close(item.reference_length_m, 6.0));
    }
    let s = &report.summary;
    assert!(close(s.trajectory_length_m, 6.8));
    assert!(close(s.success_rate, 0.6));
    assert!(close(s.oracle_success_rate, 0.8));
    assert!(close(s.spl, 0.52));
    assert!(close(s.rgs.unwrap(), 0.2));
    assert!(close(s.rgspl.unwrap(), 0.2));
    assert_eq!(s.rgs_without_success, Some(2));
    assert_eq!(s.without_pred_objid, Some(1));
    let names: Vec<&str> = s.metrics().iter().map(|m| m.0).collect();
    assert_eq!(names, ["TL", "SR", "OSR", "SPL", "RGS", "RGSPL"]);
    let item_names: Vec<&str> = report.per_item[0].metrics().iter().map(|m| m.0).collect();
    assert_eq!(item_names, names);
}

#[test]
fn reverie_needs_targets_and_visibility() {
    let split = episodes(REVERIE_SPLIT);
    let err = |objects: Option<&ObjectViewpoints>, split: &[Episode]| {
        NavEvaluator::new(Path::new("rev.json"), split, objects)
            .err()
            .unwrap()
            .to_string()
    };
    let m = err(None, &split);
    assert!(m.contains("BBoxes"), "{m}");
    let mut objects = objects();
    objects.remove(&("t".to_owned(), "7".to_owned()));
    let m = err(Some(&objects), &split);
    assert!(
        m.contains("1_7") && m.contains("`objId`") && m.contains("visible from no viewpoint"),
        "{m}"
    );
    let test =
        episodes(r#"[{"id":"99","scan":"t","path":["a"],"heading":0,"instructions":["x"]}]"#);
    let m = err(Some(&objects), &test);
    assert!(m.contains("99") && m.contains("`objId`"), "{m}");
}

/// A very short REVERIE path: DUET floors the SPL denominator at 0.01 m.
#[test]
fn reverie_spl_floor() {
    let split = episodes(
        r#"[{"id":"2_7","path_id":2,"objId":7,"scan":"t","path":["d"],"heading":0,"instructions":["x"]}]"#,
    );
    let objects = objects();
    let ev = NavEvaluator::new(Path::new("rev.json"), &split, Some(&objects)).unwrap();
    let preds = predictions(r#"[{"instr_id":"2_7_0","trajectory":[["d"]],"pred_objid":7}]"#);
    let r = ev
        .evaluate(Path::new("p.json"), &preds, &mut graphs())
        .unwrap();
    assert!(r.per_item[0].success);
    assert_eq!(r.per_item[0].spl, 0.0);
    assert_eq!(r.per_item[0].rgs, Some(true));
}

fn data_dir() -> Option<PathBuf> {
    aigen_testutil::real_data("real-data navigation test")
}

/// The official shortest-path agent on R2R val_unseen: every trajectory ends at the goal.
#[test]
fn real_shortest_agent_r2r_val_unseen() {
    let Some(data) = data_dir() else { return };
    let t0 = std::time::Instant::now();
    let split_path = data.join("R2R/R2R_val_unseen.json");
    let split = load_episodes(&split_path).unwrap();
    let preds_path = data.join("R2R/results_samples/val_unseen_shortest_agent.json");
    let preds = load_predictions(&preds_path).unwrap();
    let mut graphs = GraphSet::new(data.join("Matterport3D/connectivity"));
    let ev = NavEvaluator::new(&split_path, &split, None).unwrap();
    let report = ev.evaluate(&preds_path, &preds, &mut graphs).unwrap();
    let s = &report.summary;
    eprintln!(
        "shortest agent, R2R val_unseen: {s:?} in {:?}",
        t0.elapsed()
    );
    assert_eq!(s.items, 2349);
    assert_eq!(s.success_rate, 1.0);
    assert_eq!(s.oracle_success_rate, 1.0);
    assert!(s.navigation_error_m.unwrap().abs() < 1e-12, "{s:?}");
    assert!((s.spl - 1.0).abs() < 1e-9, "{s:?}");
    // Each walk is a shortest path: TL = d(start, goal) up to summation order. (The files'
    // `distance` field is not: its mean is 9.50 m against 9.48 m.)
    for i in &report.per_item {
        assert!(
            (i.trajectory_length_m - i.reference_length_m).abs() < 1e-9,
            "{i:?}"
        );
    }
    // 2,325 of 2,349 walk exactly the annotated path (nDTW 1); the others an equally short one.
    let exact = report
        .per_item
        .iter()
        .filter(|i| i.ndtw == Some(1.0))
        .count();
    assert_eq!(exact, 2325);
    assert!(s.ndtw.unwrap() < 1.0 && s.ndtw.unwrap() > 0.98, "{s:?}");
}

/// An oracle walking the annotated REVERIE val_unseen paths and naming the target.
#[test]
fn real_reverie_oracle_val_unseen() {
    let Some(data) = data_dir() else { return };
    let split_path = data.join("REVERIE/REVERIE_val_unseen.json");
    let split = load_episodes(&split_path).unwrap();
    let table = ObjectTable::load_reverie_merged(&data.join("REVERIE/BBoxes.json")).unwrap();
    let objects = table.object_viewpoints();
    let ev = NavEvaluator::new(&split_path, &split, Some(&objects)).unwrap();
    let preds: Vec<Prediction> = split
        .iter()
        .flat_map(|e| {
            e.instr_ids.iter().map(|id| Prediction {
                instr_id: id.clone(),
                viewpoints: e.path.clone(),
                positions: (0..e.path.len()).map(TrajectoryIndex::Point).collect(),
                pred_objid: e.obj_id.map(|o| o.to_string()),
            })
        })
        .collect();
    let mut graphs = GraphSet::new(data.join("Matterport3D/connectivity"));
    let s = ev
        .evaluate(Path::new("<oracle>"), &preds, &mut graphs)
        .unwrap()
        .summary;
    eprintln!("REVERIE oracle, val_unseen: {s:?}");
    assert_eq!(s.items, 3521);
    assert_eq!(
        (s.success_rate, s.spl, s.rgs, s.rgspl),
        (1.0, 1.0, Some(1.0), Some(1.0))
    );
}
