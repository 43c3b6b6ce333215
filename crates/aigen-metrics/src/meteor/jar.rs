//! The official `meteor-1.5.jar` over its `-stdio` protocol, exactly as pycocoevalcap drives it:
//! kept so the native engine can be compared with it (`--meteor-engine jar`).

use crate::{MetricScore, TokenizedItem};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Where the README's set-up (`scripts/dev.sh`) installs pycocoevalcap's METEOR data, beside
/// libtorch in the per-user cache: `<cache>/aigen/meteor-1.5/meteor-1.5.jar` and
/// `data/paraphrase-en.gz`, the layout of pycocoevalcap's own `meteor/` directory.
pub fn installed_jar() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    installed_jar_in(&base)
}

/// [`installed_jar`] under the cache directory `base`.
pub fn installed_jar_in(base: &Path) -> Option<PathBuf> {
    let jar = base.join("aigen/meteor-1.5/meteor-1.5.jar");
    jar.is_file().then_some(jar)
}

/// Finds `meteor-1.5.jar`: the explicit path, else `AIGEN_METEOR_JAR`, else the set-up's copy
/// ([`installed_jar`]), else the one shipped with an installed pycocoevalcap (asked of
/// `python3`, or `$AIGEN_PYTHON`).
pub fn locate_jar(explicit: Option<&Path>) -> Result<PathBuf, String> {
    if let Some(p) = explicit {
        return if p.is_file() {
            Ok(p.to_path_buf())
        } else {
            Err(format!("{}: no such file", p.display()))
        };
    }
    if let Some(p) = std::env::var_os("AIGEN_METEOR_JAR") {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(format!("AIGEN_METEOR_JAR={}: no such file", p.display()))
        };
    }
    if let Some(jar) = installed_jar() {
        return Ok(jar);
    }
    let dir = pycocoevalcap_dir().map_err(|e| {
        format!(
            "no METEOR data: not in ~/.cache/aigen/meteor-1.5 (`scripts/dev.sh env` installs it \
             there), no AIGEN_METEOR_JAR, and {e}"
        )
    })?;
    let jar = dir.join("meteor").join("meteor-1.5.jar");
    if jar.is_file() {
        Ok(jar)
    } else {
        Err(format!("{} not found", jar.display()))
    }
}

/// The directory of an installed pycocoevalcap package.
pub fn pycocoevalcap_dir() -> Result<PathBuf, String> {
    let python = std::env::var("AIGEN_PYTHON").unwrap_or_else(|_| "python3".to_string());
    let out = Command::new(&python)
        .args([
            "-c",
            "import importlib.util as u; print(list(u.find_spec('pycocoevalcap').submodule_search_locations)[0])",
        ])
        .stderr(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run `{python}` to find pycocoevalcap: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "pycocoevalcap is not installed for `{python}` (set AIGEN_PYTHON)"
        ));
    }
    Ok(PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()))
}

/// Scores with the jar; `Err` carries the reason METEOR is unavailable.
pub fn meteor_with_jar(jar: &Path, items: &[TokenizedItem]) -> Result<MetricScore, String> {
    let dir = jar.parent().unwrap_or(Path::new("."));
    let mut child = Command::new("java")
        .args(["-jar", "-Xmx2G"])
        .arg(jar)
        .args(["-", "-", "-stdio", "-l", "en", "-norm"])
        .current_dir(dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| format!("cannot start java for {}: {e}", jar.display()))?;
    let result = (|| -> Result<MetricScore, String> {
        let mut stdin = child.stdin.take().ok_or("no stdin")?;
        let mut stdout = BufReader::new(child.stdout.take().ok_or("no stdout")?);
        let io = |e: std::io::Error| format!("METEOR jar I/O: {e}");
        let read_line = |out: &mut BufReader<std::process::ChildStdout>| -> Result<String, String> {
            let mut s = String::new();
            if out.read_line(&mut s).map_err(io)? == 0 {
                return Err("METEOR jar exited early".to_string());
            }
            Ok(s.trim().to_string())
        };
        let mut eval_line = String::from("EVAL");
        for item in items {
            let hyp = item.candidate.replace("|||", "").replace("  ", " ");
            let line = format!("SCORE ||| {} ||| {}\n", item.references.join(" ||| "), hyp);
            stdin.write_all(line.as_bytes()).map_err(io)?;
            stdin.flush().map_err(io)?;
            let stats = read_line(&mut stdout)?;
            eval_line.push_str(" ||| ");
            eval_line.push_str(&stats);
        }
        eval_line.push('\n');
        stdin.write_all(eval_line.as_bytes()).map_err(io)?;
        stdin.flush().map_err(io)?;
        let parse = |s: String| {
            s.parse::<f64>()
                .map_err(|e| format!("METEOR jar printed `{s}`: {e}"))
        };
        let mut per_item = Vec::with_capacity(items.len());
        for _ in items {
            per_item.push(parse(read_line(&mut stdout)?)?);
        }
        let corpus = parse(read_line(&mut stdout)?)?;
        drop(stdin);
        Ok(MetricScore { corpus, per_item })
    })();
    let _ = child.kill();
    let _ = child.wait();
    result
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_set_up_copy_is_found_under_the_cache() {
        let d = tempfile::tempdir().unwrap();
        assert_eq!(super::installed_jar_in(d.path()), None);
        let dir = d.path().join("aigen/meteor-1.5");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("meteor-1.5.jar"), "jar").unwrap();
        assert_eq!(
            super::installed_jar_in(d.path()),
            Some(dir.join("meteor-1.5.jar"))
        );
    }
}
