//! The critic's evaluation: each item's first instruction as the positive, one negative of
//! every kind that applies to it (drawn from a seeded stream per item and kind, so every model
//! is judged on the same pairs), ROC-AUC per kind. Beside the critic, two rules with no
//! learning, the calibration a critic must beat: the share of an instruction's object mentions
//! that name an object the path shows, and whether it names the goal object.

use super::data::CriticData;
use super::negatives::{NegativeKind, NegativePool};
use crate::error::Result;
use crate::trainer::mix;
use aigen_infer::critic::{Critic, Row};
use aigen_metrics::auc::roc_auc;
use aigen_metrics::grounding::Vocabulary;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::BTreeMap;

/// One pair member: an item and a text, `kind` `None` for the real instruction.
#[derive(Clone, Debug)]
pub struct EvalRow {
    pub item: usize,
    pub text: String,
    pub kind: Option<NegativeKind>,
}

/// The fixed evaluation rows of a split.
pub struct EvalSet {
    pub rows: Vec<EvalRow>,
    /// Items a kind did not apply to.
    pub not_applicable: BTreeMap<NegativeKind, usize>,
}

/// Builds the rows: per item its first instruction, then a negative of each kind in `kinds`.
pub fn eval_set(pool: &NegativePool, items: usize, kinds: &[NegativeKind], seed: u64) -> EvalSet {
    let mut rows = Vec::new();
    let mut not_applicable = BTreeMap::new();
    for i in 0..items {
        rows.push(EvalRow {
            item: i,
            text: pool.text(i, 0).to_owned(),
            kind: None,
        });
        for &kind in kinds {
            let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, &[0xC417, i as u64, kind as u64]));
            match pool.make(kind, i, 0, &mut rng) {
                Some(text) => rows.push(EvalRow {
                    item: i,
                    text,
                    kind: Some(kind),
                }),
                None => *not_applicable.entry(kind).or_insert(0) += 1,
            }
        }
    }
    EvalSet {
        rows,
        not_applicable,
    }
}

/// One kind's row of the report.
#[derive(Clone, Debug, Serialize)]
pub struct KindReport {
    pub negatives: usize,
    /// Items the kind did not apply to (no `left`, no mention of the target, ...).
    pub not_applicable: usize,
    /// The critic's ROC-AUC (absent for the rules-only report).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub auc: Option<f64>,
    /// Share of this kind's negatives the critic scores below 0.5.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rejected: Option<f64>,
    /// ROC-AUC of the rule "share of mentions the path shows" (0.5 without mentions).
    pub auc_rule_shown_share: f64,
    /// ROC-AUC of the rule "names the goal object", over the items whose target the boxes
    /// name (REVERIE).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub auc_rule_names_goal: Option<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct CriticReport {
    pub file: String,
    pub positives: usize,
    /// Share of the real instructions the critic scores at 0.5 or above.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub accepted: Option<f64>,
    /// Mean of the critic's AUC over the kinds present.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_auc: Option<f64>,
    pub kinds: BTreeMap<String, KindReport>,
    /// Instructions cut to `critic.max_instruction_tokens`.
    pub cut: usize,
}

/// The two rules' scores of one row.
fn rule_scores(vocab: &Vocabulary, data: &CriticData, row: &EvalRow) -> (f64, Option<f64>) {
    let item = &data.items[row.item];
    let mentions = vocab.mentions(&row.text);
    let shown = if mentions.is_empty() {
        0.5
    } else {
        mentions
            .iter()
            .filter(|m| item.shown.path.contains(&m.head))
            .count() as f64
            / mentions.len() as f64
    };
    let names_goal = item
        .target_head
        .as_ref()
        .map(|t| f64::from(u8::from(mentions.iter().any(|m| &m.head == t))));
    (shown, names_goal)
}

/// Scores `set` with the critic (when given) and the rules.
pub fn report(
    critic: Option<&Critic>,
    vocab: &Vocabulary,
    data: &CriticData,
    set: &EvalSet,
    batch: usize,
) -> Result<CriticReport> {
    let (scores, cut) = match critic {
        Some(c) => {
            let rows: Vec<Row> = set
                .rows
                .iter()
                .map(|r| Row {
                    input: &data.inputs[r.item],
                    cues: &data.cues[r.item],
                    text: &r.text,
                })
                .collect();
            let (s, cut) = c.score(&rows, batch)?;
            (Some(s), cut)
        }
        None => (None, 0),
    };
    let rules: Vec<(f64, Option<f64>)> = set
        .rows
        .iter()
        .map(|r| rule_scores(vocab, data, r))
        .collect();
    let of = |kind: Option<NegativeKind>| -> Vec<usize> {
        (0..set.rows.len())
            .filter(|&j| set.rows[j].kind == kind)
            .collect()
    };
    let all_pos = of(None);
    let take = |idx: &[usize], f: &dyn Fn(usize) -> f64| -> Vec<f64> {
        idx.iter().map(|&j| f(j)).collect()
    };
    let mut kinds = BTreeMap::new();
    let mut aucs = Vec::new();
    for kind in NegativeKind::ALL {
        let neg = of(Some(kind));
        if neg.is_empty() {
            continue;
        }
        // Paired: the real instructions of the items this kind made a negative for.
        let with: std::collections::BTreeSet<usize> =
            neg.iter().map(|&j| set.rows[j].item).collect();
        let pos: Vec<usize> = all_pos
            .iter()
            .copied()
            .filter(|&j| with.contains(&set.rows[j].item))
            .collect();
        let (auc, rejected) = match &scores {
            Some(s) => {
                let a = roc_auc(&take(&pos, &|j| s[j]), &take(&neg, &|j| s[j]))?;
                aucs.push(a);
                let r = neg.iter().filter(|&&j| s[j] < 0.5).count() as f64 / neg.len() as f64;
                (Some(a), Some(r))
            }
            None => (None, None),
        };
        let shown = roc_auc(&take(&pos, &|j| rules[j].0), &take(&neg, &|j| rules[j].0))?;
        // Over the items with a target the boxes name (REVERIE), positives and negatives alike.
        let some = |idx: &[usize]| -> Vec<f64> { idx.iter().filter_map(|&j| rules[j].1).collect() };
        let (p, n) = (some(&pos), some(&neg));
        let names_goal = if p.is_empty() || n.is_empty() {
            None
        } else {
            Some(roc_auc(&p, &n)?)
        };
        kinds.insert(
            kind.name().to_owned(),
            KindReport {
                negatives: neg.len(),
                not_applicable: set.not_applicable.get(&kind).copied().unwrap_or(0),
                auc,
                rejected,
                auc_rule_shown_share: shown,
                auc_rule_names_goal: names_goal,
            },
        );
    }
    let accepted = scores.as_ref().map(|s| {
        all_pos.iter().filter(|&&j| s[j] >= 0.5).count() as f64 / all_pos.len().max(1) as f64
    });
    Ok(CriticReport {
        file: data.file.clone(),
        positives: all_pos.len(),
        accepted,
        mean_auc: (!aucs.is_empty()).then(|| aucs.iter().sum::<f64>() / aucs.len() as f64),
        kinds,
        cut,
    })
}
