//! `aigen._native`: the Rust half of the Python package `aigen` (the Python half, in
//! `python/aigen/`, gives it pycocoevalcap's class names and return types).
//!
//! Everything here takes Python objects as pycocoevalcap receives them, checks them the way
//! pycocoevalcap asserts (raising `ValueError` that names the id and the field instead), and
//! scores with aigen-metrics with the GIL released. Reports travel as JSON text so that they
//! are, byte for byte, what the `aigen` commands write with `--json`.

mod coco;
mod reports;

use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyValueError};
use pyo3::prelude::*;

/// Which exception a library error becomes: unreadable files are `OSError`s (a missing one
/// `FileNotFoundError`), everything else is bad input, a `ValueError`.
pub(crate) fn to_py_err(err: &(dyn std::error::Error + 'static)) -> PyErr {
    let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(err);
    while let Some(e) = cause {
        if let Some(io) = e.downcast_ref::<std::io::Error>() {
            return if io.kind() == std::io::ErrorKind::NotFound {
                PyFileNotFoundError::new_err(err.to_string())
            } else {
                PyOSError::new_err(err.to_string())
            };
        }
        cause = e.source();
    }
    PyValueError::new_err(err.to_string())
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(coco::ptb_tokenize, m)?)?;
    m.add_function(wrap_pyfunction!(coco::bleu_scores, m)?)?;
    m.add_function(wrap_pyfunction!(coco::rouge_l_scores, m)?)?;
    m.add_function(wrap_pyfunction!(coco::cider_d_scores, m)?)?;
    m.add_function(wrap_pyfunction!(coco::spice_check, m)?)?;
    m.add_function(wrap_pyfunction!(coco::spice_scores, m)?)?;
    m.add_class::<coco::MeteorScorer>()?;
    m.add_function(wrap_pyfunction!(reports::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(reports::nav_evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(reports::data_validate, m)?)?;
    Ok(())
}
