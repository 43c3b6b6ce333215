//! From annotation records to model inputs: per-step geometry from the navigation graph, object
//! names from the object source, optional visual features, and tokenized instructions.
//!
//! The same [`Conditioning`] turns any trajectory (an annotated episode, a sampled path) into a
//! [`TrajectoryInput`], so training and `aigen generate` see identical prompts.

use crate::config::{DatasetKind, InstructionText, Selection, TokenizerConfig, TrainConfig};
use crate::error::{Result, TrainError};
use aigen_data::annotations::{episodes_from_value, load_episodes, Episode};
use aigen_data::demo::{DemoConfig, DemoWorld};
use aigen_data::features::{open_store, OpenOptions};
use aigen_data::objects::ObjectTable;
pub use aigen_data::prompt::{PromptExplanation, StepExplanation};
use aigen_data::selection;
use aigen_data::{layout, DataRoot, GraphSet};
pub use aigen_infer::conditioning::{Conditioning, TrajectoryRef};
use aigen_infer::critic::{prompt_names_and_cues, CueSets};
use aigen_model::batch::TrajectoryInput;
use aigen_model::tokenize::TextTokenizer;
use std::path::{Path, PathBuf};

/// One teacher-forcing example: a trajectory and one of its instructions.
#[derive(Clone, Debug)]
pub struct Example {
    pub instr_id: String,
    pub input: TrajectoryInput,
    /// Instruction token ids, without EOS.
    pub target: Vec<i64>,
    /// The prompt's object names (prompt order) and the cleaned instruction that `input` and
    /// `target` encode: what object substitution and dropout rewrite.
    pub names: Vec<String>,
    pub text: String,
    /// The prompt's match-cue token sets (what a discriminator with `match_cues` reads beside
    /// the instruction), of the names as loaded: stages that rewrite names do not read them.
    pub cues: CueSets,
}

/// One validation item: a trajectory and all its reference instructions.
#[derive(Clone, Debug)]
pub struct EvalItem {
    pub key: String,
    pub scan: String,
    pub input: TrajectoryInput,
    pub references: Vec<String>,
    pub cues: CueSets,
}

/// The loaded training and validation data.
pub struct TrainingData {
    pub conditioning: Conditioning,
    pub tokenizer: TextTokenizer,
    pub train: Vec<Example>,
    pub val: Vec<EvalItem>,
    /// Raw training instructions (for %novel and the BPE).
    pub train_sentences: Vec<String>,
    pub train_file: String,
    pub val_file: String,
}

pub use aigen_metrics::protocol::clean_instruction;

/// Instructions as the speaker learns them under `data.text`: cleaned, and as coco-caption
/// tokens for `coco`.
pub fn in_training_form(texts: &[String], form: InstructionText) -> Vec<String> {
    let cleaned: Vec<String> = texts.iter().map(|t| clean_instruction(t)).collect();
    match form {
        InstructionText::AsWritten => cleaned,
        InstructionText::Coco => aigen_metrics::tokenize::tokenize_call(&cleaned),
    }
}

fn data_root(config: &TrainConfig) -> Result<PathBuf> {
    root_or_env(config.data.root.as_deref())
}

/// A configuration's `data.root`, else `AIGEN_DATA` (the speaker's and the follower's).
pub(crate) fn root_or_env(root: Option<&Path>) -> Result<PathBuf> {
    root.map(Path::to_owned)
        .or_else(|| std::env::var_os("AIGEN_DATA").map(PathBuf::from))
        .ok_or_else(|| TrainError::Dataset("data.root is not set and AIGEN_DATA is not set".into()))
}

/// What a run reads before any tokenizer exists: the training and validation episodes (the
/// held-out scans already split off), graphs, objects and features (the speaker's and the
/// critic's trainers).
pub struct Sources {
    pub train_eps: Vec<Episode>,
    pub val_eps: Vec<Episode>,
    pub conditioning: Conditioning,
    pub train_file: String,
    pub val_file: String,
}

