//! One module per subcommand: each has an `Args` struct (clap) and a `run` that turns it into
//! library calls. Libraries never see clap types.

#[cfg(feature = "model")]
pub mod bench;
pub mod data;
pub mod demo;
pub mod eval;
pub mod export;
pub mod features;
#[cfg(feature = "model")]
pub mod features_extract;
#[cfg(feature = "model")]
pub mod generate;
pub mod nav_eval;
pub mod plot;
pub mod quickstart;
pub mod report;
pub mod sample_paths;
#[cfg(feature = "model")]
pub mod tokenizer;
#[cfg(feature = "model")]
pub mod train;
