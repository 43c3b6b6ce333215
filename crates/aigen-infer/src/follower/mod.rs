//! Using a trained follower (the navigator of the speaker-follower loop; `aigen-train`
//! trains it on the same walk).
//!
//! - [`env`]: viewpoints, candidates and the shortest-path teacher, precomputed per scan.
//! - [`items`]: one item per instruction, from annotation files and from `aigen generate`
//!   output, checked against the graphs.
//! - [`walk`]: one batch walked (observe, choose, advance, ground) under teacher forcing,
//!   student forcing or greedily; training asks it for losses too.
//! - [`model`]: the model directory, greedy walks and the R2R results format.
//! - [`job`]: walking a whole file in chunks that resume after a kill, to the same bytes.
//! - [`score`]: the navigation-grounded score of generated instructions.
//! - [`filter`]: SRDF's filter, generated instructions kept when the follower retraces them.

pub mod env;
pub mod filter;
pub mod items;
pub mod job;
pub mod model;
pub mod score;
pub mod walk;

pub use model::{FollowerModelDir, PredictedPath};
