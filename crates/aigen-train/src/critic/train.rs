//! `aigen critic train`: the discriminator trained alone as a trajectory–instruction critic.
//! Each step draws `batch_size / 2` real instructions of training items and, for each, a
//! negative of a kind drawn by `critic.negatives`; binary cross-entropy, Adam with warm-up and
//! decay. Every `critic.eval_every` steps the validation items (the held-out training scans
//! with `data.selection = "heldout_scans"`) are scored ([`super::eval`]), the model with the
//! best mean ROC-AUC over kinds is kept as `best/`, and a checkpoint is written.
//!
//! Everything random is a function of `(seed, step)`: the items and negatives (a ChaCha stream
//! per step) and dropout (libtorch reseeded per step); with the checkpointed weights, Adam
//! moments and counters, N steps equal k steps + resume + N-k steps bit for bit on the CPU.

use super::data::{critic_data, generated_by_item, CriticData};
use super::eval::{eval_set, report, CriticReport, EvalSet};
use super::negatives::{draw_kind, NegativeKind, NegativePool, PoolIndex};
use crate::config::TrainConfig;
use crate::dataset::{build_tokenizer, clean_instruction, load_sources};
use crate::error::{Result, TrainError};
use crate::optim::{learning_rate, Adam};
use crate::run::RunDir;
use crate::trainer::{discriminator_config, mix, Event, Limits, Observer};
use aigen_data::trainlog::{CriticEval, CriticStep, LogRecord};
use aigen_infer::critic::{Critic, Row};
use aigen_metrics::grounding::Vocabulary;
use aigen_model::discriminator::Discriminator;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::path::Path;
use std::time::Instant;
use tch::{Kind, Tensor};

/// The stage tag of the critic's random streams.
const STAGE: u64 = 0xC417;
/// The critic's weights in a checkpoint (beside `adam.safetensors` and `state.json`).
const CRITIC_WEIGHTS: &str = "critic.safetensors";
/// Rows per forward pass when evaluating.
const EVAL_BATCH: usize = 64;

impl crate::run::CheckpointState for CriticState {
    fn config_toml(&self) -> &str {
        &self.config_toml
    }
    fn adam_step(&self) -> i64 {
        self.adam_step
    }
}

/// The counters a checkpoint holds besides tensors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CriticState {
    pub step: u64,
    /// Best validation mean AUC so far (-1 before the first evaluation).
    pub best_mean_auc: f64,
    pub best_step: u64,
    pub adam_step: i64,
    pub config_toml: String,
}

pub struct CriticTrainer {
    pub critic: Critic,
    pub config: TrainConfig,
    train: CriticData,
    val: CriticData,
    vocab: Vocabulary,
    train_index: PoolIndex,
    val_set: EvalSet,
    weights: BTreeMap<NegativeKind, f64>,
    opt: Adam,
    run: RunDir,
    pub state: CriticState,
}

/// The kinds `critic.negatives` weighs above 0 (generated ones only with their files).
fn kind_weights(config: &TrainConfig, has_generated: bool) -> BTreeMap<NegativeKind, f64> {
    config
        .critic
        .negatives
        .iter()
        .filter_map(|(name, &w)| NegativeKind::parse(name).map(|k| (k, w)))
        .filter(|&(k, w)| w > 0.0 && (k != NegativeKind::Generated || has_generated))
        .collect()
}

