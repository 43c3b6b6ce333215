//! The records of a training run's `log.jsonl`, one typed struct per kind of line. The trainer
//! writes them, the CLI's progress bar and `aigen plot` read them, and the report draws their
//! numeric fields; keeping the types here (no tensors) lets all three share one definition, so
//! a renamed field is a compile error instead of a silently empty curve.
//!
//! Every line carries `event` (the kind), `order` (the global step, one axis for both stages),
//! `stage` and `step` (within the stage).

use serde::{Deserialize, Serialize};

/// One line of `log.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum LogRecord {
    MleStep(MleStep),
    AdversarialStep(Box<AdversarialStep>),
    Eval(Box<EvalRecord>),
    FollowerStep(FollowerStep),
    FollowerEval(Box<FollowerEval>),
    CriticStep(CriticStep),
    CriticEval(Box<CriticEval>),
}

impl LogRecord {
    /// Parses a line, also accepting logs written before lines had an `event` tag (steps were
    /// told apart by their `stage`).
    pub fn parse(line: &str) -> Result<LogRecord, serde_json::Error> {
        let mut value: serde_json::Value = serde_json::from_str(line)?;
        if let Some(map) = value.as_object_mut() {
            if !map.contains_key("event") {
                let kind = match map.get("stage").and_then(|s| s.as_str()) {
                    Some("adversarial") => "adversarial_step",
                    _ => "mle_step",
                };
                map.insert("event".into(), kind.into());
            }
        }
        serde_json::from_value(value)
    }

    pub fn order(&self) -> u64 {
        match self {
            LogRecord::MleStep(r) => r.order,
            LogRecord::AdversarialStep(r) => r.order,
            LogRecord::Eval(r) => r.order,
            LogRecord::FollowerStep(r) => r.order,
            LogRecord::FollowerEval(r) => r.order,
            LogRecord::CriticStep(r) => r.order,
            LogRecord::CriticEval(r) => r.order,
        }
    }
}

/// A critic's training step (`aigen critic train`), logged every 10 steps and at the last.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CriticStep {
    pub order: u64,
    pub step: u64,
    /// Binary cross-entropy over the batch (half real, half negative).
    pub loss: f64,
    /// Share of the batch on the right side of 0.5.
    pub accuracy: f64,
    pub lr: f64,
    pub grad_norm: f64,
    pub steps_per_s: f64,
}

/// A critic's evaluation on its validation items: ROC-AUC of real instructions against each
/// kind of negative, and their mean (what selects the best model).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CriticEval {
    pub order: u64,
    pub step: u64,
    pub mean_auc: f64,
    pub auc: std::collections::BTreeMap<String, f64>,
    pub best: bool,
    pub seconds: f64,
}

/// A follower's training step (`aigen follower train`), logged every 10 steps and at the last.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FollowerStep {
    pub order: u64,
    /// `teacher` (teacher forcing) or `student` (the agent's own actions, DAgger-style labels).
    pub stage: String,
    pub step: u64,
    /// `nav_loss + grounding_weight * ground_loss`.
    pub loss: f64,
    /// Mean cross-entropy of the decisions against the next hop of the shortest path.
    pub nav_loss: f64,
    /// Mean cross-entropy of the object choice where the target is visible at the stop.
    pub ground_loss: f64,
    /// Share of decisions equal to the teacher's.
    pub accuracy: f64,
    /// Decisions made in the batch.
    pub decisions: u64,
    /// Share of the batch's items drawn from the generated (augmentation) instructions.
    pub augmented_share: f64,
    pub lr: f64,
    pub grad_norm: f64,
    pub steps_per_s: f64,
}

/// A follower evaluation on one split: navigation metrics of its greedy trajectories
/// (fractions 0-1 and metres, as `aigen nav-eval` reports them).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FollowerEval {
    pub order: u64,
    pub stage: String,
    pub step: u64,
    pub split: String,
    pub items: u64,
    pub sr: f64,
    pub spl: f64,
    pub osr: f64,
    pub tl: f64,
    pub ne: Option<f64>,
    pub rgs: Option<f64>,
    pub rgspl: Option<f64>,
    /// Whether this split chooses the best model, and whether this evaluation is the new best.
    pub selects: bool,
    pub best: bool,
    pub seconds: f64,
}

/// Logged every 10 MLE steps (and at the last).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MleStep {
    pub order: u64,
    pub stage: String,
    pub step: u64,
    pub loss: f64,
    pub lr: f64,
    pub grad_norm: f64,
    pub steps_per_s: f64,
}

/// Upper bounds (inclusive, in tokens with EOS) of the length buckets of
/// [`AdversarialStep::d_fake_len`]; the last bucket is everything longer.
pub const LENGTH_BUCKETS: [usize; 3] = [12, 24, 36];

