//! A strict checker for the pages this crate writes, and for the site as a whole.
//!
//! Stricter than HTML5 parsing on purpose: every non-void element must be closed explicitly and
//! in order (no implied end tags), attribute values quoted, `&` only in character references,
//! `<` only opening markup. On top of well-formedness it checks what the report promises: one
//! `<html lang>`, a `<title>`, unique ids, labels pointing at existing ids, `alt` on every
//! image, `scope` on header cells; and, site-wide, that every local link and image exists and
//! that nothing is fetched from the network.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

/// One finding: where and what.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    pub file: PathBuf,
    pub line: usize,
    pub message: String,
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}: {}", self.file.display(), self.line, self.message)
    }
}

const VOID: &[&str] = &[
    "area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "track",
    "wbr",
];
const RAW_TEXT: &[&str] = &["script", "style"];

/// A start tag as found, for the site-level link check.
#[derive(Clone, Debug, PartialEq)]
pub struct Tag {
    pub name: String,
    pub attrs: Vec<(String, String)>,
    pub line: usize,
    /// Inside an `<svg>` (foreign content: its `<title>` is not the document's).
    pub in_svg: bool,
}

/// The result of checking one page: its problems and the tags seen.
pub struct Page {
    pub problems: Vec<Problem>,
    pub tags: Vec<Tag>,
}

/// Checks one HTML document; `file` names it in problems.
pub fn check_page(file: &Path, text: &str) -> Page {
    let mut problems = Vec::new();
    let mut tags = Vec::new();
    let bytes = text.as_bytes();
    let mut line = 1usize;
    let mut i = 0usize;
    let mut stack: Vec<(String, usize)> = Vec::new();
    let mut problem = |line: usize, message: String| {
        problems.push(Problem {
            file: file.to_path_buf(),
            line,
            message,
        })
    };
    let doctype = "<!DOCTYPE html>";
    if !text.starts_with(doctype) {
        problem(1, "the document does not start with <!DOCTYPE html>".into());
    } else {
        i = doctype.len();
    }
    let advance = |from: usize, to: usize, line: &mut usize| {
        *line += bytes[from..to].iter().filter(|&&b| b == b'\n').count();
    };
    while i < bytes.len() {
        match bytes[i] {
            b'<' => {
                if text[i..].starts_with("<!--") {
                    let Some(end) = text[i + 4..].find("-->") else {
                        problem(line, "unterminated comment".into());
                        break;
                    };
                    let to = i + 4 + end + 3;
                    advance(i, to, &mut line);
                    i = to;
                    continue;
                }
                let Some(rel_end) = tag_end(&bytes[i..]) else {
                    problem(line, "unterminated tag".into());
                    break;
                };
                let end = i + rel_end;
                let raw = &text[i + 1..end];
                let tag_line = line;
                advance(i, end + 1, &mut line);
                i = end + 1;
                if let Some(name) = raw.strip_prefix('/') {
                    let name = name.trim();
                    if !valid_name(name) {
                        problem(tag_line, format!("bad end tag `</{name}>`"));
                        continue;
                    }
                    match stack.pop() {
                        Some((open, _)) if open == name => {}
                        Some((open, open_line)) => {
                            problem(
                                tag_line,
                                format!("`</{name}>` closes `<{open}>` opened on line {open_line}"),
                            );
                            // Recover: unwind to a matching element if there is one.
                            if let Some(at) = stack.iter().rposition(|(n, _)| n == name) {
                                stack.truncate(at);
                            } else {
                                stack.push((open, open_line));
                            }
                        }
                        None => problem(tag_line, format!("`</{name}>` with nothing open")),
                    }
                    continue;
                }
                let (self_closing, body) = match raw.strip_suffix('/') {
                    Some(b) => (true, b),
                    None => (false, raw),
                };
                let (name, attrs) = match parse_tag(body) {
                    Ok(t) => t,
                    Err(m) => {
                        problem(tag_line, m);
                        continue;
                    }
                };
                let in_svg = stack.iter().any(|(n, _)| n == "svg");
                if self_closing && !in_svg && !VOID.contains(&name.as_str()) {
                    problem(
                        tag_line,
                        format!("`<{name}/>`: only void or SVG elements may self-close"),
                    );
                }
                tags.push(Tag {
                    name: name.clone(),
                    attrs,
                    line: tag_line,
                    in_svg,
                });
                if RAW_TEXT.contains(&name.as_str()) {
                    let close = format!("</{name}>");
                    let Some(end) = text[i..].find(&close) else {
                        problem(tag_line, format!("`<{name}>` never closed"));
                        break;
                    };
                    advance(i, i + end + close.len(), &mut line);
                    i += end + close.len();
                    continue;
                }
                if !self_closing && !VOID.contains(&name.as_str()) {
                    stack.push((name, tag_line));
                }
            }
            b'&' => {
                let rest = &text[i + 1..];
                let len = rest.find(';').filter(|&n| n <= 10);
                match len {
                    Some(n) if valid_reference(&rest[..n]) => i += n + 2,
                    _ => {
                        problem(line, "`&` that does not start a character reference".into());
                        i += 1;
                    }
                }
            }
            b'>' => {
                problem(line, "stray `>` in text (write &gt;)".into());
                i += 1;
            }
            b'\n' => {
                line += 1;
                i += 1;
            }
            _ => i += 1,
        }
    }
    for (name, l) in stack.iter().rev() {
        problem(*l, format!("`<{name}>` is never closed"));
    }
    structure(file, &tags, &mut problems);
    Page { problems, tags }
}

