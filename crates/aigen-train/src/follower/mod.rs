//! The follower of the speaker-follower loop: a navigation agent trained here, on graphs and
//! object names, so the toolkit can tell whether its instructions help a navigator.
//!
//! - [`config`]: the TOML configuration and presets.
//! - [`env`]: viewpoints, candidates and the shortest-path teacher, precomputed.
//! - [`data`]: items from annotation files and from `aigen generate` output.
//! - [`rollout`]: one batch walked under teacher forcing, student forcing or greedily.
//! - [`trainer`]: imitation learning, evaluation on validation splits with `aigen nav-eval`'s
//!   metrics, best model by SPL, resumable bit for bit.
//! - [`infer`]: a model directory, predictions in the R2R results format, and the
//!   navigation-grounded score of generated instructions.
//! - [`filter`]: SRDF's filter, generated instructions kept when the follower retraces their
//!   paths.

pub mod config;
pub mod data;
pub mod env;
pub mod filter;
pub mod infer;
pub mod rollout;
pub mod trainer;

pub use config::FollowerTrainConfig;
pub use infer::{FollowerModelDir, PredictedPath};
pub use trainer::FollowerTrainer;
