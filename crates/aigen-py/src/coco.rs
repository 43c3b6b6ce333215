//! pycocoevalcap's inputs (`{id: [captions]}` dicts) checked and scored natively.

use aigen_metrics::meteor::{self, DataPaths};
use aigen_metrics::tokenize::tokenize_call;
use aigen_metrics::{bleu, cider_d, rouge_l, spice, TokenizedItem};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString};
use std::path::PathBuf;

/// How many ids an error lists before "and N more".
const SHOWN_IDS: usize = 10;

fn bad(message: String) -> PyErr {
    PyValueError::new_err(message)
}

fn type_name(value: &Bound<'_, PyAny>) -> String {
    value
        .get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".to_string())
}

fn as_dict<'a, 'py>(value: &'a Bound<'py, PyAny>, what: &str) -> PyResult<&'a Bound<'py, PyDict>> {
    value
        .cast::<PyDict>()
        .map_err(|_| bad(format!("{what} must be a dict, got {}", type_name(value))))
}

/// An id of the caller's dict, repr'd only when an error names it (formatting 5,000 ids that
/// no message uses would cost as much as scoring them).
struct Id<'a, 'py>(&'a Bound<'py, PyAny>);

impl Id<'_, '_> {
    fn show(&self) -> String {
        self.0
            .repr()
            .map(|r| r.to_string())
            .unwrap_or_else(|_| "?".to_string())
    }

    /// A `ValueError` "id <id>: <field> <problem>", `field` built from the id's repr.
    fn error(&self, field: impl Fn(&str) -> String, problem: &str) -> PyErr {
        let id = self.show();
        bad(format!("id {id}: {} {problem}", field(&id)))
    }
}

/// A list, or a `ValueError` naming the id and the field and saying what it must hold.
fn as_list<'a, 'py>(
    value: &'a Bound<'py, PyAny>,
    id: &Id,
    field: impl Fn(&str) -> String,
    holding: &str,
) -> PyResult<&'a Bound<'py, PyList>> {
    value.cast::<PyList>().map_err(|_| {
        id.error(
            field,
            &format!("must be a list of {holding}, got {}", type_name(value)),
        )
    })
}

/// A string, or a `ValueError` naming the id and the field.
fn text(value: &Bound<'_, PyAny>, id: &Id, field: impl Fn(&str) -> String) -> PyResult<String> {
    if !value.is_instance_of::<PyString>() {
        return Err(id.error(
            field,
            &format!("must be a string, got {}", type_name(value)),
        ));
    }
    value.extract()
}

fn show(ids: &[String]) -> String {
    let head = ids[..ids.len().min(SHOWN_IDS)].join(", ");
    if ids.len() > SHOWN_IDS {
        format!("{head} and {} more", ids.len() - SHOWN_IDS)
    } else {
        head
    }
}

