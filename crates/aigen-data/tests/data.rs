//! Integration tests of aigen-data: the demo world end to end, bad input, and (through
//! `AIGEN_DATA`) every real R2R/REVERIE split and all 90 Matterport3D graphs.

#[path = "data/features.rs"]
mod features;
#[path = "data/fuzz.rs"]
mod fuzz;

use aigen_data::annotations::{load_episodes, Dataset};
use aigen_data::demo::{DemoConfig, DemoWorld};
use aigen_data::objects::{ObjectSource, ObjectTable};
use aigen_data::trajectory::trajectory_views;
use aigen_data::validate::{validate_episodes, FindingKind};
use aigen_data::{DataError, GraphSet, ScanId, ViewpointId};
use std::path::{Path, PathBuf};

fn real_data() -> Option<PathBuf> {
    aigen_testutil::real_data("real-data test")
}

fn small_demo() -> DemoWorld {
    DemoWorld::generate(DemoConfig {
        train_buildings: 3,
        unseen_buildings: 1,
        train_episodes_per_building: 10,
        val_episodes_per_building: 4,
        ..Default::default()
    })
}

#[test]
fn demo_world_is_written_in_real_formats_and_validates_clean() {
    let world = small_demo();
    let dir = tempfile::tempdir().unwrap();
    world.write(dir.path()).unwrap();
    let mut graphs = GraphSet::new(dir.path().join("Matterport3D/connectivity"));
    graphs.load_all().unwrap();
    assert_eq!(graphs.loaded().count(), 4);
    let objects =
        ObjectTable::load_reverie_merged(&dir.path().join("REVERIE/BBoxes.json")).unwrap();
    for split in ["train", "val_seen", "val_unseen", "test"] {
        for file in [
            format!("REVERIE/REVERIE_{split}.json"),
            format!("R2R/R2R_{split}.json"),
        ] {
            let path = dir.path().join(&file);
            let episodes = load_episodes(&path).unwrap();
            assert!(!episodes.is_empty(), "{file}");
            let findings =
                validate_episodes(&file, &episodes, &mut graphs, Some(&objects)).unwrap();
            assert!(findings.is_empty(), "{file}: {findings:?}");
            for ep in episodes.iter().filter(|e| !e.is_start_only()) {
                let g = graphs.get(&ep.scan, &file).unwrap();
                let t = trajectory_views(g, &ep.path, ep.heading_rad, &ep.item_id).unwrap();
                assert_eq!(t.steps.len(), ep.path.len());
                assert!((t.length_m() - ep.distance_m.unwrap()).abs() <= 0.006);
                if ep.dataset == Dataset::Reverie {
                    let target = ep.obj_id.unwrap().to_string();
                    assert!(objects
                        .panorama_objects(&ep.scan, ep.goal())
                        .iter()
                        .any(|o| o.obj_id == target));
                    assert!(ep.instructions.iter().all(|i| !i.is_empty()));
                }
            }
        }
    }
    let text = std::fs::read_to_string(dir.path().join("REVERIE/REVERIE_train.json")).unwrap();
    assert!(text.contains("\"synthetic\": true"));
    assert!(std::fs::read_to_string(dir.path().join("README.txt"))
        .unwrap()
        .starts_with("SYNTHETIC"));
}

#[test]
fn demo_world_has_levels_and_reverie_style_instructions() {
    let world = DemoWorld::generate(DemoConfig::default());
    let multi_level = world
        .graphs()
        .iter()
        .filter(|g| g.level_heights().len() > 1)
        .count();
    assert!(multi_level >= 2, "{multi_level} multi-level buildings");
    let train = world.reverie["train"].as_array().unwrap();
    assert!(train.len() >= 300);
    let texts: Vec<&str> = train
        .iter()
        .flat_map(|r| r["instructions"].as_array().unwrap())
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(
        texts.iter().any(|t| t.contains(" on level 2 and ")),
        "no 'on level 2' instruction"
    );
}

