//! `aigen-eval`: exactly `aigen eval`, in a binary that does not link libtorch. The `aigen`
//! binary pays ~0.25 s of process start-up for loading libtorch, which is half the budget of
//! scoring 5,000 instructions; scripts that score many prediction files call this one.

#[path = "../cmd/eval.rs"]
mod eval;
#[path = "../exit.rs"]
mod exit;
#[path = "../cmd/inputs.rs"]
mod inputs;

pub use exit::Outcome;
pub use inputs::{load_objects, DataArgs};

use clap::Parser;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "aigen-eval",
    version,
    about = "Caption metrics and diversity of generated instructions (`aigen eval` without libtorch)"
)]
struct Cli {
    /// Log filter for stderr (e.g. `info`, `debug`); also `RUST_LOG`.
    #[arg(long, default_value = "info")]
    log: String,
    #[command(flatten)]
    args: eval::Args,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    exit::init_logging(&cli.log);
    exit::exit_code(eval::run(cli.args))
}
