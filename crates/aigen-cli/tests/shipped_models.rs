//! The speakers shipped in `models/`: complete, within the size limit, weights matching the
//! hash in their card, and (with `AIGEN_DATA`) the card's scores on the first 50 val_unseen
//! items regenerated with `aigen generate` exactly (greedy decoding is deterministic).

use std::path::{Path, PathBuf};
use std::process::Command;

const MODELS: [&str; 3] = [
    "reverie-speaker",
    "reverie-speaker-known-goal",
    "r2r-speaker",
];

/// The two-stage benchmark speaker: a chooser and a shipped speaker's directory, no weights.
const TWO_STAGE: &str = "reverie-speaker-two-stage";

fn model_dir(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models")
        .join(name)
}

fn card(name: &str) -> serde_json::Value {
    let path = model_dir(name).join("card.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn sha256_hex(path: &Path) -> String {
    use sha2::Digest;
    let bytes = std::fs::read(path).unwrap();
    sha2::Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_aigen"))
        .args(args)
        .output()
        .expect("the aigen binary runs")
}

fn aigen(args: &[&str]) -> String {
    let out = run(args);
    assert!(
        out.status.success(),
        "aigen {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn shipped_models_are_complete_and_match_their_cards() {
    for name in MODELS {
        let dir = model_dir(name);
        for f in [
            "model.safetensors",
            "aigen_generator.json",
            "tokenizer.json",
            "train_config.toml",
            "README.md",
            "card.json",
        ] {
            assert!(dir.join(f).is_file(), "{name}: {f} missing");
        }
        let weights = dir.join("model.safetensors");
        let size = std::fs::metadata(&weights).unwrap().len();
        assert!(size <= 16 * 1024 * 1024, "{name}: weights are {size} bytes");
        let sha = sha256_hex(&weights);
        let card = card(name);
        assert_eq!(card["weights_sha256"], sha.as_str(), "{name}: card.json");
        let readme = std::fs::read_to_string(dir.join("README.md")).unwrap();
        assert!(
            readme.contains(&sha),
            "{name}: README.md lacks the weights' SHA-256"
        );
        let config = std::fs::read_to_string(dir.join("train_config.toml")).unwrap();
        if let Some(setting) = card["setting"].as_str() {
            assert!(
                config.contains(&format!("setting = \"{setting}\"")),
                "{name}: train_config.toml is not the {setting} setting"
            );
        }
    }
}

#[test]
fn the_two_stage_speaker_is_complete_and_matches_its_card() {
    let dir = model_dir(TWO_STAGE);
    let card = card(TWO_STAGE);
    let sha = sha256_hex(&dir.join("chooser.json"));
    assert_eq!(card["chooser_sha256"], sha.as_str());
    assert!(std::fs::read_to_string(dir.join("README.md"))
        .unwrap()
        .contains(&sha));
    let spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("two_stage.json")).unwrap())
            .unwrap();
    assert_eq!(spec["speaker"], card["speaker"]);
    let speaker = dir.join(spec["speaker"].as_str().unwrap());
    let config = std::fs::read_to_string(speaker.join("train_config.toml")).unwrap();
    assert!(config.contains("setting = \"known_goal\""));
}

