//! `aigen data validate` and `aigen data stats`.

use crate::Outcome;
use aigen_data::annotations::load_episodes;
use aigen_data::objects::ObjectTable;
use aigen_data::stats::{file_stats, FileStats};
use aigen_data::validate::validate_episodes;
use aigen_data::GraphSet;

use std::path::{Path, PathBuf};

#[derive(clap::Subcommand)]
pub enum DataCommand {
    /// Check annotation files against the navigation graphs: viewpoints exist, consecutive
    /// viewpoints are connected, `distance` equals the path length, REVERIE targets are visible
    /// at the end. Exit 0 clean, 1 problems found, 2 unusable input.
    Validate(Sources),
    /// Counts per file, path lengths, instruction lengths and target objects.
    Stats(StatsArgs),
}

#[derive(clap::Args)]
pub struct Sources {
    /// R2R or REVERIE annotation files (JSON lists).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    #[command(flatten)]
    pub data: super::DataArgs,
    /// Print findings as JSON lines instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args)]
pub struct StatsArgs {
    #[command(flatten)]
    pub sources: Sources,
}

impl Sources {
    fn graphs(&self) -> anyhow::Result<GraphSet> {
        Ok(GraphSet::new(self.data.connectivity_dir()?))
    }

    fn objects(&self) -> anyhow::Result<Option<ObjectTable>> {
        self.data.objects()
    }
}

fn name(p: &Path) -> String {
    p.display().to_string()
}

/// An annotation file's episodes; an empty list is unusable input, not a clean file (its
/// statistics would be zeros and its validation vacuous).
fn load_some(file: &Path) -> anyhow::Result<Vec<aigen_data::Episode>> {
    let episodes = load_episodes(file)?;
    if episodes.is_empty() {
        anyhow::bail!(
            "{}: no records (an empty list): nothing to check",
            file.display()
        );
    }
    Ok(episodes)
}

pub fn run(c: DataCommand) -> anyhow::Result<Outcome> {
    match c {
        DataCommand::Validate(s) => validate(&s),
        DataCommand::Stats(a) => stats(&a.sources),
    }
}

fn validate(s: &Sources) -> anyhow::Result<Outcome> {
    let mut graphs = s.graphs()?;
    let objects = s.objects()?;
    let mut total = 0;
    for file in &s.files {
        let episodes = load_some(file)?;
        let findings = validate_episodes(&name(file), &episodes, &mut graphs, objects.as_ref())?;
        for f in &findings {
            if s.json {
                println!("{}", serde_json::to_string(f)?);
            } else {
                println!("{f}");
            }
        }
        eprintln!(
            "{}: {} records, {} finding(s){}",
            name(file),
            episodes.len(),
            findings.len(),
            if objects.is_none() && episodes.iter().any(|e| e.obj_id.is_some()) {
                " (REVERIE visibility not checked: no --bboxes)"
            } else {
                ""
            }
        );
        total += findings.len();
    }
    Ok(if total == 0 {
        Outcome::Ok
    } else {
        Outcome::Findings
    })
}

fn stats(s: &Sources) -> anyhow::Result<Outcome> {
    let mut graphs = s.graphs().ok();
    let objects = s.objects()?;
    let mut all: Vec<FileStats> = Vec::new();
    for file in &s.files {
        let episodes = load_some(file)?;
        all.push(file_stats(
            &name(file),
            &episodes,
            graphs.as_mut(),
            objects.as_ref(),
        )?);
    }
    if s.json {
        println!("{}", serde_json::to_string_pretty(&all)?);
        return Ok(Outcome::Ok);
    }
    for st in &all {
        println!("{} ({})", st.file, st.dataset);
        println!(
            "  items {}  paths {}  instructions {}  scans {}  start-only {}",
            st.items, st.paths, st.instructions, st.scans, st.start_only_items
        );
        let v = &st.path_viewpoints;
        println!(
            "  viewpoints/path   min {:.0}  mean {:.2}  max {:.0}",
            v.min, v.mean, v.max
        );
        if let Some(l) = &st.path_length_m {
            println!(
                "  path length (m)   min {:.2}  mean {:.2}  max {:.2}",
                l.min, l.mean, l.max
            );
        }
        let w = &st.instruction_words;
        println!(
            "  words/instruction min {:.0}  mean {:.2}  max {:.0}",
            w.min, w.mean, w.max
        );
        if let Some(n) = st.target_objects {
            println!("  target objects    {n}");
        }
        if !st.top_target_names.is_empty() {
            let top: Vec<String> = st
                .top_target_names
                .iter()
                .map(|(n, c)| format!("{n} {c}"))
                .collect();
            println!("  top targets       {}", top.join(", "));
        }
    }
    Ok(Outcome::Ok)
}
