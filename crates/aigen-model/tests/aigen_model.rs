//! Integration tests of aigen-model: parity with Python `transformers` on committed fixtures
//! (written by `scripts/fixtures/model_*.py`; versions pinned there), real-data checks against
//! the shared MiniLM, and round trips of the on-disk formats.

use aigen_model::bert::BertInput;
use aigen_model::gpt2::{arange_positions, Gpt2Input};
use aigen_model::hf::{BertEncoder, Gpt2Lm};
use aigen_model::weights::read_all;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tch::{Device, Kind, Tensor};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("fixtures")
        .join(name)
}

fn expected(dir: &str) -> BTreeMap<String, Tensor> {
    read_all(&fixture(dir).join("expected.safetensors"), Device::Cpu).expect("fixture")
}

/// max |a - b| / max |b|: relative to the reference's scale, so tiny entries do not dominate.
fn rel_err(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.size(), b.size(), "shape");
    let diff = (a.to_kind(Kind::Double) - b.to_kind(Kind::Double))
        .abs()
        .max()
        .double_value(&[]);
    let scale = b
        .to_kind(Kind::Double)
        .abs()
        .max()
        .double_value(&[])
        .max(1e-30);
    diff / scale
}

fn assert_close(what: &str, a: &Tensor, b: &Tensor, tol: f64) {
    let e = rel_err(a, b);
    assert!(e <= tol, "{what}: relative error {e:e} > {tol:e}");
}

fn max_abs(t: &Tensor) -> f64 {
    t.to_kind(Kind::Double).abs().max().double_value(&[])
}

/// The layer a parameter belongs to: its name up to the first numeric component
/// (`encoder.layer.0.`, `h.1.`), else its first component (`embeddings.`, `wte.`).
fn layer_of(name: &str) -> String {
    let parts: Vec<&str> = name.split('.').collect();
    match parts.iter().position(|p| p.parse::<u64>().is_ok()) {
        Some(i) => parts[..=i].join("."),
        None => parts[0].to_string(),
    }
}

/// Below this share of its layer's largest reference gradient, a tensor's reference gradient is
/// rounding noise: a key bias's gradient is zero in exact arithmetic (it shifts all of a query's
/// scores equally and softmax ignores that), so both sides hold noise whose size depends on the
/// CPU's kernels (AVX2 vs AVX-512 vs AMX), and a relative error between two noises means nothing.
const NOISE_SHARE: f64 = 1e-3;

/// Gradient parity: error relative to the tensor's own scale, but never to a scale below
/// `NOISE_SHARE` of its layer's gradients (then: at most `tol` of that floor away, i.e. still
/// noise on both sides).
fn assert_grads_close(
    grads: &[(String, Tensor)],
    reference: &BTreeMap<String, Tensor>,
    what: &str,
    tol: f64,
) {
    let mut layer_scale: BTreeMap<String, f64> = BTreeMap::new();
    for (name, _) in grads {
        let s = layer_scale.entry(layer_of(name)).or_insert(0.0);
        *s = s.max(max_abs(&reference[&format!("grad.{name}")]));
    }
    for (name, grad) in grads {
        let want = &reference[&format!("grad.{name}")];
        assert_eq!(grad.size(), want.size(), "{what} grad {name}: shape");
        let floor = NOISE_SHARE * layer_scale[&layer_of(name)];
        let scale = max_abs(want).max(floor).max(1e-30);
        let e = max_abs(&(grad.to_kind(Kind::Double) - want.to_kind(Kind::Double))) / scale;
        assert!(
            e <= tol,
            "{what} grad {name}: error {e:e} of max(own scale, {NOISE_SHARE} x layer scale) > {tol:e}"
        );
    }
}

