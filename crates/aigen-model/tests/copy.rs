//! The copying head (`aigen_model::copy`): a toy task that only copying solves, and the model
//! directory that records it.

use aigen_model::batch::{PrefixBatch, StepGeometry, TextBatch, TrajectoryInput};
use aigen_model::config::Gpt2Config;
use aigen_model::continuous::{Request, Schedule};
use aigen_model::copy::CopyUnit;
use aigen_model::decode::{DecodeOptions, Strategy};
use aigen_model::generator::{Generator, GeneratorConfig};
use aigen_model::model_dir;
use aigen_model::prefix::PrefixConfig;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::nn::OptimizerConfig;
use tch::{Device, Kind};

const V: i64 = 64;
const EOS: i64 = V - 1;
const GO: i64 = 1;
const TO: i64 = 2;
/// Names the model is trained on, and names it never sees in training, not even in a prompt.
const TRAIN_NAMES: std::ops::Range<i64> = 10..30;
const NEW_NAMES: std::ops::Range<i64> = 30..50;

fn config(copy: bool) -> GeneratorConfig {
    let mut gpt2 = Gpt2Config::sized(V, 32, 32, 2, 4);
    gpt2.resid_pdrop = 0.0;
    gpt2.embd_pdrop = 0.0;
    gpt2.attn_pdrop = 0.0;
    GeneratorConfig {
        gpt2,
        prefix: PrefixConfig {
            visual_width: 1,
            use_visual: false,
            use_objects: true,
            use_geometry: true,
        },
        bos_token_id: EOS,
        eos_token_id: EOS,
        copy,
        copy_unit: Default::default(),
    }
}

/// The one step every toy prompt walks.
fn one_step() -> Vec<StepGeometry> {
    vec![StepGeometry {
        turn_rad: 0.3,
        elevation_change_rad: 0.0,
        distance_m: 2.0,
        level: 0.0,
    }]
}

/// A prompt of four distinct names; the instruction is "go to <the first of them>".
fn example(rng: &mut ChaCha8Rng, names: std::ops::Range<i64>) -> (TrajectoryInput, Vec<i64>) {
    let mut pool: Vec<i64> = names.collect();
    pool.shuffle(rng);
    let objects = pool[..4].to_vec();
    let input = TrajectoryInput {
        visual: Vec::new(),
        geometry: one_step(),
        object_tokens: objects.clone(),
    };
    (input, vec![GO, TO, objects[0]])
}

/// 300 Adam steps of teacher-forced cross-entropy on the batches `batch` draws (over real
/// targets only when `masked`, else over the padded batch too).
fn fit(
    g: &Generator,
    masked: bool,
    mut batch: impl FnMut() -> (Vec<TrajectoryInput>, Vec<Vec<i64>>),
) {
    let mut opt = tch::nn::Adam::default().build(&g.vs, 3e-3).unwrap();
    for _ in 0..300 {
        let (inputs, targets) = batch();
        let prefix = PrefixBatch::new(&inputs, &g.config.prefix, V)
            .unwrap()
            .to_device(Device::Cpu);
        let text = TextBatch::new(&targets, EOS, V, 8, Device::Cpu).unwrap();
        let logp = g
            .teacher_forced_logits(&prefix, &text, true)
            .unwrap()
            .log_softmax(-1, Kind::Float)
            .gather(2, &text.targets.unsqueeze(-1), false)
            .squeeze_dim(-1);
        let loss = if masked {
            -(logp * &text.mask).sum(Kind::Float) / text.mask.sum(Kind::Float)
        } else {
            -logp.mean(Kind::Float)
        };
        opt.backward_step(&loss);
    }
}

