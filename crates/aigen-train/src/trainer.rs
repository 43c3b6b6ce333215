//! AIGeN's training, stage by stage (paper §3.3):
//!
//! 1. MLE: teacher-forced masked cross-entropy on the instruction tokens, Adam, warm-up and
//!    decay, gradient clipping; every `eval.every` steps the validation split is greedy-decoded
//!    and scored, and the best model by CIDEr-D is kept (optionally stopping early).
//! 2. Adversarial, from the best MLE weights: per step, a discriminator update on real and
//!    detached generated instructions, `L_D = -log(1 - D(G(x), x)) - log D(I_R, x)`, and (after
//!    the discriminator warm-up, every `d_steps_per_g_step` steps) a generator update through a
//!    Gumbel-softmax rollout, `L_G = -log D(G(x), x) + lambda * CE`.
//!
//! Everything random is a pure function of `(seed, stage, step)`: the batch (a per-epoch
//! permutation), dropout (libtorch reseeded per step), and the Gumbel noise (a ChaCha stream per
//! step). With the checkpointed weights, Adam moments and counters this makes N steps equal to
//! k steps + resume + N-k steps, bit for bit on the CPU.

use crate::config::TrainConfig;
use crate::dataset::{self, EvalItem, Example, TrainingData};
use crate::error::{Result, TrainError};
use crate::optim::{learning_rate, Adam};
use crate::run::RunDir;
use aigen_metrics::evaluate::{evaluate, Metric, Options, Outcome};
use aigen_metrics::protocol::MatchedSet;
use aigen_model::batch::{PrefixBatch, TextBatch, TrajectoryInput};
use aigen_model::config::{BertConfig, Gpt2Config};
use aigen_model::decode::DecodeOptions;
use aigen_model::discriminator::{Discriminator, DiscriminatorConfig, Instruction};
use aigen_model::generator::{Generator, GeneratorConfig};
use aigen_model::gumbel::{hard_tokens, uniform_noise, GumbelSoftmax};
use aigen_model::model_dir;
use aigen_model::prefix::PrefixConfig;
use aigen_model::tokenize::TextTokenizer;
use aigen_model::weights;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;
use tch::{Device, Kind, Reduction, Tensor};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    Mle,
    Adversarial,
    Done,
}

impl Stage {
    fn tag(self) -> u64 {
        match self {
            Stage::Mle => 1,
            Stage::Adversarial => 2,
            Stage::Done => 3,
        }
    }
}

/// The counters a checkpoint holds besides tensors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    pub stage: Stage,
    /// Steps done in the current stage.
    pub step: u64,
    /// Steps done in all stages (the `order` of log lines).
    pub global_step: u64,
    /// Best validation CIDEr-D so far (-1 before the first evaluation).
    pub best_cider: f64,
    pub best_global_step: u64,
    pub evals_since_best: usize,
    pub adam_g_step: i64,
    pub adam_d_step: i64,
    /// The resolved configuration the run was started with.
    pub config_toml: String,
}

/// What the trainer tells its observer (the CLI draws a progress bar from it).
pub enum Event<'a> {
    StageStart {
        stage: Stage,
        total: u64,
        done: u64,
    },
    Step {
        stage: Stage,
        step: u64,
        record: &'a Value,
    },
    Eval {
        stage: Stage,
        step: u64,
        record: &'a Value,
    },
    Message(&'a str),
}

pub trait Observer {
    fn event(&mut self, event: Event);
}

/// An observer that ignores everything (tests, scripts).
pub struct Silent;
impl Observer for Silent {
    fn event(&mut self, _: Event) {}
}

/// Stop after this many global steps (for tests and time-boxed runs); `None` runs to the end.
#[derive(Clone, Copy, Debug, Default)]
pub struct Limits {
    pub stop_at_global_step: Option<u64>,
}

