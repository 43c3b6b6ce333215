//! "Your own environments", end to end: the demo world in HM3D-AutoVLN's layout
//! (tests/fixtures/autovln, written by scripts/fixtures/autovln_fixtures.py) goes through
//! `objects check`, `sample-paths`, `generate` (known goal) and `export --format
//! duet-enc-jsonl`, and the export is read back the way DUET's loaders read it
//! (scripts/check/read_like_duet.py).

mod common;

use common::{aigen, text};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/autovln")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn check(args: &[&str]) -> serde_json::Value {
    let mut a = vec!["objects", "check"];
    a.extend(args);
    let o = aigen(&a);
    assert!(o.status.success(), "{}", text(&o.stderr));
    serde_json::from_str(text(&o.stdout).trim()).unwrap()
}

#[test]
fn autovln_detections_are_checked_counted_and_refused_by_line() {
    let f = fixtures();
    let (det, conn) = (f.join("obj2d_ade20k"), f.join("connectivity"));
    let r = check(&[s(&det), "--connectivity", s(&conn)]);
    let d = &r["detections"];
    let n = |k: &str| d[k].as_u64().unwrap();
    // Two scans, merged-by-3D files preferred; the fixture's depths and scores exercise both
    // filters, and every box is accounted for.
    assert_eq!((n("files"), r["unknown_viewpoints"].as_u64()), (2, Some(0)));
    assert!(n("too_far") > 0 && n("low_score") > 0, "{d}");
    assert_eq!(n("kept") + n("too_far") + n("low_score"), n("boxes"));
    let all = check(&[s(&det), "--no-detection-filter"]);
    assert_eq!(all["detections"]["kept"], all["detections"]["boxes"]);
    // The raw per-view file: integer ADE20K classes, named through the built-in map.
    let raw = f.join("obj2d_ade20k/00900-synthetic00/view_bboxes.jsonl");
    let r = check(&[s(&raw)]);
    assert!(r["most_common"].to_string().contains("refrigerator"), "{r}");

    let dir = tempfile::tempdir().unwrap();
    // A label map without the file's classes, and a bad line, are named by file, line, field.
    let labels = dir.path().join("labels.json");
    std::fs::write(&labels, r#"["wall", "floor"]"#).unwrap();
    let o = aigen(&["objects", "check", s(&raw), "--labels", s(&labels)]);
    let e = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("view_bboxes.jsonl") && e.contains("line 1") && e.contains(".class"),
        "{e}"
    );
    let bad = dir.path().join("bad.jsonl");
    let mut lines = std::fs::read_to_string(&raw).unwrap();
    lines.push_str("{\"scanvp\": \"00900-synthetic00_x\", \"bboxes\": [{\"view_id\": 2, \"name\": \"sofa\", \"depth\": -1}]}\n");
    std::fs::write(&bad, &lines).unwrap();
    let o = aigen(&["objects", "check", s(&bad)]);
    let e = text(&o.stderr);
    let last = lines.lines().count();
    assert!(
        e.contains("bad.jsonl")
            && e.contains(&format!("line {last}"))
            && e.contains("bboxes[0].depth"),
        "{e}"
    );
    // A viewpoint the graphs do not have is a finding (exit 1).
    let extra = dir.path().join("extra.jsonl");
    std::fs::write(
        &extra,
        "{\"scanvp\": \"00900-synthetic00_nosuch\", \"bboxes\": []}\n",
    )
    .unwrap();
    let o = aigen(&["objects", "check", s(&extra), "--connectivity", s(&conn)]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
}

#[test]
fn objects_import_writes_what_check_reads() {
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("images.json");
    std::fs::write(&images, r#"{"images": [{"id": 1, "file_name": "00900-synthetic00/v1_rgb/4.jpg"}], "categories": [{"id": 3, "name": "sofa"}]}"#).unwrap();
    let results = dir.path().join("results.json");
    std::fs::write(
        &results,
        r#"[{"image_id": 1, "category_id": 3, "bbox": [1, 2, 3, 4], "score": 0.9}]"#,
    )
    .unwrap();
    let out = dir.path().join("det.jsonl");
    let o = aigen(&[
        "objects",
        "import",
        "coco",
        "--results",
        s(&results),
        "--images",
        s(&images),
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let r = check(&[s(&out)]);
    assert_eq!(
        (r["objects"].as_u64(), r["viewpoints"].as_u64()),
        (Some(1), Some(1))
    );
}

#[cfg(feature = "model")]
#[test]
fn autovln_files_to_duet_lines_without_hand_edits() {
    let f = fixtures();
    let (det, conn) = (f.join("obj2d_ade20k"), f.join("connectivity"));
    let dir = tempfile::tempdir().unwrap();
    let paths = dir.path().join("paths.jsonl");
    let o = aigen(&[
        "sample-paths",
        "--connectivity",
        s(&conn),
        "--objects",
        s(&det),
        "--out",
        s(&paths),
        "--per-scan",
        "4",
        "--min-length-m",
        "0",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let sampled = std::fs::read_to_string(&paths).unwrap();
    assert!(sampled.lines().count() >= 4, "{sampled}");

    let run = dir.path().join("run");
    let o = aigen(&[
        "train",
        "--preset",
        "demo",
        "--setting",
        "known-goal",
        "--out",
        s(&run),
        "--mle-steps",
        "20",
        "--no-adversarial",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let generated = dir.path().join("gen.jsonl");
    let o = aigen(&[
        "generate",
        "--model",
        s(&run.join("best")),
        "--input",
        s(&paths),
        "--connectivity",
        s(&conn),
        "--bboxes",
        s(&det),
        "--out",
        s(&generated),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&generated)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), sampled.lines().count());
    assert!(lines.iter().all(|l| l["objid"].is_string()), "{lines:?}");
    // DUET's view features for every viewpoint the trajectories visit.
    let images = dir.path().join("views");
    let mut visited =
        std::collections::BTreeMap::<String, std::collections::BTreeSet<String>>::new();
    for l in &lines {
        for vp in l["path"].as_array().unwrap() {
            visited
                .entry(l["scan"].as_str().unwrap().to_owned())
                .or_default()
                .insert(vp.as_str().unwrap().to_owned());
        }
    }
    for (scan, vps) in &visited {
        write_views(
            &images,
            scan,
            &vps.iter().map(String::as_str).collect::<Vec<_>>(),
        );
    }
    let o = extract_clip(&images, &dir.path().join("clip.hdf5"), &[]);
    assert!(o.status.success(), "{}", text(&o.stderr));

    let Some(models) = aigen_testutil::env_dir("AIGEN_MODELS", "DUET export of the AutoVLN run")
    else {
        return;
    };
    let export = dir.path().join("aug.jsonl");
    let o = aigen(&[
        "export",
        "--input",
        s(&generated),
        "--format",
        "duet-enc-jsonl",
        "--tokenizer",
        s(&models.join("all-MiniLM-L6-v2/tokenizer.json")),
        "--out",
        s(&export),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/check/read_like_duet.py");
    let Ok(o) = Command::new("python3")
        .arg(&script)
        .arg(&export)
        .args(["--connectivity", s(&conn), "--detections", s(&det)])
        .output()
    else {
        eprintln!("SKIPPED: no python3 to read the export the way DUET does");
        return;
    };
    assert!(o.status.success(), "{}", text(&o.stderr));
    let r: serde_json::Value = serde_json::from_str(text(&o.stdout).trim()).unwrap();
    assert_eq!(r["lines"].as_u64(), Some(lines.len() as u64));
}

/// 36 small synthetic PNG views for each viewpoint, in the views layout.
#[cfg(feature = "model")]
fn write_views(images: &Path, scan: &str, vps: &[&str]) {
    for (n, vp) in vps.iter().enumerate() {
        let d = images.join(scan).join(format!("{vp}_rgb"));
        std::fs::create_dir_all(&d).unwrap();
        for i in 0..36u32 {
            image::RgbImage::from_fn(320, 240, |x, y| {
                image::Rgb([(x + 7 * i) as u8, (y * 2) as u8, (n as u32 * 40 + i) as u8])
            })
            .save(d.join(format!("{i}.png")))
            .unwrap();
        }
    }
}

/// `features extract --model clip-vit-b16` with the tiny random tower of
/// `scripts/fixtures/clip_fixtures.py` (its parity with transformers is the model crate's test).
#[cfg(feature = "model")]
fn extract_clip(images: &Path, out: &Path, extra: &[&str]) -> Output {
    let clip =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../aigen-model/tests/fixtures/clip_tiny");
    let mut a = vec![
        "features",
        "extract",
        "--model",
        "clip-vit-b16",
        "--weights",
        s(&clip),
        "--images",
        s(images),
        "--ext",
        "png",
        "--out",
        s(out),
    ];
    a.extend(extra);
    aigen(&a)
}

/// DUET's view features for a new environment are in DUET's HDF5 layout,
/// `<scan>_<viewpoint>` -> 36 x D.
#[cfg(feature = "model")]
#[test]
fn clip_features_of_new_views_in_duets_hdf5_layout() {
    use aigen_data::features::{open_store, OpenOptions};
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("views");
    write_views(&images, "00900-synthetic00", &["a1", "b2"]);
    let out = dir.path().join("clip.hdf5");
    let o = extract_clip(&images, &out, &[]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let options = OpenOptions {
        expected_dim: Some(16),
        ..OpenOptions::default()
    };
    let store = open_store(&out, &options).unwrap();
    let keys: Vec<String> = store.keys().iter().map(|k| k.to_string()).collect();
    assert_eq!(keys, ["00900-synthetic00_a1", "00900-synthetic00_b2"]);
    let o = extract_clip(
        &images,
        &dir.path().join("x.hdf5"),
        &["--preprocess", "full"],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("224 x 224"), "{}", text(&o.stderr));
}
