//! Walking a whole file with a follower, as the speaker's [`crate::Job`] generates one: through
//! `<out>.shards/` ([`aigen_data::shard`]), so a run killed at any moment and started again
//! with the same arguments walks only the unfinished chunks, `--shard K/N` splits the file
//! over an array of jobs, and the merged output has the same bytes however it was made.
//!
//! Every input and setting that decides the walks enters [`WalkProvenance`], whose hash is the
//! shard directory's fingerprint: resuming with another model, input, graph, object table,
//! feature file, batch size or chunk size is refused instead of mixed in. The batch size is
//! among them because a batch pads its instructions to the longest, and padded products may
//! round differently.

use super::env::NavEnv;
use super::items::FollowItem;
use super::model::{prediction_record, FollowerModelDir};
use crate::error::{InferError, Result};
use crate::job::{merged_text, open_shards, write_provenance, ChunkedJob, JobProvenance};
use aigen_data::digest::{sha256_file, sha256_hex};
use aigen_data::json::write_atomic;
use aigen_data::shard::ShardDir;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// How a file is walked.
#[derive(Clone, Copy, Debug)]
pub struct WalkSettings {
    /// Instructions walked at once.
    pub batch_size: usize,
    /// Instructions per chunk file (the unit of resumption and sharding).
    pub chunk_size: usize,
}

/// What the walks were made from; its hash is the shard directory's fingerprint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WalkProvenance {
    pub aigen_version: String,
    pub model: String,
    pub model_weights_sha256: String,
    pub input: String,
    pub input_sha256: String,
    /// SHA-256 of the connectivity graphs of the walked scans.
    pub graphs_sha256: String,
    pub objects_sha256: Option<String>,
    /// The feature store's digest (keys, width, the first item's start viewpoint).
    pub features_sha256: Option<String>,
    pub batch_size: usize,
    pub chunk_size: usize,
}

impl JobProvenance for WalkProvenance {
    fn fingerprint(&self) -> String {
        let text = serde_json::to_string(self).expect("provenance serialises");
        sha256_hex(text.as_bytes())[..32].to_owned()
    }
}

/// The files a walk job reads besides its items.
pub struct WalkInputs<'a> {
    pub model_dir: &'a Path,
    /// The annotation or generated-instructions file the items came from.
    pub input: &'a Path,
    pub connectivity: &'a Path,
    /// [`aigen_data::objects::ObjectTable::digest`] of the table the environment was built on.
    pub objects_sha256: Option<String>,
}

/// A planned walk over a loaded follower and its environment.
pub struct WalkJob<'m> {
    model: &'m FollowerModelDir,
    env: &'m NavEnv,
    items: Vec<FollowItem>,
    batch_size: usize,
    shards: ShardDir,
    out: PathBuf,
}

/// What finishing a walk job wrote.
#[derive(Clone, Debug)]
pub struct WalkSummary {
    pub out: PathBuf,
    pub provenance: PathBuf,
    pub walked: usize,
}

impl<'m> WalkJob<'m> {
    /// Checks the settings and opens (or creates) `<out>.shards/` for them: a directory made
    /// from other inputs or settings is refused, naming what differs.
    pub fn plan(
        model: &'m FollowerModelDir,
        env: &'m NavEnv,
        items: Vec<FollowItem>,
        inputs: &WalkInputs,
        settings: WalkSettings,
        out: &Path,
    ) -> Result<WalkJob<'m>> {
        for (name, v) in [
            ("batch_size", settings.batch_size),
            ("chunk_size", settings.chunk_size),
        ] {
            if v == 0 {
                return Err(InferError::setting(name, "must be at least 1"));
            }
        }
        if items.is_empty() {
            return Err(InferError::Input(format!(
                "{}: no instructions to walk",
                inputs.input.display()
            )));
        }
        let scans: std::collections::BTreeSet<aigen_data::ScanId> = items
            .iter()
            .map(|i| aigen_data::ScanId(i.scan.clone()))
            .collect();
        let features_sha256 = match &env.features {
            Some(store) => {
                let first = &items[0];
                let scan = env.scan(&first.scan, &first.instr_id)?;
                let start = scan.graph.nodes()[first.start].id.clone();
                let probe = vec![(aigen_data::ScanId(first.scan.clone()), start)];
                Some(aigen_data::features::store_digest(store.as_ref(), &probe)?)
            }
            None => None,
        };
        let provenance = WalkProvenance {
            aigen_version: env!("CARGO_PKG_VERSION").into(),
            model: inputs.model_dir.display().to_string(),
            model_weights_sha256: sha256_file(
                &inputs.model_dir.join(aigen_model::model_dir::WEIGHTS),
            )?,
            input: inputs.input.display().to_string(),
            input_sha256: sha256_file(inputs.input)?,
            graphs_sha256: aigen_data::GraphSet::new(inputs.connectivity.to_owned())
                .digest(&scans)?,
            objects_sha256: inputs.objects_sha256.clone(),
            features_sha256,
            batch_size: settings.batch_size,
            chunk_size: settings.chunk_size,
        };
        let shards = open_shards(out, &provenance, items.len(), settings.chunk_size)?;
        Ok(WalkJob {
            model,
            env,
            items,
            batch_size: settings.batch_size,
            shards,
            out: out.to_owned(),
        })
    }

    /// Joins the finished chunks into the output ([`merge_walks`]).
    pub fn finish(&self) -> Result<WalkSummary> {
        merge_walks(self.shards.dir(), &self.out)
    }
}

impl ChunkedJob for WalkJob<'_> {
    /// The greedy walk of each instruction, as its prediction record.
    fn lines(&mut self, range: std::ops::Range<usize>) -> Result<Vec<String>> {
        let walks = self
            .model
            .walk(self.env, &self.items[range], self.batch_size)?;
        let grounding = self.model.task.grounding;
        Ok(walks
            .iter()
            .map(|p| prediction_record(p, grounding).to_string())
            .collect())
    }

    fn shards(&self) -> &ShardDir {
        &self.shards
    }
}

/// Joins a walk job's chunks (every one present and equal to its record) into `out`, the R2R
/// results array `aigen nav-eval` reads, and copies the provenance to `<out>.provenance.json`.
pub fn merge_walks(shard_dir: &Path, out: &Path) -> Result<WalkSummary> {
    let shards = ShardDir::open_existing(shard_dir)?;
    let prov_path = shard_dir.join("provenance.json");
    let provenance = WalkProvenance::read(&prov_path)?;
    let text = merged_text(&shards, &provenance.fingerprint())?;
    let lines: Vec<&str> = text.lines().collect();
    // The records are compact JSON, so this is the array serde_json writes for them.
    let array = format!("[{}]", lines.join(","));
    write_atomic(out, array.as_bytes())?;
    let provenance_path = PathBuf::from(format!("{}.provenance.json", out.display()));
    write_provenance(&provenance_path, &provenance)?;
    Ok(WalkSummary {
        out: out.to_owned(),
        provenance: provenance_path,
        walked: lines.len(),
    })
}
