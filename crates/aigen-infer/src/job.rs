//! A generation job: instructions for a fixed list of trajectories, written through a shard
//! directory (`<out>.shards/`, [`aigen_data::shard`]) so it can be killed and resumed at any
//! moment, split over an array of jobs (`--shard K/N`) and merged, always ending with the
//! same bytes.
//!
//! [`JobSettings`] holds every setting that decides the output (decoding, scoring, reranking,
//! the `min_score` filter, the chunking), and all of them enter [`Provenance`], whose hash is
//! the shard directory's fingerprint: a shard job run with other settings is refused instead
//! of mixed in, and [`merge`] applies exactly the filter the chunks were made for.
//!
//! ```text
//! Job::plan      -> <out>.shards/plan.json, provenance.json
//! Job::run_chunk -> <out>.shards/chunk-NNNNNN.jsonl + .done.json (SHA-256, items)
//! Job::finish    -> <out> (checked chunks, min_score applied), <out>.provenance.json
//! ```

use crate::conditioning::Conditioning;
use crate::error::{InferError, Result};
use crate::model::{GenerateOptions, Model};
use aigen_data::digest::sha256_file;
use aigen_data::export::GeneratedInstruction;
use aigen_data::json::write_atomic;
pub use aigen_data::provenance::Provenance;
use aigen_data::sample::Trajectory;
use aigen_data::shard::{ShardDir, ShardPlan, ShardSpec};
use aigen_data::DataError;
use aigen_model::decode::Strategy;
use std::path::{Path, PathBuf};

/// Every setting that decides a job's output.
#[derive(Clone, Debug)]
pub struct JobSettings {
    pub generate: GenerateOptions,
    /// Drop instructions the discriminator scores below this (implies scoring).
    pub min_score: Option<f64>,
    /// Trajectories per chunk file (the unit of resumption and sharding).
    pub chunk_size: usize,
}

impl JobSettings {
    /// Range and consistency checks, naming the setting.
    pub fn validate(&self) -> Result<()> {
        let g = &self.generate;
        if self.chunk_size == 0 {
            return Err(InferError::setting("chunk_size", "must be at least 1"));
        }
        if g.batch_size == 0 {
            return Err(InferError::setting("batch_size", "must be at least 1"));
        }
        if g.candidates == 0 {
            return Err(InferError::setting("candidates", "must be at least 1"));
        }
        match g.decode.strategy {
            Strategy::Greedy if g.candidates > 1 => {
                return Err(InferError::setting(
                    "candidates",
                    "more than 1 needs sampling or beam search (greedy gives one answer)",
                ))
            }
            Strategy::Beam { width, .. } if g.candidates > width => {
                return Err(InferError::setting(
                    "candidates",
                    format!(
                        "{} exceeds the beam width {width}: the beam's n-best list has at most {width} hypotheses",
                        g.candidates
                    ),
                ))
            }
            _ => {}
        }
        if !(g.lm_weight.is_finite() && g.lm_weight >= 0.0) {
            return Err(InferError::setting(
                "lm_weight",
                format!("must be a number of at least 0, got {}", g.lm_weight),
            ));
        }
        if g.lm_weight != 0.0 && g.candidates < 2 {
            return Err(InferError::setting(
                "lm_weight",
                "weighs the generator's log-probability in reranking: give candidates above 1",
            ));
        }
        if g.mbr && g.candidates < 2 {
            return Err(InferError::setting(
                "mbr",
                "chooses among candidates: give candidates above 1",
            ));
        }
        if g.mbr && g.lm_weight != 0.0 {
            return Err(InferError::setting(
                "mbr",
                "chooses by agreement among the candidates, not by the critic: lm_weight weighs \
                 the critic's reranking and has nothing to weigh here",
            ));
        }
        if let Some(m) = self.min_score {
            if !m.is_finite() {
                return Err(InferError::setting(
                    "min_score",
                    format!("must be a number, not {m}"),
                ));
            }
        }
        Ok(())
    }

    /// Whether the discriminator is needed.
    pub fn needs_discriminator(&self) -> bool {
        let g = &self.generate;
        g.score || self.min_score.is_some() || (g.candidates > 1 && !g.mbr)
    }
}

