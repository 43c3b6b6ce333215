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
