//! Imitation learning of the follower: `train.teacher_steps` of teacher forcing, then
//! `train.student_steps` of student forcing (DAgger-style labels), Adam with warm-up and decay,
//! greedy evaluation on the validation splits every `eval.every` steps with the metrics of
//! `aigen nav-eval`, the best model by the first split's SPL.
//!
//! Everything random is a function of `(seed, step)`: the batch (per-pool epoch permutations),
//! dropout (libtorch reseeded per step) and the student's sampled actions (a ChaCha stream per
//! step); with the checkpointed weights, Adam moments and counters, N steps equal k steps +
//! resume + N-k steps bit for bit on the CPU.

use super::config::{FollowerEncoder, FollowerTrainConfig};
use super::data::{encoder_config, load_data, FollowerData};
use crate::error::{Result, TrainError};
use crate::optim::{learning_rate, Adam};
use crate::run::RunDir;
use crate::trainer::{mix, Event, Limits, Observer, Stage};
use aigen_data::trainlog::{FollowerEval, FollowerStep, LogRecord};
use aigen_data::{Episode, GraphSet};
use aigen_infer::follower::env::NavEnv;
use aigen_infer::follower::items::FollowItem;
use aigen_infer::follower::model::{predict, to_predictions, FollowerModelDir};
use aigen_infer::follower::walk::{rollout, Policy, RolloutOptions};
use aigen_metrics::nav::{NavEvaluator, NavSummary, ObjectViewpoints};
use aigen_model::follower::{Follower, FollowerConfig};
use aigen_model::tokenize::TextTokenizer;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The counters a checkpoint holds besides tensors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FollowerState {
    pub step: u64,
    /// Best SPL on the first validation split (-1 before any evaluation).
    pub best_spl: f64,
    pub best_step: u64,
    pub evals_since_best: usize,
    pub stopped_early: bool,
    pub adam_step: i64,
    pub config_toml: String,
}

pub struct FollowerTrainer {
    pub config: FollowerTrainConfig,
    pub data: FollowerData,
    pub follower: Follower,
    pub state: FollowerState,
    pub run: RunDir,
    opt: Adam,
    perms: HashMap<(u64, u64), Vec<usize>>,
    window: (Instant, u64),
}

/// The files of a follower checkpoint, each hashed in its manifest.
/// The follower's weights in a checkpoint (beside `adam.safetensors` and `state.json`).
const FOLLOWER_WEIGHTS: &str = "follower.safetensors";

impl crate::run::CheckpointState for FollowerState {
    fn config_toml(&self) -> &str {
        &self.config_toml
    }
    fn adam_step(&self) -> i64 {
        self.adam_step
    }
}