/// What finishing a job wrote.
#[derive(Clone, Debug)]
pub struct Summary {
    pub out: PathBuf,
    pub provenance: PathBuf,
    /// Trajectories generated.
    pub total: usize,
    /// Instructions written (after `min_score`).
    pub kept: usize,
    pub min_score: Option<f64>,
    /// Ids of trajectories whose instruction came out empty (a broken model, or EOS first):
    /// written, counted in the provenance, and for the caller to flag.
    pub empty: Vec<String>,
}

/// What a chunked job records about its inputs and settings (`provenance.json`); its hash is
/// the shard directory's fingerprint.
pub trait JobProvenance: serde::Serialize + serde::de::DeserializeOwned {
    fn fingerprint(&self) -> String;

    fn read(path: &Path) -> Result<Self> {
        Ok(aigen_data::provenance::read_record(path)?)
    }

    /// `(field, value)` pairs, for naming what differs.
    fn fields(&self) -> Vec<(String, String)> {
        aigen_data::provenance::flat_fields(
            serde_json::to_value(self).expect("provenance serialises"),
        )
    }
}

impl JobProvenance for Provenance {
    fn fingerprint(&self) -> String {
        Provenance::fingerprint(self)
    }
}

/// Writes a job's provenance (pretty JSON, atomically).
pub(crate) fn write_provenance<P: JobProvenance>(path: &Path, provenance: &P) -> Result<()> {
    let text = serde_json::to_string_pretty(provenance).expect("provenance serialises");
    Ok(write_atomic(path, text.as_bytes())?)
}

/// Opens (or creates) `<out>.shards/` for a job of `total_items` in chunks of `chunk_size`
/// whose inputs and settings are `provenance`: a directory planned with others is refused
/// naming each field that differs; `provenance.json` is (re)written.
pub(crate) fn open_shards<P: JobProvenance>(
    out: &Path,
    provenance: &P,
    total_items: usize,
    chunk_size: usize,
) -> Result<ShardDir> {
    let dir = shard_dir(out);
    refuse_other_settings(&dir, provenance)?;
    let shards = ShardDir::open(
        &dir,
        ShardPlan {
            fingerprint: provenance.fingerprint(),
            total_items,
            chunk_size,
        },
    )?;
    write_provenance(&dir.join("provenance.json"), provenance)?;
    Ok(shards)
}

/// A resumed or sharded job whose directory was planned with other settings or inputs is
/// refused naming each setting that differs with both values (as `aigen train --resume` does);
/// the plan's fingerprint check behind it still catches what the provenance does not show.
fn refuse_other_settings<P: JobProvenance>(dir: &Path, now: &P) -> Result<()> {
    let path = dir.join("provenance.json");
    if !path.exists() {
        return Ok(());
    }
    let before = P::read(&path)?;
    if before.fingerprint() == now.fingerprint() {
        return Ok(());
    }
    let old: std::collections::BTreeMap<String, String> = before.fields().into_iter().collect();
    let new: std::collections::BTreeMap<String, String> = now.fields().into_iter().collect();
    let keys: std::collections::BTreeSet<&String> = old.keys().chain(new.keys()).collect();
    let none = "(absent)".to_string();
    // Typed settings flattened to keys (`decoding.max_new_tokens`), so each part that
    // differs is named by itself.
    let differ: Vec<String> = keys
        .into_iter()
        .filter(|k| old.get(*k) != new.get(*k))
        .map(|k| {
            let (a, b) = (old.get(k).unwrap_or(&none), new.get(k).unwrap_or(&none));
            format!("{k} was {a}, now {b}")
        })
        .collect();
    Err(DataError::invalid(
        path.display().to_string(),
        format!(
            "this directory holds a run with other arguments or inputs ({}): use another \
             output, the same arguments, or delete it",
            differ.join("; ")
        ),
    )
    .into())
}

/// The shard directory of an output file: `<out>.shards`.
pub fn shard_dir(out: &Path) -> PathBuf {
    PathBuf::from(format!("{}.shards", out.display()))
}

/// A planned job over a loaded model.
pub struct Job<'m> {
    model: &'m Model,
    conditioning: Conditioning,
    items: Vec<Trajectory>,
    settings: JobSettings,
    context: String,
    shards: ShardDir,
    out: PathBuf,
}

