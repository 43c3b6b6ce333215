//! The critic on the demo world: with match cues it learns to tell real instructions from
//! negatives within 200 steps (without them, on this tiny world, it barely moves), a run interrupted and resumed ends bit for bit where an
//! uninterrupted one ends, and bad starts are refused before anything is written.

use aigen_train::critic::CriticTrainer;
use aigen_train::trainer::Silent;
use aigen_train::{Limits, TrainConfig, TrainError};
use std::path::Path;

mod common;
use common::log_without_timing;

fn tiny(steps: u64, cues: bool) -> TrainConfig {
    let mut c = TrainConfig::preset("demo").unwrap();
    c.threads = 1;
    c.adversarial.enabled = false;
    c.discriminator.match_cues = cues;
    c.critic.steps = steps;
    c.critic.batch_size = 16;
    c.critic.warmup_steps = 10;
    c.critic.lr = 2e-3;
    c.critic.eval_every = steps.div_ceil(2);
    c
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for sub in ["best"] {
        for e in std::fs::read_dir(dir.join(sub)).unwrap() {
            let p = e.unwrap().path();
            out.push((
                format!("{sub}/{}", p.file_name().unwrap().to_string_lossy()),
                std::fs::read(&p).unwrap(),
            ));
        }
    }
    // The log without its clock readings.
    let log: String = log_without_timing(dir)
        .iter()
        .map(|v| format!("{v}\n"))
        .collect();
    out.push(("log.jsonl".into(), log.into_bytes()));
    out.sort();
    out
}

#[test]
fn the_critic_learns_and_cues_find_the_swapped_goal() {
    let mut auc = Vec::new();
    for cues in [false, true] {
        let dir = tempfile::tempdir().unwrap();
        let mut t = CriticTrainer::new(tiny(200, cues), dir.path(), false).unwrap();
        let before = t.evaluate().unwrap();
        t.run(&mut Silent, Limits::default()).unwrap();
        let after = t.evaluate().unwrap();
        let goal = |r: &aigen_train::critic::eval::CriticReport| r.kinds["goal_swap"].auc.unwrap();
        eprintln!(
            "cues {cues}: mean AUC {:.3} -> {:.3}, goal swap {:.3} -> {:.3}",
            before.mean_auc.unwrap(),
            after.mean_auc.unwrap(),
            goal(&before),
            goal(&after)
        );
        if cues {
            assert!(after.mean_auc.unwrap() > before.mean_auc.unwrap() + 0.1);
            assert!(after.kinds["other_scan"].auc.unwrap() > 0.9);
        }
        assert!(dir.path().join("best/aigen_critic.json").exists());
        auc.push(goal(&after));
    }
    // Told which tokens are the goal's name, the critic sees a swapped goal at once.
    assert!(auc[1] > 0.95, "goal swap AUC with cues {}", auc[1]);
    assert!(auc[1] > auc[0], "cues {} vs none {}", auc[1], auc[0]);
}

#[test]
fn critic_resume_is_bit_exact_and_refusals_leave_nothing() {
    let whole = tempfile::tempdir().unwrap();
    let mut t = CriticTrainer::new(tiny(30, true), whole.path(), false).unwrap();
    t.run(&mut Silent, Limits::default()).unwrap();

    let parts = tempfile::tempdir().unwrap();
    let mut t = CriticTrainer::new(tiny(30, true), parts.path(), false).unwrap();
    t.run(
        &mut Silent,
        Limits {
            stop_at_global_step: Some(11),
        },
    )
    .unwrap();
    drop(t);
    // Without --resume a directory with checkpoints is refused; with another configuration too.
    assert!(matches!(
        CriticTrainer::new(tiny(30, true), parts.path(), false),
        Err(TrainError::Checkpoint { .. })
    ));
    let mut other = tiny(30, true);
    other.critic.lr = 3e-3;
    let e = CriticTrainer::new(other, parts.path(), true)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("critic.lr"), "{e}");
    let mut t = CriticTrainer::new(tiny(30, true), parts.path(), true).unwrap();
    t.run(&mut Silent, Limits::default()).unwrap();
    assert_eq!(files(whole.path()), files(parts.path()));

    // A configuration refused at validation, and a start that cannot read its data, write
    // nothing.
    let mut bad = tiny(30, true);
    bad.critic.batch_size = 7;
    let e = bad.validate(Path::new("c.toml")).unwrap_err().to_string();
    assert!(e.contains("critic.batch_size"), "{e}");
    let fresh = tempfile::tempdir().unwrap();
    let run = fresh.path().join("run");
    let mut missing = tiny(30, true);
    missing.data.dataset = aigen_train::config::DatasetKind::Reverie;
    missing.data.root = Some(fresh.path().join("nowhere"));
    assert!(CriticTrainer::new(missing, &run, false).is_err());
    assert!(!run.exists());
}

