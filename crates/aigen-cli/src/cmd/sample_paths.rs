//! `aigen sample-paths`: HM3D-AutoVLN-style trajectories on connectivity graphs.

use crate::Outcome;
use aigen_data::sample::{sample_scan, write_trajectories_jsonl, SampleConfig};
use aigen_data::{GraphSet, ScanId};
use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Directory of `<scan>_connectivity.json` files (Matterport3D or HM3D-AutoVLN).
    #[arg(long)]
    pub connectivity: PathBuf,
    /// Object source: REVERIE `BBoxes.json` (merged), a directory of per-viewpoint box files,
    /// or detections (docs/formats.md, "Detections": a `.jsonl`, a directory of them, or
    /// HM3D-AutoVLN's per-scan `obj2d_ade20k/<scan>/` folders).
    #[arg(long)]
    pub objects: PathBuf,
    #[command(flatten)]
    pub detections: super::objects::ObjectArgs,
    /// Output JSON-lines file (one trajectory a line).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Distinct paths per scan (fewer when a scan has not that many).
    #[arg(long, default_value_t = 100)]
    pub per_scan: usize,
    #[arg(long, default_value_t = 3)]
    pub min_hops: usize,
    #[arg(long, default_value_t = 6)]
    pub max_hops: usize,
    #[arg(long, default_value_t = 5.0)]
    pub min_length_m: f64,
    #[arg(long, default_value_t = 20.0)]
    pub max_length_m: f64,
    /// Scans to leave out (repeatable, or a file with one scan id a line via `--exclude-file`).
    #[arg(long)]
    pub exclude: Vec<String>,
    #[arg(long)]
    pub exclude_file: Option<PathBuf>,
    /// Only these scans (default: every connectivity file in the directory).
    #[arg(long)]
    pub scans: Vec<String>,
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    if args.min_hops > args.max_hops || args.min_length_m > args.max_length_m {
        bail!("empty range: --min-hops/--max-hops or --min-length-m/--max-length-m");
    }
    let mut exclude: std::collections::BTreeSet<ScanId> = args
        .exclude
        .iter()
        .map(|s| ScanId::from(s.as_str()))
        .collect();
    if let Some(f) = &args.exclude_file {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
        exclude.extend(
            text.lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .map(ScanId::from),
        );
    }
    let objects = super::load_objects(&args.objects, &args.detections)?;
    let mut graphs = GraphSet::new(&args.connectivity);
    let scans: Vec<ScanId> = if args.scans.is_empty() {
        graphs.available_scans()?
    } else {
        args.scans
            .iter()
            .map(|s| ScanId::from(s.as_str()))
            .collect()
    };
    if scans.is_empty() {
        bail!(
            "no `<scan>_connectivity.json` files in {}",
            args.connectivity.display()
        );
    }
    let config = SampleConfig {
        seed: args.seed,
        per_scan: args.per_scan,
        min_hops: args.min_hops,
        max_hops: args.max_hops,
        min_length_m: args.min_length_m,
        max_length_m: args.max_length_m,
        exclude,
    };
    let bar = ProgressBar::new(scans.len() as u64).with_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} scans {msg} [{elapsed} < {eta}]")
            .expect("valid template"),
    );
    let mut all = Vec::new();
    for scan in &scans {
        let g = graphs.get(scan, "--scans")?;
        all.extend(sample_scan(g, &objects, &config));
        bar.set_message(format!("{} paths", all.len()));
        bar.inc(1);
    }
    bar.finish_and_clear();
    write_trajectories_jsonl(&args.out, &all)?;
    eprintln!(
        "wrote {} trajectories over {} scans to {}",
        all.len(),
        scans.len() - config.exclude.iter().filter(|s| scans.contains(s)).count(),
        args.out.display()
    );
    Ok(Outcome::Ok)
}
