//! `aigen`: generate, evaluate and export navigation instructions for Vision-and-Language
//! Navigation. A thin binary over the library crates: it parses arguments, turns them into
//! library configurations, draws progress and maps errors to exit codes
//! (0 ok, 1 ran but found problems, 2 error).

mod cmd;
mod exit;

pub use exit::Outcome;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "aigen",
    version,
    about = "Instruction generation for Vision-and-Language Navigation"
)]
struct Cli {
    /// Log filter for stderr (e.g. `info`, `debug`, `aigen_data=trace`); also `RUST_LOG`.
    #[arg(long, global = true, default_value = "info")]
    log: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build the embedded synthetic demo world and run the pipeline on it.
    Quickstart(cmd::quickstart::Args),
    /// Validate annotation files against navigation graphs, or summarise them.
    #[command(subcommand)]
    Data(cmd::data::DataCommand),
    /// Write the synthetic demo world (graphs, objects, annotations) to a directory.
    Demo(cmd::demo::Args),
    /// Train AIGeN: MLE pretraining, then adversarial fine-tuning (resumable).
    #[cfg(feature = "model")]
    Train(cmd::train::Args),
    /// The follower of the speaker-follower loop: train one, or walk a split with it.
    #[cfg(feature = "model")]
    #[command(subcommand)]
    Follower(cmd::follower::FollowerCommand),
    /// SVG curves of a training run's log.jsonl (losses, D outputs, validation metrics).
    Plot(cmd::plot::Args),
    /// Train a domain BPE tokenizer on an instruction corpus.
    #[cfg(feature = "model")]
    #[command(subcommand)]
    Tokenizer(cmd::tokenizer::TokenizerCommand),
    /// Generate instructions for trajectories with a trained model (resumable, shardable).
    #[cfg(feature = "model")]
    Generate(cmd::generate::Args),
    /// The two-stage benchmark speaker: a goal chooser over the final panorama's objects, then
    /// a known-goal speaker (`aigen chooser fit`; `aigen generate` runs the directory).
    #[cfg(feature = "model")]
    #[command(subcommand)]
    Chooser(cmd::chooser::ChooserCommand),
    /// The trajectory–instruction critic: train one on labelled negatives, evaluate it per kind
    /// of negative, score instructions with it.
    #[cfg(feature = "model")]
    #[command(subcommand)]
    Critic(cmd::critic::CriticCommand),
    /// Join the shards of `aigen generate --shard K/N` runs (checks completeness).
    #[cfg(feature = "model")]
    Merge(cmd::generate::MergeArgs),
    /// Export generated instructions as R2R/REVERIE JSON or DUET `_enc.json` / `_enc.jsonl`.
    Export(cmd::export::Args),
    /// Inspect and check precomputed panorama feature files (TSV, HDF5, safetensors).
    #[command(subcommand)]
    Features(cmd::features::FeaturesCommand),
    /// Caption metrics (coco-caption numbers, natively) and diversity of generated instructions.
    #[cfg(feature = "model")]
    Eval(cmd::eval_follower::FollowerEvalArgs),
    /// Caption metrics (coco-caption numbers, natively) and diversity of generated instructions.
    #[cfg(not(feature = "model"))]
    Eval(cmd::eval::Args),
    /// Score agent trajectories on an R2R or REVERIE split (SR, SPL, nDTW, RGS, ...).
    NavEval(cmd::nav_eval::Args),
    /// Detections of your own environments: check a file, import a detector's output.
    #[command(subcommand)]
    Objects(cmd::objects::ObjectsCommand),
    /// Sample HM3D-AutoVLN-style trajectories (target object, end where visible, shortest path).
    SamplePaths(cmd::sample_paths::Args),
    /// A self-contained static HTML site: metrics, items on the map, instructions, curves.
    Report(cmd::report::Args),
    /// Benchmarks of the models (decoding speed), side by side with scripts/bench/*.py.
    #[cfg(feature = "model")]
    #[command(subcommand)]
    Bench(cmd::bench::BenchCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    exit::init_logging(&cli.log);
    let result = match cli.command {
        Command::Quickstart(args) => cmd::quickstart::run(args),
        Command::Data(c) => cmd::data::run(c),
        Command::Demo(args) => cmd::demo::run(args),
        #[cfg(feature = "model")]
        Command::Train(args) => cmd::train::run(args),
        #[cfg(feature = "model")]
        Command::Follower(c) => cmd::follower::run(c),
        Command::Plot(args) => cmd::plot::run(args),
        #[cfg(feature = "model")]
        Command::Tokenizer(c) => cmd::tokenizer::run(c),
        #[cfg(feature = "model")]
        Command::Generate(args) => cmd::generate::run(args),
        #[cfg(feature = "model")]
        Command::Merge(args) => cmd::generate::merge(args),
        Command::Export(args) => cmd::export::run(args),
        #[cfg(feature = "model")]
        Command::Chooser(c) => cmd::chooser::run(c),
        #[cfg(feature = "model")]
        Command::Critic(c) => cmd::critic::run(c),
        Command::Features(c) => cmd::features::run(c),
        #[cfg(feature = "model")]
        Command::Eval(args) => cmd::eval_follower::run(args),
        #[cfg(not(feature = "model"))]
        Command::Eval(args) => cmd::eval::run(args),
        Command::NavEval(args) => cmd::nav_eval::run(args),
        Command::Objects(c) => cmd::objects::run(c),
        Command::SamplePaths(args) => cmd::sample_paths::run(args),
        Command::Report(args) => cmd::report::run(args),
        #[cfg(feature = "model")]
        Command::Bench(c) => cmd::bench::run(c),
    };
    exit::exit_code(result)
}