/// Trains on [`TRAIN_NAMES`] and returns the share of prompts of [`NEW_NAMES`] whose greedy
/// instruction is exactly "go to <first name>".
fn train_and_score(copy: bool) -> f64 {
    let g = {
        let _rng = aigen_model::torch_rng_lock();
        tch::manual_seed(3);
        Generator::new(&config(copy), Device::Cpu).unwrap()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    fit(&g, false, || {
        (0..32).map(|_| example(&mut rng, TRAIN_NAMES)).unzip()
    });
    let (inputs, targets): (Vec<_>, Vec<_>) =
        (0..200).map(|_| example(&mut rng, NEW_NAMES)).unzip();
    let prefix = PrefixBatch::new(&inputs, &g.config.prefix, V)
        .unwrap()
        .to_device(Device::Cpu);
    let out = g.generate(&prefix, &DecodeOptions::greedy(6)).unwrap();
    let right = out
        .tokens
        .iter()
        .zip(&targets)
        .filter(|(a, b)| a == b)
        .count();
    right as f64 / targets.len() as f64
}

/// Names never seen in training can only be written by pointing at them: the copying
/// generator writes them, the same generator without the head does not.
#[test]
fn only_the_copying_generator_names_objects_it_never_saw() {
    let with = train_and_score(true);
    let without = train_and_score(false);
    eprintln!("unseen names right: copying {with}, without {without}");
    assert!(with >= 0.95, "copying: {with} of unseen names right");
    assert!(
        without <= 0.2,
        "without copying: {without} of unseen names right"
    );
}

/// The head is recorded in the model directory and survives save -> load -> save byte for
/// byte; a generator without it writes no `copy` key (directories from before it read back
/// unchanged); the plain HF export refuses it with the reason.
#[test]
fn the_copy_head_is_recorded_and_the_hf_export_refuses_it() {
    let tmp = tempfile::tempdir().unwrap();
    let g = Generator::new(&config(true), Device::Cpu).unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    model_dir::save_generator(&g, &a).unwrap();
    let text = std::fs::read_to_string(a.join(model_dir::GENERATOR_CONFIG)).unwrap();
    assert!(text.contains("\"copy\": true"), "{text}");
    let loaded = model_dir::load_generator(&a, Device::Cpu).unwrap();
    assert!(loaded.copy.is_some());
    model_dir::save_generator(&loaded, &b).unwrap();
    for f in [model_dir::GENERATOR_CONFIG, model_dir::WEIGHTS] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f}"
        );
    }
    let e = model_dir::export_lm(&loaded, &tmp.path().join("hf"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("copy") && e.contains("GPT2LMHeadModel"), "{e}");
    assert!(!tmp.path().join("hf").exists());

    let plain = Generator::new(&config(false), Device::Cpu).unwrap();
    let c = tmp.path().join("c");
    model_dir::save_generator(&plain, &c).unwrap();
    let text = std::fs::read_to_string(c.join(model_dir::GENERATOR_CONFIG)).unwrap();
    assert!(!text.contains("copy"), "{text}");
    model_dir::export_lm(&plain, &tmp.path().join("hf")).unwrap();
}

// Whole-name copying (`CopyUnit::Name`): names of several pieces, separated in the prompt.

const SEP: i64 = 3;
/// Pieces names are made of; a name is 2-4 of them, so the same piece starts, ends and sits
/// inside different names.
const PIECES: std::ops::Range<i64> = 10..40;

fn name_config(unit: CopyUnit) -> GeneratorConfig {
    let mut c = GeneratorConfig {
        copy_unit: unit,
        ..config(true)
    };
    c.gpt2.n_positions = 64; // prompts of four names of up to six pieces
    c
}

/// `count` names of distinct first pieces and `lens` pieces each, as a prompt `a b , c d e , ...`.
fn names(
    rng: &mut ChaCha8Rng,
    count: usize,
    lens: std::ops::RangeInclusive<usize>,
) -> Vec<Vec<i64>> {
    let mut firsts: Vec<i64> = PIECES.collect();
    firsts.shuffle(rng);
    (0..count)
        .map(|k| {
            let len = rng.gen_range(lens.clone());
            let mut name = vec![firsts[k]];
            name.extend((1..len).map(|_| rng.gen_range(PIECES)));
            name
        })
        .collect()
}

