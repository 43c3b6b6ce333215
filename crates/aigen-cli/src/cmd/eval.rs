//! `aigen eval`: caption metrics (coco-caption numbers, natively) and diversity of generated
//! instructions against R2R/REVERIE references.

use crate::Outcome;
use aigen_data::annotations::load_episodes;
use aigen_data::annotations::Grouping;
use aigen_data::objects::ObjectTable;
use aigen_metrics::evaluate::{
    evaluate_full, MeteorEngine, MeteorOptions, Metric, Options, Outcome as MetricOutcome,
};
use aigen_metrics::grounding::{Grounding, GroundingInputs, TrainingPhrases};
use aigen_metrics::protocol::{
    clean_line_breaks, load_candidates, load_references, load_sentences, match_sets,
};
use aigen_metrics::text::{Text, TextInputs, TextOptions, TextRow};
use aigen_metrics::tokenize::tokenize_call;
use anyhow::Context;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// References: an R2R/REVERIE annotation file, or a JSON object {id: [references]}.
    #[arg(long)]
    pub refs: PathBuf,
    /// Predictions: [{"instr_id"|"id"|"path_id": ..., "instruction": ...}] or {id: text}.
    #[arg(long)]
    preds: PathBuf,
    /// Training instructions for %novel (annotation file, JSON list/object, or text lines).
    #[arg(long)]
    train: Option<PathBuf>,
    /// Metrics to compute (comma-separated): bleu, meteor, rouge_l, cider_d, spice.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "bleu,meteor,rouge_l,cider_d,spice"
    )]
    metrics: Vec<Metric>,
    /// Reference grouping: `path_id` or `id` (default: R2R by path_id, REVERIE by id).
    #[arg(long)]
    pub grouping: Option<Grouping>,
    /// meteor-1.5.jar (default: AIGEN_METEOR_JAR, else the installed pycocoevalcap's).
    #[arg(long)]
    meteor_jar: Option<PathBuf>,
    /// METEOR's paraphrase-en.gz (default: AIGEN_METEOR_PARAPHRASE, else data/ beside the jar).
    #[arg(long)]
    meteor_paraphrase: Option<PathBuf>,
    /// METEOR engine: `native` (default; reads the jar's data) or `jar` (runs it with java).
    #[arg(long, default_value = "native")]
    meteor_engine: MeteorEngine,
    /// spice-1.0.jar with lib/stanford-corenlp-3.6.0*.jar next to it.
    #[arg(long)]
    spice_jar: Option<PathBuf>,
    /// Print per-item scores in the table.
    #[arg(long)]
    per_item: bool,
    /// Write the full report (corpus, per-item, diversity, grounding, text) as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also measure grounding: object mentions off the path (CHAIR-style), recitation of
    /// training scenes (with an annotation file as --train), REVERIE target naming; each beside
    /// the human row. Needs --refs to be an annotation file and an object table.
    #[arg(long)]
    grounding: bool,
    /// The object table for --grounding (`--bboxes` implies it) and the graphs and objects
    /// for --follower.
    #[command(flatten)]
    pub data: super::DataArgs,
    /// Recitation: phrase length in tokens.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u16).range(1..))]
    phrase_len: u16,
    /// Recitation: least number of training instructions, all of one scan, holding a phrase.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u16).range(1..))]
    phrase_min_count: u16,
}

/// `aigen eval` (the `aigen` binary goes through [`run_with`]).
#[cfg_attr(feature = "model", allow(dead_code))]
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    run_with(args, |_, _| Ok(None))
}