pub struct Trainer {
    pub config: TrainConfig,
    pub data: TrainingData,
    pub generator: Generator,
    pub discriminator: Discriminator,
    pub state: TrainState,
    pub run: RunDir,
    opt_g: Adam,
    opt_d: Adam,
    train_tokens: Vec<String>,
    device: Device,
    perms: HashMap<(u64, u64), Vec<usize>>,
}

/// A 64-bit mix of the run seed and a few counters (splitmix64 steps).
pub fn mix(seed: u64, parts: &[u64]) -> u64 {
    let mut z = seed ^ 0x9E37_79B9_7F4A_7C15;
    for &p in parts {
        z = z
            .wrapping_add(p.wrapping_mul(0xBF58_476D_1CE4_E5B9))
            .wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
    }
    z
}

fn generator_config(c: &TrainConfig, vocab: i64, visual_width: i64, eos: i64) -> GeneratorConfig {
    let g = &c.generator;
    let mut gpt2 = Gpt2Config::sized(vocab, g.positions, g.hidden, g.layers, g.heads);
    gpt2.resid_pdrop = g.dropout;
    gpt2.embd_pdrop = g.dropout;
    gpt2.attn_pdrop = g.dropout;
    GeneratorConfig {
        gpt2,
        prefix: prefix_config(c, visual_width),
        bos_token_id: eos,
        eos_token_id: eos,
    }
}

fn prefix_config(c: &TrainConfig, visual_width: i64) -> PrefixConfig {
    PrefixConfig {
        visual_width: visual_width.max(1),
        use_visual: c.prefix.use_visual,
        use_objects: c.prefix.use_objects,
        use_geometry: c.prefix.use_geometry,
    }
}

fn discriminator_config(
    c: &TrainConfig,
    vocab: i64,
    visual_width: i64,
    bos: i64,
) -> Result<DiscriminatorConfig> {
    let d = &c.discriminator;
    let mut bert = match &d.init_from {
        Some(dir) => {
            let mut b: BertConfig = aigen_model::config::read_json(&dir.join("config.json"))?;
            b.vocab_size = vocab;
            b
        }
        None => BertConfig::sized(vocab, d.hidden, d.layers, d.heads, d.intermediate),
    };
    if d.init_from.is_none() {
        bert.max_position_embeddings = d.positions;
        bert.hidden_dropout_prob = d.dropout;
        bert.attention_probs_dropout_prob = d.dropout;
    }
    Ok(DiscriminatorConfig {
        bert,
        prefix: prefix_config(c, visual_width),
        bos_token_id: bos,
    })
}

/// Masked mean cross-entropy of `logits (B, T, V)` against `targets (B, T)` where `mask` is 1.
pub fn masked_cross_entropy(logits: &Tensor, targets: &Tensor, mask: &Tensor) -> Tensor {
    let v = logits.size()[2];
    let nll = logits.view([-1, v]).cross_entropy_loss::<Tensor>(
        &targets.view([-1]),
        None,
        Reduction::None,
        -100,
        0.0,
    );
    let m = mask.view([-1]).to_kind(Kind::Float);
    (nll * &m).sum(Kind::Float) / m.sum(Kind::Float).clamp_min(1.0)
}

