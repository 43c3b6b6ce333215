//! `aigen report`: a self-contained static HTML site (index with metrics and a sortable table,
//! one page per item with the path on the map, instructions and scores, training curves) for a
//! predictions file next to its split.

use crate::Outcome;
use aigen_data::annotations::Grouping;
use aigen_metrics::evaluate::{Metric, Options};
use aigen_report::{check_report, write_report, ReportConfig};
use anyhow::bail;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// The R2R/REVERIE annotation file the predictions were made for.
    #[arg(long)]
    pub split: PathBuf,
    /// Predictions as for `aigen eval`; a numeric `score` per record is shown as the
    /// discriminator's.
    #[arg(long)]
    pub preds: PathBuf,
    /// A run directory whose `log.jsonl` is drawn as training curves.
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// Output directory (created; an earlier report there is replaced).
    #[arg(long)]
    pub out: PathBuf,
    /// Panorama views laid out as `<dir>/<scan>/<viewpoint>_rgb/<view index>.jpg`; the frontal
    /// view of each step is copied into the site.
    #[arg(long)]
    pub images: Option<PathBuf>,
    #[command(flatten)]
    pub data: super::DataArgs,
    /// Metrics (comma-separated): bleu, meteor, rouge_l, cider_d, spice.
    #[arg(long, value_delimiter = ',', default_value = "bleu,rouge_l,cider_d")]
    pub metrics: Vec<Metric>,
    /// Reference grouping: `path_id` or `id` (default: R2R by path_id, REVERIE by id).
    #[arg(long)]
    pub grouping: Option<Grouping>,
    /// meteor-1.5.jar (default: AIGEN_METEOR_JAR, else the installed pycocoevalcap's).
    #[arg(long)]
    pub meteor_jar: Option<PathBuf>,
    /// spice-1.0.jar with lib/stanford-corenlp-3.6.0*.jar next to it.
    #[arg(long)]
    pub spice_jar: Option<PathBuf>,
    /// Prompts in words from `aigen generate --explain` (`<out>.prompts.jsonl`), shown on each
    /// item's page beside the generated and human instructions.
    #[arg(long)]
    pub prompts: Option<PathBuf>,
    /// The generation job's provenance, shown on the index page [default:
    /// `<preds>.provenance.json` when it exists, as `aigen generate` writes it].
    #[arg(long)]
    pub provenance: Option<PathBuf>,
    /// Page title [default: "<predictions> on <split>"].
    #[arg(long)]
    pub title: Option<String>,
    /// Check the written site (well-formed pages, local links present, nothing from the
    /// network); exit 1 when it finds problems.
    #[arg(long)]
    pub check: bool,
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let started = Instant::now();
    let connectivity = args.data.connectivity_dir()?;
    let objects = match args.data.bboxes_path() {
        Some(p) => Some(super::load_objects(&p, &args.data.detections)?),
        None => None,
    };
    if let Some(dir) = &args.images {
        if !dir.is_dir() {
            bail!("image directory {} does not exist", dir.display());
        }
    }
    let provenance_path = args.provenance.clone().or_else(|| {
        let p = PathBuf::from(format!("{}.provenance.json", args.preds.display()));
        p.exists().then_some(p)
    });
    let provenance = match &provenance_path {
        Some(p) => Some(aigen_data::provenance::Provenance::read(p)?),
        None => None,
    };
    let config = ReportConfig {
        split: args.split,
        predictions: args.preds,
        grouping: args.grouping,
        connectivity,
        objects,
        images: args.images,
        run: args.run,
        evaluation: Options {
            metrics: args.metrics,
            meteor_jar: args.meteor_jar,
            spice_jar: args.spice_jar,
            train: None,
        },
        title: args.title,
        prompts: args.prompts,
        provenance,
    };
    let summary = write_report(&config, &args.out)?;
    eprintln!(
        "wrote {} items ({} pages, {} map layers, {} views copied{}{}) in {:.2} s",
        summary.items,
        summary.pages,
        summary.maps,
        summary.images_copied,
        if config.images.is_some() {
            format!(", {} steps without a view", summary.steps_without_image)
        } else {
            String::new()
        },
        if summary.charts > 0 {
            format!(", {} training charts", summary.charts)
        } else {
            String::new()
        },
        started.elapsed().as_secs_f64()
    );
    println!("{}", summary.index.display());
    if args.check {
        let check = check_report(&args.out)?;
        for p in &check.problems {
            eprintln!("{p}");
        }
        eprintln!(
            "checked {} pages and {} local references: {} problems",
            check.pages,
            check.local_references,
            check.problems.len()
        );
        if !check.problems.is_empty() {
            return Ok(Outcome::Findings);
        }
    }
    Ok(Outcome::Ok)
}
