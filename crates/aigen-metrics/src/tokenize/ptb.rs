//! A native re-implementation of what coco-caption's tokenizer step produces: Stanford
//! PTBTokenizer 3.4.1 run with `-preserveLines -lowerCase` (one caption per line), followed by the
//! toolkit's punctuation filter.
//!
//! Only the lexer behaviour observable on caption-like text is reproduced, rule by rule, and
//! checked against the real tokenizer's output on every R2R and REVERIE instruction
//! (see the golden fixture `tests/fixtures/ptb_golden.json`) and on seeded strings over every
//! Unicode general category (`tests/fixtures/ptb_unicode.jsonl`). Character classes and
//! Java's lowercasing are tables measured on the jar and the JVM (`classes.rs`). Notable quirks
//! kept on purpose: lowercasing happens before the filter (so `-lsb-` survives), letters joined
//! by a period stay one token (`stairs.Turn -> stairs.turn`), and the last line of each call
//! lexes its final two-letter contraction differently (`she'll` at the very end gives
//! `she ` ll`, the backquote then being filtered).

use super::classes;
use rayon::prelude::*;

/// Tokens the toolkit drops after tokenizing (`PUNCTUATIONS` in `ptbtokenizer.py`).
pub const PUNCTUATION_FILTER: [&str; 17] = [
    "''", "'", "``", "`", "-LRB-", "-RRB-", "-LCB-", "-RCB-", ".", "?", "!", ",", ":", "-", "--",
    "...", ";",
];

/// Tokenizes the captions of one tokenizer call (one caption per line, in order) and applies the
/// punctuation filter; returns one space-joined string per caption.
///
/// Captions must not contain line breaks: the caller decides how `\r`/`\n` are handled (the
/// protocol replaces both with spaces). The jar reads the call as one text, so a caption's
/// last token can depend on the next caption's first characters (its lookahead crosses the
/// line break) and the last caption is lexed at end of input: refs and candidates must be
/// separate calls, in the toolkit's order.
pub fn tokenize_call<S: AsRef<str> + Sync>(captions: &[S]) -> Vec<String> {
    // Lines are lexed independently but for that lookahead, so in parallel.
    captions
        .par_iter()
        .enumerate()
        .map(|(i, c)| {
            let following = captions[i + 1..].iter().map(|c| c.as_ref());
            let tokens = lex_line(c.as_ref(), following);
            let mut kept: Vec<String> = tokens.into_iter().map(|t| java_lowercase(&t)).collect();
            // pycocoevalcap strips the jar's output line (`line.rstrip()`) before splitting.
            while let Some(last) = kept.last_mut() {
                let trimmed = last.trim_end_matches(is_python_space).len();
                last.truncate(trimmed);
                if !last.is_empty() {
                    break;
                }
                kept.pop();
            }
            kept.retain(|t| !is_filtered(t));
            kept.join(" ")
        })
        .collect()
}

/// Java's `toLowerCase` (OpenJDK 17, English locale), which the jar's `-lowerCase` applies to
/// each token: its own mapping table (so characters newer than its Unicode stay as they are)
/// and its rule for a final capital sigma (a cased letter anywhere before it in its word, none
/// after: `x10Σ` gives `x10ς`, where Unicode's rule wants the cased letter right before it).
/// Both measured by `scripts/fixtures/ptb_char_classes.py`.
fn java_lowercase(token: &str) -> String {
    fn finds<'c>(mut run: impl Iterator<Item = &'c char>, cased: &[(u16, u16)]) -> bool {
        let is = |table: &[(u16, u16)], c: char| classes::contains(table, c);
        // The first character of the run that is cased or breaks the word decides.
        run.find(|&&d| is(cased, d) || !is(&classes::SIGMA_JOINS, d))
            .is_some_and(|&d| is(cased, d))
    }
    if token.is_ascii() {
        return token.to_ascii_lowercase();
    }
    let chars: Vec<char> = token.chars().collect();
    let mut out = String::with_capacity(token.len());
    for (k, &c) in chars.iter().enumerate() {
        match c {
            '\u{03A3}' => {
                let before = finds(chars[..k].iter().rev(), &classes::SIGMA_CASED);
                let after = finds(chars[k + 1..].iter(), &classes::SIGMA_CASED_AFTER);
                out.push(if before && !after {
                    '\u{03C2}'
                } else {
                    '\u{03C3}'
                });
            }
            '\u{0130}' => out.push_str("i\u{0307}"),
            c => out.push(classes::java_lower(c)),
        }
    }
    out
}

/// Python's `str.isspace`, which `rstrip` uses: Unicode white space and U+001C..U+001F.
fn is_python_space(c: char) -> bool {
    c.is_whitespace() || ('\u{1C}'..='\u{1F}').contains(&c)
}

/// How far past its line the lexer may look: the longest lookahead of its rules (a space run
/// and a sentence-starting word after an acronym) stays well within this.
const LOOKAHEAD: usize = 64;

/// The filter compares against the lowercased tokens, which is why the upper-case bracket
/// names in the toolkit's list never match.
fn is_filtered(token: &str) -> bool {
    PUNCTUATION_FILTER.contains(&token)
}

/// The lexer's spaces and line ends (`SPACENL`): line ends only occur in the lookahead past a
/// line, or in a caption whose caller left them (where the jar would split it).
fn is_space(c: char) -> bool {
    matches!(
        c,
        ' ' | '\t'
            | '\n'
            | '\r'
            | '\u{000B}'
            | '\u{000C}'
            | '\u{2028}'
            | '\u{2029}'
            | '\u{00A0}'
            | '\u{3000}'
            | '\u{2000}'..='\u{200A}'
    )
}

