//! Training on the demo world: MLE learns, the adversarial stage moves D and stays finite, and
//! a run interrupted and resumed ends bit for bit where an uninterrupted run ends.

use aigen_data::trainlog::LogRecord;
use aigen_train::trainer::{Event, Observer, Silent, Stage};
use aigen_train::{Limits, TrainConfig, TrainError, Trainer};
use std::path::Path;

mod common;
use common::{log_without_timing, read};

fn tiny(mle: u64, adv: u64) -> TrainConfig {
    let mut c = TrainConfig::preset("demo").unwrap();
    c.threads = 1;
    c.data.val_limit = 24;
    c.mle.steps = mle;
    c.adversarial.steps = adv;
    c.adversarial.discriminator_warmup_steps = 2;
    c.eval.every = mle.max(1);
    c.eval.checkpoint_every = 4;
    c
}

struct Collect(Vec<serde_json::Value>);
impl Observer for Collect {
    fn event(&mut self, e: Event) {
        if let Event::Record(record @ LogRecord::AdversarialStep(_)) = e {
            self.0.push(serde_json::to_value(record).unwrap());
        }
    }
}

#[test]
fn mle_learns_and_the_adversarial_stage_moves_d() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = Trainer::new(tiny(160, 12), dir.path(), false).unwrap();
    let untrained = t.evaluate_and_log(&mut Silent).unwrap();
    let mut seen = Collect(Vec::new());
    t.run(&mut seen, Limits::default()).unwrap();
    let best = t.state.best_cider;
    eprintln!("CIDEr-D untrained {untrained:.3}, after MLE {best:.3}");
    assert!(untrained < 0.3, "an untrained model scored {untrained}");
    assert!(best > 1.0, "MLE reached only {best}");
    assert_eq!(t.state.stage, Stage::Done);
    let d_fake: Vec<f64> = seen
        .0
        .iter()
        .map(|r| r["d_fake"].as_f64().unwrap())
        .collect();
    assert_eq!(d_fake.len(), 12);
    assert!(d_fake.iter().all(|x| x.is_finite()));
    assert!(
        d_fake.first() != d_fake.last(),
        "D(fake) did not move: {d_fake:?}"
    );
    assert!(seen
        .0
        .iter()
        .filter_map(|r| r["g_loss"].as_f64())
        .all(f64::is_finite));
    assert!(seen.0.iter().filter(|r| r["g_loss"].is_number()).count() >= 9);
    for sub in ["best", "final"] {
        assert!(dir.path().join(sub).join("model.safetensors").exists());
        assert!(dir
            .path()
            .join(sub)
            .join("discriminator/model.safetensors")
            .exists());
    }
}

/// Every adversarial option away from its default, so the resume test covers them all.
fn tiny_with_every_fix(mle: u64, adv: u64) -> TrainConfig {
    let mut c = tiny(mle, adv);
    let a = &mut c.adversarial;
    a.straight_through = true;
    a.rollout_dropout = false;
    a.exclude_capped = true;
    a.max_rollout_tokens = 20;
    a.d_accuracy_band = [0.55, 0.9];
    a.d_extra_updates = 1;
    a.lr_generator_warmup_steps = 3;
    a.adam_beta1 = Some(0.5);
    a.real_label = 0.9;
    a.lambda_adv = 0.8;
    a.mismatched_negatives = 0.5;
    a.feature_matching = 0.1;
    a.samples_per_item = 2;
    a.loss = aigen_train::config::AdversarialLoss::Relativistic;
    a.rollout_temperature = 0.7;
    a.eval_every = 3;
    c.discriminator.pooling = aigen_train::config::Pooling::Text;
    c.discriminator.minibatch_features = 4;
    // The anti-memorisation keys (MLE) and selection on held-out scans.
    c.mle.label_smoothing = 0.1;
    c.mle.object_substitution = 0.5;
    c.mle.object_dropout = 0.3;
    c.data.selection = aigen_train::config::Selection::HeldoutScans;
    // The copying head: MLE, differentiable rollouts and decoding through its mixture, over
    // whole names; unlikelihood beside the cross-entropy.
    c.generator.copy = true;
    c.generator.copy_unit = aigen_train::config::CopyUnitKey::Name;
    c.mle.unlikelihood = 0.5;
    c
}

