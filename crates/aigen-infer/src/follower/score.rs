//! The navigation-grounded score of generated instructions: the follower's SR/SPL given them,
//! beside its SR/SPL given the human instructions of the same paths.

use super::env::NavEnv;
use super::items::{items_from_episodes, TokenLimit};
use super::model::{to_predictions, FollowerModelDir};
use crate::error::{InferError, Result};
use aigen_data::annotations::instr_id;
use aigen_data::{Episode, GraphSet};
use aigen_metrics::nav::{NavEvaluator, NavSummary, ObjectViewpoints};
use serde::Serialize;
use std::collections::HashMap;
use std::path::Path;

/// The navigation-grounded score of one set of generated instructions.
#[derive(Clone, Debug, Serialize)]
pub struct GroundedScore {
    /// The follower given the generated instruction of each path (one per item).
    pub generated: NavSummary,
    /// The follower given the human instructions of the same items.
    pub human: NavSummary,
    /// `generated.success_rate / human.success_rate`.
    pub sr_ratio: f64,
}

/// Scores generated instructions by following them: `generated` maps each episode's reference
/// key (`grouping`) to its instruction; every episode of the split must have one.
#[allow(clippy::too_many_arguments)]
pub fn grounded_score(
    model: &FollowerModelDir,
    env: &NavEnv,
    split: &Path,
    episodes: &[Episode],
    generated: &HashMap<String, String>,
    grouping: aigen_data::annotations::Grouping,
    obj2vps: &ObjectViewpoints,
    graphs: &mut GraphSet,
    batch_size: usize,
) -> Result<GroundedScore> {
    let mut gen_eps = Vec::with_capacity(episodes.len());
    for e in episodes {
        let key = e.reference_key(grouping);
        let text = generated.get(&key).ok_or_else(|| {
            InferError::Input(format!(
                "{} record {}: no generated instruction for key `{key}`",
                split.display(),
                e.item_id
            ))
        })?;
        let mut g = e.clone();
        g.instructions = vec![text.clone()];
        g.instr_ids = vec![instr_id(e.dataset, &e.item_id, e.path_id, e.obj_id, 0)];
        gen_eps.push(g);
    }
    let score = |eps: &[Episode], source: &str, graphs: &mut GraphSet| -> Result<NavSummary> {
        let items = items_from_episodes(
            Path::new(source),
            eps,
            env,
            &model.tokenizer,
            TokenLimit::Cut(model.max_tokens()),
            true,
        )?;
        let paths = model.walk(env, &items, batch_size)?;
        let evaluator = NavEvaluator::new(split, eps, Some(obj2vps))
            .map_err(|e| InferError::Input(e.to_string()))?;
        Ok(evaluator
            .evaluate(Path::new(source), &to_predictions(&paths), graphs)
            .map_err(|e| InferError::Input(e.to_string()))?
            .summary)
    };
    let generated = score(&gen_eps, "<generated instructions>", graphs)?;
    let human = score(episodes, &split.display().to_string(), graphs)?;
    let sr_ratio = if human.success_rate > 0.0 {
        generated.success_rate / human.success_rate
    } else {
        0.0
    };
    Ok(GroundedScore {
        generated,
        human,
        sr_ratio,
    })
}
