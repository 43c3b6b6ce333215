//! `aigen plot <run-dir>`: one SVG line chart per numeric field of the run's `log.jsonl`
//! (losses, D(real)/D(fake), learning rate, validation metrics), one line per stage.
//! The charts are the report's own SVG (`aigen_report::curves`), written as standalone files.

use crate::Outcome;
use aigen_data::json::write_atomic;
use anyhow::{bail, Context};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A run directory written by `aigen train` (holds `log.jsonl`).
    pub run: PathBuf,
    /// Output directory [default: <run>/plots].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let log = aigen_report::curves::load_run_log(&args.run)?;
    if log.series.is_empty() {
        bail!("{}: no numeric fields to plot", log.path.display());
    }
    let out = args.out.clone().unwrap_or_else(|| args.run.join("plots"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    for (k, series) in log.series.iter().enumerate() {
        let html = aigen_report::curves::chart_html(series, &format!("c{k}"));
        let start = html.find("<svg").context("chart without <svg>")?;
        let end = html.find("</svg>").context("chart without </svg>")? + "</svg>".len();
        let name: String = series
            .field
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '_' {
                    c
                } else {
                    '-'
                }
            })
            .collect();
        let svg = format!(
            "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n{}\n",
            &html[start..end]
        );
        write_atomic(&out.join(format!("{name}.svg")), svg.as_bytes())?;
    }
    eprintln!(
        "wrote {} charts ({} log records) to {}",
        log.series.len(),
        log.records,
        out.display()
    );
    Ok(Outcome::Ok)
}
