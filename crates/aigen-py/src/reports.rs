//! The reports of `aigen eval`, `aigen nav-eval` and `aigen data validate`, as the JSON those
//! commands write. Inputs are files or JSON text the Python side serialised from in-memory
//! objects; either way they go through the same parsers as the commands' files.

use crate::to_py_err;
use aigen_data::annotations::{load_episodes, Grouping};
use aigen_data::objects::ObjectTable;
use aigen_data::validate::validate_episodes;
use aigen_data::{Dataset, GraphSet};
use aigen_metrics::evaluate::{evaluate_full, MeteorEngine, MeteorOptions, Metric, Options};
use aigen_metrics::grounding::{GroundingInputs, TrainingPhrases};
use aigen_metrics::nav::{load_predictions, predictions_from_value, NavEvaluator, NavJsonReport};
use aigen_metrics::protocol::{
    clean_line_breaks, load_candidates, load_references, load_sentences, match_sets,
    parse_candidates, parse_references, parse_sentences,
};
use aigen_metrics::text::{TextInputs, TextOptions};
use aigen_metrics::tokenize::tokenize_call;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use std::path::{Path, PathBuf};

/// An input: a file to read (`text` is `None`), or JSON text that `name` labels in errors.
type Source = (PathBuf, Option<String>);

