//! Stage 2: adversarial fine-tuning. One step reads top to bottom: sample the batch, roll the
//! generator out, update the discriminator (within its accuracy band), update the generator
//! (after D's warm-up), then the shared tail (log, evaluation, checkpoint).

use super::losses::{
    bce, discriminator_loss, feature_matching, generator_adversarial_loss, masked_cross_entropy,
    masked_entropy, weighted_mean,
};
use super::rollout::{rollout, Rollout, RolloutOptions};
use super::{seeding, Event, Limits, Observer, Stage, Trainer};
use crate::config::AdversarialConfig;
use crate::error::{Result, TrainError};
use aigen_data::trainlog::{AdversarialStep, LogRecord, LENGTH_BUCKETS};
use aigen_infer::critic::CueSets;
use aigen_model::batch::{PrefixTensors, TextBatch, TrajectoryInput};
use aigen_model::discriminator::{Instruction, Judgement};
use aigen_model::gumbel::GumbelSoftmax;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
use tch::{Kind, Tensor};

/// One step's examples as tensors: reals once per item, fakes `samples_per_item` times.
/// Generator and discriminator read the same prefix (both configured by the trainer's
/// `prefix_config`), so it is built once.
struct AdvBatch {
    /// `B` rows: the reals' trajectories.
    prefix: PrefixTensors,
    /// `B k` rows (item-major) for the rollouts when `samples_per_item > 1`.
    repeated: Option<PrefixTensors>,
    real: TextBatch,
    /// `(B)` float: 0 for reals longer than the rollout cap when `exclude_capped`.
    real_weight: Tensor,
    /// Another trajectory's real instruction per item, with `(B)` weights (0 where the batch
    /// holds no other trajectory).
    mismatched: Option<(TextBatch, Tensor)>,
    real_lengths: Vec<usize>,
    /// `(B, 2, V)` match-cue sets of the reals' trajectories (and `(B k, 2, V)` of the
    /// rollouts' when `samples_per_item > 1`), for a discriminator with `match_cues`.
    cues: Option<Tensor>,
    cues_repeated: Option<Tensor>,
}

impl AdvBatch {
    /// The prefix of the fakes: one row per rollout.
    fn fakes(&self) -> &PrefixTensors {
        self.repeated.as_ref().unwrap_or(&self.prefix)
    }

    fn fake_cues(&self) -> Option<&Tensor> {
        self.cues_repeated.as_ref().or(self.cues.as_ref())
    }
}

/// The trajectory an example's instruction belongs to (`<episode>_<k>` ids share it).
fn episode_of(instr_id: &str) -> &str {
    instr_id.rsplit_once('_').map_or(instr_id, |(e, _)| e)
}

/// For each item, the next item (cyclically) from another episode, if any.
pub(super) fn mismatched_partners(episodes: &[&str]) -> Vec<Option<usize>> {
    let n = episodes.len();
    (0..n)
        .map(|i| {
            (1..n)
                .map(|d| (i + d) % n)
                .find(|&j| episodes[j] != episodes[i])
        })
        .collect()
}

/// Whether the accuracy band asks for another discriminator update after `updates` of them,
/// given the accuracy measured before the next one.
pub(super) fn band_decision(cfg: &AdversarialConfig, accuracy: f64, updates: u64) -> bool {
    let [low, high] = cfg.d_accuracy_band;
    if updates == 0 {
        accuracy <= high
    } else {
        accuracy < low && updates <= cfg.d_extra_updates
    }
}

fn percentile(sorted: &[usize], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i] as f64
}

fn floats(x: &Tensor, what: &str) -> Result<Vec<f64>> {
    Vec::try_from(&x.to_kind(Kind::Double).view([-1])).map_err(TrainError::torch(what))
}

fn mean_of(x: &Tensor) -> f64 {
    x.mean(Kind::Float).double_value(&[])
}

