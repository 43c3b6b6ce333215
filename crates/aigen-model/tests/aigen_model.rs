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
    let mut checked = 0;
    for (name, var) in lm.vs.variables() {
        let want = exp
            .get(&format!("grad.{name}"))
            .unwrap_or_else(|| panic!("no reference gradient for {name}"));
        assert_close(&format!("grad {name}"), &var.grad(), want, 1e-5);
        checked += 1;
    }
    assert_eq!(
        checked,
        exp.keys().filter(|k| k.starts_with("grad.")).count()
    );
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
    for (name, var) in enc.vs.variables() {
        let want = exp
            .get(&format!("grad.{name}"))
            .unwrap_or_else(|| panic!("no reference gradient for {name}"));
        assert_close(&format!("grad {name}"), &var.grad(), want, 1e-5);
    }
}

/// Real data: the pretrained MiniLM encoder in $AIGEN_MODELS matches transformers' hidden states
/// (`model_hf_parity.py::minilm`) on sample sentences.
#[test]
fn minilm_matches_transformers_on_sample_sentences() {
    let Some(models) = std::env::var_os("AIGEN_MODELS") else {
        eprintln!("SKIPPED: AIGEN_MODELS not set (MiniLM real-data parity)");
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
        let mut n = 0;
        for (name, var) in generator.vs.variables() {
            let want = &exp[&format!("grad.{name}")];
            assert_close(&format!("generator grad {name}"), &var.grad(), want, 1e-5);
            n += 1;
        }
        assert_eq!(n, exp.keys().filter(|k| k.starts_with("grad.")).count());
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
