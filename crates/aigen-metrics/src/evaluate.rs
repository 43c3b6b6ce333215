//! One call that scores a matched set with the chosen metrics, in the toolkit's units
//! (fractions 0-1; CIDEr-D on the toolkit's x10 scale).

use crate::protocol::{tokenize_set, MatchedSet};
use crate::{bleu, cider_d, diversity, meteor, ngrams, rouge_l, spice, MetricScore};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// The caption metrics, named as the toolkit names its outputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Metric {
    Bleu,
    Meteor,
    RougeL,
    CiderD,
    Spice,
}

impl Metric {
    pub const ALL: [Metric; 5] = [
        Metric::Bleu,
        Metric::Meteor,
        Metric::RougeL,
        Metric::CiderD,
        Metric::Spice,
    ];
}

impl std::str::FromStr for Metric {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "bleu" => Ok(Metric::Bleu),
            "meteor" => Ok(Metric::Meteor),
            "rouge" | "rouge_l" | "rouge-l" => Ok(Metric::RougeL),
            "cider" | "cider-d" | "cider_d" | "ciderd" => Ok(Metric::CiderD),
            "spice" => Ok(Metric::Spice),
            other => Err(format!(
                "unknown metric `{other}` (bleu, meteor, rouge_l, cider_d, spice)"
            )),
        }
    }
}

/// A metric's result: scores, or why there are none.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Outcome {
    Available {
        corpus: f64,
        per_item: Vec<f64>,
        /// How the number was computed (for example "native" or "meteor-1.5.jar via java").
        engine: String,
    },
    Unavailable {
        reason: String,
    },
}

impl Outcome {
    fn native(s: MetricScore) -> Self {
        Outcome::Available {
            corpus: s.corpus,
            per_item: s.per_item,
            engine: "native".to_string(),
        }
    }
}

/// Which METEOR implementation scores (both read the same user-supplied data).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum MeteorEngine {
    /// The native re-implementation (default): same numbers, no JVM.
    #[default]
    Native,
    /// The official jar through java, for comparison.
    Jar,
}

impl std::str::FromStr for MeteorEngine {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "native" => Ok(MeteorEngine::Native),
            "jar" => Ok(MeteorEngine::Jar),
            other => Err(format!("unknown METEOR engine `{other}` (native, jar)")),
        }
    }
}

/// METEOR settings beyond [`Options::meteor_jar`] (separate so existing callers keep compiling).
#[derive(Clone, Debug, Default)]
pub struct MeteorOptions {
    /// `paraphrase-en.gz` (default: beside the jar in pycocoevalcap's `meteor/data/`).
    pub paraphrase: Option<PathBuf>,
    pub engine: MeteorEngine,
}

#[derive(Clone, Debug, Default)]
pub struct Options {
    pub metrics: Vec<Metric>,
    pub meteor_jar: Option<PathBuf>,
    pub spice_jar: Option<PathBuf>,
    /// Tokenized training sentences for %novel.
    pub train: Option<Vec<String>>,
}

/// One score of a [`Report`], by the toolkit's key: what callers read instead of strings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Score {
    Bleu1,
    Bleu2,
    Bleu3,
    Bleu4,
    Meteor,
    RougeL,
    /// CIDEr-D (the toolkit's `CIDEr`).
    Cider,
    Spice,
}

impl Score {
    /// Every score, in the order papers print them.
    pub const ALL: [Score; 8] = [
        Score::Bleu1,
        Score::Bleu2,
        Score::Bleu3,
        Score::Bleu4,
        Score::Meteor,
        Score::RougeL,
        Score::Cider,
        Score::Spice,
    ];

