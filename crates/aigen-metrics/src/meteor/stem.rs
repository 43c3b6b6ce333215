//! The Snowball English ("Porter2") stemmer as shipped in `meteor-1.5.jar`
//! (`org.tartarus.snowball.ext.englishStemmer`, the pre-2.0 rules: region prefixes `gener`,
//! `commun`, `arsen` only). METEOR's stem module matches words whose stems are equal, so any
//! divergence from that exact rule set changes alignments.

fn is_vowel(c: char) -> bool {
    matches!(c, 'a' | 'e' | 'i' | 'o' | 'u' | 'y')
}

/// Stems one (lowercased) word.
pub fn stem(word: &str) -> String {
    let w: Vec<char> = word.chars().collect();
    if let Some(s) = exception1(&w) {
        return s.to_string();
    }
    if w.len() < 3 {
        return word.to_string();
    }
    let mut s = Stem { w };
    s.prelude();
    let (p1, p2) = s.regions();
    s.step_1a();
    if !s.exception2() {
        s.step_1b(p1);
        s.step_1c();
        s.step_2(p1);
        s.step_3(p1, p2);
        s.step_4(p2);
        s.step_5(p1, p2);
    }
    s.w.iter()
        .map(|&c| if c == 'Y' { 'y' } else { c })
        .collect()
}

fn exception1(w: &[char]) -> Option<&'static str> {
    let s: String = w.iter().collect();
    Some(match s.as_str() {
        "skis" => "ski",
        "skies" => "sky",
        "dying" => "die",
        "lying" => "lie",
        "tying" => "tie",
        "idly" => "idl",
        "gently" => "gentl",
        "ugly" => "ugli",
        "early" => "earli",
        "only" => "onli",
        "singly" => "singl",
        "sky" => "sky",
        "news" => "news",
        "howe" => "howe",
        "atlas" => "atlas",
        "cosmos" => "cosmos",
        "bias" => "bias",
        "andes" => "andes",
        _ => return None,
    })
}

struct Stem {
    w: Vec<char>,
}

impl Stem {
    fn ends(&self, suffix: &str) -> bool {
        let n = suffix.chars().count();
        n <= self.w.len()
            && self.w[self.w.len() - n..]
                .iter()
                .copied()
                .eq(suffix.chars())
    }

