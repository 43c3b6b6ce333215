//! AIGeN's training, stage by stage (paper §3.3):
//!
//! 1. MLE ([`mle`]): teacher-forced masked cross-entropy on the instruction tokens, Adam,
//!    warm-up and decay, gradient clipping; every `eval.every` steps the validation split is
//!    greedy-decoded and scored, and the best model by CIDEr-D is kept (optionally stopping
//!    early).
//! 2. Adversarial ([`adversarial`]), from the best MLE weights or `adversarial.init_from`: per
//!    step a Gumbel-softmax rollout ([`rollout`]), a discriminator update on real (and
//!    mismatched) instructions against the detached fakes, and, after the discriminator's
//!    warm-up, a generator update through a fresh rollout, `L_G = adv + lambda * CE`
//!    ([`losses`]). Each step logs what D may be reading ([`aigen_data::trainlog`]).
//!
//! Everything random is a pure function of `(seed, stage, step)` ([`seeding`]): the batch (a
//! per-epoch permutation), dropout (libtorch reseeded per step), and the Gumbel noise (a ChaCha
//! stream per step). With the checkpointed weights, Adam moments and counters
//! ([`checkpoint`]) this makes N steps equal to k steps + resume + N-k steps, bit for bit on the
//! CPU.

mod adversarial;
mod checkpoint;
mod evaluate;
pub mod losses;
mod mle;
mod rollout;
pub mod seeding;

use crate::config::{CopyUnitKey, TrainConfig};
use crate::dataset::{self, Example, TrainingData};
use crate::error::{Result, TrainError};
use crate::optim::Adam;
use crate::run::RunDir;
use aigen_data::trainlog::LogRecord;
use aigen_model::batch::{PrefixBatch, PrefixTensors, TextBatch, TrajectoryInput};
use aigen_model::config::{BertConfig, Gpt2Config};
use aigen_model::copy::CopyUnit;
use aigen_model::discriminator::{Discriminator, DiscriminatorConfig};
use aigen_model::generator::{Generator, GeneratorConfig};
use aigen_model::prefix::PrefixConfig;
use aigen_model::tokenize::TextTokenizer;
pub use checkpoint::verify_checkpoint;
pub use losses::{masked_cross_entropy, mle_update};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
pub use seeding::mix;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;
use tch::Device;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    Mle,
    Adversarial,
    Done,
    /// `aigen critic train` (its own trainer, [`crate::critic`]).
    Critic,
    /// `aigen follower train` (its own trainer, [`crate::follower`]).
    Follower,
}

