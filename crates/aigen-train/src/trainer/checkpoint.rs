//! Moving between stages and to and from disk: the model directories (`best/`, `final/`), the
//! resumable checkpoints (weights, Adam moments, counters), the MLE -> adversarial hand-over
//! and `adversarial.init_from`.

use super::{Stage, Trainer};
use crate::config::TrainConfig;
use crate::error::{Result, TrainError};
use crate::optim::Adam;
use aigen_model::discriminator::Discriminator;
use aigen_model::generator::Generator;
use aigen_model::model_dir;
use aigen_model::tokenize::TextTokenizer;
use aigen_model::weights;
use serde_json::json;
use std::path::{Path, PathBuf};

/// The files of a checkpoint, each hashed in its manifest.
const CHECKPOINT_FILES: [&str; 5] = [
    "generator.safetensors",
    "discriminator.safetensors",
    "adam_generator.safetensors",
    "adam_discriminator.safetensors",
    "state.json",
];

/// Checks a checkpoint's files against its manifest ([`crate::run::verify_manifest`]).
pub fn verify_checkpoint(dir: &Path) -> Result<()> {
    crate::run::verify_manifest(dir, &CHECKPOINT_FILES)
}

/// Both optimisers with the betas of `stage` (the adversarial stage may set its own beta1).
pub(super) fn optimisers(
    config: &TrainConfig,
    stage: Stage,
    generator: &Generator,
    discriminator: &Discriminator,
) -> (Adam, Adam) {
    let m = &config.mle;
    let beta1 = match stage {
        Stage::Mle => m.beta1,
        _ => config.adversarial.adam_beta1.unwrap_or(m.beta1),
    };
    (
        Adam::new(&generator.vs, beta1, m.beta2, m.eps, m.weight_decay),
        Adam::new(&discriminator.vs, beta1, m.beta2, m.eps, 0.0),
    )
}

/// A trained model directory the adversarial stage starts from (`adversarial.init_from`).
pub(super) struct InitModel {
    dir: PathBuf,
}

impl InitModel {
    /// Checks the directory against the configuration: it must hold a generator and a
    /// tokenizer, and where it records its training configuration, the prompt and the model
    /// sizes must be the ones configured (the prompt is rebuilt from this configuration).
    pub(super) fn open(config: &TrainConfig) -> Result<Option<InitModel>> {
        let Some(dir) = &config.adversarial.init_from else {
            return Ok(None);
        };
        let bad = |message: String| TrainError::Config {
            path: dir.clone(),
            key: "adversarial.init_from".into(),
            message,
        };
        for file in [
            model_dir::WEIGHTS,
            model_dir::GENERATOR_CONFIG,
            model_dir::TOKENIZER,
        ] {
            if !dir.join(file).is_file() {
                return Err(bad(format!(
                    "not a model directory: {file} is missing from {}",
                    dir.display()
                )));
            }
        }
        // The prompt is rebuilt from this configuration, so the model's own must be known: a
        // directory without it could hold a model of the other setting (benchmark vs known goal).
        let trained = dir.join(aigen_infer::model::TRAIN_CONFIG);
        if !trained.is_file() {
            return Err(bad(format!(
                "{} is missing: it records the dataset, prompt and tokenizer settings the weights                  were trained with, which this run must share (aigen generate refuses such a                  directory too)",
                trained.display()
            )));
        }
        let theirs = TrainConfig::from_toml_file(&trained)?;
        // Sizes are compared with the generator's own config in `start_from`.
        let differences = [
            section_difference("data.dataset", &theirs.data.dataset, &config.data.dataset),
            section_difference("data.text", &theirs.data.text, &config.data.text),
            section_difference("prefix", &theirs.prefix, &config.prefix),
            section_difference("tokenizer", &theirs.tokenizer, &config.tokenizer),
        ];
        if let Some((key, was, now)) = differences.into_iter().flatten().next() {
            return Err(bad(format!(
                "the model was trained with `{key}` = {was} ({}), this configuration has {now}",
                trained.display()
            )));
        }
        Ok(Some(InitModel { dir: dir.clone() }))
    }

    pub(super) fn tokenizer(&self) -> Result<TextTokenizer> {
        Ok(TextTokenizer::from_json(
            &self.dir.join(model_dir::TOKENIZER),
        )?)
    }
}

/// A Hugging Face GPT-2 directory the language model starts from (`generator.init_from`).
pub(super) struct HfStart {
    pub dir: PathBuf,
    pub gpt2: aigen_model::config::Gpt2Config,
}

