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
            eprintln!("error: {}", chain(&e));
            ExitCode::from(2)
        }
    }
}

/// The error and its causes, `: `-joined, each cause left out when the text before it already
/// says it (library errors print their source in their own message, so `{:#}` would repeat
/// "No such file or directory (os error 2)").
fn chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_cause_already_in_the_message_is_said_once() {
        // As thiserror writes `#[error("…: {source}")]` with `#[source]`.
        #[derive(Debug)]
        struct Read {
            source: std::io::Error,
        }
        impl std::fmt::Display for Read {
            fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "x.json: cannot read: {}", self.source)
            }
        }
        impl std::error::Error for Read {
            fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
                Some(&self.source)
            }
        }
        let io = std::io::Error::from_raw_os_error(2);
        let os = io.to_string();
        let e = anyhow::Error::new(Read { source: io }).context("loading the split");
        let text = super::chain(&e);
        assert_eq!(
            text,
            format!("loading the split: x.json: cannot read: {os}")
        );
        assert_eq!(text.matches(&os).count(), 1, "{text}");
        // A cause that adds something is kept.
        let e = anyhow::anyhow!("inner detail").context("outer");
        assert_eq!(super::chain(&e), "outer: inner detail");
    }
}
