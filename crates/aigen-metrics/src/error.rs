//! The one error type of the metrics crate; every variant names the file, the item id or the
//! field involved so bad input can be fixed without reading the code.

use std::path::PathBuf;

pub type Result<T, E = MetricsError> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: not valid UTF-8 (first bad byte at offset {offset})", path.display())]
    Utf8 { path: PathBuf, offset: usize },
    #[error("{}: malformed JSON at line {line}, column {column}: {message}", path.display())]
    Json {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    /// Readable JSON with a wrong shape or type.
    #[error("{}: {record}: {message}", path.display())]
    Format {
        path: PathBuf,
        record: String,
        message: String,
    },
    #[error("{}: duplicate id `{id}`", path.display())]
    DuplicateId { path: PathBuf, id: String },
    /// Candidates and references must cover the same ids.
    #[error("{}", describe_mismatch(.missing_candidates, .missing_references))]
    IdMismatch {
        /// Ids with references but no candidate.
        missing_candidates: Vec<String>,
        /// Ids with a candidate but no references.
        missing_references: Vec<String>,
    },
    #[error("item `{id}` has no references")]
    NoReferences { id: String },
    #[error("nothing to score: the candidate set is empty")]
    Empty,
    #[error("{what}: {message}")]
    Data { what: String, message: String },
    #[error(transparent)]
    Annotations(#[from] aigen_data::DataError),
}

fn describe_mismatch(missing_candidates: &[String], missing_references: &[String]) -> String {
    let show = |ids: &[String]| {
        let head: Vec<&str> = ids.iter().take(10).map(String::as_str).collect();
        let more = if ids.len() > 10 {
            format!(" and {} more", ids.len() - 10)
        } else {
            String::new()
        };
        format!("{}{more}", head.join(", "))
    };
    let mut parts = Vec::new();
    if !missing_candidates.is_empty() {
        parts.push(format!(
            "{} item(s) have references but no candidate: {}",
            missing_candidates.len(),
            show(missing_candidates)
        ));
    }
    if !missing_references.is_empty() {
        parts.push(format!(
            "{} candidate id(s) have no references: {}",
            missing_references.len(),
            show(missing_references)
        ));
    }
    parts.join("; ")
}