/// The lexer's `LETTER`: `[:letter:]` of its (older) Unicode tables plus the combining and
/// spacing marks it adds so that accented and Indic words stay whole (`cafe\u{301}`, `नमस्ते`).
fn is_letter(c: char) -> bool {
    if c.is_ascii() {
        return c.is_ascii_alphabetic(); // the tables' ASCII rows, without the search
    }
    classes::contains(&classes::LETTER, c)
}

/// `[:letter:]` without the added marks: what the hyphenated-word rule joins.
fn is_jletter(c: char) -> bool {
    if c.is_ascii() {
        return c.is_ascii_alphabetic();
    }
    classes::contains(&classes::JLETTER, c)
}

fn is_digit(c: char) -> bool {
    if c.is_ascii() {
        return c.is_ascii_digit();
    }
    classes::contains(&classes::DIGIT, c)
}

fn is_alnum(c: char) -> bool {
    is_letter(c) || is_digit(c)
}

fn is_jalnum(c: char) -> bool {
    is_jletter(c) || is_digit(c)
}

/// The lexer's `APOS` (CP1252's right quote at U+0092 included).
fn is_apostrophe(c: char) -> bool {
    matches!(c, '\'' | '\u{2019}' | '\u{0092}')
}

/// `APOSETCETERA`: an apostrophe or a left single quote, as inside `d'Artagnan`-like words.
fn is_apos_etc(c: char) -> bool {
    is_apostrophe(c) || matches!(c, '`' | '\u{0091}' | '\u{2018}' | '\u{201B}')
}

/// Quote characters of which the lexer joins up to two into one token (`’“`).
fn is_quote(c: char) -> bool {
    matches!(
        c,
        '`' | '\u{2018}'..='\u{201F}'
            | '\u{0091}'..='\u{0094}'
            | '\u{2039}'
            | '\u{203A}'
            | '\u{00AB}'
            | '\u{00BB}'
    )
}

/// A quote token as the lexer normalizes it (LaTeX style: left ones to backquotes, right ones
/// to apostrophes; low and reversed double quotes stay).
fn normalize_quote(c: char) -> &'static str {
    match c {
        '`' | '\u{0091}' | '\u{2018}' | '\u{201B}' | '\u{2039}' => "`",
        '\'' | '\u{0092}' | '\u{2019}' | '\u{203A}' => "'",
        '\u{0093}' | '\u{201C}' | '\u{00AB}' => "``",
        '\u{0094}' | '\u{201D}' | '\u{00BB}' => "''",
        '\u{201A}' => "\u{201A}",
        '\u{201E}' => "\u{201E}",
        _ => "\u{201F}",
    }
}

/// Characters the 3.4.1 lexer emits as tokens of their own (symbols and punctuation its rules
/// name); any other non-word character is untokenizable there and silently deleted (its default
/// `untokenizable=firstDelete`).
fn is_misc_symbol(c: char) -> bool {
    classes::contains(&classes::SYMBOL, c)
}

/// Abbreviations that may end a sentence: before a capitalised word (or at the end of the
/// input) the lexer emits the abbreviation and an extra `.` token.
const ABBREV_SENTENCE_FINAL: &[&str] = &[
    "jr", "sr", "inc", "ltd", "co", "corp", "bros", "jan", "feb", "mar", "apr", "jun", "jul",
    "aug", "sep", "sept", "oct", "nov", "dec", "mon", "tue", "tues", "wed", "thu", "thurs", "fri",
    "blvd", "rd", "etc", "est", "al", "sq", "calif", "fla", "plc", "pty", "ga", "va",
];

/// Abbreviations that keep their period and never end a sentence.
const ABBREV_INNER: &[&str] = &[
    "mr", "mrs", "ms", "dr", "st", "ave", "mt", "ft", "dept", "vs", "cf", "gov", "gen", "sen",
    "rep", "rev", "prof", "sgt", "capt", "col", "lt", "adm", "pres", "hon", "messrs", "mlle",
    "mme", "ph", "pvt", "sens", "ste", "supt", "wm",
];

/// Abbreviations that keep their period only before a number (`no. 5`, `fig. 3`).
const ABBREV_BEFORE_NUMBER: &[&str] = &["no", "nos", "ca", "fig", "pp", "op"];

/// After a single letter or an acronym with periods, one of these words (followed by a space,
/// `?`, `!` or the end) makes the period a sentence end.
const SENTENCE_STARTERS: &[&str] = &[
    "A",
    "About",
    "According",
    "Additionally",
    "After",
    "All",
    "Also",
    "Although",
    "An",
    "Another",
    "As",
    "At",
    "Before",
    "Both",
    "But",
    "By",
    "Did",
    "During",
    "Each",
    "Earlier",
    "Following",
    "For",
    "From",
    "He",
    "Her",
    "Here",
    "His",
    "How",
    "However",
    "If",
    "In",
    "It",
    "Its",
    "Last",
    "Later",
    "Many",
    "More",
    "Most",
    "Mr.",
    "Mrs.",
    "Ms.",
    "Now",
    "On",
    "Once",
    "One",
    "Other",
    "Our",
    "She",
    "Since",
    "So",
    "Some",
    "Such",
    "That",
    "The",
    "Their",
    "Then",
    "There",
    "These",
    "They",
    "This",
    "Two",
    "Under",
    "Upon",
    "We",
    "When",
    "While",
    "What",
    "Who",
    "Why",
    "Yet",
    "You",
];

/// Whole words the lexer splits in two (case kept; lowercased later).
fn split_special(word: &str) -> Option<usize> {
    match word.to_lowercase().as_str() {
        "cannot" => Some(3),
        "gonna" | "gotta" | "wanna" | "lemme" | "gimme" => Some(3),
        _ => None,
    }
}

struct Lexer<'a> {
    /// The line, then what the jar would see after it: a line break and the following lines
    /// (at most [`LOOKAHEAD`] characters; nothing after the last line of a call).
    chars: &'a [char],
    /// Length of the line itself: tokens start and end inside it.
    len: usize,
    out: Vec<String>,
}