impl<'m> Job<'m> {
    /// Checks the settings against the model, and opens (or creates) `<out>.shards/` for them:
    /// an existing directory made with other settings or inputs is refused.
    pub fn plan(
        model: &'m Model,
        model_dir: &Path,
        input: &Path,
        items: Vec<Trajectory>,
        conditioning: Conditioning,
        mut settings: JobSettings,
        out: &Path,
    ) -> Result<Job<'m>> {
        settings.validate()?;
        settings.generate.score |= settings.min_score.is_some();
        if settings.needs_discriminator() && model.discriminator.is_none() && model.critic.is_none()
        {
            return Err(InferError::setting(
                "score",
                "scoring, min_score and candidates need the model loaded with its discriminator or a critic",
            ));
        }
        if items.is_empty() {
            return Err(InferError::Input(format!(
                "{}: no trajectories",
                input.display()
            )));
        }
        let g = &settings.generate;
        let scans: std::collections::BTreeSet<_> = items.iter().map(|t| t.scan.clone()).collect();
        let provenance = Provenance {
            aigen_version: env!("CARGO_PKG_VERSION").into(),
            model: model_dir.display().to_string(),
            model_weights_sha256: model.weights_sha256.clone(),
            setting: model.prefix.setting.name().into(),
            input: input.display().to_string(),
            input_sha256: sha256_file(input)?,
            decoding: serde_json::to_value(&g.decode).expect("decoding options serialise"),
            seed: g.decode.seed,
            score: g.score,
            candidates: g.candidates,
            lm_weight: g.lm_weight,
            mbr: g.mbr,
            min_score: settings.min_score,
            chunk_size: settings.chunk_size,
            dtype: model.dtype().name().into(),
            objects_sha256: conditioning.objects.as_ref().map(|o| o.digest()),
            critic: model.critic_dir.as_ref().map(|d| d.display().to_string()),
            graphs_sha256: Some(conditioning.graphs.digest(&scans)?),
            features_sha256: match &conditioning.features {
                Some(store) => {
                    let first = &items[0];
                    let probe: Vec<_> = first
                        .path
                        .iter()
                        .filter(|vp| store.contains(&first.scan, vp))
                        .map(|vp| (first.scan.clone(), vp.clone()))
                        .collect();
                    Some(aigen_data::features::store_digest(store.as_ref(), &probe)?)
                }
                None => None,
            },
            dropped_below_min_score: None,
            empty_instructions: None,
        };
        let shards = open_shards(out, &provenance, items.len(), settings.chunk_size)?;
        Ok(Job {
            model,
            conditioning,
            items,
            settings,
            context: input.display().to_string(),
            shards,
            out: out.to_owned(),
        })
    }

    /// Writes `<out>.prompts.jsonl`: each trajectory's prompt in words, in input order.
    pub fn explain(&mut self) -> Result<PathBuf> {
        let path = PathBuf::from(format!("{}.prompts.jsonl", self.out.display()));
        let mut text = String::new();
        for t in &self.items {
            let ctx = format!("{} trajectory {}", self.context, t.id);
            let r = self.model.trajectory_ref(&mut self.conditioning, t, &ctx)?;
            let mut p = self.conditioning.explain(&r)?;
            p.id = t.id.clone();
            text.push_str(&serde_json::to_string(&p).expect("prompts serialise"));
            text.push('\n');
        }
        write_atomic(&path, text.as_bytes())?;
        Ok(path)
    }

    /// Merges the finished chunks into the output ([`merge`]).
    pub fn finish(&self) -> Result<Summary> {
        merge(self.shards.dir(), &self.out)
    }
}

impl ChunkedJob for Job<'_> {
    /// One generated instruction per trajectory, as JSON.
    fn lines(&mut self, range: std::ops::Range<usize>) -> Result<Vec<String>> {
        let generated = self.model.generate(
            &mut self.conditioning,
            &self.items[range.clone()],
            range.start as u64,
            &self.settings.generate,
            &self.context,
        )?;
        Ok(generated
            .iter()
            .map(|g| serde_json::to_string(g).expect("instructions serialise"))
            .collect())
    }

    fn shards(&self) -> &ShardDir {
        &self.shards
    }
}

/// A job written chunk by chunk through a shard directory (the speaker's generation, the
/// follower's walks): what is left to do, and doing one chunk.
pub trait ChunkedJob {
    fn shards(&self) -> &ShardDir;

    /// The output of the items in `range`, one line each.
    fn lines(&mut self, range: std::ops::Range<usize>) -> Result<Vec<String>>;

