//! Stage 1: teacher-forced maximum likelihood.

use super::{seeding, Event, Limits, Observer, Stage, Trainer};
use crate::error::Result;
use crate::optim::learning_rate;
use crate::trainer::losses::{masked_cross_entropy, masked_unlikelihood, mle_update};
use aigen_data::trainlog::{LogRecord, MleStep};
use aigen_model::batch::TrajectoryInput;
use std::time::Instant;

impl Trainer {
    pub(super) fn mle(&mut self, observer: &mut dyn Observer, limits: Limits) -> Result<()> {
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
            if cfg.early_stopping_patience > 0
                && self.state.evals_since_best >= cfg.early_stopping_patience
            {
                observer.event(Event::Message(
                    "early stopping: validation CIDEr stopped improving",
                ));
                break;
            }
            let step = self.state.step;
            let idx = self.batch_indices(Stage::Mle, step, cfg.batch_size);
            let ex = self.mle_examples(&idx, step)?;
            let inputs: Vec<TrajectoryInput> = ex.iter().map(|e| e.input.clone()).collect();
            let prefix = self.prefix(&inputs, &self.generator.config.prefix.clone())?;
            let targets: Vec<Vec<i64>> = ex.iter().map(|e| e.target.clone()).collect();
            let text = self.text_batch(&targets)?;
            let _rng = aigen_model::torch_rng_lock();
            seeding::seed_dropout(self.config.seed, Stage::Mle.tag(), step);
            self.opt_g.zero_grad();
            let logits = self.generator.teacher_forced_logits(&prefix, &text, true)?;
            let mut loss =
                masked_cross_entropy(&logits, &text.targets, &text.mask, cfg.label_smoothing);
            if cfg.unlikelihood > 0.0 {
                loss += masked_unlikelihood(&logits, &text.targets, &text.mask) * cfg.unlikelihood;
            }
            let loss_value = loss.double_value(&[]);
            self.check_finite("MLE loss", loss_value)?;
            let lr = learning_rate(
                step,
                cfg.lr,
                cfg.warmup_steps,
                cfg.steps,
                cfg.decay,
                cfg.min_lr_ratio,
            );
            let grad_norm = mle_update(&mut self.opt_g, &loss, cfg.grad_clip, lr);
            self.state.step += 1;
            self.state.global_step += 1;
            since += 1;
            let elapsed = timer.elapsed().as_secs_f64();
            let keep = self.state.step.is_multiple_of(10) || self.state.step == cfg.steps;
            let record = LogRecord::MleStep(MleStep {
                order: self.state.global_step,
                stage: Stage::Mle.name().into(),
                step: self.state.step,
                loss: loss_value,
                lr,
                grad_norm,
                steps_per_s: if elapsed > 0.0 {
                    since as f64 / elapsed
                } else {
                    0.0
                },
            });
            self.record(observer, record, keep)?;
            if keep {
                timer = Instant::now();
                since = 0;
            }
            let last = self.state.step == cfg.steps;
            self.after_step(observer, self.config.eval.every, last)?;
        }
        self.enter_adversarial()?;
        self.save_checkpoint()
    }
}
