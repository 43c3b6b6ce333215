//! The follower on the demo world: it learns, it resumes bit for bit, its model directory
//! round-trips, and bad inputs are refused by name.

use aigen_infer::follower::model::{predict, predictions_json, FollowerModelDir};
use aigen_train::follower::config::FollowerTrainConfig;
use aigen_train::follower::trainer::score_items;
use aigen_train::follower::FollowerTrainer;
use aigen_train::TrainError;
use aigen_train::{Limits, Silent};
use std::path::Path;

mod common;
use common::log_without_timing;

fn demo(extra: &str) -> FollowerTrainConfig {
    FollowerTrainConfig::from_toml_str(
        Path::new("demo.toml"),
        &format!("preset = \"demo\"\nthreads = 1\n{extra}"),
    )
    .unwrap()
}

fn weights(dir: &Path) -> Vec<u8> {
    std::fs::read(dir.join("model.safetensors")).unwrap()
}

#[test]
fn follower_learns_the_demo_world() {
    let tmp = tempfile::tempdir().unwrap();
    let config = demo("[train]\nteacher_steps = 150\nstudent_steps = 150\n[eval]\nevery = 100\n");
    let mut t = FollowerTrainer::new(config, tmp.path(), false).unwrap();
    let untrained = {
        let s = &t.data.val[0];
        score_items(
            &t.follower,
            &t.data.env,
            true,
            &s.path,
            &s.episodes,
            &s.items,
            32,
            &t.data.obj2vps,
            &mut t.data.graphs,
        )
        .unwrap()
    };
    t.run(&mut Silent, Limits::default()).unwrap();
    let model = FollowerModelDir::load(&tmp.path().join("best"), tch::Device::Cpu).unwrap();
    let s = &t.data.val[0];
    let trained = score_items(
        &model.follower,
        &t.data.env,
        true,
        &s.path,
        &s.episodes,
        &s.items,
        32,
        &t.data.obj2vps,
        &mut t.data.graphs,
    )
    .unwrap();
    assert!(
        trained.spl > untrained.spl + 0.1 && trained.success_rate > 0.15,
        "untrained {untrained:?} trained {trained:?}"
    );
    // The log has steps and evaluations of both splits, the best model its SPL.
    let log = std::fs::read_to_string(tmp.path().join("log.jsonl")).unwrap();
    assert!(
        log.contains("\"event\":\"follower_step\"") && log.contains("\"event\":\"follower_eval\"")
    );
    assert!(log.contains("\"split\":\"val_unseen\""));
    // Predictions in the R2R format, read back by the nav-eval reader.
    let paths = predict(&model.follower, &t.data.env, &s.items, 16, true).unwrap();
    let file = tmp.path().join("preds.json");
    std::fs::write(&file, predictions_json(&paths, true).to_string()).unwrap();
    let back = aigen_metrics::nav::load_predictions(&file).unwrap();
    assert_eq!(back.len(), s.items.len());
    // Each walk starts where its item does, and most stops point at an object.
    for (p, item) in back.iter().zip(&s.items) {
        let start = &t.data.env.scans[&item.scan].graph.nodes()[item.start].id;
        assert_eq!(&p.viewpoints[0], start, "{}", p.instr_id);
    }
    assert!(back.iter().filter(|p| p.pred_objid.is_some()).count() * 2 > back.len());
}