/// `data.selection = "heldout_scans"` moves whole training scans (the demo: one building) from
/// training into validation; the anti-memorisation keys are range-checked, naming the key.
#[test]
fn heldout_scans_leave_training_and_new_keys_are_validated() {
    let mut c = tiny(4, 0);
    c.data.val_limit = 0;
    let plain = Trainer::new(c.clone(), tempfile::tempdir().unwrap().path(), false).unwrap();
    c.data.selection = aigen_train::config::Selection::HeldoutScans;
    let held = Trainer::new(c, tempfile::tempdir().unwrap().path(), false).unwrap();
    assert!(
        held.data.val_file.contains("held-out scans"),
        "{}",
        held.data.val_file
    );
    let held_instructions: usize = held.data.val.iter().map(|v| v.references.len()).sum();
    assert!(held_instructions > 0);
    assert_eq!(
        held.data.train.len() + held_instructions,
        plain.data.train.len()
    );
    let val_ids: std::collections::HashSet<&str> =
        held.data.val.iter().map(|v| v.key.as_str()).collect();
    assert!(held.data.train.iter().all(|e| !val_ids
        .iter()
        .any(|k| e.instr_id.starts_with(&format!("{k}_")))));
    for (key, value) in [
        ("mle.object_dropout", "1.5"),
        ("mle.object_substitution", "-0.1"),
        ("mle.label_smoothing", "1.0"),
        ("mle.unlikelihood", "-1"),
        ("mle.unlikelihood", "nan"),
    ] {
        let (table, field) = key.split_once('.').unwrap();
        let text = format!("preset = \"demo\"\n[{table}]\n{field} = {value}\n");
        let e = TrainConfig::from_toml_str(Path::new("x.toml"), &text)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains(key), "{e}");
    }
}

/// `mle.unlikelihood` reaches the loss: the same first step (weights, batch, dropout) logs the
/// cross-entropy alone without it and more with it, and the weights then differ.
#[test]
fn unlikelihood_is_added_to_the_mle_loss() {
    let first_loss = |weight: f64| {
        let mut c = tiny(1, 0);
        c.adversarial.enabled = false;
        c.mle.unlikelihood = weight;
        let dir = tempfile::tempdir().unwrap();
        let mut t = Trainer::new(c, dir.path(), false).unwrap();
        t.run(&mut Silent, Limits::default()).unwrap();
        let log = log_without_timing(dir.path());
        let step = log.iter().find(|r| r["event"] == "mle_step").unwrap();
        (
            step["loss"].as_f64().unwrap(),
            std::fs::read(dir.path().join("final/model.safetensors")).unwrap(),
        )
    };
    let (plain, plain_weights) = first_loss(0.0);
    let (with, with_weights) = first_loss(1.0);
    assert!(
        with > plain + 1e-3,
        "with unlikelihood {with}, without {plain}"
    );
    assert_ne!(plain_weights, with_weights);
}

#[test]
fn resume_is_bit_exact() {
    for config in [tiny(14, 8), tiny_with_every_fix(14, 8)] {
        resume_is_bit_exact_with(config);
    }
}