/// Logged at every adversarial step: the losses, and what the discriminator may be reading
/// (softness, length, confidence) so a collapse can be traced to its cue.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AdversarialStep {
    pub order: u64,
    pub stage: String,
    pub step: u64,
    /// Discriminator loss of the (last) update at this step, or of its evaluation when the
    /// accuracy band skipped the update.
    pub d_loss: f64,
    /// Mean `D` on the real instructions and on the fakes as the generator feeds them.
    pub d_real: f64,
    pub d_fake: f64,
    /// Shares classified correctly (`D > 0.5` for reals, `< 0.5` for fakes).
    pub d_acc_real: f64,
    pub d_acc_fake: f64,
    /// Mean `D` (no dropout) on the fakes as fed, and on the same fakes given as hard ids: a
    /// hard value well above the soft one means D reads softness, not language (with
    /// straight-through rollouts the fed rows are one-hot, and the two are logged equal).
    pub d_fake_soft: f64,
    pub d_fake_hard: f64,
    /// Mean `D` on mismatched pairs (another item's real instruction), when they are used.
    pub d_mismatched: Option<f64>,
    /// Discriminator updates made at this step (0 above the accuracy band, more below it).
    pub d_updates: u64,
    /// Token lengths (EOS included) of the fakes and the reals: 10th, 50th, 90th percentiles.
    pub fake_len_p10: f64,
    pub fake_len_p50: f64,
    pub fake_len_p90: f64,
    pub real_len_p10: f64,
    pub real_len_p50: f64,
    pub real_len_p90: f64,
    /// Share of fakes that reached `max_rollout_tokens` without EOS, and of reals longer than it.
    pub fake_capped: f64,
    pub real_over_cap: f64,
    /// Mean `D(fake)` of the fakes in each length bucket ([`LENGTH_BUCKETS`]); `None` if empty.
    pub d_fake_len_1: Option<f64>,
    pub d_fake_len_2: Option<f64>,
    pub d_fake_len_3: Option<f64>,
    pub d_fake_len_4: Option<f64>,
    /// Mean over generated positions of the relaxed sample's largest probability (1 = one-hot).
    pub fake_max_prob: f64,
    /// Mean EOS probability of the relaxed samples at positions before each fake's end.
    pub fake_eos_mass: f64,
    /// Generator entropy (nats) of the rollout's next-token distributions.
    pub entropy_rollout: f64,
    /// Generator entropy on teacher-forced real positions (generator turns only).
    pub entropy_teacher: Option<f64>,
    /// Generator losses and the gradient norms of their two terms (generator turns only).
    pub g_loss: Option<f64>,
    pub g_adv: Option<f64>,
    pub ce: Option<f64>,
    pub grad_norm_adv: Option<f64>,
    pub grad_norm_ce: Option<f64>,
    pub feature_matching: Option<f64>,
    pub lr_generator: f64,
    pub gumbel_temperature: f64,
    pub steps_per_s: f64,
}

/// A validation evaluation (greedy decoding of the validation split, scored).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EvalRecord {
    pub order: u64,
    pub stage: String,
    pub step: u64,
    pub eval_seconds: f64,
    #[serde(rename = "val_Bleu_1", default)]
    pub bleu_1: Option<f64>,
    #[serde(rename = "val_Bleu_2", default)]
    pub bleu_2: Option<f64>,
    #[serde(rename = "val_Bleu_3", default)]
    pub bleu_3: Option<f64>,
    #[serde(rename = "val_Bleu_4", default)]
    pub bleu_4: Option<f64>,
    #[serde(rename = "val_METEOR", default)]
    pub meteor: Option<f64>,
    #[serde(rename = "val_ROUGE_L", default)]
    pub rouge_l: Option<f64>,
    #[serde(rename = "val_CIDEr", default)]
    pub cider: Option<f64>,
    pub val_div1: f64,
    pub val_div2: f64,
    pub val_novel: Option<f64>,
    pub val_mean_length: f64,
    #[serde(default)]
    pub val_unigrams: Option<usize>,
    #[serde(default)]
    pub val_bigrams: Option<usize>,
    /// The first three validation instructions, for reading progress in the log.
    pub samples: Vec<String>,
    /// Adversarial stage: whether D separates, on the validation items, each item's first
    /// human instruction from the generator's greedy one (ROC-AUC) and from another scan's
    /// instruction, and its mean scores of the three.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_auc_generated: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_auc_mismatched: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_val_real: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_val_generated: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_val_mismatched: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_and_old_lines_parse() {
        let records = [
            LogRecord::MleStep(MleStep {
                order: 10,
                stage: "mle".into(),
                step: 10,
                loss: 2.5,
                ..MleStep::default()
            }),
            LogRecord::AdversarialStep(Box::new(AdversarialStep {
                order: 11,
                stage: "adversarial".into(),
                step: 1,
                d_fake_len_2: Some(0.25),
                ..AdversarialStep::default()
            })),
            LogRecord::Eval(Box::new(EvalRecord {
                order: 11,
                stage: "adversarial".into(),
                cider: Some(0.7),
                ..EvalRecord::default()
            })),
        ];
        for r in &records {
            let line = serde_json::to_string(r).unwrap();
            assert_eq!(&LogRecord::parse(&line).unwrap(), r, "{line}");
        }
        let eval = serde_json::to_value(&records[2]).unwrap();
        assert_eq!(eval["val_CIDEr"], 0.7);
        // A step line from before the `event` tag.
        let old = r#"{"order":3,"stage":"mle","step":3,"loss":1.0,"lr":0.1,"grad_norm":2.0,"steps_per_s":1.0}"#;
        assert!(matches!(LogRecord::parse(old).unwrap(), LogRecord::MleStep(s) if s.loss == 1.0));
        assert!(LogRecord::parse(r#"{"event":"nope","order":1}"#).is_err());
    }
}
