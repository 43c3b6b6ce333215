//! The one error type of the report crate; every variant names the file, line, record or field
//! involved so bad input can be fixed without reading the code.

use std::path::PathBuf;

pub type Result<T, E = ReportError> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: cannot write: {source}", path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: malformed JSON at line {line}, column {column}: {message}", path.display())]
    Json {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    /// Readable input with a wrong shape or type.
    #[error("{}: {record}: field `{field}`: {message}", path.display())]
    Field {
        path: PathBuf,
        record: String,
        field: String,
        message: String,
    },
    /// The output directory holds files this crate did not write.
    #[error(
        "{}: not empty and not an earlier `aigen report` site (no {marker}); refusing to write into it",
        path.display()
    )]
    ForeignOutput { path: PathBuf, marker: &'static str },
    #[error(transparent)]
    Data(#[from] aigen_data::DataError),
    #[error(transparent)]
    Metrics(#[from] aigen_metrics::MetricsError),
}

impl ReportError {
    pub(crate) fn field(
        path: impl Into<PathBuf>,
        record: impl Into<String>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        ReportError::Field {
            path: path.into(),
            record: record.into(),
            field: field.into(),
            message: message.into(),
        }
    }
}