/// The items of `compute_score(gts, res)` in `gts` order, after the checks pycocoevalcap
/// asserts: the same ids on both sides, references a non-empty list of strings, the candidate
/// a list of exactly one string.
pub(crate) fn items(
    gts: &Bound<'_, PyAny>,
    res: &Bound<'_, PyAny>,
) -> PyResult<Vec<TokenizedItem>> {
    let gts = as_dict(gts, "gts")?;
    let res = as_dict(res, "res")?;
    let mut only_gts = Vec::new();
    for key in gts.keys() {
        if !res.contains(&key)? {
            only_gts.push(key.repr()?.to_string());
        }
    }
    let mut only_res = Vec::new();
    for key in res.keys() {
        if !gts.contains(&key)? {
            only_res.push(key.repr()?.to_string());
        }
    }
    if !only_gts.is_empty() || !only_res.is_empty() {
        let mut parts = Vec::new();
        if !only_gts.is_empty() {
            parts.push(format!("ids in gts but not in res: {}", show(&only_gts)));
        }
        if !only_res.is_empty() {
            parts.push(format!("ids in res but not in gts: {}", show(&only_res)));
        }
        return Err(bad(format!(
            "gts and res must have the same ids; {}",
            parts.join("; ")
        )));
    }
    let mut out = Vec::with_capacity(gts.len());
    for (key, refs) in gts.iter() {
        let id = Id(&key);
        let refs = as_list(&refs, &id, |i| format!("gts[{i}]"), "reference strings")?;
        if refs.is_empty() {
            return Err(id.error(
                |i| format!("gts[{i}]"),
                "is empty (every id needs at least one reference)",
            ));
        }
        let references = refs
            .iter()
            .enumerate()
            .map(|(j, r)| text(&r, &id, |i| format!("gts[{i}][{j}]")))
            .collect::<PyResult<Vec<String>>>()?;
        let hypo = res
            .get_item(&key)?
            .ok_or_else(|| id.error(|i| format!("res[{i}]"), "is missing"))?;
        let hypo = as_list(&hypo, &id, |i| format!("res[{i}]"), "one candidate string")?;
        if hypo.len() != 1 {
            return Err(id.error(
                |i| format!("res[{i}]"),
                &format!("must hold exactly one candidate, got {}", hypo.len()),
            ));
        }
        let candidate = text(&hypo.get_item(0)?, &id, |i| format!("res[{i}][0]"))?;
        out.push(TokenizedItem {
            candidate,
            references,
        });
    }
    Ok(out)
}

/// `PTBTokenizer().tokenize`: one tokenizer call over every caption in dict order, so the last
/// caption gets the end-of-input lexing the toolkit gives it. Ids without captions are left
/// out, as the toolkit leaves them out. `\r` and `\n` become spaces (the toolkit replaces only
/// `\n`; its Java tokenizer then splits at a `\r` and shifts every later caption to the wrong
/// id).
#[pyfunction]
pub(crate) fn ptb_tokenize<'py>(
    py: Python<'py>,
    captions_for_image: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    let input = as_dict(captions_for_image, "captions_for_image")?;
    let mut keys = Vec::with_capacity(input.len());
    let mut counts = Vec::with_capacity(input.len());
    let mut captions = Vec::new();
    for (key, entries) in input.iter() {
        let id = Id(&key);
        let entries = as_list(
            &entries,
            &id,
            |i| format!("captions_for_image[{i}]"),
            "{'caption': str} dicts",
        )?;
        for (j, entry) in entries.iter().enumerate() {
            let field = |i: &str| format!("captions_for_image[{i}][{j}]");
            let entry = entry.cast::<PyDict>().map_err(|_| {
                id.error(
                    field,
                    &format!(
                        "must be a dict with a 'caption' string, got {}",
                        type_name(&entry)
                    ),
                )
            })?;
            let caption = entry
                .get_item("caption")?
                .ok_or_else(|| id.error(field, "has no 'caption' field"))?;
            let caption = text(&caption, &id, |i| format!("{}['caption']", field(i)))?;
            captions.push(caption.replace(['\r', '\n'], " "));
        }
        counts.push(entries.len());
        keys.push(key);
    }
    let tokenized = py.detach(|| tokenize_call(&captions));
    let out = PyDict::new(py);
    let mut lines = tokenized.into_iter();
    for (key, count) in keys.iter().zip(counts) {
        if count > 0 {
            let list: Vec<String> = lines.by_ref().take(count).collect();
            out.set_item(key, list)?;
        }
    }
    Ok(out)
}

/// The corpus statistics `bleu_scorer.py` prints with `verbose=1`: `(testlen, reflen, guess,
/// correct)`.
type BleuTotals = (usize, usize, Vec<usize>, Vec<usize>);

/// BLEU-1..4: `(corpus[4], per_item[4][n_items], totals)`.
#[pyfunction]
pub(crate) fn bleu_scores(
    py: Python<'_>,
    gts: &Bound<'_, PyAny>,
    res: &Bound<'_, PyAny>,
) -> PyResult<(Vec<f64>, Vec<Vec<f64>>, BleuTotals)> {
    let items = items(gts, res)?;
    let (scores, t) = py.detach(|| bleu::bleu_with_totals(&items));
    let corpus = scores.iter().map(|s| s.corpus).collect();
    let per_item = scores.into_iter().map(|s| s.per_item).collect();
    Ok((
        corpus,
        per_item,
        (t.test_len, t.ref_len, t.guess.to_vec(), t.correct.to_vec()),
    ))
}

