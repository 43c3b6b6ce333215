//! Validation: greedy decoding of the validation split (`aigen_infer::model::decode_inputs`,
//! the decoder `aigen generate` runs), scored by
//! the metrics crate; the record is what the best-model choice and the curves read.

use super::{Observer, Trainer};
use crate::dataset::EvalItem;
use crate::error::Result;
use aigen_data::trainlog::{EvalRecord, LogRecord};
use aigen_metrics::evaluate::{evaluate, Metric, Options, Score};
use aigen_metrics::protocol::MatchedSet;
use aigen_model::batch::TrajectoryInput;
use aigen_model::decode::DecodeOptions;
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
        let record = EvalRecord {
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
        };
        let cider = record.cider.unwrap_or(0.0);
        self.record(observer, LogRecord::Eval(Box::new(record)), true)?;
        Ok(cider)
    }
}
