//! Process plumbing shared by the `aigen` and `aigen-eval` binaries: logs on stderr and the exit
//! codes (0 ok, 1 ran but found problems, 2 error).

use std::process::ExitCode;

/// What a command reports when it ran to the end.
pub enum Outcome {
    Ok,
    /// The command ran but found problems (validation findings): exit code 1.
    #[allow(dead_code)] // `aigen-eval`'s one command never reports findings
    Findings,
}

/// `tracing` to stderr, filtered by `RUST_LOG` or else `filter`.
pub fn init_logging(filter: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(filter));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
}

/// The exit code of a command's result; errors are printed with their whole chain.
pub fn exit_code(result: anyhow::Result<Outcome>) -> ExitCode {
    match result {
        Ok(Outcome::Ok) => ExitCode::SUCCESS,
        Ok(Outcome::Findings) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
