//! Training-time rewrites of an example against memorisation (`mle.object_substitution`,
//! `mle.object_dropout`).
//!
//! A speaker that recites a training scan writes that scan's objects whatever its prompt says.
//! Renaming an object the instruction names, in the prompt and in the instruction alike, makes
//! the prompt the only place the right name can come from; dropping prompt objects the
//! instruction does not name keeps the model from leaning on the whole list. Dropout never
//! removes a named object (the model would learn to name what it was not shown) nor, in the
//! known-goal setting, the goal's name (the prompt's first).

use crate::dataset::Example;
use rand::Rng;
use std::collections::BTreeSet;

/// What to rewrite, and the names a substitute is drawn from.
#[derive(Clone, Debug)]
pub struct Augmenter {
    /// Every object name of the training prompts, sorted (a substitute is drawn from those not
    /// already in the prompt).
    vocabulary: Vec<String>,
    substitution: f64,
    dropout: f64,
    /// The prompt's first name is the known goal's: never dropped.
    keep_first: bool,
}

impl Augmenter {
    pub fn new(examples: &[Example], substitution: f64, dropout: f64, keep_first: bool) -> Self {
        let vocabulary: BTreeSet<String> = examples
            .iter()
            .flat_map(|e| e.names.iter().cloned())
            .collect();
        Augmenter {
            vocabulary: vocabulary.into_iter().collect(),
            substitution,
            dropout,
            keep_first,
        }
    }

    pub fn is_active(&self) -> bool {
        self.substitution > 0.0 || self.dropout > 0.0
    }

    /// The example's names and text rewritten, or `None` when nothing changed. Draws from `rng`
    /// in a fixed order, so a seeded stream gives the same rewrite every run.
    pub fn rewrite(&self, ex: &Example, rng: &mut impl Rng) -> Option<(Vec<String>, String)> {
        let mut names = ex.names.clone();
        let mut text = ex.text.clone();
        let mut changed = false;
        if self.substitution > 0.0 && rng.gen::<f64>() < self.substitution {
            let named: Vec<usize> = (0..names.len())
                .filter(|&i| !name_spans(&text, &names[i]).is_empty())
                .collect();
            let choices: Vec<&String> = self
                .vocabulary
                .iter()
                .filter(|v| !names.contains(v))
                .collect();
            if !named.is_empty() && !choices.is_empty() {
                let i = named[rng.gen_range(0..named.len())];
                let new = choices[rng.gen_range(0..choices.len())].clone();
                text = replace_name(&text, &names[i], &new);
                names[i] = new;
                changed = true;
            }
        }
        if self.dropout > 0.0 {
            let mut kept = Vec::with_capacity(names.len());
            for (i, n) in names.into_iter().enumerate() {
                let protected = (i == 0 && self.keep_first) || !name_spans(&text, &n).is_empty();
                // One draw per name, protected or not, so later draws do not shift.
                let drop = rng.gen::<f64>() < self.dropout;
                if drop && !protected {
                    changed = true;
                } else {
                    kept.push(n);
                }
            }
            names = kept;
        }
        changed.then_some((names, text))
    }
}

/// Byte spans of whole-word, case-insensitive occurrences of `name` in `text`, a plural `s` or
/// `es` included in the span's end.
pub fn name_spans(text: &str, name: &str) -> Vec<(usize, usize, usize)> {
    let lower = text.to_lowercase();
    let name = name.to_lowercase();
    if name.is_empty() || lower.len() != text.len() {
        // Lower-casing changed byte lengths (non-ASCII case mapping): match exactly instead.
        return spans_in(text, &name);
    }
    spans_in(&lower, &name)
}

/// `(start, end of the name, end with a plural suffix)` of each whole-word match.
fn spans_in(haystack: &str, name: &str) -> Vec<(usize, usize, usize)> {
    let word = |c: Option<char>| c.is_some_and(|c| c.is_alphanumeric());
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(pos) = haystack[from..].find(name) {
        let start = from + pos;
        let end = start + name.len();
        from = start + name.len().max(1);
        if word(haystack[..start].chars().next_back()) {
            continue;
        }
        let rest = &haystack[end..];
        let suffix = ["es", "s", ""]
            .into_iter()
            .find(|s| rest.starts_with(s) && !word(rest[s.len()..].chars().next()));
        if let Some(s) = suffix {
            out.push((start, end, end + s.len()));
        }
    }
    out
}