/// An adversarial variant started from a trained model directory skips MLE, evaluates its
/// starting point first (equal to the model's own score), and resumes bit for bit.
#[test]
fn adversarial_init_from_a_model_directory() {
    let mle = tempfile::tempdir().unwrap();
    let mut base = tiny(40, 0);
    base.adversarial.enabled = false;
    base.generator.copy = true;
    base.generator.copy_unit = aigen_train::config::CopyUnitKey::Name;
    let mut t = Trainer::new(base.clone(), mle.path(), false).unwrap();
    t.run(&mut Silent, Limits::default()).unwrap();
    let mle_cider = t.state.best_cider;
    // The same weights copying pieces would be another model: refused, naming the field.
    let mut pieces = tiny_with_every_fix(0, 6);
    pieces.data.selection = aigen_train::config::Selection::Val;
    pieces.adversarial.init_from = Some(mle.path().join("best"));
    pieces.generator.copy_unit = aigen_train::config::CopyUnitKey::Piece;
    let e = Trainer::new(pieces, tempfile::tempdir().unwrap().path(), false)
        .and_then(|mut t| t.run(&mut Silent, Limits::default()))
        .expect_err("another copy unit is refused")
        .to_string();
    assert!(e.contains("copy_unit"), "{e}");

    let mut config = tiny_with_every_fix(0, 6);
    // Validated where the MLE model was, so the starting score can be compared with its own.
    config.data.selection = aigen_train::config::Selection::Val;
    config.adversarial.init_from = Some(mle.path().join("best"));
    let straight = tempfile::tempdir().unwrap();
    let mut t = Trainer::new(config.clone(), straight.path(), false).unwrap();
    assert_eq!(t.state.stage, Stage::Adversarial);
    t.run(&mut Silent, Limits::default()).unwrap();
    let log = log_without_timing(straight.path());
    assert_eq!(log[0]["event"], "eval");
    assert_eq!(log[0]["step"], 0);
    assert_eq!(log[0]["val_CIDEr"].as_f64().unwrap(), mle_cider);
    let steps: Vec<_> = log
        .iter()
        .filter(|r| r["event"] == "adversarial_step")
        .collect();
    assert_eq!(steps.len(), 6);
    for r in &steps {
        for key in [
            "d_acc_real",
            "d_fake_hard",
            "fake_len_p50",
            "entropy_rollout",
            "d_mismatched",
        ] {
            assert!(r[key].is_number(), "{key} missing in {r}");
        }
    }
    assert!(steps
        .iter()
        .any(|r| r["grad_norm_ce"].is_number() && r["grad_norm_adv"].is_number()));
    // Resumed in the middle: the same bytes.
    let resumed = train_in_pieces(&config, &[Some(2), None]);
    assert!(
        read(&straight.path().join("final/model.safetensors"))
            == read(&resumed.path().join("final/model.safetensors"))
    );
    assert_eq!(log, log_without_timing(resumed.path()));

    // A model trained with another prompt is refused, naming the key.
    let mut other = config.clone();
    other.prefix.max_objects = 5;
    let e = Trainer::new(other, tempfile::tempdir().unwrap().path(), false)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("adversarial.init_from")
            && e.contains("`prefix.max_objects` = ")
            && e.contains("this configuration has 5"),
        "{e}"
    );
    // A directory without its training configuration could be of the other setting: refused.
    let bare = tempfile::tempdir().unwrap();
    for entry in std::fs::read_dir(mle.path().join("best")).unwrap() {
        let p = entry.unwrap().path();
        if p.is_file() && p.file_name().unwrap() != "train_config.toml" {
            std::fs::copy(&p, bare.path().join(p.file_name().unwrap())).unwrap();
        }
    }
    let mut config = config.clone();
    config.adversarial.init_from = Some(bare.path().to_owned());
    let e = Trainer::new(config, tempfile::tempdir().unwrap().path(), false)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("adversarial.init_from") && e.contains("train_config.toml is missing"),
        "{e}"
    );
}

/// A run in a fresh directory, stopped at each global step of `stops` and resumed (`None`: to
/// the end).
fn train_in_pieces(config: &TrainConfig, stops: &[Option<u64>]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for (i, &stop) in stops.iter().enumerate() {
        let mut t = Trainer::new(config.clone(), dir.path(), i > 0).unwrap();
        t.run(
            &mut Silent,
            Limits {
                stop_at_global_step: stop,
            },
        )
        .unwrap();
    }
    dir
}

