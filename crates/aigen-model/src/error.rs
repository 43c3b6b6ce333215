//! The crate's one error type: every variant names the file, tensor or field it is about.

use std::path::PathBuf;

/// Errors from building, loading, saving and running the models.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Reading or writing through `aigen_data` (a failed write names the file and the OS's
    /// words, not "a bad file").
    #[error(transparent)]
    Data(#[from] aigen_data::DataError),
    #[error("{path}: invalid JSON: {source}")]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("{path}: invalid safetensors file: {message}")]
    Safetensors { path: PathBuf, message: String },
    #[error("{path}: checkpoint lacks tensor `{tensor}` (expected shape {expected:?})")]
    MissingTensor {
        path: PathBuf,
        tensor: String,
        expected: Vec<i64>,
    },
    #[error("{path}: unexpected tensor `{tensor}` (not a parameter of this model)")]
    UnexpectedTensor { path: PathBuf, tensor: String },
    #[error("{path}: tensor `{tensor}` has shape {found:?}, the model expects {expected:?}")]
    ShapeMismatch {
        path: PathBuf,
        tensor: String,
        expected: Vec<i64>,
        found: Vec<i64>,
    },
    #[error(
        "{path}: tensor `{tensor}` holds NaN or infinite values (a diverged or damaged model)"
    )]
    NotFinite { path: PathBuf, tensor: String },
    #[error("{path}: tensor `{tensor}` has unsupported dtype {dtype}")]
    UnsupportedDtype {
        path: PathBuf,
        tensor: String,
        dtype: String,
    },
    /// A configuration value that is out of range or inconsistent with another one.
    #[error("config field `{field}`: {message}")]
    Config { field: String, message: String },
    /// Inputs whose shapes or values do not fit the model (batch construction, decoding options).
    #[error("input `{field}`: {message}")]
    Input { field: String, message: String },
    #[error("tokenizer {path}: {message}")]
    Tokenizer { path: PathBuf, message: String },
    #[error("libtorch error in {context}: {source}")]
    Torch {
        context: String,
        #[source]
        source: tch::TchError,
    },
}

pub type Result<T> = std::result::Result<T, ModelError>;

impl ModelError {
    pub(crate) fn config(field: &str, message: impl Into<String>) -> Self {
        ModelError::Config {
            field: field.to_string(),
            message: message.into(),
        }
    }
    pub(crate) fn input(field: &str, message: impl Into<String>) -> Self {
        ModelError::Input {
            field: field.to_string(),
            message: message.into(),
        }
    }
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ModelError::Io {
            path: path.into(),
            source,
        }
    }
}

/// Attaches a context string to a fallible libtorch call.
pub(crate) trait TorchContext<T> {
    fn ctx(self, context: &str) -> Result<T>;
}

impl<T> TorchContext<T> for std::result::Result<T, tch::TchError> {
    fn ctx(self, context: &str) -> Result<T> {
        self.map_err(|source| ModelError::Torch {
            context: context.to_string(),
            source,
        })
    }
}