/// Loads episodes, graphs, objects and features as `config.data` says.
pub fn load_sources(config: &TrainConfig) -> Result<Sources> {
    let (train_eps, val_eps, graphs, objects, train_file, val_file) = match config.data.dataset {
        DatasetKind::Demo => {
            let world = DemoWorld::generate(DemoConfig {
                seed: config.data.demo_seed,
                ..DemoConfig::default()
            });
            let split = |name: &str| -> Result<Vec<Episode>> {
                let v = world.reverie.get(name).ok_or_else(|| {
                    TrainError::Dataset(format!("the demo world has no split `{name}`"))
                })?;
                Ok(episodes_from_value(
                    Path::new(&format!("<demo>/REVERIE_{name}.json")),
                    v,
                )?)
            };
            let train_name = config.data.train.clone().unwrap_or_else(|| "train".into());
            let val_name = config.data.val.clone().unwrap_or_else(|| "val_seen".into());
            (
                split(&train_name)?,
                split(&val_name)?,
                GraphSet::from_graphs("<demo>", world.graphs()),
                Some(world.objects.clone()),
                format!("demo:{train_name}"),
                format!("demo:{val_name}"),
            )
        }
        kind => {
            let root = DataRoot::new(data_root(config)?);
            let dataset = kind.annotations().expect("a file dataset");
            let train_file =
                (config.data.train.clone()).unwrap_or_else(|| layout::split_file(dataset, "train"));
            let val_file = (config.data.val.clone())
                .unwrap_or_else(|| layout::split_file(dataset, "val_seen"));
            let boxes = root.reverie_boxes();
            let objects = if boxes.exists() {
                Some(ObjectTable::load_reverie_merged(&boxes)?)
            } else {
                None
            };
            let val_eps = match config.data.selection {
                Selection::Val => load_episodes(&root.join(&val_file))?,
                Selection::HeldoutScans => Vec::new(),
            };
            (
                load_episodes(&root.join(&train_file))?,
                val_eps,
                GraphSet::new(root.connectivity()),
                objects,
                train_file,
                val_file,
            )
        }
    };
    let (train_eps, val_eps, val_file) = match config.data.selection {
        Selection::Val => (train_eps, val_eps, val_file),
        Selection::HeldoutScans => heldout_scans(config, train_eps, &train_file)?,
    };
    if config.prefix.use_objects && objects.is_none() {
        return Err(TrainError::Dataset(
            "prefix.use_objects needs REVERIE/BBoxes.json under the data root".into(),
        ));
    }
    let features = match &config.data.features {
        Some(p) => Some(open_store(p, &OpenOptions::default())?),
        None => None,
    };
    Ok(Sources {
        train_eps,
        val_eps,
        conditioning: Conditioning {
            graphs,
            objects,
            features,
            options: config.prefix.clone(),
        },
        train_file,
        val_file,
    })
}

/// Loads what [`load_sources`] loads and builds (or reads) the tokenizer: a BPE is trained on
/// the training instructions plus object names.
pub fn load(
    config: &TrainConfig,
    tokenizer_override: Option<TextTokenizer>,
) -> Result<TrainingData> {
    let Sources {
        mut train_eps,
        val_eps,
        mut conditioning,
        train_file,
        val_file,
    } = load_sources(config)?;
    if config.data.text == InstructionText::Coco {
        // The references stay as written: the metrics tokenize them the same way.
        for ep in &mut train_eps {
            ep.instructions = in_training_form(&ep.instructions, config.data.text);
        }
    }
    let train_sentences: Vec<String> = train_eps
        .iter()
        .flat_map(|e| e.instructions.iter().map(|t| clean_instruction(t)))
        .collect();
    if train_sentences.is_empty() {
        return Err(TrainError::Dataset(format!(
            "{train_file}: no training instructions"
        )));
    }
    let tokenizer = match tokenizer_override {
        Some(t) => t,
        None => build_tokenizer(
            &config.tokenizer,
            &train_sentences,
            conditioning.objects.as_ref(),
        )?,
    };
    let train = training_examples(
        &mut conditioning,
        &tokenizer,
        &train_eps,
        &train_file,
        config.mle.max_instruction_tokens,
    )?;
    let mut val = validation_items(&mut conditioning, &tokenizer, &val_eps, &val_file)?;
    if config.data.val_limit > 0 {
        val.truncate(config.data.val_limit);
    }
    if val.is_empty() {
        return Err(TrainError::Dataset(format!(
            "{val_file}: no validation items"
        )));
    }
    Ok(TrainingData {
        conditioning,
        tokenizer,
        train,
        val,
        train_sentences,
        train_file,
        val_file,
    })
}