fn resume_is_bit_exact_with(config: TrainConfig) {
    let straight = tempfile::tempdir().unwrap();
    Trainer::new(config.clone(), straight.path(), false)
        .unwrap()
        .run(&mut Silent, Limits::default())
        .unwrap();

    // Stop inside MLE, resume, stop inside the adversarial stage, resume to the end.
    let resumed = train_in_pieces(&config, &[Some(9), Some(17), None]);
    for file in [
        "final/model.safetensors",
        "final/discriminator/model.safetensors",
        "best/model.safetensors",
    ] {
        assert!(
            read(&straight.path().join(file)) == read(&resumed.path().join(file)),
            "{file} differs"
        );
    }
    assert_eq!(
        log_without_timing(straight.path()),
        log_without_timing(resumed.path())
    );

    // A fresh run into a directory with checkpoints, and a resume with another config, are refused.
    let e = Trainer::new(config.clone(), resumed.path(), false)
        .err()
        .unwrap();
    assert!(e.to_string().contains("--resume"), "{e}");
    let mut other = config.clone();
    other.seed = 99;
    let e = Trainer::new(other, resumed.path(), true).err().unwrap();
    assert!(
        matches!(e, TrainError::Checkpoint { .. })
            && e.to_string().contains("another configuration")
            && e.to_string().contains("key `seed` was 0 there, is 99 now"),
        "{e}"
    );
}

/// A checkpoint whose weights or optimiser state changed after it was written is refused on
/// `--resume`, naming the file; a refused start leaves no run directory behind.
#[test]
fn damaged_checkpoints_are_refused_and_refused_starts_leave_nothing() {
    let config = tiny(8, 0);
    let dir = train_in_pieces(&config, &[Some(4)]);
    let latest: serde_json::Value =
        serde_json::from_slice(&read(&dir.path().join("checkpoints/latest.json"))).unwrap();
    let checkpoint = dir
        .path()
        .join("checkpoints")
        .join(latest["dir"].as_str().unwrap());
    for file in ["adam_discriminator.safetensors", "generator.safetensors"] {
        let path = checkpoint.join(file);
        let good = read(&path);
        let mut bad = good.clone();
        let last = bad.len() - 1;
        bad[last] ^= 1; // one bit of the last tensor's data: still a valid safetensors file
        std::fs::write(&path, &bad).unwrap();
        let e = Trainer::new(config.clone(), dir.path(), true)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains(file) && e.contains("damaged"), "{e}");
        std::fs::write(&path, &good).unwrap();
    }
    Trainer::new(config.clone(), dir.path(), true).unwrap();

    let fresh = tempfile::tempdir().unwrap();
    let run = fresh.path().join("run");
    let mut c = config.clone();
    c.device = "cuda:7".into();
    assert!(Trainer::new(c, &run, false).is_err());
    let mut c = config;
    c.generator.positions = 70; // above max_instruction_tokens, below prompt + instruction
    let e = Trainer::new(c, &run, false).err().unwrap().to_string();
    assert!(
        e.contains("generator.positions") && e.contains("too few"),
        "{e}"
    );
    assert!(!run.exists(), "a refused start made {}", run.display());
}

/// Property tests (#18 item 4): the config reader and the checkpoint manifest check give an
/// error or a value on byte edits and value replacements of real files, never a panic.
mod fuzz {
    use aigen_testutil::fuzz::{apply, edits, odd_value};
    use aigen_train::trainer::verify_checkpoint;
    use aigen_train::TrainConfig;
    use proptest::prelude::*;
    use std::path::Path;