impl Trainer {
    pub(super) fn adversarial(
        &mut self,
        observer: &mut dyn Observer,
        limits: Limits,
    ) -> Result<()> {
        let cfg = self.config.adversarial.clone();
        observer.event(Event::StageStart {
            stage: Stage::Adversarial,
            total: cfg.steps,
            done: self.state.step,
        });
        if !self.state.adversarial_start_evaluated {
            self.evaluate_and_keep_best(observer)?;
            self.state.adversarial_start_evaluated = true;
            self.save_checkpoint()?;
        }
        let eval_every = match cfg.eval_every {
            0 => self.config.eval.every,
            n => n,
        };
        while self.state.step < cfg.steps {
            if self.stop_now(limits) {
                return Ok(());
            }
            let timer = Instant::now();
            let mut record = self.adversarial_step(&cfg)?;
            self.state.step += 1;
            self.state.global_step += 1;
            let elapsed = timer.elapsed().as_secs_f64();
            record.order = self.state.global_step;
            record.step = self.state.step;
            record.steps_per_s = if elapsed > 0.0 { 1.0 / elapsed } else { 0.0 };
            self.record(observer, LogRecord::AdversarialStep(Box::new(record)), true)?;
            let last = self.state.step == cfg.steps;
            self.after_step(observer, eval_every, last)?;
        }
        self.state.stage = Stage::Done;
        self.save_model("final")?;
        self.save_checkpoint()
    }

    fn adversarial_step(&mut self, cfg: &AdversarialConfig) -> Result<AdversarialStep> {
        let step = self.state.step;
        let batch = self.adversarial_batch(cfg, step)?;
        let gumbel = GumbelSoftmax {
            temperature: seeding::gumbel_temperature(cfg, step),
            straight_through: cfg.straight_through,
        };
        let tag = Stage::Adversarial.tag();
        let _rng = aigen_model::torch_rng_lock();
        seeding::seed_dropout(self.config.seed, tag, step);
        let mut rng = seeding::noise_stream(self.config.seed, tag, step);
        let mut record = AdversarialStep {
            stage: Stage::Adversarial.name().into(),
            gumbel_temperature: gumbel.temperature,
            lr_generator: seeding::generator_lr(cfg, self.opt_g.step),
            ..AdversarialStep::default()
        };
        self.discriminator_turn(cfg, &batch, gumbel, &mut rng, &mut record)?;
        let g_turn = step >= cfg.discriminator_warmup_steps
            && (step - cfg.discriminator_warmup_steps).is_multiple_of(cfg.d_steps_per_g_step);
        if g_turn {
            self.generator_turn(cfg, &batch, gumbel, &mut rng, &mut record)?;
        }
        Ok(record)
    }

    fn adversarial_batch(&mut self, cfg: &AdversarialConfig, step: u64) -> Result<AdvBatch> {
        let idx = self.batch_indices(Stage::Adversarial, step, cfg.batch_size);
        let ex = self.examples(&idx);
        let inputs: Vec<TrajectoryInput> = ex.iter().map(|e| e.input.clone()).collect();
        let config = self.generator.config.prefix.clone();
        let repeated = match cfg.samples_per_item {
            1 => None,
            k => {
                let inputs_k: Vec<TrajectoryInput> = inputs
                    .iter()
                    .flat_map(|i| std::iter::repeat_n(i.clone(), k))
                    .collect();
                Some(self.prefix(&inputs_k, &config)?)
            }
        };
        let rows: Vec<CueSets> = ex.iter().map(|e| e.cues.clone()).collect();
        let cues = self.discriminator.cues_for(&rows)?;
        // Each item's rollouts beside its own cue sets.
        let k = cfg.samples_per_item as i64;
        let cues_repeated = cues
            .as_ref()
            .filter(|_| k > 1)
            .map(|c| c.repeat_interleave_self_int(k, Some(0), None));
        let targets: Vec<Vec<i64>> = ex.iter().map(|e| e.target.clone()).collect();
        let real = self.text_batch(&targets)?;
        let real_lengths: Vec<usize> = real.lengths.iter().map(|&l| l as usize).collect();
        let cap = cfg.max_rollout_tokens;
        let real_weight: Vec<f32> = real_lengths
            .iter()
            .map(|&l| {
                if cfg.exclude_capped && l > cap {
                    0.0
                } else {
                    1.0
                }
            })
            .collect();
        let mismatched = if cfg.mismatched_negatives > 0.0 {
            let episodes: Vec<&str> = ex.iter().map(|e| episode_of(&e.instr_id)).collect();
            let partners = mismatched_partners(&episodes);
            let other: Vec<Vec<i64>> = partners
                .iter()
                .enumerate()
                .map(|(i, p)| targets[p.unwrap_or(i)].clone())
                .collect();
            let weight: Vec<f32> = partners.iter().map(|p| p.is_some() as u8 as f32).collect();
            Some((
                self.text_batch(&other)?,
                Tensor::from_slice(&weight).to_device(self.device),
            ))
        } else {
            None
        };
        Ok(AdvBatch {
            prefix: self.prefix(&inputs, &config)?,
            repeated,
            real,
            real_weight: Tensor::from_slice(&real_weight).to_device(self.device),
            mismatched,
            real_lengths,
            cues,
            cues_repeated,
        })
    }

