//! Validation: greedy decoding of the validation split (`aigen_infer::model::decode_inputs`,
//! the decoder `aigen generate` runs), scored by
//! the metrics crate; the record is what the best-model choice and the curves read.

use super::{Observer, Stage, Trainer};
use crate::dataset::{in_training_form, EvalItem};
use crate::error::Result;
use crate::error::TrainError;
use aigen_data::trainlog::{EvalRecord, LogRecord};
use aigen_metrics::auc::roc_auc;
use aigen_metrics::evaluate::{evaluate, Metric, Options, Score};
use aigen_metrics::protocol::MatchedSet;
use aigen_model::batch::TrajectoryInput;
use aigen_model::decode::DecodeOptions;
use aigen_model::discriminator::Instruction;
use std::time::Instant;

impl Trainer {
    /// Greedy-decodes validation items and returns their instructions (in item order).
    pub fn decode_items(&self, items: &[EvalItem]) -> Result<Vec<String>> {
        let opts = DecodeOptions {
            no_repeat_ngram: self.config.eval.no_repeat_ngram,
            ..DecodeOptions::greedy(self.config.eval.max_new_tokens)
        };
        let inputs: Vec<TrajectoryInput> = items.iter().map(|i| i.input.clone()).collect();
        let decoded = aigen_infer::model::decode_inputs(
            &self.generator,
            &inputs,
            0,
            &opts,
            self.config.eval.batch_size,
            1,
        )?;
        let mut out = Vec::with_capacity(items.len());
        for item in decoded {
            out.push(self.data.tokenizer.decode(&item.tokens)?.trim().to_owned());
        }
        Ok(out)
    }

    /// Scores the validation split, logs the record and returns CIDEr-D.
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
        let d = &report.diversity;
        let mut record = EvalRecord {
            order: self.state.global_step,
            stage: self.state.stage.name().into(),
            step: self.state.step,
            eval_seconds: started.elapsed().as_secs_f64(),
            bleu_1: report.corpus(Score::Bleu1),
            bleu_2: report.corpus(Score::Bleu2),
            bleu_3: report.corpus(Score::Bleu3),
            bleu_4: report.corpus(Score::Bleu4),
            meteor: report.corpus(Score::Meteor),
            rouge_l: report.corpus(Score::RougeL),
            cider: report.corpus(Score::Cider),
            val_div1: d.div1,
            val_div2: d.div2,
            val_novel: d.novel,
            val_mean_length: d.mean_length,
            val_unigrams: Some(d.distinct_unigrams),
            val_bigrams: Some(d.distinct_bigrams),
            samples: candidates.iter().take(3).cloned().collect(),
            ..EvalRecord::default()
        };
        if self.state.stage == Stage::Adversarial {
            let v = self.judge_validation(&candidates)?;
            record.d_auc_generated = Some(v.auc_generated);
            record.d_auc_mismatched = v.auc_mismatched;
            record.d_val_real = Some(v.real);
            record.d_val_generated = Some(v.generated);
            record.d_val_mismatched = v.mismatched;
        }
        let cider = record.cider.unwrap_or(0.0);
        self.record(observer, LogRecord::Eval(Box::new(record)), true)?;
        Ok(cider)
    }
}

/// What D makes of the validation items (see [`EvalRecord::d_auc_generated`]).
struct DValidation {
    auc_generated: f64,
    auc_mismatched: Option<f64>,
    real: f64,
    generated: f64,
    mismatched: Option<f64>,
}

/// For each item, the next one (cyclically) of another scan, or else of another trajectory.
fn validation_partners(items: &[EvalItem]) -> Vec<Option<usize>> {
    let n = items.len();
    let next = |i: usize, ok: &dyn Fn(&EvalItem) -> bool| {
        (1..n).map(|d| (i + d) % n).find(|&j| ok(&items[j]))
    };
    (0..n)
        .map(|i| {
            next(i, &|o| o.scan != items[i].scan).or_else(|| next(i, &|o| o.key != items[i].key))
        })
        .collect()
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len().max(1) as f64
}