impl Trainer {
    /// Prepares a run in `run_dir`. With `resume`, continues from its newest checkpoint (whose
    /// configuration must equal `config`); without, the directory must hold no checkpoint.
    pub fn new(config: TrainConfig, run_dir: &Path, resume: bool) -> Result<Trainer> {
        if config.threads > 0 {
            tch::set_num_threads(config.threads as i32);
        }
        let run = RunDir::new(run_dir)?;
        let checkpoint = run.latest_checkpoint()?;
        if checkpoint.is_some() && !resume {
            return Err(TrainError::Checkpoint {
                path: run_dir.to_owned(),
                message: "the run directory already holds checkpoints: pass --resume, or use a new directory".into(),
            });
        }
        let config_toml = config.to_toml();
        let tokenizer_path = run.root.join("tokenizer.json");
        let tokenizer = match (&checkpoint, tokenizer_path.exists()) {
            (Some(_), true) => Some(TextTokenizer::from_json(&tokenizer_path)?),
            _ => None,
        };
        let data = dataset::load(&config, tokenizer)?;
        if data.train.is_empty() {
            return Err(TrainError::Dataset(format!(
                "{}: no training examples",
                data.train_file
            )));
        }
        let vocab = data.tokenizer.vocab_size() as i64;
        let eos = data
            .tokenizer
            .token_id(aigen_model::tokenize::GPT2_END_OF_TEXT)
            .ok_or_else(|| {
                TrainError::Dataset("the tokenizer has no <|endoftext|> token".into())
            })?;
        let device = config.tch_device();
        let vw = data.conditioning.visual_width() as i64;
        let rng_guard = aigen_model::torch_rng_lock();
        tch::manual_seed(mix(config.seed, &[0xA11CE]) as i64);
        let generator = Generator::new(&generator_config(&config, vocab, vw, eos), device)?;
        let mut discriminator =
            Discriminator::new(&discriminator_config(&config, vocab, vw, eos)?, device)?;
        if let Some(dir) = &config.discriminator.init_from {
            discriminator.init_from_bert(dir)?;
        }
        drop(rng_guard);
        let m = &config.mle;
        let opt_g = Adam::new(&generator.vs, m.beta1, m.beta2, m.eps, m.weight_decay);
        let opt_d = Adam::new(&discriminator.vs, m.beta1, m.beta2, m.eps, 0.0);
        let train_tokens = aigen_metrics::tokenize::ptb::tokenize_call(&data.train_sentences);
        let state = TrainState {
            stage: Stage::Mle,
            step: 0,
            global_step: 0,
            best_cider: -1.0,
            best_global_step: 0,
            evals_since_best: 0,
            adam_g_step: 0,
            adam_d_step: 0,
            config_toml,
        };
        let mut t = Trainer {
            config,
            data,
            generator,
            discriminator,
            state,
            run,
            opt_g,
            opt_d,
            train_tokens,
            device,
            perms: HashMap::new(),
        };
        match checkpoint {
            Some(dir) => t.load_checkpoint(&dir)?,
            None => {
                t.data.tokenizer.save(&tokenizer_path)?;
                aigen_data::json::write_atomic(
                    &t.run.root.join("config.toml"),
                    t.state.config_toml.as_bytes(),
                )?;
            }
        }
        Ok(t)
    }

    /// Runs the remaining stages.
    pub fn run(&mut self, observer: &mut dyn Observer, limits: Limits) -> Result<()> {
        loop {
            if limits
                .stop_at_global_step
                .is_some_and(|s| self.state.global_step >= s)
            {
                self.save_checkpoint()?;
                return Ok(());
            }
            match self.state.stage {
                Stage::Mle => self.mle(observer, limits)?,
                Stage::Adversarial => self.adversarial(observer, limits)?,
                Stage::Done => return Ok(()),
            }
        }
    }

    fn stop_now(&self, limits: Limits) -> bool {
        limits
            .stop_at_global_step
            .is_some_and(|s| self.state.global_step >= s)
    }

    /// Indices of the batch for `step` of `stage`: a per-epoch permutation of the examples.
    fn batch_indices(&mut self, stage: Stage, step: u64, batch: usize) -> Vec<usize> {
        let n = self.data.train.len();
        let seed = self.config.seed;
        (0..batch as u64)
            .map(|i| {
                let pos = step * batch as u64 + i;
                let epoch = pos / n as u64;
                let perm = self.perms.entry((stage.tag(), epoch)).or_insert_with(|| {
                    let mut p: Vec<usize> = (0..n).collect();
                    p.shuffle(&mut ChaCha8Rng::seed_from_u64(mix(
                        seed,
                        &[stage.tag(), epoch, 0xDA7A],
                    )));
                    p
                });
                perm[(pos % n as u64) as usize]
            })
            .collect()
    }

