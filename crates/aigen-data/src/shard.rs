//! A resumable, shardable writer for long jobs (generating instructions for 217K paths).
//!
//! The work is a fixed, ordered list of items cut into chunks of `chunk_size`. Each chunk is
//! written to `<dir>/chunk-NNNNNN.jsonl` through a temp file, fsync and rename, so a chunk file
//! either exists whole or not at all: a job killed at any moment loses at most the chunk in
//! flight, and a rerun with the same arguments only does the missing chunks. `plan.json` holds
//! a fingerprint of the arguments and inputs; a rerun with different ones is refused rather
//! than mixing outputs. With `--shard K/N`, job K does the chunks `c` with `c % N == K`, so any
//! indexed job runner (a Slurm array) can split the work over one shared directory; `merge`
//! checks that every chunk is present and joins them in order.

use crate::error::{DataError, Result};
use crate::json::{self, write_atomic};
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::path::{Path, PathBuf};

/// What a shard directory was made for. Two runs with equal plans produce identical chunks.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardPlan {
    /// Hash of everything that decides the output (arguments, input files, model).
    pub fingerprint: String,
    pub total_items: usize,
    pub chunk_size: usize,
}

impl ShardPlan {
    pub fn chunk_count(&self) -> usize {
        self.total_items.div_ceil(self.chunk_size.max(1))
    }

    pub fn chunk_range(&self, chunk: usize) -> Range<usize> {
        let start = chunk * self.chunk_size;
        start..(start + self.chunk_size).min(self.total_items)
    }
}

/// `K/N`: this job's index among N jobs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShardSpec {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for ShardSpec {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}` is not K/N"))?;
        let index: usize = k
            .trim()
            .parse()
            .map_err(|_| format!("`{k}` is not a number"))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("`{n}` is not a number"))?;
        if count == 0 || index >= count {
            return Err(format!("shard {index}/{count}: need 0 <= K < N"));
        }
        Ok(ShardSpec { index, count })
    }
}

/// An open shard directory.
pub struct ShardDir {
    dir: PathBuf,
    plan: ShardPlan,
}

impl ShardDir {
    /// Opens `dir`, creating it and its `plan.json` when new. An existing plan must equal
    /// `plan` (same arguments, same inputs).
    pub fn open(dir: &Path, plan: ShardPlan) -> Result<ShardDir> {
        if plan.chunk_size == 0 {
            return Err(DataError::invalid(
                dir.display().to_string(),
                "chunk size must be positive",
            ));
        }
        let plan_path = dir.join("plan.json");
        if plan_path.exists() {
            let existing: ShardPlan = serde_json::from_value(json::read_json(&plan_path)?)
                .map_err(|e| DataError::field(&plan_path, "<plan>", "<root>", e.to_string()))?;
            if existing != plan {
                return Err(DataError::invalid(
                    plan_path.display().to_string(),
                    format!(
                        "this directory holds a run with other arguments or inputs \
                         (fingerprint {} with {} items, now {} with {}): use another output or delete it",
                        existing.fingerprint, existing.total_items, plan.fingerprint, plan.total_items
                    ),
                ));
            }
        } else {
            // Concurrent jobs of one array write identical bytes: the last rename wins harmlessly.
            let text = serde_json::to_string_pretty(&plan).expect("plans serialise");
            write_atomic(&plan_path, text.as_bytes())?;
        }
        Ok(ShardDir {
            dir: dir.to_owned(),
            plan,
        })
    }

    /// Opens an existing directory with whatever plan it holds (for `merge`).
    pub fn open_existing(dir: &Path) -> Result<ShardDir> {
        let plan_path = dir.join("plan.json");
        let plan: ShardPlan = serde_json::from_value(json::read_json(&plan_path)?)
            .map_err(|e| DataError::field(&plan_path, "<plan>", "<root>", e.to_string()))?;
        Ok(ShardDir {
            dir: dir.to_owned(),
            plan,
        })
    }

    pub fn plan(&self) -> &ShardPlan {
        &self.plan
    }

    pub fn chunk_path(&self, chunk: usize) -> PathBuf {
        self.dir.join(format!("chunk-{chunk:06}.jsonl"))
    }

    pub fn is_done(&self, chunk: usize) -> bool {
        self.chunk_path(chunk).is_file()
    }

    /// The chunks this job still has to do, in order.
    pub fn pending(&self, shard: Option<ShardSpec>) -> Vec<usize> {
        (0..self.plan.chunk_count())
            .filter(|c| shard.is_none_or(|s| c % s.count == s.index))
            .filter(|&c| !self.is_done(c))
            .collect()
    }

    /// Writes one finished chunk: one line per item of its range, in order.
    pub fn write_chunk(&self, chunk: usize, lines: &[String]) -> Result<()> {
        let expected = self.plan.chunk_range(chunk).len();
        if lines.len() != expected {
            return Err(DataError::invalid(
                self.chunk_path(chunk).display().to_string(),
                format!("chunk {chunk} needs {expected} lines, got {}", lines.len()),
            ));
        }
        let mut text = String::with_capacity(lines.iter().map(|l| l.len() + 1).sum());
        for l in lines {
            if l.contains('\n') {
                return Err(DataError::invalid(
                    self.chunk_path(chunk).display().to_string(),
                    "a line contains a newline",
                ));
            }
            text.push_str(l);
            text.push('\n');
        }
        write_atomic(&self.chunk_path(chunk), text.as_bytes())
    }

