//! Training on the demo world: MLE learns, the adversarial stage moves D and stays finite, and
//! a run interrupted and resumed ends bit for bit where an uninterrupted run ends.

use aigen_train::trainer::{Event, Observer, Silent, Stage};
use aigen_train::{Limits, TrainConfig, TrainError, Trainer};
use std::path::Path;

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
        if let Event::Step {
            stage: Stage::Adversarial,
            record,
            ..
        } = e
        {
            self.0.push(record.clone());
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

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Log lines without the wall-clock fields.
fn log_without_timing(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            let m = v.as_object_mut().unwrap();
            m.remove("steps_per_s");
            m.remove("eval_seconds");
            v
        })
        .collect()
}

#[test]
fn resume_is_bit_exact() {
    let config = tiny(14, 8);
    let straight = tempfile::tempdir().unwrap();
    Trainer::new(config.clone(), straight.path(), false)
        .unwrap()
        .run(&mut Silent, Limits::default())
        .unwrap();

    let resumed = tempfile::tempdir().unwrap();
    // Stop inside MLE, resume, stop inside the adversarial stage, resume to the end.
    for (resume, stop) in [(false, Some(9)), (true, Some(17)), (true, None)] {
        let mut t = Trainer::new(config.clone(), resumed.path(), resume).unwrap();
        t.run(
            &mut Silent,
            Limits {
                stop_at_global_step: stop,
            },
        )
        .unwrap();
    }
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
            && e.to_string().contains("another configuration"),
        "{e}"
    );
}
