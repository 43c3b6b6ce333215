//! Times each stage of what `aigen eval` does (load, match, tokenize, each metric, diversity)
//! without building the libtorch-linked CLI, so the metric code can be profiled quickly:
//! `cargo run --release -p aigen-metrics --example eval_timing -- REFS PREDS [metrics]`.
//! Prints the corpus scores with all their digits so a change that moves a bit shows up.

use aigen_metrics::evaluate::{evaluate_with, MeteorOptions, Metric, Options, Outcome};
use aigen_metrics::protocol::{load_candidates, load_references, match_sets, tokenize_set};
use aigen_metrics::{bleu, cider_d, diversity, meteor, rouge_l};
use std::path::Path;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (refs, preds) = (Path::new(&args[1]), Path::new(&args[2]));
    let metrics: Vec<Metric> = args
        .get(3)
        .map_or("bleu,meteor,rouge_l,cider_d", String::as_str)
        .split(',')
        .map(|m| m.parse().expect("metric"))
        .collect();
    let t = Instant::now();
    let lap = |what: &str, since: &mut Instant| {
        eprintln!("{what:<12} {:>8.3} s", since.elapsed().as_secs_f64());
        *since = Instant::now();
    };
    let mut since = Instant::now();
    let r = load_references(refs, None).expect("refs");
    let c = load_candidates(preds, &r).expect("preds");
    let set = match_sets(&r, &c).expect("match");
    lap("load", &mut since);
    if args.get(4).is_some_and(|a| a == "stages") {
        let items = tokenize_set(&set);
        lap("tokenize", &mut since);
        let b = bleu::bleu(&items);
        lap("bleu", &mut since);
        let rl = rouge_l::rouge_l(&items);
        lap("rouge_l", &mut since);
        let cd = cider_d::cider_d(&items);
        lap("cider_d", &mut since);
        let cands: Vec<String> = items.iter().map(|i| i.candidate.clone()).collect();
        let _ = diversity::diversity(&cands, None);
        lap("diversity", &mut since);
        println!(
            "Bleu_4 {:?} ROUGE_L {:?} CIDEr {:?}",
            b[3].corpus, rl.corpus, cd.corpus
        );
        if metrics.contains(&Metric::Meteor) {
            let paths = meteor::locate_data(None, None).expect("meteor data");
            let m = meteor::Meteor::load(&paths).expect("load");
            lap("meteor load", &mut since);
            let s = m.score(&items).expect("score");
            lap("meteor score", &mut since);
            println!("METEOR {:?}", s.corpus);
        }
    } else {
        let options = Options {
            metrics,
            ..Options::default()
        };
        let report = evaluate_with(&set, &options, &MeteorOptions::default());
        lap("evaluate", &mut since);
        for (name, o) in &report.metrics {
            if let Outcome::Available {
                corpus, per_item, ..
            } = o
            {
                let h = per_item
                    .iter()
                    .fold(0u64, |h, v| h.rotate_left(5) ^ v.to_bits());
                println!("{name} {corpus:?} per-item hash {h:016x}");
            }
        }
    }
    eprintln!("total        {:>8.3} s", t.elapsed().as_secs_f64());
}