    /// pycocoevalcap's key (`Bleu_4`, `METEOR`, `ROUGE_L`, `CIDEr`, `SPICE`).
    pub fn key(self) -> &'static str {
        match self {
            Score::Bleu1 => "Bleu_1",
            Score::Bleu2 => "Bleu_2",
            Score::Bleu3 => "Bleu_3",
            Score::Bleu4 => "Bleu_4",
            Score::Meteor => "METEOR",
            Score::RougeL => "ROUGE_L",
            Score::Cider => "CIDEr",
            Score::Spice => "SPICE",
        }
    }

    /// The name papers print (`BLEU-4`, `ROUGE-L`, `CIDEr-D`).
    pub fn label(self) -> &'static str {
        match self {
            Score::Bleu1 => "BLEU-1",
            Score::Bleu2 => "BLEU-2",
            Score::Bleu3 => "BLEU-3",
            Score::Bleu4 => "BLEU-4",
            Score::Meteor => "METEOR",
            Score::RougeL => "ROUGE-L",
            Score::Cider => "CIDEr-D",
            Score::Spice => "SPICE",
        }
    }

    pub fn from_key(key: &str) -> Option<Score> {
        Score::ALL.into_iter().find(|s| s.key() == key)
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub keys: Vec<String>,
    /// Keyed by the toolkit's names: Bleu_1..Bleu_4, METEOR, ROUGE_L, CIDEr, SPICE.
    pub metrics: BTreeMap<String, Outcome>,
    pub diversity: diversity::Diversity,
    /// Object mentions, recitation and target naming (`aigen eval --grounding`), with the
    /// human row measured the same way.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub grounding: Option<crate::grounding::Grounding>,
    /// Whether the writing reads like people's (templates, repeats, broken words, over-produced
    /// phrases), with the human row measured the same way.
    pub text: crate::text::Text,
}

/// Loads the native METEOR data (or says why it cannot).
fn load_native_meteor(
    options: &Options,
    meteor_options: &MeteorOptions,
) -> Result<meteor::Meteor, String> {
    meteor::locate_data(
        options.meteor_jar.as_deref(),
        meteor_options.paraphrase.as_deref(),
    )
    .and_then(|paths| meteor::Meteor::load(&paths))
}

fn meteor_outcome(
    options: &Options,
    meteor_options: &MeteorOptions,
    native: Option<Result<meteor::Meteor, String>>,
    items: &[crate::TokenizedItem],
    keys: &[String],
) -> Outcome {
    let result = match meteor_options.engine {
        MeteorEngine::Native => native
            .unwrap_or_else(|| load_native_meteor(options, meteor_options))
            .and_then(|m| m.score_keyed(items, Some(keys), &meteor::align::EN))
            .map(|s| (s, "native (meteor-1.5 data)")),
        MeteorEngine::Jar => meteor::locate_jar(options.meteor_jar.as_deref())
            .and_then(|jar| meteor::meteor_with_jar(&jar, items))
            .map(|s| (s, "meteor-1.5.jar via java")),
    };
    match result {
        Ok((s, engine)) => Outcome::Available {
            corpus: s.corpus,
            per_item: s.per_item,
            engine: engine.to_string(),
        },
        Err(reason) => Outcome::Unavailable { reason },
    }
}

impl Report {
    /// The corpus value of `score`, when it was computed.
    pub fn corpus(&self, score: Score) -> Option<f64> {
        match self.metrics.get(score.key()) {
            Some(Outcome::Available { corpus, .. }) => Some(*corpus),
            _ => None,
        }
    }

    /// The per-item values of `score`, when it was computed.
    pub fn per_item(&self, score: Score) -> Option<&[f64]> {
        match self.metrics.get(score.key()) {
            Some(Outcome::Available { per_item, .. }) => Some(per_item),
            _ => None,
        }
    }
}

pub fn evaluate(set: &MatchedSet, options: &Options) -> Report {
    evaluate_with(set, options, &MeteorOptions::default())
}

/// [`evaluate`] with explicit METEOR settings.
pub fn evaluate_with(
    set: &MatchedSet,
    options: &Options,
    meteor_options: &MeteorOptions,
) -> Report {
    evaluate_grounded(set, options, meteor_options, None)
        .expect("no grounding inputs, nothing that can fail")
}

/// [`evaluate_with`], plus the grounding measures when `grounding` is given (an error names
/// the item whose annotation record or target is missing); the text measures use the same
/// records and object table.
pub fn evaluate_grounded(
    set: &MatchedSet,
    options: &Options,
    meteor_options: &MeteorOptions,
    grounding: Option<&crate::grounding::GroundingInputs>,
) -> Result<Report, String> {
    let text = crate::text::TextInputs {
        episodes: grounding.map(|g| (g.episodes, g.grouping)),
        objects: grounding.map(|g| g.objects),
        options: crate::text::TextOptions::default(),
    };
    evaluate_full(set, options, meteor_options, grounding, &text)
}

