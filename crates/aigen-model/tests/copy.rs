//! The copying head (`aigen_model::copy`): a toy task that only copying solves, and the model
//! directory that records it.

use aigen_model::batch::{PrefixBatch, StepGeometry, TextBatch, TrajectoryInput};
use aigen_model::config::Gpt2Config;
use aigen_model::decode::DecodeOptions;
use aigen_model::generator::{Generator, GeneratorConfig};
use aigen_model::model_dir;
use aigen_model::prefix::PrefixConfig;
use rand::seq::SliceRandom;
use rand::SeedableRng;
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
    }
}

/// A prompt of four distinct names; the instruction is "go to <the first of them>".
fn example(rng: &mut ChaCha8Rng, names: std::ops::Range<i64>) -> (TrajectoryInput, Vec<i64>) {
    let mut pool: Vec<i64> = names.collect();
    pool.shuffle(rng);
    let objects = pool[..4].to_vec();
    let input = TrajectoryInput {
        visual: Vec::new(),
        geometry: vec![StepGeometry {
            turn_rad: 0.3,
            elevation_change_rad: 0.0,
            distance_m: 2.0,
            level: 0.0,
        }],
        object_tokens: objects.clone(),
    };
    (input, vec![GO, TO, objects[0]])
}

/// Trains on [`TRAIN_NAMES`] and returns the share of prompts of [`NEW_NAMES`] whose greedy
/// instruction is exactly "go to <first name>".
fn train_and_score(copy: bool) -> f64 {
    let g = {
        let _rng = aigen_model::torch_rng_lock();
        tch::manual_seed(3);
        Generator::new(&config(copy), Device::Cpu).unwrap()
    };
    let mut opt = tch::nn::Adam::default().build(&g.vs, 3e-3).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..300 {
        let (inputs, targets): (Vec<_>, Vec<_>) =
            (0..32).map(|_| example(&mut rng, TRAIN_NAMES)).unzip();
        let prefix = PrefixBatch::new(&inputs, &g.config.prefix, V)
            .unwrap()
            .to_device(Device::Cpu);
        let text = TextBatch::new(&targets, EOS, V, 8, Device::Cpu).unwrap();
        let logp = g
            .teacher_forced_logits(&prefix, &text, true)
            .unwrap()
            .log_softmax(-1, Kind::Float);
        let loss = -logp
            .gather(2, &text.targets.unsqueeze(-1), false)
            .mean(Kind::Float);
        opt.backward_step(&loss);
    }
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
