//! The models of aigen on tch (libtorch): a GPT-2 instruction generator and a BERT
//! discriminator conditioned on a trajectory prefix, with Hugging Face-compatible weights,
//! incremental decoding and a differentiable Gumbel-softmax bridge between the two.

pub mod bert;
pub mod config;
pub mod error;
pub mod gpt2;
pub mod hf;
mod layers;
pub mod weights;

pub use error::{ModelError, Result};