impl HfStart {
    /// Checks the directory before anything is created: the three files, a readable config,
    /// and a tokenizer whose vocabulary is the model's and holds `<|endoftext|>`.
    pub(super) fn open(config: &TrainConfig) -> Result<Option<(HfStart, TextTokenizer)>> {
        let Some(dir) = &config.generator.init_from else {
            return Ok(None);
        };
        let bad = |message: String| TrainError::Config {
            path: dir.clone(),
            key: "generator.init_from".into(),
            message,
        };
        for file in ["config.json", "model.safetensors", "tokenizer.json"] {
            if !dir.join(file).is_file() {
                return Err(bad(format!(
                    "not a Hugging Face GPT-2 directory: {file} is missing from {} (it needs config.json, model.safetensors of a GPT2LMHeadModel and tokenizer.json)",
                    dir.display()
                )));
            }
        }
        let gpt2: aigen_model::config::Gpt2Config =
            aigen_model::config::read_json(&dir.join("config.json"))?;
        let tokenizer = TextTokenizer::from_json(&dir.join("tokenizer.json"))?;
        let vocab = tokenizer.vocab_size() as i64;
        if vocab != gpt2.vocab_size {
            return Err(bad(format!(
                "tokenizer.json has {vocab} tokens, config.json's vocab_size is {}",
                gpt2.vocab_size
            )));
        }
        if tokenizer
            .token_id(aigen_model::tokenize::GPT2_END_OF_TEXT)
            .is_none()
        {
            return Err(bad(format!(
                "tokenizer.json has no {} token (the BOS and EOS of the generator)",
                aigen_model::tokenize::GPT2_END_OF_TEXT
            )));
        }
        Ok(Some((
            HfStart {
                dir: dir.clone(),
                gpt2,
            },
            tokenizer,
        )))
    }
}

/// The first key under `name` whose value differs between two settings, with both values as
/// TOML (`(absent)` where one has no such key).
fn section_difference<T: serde::Serialize>(
    name: &str,
    theirs: &T,
    ours: &T,
) -> Option<(String, String, String)> {
    let wrap = |v: &T| -> String {
        let mut table = toml::Table::new();
        let mut at = &mut table;
        let parts: Vec<&str> = name.split('.').collect();
        for p in &parts[..parts.len() - 1] {
            at = at
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .expect("a table was just inserted");
        }
        let value = toml::Value::try_from(v).expect("settings serialise to TOML");
        at.insert(parts[parts.len() - 1].to_string(), value);
        toml::to_string(&table).expect("a TOML table serialises")
    };
    crate::config::first_difference(&wrap(theirs), &wrap(ours))
}

impl Trainer {
    /// A fresh run with `adversarial.init_from`: the model's generator weights, the stage set
    /// to adversarial with fresh optimisers.
    pub(super) fn start_from(&mut self, init: &InitModel) -> Result<()> {
        let loaded = model_dir::load_generator(&init.dir, self.device)?;
        let (ours, theirs) = (&self.generator.config, &loaded.config);
        // (field, same, the model's value, this configuration's), Debug text for the message.
        fn field<T: PartialEq + std::fmt::Debug>(
            name: &'static str,
            theirs: &T,
            ours: &T,
        ) -> (&'static str, bool, String, String) {
            (
                name,
                theirs == ours,
                format!("{theirs:?}"),
                format!("{ours:?}"),
            )
        }
        for (field, same, was, now) in [
            field("vocab_size", &theirs.gpt2.vocab_size, &ours.gpt2.vocab_size),
            field("n_layer", &theirs.gpt2.n_layer, &ours.gpt2.n_layer),
            field("n_embd", &theirs.gpt2.n_embd, &ours.gpt2.n_embd),
            field("n_head", &theirs.gpt2.n_head, &ours.gpt2.n_head),
            field(
                "n_positions",
                &theirs.gpt2.n_positions,
                &ours.gpt2.n_positions,
            ),
            field("prefix", &theirs.prefix, &ours.prefix),
            field("eos_token_id", &theirs.eos_token_id, &ours.eos_token_id),
            // The same weights point at pieces or at names: another unit is another model.
            field("copy", &theirs.copy, &ours.copy),
            field("copy_unit", &theirs.copy_unit, &ours.copy_unit),
        ] {
            if !same {
                return Err(TrainError::Config {
                    path: init.dir.join(model_dir::GENERATOR_CONFIG),
                    key: "adversarial.init_from".into(),
                    message: format!("the model's `{field}` is {was}, this configuration's {now}"),
                });
            }
        }
        {
            let _guard = tch::no_grad_guard();
            self.generator
                .vs
                .copy(&loaded.vs)
                .map_err(TrainError::torch("loading adversarial.init_from"))?;
        }
        self.begin_adversarial();
        Ok(())
    }

    /// Ends MLE: the adversarial stage starts from the best MLE weights with fresh Adam moments.
    pub(super) fn enter_adversarial(&mut self) -> Result<()> {
        let best = self.run.root.join("best");
        if best.join(model_dir::WEIGHTS).exists() {
            let loaded = model_dir::load_generator(&best, self.device)?;
            let _guard = tch::no_grad_guard();
            self.generator
                .vs
                .copy(&loaded.vs)
                .map_err(TrainError::torch("loading the best MLE weights"))?;
        }
        let a = &self.config.adversarial;
        if a.enabled && a.steps > 0 {
            self.begin_adversarial();
        } else {
            self.state.stage = Stage::Done;
            self.state.step = 0;
            self.save_model("final")?;
        }
        Ok(())
    }