/// The variables with their gradients, every one of which must have a reference.
fn grads_with_reference(
    vs: &tch::nn::VarStore,
    reference: &BTreeMap<String, Tensor>,
) -> Vec<(String, Tensor)> {
    let mut out: Vec<(String, Tensor)> = vs
        .variables()
        .into_iter()
        .map(|(name, var)| {
            assert!(
                reference.contains_key(&format!("grad.{name}")),
                "no reference gradient for {name}"
            );
            (name, var.grad())
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(
        out.len(),
        reference.keys().filter(|k| k.starts_with("grad.")).count(),
        "every reference gradient is checked"
    );
    out
}

/// Reference: `scripts/fixtures/model_hf_parity.py::gpt2` (GPT2LMHeadModel, eval mode,
/// CE of next-token logits, `loss.backward()`).
#[test]
fn gpt2_matches_transformers_hidden_logits_and_every_gradient() {
    let exp = expected("gpt2_tiny");
    let (lm, report) = Gpt2Lm::from_hf_dir(&fixture("gpt2_tiny"), Device::Cpu).unwrap();
    assert_eq!(report.loaded, 28);
    let ids = &exp["input_ids"];
    let (b, t) = ids.size2().unwrap();
    let embeds = lm.model.embed_ids(ids);
    let pos = arange_positions(b, t, 0, Device::Cpu);
    let hidden = lm
        .model
        .forward(
            &Gpt2Input {
                embeds: &embeds,
                position_ids: &pos,
                attention_mask: None,
            },
            None,
            false,
        )
        .unwrap();
    let logits = lm.model.logits(&hidden);
    assert_close("hidden", &hidden, &exp["hidden"], 1e-5);
    assert_close("logits", &logits, &exp["logits"], 1e-5);
    let v = lm.model.config.vocab_size;
    let loss = logits
        .narrow(1, 0, t - 1)
        .reshape([-1, v])
        .cross_entropy_for_logits(&ids.narrow(1, 1, t - 1).reshape([-1]));
    assert_close("loss", &loss.reshape([1]), &exp["loss"], 1e-6);
    loss.backward();
    assert_grads_close(&grads_with_reference(&lm.vs, &exp), &exp, "GPT-2", 1e-5);
}

/// Left padding with positions from the first real token: real positions match transformers.
#[test]
fn gpt2_left_padding_matches_transformers() {
    let exp = expected("gpt2_tiny");
    let (lm, _) = Gpt2Lm::from_hf_dir(&fixture("gpt2_tiny"), Device::Cpu).unwrap();
    let mask = &exp["mask_attention"];
    let embeds = lm.model.embed_ids(&exp["mask_input_ids"]);
    let input = Gpt2Input {
        embeds: &embeds,
        position_ids: &exp["mask_position_ids"],
        attention_mask: Some(mask),
    };
    let hidden = tch::no_grad(|| lm.model.forward(&input, None, false)).unwrap();
    let keep = mask.unsqueeze(-1).to_kind(Kind::Float);
    assert_close(
        "masked hidden",
        &(&hidden * &keep),
        &(&exp["mask_hidden"] * &keep),
        1e-5,
    );
}

/// Reference: `model_hf_parity.py::bert` (BertModel without pooler, right padding, token types,
/// loss = sum(hidden * w * mask)).
#[test]
fn bert_matches_transformers_hidden_and_every_gradient() {
    let exp = expected("bert_tiny");
    let (enc, _) = BertEncoder::from_hf_dir(&fixture("bert_tiny"), Device::Cpu).unwrap();
    let ids = &exp["input_ids"];
    let mask = &exp["attention_mask"];
    let (b, t) = ids.size2().unwrap();
    let embeds = enc.model.embed_ids(ids);
    let pos = arange_positions(b, t, 0, Device::Cpu);
    let input = BertInput {
        embeds: &embeds,
        position_ids: &pos,
        token_type_ids: Some(&exp["token_type_ids"]),
        attention_mask: Some(mask),
    };
    let hidden = enc.model.forward(&input, false).unwrap();
    let keep = mask.unsqueeze(-1).to_kind(Kind::Float);
    assert_close(
        "hidden",
        &(&hidden * &keep),
        &(&exp["hidden"] * &keep),
        1e-5,
    );
    let loss = (&hidden * &exp["loss_weight"] * &keep).sum(Kind::Float);
    assert_close("loss", &loss.reshape([1]), &exp["loss"], 1e-5);
    loss.backward();
    let grads = grads_with_reference(&enc.vs, &exp);
    // The key biases' gradients are zero in exact arithmetic: both sides must be noise-sized.
    let keys: Vec<_> = grads
        .iter()
        .filter(|(n, _)| n.ends_with("attention.self.key.bias"))
        .collect();
    assert!(!keys.is_empty(), "the fixture has key biases");
    for (name, grad) in keys {
        let layer = grads
            .iter()
            .filter(|(n, _)| layer_of(n) == layer_of(name))
            .map(|(_, g)| max_abs(g))
            .fold(0.0, f64::max);
        assert!(
            max_abs(grad) <= 1e-5 * layer,
            "{name}: gradient {:e} is not noise beside its layer's {layer:e}",
            max_abs(grad)
        );
    }
    assert_grads_close(&grads, &exp, "BERT", 1e-5);
}

/// Real data: the pretrained MiniLM encoder in $AIGEN_MODELS matches transformers' hidden states
/// (`model_hf_parity.py::minilm`) on sample sentences.
#[test]
fn minilm_matches_transformers_on_sample_sentences() {
    let Some(models) = aigen_testutil::env_dir("AIGEN_MODELS", "MiniLM real-data parity") else {
        return;
    };
    let dir = Path::new(&models).join("all-MiniLM-L6-v2");
    let exp = read_all(&fixture("minilm_expected.safetensors"), Device::Cpu).unwrap();
    let (enc, report) = BertEncoder::from_hf_dir(&dir, Device::Cpu).unwrap();
    assert!(report
        .unused
        .iter()
        .all(|k| k.starts_with("pooler.") || k == "embeddings.position_ids"));
    let ids = &exp["input_ids"];
    let mask = &exp["attention_mask"];
    let (b, t) = ids.size2().unwrap();
    let embeds = enc.model.embed_ids(ids);
    let pos = arange_positions(b, t, 0, Device::Cpu);
    let input = BertInput {
        embeds: &embeds,
        position_ids: &pos,
        token_type_ids: None,
        attention_mask: Some(mask),
    };
    let hidden = tch::no_grad(|| enc.model.forward(&input, false)).unwrap();
    let keep = mask.unsqueeze(-1).to_kind(Kind::Float);
    assert_close(
        "MiniLM hidden",
        &(&hidden * &keep),
        &(&exp["hidden"] * &keep),
        1e-5,
    );
}

mod bridge {
    use super::*;
    use aigen_model::batch::{PrefixBatch, StepGeometry, TextBatch, TrajectoryInput};
    use aigen_model::discriminator::Instruction;
    use aigen_model::gumbel::GumbelSoftmax;
    use aigen_model::model_dir;

    pub fn trajectories(exp: &BTreeMap<String, Tensor>) -> Vec<TrajectoryInput> {
        (0..2)
            .map(|i| {
                let visual = Vec::<f32>::try_from(exp[&format!("visual{i}")].view([-1])).unwrap();
                let g = Vec::<f32>::try_from(exp[&format!("geometry{i}")].view([-1])).unwrap();
                let geometry = g
                    .chunks(4)
                    .map(|c| StepGeometry {
                        turn_rad: c[0],
                        elevation_change_rad: c[1],
                        distance_m: c[2],
                        level: c[3],
                    })
                    .collect();
                let object_tokens = Vec::<i64>::try_from(&exp[&format!("objects{i}")]).unwrap();
                TrajectoryInput {
                    visual,
                    geometry,
                    object_tokens,
                }
            })
            .collect()
    }

    /// Reference: `scripts/fixtures/model_gumbel_bridge.py` (an independent PyTorch build of the
    /// prefix, generator and discriminator). L_G = BCE(D(gumbel_st(G logits)), 1).
    #[test]
    fn discriminator_loss_gives_pytorch_gradients_on_the_generator() {
        let exp = expected("bridge");
        let generator =
            model_dir::load_generator(&fixture("bridge/generator"), Device::Cpu).unwrap();
        let discriminator =
            model_dir::load_discriminator(&fixture("bridge/discriminator"), Device::Cpu).unwrap();
        let prefix = PrefixBatch::new(&trajectories(&exp), &generator.config.prefix, 50)
            .unwrap()
            .to_device(Device::Cpu);
        let text =
            TextBatch::new(&[vec![10, 11, 12], vec![13, 14]], 49, 50, 64, Device::Cpu).unwrap();
        assert_eq!(text.targets, exp["targets"]);
        assert_eq!(text.mask, exp["text_mask"]);
        let logits = generator
            .teacher_forced_logits(&prefix, &text, false)
            .unwrap();
        let keep = text.mask.unsqueeze(-1).to_kind(Kind::Float);
        assert_close(
            "generator logits",
            &(&logits * &keep),
            &(&exp["logits"] * &keep),
            1e-5,
        );
        let gumbel = GumbelSoftmax {
            temperature: 0.8,
            straight_through: true,
        };
        let soft = gumbel.forward_with_noise(&logits, &exp["uniform"]);
        let d = discriminator
            .logits(
                &prefix,
                Instruction::Soft {
                    probs: &soft,
                    mask: &text.mask,
                },
                false,
            )
            .unwrap();
        assert_close("D(fake) logits", &d, &exp["d_fake"], 1e-5);
        let loss = d.binary_cross_entropy_with_logits::<Tensor>(
            &d.ones_like(),
            None,
            None,
            tch::Reduction::Mean,
        );
        assert_close("L_G", &loss.reshape([1]), &exp["loss"], 1e-5);
        loss.backward();
        let grads = grads_with_reference(&generator.vs, &exp);
        assert_grads_close(&grads, &exp, "generator", 1e-5);
        let real = tch::no_grad(|| {
            discriminator.logits(
                &prefix,
                Instruction::Ids {
                    ids: &text.targets,
                    mask: &text.mask,
                },
                false,
            )
        })
        .unwrap();
        assert_close("D(real) logits", &real, &exp["d_real"], 1e-5);
    }

    fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| {
                let e = e.unwrap();
                (
                    e.file_name().to_string_lossy().into_owned(),
                    std::fs::read(e.path()).unwrap(),
                )
            })
            .collect();
        v.sort();
        v
    }

    #[test]
    fn model_directories_round_trip_byte_for_byte() {
        let tmp = tempfile::tempdir().unwrap();
        let g = model_dir::load_generator(&fixture("bridge/generator"), Device::Cpu).unwrap();
        let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
        model_dir::save_generator(&g, &a).unwrap();
        let g2 = model_dir::load_generator(&a, Device::Cpu).unwrap();
        assert_eq!(g2.config, g.config);
        model_dir::save_generator(&g2, &b).unwrap();
        assert_eq!(files(&a), files(&b));
        let d =
            model_dir::load_discriminator(&fixture("bridge/discriminator"), Device::Cpu).unwrap();
        let (c, e) = (tmp.path().join("c"), tmp.path().join("e"));
        model_dir::save_discriminator(&d, &c).unwrap();
        model_dir::save_discriminator(&model_dir::load_discriminator(&c, Device::Cpu).unwrap(), &e)
            .unwrap();
        assert_eq!(files(&c), files(&e));
    }

    #[test]
    fn exported_lm_is_a_plain_gpt2_directory() {
        let tmp = tempfile::tempdir().unwrap();
        let g = model_dir::load_generator(&fixture("bridge/generator"), Device::Cpu).unwrap();
        model_dir::export_lm(&g, tmp.path()).unwrap();
        let (lm, report) = Gpt2Lm::from_hf_dir(tmp.path(), Device::Cpu).unwrap();
        assert!(report.unused.is_empty());
        let ids = Tensor::from_slice(&[3i64, 4, 5, 6]).view([1, 4]);
        let pos = arange_positions(1, 4, 0, Device::Cpu);
        let run = |m: &aigen_model::gpt2::Gpt2Model| {
            let e = m.embed_ids(&ids);
            tch::no_grad(|| {
                m.forward(
                    &Gpt2Input {
                        embeds: &e,
                        position_ids: &pos,
                        attention_mask: None,
                    },
                    None,
                    false,
                )
            })
            .unwrap()
        };
        assert_eq!(run(&lm.model), run(&g.lm));
    }
}