impl FollowerTrainer {
    /// Prepares a run in `run_dir`; with `resume`, continues from its newest checkpoint,
    /// whose configuration must equal `config` (a difference is refused naming the key).
    pub fn new(
        config: FollowerTrainConfig,
        run_dir: &Path,
        resume: bool,
    ) -> Result<FollowerTrainer> {
        if config.threads > 0 {
            tch::set_num_threads(config.threads as i32);
        }
        // Everything that can be refused is checked before the run directory is made (as the
        // speaker's trainer does), so a refused start leaves nothing behind.
        let (run, checkpoint) = RunDir::open(run_dir, resume)?;
        let config_toml = config.to_toml();
        let tokenizer_path = run.root.join("tokenizer.json");
        let tokenizer = match &checkpoint {
            Some(_) if tokenizer_path.exists() => Some(TextTokenizer::from_json(&tokenizer_path)?),
            _ => None,
        };
        let data = load_data(&config, tokenizer)?;
        let model_config = FollowerConfig {
            encoder: encoder_config(&config, data.tokenizer.vocab_size())?,
            hidden: config.model.hidden,
            heads: config.model.heads,
            image_width: if config.model.use_images {
                data.env
                    .features
                    .as_ref()
                    .map(|f| f.dim() as i64)
                    .unwrap_or(0)
            } else {
                0
            },
            max_steps: config.model.max_steps as i64,
            dropout: config.model.dropout,
            lookahead: config.model.lookahead,
        };
        if model_config.encoder.vocab_size < data.tokenizer.vocab_size() as i64 {
            return Err(TrainError::Dataset(format!(
                "the tokenizer has {} entries, the encoder's vocab_size is {}",
                data.tokenizer.vocab_size(),
                model_config.encoder.vocab_size
            )));
        }
        let device = config.tch_device()?;
        let follower = {
            let _rng = aigen_model::torch_rng_lock();
            tch::manual_seed(mix(config.seed, &[0xF011]) as i64);
            let mut f = Follower::new(&model_config, device)?;
            if let FollowerEncoder::Bert { dir } = &config.model.encoder {
                let (enc, _) = aigen_model::hf::BertEncoder::from_hf_dir(dir, device)?;
                f.load_encoder(&enc)?;
            }
            f
        };
        let run = run.create()?;
        let opt = Adam::new(&follower.vs, 0.9, 0.999, 1e-8, config.train.weight_decay);
        let mut t = FollowerTrainer {
            state: FollowerState {
                step: 0,
                best_spl: -1.0,
                best_step: 0,
                evals_since_best: 0,
                stopped_early: false,
                adam_step: 0,
                config_toml,
            },
            config,
            data,
            follower,
            run,
            opt,
            perms: HashMap::new(),
            window: (Instant::now(), 0),
        };
        match checkpoint {
            Some(dir) => t.load_checkpoint(&dir)?,
            None => {
                t.run.begin(&t.data.tokenizer, &t.state.config_toml)?;
            }
        }
        Ok(t)
    }

    /// Trains to the end (or to `limits`' step, leaving a checkpoint to resume from).
    pub fn run(&mut self, observer: &mut dyn Observer, limits: Limits) -> Result<()> {
        let stop_at = limits.stop_at_global_step;
        let total = self.config.total_steps();
        observer.event(Event::StageStart {
            stage: Stage::Follower,
            total,
            done: self.state.step,
        });
        self.window = (Instant::now(), self.state.step);
        while self.state.step < total && !self.state.stopped_early {
            if stop_at.is_some_and(|s| self.state.step >= s) {
                self.save_checkpoint()?;
                return Ok(());
            }
            self.train_step(observer)?;
            self.state.step += 1;
            let step = self.state.step;
            if step.is_multiple_of(self.config.eval.every) || step == total {
                self.evaluate(observer)?;
                self.save_checkpoint()?;
            } else if self.config.train.checkpoint_every > 0
                && step.is_multiple_of(self.config.train.checkpoint_every)
            {
                self.save_checkpoint()?;
            }
        }
        self.save_model("final")?;
        if !self.run.root.join("best").exists() {
            self.save_model("best")?;
        }
        Ok(())
    }

    fn pool_sizes(&self) -> (usize, usize) {
        let b = self.config.train.batch_size;
        let aug = if self.data.generated.is_empty() {
            0
        } else {
            ((self.config.data.augment_ratio * b as f64).round() as usize).min(b)
        };
        (b - aug, aug)
    }

    fn perm(&mut self, pool: u64, epoch: u64, len: usize) -> &Vec<usize> {
        let seed = self.config.seed;
        self.perms.retain(|&(p, e), _| p != pool || e + 1 >= epoch);
        self.perms.entry((pool, epoch)).or_insert_with(|| {
            let mut v: Vec<usize> = (0..len).collect();
            v.shuffle(&mut ChaCha8Rng::seed_from_u64(mix(
                seed,
                &[0xBA7C, pool, epoch],
            )));
            v
        })
    }

    /// The batch of `step`: `(pool, index)` pairs, a pure function of the seed and the step.
    fn draw(&mut self, step: u64) -> Vec<(u64, usize)> {
        let (nh, na) = self.pool_sizes();
        let mut out = Vec::with_capacity(nh + na);
        for (pool, n, len) in [
            (0u64, nh, self.data.human.len()),
            (1, na, self.data.generated.len()),
        ] {
            for i in 0..n {
                let g = step * n as u64 + i as u64;
                let (epoch, pos) = (g / len as u64, (g % len as u64) as usize);
                let idx = self.perm(pool, epoch, len)[pos];
                out.push((pool, idx));
            }
        }
        out
    }

