//! What a follower run reads, resolved: the training and validation splits (the demo world's
//! or files under the data root), the object table, the graphs, the tokenizer, and the
//! generated instructions of `--augment` files, each checked before training starts.

use super::config::{FollowerDataset, FollowerEncoder, FollowerTokenizer, FollowerTrainConfig};
use crate::error::{Result, TrainError};
use aigen_data::annotations::{episodes_from_value, load_episodes};
use aigen_data::demo::{DemoConfig, DemoWorld};
use aigen_data::features::{open_store, OpenOptions};
use aigen_data::objects::{display_name, ObjectTable};
use aigen_data::{layout, DataRoot, Episode, GraphSet, NavGraph};
use aigen_infer::follower::env::{load_graphs, NavEnv};
use aigen_infer::follower::items::{
    follower_text, generated_scans, items_from_episodes, items_from_generated, FollowItem,
    TokenLimit,
};
use aigen_infer::follower::model::FollowerTask;
use aigen_metrics::nav::ObjectViewpoints;
use aigen_model::config::BertConfig;
use aigen_model::tokenize::TextTokenizer;
use std::collections::BTreeSet;
use std::path::PathBuf;

/// The encoder configuration a training configuration asks for.
pub fn encoder_config(config: &FollowerTrainConfig, vocab: usize) -> Result<BertConfig> {
    match &config.model.encoder {
        FollowerEncoder::Own {
            layers,
            hidden,
            heads,
            ffn,
            positions,
        } => {
            let v = serde_json::json!({
                "vocab_size": vocab, "hidden_size": hidden, "num_hidden_layers": layers,
                "num_attention_heads": heads, "intermediate_size": ffn,
                "hidden_dropout_prob": config.model.dropout,
                "attention_probs_dropout_prob": config.model.dropout,
                "max_position_embeddings": positions,
            });
            serde_json::from_value(v)
                .map_err(|e| TrainError::Dataset(format!("encoder config: {e}")))
        }
        FollowerEncoder::Bert { dir } => {
            Ok(aigen_model::config::read_json(&dir.join("config.json"))?)
        }
    }
}
/// One validation split: its episodes (what `aigen nav-eval` scores against) and items.
pub struct ValSplit {
    pub name: String,
    pub path: PathBuf,
    pub episodes: Vec<Episode>,
    pub items: Vec<FollowItem>,
}

/// Everything a follower run reads, resolved.
pub struct FollowerData {
    pub tokenizer: TextTokenizer,
    pub env: NavEnv,
    pub human: Vec<FollowItem>,
    pub generated: Vec<FollowItem>,
    pub val: Vec<ValSplit>,
    pub obj2vps: ObjectViewpoints,
    /// Graphs for scoring (loaded lazily by the evaluator).
    pub graphs: GraphSet,
    pub task: FollowerTask,
}

/// The data root: `data.root`, else `AIGEN_DATA`.
pub fn data_root(config: &FollowerTrainConfig) -> Result<PathBuf> {
    crate::dataset::root_or_env(config.data.root.as_deref())
}

fn build_tokenizer(
    config: &FollowerTrainConfig,
    human: &[Episode],
    objects: Option<&ObjectTable>,
) -> Result<TextTokenizer> {
    if let FollowerEncoder::Bert { dir } = &config.model.encoder {
        return Ok(TextTokenizer::from_json(&dir.join("tokenizer.json"))?);
    }
    match &config.tokenizer {
        FollowerTokenizer::File { path } => Ok(TextTokenizer::from_json(path)?),
        FollowerTokenizer::Bpe {
            vocab_size,
            min_frequency,
        } => {
            let mut lines: Vec<String> = human
                .iter()
                .flat_map(|e| e.instructions.iter().map(|t| follower_text(t)))
                .collect();
            if let Some(o) = objects {
                let names: BTreeSet<String> = o
                    .iter()
                    .flat_map(|(_, objs)| objs.iter().map(|x| display_name(&x.name).to_lowercase()))
                    .collect();
                lines.extend(names);
            }
            if lines.is_empty() {
                return Err(TrainError::Dataset(
                    "no human training instructions to train the BPE on: give [tokenizer] kind = \"file\"".into(),
                ));
            }
            Ok(TextTokenizer::train_bpe(
                lines.iter(),
                *vocab_size,
                *min_frequency,
            )?)
        }
    }
}