    fn prefix(
        &self,
        inputs: &[TrajectoryInput],
        config: &PrefixConfig,
    ) -> Result<aigen_model::batch::PrefixTensors> {
        let vocab = self.generator.config.gpt2.vocab_size;
        Ok(PrefixBatch::new(inputs, config, vocab)?.to_device(self.device))
    }

    fn examples(&self, idx: &[usize]) -> Vec<&Example> {
        idx.iter().map(|&i| &self.data.train[i]).collect()
    }

    fn text_batch(&self, ex: &[&Example]) -> Result<TextBatch> {
        let targets: Vec<Vec<i64>> = ex.iter().map(|e| e.target.clone()).collect();
        Ok(TextBatch::new(
            &targets,
            self.generator.config.eos_token_id,
            self.generator.config.gpt2.vocab_size,
            self.config.mle.max_instruction_tokens,
            self.device,
        )?)
    }

    fn check_finite(&self, what: &str, value: f64) -> Result<()> {
        if value.is_finite() {
            return Ok(());
        }
        let checkpoint = self
            .run
            .latest_checkpoint()
            .ok()
            .flatten()
            .unwrap_or_else(|| self.run.checkpoints());
        Err(TrainError::NotFinite {
            stage: format!("{:?}", self.state.stage).to_lowercase(),
            step: self.state.step,
            what: what.into(),
            value,
            checkpoint,
        })
    }

    fn mle(&mut self, observer: &mut dyn Observer, limits: Limits) -> Result<()> {
        let cfg = self.config.mle.clone();
        observer.event(Event::StageStart {
            stage: Stage::Mle,
            total: cfg.steps,
            done: self.state.step,
        });
        let mut timer = Instant::now();
        let mut since = 0u64;
        while self.state.step < cfg.steps {
            if self.stop_now(limits) {
                return Ok(());
            }
            let step = self.state.step;
            let idx = self.batch_indices(Stage::Mle, step, cfg.batch_size);
            let ex: Vec<Example> = self.examples(&idx).into_iter().cloned().collect();
            let refs: Vec<&Example> = ex.iter().collect();
            let inputs: Vec<TrajectoryInput> = ex.iter().map(|e| e.input.clone()).collect();
            let prefix = self.prefix(&inputs, &self.generator.config.prefix.clone())?;
            let text = self.text_batch(&refs)?;
            let _rng = aigen_model::torch_rng_lock();
            tch::manual_seed(mix(self.config.seed, &[Stage::Mle.tag(), step, 0xD0]) as i64);
            self.opt_g.zero_grad();
            let logits = self.generator.teacher_forced_logits(&prefix, &text, true)?;
            let loss = masked_cross_entropy(&logits, &text.targets, &text.mask);
            let loss_value = loss.double_value(&[]);
            self.check_finite("MLE loss", loss_value)?;
            loss.backward();
            let grad_norm = self.opt_g.clip_grad_norm(cfg.grad_clip);
            let lr = learning_rate(
                step,
                cfg.lr,
                cfg.warmup_steps,
                cfg.steps,
                cfg.decay,
                cfg.min_lr_ratio,
            );
            self.opt_g.step(lr);
            self.state.step += 1;
            self.state.global_step += 1;
            since += 1;
            let elapsed = timer.elapsed().as_secs_f64();
            let record = json!({
                "order": self.state.global_step, "stage": "mle", "step": self.state.step,
                "loss": loss_value, "lr": lr, "grad_norm": grad_norm,
                "steps_per_s": if elapsed > 0.0 { since as f64 / elapsed } else { 0.0 },
            });
            if self.state.step.is_multiple_of(10) || self.state.step == cfg.steps {
                self.run.log(&record)?;
                timer = Instant::now();
                since = 0;
            }
            observer.event(Event::Step {
                stage: Stage::Mle,
                step: self.state.step,
                record: &record,
            });
            let last = self.state.step == cfg.steps;
            let mut stop_early = false;
            if self.state.step.is_multiple_of(self.config.eval.every) || last {
                let cider = self.evaluate_and_log(observer)?;
                if cider > self.state.best_cider {
                    self.state.best_cider = cider;
                    self.state.best_global_step = self.state.global_step;
                    self.state.evals_since_best = 0;
                    self.save_model("best")?;
                } else {
                    self.state.evals_since_best += 1;
                    stop_early = cfg.early_stopping_patience > 0
                        && self.state.evals_since_best >= cfg.early_stopping_patience;
                }
            }
            if stop_early {
                observer.event(Event::Message(
                    "early stopping: validation CIDEr stopped improving",
                ));
                self.state.step = cfg.steps;
            }
            if self.state.step == cfg.steps {
                self.enter_adversarial()?;
                self.save_checkpoint()?;
                return Ok(());
            }
            if self
                .state
                .step
                .is_multiple_of(self.config.eval.checkpoint_every)
            {
                self.save_checkpoint()?;
            }
        }
        self.enter_adversarial()?;
        self.save_checkpoint()
    }