    fn train_step(&mut self, observer: &mut dyn Observer) -> Result<()> {
        let step = self.state.step;
        let cfg = &self.config;
        let teacher = step < cfg.train.teacher_steps;
        let draws = self.draw(step);
        let items: Vec<&FollowItem> = draws
            .iter()
            .map(|&(pool, i)| {
                if pool == 0 {
                    &self.data.human[i]
                } else {
                    &self.data.generated[i]
                }
            })
            .collect();
        let cfg = &self.config;
        let options = RolloutOptions {
            losses: true,
            grounding: self.data.task.grounding,
            grounding_weight: cfg.train.grounding_weight,
            train: true,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(mix(cfg.seed, &[0x5A3D, step]));
        let walked = {
            let _rng = aigen_model::torch_rng_lock();
            tch::manual_seed(mix(cfg.seed, &[0xD0, step]) as i64);
            let policy = if teacher {
                Policy::Teacher
            } else {
                Policy::Student {
                    feedback: cfg.train.feedback,
                    rng: &mut rng,
                    teacher_rows: (cfg.train.student_teacher_share * items.len() as f64).round()
                        as usize,
                }
            };
            let walked = rollout(&self.follower, &self.data.env, &items, policy, &options)?;
            if let Some(loss) = &walked.loss {
                // Every parameter gets a gradient, zero where this batch did not reach it (no
                // grounding term, say): Adam then updates the same set of parameters whether or
                // not the run was resumed, where an undefined gradient would skip one.
                let anchor = self
                    .follower
                    .vs
                    .trainable_variables()
                    .iter()
                    .fold(loss.zeros_like(), |acc, p| {
                        acc + p.sum(tch::Kind::Float) * 0.0
                    });
                let loss = loss + anchor;
                let value = loss.double_value(&[]);
                if !value.is_finite() {
                    return Err(TrainError::NotFinite {
                        stage: "follower".into(),
                        step,
                        what: "loss".into(),
                        value,
                        checkpoint: self.run.checkpoints(),
                    });
                }
                self.opt.zero_grad();
                loss.backward();
            }
            walked
        };
        let grad_norm = self.opt.clip_grad_norm(cfg.train.grad_clip);
        let lr = learning_rate(
            step,
            cfg.train.lr,
            cfg.train.warmup_steps,
            cfg.total_steps(),
            cfg.train.decay,
            cfg.train.min_lr_ratio,
        );
        if walked.loss.is_some() {
            self.opt.step(lr);
        }
        let done = step + 1;
        if done.is_multiple_of(10) || done == cfg.total_steps() {
            let (t0, s0) = self.window;
            let secs = t0.elapsed().as_secs_f64().max(1e-9);
            let record = LogRecord::FollowerStep(FollowerStep {
                order: done,
                stage: if teacher { "teacher" } else { "student" }.into(),
                step: done,
                loss: walked.nav_loss + cfg.train.grounding_weight * walked.ground_loss,
                nav_loss: walked.nav_loss,
                ground_loss: walked.ground_loss,
                accuracy: walked.accuracy,
                decisions: walked.decisions as u64,
                augmented_share: draws.iter().filter(|d| d.0 == 1).count() as f64
                    / draws.len().max(1) as f64,
                lr,
                grad_norm,
                steps_per_s: (done - s0) as f64 / secs,
            });
            self.run.log(&record)?;
            observer.event(Event::Record(&record));
            self.window = (Instant::now(), done);
        }
        Ok(())
    }

    /// Greedy trajectories on every validation split, scored as `aigen nav-eval` scores them.
    pub fn evaluate(&mut self, observer: &mut dyn Observer) -> Result<()> {
        let step = self.state.step;
        for i in 0..self.data.val.len() {
            let t0 = Instant::now();
            let split = &self.data.val[i];
            let summary = score_items(
                &self.follower,
                &self.data.env,
                self.data.task.grounding,
                &split.path,
                &split.episodes,
                &split.items,
                self.config.eval.batch_size,
                &self.data.obj2vps,
                &mut self.data.graphs,
            )?;
            let selects = i == 0;
            let best = selects && summary.spl > self.state.best_spl;
            let name = self.data.val[i].name.clone();
            let record = LogRecord::FollowerEval(Box::new(eval_record(
                step,
                &name,
                &summary,
                selects,
                best,
                t0.elapsed().as_secs_f64(),
            )));
            self.run.log(&record)?;
            observer.event(Event::Record(&record));
            if selects {
                if best {
                    self.state.best_spl = summary.spl;
                    self.state.best_step = step;
                    self.state.evals_since_best = 0;
                    self.save_model("best")?;
                } else {
                    self.state.evals_since_best += 1;
                    let p = self.config.eval.patience;
                    if p > 0 && self.state.evals_since_best >= p {
                        self.state.stopped_early = true;
                        observer.event(Event::Message(&format!(
                            "no better {name} SPL in {p} evaluations: stopping at step {step} (best {:.4} at step {})",
                            self.state.best_spl, self.state.best_step
                        )));
                    }
                }
            }
        }
        Ok(())
    }

    /// Writes `<run>/<name>/`: a model directory for `aigen follower run` and `aigen eval`.
    pub fn save_model(&self, name: &str) -> Result<PathBuf> {
        let tmp = self.run.root.join(format!("{name}.tmp"));
        self.run.stage(
            &tmp,
            |tmp| {
                FollowerModelDir::save(
                    tmp,
                    &self.follower,
                    &self.data.tokenizer,
                    &self.data.task,
                    &self.state.config_toml,
                    self.state.step,
                )
                .map_err(Into::into)
            },
            |tmp| self.run.publish_model(tmp, name),
        )
    }

    pub fn save_checkpoint(&mut self) -> Result<()> {
        self.state.adam_step = self.opt.step;
        let name = format!("follower-{:08}", self.state.step);
        self.run.save_one_model_checkpoint(
            &name,
            FOLLOWER_WEIGHTS,
            &self.follower.vs,
            &self.opt,
            &self.state,
        )
    }

    fn load_checkpoint(&mut self, dir: &Path) -> Result<()> {
        self.state = self.run.load_one_model_checkpoint(
            dir,
            FOLLOWER_WEIGHTS,
            &self.follower.vs,
            &mut self.opt,
            &self.state.config_toml,
            |s: &FollowerState| s.step,
        )?;
        Ok(())
    }
}

fn eval_record(
    step: u64,
    split: &str,
    s: &NavSummary,
    selects: bool,
    best: bool,
    seconds: f64,
) -> FollowerEval {
    // The split's file stem is the record's stage, so each split is its own curve.
    let stage = Path::new(split)
        .file_stem()
        .map_or_else(|| split.to_owned(), |s| s.to_string_lossy().into_owned());
    FollowerEval {
        order: step,
        stage,
        step,
        split: split.to_owned(),
        items: s.items as u64,
        sr: s.success_rate,
        spl: s.spl,
        osr: s.oracle_success_rate,
        tl: s.trajectory_length_m,
        ne: s.navigation_error_m,
        rgs: s.rgs,
        rgspl: s.rgspl,
        selects,
        best,
        seconds,
    }
}

/// Walks `items` greedily and scores the walks against `episodes` (a split).
#[allow(clippy::too_many_arguments)]
pub fn score_items(
    follower: &Follower,
    env: &NavEnv,
    grounding: bool,
    split: &Path,
    episodes: &[Episode],
    items: &[FollowItem],
    batch_size: usize,
    obj2vps: &ObjectViewpoints,
    graphs: &mut GraphSet,
) -> Result<NavSummary> {
    let paths = predict(follower, env, items, batch_size, grounding)?;
    let evaluator = NavEvaluator::new(split, episodes, Some(obj2vps))
        .map_err(|e| TrainError::Dataset(e.to_string()))?;
    let report = evaluator
        .evaluate(
            Path::new("<follower trajectories>"),
            &to_predictions(&paths),
            graphs,
        )
        .map_err(|e| TrainError::Dataset(e.to_string()))?;
    Ok(report.summary)
}
