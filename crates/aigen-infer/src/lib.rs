//! Inference for aigen: a trained model directory ([`model`]), the prompt a trajectory becomes
//! ([`conditioning`]), and generation jobs that resume, shard and merge to the same bytes
//! ([`job`]); a trained follower's walks, jobs and scores ([`follower`]). The training crate
//! builds its prompts and walks its follower here too; nothing here needs it.

pub mod chooser;
pub mod conditioning;
pub mod critic;
pub mod error;
pub mod extract;
pub mod follower;
pub mod job;
pub mod model;
pub mod seed;
pub mod task;

pub use error::{InferError, Result};
pub use job::{Job, JobSettings, Provenance, Summary};
pub use model::{GenerateOptions, Model};