/// [`run`], with `extra` adding a section after the metrics (the `aigen` binary's
/// navigation-grounded score), whose value the JSON report holds under `follower`.
pub fn run_with(
    args: Args,
    extra: impl FnOnce(
        &Args,
        &aigen_metrics::protocol::MatchedSet,
    ) -> anyhow::Result<Option<serde_json::Value>>,
) -> anyhow::Result<Outcome> {
    let refs = load_references(&args.refs, args.grouping)?;
    let cands = load_candidates(&args.preds, &refs)?;
    let set = match_sets(&refs, &cands)?;
    let train = match &args.train {
        Some(p) => {
            let lines: Vec<String> = load_sentences(p)?
                .iter()
                .map(|s| clean_line_breaks(s))
                .collect();
            Some(tokenize_call(&lines))
        }
        None => None,
    };
    let options = Options {
        metrics: args.metrics.clone(),
        meteor_jar: args.meteor_jar.clone(),
        spice_jar: args.spice_jar.clone(),
        train,
    };
    let meteor_options = MeteorOptions {
        paraphrase: args.meteor_paraphrase.clone(),
        engine: args.meteor_engine,
    };
    let inputs = grounding_inputs(&args)?;
    let grounding = inputs.as_ref().map(|g| GroundingInputs {
        episodes: &g.episodes,
        grouping: g.grouping,
        objects: &g.objects,
        training: g.training.as_ref(),
    });
    let records = match &inputs {
        Some(_) => None,
        None => load_episodes(&args.refs).ok(),
    };
    let text = text_inputs(args.grouping, inputs.as_ref(), records.as_deref());
    let report = evaluate_full(&set, &options, &meteor_options, grounding.as_ref(), &text)
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.refs.display()))?;

    println!("{} items", report.keys.len());
    println!("{:<10} {:>10}  engine", "metric", "corpus");
    for (name, outcome) in &report.metrics {
        match outcome {
            MetricOutcome::Available { corpus, engine, .. } => {
                println!("{name:<10} {corpus:>10.4}  {engine}")
            }
            MetricOutcome::Unavailable { reason } => {
                println!("{name:<10} {:>10}  unavailable: {reason}", "-")
            }
        }
    }
    let d = &report.diversity;
    match d.novel {
        Some(n) => println!("{:<10} {:>10.4}", "%novel", n),
        None => println!("{:<10} {:>10}  (no --train)", "%novel", "-"),
    }
    println!("{:<10} {:>10}", "unigrams", d.distinct_unigrams);
    println!("{:<10} {:>10}", "bigrams", d.distinct_bigrams);
    println!(
        "{:<10} {:>10.4}  per sentence {:.4}",
        "Div-1", d.div1, d.div1_per_sentence
    );
    println!(
        "{:<10} {:>10.4}  per sentence {:.4}",
        "Div-2", d.div2, d.div2_per_sentence
    );
    println!("{:<10} {:>10.2}", "length", d.mean_length);
    println!("{:<10} {:>10}", "vocab", d.vocabulary_size);
    if let (Some(g), Some(inputs)) = (&report.grounding, &inputs) {
        print_grounding(g, inputs);
    }
    print_text(
        &report.text,
        inputs.as_ref().map(|g| g.objects_path.as_path()),
    );
    if args.per_item {
        let names: Vec<&String> = report
            .metrics
            .iter()
            .filter(|(_, o)| matches!(o, MetricOutcome::Available { .. }))
            .map(|(n, _)| n)
            .collect();
        println!();
        println!(
            "id\t{}",
            names
                .iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join("\t")
        );
        for (i, key) in report.keys.iter().enumerate() {
            let row: Vec<String> = names
                .iter()
                .map(|n| match &report.metrics[*n] {
                    MetricOutcome::Available { per_item, .. } => format!("{:.4}", per_item[i]),
                    MetricOutcome::Unavailable { .. } => "-".to_string(),
                })
                .collect();
            println!("{key}\t{}", row.join("\t"));
        }
    }
    let follower = extra(&args, &set)?;
    if let Some(path) = &args.json {
        let mut value = serde_json::to_value(&report)?;
        if let Some(f) = &follower {
            value["follower"] = f.clone();
        }
        let text = serde_json::to_string_pretty(&value)?;
        std::fs::write(path, text).with_context(|| format!("{}: cannot write", path.display()))?;
    }
    Ok(Outcome::Ok)
}