#[test]
fn critic_keys_are_checked_by_name() {
    let cases = [
        (
            "[critic]\nnegatives = { nonsense = 1.0 }\n",
            "critic.negatives.nonsense",
        ),
        (
            "[critic]\nnegatives = { other_scan = -1.0 }\n",
            "critic.negatives.other_scan",
        ),
        (
            "[critic]\nnegatives = { generated = 1.0 }\n",
            "critic.negatives",
        ),
        ("[critic]\nlr = 0.0\n", "critic.lr"),
        ("[critic]\neval_every = 0\n", "critic.eval_every"),
        ("[critic]\nsteps = 0\n", "critic.steps"),
        (
            "[critic]\nmax_instruction_tokens = 1\n",
            "critic.max_instruction_tokens",
        ),
        ("[critic]\nbogus = 1\n", "critic"),
    ];
    for (body, key) in cases {
        let text = format!("preset = \"demo\"\n{body}");
        let e = TrainConfig::from_toml_str(Path::new("c.toml"), &text)
            .unwrap_err()
            .to_string();
        assert!(e.contains(key), "{body}: {e}");
    }
    // The defaults are left out of a written configuration (speaker runs read as before).
    let c = TrainConfig::preset("cpu").unwrap();
    assert!(!c.to_toml().contains("[critic]"));
    let mut c2 = c.clone();
    c2.critic.steps = 7;
    let back = TrainConfig::from_toml_str(Path::new("x.toml"), &c2.to_toml()).unwrap();
    assert_eq!(back.critic.steps, 7);
}

/// A critic that reads image features (the demo world's content features) resumes bit for bit,
/// and a resume with another feature file is refused naming `data.features`.
#[test]
fn a_visual_critic_resumes_bit_exact() {
    let tmp = tempfile::tempdir().unwrap();
    let world = aigen_data::demo::DemoWorld::generate(aigen_data::demo::DemoConfig::default());
    let features = tmp.path().join("content.tsv");
    world.write_content_features(&features, 8).unwrap();
    let other = tmp.path().join("other.tsv");
    std::fs::copy(&features, &other).unwrap();
    let visual = |file: &Path| {
        let mut c = tiny(20, true);
        c.data.features = Some(file.to_owned());
        c.prefix.use_visual = true;
        c
    };
    let whole = tmp.path().join("whole");
    let mut t = CriticTrainer::new(visual(&features), &whole, false).unwrap();
    assert_eq!(t.critic.visual_width(), Some(8));
    t.run(&mut Silent, Limits::default()).unwrap();
    let parts = tmp.path().join("parts");
    let mut t = CriticTrainer::new(visual(&features), &parts, false).unwrap();
    t.run(
        &mut Silent,
        Limits {
            stop_at_global_step: Some(7),
        },
    )
    .unwrap();
    drop(t);
    let e = CriticTrainer::new(visual(&other), &parts, true)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("data.features"), "{e}");
    let mut t = CriticTrainer::new(visual(&features), &parts, true).unwrap();
    t.run(&mut Silent, Limits::default()).unwrap();
    assert_eq!(files(&whole), files(&parts));
}