    /// Ends MLE: the adversarial stage starts from the best MLE weights with fresh Adam moments.
    fn enter_adversarial(&mut self) -> Result<()> {
        let best = self.run.root.join("best");
        if best.join(model_dir::WEIGHTS).exists() {
            let loaded = model_dir::load_generator(&best, self.device)?;
            let _guard = tch::no_grad_guard();
            self.generator
                .vs
                .copy(&loaded.vs)
                .map_err(TrainError::torch("loading the best MLE weights"))?;
        }
        let (m, a) = (&self.config.mle, &self.config.adversarial);
        self.opt_g = Adam::new(&self.generator.vs, m.beta1, m.beta2, m.eps, m.weight_decay);
        self.opt_d = Adam::new(&self.discriminator.vs, m.beta1, m.beta2, m.eps, 0.0);
        self.state.stage = if a.enabled && a.steps > 0 {
            Stage::Adversarial
        } else {
            Stage::Done
        };
        self.state.step = 0;
        if self.state.stage == Stage::Done {
            self.save_model("final")?;
        }
        Ok(())
    }

    /// A differentiable Gumbel-softmax rollout: `(B, T, V)` relaxed tokens and their mask
    /// (1 up to and including the first EOS of the hard tokens).
    fn rollout(
        &self,
        prefix: &aigen_model::batch::PrefixTensors,
        gumbel: GumbelSoftmax,
        rng: &mut ChaCha8Rng,
        train: bool,
    ) -> Result<(Tensor, Tensor)> {
        let b = prefix.batch();
        let v = self.generator.config.gpt2.vocab_size;
        let eos = self.generator.config.eos_token_id;
        let max = self.config.adversarial.max_rollout_tokens as i64;
        let mut samples: Vec<Tensor> = Vec::new();
        let mut finished = vec![false; b as usize];
        let mut mask_rows: Vec<Vec<i64>> = vec![Vec::new(); b as usize];
        for t in 0..max {
            let mut parts: Vec<Tensor> = samples.iter().map(|s| s.unsqueeze(1)).collect();
            parts.push(Tensor::zeros([b, 1, v], (Kind::Float, self.device)));
            let input = Tensor::cat(&parts, 1);
            let mask = Tensor::ones([b, t + 1], (Kind::Int64, self.device));
            let logits = self.generator.soft_logits(prefix, &input, &mask, train)?;
            let last = logits.select(1, t);
            let u = uniform_noise(&last.size(), rng, &last);
            let y = gumbel.forward_with_noise(&last, &u);
            let hard: Vec<i64> = Vec::try_from(&hard_tokens(&y.unsqueeze(1)).view([-1]))
                .map_err(TrainError::torch("rollout tokens"))?;
            for (row, &tok) in hard.iter().enumerate() {
                mask_rows[row].push(if finished[row] { 0 } else { 1 });
                if tok == eos {
                    finished[row] = true;
                }
            }
            samples.push(y);
            if finished.iter().all(|&f| f) {
                break;
            }
        }
        let probs = Tensor::stack(&samples, 1);
        let flat: Vec<i64> = mask_rows.concat();
        let mask = Tensor::from_slice(&flat)
            .view([b, samples.len() as i64])
            .to_device(self.device);
        Ok((probs, mask))
    }