fn name_prompt(names: &[Vec<i64>]) -> TrajectoryInput {
    TrajectoryInput {
        visual: Vec::new(),
        geometry: one_step(),
        object_tokens: names.join(&SEP),
    }
}

/// Splits `tokens` into whole names of `names`, left to right; `None` when a piece sequence
/// is no name (a partial, spliced or looping copy). A last name cut by the step limit counts
/// as whole when `cut` (the output reached `max_new_tokens`).
fn whole_names(tokens: &[i64], names: &[Vec<i64>], cut: bool) -> Option<usize> {
    let mut i = 0;
    let mut count = 0;
    while i < tokens.len() {
        let rest = &tokens[i..];
        let name = names.iter().find(|n| {
            rest.starts_with(n) || (cut && n.len() > rest.len() && n.starts_with(rest))
        })?;
        i += name.len().min(rest.len());
        count += 1;
    }
    Some(count)
}

/// With the gate all on copying, every token is a copy: a name-copying generator then writes
/// nothing but whole prompt names, one after another, in greedy, beam, sampled and
/// continuous decoding, trigram ban or not; the same weights copying pieces splice them.
#[test]
fn a_name_copying_decoder_writes_only_whole_names() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let prompts: Vec<Vec<Vec<i64>>> = (0..12).map(|_| names(&mut rng, 4, 2..=4)).collect();
    let inputs: Vec<TrajectoryInput> = prompts.iter().map(|n| name_prompt(n)).collect();
    let max = 12;
    let strategies = [
        Strategy::Greedy,
        Strategy::Beam {
            width: 3,
            length_penalty: 1.0,
        },
        Strategy::Sample {
            temperature: 1.0,
            top_k: 0,
            top_p: 1.0,
        },
    ];
    let mut spliced = 0;
    for unit in [CopyUnit::Name { separator: SEP }, CopyUnit::Piece] {
        let g = {
            let _rng = aigen_model::torch_rng_lock();
            tch::manual_seed(7);
            Generator::new(&name_config(unit), Device::Cpu).unwrap()
        };
        tch::no_grad(|| {
            let mut bias = g.vs.variables()["copy.gate.bias"].shallow_clone();
            let _ = bias.fill_(-30.0);
        });
        let prefix = PrefixBatch::new(&inputs, &g.config.prefix, V)
            .unwrap()
            .to_device(Device::Cpu);
        for strategy in &strategies {
            for ban in [0, 3] {
                let opts = DecodeOptions {
                    strategy: strategy.clone(),
                    max_new_tokens: max,
                    no_repeat_ngram: ban,
                    seed: 5,
                };
                let mut outputs = g.generate(&prefix, &opts).unwrap().tokens;
                if !matches!(strategy, Strategy::Beam { .. }) {
                    let requests: Vec<Request> = inputs
                        .iter()
                        .map(|x| Request {
                            prompt_len: x.prompt_len(&g.config.prefix),
                            seed: 5,
                            force_length: None,
                        })
                        .collect();
                    let order: Vec<usize> = (0..inputs.len()).collect();
                    let (items, _) = g
                        .generate_continuous(
                            &inputs,
                            &requests,
                            &order,
                            &opts,
                            &Schedule::continuous(4),
                        )
                        .unwrap();
                    outputs.extend(items.into_iter().map(|i| i.tokens));
                }
                for (k, out) in outputs.iter().enumerate() {
                    let names = &prompts[k % prompts.len()];
                    let parsed = whole_names(out, names, out.len() == max);
                    if unit.is_piece() {
                        spliced += usize::from(parsed.is_none());
                    } else {
                        assert!(
                            matches!(parsed, Some(n) if n >= 1),
                            "{strategy:?} ban {ban}: {out:?} is not whole names of {names:?}"
                        );
                    }
                }
            }
        }
    }
    assert!(
        spliced > 0,
        "copying pieces never spliced a name: the test cannot fail"
    );
}

