//! `aigen nav-eval`: score an agent's trajectories on an R2R or REVERIE split (TL, NE, SR, OSR,
//! SPL, nDTW, SDTW on R2R; TL, SR, OSR, SPL, RGS, RGSPL on REVERIE).

use crate::Outcome;
use aigen_data::annotations::load_episodes;
use aigen_data::{Dataset, GraphSet};
use aigen_metrics::nav::{load_predictions, NavEvaluator, NavJsonReport, NavReport, Unit};
use anyhow::bail;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// The agent's results: R2R format `[{instr_id, trajectory: [[viewpoint, heading,
    /// elevation], ...]}]` or DUET's `[{instr_id, trajectory: [[viewpoints], ...], pred_objid}]`.
    pub predictions: PathBuf,
    /// The annotation file the agent ran on (R2R or REVERIE, with ground-truth paths).
    #[arg(long)]
    pub split: PathBuf,
    #[command(flatten)]
    pub data: super::DataArgs,
    /// Also write the scores as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Print (and write to the JSON) the scores of every instruction.
    #[arg(long)]
    pub per_item: bool,
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let started = Instant::now();
    let graphs_dir = args.data.connectivity_dir()?;
    let episodes = load_episodes(&args.split)?;
    let mut graphs = GraphSet::new(graphs_dir);
    check_reference(&args.split, &episodes, &mut graphs)?;
    let dataset = episodes.first().map(|e| e.dataset);
    let objects = if dataset == Some(Dataset::Reverie) {
        let Some(path) = args.data.bboxes_path() else {
            bail!(
                "{} is a REVERIE split: give --bboxes <BBoxes.json> (where targets are visible)",
                args.split.display()
            );
        };
        Some(super::load_objects(&path, &args.data.detections)?.object_viewpoints())
    } else {
        None
    };
    let evaluator = NavEvaluator::new(&args.split, &episodes, objects.as_ref())?;
    let predictions = load_predictions(&args.predictions)?;
    let report = evaluator.evaluate(&args.predictions, &predictions, &mut graphs)?;
    tracing::info!(
        "scored {} trajectories in {:.0?}",
        report.per_item.len(),
        started.elapsed()
    );
    print_table(&args, &report);
    let s = &report.summary;
    if let Some(n) = s.rgs_without_success.filter(|&n| n > 0) {
        tracing::warn!(
            "{n} item(s) name the right object but stop where it is not visible: RGS counts them \
             0 (DUET's evaluator would count them 1)"
        );
    }
    if let Some(n) = s.without_pred_objid.filter(|&n| n > 0) {
        tracing::warn!("{n} of {} item(s) have no `pred_objid` (RGS 0)", s.items);
    }
    if let Some(out) = &args.json {
        let value = NavJsonReport {
            split: args.split.display().to_string(),
            predictions: args.predictions.display().to_string(),
            summary: &report.summary,
            per_item: args.per_item.then_some(report.per_item.as_slice()),
        };
        aigen_data::json::write_atomic(out, serde_json::to_string_pretty(&value)?.as_bytes())?;
        tracing::info!("wrote {}", out.display());
    }
    Ok(Outcome::Ok)
}

/// The reference paths are checked as `aigen data validate` checks them: a ground-truth path
/// through unknown or unconnected viewpoints, or with a wrong `distance`, would be scored as if
/// it were right (nDTW against a path that jumps). Target visibility is the evaluator's own check.
fn check_reference(
    split: &std::path::Path,
    episodes: &[aigen_data::Episode],
    graphs: &mut GraphSet,
) -> anyhow::Result<()> {
    use aigen_data::validate::{validate_episodes, FindingKind};
    let findings: Vec<_> = validate_episodes(&split.display().to_string(), episodes, graphs, None)?
        .into_iter()
        .filter(|f| {
            matches!(
                f.kind,
                FindingKind::UnknownScan
                    | FindingKind::UnknownViewpoint
                    | FindingKind::NotConnected
                    | FindingKind::DistanceMismatch
            )
        })
        .collect();
    if let Some(first) = findings.first() {
        bail!(
            "the reference split is not valid ({} finding(s); `aigen data validate` lists them all), e.g. {first}",
            findings.len()
        );
    }
    Ok(())
}

fn print_table(args: &Args, report: &NavReport) {
    let s = &report.summary;
    println!(
        "{} {}: {} instructions ({})",
        s.dataset.name(),
        args.split.display(),
        s.items,
        args.predictions.display()
    );
    let metrics = s.metrics();
    if args.per_item {
        let header: Vec<String> = metrics.iter().map(|m| label(m.0, m.2)).collect();
        println!("{:<24} {}", "instr_id", columns(&header));
        for item in &report.per_item {
            println!(
                "{:<24} {}",
                item.instr_id,
                columns(&values(&item.metrics()))
            );
        }
        println!("{:<24} {}", "mean", columns(&values(&metrics)));
    } else {
        for (name, value, unit) in &metrics {
            println!(
                "{:<10} {:>8}",
                label(name, *unit),
                format_value(*value, *unit)
            );
        }
    }
}

fn label(name: &str, unit: Unit) -> String {
    match unit {
        Unit::Metres => format!("{name} (m)"),
        Unit::Rate => format!("{name} (%)"),
    }
}

/// Metres with 2 decimals; rates ×100 with 2 decimals, as papers print them.
fn format_value(value: f64, unit: Unit) -> String {
    match unit {
        Unit::Metres => format!("{value:.2}"),
        Unit::Rate => format!("{:.2}", 100.0 * value),
    }
}

fn values(metrics: &[(&str, f64, Unit)]) -> Vec<String> {
    metrics
        .iter()
        .map(|&(_, v, u)| format_value(v, u))
        .collect()
}

fn columns(cells: &[String]) -> String {
    cells
        .iter()
        .map(|c| format!("{c:>9}"))
        .collect::<Vec<_>>()
        .join(" ")
}