#[test]
fn follower_resume_is_bit_exact() {
    let cfg = "[train]\nteacher_steps = 12\nstudent_steps = 13\ncheckpoint_every = 5\n[eval]\nevery = 10\n";
    let a = tempfile::tempdir().unwrap();
    FollowerTrainer::new(demo(cfg), a.path(), false)
        .unwrap()
        .run(&mut Silent, Limits::default())
        .unwrap();
    let b = tempfile::tempdir().unwrap();
    FollowerTrainer::new(demo(cfg), b.path(), false)
        .unwrap()
        .run(
            &mut Silent,
            Limits {
                stop_at_global_step: Some(17),
            },
        )
        .unwrap();
    assert!(!b.path().join("final").exists());
    FollowerTrainer::new(demo(cfg), b.path(), true)
        .unwrap()
        .run(&mut Silent, Limits::default())
        .unwrap();
    // Every logged number but the timings is equal, and so are the final weights.
    let (la, lb) = (log_without_timing(a.path()), log_without_timing(b.path()));
    assert_eq!(la.len(), lb.len());
    for (x, y) in la.iter().zip(&lb) {
        assert_eq!(x, y);
    }
    assert!(
        weights(&a.path().join("final")) == weights(&b.path().join("final")),
        "final weights differ"
    );
    // A changed configuration is refused by the key that changed.
    let other = demo(&format!("{cfg}[model]\ndropout = 0.2\n"));
    let err = FollowerTrainer::new(other, b.path(), true)
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains("model.dropout"), "{err}");
    // Without --resume an existing run is refused.
    assert!(matches!(
        FollowerTrainer::new(demo(cfg), b.path(), false),
        Err(TrainError::Checkpoint { .. })
    ));

    // A damaged checkpoint is refused naming the file: one flipped byte of the weights or the
    // moments, or a hand-edited step in state.json (which would move the best SPL).
    let c = tempfile::tempdir().unwrap();
    FollowerTrainer::new(demo(cfg), c.path(), false)
        .unwrap()
        .run(
            &mut Silent,
            Limits {
                stop_at_global_step: Some(17),
            },
        )
        .unwrap();
    let latest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(c.path().join("checkpoints/latest.json")).unwrap(),
    )
    .unwrap();
    let ckpt = c
        .path()
        .join("checkpoints")
        .join(latest["dir"].as_str().unwrap());
    for file in ["follower.safetensors", "adam.safetensors", "state.json"] {
        let p = ckpt.join(file);
        let good = std::fs::read(&p).unwrap();
        let mut bad = good.clone();
        if file == "state.json" {
            let mut state: serde_json::Value = serde_json::from_slice(&good).unwrap();
            state["step"] = (state["step"].as_u64().unwrap() - 1).into();
            bad = serde_json::to_vec_pretty(&state).unwrap();
        } else {
            let i = bad.len() - 3;
            bad[i] ^= 0x10;
        }
        std::fs::write(&p, &bad).unwrap();
        let err = FollowerTrainer::new(demo(cfg), c.path(), true)
            .err()
            .expect("a damaged checkpoint is refused")
            .to_string();
        assert!(
            err.contains(file) && err.contains("damaged"),
            "{file}: {err}"
        );
        std::fs::write(&p, &good).unwrap();
    }
    FollowerTrainer::new(demo(cfg), c.path(), true).unwrap();

    // A start killed before its first checkpoint leaves log lines; the rerun starts the log
    // anew instead of logging those steps twice.
    let e = tempfile::tempdir().unwrap();
    std::fs::write(
        e.path().join("log.jsonl"),
        "{\"order\": 10, \"stage\": \"teacher\"}\n",
    )
    .unwrap();
    FollowerTrainer::new(demo(cfg), e.path(), false)
        .unwrap()
        .run(&mut Silent, Limits::default())
        .unwrap();
    assert_eq!(
        log_without_timing(e.path()),
        la,
        "the rerun's log is an uninterrupted run's"
    );

    // A refused start leaves nothing on disk.
    let d = tempfile::tempdir().unwrap();
    let fresh = d.path().join("run");
    let bad = demo(&format!(
        "{cfg}[data]\naugment = [\"/nonexistent/gen.jsonl\"]\naugment_ratio = 0.5\n"
    ));
    assert!(FollowerTrainer::new(bad, &fresh, false).is_err());
    assert!(!fresh.exists(), "a refused start left {}", fresh.display());
}

