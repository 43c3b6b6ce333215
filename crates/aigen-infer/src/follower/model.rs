//! A trained follower: its model directory, greedy walks, and the R2R results format (what
//! `aigen nav-eval` reads).
//!
//! A model directory holds `aigen_follower.json` (architecture), `model.safetensors`,
//! `tokenizer.json`, `aigen_follower_task.json` (dataset, grounding, images) and the
//! `train_config.toml` it was trained with.

use super::env::{load_graphs, NavEnv};
use super::items::FollowItem;
use super::walk::{rollout, Policy, RolloutOptions};
use crate::error::{InferError, Result};
use crate::model::{RUN_META, TRAIN_CONFIG};
pub use crate::task::FollowerTask;
use aigen_data::objects::ObjectTable;
use aigen_data::{InstrId, ViewpointId};
use aigen_metrics::nav::{Prediction, TrajectoryIndex};
use aigen_model::follower::{Follower, FOLLOWER_CONFIG};
use aigen_model::tokenize::TextTokenizer;
use serde_json::{json, Value};
use std::collections::BTreeSet;
use std::path::Path;
use tch::Device;

pub const TASK_FILE: &str = "aigen_follower_task.json";

/// A loaded follower directory.
pub struct FollowerModelDir {
    pub follower: Follower,
    pub tokenizer: TextTokenizer,
    pub task: FollowerTask,
}

impl FollowerModelDir {
    /// Greedy walks of `items` with this model (its grounding head where it has one).
    pub fn walk(
        &self,
        env: &NavEnv,
        items: &[FollowItem],
        batch_size: usize,
    ) -> Result<Vec<PredictedPath>> {
        predict(&self.follower, env, items, batch_size, self.task.grounding)
    }

    pub fn save(
        dir: &Path,
        follower: &Follower,
        tokenizer: &TextTokenizer,
        task: &FollowerTask,
        config_toml: &str,
        step: u64,
    ) -> Result<()> {
        follower.save_dir(dir)?;
        tokenizer.save(&dir.join(aigen_model::model_dir::TOKENIZER))?;
        let task_json = serde_json::to_string_pretty(task).expect("task serialises");
        aigen_data::json::write_atomic(&dir.join(TASK_FILE), task_json.as_bytes())?;
        aigen_data::json::write_atomic(&dir.join(TRAIN_CONFIG), config_toml.as_bytes())?;
        let meta = json!({ "step": step });
        aigen_data::json::write_atomic(&dir.join(RUN_META), meta.to_string().as_bytes())?;
        Ok(())
    }

    /// Loads strictly: the architecture file, every tensor with its shape, finite weights, and
    /// a tokenizer whose vocabulary is the encoder's.
    pub fn load(dir: &Path, device: Device) -> Result<FollowerModelDir> {
        for f in [
            FOLLOWER_CONFIG,
            aigen_model::model_dir::WEIGHTS,
            aigen_model::model_dir::TOKENIZER,
            TASK_FILE,
        ] {
            if !dir.join(f).exists() {
                return Err(InferError::ModelDir {
                    path: dir.to_owned(),
                    message: format!("not a follower model directory: no {f}"),
                });
            }
        }
        let follower = Follower::load_dir(dir, device)?;
        let tokenizer = TextTokenizer::from_json(&dir.join(aigen_model::model_dir::TOKENIZER))?;
        if tokenizer.vocab_size() as i64 != follower.config.encoder.vocab_size {
            return Err(InferError::ModelDir {
                path: dir.to_owned(),
                message: format!(
                    "tokenizer.json has {} entries but the follower's encoder.vocab_size is {}: the tokenizer does not match the model",
                    tokenizer.vocab_size(),
                    follower.config.encoder.vocab_size
                ),
            });
        }
        let task_path = dir.join(TASK_FILE);
        let task: FollowerTask = serde_json::from_value(aigen_data::json::read_json(&task_path)?)
            .map_err(|e| InferError::ModelDir {
            path: task_path,
            message: e.to_string(),
        })?;
        if task.use_images != (follower.config.image_width > 0) {
            return Err(InferError::ModelDir {
                path: dir.to_owned(),
                message: "use_images disagrees with the architecture's image_width".into(),
            });
        }
        Ok(FollowerModelDir {
            follower,
            tokenizer,
            task,
        })
    }

