//! `aigen data` (in progress).
use crate::Outcome;

#[derive(clap::Subcommand)]
pub enum DataCommand {
    /// Validate annotation files against the navigation graphs.
    Validate,
}

pub fn run(_c: DataCommand) -> anyhow::Result<Outcome> {
    Ok(Outcome::Ok)
}