    /// A JSON value as a TOML value, where TOML has one.
    fn to_toml(v: serde_json::Value) -> Option<toml::Value> {
        toml::Value::try_from(v).ok()
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn configs_never_panic(e in edits(), preset in 0usize..3, key in any::<usize>(), value in odd_value()) {
            let name = TrainConfig::PRESETS[preset];
            let text = TrainConfig::preset(name).unwrap().to_toml();
            let bytes = apply(text.as_bytes(), &e);
            let _ = TrainConfig::from_toml_str(Path::new("c.toml"), &String::from_utf8_lossy(&bytes));
            // One key of one table set to a value of another type or range.
            let mut table: toml::Table = toml::from_str(&text).unwrap();
            let sections: Vec<String> = table.keys().cloned().collect();
            let section = &sections[key % sections.len()];
            if let (Some(toml::Value::Table(t)), Some(v)) = (table.get_mut(section), to_toml(value)) {
                if !t.is_empty() {
                    let k = t.keys().nth(key / 7 % t.len()).unwrap().clone();
                    t.insert(k, v);
                }
            }
            let _ = TrainConfig::from_toml_str(Path::new("c.toml"), &toml::to_string(&table).unwrap());
        }

        #[test]
        fn checkpoint_manifests_never_panic(e in edits()) {
            let dir = tempfile::tempdir().unwrap();
            let files = ["generator.safetensors", "discriminator.safetensors", "adam_generator.safetensors", "adam_discriminator.safetensors", "state.json"];
            let mut sha = serde_json::Map::new();
            for f in files {
                std::fs::write(dir.path().join(f), f).unwrap();
                sha.insert(f.into(), aigen_data::digest::sha256_hex(f.as_bytes()).into());
            }
            let manifest = serde_json::json!({ "sha256": sha }).to_string();
            std::fs::write(dir.path().join("manifest.json"), &manifest).unwrap();
            prop_assert!(verify_checkpoint(dir.path()).is_ok());
            std::fs::write(dir.path().join("manifest.json"), apply(manifest.as_bytes(), &e)).unwrap();
            let _ = verify_checkpoint(dir.path());
        }
    }
}

/// `generator.init_from`: a fresh run's language model is the Hugging Face GPT-2's (a tiny
/// random one, `scripts/fixtures/gpt2_start_fixture.py`) with its tokenizer, the prefix fresh;
/// the run resumes bit for bit; a directory without a tokenizer is refused before anything
/// exists, and the key conflicts with `adversarial.init_from`.
#[test]
fn generator_init_from_a_hugging_face_gpt2() {
    let start =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../aigen-model/tests/fixtures/gpt2_start");
    let mut config = tiny(12, 8);
    config.generator.init_from = Some(start.clone());
    let dir = tempfile::tempdir().unwrap();
    let t = Trainer::new(config.clone(), dir.path(), false).unwrap();
    assert_eq!(t.data.tokenizer.vocab_size(), 320);
    assert_eq!(t.generator.config.gpt2.n_embd, 32);
    let theirs =
        aigen_model::weights::read_all(&start.join("model.safetensors"), tch::Device::Cpu).unwrap();
    let vars = t.generator.vs.variables();
    for name in [
        "transformer.wte.weight",
        "transformer.h.1.attn.c_attn.bias",
        "transformer.ln_f.weight",
    ] {
        assert!(vars[name].equal(&theirs[name]), "{name} was not loaded");
    }
    let mut t = t;
    t.run(&mut Silent, Limits::default()).unwrap();
    let recorded = std::fs::read_to_string(dir.path().join("best/train_config.toml")).unwrap();
    assert!(recorded.contains("init_from"), "{recorded}");
    resume_is_bit_exact_with(config.clone());

    let partial = tempfile::tempdir().unwrap();
    for f in ["config.json", "model.safetensors"] {
        std::fs::copy(start.join(f), partial.path().join(f)).unwrap();
    }
    let mut bad = config.clone();
    bad.generator.init_from = Some(partial.path().to_owned());
    let out = tempfile::tempdir().unwrap();
    let run = out.path().join("run");
    let e = Trainer::new(bad, &run, false).err().unwrap().to_string();
    assert!(
        e.contains("generator.init_from") && e.contains("tokenizer.json"),
        "{e}"
    );
    assert!(!run.exists(), "a refused start left {}", run.display());
    let mut both = config;
    both.adversarial.init_from = Some(start);
    both.mle.steps = 0;
    let e = both.validate(Path::new("c.toml")).unwrap_err().to_string();
    assert!(
        e.contains("generator.init_from") && e.contains("adversarial.init_from"),
        "{e}"
    );
}
