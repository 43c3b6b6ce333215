//! Summary statistics of an annotation file: counts, path lengths, instruction lengths and
//! target objects, for `aigen data stats`.

use crate::annotations::{Dataset, Episode};
use crate::error::Result;
use crate::graph::GraphSet;
use crate::objects::{display_name, ObjectTable};
use std::collections::{BTreeMap, BTreeSet};

/// Minimum, mean and maximum of a sample.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Summary {
    pub count: usize,
    pub min: f64,
    pub mean: f64,
    pub max: f64,
}

impl Summary {
    pub fn of(values: &[f64]) -> Summary {
        if values.is_empty() {
            return Summary::default();
        }
        Summary {
            count: values.len(),
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            mean: values.iter().sum::<f64>() / values.len() as f64,
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }
}

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FileStats {
    pub file: String,
    pub dataset: String,
    pub items: usize,
    pub paths: usize,
    pub instructions: usize,
    pub scans: usize,
    pub start_only_items: usize,
    /// Viewpoints per path.
    pub path_viewpoints: Summary,
    /// Path length in metres over the graph (when graphs are available).
    pub path_length_m: Option<Summary>,
    /// Whitespace-separated words per instruction.
    pub instruction_words: Summary,
    /// Distinct target objects (scan, objId) and the most frequent target names.
    pub target_objects: Option<usize>,
    pub top_target_names: Vec<(String, usize)>,
}

/// Computes the statistics of one file's episodes. Graphs and objects are optional: without
/// them the metre lengths and target names are left out.
pub fn file_stats(
    file: &str,
    episodes: &[Episode],
    graphs: Option<&mut GraphSet>,
    objects: Option<&ObjectTable>,
) -> Result<FileStats> {
    let dataset = episodes.first().map(|e| e.dataset).unwrap_or(Dataset::R2r);
    let paths: BTreeSet<(String, Vec<String>)> = episodes
        .iter()
        .map(|e| {
            (
                e.scan.0.clone(),
                e.path.iter().map(|v| v.0.clone()).collect(),
            )
        })
        .collect();
    let scans: BTreeSet<&str> = episodes.iter().map(|e| e.scan.as_str()).collect();
    let words: Vec<f64> = episodes
        .iter()
        .flat_map(|e| {
            e.instructions
                .iter()
                .map(|t| t.split_whitespace().count() as f64)
        })
        .collect();
    let path_length_m = match graphs {
        Some(graphs) => {
            let mut lengths = Vec::new();
            for e in episodes.iter().filter(|e| !e.is_start_only()) {
                let g = graphs.get(&e.scan, file)?;
                let nodes = g.resolve(&e.path, &format!("{file} record {}", e.item_id))?;
                lengths.push(g.path_length(&nodes, &format!("{file} record {}", e.item_id))?);
            }
            Some(Summary::of(&lengths))
        }
        None => None,
    };
    let mut targets = BTreeSet::new();
    let mut names: BTreeMap<String, usize> = BTreeMap::new();
    for e in episodes {
        if let Some(o) = e.obj_id {
            targets.insert((e.scan.0.clone(), o));
            if let Some(name) =
                objects.and_then(|t| t.object_name(&e.scan, e.goal(), &o.to_string()))
            {
                *names.entry(display_name(name)).or_default() += 1;
            }
        }
    }
    let mut top: Vec<(String, usize)> = names.into_iter().collect();
    top.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    top.truncate(10);
    Ok(FileStats {
        file: file.to_owned(),
        dataset: dataset.name().to_owned(),
        items: episodes.len(),
        paths: paths.len(),
        instructions: episodes.iter().map(|e| e.instructions.len()).sum(),
        scans: scans.len(),
        start_only_items: episodes.iter().filter(|e| e.is_start_only()).count(),
        path_viewpoints: Summary::of(
            &episodes
                .iter()
                .map(|e| e.path.len() as f64)
                .collect::<Vec<_>>(),
        ),
        path_length_m,
        instruction_words: Summary::of(&words),
        target_objects: (dataset == Dataset::Reverie).then_some(targets.len()),
        top_target_names: top,
    })
}
