//! METEOR's `-norm` text normalisation for English (`edu.cmu.meteor.util.Normalizer`, a Moses
//! tokenizer variant), followed by Java's lowercasing and `StringTokenizer` word split.
//!
//! The toolkit feeds METEOR text that its PTB tokenizer has already lowercased and stripped of
//! most punctuation, so nearly every line is plain `[a-z0-9 ]`; that case is the identity and
//! skips the regular expressions, which would otherwise dominate the run time.

use regex::Regex;
use std::collections::HashMap;
use std::sync::OnceLock;

/// How a non-breaking prefix keeps its period (Moses' `nonbreaking_prefix` file).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Prefix {
    Any,
    NumericOnly,
}

/// Parses `nonbreaking/english.prefixes`.
pub fn parse_prefixes(text: &str) -> HashMap<String, Prefix> {
    let mut out = HashMap::new();
    for line in text.lines() {
        let mut tok = line.split(JAVA_DELIMS).filter(|t| !t.is_empty());
        let Some(pre) = tok.next() else { continue };
        if pre.starts_with('#') {
            continue;
        }
        let kind = match tok.next() {
            Some("#NUMERIC_ONLY#") => Prefix::NumericOnly,
            _ => Prefix::Any,
        };
        out.insert(pre.to_string(), kind);
    }
    out
}

/// `java.util.StringTokenizer`'s default delimiters.
pub const JAVA_DELIMS: &[char] = &[' ', '\t', '\n', '\r', '\u{c}'];

/// Java's `String.trim`: strips every char up to U+0020.
pub fn java_trim(s: &str) -> &str {
    s.trim_matches(|c: char| c <= ' ')
}

const ALPHA: &str = "A-Za-zŠŽšžŸÀ-ÖØ-öø-žЀ-ӿԀ-ԧꙀ-ꙮ꙾-ꚗᴀ-ᵿ";
const ALNUM: &str = "0-9A-Za-zŠŽšžŸÀ-ÖØ-öø-žЀ-ӿԀ-ԧꙀ-ꙮ꙾-ꚗᴀ-ᵿ";

struct Patterns {
    sep_other: Regex,
    multi_dot: Regex,
    multi_dot2: Regex,
    comma: Regex,
    comma2: Regex,
    comma3: Regex,
    quote: Regex,
    quote2: Regex,
    rm_dash: Regex,
    cont: [Regex; 5],
    nbp_alpha: Regex,
    white: Regex,
}

fn patterns() -> &'static Patterns {
    static P: OnceLock<Patterns> = OnceLock::new();
    P.get_or_init(|| {
        let re = |s: &str| Regex::new(s).expect("static METEOR normalizer pattern");
        Patterns {
            // Java's \s is ASCII whitespace (space, \t, \n, \x0B, \f, \r).
            sep_other: re(&format!("([^{ALNUM} \\t\\n\\x0B\\f\\r\\.'`,\\-‘’])")),
            multi_dot: re(r"\.(\.+)"),
            multi_dot2: re(r"DOTMULTI\.([^.])"),
            comma: re("([^0-9]),([^0-9])"),
            comma2: re("([0-9]),([^0-9])"),
            comma3: re("([^0-9]),([0-9])"),
            quote: re("([`‘’])"),
            quote2: re("([“”]|'')"),
            rm_dash: re(&format!("([{ALNUM}\\.])-([{ALNUM}])")),
            cont: [
                re(&format!("([^{ALPHA}])'([^{ALPHA}])")),
                re(&format!("([^{ALPHA}0-9])'([{ALPHA}])")),
                re(&format!("([{ALPHA}])'([^{ALPHA}])")),
                re(&format!("([{ALPHA}])'([{ALPHA}])")),
                re("([0-9])'(s)"),
            ],
            nbp_alpha: re(&format!("[{ALPHA}]")),
            white: re("[\u{20}\u{2000}-\u{200a}\u{202f}\u{205f}\u{3000}\u{a0}]+"),
        }
    })
}

/// Normalises one line exactly as `-l en -norm` does (punctuation kept), lowercases it and splits
/// it into words.
pub fn normalize_words(line: &str, prefixes: &HashMap<String, Prefix>) -> Vec<String> {
    if line
        .bytes()
        .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b' ')
    {
        return line
            .split(' ')
            .filter(|w| !w.is_empty())
            .map(String::from)
            .collect();
    }
    let text = normalize_line(line, prefixes).to_lowercase();
    text.split(JAVA_DELIMS)
        .filter(|w| !w.is_empty())
        .map(String::from)
        .collect()
}

fn normalize_line(line: &str, prefixes: &HashMap<String, Prefix>) -> String {
    let p = patterns();
    let mut s = format!(" {line} ");
    s = p.sep_other.replace_all(&s, " ${1} ").into_owned();
    s = p.multi_dot.replace_all(&s, " DOTMULTI${1}").into_owned();
    while s.contains("DOTMULTI.") {
        s = p
            .multi_dot2
            .replace_all(&s, "DOTDOTMULTI ${1}")
            .into_owned();
        s = s.replace("DOTMULTI.", "DOTDOTMULTI");
    }
    s = p.comma.replace_all(&s, "${1} , ${2}").into_owned();
    s = p.comma2.replace_all(&s, "${1} , ${2}").into_owned();
    s = p.comma3.replace_all(&s, "${1} , ${2}").into_owned();
    s = p.quote.replace_all(&s, "'").into_owned();
    s = p.quote2.replace_all(&s, " \" ").into_owned();
    s = s.replace('–', "-").replace("--", "-");
    s = p.rm_dash.replace_all(&s, "${1} ${2}").into_owned();
    s = p.cont[0].replace_all(&s, "${1} ' ${2}").into_owned();
    s = p.cont[1].replace_all(&s, "${1} ' ${2}").into_owned();
    s = p.cont[2].replace_all(&s, "${1} ' ${2}").into_owned();
    s = p.cont[3].replace_all(&s, "${1} '${2}").into_owned();
    s = p.cont[4].replace_all(&s, "${1} '${2}").into_owned();

    let words: Vec<&str> = s.split(JAVA_DELIMS).filter(|w| !w.is_empty()).collect();
    let mut out = String::with_capacity(s.len() + 8);
    for (i, word) in words.iter().enumerate() {
        let next = words.get(i + 1);
        if word.chars().count() > 1 && word.ends_with('.') {
            let pre = &word[..word.len() - 1];
            let kind = prefixes.get(pre).copied();
            if pre.contains('.') && p.nbp_alpha.is_match(pre) {
                out.push_str(&word.replace('.', ""));
            } else if kind == Some(Prefix::Any)
                || next.is_some_and(|n| n.starts_with(|c: char| c.is_ascii_lowercase()))
                || (kind == Some(Prefix::NumericOnly)
                    && next.is_some_and(|n| n.starts_with(|c: char| c.is_ascii_digit())))
            {
                out.push_str(word);
            } else {
                out.push_str(pre);
                out.push_str(" .");
            }
        } else {
            out.push_str(word);
        }
        out.push(' ');
    }
    let mut s = out;
    while s.contains("DOTDOTMULTI") {
        s = s.replace("DOTDOTMULTI", "DOTMULTI.");
    }
    s = s.replace("DOTMULTI", ".");
    java_trim(&p.white.replace_all(&s, " ")).to_string()
}
