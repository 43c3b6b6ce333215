//! `aigen critic train / eval / score` end to end on the demo world, and what they refuse.
#![cfg(feature = "model")]

mod common;
use common::{aigen, text};
use std::path::Path;

fn demo(dir: &Path) {
    let o = aigen(&["demo", "--out", dir.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o.stderr));
}

#[test]
fn critic_trains_evaluates_and_scores_on_the_demo_world() {
    let dir = tempfile::tempdir().unwrap();
    demo(dir.path());
    let root = dir.path().to_str().unwrap().to_owned();
    let run = dir.path().join("run");
    let o = aigen(&[
        "critic",
        "train",
        "--preset",
        "demo",
        "--steps",
        "40",
        "--match-cues",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("best mean ROC-AUC"),
        "{}",
        text(&o.stdout)
    );
    let model = run.join("best");
    let split = format!("{root}/REVERIE/REVERIE_val_seen.json");

    // eval: the critic's AUC per kind beside the rules; without a model, the rules alone.
    let report = dir.path().join("report.json");
    let o = aigen(&[
        "critic",
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--split",
        &split,
        "--data-root",
        &root,
        "--out",
        report.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let kinds = r["kinds"].as_object().unwrap();
    for kind in ["other_scan", "same_scan", "goal_swap"] {
        let k = &kinds[kind];
        let auc = k["auc"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&auc), "{kind}: {k}");
        assert!(k["auc_rule_shown_share"].is_f64(), "{kind}: {k}");
    }
    // The rule "names the goal" sees every goal swap (the swap removes the goal's name).
    assert_eq!(kinds["goal_swap"]["auc_rule_names_goal"], 1.0);
    // Generated instructions are a kind of their own.
    let items_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&split).unwrap()).unwrap();
    let first = items_json[0]["id"].as_str().unwrap().to_owned();
    let generated = dir.path().join("generated.jsonl");
    std::fs::write(
        &generated,
        format!(
            "{}\n",
            serde_json::json!({"id": first, "instruction": "walk to the kitchen"})
        ),
    )
    .unwrap();
    let o = aigen(&[
        "critic",
        "eval",
        "--split",
        &split,
        "--data-root",
        &root,
        "--generated",
        generated.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let with_generated: serde_json::Value = serde_json::from_str(&text(&o.stdout)).unwrap();
    assert_eq!(with_generated["kinds"]["generated"]["negatives"], 1);
    let o = aigen(&["critic", "eval", "--split", &split, "--data-root", &root]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let rules: serde_json::Value = serde_json::from_str(&text(&o.stdout)).unwrap();
    assert!(rules["kinds"]["other_scan"].get("auc").is_none());
    assert_eq!(
        rules["kinds"]["other_scan"]["auc_rule_shown_share"],
        kinds["other_scan"]["auc_rule_shown_share"]
    );

    // score: one line per instruction, in the file's order, several per id.
    let items: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&split).unwrap()).unwrap();
    let items = items.as_array().unwrap();
    let (a, b) = (
        items[0]["id"].as_str().unwrap(),
        items[1]["id"].as_str().unwrap(),
    );
    let real = items[0]["instructions"][0].as_str().unwrap();
    let instructions = dir.path().join("instr.json");
    let records = serde_json::json!([
        {"id": a, "instruction": real},
        {"id": a, "instruction": "turn left and walk into the garage"},
        {"id": b, "instruction": real},
    ]);
    std::fs::write(&instructions, records.to_string()).unwrap();
    let scores = dir.path().join("scores.jsonl");
    let score = |instr: &Path| critic_score(&model, &split, instr, &scores, &root, &[]);
    let o = score(&instructions);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&scores)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0]["id"], a);
    assert_eq!(lines[2]["id"], b);
    assert_eq!(
        lines[1]["instruction"],
        "turn left and walk into the garage"
    );
    for l in &lines {
        let s = l["score"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&s), "{l}");
    }
    // The same text scored against two trajectories gets two scores.
    assert_ne!(lines[0]["score"], lines[2]["score"]);

    // Bad instruction files name the file, the record and the field.
    for (body, want) in [
        (
            r#"[{"id": "nope", "instruction": "x"}]"#,
            "`nope` is no item",
        ),
        (&format!(r#"[{{"id": "{a}"}}]"#) as &str, "instruction"),
        (
            &format!(r#"[{{"id": "{a}", "instruction": 3}}]"#),
            "expected a string",
        ),
        (r#""hello""#, "expected a list"),
    ] {
        let f = dir.path().join("bad.json");
        std::fs::write(&f, body).unwrap();
        let o = score(&f);
        assert!(!o.status.success(), "{body}");
        let e = text(&o.stderr);
        assert!(e.contains("bad.json") && e.contains(want), "{body}: {e}");
    }
    // A speaker directory is not a critic.
    let o = aigen(&[
        "critic",
        "eval",
        "--model",
        dir.path().to_str().unwrap(),
        "--split",
        &split,
        "--data-root",
        &root,
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("not a critic directory"),
        "{}",
        text(&o.stderr)
    );

    // generate --critic: an MLE-only speaker (no discriminator) scores and reranks with the
    // critic, and its scores are the ones `critic score` gives the same lines.
    let speaker = mle_speaker(dir.path(), 10);
    let generated = dir.path().join("gen.jsonl");
    let generate = |extra: &[&str]| generate_afresh(&speaker, &split, &root, &generated, extra);
    let o = generate(&["--score"]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("no discriminator"),
        "{}",
        text(&o.stderr)
    );
    let o = generate(&["--critic", model.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("--critic scores"),
        "{}",
        text(&o.stderr)
    );
    let o = generate(&["--score", "--critic", model.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let prov = std::fs::read_to_string(dir.path().join("gen.jsonl.provenance.json")).unwrap();
    assert!(prov.contains("\"critic\""), "{prov}");
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&generated)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let o = score(&generated);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let rescored: Vec<serde_json::Value> = std::fs::read_to_string(&scores)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), rescored.len());
    for (g, r) in lines.iter().zip(&rescored) {
        let (a, b) = (g["score"].as_f64().unwrap(), r["score"].as_f64().unwrap());
        assert!((a - b).abs() < 1e-5, "{g} vs {r}");
    }
    // Sampled candidates, scored an item's group at a time: the chosen one's score is the
    // critic's for that line too.
    let critic = model.to_str().unwrap();
    let o = generate(&[
        "--strategy",
        "sample",
        "--candidates",
        "3",
        "--critic",
        critic,
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let sampled: Vec<f64> = scores_of(&generated);
    let o = score(&generated);
    assert!(o.status.success(), "{}", text(&o.stderr));
    for (a, b) in sampled.iter().zip(scores_of(&scores)) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
}

/// `aigen critic score` of `instructions` against `split`'s trajectories into `out`.
fn critic_score(
    model: &Path,
    split: &str,
    instructions: &Path,
    out: &Path,
    root: &str,
    extra: &[&str],
) -> std::process::Output {
    let mut args = vec![
        "critic",
        "score",
        "--model",
        model.to_str().unwrap(),
        "--input",
        split,
        "--instructions",
        instructions.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--data-root",
        root,
    ];
    args.extend_from_slice(extra);
    aigen(&args)
}

/// `aigen generate` of `speaker` on `split` into `out` with `extra` flags, afresh: the shard
/// directory of an earlier call is removed first.
fn generate_afresh(
    speaker: &Path,
    split: &str,
    root: &str,
    out: &Path,
    extra: &[&str],
) -> std::process::Output {
    let shards = format!("{}.shards", out.display());
    let _ = std::fs::remove_dir_all(shards);
    let mut args = vec![
        "generate",
        "--model",
        speaker.to_str().unwrap(),
        "--input",
        split,
        "--data-root",
        root,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    aigen(&args)
}

/// An MLE-only demo speaker in `<dir>/speaker/best`, without a discriminator beside its
/// generator, as the shipped speakers are.
fn mle_speaker(dir: &Path, steps: u32) -> std::path::PathBuf {
    let run = dir.join("speaker");
    let steps = steps.to_string();
    let o = aigen(&[
        "train",
        "--preset",
        "demo",
        "--out",
        run.to_str().unwrap(),
        "--mle-steps",
        &steps,
        "--no-adversarial",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let speaker = run.join("best");
    std::fs::remove_dir_all(speaker.join("discriminator")).unwrap();
    speaker
}

/// A WordPiece `tokenizer.json` with a few whole words, two of which the demo world never
/// writes (`zebra`, `piano`).
fn wordpiece_tokenizer(path: &Path) {
    let words = [
        "walk", "to", "the", "kitchen", "go", "and", "zebra", "piano",
    ];
    std::fs::write(path, aigen_testutil::wordpiece_json(&words).to_string()).unwrap();
}

fn scores_of(path: &Path) -> Vec<f64> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["score"]
                .as_f64()
                .unwrap()
        })
        .collect()
}

/// `critic shrink` keeps the training texts' word pieces: the same scores for texts made of
/// them (exactly in float, to half precision's rounding in half), fewer tokens, a smaller
/// file; it refuses an existing output and a BPE critic.
#[test]
fn critic_shrink_keeps_scores_of_kept_pieces() {
    let dir = tempfile::tempdir().unwrap();
    demo(dir.path());
    let root = dir.path().to_str().unwrap().to_owned();
    let tok = dir.path().join("wordpiece.json");
    wordpiece_tokenizer(&tok);
    let config = dir.path().join("critic.toml");
    std::fs::write(
        &config,
        format!(
            "preset = \"demo\"\n[data]\nroot = \"{root}\"\n[tokenizer]\nkind = \"pretrained\"\npath = \"{}\"\n[discriminator]\nmatch_cues = true\n[critic]\nsteps = 20\neval_every = 10\n",
            tok.display()
        ),
    )
    .unwrap();
    let run = dir.path().join("run");
    let o = aigen(&[
        "critic",
        "train",
        "--config",
        config.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let model = run.join("best");
    let train = format!("{root}/REVERIE/data_v2/REVERIE_train.json");
    let shrink = |out: &Path, half: bool| {
        let mut args = vec![
            "critic",
            "shrink",
            "--model",
            model.to_str().unwrap(),
            "--texts",
            &train,
            "--data-root",
            &root,
            "--out",
            out.to_str().unwrap(),
        ];
        if half {
            args.push("--half");
        }
        aigen(&args)
    };
    let (f32_dir, f16_dir) = (dir.path().join("small32"), dir.path().join("small16"));
    for (out, half) in [(&f32_dir, false), (&f16_dir, true)] {
        let o = shrink(out, half);
        assert!(o.status.success(), "{}", text(&o.stderr));
        assert!(text(&o.stdout).contains("tokens"), "{}", text(&o.stdout));
    }
    let marker: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(f16_dir.join("aigen_critic.json")).unwrap())
            .unwrap();
    let (before, after) = (
        marker["shrunk"]["vocab_before"].as_u64().unwrap(),
        marker["shrunk"]["vocab_after"].as_u64().unwrap(),
    );
    assert!(after < before, "{marker}");
    let small_tok = std::fs::read_to_string(f16_dir.join("tokenizer.json")).unwrap();
    assert!(!small_tok.contains("zebra") && !small_tok.contains("piano"));
    let size = |d: &Path| {
        std::fs::metadata(d.join("model.safetensors"))
            .unwrap()
            .len()
    };
    assert!(
        size(&f16_dir) * 10 < size(&model) * 6,
        "{} vs {}",
        size(&f16_dir),
        size(&model)
    );

    // Score the split's own first instructions and a text of kept pieces, with all three.
    let split = format!("{root}/REVERIE/data_v2/REVERIE_train.json");
    let items: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&split).unwrap()).unwrap();
    let items = items.as_array().unwrap();
    let mut records = Vec::new();
    for (item, other) in items.iter().zip(items.iter().skip(1)).take(6) {
        let id = item["id"].as_str().unwrap();
        records.push(serde_json::json!({"id": id, "instruction": item["instructions"][0]}));
        records.push(serde_json::json!({"id": id, "instruction": other["instructions"][0]}));
    }
    // A word none of them uses is spelled in letters: another score.
    records.push(serde_json::json!({"id": items[0]["id"], "instruction": "find the zebra piano"}));
    let instructions = dir.path().join("instr.json");
    std::fs::write(&instructions, serde_json::Value::from(records).to_string()).unwrap();
    let score = |m: &Path, name: &str| {
        let out = dir.path().join(name);
        let o = aigen(&[
            "critic",
            "score",
            "--model",
            m.to_str().unwrap(),
            "--input",
            &split,
            "--instructions",
            instructions.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--data-root",
            &root,
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        scores_of(&out)
    };
    let mut full = score(&model, "full.jsonl");
    let mut small = score(&f32_dir, "f32.jsonl");
    assert_ne!(small.pop(), full.pop());
    assert_eq!(small, full);
    for (a, b) in score(&f16_dir, "f16.jsonl").iter().zip(&full) {
        assert!((a - b).abs() < 5e-3, "{a} vs {b}");
    }

    let o = shrink(&f32_dir, false);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("exists"), "{}", text(&o.stderr));
    // The demo critic's own BPE cannot be pruned this way.
    let bpe_run = dir.path().join("bpe");
    let o = aigen(&[
        "critic",
        "train",
        "--preset",
        "demo",
        "--data-root",
        &root,
        "--steps",
        "2",
        "--out",
        bpe_run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let o = aigen(&[
        "critic",
        "shrink",
        "--model",
        bpe_run.join("best").to_str().unwrap(),
        "--texts",
        &train,
        "--data-root",
        &root,
        "--out",
        dir.path().join("never").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("WordPiece"), "{}", text(&o.stderr));
    assert!(!dir.path().join("never").exists());
}

/// The demo world's feature TSV with each viewpoint given the next row's features: the same
/// values, none where they belong.
fn rotate_features(from: &Path, to: &Path) {
    let rows: Vec<Vec<String>> = std::fs::read_to_string(from)
        .unwrap()
        .lines()
        .map(|l| l.split('\t').map(str::to_owned).collect())
        .collect();
    let mut out = String::new();
    for (i, row) in rows.iter().enumerate() {
        let next = &rows[(i + 1) % rows.len()];
        let mut r = row.clone();
        *r.last_mut().unwrap() = next.last().unwrap().clone();
        out.push_str(&r.join("\t"));
        out.push('\n');
    }
    std::fs::write(to, out).unwrap();
}

/// A critic trained with `--features` reads image features wherever it scores: `critic
/// eval`, `critic score` and `generate --critic` open them (width checked), refuse to run
/// without them, and its scores follow the features (the same instructions score differently
/// when the viewpoints' features are moved around). A critic or rule that reads none refuses
/// a feature file rather than ignoring it.
#[test]
fn a_critic_reads_image_features_wherever_it_scores() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_str().unwrap().to_owned();
    let o = aigen(&["demo", "--out", &root, "--features", "16"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let features = dir.path().join("features/demo_content_d16.tsv");
    let moved = dir.path().join("features/moved.tsv");
    rotate_features(&features, &moved);
    let other = tempfile::tempdir().unwrap();
    let o = aigen(&[
        "demo",
        "--out",
        other.path().to_str().unwrap(),
        "--features",
        "8",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let narrow = other.path().join("features/demo_content_d8.tsv");

    let run = dir.path().join("run");
    let o = aigen(&[
        "critic",
        "train",
        "--preset",
        "demo",
        "--steps",
        "20",
        "--features",
        features.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let model = run.join("best");
    let config: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(model.join("aigen_discriminator.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(config["prefix"]["use_visual"], true, "{config}");
    assert_eq!(config["prefix"]["visual_width"], 16, "{config}");
    let toml = std::fs::read_to_string(model.join("train_config.toml")).unwrap();
    assert!(toml.contains("demo_content_d16.tsv"), "{toml}");

    let split = format!("{root}/REVERIE/REVERIE_val_seen.json");
    let items: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&split).unwrap()).unwrap();
    let records: Vec<serde_json::Value> = items
        .as_array()
        .unwrap()
        .iter()
        .take(6)
        .map(|it| serde_json::json!({"id": it["id"], "instruction": it["instructions"][0]}))
        .collect();
    let instructions = dir.path().join("instr.json");
    std::fs::write(&instructions, serde_json::Value::from(records).to_string()).unwrap();
    let scores = dir.path().join("scores.jsonl");
    let score = |features: Option<&Path>| {
        let extra = match features {
            Some(f) => vec!["--features", f.to_str().unwrap()],
            None => Vec::new(),
        };
        critic_score(&model, &split, &instructions, &scores, &root, &extra)
    };
    let o = score(Some(&features));
    assert!(o.status.success(), "{}", text(&o.stderr));
    let here = scores_of(&scores);
    assert_eq!(here.len(), 6);
    let o = score(Some(&moved));
    assert!(o.status.success(), "{}", text(&o.stderr));
    let elsewhere = scores_of(&scores);
    for (a, b) in here.iter().zip(&elsewhere) {
        assert!(
            (a - b).abs() > 1e-7,
            "the features changed, the score {a} did not"
        );
    }
    let o = score(None);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains("reads image features (width 16)") && e.contains("--features"),
        "{e}"
    );
    let o = score(Some(&narrow));
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(e.contains("demo_content_d8.tsv") && e.contains("16"), "{e}");

    // eval reads them too; the rules alone read none and refuse a feature file.
    let eval = |model: Option<&Path>| {
        let mut args = vec![
            "critic",
            "eval",
            "--split",
            &split,
            "--data-root",
            &root,
            "--features",
            features.to_str().unwrap(),
        ];
        if let Some(m) = model {
            args.extend(["--model", m.to_str().unwrap()]);
        }
        aigen(&args)
    };
    let o = eval(Some(&model));
    assert!(o.status.success(), "{}", text(&o.stderr));
    let r: serde_json::Value = serde_json::from_str(&text(&o.stdout)).unwrap();
    assert!(r["kinds"]["other_scan"]["auc"].is_f64(), "{r}");
    let o = eval(None);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("the rules read no image features"),
        "{}",
        text(&o.stderr)
    );

    // generate --critic: a speaker without image features and a critic with them share one
    // --features file; the chosen lines' scores are the critic's.
    let speaker = mle_speaker(dir.path(), 5);
    let generated = dir.path().join("gen.jsonl");
    let generate = |features: Option<&Path>, critic: bool| {
        let mut extra = vec!["--strategy", "sample"];
        if critic {
            extra.extend(["--candidates", "2", "--critic", model.to_str().unwrap()]);
        }
        if let Some(f) = features {
            extra.extend(["--features", f.to_str().unwrap()]);
        }
        generate_afresh(&speaker, &split, &root, &generated, &extra)
    };
    let o = generate(None, true);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains("the critic reads image features (width 16)"),
        "{e}"
    );
    let o = generate(Some(&features), false);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(e.contains("neither the speaker nor a critic"), "{e}");
    let o = generate(Some(&features), true);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let chosen = scores_of(&generated);
    std::fs::copy(&generated, &instructions).unwrap();
    let o = score(Some(&features));
    assert!(o.status.success(), "{}", text(&o.stderr));
    for (a, b) in chosen.iter().zip(scores_of(&scores)) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
}