    fn begin_adversarial(&mut self) {
        let (g, d) = optimisers(
            &self.config,
            Stage::Adversarial,
            &self.generator,
            &self.discriminator,
        );
        self.opt_g = g;
        self.opt_d = d;
        self.state.stage = Stage::Adversarial;
        self.state.step = 0;
        self.state.adversarial_start_evaluated = false;
    }

    /// Writes `<run>/<name>/`: the generator (with tokenizer and config) and `discriminator/`.
    pub fn save_model(&self, name: &str) -> Result<PathBuf> {
        let tmp = self.run.root.join(format!("{name}.tmp"));
        self.run.stage(
            &tmp,
            |tmp| {
                model_dir::save_generator(&self.generator, tmp)?;
                model_dir::save_discriminator(&self.discriminator, &tmp.join("discriminator"))?;
                self.data.tokenizer.save(&tmp.join(model_dir::TOKENIZER))?;
                aigen_data::json::write_atomic(
                    &tmp.join(aigen_infer::model::TRAIN_CONFIG),
                    self.state.config_toml.as_bytes(),
                )?;
                let meta = json!({ "global_step": self.state.global_step, "stage": self.state.stage, "best_cider": self.state.best_cider });
                aigen_data::json::write_atomic(
                    &tmp.join(aigen_infer::model::RUN_META),
                    meta.to_string().as_bytes(),
                )?;
                Ok(())
            },
            |tmp| self.run.publish_model(tmp, name),
        )
    }

    /// Writes a complete checkpoint (weights, Adam moments, counters, config).
    pub fn save_checkpoint(&mut self) -> Result<()> {
        self.state.adam_g_step = self.opt_g.step;
        self.state.adam_d_step = self.opt_d.step;
        let name = format!("{}-{:08}", self.state.stage.name(), self.state.step);
        let tmp = self.run.checkpoints().join(format!("{name}.tmp"));
        self.run.stage(
            &tmp,
            |tmp| {
                weights::save(
                    &tmp.join("generator.safetensors"),
                    &weights::named_vars(&self.generator.vs),
                )?;
                weights::save(
                    &tmp.join("discriminator.safetensors"),
                    &weights::named_vars(&self.discriminator.vs),
                )?;
                weights::save(&tmp.join("adam_generator.safetensors"), &self.opt_g.state())?;
                weights::save(
                    &tmp.join("adam_discriminator.safetensors"),
                    &self.opt_d.state(),
                )?;
                let state = serde_json::to_string_pretty(&self.state).expect("state serialises");
                aigen_data::json::write_atomic(&tmp.join("state.json"), state.as_bytes())?;
                crate::run::write_manifest(tmp, &CHECKPOINT_FILES)
            },
            |tmp| self.run.publish_checkpoint(tmp, &name, 2),
        )?;
        Ok(())
    }

    pub(super) fn load_checkpoint(&mut self, dir: &Path) -> Result<()> {
        verify_checkpoint(dir)?;
        let state_path = dir.join("state.json");
        let state: super::TrainState =
            serde_json::from_value(aigen_data::json::read_json(&state_path)?).map_err(|e| {
                TrainError::Checkpoint {
                    path: state_path.clone(),
                    message: e.to_string(),
                }
            })?;
        if state.config_toml != self.state.config_toml {
            let what = match crate::config::first_difference(
                &state.config_toml,
                &self.state.config_toml,
            ) {
                Some((key, was, now)) => format!("key `{key}` was {was} there, is {now} now"),
                None => "compare its state.json `config_toml` with the config given".into(),
            };
            return Err(TrainError::Checkpoint {
                path: dir.to_owned(),
                message: format!(
                    "it was written with another configuration ({what}): resume with the run's own config.toml, or start a new run directory"
                ),
            });
        }
        let (g, d) = optimisers(
            &self.config,
            state.stage,
            &self.generator,
            &self.discriminator,
        );
        self.opt_g = g;
        self.opt_d = d;
        let _guard = tch::no_grad_guard();
        for (file, vs) in [
            ("generator.safetensors", &self.generator.vs),
            ("discriminator.safetensors", &self.discriminator.vs),
        ] {
            weights::load(
                vs,
                &dir.join(file),
                |k| weights::KeyUse::Var(k.to_string()),
                |_| false,
            )?;
        }
        for (file, opt, step) in [
            (
                "adam_generator.safetensors",
                &mut self.opt_g,
                state.adam_g_step,
            ),
            (
                "adam_discriminator.safetensors",
                &mut self.opt_d,
                state.adam_d_step,
            ),
        ] {
            let path = dir.join(file);
            opt.load_state(&path, step, &weights::read_all(&path, self.device)?)?;
        }
        self.run.truncate_log_after(state.global_step)?;
        self.state = state;
        Ok(())
    }
}
