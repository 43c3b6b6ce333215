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
    String::from_utf8(bytes).map_err(|e| DataError::Utf8 {
        path: path.to_owned(),
        offset: e.utf8_error().valid_up_to(),
    })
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
    let mut f = std::fs::File::create(&tmp).map_err(err)?;
    f.write_all(bytes).map_err(err)?;
    f.sync_all().map_err(err)?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(err)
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
        if line.trim().is_empty() {
            return None;
        }
        Some(
            serde_json::from_str(&line)
                .map(|v| (i + 1, v))
                .map_err(|e| DataError::Json {
                    path: path.to_owned(),
                    line: i + 1,
                    column: e.column(),
                    message: e.to_string(),
                }),
        )
    }))
}