/// The index of the `>` ending a tag that starts at `bytes[0] == b'<'`, skipping quoted values.
fn tag_end(bytes: &[u8]) -> Option<usize> {
    let mut quote = None;
    for (k, &b) in bytes.iter().enumerate().skip(1) {
        match (quote, b) {
            (None, b'"') | (None, b'\'') => quote = Some(b),
            (Some(q), b) if b == q => quote = None,
            (None, b'>') => return Some(k),
            (None, b'<') => return None,
            _ => {}
        }
    }
    None
}

fn valid_name(name: &str) -> bool {
    let mut chars = name.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic())
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '-' || c == ':')
}

fn valid_reference(body: &str) -> bool {
    if let Some(hex) = body.strip_prefix("#x").or_else(|| body.strip_prefix("#X")) {
        !hex.is_empty() && hex.chars().all(|c| c.is_ascii_hexdigit())
    } else if let Some(dec) = body.strip_prefix('#') {
        !dec.is_empty() && dec.chars().all(|c| c.is_ascii_digit())
    } else {
        [
            "amp", "lt", "gt", "quot", "apos", "nbsp", "middot", "ndash", "mdash", "rarr", "larr",
        ]
        .contains(&body)
    }
}

type Attrs = Vec<(String, String)>;

/// Splits `name attr="v" ...` (no `<`, `>` or trailing `/`); values must be quoted.
fn parse_tag(body: &str) -> Result<(String, Attrs), String> {
    let body = body.trim_end();
    let name_end = body
        .find(|c: char| c.is_ascii_whitespace())
        .unwrap_or(body.len());
    let name = &body[..name_end];
    if !valid_name(name) {
        return Err(format!("bad tag name `{name}`"));
    }
    let mut attrs: Attrs = Vec::new();
    let mut rest = body[name_end..].trim_start();
    while !rest.is_empty() {
        let key_end = rest
            .find(|c: char| c == '=' || c.is_ascii_whitespace())
            .unwrap_or(rest.len());
        let key = &rest[..key_end];
        if !valid_name(key) {
            return Err(format!("`<{name}>`: bad attribute name `{key}`"));
        }
        rest = rest[key_end..].trim_start();
        let value = if let Some(after) = rest.strip_prefix('=') {
            let after = after.trim_start();
            let q = after.chars().next();
            let Some(q @ ('"' | '\'')) = q else {
                return Err(format!("`<{name}>`: attribute `{key}` value is not quoted"));
            };
            let Some(close) = after[1..].find(q) else {
                return Err(format!("`<{name}>`: attribute `{key}` value never ends"));
            };
            let v = &after[1..1 + close];
            rest = after[close + 2..].trim_start();
            if v.contains('<') {
                return Err(format!("`<{name}>`: `<` in attribute `{key}`"));
            }
            v.to_string()
        } else {
            String::new()
        };
        if attrs.iter().any(|(k, _)| k == key) {
            return Err(format!("`<{name}>`: duplicate attribute `{key}`"));
        }
        attrs.push((key.to_string(), value));
    }
    Ok((name.to_ascii_lowercase(), attrs))
}

fn attr<'a>(tag: &'a Tag, key: &str) -> Option<&'a str> {
    tag.attrs
        .iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.as_str())
}