impl Stage {
    fn tag(self) -> u64 {
        match self {
            Stage::Mle => 1,
            Stage::Adversarial => 2,
            Stage::Done => 3,
            Stage::Critic => 4,
            Stage::Follower => 5,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Stage::Mle => "mle",
            Stage::Adversarial => "adversarial",
            Stage::Done => "done",
            Stage::Critic => "critic",
            Stage::Follower => "follower",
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
    /// Whether the adversarial stage has evaluated its starting point.
    #[serde(default)]
    pub adversarial_start_evaluated: bool,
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
    /// A step or evaluation record, as written to `log.jsonl` (MLE steps: every one, though
    /// the log keeps every tenth).
    Record(&'a LogRecord),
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
    augmenter: crate::augment::Augmenter,
}

/// The generator's configuration: sizes from `[generator]`, or the architecture of the
/// Hugging Face GPT-2 it starts from (`start`); the dropouts are always this run's.
fn generator_config(
    c: &TrainConfig,
    vocab: i64,
    visual_width: i64,
    eos: i64,
    start: Option<&Gpt2Config>,
    tokenizer: &TextTokenizer,
) -> Result<GeneratorConfig> {
    let g = &c.generator;
    let mut gpt2 = match start {
        Some(hf) => hf.clone(),
        None => Gpt2Config::sized(vocab, g.positions, g.hidden, g.layers, g.heads),
    };
    gpt2.resid_pdrop = g.dropout;
    gpt2.embd_pdrop = g.dropout;
    gpt2.attn_pdrop = g.dropout;
    let copy_unit = match g.copy_unit {
        CopyUnitKey::Piece => CopyUnit::Piece,
        CopyUnitKey::Name => CopyUnit::Name {
            separator: tokenizer.name_separator()?,
        },
    };
    Ok(GeneratorConfig {
        gpt2,
        prefix: prefix_config(c, visual_width),
        bos_token_id: eos,
        eos_token_id: eos,
        copy: g.copy,
        copy_unit,
    })
}

pub(crate) fn prefix_config(c: &TrainConfig, visual_width: i64) -> PrefixConfig {
    PrefixConfig {
        visual_width: visual_width.max(1),
        use_visual: c.prefix.use_visual,
        use_objects: c.prefix.use_objects,
        use_geometry: c.prefix.use_geometry,
    }
}

pub(crate) fn discriminator_config(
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
            if let Some(n) = d.init_layers {
                if n > b.num_hidden_layers {
                    return Err(TrainError::Config {
                        path: "<configuration>".into(),
                        key: "discriminator.init_layers".into(),
                        message: format!(
                            "{n}, but {} has {} layers",
                            dir.display(),
                            b.num_hidden_layers
                        ),
                    });
                }
                b.num_hidden_layers = n;
            }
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
        pooling: d.pooling,
        minibatch_features: d.minibatch_features,
        match_cues: d.match_cues,
    })
}

/// `adversarial.critic` must read what this run's generator writes and is prompted with: the
/// same tokenizer, prompt options and prefix layout, EOS as its separator.
fn check_critic(
    dir: &Path,
    config: &TrainConfig,
    critic: &aigen_infer::critic::Critic,
    tokenizer: &TextTokenizer,
    generator: &GeneratorConfig,
    eos: i64,
) -> Result<()> {
    let bad = |message: String| TrainError::Config {
        path: "<configuration>".into(),
        key: "adversarial.critic".into(),
        message: format!("{}: {message}", dir.display()),
    };
    if !critic.tokenizer.same_as(tokenizer) {
        return Err(bad(
            "its tokenizer.json is not this run's tokenizer (train the speaker with tokenizer.kind = \"pretrained\" on it)".into(),
        ));
    }
    if critic.prefix != config.prefix {
        return Err(bad(format!(
            "it was trained on other prompts ([prefix] {:?}, this run's {:?})",
            critic.prefix, config.prefix
        )));
    }
    let d = &critic.discriminator.config;
    if d.prefix != generator.prefix || d.bos_token_id != eos {
        return Err(bad(format!(
            "its prefix layout {:?} / separator {} differ from the generator's {:?} / EOS {eos}",
            d.prefix, d.bos_token_id, generator.prefix
        )));
    }
    Ok(())
}

/// Every training example (prompt + instruction + EOS) and every validation prompt (+
/// `eval.max_new_tokens`) must fit the generator's positions: found here, before the run
/// directory exists, instead of at the first batch or evaluation that holds a long one.
fn check_positions(
    config: &TrainConfig,
    data: &TrainingData,
    prefix: &PrefixConfig,
    vocab: i64,
    positions: usize,
) -> Result<()> {
    let mut prompt_len: HashMap<(usize, usize, usize), usize> = HashMap::new();
    let mut len = |x: &TrajectoryInput| -> Result<usize> {
        let key = (x.geometry.len(), x.object_tokens.len(), x.visual.len());
        if let Some(&n) = prompt_len.get(&key) {
            return Ok(n);
        }
        let n = PrefixBatch::new(std::slice::from_ref(x), prefix, vocab)?.len;
        prompt_len.insert(key, n);
        Ok(n)
    };
    let too_long = |what: String| TrainError::Config {
        path: "<config>".into(),
        key: match config.generator.init_from {
            Some(_) => "generator.init_from (its n_positions)".into(),
            None => "generator.positions".into(),
        },
        message: format!("{positions} positions are too few: {what}"),
    };
    for e in &data.train {
        // The generator reads the prompt, BOS included, and the instruction but not its EOS.
        let need = len(&e.input)? + e.target.len();
        if need > positions {
            return Err(too_long(format!(
                "{} example {} needs {need} (prompt and instruction)",
                data.train_file, e.instr_id
            )));
        }
    }
    for v in &data.val {
        let need = len(&v.input)? + config.eval.max_new_tokens;
        if need > positions {
            return Err(too_long(format!(
                "{} item {} needs {need} (prompt and eval.max_new_tokens)",
                data.val_file, v.key
            )));
        }
    }
    Ok(())
}

impl Trainer {
    /// Prepares a run in `run_dir`. With `resume`, continues from its newest checkpoint (whose
    /// configuration must equal `config`); without, the directory must hold no checkpoint.
    /// With `adversarial.init_from`, the generator and its tokenizer come from that model
    /// directory and the run starts in the adversarial stage.
    pub fn new(config: TrainConfig, run_dir: &Path, resume: bool) -> Result<Trainer> {
        if config.threads > 0 {
            tch::set_num_threads(config.threads as i32);
        }
        // Everything that can be refused is checked before the run directory is made, so a
        // refused start leaves nothing behind that looks like a run.
        let device = config.tch_device()?;
        let critic = match &config.adversarial.critic {
            Some(dir) => Some((dir.clone(), aigen_infer::critic::Critic::load(dir, device)?)),
            None => None,
        };
        let init = checkpoint::InitModel::open(&config)?;
        let (hf_start, hf_tokenizer) = checkpoint::HfStart::open(&config)?.unzip();
        let (run, checkpoint) = RunDir::open(run_dir, resume)?;
        let config_toml = config.to_toml();
        let tokenizer_path = run.root.join("tokenizer.json");
        let tokenizer = match (&checkpoint, tokenizer_path.exists(), &init) {
            (Some(_), true, _) => Some(TextTokenizer::from_json(&tokenizer_path)?),
            (_, _, Some(init)) => Some(init.tokenizer()?),
            _ => hf_tokenizer,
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
        let vw = data.conditioning.visual_width() as i64;
        let rng_guard = aigen_model::torch_rng_lock();
        tch::manual_seed(mix(config.seed, &[0xA11CE]) as i64);
        let gen_config = generator_config(
            &config,
            vocab,
            vw,
            eos,
            hf_start.as_ref().map(|h| &h.gpt2),
            &data.tokenizer,
        )?;
        let mut generator = Generator::new(&gen_config, device)?;
        // A fresh run takes the language model's weights; a resumed one has them in its checkpoint.
        if let (Some(start), None) = (&hf_start, &checkpoint) {
            let report = generator.load_hf_language_model(&start.dir)?;
            tracing::info!(
                "generator.init_from {}: {} tensors loaded ({} known-unused skipped); the prefix starts fresh",
                start.dir.display(),
                report.loaded,
                report.unused.len()
            );
        }
        let discriminator = match critic {
            Some((dir, critic)) => {
                check_critic(&dir, &config, &critic, &data.tokenizer, &gen_config, eos)?;
                critic.discriminator
            }
            None => {
                let mut d =
                    Discriminator::new(&discriminator_config(&config, vocab, vw, eos)?, device)?;
                if let Some(dir) = &config.discriminator.init_from {
                    d.init_from_bert(dir)?;
                }
                d
            }
        };
        drop(rng_guard);
        let positions = generator.config.gpt2.n_positions as usize;
        check_positions(&config, &data, &generator.config.prefix, vocab, positions)?;
        let run = run.create()?;
        let (opt_g, opt_d) =
            checkpoint::optimisers(&config, Stage::Mle, &generator, &discriminator);
        let train_tokens = aigen_metrics::tokenize::ptb::tokenize_call(&data.train_sentences);
        let augmenter = crate::augment::Augmenter::new(
            &data.train,
            config.mle.object_substitution,
            config.mle.object_dropout,
            config.prefix.setting == aigen_infer::conditioning::Setting::KnownGoal,
        );
        let state = TrainState {
            stage: Stage::Mle,
            step: 0,
            global_step: 0,
            best_cider: -1.0,
            best_global_step: 0,
            evals_since_best: 0,
            adam_g_step: 0,
            adam_d_step: 0,
            adversarial_start_evaluated: false,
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
            augmenter,
        };
        match checkpoint {
            Some(dir) => t.load_checkpoint(&dir)?,
            None => {
                t.run.begin(&t.data.tokenizer, &t.state.config_toml)?;
                if let Some(init) = &init {
                    t.start_from(init)?;
                }
            }
        }
        Ok(t)
    }

    /// Runs the remaining stages.
    pub fn run(&mut self, observer: &mut dyn Observer, limits: Limits) -> Result<()> {
        loop {
            if self.stop_now(limits) {
                self.save_checkpoint()?;
                return Ok(());
            }
            match self.state.stage {
                Stage::Mle => self.mle(observer, limits)?,
                Stage::Adversarial => self.adversarial(observer, limits)?,
                Stage::Done | Stage::Critic | Stage::Follower => return Ok(()),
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

    fn prefix(&self, inputs: &[TrajectoryInput], config: &PrefixConfig) -> Result<PrefixTensors> {
        let vocab = self.generator.config.gpt2.vocab_size;
        Ok(PrefixBatch::new(inputs, config, vocab)?.to_device(self.device))
    }

    fn examples(&self, idx: &[usize]) -> Vec<Example> {
        idx.iter().map(|&i| self.data.train[i].clone()).collect()
    }

    /// The MLE batch's examples with `mle.object_substitution` / `mle.object_dropout` applied:
    /// each rewrite drawn from a stream of `(seed, step, position in the batch)` and encoded
    /// again. A rewrite whose instruction no longer fits `mle.max_instruction_tokens` is not
    /// used (the example stays as it is).
    fn mle_examples(&self, idx: &[usize], step: u64) -> Result<Vec<Example>> {
        let mut ex = self.examples(idx);
        if !self.augmenter.is_active() {
            return Ok(ex);
        }
        let tokenizer = &self.data.tokenizer;
        for (k, e) in ex.iter_mut().enumerate() {
            let mut rng = ChaCha8Rng::seed_from_u64(mix(
                self.config.seed,
                &[Stage::Mle.tag(), step, k as u64, 0xA0C],
            ));
            let Some((names, text)) = self.augmenter.rewrite(e, &mut rng) else {
                continue;
            };
            let target = tokenizer.encode(&text)?;
            if target.len() + 1 > self.config.mle.max_instruction_tokens {
                continue;
            }
            let refs: Vec<&str> = names.iter().map(String::as_str).collect();
            e.input.object_tokens = tokenizer.object_tokens(&refs)?;
            e.target = target;
            e.names = names;
            e.text = text;
        }
        Ok(ex)
    }

    fn text_batch(&self, targets: &[Vec<i64>]) -> Result<TextBatch> {
        Ok(TextBatch::new(
            targets,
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
            stage: self.state.stage.name().into(),
            step: self.state.step,
            what: what.into(),
            value,
            checkpoint,
        })
    }

    /// Writes a record to `log.jsonl` (when `keep`) and shows it to the observer.
    fn record(&mut self, observer: &mut dyn Observer, record: LogRecord, keep: bool) -> Result<()> {
        if keep {
            self.run.log(&record)?;
        }
        observer.event(Event::Record(&record));
        Ok(())
    }

    /// The tail every step shares: evaluation when due (keeping the best model by CIDEr-D),
    /// and the periodic checkpoint (the stage's end writes its own).
    fn after_step(
        &mut self,
        observer: &mut dyn Observer,
        eval_every: u64,
        last: bool,
    ) -> Result<()> {
        if self.state.step.is_multiple_of(eval_every) || last {
            self.evaluate_and_keep_best(observer)?;
        }
        if !last
            && self
                .state
                .step
                .is_multiple_of(self.config.eval.checkpoint_every)
        {
            self.save_checkpoint()?;
        }
        Ok(())
    }

    /// Evaluates, and saves `best/` when CIDEr-D improved; returns whether it did.
    fn evaluate_and_keep_best(&mut self, observer: &mut dyn Observer) -> Result<bool> {
        let cider = self.evaluate_and_log(observer)?;
        if cider > self.state.best_cider {
            self.state.best_cider = cider;
            self.state.best_global_step = self.state.global_step;
            self.state.evals_since_best = 0;
            self.save_model("best")?;
            Ok(true)
        } else {
            self.state.evals_since_best += 1;
            Ok(false)
        }
    }
}