/// [`evaluate_grounded`] with the text measures' own inputs: annotation records and an object
/// table may be at hand without the grounding measures.
pub fn evaluate_full(
    set: &MatchedSet,
    options: &Options,
    meteor_options: &MeteorOptions,
    grounding: Option<&crate::grounding::GroundingInputs>,
    text: &crate::text::TextInputs,
) -> Result<Report, String> {
    // The METEOR data (jar tables, paraphrase index) loads while the text is tokenized.
    let wants_native =
        options.metrics.contains(&Metric::Meteor) && meteor_options.engine == MeteorEngine::Native;
    let (items, mut native) = rayon::join(
        || tokenize_set(set),
        || wants_native.then(|| load_native_meteor(options, meteor_options)),
    );
    let mut metrics = BTreeMap::new();
    // BLEU and CIDEr-D count the same n-grams (n = 1..4): count once.
    let counted =
        if options.metrics.contains(&Metric::Bleu) || options.metrics.contains(&Metric::CiderD) {
            ngrams::count_items(&items, 4)
        } else {
            Vec::new()
        };
    for m in &options.metrics {
        match m {
            Metric::Bleu => {
                for (k, s) in bleu::bleu_counted(&counted).0.into_iter().enumerate() {
                    metrics.insert(format!("Bleu_{}", k + 1), Outcome::native(s));
                }
            }
            Metric::RougeL => {
                metrics.insert("ROUGE_L".into(), Outcome::native(rouge_l::rouge_l(&items)));
            }
            Metric::CiderD => {
                metrics.insert(
                    "CIDEr".into(),
                    Outcome::native(cider_d::cider_d_counted(&counted)),
                );
            }
            Metric::Meteor => {
                metrics.insert(
                    "METEOR".into(),
                    meteor_outcome(options, meteor_options, native.take(), &items, &set.keys),
                );
            }
            Metric::Spice => {
                let outcome = spice::locate_jar(options.spice_jar.as_deref())
                    .and_then(|jar| spice::spice_with_jar(&jar, &items))
                    .map(|s| Outcome::Available {
                        corpus: s.corpus,
                        per_item: s.per_item,
                        engine: "spice-1.0.jar via java".to_string(),
                    })
                    .unwrap_or_else(|reason| Outcome::Unavailable { reason });
                metrics.insert("SPICE".into(), outcome);
            }
        }
    }
    let cands: Vec<String> = items.iter().map(|i| i.candidate.clone()).collect();
    let diversity = diversity::diversity(&cands, options.train.as_deref());
    let grounding = grounding
        .map(|inputs| crate::grounding::grounding(&set.keys, &items, inputs))
        .transpose()?;
    let text = crate::text::text(&set.keys, &items, text)?;
    Ok(Report {
        keys: set.keys.clone(),
        metrics,
        diversity,
        grounding,
        text,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every key a report holds is a [`Score`], and `Report::corpus` reads what the map holds.
    #[test]
    fn scores_name_every_key_of_a_report() {
        let set = MatchedSet {
            keys: vec!["a".into(), "b".into()],
            candidates: vec!["walk past the sofa".into(), "turn left at the door".into()],
            references: vec![
                vec!["walk past the couch".into(), "go past the sofa".into()],
                vec!["turn right at the door".into()],
            ],
        };
        let options = Options {
            metrics: vec![Metric::Bleu, Metric::RougeL, Metric::CiderD],
            meteor_jar: None,
            spice_jar: None,
            train: None,
        };
        let report = evaluate(&set, &options);
        for (key, outcome) in &report.metrics {
            let score = Score::from_key(key).unwrap_or_else(|| panic!("no Score for {key}"));
            assert_eq!(score.key(), key);
            if let Outcome::Available {
                corpus, per_item, ..
            } = outcome
            {
                assert_eq!(report.corpus(score), Some(*corpus));
                assert_eq!(report.per_item(score), Some(per_item.as_slice()));
            }
        }
        assert!(report.corpus(Score::Cider).is_some());
        assert_eq!(report.corpus(Score::Spice), None);
        assert_eq!(Score::Cider.label(), "CIDEr-D");
    }
}