impl CriticTrainer {
    /// Loads the data and builds the critic; refuses (before creating anything) a directory
    /// with checkpoints unless `resume`, and a resume with another configuration.
    pub fn new(config: TrainConfig, run_dir: &Path, resume: bool) -> Result<CriticTrainer> {
        if config.threads > 0 {
            tch::set_num_threads(config.threads as i32);
        }
        let device = config.tch_device()?;
        let (run, checkpoint) = RunDir::open(run_dir, resume)?;
        let config_toml = config.to_toml();
        let mut sources = load_sources(&config)?;
        let objects = sources.conditioning.objects.as_ref().ok_or_else(|| {
            TrainError::Dataset(
                "the critic needs the object table (REVERIE/BBoxes.json under the data root)"
                    .into(),
            )
        })?;
        let vocab = Vocabulary::from_table(objects);
        // The critic reads coco tokens; its BPE learns from the same form.
        let sentences = aigen_metrics::tokenize::tokenize_call(
            &sources
                .train_eps
                .iter()
                .flat_map(|e| e.instructions.iter().map(|t| clean_instruction(t)))
                .collect::<Vec<_>>(),
        );
        let tokenizer_path = run.root.join("tokenizer.json");
        let tokenizer = if checkpoint.is_some() && tokenizer_path.exists() {
            aigen_model::tokenize::TextTokenizer::from_json(&tokenizer_path)?
        } else {
            build_tokenizer(&config.tokenizer, &sentences, Some(objects))?
        };
        let train = critic_data(
            &mut sources.conditioning,
            Some(&tokenizer),
            &vocab,
            &sources.train_eps,
            &sources.train_file,
        )?;
        let val = critic_data(
            &mut sources.conditioning,
            Some(&tokenizer),
            &vocab,
            &sources.val_eps,
            &sources.val_file,
        )?;
        if train.items.len() < 2 || val.items.is_empty() {
            return Err(TrainError::Dataset(format!(
                "{} training items and {} validation items: the critic needs at least 2 and 1",
                train.items.len(),
                val.items.len()
            )));
        }
        let mut generated = generated_by_item(&config.critic.generated, &[&train, &val])?;
        let val_index = PoolIndex::new(&val.items, generated.pop().unwrap_or_default());
        let train_index = PoolIndex::new(&train.items, generated.pop().unwrap_or_default());
        let weights = kind_weights(&config, train_index.has_generated());
        let mut kinds: Vec<NegativeKind> = NegativeKind::ALL
            .into_iter()
            .filter(|k| *k != NegativeKind::Generated)
            .collect();
        if val_index.has_generated() {
            kinds.push(NegativeKind::Generated);
        }
        let val_set = eval_set(
            &NegativePool::new(&val.items, &vocab, &val_index),
            val.items.len(),
            &kinds,
            config.seed,
        );
        let vocab_size = tokenizer.vocab_size() as i64;
        // The separator between prompt and text: GPT-2's end of text, or BERT's [SEP].
        let bos = [aigen_model::tokenize::GPT2_END_OF_TEXT, "[SEP]"]
            .into_iter()
            .find_map(|t| tokenizer.token_id(t))
            .ok_or_else(|| {
                TrainError::Dataset("the tokenizer has neither <|endoftext|> nor [SEP]".into())
            })?;
        let vw = sources.conditioning.visual_width() as i64;
        let rng_guard = aigen_model::torch_rng_lock();
        tch::manual_seed(mix(config.seed, &[STAGE, 0xA11CE]) as i64);
        let mut discriminator =
            Discriminator::new(&discriminator_config(&config, vocab_size, vw, bos)?, device)?;
        if let (Some(dir), None) = (&config.discriminator.init_from, &checkpoint) {
            // Its word embeddings too when the critic reads that checkpoint's own tokenizer.
            let words = match &config.tokenizer {
                crate::config::TokenizerConfig::Pretrained { path } => {
                    std::fs::read(path).ok() == std::fs::read(dir.join("tokenizer.json")).ok()
                }
                _ => false,
            };
            let report = discriminator.init_from_bert_with(dir, words)?;
            tracing::info!(
                "discriminator.init_from {}: {} tensors loaded{}",
                dir.display(),
                report.loaded,
                if words {
                    " (word embeddings included)"
                } else {
                    ""
                }
            );
        }
        drop(rng_guard);
        let c = &config.critic;
        let opt = Adam::new(
            &discriminator.vs,
            config.mle.beta1,
            config.mle.beta2,
            config.mle.eps,
            c.weight_decay,
        );
        let critic = Critic {
            discriminator,
            tokenizer,
            prefix: config.prefix.clone(),
            max_tokens: config.critic.max_instruction_tokens,
            device,
        };
        let run = run.create()?;
        let mut t = CriticTrainer {
            critic,
            config,
            train,
            val,
            vocab,
            train_index,
            val_set,
            weights,
            opt,
            run,
            state: CriticState {
                step: 0,
                best_mean_auc: -1.0,
                best_step: 0,
                adam_step: 0,
                config_toml,
            },
        };
        match checkpoint {
            Some(dir) => t.load_checkpoint(&dir)?,
            None => {
                t.run.begin(&t.critic.tokenizer, &t.state.config_toml)?;
            }
        }
        Ok(t)
    }

