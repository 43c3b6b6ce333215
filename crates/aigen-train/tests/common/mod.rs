//! What the training tests share: reading files and the run log without its clock readings.
#![allow(dead_code)]

use std::path::Path;

pub fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The lines of `dir/log.jsonl` without the wall-clock fields (every one a trainer writes).
pub fn log_without_timing(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            let m = v.as_object_mut().unwrap();
            for key in ["steps_per_s", "eval_seconds", "seconds"] {
                m.remove(key);
            }
            v
        })
        .collect()
}