    /// D's judgement of `instruction` against `prefix`, with the rows' cue sets when D reads
    /// match cues.
    fn judge(
        &self,
        prefix: &PrefixTensors,
        instruction: Instruction,
        cues: Option<&Tensor>,
        train: bool,
    ) -> Result<Judgement> {
        Ok(self
            .discriminator
            .judge_with_cues(prefix, instruction, cues, train)?)
    }

    fn rollout_options(
        &self,
        cfg: &AdversarialConfig,
        gumbel: GumbelSoftmax,
        train: bool,
    ) -> RolloutOptions {
        RolloutOptions {
            gumbel,
            temperature: cfg.rollout_temperature,
            max_tokens: cfg.max_rollout_tokens as i64,
            eos: self.generator.config.eos_token_id,
            train,
        }
    }

    /// `(B k)` weights of the fakes: 0 for capped ones when `exclude_capped`.
    fn fake_weight(&self, cfg: &AdversarialConfig, fake: &Rollout) -> Tensor {
        let w: Vec<f32> = fake
            .capped
            .iter()
            .map(|&c| if cfg.exclude_capped && c { 0.0 } else { 1.0 })
            .collect();
        Tensor::from_slice(&w).to_device(self.device)
    }

    /// Discriminator: real (and mismatched) instructions against detached fakes, updated as the
    /// accuracy band says; fills the step's discriminator diagnostics.
    fn discriminator_turn(
        &mut self,
        cfg: &AdversarialConfig,
        batch: &AdvBatch,
        gumbel: GumbelSoftmax,
        rng: &mut ChaCha8Rng,
        record: &mut AdversarialStep,
    ) -> Result<()> {
        let fake = {
            let _guard = tch::no_grad_guard();
            rollout(
                &self.generator,
                batch.fakes(),
                &self.rollout_options(cfg, gumbel, false),
                rng,
            )?
        };
        let w_fake = self.fake_weight(cfg, &fake);
        self.diagnose_fakes(cfg, batch, &fake, record)?;
        let mut updates = 0u64;
        loop {
            self.opt_d.zero_grad();
            let real_ids = Instruction::Ids {
                ids: &batch.real.targets,
                mask: &batch.real.mask,
            };
            let z_real = self
                .judge(&batch.prefix, real_ids, batch.cues.as_ref(), true)?
                .logits;
            let soft = Instruction::Soft {
                probs: &fake.tokens.detach(),
                mask: &fake.mask,
            };
            let z_fake = self
                .judge(batch.fakes(), soft, batch.fake_cues(), true)?
                .logits;
            let mut loss = discriminator_loss(
                cfg.loss,
                &z_real,
                &batch.real_weight,
                &z_fake,
                &w_fake,
                cfg.real_label,
            );
            let mut z_mism = None;
            if let Some((text, w)) = &batch.mismatched {
                let ids = Instruction::Ids {
                    ids: &text.targets,
                    mask: &text.mask,
                };
                let z = self
                    .judge(&batch.prefix, ids, batch.cues.as_ref(), true)?
                    .logits;
                loss += weighted_mean(&bce(&z, 0.0), w) * cfg.mismatched_negatives;
                z_mism = Some(z);
            }
            let correct_real =
                weighted_mean(&z_real.gt(0.0).to_kind(Kind::Float), &batch.real_weight);
            let correct_fake = weighted_mean(&z_fake.lt(0.0).to_kind(Kind::Float), &w_fake);
            let (acc_real, acc_fake) = (
                correct_real.double_value(&[]),
                correct_fake.double_value(&[]),
            );
            let loss_value = loss.double_value(&[]);
            self.check_finite("discriminator loss", loss_value)?;
            if updates == 0 {
                record.d_real = mean_of(&z_real.sigmoid());
                record.d_fake = mean_of(&z_fake.sigmoid());
                record.d_acc_real = acc_real;
                record.d_acc_fake = acc_fake;
                record.d_mismatched = z_mism.as_ref().map(|z| mean_of(&z.sigmoid()));
            }
            record.d_loss = loss_value;
            if !band_decision(cfg, (acc_real + acc_fake) / 2.0, updates) {
                break;
            }
            loss.backward();
            self.opt_d.clip_grad_norm(cfg.grad_clip);
            self.opt_d.step(cfg.lr_discriminator);
            updates += 1;
        }
        self.opt_d.zero_grad();
        record.d_updates = updates;
        Ok(())
    }