fn write(dir: &Path, name: &str, text: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn bad_annotation_input_is_named() {
    let d = tempfile::tempdir().unwrap();
    let truncated = write(d.path(), "t.json", br#"[{"scan": "s", "path_id": 1, "pa"#);
    let e = load_episodes(&truncated).unwrap_err();
    assert!(
        matches!(e, DataError::Json { .. }) && e.to_string().contains("t.json"),
        "{e}"
    );
    let bad_utf8 = write(d.path(), "u.json", b"[{\"scan\": \"\xff\"}]");
    assert!(matches!(
        load_episodes(&bad_utf8).unwrap_err(),
        DataError::Utf8 { offset: 11, .. }
    ));
    let missing = write(
        d.path(),
        "m.json",
        br#"[{"scan": "s", "path_id": 1, "path": ["a"], "instructions": []}]"#,
    );
    let e = load_episodes(&missing).unwrap_err().to_string();
    assert!(
        e.contains("m.json") && e.contains("record 1 (#0)") && e.contains("`heading`: missing"),
        "{e}"
    );
    let e = load_episodes(&d.path().join("absent.json")).unwrap_err();
    assert!(matches!(e, DataError::Io { .. }));
}

#[test]
fn validation_reports_unknown_scan_viewpoint_and_jumps() {
    let world = small_demo();
    let dir = tempfile::tempdir().unwrap();
    world.write(dir.path()).unwrap();
    let g = &world.graphs()[0];
    let scan = g.scan.0.clone();
    let a = &g.nodes()[0].id.0;
    let far = g
        .nodes()
        .iter()
        .enumerate()
        .find(|(i, _)| g.edge_length(0, *i).is_none() && *i != 0)
        .unwrap()
        .1
        .id
        .0
        .clone();
    let text = format!(
        r#"[{{"scan":"nowhere","path_id":1,"path":["x"],"heading":0,"instructions":["a"]}},
            {{"scan":"{scan}","path_id":2,"path":["{a}","nope"],"heading":0,"instructions":["a"]}},
            {{"scan":"{scan}","path_id":3,"path":["{a}","{far}"],"heading":0,"instructions":["a"]}},
            {{"scan":"{scan}","path_id":4,"path":["{a}"],"heading":0,"distance":3.0,"instructions":[" "]}}]"#
    );
    let file = write(dir.path(), "bad.json", text.as_bytes());
    let episodes = load_episodes(&file).unwrap();
    let mut graphs = GraphSet::new(dir.path().join("Matterport3D/connectivity"));
    let f = validate_episodes("bad.json", &episodes, &mut graphs, None).unwrap();
    let kinds: Vec<(String, FindingKind, String)> = f
        .iter()
        .map(|f| (f.record.clone(), f.kind, f.field.clone()))
        .collect();
    assert_eq!(
        kinds,
        vec![
            ("1".into(), FindingKind::UnknownScan, "scan".into()),
            ("2".into(), FindingKind::UnknownViewpoint, "path[1]".into()),
            ("3".into(), FindingKind::NotConnected, "path[1]".into()),
            (
                "4".into(),
                FindingKind::EmptyInstruction,
                "instructions[0]".into()
            ),
            ("4".into(), FindingKind::DistanceMismatch, "distance".into()),
        ]
    );
}

// ---------------------------------------------------------------- real data (AIGEN_DATA)

/// (file, items, instructions, scans) from ../shared/data/README.md.
const COUNTS: &[(&str, usize, usize, usize)] = &[
    ("R2R/R2R_train.json", 4675, 14039, 61),
    ("R2R/R2R_val_seen.json", 340, 1021, 56),
    ("R2R/R2R_val_unseen.json", 783, 2349, 11),
    ("R2R/R2R_test.json", 1391, 4173, 18),
    ("REVERIE/REVERIE_val_seen.json", 515, 1423, 46),
    ("REVERIE/REVERIE_val_unseen.json", 1328, 3521, 10),
    ("REVERIE/REVERIE_test.json", 2304, 6292, 16),
    ("REVERIE/data_v2/REVERIE_train.json", 4071, 10290, 60),
    ("REVERIE/data_v2/REVERIE_val_seen.json", 501, 1384, 46),
    ("REVERIE/data_v2/REVERIE_val_unseen.json", 1292, 3433, 10),
    ("REVERIE/data_v2/REVERIE_test.json", 2244, 6144, 16),
];

#[test]
fn real_splits_load_with_published_counts_and_validate() {
    let Some(root) = real_data() else { return };
    let mut graphs = GraphSet::new(root.join("Matterport3D/connectivity"));
    let objects = ObjectTable::load_reverie_merged(&root.join("REVERIE/BBoxes.json")).unwrap();
    for &(file, items, instructions, scans) in COUNTS {
        let episodes = load_episodes(&root.join(file)).unwrap();
        let n_instr: usize = episodes.iter().map(|e| e.instructions.len()).sum();
        let n_scans = episodes
            .iter()
            .map(|e| &e.scan)
            .collect::<std::collections::BTreeSet<_>>()
            .len();
        assert_eq!(
            (episodes.len(), n_instr, n_scans),
            (items, instructions, scans),
            "{file}"
        );
        let test = file.ends_with("test.json");
        assert_eq!(episodes.iter().all(|e| e.is_start_only()), test, "{file}");
        let findings = validate_episodes(file, &episodes, &mut graphs, Some(&objects)).unwrap();
        // The only findings are REVERIE v2 paths that end where the (v1) boxes do not show the
        // target: 33 in train (README), 3 in val_seen (paths changed in v2).
        let expected = match file {
            "REVERIE/data_v2/REVERIE_train.json" => 33,
            "REVERIE/data_v2/REVERIE_val_seen.json" => 3,
            _ => 0,
        };
        assert_eq!(
            findings.len(),
            expected,
            "{file}: {:?}",
            &findings[..findings.len().min(3)]
        );
        assert!(findings.iter().all(|f| matches!(
            f.kind,
            FindingKind::TargetNotListed | FindingKind::TargetNotVisible
        )));
        for ep in episodes.iter().filter(|e| !e.is_start_only()) {
            let g = graphs.get(&ep.scan, file).unwrap();
            let t = trajectory_views(g, &ep.path, ep.heading_rad, &ep.item_id).unwrap();
            assert!(t
                .steps
                .iter()
                .all(|s| s.view_index < 36 && s.turn_rad.abs() <= std::f64::consts::PI));
        }
    }
    let ids = load_episodes(&root.join("REVERIE/REVERIE_val_seen.json")).unwrap();
    let first = ids
        .iter()
        .find(|e| e.item_id == "4634_215")
        .or(ids.first())
        .unwrap();
    assert_eq!(first.instr_ids[0].as_str(), format!("{}_0", first.item_id));
}

#[test]
fn real_graphs_counts_and_independent_samples() {
    let Some(root) = real_data() else { return };
    let mut graphs = GraphSet::new(root.join("Matterport3D/connectivity"));
    graphs.load_all().unwrap();
    let (nodes, edges) = graphs
        .loaded()
        .fold((0, 0), |(n, e), g| (n + g.len(), e + g.edge_count()));
    assert_eq!((graphs.loaded().count(), nodes, edges), (90, 10567, 21468));
    let levels: Vec<usize> = graphs.loaded().map(|g| g.level_heights().len()).collect();
    assert!(levels.iter().all(|&l| (1..=5).contains(&l)), "{levels:?}");
    assert!(
        levels.iter().filter(|&&l| l >= 2).count() >= 30,
        "{levels:?}"
    );

    let fixture: serde_json::Value =
        serde_json::from_str(include_str!("fixtures/graph_samples.json")).unwrap();
    for s in fixture["samples"].as_array().unwrap() {
        let g = graphs
            .get(&ScanId::from(s["scan"].as_str().unwrap()), "fixture")
            .unwrap();
        let a = g
            .node_index(&ViewpointId::from(s["from"].as_str().unwrap()), "fixture")
            .unwrap();
        let b = g
            .node_index(&ViewpointId::from(s["to"].as_str().unwrap()), "fixture")
            .unwrap();
        let d = s["distance"].as_f64().unwrap();
        assert!((g.distance(a, b) - d).abs() < 1e-9, "{s}");
        assert_eq!(
            g.hops(a, b).unwrap() as u64,
            s["hops"].as_u64().unwrap(),
            "{s}"
        );
        let (h, e) = g.heading_elevation(a, b);
        assert!((h - s["heading"].as_f64().unwrap()).abs() < 1e-12, "{s}");
        assert!((e - s["elevation"].as_f64().unwrap()).abs() < 1e-12, "{s}");
    }
}

#[test]
fn real_reverie_boxes_both_layouts() {
    let Some(root) = real_data() else { return };
    let merged = ObjectTable::load_reverie_merged(&root.join("REVERIE/BBoxes.json")).unwrap();
    assert_eq!((merged.len(), merged.entry_count()), (10567, 38293));
    assert_eq!(merged.object_viewpoints().len(), 17289);
    let samples = ObjectTable::load_reverie_dir(&root.join("REVERIE/BBox_samples")).unwrap();
    assert_eq!(samples.len(), 3);
    for (key, objects) in samples.iter() {
        let (scan, vp) = aigen_data::objects::split_key(key).unwrap();
        assert_eq!(
            objects,
            merged.viewpoint_objects(&ScanId::from(scan), &ViewpointId::from(vp)),
            "{key}"
        );
    }
    let (s, v) = (
        ScanId::from("VzqfbhrpDEA"),
        ViewpointId::from("57fba128d2f042f7a59793c665a3f587"),
    );
    assert_eq!(merged.object_name(&s, &v, "827"), Some("toilet"));
    assert!(merged
        .view_objects(&s, &v, 19)
        .iter()
        .any(|o| o.obj_id == "827"));
    assert!(!merged
        .view_objects(&s, &v, 10)
        .iter()
        .any(|o| o.obj_id == "827"));
}

/// The selection split's scans are what its rule gives on R2R's training scans, REVERIE trains
/// on all of them, and no validation or test split uses them (they are training scans).
#[test]
fn selection_scans_follow_their_rule_on_the_real_training_scans() {
    use aigen_data::selection::{selection_rule, split_selection, SELECTION_SCANS};
    let Some(root) = real_data() else {
        return;
    };
    let r2r = load_episodes(&root.join("R2R/R2R_train.json")).unwrap();
    let scans: std::collections::BTreeSet<&str> = r2r.iter().map(|e| e.scan.0.as_str()).collect();
    assert_eq!(scans.len(), 61);
    assert_eq!(selection_rule(scans.iter().copied(), 8), SELECTION_SCANS);
    let reverie = load_episodes(&root.join("REVERIE/data_v2/REVERIE_train.json")).unwrap();
    let n = reverie.len();
    let (train, held) = split_selection(reverie);
    assert_eq!(train.len() + held.len(), n);
    let held_scans: std::collections::BTreeSet<&str> =
        held.iter().map(|e| e.scan.0.as_str()).collect();
    assert_eq!(
        held_scans.len(),
        8,
        "REVERIE trains on every selection scan"
    );
    assert!(train
        .iter()
        .all(|e| !held_scans.contains(e.scan.0.as_str())));
    for split in ["REVERIE/REVERIE_val_unseen.json", "R2R/R2R_val_unseen.json"] {
        let eps = load_episodes(&root.join(split)).unwrap();
        assert!(
            eps.iter().all(|e| !held_scans.contains(e.scan.0.as_str())),
            "{split}"
        );
    }
}

/// What scripts/detect/detect_mask2former.py writes (a tiny random-weight Mask2Former over
/// synthetic views, tests/fixtures/detect) reads back: one object per segment, ids
/// `1000*view + segment`, depths filtered at the default 3 m and counted.
#[test]
fn mask2former_script_output_reads_back() {
    use aigen_data::detections::{load_detections, DetectionOptions};
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/detect/mask2former_tiny.jsonl");
    let (table, r) = load_detections(&p, &DetectionOptions::default()).unwrap();
    assert_eq!((r.viewpoints, r.boxes), (2, 131));
    assert_eq!((r.kept, r.too_far, r.objects), (77, 54, 77));
    for (_, objects) in table.iter() {
        for o in objects {
            let id: usize = o.obj_id.parse().unwrap();
            assert_eq!(o.views.len(), 1);
            assert_eq!(id / 1000, o.views[0].0, "{}", o.obj_id);
            assert!(!o.name.is_empty());
        }
    }
    let all = DetectionOptions {
        max_depth_m: None,
        ..DetectionOptions::default()
    };
    assert_eq!(load_detections(&p, &all).unwrap().1.kept, 131);
}