/// Every training instruction with its trajectory's prompt; an instruction longer than `max`
/// tokens with EOS is an error naming the first ones.
fn training_examples(
    conditioning: &mut Conditioning,
    tokenizer: &TextTokenizer,
    train_eps: &[Episode],
    train_file: &str,
    max: usize,
) -> Result<Vec<Example>> {
    let mut train = Vec::new();
    let mut too_long = Vec::new();
    for ep in train_eps {
        let context = format!("{train_file} record {}", ep.item_id);
        let (input, names, cues) =
            prompt_names_and_cues(conditioning, tokenizer, &episode_ref(ep, &context))?;
        for (k, text) in ep.instructions.iter().enumerate() {
            let text = clean_instruction(text);
            let target = tokenizer.encode(&text)?;
            if target.len() + 1 > max {
                too_long.push(format!("{} ({} tokens)", ep.instr_ids[k], target.len()));
                continue;
            }
            train.push(Example {
                instr_id: ep.instr_ids[k].0.clone(),
                input: input.clone(),
                target,
                names: names.clone(),
                text,
                cues: cues.clone(),
            });
        }
    }
    if !too_long.is_empty() {
        return Err(TrainError::Dataset(format!(
            "{train_file}: {} instructions exceed mle.max_instruction_tokens = {max} with EOS (raise it): {}",
            too_long.len(),
            too_long.iter().take(5).cloned().collect::<Vec<_>>().join(", ")
        )));
    }
    Ok(train)
}

/// The validation items (full paths with instructions) with their prompts.
fn validation_items(
    conditioning: &mut Conditioning,
    tokenizer: &TextTokenizer,
    val_eps: &[Episode],
    val_file: &str,
) -> Result<Vec<EvalItem>> {
    let mut val = Vec::new();
    for ep in val_eps {
        if ep.instructions.is_empty() || ep.is_start_only() {
            return Err(TrainError::Dataset(format!(
                "{val_file} record {}: validation needs full paths and instructions",
                ep.item_id
            )));
        }
        let context = format!("{val_file} record {}", ep.item_id);
        let (input, _, cues) =
            prompt_names_and_cues(conditioning, tokenizer, &episode_ref(ep, &context))?;
        val.push(EvalItem {
            key: ep.reference_key(ep.dataset.default_grouping()),
            scan: ep.scan.0.clone(),
            input,
            references: ep.instructions.clone(),
            cues,
        });
    }
    Ok(val)
}

/// `data.selection = "heldout_scans"`: the training records of the selection scans become the
/// validation items and leave training.
fn heldout_scans(
    config: &TrainConfig,
    train_eps: Vec<Episode>,
    train_file: &str,
) -> Result<(Vec<Episode>, Vec<Episode>, String)> {
    let held: Vec<String> = match config.data.dataset {
        // The demo world's buildings are not Matterport3D scans: the same rule, one building.
        DatasetKind::Demo => {
            selection::selection_rule(train_eps.iter().map(|e| e.scan.0.as_str()), 1)
        }
        _ => selection::SELECTION_SCANS
            .iter()
            .map(|s| s.to_string())
            .collect(),
    };
    let (train, val): (Vec<Episode>, Vec<Episode>) = train_eps
        .into_iter()
        .partition(|e| !held.contains(&e.scan.0));
    if val.is_empty() || train.is_empty() {
        return Err(TrainError::Dataset(format!(
            "data.selection = \"heldout_scans\": {train_file} has {} records in the selection scans ({}) and {} outside them; both must be non-empty",
            val.len(),
            held.join(", "),
            train.len()
        )));
    }
    Ok((
        train,
        val,
        format!("{train_file} [held-out scans {}]", held.join(",")),
    ))
}