fn json_text<T: serde::Serialize>(value: &T) -> PyResult<String> {
    serde_json::to_string(value).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

fn parse<T: std::str::FromStr<Err = String>>(s: &str) -> PyResult<T> {
    s.parse().map_err(PyValueError::new_err)
}

/// `aigen eval --json`'s report: references, predictions and (for %novel) training sentences.
#[pyfunction]
#[pyo3(signature = (refs, preds, grouping, metrics, train, meteor_jar, meteor_paraphrase, meteor_engine, spice_jar, bboxes=None, phrase_len=4, phrase_min_count=3))]
#[allow(clippy::too_many_arguments)] // mirrors `aigen eval`'s flags one to one
pub(crate) fn evaluate(
    py: Python<'_>,
    refs: Source,
    preds: Source,
    grouping: Option<String>,
    metrics: Vec<String>,
    train: Option<Source>,
    meteor_jar: Option<PathBuf>,
    meteor_paraphrase: Option<PathBuf>,
    meteor_engine: String,
    spice_jar: Option<PathBuf>,
    bboxes: Option<PathBuf>,
    phrase_len: usize,
    phrase_min_count: usize,
) -> PyResult<String> {
    let grouping: Option<Grouping> = grouping.as_deref().map(parse).transpose()?;
    let metrics: Vec<Metric> = metrics.iter().map(|m| parse(m)).collect::<PyResult<_>>()?;
    let engine: MeteorEngine = parse(&meteor_engine)?;
    py.detach(|| {
        let references = match &refs {
            (path, None) => load_references(path, grouping),
            (name, Some(text)) => parse_references(name, text, grouping),
        }
        .map_err(|e| to_py_err(&e))?;
        let candidates = match &preds {
            (path, None) => load_candidates(path, &references),
            (name, Some(text)) => parse_candidates(name, text, &references),
        }
        .map_err(|e| to_py_err(&e))?;
        let set = match_sets(&references, &candidates).map_err(|e| to_py_err(&e))?;
        let grounding = bboxes
            .as_deref()
            .map(|b| {
                grounding_sources(
                    &refs,
                    grouping,
                    b,
                    train.as_ref(),
                    (phrase_len, phrase_min_count),
                )
            })
            .transpose()?;
        let train = match &train {
            None => None,
            Some((path, None)) => Some(load_sentences(path)),
            Some((name, Some(text))) => Some(parse_sentences(name, text)),
        }
        .transpose()
        .map_err(|e| to_py_err(&e))?
        .map(|sentences| {
            let lines: Vec<String> = sentences.iter().map(|s| clean_line_breaks(s)).collect();
            tokenize_call(&lines)
        });
        let options = Options {
            metrics,
            meteor_jar,
            spice_jar,
            train,
        };
        let meteor_options = MeteorOptions {
            paraphrase: meteor_paraphrase,
            engine,
        };
        let inputs = grounding.as_ref().map(|g| GroundingInputs {
            episodes: &g.0,
            grouping: g.1,
            objects: &g.2,
            training: g.3.as_ref(),
        });
        // The text block's paths come from the annotation records when `refs` is a file of
        // them; its object names from the grounding's table.
        let records = match &grounding {
            Some(_) => None,
            None => episodes_of(&refs).ok().filter(|eps| !eps.is_empty()),
        };
        let text = TextInputs {
            episodes: match (&grounding, &records) {
                (Some(g), _) => Some((g.0.as_slice(), g.1)),
                (None, Some(eps)) => Some((
                    eps.as_slice(),
                    grouping.unwrap_or(eps[0].dataset.default_grouping()),
                )),
                (None, None) => None,
            },
            objects: grounding.as_ref().map(|g| &g.2),
            options: TextOptions::default(),
        };
        let report = evaluate_full(&set, &options, &meteor_options, inputs.as_ref(), &text)
            .map_err(|e| PyValueError::new_err(format!("{}: {e}", refs.0.display())))?;
        json_text(&report)
    })
}

/// Annotation records of an input (a file, or JSON text named by its label).
fn episodes_of(source: &Source) -> Result<Vec<aigen_data::Episode>, aigen_data::DataError> {
    match source {
        (path, None) => load_episodes(path),
        (name, Some(text)) => aigen_data::annotations::episodes_from_value(
            name,
            &aigen_data::json::parse_json(name, text)?,
        ),
    }
}

type GroundingSources = (
    Vec<aigen_data::Episode>,
    Grouping,
    ObjectTable,
    Option<TrainingPhrases>,
);

/// `aigen eval --grounding`'s inputs: the references' records, the object table and (when
/// `train` is an annotation file) the training phrases for recitation.
fn grounding_sources(
    refs: &Source,
    grouping: Option<Grouping>,
    bboxes: &Path,
    train: Option<&Source>,
    (phrase_len, min_count): (usize, usize),
) -> PyResult<GroundingSources> {
    let episodes = episodes_of(refs).map_err(|e| {
        PyValueError::new_err(format!(
            "grounding needs refs to be an R2R/REVERIE annotation file (paths and scans): {e}"
        ))
    })?;
    let first = episodes.first().ok_or_else(|| {
        PyValueError::new_err(format!("{}: no records to ground", refs.0.display()))
    })?;
    let grouping = grouping.unwrap_or(first.dataset.default_grouping());
    let objects = ObjectTable::load(bboxes).map_err(|e| to_py_err(&e))?;
    let training = train
        .and_then(|t| episodes_of(t).ok())
        .map(|eps| TrainingPhrases::from_episodes(phrase_len.max(1), min_count.max(1), &eps));
    Ok((episodes, grouping, objects, training))
}

/// The REVERIE targets' visibility, when the split is REVERIE (required there).
fn object_viewpoints(
    split: &Path,
    dataset: Option<Dataset>,
    bboxes: Option<&Path>,
) -> PyResult<Option<aigen_metrics::nav::ObjectViewpoints>> {
    if dataset != Some(Dataset::Reverie) {
        return Ok(None);
    }
    let path = bboxes.ok_or_else(|| {
        PyValueError::new_err(format!(
            "{} is a REVERIE split: give bboxes=<BBoxes.json> (where targets are visible)",
            split.display()
        ))
    })?;
    let table = ObjectTable::load(path).map_err(|e| to_py_err(&e))?;
    Ok(Some(table.object_viewpoints()))
}

/// `aigen nav-eval --json`'s report of an agent's trajectories on a split.
#[pyfunction]
#[pyo3(signature = (split, predictions, connectivity, bboxes, per_item))]
pub(crate) fn nav_evaluate(
    py: Python<'_>,
    split: PathBuf,
    predictions: Source,
    connectivity: PathBuf,
    bboxes: Option<PathBuf>,
    per_item: bool,
) -> PyResult<String> {
    py.detach(|| {
        let episodes = load_episodes(&split).map_err(|e| to_py_err(&e))?;
        let dataset = episodes.first().map(|e| e.dataset);
        let objects = object_viewpoints(&split, dataset, bboxes.as_deref())?;
        let evaluator =
            NavEvaluator::new(&split, &episodes, objects.as_ref()).map_err(|e| to_py_err(&e))?;
        let (source, parsed) = match &predictions {
            (path, None) => (
                path.as_path(),
                load_predictions(path).map_err(|e| to_py_err(&e))?,
            ),
            (name, Some(text)) => {
                let value: serde_json::Value = serde_json::from_str(text)
                    .map_err(|e| PyValueError::new_err(format!("{}: {e}", name.display())))?;
                let parsed = predictions_from_value(name, &value).map_err(|e| to_py_err(&e))?;
                (name.as_path(), parsed)
            }
        };
        let mut graphs = GraphSet::new(connectivity);
        let report = evaluator
            .evaluate(source, &parsed, &mut graphs)
            .map_err(|e| to_py_err(&e))?;
        json_text(&NavJsonReport {
            split: split.display().to_string(),
            predictions: source.display().to_string(),
            summary: &report.summary,
            per_item: per_item.then_some(report.per_item.as_slice()),
        })
    })
}

/// `aigen data validate --json`'s findings over several annotation files, as one JSON list.
#[pyfunction]
#[pyo3(signature = (files, connectivity, bboxes))]
pub(crate) fn data_validate(
    py: Python<'_>,
    files: Vec<PathBuf>,
    connectivity: PathBuf,
    bboxes: Option<PathBuf>,
) -> PyResult<String> {
    py.detach(|| {
        let objects = bboxes
            .as_deref()
            .map(ObjectTable::load)
            .transpose()
            .map_err(|e| to_py_err(&e))?;
        let mut graphs = GraphSet::new(connectivity);
        let mut findings = Vec::new();
        for file in &files {
            let episodes = load_episodes(file).map_err(|e| to_py_err(&e))?;
            let found = validate_episodes(
                &file.display().to_string(),
                &episodes,
                &mut graphs,
                objects.as_ref(),
            )
            .map_err(|e| to_py_err(&e))?;
            findings.extend(found);
        }
        json_text(&findings)
    })
}