/// What `--grounding` reads: the references' records, the object table, the training phrases.
struct LoadedGrounding {
    episodes: Vec<aigen_data::Episode>,
    grouping: Grouping,
    objects: ObjectTable,
    objects_path: PathBuf,
    training: Option<TrainingPhrases>,
    /// Why recitation is not measured, when it is not.
    no_recitation: Option<String>,
}

fn grounding_inputs(args: &Args) -> anyhow::Result<Option<LoadedGrounding>> {
    if !args.grounding && args.data.bboxes.is_none() {
        return Ok(None);
    }
    let episodes = load_episodes(&args.refs).with_context(|| {
        format!(
            "--grounding needs --refs to be an R2R/REVERIE annotation file (paths and scans): {}",
            args.refs.display()
        )
    })?;
    let Some(first) = episodes.first() else {
        anyhow::bail!("{}: no records to ground", args.refs.display());
    };
    let grouping = args.grouping.unwrap_or(first.dataset.default_grouping());
    let Some(objects_path) = args.data.bboxes_path() else {
        anyhow::bail!(
            "--grounding needs an object table: give --bboxes <BBoxes.json> or --data-root <dir> (or set AIGEN_DATA)"
        )
    };
    let objects = super::load_objects(&objects_path, &args.data.detections)?;
    let (training, no_recitation) = match &args.train {
        None => (None, Some("no --train".to_string())),
        Some(p) => match load_episodes(p) {
            Ok(eps) => (
                Some(TrainingPhrases::from_episodes(
                    usize::from(args.phrase_len),
                    usize::from(args.phrase_min_count),
                    &eps,
                )),
                None,
            ),
            Err(e) => (
                None,
                Some(format!(
                    "--train is not an annotation file with scans ({e})"
                )),
            ),
        },
    };
    Ok(Some(LoadedGrounding {
        episodes,
        grouping,
        objects,
        objects_path,
        training,
        no_recitation,
    }))
}

fn print_grounding(g: &Grounding, inputs: &LoadedGrounding) {
    println!();
    println!(
        "grounding (objects: {}; path = any panorama of the path, goal = the final panorama)",
        inputs.objects_path.display()
    );
    println!("{:<28} {:>8} {:>8}", "measure", "model", "human");
    let row = |name: &str, m: Option<f64>, h: Option<f64>| {
        let f = |x: Option<f64>| x.map(|x| format!("{x:.4}")).unwrap_or_else(|| "-".into());
        println!("{name:<28} {:>8} {:>8}", f(m), f(h));
    };
    let (m, h) = (&g.model, &g.human);
    println!(
        "{:<28} {:>8} {:>8}",
        "instructions", m.instructions, h.instructions
    );
    row(
        "mentions per instruction",
        Some(m.mentions_per_instruction),
        Some(h.mentions_per_instruction),
    );
    row(
        "off-path, per mention",
        Some(m.off_path.per_mention),
        Some(h.off_path.per_mention),
    );
    row(
        "off-path, per instruction",
        Some(m.off_path.per_instruction),
        Some(h.off_path.per_instruction),
    );
    row(
        "off-goal, per mention",
        Some(m.off_goal.per_mention),
        Some(h.off_goal.per_mention),
    );
    row(
        "off-goal, per instruction",
        Some(m.off_goal.per_instruction),
        Some(h.off_goal.per_instruction),
    );
    match (&inputs.no_recitation, g.phrase_len, g.phrase_min_count) {
        (None, Some(n), Some(k)) => row(
            &format!("recitation ({n}-grams, {k}+)"),
            m.recitation,
            h.recitation,
        ),
        (reason, _, _) => println!(
            "{:<28} {:>8} {:>8}  ({})",
            "recitation",
            "-",
            "-",
            reason.as_deref().unwrap_or("unavailable")
        ),
    }
    if let (Some(mt), Some(ht)) = (&m.target, &h.target) {
        row(
            "target named, per item",
            Some(mt.per_item),
            Some(ht.per_item),
        );
        row(
            "target named, per path",
            Some(mt.per_path),
            Some(ht.per_path),
        );
        row("one-per-path ceiling", g.one_per_path_ceiling, None);
    }
}

