//! The models of aigen on tch (libtorch): a GPT-2 instruction generator and a BERT
//! discriminator conditioned on a trajectory prefix, with Hugging Face-compatible weights,
//! incremental decoding and a differentiable Gumbel-softmax bridge between the two.

pub mod batch;
pub mod bert;
pub mod clip;
pub mod config;
pub mod continuous;
pub mod copy;
pub mod decode;
pub mod device;
pub mod discriminator;
pub mod error;
pub mod follower;
pub mod generator;
pub mod gpt2;
pub mod gumbel;
pub mod hf;
pub use aigen_pixels::jpeg;
mod layers;
pub mod model_dir;
pub mod prefix;
pub mod resnet;
pub mod tokenize;
pub mod weights;

pub use error::{ModelError, Result};

/// libtorch's random generator is process-global: code that seeds it and then draws from it
/// (weight initialisation, dropout) holds this lock, so that two users in one process (tests
/// running in parallel, threads) cannot interleave their draws and break "same seed, same result".
pub fn torch_rng_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}
