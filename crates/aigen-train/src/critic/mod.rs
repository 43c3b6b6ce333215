//! The trajectory–instruction critic (issue #29): AIGeN's discriminator trained on its own to
//! tell an instruction written for a trajectory from labelled negatives of named kinds
//! ([`negatives`]), evaluated by ROC-AUC per kind beside two rules with no learning
//! ([`eval`]), written as a model directory (`aigen_infer::critic`) that `aigen critic score` and
//! `aigen generate --critic` read.

pub mod data;
pub mod eval;
pub mod negatives;
pub mod train;

pub use aigen_infer::critic::{Critic, Row, CRITIC_MARKER};
pub use negatives::{CriticItem, NegativeKind, NegativePool, PoolIndex};
pub use train::CriticTrainer;