mod decoding {
    use super::*;
    use aigen_model::batch::{
        PrefixBatch, PrefixTensors, StepGeometry, TextBatch, TrajectoryInput,
    };
    use aigen_model::config::Gpt2Config;
    use aigen_model::decode::{DecodeOptions, Strategy};
    use aigen_model::generator::{Generator, GeneratorConfig};
    use aigen_model::prefix::PrefixConfig;

    const V: i64 = 40;

    /// A random generator; `copy` adds the pointer-generator head, so that every decoding
    /// path is checked with the copy mixture too.
    fn generator(copy: bool) -> Generator {
        let config = GeneratorConfig {
            gpt2: Gpt2Config::sized(V, 64, 32, 2, 4),
            prefix: PrefixConfig {
                visual_width: 5,
                use_visual: true,
                use_objects: true,
                use_geometry: true,
            },
            bos_token_id: V - 1,
            eos_token_id: V - 1,
            copy,
            copy_unit: Default::default(),
        };
        let g = Generator::new(&config, Device::Cpu).unwrap();
        // Larger weights than HF's init, so that greedy paths are long and varied, drawn from a
        // local seeded RNG: libtorch's global generator is shared with the tests running in
        // parallel (model loading draws from it), so weights made from it differ from run to run.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut vars: Vec<(String, Tensor)> = g.vs.variables().into_iter().collect();
        // The copy head's variables last, so every other weight is the plain generator's.
        vars.sort_by_key(|(name, _)| (name.starts_with("copy."), name.clone()));
        tch::no_grad(|| {
            for (_, mut v) in vars {
                // Constant-initialised LayerNorm scales stay around 1, everything else around 0.
                let base = if v.eq(1.0).all().int64_value(&[]) == 1 {
                    1.0
                } else {
                    0.0
                };
                let n = v.numel();
                let noise: Vec<f32> = (0..n).map(|_| rng.gen_range(-0.52f32..0.52)).collect();
                let fresh = Tensor::from_slice(&noise).view(v.size().as_slice()) + base;
                v.copy_(&fresh);
            }
            // A copy gate that leans to generating (p_gen about 0.8), so that EOS still wins
            // at times and outputs vary in length, while copying moves many choices.
            for (name, mut v) in g.vs.variables() {
                if name == "copy.gate.weight" {
                    let _ = v.g_mul_scalar_(0.1);
                } else if name == "copy.gate.bias" {
                    let _ = v.fill_(1.5);
                }
            }
        });
        g
    }

    fn trajectory(steps: usize, objects: Vec<i64>, seed: f32) -> TrajectoryInput {
        TrajectoryInput {
            visual: (0..steps * 5)
                .map(|i| ((i as f32 + seed) * 0.37).sin())
                .collect(),
            geometry: (0..steps)
                .map(|s| StepGeometry {
                    turn_rad: s as f32 * 0.5 - seed,
                    elevation_change_rad: 0.1,
                    distance_m: 2.0 + s as f32,
                    level: 0.0,
                })
                .collect(),
            object_tokens: objects,
        }
    }

    fn batch(g: &Generator, xs: &[TrajectoryInput]) -> PrefixTensors {
        PrefixBatch::new(xs, &g.config.prefix, V)
            .unwrap()
            .to_device(Device::Cpu)
    }

    /// The incremental differentiable rollout (growing cache) gives the logits and the
    /// gradients of the full recomputation it replaces, on left-padded prefixes.
    #[test]
    fn growing_cache_rollout_equals_full_recomputation() {
        for g in [generator(false), generator(true)] {
            let xs = [
                trajectory(3, vec![3, 4, 5], 0.0),
                trajectory(1, vec![7], 1.5),
            ];
            let prefix = batch(&g, &xs);
            let soft: Vec<Tensor> = (0..4)
                .map(|t| {
                    Tensor::randn([2, V], (tch::Kind::Float, Device::Cpu))
                        .softmax(-1, tch::Kind::Float)
                        * (1.0 + t as f64 * 0.1)
                })
                .collect();
            let leaf = Tensor::stack(&soft, 1).set_requires_grad(true);
            let (mut state, first) = g.rollout_start(&prefix, false).unwrap();
            let mut incremental = vec![first];
            for t in 0..4 {
                incremental.push(
                    g.rollout_next(&mut state, &leaf.select(1, t), false)
                        .unwrap(),
                );
            }
            let incremental = Tensor::stack(&incremental, 1);
            let mut parts = vec![leaf.shallow_clone()];
            parts.push(Tensor::zeros([2, 1, V], (tch::Kind::Float, Device::Cpu)));
            let input = Tensor::cat(&parts, 1);
            let mask = Tensor::ones([2, 5], (tch::Kind::Int64, Device::Cpu));
            let full = g.soft_logits(&prefix, &input, &mask, false).unwrap();
            assert_close("rollout logits", &incremental, &full, 1e-5);
            let w = Tensor::randn([2, 5, V], (tch::Kind::Float, Device::Cpu));
            let grad = |y: &Tensor| {
                let loss = (y * &w).sum(tch::Kind::Float);
                Tensor::run_backward(&[loss], &[&leaf], true, false).remove(0)
            };
            assert_close("rollout gradients", &grad(&incremental), &grad(&full), 1e-4);
        }
    }

