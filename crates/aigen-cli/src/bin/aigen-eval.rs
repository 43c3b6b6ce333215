//! `aigen-eval`: exactly `aigen eval`, in a binary that does not link libtorch. The `aigen`
//! binary pays ~0.25 s of process start-up for loading libtorch, which is half the budget of
//! scoring 5,000 instructions; scripts that score many prediction files call this one.

#[path = "../cmd/eval.rs"]
mod eval;

use clap::Parser;
use std::process::ExitCode;

/// What a command reports besides errors (the same codes as `aigen`).
pub enum Outcome {
    Ok,
    #[allow(dead_code)]
    Findings,
}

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
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(&cli.log));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    match eval::run(cli.args) {
        Ok(Outcome::Ok) => ExitCode::SUCCESS,
        Ok(Outcome::Findings) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
