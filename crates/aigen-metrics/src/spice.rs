//! SPICE through the official `spice-1.0.jar`, when it and its Stanford CoreNLP 3.6.0 jars are
//! present (pycocoevalcap ships the jar but downloads CoreNLP at first use, which needs network,
//! and SPICE 1.0 breaks on Java 17+). Otherwise SPICE is reported unavailable with the reason.

use crate::{MetricScore, TokenizedItem};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const CORENLP: [&str; 2] = [
    "stanford-corenlp-3.6.0.jar",
    "stanford-corenlp-3.6.0-models.jar",
];

/// Checks that a SPICE installation is complete; `Err` is the reason it cannot run.
pub fn locate_jar(explicit: Option<&Path>) -> Result<PathBuf, String> {
    let jar = match explicit {
        Some(p) => p.to_path_buf(),
        None => crate::meteor::pycocoevalcap_dir()
            .map_err(|e| {
                format!(
                    "SPICE needs spice-1.0.jar with Stanford CoreNLP 3.6.0, which the set-up does \
                     not install (pass --spice-jar): {e}"
                )
            })?
            .join("spice")
            .join("spice-1.0.jar"),
    };
    if !jar.is_file() {
        return Err(format!("{}: no such file", jar.display()));
    }
    let lib = jar.parent().unwrap_or(Path::new(".")).join("lib");
    for name in CORENLP {
        if !lib.join(name).is_file() {
            return Err(format!(
                "{} missing (SPICE needs Stanford CoreNLP 3.6.0 next to spice-1.0.jar)",
                lib.join(name).display()
            ));
        }
    }
    Ok(jar)
}

/// Runs the jar on the items (candidates and references as given) and reads `All.f` per item;
/// the corpus score is the mean of the item scores, as in pycocoevalcap's `spice.py`.
pub fn spice_with_jar(jar: &Path, items: &[TokenizedItem]) -> Result<MetricScore, String> {
    let per_item = spice_score_sets_with_jar(jar, items)?
        .iter()
        .map(|scores| match scores {
            serde_json::Value::Null => Ok(f64::NAN),
            s => s["All"]["f"]
                .as_f64()
                .ok_or_else(|| "SPICE output without scores.All.f".to_string()),
        })
        .collect::<Result<Vec<f64>, String>>()?;
    Ok(MetricScore {
        corpus: crate::numpy::mean(&per_item),
        per_item,
    })
}

/// Runs the jar and returns each item's whole `scores` object (`All`, `Object`, `Relation`,
/// ... each with `pr`, `re`, `f`, `fn`, `numImages`, `fp`, `tp`), in item order: what
/// pycocoevalcap's `Spice.compute_score` hands back per image. An item missing from the jar's
/// output is `null`.
pub fn spice_score_sets_with_jar(
    jar: &Path,
    items: &[TokenizedItem],
) -> Result<Vec<serde_json::Value>, String> {
    let dir = tempdir()?;
    let input: Vec<serde_json::Value> = items
        .iter()
        .enumerate()
        .map(|(i, it)| serde_json::json!({"image_id": i, "test": it.candidate, "refs": it.references}))
        .collect();
    let in_path = dir.join("input.json");
    let out_path = dir.join("output.json");
    std::fs::write(
        &in_path,
        serde_json::to_vec(&input).map_err(|e| e.to_string())?,
    )
    .map_err(|e| format!("{}: {e}", in_path.display()))?;
    let status = Command::new("java")
        .args(["-jar", "-Xmx8G"])
        .arg(jar)
        .arg(&in_path)
        .arg("-out")
        .arg(&out_path)
        .args(["-subset", "-silent"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map_err(|e| format!("cannot start java for SPICE: {e}"))?;
    if !status.success() {
        return Err(format!(
            "SPICE jar failed ({status}); it does not run on Java 17+"
        ));
    }
    let text =
        std::fs::read_to_string(&out_path).map_err(|e| format!("{}: {e}", out_path.display()))?;
    let value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("SPICE output: {e}"))?;
    let list = value.as_array().ok_or("SPICE output is not a list")?;
    let mut per_item = vec![serde_json::Value::Null; items.len()];
    for rec in list {
        let id = rec["image_id"]
            .as_u64()
            .ok_or("SPICE output without image_id")? as usize;
        *per_item.get_mut(id).ok_or("SPICE output id out of range")? = rec["scores"].clone();
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(per_item)
}

fn tempdir() -> Result<PathBuf, String> {
    let d = std::env::temp_dir().join(format!("aigen-spice-{}", std::process::id()));
    std::fs::create_dir_all(&d).map_err(|e| format!("{}: {e}", d.display()))?;
    Ok(d)
}