    /// What D makes of the fakes apart from the loss: hard ids against the soft vectors fed,
    /// lengths against the reals', D by length, the relaxed samples' confidence.
    fn diagnose_fakes(
        &self,
        cfg: &AdversarialConfig,
        batch: &AdvBatch,
        fake: &Rollout,
        record: &mut AdversarialStep,
    ) -> Result<()> {
        let _guard = tch::no_grad_guard();
        let soft = self
            .judge(
                batch.fakes(),
                Instruction::Soft {
                    probs: &fake.tokens,
                    mask: &fake.mask,
                },
                batch.fake_cues(),
                false,
            )?
            .logits
            .sigmoid();
        // Straight-through fakes are fed as their one-hot rows (to rounding): the hard-id pass
        // would repeat the soft one.
        let hard = if cfg.straight_through {
            soft.shallow_clone()
        } else {
            self.judge(
                batch.fakes(),
                Instruction::Ids {
                    ids: &fake.hard,
                    mask: &fake.mask,
                },
                batch.fake_cues(),
                false,
            )?
            .logits
            .sigmoid()
        };
        record.d_fake_soft = mean_of(&soft);
        record.d_fake_hard = mean_of(&hard);
        let soft = floats(&soft, "D(fake)")?;
        let mut sums = [(0.0f64, 0usize); 4];
        for (&len, &p) in fake.lengths.iter().zip(&soft) {
            let bucket = LENGTH_BUCKETS
                .iter()
                .position(|&edge| len <= edge)
                .unwrap_or(LENGTH_BUCKETS.len());
            sums[bucket].0 += p;
            sums[bucket].1 += 1;
        }
        let by_len: Vec<Option<f64>> = sums
            .iter()
            .map(|&(s, n)| (n > 0).then(|| s / n as f64))
            .collect();
        record.d_fake_len_1 = by_len[0];
        record.d_fake_len_2 = by_len[1];
        record.d_fake_len_3 = by_len[2];
        record.d_fake_len_4 = by_len[3];
        let mut fl = fake.lengths.clone();
        fl.sort_unstable();
        let mut rl = batch.real_lengths.clone();
        rl.sort_unstable();
        (
            record.fake_len_p10,
            record.fake_len_p50,
            record.fake_len_p90,
        ) = (
            percentile(&fl, 0.1),
            percentile(&fl, 0.5),
            percentile(&fl, 0.9),
        );
        (
            record.real_len_p10,
            record.real_len_p50,
            record.real_len_p90,
        ) = (
            percentile(&rl, 0.1),
            percentile(&rl, 0.5),
            percentile(&rl, 0.9),
        );
        let share = |n: usize, of: usize| n as f64 / of.max(1) as f64;
        record.fake_capped = share(fake.capped.iter().filter(|&&c| c).count(), fl.len());
        record.real_over_cap = share(
            rl.iter().filter(|&&l| l > cfg.max_rollout_tokens).count(),
            rl.len(),
        );
        record.fake_max_prob = fake.max_prob;
        record.fake_eos_mass = fake.eos_mass;
        record.entropy_rollout = fake.entropy;
        Ok(())
    }

