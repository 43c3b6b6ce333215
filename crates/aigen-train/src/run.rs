//! The run directory: resolved config, tokenizer, `log.jsonl`, checkpoints and model dirs.
//!
//! ```text
//! <run>/config.toml            the resolved configuration
//! <run>/tokenizer.json         the tokenizer the run trains with
//! <run>/log.jsonl              one JSON object per logged step and evaluation, always written
//! <run>/checkpoints/latest.json  -> the newest complete checkpoint directory
//! <run>/checkpoints/<stage>-<step>/  weights, optimizer moments, state.json
//! <run>/best/, <run>/final/    model directories for `aigen generate` (generator, discriminator/)
//! ```
//! Every file is written to a temporary name and renamed, so a crash leaves either the old or
//! the new version.

use crate::error::{Result, TrainError};
use aigen_data::digest::{sha256_file, short};
use aigen_data::json::write_atomic;
use serde_json::Value;
use std::io::Write;
use std::path::{Path, PathBuf};

const MANIFEST: &str = "manifest.json";

/// `manifest.json`: the SHA-256 of every checkpoint file, written last, checked on `--resume`.
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Manifest {
    sha256: std::collections::BTreeMap<String, String>,
}

/// Writes `<dir>/manifest.json` over `files` (each already complete in `dir`).
pub fn write_manifest(dir: &Path, files: &[&str]) -> Result<()> {
    let mut sha256 = std::collections::BTreeMap::new();
    for file in files {
        sha256.insert(file.to_string(), sha256_file(&dir.join(file))?);
    }
    let text = serde_json::to_string_pretty(&Manifest { sha256 }).expect("manifests serialise");
    Ok(write_atomic(&dir.join(MANIFEST), text.as_bytes())?)
}

/// Checks a checkpoint's `files` against its manifest, naming the damaged file; a checkpoint
/// written before manifests existed is loaded with a warning (it has nothing to check against).
pub fn verify_manifest(dir: &Path, files: &[&str]) -> Result<()> {
    let path = dir.join(MANIFEST);
    if !path.exists() {
        tracing::warn!(
            "{}: no {MANIFEST} (written by an older aigen): its files cannot be checked",
            dir.display()
        );
        return Ok(());
    }
    let bad = |message: String| TrainError::Checkpoint {
        path: dir.to_owned(),
        message,
    };
    let manifest: Manifest = serde_json::from_value(aigen_data::json::read_json(&path)?)
        .map_err(|e| bad(format!("{MANIFEST}: {e}")))?;
    for file in files {
        let recorded = manifest
            .sha256
            .get(*file)
            .ok_or_else(|| bad(format!("{MANIFEST} has no entry for {file}")))?;
        let now = sha256_file(&dir.join(file))?;
        if &now != recorded {
            return Err(bad(format!(
                "{file} is damaged (SHA-256 {} recorded, {} now): resume from another \
                 checkpoint (point checkpoints/latest.json at it) or start over",
                short(recorded),
                short(&now)
            )));
        }
    }
    Ok(())
}

pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    /// The run directory at `root`, without creating anything (to look for checkpoints first).
    pub fn at(root: &Path) -> RunDir {
        RunDir {
            root: root.to_owned(),
        }
    }

    /// The run directory at `root` and its newest checkpoint, creating nothing: a directory
    /// that holds checkpoints is refused unless the run is resumed (every trainer's first check).
    pub fn open(root: &Path, resume: bool) -> Result<(RunDir, Option<PathBuf>)> {
        let run = RunDir::at(root);
        let checkpoint = run.latest_checkpoint()?;
        if checkpoint.is_some() && !resume {
            return Err(TrainError::Checkpoint {
                path: root.to_owned(),
                message: "the run directory already holds checkpoints: pass --resume, or use a new directory".into(),
            });
        }
        Ok((run, checkpoint))
    }

    /// Creates the directory (and `checkpoints/`), once everything that can be refused has been.
    pub fn create(self) -> Result<RunDir> {
        std::fs::create_dir_all(self.checkpoints()).map_err(TrainError::io(&self.root))?;
        Ok(self)
    }

    pub fn checkpoints(&self) -> PathBuf {
        self.root.join("checkpoints")
    }

    /// The newest complete checkpoint, if any.
    pub fn latest_checkpoint(&self) -> Result<Option<PathBuf>> {
        let pointer = self.checkpoints().join("latest.json");
        if !pointer.exists() {
            return Ok(None);
        }
        let v = aigen_data::json::read_json(&pointer)?;
        let name = v["dir"].as_str().ok_or_else(|| TrainError::Checkpoint {
            path: pointer.clone(),
            message: "no `dir` field".into(),
        })?;
        let dir = self.checkpoints().join(name);
        if !dir.is_dir() {
            return Err(TrainError::Checkpoint {
                path: pointer,
                message: format!("points to missing {name}"),
            });
        }
        Ok(Some(dir))
    }

    /// Makes `tmp` (fully written) the checkpoint `name`, points `latest.json` at it and keeps
    /// only the newest `keep` checkpoints.
    pub fn publish_checkpoint(&self, tmp: &Path, name: &str, keep: usize) -> Result<PathBuf> {
        let dir = self.checkpoints().join(name);
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(TrainError::io(&dir))?;
        }
        std::fs::rename(tmp, &dir).map_err(TrainError::io(&dir))?;
        write_atomic(
            &self.checkpoints().join("latest.json"),
            serde_json::json!({ "dir": name }).to_string().as_bytes(),
        )?;
        let mut all: Vec<(std::time::SystemTime, PathBuf)> = std::fs::read_dir(self.checkpoints())
            .map_err(TrainError::io(self.checkpoints()))?
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.is_dir() && p.extension().is_none_or(|x| x != "tmp"))
            .filter_map(|p| p.metadata().and_then(|m| m.modified()).ok().map(|t| (t, p)))
            .collect();
        all.sort();
        let excess = all.len().saturating_sub(keep);
        for (_, old) in all.into_iter().take(excess) {
            if old != dir {
                let _ = std::fs::remove_dir_all(old);
            }
        }
        Ok(dir)
    }

    /// Replaces the model directory `name` (`best`, `final`) with the fully written `tmp`.
    pub fn publish_model(&self, tmp: &Path, name: &str) -> Result<PathBuf> {
        let dir = self.root.join(name);
        let old = self.root.join(format!("{name}.old"));
        if dir.exists() {
            let _ = std::fs::remove_dir_all(&old);
            std::fs::rename(&dir, &old).map_err(TrainError::io(&dir))?;
        }
        std::fs::rename(tmp, &dir).map_err(TrainError::io(&dir))?;
        let _ = std::fs::remove_dir_all(&old);
        Ok(dir)
    }

    /// Fills `tmp` (made empty first) with `write` and publishes it with `publish`; a failure
    /// on the way (a full disk) removes `tmp`, so no half-written directory is left behind.
    pub fn stage<T>(
        &self,
        tmp: &Path,
        write: impl FnOnce(&Path) -> Result<()>,
        publish: impl FnOnce(&Path) -> Result<T>,
    ) -> Result<T> {
        if tmp.exists() {
            std::fs::remove_dir_all(tmp).map_err(TrainError::io(tmp))?;
        }
        let written = std::fs::create_dir_all(tmp)
            .map_err(TrainError::io(tmp))
            .and_then(|()| write(tmp));
        match written.and_then(|()| publish(tmp)) {
            Ok(t) => Ok(t),
            Err(e) => {
                let _ = std::fs::remove_dir_all(tmp);
                Err(e)
            }
        }
    }

    /// Appends one record to `log.jsonl` (flushed, so a killed run keeps every logged line).
    pub fn log(&self, record: &aigen_data::trainlog::LogRecord) -> Result<()> {
        let record = serde_json::to_string(record).expect("log records serialise");
        let path = self.root.join("log.jsonl");
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(TrainError::io(&path))?;
        writeln!(f, "{record}").map_err(TrainError::io(&path))?;
        Ok(())
    }

    /// A fresh run's first files (every trainer's): the log begun anew ([`Self::start_log`]),
    /// `tokenizer.json` and the resolved `config.toml`.
    pub fn begin(
        &self,
        tokenizer: &aigen_model::tokenize::TextTokenizer,
        config_toml: &str,
    ) -> Result<()> {
        self.start_log()?;
        tokenizer.save(&self.root.join("tokenizer.json"))?;
        write_atomic(&self.root.join("config.toml"), config_toml.as_bytes())?;
        Ok(())
    }

    /// Starts `log.jsonl` anew for a run with no checkpoint: lines a killed start left behind
    /// (before its first checkpoint) would otherwise be logged twice by the rerun.
    pub fn start_log(&self) -> Result<()> {
        let path = self.root.join("log.jsonl");
        match std::fs::remove_file(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(TrainError::io(&path)(e)),
            _ => Ok(()),
        }
    }

    /// Drops log lines past `stage`/`step` (written after the checkpoint a resumed run starts
    /// from), so the log of a resumed run reads like that of an uninterrupted one.
    pub fn truncate_log_after(&self, order: u64) -> Result<()> {
        let path = self.root.join("log.jsonl");
        if !path.exists() {
            return Ok(());
        }
        let text = std::fs::read_to_string(&path).map_err(TrainError::io(&path))?;
        let kept: String = text
            .lines()
            .filter(|l| {
                serde_json::from_str::<Value>(l)
                    .ok()
                    .and_then(|v| v["order"].as_u64())
                    .is_some_and(|o| o <= order)
            })
            .map(|l| format!("{l}\n"))
            .collect();
        write_atomic(&path, kept.as_bytes())?;
        Ok(())
    }
}