pub(crate) fn episode_ref<'a>(ep: &'a Episode, context: &'a str) -> TrajectoryRef<'a> {
    TrajectoryRef {
        context,
        scan: &ep.scan,
        path: &ep.path,
        heading: ep.heading_rad,
        objid: ep.obj_id.map(|o| o.to_string()),
        obj_name: None,
    }
}

/// Builds the tokenizer of `config`: GPT-2's BPE from files, or a BPE trained on the training
/// instructions and object names (deterministic for the same sentences).
pub fn build_tokenizer(
    config: &TokenizerConfig,
    sentences: &[String],
    objects: Option<&ObjectTable>,
) -> Result<TextTokenizer> {
    match config {
        TokenizerConfig::Gpt2 { dir } => {
            let dir = dir
                .clone()
                .or_else(|| {
                    std::env::var_os("AIGEN_MODELS")
                        .map(|m| PathBuf::from(m).join("gpt2-tokenizer"))
                })
                .ok_or_else(|| {
                    TrainError::Dataset(
                        "tokenizer.dir is not set and AIGEN_MODELS is not set".into(),
                    )
                })?;
            Ok(TextTokenizer::gpt2_from_files(
                &dir.join("vocab.json"),
                &dir.join("merges.txt"),
            )?)
        }
        TokenizerConfig::Pretrained { path } => Ok(TextTokenizer::from_json(path)?),
        TokenizerConfig::Bpe {
            vocab_size,
            min_frequency,
        } => {
            let mut corpus: Vec<String> = sentences.to_vec();
            if let Some(objects) = objects {
                let mut names: Vec<String> = objects
                    .iter()
                    .flat_map(|(_, objs)| objs.iter().map(|o| format!(" {}", o.display_name())))
                    .collect();
                names.sort();
                names.dedup();
                corpus.extend(names);
            }
            Ok(TextTokenizer::train_bpe(
                corpus.into_iter(),
                *vocab_size,
                *min_frequency,
            )?)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Setting, TrainConfig};
    use aigen_data::objects::ObjectSource;

    /// Object names of every demo REVERIE item under `setting`, with its real target and with
    /// every other object at its goal put in the target's place.
    fn prompts_with_swapped_targets(setting: Setting) -> (usize, usize) {
        let world = DemoWorld::generate(DemoConfig::default());
        let mut options = TrainConfig::preset("demo").unwrap().prefix;
        options.setting = setting;
        options.max_objects = 64;
        let mut c = Conditioning {
            graphs: GraphSet::from_graphs("<demo>", world.graphs()),
            objects: Some(world.objects.clone()),
            features: None,
            options,
        };
        let eps =
            episodes_from_value(Path::new("demo.json"), &world.reverie["val_unseen"]).unwrap();
        let (mut swaps, mut changed) = (0, 0);
        for ep in &eps {
            let goal = ep.path.last().unwrap().clone();
            let base = c.explain(&episode_ref(ep, "t")).unwrap();
            let others: Vec<String> = world
                .objects
                .panorama_objects(&ep.scan, &goal)
                .iter()
                .map(|o| o.obj_id.clone())
                .filter(|id| Some(id.clone()) != ep.obj_id.map(|o| o.to_string()))
                .collect();
            for other in others {
                let mut t = episode_ref(ep, "t");
                t.objid = Some(other);
                let swapped = c.explain(&t).unwrap();
                swaps += 1;
                changed += usize::from(swapped != base);
            }
        }
        (swaps, changed)
    }

    #[test]
    fn benchmark_prompt_does_not_depend_on_the_target() {
        let (swaps, changed) = prompts_with_swapped_targets(Setting::Benchmark);
        assert!(swaps > 20, "only {swaps} swaps");
        assert_eq!(
            changed, 0,
            "{changed} of {swaps} swapped targets changed the prompt"
        );
        // The check can fail: the known-goal prompt names the target first.
        let (swaps, changed) = prompts_with_swapped_targets(Setting::KnownGoal);
        assert!(changed * 2 > swaps, "{changed} of {swaps}");
    }
}