    /// Does chunk `chunk` and writes it with its record.
    fn run_chunk(&mut self, chunk: usize) -> Result<()> {
        let range = self.shards().plan().chunk_range(chunk);
        let lines = self.lines(range)?;
        Ok(self.shards().write_chunk(chunk, &lines)?)
    }

    /// `<out>.shards`.
    fn shard_dir(&self) -> &Path {
        self.shards().dir()
    }

    fn plan_info(&self) -> &ShardPlan {
        self.shards().plan()
    }

    /// Items in chunk `chunk`.
    fn chunk_len(&self, chunk: usize) -> usize {
        self.shards().plan().chunk_range(chunk).len()
    }

    /// The chunks this job (`shard`, or all) still has to do, after checking the finished ones
    /// against their records: a damaged chunk is an error unless `redo_damaged`.
    fn pending(&self, shard: Option<ShardSpec>, redo_damaged: bool) -> Result<Vec<usize>> {
        Ok(self.shards().pending(shard, redo_damaged)?)
    }

    /// Chunks not finished by any job.
    fn missing(&self) -> Vec<usize> {
        self.shards().missing()
    }
}

/// The joined chunks of a finished shard directory as text, after checking that the
/// provenance beside them (`fingerprint` of `provenance.json`) belongs to its plan.
pub(crate) fn merged_text(shards: &ShardDir, fingerprint: &str) -> Result<String> {
    if fingerprint != shards.plan().fingerprint {
        return Err(DataError::invalid(
            shards.dir().join("provenance.json").display().to_string(),
            "does not belong to this directory's plan.json (edited, or copied from another job)",
        )
        .into());
    }
    let bytes = shards.merged()?;
    String::from_utf8(bytes).map_err(|e| {
        DataError::Utf8 {
            path: shards.dir().to_owned(),
            offset: e.utf8_error().valid_up_to(),
        }
        .into()
    })
}