    /// Greedy without a cache: recompute the whole sequence for every new token.
    fn naive_greedy(g: &Generator, x: &TrajectoryInput, max_new: usize) -> Vec<i64> {
        let prefix = batch(g, std::slice::from_ref(x));
        let mut seq: Vec<i64> = Vec::new();
        for _ in 0..max_new {
            let next = teacher_forced(g, &prefix, &seq)
                .select(1, seq.len() as i64)
                .argmax(-1, false)
                .int64_value(&[0]);
            if next == g.config.eos_token_id {
                break;
            }
            seq.push(next);
        }
        seq
    }

    /// Next-token scores `(1, n + 1, V)` after BOS and each of `tokens` (through the copy
    /// mixture when the generator has one).
    fn teacher_forced(g: &Generator, prefix: &PrefixTensors, tokens: &[i64]) -> Tensor {
        let text = TextBatch::new(
            &[tokens.to_vec()],
            g.config.eos_token_id,
            V,
            64,
            Device::Cpu,
        )
        .unwrap();
        tch::no_grad(|| g.teacher_forced_logits(prefix, &text, false)).unwrap()
    }

    #[test]
    fn cached_batched_greedy_equals_naive_recomputation_per_row() {
        for g in [generator(false), generator(true)] {
            let xs = vec![
                trajectory(3, vec![4, 5], 0.0),
                trajectory(1, vec![], 1.0),
                trajectory(2, vec![7, 8, 9, 10], 2.0),
            ];
            let out = g
                .generate(&batch(&g, &xs), &DecodeOptions::greedy(12))
                .unwrap();
            for (i, x) in xs.iter().enumerate() {
                assert_eq!(out.tokens[i], naive_greedy(&g, x, 12), "row {i}");
            }
            assert!(
                out.tokens.iter().any(|t| t.len() >= 3),
                "degenerate test: {:?}",
                out.tokens
            );
        }
    }

    fn sum_logprob(g: &Generator, x: &TrajectoryInput, tokens: &[i64], with_eos: bool) -> f64 {
        let prefix = batch(g, std::slice::from_ref(x));
        let mut ids = tokens.to_vec();
        ids.push(g.config.eos_token_id);
        let n = ids.len() as i64 - i64::from(!with_eos);
        let logp = teacher_forced(g, &prefix, tokens)
            .narrow(1, 0, n)
            .log_softmax(-1, Kind::Double);
        let ids_t = Tensor::from_slice(&ids[..n as usize]).view([1, n]);
        logp.gather(2, &ids_t.unsqueeze(-1), false)
            .sum(Kind::Double)
            .double_value(&[])
    }

