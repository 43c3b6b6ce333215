//! What the binary's test files share: running `aigen` without the caller's data root.

use std::process::{Command, Output};

/// Runs the `aigen` under test; `AIGEN_DATA` is removed so that a test's inputs are only
/// those it names.
pub fn aigen(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_aigen"))
        .args(args)
        .env_remove("AIGEN_DATA")
        .output()
        .expect("the aigen binary runs")
}

pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}