/// Joins a shard directory's chunks (every one present and equal to its record) into `out`,
/// applies the `min_score` its provenance records, and writes `<out>.provenance.json`.
pub fn merge(shard_dir: &Path, out: &Path) -> Result<Summary> {
    let shards = ShardDir::open_existing(shard_dir)?;
    let prov_path = shard_dir.join("provenance.json");
    let mut provenance = Provenance::read(&prov_path)?;
    let text = merged_text(&shards, &provenance.fingerprint())?;
    let (mut kept, mut total, mut dropped, mut empty) = (String::new(), 0, 0, Vec::new());
    for (i, line) in text.lines().enumerate() {
        let g: GeneratedInstruction = serde_json::from_str(line).map_err(|e| {
            DataError::field(shard_dir, format!("item {i}"), "<line>", e.to_string())
        })?;
        total += 1;
        if g.instruction.is_empty() {
            empty.push(g.id.clone());
        }
        if let Some(min) = provenance.min_score {
            if !g.score.is_some_and(|s| s >= min) {
                dropped += 1;
                continue;
            }
        }
        kept.push_str(line);
        kept.push('\n');
    }
    write_atomic(out, kept.as_bytes())?;
    provenance.dropped_below_min_score = provenance.min_score.map(|_| dropped);
    provenance.empty_instructions = Some(empty.len());
    let provenance_path = PathBuf::from(format!("{}.provenance.json", out.display()));
    write_provenance(&provenance_path, &provenance)?;
    Ok(Summary {
        out: out.to_owned(),
        provenance: provenance_path,
        total,
        kept: total - dropped,
        min_score: provenance.min_score,
        empty,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(id: usize, instruction: &str, score: f64) -> String {
        format!(
            r#"{{"id":"{id}","scan":"s","path":["a","b"],"heading":0.0,"instruction":"{instruction}","score":{score}}}"#
        )
    }

    fn provenance(min_score: Option<f64>) -> Provenance {
        Provenance {
            aigen_version: "test".into(),
            model: "m".into(),
            model_weights_sha256: "0".repeat(64),
            setting: "known_goal".into(),
            input: "i".into(),
            input_sha256: "1".repeat(64),
            decoding: serde_json::to_value(aigen_model::decode::DecodeOptions::greedy(60)).unwrap(),
            seed: 0,
            score: true,
            candidates: 1,
            lm_weight: 0.0,
            mbr: false,
            min_score,
            chunk_size: 2,
            dtype: "f32".into(),
            objects_sha256: Some("2".repeat(64)),
            critic: None,
            graphs_sha256: Some("3".repeat(64)),
            features_sha256: None,
            dropped_below_min_score: None,
            empty_instructions: None,
        }
    }

    /// A shard directory as `Job::plan` and `run_chunk` leave it, without a model.
    fn planned(dir: &Path, min_score: Option<f64>, lines: &[String]) {
        let provenance = provenance(min_score);
        let shards = ShardDir::open(
            dir,
            ShardPlan {
                fingerprint: provenance.fingerprint(),
                total_items: lines.len(),
                chunk_size: 2,
            },
        )
        .unwrap();
        let text = serde_json::to_string(&provenance).unwrap();
        write_atomic(&dir.join("provenance.json"), text.as_bytes()).unwrap();
        for c in shards.pending(None, false).unwrap() {
            shards
                .write_chunk(c, &lines[shards.plan().chunk_range(c)])
                .unwrap();
        }
    }

    /// A job resumed with other settings names each one with both values, the decoding
    /// options part by part (issue #28, item 4); the same settings pass.
    #[test]
    fn a_resume_with_other_settings_names_them() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("out.jsonl.shards");
        std::fs::create_dir_all(&dir).unwrap();
        let options = |n: usize, strategy| aigen_model::decode::DecodeOptions {
            no_repeat_ngram: 3,
            strategy,
            ..aigen_model::decode::DecodeOptions::greedy(n)
        };
        let decoding = |n: usize| {
            serde_json::to_value(options(n, aigen_model::decode::Strategy::Greedy)).unwrap()
        };
        let before = Provenance {
            decoding: decoding(60),
            ..provenance(None)
        };
        let text = serde_json::to_string(&before).unwrap();
        write_atomic(&dir.join("provenance.json"), text.as_bytes()).unwrap();
        refuse_other_settings(&dir, &before).unwrap();
        let now = Provenance {
            seed: 5,
            chunk_size: 4,
            decoding: decoding(40),
            ..before.clone()
        };
        let e = refuse_other_settings(&dir, &now).unwrap_err().to_string();
        for says in [
            "seed was 0, now 5",
            "chunk_size was 2, now 4",
            "decoding.max_new_tokens was 60, now 40",
        ] {
            assert!(e.contains(says), "{says}: {e}");
        }
        assert!(!e.contains("no_repeat_ngram"), "{e}");
        let beam = aigen_model::decode::Strategy::Beam {
            width: 4,
            length_penalty: 1.0,
        };
        let beam = Provenance {
            decoding: serde_json::to_value(options(60, beam)).unwrap(),
            ..before
        };
        let e = refuse_other_settings(&dir, &beam).unwrap_err().to_string();
        for says in [
            "decoding.strategy.kind was greedy, now beam",
            "decoding.strategy.width was (absent), now 4",
        ] {
            assert!(e.contains(says), "{says}: {e}");
        }
    }

    #[test]
    fn merge_applies_the_recorded_filter_and_counts_empty_instructions() {
        let d = tempfile::tempdir().unwrap();
        let lines = [
            line(0, "go left", 0.9),
            line(1, "", 0.8),
            line(2, "stop", 0.1),
        ];
        let dir = d.path().join("out.jsonl.shards");
        planned(&dir, Some(0.5), &lines);
        let out = d.path().join("out.jsonl");
        let s = merge(&dir, &out).unwrap();
        assert_eq!(
            (s.total, s.kept, s.empty.clone()),
            (3, 2, vec!["1".to_string()])
        );
        assert_eq!(
            std::fs::read_to_string(&out).unwrap(),
            format!("{}\n{}\n", lines[0], lines[1])
        );
        let p: Provenance =
            serde_json::from_str(&std::fs::read_to_string(&s.provenance).unwrap()).unwrap();
        assert_eq!(
            (p.dropped_below_min_score, p.empty_instructions),
            (Some(1), Some(1))
        );
        // A provenance edited to drop the filter no longer matches the plan's fingerprint.
        let edited = std::fs::read_to_string(dir.join("provenance.json"))
            .unwrap()
            .replace("\"min_score\":0.5", "\"min_score\":null");
        std::fs::write(dir.join("provenance.json"), edited).unwrap();
        let e = merge(&dir, &out).unwrap_err().to_string();
        assert!(e.contains("does not belong"), "{e}");
    }
}
