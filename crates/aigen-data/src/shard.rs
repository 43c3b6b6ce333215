//! A resumable, shardable writer for long jobs (generating instructions for 217K paths).
//!
//! The work is a fixed, ordered list of items cut into chunks of `chunk_size`. Each chunk is
//! written to `<dir>/chunk-NNNNNN.jsonl` through a temp file, fsync and rename, and then its
//! record `chunk-NNNNNN.done.json` (item count, byte count, SHA-256) the same way: a chunk is
//! finished when its record exists, so a job killed at any moment loses at most the chunk in
//! flight, and a rerun with the same arguments only does the unfinished chunks. Resume and
//! merge check every finished chunk against its record; one that differs (edited, truncated,
//! damaged by a copy) is an error naming it, redone only on request
//! ([`ShardDir::pending`]'s `redo_damaged`), never passed on. `plan.json` holds a fingerprint
//! of the arguments and inputs; a rerun with different ones is refused rather than mixing
//! outputs. With `--shard K/N`, job K does the chunks `c` with `c % N == K`, so any indexed job
//! runner (a Slurm array) can split the work over one shared directory; `merge` checks that
//! every chunk is finished and intact and joins them in order.

use crate::digest::{sha256_hex, short};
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

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn plan(&self) -> &ShardPlan {
        &self.plan
    }

    pub fn chunk_path(&self, chunk: usize) -> PathBuf {
        self.dir.join(format!("chunk-{chunk:06}.jsonl"))
    }

    /// Where a finished chunk's record lives.
    pub fn record_path(&self, chunk: usize) -> PathBuf {
        self.dir.join(format!("chunk-{chunk:06}.done.json"))
    }

    /// Whether `chunk` is finished (recorded), without reading its bytes.
    pub fn is_done(&self, chunk: usize) -> bool {
        self.record_path(chunk).is_file()
    }

    /// The state of one chunk, reading and hashing it when it is recorded as finished.
    pub fn check(&self, chunk: usize) -> ChunkState {
        self.check_bytes(chunk).0
    }

    fn check_bytes(&self, chunk: usize) -> (ChunkState, Vec<u8>) {
        let record_path = self.record_path(chunk);
        if !record_path.is_file() {
            // No record: never finished, or killed between the chunk's rename and its record's.
            return (ChunkState::Missing, Vec::new());
        }
        let name = format!("chunk-{chunk:06}.jsonl");
        let damaged = |why: String| (ChunkState::Damaged(format!("{name}: {why}")), Vec::new());
        let record: ChunkRecord = match std::fs::read(&record_path)
            .map_err(|e| e.to_string())
            .and_then(|b| serde_json::from_slice(&b).map_err(|e| e.to_string()))
        {
            Ok(r) => r,
            Err(e) => return damaged(format!("its record is unreadable ({e})")),
        };
        let expected_items = self.plan.chunk_range(chunk).len();
        if record.items != expected_items {
            return damaged(format!(
                "recorded with {} items, the plan has {expected_items}",
                record.items
            ));
        }
        let bytes = match std::fs::read(self.chunk_path(chunk)) {
            Ok(b) => b,
            Err(e) => return damaged(format!("recorded as finished but cannot be read ({e})")),
        };
        let sha256 = sha256_hex(&bytes);
        let items = bytes.iter().filter(|&&b| b == b'\n').count();
        if sha256 != record.sha256 || bytes.len() as u64 != record.bytes || items != record.items {
            return damaged(format!(
                "{} bytes, {items} lines, SHA-256 {}; recorded {} bytes, {} lines, SHA-256 {}",
                bytes.len(),
                short(&sha256),
                record.bytes,
                record.items,
                short(&record.sha256)
            ));
        }
        (ChunkState::Done, bytes)
    }

    /// The chunks this job still has to do, in order, after checking its finished ones: a
    /// damaged chunk is an error ([`DataError::DamagedChunks`]) unless `redo_damaged`, which
    /// puts it back among the pending.
    pub fn pending(&self, shard: Option<ShardSpec>, redo_damaged: bool) -> Result<Vec<usize>> {
        let mut pending = Vec::new();
        let mut damaged = Vec::new();
        for c in
            (0..self.plan.chunk_count()).filter(|c| shard.is_none_or(|s| c % s.count == s.index))
        {
            match self.check(c) {
                ChunkState::Done => {}
                ChunkState::Missing => pending.push(c),
                ChunkState::Damaged(why) if redo_damaged => {
                    tracing::warn!("redoing damaged {why}");
                    pending.push(c)
                }
                ChunkState::Damaged(why) => damaged.push(why),
            }
        }
        if !damaged.is_empty() {
            return Err(DataError::DamagedChunks {
                dir: self.dir.clone(),
                chunks: damaged,
            });
        }
        Ok(pending)
    }

    /// Writes one finished chunk: one line per item of its range, in order; then its record.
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
        // A redone chunk loses its old record first: killed mid-way, it reads as unfinished.
        let record_path = self.record_path(chunk);
        if record_path.exists() {
            std::fs::remove_file(&record_path).map_err(|source| DataError::Write {
                path: record_path.clone(),
                source,
            })?;
        }
        write_atomic(&self.chunk_path(chunk), text.as_bytes())?;
        let record = ChunkRecord {
            items: lines.len(),
            bytes: text.len() as u64,
            sha256: sha256_hex(text.as_bytes()),
        };
        let record = serde_json::to_string(&record).expect("records serialise");
        write_atomic(&record_path, record.as_bytes())
    }

    /// Chunks not yet finished (by their records; [`ShardDir::pending`] also checks bytes).
    pub fn missing(&self) -> Vec<usize> {
        (0..self.plan.chunk_count())
            .filter(|&c| !self.is_done(c))
            .collect()
    }

    /// Joins every chunk, in order, into `out` (atomically). Unfinished chunks are an error
    /// naming them; so are finished chunks that differ from their records.
    pub fn merge(&self, out: &Path) -> Result<usize> {
        write_atomic(out, &self.merged()?)?;
        Ok(self.plan.total_items)
    }

    /// The bytes [`ShardDir::merge`] writes, after the same checks.
    pub fn merged(&self) -> Result<Vec<u8>> {
        let mut all = Vec::new();
        let (mut missing, mut damaged) = (Vec::new(), Vec::new());
        for c in 0..self.plan.chunk_count() {
            match self.check_bytes(c) {
                (ChunkState::Done, bytes) => all.extend_from_slice(&bytes),
                (ChunkState::Damaged(why), _) => damaged.push(why),
                (ChunkState::Missing, _) => missing.push(c.to_string()),
            }
        }
        if !missing.is_empty() {
            return Err(DataError::invalid(
                self.dir.display().to_string(),
                format!(
                    "{} of {} chunks are missing (e.g. {}): run the missing shards first",
                    missing.len(),
                    self.plan.chunk_count(),
                    missing[..missing.len().min(10)].join(", ")
                ),
            ));
        }
        if !damaged.is_empty() {
            return Err(DataError::DamagedChunks {
                dir: self.dir.clone(),
                chunks: damaged,
            });
        }
        Ok(all)
    }
}

