//! AIGeN's training on tch: MLE pretraining of the generator, then adversarial fine-tuning with
//! a BERT discriminator through Gumbel-softmax; resumable bit for bit, observable through
//! `log.jsonl` and an [`trainer::Observer`].

pub mod augment;
pub mod config;
pub mod critic;
pub mod dataset;
pub mod error;
pub mod follower;
pub mod optim;
pub mod run;
pub mod trainer;

pub use config::TrainConfig;
pub use error::{Result, TrainError};
pub use trainer::{Limits, Observer, Silent, Trainer};