#[test]
fn follower_model_dir_refuses_mismatches() {
    let tmp = tempfile::tempdir().unwrap();
    let mut t = FollowerTrainer::new(
        demo("[train]\nteacher_steps = 2\nstudent_steps = 0\n"),
        tmp.path(),
        false,
    )
    .unwrap();
    t.run(&mut Silent, Limits::default()).unwrap();
    let dir = tmp.path().join("final");
    assert!(FollowerModelDir::load(&dir, tch::Device::Cpu).is_ok());
    // Another architecture file: the mismatched tensor is named.
    let cfg_path = dir.join("aigen_follower.json");
    let text = std::fs::read_to_string(&cfg_path).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["hidden"] = 64.into();
    v["heads"] = 2.into();
    std::fs::write(&cfg_path, v.to_string()).unwrap();
    let err = FollowerModelDir::load(&dir, tch::Device::Cpu)
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains("follower."), "{err}");
    std::fs::write(&cfg_path, text).unwrap();
    // A foreign tokenizer.
    let tok =
        aigen_model::tokenize::TextTokenizer::train_bpe(["a b c d e f"].iter(), 300, 1).unwrap();
    tok.save(&dir.join("tokenizer.json")).unwrap();
    let err = FollowerModelDir::load(&dir, tch::Device::Cpu)
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains("does not match the model"), "{err}");
}

#[test]
fn generated_instructions_are_checked() {
    let tmp = tempfile::tempdir().unwrap();
    let world = aigen_data::demo::DemoWorld::generate(aigen_data::demo::DemoConfig::default());
    let train = &world.reverie["train"].as_array().unwrap()[0];
    let scan = train["scan"].as_str().unwrap();
    let path: Vec<&str> = train["path"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    let write = |name: &str, line: serde_json::Value| {
        let p = tmp.path().join(name);
        std::fs::write(&p, format!("{line}\n")).unwrap();
        p
    };
    let good = serde_json::json!({"id": "g0", "scan": scan, "path": path, "heading": 0.5, "instruction": "go to the kitchen"});
    let cases = [
        (
            "jump.jsonl",
            {
                let mut v = good.clone();
                v["path"] = serde_json::json!([path[0], path[path.len() - 1]]);
                v
            },
            "not connected",
        ),
        (
            "scan.jsonl",
            {
                let mut v = good.clone();
                v["scan"] = "nowhere".into();
                v
            },
            "nowhere",
        ),
        (
            "empty.jsonl",
            {
                let mut v = good.clone();
                v["instruction"] = "   ".into();
                v
            },
            "tokenizes to nothing",
        ),
        (
            "objid.jsonl",
            {
                let mut v = good.clone();
                v["objid"] = "nosuch".into();
                v
            },
            "no object `nosuch` is visible",
        ),
        (
            "dots.jsonl",
            {
                let mut v = good.clone();
                v["id"] = "..".into();
                v
            },
            "read as a path",
        ),
        (
            "heading.jsonl",
            {
                let mut v = good.clone();
                v["heading"] = 1e300.into();
                v
            },
            "not a heading in radians",
        ),
    ];
    for (name, line, expected) in cases {
        let file = write(name, line);
        let cfg = demo(&format!(
            "[data]\naugment = [\"{}\"]\naugment_ratio = 0.5\n",
            file.display()
        ));
        let run = tmp.path().join(format!("run-{name}"));
        let err = FollowerTrainer::new(cfg, &run, false)
            .err()
            .expect("refused")
            .to_string();
        assert!(
            err.contains(expected) && err.contains(name),
            "{name}: {err}"
        );
    }
    let file = write("good.jsonl", good);
    // The same file twice: its ids repeat across --augment files.
    let cfg = demo(&format!(
        "[data]\naugment = [\"{0}\", \"{0}\"]\naugment_ratio = 0.5\n",
        file.display()
    ));
    let err = FollowerTrainer::new(cfg, &tmp.path().join("run-twice"), false)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains("duplicate id across --augment files") && err.contains("given twice"),
        "{err}"
    );
    let cfg = demo(&format!("[data]\naugment = [\"{}\"]\naugment_ratio = 0.5\n[train]\nteacher_steps = 3\nstudent_steps = 0\n", file.display()));
    let mut t = FollowerTrainer::new(cfg, &tmp.path().join("run-good"), false).unwrap();
    assert_eq!(t.data.generated.len(), 1);
    t.run(&mut Silent, Limits::default()).unwrap();
    let log = std::fs::read_to_string(tmp.path().join("run-good/log.jsonl")).unwrap();
    assert!(log.contains("\"augmented_share\":0.5"), "{log}");
}