    fn adversarial(&mut self, observer: &mut dyn Observer, limits: Limits) -> Result<()> {
        let cfg = self.config.adversarial.clone();
        observer.event(Event::StageStart {
            stage: Stage::Adversarial,
            total: cfg.steps,
            done: self.state.step,
        });
        let mut timer = Instant::now();
        while self.state.step < cfg.steps {
            if self.stop_now(limits) {
                return Ok(());
            }
            let step = self.state.step;
            let idx = self.batch_indices(Stage::Adversarial, step, cfg.batch_size);
            let ex: Vec<Example> = self.examples(&idx).into_iter().cloned().collect();
            let refs: Vec<&Example> = ex.iter().collect();
            let inputs: Vec<TrajectoryInput> = ex.iter().map(|e| e.input.clone()).collect();
            let g_prefix = self.prefix(&inputs, &self.generator.config.prefix.clone())?;
            let d_prefix = self.prefix(&inputs, &self.discriminator.config.prefix.clone())?;
            let text = self.text_batch(&refs)?;
            let progress = step as f64 / cfg.steps.max(1) as f64;
            let gumbel = GumbelSoftmax {
                temperature: cfg.gumbel_temperature_start
                    + (cfg.gumbel_temperature_end - cfg.gumbel_temperature_start) * progress,
                straight_through: cfg.straight_through,
            };
            let _rng = aigen_model::torch_rng_lock();
            tch::manual_seed(mix(self.config.seed, &[Stage::Adversarial.tag(), step, 0xD0]) as i64);
            let mut rng = ChaCha8Rng::seed_from_u64(mix(
                self.config.seed,
                &[Stage::Adversarial.tag(), step, 0x6B],
            ));

            // Discriminator: real vs detached fake.
            let (fake, fake_mask) = {
                let _guard = tch::no_grad_guard();
                self.rollout(&g_prefix, gumbel, &mut rng, false)?
            };
            self.opt_d.zero_grad();
            let z_real = self.discriminator.logits(
                &d_prefix,
                Instruction::Ids {
                    ids: &text.targets,
                    mask: &text.mask,
                },
                true,
            )?;
            let z_fake = self.discriminator.logits(
                &d_prefix,
                Instruction::Soft {
                    probs: &fake.detach(),
                    mask: &fake_mask,
                },
                true,
            )?;
            let d_loss =
                (-&z_real).softplus().mean(Kind::Float) + z_fake.softplus().mean(Kind::Float);
            let d_loss_value = d_loss.double_value(&[]);
            self.check_finite("discriminator loss", d_loss_value)?;
            d_loss.backward();
            self.opt_d.clip_grad_norm(cfg.grad_clip);
            self.opt_d.step(cfg.lr_discriminator);
            let d_real = z_real.sigmoid().mean(Kind::Float).double_value(&[]);
            let d_fake = z_fake.sigmoid().mean(Kind::Float).double_value(&[]);

            // Generator: fool D through the relaxed rollout, keep the CE term.
            let g_turn = step >= cfg.discriminator_warmup_steps
                && (step - cfg.discriminator_warmup_steps).is_multiple_of(cfg.d_steps_per_g_step);
            let mut g_record = (Value::Null, Value::Null, Value::Null);
            if g_turn {
                self.opt_g.zero_grad();
                self.opt_d.zero_grad();
                let (probs, mask) = self.rollout(&g_prefix, gumbel, &mut rng, true)?;
                let z = self.discriminator.logits(
                    &d_prefix,
                    Instruction::Soft {
                        probs: &probs,
                        mask: &mask,
                    },
                    false,
                )?;
                let adv = (-&z).softplus().mean(Kind::Float);
                let logits = self
                    .generator
                    .teacher_forced_logits(&g_prefix, &text, true)?;
                let ce = masked_cross_entropy(&logits, &text.targets, &text.mask);
                let g_loss = &adv + &ce * cfg.lambda_ce;
                let g_loss_value = g_loss.double_value(&[]);
                self.check_finite("generator loss", g_loss_value)?;
                g_loss.backward();
                self.opt_g.clip_grad_norm(cfg.grad_clip);
                self.opt_g.step(cfg.lr_generator);
                self.opt_d.zero_grad();
                g_record = (
                    json!(g_loss_value),
                    json!(adv.double_value(&[])),
                    json!(ce.double_value(&[])),
                );
            }
            self.state.step += 1;
            self.state.global_step += 1;
            let elapsed = timer.elapsed().as_secs_f64();
            timer = Instant::now();
            let record = json!({
                "order": self.state.global_step, "stage": "adversarial", "step": self.state.step,
                "d_loss": d_loss_value, "d_real": d_real, "d_fake": d_fake,
                "g_loss": g_record.0, "g_adv": g_record.1, "ce": g_record.2,
                "gumbel_temperature": gumbel.temperature,
                "steps_per_s": if elapsed > 0.0 { 1.0 / elapsed } else { 0.0 },
            });
            self.run.log(&record)?;
            observer.event(Event::Step {
                stage: Stage::Adversarial,
                step: self.state.step,
                record: &record,
            });
            let last = self.state.step == cfg.steps;
            if self.state.step.is_multiple_of(self.config.eval.every) || last {
                let cider = self.evaluate_and_log(observer)?;
                if cider > self.state.best_cider {
                    self.state.best_cider = cider;
                    self.state.best_global_step = self.state.global_step;
                    self.save_model("best")?;
                }
            }
            if last {
                self.state.stage = Stage::Done;
                self.save_model("final")?;
                return self.save_checkpoint();
            }
            if self
                .state
                .step
                .is_multiple_of(self.config.eval.checkpoint_every)
            {
                self.save_checkpoint()?;
            }
        }
        self.state.stage = Stage::Done;
        self.save_model("final")?;
        self.save_checkpoint()
    }

