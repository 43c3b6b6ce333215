//! One module per subcommand: each has an `Args` struct (clap) and a `run` that turns it into
//! library calls. Libraries never see clap types.

#[cfg(feature = "model")]
pub mod bench;
#[cfg(feature = "model")]
pub mod bench_generate;
#[cfg(feature = "model")]
pub mod chooser;
#[cfg(feature = "model")]
pub mod critic;
pub mod data;
pub mod demo;
pub mod eval;
#[cfg(feature = "model")]
pub mod eval_follower;
pub mod export;
pub mod features;
#[cfg(feature = "model")]
pub mod features_extract;
#[cfg(feature = "model")]
pub mod follower;
#[cfg(feature = "model")]
pub mod generate;
pub mod inputs;
pub mod nav_eval;
pub mod objects;
pub mod plot;
pub mod quickstart;
pub mod report;
pub mod sample_paths;
#[cfg(feature = "model")]
pub mod tokenizer;
#[cfg(feature = "model")]
pub mod train;

/// Keeps freed memory in the process instead of handing it back to the kernel: libtorch
/// allocates and frees buffers of tens to hundreds of MB every step (logits, gradients,
/// activations), and with glibc's defaults each one is a fresh mmap whose pages the kernel must
/// fault in and zero again: 11% of a paper-size training step (docs/benchmarks.md). Training
/// commands only: generation gained nothing and kept more memory. Off when the user sets glibc's own `MALLOC_*` tuning or
/// `AIGEN_SYSTEM_MALLOC=1`.
#[cfg(feature = "model")]
pub(crate) fn tune_allocator_for_training() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let user_set = std::env::vars_os().any(|(k, _)| {
            let k = k.to_string_lossy();
            k.starts_with("MALLOC_") || k == "AIGEN_SYSTEM_MALLOC"
        });
        if !user_set {
            // SAFETY: mallopt only changes glibc's allocation thresholds; called before any
            // thread of ours exists.
            unsafe {
                libc::mallopt(libc::M_MMAP_MAX, 0);
                libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
            }
        }
    }
}

/// The bar of a chunked job (`generate`, `follower run`): items done of those it still has.
pub fn chunk_progress(todo: u64, verb: &str, unit: &str) -> indicatif::ProgressBar {
    indicatif::ProgressBar::new(todo).with_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{verb} {{bar:30}} {{pos}}/{{len}} {unit} [{{elapsed}} < {{eta}}, {{per_sec}}]"
        ))
        .expect("valid template"),
    )
}

pub use inputs::{load_objects, DataArgs};
