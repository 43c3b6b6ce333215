//! Helpers for aigen's tests, shared instead of copied into every crate. A dev-dependency
//! only: nothing here ships.

pub mod fuzz;

use std::path::PathBuf;

/// The directory named by the environment variable `var` (`AIGEN_DATA`, `AIGEN_MODELS`), or
/// `None` after saying loudly on stderr that the test `what` is skipped: a real-data test
/// passes without its data, but never silently.
pub fn env_dir(var: &str, what: &str) -> Option<PathBuf> {
    let dir = std::env::var_os(var).map(PathBuf::from);
    if dir.is_none() {
        eprintln!("SKIPPED: {var} not set ({what} not run)");
    }
    dir
}

/// [`env_dir`] of `AIGEN_DATA`.
pub fn real_data(what: &str) -> Option<PathBuf> {
    env_dir("AIGEN_DATA", what)
}