/// Document-level rules: structure, ids, labels, alt text, header scopes.
fn structure(file: &Path, tags: &[Tag], problems: &mut Vec<Problem>) {
    let mut push = |line, message: String| {
        problems.push(Problem {
            file: file.to_path_buf(),
            line,
            message,
        })
    };
    let count = |name: &str| tags.iter().filter(|t| t.name == name && !t.in_svg).count();
    for (name, want) in [
        ("html", 1),
        ("head", 1),
        ("body", 1),
        ("title", 1),
        ("main", 1),
    ] {
        if count(name) != want {
            push(
                1,
                format!("expected {want} <{name}>, found {}", count(name)),
            );
        }
    }
    if let Some(html) = tags.iter().find(|t| t.name == "html") {
        if attr(html, "lang").is_none_or(str::is_empty) {
            push(html.line, "<html> without lang".into());
        }
    }
    if !tags
        .iter()
        .any(|t| t.name == "meta" && attr(t, "charset").is_some())
    {
        push(1, "no <meta charset>".into());
    }
    let mut ids: HashMap<&str, usize> = HashMap::new();
    for t in tags {
        if let Some(id) = attr(t, "id") {
            if let Some(first) = ids.insert(id, t.line) {
                push(
                    t.line,
                    format!("duplicate id `{id}` (first on line {first})"),
                );
            }
        }
    }
    for t in tags {
        match t.name.as_str() {
            "img" if attr(t, "alt").is_none() => push(t.line, "<img> without alt".into()),
            "th" if attr(t, "scope").is_none() => push(t.line, "<th> without scope".into()),
            "label" => match attr(t, "for") {
                Some(target) if ids.contains_key(target) => {}
                Some(target) => push(t.line, format!("<label for=\"{target}\">: no such id")),
                None => push(t.line, "<label> without for".into()),
            },
            _ => {}
        }
        for key in ["aria-labelledby", "aria-describedby", "aria-controls"] {
            for id in attr(t, key).unwrap_or("").split_ascii_whitespace() {
                if !ids.contains_key(id) {
                    push(t.line, format!("{key} names missing id `{id}`"));
                }
            }
        }
        if let Some(target) = attr(t, "href").and_then(|h| h.strip_prefix('#')) {
            if !target.is_empty() && !ids.contains_key(target) {
                push(t.line, format!("link to missing id `#{target}`"));
            }
        }
    }
}

/// What [`check_site`] found, with counts for the caller to report.
pub struct SiteCheck {
    pub pages: usize,
    pub local_references: usize,
    pub problems: Vec<Problem>,
}

/// Checks every `.html` page under `root`: well-formed (see [`check_page`]); every local `href`
/// and `src` (and SVG `<image href>`) names an existing file inside the site; no URL with a
/// scheme or `//` host is loaded, so the site works offline and leaks nothing.
pub fn check_site(root: &Path) -> std::io::Result<SiteCheck> {
    let mut files = Vec::new();
    collect_html(root, &mut files)?;
    files.sort();
    let mut problems = Vec::new();
    let mut local_references = 0;
    let mut existing: HashSet<PathBuf> = HashSet::new();
    for file in &files {
        let text = std::fs::read_to_string(file)?;
        let page = check_page(file, &text);
        problems.extend(page.problems);
        let dir = file.parent().unwrap_or(root);
        for tag in &page.tags {
            for key in ["href", "src"] {
                let Some(url) = attr(tag, key) else { continue };
                if tag.name == "a" && (url.starts_with('#') || url.is_empty()) {
                    continue;
                }
                if url.contains("://") || url.starts_with("//") || url.starts_with("data:") {
                    // Anchors may point anywhere (none do today); nothing may be fetched.
                    if tag.name != "a" {
                        problems.push(Problem {
                            file: file.clone(),
                            line: tag.line,
                            message: format!("<{}> loads `{url}` from outside the site", tag.name),
                        });
                    }
                    continue;
                }
                let path_part = url.split(['#', '?']).next().unwrap_or("");
                if path_part.is_empty() {
                    continue;
                }
                local_references += 1;
                let target = normalise(&dir.join(path_part));
                if !target.starts_with(normalise(root)) {
                    problems.push(Problem {
                        file: file.clone(),
                        line: tag.line,
                        message: format!("`{url}` points outside the site"),
                    });
                } else if !existing.contains(&target) {
                    if target.is_file() {
                        existing.insert(target);
                    } else {
                        problems.push(Problem {
                            file: file.clone(),
                            line: tag.line,
                            message: format!("`{url}` does not exist"),
                        });
                    }
                }
            }
        }
    }
    Ok(SiteCheck {
        pages: files.len(),
        local_references,
        problems,
    })
}

