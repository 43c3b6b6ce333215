//! The words of the text measures: the stop list that tells content words, the English word
//! list, the lexicon of English and object-name words, and what makes a word a garbled copy
//! of a name.

use super::TextOptions;
use aigen_data::objects::ObjectTable;
use std::collections::{HashMap, HashSet};
use std::io::Read;
use std::sync::OnceLock;

/// Words that are no content of an instruction: English function words, numbers, and the
/// words of moving and of REVERIE's tasks, which an instruction repeats by nature ("turn left,
/// then turn left again"). A content word is a token of letters not listed here.
#[rustfmt::skip]
pub const STOP_WORDS: &[&str] = &[
    // articles, pronouns, determiners
    "a", "an", "the", "this", "that", "these", "those", "it", "its", "itself", "you", "your",
    "yours", "yourself", "i", "me", "my", "mine", "myself", "we", "us", "our", "ours", "he", "him",
    "his", "she", "her", "hers", "they", "them", "their", "theirs", "one", "ones", "all", "any",
    "each", "every", "some", "both", "either", "neither", "other", "others", "another", "such",
    "same", "own", "more", "most", "much", "many", "few", "less", "least", "what", "which", "who",
    "whom", "whose", "there", "here", "where", "when", "while", "how", "why", "whatever",
    "something", "anything", "nothing", "everything",
    // prepositions and conjunctions
    "of", "on", "in", "at", "to", "by", "for", "with", "from", "into", "onto", "off", "out", "up",
    "down", "over", "under", "underneath", "above", "below", "beneath", "behind", "beside",
    "besides", "between", "beyond", "near", "nearest", "next", "across", "along", "around",
    "about", "after", "before", "against", "among", "toward", "towards", "upon", "within",
    "without", "inside", "outside", "via", "until", "till", "and", "or", "but", "nor", "so", "yet",
    "if", "then", "than", "as", "because", "though", "although", "unless", "whether", "once",
    "also", "too", "very", "just", "only", "again", "now", "still", "even", "ever", "not", "no",
    "yes", "please", "thanks", "thank", "almost", "immediately", "directly", "slightly", "away",
    "far", "close", "closest",
    // auxiliaries
    "is", "are", "was", "were", "be", "been", "being", "am", "do", "does", "did", "done", "doing",
    "have", "has", "had", "having", "will", "would", "shall", "should", "can", "could", "may",
    "might", "must", "let", "lets",
    // numbers and order
    "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "first", "second",
    "third", "fourth", "fifth", "last", "final", "half", "couple", "twice", "single",
    // directions and places of moving
    "left", "right", "straight", "forward", "forwards", "ahead", "back", "backward", "backwards",
    "past", "through", "level", "levels", "floor", "floors", "room", "rooms", "stairs", "stair",
    "staircase", "stairway", "steps", "step", "way", "side", "sides", "end", "front", "top",
    "bottom", "middle", "center", "centre", "corner", "direction", "upstairs", "downstairs",
    "north", "south", "east", "west", "clockwise", "opposite", "beginning", "start", "entrance",
    "exit",
    // verbs of moving
    "turn", "turns", "turned", "turning", "walk", "walks", "walked", "walking", "go", "goes",
    "going", "went", "gone", "head", "heading", "stop", "stops", "stopping", "stopped", "wait",
    "waiting", "enter", "enters", "entering", "exits", "exiting", "take", "takes", "taking",
    "continue", "continues", "continuing", "pass", "passing", "proceed", "move", "moving", "keep",
    "follow", "following", "make", "get", "reach", "reaching", "arrive", "stand", "standing",
    "face", "facing", "leave", "leaving", "cross", "climb", "ascend", "descend", "approach",
    "veer", "bear", "come", "use", "find", "see", "look", "locate",
    // REVERIE's tasks
    "bring", "clean", "wipe", "open", "shut", "push", "pull", "touch", "remove", "check", "fix",
    "dust", "empty", "grab", "pick", "put", "set",
];

/// The English words, decompressed once from the embedded pinned list (SCOWL size 70,
/// American and British spellings, lower-case words only; SCOWL's notice is
/// `data/english-words.COPYRIGHT`, the script that made it `scripts/fixtures/english_words.sh`).
pub(super) fn english() -> &'static HashSet<String> {
    static WORDS: OnceLock<HashSet<String>> = OnceLock::new();
    static GZIP: &[u8] = include_bytes!("../../data/english-words.txt.gz");
    WORDS.get_or_init(|| {
        let mut text = String::new();
        flate2::read::GzDecoder::new(GZIP)
            .read_to_string(&mut text)
            .expect("the embedded word list is gzip of UTF-8 (a unit test reads it)");
        text.lines().map(str::to_owned).collect()
    })
}

/// The words a text may use: English words, words of object names, and their plurals.
pub(super) struct Lexicon {
    object_words: HashSet<String>,
}

impl Lexicon {
    pub(super) fn new(objects: Option<&ObjectTable>) -> Self {
        let mut object_words = HashSet::new();
        for (_, list) in objects.iter().flat_map(|t| t.iter()) {
            for o in list {
                object_words.extend(name_words(&o.display_name()));
            }
        }
        Lexicon { object_words }
    }