    /// The longest of `list` the word ends with (Snowball's `among`).
    fn longest<'a>(&self, list: &[&'a str]) -> Option<&'a str> {
        list.iter()
            .filter(|s| self.ends(s))
            .max_by_key(|s| s.chars().count())
            .copied()
    }

    /// The longest suffix of `list` with its replacement and start, if that start is in R1
    /// (a longer suffix outside R1 blocks shorter ones, as Snowball's `among` does).
    fn longest_in_r1(
        &self,
        list: &[(&'static str, &'static str)],
        p1: usize,
    ) -> Option<(&'static str, &'static str, usize)> {
        let keys: Vec<&str> = list.iter().map(|(k, _)| *k).collect();
        let s = self.longest(&keys)?;
        let start = self.w.len() - s.len();
        let with = list.iter().find(|(k, _)| *k == s)?.1;
        (start >= p1).then_some((s, with, start))
    }

    fn replace(&mut self, suffix_len: usize, with: &str) {
        let n = self.w.len() - suffix_len;
        self.w.truncate(n);
        self.w.extend(with.chars());
    }

    fn has_vowel(&self, end: usize) -> bool {
        self.w[..end].iter().any(|&c| is_vowel(c))
    }

    fn prelude(&mut self) {
        if self.w.first() == Some(&'\'') {
            self.w.remove(0);
        }
        if self.w.first() == Some(&'y') {
            self.w[0] = 'Y';
        }
        let mut i = 0;
        while i + 1 < self.w.len() {
            if is_vowel(self.w[i]) && self.w[i + 1] == 'y' {
                self.w[i + 1] = 'Y';
                i += 2;
            } else {
                i += 1;
            }
        }
    }

    /// Position after the first non-vowel that follows a vowel, searching from `from`.
    fn past_vowel_consonant(&self, from: usize) -> Option<usize> {
        let v = (from..self.w.len()).find(|&i| is_vowel(self.w[i]))?;
        let c = (v + 1..self.w.len()).find(|&i| !is_vowel(self.w[i]))?;
        Some(c + 1)
    }

    fn regions(&self) -> (usize, usize) {
        let len = self.w.len();
        let s: String = self.w.iter().collect();
        let p1 = ["gener", "commun", "arsen"]
            .iter()
            .find(|p| s.starts_with(*p))
            .map(|p| p.len())
            .or_else(|| self.past_vowel_consonant(0));
        match p1 {
            None => (len, len),
            Some(p1) => (p1, self.past_vowel_consonant(p1).unwrap_or(len)),
        }
    }

    /// Snowball's `shortv` tested at the end of `w[..end]`.
    fn short_syllable(&self, end: usize) -> bool {
        let w = &self.w;
        if end >= 3 {
            let (a, b, c) = (w[end - 3], w[end - 2], w[end - 1]);
            if !is_vowel(a) && is_vowel(b) && !is_vowel(c) && !matches!(c, 'w' | 'x' | 'Y') {
                return true;
            }
        }
        end == 2 && is_vowel(w[0]) && !is_vowel(w[1])
    }

    fn step_1a(&mut self) {
        if let Some(s) = self.longest(&["'", "'s", "'s'"]) {
            self.replace(s.len(), "");
        }
        let Some(s) = self.longest(&["sses", "ied", "ies", "s", "us", "ss"]) else {
            return;
        };
        match s {
            "sses" => self.replace(4, "ss"),
            "ied" | "ies" => {
                let with = if self.w.len() - 3 >= 2 { "i" } else { "ie" };
                self.replace(3, with);
            }
            "s" => {
                let at = self.w.len() - 1;
                if at >= 1 && self.has_vowel(at - 1) {
                    self.replace(1, "");
                }
            }
            _ => {}
        }
    }

    fn exception2(&self) -> bool {
        let s: String = self.w.iter().collect();
        matches!(
            s.as_str(),
            "inning"
                | "outing"
                | "canning"
                | "herring"
                | "earring"
                | "proceed"
                | "exceed"
                | "succeed"
        )
    }

    fn step_1b(&mut self, p1: usize) {
        let list = ["eed", "eedly", "ed", "edly", "ing", "ingly"];
        let Some(s) = self.longest(&list) else {
            return;
        };
        let start = self.w.len() - s.len();
        if s.starts_with("eed") {
            if start >= p1 {
                self.replace(s.len(), "ee");
            }
            return;
        }
        if !self.has_vowel(start) {
            return;
        }
        self.replace(s.len(), "");
        let doubles = ["bb", "dd", "ff", "gg", "mm", "nn", "pp", "rr", "tt"];
        if self.ends("at") || self.ends("bl") || self.ends("iz") {
            self.w.push('e');
        } else if doubles.iter().any(|d| self.ends(d)) {
            self.w.pop();
        } else if self.w.len() == p1 && self.short_syllable(self.w.len()) {
            self.w.push('e');
        }
    }

    fn step_1c(&mut self) {
        let n = self.w.len();
        if n >= 3 && matches!(self.w[n - 1], 'y' | 'Y') && !is_vowel(self.w[n - 2]) {
            self.w[n - 1] = 'i';
        }
    }

    fn step_2(&mut self, p1: usize) {
        const LIST: [(&str, &str); 24] = [
            ("tional", "tion"),
            ("enci", "ence"),
            ("anci", "ance"),
            ("abli", "able"),
            ("entli", "ent"),
            ("izer", "ize"),
            ("ization", "ize"),
            ("ational", "ate"),
            ("ation", "ate"),
            ("ator", "ate"),
            ("alism", "al"),
            ("aliti", "al"),
            ("alli", "al"),
            ("fulness", "ful"),
            ("ousli", "ous"),
            ("ousness", "ous"),
            ("iveness", "ive"),
            ("iviti", "ive"),
            ("biliti", "ble"),
            ("bli", "ble"),
            ("ogi", "og"),
            ("fulli", "ful"),
            ("lessli", "less"),
            ("li", ""),
        ];
        let Some((s, with, start)) = self.longest_in_r1(&LIST, p1) else {
            return;
        };
        match s {
            "ogi" => {
                if start >= 1 && self.w[start - 1] == 'l' {
                    self.replace(3, with);
                }
            }
            "li" => {
                if start >= 1
                    && matches!(
                        self.w[start - 1],
                        'c' | 'd' | 'e' | 'g' | 'h' | 'k' | 'm' | 'n' | 'r' | 't'
                    )
                {
                    self.replace(2, "");
                }
            }
            _ => self.replace(s.chars().count(), with),
        }
    }

    fn step_3(&mut self, p1: usize, p2: usize) {
        const LIST: [(&str, &str); 9] = [
            ("tional", "tion"),
            ("ational", "ate"),
            ("alize", "al"),
            ("icate", "ic"),
            ("iciti", "ic"),
            ("ical", "ic"),
            ("ful", ""),
            ("ness", ""),
            ("ative", ""),
        ];
        let Some((s, with, start)) = self.longest_in_r1(&LIST, p1) else {
            return;
        };
        if s == "ative" && start < p2 {
            return;
        }
        self.replace(s.len(), with);
    }

    fn step_4(&mut self, p2: usize) {
        let list = [
            "al", "ance", "ence", "er", "ic", "able", "ible", "ant", "ement", "ment", "ent", "ism",
            "ate", "iti", "ous", "ive", "ize", "ion",
        ];
        let Some(s) = self.longest(&list) else {
            return;
        };
        let start = self.w.len() - s.len();
        if start < p2 {
            return;
        }
        if s == "ion" {
            if start >= 1 && matches!(self.w[start - 1], 's' | 't') {
                self.replace(3, "");
            }
        } else {
            self.replace(s.len(), "");
        }
    }

    fn step_5(&mut self, p1: usize, p2: usize) {
        let n = self.w.len();
        match self.w.last() {
            Some('e') => {
                let start = n - 1;
                if start >= p2 || (start >= p1 && !self.short_syllable(start)) {
                    self.w.pop();
                }
            }
            Some('l') => {
                let start = n - 1;
                if start >= p2 && start >= 1 && self.w[start - 1] == 'l' {
                    self.w.pop();
                }
            }
            _ => {}
        }
    }
}