fn collect_html(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            collect_html(&path, out)?;
        } else if path.extension().is_some_and(|e| e == "html") {
            out.push(path);
        }
    }
    Ok(())
}

/// Resolves `.` and `..` without touching the file system.
fn normalise(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            std::path::Component::ParentDir => {
                out.pop();
            }
            std::path::Component::CurDir => {}
            other => out.push(other),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problems(body: &str) -> Vec<String> {
        let doc = format!(
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>t</title></head>\
             <body><main>{body}</main></body></html>\n"
        );
        check_page(Path::new("p.html"), &doc)
            .problems
            .into_iter()
            .map(|p| p.message)
            .collect()
    }

    #[test]
    fn accepts_a_clean_page() {
        assert_eq!(
            problems(
                "<p id=\"a\">x &amp; y &#39; &#x2192;</p><img src=\"a.jpg\" alt=\"\"><br>\
                 <svg viewBox=\"0 0 1 1\"><path d=\"M0 0\"/></svg><label for=\"a\">l</label>\
                 <script>if (a < b && c > d) {}</script><table><tr><th scope=\"col\">h</th></tr></table>"
            ),
            Vec::<String>::new()
        );
    }

    #[test]
    fn finds_each_kind_of_mistake() {
        let cases = [
            ("<p>a <b>b</p></b>", "closes"),
            ("<div>", "closes `<div>`"),
            ("<p>", "closes `<p>`"),
            ("a & b", "character reference"),
            ("a > b", "stray"),
            ("<p class=x>a</p>", "not quoted"),
            ("<p a=\"1\" a=\"2\">a</p>", "duplicate attribute"),
            ("<div/>", "self-close"),
            ("<img src=\"a.jpg\">", "without alt"),
            ("<table><tr><th>h</th></tr></table>", "without scope"),
            ("<i id=\"x\"></i><i id=\"x\"></i>", "duplicate id"),
            ("<label for=\"nope\">l</label>", "no such id"),
            ("<a href=\"#nope\">l</a>", "missing id"),
            ("<svg aria-labelledby=\"t\"></svg>", "missing id `t`"),
            ("<main></main>", "expected 1 <main>"),
        ];
        for (body, want) in cases {
            let found = problems(body);
            assert!(
                found.iter().any(|m| m.contains(want)),
                "{body}: expected `{want}` in {found:?}"
            );
        }
        let page = check_page(
            Path::new("p.html"),
            "<html><head></head><body></body></html>",
        );
        let all: Vec<String> = page.problems.iter().map(|p| p.message.clone()).collect();
        assert!(all.iter().any(|m| m.contains("DOCTYPE")), "{all:?}");
        assert!(all.iter().any(|m| m.contains("lang")), "{all:?}");
        assert!(all.iter().any(|m| m.contains("<title>")), "{all:?}");
    }

    #[test]
    fn site_links_must_exist_and_stay_offline() {
        let dir = tempfile::tempdir().unwrap();
        let head =
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>t</title>";
        std::fs::create_dir_all(dir.path().join("items")).unwrap();
        std::fs::write(dir.path().join("style.css"), "").unwrap();
        std::fs::write(
            dir.path().join("index.html"),
            format!("{head}<link rel=\"stylesheet\" href=\"style.css\"></head><body><main><a href=\"items/1.html\">1</a>\
                     <a href=\"items/2.html#x\">2</a></main></body></html>"),
        )
        .unwrap();
        std::fs::write(
            dir.path().join("items/1.html"),
            format!("{head}<script src=\"https://cdn.example/x.js\"></script></head><body><main>\
                     <img src=\"../../outside.jpg\" alt=\"\"><a href=\"../index.html\">i</a></main></body></html>"),
        )
        .unwrap();
        let report = check_site(dir.path()).unwrap();
        assert_eq!(report.pages, 2);
        let all: Vec<String> = report.problems.iter().map(|p| p.to_string()).collect();
        assert_eq!(all.len(), 3, "{all:?}");
        assert!(all[0].contains("items/2.html#x` does not exist"), "{all:?}");
        assert!(
            all.iter().any(|m| m.contains("from outside the site")),
            "{all:?}"
        );
        assert!(
            all.iter().any(|m| m.contains("points outside the site")),
            "{all:?}"
        );
    }
}