    /// The validation items' report with the current weights.
    pub fn evaluate(&self) -> Result<CriticReport> {
        report(
            Some(&self.critic),
            &self.vocab,
            &self.val,
            &self.val_set,
            EVAL_BATCH,
        )
    }

    /// Trains to `critic.steps` (or `limits`), evaluating and checkpointing on the way.
    pub fn run(&mut self, observer: &mut dyn Observer, limits: Limits) -> Result<()> {
        let total = self.config.critic.steps;
        observer.event(Event::StageStart {
            stage: crate::trainer::Stage::Critic,
            total,
            done: self.state.step,
        });
        let mut started = Instant::now();
        let mut since = 0u64;
        while self.state.step < total {
            if limits
                .stop_at_global_step
                .is_some_and(|s| self.state.step >= s)
            {
                return self.save_checkpoint();
            }
            let (loss, accuracy, lr, grad_norm) = self.step()?;
            self.state.step += 1;
            since += 1;
            let step = self.state.step;
            if step.is_multiple_of(10) || step == total {
                let record = LogRecord::CriticStep(CriticStep {
                    order: step,
                    step,
                    loss,
                    accuracy,
                    lr,
                    grad_norm,
                    steps_per_s: since as f64 / started.elapsed().as_secs_f64().max(1e-9),
                });
                self.run.log(&record)?;
                observer.event(Event::Record(&record));
                started = Instant::now();
                since = 0;
            }
            if step.is_multiple_of(self.config.critic.eval_every) || step == total {
                self.evaluate_and_keep(observer)?;
                self.save_checkpoint()?;
            }
        }
        Ok(())
    }

    /// One optimiser step; returns (loss, accuracy, lr, grad norm).
    fn step(&mut self) -> Result<(f64, f64, f64, f64)> {
        let config = &self.config;
        let c = &config.critic;
        let step = self.state.step;
        let mut rng = ChaCha8Rng::seed_from_u64(mix(config.seed, &[STAGE, step]));
        tch::manual_seed(mix(config.seed, &[STAGE, step, 0xD0]) as i64);
        let pool = NegativePool::new(&self.train.items, &self.vocab, &self.train_index);
        let half = c.batch_size / 2;
        let mut picks: Vec<(usize, String)> = Vec::with_capacity(c.batch_size);
        let mut negatives: Vec<(usize, String)> = Vec::with_capacity(half);
        let mut draws = 0usize;
        while picks.len() < half {
            draws += 1;
            if draws > 1000 * half {
                return Err(TrainError::Dataset(format!(
                    "{}: no negative of the kinds critic.negatives weighs applies to its items (a single scan, no object mentions?)",
                    self.train.file
                )));
            }
            let i = rng.gen_range(0..self.train.items.len());
            let k = rng.gen_range(0..self.train.items[i].instructions.len());
            let mut allowed: HashSet<NegativeKind> = self.weights.keys().copied().collect();
            let negative = loop {
                let Some(kind) = draw_kind(&self.weights, &allowed, &mut rng) else {
                    break None;
                };
                match pool.make(kind, i, k, &mut rng) {
                    Some(text) => break Some(text),
                    None => {
                        allowed.remove(&kind);
                    }
                }
            };
            // No kind applies (a lone item of its scan without mentions): another item.
            let Some(negative) = negative else { continue };
            picks.push((i, pool.text(i, k).to_owned()));
            negatives.push((i, negative));
        }
        picks.extend(negatives);
        let rows: Vec<Row> = picks
            .iter()
            .map(|(i, text)| Row {
                input: &self.train.inputs[*i],
                cues: &self.train.cues[*i],
                text,
            })
            .collect();
        let (logits, _) = self.critic.logits(&rows, true)?;
        let labels: Vec<f32> = (0..picks.len())
            .map(|j| if j < half { 1.0 } else { 0.0 })
            .collect();
        let labels = Tensor::from_slice(&labels).to_device(self.critic.device);
        let loss = logits.binary_cross_entropy_with_logits::<Tensor>(
            &labels,
            None,
            None,
            tch::Reduction::Mean,
        );
        let loss_value = loss.double_value(&[]);
        if !loss_value.is_finite() {
            return Err(TrainError::Dataset(format!(
                "critic step {step}: the loss is not finite ({loss_value}); the last checkpoint is kept in {}",
                self.run.checkpoints().display()
            )));
        }
        let accuracy = logits
            .ge(0.0)
            .to_kind(Kind::Float)
            .eq_tensor(&labels)
            .to_kind(Kind::Float)
            .mean(Kind::Float)
            .double_value(&[]);
        self.opt.zero_grad();
        loss.backward();
        let grad_norm = if c.grad_clip > 0.0 {
            self.opt.clip_grad_norm(c.grad_clip)
        } else {
            self.opt.clip_grad_norm(f64::INFINITY)
        };
        let lr = learning_rate(step, c.lr, c.warmup_steps, c.steps, c.decay, c.min_lr_ratio);
        self.opt.step(lr);
        Ok((loss_value, accuracy, lr, grad_norm))
    }