fn lex_line<'a>(line: &str, following: impl Iterator<Item = &'a str>) -> Vec<String> {
    let mut chars: Vec<char> = line.chars().collect();
    let len = chars.len();
    for next in following {
        if chars.len() >= len + LOOKAHEAD {
            break;
        }
        chars.push('\n');
        chars.extend(next.chars().take(len + LOOKAHEAD - chars.len()));
    }
    let mut lexer = Lexer {
        chars: &chars,
        len,
        out: Vec::new(),
    };
    lexer.run();
    lexer.out
}

impl Lexer<'_> {
    fn at(&self, i: usize) -> Option<char> {
        self.chars.get(i).copied()
    }

    fn text(&self, a: usize, b: usize) -> String {
        self.chars[a..b].iter().collect()
    }

    /// Emits a token with its soft hyphens removed, as the lexer does for words and numbers
    /// (a token of soft hyphens alone becomes `-`).
    fn emit(&mut self, s: impl Into<String>) {
        let mut s = s.into();
        if s.contains('\u{00AD}') {
            s.retain(|c| c != '\u{00AD}');
            if s.is_empty() {
                s.push('-');
            }
        }
        self.out.push(s);
    }

    fn run(&mut self) {
        let mut i = 0;
        while i < self.len {
            let c = self.chars[i];
            if is_space(c) {
                i += 1;
                continue;
            }
            i = self.step(i);
        }
    }

    /// Lexes one token starting at `i` (not a space); returns the position after it.
    fn step(&mut self, i: usize) -> usize {
        let c = self.chars[i];
        if let Some(end) = self.email(i).max(self.url_or_email(i)) {
            let t = self.text(i, end);
            self.out.push(t); // kept verbatim
            return end;
        }
        // A number may start with its sign or with `.`/`:`/`,` (`.5` is one token).
        if is_alnum(c)
            || (matches!(c, '-' | '+' | '.' | ':' | ',' | '\u{066B}' | '\u{066C}')
                && self.at(i + 1).is_some_and(is_digit))
            || (matches!(c, '-' | '+')
                && self.at(i + 1).is_some_and(|d| matches!(d, '.' | ':' | ','))
                && self.at(i + 2).is_some_and(is_digit))
        {
            return self.word(i);
        }
        match c {
            '.' => {
                let run = self.run_of(i, '.');
                if run >= 3 {
                    self.emit("...");
                    i + run.min(5)
                } else {
                    self.emit(".");
                    i + 1
                }
            }
            '\u{2026}' => {
                self.emit("...");
                i + 1
            }
            '?' | '!' => {
                let mut j = i;
                while self.at(j).is_some_and(|d| d == '?' || d == '!') {
                    j += 1;
                }
                let t = self.text(i, j);
                self.emit(t);
                j
            }
            ':' | ';' | '=' | '<' | '>' if self.smiley(i).is_some() => {
                let end = self.smiley(i).unwrap_or(i + 1);
                let t = normalize_brackets(&self.text(i, end));
                self.emit(t);
                end
            }
            ',' | ';' | ':' => {
                self.emit(c.to_string());
                i + 1
            }
            '-' => {
                let run = self.run_of(i, '-');
                match run {
                    1 => self.emit("-"),
                    2..=4 => self.emit("--"),
                    _ => {
                        let t = self.text(i, i + run);
                        self.emit(t)
                    }
                }
                i + run
            }
            '\u{2013}' | '\u{2014}' => {
                self.emit("--");
                i + 1
            }
            '"' => {
                let left = self.at(i + 1).is_some_and(|d| is_alnum(d) || d == '$');
                self.emit(if left { "``" } else { "''" });
                i + 1
            }
            c if is_apostrophe(c) => self.apostrophe(i),
            c if is_quote(c) => self.quote_run(i),
            '@' if self
                .at(i + 1)
                .is_some_and(|d| d.is_ascii_alphabetic() || d == '_') =>
            {
                // A Twitter name: `@[A-Za-z_][A-Za-z_0-9]*`.
                let mut j = i + 1;
                while self
                    .at(j)
                    .is_some_and(|d| d.is_ascii_alphanumeric() || d == '_')
                {
                    j += 1;
                }
                let t = self.text(i, j);
                self.emit(t);
                j
            }
            // Runs of these are one token (`@@`, `##`, `__`, `**`).
            '@' | '#' | '_' | '*' if self.at(i + 1) == Some(c) => {
                let run = self.run_of(i, c);
                let t = self.text(i, i + run);
                self.emit(t);
                i + run
            }
            '(' => self.one(i, "-LRB-"),
            ')' => self.one(i, "-RRB-"),
            '[' => self.one(i, "-LSB-"),
            ']' => self.one(i, "-RSB-"),
            '{' => self.one(i, "-LCB-"),
            '}' => self.one(i, "-RCB-"),
            '&' => {
                for (entity, value) in [("&amp;", "&"), ("&lt;", "<"), ("&gt;", ">")] {
                    if self.starts_with(i, entity) {
                        self.emit(value);
                        return i + entity.chars().count();
                    }
                }
                self.one(i, "&")
            }
            '#' if self.at(i + 1).is_some_and(is_letter) => {
                // A hashtag: `#` and letters only (`#door3` gives `#door` `3`).
                let mut j = i + 1;
                while self.at(j).is_some_and(is_letter) {
                    j += 1;
                }
                let t = self.text(i, j);
                self.emit(t);
                j
            }
            // Currency signs as the lexer normalizes them (`¢`, CP1252's euro at U+0080, ...).
            '\u{00A2}' => self.one(i, "cents"),
            '\u{00A3}' => self.one(i, "#"),
            '\u{0080}' | '\u{00A4}' | '\u{20A0}' | '\u{20AC}' => self.one(i, "$"),
            '\u{00BD}' => self.one(i, "1/2"),
            '\u{00BC}' => self.one(i, "1/4"),
            '\u{00BE}' => self.one(i, "3/4"),
            '\u{2153}' => self.one(i, "1/3"),
            '\u{2154}' => self.one(i, "2/3"),
            c if is_misc_symbol(c) => self.one(i, &c.to_string()),
            _ => i + 1, // untokenizable: deleted, as the 3.4.1 lexer does by default
        }
    }

    /// One or two quote characters, normalized one by one.
    fn quote_run(&mut self, i: usize) -> usize {
        let mut t = normalize_quote(self.chars[i]).to_string();
        if self.at(i + 1).is_some_and(is_quote) {
            t.push_str(normalize_quote(self.chars[i + 1]));
            self.emit(t);
            return i + 2;
        }
        self.emit(t);
        i + 1
    }

    fn one(&mut self, i: usize, token: &str) -> usize {
        self.emit(token);
        i + 1
    }

    fn starts_with(&self, i: usize, s: &str) -> bool {
        (i..).zip(s.chars()).all(|(j, c)| self.at(j) == Some(c))
    }

    fn run_of(&self, i: usize, c: char) -> usize {
        let mut j = i;
        while self.at(j) == Some(c) {
            j += 1;
        }
        j - i
    }

    /// `[<>]?[:;=][-o*']?[()DPdpO\\{@|\[\]]` not followed by an ASCII letter or digit.
    fn smiley(&self, i: usize) -> Option<usize> {
        let mut j = i;
        if matches!(self.at(j), Some('<' | '>')) {
            j += 1;
        }
        if !matches!(self.at(j), Some(':' | ';' | '=')) {
            return None;
        }
        j += 1;
        if matches!(self.at(j), Some('-' | 'o' | '*' | '\''))
            && matches!(
                self.at(j + 1),
                Some('(' | ')' | 'D' | 'P' | 'd' | 'p' | 'O' | '\\' | '{' | '@' | '|' | '[' | ']')
            )
        {
            j += 1;
        }
        if !matches!(
            self.at(j),
            Some('(' | ')' | 'D' | 'P' | 'd' | 'p' | 'O' | '\\' | '{' | '@' | '|' | '[' | ']')
        ) {
            return None;
        }
        j += 1;
        if self.at(j).is_some_and(|c| c.is_ascii_alphanumeric()) {
            return None;
        }
        Some(j)
    }

    /// The lexer's e-mail rule: an ASCII letter or digit, anything up to an `@` (more `@`s
    /// included), then dot-separated labels; only spaces, tabs, `"<>|(){}` and U+00A0 stop it.
    /// The longest such prefix, as the lexer's longest match.
    fn email(&self, i: usize) -> Option<usize> {
        if !self.at(i).is_some_and(|c| c.is_ascii_alphanumeric()) {
            return None;
        }
        let stop = |c: char| {
            matches!(
                c,
                ' ' | '\t'
                    | '\n'
                    | '\r'
                    | '\u{000C}'
                    | '"'
                    | '<'
                    | '>'
                    | '|'
                    | '('
                    | ')'
                    | '{'
                    | '}'
                    | '\u{00A0}'
            )
        };
        let mut run = i;
        while self.at(run).is_some_and(|c| !stop(c)) {
            run += 1;
        }
        let mut best = None;
        // Scan hosts after each `@`: labels end at `.`, and a label must be non-empty.
        for p in i + 1..run {
            if self.chars[p] != '@' {
                continue;
            }
            let mut label = 0;
            for e in p + 1..run {
                if self.chars[e] == '.' {
                    if label == 0 {
                        break;
                    }
                    label = 0;
                } else {
                    label += 1;
                    best = best.max(Some(e + 1));
                }
            }
        }
        best
    }

    fn url_or_email(&self, i: usize) -> Option<usize> {
        let stop =
            |c: char| is_space(c) || matches!(c, '"' | '<' | '>' | '|' | '(' | ')' | '{' | '}');
        let mut end = i;
        while self.at(end).is_some_and(|c| !stop(c)) {
            end += 1;
        }
        let run: String = self.text(i, end);
        let lower = run.to_lowercase();
        let is_url = lower.starts_with("http://")
            || lower.starts_with("https://")
            || lower.starts_with("www.");
        let is_email = {
            let mut parts = run.splitn(2, '@');
            match (parts.next(), parts.next()) {
                (Some(user), Some(host)) => {
                    !user.is_empty()
                        && user
                            .chars()
                            .next()
                            .is_some_and(|c| c.is_ascii_alphanumeric())
                        && host.contains('.')
                        && !host.contains('@')
                        && host
                            .chars()
                            .next()
                            .is_some_and(|c| c.is_ascii_alphanumeric())
                }
                _ => false,
            }
        };
        if !(is_url || is_email) {
            return None;
        }
        let mut e = end;
        while e > i && matches!(self.chars[e - 1], '.' | '!' | '?' | ',' | '-' | '\'') {
            e -= 1;
        }
        (e > i).then_some(e)
    }

    /// An apostrophe that is not part of a word: a reduced auxiliary (`'s`, `'ll`), `'n'`,
    /// a decade (`'90s`), or a quote (left before a letter, right otherwise).
    fn apostrophe(&mut self, i: usize) -> usize {
        if let Some(len) = self.aux_after(i) {
            let t = format!("'{}", self.text(i + 1, i + len));
            self.emit(t);
            return i + len;
        }
        let ascii = self.chars[i] == '\'';
        if matches!(self.at(i + 1), Some('n' | 'N')) {
            // `'n'` and `'n` (rock 'n' roll); an ASCII `'` before a letter and another
            // character is the lexer's inverted quote, a longer match.
            if self.at(i + 2).is_some_and(is_apostrophe) {
                let t = self.text(i, i + 3);
                self.emit(t);
                return i + 3;
            }
            let invert = ascii
                && self
                    .at(i + 2)
                    .is_some_and(|c| !matches!(c, ' ' | '\t' | '\n' | '\r' | '\u{00A0}'));
            if !invert {
                let t = self.text(i, i + 2);
                self.emit(t);
                return i + 2;
            }
        }
        // Decades: `'90s` (a 2-9, then 0s) anywhere, `'10` before a space or line break; the
        // token keeps its apostrophe as written.
        let (d1, d2) = (self.at(i + 1), self.at(i + 2));
        if d1.is_some_and(|c| c.is_ascii_digit()) && d2.is_some_and(|c| c.is_ascii_digit()) {
            if matches!(d1, Some('2'..='9'))
                && d2 == Some('0')
                && matches!(self.at(i + 3), Some('s' | 'S'))
            {
                let t = self.text(i, i + 4);
                self.emit(t);
                return i + 4;
            }
            if self.at(i + 3).is_some_and(is_space) {
                let t = self.text(i, i + 3);
                self.emit(t);
                return i + 3;
            }
        }
        if !ascii {
            return self.quote_run(i);
        }
        if self.at(i + 1) == Some('\'') {
            self.emit("''");
            return i + 2;
        }
        let left = self.at(i + 1).is_some_and(is_letter);
        self.emit(if left { "`" } else { "'" });
        i + 1
    }

    /// ASCII words with inner `.`/`,` joined by hyphens (`c.room-nino`, `3.5-d`, `turn-U.S.`):
    /// `[A-Za-z0-9][A-Za-z0-9.,]* (-([A-Za-z0-9]+ | acronym.))+` (soft hyphens anywhere).
    fn scan_hthing(&self, i: usize) -> usize {
        let plain = |c: char| c.is_ascii_alphanumeric() || c == '\u{00AD}';
        if !self.at(i).is_some_and(|c| c.is_ascii_alphanumeric()) {
            return i;
        }
        let mut j = i + 1;
        while self.at(j).is_some_and(|c| plain(c) || c == '.' || c == ',') {
            j += 1;
        }
        let mut end = i;
        while self.at(j) == Some('-') {
            // `U.S.` (letters joined by periods, then one) or a plain run, the longer.
            let mut acro = j + 1;
            while self.at(acro).is_some_and(|c| c.is_ascii_alphabetic())
                && self.at(acro + 1) == Some('.')
            {
                acro += 2;
            }
            let acro = (acro >= j + 5).then_some(acro);
            let mut run = j + 1;
            while self.at(run).is_some_and(plain) {
                run += 1;
            }
            let next = acro.unwrap_or(0).max(run);
            if next == j + 1 {
                break;
            }
            j = next;
            end = j;
        }
        end
    }

    /// `'s 'm 'd 're 've 'll` at `i`, whatever follows: its length.
    fn redaux_len(&self, i: usize) -> Option<usize> {
        let a = self.at(i + 1)?.to_ascii_lowercase();
        let b = self.at(i + 2).map(|c| c.to_ascii_lowercase());
        if matches!(a, 's' | 'm' | 'd') {
            return Some(2);
        }
        matches!(
            (a, b),
            ('r', Some('e')) | ('v', Some('e')) | ('l', Some('l'))
        )
        .then_some(3)
    }

    /// `(D{1,4}[- \u00A0])? D{1,4} (\\?/ | \u2044) D{1,4}` over every digit: its end.
    fn scan_fraction(&self, i: usize) -> Option<usize> {
        let digits = |k: usize| {
            let mut j = k;
            while j < k + 4 && self.at(j).is_some_and(is_digit) {
                j += 1;
            }
            (j > k).then_some(j)
        };
        let simple = |k: usize| {
            let j = digits(k)?;
            let j = match self.at(j) {
                Some('\\') if self.at(j + 1) == Some('/') => j + 2,
                Some('/' | '\u{2044}') => j + 1,
                _ => return None,
            };
            digits(j)
        };
        let whole = digits(i).and_then(|j| {
            matches!(self.at(j), Some('-' | ' ' | '\u{00A0}'))
                .then(|| simple(j + 1))
                .flatten()
        });
        whole.or_else(|| simple(i))
    }

    /// Length (apostrophe included) of a reduced auxiliary starting at the apostrophe `i`:
    /// `'s 'm 'd` anywhere before a non-letter, `'re 've 'll` only when some character follows
    /// (the lexer's lookahead needs one, hence the end-of-input quirk).
    fn aux_after(&self, i: usize) -> Option<usize> {
        if !self.at(i).is_some_and(is_apostrophe) {
            return None;
        }
        let a = self.at(i + 1)?.to_ascii_lowercase();
        let b = self.at(i + 2).map(|c| c.to_ascii_lowercase());
        // The lexer's right context here is `[^A-Za-z]`: `'s` before any other letter splits.
        // Only the ASCII `'` has a longer rival (the inverted quote before a letter), so `’d`
        // splits off whatever follows.
        let ascii = self.chars[i] == '\'';
        let boundary = |k: usize| !ascii || !self.at(k).is_some_and(|c| c.is_ascii_alphabetic());
        if matches!(a, 's' | 'm' | 'd') && boundary(i + 2) {
            return Some(2);
        }
        let two = matches!(
            (a, b),
            ('r', Some('e')) | ('v', Some('e')) | ('l', Some('l'))
        );
        if two && boundary(i + 3) {
            let something_follows = !ascii || self.at(i + 3).is_some();
            if something_follows {
                return Some(3);
            }
        }
        None
    }

    /// A token starting with a letter or digit (or a signed number).
    fn word(&mut self, i: usize) -> usize {
        let word_end = self.scan_word(i);
        let thing_end = self.scan_thing(i);
        let number_end = self.scan_number(i);
        let acronym_end = self.scan_acronym(i);
        let amp_end = self.scan_upper_amp(i);
        let hthing_end = self.scan_hthing(i);
        let end = word_end
            .max(thing_end)
            .max(number_end)
            .max(amp_end)
            .max(hthing_end);

        // `[A-HJ-XZn]` + apostrophe or left quote + two or more letters is one word
        // (`n'tnino`, `d‘Ꝅown`); an earlier rule than the others, so it wins ties.
        let apo_word = {
            let mut j = i + 2;
            while self.at(j).is_some_and(is_jletter) {
                j += 1;
            }
            let head = matches!(self.chars[i], 'A'..='H' | 'J'..='X' | 'Z' | 'n');
            (head && self.at(i + 1).is_some_and(is_apos_etc) && j >= i + 4).then_some(j)
        };
        // Two or more letters ending in an ASCII vowel, a quote, a vowel or capital, letters
        // (`ro’om`, `cafe‛Mr`).
        let vowel_word = {
            let mut k = i;
            while self.at(k).is_some_and(is_jletter) {
                k += 1;
            }
            let vowel = |c: char| "aeiouyAEIOUY".contains(c);
            // At least one letter before the vowel (`Y'all` is not one).
            let ok = k >= i + 2
                && vowel(self.chars[k - 1])
                && self.at(k).is_some_and(is_apos_etc)
                && self
                    .at(k + 1)
                    .is_some_and(|c| "aeiou".contains(c) || c.is_ascii_uppercase());
            ok.then(|| {
                let mut j = k + 2;
                while self.at(j).is_some_and(is_jletter) {
                    j += 1;
                }
                j
            })
        };
        // `d'` `l'` `j'` before anything but a reduced auxiliary (`d's` is `d` `'s`).
        let elided = (matches!(self.chars[i], 'l' | 'L' | 'd' | 'D' | 'j' | 'J')
            && self.at(i + 1).is_some_and(is_apostrophe)
            && self.redaux_len(i + 1).is_none())
        .then_some(i + 2);
        if let Some(a) = apo_word.max(vowel_word).max(elided).filter(|&a| a >= end) {
            let t = self.text(i, a);
            self.emit(t);
            return a;
        }
        // Capitals and a dollar sign (`US$`).
        let dollar = {
            let mut k = i;
            while self.at(k).is_some_and(|c| c.is_ascii_uppercase()) {
                k += 1;
            }
            (self.at(k) == Some('$')).then_some(k + 1)
        };
        if let Some(a) = dollar.filter(|&a| a > end) {
            let t = self.text(i, a);
            self.emit(t);
            return a;
        }
        if let Some(a) = self.scan_fraction(i).filter(|&a| a > end) {
            // The lexer turns the space of `1 1/2` into a no-break space, so it stays one token.
            let t = self.text(i, a).replace(' ', "\u{00A0}");
            self.emit(t);
            return a;
        }

        if let Some(a) = acronym_end {
            if a > end {
                return self.finish_acronym(i, a);
            }
        }
        // Single letter followed by a period: an initial (`a T. Stop` keeps `t.`).
        // Before a digit too: `c.3.5` lexes as `c.` `3.5`.
        if end == i + 1
            && self.chars[i].is_ascii_alphabetic()
            && self.at(end) == Some('.')
            && !self.at(end + 1).is_some_and(is_letter)
        {
            return self.finish_acronym(i, end + 1);
        }
        let token = self.text(i, end);
        // Abbreviations.
        let letters_end = {
            let mut k = i;
            while self.at(k).is_some_and(is_letter) {
                k += 1;
            }
            k
        };
        // A sentence-final abbreviation against a word joined by a period: the lexer's rules
        // look two characters past the period, which counts in its longest match, and the
        // word rule comes first (`Feb.x ` gives `Feb.` `x`, `etc.the` stays whole).
        if letters_end > i
            && self.at(letters_end) == Some('.')
            && ABBREV_SENTENCE_FINAL.contains(&self.text(i, letters_end).to_lowercase().as_str())
        {
            let own = letters_end + 1 - i;
            let matched = if self.at(letters_end + 2).is_some() {
                own + 2
            } else {
                own
            };
            if matched > word_end - i && matched >= end - i {
                return self.abbrev_sentence_final(i, letters_end);
            }
        }
        if end == word_end && self.at(end) == Some('.') && token.chars().all(is_letter) {
            let lower = token.to_lowercase();
            let after = end + 1;
            let next_alnum = self.at(after).is_some_and(is_alnum);
            // Only a letter (which continues the word) keeps `Mr.` from being one token.
            if !self.at(after).is_some_and(is_letter) && ABBREV_INNER.contains(&lower.as_str()) {
                self.emit(format!("{token}."));
                return after;
            }
            if !next_alnum && ABBREV_BEFORE_NUMBER.contains(&lower.as_str()) {
                let mut k = after;
                if self.at(k).is_some_and(is_space) {
                    k += 1;
                }
                if self.at(k).is_some_and(|c| c.is_ascii_digit()) {
                    self.emit(format!("{token}."));
                    return after;
                }
            }
        }
        // A word (plain, hyphenated or with digits) keeps its period before `,;:、`.
        if (end == word_end || end == thing_end || end == hthing_end)
            && self.at(end) == Some('.')
            && self
                .at(end + 1)
                .is_some_and(|c| matches!(c, ',' | ';' | ':' | '\u{3001}'))
        {
            self.emit(format!("{token}."));
            return end + 1;
        }
        // Contractions.
        if token.eq_ignore_ascii_case("y")
            && self.at(end).is_some_and(is_apostrophe)
            && self
                .text(end + 1, (end + 4).min(self.len))
                .eq_ignore_ascii_case("all")
        {
            let t = format!("{token}{}", self.chars[end]);
            self.emit(t);
            return end + 1;
        }
        if self.at(end).is_some_and(is_apostrophe) {
            let last = self.chars[end - 1];
            // The lexer splits `n't` only off ASCII words (`[A-Za-z]*[A-MO-Za-mo-z]n't`).
            // (soft hyphens allowed, as the lexer's `[A-Za-z\u00AD]*[A-MO-Za-mo-z]\u00AD*`).
            let head = &self.chars[i..end - 1];
            let before_n = head.iter().rev().find(|&&c| c != '\u{00AD}');
            let ascii_head = head
                .iter()
                .all(|&c| c.is_ascii_alphabetic() || c == '\u{00AD}')
                && !matches!(before_n, Some('n' | 'N'));
            if matches!(last, 'n' | 'N')
                && ascii_head
                && matches!(self.at(end + 1), Some('t' | 'T'))
            {
                // `don't` -> `do n't`; a bare `n't` (already split text) stays one token.
                if end - i >= 2 {
                    let head = self.text(i, end - 1);
                    self.emit(head);
                }
                // What follows `n't` is not looked at: `n't` plus two or more letters is one
                // word (`n'tnino`), as in the lexer's apostrophe-word rule.
                let mut k = end + 2;
                while self.at(k).is_some_and(is_jletter) {
                    k += 1;
                }
                if k < end + 3 {
                    k = end + 2;
                }
                let t = self.text(end - 1, k);
                self.emit(t);
                return k;
            }
        }
        if !self.at(end).is_some_and(is_letter) {
            if let Some(k) = split_special(&token) {
                let (a, b) =
                    token.split_at(token.char_indices().nth(k).map_or(token.len(), |(p, _)| p));
                self.emit(a);
                self.emit(b);
                return end;
            }
        }
        self.emit(token);
        end
    }

    /// `abbrev.` that may end a sentence: an extra `.` before a capitalised word or at the end
    /// of the input. `end` is the position of the period.
    fn abbrev_sentence_final(&mut self, i: usize, end: usize) -> usize {
        let token = self.text(i, end + 1);
        self.emit(token);
        let after = end + 1;
        // The lexer's sentence end: a space or line break, then another or an upper-case
        // letter; or fewer than two characters left (its end-of-input rule).
        let sentence_end = self.at(after).is_some_and(is_space)
            && self
                .at(after + 1)
                .is_some_and(|c| is_space(c) || c.is_uppercase());
        if sentence_end || self.at(after + 1).is_none() {
            self.emit(".");
        }
        after
    }

    /// `L (L|D)* ([.!?] L (L|D)*)*`
    fn scan_word(&self, i: usize) -> usize {
        if !self.at(i).is_some_and(is_letter) {
            return i;
        }
        let mut j = i + 1;
        loop {
            while self.at(j).is_some_and(is_alnum) {
                j += 1;
            }
            if self.at(j).is_some_and(|c| matches!(c, '.' | '!' | '?'))
                && self.at(j + 1).is_some_and(is_letter)
            {
                j += 1;
                continue;
            }
            return j;
        }
    }

    /// `([dDoOlL]'(L|D))? (L|D)+ ([-_/] ([dDoOlL]'(L|D))? (L|D)+)*`
    fn scan_thing(&self, i: usize) -> usize {
        let segment = |mut j: usize| -> Option<usize> {
            if self
                .at(j)
                .is_some_and(|c| matches!(c, 'd' | 'D' | 'o' | 'O' | 'l' | 'L'))
                && self.at(j + 1).is_some_and(is_apos_etc)
                && self.at(j + 2).is_some_and(is_jalnum)
                && self.at(j + 3).is_some_and(is_jalnum)
                && self.aux_after(j + 1).is_none()
            {
                j += 2;
            }
            let start = j;
            while self.at(j).is_some_and(is_jalnum) {
                j += 1;
            }
            (j > start).then_some(j)
        };
        let Some(mut j) = segment(i) else { return i };
        // At most two slashes join (`a/b/c/d` lexes as `a/b/c`, `/`, `d`).
        let mut slashes = 0;
        while let Some(sep) = self
            .at(j)
            .filter(|c| matches!(c, '-' | '_' | '/' | '\u{058A}' | '\u{2010}' | '\u{2011}'))
        {
            if sep == '/' && slashes == 2 {
                break;
            }
            let ascii = |a: usize, b: usize| {
                self.chars[a..b]
                    .iter()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '/'))
            };
            if sep == '/' {
                // Slashes join ASCII words only (the lexer's `THING3`), the part after the
                // slash up to its first other character.
                let mut k = j + 1;
                while self.at(k).is_some_and(|c| c.is_ascii_alphanumeric()) {
                    k += 1;
                }
                if !ascii(i, j) || k == j + 1 || slashes == 2 {
                    break;
                }
                slashes += 1;
                j = k;
                continue;
            }
            match segment(j + 1) {
                Some(k) => {
                    slashes += usize::from(sep == '/');
                    j = k
                }
                None => break,
            }
        }
        j
    }

    /// `[-+]? (D+ | D* ([.:,] D+)+)`
    fn scan_number(&self, i: usize) -> usize {
        let mut j = i;
        if matches!(self.at(j), Some('-' | '+')) {
            j += 1;
        }
        let start = j;
        while self.at(j).is_some_and(is_digit) {
            j += 1;
        }
        loop {
            if self.at(j).is_some_and(|c| {
                matches!(c, '.' | ':' | ',' | '\u{00AD}' | '\u{066B}' | '\u{066C}')
            }) && self.at(j + 1).is_some_and(is_digit)
            {
                j += 1;
                while self.at(j).is_some_and(is_digit) {
                    j += 1;
                }
            } else {
                break;
            }
        }
        // Observed on R2R (`about 05.-1 meter` stays one token in 3.4.1).
        if j > start
            && self.at(j) == Some('.')
            && self.at(j + 1) == Some('-')
            && self.at(j + 2).is_some_and(is_digit)
        {
            j += 2;
            while self.at(j).is_some_and(is_digit) {
                j += 1;
            }
        }
        if j == start {
            i
        } else {
            j
        }
    }

    /// `L (. L)+ .` — an acronym with periods such as `t.v.` or `u.s.a.`.
    fn scan_acronym(&self, i: usize) -> Option<usize> {
        let mut j = i;
        let mut letters = 0;
        while self.at(j).is_some_and(|c| c.is_ascii_alphabetic()) && self.at(j + 1) == Some('.') {
            letters += 1;
            j += 2;
        }
        // ASCII letters only; a digit may follow (`U.S.1` gives `U.S.` `1`).
        (letters >= 2 && !self.at(j).is_some_and(is_letter)).then_some(j)
    }

    /// Upper-case names joined by `&` (`AT&T`, `R&D`).
    fn scan_upper_amp(&self, i: usize) -> usize {
        let upper = |c: char| c.is_ascii_uppercase();
        let mut j = i;
        while self.at(j).is_some_and(upper) {
            j += 1;
        }
        if j == i {
            return i;
        }
        let mut end = i;
        while self.at(j) == Some('&') && self.at(j + 1).is_some_and(upper) {
            j += 1;
            while self.at(j).is_some_and(upper) {
                j += 1;
            }
            end = j;
        }
        if self.at(end).is_some_and(is_alnum) {
            return i;
        }
        end
    }

    /// An initial or acronym ending in a period: before a sentence-starting word the period is a
    /// sentence end (a single letter gives it back as its own token, an acronym adds one).
    fn finish_acronym(&mut self, i: usize, end: usize) -> usize {
        let token = self.text(i, end);
        let mut k = end;
        let mut spaces = 0;
        while self.at(k).is_some_and(is_space) {
            k += 1;
            spaces += 1;
        }
        let mut sentence_end = false;
        if spaces > 0 {
            let mut w = k;
            while self.at(w).is_some_and(|c| is_letter(c) || c == '.') {
                w += 1;
            }
            let mut next = self.text(k, w);
            let mut after = w;
            if !SENTENCE_STARTERS.contains(&next.as_str()) && next.ends_with('.') {
                next.pop();
                after = w - 1;
            }
            let boundary = match self.at(after) {
                None => true,
                Some(c) => is_space(c) || c == '?' || c == '!',
            };
            sentence_end = boundary && SENTENCE_STARTERS.contains(&next.as_str());
        }
        if sentence_end {
            if end - i == 2 {
                let letter = self.text(i, i + 1);
                self.emit(letter);
                self.emit(".");
            } else {
                self.emit(token);
                self.emit(".");
            }
        } else {
            self.emit(token);
        }
        end
    }
}