    #[test]
    fn beam_search_scores_are_length_normalised_log_probabilities() {
        for g in [generator(false), generator(true)] {
            let xs = vec![trajectory(2, vec![3], 0.5), trajectory(3, vec![], 1.5)];
            let prefix = batch(&g, &xs);
            let greedy = g.generate(&prefix, &DecodeOptions::greedy(10)).unwrap();
            let beam1 = DecodeOptions {
                strategy: Strategy::Beam {
                    width: 1,
                    length_penalty: 1.0,
                },
                ..DecodeOptions::greedy(10)
            };
            assert_eq!(g.generate(&prefix, &beam1).unwrap().tokens, greedy.tokens);
            let lp = 0.7;
            let beam = DecodeOptions {
                strategy: Strategy::Beam {
                    width: 4,
                    length_penalty: lp,
                },
                ..DecodeOptions::greedy(10)
            };
            let out = g.generate(&prefix, &beam).unwrap();
            for (i, x) in xs.iter().enumerate() {
                // The n-best list: `width` distinct hypotheses, best first, headed by the answer,
                // each scored by its own length-normalised log-probability.
                let nbest = &out.nbest[i];
                assert_eq!(nbest.len(), 4, "row {i}: {nbest:?}");
                assert_eq!(nbest[0], (out.scores[i], out.tokens[i].clone()));
                for w in nbest.windows(2) {
                    assert!(w[0].0 >= w[1].0 && w[0].1 != w[1].1, "row {i}: {nbest:?}");
                }
                for (score, t) in nbest {
                    let ended = t.len() < 10;
                    let len = t.len() + usize::from(ended);
                    let want = sum_logprob(&g, x, t, ended) / (len as f64).powf(lp);
                    assert!(
                        (score - want).abs() < 1e-4,
                        "row {i}: beam score {score} vs recomputed {want} for {t:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn beam_search_of_a_batch_equals_each_item_alone() {
        // Items leave the batch as their search ends (and the cache is reordered into a spare
        // buffer every step): neither may change what any item gets.
        for g in [generator(false), generator(true)] {
            let xs = varied();
            for (width, no_repeat, max) in [(3, 2, 12), (4, 2, 10), (2, 1, 9)] {
                let opts = DecodeOptions {
                    strategy: Strategy::Beam {
                        width,
                        length_penalty: 0.8,
                    },
                    no_repeat_ngram: no_repeat,
                    ..DecodeOptions::greedy(max)
                };
                let together = g.generate(&batch(&g, &xs), &opts).unwrap();
                let lens: std::collections::BTreeSet<usize> =
                    together.tokens.iter().map(Vec::len).collect();
                assert!(lens.len() > 2, "degenerate: {:?}", together.tokens);
                for (i, x) in xs.iter().enumerate() {
                    let alone = g
                        .generate(&batch(&g, std::slice::from_ref(x)), &opts)
                        .unwrap();
                    assert_eq!(
                        together.tokens[i], alone.tokens[0],
                        "item {i}, width {width}"
                    );
                    assert_eq!(together.nbest[i].len(), alone.nbest[0].len(), "item {i}");
                    for ((sa, ta), (sb, tb)) in together.nbest[i].iter().zip(&alone.nbest[0]) {
                        assert_eq!(ta, tb, "item {i}, width {width}");
                        assert!((sa - sb).abs() < 1e-4, "item {i}: {sa} vs {sb}");
                    }
                }
            }
        }
    }

    #[test]
    fn sampling_is_seeded_and_top_k_one_is_greedy() {
        for g in [generator(false), generator(true)] {
            let xs = vec![trajectory(2, vec![3], 0.5), trajectory(3, vec![6], 1.5)];
            let prefix = batch(&g, &xs);
            let sample = |seed, top_k, top_p| {
                let o = DecodeOptions {
                    strategy: Strategy::Sample {
                        temperature: 1.3,
                        top_k,
                        top_p,
                    },
                    max_new_tokens: 15,
                    no_repeat_ngram: 0,
                    seed,
                };
                g.generate(&prefix, &o).unwrap().tokens
            };
            assert_eq!(sample(5, 0, 0.9), sample(5, 0, 0.9));
            let draws: Vec<_> = (0..6).map(|s| sample(s, 0, 1.0)).collect();
            assert!(
                draws.iter().any(|d| d != &draws[0]),
                "six seeds gave identical samples"
            );
            assert_eq!(
                sample(9, 1, 1.0),
                g.generate(&prefix, &DecodeOptions::greedy(15))
                    .unwrap()
                    .tokens
            );
            // top_p that keeps only the top token is greedy too.
            assert_eq!(
                sample(9, 0, 1e-6),
                g.generate(&prefix, &DecodeOptions::greedy(15))
                    .unwrap()
                    .tokens
            );
        }
    }

    /// The copy variant of the tests above is not the plain one again: its scores are
    /// normalised log-probabilities that move mass onto the prompt's object tokens, and they
    /// change what greedy decoding writes.
    #[test]
    fn the_copy_mixture_is_normalised_and_changes_decoding() {
        let (plain, copy) = (generator(false), generator(true));
        let xs = varied();
        let prefix = batch(&copy, &xs);
        let tokens = [2i64, 5, 7];
        let text =
            TextBatch::new(&vec![tokens.to_vec(); xs.len()], V - 1, V, 8, Device::Cpu).unwrap();
        let scores = tch::no_grad(|| copy.teacher_forced_logits(&prefix, &text, false)).unwrap();
        let total = scores
            .to_kind(Kind::Double)
            .exp()
            .sum_dim_intlist(-1, false, Kind::Double);
        assert_close("sum of p", &total, &total.ones_like(), 1e-5);
        let (a, b) = (
            plain.generate(&prefix, &DecodeOptions::greedy(12)).unwrap(),
            copy.generate(&prefix, &DecodeOptions::greedy(12)).unwrap(),
        );
        let differ = a
            .tokens
            .iter()
            .zip(&b.tokens)
            .filter(|(x, y)| x != y)
            .count();
        assert!(
            differ * 2 > xs.len(),
            "{differ} of {} rows differ",
            xs.len()
        );
    }

    /// Items of varied prompt lengths for the continuous-batching tests.
    fn varied() -> Vec<TrajectoryInput> {
        (0..11)
            .map(|i| {
                trajectory(
                    1 + i % 4,
                    (0..(i * 7) % 6).map(|k| 2 + k as i64).collect(),
                    i as f32 * 0.7,
                )
            })
            .collect()
    }

    fn requests(
        g: &Generator,
        xs: &[TrajectoryInput],
        seed: u64,
    ) -> Vec<aigen_model::continuous::Request> {
        xs.iter()
            .enumerate()
            .map(|(i, x)| aigen_model::continuous::Request {
                prompt_len: x.prompt_len(&g.config.prefix),
                seed: seed + i as u64,
                force_length: None,
            })
            .collect()
    }

    /// Continuous batching gives every item the tokens of the static decoder, whatever the slot
    /// count, the admission order and the schedule; sampling gives each item the draw it gets
    /// decoded alone with its own seed.
    #[test]
    fn continuous_batching_equals_static_decoding_for_any_slots_and_order() {
        use aigen_model::continuous::Schedule;
        for g in [generator(false), generator(true)] {
            let xs = varied();
            let n = xs.len();
            let greedy = DecodeOptions {
                no_repeat_ngram: 2,
                ..DecodeOptions::greedy(12)
            };
            let mut want = Vec::new();
            for chunk in xs.chunks(4) {
                want.extend(g.generate(&batch(&g, chunk), &greedy).unwrap().tokens);
            }
            assert!(
                want.iter()
                    .map(Vec::len)
                    .collect::<std::collections::BTreeSet<_>>()
                    .len()
                    > 2,
                "degenerate: {want:?}"
            );
            let forward: Vec<usize> = (0..n).collect();
            let backward: Vec<usize> = (0..n).rev().collect();
            let reqs = requests(&g, &xs, 0);
            for slots in [1, 3, 5, n, 2 * n] {
                for order in [&forward, &backward] {
                    for schedule in [
                        Schedule::continuous(slots),
                        Schedule::static_batches(slots),
                        Schedule {
                            admit_at: 1,
                            ..Schedule::continuous(slots)
                        },
                    ] {
                        let (items, stats) = g
                            .generate_continuous(&xs, &reqs, order, &greedy, &schedule)
                            .unwrap();
                        let got: Vec<Vec<i64>> = items.iter().map(|i| i.tokens.clone()).collect();
                        assert_eq!(got, want, "slots {slots}, {schedule:?}");
                        let useful: usize = want.iter().map(|t| (t.len() + 1).min(12)).sum();
                        assert_eq!(stats.useful_row_steps, useful);
                    }
                }
            }
            let sampling = DecodeOptions {
                strategy: Strategy::Sample {
                    temperature: 1.2,
                    top_k: 20,
                    top_p: 0.9,
                },
                max_new_tokens: 12,
                no_repeat_ngram: 0,
                seed: 0,
            };
            let reqs = requests(&g, &xs, 40);
            let alone: Vec<(Vec<i64>, f64)> = xs
                .iter()
                .zip(&reqs)
                .map(|(x, r)| {
                    let d = g
                        .generate(
                            &batch(&g, std::slice::from_ref(x)),
                            &DecodeOptions {
                                seed: r.seed,
                                ..sampling.clone()
                            },
                        )
                        .unwrap();
                    (d.tokens[0].clone(), d.scores[0])
                })
                .collect();
            for slots in [1, 4, n] {
                let (items, _) = g
                    .generate_continuous(
                        &xs,
                        &reqs,
                        &backward,
                        &sampling,
                        &Schedule::continuous(slots),
                    )
                    .unwrap();
                for (i, (item, (tokens, score))) in items.iter().zip(&alone).enumerate() {
                    assert_eq!(&item.tokens, tokens, "item {i}, slots {slots}");
                    assert!(
                        (item.score - score).abs() < 1e-4,
                        "item {i}: {} vs {score}",
                        item.score
                    );
                }
            }
        }
    }

    #[test]
    fn continuous_batching_forces_lengths_and_rejects_bad_requests() {
        use aigen_model::continuous::Schedule;
        let g = generator(false);
        let xs = varied();
        let mut reqs = requests(&g, &xs, 0);
        for (i, r) in reqs.iter_mut().enumerate() {
            r.force_length = Some(i % 7);
        }
        let order: Vec<usize> = (0..xs.len()).collect();
        let opts = DecodeOptions::greedy(5);
        let (items, _) = g
            .generate_continuous(&xs, &reqs, &order, &opts, &Schedule::continuous(4))
            .unwrap();
        for (i, item) in items.iter().enumerate() {
            assert_eq!(item.tokens.len(), (i % 7).min(5), "item {i}");
            assert!(!item.tokens.contains(&g.config.eos_token_id));
        }
        let err =
            |reqs: &[aigen_model::continuous::Request], order: &[usize], opts: &DecodeOptions| {
                g.generate_continuous(&xs, reqs, order, opts, &Schedule::continuous(4))
                    .unwrap_err()
                    .to_string()
            };
        let beam = DecodeOptions {
            strategy: Strategy::Beam {
                width: 2,
                length_penalty: 1.0,
            },
            ..opts.clone()
        };
        assert!(err(&reqs, &order, &beam).contains("beam"));
        assert!(err(&reqs, &order[1..], &opts).contains("permutation"));
        let mut dup = order.clone();
        dup[0] = 1;
        assert!(err(&reqs, &dup, &opts).contains("permutation"));
        let mut wrong = reqs.clone();
        wrong[3].prompt_len += 1;
        assert!(err(&wrong, &order, &opts).contains("item 3"));
    }

    #[test]
    fn no_repeat_ngram_forbids_repeated_bigrams() {
        let g = generator(false);
        let xs = vec![trajectory(2, vec![3], 0.5), trajectory(3, vec![6], 1.5)];
        let prefix = batch(&g, &xs);
        for strategy in [
            Strategy::Greedy,
            Strategy::Beam {
                width: 3,
                length_penalty: 1.0,
            },
        ] {
            let o = DecodeOptions {
                strategy,
                max_new_tokens: 30,
                no_repeat_ngram: 2,
                seed: 0,
            };
            for t in g.generate(&prefix, &o).unwrap().tokens {
                let mut seen = std::collections::HashSet::new();
                for w in t.windows(2) {
                    assert!(seen.insert((w[0], w[1])), "repeated bigram {w:?} in {t:?}");
                }
            }
        }
    }

    #[test]
    fn bad_decoding_options_are_errors() {
        let g = generator(false);
        let prefix = batch(&g, &[trajectory(1, vec![], 0.0)]);
        let too_long = DecodeOptions::greedy(1000);
        let e = g.generate(&prefix, &too_long).unwrap_err().to_string();
        assert!(e.contains("n_positions"), "{e}");
        let hot = DecodeOptions {
            strategy: Strategy::Sample {
                temperature: 0.0,
                top_k: 0,
                top_p: 1.0,
            },
            ..DecodeOptions::greedy(3)
        };
        assert!(g
            .generate(&prefix, &hot)
            .unwrap_err()
            .to_string()
            .contains("temperature"));
    }
}

mod bad_input {
    use super::*;
    use aigen_model::batch::{PrefixBatch, StepGeometry, TrajectoryInput};
    use aigen_model::prefix::PrefixConfig;
    use aigen_model::weights;

    fn rewrite(edit: impl Fn(&mut Vec<(String, Tensor)>)) -> tempfile::TempDir {
        let tmp = tempfile::tempdir().unwrap();
        let src = fixture("gpt2_tiny");
        std::fs::copy(src.join("config.json"), tmp.path().join("config.json")).unwrap();
        let mut t: Vec<_> = read_all(&src.join("model.safetensors"), Device::Cpu)
            .unwrap()
            .into_iter()
            .collect();
        edit(&mut t);
        weights::save(&tmp.path().join("model.safetensors"), &t).unwrap();
        tmp
    }

    fn load_err(dir: &Path) -> String {
        match Gpt2Lm::from_hf_dir(dir, Device::Cpu) {
            Ok(_) => panic!("loaded a broken checkpoint"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn checkpoint_errors_name_the_tensor() {
        let missing = rewrite(|t| t.retain(|(n, _)| n != "transformer.h.1.mlp.c_fc.bias"));
        let e = load_err(missing.path());
        assert!(
            e.contains("lacks tensor `transformer.h.1.mlp.c_fc.bias`"),
            "{e}"
        );
        let extra = rewrite(|t| {
            t.push((
                "transformer.h.9.ln_1.weight".into(),
                Tensor::zeros([32], (Kind::Float, Device::Cpu)),
            ))
        });
        let e = load_err(extra.path());
        assert!(
            e.contains("unexpected tensor `transformer.h.9.ln_1.weight`"),
            "{e}"
        );
        let shaped = rewrite(|t| {
            for (n, x) in t.iter_mut() {
                if n == "transformer.h.0.attn.c_attn.weight" {
                    *x = x.tr().contiguous(); // Linear layout instead of Conv1D
                }
            }
        });
        let e = load_err(shaped.path());
        assert!(
            e.contains("`transformer.h.0.attn.c_attn.weight` has shape [96, 32]"),
            "{e}"
        );
        let dir = rewrite(|_| {});
        std::fs::write(
            dir.path().join("config.json"),
            r#"{"vocab_size": 97, "n_positions": 32, "n_embd": 30, "n_layer": 2, "n_head": 4}"#,
        )
        .unwrap();
        let e = load_err(dir.path());
        assert!(e.contains("n_embd"), "{e}");
    }

    #[test]
    fn prefix_batch_rejects_wrong_widths_and_ids() {
        let cfg = PrefixConfig {
            visual_width: 4,
            use_visual: true,
            use_objects: true,
            use_geometry: true,
        };
        let step = StepGeometry {
            turn_rad: 0.0,
            elevation_change_rad: 0.0,
            distance_m: 1.0,
            level: 0.0,
        };
        let bad_width = TrajectoryInput {
            visual: vec![0.0; 6],
            geometry: vec![step; 2],
            object_tokens: vec![],
        };
        let e = PrefixBatch::new(&[bad_width], &cfg, 10)
            .unwrap_err()
            .to_string();
        assert!(e.contains("trajectories[0].visual"), "{e}");
        let good = TrajectoryInput {
            visual: vec![0.0; 4],
            geometry: vec![step],
            object_tokens: vec![3],
        };
        let bad_id = TrajectoryInput {
            visual: vec![0.0; 4],
            geometry: vec![step],
            object_tokens: vec![10],
        };
        let e = PrefixBatch::new(&[good, bad_id], &cfg, 10)
            .unwrap_err()
            .to_string();
        assert!(e.contains("trajectories[1].object_tokens"), "{e}");
    }

    #[test]
    fn prefix_flattening_order_and_ablations() {
        let step = StepGeometry {
            turn_rad: 0.0,
            elevation_change_rad: 0.0,
            distance_m: 1.0,
            level: 0.0,
        };
        let long = TrajectoryInput {
            visual: vec![0.0; 8],
            geometry: vec![step; 2],
            object_tokens: vec![5, 6],
        };
        let short = TrajectoryInput {
            visual: vec![0.0; 4],
            geometry: vec![step],
            object_tokens: vec![],
        };
        let all = PrefixConfig {
            visual_width: 4,
            use_visual: true,
            use_objects: true,
            use_geometry: true,
        };
        let b = PrefixBatch::new(&[long.clone(), short.clone()], &all, 10).unwrap();
        assert_eq!(b.len, 7);
        // V G V G O O BOS  |  left padding, then V G BOS.
        assert_eq!(&b.segment[..7], &[0, 2, 0, 2, 1, 1, 3]);
        assert_eq!(&b.mask[7..], &[0, 0, 0, 0, 1, 1, 1]);
        assert_eq!(&b.segment[11..], &[0, 2, 3]);
        let no_objects = PrefixConfig {
            use_objects: false,
            use_geometry: false,
            ..all
        };
        let b = PrefixBatch::new(&[long, short], &no_objects, 10).unwrap();
        assert_eq!(&b.segment[..3], &[0, 0, 3]);
        assert_eq!(b.object_tokens.len(), 0);
    }
}

/// Real data: GPT-2 BPE from the shared vocab.json/merges.txt and MiniLM's WordPiece give the
/// ids transformers gives (`model_hf_parity.py::tokenizer_ids`); MiniLM's ids also match the
/// ones its hidden-state fixture was computed on.
#[test]
fn tokenizers_match_transformers_ids() {
    use aigen_model::tokenize::TextTokenizer;
    let Some(models) = aigen_testutil::env_dir("AIGEN_MODELS", "tokenizer parity") else {
        return;
    };
    let models = Path::new(&models);
    let text = std::fs::read_to_string(fixture("tokenizer_expected.json")).unwrap();
    let exp: serde_json::Value = serde_json::from_str(&text).unwrap();
    let d = models.join("gpt2-tokenizer");
    let gpt2 =
        TextTokenizer::gpt2_from_files(&d.join("vocab.json"), &d.join("merges.txt")).unwrap();
    assert_eq!(gpt2.vocab_size(), 50257);
    assert_eq!(gpt2.token_id("<|endoftext|>"), Some(50256));
    for case in exp["gpt2"].as_array().unwrap() {
        let t = case["text"].as_str().unwrap();
        let want: Vec<i64> = serde_json::from_value(case["ids"].clone()).unwrap();
        assert_eq!(gpt2.encode(t).unwrap(), want, "GPT-2 BPE on {t:?}");
    }
    assert_eq!(
        gpt2.decode(&gpt2.encode("Walk past the sofa.").unwrap())
            .unwrap(),
        "Walk past the sofa."
    );
    let bert =
        TextTokenizer::from_json(&models.join("all-MiniLM-L6-v2").join("tokenizer.json")).unwrap();
    for case in exp["wordpiece"].as_array().unwrap() {
        let t = case["text"].as_str().unwrap();
        let want: Vec<i64> = serde_json::from_value(case["ids"].clone()).unwrap();
        assert_eq!(
            bert.encode_with_specials(t).unwrap(),
            want,
            "WordPiece on {t:?}"
        );
    }
    let minilm = read_all(&fixture("minilm_expected.safetensors"), Device::Cpu).unwrap();
    let first: Vec<i64> = Vec::try_from(minilm["input_ids"].get(0)).unwrap();
    let n = minilm["attention_mask"]
        .get(0)
        .sum(Kind::Int64)
        .int64_value(&[]) as usize;
    assert_eq!(
        bert.encode_with_specials("Walk past the dining table and turn left into the kitchen.")
            .unwrap(),
        first[..n]
    );
    assert!(bert.check_fits(1000, "bert.vocab_size").is_err());
}

/// Property tests (#18 item 4): the tokenizer and weights readers give an error or a value on
/// byte edits of real files (a trained BPE's tokenizer.json, a saved model's safetensors),
/// never a panic.
mod fuzz {
    use aigen_model::tokenize::TextTokenizer;
    use aigen_model::weights::{read_all, save};
    use aigen_testutil::fuzz::{apply, edits, json_mutation, mutate_json};
    use proptest::prelude::*;
    use std::sync::OnceLock;
    use tch::{Device, Tensor};

    fn seeds() -> &'static (Vec<u8>, Vec<u8>) {
        static SEEDS: OnceLock<(Vec<u8>, Vec<u8>)> = OnceLock::new();
        SEEDS.get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let corpus = ["walk past the sofa and turn left", "stop at the kitchen"];
            let t = TextTokenizer::train_bpe(corpus.iter().cycle().take(40), 290, 2).unwrap();
            t.save(&dir.path().join("tokenizer.json")).unwrap();
            let w = dir.path().join("w.safetensors");
            save(
                &w,
                &[
                    (
                        "a.weight".into(),
                        Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0]).view([2, 2]),
                    ),
                    ("b.bias".into(), Tensor::from_slice(&[0.5f64, -1.0])),
                    ("c.ids".into(), Tensor::from_slice(&[3i64])),
                ],
            )
            .unwrap();
            (
                std::fs::read(dir.path().join("tokenizer.json")).unwrap(),
                std::fs::read(w).unwrap(),
            )
        })
    }

    #[test]
    fn a_subword_prefix_longer_than_a_merge_is_an_error_not_a_panic() {
        // Found by the fuzzer: the tokenizers library slices each merge's second part by the
        // prefix's length without checking it.
        let mut v: serde_json::Value = serde_json::from_slice(&seeds().0).unwrap();
        v["model"]["continuing_subword_prefix"] = serde_json::Value::String("a_".into());
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("tokenizer.json");
        std::fs::write(&p, v.to_string()).unwrap();
        let err = TextTokenizer::from_json(&p)
            .err()
            .expect("refused")
            .to_string();
        assert!(
            err.contains("tokenizer.json") && err.contains("continuing_subword_prefix"),
            "{err}"
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 128, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn tokenizer_and_weights_never_panic(e in edits(), m in json_mutation()) {
            let (tokenizer, weights) = seeds();
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("tokenizer.json");
            std::fs::write(&p, apply(tokenizer, &e)).unwrap();
            if let Ok(t) = TextTokenizer::from_json(&p) {
                let _ = t.encode("walk past the sofa");
            }
            let mut v: serde_json::Value = serde_json::from_slice(tokenizer).unwrap();
            mutate_json(&mut v, &m.0, m.1);
            std::fs::write(&p, v.to_string()).unwrap();
            if let Ok(t) = TextTokenizer::from_json(&p) {
                let _ = t.encode("walk past the sofa");
            }
            let w = dir.path().join("w.safetensors");
            std::fs::write(&w, apply(weights, &e)).unwrap();
            let _ = read_all(&w, Device::Cpu);
        }
    }
}

/// `generator.init_from`: a Hugging Face GPT-2 directory (a tiny random one written by
/// `scripts/fixtures/gpt2_start_fixture.py`, with its own BPE `tokenizer.json`) loads into the
/// generator's language model, whose logits on that tokenizer's ids are transformers'; the
/// prefix stays fresh, and a wrong architecture or a missing tensor is refused by name.
#[test]
fn generator_starts_from_a_hugging_face_gpt2() {
    use aigen_model::generator::{Generator, GeneratorConfig};
    use aigen_model::tokenize::TextTokenizer;
    let dir = fixture("gpt2_start");
    let exp = expected("gpt2_start");
    let tok = TextTokenizer::from_json(&dir.join("tokenizer.json")).unwrap();
    let ids = tok
        .encode("Walk past the sofa and stop at the lamp.")
        .unwrap();
    let t = exp["input_ids"].size()[1] as usize;
    assert_eq!(
        Vec::<i64>::try_from(exp["input_ids"].get(0)).unwrap(),
        ids[..t],
        "aigen's tokenizer gives the ids transformers' tokenizer gave"
    );
    let hf: aigen_model::config::Gpt2Config =
        aigen_model::config::read_json(&dir.join("config.json")).unwrap();
    let mut config = GeneratorConfig::paper();
    config.gpt2 = hf.clone();
    config.bos_token_id = tok.token_id("<|endoftext|>").unwrap();
    config.eos_token_id = config.bos_token_id;
    let mut g = Generator::new(&config, Device::Cpu).unwrap();
    let prefix = |g: &Generator| -> BTreeMap<String, Tensor> {
        g.vs.variables()
            .into_iter()
            .filter(|(n, _)| n.starts_with("prefix."))
            .map(|(n, v)| (n, v.copy()))
            .collect()
    };
    let prefix_before = prefix(&g);
    let report = g.load_hf_language_model(&dir).unwrap();
    assert_eq!(report.loaded, 28);
    let ids = &exp["input_ids"];
    let (b, t) = ids.size2().unwrap();
    let embeds = g.lm.embed_ids(ids);
    let pos = arange_positions(b, t, 0, Device::Cpu);
    let input = Gpt2Input {
        embeds: &embeds,
        position_ids: &pos,
        attention_mask: None,
    };
    let logits = tch::no_grad(|| g.lm.logits(&g.lm.forward(&input, None, false).unwrap()));
    assert_close("logits", &logits, &exp["logits"], 1e-5);
    let prefix_after = prefix(&g);
    assert!(!prefix_after.is_empty());
    for (name, a) in &prefix_before {
        assert!(a.equal(&prefix_after[name]), "{name} keeps its fresh value");
    }

    // Another width is refused naming the field and both values.
    let mut wide = config.clone();
    wide.gpt2.n_embd = 64;
    let e = Generator::new(&wide, Device::Cpu)
        .unwrap()
        .load_hf_language_model(&dir)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("n_embd") && e.contains("32") && e.contains("64"),
        "{e}"
    );
    // A checkpoint without one tensor is refused naming it.
    let broken = tempfile::tempdir().unwrap();
    std::fs::copy(dir.join("config.json"), broken.path().join("config.json")).unwrap();
    let mut tensors = read_all(&dir.join("model.safetensors"), Device::Cpu).unwrap();
    tensors.remove("transformer.h.1.ln_2.bias");
    let named: Vec<(String, Tensor)> = tensors.into_iter().collect();
    aigen_model::weights::save(&broken.path().join("model.safetensors"), &named).unwrap();
    let e = Generator::new(&config, Device::Cpu)
        .unwrap()
        .load_hf_language_model(broken.path())
        .unwrap_err()
        .to_string();
    assert!(e.contains("transformer.h.1.ln_2.bias"), "{e}");
}

/// CLIP's vision tower (`aigen features extract --arch clip-vit-b16`) against transformers on
/// a tiny random tower at CLIP's geometry (`scripts/fixtures/clip_fixtures.py`): CLIP's
/// preprocessing gives `CLIPImageProcessor`'s pixels exactly, and the image embedding and the
/// pooled CLS agree; with AIGEN_DATA, so do the 36 real views decoded by aigen's JPEG decoder.
#[test]
fn clip_vision_matches_transformers() {
    use aigen_model::clip::{ClipOutput, ClipVision};
    use aigen_model::resnet::{load_image, ImageEncoder, RgbImage};
    let dir = fixture("clip_tiny");
    let exp = expected("clip_tiny");
    let img = RgbImage::from_fn(320, 240, |x, y| {
        let (x, y) = (x as u64, y as u64);
        image::Rgb([
            ((3 * x + 5 * y) % 256) as u8,
            ((x / 4) * (y / 4) % 256) as u8,
            ((x * y / 7 + 40) % 256) as u8,
        ])
    });
    let encoder = |output| {
        let (clip, report) = ClipVision::load_hf_dir(&dir, output, Device::Cpu).unwrap();
        assert_eq!(report.loaded, 8 + 2 * 16, "every vision tensor loaded");
        ImageEncoder::clip(clip)
    };
    let projected = encoder(ClipOutput::Projected);
    let crop = projected.preprocess.pixels(&img);
    let want = &exp["synthetic_crop"];
    let got = Tensor::from_slice(crop.as_raw()).view([224, 224, 3]);
    assert!(
        got.equal(want),
        "CLIP preprocessing differs from CLIPImageProcessor's pixels"
    );
    let pooled = encoder(ClipOutput::Pooled);
    assert_eq!((projected.feature_dim(), pooled.feature_dim()), (16, 32));
    assert_close(
        "projected",
        &projected.encode(std::slice::from_ref(&img)).unwrap(),
        &exp["synthetic_projected"],
        1e-5,
    );
    assert_close(
        "pooled",
        &pooled.encode(std::slice::from_ref(&img)).unwrap(),
        &exp["synthetic_pooled"],
        1e-5,
    );

    let Some(data) = aigen_testutil::env_dir("AIGEN_DATA", "CLIP on the real views") else {
        return;
    };
    let views: Vec<RgbImage> = (0..36)
        .map(|i| {
            load_image(&data.join(format!(
                "Matterport3D/view_images_sample/17DRP5sb8fy/10c252c90fa24ef3b698c6f54d984c5c_rgb/{i}.jpg"
            )))
            .unwrap()
        })
        .collect();
    for (enc, key) in [(&projected, "views_projected"), (&pooled, "views_pooled")] {
        let f = enc.encode(&views).unwrap();
        let e = rel_err(&f, &exp[key]);
        eprintln!("CLIP {key} on the 36 real views: relative difference {e:.2e}");
        assert!(e < 1e-5, "{key}: {e}");
    }
}
