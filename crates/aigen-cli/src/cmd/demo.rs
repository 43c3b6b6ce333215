//! `aigen demo`: write the synthetic demo world to a directory.

use crate::Outcome;
use aigen_data::demo::{DemoConfig, DemoWorld};
use anyhow::Context;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Output directory (laid out like `../shared/data`: Matterport3D/, REVERIE/, R2R/).
    #[arg(long, default_value = "aigen-demo")]
    pub out: PathBuf,
    #[command(flatten)]
    pub world: WorldArgs,
    /// Also write SYNTHETIC image features of this width that carry what each view shows
    /// (a code of its room's type plus codes of the objects in it, plus noise) to
    /// `<out>/features/demo_content_d<D>.tsv`, for trying a speaker or critic that reads
    /// image features (`prefix.use_visual`).
    #[arg(long, value_name = "D", value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub features: Option<u32>,
}

/// The demo world's knobs, shared with `aigen quickstart`.
#[derive(clap::Args, Clone)]
pub struct WorldArgs {
    /// Seed of the generator: the same seed always gives the same world, byte for byte.
    #[arg(long, default_value_t = DemoConfig::default().seed)]
    pub seed: u64,
    /// Buildings used for training (and val_seen).
    #[arg(long, default_value_t = DemoConfig::default().train_buildings)]
    pub train_buildings: usize,
    /// Buildings only in val_unseen and test.
    #[arg(long, default_value_t = DemoConfig::default().unseen_buildings)]
    pub unseen_buildings: usize,
    /// Training episodes per building.
    #[arg(long, default_value_t = DemoConfig::default().train_episodes_per_building)]
    pub train_episodes: usize,
    /// Validation episodes per building.
    #[arg(long, default_value_t = DemoConfig::default().val_episodes_per_building)]
    pub val_episodes: usize,
}

impl WorldArgs {
    pub fn config(&self) -> DemoConfig {
        DemoConfig {
            seed: self.seed,
            train_buildings: self.train_buildings,
            unseen_buildings: self.unseen_buildings,
            train_episodes_per_building: self.train_episodes,
            val_episodes_per_building: self.val_episodes,
        }
    }
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let world = DemoWorld::generate(args.world.config());
    world
        .write(&args.out)
        .with_context(|| format!("writing the demo world to {}", args.out.display()))?;
    if let Some(dim) = args.features {
        let path = args
            .out
            .join("features")
            .join(format!("demo_content_d{dim}.tsv"));
        world
            .write_content_features(&path, dim as usize)
            .with_context(|| format!("writing demo features to {}", path.display()))?;
        eprintln!("wrote SYNTHETIC content features to {}", path.display());
    }
    eprintln!(
        "wrote the SYNTHETIC demo world (seed {}, {} buildings) to {}",
        args.world.seed,
        world.connectivity.len(),
        args.out.display()
    );
    Ok(Outcome::Ok)
}
