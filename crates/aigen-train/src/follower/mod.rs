//! Training the follower of the speaker-follower loop: a navigation agent trained here, on
//! graphs and object names, so the toolkit can tell whether its instructions help a navigator.
//! Walking with it (environment, items, the walk itself, model directories) lives in
//! [`aigen_infer::follower`]; training walks the same way and asks for the losses.
//!
//! - [`config`]: the TOML configuration and presets.
//! - [`data`]: the splits, objects, graphs, tokenizer and augmentation a run reads.
//! - [`trainer`]: imitation learning, evaluation on validation splits with `aigen nav-eval`'s
//!   metrics, best model by SPL, resumable bit for bit.

pub mod config;
pub mod data;
pub mod trainer;

pub use config::FollowerTrainConfig;
pub use trainer::FollowerTrainer;
