//! Reading JSON files with errors that name the file, the record and the field.
//!
//! Annotation files are parsed into `serde_json::Value` first and then field by field, because
//! serde's derive errors cannot say which record (by its id) was wrong.

use crate::error::{DataError, Result};
use serde_json::{Map, Value};
use std::path::Path;

/// Reads a whole file as UTF-8 text; non-UTF-8 bytes are an error with their offset.
pub fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|source| DataError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mut text = String::from_utf8(bytes).map_err(|e| DataError::Utf8 {
        path: path.to_owned(),
        offset: e.utf8_error().valid_up_to(),
    })?;
    // Editors on Windows save a byte-order mark; it is not data (RFC 8259 lets a parser skip
    // it), so it is skipped rather than reported as bad JSON at line 1, column 1.
    if text.starts_with(BOM) {
        text.drain(..BOM.len_utf8());
    }
    Ok(text)
}

/// The UTF-8 byte-order mark, skipped at the start of any JSON or JSON-lines file.
const BOM: char = '\u{feff}';

/// What a JSON input holds, told from its content, whatever its name says.
#[derive(Debug)]
pub enum JsonShape {
    /// Starts with `[`: one JSON list (annotation files).
    List,
    /// The first non-blank line is a whole JSON object (its top-level keys given here, its
    /// values skipped unparsed: a one-line document may be megabytes): JSON lines.
    Lines { first_keys: Vec<String> },
    /// Anything else: one JSON document (a pretty-printed object, or text whose error the
    /// document reader reports with line and column).
    Document,
}

/// Reads the start of `path` (to the end of its first non-blank line) and says which
/// [`JsonShape`] it has.
pub fn json_shape(path: &Path) -> Result<JsonShape> {
    use std::io::BufRead;
    let io = |source| DataError::Io {
        path: path.to_owned(),
        source,
    };
    let mut reader = std::io::BufReader::new(std::fs::File::open(path).map_err(io)?);
    let mut bytes = Vec::new();
    loop {
        bytes.clear();
        if reader.read_until(b'\n', &mut bytes).map_err(io)? == 0 {
            return Ok(JsonShape::Document);
        }
        let line = String::from_utf8_lossy(&bytes);
        let line = line.trim_start_matches(BOM).trim();
        if line.is_empty() {
            continue;
        }
        return Ok(if line.starts_with('[') {
            JsonShape::List
        } else {
            type Keys = std::collections::BTreeMap<String, serde::de::IgnoredAny>;
            match serde_json::from_str::<Keys>(line) {
                Ok(keys) => JsonShape::Lines {
                    first_keys: keys.into_keys().collect(),
                },
                Err(_) => JsonShape::Document,
            }
        });
    }
}

/// Parses JSON text, mapping serde's error to one with line and column (truncated files say
/// "EOF while parsing").
pub fn parse_json(path: &Path, text: &str) -> Result<Value> {
    serde_json::from_str(text).map_err(|e| DataError::Json {
        path: path.to_owned(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    })
}

pub fn read_json(path: &Path) -> Result<Value> {
    parse_json(path, &read_text(path)?)
}

/// Whether `id` can key an item: ids become keys of score files and DUET exports and names in
/// reports, so an empty one, one with surrounding blanks or control characters, and one that
/// reads as a path (`.`, `..`, a `/` or `\\`) are refused.
pub fn check_id(id: &str) -> std::result::Result<(), &'static str> {
    if id.is_empty() {
        Err("an id must not be empty")
    } else if id.trim() != id {
        Err("an id must not begin or end with blanks")
    } else if id.chars().any(char::is_control) {
        Err("an id must not hold control characters")
    } else if id == "." || id == ".." || id.contains(['/', '\\']) {
        Err("an id must not read as a path (`.`, `..`, `/`, `\\`)")
    } else {
        Ok(())
    }
}

/// A view of one JSON object record, carrying what an error needs to say where it is.
pub struct Record<'a> {
    pub path: &'a Path,
    pub id: String,
    pub map: &'a Map<String, Value>,
}

impl<'a> Record<'a> {
    pub fn new(path: &'a Path, id: String, value: &'a Value) -> Result<Self> {
        match value {
            Value::Object(map) => Ok(Record { path, id, map }),
            other => Err(DataError::field(
                path,
                id,
                "<record>",
                format!("expected a JSON object, found {}", kind(other)),
            )),
        }
    }

    pub fn err(&self, field: &str, message: impl Into<String>) -> DataError {
        DataError::field(self.path, self.id.clone(), field, message)
    }

