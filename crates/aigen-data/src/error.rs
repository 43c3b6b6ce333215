//! The one error type of the data crate. Every variant says where: the file, the record and the
//! field, so a user can fix the input without reading our code.

use std::path::PathBuf;

pub type Result<T, E = DataError> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{}: cannot read: {source}", path.display())]
    Io {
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
    #[error("{}: not valid UTF-8 (first bad byte at offset {offset})", path.display())]
    Utf8 { path: PathBuf, offset: usize },
    #[error("{}: malformed JSON at line {line}, column {column}: {message}", path.display())]
    Json {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    /// A record is readable JSON but one of its fields is missing or wrong.
    #[error("{}: record {record}: field `{field}`: {message}", path.display())]
    Field {
        path: PathBuf,
        record: String,
        field: String,
        message: String,
    },
    #[error("{context}: unknown scan `{scan}` (no connectivity graph loaded for it)")]
    UnknownScan { scan: String, context: String },
    #[error("{context}: unknown viewpoint `{viewpoint}` in scan `{scan}`")]
    UnknownViewpoint {
        scan: String,
        viewpoint: String,
        context: String,
    },
    #[error("{context}: viewpoints `{from}` and `{to}` of scan `{scan}` are not connected")]
    NotConnected {
        scan: String,
        from: String,
        to: String,
        context: String,
    },
    /// A feature store entry is missing or has the wrong shape.
    #[error("{source_name}: key `{key}`: {message}")]
    Feature {
        source_name: String,
        key: String,
        message: String,
    },
    #[error("{context}: {message}")]
    Invalid { context: String, message: String },
    /// Finished chunks of a shard directory whose bytes no longer match what was recorded
    /// when they were written (edited, truncated, copied badly): never passed on.
    #[error("{}: {} finished chunk(s) differ from what was recorded when they were written: {}; \
             rerun the command that wrote them with --redo-damaged to redo only those", dir.display(), chunks.len(), chunks.join("; "))]
    DamagedChunks { dir: PathBuf, chunks: Vec<String> },
}

impl DataError {
    pub fn field(
        path: impl Into<PathBuf>,
        record: impl Into<String>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        DataError::Field {
            path: path.into(),
            record: record.into(),
            field: field.into(),
            message: message.into(),
        }
    }

    pub fn invalid(context: impl Into<String>, message: impl Into<String>) -> Self {
        DataError::Invalid {
            context: context.into(),
            message: message.into(),
        }
    }
}