fn normalize_brackets(s: &str) -> String {
    let mut out = String::new();
    for c in s.chars() {
        match c {
            '(' => out.push_str("-LRB-"),
            ')' => out.push_str("-RRB-"),
            '[' => out.push_str("-LSB-"),
            ']' => out.push_str("-RSB-"),
            '{' => out.push_str("-LCB-"),
            '}' => out.push_str("-RCB-"),
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tok(s: &str) -> String {
        tokenize_call(&[s, "x"]).remove(0)
    }

    #[test]
    fn contractions_and_specials() {
        assert_eq!(
            tok("Don't go, I can't. You cannot!"),
            "do n't go i ca n't you can not"
        );
        assert_eq!(tok("do n't go , ca N'T stop"), "do n't go ca n't stop");
        assert_eq!(
            tok("it's the rooms' door; gonna"),
            "it 's the rooms door gon na"
        );
    }

    #[test]
    fn joined_sentences_and_numbers() {
        assert_eq!(
            tok("the stairs.Turn left. room 3.Stop"),
            "the stairs.turn left room 3 stop"
        );
        assert_eq!(
            tok("#1 $5 100% (left) [x]"),
            "# 1 $ 5 100 % -lrb- left -rrb- -lsb- x -rsb-"
        );
        assert_eq!(
            tok("the t.v. near ft. 5, you., ½"),
            "the t.v. near ft. 5 you. 1/2"
        );
    }

    /// Issue 28: marks stay in their word, as in pycocoevalcap (`tests/ptb_unicode.rs` has the
    /// full comparison over every general category).
    #[test]
    fn combining_marks_stay_attached() {
        assert_eq!(tok("cafe\u{301} walk"), "cafe\u{301} walk");
        assert_eq!(tok("nin\u{303}o walk"), "nin\u{303}o walk");
        assert_eq!(tok("नमस्ते"), "नमस्ते");
        assert_eq!(
            tok("¢5 .5 c.3.5 it'sᢝ don'tnino"),
            "cents 5 .5 c. 3.5 it 's ᢝ do n'tnino"
        );
    }

    /// Rules of the jar's longest match that the Unicode fixtures exposed (issue 28); the
    /// expected strings are pycocoevalcap 1.2's output for these lines.
    #[test]
    fn quotes_apostrophes_and_hyphenated_words_as_the_jar() {
        assert_eq!(tok("’“ x \u{93}« ’d m’door"), "'`` x ```` 'd m 'd oor");
        assert_eq!(
            tok("c.room-nino 3.5-d turn-U.S. 1 1/2"),
            "c.room-nino 3.5-d turn-u.s. 1\u{a0}1/2"
        );
        assert_eq!(
            tok("x10Σ ΟΔΟΣ @dow #door3 US$5"),
            "x10ς οδος @dow #door 3 us$ 5"
        );
        assert_eq!(tok("etc.the etc.at x Feb.x y"), "etc.the etc.at x feb. x y");
    }

    #[test]
    fn last_line_quirk() {
        assert_eq!(tokenize_call(&["she'll"]), vec!["she ll"]);
        assert_eq!(tokenize_call(&["she'll", "x"])[0], "she 'll");
        assert_eq!(tokenize_call(&["Jr."]), vec!["jr."]);
    }
}
