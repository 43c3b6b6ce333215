//! The training crate's error type: config problems name the key, data problems the record,
//! checkpoint problems the file.

use std::path::PathBuf;

pub type Result<T, E = TrainError> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{}: config key `{key}`: {message}", path.display())]
    Config {
        path: PathBuf,
        key: String,
        message: String,
    },
    #[error(transparent)]
    Data(#[from] aigen_data::DataError),
    #[error(transparent)]
    Model(#[from] aigen_model::ModelError),
    #[error(transparent)]
    Infer(#[from] aigen_infer::InferError),
    #[error(transparent)]
    Metrics(#[from] aigen_metrics::MetricsError),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("libtorch error in {context}: {source}")]
    Torch {
        context: String,
        #[source]
        source: tch::TchError,
    },
    #[error("checkpoint {}: {message}", path.display())]
    Checkpoint { path: PathBuf, message: String },
    #[error("dataset: {0}")]
    Dataset(String),
    /// A loss became NaN or infinite; the last good checkpoint is kept.
    #[error("{stage} step {step}: {what} is not finite ({value}); the last good checkpoint is kept in {}", checkpoint.display())]
    NotFinite {
        stage: String,
        step: u64,
        what: String,
        value: f64,
        checkpoint: PathBuf,
    },
}

impl TrainError {
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> TrainError {
        let path = path.into();
        move |source| TrainError::Io { path, source }
    }

    pub fn torch(context: impl Into<String>) -> impl FnOnce(tch::TchError) -> TrainError {
        let context = context.into();
        move |source| TrainError::Torch { context, source }
    }
}
