//! `aigen quickstart`: the main job on the embedded demo world. It builds the synthetic world,
//! writes it in the real file formats, validates it the way `aigen data validate` validates real
//! annotations and summarises it. Each pipeline stage (training, generation, evaluation) is
//! added here as it lands.

use crate::cmd::demo::WorldArgs;
use crate::Outcome;
use aigen_data::annotations::load_episodes;
use aigen_data::demo::DemoWorld;
use aigen_data::objects::ObjectTable;
use aigen_data::stats::file_stats;
use aigen_data::validate::validate_episodes;
use aigen_data::GraphSet;
use anyhow::{bail, Context};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Working directory for the demo world and everything the pipeline writes.
    #[arg(long, default_value = "aigen-quickstart")]
    pub out: PathBuf,
    #[command(flatten)]
    pub world: WorldArgs,
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let data = args.out.join("data");
    let world = DemoWorld::generate(args.world.config());
    world
        .write(&data)
        .with_context(|| format!("writing the demo world to {}", data.display()))?;
    eprintln!(
        "[1/2] wrote the SYNTHETIC demo world (seed {}, {} buildings) to {}",
        args.world.seed,
        world.connectivity.len(),
        data.display()
    );

    let mut graphs = GraphSet::new(data.join("Matterport3D/connectivity"));
    let objects = ObjectTable::load_reverie_merged(&data.join("REVERIE/BBoxes.json"))?;
    let mut problems = 0;
    println!(
        "{:<34} {:>6} {:>8} {:>7} {:>9} {:>8}",
        "file", "items", "instr", "scans", "len (m)", "findings"
    );
    for dataset in ["REVERIE", "R2R"] {
        for split in ["train", "val_seen", "val_unseen", "test"] {
            let rel = format!("{dataset}/{dataset}_{split}.json");
            let path = data.join(&rel);
            let episodes = load_episodes(&path)?;
            let findings = validate_episodes(&rel, &episodes, &mut graphs, Some(&objects))?;
            for f in &findings {
                eprintln!("{f}");
            }
            problems += findings.len();
            let st = file_stats(&rel, &episodes, Some(&mut graphs), Some(&objects))?;
            let len = st
                .path_length_m
                .as_ref()
                .filter(|l| l.count > 0)
                .map(|l| format!("{:.2}", l.mean))
                .unwrap_or_else(|| "-".into());
            println!(
                "{:<34} {:>6} {:>8} {:>7} {:>9} {:>8}",
                rel,
                st.items,
                st.instructions,
                st.scans,
                len,
                findings.len()
            );
        }
    }
    if problems > 0 {
        bail!("the demo world failed its own validation with {problems} finding(s): this is a bug in aigen");
    }
    eprintln!("[2/2] validated the demo world: every path connected, every target visible");
    Ok(Outcome::Ok)
}
