//! `aigen features inspect`: what a feature file holds (format, entries, D, dtype, first keys),
//! and with `--check` whether every entry decodes to 36 finite rows.

use crate::Outcome;
use aigen_data::features::{open_store, FeatureFormat, OpenOptions, TsvIndex};
use std::collections::BTreeSet;
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum FeaturesCommand {
    /// Summarise a feature file (.tsv, .hdf5/.h5, .safetensors). Shapes of all entries are
    /// checked on open; `--check` also decodes every entry. Exit 0 clean, 1 entries that fail
    /// to decode or hold non-finite values, 2 unusable file.
    Inspect(InspectArgs),
    /// ResNet features of `<scan>/<viewpoint>_rgb/<ix>.jpg` views into a feature file
    /// (resumable; see `features_extract.rs`).
    #[cfg(feature = "model")]
    Extract(super::features_extract::ExtractArgs),
}

#[derive(clap::Args)]
pub struct InspectArgs {
    pub file: PathBuf,
    /// Decode every entry and report the ones that fail or contain NaN/inf.
    #[arg(long)]
    pub check: bool,
    /// Require this feature width D (e.g. 2048 for ResNet-152, 768 for ViT-B/16).
    #[arg(long)]
    pub expect_dim: Option<usize>,
    /// Read the file as this format instead of guessing from the extension.
    #[arg(long, value_parser = ["tsv", "hdf5", "safetensors"])]
    pub format: Option<String>,
    /// Persist a TSV's byte-offset index here and reuse it while the TSV is unchanged.
    #[arg(long)]
    pub index: Option<PathBuf>,
    /// How many keys to list.
    #[arg(long, default_value_t = 5)]
    pub keys: usize,
}

pub fn run(c: FeaturesCommand) -> anyhow::Result<Outcome> {
    match c {
        FeaturesCommand::Inspect(args) => inspect(args),
        #[cfg(feature = "model")]
        FeaturesCommand::Extract(args) => super::features_extract::run(args),
    }
}

fn inspect(args: InspectArgs) -> anyhow::Result<Outcome> {
    let options = OpenOptions {
        expected_dim: args.expect_dim,
        tsv_index: args.index.map(TsvIndex::File).unwrap_or_default(),
        format: args.format.as_deref().map(|f| match f {
            "tsv" => FeatureFormat::Tsv,
            "hdf5" => FeatureFormat::Hdf5,
            _ => FeatureFormat::Safetensors,
        }),
    };
    let started = std::time::Instant::now();
    // The library error already names the file and key.
    let store = open_store(&args.file, &options)?;
    let opened = started.elapsed();
    let info = store.info();
    let scans: BTreeSet<_> = store.keys().iter().map(|k| &k.scan).collect();
    let dtypes: Vec<String> = info.dtypes.iter().map(|d| d.to_string()).collect();
    println!("file: {}", info.source_name);
    println!("format: {}", info.format);
    println!("entries: {} in {} scans", info.count, scans.len());
    println!("shape per entry: 36 x {}", info.dim);
    println!("stored dtype: {} (read as float32)", dtypes.join(", "));
    println!("opened in {:.2} s", opened.as_secs_f64());
    println!("first keys:");
    for k in store.keys().iter().take(args.keys) {
        println!("  {k}");
    }
    if !args.check {
        return Ok(Outcome::Ok);
    }

    let bar = indicatif::ProgressBar::new(store.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("checking {bar:40} {pos}/{len} {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let started = std::time::Instant::now();
    let mut failed = Vec::new();
    let mut non_finite = Vec::new();
    for key in store.keys() {
        match store.get_key(key) {
            Ok(f) => {
                let bad = f.as_slice().iter().filter(|v| !v.is_finite()).count();
                if bad > 0 {
                    non_finite.push((key.to_string(), bad));
                }
            }
            Err(e) => failed.push(e.to_string()),
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    println!(
        "checked {} entries in {:.2} s",
        store.len(),
        started.elapsed().as_secs_f64()
    );
    for e in &failed {
        println!("error: {e}");
    }
    for (key, n) in &non_finite {
        println!(
            "non-finite: {}: key `{key}`: {n} NaN/inf values",
            info.source_name
        );
    }
    if failed.is_empty() && non_finite.is_empty() {
        println!("all entries decode to 36 x {} finite values", info.dim);
        Ok(Outcome::Ok)
    } else {
        println!(
            "{} entries failed to decode, {} hold non-finite values",
            failed.len(),
            non_finite.len()
        );
        Ok(Outcome::Findings)
    }
}