    /// Greedy-decodes validation items and returns their instructions (in item order).
    pub fn decode_items(&self, items: &[EvalItem]) -> Result<Vec<String>> {
        let opts = DecodeOptions {
            no_repeat_ngram: self.config.eval.no_repeat_ngram,
            ..DecodeOptions::greedy(self.config.eval.max_new_tokens)
        };
        let mut out = Vec::with_capacity(items.len());
        for chunk in items.chunks(self.config.eval.batch_size) {
            let inputs: Vec<TrajectoryInput> = chunk.iter().map(|i| i.input.clone()).collect();
            let prefix = self.prefix(&inputs, &self.generator.config.prefix)?;
            let decoded = self.generator.generate(&prefix, &opts)?;
            for tokens in decoded.tokens {
                out.push(self.data.tokenizer.decode(&tokens)?.trim().to_owned());
            }
        }
        Ok(out)
    }

    /// Scores the validation split; logs `val_*` fields and returns CIDEr-D.
    pub fn evaluate_and_log(&mut self, observer: &mut dyn Observer) -> Result<f64> {
        let started = Instant::now();
        let candidates = self.decode_items(&self.data.val)?;
        let set = MatchedSet {
            keys: self.data.val.iter().map(|i| i.key.clone()).collect(),
            candidates: candidates.clone(),
            references: self.data.val.iter().map(|i| i.references.clone()).collect(),
        };
        let mut metrics = vec![Metric::Bleu, Metric::RougeL, Metric::CiderD];
        if self.config.eval.meteor {
            metrics.push(Metric::Meteor);
        }
        let report = evaluate(
            &set,
            &Options {
                metrics,
                meteor_jar: self.config.eval.meteor_jar.clone(),
                spice_jar: None,
                train: Some(self.train_tokens.clone()),
            },
        );
        let mut record = json!({
            "order": self.state.global_step, "event": "eval",
            "stage": format!("{:?}", self.state.stage).to_lowercase(), "step": self.state.step,
            "eval_seconds": started.elapsed().as_secs_f64(),
            "val_div1": report.diversity.div1, "val_div2": report.diversity.div2,
            "val_novel": report.diversity.novel, "val_mean_length": report.diversity.mean_length,
            "samples": candidates.iter().take(3).collect::<Vec<_>>(),
        });
        let mut cider = 0.0;
        for (name, outcome) in &report.metrics {
            if let Outcome::Available { corpus, .. } = outcome {
                record[format!("val_{name}")] = json!(corpus);
                if name == "CIDEr" {
                    cider = *corpus;
                }
            }
        }
        self.run.log(&record)?;
        observer.event(Event::Eval {
            stage: self.state.stage,
            step: self.state.step,
            record: &record,
        });
        Ok(cider)
    }