/// One annotation file of the run.
struct Split {
    name: String,
    path: PathBuf,
    episodes: Vec<Episode>,
}

/// What `config.data` names, read: the splits, the objects, where the graphs come from.
struct Sources {
    train: Vec<Split>,
    val: Vec<Split>,
    objects: Option<ObjectTable>,
    /// The demo world's graphs (training and evaluation copies), else the connectivity dir.
    graphs: Result<(Vec<NavGraph>, Vec<NavGraph>), PathBuf>,
    dataset: aigen_data::Dataset,
}

/// The demo world's REVERIE-style splits, objects and graphs.
fn demo_sources(config: &FollowerTrainConfig) -> Result<Sources> {
    let world = DemoWorld::generate(DemoConfig::default());
    let split = |name: &str| -> Result<Split> {
        let v = world
            .reverie
            .get(name)
            .ok_or_else(|| TrainError::Dataset(format!("the demo world has no split `{name}`")))?;
        let path = PathBuf::from(format!("<demo>/REVERIE_{name}.json"));
        Ok(Split {
            name: name.to_owned(),
            episodes: episodes_from_value(&path, v)?,
            path,
        })
    };
    let t = config
        .data
        .train
        .clone()
        .unwrap_or_else(|| vec!["train".into()]);
    let v = config
        .data
        .val
        .clone()
        .unwrap_or_else(|| vec!["val_seen".into(), "val_unseen".into()]);
    let train = t.iter().map(|n| split(n)).collect::<Result<_>>()?;
    let val = v.iter().map(|n| split(n)).collect::<Result<_>>()?;
    Ok(Sources {
        train,
        val,
        objects: Some(world.objects.clone()),
        graphs: Ok((world.graphs(), world.graphs())),
        dataset: aigen_data::Dataset::Reverie,
    })
}

/// R2R or REVERIE files under the data root (or the ones `config.data` names).
fn file_sources(config: &FollowerTrainConfig, kind: FollowerDataset) -> Result<Sources> {
    let root = DataRoot::new(data_root(config)?);
    let dataset = kind.annotations().expect("a file dataset");
    let (dt, dv): (&[&str], &[&str]) = (&["train"], &["val_seen", "val_unseen"]);
    let names = |given: &Option<Vec<String>>, default: &[&str]| -> Vec<String> {
        given.clone().unwrap_or_else(|| {
            default
                .iter()
                .map(|s| layout::split_file(dataset, s))
                .collect()
        })
    };
    let load = |name: &String| -> Result<Split> {
        let path = root.join(name);
        Ok(Split {
            name: name.clone(),
            episodes: load_episodes(&path)?,
            path,
        })
    };
    let train = names(&config.data.train, dt)
        .iter()
        .map(load)
        .collect::<Result<_>>()?;
    let val = names(&config.data.val, dv)
        .iter()
        .map(load)
        .collect::<Result<_>>()?;
    let boxes = config
        .data
        .objects
        .clone()
        .unwrap_or_else(|| root.reverie_boxes());
    let objects = if boxes.exists() {
        Some(ObjectTable::load(&boxes)?)
    } else if dataset == aigen_data::Dataset::Reverie || config.data.objects.is_some() {
        return Err(TrainError::Dataset(format!(
            "{}: object boxes not found (the follower reads object names, and REVERIE scores need them)",
            boxes.display()
        )));
    } else {
        None
    };
    Ok(Sources {
        train,
        val,
        objects,
        graphs: Err(root.connectivity()),
        dataset,
    })
}

/// Every split holds records of the run's dataset only.
fn check_datasets(splits: &[&Split], dataset: aigen_data::Dataset) -> Result<()> {
    for s in splits {
        if let Some(e) = s.episodes.iter().find(|e| e.dataset != dataset) {
            return Err(TrainError::Dataset(format!(
                "{} record {}: a {} record in a {} run",
                s.path.display(),
                e.item_id,
                e.dataset.name(),
                dataset.name()
            )));
        }
    }
    Ok(())
}

