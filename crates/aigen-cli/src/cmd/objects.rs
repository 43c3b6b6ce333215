//! `aigen objects check` and `aigen objects import`: detector output in, the documented
//! detections format (docs/formats.md, "Detections") out, every bad record named.

use crate::Outcome;
use aigen_data::detections::{self, LabelMap};
use aigen_data::objects::ObjectTable;
use aigen_data::GraphSet;
use anyhow::Context;
use std::path::{Path, PathBuf};

pub use super::inputs::ObjectArgs;

#[derive(clap::Subcommand)]
pub enum ObjectsCommand {
    /// Validate an object source (detections, REVERIE boxes) and count what it holds.
    Check(CheckArgs),
    /// Convert a detector's output into the detections format.
    #[command(subcommand)]
    Import(ImportCommand),
}

#[derive(clap::Args)]
pub struct CheckArgs {
    /// A detections file, a directory of them (or of HM3D-AutoVLN per-scan folders), or
    /// REVERIE boxes.
    pub path: PathBuf,
    /// Also check that every viewpoint is a viewpoint of these `<scan>_connectivity.json`.
    #[arg(long)]
    pub connectivity: Option<PathBuf>,
    #[command(flatten)]
    pub objects: ObjectArgs,
}

#[derive(clap::Subcommand)]
pub enum ImportCommand {
    /// COCO detection results (`[{image_id, category_id, bbox, score}]`) with the COCO file
    /// that names the images and categories.
    Coco(CocoArgs),
    /// COCO-panoptic segment lists (`annotations[].segments_info[]` with `bbox`), as
    /// detectron2 and Mask2Former write them.
    Panoptic(PanopticArgs),
}

#[derive(clap::Args)]
pub struct CocoArgs {
    /// The results list.
    #[arg(long)]
    pub results: PathBuf,
    /// The COCO file of the images (`images[].file_name` as `<scan>/<viewpoint>_rgb/<ix>.jpg`)
    /// and, unless --labels, the categories.
    #[arg(long)]
    pub images: PathBuf,
    /// Class names by category id, instead of the images file's `categories` (a JSON list,
    /// an object {"<id>": name} or a Hugging Face config.json with id2label).
    #[arg(long, value_name = "FILE")]
    pub labels: Option<PathBuf>,
    /// The detections file to write (JSON lines, one per viewpoint).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(clap::Args)]
pub struct PanopticArgs {
    /// The panoptic JSON (`annotations[]`, with `images[]` when annotations name images by id).
    #[arg(long)]
    pub segments: PathBuf,
    /// Class names [default: the file's `categories`, else ADE20K-150].
    #[arg(long, value_name = "FILE")]
    pub labels: Option<PathBuf>,
    /// The detections file to write (JSON lines, one per viewpoint).
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(c: ObjectsCommand) -> anyhow::Result<Outcome> {
    match c {
        ObjectsCommand::Check(args) => check(args),
        ObjectsCommand::Import(ImportCommand::Coco(a)) => {
            let labels = a.labels.as_deref().map(LabelMap::from_file).transpose()?;
            let lines = detections::import::coco(&a.results, &a.images, labels.as_ref())?;
            write_lines(&a.out, &lines)
        }
        ObjectsCommand::Import(ImportCommand::Panoptic(a)) => {
            let labels = a.labels.as_deref().map(LabelMap::from_file).transpose()?;
            let lines = detections::import::panoptic(&a.segments, labels.as_ref())?;
            write_lines(&a.out, &lines)
        }
    }
}

fn check(args: CheckArgs) -> anyhow::Result<Outcome> {
    let (table, report) = ObjectTable::load_with(&args.path, &args.objects.options()?)
        .with_context(|| format!("reading objects {}", args.path.display()))?;
    let mut unknown = Vec::new();
    if let Some(dir) = &args.connectivity {
        let mut graphs = GraphSet::new(dir);
        for (key, _) in table.iter() {
            let Some((scan, vp)) = aigen_data::objects::split_key(key) else {
                continue;
            };
            let graph = graphs.get(&aigen_data::ScanId::from(scan), key)?;
            if !graph.contains(&aigen_data::ViewpointId::from(vp)) {
                unknown.push(key.to_owned());
            }
        }
    }
    let mut names = std::collections::BTreeMap::<&str, usize>::new();
    for (_, objects) in table.iter() {
        for o in objects {
            *names.entry(o.name.as_str()).or_default() += 1;
        }
    }
    let mut top: Vec<(&str, usize)> = names.into_iter().collect();
    top.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
    let summary = serde_json::json!({
        "path": args.path.display().to_string(),
        "viewpoints": table.len(),
        "objects": table.entry_count(),
        "classes": top.len(),
        "most_common": top.iter().take(10).map(|(n, c)| serde_json::json!([n, c])).collect::<Vec<_>>(),
        "detections": report,
        "unknown_viewpoints": unknown.len(),
    });
    println!("{summary}");
    if !unknown.is_empty() {
        eprintln!(
            "{} viewpoint(s) of {} are not included viewpoints of the graphs in {}: {}",
            unknown.len(),
            args.path.display(),
            args.connectivity.unwrap().display(),
            unknown
                .iter()
                .take(5)
                .cloned()
                .collect::<Vec<_>>()
                .join(", ")
        );
        return Ok(Outcome::Findings);
    }
    Ok(Outcome::Ok)
}

fn write_lines(out: &Path, lines: &[serde_json::Value]) -> anyhow::Result<Outcome> {
    let mut text = String::new();
    let mut boxes = 0;
    for l in lines {
        boxes += l["bboxes"].as_array().map_or(0, Vec::len);
        text.push_str(&l.to_string());
        text.push('\n');
    }
    aigen_data::json::write_atomic(out, text.as_bytes())?;
    tracing::info!(
        "wrote {} viewpoint(s), {boxes} box(es) to {}",
        lines.len(),
        out.display()
    );
    Ok(Outcome::Ok)
}