    fn is_word(&self, w: &str) -> bool {
        english().contains(w) || self.object_words.contains(w)
    }

    /// A word, or a plural of one (the list holds plurals of common nouns, not of names).
    pub(super) fn knows(&self, w: &str) -> bool {
        self.is_word(w)
            || [w.strip_suffix('s'), w.strip_suffix("es")]
                .into_iter()
                .flatten()
                .any(|s| s.len() >= 2 && self.is_word(s))
            || w.strip_suffix("ies")
                .is_some_and(|s| self.is_word(&format!("{s}y")))
    }
}

/// The lower-case letter words of an object name (`tv/monitor` -> `tv`, `monitor`).
pub(super) fn name_words(name: &str) -> impl Iterator<Item = String> + '_ {
    name.split(|c: char| !c.is_ascii_alphabetic())
        .filter(|w| !w.is_empty())
        .map(str::to_ascii_lowercase)
}

/// A token the unknown-word measure checks: lower-case letters a-z only, `min_len` or more.
pub(super) fn is_checked(token: &str, min_len: usize) -> bool {
    token.len() >= min_len && token.bytes().all(|b| b.is_ascii_lowercase())
}

/// Levenshtein distance of two ASCII words.
pub(super) fn levenshtein(a: &str, b: &str) -> usize {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.iter().enumerate() {
        let mut diagonal = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let next = (diagonal + usize::from(ca != cb))
                .min(row[j] + 1)
                .min(row[j + 1] + 1);
            diagonal = row[j + 1];
            row[j + 1] = next;
        }
    }
    row[b.len()]
}

pub(super) fn shared_prefix(a: &str, b: &str) -> usize {
    a.bytes().zip(b.bytes()).take_while(|(x, y)| x == y).count()
}

/// Whether `word` (an unknown word) is a garbled copy of the name word `name`: `name` run on
/// ("tapapap"), a shared prefix of a few letters ("fireuis"), or one edit away ("displayt").
pub fn resembles(word: &str, name: &str, options: &TextOptions) -> bool {
    if word == name {
        return false;
    }
    (name.len() >= options.garbled_name_min_len && word.starts_with(name))
        || shared_prefix(word, name) >= options.garbled_shared_prefix
        || (word.len() >= options.garbled_edit_min_len
            && name.len() >= options.garbled_edit_min_len
            && levenshtein(word, name) <= options.garbled_max_edits)
}

/// Whether one content word occurs `min` or more times among `tokens`.
pub(super) fn repeats_content_word(tokens: &[&str], stop: &HashSet<&str>, min: usize) -> bool {
    let mut counts: HashMap<&str, usize> = HashMap::new();
    tokens
        .iter()
        .filter(|t| t.bytes().all(|b| b.is_ascii_alphabetic()) && !stop.contains(*t))
        .any(|t| {
            let c = counts.entry(t).or_default();
            *c += 1;
            *c >= min
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_word_list_reads() {
        let words = english();
        assert!(words.len() > 60_000, "{}", words.len());
        for w in ["tapestry", "mirror", "fireplace", "bathroom", "a"] {
            assert!(words.contains(w), "{w}");
        }
        assert!(!words.contains("tapapap"));
    }

    #[test]
    fn garbled_copies_run_on_share_a_prefix_or_are_one_edit_from_a_name() {
        let o = TextOptions::default();
        assert!(resembles("tapapap", "tap", &o));
        assert!(resembles("toiletister", "toilet", &o));
        assert!(resembles("displayt", "display", &o));
        assert!(resembles("fireuis", "fireplace", &o));
        assert!(!resembles("tap", "tap", &o));
        // A name shorter than three letters does not run on ("tvstand" is no copy of "tv").
        assert!(!resembles("tvstand", "tv", &o));
        assert_eq!(levenshtein("displayt", "display"), 1);
        assert_eq!(levenshtein("kitten", "sitting"), 3);
    }

    #[test]
    fn a_content_word_three_times_repeats_a_navigation_word_does_not() {
        let stop: HashSet<&str> = STOP_WORDS.iter().copied().collect();
        let toks = |s: &'static str| s.split(' ').collect::<Vec<_>>();
        assert!(repeats_content_word(
            &toks("mirror and a mirror above the mirror"),
            &stop,
            3
        ));
        assert!(!repeats_content_word(
            &toks("turn left then turn left and turn left"),
            &stop,
            3
        ));
        assert!(!repeats_content_word(
            &toks("a mirror and a mirror"),
            &stop,
            3
        ));
    }

    #[test]
    fn plurals_of_known_words_are_known_and_the_stop_list_has_no_duplicates() {
        let lexicon = Lexicon::new(None);
        for w in ["mirrors", "boxes", "libraries", "tapestry"] {
            assert!(lexicon.knows(w), "{w}");
        }
        assert!(!lexicon.knows("tapapap"));
        assert!(is_checked("abc", 2) && !is_checked("a", 2) && !is_checked("n't", 2));
        let distinct: HashSet<&str> = STOP_WORDS.iter().copied().collect();
        assert_eq!(distinct.len(), STOP_WORDS.len());
    }
}
