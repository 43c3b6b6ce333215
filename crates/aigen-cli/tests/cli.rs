//! The `aigen` binary end to end: exit codes (0 ok, 1 findings, 2 unusable input), messages that
//! name file and record, and the quickstart on the demo world.

mod common;

use common::{aigen, text};
use std::path::Path;
use std::process::{Command, Output};

fn demo(dir: &Path) {
    let out = aigen(&[
        "demo",
        "--out",
        dir.to_str().unwrap(),
        "--train-buildings",
        "2",
        "--unseen-buildings",
        "1",
        "--train-episodes",
        "6",
        "--val-episodes",
        "3",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
}

#[test]
fn quickstart_runs_on_the_demo_world() {
    let dir = tempfile::tempdir().unwrap();
    let out = aigen(&[
        "quickstart",
        "--out",
        dir.path().to_str().unwrap(),
        "--train-buildings",
        "2",
        "--unseen-buildings",
        "1",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("REVERIE/REVERIE_val_unseen.json"));
    assert!(dir.path().join("data/README.txt").exists());
}

#[test]
fn validate_exit_codes() {
    let dir = tempfile::tempdir().unwrap();
    demo(dir.path());
    let root = dir.path().to_str().unwrap();
    let train = dir.path().join("REVERIE/REVERIE_train.json");
    let out = aigen(&[
        "data",
        "validate",
        "--data-root",
        root,
        train.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));

    // A record whose path jumps between unconnected viewpoints: a finding, exit 1.
    let mut records: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&train).unwrap()).unwrap();
    let first = records[0].clone();
    let mut bad = first.clone();
    let path = bad["path"].as_array().unwrap().clone();
    bad["path"] = serde_json::json!([path[0], path[path.len() - 1]]);
    bad["id"] = serde_json::json!("999999_1");
    bad["path_id"] = serde_json::json!(999999);
    bad["objId"] = serde_json::json!(1);
    records.as_array_mut().unwrap().push(bad);
    let jumped = dir.path().join("jumped.json");
    std::fs::write(&jumped, records.to_string()).unwrap();
    let out = aigen(&[
        "data",
        "validate",
        "--data-root",
        root,
        jumped.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains("jumped.json: record 999999_1: field `path[1]`")
            && stdout.contains("not an edge"),
        "{stdout}"
    );

    // Malformed JSON: exit 2 with the file named.
    let broken = dir.path().join("broken.json");
    std::fs::write(&broken, "[{\"id\": \"1_2\", ").unwrap();
    let out = aigen(&[
        "data",
        "validate",
        "--data-root",
        root,
        broken.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("broken.json: malformed JSON at line 1"),
        "{}",
        text(&out.stderr)
    );

    // No graphs at all: exit 2 with a hint.
    let out = aigen(&["data", "validate", train.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("--connectivity"));
}

/// Hostile inputs of #18 without a model: each is unusable input (exit 2) with the file and
/// record named, never a clean exit or a score.
#[test]
fn bad_inputs_are_unusable_input_not_results() {
    let dir = tempfile::tempdir().unwrap();
    demo(dir.path());
    let root = dir.path().to_str().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_owned();
    let expect_2 = |o: Output, says: &[&str]| {
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        for s in says {
            assert!(err.contains(s), "no `{s}` in: {err}");
        }
    };
    // An empty annotation list is not a clean file, and its statistics are not zeros.
    std::fs::write(p("empty.json"), "[]").unwrap();
    for cmd in ["validate", "stats"] {
        expect_2(
            aigen(&["data", cmd, "--data-root", root, &p("empty.json")]),
            &["empty.json: no records"],
        );
    }
    // An empty connectivity directory is unusable, not a finding per record.
    std::fs::create_dir(p("no-graphs")).unwrap();
    expect_2(
        aigen(&[
            "data",
            "validate",
            "--connectivity",
            &p("no-graphs"),
            &p("R2R/R2R_train.json"),
        ]),
        &["no-graphs", "no <scan>_connectivity.json"],
    );
    // The demo world trains with --dataset reverie (it has REVERIE/data_v2/).
    assert!(dir
        .path()
        .join("REVERIE/data_v2/REVERIE_train.json")
        .is_file());

    // nav-eval: a reference path that jumps between unconnected viewpoints is refused (it was
    // scored), and so is an instruction index the split does not have.
    let split = p("R2R/R2R_val_unseen.json");
    let mut records: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&split).unwrap()).unwrap();
    let predictions: Vec<serde_json::Value> = records
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| {
            let n = r["instructions"].as_array().unwrap().len();
            (0..n).map(move |k| {
                let trajectory: Vec<serde_json::Value> = r["path"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| serde_json::json!([v, 0.0, 0.0]))
                    .collect();
                serde_json::json!({"instr_id": format!("{}_{k}", r["path_id"]), "trajectory": trajectory})
            })
        })
        .collect();
    std::fs::write(
        p("preds.json"),
        serde_json::to_string(&predictions).unwrap(),
    )
    .unwrap();
    let o = aigen(&[
        "nav-eval",
        &p("preds.json"),
        "--split",
        &split,
        "--data-root",
        root,
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let path = records[0]["path"].as_array().unwrap().clone();
    records[0]["path"] = serde_json::json!([path[0], path[path.len() - 1]]);
    std::fs::write(p("jumped.json"), records.to_string()).unwrap();
    expect_2(
        aigen(&[
            "nav-eval",
            &p("preds.json"),
            "--split",
            &p("jumped.json"),
            "--data-root",
            root,
        ]),
        &[
            "reference split is not valid",
            "jumped.json: record",
            "path[1]",
        ],
    );
    let mut extra = predictions.clone();
    let mut ghost = predictions[0].clone();
    ghost["instr_id"] = serde_json::json!(format!("{}_7", records[0]["path_id"]));
    extra.push(ghost);
    std::fs::write(p("extra.json"), serde_json::to_string(&extra).unwrap()).unwrap();
    expect_2(
        aigen(&[
            "nav-eval",
            &p("extra.json"),
            "--split",
            &split,
            "--data-root",
            root,
        ]),
        &[
            "not instructions of",
            &format!("{}_7", records[0]["path_id"]),
        ],
    );

    // Training configs: a TOML syntax error says where; positions too small for the data is
    // refused naming the key, before a run directory exists.
    std::fs::write(p("bad.toml"), "preset = \"demo\"\n[mle]\nsteps = = 3\n").unwrap();
    #[cfg(feature = "model")]
    {
        expect_2(
            aigen(&["train", "--config", &p("bad.toml"), "--out", &p("run-bad")]),
            &["bad.toml", "line 3, column"],
        );
        std::fs::write(
            p("pos.toml"),
            "preset = \"demo\"\n[generator]\npositions = 8\n",
        )
        .unwrap();
        expect_2(
            aigen(&["train", "--config", &p("pos.toml"), "--out", &p("run-pos")]),
            &["generator.positions"],
        );
        expect_2(
            aigen(&[
                "train",
                "--preset",
                "demo",
                "--out",
                &p("run-dev"),
                "--device",
                "cuda:x",
            ]),
            &["device", "cuda:x"],
        );
        assert!(!dir.path().join("run-pos").exists() && !dir.path().join("run-dev").exists());
    }
}

/// Model directories of #18 that once gave complete-looking wrong output: refused at load,
/// naming the tensor or the file.
#[cfg(feature = "model")]
#[test]
fn bad_models_are_refused_at_load() {
    let dir = tempfile::tempdir().unwrap();
    demo(dir.path());
    let model = tiny_model(dir.path());
    let root = dir.path().to_str().unwrap().to_owned();
    let input = dir.path().join("REVERIE/REVERIE_val_unseen.json");
    let generate = |model: &Path, extra: &[&str]| {
        let out = dir.path().join("out.jsonl");
        let mut a = generate_args(model, &input, &root, &out);
        a.extend(extra.iter().map(|s| s.to_string()));
        let o = aigen(&a.iter().map(String::as_str).collect::<Vec<_>>());
        (o.status.code(), text(&o.stderr), out.exists())
    };
    let copy = |name: &str| {
        let to = dir.path().join(name);
        std::fs::create_dir_all(to.join("discriminator")).unwrap();
        for f in [
            "model.safetensors",
            "aigen_generator.json",
            "tokenizer.json",
            "train_config.toml",
            "discriminator/model.safetensors",
            "discriminator/aigen_discriminator.json",
        ] {
            std::fs::copy(model.join(f), to.join(f)).unwrap();
        }
        to
    };
    // One NaN in a LayerNorm weight: it wrote a file of empty instructions with exit 0.
    let nan = copy("nan");
    let weights = nan.join("model.safetensors");
    let mut bytes = std::fs::read(&weights).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let (name, info) = header
        .as_object()
        .unwrap()
        .iter()
        .find(|(k, _)| k.contains("ln_f.weight"))
        .unwrap();
    let at = 8 + n + info["data_offsets"][0].as_u64().unwrap() as usize;
    bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&weights, bytes).unwrap();
    let (code, err, wrote) = generate(&nan, &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains(name.as_str()) && err.contains("NaN"), "{err}");
    assert!(!wrote);
    // A tokenizer of another vocabulary, and one that is not a tokenizer at all.
    let foreign = copy("foreign");
    let o = aigen(&[
        "tokenizer",
        "train",
        dir.path().join("R2R/R2R_train.json").to_str().unwrap(),
        "--vocab-size",
        "300",
        "--out",
        foreign.join("tokenizer.json").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let (code, err, _) = generate(&foreign, &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("tokenizer.json does not match the model"),
        "{err}"
    );
    std::fs::write(foreign.join("tokenizer.json"), "{\"version\": 1}").unwrap();
    let (code, err, _) = generate(&foreign, &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("not a Hugging Face tokenizer.json"), "{err}");
    // A bad safetensors header names the tensor.
    let broken = copy("broken");
    let weights = broken.join("model.safetensors");
    let mut bytes = std::fs::read(&weights).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = String::from_utf8(bytes[8..8 + n].to_vec()).unwrap();
    let edited = header.replacen("\"F32\"", "\"Q4\" ", 1); // same length
    bytes.splice(8..8 + n, edited.into_bytes());
    std::fs::write(&weights, bytes).unwrap();
    let (code, err, _) = generate(&broken, &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("tensor `") && err.contains("unknown dtype `Q4`"),
        "{err}"
    );
    // No discriminator: the flags that need one are named (issue #28, item 5).
    let mle_only = copy("mle-only");
    std::fs::remove_dir_all(mle_only.join("discriminator")).unwrap();
    let (code, err, _) = generate(&mle_only, &["--strategy", "sample", "--candidates", "3"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("no discriminator") && err.contains("--candidates"),
        "{err}"
    );
    // A follower's directory is named as one (issue #28, item 6).
    let follower = dir.path().join("follower");
    std::fs::create_dir_all(&follower).unwrap();
    std::fs::write(follower.join("aigen_follower.json"), "{}").unwrap();
    let (code, err, _) = generate(&follower, &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("follower directory") && err.contains("aigen follower run"),
        "{err}"
    );
    // Numbers and devices that cannot be honoured.
    for (extra, says) in [
        (
            &["--strategy", "sample", "--temperature", "nan"][..],
            "--temperature NaN",
        ),
        (&["--temperature", "nan"][..], "--temperature NaN"),
        (&["--device", "cuda:x"][..], "`cuda:x` is not a device"),
        (&["--min-score", "nan"][..], "--min-score NaN"),
    ] {
        let (code, err, _) = generate(&model, extra);
        assert_eq!(code, Some(2), "{extra:?}: {err}");
        assert!(err.contains(says), "{extra:?}: {err}");
    }
}

#[test]
fn stats_json() {
    let dir = tempfile::tempdir().unwrap();
    demo(dir.path());
    let file = dir.path().join("R2R/R2R_val_seen.json");
    let out = aigen(&[
        "data",
        "stats",
        "--json",
        "--data-root",
        dir.path().to_str().unwrap(),
        file.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v[0]["items"], 6);
    assert_eq!(v[0]["instructions"], 18);
    assert!(v[0]["path_length_m"]["mean"].as_f64().unwrap() > 2.0);
}

#[test]
fn sample_paths_on_the_demo_world_is_seeded() {
    let dir = tempfile::tempdir().unwrap();
    demo(dir.path());
    let conn = dir.path().join("Matterport3D/connectivity");
    let boxes = dir.path().join("REVERIE/BBoxes.json");
    let run = |out: &str, seed: &str| {
        let out_path = dir.path().join(out);
        let o = aigen(&[
            "sample-paths",
            "--connectivity",
            conn.to_str().unwrap(),
            "--objects",
            boxes.to_str().unwrap(),
            "--out",
            out_path.to_str().unwrap(),
            "--per-scan",
            "10",
            "--min-length-m",
            "0",
            "--seed",
            seed,
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        std::fs::read_to_string(out_path).unwrap()
    };
    let a = run("a.jsonl", "1");
    assert_eq!(a, run("b.jsonl", "1"));
    assert_ne!(a, run("c.jsonl", "2"));
    assert_eq!(a.lines().count(), 30);
}

fn env_dir(var: &str) -> Option<std::path::PathBuf> {
    aigen_testutil::env_dir(var, "real-data test")
}

/// One generated-instruction line per text, on a dummy two-viewpoint path.
fn generated_lines(texts: &[(String, String)]) -> String {
    texts
        .iter()
        .map(|(id, t)| {
            serde_json::json!({"id": id, "scan": "s", "path": ["a", "b"], "heading": 0.5, "objid": "3",
                "pos_vps": ["b"], "instruction": t})
            .to_string()
                + "\n"
        })
        .collect()
}

#[test]
fn duet_export_matches_hugging_face_bert_ids() {
    let Some(models) = env_dir("AIGEN_MODELS") else {
        return;
    };
    let tokenizer = models.join("all-MiniLM-L6-v2/tokenizer.json");
    let fixture: serde_json::Value =
        serde_json::from_str(include_str!("fixtures/bert_ids.json")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let export = |texts: &[(String, String)]| -> Vec<serde_json::Value> {
        let input = dir.path().join("gen.jsonl");
        let out = dir.path().join("out.jsonl");
        std::fs::write(&input, generated_lines(texts)).unwrap();
        let o = aigen(&[
            "export",
            "--input",
            input.to_str().unwrap(),
            "--format",
            "duet-enc-jsonl",
            "--tokenizer",
            tokenizer.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        std::fs::read_to_string(out)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let tricky: Vec<(String, String)> = fixture["tricky"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
        .map(|(i, t)| (format!("t{i}"), t["text"].as_str().unwrap().to_owned()))
        .collect();
    for (line, expected) in export(&tricky)
        .iter()
        .zip(fixture["tricky"].as_array().unwrap())
    {
        assert_eq!(
            line["instr_encoding"], expected["ids"],
            "{}",
            expected["text"]
        );
        assert_eq!(
            line["instr_id"].as_str().unwrap().split('_').nth(1),
            Some("3")
        );
    }

    let Some(data) = env_dir("AIGEN_DATA") else {
        return;
    };
    let mut texts = Vec::new();
    for file in ["R2R/R2R_val_unseen.json", "REVERIE/REVERIE_val_unseen.json"] {
        let records: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(data.join(file)).unwrap()).unwrap();
        for r in records.as_array().unwrap() {
            let key = if file.starts_with("R2R") {
                r["path_id"].to_string()
            } else {
                r["id"].as_str().unwrap().to_owned()
            };
            for (k, t) in r["instructions"].as_array().unwrap().iter().enumerate() {
                texts.push((format!("{file}\t{key}_{k}"), t.as_str().unwrap().to_owned()));
            }
        }
    }
    // Exported under plain ids (an id may not hold the tab that joins file and id here).
    let plain: Vec<(String, String)> = texts
        .iter()
        .enumerate()
        .map(|(i, (_, t))| (format!("x{i}"), t.clone()))
        .collect();
    let lines = export(&plain);
    assert_eq!(lines.len() as u64, fixture["all_count"].as_u64().unwrap());
    use sha2::Digest;
    let mut digest = sha2::Sha256::new();
    let mut by_id = std::collections::HashMap::new();
    for (line, (id, _)) in lines.iter().zip(&texts) {
        let ids: Vec<String> = line["instr_encoding"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.to_string())
            .collect();
        digest.update(format!("{id}\t{}\n", ids.join(" ")).as_bytes());
        by_id.insert(id.clone(), line["instr_encoding"].clone());
    }
    for s in fixture["sample"].as_array().unwrap() {
        let id = format!(
            "{}\t{}",
            s["file"].as_str().unwrap(),
            s["instr_id"].as_str().unwrap()
        );
        assert_eq!(by_id[&id], s["ids"], "{id}");
    }
    let hex: String = digest
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    assert_eq!(hex, fixture["all_sha256"].as_str().unwrap());
}

#[test]
fn report_writes_a_checked_site() {
    let dir = tempfile::tempdir().unwrap();
    demo(&dir.path().join("data"));
    let split = dir.path().join("data/REVERIE/REVERIE_val_seen.json");
    let records: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&split).unwrap()).unwrap();
    let preds: Vec<serde_json::Value> = records
        .iter()
        .map(|r| serde_json::json!({"id": r["id"], "instruction": r["instructions"][0], "score": 0.25}))
        .collect();
    let preds_path = dir.path().join("preds.json");
    std::fs::write(&preds_path, serde_json::Value::Array(preds).to_string()).unwrap();
    let site = dir.path().join("site");
    let (data, site_arg) = (dir.path().join("data"), site.to_str().unwrap());
    let args = [
        "report",
        "--split",
        split.to_str().unwrap(),
        "--preds",
        preds_path.to_str().unwrap(),
        "--data-root",
        data.to_str().unwrap(),
        "--out",
        site_arg,
        "--check",
    ];
    let out = aigen(&args);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains(": 0 problems"),
        "{}",
        text(&out.stderr)
    );
    assert_eq!(
        text(&out.stdout).trim(),
        site.join("index.html").display().to_string()
    );
    let items = std::fs::read_dir(site.join("items")).unwrap().count();
    assert_eq!(items, records.len());
    // A directory with other files is refused (exit 2, message names it).
    std::fs::write(dir.path().join("data/notes.txt"), "x").unwrap();
    let mut foreign = args;
    foreign[8] = data.to_str().unwrap();
    let out = aigen(&foreign);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("refusing"),
        "{}",
        text(&out.stderr)
    );
}

/// `aigen generate` of `model` on `input` into `out`.
#[cfg(feature = "model")]
fn generate_args(model: &Path, input: &Path, root: &str, out: &Path) -> Vec<String> {
    let path = |p: &Path| p.to_str().unwrap().to_owned();
    vec![
        "generate".into(),
        "--model".into(),
        path(model),
        "--input".into(),
        path(input),
        "--data-root".into(),
        root.into(),
        "--out".into(),
        path(out),
    ]
}

/// Trains a tiny demo model once per test binary run (in `dir`), returning its `best/`.
#[cfg(feature = "model")]
fn tiny_model(dir: &Path) -> std::path::PathBuf {
    let run = dir.join("run");
    let o = aigen(&[
        "train",
        "--preset",
        "demo",
        "--out",
        run.to_str().unwrap(),
        "--mle-steps",
        "30",
        "--adversarial-steps",
        "4",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    run.join("best")
}

/// `aigen bench generate` on one thread with `extra` flags.
#[cfg(feature = "model")]
fn bench_generate(model: &Path, input: &Path, root: &str, extra: &[&str]) -> std::process::Output {
    let mut a = vec![
        "bench",
        "generate",
        "--model",
        model.to_str().unwrap(),
        "--input",
        input.to_str().unwrap(),
        "--data-root",
        root,
        "--threads",
        "1",
    ];
    a.extend(extra);
    aigen(&a)
}

/// `generator.copy = true` trains a copying speaker from the CLI, copying pieces or (with
/// `copy_unit = "name"`) whole names; `aigen generate` decodes it (the same lines for any batch
/// size, so a name being copied survives the continuous batcher's admissions and compactions),
/// and the Hugging Face export is refused with the reason. Whole names need the head.
#[cfg(feature = "model")]
#[test]
fn a_copying_speaker_trains_generates_and_refuses_the_hf_export() {
    for unit in ["piece", "name"] {
        copying_speaker(unit);
    }
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("no-head.toml");
    std::fs::write(
        &cfg,
        "preset = \"demo\"\n[generator]\ncopy_unit = \"name\"\n",
    )
    .unwrap();
    let o = aigen(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        dir.path().join("run").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = text(&o.stderr);
    assert!(
        err.contains("generator.copy_unit") && err.contains("generator.copy = true"),
        "{err}"
    );
}

#[cfg(feature = "model")]
fn copying_speaker(unit: &str) {
    let dir = tempfile::tempdir().unwrap();
    demo(dir.path());
    let cfg = dir.path().join("copy.toml");
    std::fs::write(
        &cfg,
        format!(
            "preset = \"demo\"\n[generator]\ncopy = true\ncopy_unit = \"{unit}\"\n[mle]\nsteps = 30\n\
             [adversarial]\nsteps = 4\n"
        ),
    )
    .unwrap();
    let run = dir.path().join("run");
    let o = aigen(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let model = run.join("best");
    let config = std::fs::read_to_string(model.join("aigen_generator.json")).unwrap();
    assert!(config.contains("\"copy\": true"), "{config}");
    assert_eq!(
        config.contains("\"separator\""),
        unit == "name",
        "{unit}: {config}"
    );
    let input = dir.path().join("REVERIE/REVERIE_train.json");
    let root = dir.path().to_str().unwrap().to_owned();
    let lines = |name: &str, batch: &str| {
        let out = dir.path().join(name);
        let mut a = generate_args(&model, &input, &root, &out);
        a.extend(["--batch-size".to_string(), batch.to_string()]);
        let o = aigen(&a.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(o.status.success(), "{}", text(&o.stderr));
        std::fs::read_to_string(out).unwrap()
    };
    let one = lines("one.jsonl", "1");
    assert_eq!(one.lines().count(), 12);
    assert_eq!(one, lines("five.jsonl", "5"));
    let export = dir.path().join("export");
    let o = bench_generate(
        &model,
        &input,
        &root,
        &["--export", export.to_str().unwrap()],
    );
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(err.contains("GPT2LMHeadModel cannot represent"), "{err}");
}

#[cfg(feature = "model")]
#[test]
fn generate_resumes_after_kill_9_and_shards_merge_to_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    demo(dir.path());
    let model = tiny_model(dir.path());
    let input = dir.path().join("REVERIE/REVERIE_train.json");
    let root = dir.path().to_str().unwrap().to_owned();
    let gen_args = |out: &Path| -> Vec<String> {
        let mut a = generate_args(&model, &input, &root, out);
        a.extend(["--chunk-size", "2", "--score"].map(String::from));
        a
    };
    let straight = dir.path().join("straight.jsonl");
    let o = aigen(
        &gen_args(&straight)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let expected = std::fs::read(&straight).unwrap();
    assert_eq!(String::from_utf8_lossy(&expected).lines().count(), 12);

    // kill -9 once some chunks exist, then rerun with the same arguments.
    let killed = dir.path().join("killed.jsonl");
    let shards = dir.path().join("killed.jsonl.shards");
    let mut child = Command::new(env!("CARGO_BIN_EXE_aigen"))
        .args(gen_args(&killed))
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while std::fs::read_dir(&shards)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter(|e| e.file_name().to_string_lossy().starts_with("chunk-"))
                .count()
        })
        .unwrap_or(0)
        < 1
        && started.elapsed().as_secs() < 60
    {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let o = aigen(
        &gen_args(&killed)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        std::fs::read(&killed).unwrap() == expected,
        "resumed output differs"
    );

    // Two array jobs, then merge.
    let sharded = dir.path().join("sharded.jsonl");
    for k in ["0/2", "1/2"] {
        let mut a = gen_args(&sharded);
        a.extend(["--shard".into(), k.into()]);
        let o = aigen(&a.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(o.status.success(), "{}", text(&o.stderr));
    }
    let shard_dir = dir.path().join("sharded.jsonl.shards");
    let o = aigen(&[
        "merge",
        "--shards",
        shard_dir.to_str().unwrap(),
        "--out",
        sharded.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        std::fs::read(&sharded).unwrap() == expected,
        "sharded output differs"
    );
    let prov: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("sharded.jsonl.provenance.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(prov["model_weights_sha256"].as_str().unwrap().len(), 64);
    for input in ["objects_sha256", "graphs_sha256"] {
        assert_eq!(prov[input].as_str().unwrap().len(), 64, "{input}");
    }

    // The same job on another data root whose boxes name an object otherwise (the same world
    // made again, one name changed) is refused naming the input and both digests, not mixed
    // in (issue #28, item 2); the graphs are the same and are not named.
    let other = tempfile::tempdir().unwrap();
    demo(other.path());
    let boxes = other.path().join("REVERIE/BBoxes.json");
    let renamed = std::fs::read_to_string(&boxes)
        .unwrap()
        .replace("\"name\":\"mirror\"", "\"name\":\"lamp\"");
    std::fs::write(&boxes, renamed).unwrap();
    let mut a = generate_args(&model, &input, other.path().to_str().unwrap(), &sharded);
    a.extend(["--chunk-size", "2", "--score", "--shard", "1/2"].map(String::from));
    let o = aigen(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let before = prov["objects_sha256"].as_str().unwrap();
    assert!(
        err.contains(&format!("objects_sha256 was {before}, now "))
            && !err.contains("graphs_sha256"),
        "{err}"
    );

    // A finished chunk edited afterwards (valid JSON, changed text) is never passed on: merge
    // names it and the command that redoes it; that command restores the same bytes.
    let chunk = shard_dir.join("chunk-000001.jsonl");
    let edited = std::fs::read_to_string(&chunk).unwrap().replacen(
        "\"instruction\":\"",
        "\"instruction\":\"edited ",
        1,
    );
    std::fs::write(&chunk, edited).unwrap();
    let merged_again = dir.path().join("merged-again.jsonl");
    let merge = |out: &Path| {
        aigen(&[
            "merge",
            "--shards",
            shard_dir.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let o = merge(&merged_again);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("chunk-000001.jsonl")
            && err.contains("SHA-256")
            && err.contains("--chunk-size 2 --score --redo-damaged"),
        "{err}"
    );
    assert!(!merged_again.exists());
    let mut a = gen_args(&sharded);
    a.extend(["--shard".into(), "1/2".into()]);
    let o = aigen(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(2), "resume checks too");
    assert!(
        text(&o.stderr).contains("chunk-000001.jsonl"),
        "{}",
        text(&o.stderr)
    );
    let mut a = gen_args(&sharded);
    a.push("--redo-damaged".into());
    let o = aigen(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(std::fs::read(&sharded).unwrap() == expected);
    let o = merge(&merged_again);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(std::fs::read(&merged_again).unwrap() == expected);

    // Sharded + merged equals unsharded with the critic filtering and reranking: `--min-score`
    // travels with the shards (it used to be lost, keeping every rejected instruction).
    let scored = |out: &Path, extra: &[&str]| -> Vec<String> {
        let mut a = gen_args(out);
        a.extend(
            ["--strategy", "sample", "--candidates", "3"]
                .iter()
                .chain(extra)
                .map(|s| s.to_string()),
        );
        a
    };
    let all = dir.path().join("sampled-all.jsonl");
    let o = aigen(
        &scored(&all, &[])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let mut scores: Vec<f64> = std::fs::read_to_string(&all)
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["score"]
                .as_f64()
                .unwrap()
        })
        .collect();
    scores.sort_by(f64::total_cmp);
    let min = format!("{}", scores[scores.len() / 2]);
    let keep = scores
        .iter()
        .filter(|&&s| s >= scores[scores.len() / 2])
        .count();
    assert!(keep > 0 && keep < scores.len(), "{scores:?}");
    let filtered = dir.path().join("filtered.jsonl");
    let o = aigen(
        &scored(&filtered, &["--min-score", &min])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let expected_filtered = std::fs::read(&filtered).unwrap();
    assert_eq!(
        String::from_utf8_lossy(&expected_filtered).lines().count(),
        keep
    );
    let filtered_sharded = dir.path().join("filtered-sharded.jsonl");
    for k in ["0/3", "2/3", "1/3"] {
        let o = aigen(
            &scored(&filtered_sharded, &["--min-score", &min, "--shard", k])
                .iter()
                .map(String::as_str)
                .collect::<Vec<_>>(),
        );
        assert!(o.status.success(), "{}", text(&o.stderr));
    }
    let o = aigen(&[
        "merge",
        "--shards",
        dir.path()
            .join("filtered-sharded.jsonl.shards")
            .to_str()
            .unwrap(),
        "--out",
        filtered_sharded.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        std::fs::read(&filtered_sharded).unwrap() == expected_filtered,
        "sharded output with --min-score and --candidates differs"
    );
    let prov: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("filtered-sharded.jsonl.provenance.json"))
            .unwrap(),
    )
    .unwrap();
    assert_eq!(prov["dropped_below_min_score"], scores.len() - keep);
    // A shard job with another filter is refused, not mixed in.
    let o = aigen(
        &scored(
            &filtered_sharded,
            &["--min-score", "0.01", "--shard", "0/3"],
        )
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>(),
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));

    // A rerun with other settings into the same output is refused.
    let mut a = gen_args(&straight);
    a.extend(["--seed".into(), "5".into()]);
    let o = aigen(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("other arguments"),
        "{}",
        text(&o.stderr)
    );
}

#[cfg(feature = "model")]
#[test]
fn tokenizer_train_caps_the_vocab() {
    let dir = tempfile::tempdir().unwrap();
    demo(dir.path());
    let tok = dir.path().join("tok.json");
    let train = dir.path().join("REVERIE/REVERIE_train.json");
    let o = aigen(&[
        "tokenizer",
        "train",
        train.to_str().unwrap(),
        "--vocab-size",
        "300",
        "--out",
        tok.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&tok).unwrap()).unwrap();
    assert!(t["model"]["vocab"].as_object().unwrap().len() <= 300);
}

#[test]
fn predictions_export_is_what_eval_reads() {
    let dir = tempfile::tempdir().unwrap();
    demo(dir.path());
    let refs = dir.path().join("REVERIE/REVERIE_val_seen.json");
    let items: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&refs).unwrap()).unwrap();
    // Each item's first human instruction as the "generated" one: BLEU-1 must then be 1.
    let texts: Vec<(String, String)> = items
        .as_array()
        .unwrap()
        .iter()
        .map(|it| {
            (
                it["id"].as_str().unwrap().to_owned(),
                it["instructions"][0].as_str().unwrap().to_owned(),
            )
        })
        .collect();
    let input = dir.path().join("gen.jsonl");
    std::fs::write(&input, generated_lines(&texts)).unwrap();
    let preds = dir.path().join("preds.json");
    let o = aigen(&[
        "export",
        "--input",
        input.to_str().unwrap(),
        "--format",
        "predictions",
        "--out",
        preds.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let list: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&preds).unwrap()).unwrap();
    assert_eq!(list.len(), texts.len());
    assert_eq!(list[0]["id"], texts[0].0.as_str());
    let report = dir.path().join("eval.json");
    let o = aigen(&[
        "eval",
        "--refs",
        refs.to_str().unwrap(),
        "--preds",
        preds.to_str().unwrap(),
        "--metrics",
        "bleu",
        "--json",
        report.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let bleu1 = r["metrics"]["Bleu_1"]["corpus"].as_f64().unwrap();
    assert!((bleu1 - 1.0).abs() < 1e-9, "BLEU-1 {bleu1}");
    // `aigen-eval` (no libtorch) is the same command: the same report, byte for byte.
    let report2 = dir.path().join("eval2.json");
    let o = Command::new(env!("CARGO_BIN_EXE_aigen-eval"))
        .args([
            "--refs",
            refs.to_str().unwrap(),
            "--preds",
            preds.to_str().unwrap(),
            "--metrics",
            "bleu",
            "--json",
            report2.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_eq!(
        std::fs::read(&report).unwrap(),
        std::fs::read(&report2).unwrap()
    );
}

/// The demo world in `dir` and predictions for its REVERIE val_seen split, one per record as
/// `pred` makes it: (the split, the predictions file, their count).
fn demo_val_seen_preds(
    dir: &Path,
    pred: impl Fn(&serde_json::Value) -> serde_json::Value,
) -> (std::path::PathBuf, std::path::PathBuf, usize) {
    demo(dir);
    let refs = dir.join("REVERIE/REVERIE_val_seen.json");
    let items: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&refs).unwrap()).unwrap();
    let preds: Vec<serde_json::Value> = items.as_array().unwrap().iter().map(pred).collect();
    let path = dir.join("preds.json");
    std::fs::write(&path, serde_json::to_string(&preds).unwrap()).unwrap();
    (refs, path, preds.len())
}

/// `aigen eval --grounding` on the demo world: the report carries a model and a human row, the
/// human instructions (used as predictions) name their targets, recitation is measured against
/// the training file's scans, and the inputs it needs are asked for by name.
#[test]
fn eval_grounding_reports_model_and_human_rows() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_str().unwrap();
    let (refs, preds_path, n) = demo_val_seen_preds(dir.path(), |it| {
        let id = format!("{}_0", it["id"].as_str().unwrap());
        serde_json::json!({"instr_id": id, "instruction": it["instructions"][0]})
    });
    let train = dir.path().join("REVERIE/REVERIE_train.json");
    let report = dir.path().join("eval.json");
    let args = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = [
            "eval",
            "--refs",
            refs.to_str().unwrap(),
            "--preds",
            preds_path.to_str().unwrap(),
            "--metrics",
            "cider_d",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let run = |a: Vec<String>| aigen(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let o = run(args(&[
        "--grounding",
        "--data-root",
        root,
        "--train",
        train.to_str().unwrap(),
        "--json",
        report.to_str().unwrap(),
    ]));
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = text(&o.stdout);
    assert!(
        out.contains("off-path, per mention") && out.contains("human"),
        "{out}"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let g = &r["grounding"];
    let n = n as u64;
    assert_eq!(g["model"]["instructions"], n);
    assert_eq!(g["per_item"].as_array().unwrap().len() as u64, n);
    assert!(
        g["model"]["mentions_per_instruction"].as_f64().unwrap() > 0.5,
        "{g}"
    );
    let named = g["model"]["target"]["per_item"].as_f64().unwrap();
    assert!(
        named > 0.9,
        "human instructions name their targets: {named}"
    );
    assert!(g["model"]["recitation"].is_number() && g["human"]["recitation"].is_number());
    assert!(g["one_per_path_ceiling"].as_f64().unwrap() <= 1.0);
    // What it needs, asked for by name.
    let o = run(args(&["--grounding"]));
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("--bboxes"), "{}", text(&o.stderr));
    let map = dir.path().join("refs_map.json");
    std::fs::write(&map, r#"{"a": ["walk"]}"#).unwrap();
    let map_preds = dir.path().join("preds_map.json");
    std::fs::write(&map_preds, r#"{"a": "walk"}"#).unwrap();
    let o = aigen(&[
        "eval",
        "--refs",
        map.to_str().unwrap(),
        "--preds",
        map_preds.to_str().unwrap(),
        "--grounding",
        "--data-root",
        root,
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("annotation file"),
        "{}",
        text(&o.stderr)
    );
}

/// `aigen eval`'s text block on the demo world: a one-template speaker beside the human row,
/// in the table and the JSON, the same bytes twice; object names and garbled copies only with
/// an object table, paths only with annotation records.
#[test]
fn eval_text_reports_model_and_human_rows() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_str().unwrap();
    let (refs, preds_path, n) = demo_val_seen_preds(
        dir.path(),
        |it| serde_json::json!({"id": it["id"], "instruction": "Go to the kitchen and bring me the zzqxv"}),
    );
    let eval = |json: &Path, extra: &[&str]| {
        let mut a = vec![
            "eval",
            "--refs",
            refs.to_str().unwrap(),
            "--preds",
            preds_path.to_str().unwrap(),
            "--metrics",
            "bleu",
            "--json",
            json.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        let o = aigen(&a);
        assert!(o.status.success(), "{}", text(&o.stderr));
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
        (text(&o.stdout), r["text"].clone())
    };
    let grounded = dir.path().join("grounded.json");
    let (out, t) = eval(&grounded, &["--grounding", "--data-root", root]);
    for label in [
        "text (words: English and the object names",
        "distinct per item",
        "garbled copies",
    ] {
        assert!(out.contains(label), "{label}: {out}");
    }
    let (m, h) = (&t["model"], &t["human"]);
    assert_eq!(
        (m["outputs"].as_u64(), h["outputs"].as_u64()),
        (Some(n as u64), Some(n as u64))
    );
    assert_eq!(m["distinct_outputs"], 1);
    assert_eq!(m["opening"]["text"], "go to the");
    assert_eq!(m["unknown_words"], 1.0);
    assert_eq!(m["unknown"][0]["text"], "zzqxv");
    assert!(m["garbled"].is_number() && t["object_names"] == true, "{t}");
    assert!(h["distinct_per_item"].as_f64().unwrap() > 0.5, "{h}");
    assert!(h["unknown_words"].as_f64().unwrap() < 1.0, "{h}");
    // The same input gives the same bytes.
    let again = dir.path().join("again.json");
    eval(&again, &["--grounding", "--data-root", root]);
    assert_eq!(
        std::fs::read(&grounded).unwrap(),
        std::fs::read(&again).unwrap()
    );
    // Without an object table: English words only, no garbled copies, and the table says so;
    // the paths still come from the annotation file.
    let plain = dir.path().join("plain.json");
    let (out, t) = eval(&plain, &[]);
    assert!(out.contains("English only"), "{out}");
    assert!(
        t["model"]["garbled"].is_null() && t["object_names"] == false,
        "{t}"
    );
    assert!(t["garbled_unavailable"]
        .as_str()
        .unwrap()
        .contains("object table"));
    assert_eq!(t["paths_from_annotations"], true);
}

#[cfg(feature = "model")]
#[test]
fn beam_n_best_is_reranked_by_the_critic() {
    let dir = tempfile::tempdir().unwrap();
    demo(dir.path());
    let model = tiny_model(dir.path());
    let input = dir.path().join("REVERIE/REVERIE_train.json");
    let run = |out: &str, extra: &[&str]| -> (Option<i32>, String, Vec<serde_json::Value>) {
        let out = dir.path().join(out);
        let mut args = vec![
            "generate",
            "--model",
            model.to_str().unwrap(),
            "--input",
            input.to_str().unwrap(),
            "--data-root",
            dir.path().to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--strategy",
            "beam",
            "--beam-width",
            "4",
        ];
        args.extend_from_slice(extra);
        let o = aigen(&args);
        let lines = std::fs::read_to_string(&out)
            .unwrap_or_default()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        (o.status.code(), text(&o.stderr), lines)
    };
    let (code, err, top) = run("top.jsonl", &["--score"]);
    assert_eq!(code, Some(0), "{err}");
    let (code, err, reranked) = run("reranked.jsonl", &["--candidates", "4"]);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(top.len(), reranked.len());
    // The beam's answer is one of the candidates, so the critic's pick scores at least as high.
    for (a, b) in top.iter().zip(&reranked) {
        assert_eq!(a["id"], b["id"]);
        let (sa, sb) = (a["score"].as_f64().unwrap(), b["score"].as_f64().unwrap());
        assert!(
            sb >= sa - 1e-6,
            "{}: reranked {sb} < beam top {sa}",
            a["id"]
        );
    }
    let (code, err, _) = run("bad.jsonl", &["--candidates", "5"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("beam width 4"), "{err}");
    // Weighing the generator's own score heavily gives back the beam's order (which the critic
    // alone changed somewhere); it is recorded.
    assert!(top
        .iter()
        .zip(&reranked)
        .any(|(a, b)| a["instruction"] != b["instruction"]));
    let heavy = ["--candidates", "4", "--lm-weight", "1e9"];
    let (code, err, weighted) = run("weighted.jsonl", &heavy);
    assert_eq!(code, Some(0), "{err}");
    for (a, b) in top.iter().zip(&weighted) {
        assert_eq!(a["instruction"], b["instruction"], "{}", a["id"]);
    }
    let prov = std::fs::read_to_string(dir.path().join("weighted.jsonl.provenance.json")).unwrap();
    assert!(prov.contains("\"lm_weight\": 1000000000"), "{prov}");
    for (flags, says) in [
        (&["--candidates", "4", "--lm-weight=-1"][..], "at least 0"),
        (&["--lm-weight", "0.5"][..], "candidates above 1"),
    ] {
        let (code, err, _) = run("refused.jsonl", flags);
        assert_eq!(code, Some(2), "{err}");
        assert!(err.contains("lm_weight") && err.contains(says), "{err}");
    }
    // Minimum Bayes risk chooses among the same n-best by agreement: each choice is one of the
    // candidates, it is recorded, it is no critic's choice (no score), and it is refused alone
    // or with a weight for the critic.
    let (code, err, mbr) = run("mbr.jsonl", &["--candidates", "4", "--mbr"]);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(mbr.len(), top.len());
    assert!(mbr
        .iter()
        .all(|l| l.get("score").is_none_or(|s| s.is_null())));
    let prov = std::fs::read_to_string(dir.path().join("mbr.jsonl.provenance.json")).unwrap();
    assert!(prov.contains("\"mbr\": true"), "{prov}");
    for (flags, says) in [
        (&["--mbr"][..], "candidates above 1"),
        (
            &["--candidates", "4", "--mbr", "--lm-weight", "1"][..],
            "lm_weight",
        ),
    ] {
        let (code, err, _) = run("refused.jsonl", flags);
        assert_eq!(code, Some(2), "{err}");
        assert!(err.contains("mbr") && err.contains(says), "{err}");
    }
}

/// `aigen plot` on a real (tiny) training run: the four figures in PNG and SVG, with the size
/// each figure's panel count gives, ink in several colours (lines and text), and every series.
#[cfg(feature = "model")]
#[test]
fn plot_writes_png_and_svg_figures_of_a_training_run() {
    let dir = tempfile::tempdir().unwrap();
    // Short D warm-up so L_G is logged; evaluations in both stages.
    let config = dir.path().join("config.toml");
    std::fs::write(
        &config,
        "preset = \"demo\"\n[mle]\nsteps = 30\n[adversarial]\nsteps = 6\n\
         discriminator_warmup_steps = 2\n[eval]\nevery = 15\n",
    )
    .unwrap();
    let run = dir.path().join("run");
    let o = aigen(&[
        "train",
        "--config",
        config.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = dir.path().join("plots");
    let o = aigen(&[
        "plot",
        run.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    // (figure, panels, legends that must appear in the SVG)
    let figures = [
        ("mle", 3, &["loss", "lr", "grad norm", "MLE loss"][..]),
        ("adversarial", 2, &["L_D", "L_G", "D(real)", "D(fake)"][..]),
        (
            "validation",
            5,
            &[
                "CIDEr-D", "BLEU-4", "ROUGE-L", "Div-1", "Div-2", "length", "unigrams",
            ][..],
        ),
        (
            "adversarial-diagnostics",
            8,
            &[
                "on reals", "on fakes", "as fed", "hard ids", "fake p50", "rollout", "CE",
            ][..],
        ),
    ];
    for (name, panels, legends) in figures {
        let png = image::open(out.join(format!("{name}.png")))
            .unwrap()
            .to_rgb8();
        assert_eq!(png.dimensions(), (900, 300 * panels), "{name}.png");
        let colours: std::collections::HashSet<[u8; 3]> = png.pixels().map(|p| p.0).collect();
        assert!(colours.len() >= 8, "{name}.png: {} colours", colours.len());
        // The caption band of the first panel holds dark (text) pixels: the font rendered.
        let dark = (0..900)
            .flat_map(|x| (0..24).map(move |y| (x, y)))
            .filter(|&(x, y)| png.get_pixel(x, y).0.iter().all(|&c| c < 100))
            .count();
        assert!(
            dark > 50,
            "{name}.png: no caption text ({dark} dark pixels)"
        );

        let svg = std::fs::read_to_string(out.join(format!("{name}.svg"))).unwrap();
        assert!(svg.trim_start().starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("<text").count(), svg.matches("</text>").count());
        assert!(
            svg.matches("<polyline").count() >= legends.len() - 1,
            "{name}.svg"
        );
        let texts: Vec<&str> = svg
            .split("<text")
            .skip(1)
            .map(|t| {
                t.split_once('>')
                    .unwrap()
                    .1
                    .split("</text>")
                    .next()
                    .unwrap()
                    .trim()
            })
            .collect();
        for legend in legends {
            assert!(
                texts
                    .iter()
                    .any(|t| *t == *legend || t.starts_with(&format!("{legend} ("))),
                "{name}.svg lacks {legend}: {texts:?}"
            );
        }
    }
    for only in ["png", "svg"] {
        let sub = dir.path().join(only);
        let o = aigen(&[
            "plot",
            run.to_str().unwrap(),
            "--out",
            sub.to_str().unwrap(),
            "--format",
            only,
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        let mut names: Vec<_> = std::fs::read_dir(&sub)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        let mut expected = [
            "adversarial",
            "adversarial-diagnostics",
            "mle",
            "validation",
        ]
        .map(|n| format!("{n}.{only}"));
        expected.sort();
        assert_eq!(names, expected);
    }
}

/// Malformed and empty logs are errors naming the file (and line).
#[test]
fn plot_rejects_malformed_and_empty_logs() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("log.jsonl");
    std::fs::write(&log, "{\"step\":1,\"loss\":2}\n{\"step\":2,\"loss\":\n").unwrap();
    let o = aigen(&["plot", dir.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(err.contains("log.jsonl") && err.contains("line 2"), "{err}");
    std::fs::write(&log, "\n").unwrap();
    let o = aigen(&["plot", dir.path().to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("empty log"), "{}", text(&o.stderr));
    assert!(!dir.path().join("plots").exists());
}

#[test]
fn follower_trains_walks_and_scores_instructions_on_the_demo_world() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    let out = aigen(&["demo", "--out", world.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let run = dir.path().join("run");
    let out = aigen(&[
        "follower",
        "train",
        "--preset",
        "demo",
        "--out",
        run.to_str().unwrap(),
        "--threads",
        "1",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("best val_seen SPL"),
        "{}",
        text(&out.stderr)
    );
    let model = run.join("best");
    let split = world.join("REVERIE/REVERIE_val_seen.json");
    let preds = dir.path().join("preds.json");
    let root = world.to_str().unwrap();
    let follower_run = |input: &Path, out: &Path, extra: &[&str]| {
        let mut a = vec![
            "follower",
            "run",
            "--model",
            model.to_str().unwrap(),
            "--input",
            input.to_str().unwrap(),
            "--data-root",
            root,
            "--out",
            out.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        aigen(&a)
    };
    let out = follower_run(&split, &preds, &[]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let scores = dir.path().join("nav.json");
    let out = aigen(&[
        "nav-eval",
        preds.to_str().unwrap(),
        "--split",
        split.to_str().unwrap(),
        "--data-root",
        root,
        "--json",
        scores.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let nav: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&scores).unwrap()).unwrap();
    // The same walks scored inside the trainer and by nav-eval: the log's last val_seen SR
    // belongs to `final`, and `best` was the best one, so nav-eval's SPL is the best logged.
    let log = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    let best_spl = log
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["event"] == "follower_eval" && v["best"] == true)
        .map(|v| v["spl"].as_f64().unwrap())
        .next_back()
        .unwrap();
    assert_eq!(nav["summary"]["SPL"].as_f64().unwrap(), best_spl);
    // `follower run` is a job like `generate`: the same chunks walked in one run, in two
    // shards then merged, or resumed after a lost chunk give the same bytes; a resume with
    // another batch size is refused naming it; a damaged chunk is refused naming its file.
    let walk = |out: &Path, extra: &[&str]| {
        let mut a = vec!["--chunk-size", "3"];
        a.extend_from_slice(extra);
        follower_run(&split, out, &a)
    };
    let whole = dir.path().join("whole.json");
    let out = walk(&whole, &["--batch-size", "2"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(
        serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(&whole).unwrap())
            .unwrap(),
        serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(&preds).unwrap())
            .unwrap(),
        "chunked walks equal the one-batch walks of this demo model"
    );
    let sharded = dir.path().join("sharded.json");
    for shard in ["0/2", "1/2"] {
        let out = walk(&sharded, &["--batch-size", "2", "--shard", shard]);
        assert!(out.status.success(), "{}", text(&out.stderr));
        assert!(!sharded.exists());
    }
    let shards = dir.path().join("sharded.json.shards");
    let out = aigen(&[
        "follower",
        "merge",
        "--shards",
        shards.to_str().unwrap(),
        "--out",
        sharded.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(
        std::fs::read(&sharded).unwrap(),
        std::fs::read(&whole).unwrap()
    );
    std::fs::remove_file(shards.join("chunk-000001.jsonl")).unwrap();
    std::fs::remove_file(shards.join("chunk-000001.done.json")).unwrap();
    std::fs::remove_file(&sharded).unwrap();
    let out = walk(&sharded, &["--batch-size", "2"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(
        std::fs::read(&sharded).unwrap(),
        std::fs::read(&whole).unwrap()
    );
    let out = walk(&sharded, &["--batch-size", "3"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("batch_size was 2, now 3"),
        "{}",
        text(&out.stderr)
    );
    let chunk = shards.join("chunk-000000.jsonl");
    let mut bytes = std::fs::read(&chunk).unwrap();
    bytes[10] ^= 1;
    std::fs::write(&chunk, bytes).unwrap();
    let out = walk(&sharded, &["--batch-size", "2"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("chunk-000000"),
        "{}",
        text(&out.stderr)
    );
    // SRDF's filter, on R2R paths as generated records (instruction 1 of each: another
    // path's), so that `nav-eval` can score the same walks: the filter's nDTW is its nDTW.
    let r2r = world.join("R2R/R2R_val_seen.json");
    let episodes: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&r2r).unwrap()).unwrap();
    let eps = episodes.as_array().unwrap();
    let mut lines = Vec::new();
    for (i, e) in eps.iter().enumerate() {
        let other = &eps[(i + eps.len() / 2) % eps.len()];
        for k in 0..e["instructions"].as_array().unwrap().len() {
            let text = if k == 1 {
                &other["instructions"][1]
            } else {
                &e["instructions"][k]
            };
            let rec = serde_json::json!({
                "id": format!("{}_{k}", e["path_id"]),
                "scan": e["scan"], "path": e["path"], "heading": e["heading"],
                "instruction": text,
            });
            lines.push(rec.to_string());
        }
    }
    let generated = dir.path().join("generated.jsonl");
    std::fs::write(&generated, lines.join("\n") + "\n").unwrap();
    let kept = dir.path().join("kept.jsonl");
    let checks = dir.path().join("checks.jsonl");
    let filter = |min: &str| {
        aigen(&[
            "follower",
            "filter",
            "--model",
            model.to_str().unwrap(),
            "--input",
            generated.to_str().unwrap(),
            "--data-root",
            root,
            "--out",
            kept.to_str().unwrap(),
            "--scores",
            checks.to_str().unwrap(),
            "--min-ndtw",
            min,
        ])
    };
    let out = filter("0.3");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let checks: Vec<serde_json::Value> = std::fs::read_to_string(&checks)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(checks.len(), lines.len());
    let kept_lines: Vec<String> = std::fs::read_to_string(&kept)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    // Kept: the records at or over the threshold, verbatim and in order.
    let want: Vec<String> = checks
        .iter()
        .zip(&lines)
        .filter(|(c, _)| c["ndtw"].as_f64().unwrap() >= 0.3)
        .map(|(_, l)| l.clone())
        .collect();
    assert_eq!(kept_lines, want);
    // The same walks through `follower run` and `nav-eval --per-item`.
    let walks = dir.path().join("walks.json");
    let out = follower_run(&generated, &walks, &[]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let nav_json = dir.path().join("walks_nav.json");
    let out = aigen(&[
        "nav-eval",
        walks.to_str().unwrap(),
        "--split",
        r2r.to_str().unwrap(),
        "--data-root",
        root,
        "--per-item",
        "--json",
        nav_json.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let nav: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&nav_json).unwrap()).unwrap();
    let by_id: std::collections::HashMap<&str, &serde_json::Value> = nav["per_item"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| (i["instr_id"].as_str().unwrap(), i))
        .collect();
    for c in &checks {
        let item = by_id[c["id"].as_str().unwrap()];
        assert_eq!(c["ndtw"], item["nDTW"], "{c} / {item}");
        assert_eq!(c["success"], item["success"], "{c} / {item}");
        assert_eq!(c["kept"], c["ndtw"].as_f64().unwrap() >= 0.3, "{c}");
    }
    let out = filter("1.5");
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("--min-ndtw"),
        "{}",
        text(&out.stderr)
    );
    // Navigation-grounded score of "generated" instructions: each item's first human one.
    let episodes: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&split).unwrap()).unwrap();
    let gen: serde_json::Map<String, serde_json::Value> = episodes
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["id"].as_str().unwrap().to_owned(),
                e["instructions"][0].clone(),
            )
        })
        .collect();
    // One generated instruction far longer than the follower's positions: that walk goes on
    // with its first tokens (said on stderr), the others are not stopped by it.
    let mut gen = gen;
    let first = gen.keys().next().unwrap().clone();
    gen.insert(first, "walk ahead and turn left ".repeat(400).into());
    let gen_file = dir.path().join("gen.json");
    std::fs::write(&gen_file, serde_json::Value::Object(gen).to_string()).unwrap();
    let report = dir.path().join("eval.json");
    let out = aigen(&[
        "eval",
        "--refs",
        split.to_str().unwrap(),
        "--preds",
        gen_file.to_str().unwrap(),
        "--metrics",
        "bleu",
        "--follower",
        model.to_str().unwrap(),
        "--data-root",
        root,
        "--json",
        report.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("were cut"),
        "{}",
        text(&out.stderr)
    );
    assert!(
        text(&out.stdout).contains("navigation-grounded score"),
        "{}",
        text(&out.stdout)
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let g = &r["follower"];
    assert_eq!(
        g["generated"]["items"].as_u64().unwrap() as usize,
        episodes.as_array().unwrap().len(),
        "{g}"
    );
    assert!(
        g["human"]["items"].as_u64().unwrap() > g["generated"]["items"].as_u64().unwrap(),
        "{g}"
    );
    // Without a data root the flags that give the graphs are named, before any metric runs.
    let out = aigen(&[
        "eval",
        "--refs",
        split.to_str().unwrap(),
        "--preds",
        gen_file.to_str().unwrap(),
        "--follower",
        model.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let e = text(&out.stderr);
    assert!(
        e.contains("--data-root") && e.contains("--connectivity"),
        "{e}"
    );
    assert!(text(&out.stdout).is_empty(), "{}", text(&out.stdout));
    // Bad input: a split whose scan has no graph is refused naming the file and the scan.
    let bad = dir.path().join("bad.json");
    let mut eps = episodes.clone();
    eps[0]["scan"] = "no_such_scan".into();
    std::fs::write(&bad, eps.to_string()).unwrap();
    let out = follower_run(&bad, &dir.path().join("p2.json"), &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("no_such_scan"),
        "{}",
        text(&out.stderr)
    );
    assert!(!dir.path().join("p2.json").exists());
    assert!(!dir.path().join("p2.json.shards").exists());
    // A follower plotted.
    let out = aigen(&["plot", run.to_str().unwrap(), "--format", "svg"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(run.join("plots/follower.svg").exists());
}

/// Continuous batching: the output of `aigen generate` does not depend on the batch size (the
/// slot count) or the chunking, greedy or sampled; `aigen bench generate` runs the same decoder
/// with either schedule to the same tokens and refuses bad input as `aigen generate` does.
#[cfg(feature = "model")]
#[test]
fn generate_output_is_independent_of_batch_size_and_bench_generate_agrees() {
    let dir = tempfile::tempdir().unwrap();
    demo(dir.path());
    let model = tiny_model(dir.path());
    let input = dir.path().join("REVERIE/REVERIE_train.json");
    let root = dir.path().to_str().unwrap().to_owned();
    let run = |name: &str, extra: &[&str]| -> Vec<u8> {
        let out = dir.path().join(name);
        let mut a = generate_args(&model, &input, &root, &out);
        a.extend(extra.iter().map(|s| s.to_string()));
        let o = aigen(&a.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(o.status.success(), "{name}: {}", text(&o.stderr));
        std::fs::read(&out).unwrap()
    };
    for (strategy, extra) in [
        ("greedy", vec![]),
        (
            "sample",
            vec!["--top-p", "0.9", "--temperature", "1.3", "--seed", "5"],
        ),
    ] {
        let with = |batch: &str, chunk: &str| {
            let mut a = vec![
                "--strategy",
                strategy,
                "--batch-size",
                batch,
                "--chunk-size",
                chunk,
            ];
            a.extend(extra.iter().copied());
            run(&format!("{strategy}-{batch}-{chunk}.jsonl"), &a)
        };
        let want = with("1", "256");
        assert_eq!(String::from_utf8_lossy(&want).lines().count(), 12);
        for (batch, chunk) in [("3", "256"), ("5", "4"), ("64", "7")] {
            assert!(
                with(batch, chunk) == want,
                "{strategy}: --batch-size {batch} --chunk-size {chunk} changed the output"
            );
        }
    }

    // JSON lines are told by content: named `.json`, `.JSONL` or with a byte-order mark, the
    // sampler's paths generate the same lines as from `.jsonl`.
    let paths = dir.path().join("paths.jsonl");
    let o = aigen(&[
        "sample-paths",
        "--connectivity",
        dir.path()
            .join("Matterport3D/connectivity")
            .to_str()
            .unwrap(),
        "--objects",
        dir.path().join("REVERIE/BBoxes.json").to_str().unwrap(),
        "--out",
        paths.to_str().unwrap(),
        "--per-scan",
        "2",
        "--min-length-m",
        "0",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let from = |name: &str, content: String| {
        let p = dir.path().join(name);
        std::fs::write(&p, content).unwrap();
        let out = dir.path().join(format!("{name}.out.jsonl"));
        let a = generate_args(&model, &p, &root, &out);
        let o = aigen(&a.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(o.status.success(), "{name}: {}", text(&o.stderr));
        std::fs::read_to_string(out).unwrap()
    };
    let lines = std::fs::read_to_string(&paths).unwrap();
    let want = from("p.jsonl", lines.clone());
    assert_eq!(want.lines().count(), 6);
    assert_eq!(from("p.json", lines.clone()), want);
    assert_eq!(from("p.JSONL", format!("\u{feff}{lines}")), want);
    // A generated-lines input whose target the object table does not list, or whose id reads
    // as a path, is refused naming the record and the field.
    let first: serde_json::Value = serde_json::from_str(lines.lines().next().unwrap()).unwrap();
    for (name, field, value, says) in [
        (
            "objid",
            "objid",
            serde_json::json!("nosuch"),
            "no object `nosuch`",
        ),
        ("dots", "id", serde_json::json!(".."), "read as a path"),
    ] {
        let mut bad = first.clone();
        bad[field] = value;
        // The id names the target only where no `obj_name` does.
        bad.as_object_mut().unwrap().remove("obj_name");
        let p = dir.path().join(format!("{name}.jsonl"));
        std::fs::write(&p, format!("{bad}\n")).unwrap();
        let a = generate_args(
            &model,
            &p,
            &root,
            &dir.path().join(format!("{name}.out.jsonl")),
        );
        let o = aigen(&a.iter().map(String::as_str).collect::<Vec<_>>());
        assert_eq!(o.status.code(), Some(2), "{name}");
        let e = text(&o.stderr);
        assert!(
            e.contains(&format!("field `{field}`")) && e.contains(says),
            "{name}: {e}"
        );
    }

    let bench_on = |model: &std::path::Path, input: &std::path::Path, extra: &[&str]| {
        bench_generate(model, input, &root, extra)
    };
    let bench = |extra: &[&str]| bench_on(&model, &input, extra);
    let mut tokens = Vec::new();
    for schedule in ["static", "continuous"] {
        let export = dir.path().join(format!("export-{schedule}"));
        let o = bench(&[
            "--batch",
            "4",
            "--schedule",
            schedule,
            "--export",
            export.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        let r: serde_json::Value = serde_json::from_str(text(&o.stdout).trim()).unwrap();
        assert_eq!(r["items"], 12);
        assert!(r["trajectories_per_s"].as_f64().unwrap() > 0.0);
        for f in [
            "hf/config.json",
            "hf/model.safetensors",
            "prompts.safetensors",
            "meta.json",
        ] {
            assert!(export.join(f).exists(), "{f}");
        }
        tokens.push(std::fs::read_to_string(export.join("aigen_tokens.jsonl")).unwrap());
    }
    assert_eq!(
        tokens[0], tokens[1],
        "static and continuous schedules disagree"
    );
    let o = bench(&["--batch", "3", "--random-weights", "model", "--items", "30"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let r: serde_json::Value = serde_json::from_str(text(&o.stdout).trim()).unwrap();
    assert_eq!(
        (r["items"].as_u64(), r["lengths"].as_str()),
        (Some(30), Some("human (forced)"))
    );

    // The batch recorded is the one that ran: 12 items cannot fill a billion slots.
    let o = bench(&["--batch", "1000000000"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let r: serde_json::Value = serde_json::from_str(text(&o.stdout).trim()).unwrap();
    assert_eq!(
        (r["batch"].as_u64(), r["batch_requested"].as_u64()),
        (Some(12), Some(1_000_000_000))
    );

    // Bad input: the errors aigen generate gives.
    let o = bench(&["--batch", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("--batch"), "{}", text(&o.stderr));
    let o = aigen(&[
        "bench",
        "generate",
        "--model",
        model.to_str().unwrap(),
        "--input",
        input.to_str().unwrap(),
        "--data-root",
        &root,
        "--threads=-4",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("-4") && text(&o.stderr).contains("--threads"),
        "{}",
        text(&o.stderr)
    );
    let empty = dir.path().join("empty.json");
    std::fs::write(&empty, "[]").unwrap();
    let o = bench_on(&model, &empty, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("empty.json"),
        "{}",
        text(&o.stderr)
    );
    let hollow = dir.path().join("hollow");
    std::fs::create_dir_all(&hollow).unwrap();
    for f in std::fs::read_dir(&model).unwrap() {
        let f = f.unwrap();
        if f.file_type().unwrap().is_file() && f.file_name() != "model.safetensors" {
            std::fs::copy(f.path(), hollow.join(f.file_name())).unwrap();
        }
    }
    let o = bench_on(&hollow, &input, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("model.safetensors"),
        "{}",
        text(&o.stderr)
    );

    // --dtype: bf16 where the CPU has it (recorded in the provenance), else a clear refusal.
    let out = dir.path().join("bf16.jsonl");
    let mut a = generate_args(&model, &input, &root, &out);
    a.extend(["--dtype".into(), "bf16".into()]);
    let o = aigen(&a.iter().map(String::as_str).collect::<Vec<_>>());
    if aigen_model::device::has_fast_bf16(tch::Device::Cpu) {
        assert!(o.status.success(), "{}", text(&o.stderr));
        let prov = std::fs::read_to_string(dir.path().join("bf16.jsonl.provenance.json")).unwrap();
        assert!(prov.contains("\"dtype\": \"bf16\""), "{prov}");
    } else {
        assert_eq!(o.status.code(), Some(2));
        assert!(text(&o.stderr).contains("AMX"), "{}", text(&o.stderr));
    }
    let mut a = generate_args(&model, &input, &root, &dir.path().join("x.jsonl"));
    a.extend(["--dtype".into(), "fp8".into()]);
    let o = aigen(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("fp8"), "{}", text(&o.stderr));
}

/// `aigen chooser fit` writes a two-stage directory that `aigen generate` runs: the goal named
/// in each prompt is the chooser's, whatever the input says about the target (the benchmark
/// setting), and a speaker not trained for known goals is refused.
#[cfg(feature = "model")]
#[test]
fn two_stage_speaker_chooses_the_goal_and_ignores_the_target() {
    let dir = tempfile::tempdir().unwrap();
    demo(dir.path());
    let model = tiny_model(dir.path());
    let root = dir.path().to_str().unwrap().to_owned();
    let two = dir.path().join("two");
    let fit = |speaker: &Path| {
        aigen(&[
            "chooser",
            "fit",
            "--train",
            &format!("{root}/REVERIE/REVERIE_train.json"),
            "--speaker",
            speaker.to_str().unwrap(),
            "--out",
            two.to_str().unwrap(),
            "--data-root",
            &root,
        ])
    };
    let o = fit(&model);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("chooser counted on"),
        "{}",
        text(&o.stdout)
    );
    let spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(two.join("two_stage.json")).unwrap())
            .unwrap();
    assert_eq!(spec["speaker"], "../run/best");
    // The same instructions told the true target, and told another one by id and name.
    let items: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("REVERIE/REVERIE_val_seen.json")).unwrap(),
    )
    .unwrap();
    let lines = |target: &dyn Fn(&serde_json::Value) -> serde_json::Value| -> String {
        items
            .as_array()
            .unwrap()
            .iter()
            .map(|it| {
                let mut t = serde_json::json!({
                    "id": it["id"], "scan": it["scan"], "path": it["path"],
                    "heading": it["heading"], "pos_vps": []
                });
                for (k, v) in target(it).as_object().unwrap() {
                    t[k] = v.clone();
                }
                format!("{t}\n")
            })
            .collect()
    };
    let input = dir.path().join("true_targets.jsonl");
    std::fs::write(
        &input,
        lines(&|it| serde_json::json!({"objid": it["objId"].to_string()})),
    )
    .unwrap();
    let other = dir.path().join("other_targets.jsonl");
    std::fs::write(
        &other,
        lines(&|_| serde_json::json!({"objid": "999999", "obj_name": "zebra"})),
    )
    .unwrap();
    let generate = |input: &Path, out: &Path| {
        let mut a = generate_args(&two, input, &root, out);
        a.push("--explain".into());
        let o = aigen(&a.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(o.status.success(), "{}", text(&o.stderr));
        let lines = |p: &Path| -> Vec<serde_json::Value> {
            std::fs::read_to_string(p)
                .unwrap()
                .lines()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect()
        };
        let prompts = lines(&std::path::PathBuf::from(format!(
            "{}.prompts.jsonl",
            out.display()
        )));
        let texts: Vec<serde_json::Value> = lines(out)
            .into_iter()
            .map(|g| g["instruction"].clone())
            .collect();
        (prompts, texts)
    };
    let (prompts, texts) = generate(&input, &dir.path().join("a.jsonl"));
    let (prompts2, texts2) = generate(&other, &dir.path().join("b.jsonl"));
    assert_eq!(prompts, prompts2);
    assert_eq!(texts, texts2);
    assert!(prompts.iter().all(|p| p["setting"] == "known_goal"));
    assert!(prompts
        .iter()
        .any(|p| !p["objects"].as_array().unwrap().is_empty()));
    // A benchmark speaker cannot be told a goal.
    let bench = dir.path().join("bench_speaker");
    std::fs::create_dir_all(&bench).unwrap();
    for e in std::fs::read_dir(&model).unwrap() {
        let e = e.unwrap();
        if e.path().is_file() {
            std::fs::copy(e.path(), bench.join(e.file_name())).unwrap();
        }
    }
    let cfg = std::fs::read_to_string(bench.join("train_config.toml")).unwrap();
    assert!(cfg.contains("setting = \"known_goal\""));
    std::fs::write(
        bench.join("train_config.toml"),
        cfg.replace("setting = \"known_goal\"", "setting = \"benchmark\""),
    )
    .unwrap();
    let o = fit(&bench);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("known-goal"),
        "{}",
        text(&o.stderr)
    );
}

/// A write that fails on the way (here the file-size limit, which fails a write as a full disk
/// does) is reported as a write, with the OS's words said once, and leaves no half-written
/// temporary directory or file behind.
#[cfg(all(unix, feature = "model"))]
#[test]
fn a_failed_write_is_named_once_and_leaves_no_temporary() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    // dash counts 512-byte blocks: files up to 64 KiB (configuration, log) are written, the
    // follower's weights are not. SIGXFSZ ignored, so the write returns EFBIG.
    let o = Command::new("sh")
        .arg("-c")
        .arg("trap '' XFSZ; ulimit -f 128; exec \"$0\" \"$@\"")
        .arg(env!("CARGO_BIN_EXE_aigen"))
        .args([
            "follower",
            "train",
            "--preset",
            "demo",
            "--threads",
            "1",
            "--out",
        ])
        .arg(&run)
        .env_remove("AIGEN_DATA")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    let e = text(&o.stderr);
    let os = std::io::Error::from_raw_os_error(27).to_string();
    assert!(
        e.contains("cannot write") && e.contains(".safetensors"),
        "{e}"
    );
    assert_eq!(e.matches(&os).count(), 1, "{e}");
    assert!(
        !e.contains("IoError(") && !e.contains("invalid safetensors"),
        "{e}"
    );
    let mut stack = vec![run.clone()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let p = entry.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            assert!(!name.contains(".tmp"), "left behind: {}", p.display());
            if p.is_dir() {
                stack.push(p);
            }
        }
    }
}

/// Flags complete a `--config` file before it is validated, and an error about a flag's value
/// is not blamed on the file alone.
#[cfg(feature = "model")]
#[test]
fn follower_flags_complete_the_config_file() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("f.toml");
    std::fs::write(&cfg, "preset = \"demo\"\n[data]\naugment_ratio = 0.5\n").unwrap();
    let gen = dir.path().join("missing-gen.jsonl");
    let run = dir.path().join("run");
    let train = |extra: &[&str]| {
        let mut a = vec![
            "follower",
            "train",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            run.to_str().unwrap(),
        ];
        a.extend(extra);
        aigen(&a)
    };
    // The ratio in the file and the files from the flag: past validation, to the file itself.
    let o = train(&["--augment", gen.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let e = text(&o.stderr);
    assert!(
        e.contains("missing-gen.jsonl") && !e.contains("never be drawn"),
        "{e}"
    );
    assert!(!run.exists(), "a refused start left the run directory");
    // A bad value from a flag names the flags as its origin.
    let o = train(&["--augment", gen.to_str().unwrap(), "--augment-ratio", "2"]);
    assert_eq!(o.status.code(), Some(2));
    let e = text(&o.stderr);
    assert!(
        e.contains("with the command-line flags") && e.contains("augment_ratio"),
        "{e}"
    );
}

/// Both trainers take the data root with one precedence: `--data-root` over the file's
/// `data.root` over `AIGEN_DATA`.
#[cfg(feature = "model")]
#[test]
fn data_root_precedence_is_the_same_for_both_trainers() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("data");
    let o = aigen(&["demo", "--out", good.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let nowhere = dir.path().join("nowhere");
    let file = dir.path().join("config.toml");
    let with_root = |root: &std::path::Path| {
        std::fs::write(
            &file,
            format!(
                "preset = \"demo\"\n[data]\ndataset = \"reverie\"\nroot = \"{}\"\n",
                root.display()
            ),
        )
        .unwrap();
    };
    for trainer in [&["train"][..], &["follower", "train"][..]] {
        let name = trainer.join("-");
        let run = |flags: &[&str], env: Option<&std::path::Path>, out: &str| {
            let out = dir.path().join(format!("{name}-{out}"));
            let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_aigen"));
            c.args(trainer)
                .args(["--config", file.to_str().unwrap(), "--stop-after", "1"])
                .args(["--out", out.to_str().unwrap()])
                .args(flags)
                .env_remove("AIGEN_DATA");
            if let Some(e) = env {
                c.env("AIGEN_DATA", e);
            }
            c.output().unwrap()
        };
        // The flag over the file.
        with_root(&nowhere);
        let o = run(&["--data-root", good.to_str().unwrap()], None, "flag");
        assert!(o.status.success(), "{name}: {}", text(&o.stderr));
        let o = run(&[], None, "file");
        assert!(!o.status.success(), "{name}");
        assert!(
            text(&o.stderr).contains("nowhere"),
            "{name}: {}",
            text(&o.stderr)
        );
        // The file over the environment.
        let o = run(&[], Some(&good), "file-over-env");
        assert!(!o.status.success(), "{name}");
        assert!(
            text(&o.stderr).contains("nowhere"),
            "{name}: {}",
            text(&o.stderr)
        );
        with_root(&good);
        let o = run(&[], Some(&nowhere), "env");
        assert!(o.status.success(), "{name}: {}", text(&o.stderr));
    }
}

/// A speaker trained on image features (the demo world's synthetic content features) records
/// their width, and `generate` needs a feature file of that width to run it.
#[cfg(feature = "model")]
#[test]
fn a_speaker_reads_image_features_from_training_to_generation() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_str().unwrap().to_owned();
    let o = aigen(&["demo", "--out", &root, "--features", "8"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let features = dir.path().join("features/demo_content_d8.tsv");
    let other = tempfile::tempdir().unwrap();
    let o = aigen(&[
        "demo",
        "--out",
        other.path().to_str().unwrap(),
        "--features",
        "4",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let narrow = other.path().join("features/demo_content_d4.tsv");
    let config = dir.path().join("visual.toml");
    std::fs::write(
        &config,
        format!(
            "preset = \"demo\"\n[data]\nfeatures = \"{}\"\n[prefix]\nuse_visual = true\n",
            features.display()
        ),
    )
    .unwrap();
    let run = dir.path().join("run");
    let o = aigen(&[
        "train",
        "--config",
        config.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--mle-steps",
        "5",
        "--no-adversarial",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let model = run.join("best");
    let generator: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("aigen_generator.json")).unwrap())
            .unwrap();
    assert_eq!(generator["prefix"]["use_visual"], true, "{generator}");
    assert_eq!(generator["prefix"]["visual_width"], 8, "{generator}");
    let input = format!("{root}/REVERIE/REVERIE_val_unseen.json");
    let out = dir.path().join("gen.jsonl");
    let generate = |features: Option<&Path>| {
        let _ = std::fs::remove_dir_all(dir.path().join("gen.jsonl.shards"));
        let mut args = vec![
            "generate",
            "--model",
            model.to_str().unwrap(),
            "--input",
            &input,
            "--data-root",
            &root,
            "--out",
            out.to_str().unwrap(),
        ];
        if let Some(f) = features {
            args.extend(["--features", f.to_str().unwrap()]);
        }
        aigen(&args)
    };
    let o = generate(Some(&features));
    assert!(o.status.success(), "{}", text(&o.stderr));
    let items: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&input).unwrap()).unwrap();
    let lines = std::fs::read_to_string(&out).unwrap().lines().count();
    assert_eq!(lines, items.as_array().unwrap().len());
    let o = generate(None);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains("this model reads image features (width 8): give --features"),
        "{e}"
    );
    let o = generate(Some(&narrow));
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(e.contains("demo_content_d4.tsv"), "{e}");
}