    /// Generator: fool D through a fresh differentiable rollout, keep the CE term (and feature
    /// matching); the two terms' gradient norms are measured apart.
    fn generator_turn(
        &mut self,
        cfg: &AdversarialConfig,
        batch: &AdvBatch,
        gumbel: GumbelSoftmax,
        rng: &mut ChaCha8Rng,
        record: &mut AdversarialStep,
    ) -> Result<()> {
        self.opt_g.zero_grad();
        self.opt_d.zero_grad();
        let fake = rollout(
            &self.generator,
            batch.fakes(),
            &self.rollout_options(cfg, gumbel, cfg.rollout_dropout),
            rng,
        )?;
        let w_fake = self.fake_weight(cfg, &fake);
        let judged = self.judge(
            batch.fakes(),
            Instruction::Soft {
                probs: &fake.tokens,
                mask: &fake.mask,
            },
            batch.fake_cues(),
            false,
        )?;
        let real = {
            let _guard = tch::no_grad_guard();
            self.judge(
                &batch.prefix,
                Instruction::Ids {
                    ids: &batch.real.targets,
                    mask: &batch.real.mask,
                },
                batch.cues.as_ref(),
                false,
            )?
        };
        let adv_term = generator_adversarial_loss(
            cfg.loss,
            &judged.logits,
            &w_fake,
            &real.logits,
            &batch.real_weight,
        );
        let adv_value = adv_term.double_value(&[]);
        let mut adv = adv_term * cfg.lambda_adv;
        if cfg.feature_matching > 0.0 {
            let fm = feature_matching(&real.pooled, &judged.pooled);
            record.feature_matching = Some(fm.double_value(&[]));
            adv += fm * cfg.feature_matching;
        }
        let logits = self
            .generator
            .teacher_forced_logits(&batch.prefix, &batch.real, true)?;
        let ce = masked_cross_entropy(&logits, &batch.real.targets, &batch.real.mask, 0.0);
        let ce_value = ce.double_value(&[]);
        let g_loss_value = adv.double_value(&[]) + cfg.lambda_ce * ce_value;
        self.check_finite("generator loss", g_loss_value)?;
        adv.backward();
        let after_adv = self.opt_g.grad_snapshot();
        record.grad_norm_adv = Some(self.opt_g.clip_grad_norm(0.0));
        (ce * cfg.lambda_ce).backward();
        record.grad_norm_ce = Some(self.opt_g.grad_norm_since(&after_adv));
        self.opt_g.clip_grad_norm(cfg.grad_clip);
        self.opt_g.step(record.lr_generator);
        self.opt_d.zero_grad();
        record.g_loss = Some(g_loss_value);
        record.g_adv = Some(adv_value);
        record.ce = Some(ce_value);
        record.entropy_teacher = Some(masked_entropy(&logits, &batch.real.mask));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::TrainConfig;

    #[test]
    fn mismatched_partners_come_from_other_episodes() {
        let eps = ["a", "a", "b", "c", "c"];
        let p = mismatched_partners(&eps);
        assert_eq!(p, [Some(2), Some(2), Some(3), Some(0), Some(0)]);
        for (i, j) in p.iter().enumerate() {
            assert_ne!(eps[i], eps[j.unwrap()]);
        }
        assert_eq!(mismatched_partners(&["x", "x"]), [None, None]);
        assert_eq!(episode_of("1234_2"), "1234");
        assert_eq!(episode_of("5019_41_0"), "5019_41");
        assert_eq!(episode_of("solo"), "solo");
    }

    #[test]
    fn accuracy_band_skips_above_and_repeats_below() {
        let mut a = TrainConfig::preset("demo").unwrap().adversarial;
        // Default band: exactly one update whatever the accuracy.
        for acc in [0.0, 0.5, 1.0] {
            assert!(band_decision(&a, acc, 0));
            assert!(!band_decision(&a, acc, 1));
        }
        a.d_accuracy_band = [0.6, 0.9];
        a.d_extra_updates = 2;
        assert!(!band_decision(&a, 0.95, 0), "skips when D is too good");
        assert!(band_decision(&a, 0.7, 0) && !band_decision(&a, 0.7, 1));
        assert!(band_decision(&a, 0.5, 1) && band_decision(&a, 0.5, 2));
        assert!(!band_decision(&a, 0.5, 3), "at most 1 + d_extra_updates");
    }
}
