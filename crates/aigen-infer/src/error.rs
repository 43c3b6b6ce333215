//! The inference crate's error type: model-directory problems name the file, input problems
//! the trajectory, setting problems the setting.

use std::path::PathBuf;

pub type Result<T, E = InferError> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum InferError {
    #[error(transparent)]
    Data(#[from] aigen_data::DataError),
    #[error(transparent)]
    Model(#[from] aigen_model::ModelError),
    /// A model directory that is incomplete or whose parts do not belong together.
    #[error("model directory {}: {message}", path.display())]
    ModelDir { path: PathBuf, message: String },
    /// A generation setting out of range or inconsistent with another one.
    #[error("setting `{setting}`: {message}")]
    Setting { setting: String, message: String },
    /// A trajectory the model cannot be prompted with, or an input a follower cannot walk.
    #[error("{0}")]
    Input(String),
    #[error("libtorch error in {context}: {source}")]
    Torch {
        context: String,
        #[source]
        source: tch::TchError,
    },
}

impl InferError {
    pub fn torch(context: impl Into<String>) -> impl FnOnce(tch::TchError) -> InferError {
        let context = context.into();
        move |source| InferError::Torch { context, source }
    }

    pub fn setting(setting: &str, message: impl Into<String>) -> Self {
        InferError::Setting {
            setting: setting.into(),
            message: message.into(),
        }
    }
}