    /// Chunks not yet written.
    pub fn missing(&self) -> Vec<usize> {
        (0..self.plan.chunk_count())
            .filter(|&c| !self.is_done(c))
            .collect()
    }

    /// Joins every chunk, in order, into `out` (atomically). Missing chunks or chunks with the
    /// wrong number of lines are an error naming them.
    pub fn merge(&self, out: &Path) -> Result<usize> {
        let missing = self.missing();
        if !missing.is_empty() {
            let shown: Vec<String> = missing.iter().take(10).map(|c| c.to_string()).collect();
            return Err(DataError::invalid(
                self.dir.display().to_string(),
                format!(
                    "{} of {} chunks are missing (e.g. {}): run the missing shards first",
                    missing.len(),
                    self.plan.chunk_count(),
                    shown.join(", ")
                ),
            ));
        }
        let mut all = Vec::new();
        for c in 0..self.plan.chunk_count() {
            let path = self.chunk_path(c);
            let text = json::read_text(&path)?;
            let lines = text.lines().count();
            if lines != self.plan.chunk_range(c).len() || !text.ends_with('\n') {
                return Err(DataError::invalid(
                    path.display().to_string(),
                    format!("{lines} lines, expected {}", self.plan.chunk_range(c).len()),
                ));
            }
            all.extend_from_slice(text.as_bytes());
        }
        write_atomic(out, &all)?;
        Ok(self.plan.total_items)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(n: usize) -> ShardPlan {
        ShardPlan {
            fingerprint: "abc".into(),
            total_items: n,
            chunk_size: 4,
        }
    }

    fn lines(r: Range<usize>) -> Vec<String> {
        r.map(|i| format!("{{\"item\": {i}}}")).collect()
    }

    #[test]
    fn resume_and_shards_give_the_same_bytes() {
        let d = tempfile::tempdir().unwrap();
        // Uninterrupted run.
        let a = ShardDir::open(&d.path().join("a"), plan(10)).unwrap();
        for c in a.pending(None) {
            a.write_chunk(c, &lines(a.plan().chunk_range(c))).unwrap();
        }
        a.merge(&d.path().join("a.jsonl")).unwrap();
        // Interrupted: a stray temp file, chunk 1 done; rerun does only what is missing.
        let b_dir = d.path().join("b");
        let b = ShardDir::open(&b_dir, plan(10)).unwrap();
        b.write_chunk(1, &lines(4..8)).unwrap();
        std::fs::write(b_dir.join("chunk-000002.jsonl.123.tmp"), "partial").unwrap();
        assert_eq!(b.pending(None), vec![0, 2]);
        let b = ShardDir::open(&b_dir, plan(10)).unwrap();
        for c in b.pending(None) {
            b.write_chunk(c, &lines(b.plan().chunk_range(c))).unwrap();
        }
        b.merge(&d.path().join("b.jsonl")).unwrap();
        // Two array jobs.
        let c_dir = d.path().join("c");
        for k in 0..2 {
            let s = ShardDir::open(&c_dir, plan(10)).unwrap();
            let spec = ShardSpec { index: k, count: 2 };
            for c in s.pending(Some(spec)) {
                assert_eq!(c % 2, k);
                s.write_chunk(c, &lines(s.plan().chunk_range(c))).unwrap();
            }
        }
        ShardDir::open_existing(&c_dir)
            .unwrap()
            .merge(&d.path().join("c.jsonl"))
            .unwrap();
        let read = |n: &str| std::fs::read(d.path().join(n)).unwrap();
        assert_eq!(read("a.jsonl"), read("b.jsonl"));
        assert_eq!(read("a.jsonl"), read("c.jsonl"));
        assert_eq!(
            String::from_utf8(read("a.jsonl")).unwrap().lines().count(),
            10
        );
    }

    #[test]
    fn refuses_other_plans_and_incomplete_merges() {
        let d = tempfile::tempdir().unwrap();
        let s = ShardDir::open(d.path(), plan(10)).unwrap();
        s.write_chunk(0, &lines(0..4)).unwrap();
        let e = ShardDir::open(
            d.path(),
            ShardPlan {
                fingerprint: "other".into(),
                ..plan(10)
            },
        )
        .err()
        .unwrap();
        assert!(e.to_string().contains("other arguments"), "{e}");
        let e = s
            .merge(&d.path().join("out.jsonl"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("2 of 3 chunks are missing (e.g. 1, 2)"), "{e}");
        assert!(s.write_chunk(1, &lines(0..2)).is_err());
        assert_eq!(
            "1/3".parse::<ShardSpec>().unwrap(),
            ShardSpec { index: 1, count: 3 }
        );
        assert!("3/3".parse::<ShardSpec>().is_err());
    }
}