    fn evaluate_and_keep(&mut self, observer: &mut dyn Observer) -> Result<()> {
        let started = Instant::now();
        let r = self.evaluate()?;
        let mean = r.mean_auc.unwrap_or(0.0);
        let best = mean > self.state.best_mean_auc;
        if best {
            self.state.best_mean_auc = mean;
            self.state.best_step = self.state.step;
            self.save_model("best", &r)?;
        }
        let record = LogRecord::CriticEval(Box::new(CriticEval {
            order: self.state.step,
            step: self.state.step,
            mean_auc: mean,
            auc: r
                .kinds
                .iter()
                .filter_map(|(k, v)| v.auc.map(|a| (k.clone(), a)))
                .collect(),
            best,
            seconds: started.elapsed().as_secs_f64(),
        }));
        self.run.log(&record)?;
        observer.event(Event::Record(&record));
        Ok(())
    }

    /// Writes the critic as a model directory `<run>/<name>/` with its validation report.
    pub fn save_model(&self, name: &str, r: &CriticReport) -> Result<()> {
        let tmp = self.run.root.join(format!("{name}.tmp"));
        let summary = serde_json::json!({
            "step": self.state.step,
            "validation": r,
        });
        self.run.stage(
            &tmp,
            |tmp| Ok(self.critic.save(tmp, &self.state.config_toml, &summary)?),
            |tmp| self.run.publish_model(tmp, name),
        )?;
        Ok(())
    }

    pub fn save_checkpoint(&mut self) -> Result<()> {
        self.state.adam_step = self.opt.step;
        let name = format!("critic-{:08}", self.state.step);
        self.run.save_one_model_checkpoint(
            &name,
            CRITIC_WEIGHTS,
            &self.critic.discriminator.vs,
            &self.opt,
            &self.state,
        )
    }

    fn load_checkpoint(&mut self, dir: &Path) -> Result<()> {
        self.state = self.run.load_one_model_checkpoint(
            dir,
            CRITIC_WEIGHTS,
            &self.critic.discriminator.vs,
            &mut self.opt,
            &self.state.config_toml,
            |s: &CriticState| s.step,
        )?;
        Ok(())
    }

    /// How many validation rows of each kind (for the CLI's summary).
    pub fn validation_rows(&self) -> usize {
        self.val_set.rows.len()
    }
}