/// What is recorded beside a finished chunk (`chunk-NNNNNN.done.json`).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChunkRecord {
    pub items: usize,
    pub bytes: u64,
    pub sha256: String,
}

/// A chunk as resume and merge see it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ChunkState {
    /// Not finished (no record): to be done.
    Missing,
    /// Finished and equal to its record.
    Done,
    /// Recorded as finished but different now; the text says how.
    Damaged(String),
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
        for c in a.pending(None, false).unwrap() {
            a.write_chunk(c, &lines(a.plan().chunk_range(c))).unwrap();
        }
        a.merge(&d.path().join("a.jsonl")).unwrap();
        // Interrupted: a stray temp file, chunk 1 done; rerun does only what is missing.
        let b_dir = d.path().join("b");
        let b = ShardDir::open(&b_dir, plan(10)).unwrap();
        b.write_chunk(1, &lines(4..8)).unwrap();
        std::fs::write(b_dir.join("chunk-000002.jsonl.123.tmp"), "partial").unwrap();
        assert_eq!(b.pending(None, false).unwrap(), vec![0, 2]);
        let b = ShardDir::open(&b_dir, plan(10)).unwrap();
        for c in b.pending(None, false).unwrap() {
            b.write_chunk(c, &lines(b.plan().chunk_range(c))).unwrap();
        }
        b.merge(&d.path().join("b.jsonl")).unwrap();
        // Two array jobs.
        let c_dir = d.path().join("c");
        for k in 0..2 {
            let s = ShardDir::open(&c_dir, plan(10)).unwrap();
            let spec = ShardSpec { index: k, count: 2 };
            for c in s.pending(Some(spec), false).unwrap() {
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

    #[test]
    fn damaged_chunks_are_named_and_never_passed_on() {
        let d = tempfile::tempdir().unwrap();
        let s = ShardDir::open(d.path(), plan(10)).unwrap();
        for c in s.pending(None, false).unwrap() {
            s.write_chunk(c, &lines(s.plan().chunk_range(c))).unwrap();
        }
        let good = d.path().join("good.jsonl");
        s.merge(&good).unwrap();
        // Valid JSON, changed text, same length: only the digest can tell.
        let chunk = s.chunk_path(1);
        let text = std::fs::read_to_string(&chunk).unwrap().replace("5", "9");
        std::fs::write(&chunk, text).unwrap();
        let out = d.path().join("out.jsonl");
        for e in [
            s.merge(&out).unwrap_err().to_string(),
            s.pending(None, false).unwrap_err().to_string(),
            s.pending(Some(ShardSpec { index: 1, count: 2 }), false)
                .unwrap_err()
                .to_string(),
        ] {
            assert!(
                e.contains("chunk-000001.jsonl")
                    && e.contains("SHA-256")
                    && e.contains("--redo-damaged"),
                "{e}"
            );
        }
        assert!(!out.exists(), "nothing written from a damaged chunk");
        // The other job's chunks are not its business.
        assert_eq!(
            s.pending(Some(ShardSpec { index: 0, count: 2 }), false)
                .unwrap(),
            Vec::<usize>::new()
        );
        // A truncated chunk, a deleted one and an edited record are damage too.
        std::fs::write(s.chunk_path(2), "{\"item\": 8}\n").unwrap();
        std::fs::remove_file(s.chunk_path(0)).unwrap();
        let e = s.pending(None, false).unwrap_err().to_string();
        assert!(
            e.contains("3 finished chunk(s)")
                && e.contains("chunk-000000.jsonl")
                && e.contains("chunk-000002.jsonl"),
            "{e}"
        );
        // Redo: the damaged chunks come back as pending, and the result is the good bytes.
        assert_eq!(s.pending(None, true).unwrap(), vec![0, 1, 2]);
        for c in s.pending(None, true).unwrap() {
            s.write_chunk(c, &lines(s.plan().chunk_range(c))).unwrap();
        }
        s.merge(&out).unwrap();
        assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&good).unwrap());
        std::fs::write(s.record_path(1), "{\"items\": 4, \"bytes\": 1").unwrap();
        let e = s.merge(&out).unwrap_err().to_string();
        assert!(
            e.contains("chunk-000001.jsonl: its record is unreadable"),
            "{e}"
        );
        // A chunk file without its record (killed between the two renames) is just unfinished.
        std::fs::remove_file(s.record_path(1)).unwrap();
        assert_eq!(s.pending(None, false).unwrap(), vec![1]);
    }
}