/// Trains on "go to <the first name>" with prompts of 7 names of 2-3 pieces and scores prompts
/// of 4 new names of 4-6 pieces, longer than any it saw (the prompts are as long): (exactly
/// right, outputs that are no whole name of the prompt).
fn train_names(unit: CopyUnit) -> (f64, usize) {
    let g = {
        let _rng = aigen_model::torch_rng_lock();
        tch::manual_seed(3);
        Generator::new(&name_config(unit), Device::Cpu).unwrap()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let example = |rng: &mut ChaCha8Rng, count: usize, lens: std::ops::RangeInclusive<usize>| {
        let n = names(rng, count, lens);
        let mut target = vec![GO, TO];
        target.extend(&n[0]);
        (name_prompt(&n), target, n)
    };
    fit(&g, true, || {
        (0..32)
            .map(|_| {
                let (input, target, _) = example(&mut rng, 7, 2..=3);
                (input, target)
            })
            .unzip()
    });
    let mut test_rng = ChaCha8Rng::seed_from_u64(99);
    let batch: Vec<_> = (0..200).map(|_| example(&mut test_rng, 4, 4..=6)).collect();
    let inputs: Vec<TrajectoryInput> = batch.iter().map(|b| b.0.clone()).collect();
    let prefix = PrefixBatch::new(&inputs, &g.config.prefix, V)
        .unwrap()
        .to_device(Device::Cpu);
    let out = g.generate(&prefix, &DecodeOptions::greedy(12)).unwrap();
    let mut right = 0;
    let mut broken = 0;
    for (tokens, (_, target, names)) in out.tokens.iter().zip(&batch) {
        right += usize::from(tokens == target);
        let said = tokens.get(2..).unwrap_or(&[]);
        let bad = said.is_empty() || !names.iter().any(|n| n.as_slice() == said);
        if bad && broken < 5 {
            eprintln!("{unit:?}: {tokens:?} for {target:?} of {names:?}");
        }
        broken += usize::from(bad);
    }
    (right as f64 / batch.len() as f64, broken)
}

/// Names of several pieces, recombining the pieces of other names, and longer at test than in
/// training: pointing at the name writes the right one whole; pointing at pieces writes names
/// that no prompt holds (cut short, run on or spliced).
#[test]
fn only_whole_name_copying_writes_new_multi_piece_names_whole() {
    let (names_right, names_broken) = train_names(CopyUnit::Name { separator: SEP });
    let (pieces_right, pieces_broken) = train_names(CopyUnit::Piece);
    eprintln!(
        "new names right: whole names {names_right} ({names_broken} broken), pieces {pieces_right} ({pieces_broken} broken)"
    );
    assert!(names_right >= 0.95, "whole names: {names_right} right");
    assert_eq!(names_broken, 0, "whole names: {names_broken} broken names");
    assert!(
        pieces_broken > 0,
        "pieces: no broken name, the task does not tell them apart"
    );
}

/// A name-copying generator's unit and separator are recorded and read back; the unit needs
/// the head, and a separator outside the vocabulary is refused.
#[test]
fn the_copy_unit_is_recorded_and_checked() {
    let tmp = tempfile::tempdir().unwrap();
    let g = Generator::new(&name_config(CopyUnit::Name { separator: SEP }), Device::Cpu).unwrap();
    model_dir::save_generator(&g, tmp.path()).unwrap();
    let text = std::fs::read_to_string(tmp.path().join(model_dir::GENERATOR_CONFIG)).unwrap();
    assert!(text.contains("\"copy_unit\""), "{text}");
    let loaded = model_dir::load_generator(tmp.path(), Device::Cpu).unwrap();
    assert_eq!(loaded.config.copy_unit, CopyUnit::Name { separator: SEP });
    let no_head = GeneratorConfig {
        copy_unit: CopyUnit::Name { separator: SEP },
        ..config(false)
    };
    let e = no_head.validate().unwrap_err().to_string();
    assert!(e.contains("copy_unit"), "{e}");
    let e = name_config(CopyUnit::Name { separator: V })
        .validate()
        .unwrap_err()
        .to_string();
    assert!(e.contains("copy_unit.separator"), "{e}");
}