/// The generated instructions of `--augment` files as items, ids unique across files.
fn augment_items(
    config: &FollowerTrainConfig,
    env: &NavEnv,
    tokenizer: &TextTokenizer,
    max_tokens: usize,
) -> Result<Vec<FollowItem>> {
    let mut generated: Vec<FollowItem> = Vec::new();
    // Ids are unique within a file (checked there) and across files: the same file given
    // twice, or two files of one job, would weight their items twice.
    let mut first_file: std::collections::HashMap<String, &std::path::Path> = Default::default();
    for a in &config.data.augment {
        let items = items_from_generated(
            a,
            config.data.augment_limit,
            env,
            tokenizer,
            TokenLimit::Refuse(max_tokens),
        )?;
        for it in &items {
            if let Some(other) = first_file.insert(it.instr_id.clone(), a) {
                return Err(TrainError::Dataset(format!(
                    "{}: record {}: field `id`: duplicate id across --augment files (also in {}{})",
                    a.display(),
                    it.instr_id,
                    other.display(),
                    if other == a.as_path() {
                        ", given twice"
                    } else {
                        ""
                    }
                )));
            }
        }
        generated.extend(items);
    }
    Ok(generated)
}

/// Loads what `config.data` names; `tokenizer` (a resumed run's) replaces building one.
pub fn load_data(
    config: &FollowerTrainConfig,
    tokenizer: Option<TextTokenizer>,
) -> Result<FollowerData> {
    let Sources {
        train,
        val,
        objects,
        graphs,
        dataset,
    } = match config.data.dataset {
        FollowerDataset::Demo => demo_sources(config)?,
        kind => file_sources(config, kind)?,
    };
    check_datasets(&train.iter().chain(&val).collect::<Vec<_>>(), dataset)?;
    let mut scans: BTreeSet<String> = train
        .iter()
        .chain(&val)
        .flat_map(|s| s.episodes.iter().map(|e| e.scan.0.clone()))
        .collect();
    for a in &config.data.augment {
        scans.extend(generated_scans(a, config.data.augment_limit)?);
    }
    let (graphs, eval_graphs) = match graphs {
        Ok((a, b)) => (a, GraphSet::from_graphs("<demo>", b)),
        Err(dir) => (load_graphs(&dir, &scans)?, GraphSet::new(dir)),
    };
    let human_eps: Vec<Episode> = train
        .iter()
        .flat_map(|s| s.episodes.iter().cloned())
        .collect();
    let tokenizer = match tokenizer {
        Some(t) => t,
        None => build_tokenizer(config, &human_eps, objects.as_ref())?,
    };
    let features = match (&config.data.features, config.model.use_images) {
        (Some(p), true) => Some(open_store(p, &OpenOptions::default())?),
        _ => None,
    };
    let env = NavEnv::build(graphs, objects.as_ref(), &tokenizer, features)?;
    let max_tokens =
        encoder_config(config, tokenizer.vocab_size())?.max_position_embeddings as usize;
    // Human items for training and validation: an over-long one is refused, not cut.
    let human_items = |s: &Split| {
        items_from_episodes(
            &s.path,
            &s.episodes,
            &env,
            &tokenizer,
            TokenLimit::Refuse(max_tokens),
            true,
        )
    };
    let mut human = Vec::new();
    for s in &train {
        human.extend(human_items(s)?);
    }
    let generated = augment_items(config, &env, &tokenizer, max_tokens)?;
    if human.is_empty() && config.data.augment_ratio < 1.0 {
        return Err(TrainError::Dataset("no human training instructions".into()));
    }
    let mut vals = Vec::new();
    for mut s in val {
        if config.eval.limit > 0 {
            s.episodes.truncate(config.eval.limit);
        }
        let items = human_items(&s)?;
        vals.push(ValSplit {
            name: s.name,
            path: s.path,
            episodes: s.episodes,
            items,
        });
    }
    let obj2vps = objects
        .as_ref()
        .map(ObjectTable::object_viewpoints)
        .unwrap_or_default();
    Ok(FollowerData {
        tokenizer,
        env,
        human,
        generated,
        val: vals,
        obj2vps,
        graphs: eval_graphs,
        task: FollowerTask {
            dataset: config.data.dataset,
            grounding: dataset == aigen_data::Dataset::Reverie,
            use_images: config.model.use_images,
        },
    })
}
