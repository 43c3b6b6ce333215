//! The provenance of generated instructions (`<out>.provenance.json`): model, weights, input,
//! every output setting, and what finishing the job counted. Written by the generation job
//! (`aigen_infer::job`), read back by `aigen merge` and shown by `aigen report`; it lives here,
//! in the libtorch-free crate, so readers need no model code.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// What made a job's output (`<out>.shards/provenance.json`, then `<out>.provenance.json`
/// with the finishing counts). Everything but the counts enters the shard fingerprint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    pub aigen_version: String,
    pub model: String,
    pub model_weights_sha256: String,
    pub setting: String,
    pub input: String,
    pub input_sha256: String,
    /// The decoding options as typed settings (`aigen_model::decode::DecodeOptions`
    /// serialised; files written before held their Debug text, a string).
    pub decoding: serde_json::Value,
    pub seed: u64,
    pub score: bool,
    pub candidates: usize,
    /// The generator's weight in reranking (`--lm-weight`; absent = 0, the critic alone).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub lm_weight: f64,
    /// Candidates chosen by minimum Bayes risk (`--mbr`: the one most like the others)
    /// instead of by the critic; absent = false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub mbr: bool,
    pub min_score: Option<f64>,
    pub chunk_size: usize,
    /// The generator's number format at inference (absent = f32, as before it was recorded).
    #[serde(default = "f32_name", skip_serializing_if = "is_f32")]
    pub dtype: String,
    /// SHA-256 of the object table the prompts name objects from ([`crate::objects::ObjectTable::digest`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub objects_sha256: Option<String>,
    /// The critic directory that scored in place of the discriminator (`--critic`); its
    /// weights are part of `model_weights_sha256`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub critic: Option<String>,
    /// SHA-256 of the connectivity graphs of the job's scans ([`crate::graph::GraphSet::digest`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub graphs_sha256: Option<String>,
    /// SHA-256 of the feature store as the job reads it: its format, width, keys and the
    /// features of the first trajectory's viewpoints (not every value: reading them all would
    /// cost what the job itself costs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub features_sha256: Option<String>,
    /// Instructions dropped by `min_score` (written when the job is merged).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dropped_below_min_score: Option<usize>,
    /// Trajectories for which the model produced no tokens (written when the job is merged).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub empty_instructions: Option<usize>,
}

fn f32_name() -> String {
    "f32".into()
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn is_f32(name: &str) -> bool {
    name == "f32"
}

impl Provenance {
    /// The hash of everything but the finishing counts: a shard directory's identity.
    pub fn fingerprint(&self) -> String {
        let planned = Provenance {
            dropped_below_min_score: None,
            empty_instructions: None,
            ..self.clone()
        };
        let text = serde_json::to_string(&planned).expect("provenance serialises");
        crate::digest::sha256_hex(text.as_bytes())[..32].to_owned()
    }
}

impl Provenance {
    /// Reads a provenance file, naming the file and the field on error.
    pub fn read(path: &Path) -> crate::Result<Provenance> {
        read_record(path)
    }

    /// `(field, value)` pairs by field name, absent fields left out: for display.
    pub fn fields(&self) -> Vec<(String, String)> {
        flat_fields(serde_json::to_value(self).expect("provenance serialises"))
    }
}

/// Reads any job's provenance file, naming the file on error.
pub fn read_record<T: serde::de::DeserializeOwned>(path: &Path) -> crate::Result<T> {
    let value = crate::json::read_json(path)?;
    serde_json::from_value(value)
        .map_err(|e| crate::DataError::field(path, "<provenance>", "<root>", e.to_string()))
}

/// A record's `(field, value)` pairs, absent (null) fields left out and nested settings (the
/// decoding options) as `decoding.max_new_tokens`-style keys: what a refused resume names.
pub fn flat_fields(record: serde_json::Value) -> Vec<(String, String)> {
    fn flatten(prefix: &str, v: serde_json::Value, out: &mut Vec<(String, String)>) {
        match v {
            serde_json::Value::Null => {}
            serde_json::Value::Object(map) if !prefix.is_empty() && !map.is_empty() => {
                for (k, v) in map {
                    flatten(&format!("{prefix}.{k}"), v, out);
                }
            }
            serde_json::Value::Object(map) => {
                for (k, v) in map {
                    flatten(&k, v, out);
                }
            }
            serde_json::Value::String(s) => out.push((prefix.to_owned(), s)),
            other => out.push((prefix.to_owned(), other.to_string())),
        }
    }
    let mut out = Vec::new();
    flatten("", record, &mut out);
    out
}