#[test]
fn follower_reads_image_features_when_asked() {
    use aigen_data::features::write::{tsv_line, ViewGeometry};
    use aigen_data::features::{FeatureKey, FeatureStore, SyntheticStore};
    let tmp = tempfile::tempdir().unwrap();
    let world = aigen_data::demo::DemoWorld::generate(aigen_data::demo::DemoConfig::default());
    let keys: Vec<FeatureKey> = world
        .graphs()
        .iter()
        .flat_map(|g| {
            g.nodes()
                .iter()
                .map(|n| FeatureKey {
                    scan: g.scan.clone(),
                    viewpoint: n.id.clone(),
                })
                .collect::<Vec<_>>()
        })
        .collect();
    let store = SyntheticStore::new(8, 1, keys.clone()).unwrap();
    let mut text = String::new();
    for k in &keys {
        text.push_str(&tsv_line(
            k,
            &ViewGeometry::MATTERPORT,
            &store.get_key(k).unwrap(),
        ));
        text.push('\n');
    }
    let file = tmp.path().join("features.tsv");
    std::fs::write(&file, text).unwrap();
    let cfg = demo(&format!(
        "[data]\nfeatures = \"{}\"\n[model]\nuse_images = true\n[train]\nteacher_steps = 3\nstudent_steps = 2\n",
        file.display()
    ));
    let run = tmp.path().join("run");
    let mut t = FollowerTrainer::new(cfg, &run, false).unwrap();
    assert_eq!(t.follower.config.image_width, 8);
    t.run(&mut Silent, Limits::default()).unwrap();
    let model = FollowerModelDir::load(&run.join("final"), tch::Device::Cpu).unwrap();
    assert!(model.task.use_images);
    // Without the feature file such a follower cannot be used.
    let err = model
        .env(Path::new("/nonexistent"), &Default::default(), None, None)
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains("image features"), "{err}");
}

#[test]
fn follower_starts_from_a_pretrained_bert_encoder() {
    let Some(models) = aigen_testutil::env_dir("AIGEN_MODELS", "follower with MiniLM") else {
        return;
    };
    let dir = models.join("all-MiniLM-L6-v2");
    let tmp = tempfile::tempdir().unwrap();
    let cfg = demo(&format!(
        "[model.encoder]\nkind = \"bert\"\ndir = \"{}\"\n[train]\nteacher_steps = 2\nstudent_steps = 0\n[eval]\nevery = 2\nlimit = 8\n",
        dir.display()
    ));
    let run = tmp.path().join("run");
    let mut t = FollowerTrainer::new(cfg, &run, false).unwrap();
    // Before training, the encoder is MiniLM's, tensor for tensor; the tokenizer is its own.
    let (mini, _) = aigen_model::hf::BertEncoder::from_hf_dir(&dir, tch::Device::Cpu).unwrap();
    let ours = t.follower.vs.variables();
    for (name, tensor) in mini.vs.variables() {
        let mine = &ours[&format!("encoder.{name}")];
        assert!(mine.equal(&tensor), "{name} was not loaded");
    }
    assert_eq!(t.data.tokenizer.vocab_size(), 30522);
    t.run(&mut Silent, Limits::default()).unwrap();
    let model = FollowerModelDir::load(&run.join("final"), tch::Device::Cpu).unwrap();
    assert_eq!(model.follower.config.encoder.hidden_size, 384);
}