    pub fn get(&self, field: &str) -> Result<&'a Value> {
        self.map
            .get(field)
            .ok_or_else(|| self.err(field, "missing"))
    }

    pub fn opt(&self, field: &str) -> Option<&'a Value> {
        self.map.get(field).filter(|v| !v.is_null())
    }

    pub fn str(&self, field: &str) -> Result<&'a str> {
        let v = self.get(field)?;
        v.as_str()
            .ok_or_else(|| self.err(field, format!("expected a string, found {}", kind(v))))
    }

    pub fn f64(&self, field: &str) -> Result<f64> {
        let v = self.get(field)?;
        let x = v
            .as_f64()
            .ok_or_else(|| self.err(field, format!("expected a number, found {}", kind(v))))?;
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.err(field, "not a finite number"))
        }
    }

    pub fn opt_f64(&self, field: &str) -> Result<Option<f64>> {
        match self.opt(field) {
            None => Ok(None),
            Some(_) => self.f64(field).map(Some),
        }
    }

    /// An optional start heading in radians; beyond one turn either way it is a unit or
    /// data mistake (degrees, or garbage such as `1e300`, whose sine means nothing).
    pub fn opt_heading(&self, field: &str) -> Result<Option<f64>> {
        let h = self.opt_f64(field)?;
        match h {
            Some(x) if x.abs() > std::f64::consts::TAU + 1e-9 => Err(self.err(
                field,
                format!("{x} is not a heading in radians (expected a value in [-2π, 2π])"),
            )),
            _ => Ok(h),
        }
    }

    /// The record's id, from `id` or else `instr_id` (a string or an integer), checked with
    /// [`check_id`].
    pub fn item_id(&self) -> Result<String> {
        let (field, id) = match (self.opt("id"), self.opt("instr_id")) {
            (Some(v), _) => ("id", v),
            (None, Some(v)) => ("instr_id", v),
            (None, None) => return Err(self.err("id", "missing (`id` or `instr_id`)")),
        };
        let id = match id {
            Value::String(s) => s.clone(),
            Value::Number(n) if n.is_u64() || n.is_i64() => n.to_string(),
            other => {
                return Err(self.err(
                    field,
                    format!("expected a string or an integer, found {}", kind(other)),
                ))
            }
        };
        check_id(&id).map_err(|why| self.err(field, format!("{id:?}: {why}")))?;
        Ok(id)
    }

    pub fn u64(&self, field: &str) -> Result<u64> {
        let v = self.get(field)?;
        v.as_u64().ok_or_else(|| {
            self.err(
                field,
                format!("expected a non-negative integer, found {}", kind(v)),
            )
        })
    }

    pub fn bool(&self, field: &str) -> Result<bool> {
        let v = self.get(field)?;
        v.as_bool()
            .ok_or_else(|| self.err(field, format!("expected a boolean, found {}", kind(v))))
    }

    pub fn array(&self, field: &str) -> Result<&'a Vec<Value>> {
        let v = self.get(field)?;
        v.as_array()
            .ok_or_else(|| self.err(field, format!("expected an array, found {}", kind(v))))
    }

    pub fn str_array(&self, field: &str) -> Result<Vec<&'a str>> {
        self.array(field)?
            .iter()
            .enumerate()
            .map(|(i, v)| {
                v.as_str().ok_or_else(|| {
                    self.err(
                        &format!("{field}[{i}]"),
                        format!("expected a string, found {}", kind(v)),
                    )
                })
            })
            .collect()
    }

    pub fn bool_array(&self, field: &str) -> Result<Vec<bool>> {
        self.array(field)?
            .iter()
            .enumerate()
            .map(|(i, v)| {
                v.as_bool().ok_or_else(|| {
                    self.err(
                        &format!("{field}[{i}]"),
                        format!("expected a boolean, found {}", kind(v)),
                    )
                })
            })
            .collect()
    }

    pub fn f64_array(&self, field: &str) -> Result<Vec<f64>> {
        self.array(field)?
            .iter()
            .enumerate()
            .map(|(i, v)| {
                v.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
                    self.err(
                        &format!("{field}[{i}]"),
                        format!("expected a finite number, found {}", kind(v)),
                    )
                })
            })
            .collect()
    }
}

/// A short name of a JSON value's kind for error messages.
pub fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// Writes `bytes` to `path` atomically: a temp file beside it, fsync, then rename, so a crash
/// never leaves a half-written file under the final name.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let err = |source| DataError::Write {
        path: path.to_owned(),
        source,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(err)?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".{}.tmp", std::process::id()));
    let tmp = std::path::PathBuf::from(tmp);
    let written = std::fs::File::create(&tmp).and_then(|mut f| {
        f.write_all(bytes)?;
        f.sync_all()
    });
    // A failed write (a full disk) leaves no temporary behind.
    if let Err(source) = written.and_then(|()| std::fs::rename(&tmp, path)) {
        let _ = std::fs::remove_file(&tmp);
        return Err(err(source));
    }
    Ok(())
}