    /// An environment over `scans` with this follower's tokenizer.
    pub fn env(
        &self,
        connectivity: &Path,
        scans: &BTreeSet<String>,
        objects: Option<&ObjectTable>,
        features: Option<Box<dyn aigen_data::features::FeatureStore>>,
    ) -> Result<NavEnv> {
        if self.task.use_images && features.is_none() {
            return Err(InferError::Input(
                "this follower reads image features: give the feature file it was trained with"
                    .into(),
            ));
        }
        let graphs = load_graphs(connectivity, scans)?;
        NavEnv::build(graphs, objects, &self.tokenizer, features)
    }

    pub fn max_tokens(&self) -> usize {
        self.follower.config.encoder.max_position_embeddings as usize
    }
}

/// A greedy walk.
#[derive(Clone, Debug, PartialEq)]
pub struct PredictedPath {
    pub instr_id: String,
    /// `(viewpoint, heading)` from the start to the stop.
    pub trajectory: Vec<(ViewpointId, f64)>,
    pub pred_objid: Option<String>,
}

/// Greedy walks of `items`, in their order, `batch_size` at a time.
pub fn predict(
    follower: &Follower,
    env: &NavEnv,
    items: &[FollowItem],
    batch_size: usize,
    grounding: bool,
) -> Result<Vec<PredictedPath>> {
    let _guard = tch::no_grad_guard();
    let options = RolloutOptions {
        losses: false,
        grounding,
        grounding_weight: 0.0,
        train: false,
    };
    let mut out = Vec::with_capacity(items.len());
    for chunk in items.chunks(batch_size.max(1)) {
        let refs: Vec<&FollowItem> = chunk.iter().collect();
        let walked = rollout(follower, env, &refs, Policy::Greedy, &options)?;
        for (r, it) in chunk.iter().enumerate() {
            let graph = &env.scan(&it.scan, &it.instr_id)?.graph;
            out.push(PredictedPath {
                instr_id: it.instr_id.clone(),
                trajectory: walked.paths[r]
                    .iter()
                    .map(|&(n, h)| (graph.nodes()[n].id.clone(), h))
                    .collect(),
                pred_objid: walked.objects[r].clone(),
            });
        }
    }
    Ok(out)
}

/// The walks as [`Prediction`]s for [`NavEvaluator`].
pub fn to_predictions(paths: &[PredictedPath]) -> Vec<Prediction> {
    paths
        .iter()
        .map(|p| Prediction {
            instr_id: InstrId(p.instr_id.clone()),
            viewpoints: p.trajectory.iter().map(|(v, _)| v.clone()).collect(),
            positions: (0..p.trajectory.len())
                .map(TrajectoryIndex::Point)
                .collect(),
            pred_objid: p.pred_objid.clone(),
        })
        .collect()
}

/// The R2R results format: `[{instr_id, trajectory: [[viewpoint, heading, elevation]], pred_objid}]`
/// (`pred_objid` only when grounding; a number when the id is one, as DUET writes it).
pub fn predictions_json(paths: &[PredictedPath], grounding: bool) -> Value {
    Value::Array(
        paths
            .iter()
            .map(|p| prediction_record(p, grounding))
            .collect(),
    )
}

/// One walk's record of [`predictions_json`].
pub fn prediction_record(p: &PredictedPath, grounding: bool) -> Value {
    let mut rec = json!({
        "instr_id": p.instr_id,
        // Headings to 1e-4 rad: the format carries them for information only, and full
        // doubles would make a split's file several times larger.
        "trajectory": p.trajectory.iter().map(|(v, h)| json!([v.0, (h * 1e4).round() / 1e4, 0.0])).collect::<Vec<_>>(),
    });
    if grounding {
        rec["pred_objid"] = match &p.pred_objid {
            Some(o) => o
                .parse::<u64>()
                .map(Value::from)
                .unwrap_or_else(|_| Value::from(o.as_str())),
            None => Value::Null,
        };
    }
    rec
}
