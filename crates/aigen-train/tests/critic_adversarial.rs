//! The adversarial stage on a trained critic (issue #29, item 4), on the demo world: a speaker
//! that writes coco-caption tokens in the critic's tokenizer faces the critic as its
//! discriminator, which starts with the critic's weights exactly, reads match cues for reals,
//! mismatched and soft fakes alike, logs how well it separates on the validation items, and
//! resumes bit for bit; a speaker in another tokenizer is refused before anything is written.

use aigen_infer::critic::Critic;
use aigen_train::config::{InstructionText, TokenizerConfig};
use aigen_train::critic::CriticTrainer;
use aigen_train::trainer::Silent;
use aigen_train::{Limits, TrainConfig, Trainer};
use std::path::Path;

mod common;
use common::{log_without_timing, read};

fn critic_config() -> TrainConfig {
    let mut c = TrainConfig::preset("demo").unwrap();
    c.threads = 1;
    c.adversarial.enabled = false;
    c.discriminator.match_cues = true;
    c.critic.steps = 200;
    c.critic.batch_size = 16;
    c.critic.warmup_steps = 10;
    c.critic.lr = 2e-3;
    c.critic.eval_every = 100;
    c
}

/// A demo speaker trained for 40 MLE steps.
fn speaker(dir: &Path, tokenizer: TokenizerConfig) -> TrainConfig {
    let mut c = TrainConfig::preset("demo").unwrap();
    c.threads = 1;
    c.data.val_limit = 24;
    c.data.text = InstructionText::Coco;
    c.mle.steps = 40;
    c.eval.every = 40;
    c.adversarial.enabled = false;
    c.tokenizer = tokenizer;
    let mut t = Trainer::new(c.clone(), dir, false).unwrap();
    // The speaker learns coco-caption tokens: lower case, no punctuation.
    for e in &t.data.train {
        assert!(
            e.text == e.text.to_lowercase() && !e.text.contains(['.', ',']),
            "{}",
            e.text
        );
    }
    t.run(&mut Silent, Limits::default()).unwrap();
    c
}

/// The stage from `speaker` (whose tokenizer `tokenizer` names, as `adversarial.init_from`
/// requires) against `critic`.
fn adversarial(speaker: &Path, tokenizer: TokenizerConfig, critic: &Path) -> TrainConfig {
    let mut c = TrainConfig::preset("demo").unwrap();
    c.threads = 1;
    c.tokenizer = tokenizer;
    c.data.val_limit = 24;
    c.data.text = InstructionText::Coco;
    c.mle.steps = 0;
    c.eval.every = 3;
    c.eval.checkpoint_every = 4;
    let a = &mut c.adversarial;
    a.steps = 6;
    a.eval_every = 3;
    a.discriminator_warmup_steps = 2;
    a.straight_through = true;
    a.rollout_dropout = false;
    a.max_rollout_tokens = 20;
    a.mismatched_negatives = 0.5;
    a.samples_per_item = 2;
    a.init_from = Some(speaker.to_owned());
    a.critic = Some(critic.to_owned());
    c
}

#[test]
fn the_adversarial_stage_starts_from_a_trained_critic() {
    let critic_run = tempfile::tempdir().unwrap();
    CriticTrainer::new(critic_config(), critic_run.path(), false)
        .unwrap()
        .run(&mut Silent, Limits::default())
        .unwrap();
    let critic_dir = critic_run.path().join("best");
    let speaker_run = tempfile::tempdir().unwrap();
    let words = TokenizerConfig::Pretrained {
        path: critic_dir.join("tokenizer.json"),
    };
    speaker(speaker_run.path(), words.clone());
    let config = adversarial(&speaker_run.path().join("best"), words, &critic_dir);

    // D is the critic, weight for weight.
    let straight = tempfile::tempdir().unwrap();
    let mut t = Trainer::new(config.clone(), straight.path(), false).unwrap();
    let critic = Critic::load(&critic_dir, tch::Device::Cpu).unwrap();
    let want = critic.discriminator.vs.variables();
    let have = t.discriminator.vs.variables();
    assert_eq!(have.len(), want.len());
    for (name, w) in &want {
        assert!(have[name].equal(w), "{name} differs from the critic's");
    }
    assert!(have.contains_key("cues.weight"));
    t.run(&mut Silent, Limits::default()).unwrap();

    // Every evaluation of the stage says how well D separates on the validation items.
    let log = log_without_timing(straight.path());
    let evals: Vec<_> = log.iter().filter(|r| r["event"] == "eval").collect();
    assert_eq!(evals.len(), 3, "step 0, 3 and 6");
    for r in &evals {
        for key in ["d_auc_generated", "d_auc_mismatched"] {
            let auc = r[key].as_f64().unwrap_or_else(|| panic!("{key} in {r}"));
            assert!((0.0..=1.0).contains(&auc), "{key} {auc}");
        }
    }
    let start = evals[0]["d_auc_mismatched"].as_f64().unwrap();
    assert!(
        start > 0.7,
        "the trained critic separates mismatched pairs: {start}"
    );
    let steps = log
        .iter()
        .filter(|r| r["event"] == "adversarial_step")
        .count();
    assert_eq!(steps, 6);

    // Interrupted and resumed: the same bytes.
    let resumed = tempfile::tempdir().unwrap();
    for (i, stop) in [Some(2), None].into_iter().enumerate() {
        Trainer::new(config.clone(), resumed.path(), i > 0)
            .unwrap()
            .run(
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
    ] {
        assert!(
            read(&straight.path().join(file)) == read(&resumed.path().join(file)),
            "{file} differs"
        );
    }
    assert_eq!(log, log_without_timing(resumed.path()));

    // A speaker in another tokenizer cannot face the critic: refused, nothing written. (A BPE
    // of the critic's size on the same coco text would be the critic's own, token for token.)
    let other_run = tempfile::tempdir().unwrap();
    let other = TokenizerConfig::Bpe {
        vocab_size: 300,
        min_frequency: 2,
    };
    speaker(other_run.path(), other.clone());
    let config = adversarial(&other_run.path().join("best"), other, &critic_dir);
    let out = tempfile::tempdir().unwrap();
    let run = out.path().join("run");
    let e = Trainer::new(config, &run, false).err().unwrap().to_string();
    assert!(
        e.contains("adversarial.critic") && e.contains("tokenizer"),
        "{e}"
    );
    assert!(!run.exists(), "a refused start left {}", run.display());
}