/// `text` with every whole-word occurrence of `old` (plural suffix kept) replaced by `new`.
pub fn replace_name(text: &str, old: &str, new: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut last = 0;
    for (start, end, full) in name_spans(text, old) {
        out.push_str(&text[last..start]);
        if full > end {
            out.push_str(&plural(new));
        } else {
            out.push_str(new);
        }
        last = full;
    }
    out.push_str(&text[last..]);
    out
}

/// An English plural by the regular rules (`bench` -> `benches`, `shelf`'s kind excepted).
fn plural(word: &str) -> String {
    let consonant_y = word.len() > 1
        && word.ends_with('y')
        && !word[..word.len() - 1].ends_with(['a', 'e', 'i', 'o', 'u']);
    if consonant_y {
        format!("{}ies", &word[..word.len() - 1])
    } else if ["s", "x", "z", "ch", "sh"]
        .iter()
        .any(|s| word.ends_with(s))
    {
        format!("{word}es")
    } else {
        format!("{word}s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aigen_model::batch::TrajectoryInput;
    use rand::SeedableRng;

    fn example(names: &[&str], text: &str) -> Example {
        Example {
            instr_id: "x_0".into(),
            input: TrajectoryInput {
                visual: vec![],
                geometry: vec![],
                object_tokens: vec![],
            },
            target: vec![],
            names: names.iter().map(|s| s.to_string()).collect(),
            text: text.into(),
            cues: Default::default(),
        }
    }

    #[test]
    fn names_match_whole_words_with_plurals() {
        assert_eq!(
            replace_name("Bring the Pillows to the bed", "pillow", "towel"),
            "Bring the towels to the bed"
        );
        assert_eq!(
            replace_name("the bedroom bed", "bed", "sofa"),
            "the bedroom sofa"
        );
        assert_eq!(replace_name("two benches", "bench", "chair"), "two chairs");
        assert!(name_spans("the cupboard", "cup").is_empty());
        assert_eq!(
            replace_name("the picture frame", "picture frame", "mirror"),
            "the mirror"
        );
    }

    #[test]
    fn substitution_renames_in_prompt_and_instruction_alike() {
        let pool = [example(&["lamp", "sink", "vase", "rug"], "x")];
        let aug = Augmenter::new(&pool, 0.999, 0.0, false);
        let ex = example(&["sink", "lamp"], "wash the sink near the lamp");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (names, text) = aug.rewrite(&ex, &mut rng).unwrap();
        let renamed: Vec<&String> = names.iter().filter(|n| !ex.names.contains(n)).collect();
        assert_eq!(renamed.len(), 1, "{names:?}");
        let new = renamed[0];
        assert!(["vase", "rug"].contains(&new.as_str()), "{new}");
        assert!(text.contains(new.as_str()), "{text}");
        // Exactly one of the two named objects was renamed, in both places.
        assert_eq!(
            ["sink", "lamp"]
                .iter()
                .filter(|n| text.contains(*n))
                .count(),
            1,
            "{text}"
        );
        // The same stream gives the same rewrite.
        let mut again = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        assert_eq!(aug.rewrite(&ex, &mut again), Some((names, text)));
    }

    #[test]
    fn dropout_keeps_named_objects_and_the_known_goal() {
        let ex = example(&["goal", "sink", "lamp", "vase"], "wash the sink");
        let aug = Augmenter::new(std::slice::from_ref(&ex), 0.0, 0.999, true);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let (names, text) = aug.rewrite(&ex, &mut rng).unwrap();
        assert_eq!(names, ["goal", "sink"]);
        assert_eq!(text, ex.text);
        let no_goal = Augmenter::new(std::slice::from_ref(&ex), 0.0, 0.999, false);
        let (names, _) = no_goal.rewrite(&ex, &mut rng).unwrap();
        assert_eq!(names, ["sink"]);
    }
}