#[test]
fn shipped_models_reproduce_their_card_scores_on_50_items() {
    let Some(data) = aigen_testutil::real_data("shipped models regenerated on real data") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    for name in MODELS.into_iter().chain([TWO_STAGE]) {
        let card = card(name);
        let check = &card["check"];
        let split = data.join(check["split"].as_str().unwrap());
        let n = check["first_items"].as_u64().unwrap() as usize;
        let records: Vec<serde_json::Value> =
            serde_json::from_str(&std::fs::read_to_string(&split).unwrap()).unwrap();
        let items = tmp.path().join(format!("{name}-items.json"));
        std::fs::write(&items, serde_json::to_string(&records[..n]).unwrap()).unwrap();
        let gen = tmp.path().join(format!("{name}.jsonl"));
        let preds = tmp.path().join(format!("{name}-preds.json"));
        let eval = tmp.path().join(format!("{name}-eval.json"));
        let model = model_dir(name);
        let (model, items_s, data_s) = (
            model.to_str().unwrap(),
            items.to_str().unwrap(),
            data.to_str().unwrap(),
        );
        let gen_s = gen.to_str().unwrap();
        aigen(&[
            "generate",
            "--model",
            model,
            "--input",
            items_s,
            "--data-root",
            data_s,
            "--out",
            gen_s,
            "--explain",
        ]);
        let preds_s = preds.to_str().unwrap();
        aigen(&[
            "export",
            "--input",
            gen_s,
            "--format",
            "predictions",
            "--out",
            preds_s,
        ]);
        aigen(&[
            "eval",
            "--refs",
            items_s,
            "--preds",
            preds_s,
            "--json",
            eval.to_str().unwrap(),
        ]);
        let got: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&eval).unwrap()).unwrap();
        let want = check["scores"].as_object().unwrap();
        assert!(want.contains_key("CIDEr") && want.contains_key("Bleu_4"));
        for (metric, value) in want {
            assert_eq!(
                got["metrics"][metric]["corpus"].as_f64(),
                value.as_f64(),
                "{name}: {metric} on the first {n} items of {}",
                split.display()
            );
        }

        // The explanation names the setting and every item's prompt; the report shows it.
        let prompts = std::fs::read_to_string(format!("{gen_s}.prompts.jsonl")).unwrap();
        assert_eq!(prompts.lines().count(), n, "{name}");
        let first: serde_json::Value =
            serde_json::from_str(prompts.lines().next().unwrap()).unwrap();
        if let Some(setting) = card["setting"].as_str() {
            assert_eq!(first["setting"], setting, "{name}");
        }
        if name == "reverie-speaker" {
            let report = |prompts: &str, site: &Path| {
                run(&[
                    "report",
                    "--split",
                    items_s,
                    "--preds",
                    preds_s,
                    "--data-root",
                    data_s,
                    "--prompts",
                    prompts,
                    "--out",
                    site.to_str().unwrap(),
                ])
            };
            let site = tmp.path().join("site");
            let out = report(&format!("{gen_s}.prompts.jsonl"), &site);
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            let object = first["objects"][0].as_str().unwrap().to_owned();
            let id = first["id"].as_str().unwrap().to_owned();
            let page = walk(&site)
                .into_iter()
                .map(|p| std::fs::read_to_string(p).unwrap())
                .find(|html| html.contains(&format!("id=\"item-id\">{id}<")))
                .expect("a page for the first item");
            assert!(page.contains("What the speaker was told"), "{page}");
            assert!(page.contains(&format!("<li>{object}</li>")), "{page}");

            // A prompts file that misses an item is refused, naming the file and the item.
            let partial = tmp.path().join("partial.prompts.jsonl");
            let rest: String = prompts.lines().skip(1).map(|l| format!("{l}\n")).collect();
            std::fs::write(&partial, rest).unwrap();
            let out = report(partial.to_str().unwrap(), &tmp.path().join("site2"));
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{err}");
            assert!(
                err.contains("partial.prompts.jsonl") && err.contains(&format!("`{id}`")),
                "{err}"
            );
        }
    }
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else if p.extension().is_some_and(|x| x == "html") {
            out.push(p);
        }
    }
    out
}

/// The shipped critics: complete, within the size limit, weights matching their cards, and
/// (with `AIGEN_DATA`) each card's ROC-AUC per kind on REVERIE v1 val_unseen regenerated (to
/// 0.002: a rank statistic, which another CPU's last-bit rounding of near-equal scores can move).
#[test]
fn the_shipped_critics_are_complete_and_reproduce_their_cards() {
    for critic in ["reverie-critic", "reverie-critic-minilm"] {
        shipped_critic_reproduces_its_card(critic);
    }
}

fn shipped_critic_reproduces_its_card(critic: &str) {
    let dir = model_dir(critic);
    for f in [
        "model.safetensors",
        "aigen_discriminator.json",
        "aigen_critic.json",
        "tokenizer.json",
        "train_config.toml",
        "README.md",
        "card.json",
    ] {
        assert!(dir.join(f).is_file(), "{critic}: {f} missing");
    }
    let weights = dir.join("model.safetensors");
    assert!(std::fs::metadata(&weights).unwrap().len() <= 16 * 1024 * 1024);
    let sha = sha256_hex(&weights);
    let card = card(critic);
    assert_eq!(card["weights_sha256"], sha.as_str());
    assert!(std::fs::read_to_string(dir.join("README.md"))
        .unwrap()
        .contains(&sha));
    let config = std::fs::read_to_string(dir.join("train_config.toml")).unwrap();
    assert!(
        !config.contains("root ="),
        "a machine's data root in the shipped config"
    );
    let Some(data) = aigen_testutil::real_data("the shipped critics on real data") else {
        return;
    };
    let check = &card["check"];
    let out = aigen(&[
        "critic",
        "eval",
        "--model",
        dir.to_str().unwrap(),
        "--split",
        data.join(check["split"].as_str().unwrap())
            .to_str()
            .unwrap(),
        "--data-root",
        data.to_str().unwrap(),
        "--seed",
        "0",
    ]);
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    for (kind, want) in check["auc"].as_object().unwrap() {
        let got = report["kinds"][kind]["auc"].as_f64().unwrap();
        let want = want.as_f64().unwrap();
        assert!(
            (got - want).abs() < 0.002,
            "{critic} {kind}: {got} vs the card's {want}"
        );
    }
}