/// The records of a JSON-lines file as `(line number, value)`, blank lines skipped; bad UTF-8
/// and bad JSON are errors naming the line.
pub fn jsonl_values(path: &Path) -> Result<impl Iterator<Item = Result<(usize, Value)>> + '_> {
    use std::io::BufRead;
    let file = std::fs::File::open(path).map_err(|source| DataError::Io {
        path: path.to_owned(),
        source,
    })?;
    let lines = std::io::BufReader::new(file).lines().enumerate();
    Ok(lines.filter_map(move |(i, line)| {
        let line = match line {
            Ok(l) => l,
            Err(e) if e.kind() == std::io::ErrorKind::InvalidData => {
                return Some(Err(DataError::field(
                    path,
                    format!("line {}", i + 1),
                    "<line>",
                    "not valid UTF-8",
                )))
            }
            Err(source) => {
                return Some(Err(DataError::Io {
                    path: path.to_owned(),
                    source,
                }))
            }
        };
        let line = if i == 0 {
            line.trim_start_matches(BOM)
        } else {
            &line
        };
        if line.trim().is_empty() {
            return None;
        }
        Some(
            serde_json::from_str(line)
                .map(|v| (i + 1, v))
                .map_err(|e| DataError::Json {
                    path: path.to_owned(),
                    line: i + 1,
                    column: e.column(),
                    message: jsonl_hint(line, e.to_string()),
                }),
        )
    }))
}

/// serde's message for a JSON-lines record that does not parse, with what the line suggests
/// the file is instead.
fn jsonl_hint(line: &str, message: String) -> String {
    let t = line.trim();
    if t == "[" || (t.starts_with('[') && message.contains("EOF")) {
        format!("{message} (this looks like a JSON list; expected JSON lines: one object per line)")
    } else if t == "{" || (t.starts_with('{') && message.contains("EOF")) {
        format!("{message} (an object spanning lines? expected JSON lines: one object per line)")
    } else {
        message
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(dir: &tempfile::TempDir, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    /// The shape comes from the content: JSON lines named `.json` or `.JSONL`, a list named
    /// `.jsonl`, a pretty-printed object, a byte-order mark in front of any of them.
    #[test]
    fn the_shape_is_told_by_content_not_name() {
        let d = tempfile::tempdir().unwrap();
        let lines = "{\"id\": \"a\"}\n{\"id\": \"b\"}\n";
        for name in ["x.json", "x.JSONL", "x", "x.txt"] {
            let p = file(&d, name, lines);
            assert!(
                matches!(json_shape(&p).unwrap(), JsonShape::Lines { first_keys } if first_keys == ["id"])
            );
        }
        let p = file(&d, "bom.json", &format!("\u{feff}\n\n{lines}"));
        assert!(matches!(json_shape(&p).unwrap(), JsonShape::Lines { .. }));
        let p = file(&d, "list.jsonl", "  [\n{\"id\": 1}\n]\n");
        assert!(matches!(json_shape(&p).unwrap(), JsonShape::List));
        let p = file(&d, "pretty.json", "{\n  \"a\": 1\n}\n");
        assert!(matches!(json_shape(&p).unwrap(), JsonShape::Document));
        let p = file(&d, "empty.json", "\n\n");
        assert!(matches!(json_shape(&p).unwrap(), JsonShape::Document));
    }

    #[test]
    fn a_byte_order_mark_is_skipped_and_lists_read_as_lines_are_named() {
        let d = tempfile::tempdir().unwrap();
        let p = file(&d, "bom.json", "\u{feff}[1, 2]");
        assert_eq!(read_json(&p).unwrap(), serde_json::json!([1, 2]));
        let p = file(&d, "bom.jsonl", "\u{feff}{\"a\": 1}\n");
        let v: Vec<_> = jsonl_values(&p).unwrap().map(|r| r.unwrap()).collect();
        assert_eq!(v, vec![(1, serde_json::json!({"a": 1}))]);
        let p = file(&d, "list.jsonl", "[\n{\"a\": 1}\n]\n");
        let e = jsonl_values(&p)
            .unwrap()
            .next()
            .unwrap()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("list.jsonl") && e.contains("looks like a JSON list"),
            "{e}"
        );
    }
}
