//! `aigen eval`: caption metrics (coco-caption numbers, natively) and diversity of generated
//! instructions against R2R/REVERIE references.

use crate::Outcome;
use aigen_data::annotations::Grouping;
use aigen_metrics::evaluate::{
    evaluate_with, MeteorEngine, MeteorOptions, Metric, Options, Outcome as MetricOutcome,
};
use aigen_metrics::protocol::{
    clean_line_breaks, load_candidates, load_references, load_sentences, match_sets,
};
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
    /// Write the full report (corpus, per-item, diversity) as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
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
    let report = evaluate_with(&set, &options, &meteor_options);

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