impl Trainer {
    /// D's probabilities for `texts` (in the generator's text form) against `items`' prompts.
    fn judge_texts(&self, items: &[&EvalItem], texts: &[String]) -> Result<Vec<f64>> {
        let _guard = tch::no_grad_guard();
        let cap = self.config.mle.max_instruction_tokens;
        let mut out = Vec::with_capacity(items.len());
        let batch = self.config.eval.batch_size.max(1);
        for (rows, chunk) in items.chunks(batch).zip(texts.chunks(batch)) {
            let mut ids = Vec::with_capacity(chunk.len());
            for t in chunk {
                let mut x = self.data.tokenizer.encode(t)?;
                x.truncate(cap - 1);
                ids.push(x);
            }
            let text = self.text_batch(&ids)?;
            let inputs: Vec<_> = rows.iter().map(|i| i.input.clone()).collect();
            let prefix = self.prefix(&inputs, &self.generator.config.prefix)?;
            let sets: Vec<_> = rows.iter().map(|i| i.cues.clone()).collect();
            let cues = self.discriminator.cues_for(&sets)?;
            let j = self.discriminator.judge_with_cues(
                &prefix,
                Instruction::Ids {
                    ids: &text.targets,
                    mask: &text.mask,
                },
                cues.as_ref(),
                false,
            )?;
            let p = j.logits.sigmoid().to_kind(tch::Kind::Double);
            let p: Vec<f64> = Vec::try_from(&p).map_err(TrainError::torch("D(validation)"))?;
            out.extend(p);
        }
        Ok(out)
    }

    /// Each validation item's first reference (in the training text form) against the
    /// generator's greedy output for it and against its partner's first reference.
    fn judge_validation(&self, candidates: &[String]) -> Result<DValidation> {
        let items = &self.data.val;
        let firsts: Vec<String> = items.iter().map(|i| i.references[0].clone()).collect();
        let firsts = in_training_form(&firsts, self.config.data.text);
        let all: Vec<&EvalItem> = items.iter().collect();
        let real = self.judge_texts(&all, &firsts)?;
        let generated = self.judge_texts(&all, candidates)?;
        let partners = validation_partners(items);
        let (mut with, mut texts, mut real_with) = (Vec::new(), Vec::new(), Vec::new());
        for (i, p) in partners.iter().enumerate() {
            if let Some(j) = *p {
                with.push(&items[i]);
                texts.push(firsts[j].clone());
                real_with.push(real[i]);
            }
        }
        let mismatched = if with.is_empty() {
            None
        } else {
            Some(self.judge_texts(&with, &texts)?)
        };
        let auc = |pos: &[f64], neg: &[f64]| {
            roc_auc(pos, neg).map_err(|e| TrainError::Dataset(format!("D on validation: {e}")))
        };
        Ok(DValidation {
            auc_generated: auc(&real, &generated)?,
            auc_mismatched: mismatched
                .as_ref()
                .map(|m| auc(&real_with, m))
                .transpose()?,
            real: mean(&real),
            generated: mean(&generated),
            mismatched: mismatched.as_deref().map(mean),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partners_prefer_another_scan_then_another_trajectory() {
        let item = |key: &str, scan: &str| EvalItem {
            key: key.into(),
            scan: scan.into(),
            input: Default::default(),
            references: vec![],
            cues: Default::default(),
        };
        let items = [item("a", "s"), item("b", "s"), item("c", "t")];
        assert_eq!(validation_partners(&items), [Some(2), Some(2), Some(0)]);
        let one_scan = [item("a", "s"), item("b", "s"), item("b", "s")];
        assert_eq!(validation_partners(&one_scan), [Some(1), Some(0), Some(0)]);
        assert_eq!(validation_partners(&[item("a", "s")]), [None]);
    }
}
