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
#[cfg(feature = "model")]
pub mod progress;
pub mod quickstart;
pub mod report;
pub mod sample_paths;
#[cfg(feature = "model")]
pub mod tokenizer;
#[cfg(feature = "model")]
pub mod train;

pub use inputs::{load_objects, DataArgs};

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

/// Does a chunked job's `pending` chunks (`generate`, `follower run`) under a progress bar of
/// the items they hold.
#[cfg(feature = "model")]
pub fn run_chunks(
    job: &mut impl aigen_infer::job::ChunkedJob,
    pending: Vec<usize>,
    verb: &str,
    unit: &str,
) -> anyhow::Result<()> {
    let todo: u64 = pending.iter().map(|&c| job.chunk_len(c) as u64).sum();
    let bar = indicatif::ProgressBar::new(todo).with_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{verb} {{bar:30}} {{pos}}/{{len}} {unit} [{{elapsed}} < {{eta}}, {{per_sec}}]"
        ))
        .expect("valid template"),
    );
    for c in pending {
        job.run_chunk(c)?;
        bar.inc(job.chunk_len(c) as u64);
    }
    bar.finish_and_clear();
    Ok(())
}

/// What a `--shard K/N` job says when its chunks are done: how many are missing overall and
/// the command (`merge`) that joins them once every shard is done.
#[cfg(feature = "model")]
pub fn say_shard_done(job: &impl aigen_infer::job::ChunkedJob, merge: &str, out: &std::path::Path) {
    eprintln!(
        "shard done; {} chunk(s) of {} still missing overall; when all shards are done: {merge} --shards {} --out {}",
        job.missing().len(),
        job.plan_info().chunk_count(),
        job.shard_dir().display(),
        out.display()
    );
}

/// The store `--features` names, for a reader of image features of `width` (`None`: nothing
/// reads them): required when something reads them, refused when nothing does (rather than
/// opened and ignored), its width checked. `reader` names who reads them, `nobody` says who
/// does not, in errors.
pub fn features_for(
    path: Option<&std::path::Path>,
    width: Option<usize>,
    reader: &str,
    nobody: &str,
) -> anyhow::Result<Option<Box<dyn aigen_data::features::FeatureStore>>> {
    use anyhow::Context;
    match (path, width) {
        (Some(p), Some(dim)) => {
            let options = aigen_data::features::OpenOptions {
                expected_dim: Some(dim),
                ..Default::default()
            };
            aigen_data::features::open_store(p, &options)
                .with_context(|| format!("--features {} ({reader} reads width {dim})", p.display()))
                .map(Some)
        }
        (None, Some(dim)) => {
            anyhow::bail!("{reader} reads image features (width {dim}): give --features <file>")
        }
        (Some(p), None) => {
            anyhow::bail!("--features {}: {nobody}; leave --features out", p.display())
        }
        (None, None) => Ok(None),
    }
}

/// Peak resident memory of this process so far (VmHWM), bytes.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// A `ValueEnum` value as the command line spells it (for messages and JSON records).
pub fn value_name<T: clap::ValueEnum>(v: &T) -> String {
    v.to_possible_value()
        .expect("no value is skipped")
        .get_name()
        .to_owned()
}