/// The text block's inputs: the grounding's records and object table; without --grounding,
/// the records of --refs when it is an annotation file (`records`, for the paths), and English
/// words only.
fn text_inputs<'a>(
    grouping: Option<Grouping>,
    grounding: Option<&'a LoadedGrounding>,
    records: Option<&'a [aigen_data::Episode]>,
) -> TextInputs<'a> {
    let episodes = match (grounding, records) {
        (Some(g), _) => Some((g.episodes.as_slice(), g.grouping)),
        (None, Some(eps)) => eps
            .first()
            .map(|first| (eps, grouping.unwrap_or(first.dataset.default_grouping()))),
        (None, None) => None,
    };
    TextInputs {
        episodes,
        objects: grounding.map(|g| &g.objects),
        options: TextOptions::default(),
    }
}

/// The text block: the model's row beside the human one, then the model's garbled copies and
/// over-produced phrases.
fn print_text(t: &Text, objects: Option<&std::path::Path>) {
    println!();
    let words = match objects {
        Some(p) if t.object_names => format!("English and the object names of {}", p.display()),
        _ => "English only: no object table (--grounding with --data-root, or --bboxes)".into(),
    };
    let paths = if t.paths_from_annotations {
        "scan and viewpoints"
    } else {
        "reference keys (--refs is no annotation file)"
    };
    println!("text (words: {words}; paths: {paths}; human = each item's first reference)");
    println!("{:<28} {:>8} {:>8}", "measure", "model", "human");
    let row = |name: &str, f: &dyn Fn(&TextRow) -> Option<f64>, note: &str| {
        let cell = |r: &TextRow| {
            f(r).map(|x| format!("{x:.4}"))
                .unwrap_or_else(|| "-".into())
        };
        let note = if note.is_empty() {
            String::new()
        } else {
            format!("  ({note})")
        };
        println!(
            "{name:<28} {:>8} {:>8}{note}",
            cell(&t.model),
            cell(&t.human)
        );
    };
    let (m, h, o) = (&t.model, &t.human, &t.options);
    println!("{:<28} {:>8} {:>8}", "outputs", m.outputs, h.outputs);
    row("distinct per item", &|r| Some(r.distinct_per_item), "");
    row(
        "distinct per path",
        &|r| Some(r.distinct_per_path),
        &format!("{} paths", m.paths),
    );
    row(
        &format!("top-{} outputs' share", o.top_k),
        &|r| Some(r.top_k_share),
        "",
    );
    row(
        "most frequent opening",
        &|r| Some(r.opening.share),
        &format!("model \"{}\", human \"{}\"", m.opening.text, h.opening.text),
    );
    row(
        &format!("repeated content word ({}+)", o.repeat_min),
        &|r| Some(r.repeated_content_words),
        "",
    );
    row("unknown words", &|r| Some(r.unknown_words), "");
    row(
        "garbled copies",
        &|r| r.garbled,
        t.garbled_unavailable.as_deref().unwrap_or(""),
    );
    row(
        &format!("over-produced {}-grams", o.phrase_len),
        &|r| r.over_produced,
        &format!(
            "{}+ outputs, {}x the references' rate",
            o.phrase_min_outputs, o.phrase_min_ratio
        ),
    );
    if !m.garbled_words.is_empty() {
        let words: Vec<String> = m
            .garbled_words
            .iter()
            .take(10)
            .map(|g| format!("{} ({}) {}", g.word, g.name, g.count))
            .collect();
        println!("garbled (model): {}", words.join(", "));
    }
    if !m.over_produced_phrases.is_empty() {
        println!(
            "over-produced (model; outputs of {}, references of {}, ratio):",
            m.outputs, m.references
        );
        for p in m.over_produced_phrases.iter().take(10) {
            println!(
                "  {:<32} {:>6} {:>6} {:>8.1}",
                p.phrase, p.outputs, p.references, p.ratio
            );
        }
    }
}