    /// Writes `<run>/<name>/`: the generator (with tokenizer and config) and `discriminator/`.
    pub fn save_model(&self, name: &str) -> Result<PathBuf> {
        let tmp = self.run.root.join(format!("{name}.tmp"));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(TrainError::io(&tmp))?;
        }
        model_dir::save_generator(&self.generator, &tmp)?;
        model_dir::save_discriminator(&self.discriminator, &tmp.join("discriminator"))?;
        self.data.tokenizer.save(&tmp.join(model_dir::TOKENIZER))?;
        aigen_data::json::write_atomic(
            &tmp.join("train_config.toml"),
            self.state.config_toml.as_bytes(),
        )?;
        let meta = json!({ "global_step": self.state.global_step, "stage": self.state.stage, "best_cider": self.state.best_cider });
        aigen_data::json::write_atomic(&tmp.join("aigen_run.json"), meta.to_string().as_bytes())?;
        self.run.publish_model(&tmp, name)
    }

    /// Writes a complete checkpoint (weights, Adam moments, counters, config).
    pub fn save_checkpoint(&mut self) -> Result<()> {
        self.state.adam_g_step = self.opt_g.step;
        self.state.adam_d_step = self.opt_d.step;
        let name = format!("{:?}-{:08}", self.state.stage, self.state.step).to_lowercase();
        let tmp = self.run.checkpoints().join(format!("{name}.tmp"));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(TrainError::io(&tmp))?;
        }
        std::fs::create_dir_all(&tmp).map_err(TrainError::io(&tmp))?;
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
        self.run.publish_checkpoint(&tmp, &name, 2)?;
        Ok(())
    }

    fn load_checkpoint(&mut self, dir: &Path) -> Result<()> {
        let state_path = dir.join("state.json");
        let state: TrainState = serde_json::from_value(aigen_data::json::read_json(&state_path)?)
            .map_err(|e| TrainError::Checkpoint {
            path: state_path.clone(),
            message: e.to_string(),
        })?;
        if state.config_toml != self.state.config_toml {
            return Err(TrainError::Checkpoint {
                path: dir.to_owned(),
                message: "it was written with another configuration (compare its state.json `config_toml` with the config given)".into(),
            });
        }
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
        let g = weights::read_all(&dir.join("adam_generator.safetensors"), self.device)?;
        self.opt_g.load_state(
            &dir.join("adam_generator.safetensors"),
            state.adam_g_step,
            &g,
        )?;
        let d = weights::read_all(&dir.join("adam_discriminator.safetensors"), self.device)?;
        self.opt_d.load_state(
            &dir.join("adam_discriminator.safetensors"),
            state.adam_d_step,
            &d,
        )?;
        self.run.truncate_log_after(state.global_step)?;
        self.state = state;
        Ok(())
    }
}