/// ROUGE-L per item (the caller takes numpy's mean, as the toolkit does).
#[pyfunction]
pub(crate) fn rouge_l_scores(
    py: Python<'_>,
    gts: &Bound<'_, PyAny>,
    res: &Bound<'_, PyAny>,
) -> PyResult<Vec<f64>> {
    let items = items(gts, res)?;
    Ok(py.detach(|| rouge_l::rouge_l(&items)).per_item)
}

/// CIDEr-D per item (document frequencies from this set's references).
#[pyfunction]
pub(crate) fn cider_d_scores(
    py: Python<'_>,
    gts: &Bound<'_, PyAny>,
    res: &Bound<'_, PyAny>,
) -> PyResult<Vec<f64>> {
    let items = items(gts, res)?;
    Ok(py.detach(|| cider_d::cider_d(&items)).per_item)
}

/// METEOR 1.5 with its data loaded once, so a validation loop pays the loading only at
/// construction (as pycocoevalcap's `Meteor()` pays the JVM start).
#[pyclass(module = "aigen._native", frozen)]
pub(crate) struct MeteorScorer {
    meteor: meteor::Meteor,
    paths: DataPaths,
}

#[pymethods]
impl MeteorScorer {
    /// Loads the tables of `jar` and the paraphrase table (`paraphrase`, else
    /// `data/paraphrase-en.gz` beside the jar); `RuntimeError` says which file is missing.
    #[new]
    #[pyo3(signature = (jar, paraphrase=None))]
    fn new(py: Python<'_>, jar: PathBuf, paraphrase: Option<PathBuf>) -> PyResult<Self> {
        py.detach(|| {
            let paths = meteor::locate_data(Some(&jar), paraphrase.as_deref())?;
            let meteor = meteor::Meteor::load(&paths)?;
            Ok(MeteorScorer { meteor, paths })
        })
        .map_err(|reason: String| PyRuntimeError::new_err(format!("METEOR unavailable: {reason}")))
    }

    /// `(corpus, per_item)`: the jar's EVAL over summed statistics, and each item's score.
    fn score(
        &self,
        py: Python<'_>,
        gts: &Bound<'_, PyAny>,
        res: &Bound<'_, PyAny>,
    ) -> PyResult<(f64, Vec<f64>)> {
        let items = items(gts, res)?;
        let s = py
            .detach(|| self.meteor.score(&items))
            .map_err(PyRuntimeError::new_err)?;
        Ok((s.corpus, s.per_item))
    }

    #[getter]
    fn jar(&self) -> PathBuf {
        self.paths.jar.clone()
    }

    #[getter]
    fn paraphrase(&self) -> PathBuf {
        self.paths.paraphrase.clone()
    }
}

/// Checks a SPICE installation (the jar and Stanford CoreNLP 3.6.0 beside it).
#[pyfunction]
pub(crate) fn spice_check(jar: PathBuf) -> PyResult<PathBuf> {
    spice::locate_jar(Some(&jar))
        .map_err(|reason| PyRuntimeError::new_err(format!("SPICE unavailable: {reason}")))
}

/// SPICE through the jar: each item's `scores` object as JSON text, in `gts` order.
#[pyfunction]
pub(crate) fn spice_scores(
    py: Python<'_>,
    jar: PathBuf,
    gts: &Bound<'_, PyAny>,
    res: &Bound<'_, PyAny>,
) -> PyResult<Vec<String>> {
    let items = items(gts, res)?;
    let sets = py
        .detach(|| spice::spice_score_sets_with_jar(&jar, &items))
        .map_err(|reason| PyRuntimeError::new_err(format!("SPICE failed: {reason}")))?;
    Ok(sets.iter().map(|s| s.to_string()).collect())
}