/// What a one-model checkpoint's `state.json` must give back (the follower's and the critic's).
pub trait CheckpointState: serde::Serialize + serde::de::DeserializeOwned {
    /// The resolved configuration the run was started with.
    fn config_toml(&self) -> &str;
    /// Adam's step count.
    fn adam_step(&self) -> i64;
}

/// The files of a one-model checkpoint: the weights, Adam's moments, the state.
fn one_model_files(weights: &str) -> [&str; 3] {
    [weights, "adam.safetensors", "state.json"]
}

impl RunDir {
    /// Writes the checkpoint `name` of one model (`<weights>` from `vs`, `adam.safetensors`,
    /// `state.json`, and the manifest over them), staged and published keeping the newest two.
    pub fn save_one_model_checkpoint(
        &self,
        name: &str,
        weights: &str,
        vs: &tch::nn::VarStore,
        opt: &crate::optim::Adam,
        state: &impl CheckpointState,
    ) -> Result<()> {
        let tmp = self.checkpoints().join(format!("{name}.tmp"));
        self.stage(
            &tmp,
            |tmp| {
                aigen_model::weights::save(
                    &tmp.join(weights),
                    &aigen_model::weights::named_vars(vs),
                )?;
                aigen_model::weights::save(&tmp.join("adam.safetensors"), &opt.state())?;
                let text = serde_json::to_string_pretty(state).expect("state serialises");
                write_atomic(&tmp.join("state.json"), text.as_bytes())?;
                write_manifest(tmp, &one_model_files(weights))
            },
            |tmp| self.publish_checkpoint(tmp, name, 2),
        )?;
        Ok(())
    }

    /// Verifies and reads a checkpoint written by [`Self::save_one_model_checkpoint`] into `vs`
    /// and `opt`; refused (naming the first differing key) when it was written with another
    /// configuration than `config_toml`. The log is cut back to the checkpoint's `step`.
    pub fn load_one_model_checkpoint<S: CheckpointState>(
        &self,
        dir: &Path,
        weights: &str,
        vs: &tch::nn::VarStore,
        opt: &mut crate::optim::Adam,
        config_toml: &str,
        step: impl Fn(&S) -> u64,
    ) -> Result<S> {
        verify_manifest(dir, &one_model_files(weights))?;
        let state_path = dir.join("state.json");
        let state: S =
            serde_json::from_value(aigen_data::json::read_json(&state_path)?).map_err(|e| {
                TrainError::Checkpoint {
                    path: state_path.clone(),
                    message: e.to_string(),
                }
            })?;
        if state.config_toml() != config_toml {
            let message = match crate::config::first_difference(state.config_toml(), config_toml)
            {
                Some((key, was, now)) => format!(
                    "it was written with another configuration: `{key}` was {was}, the config given has {now}"
                ),
                None => "it was written with another configuration".into(),
            };
            return Err(TrainError::Checkpoint {
                path: dir.to_owned(),
                message,
            });
        }
        let _guard = tch::no_grad_guard();
        aigen_model::weights::load(
            vs,
            &dir.join(weights),
            |k| aigen_model::weights::KeyUse::Var(k.to_string()),
            |_| false,
        )?;
        let path = dir.join("adam.safetensors");
        let device = vs.device();
        opt.load_state(
            &path,
            state.adam_step(),
            &aigen_model::weights::read_all(&path, device)?,
        )?;
        self.truncate_log_after(step(&state))?;
        Ok(state)
    }
}
