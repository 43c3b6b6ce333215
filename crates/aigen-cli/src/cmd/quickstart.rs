//! `aigen quickstart`: the main job on the embedded demo world, in four steps: build the
//! synthetic world and write it in the real file formats, validate and summarise it as `aigen
//! data validate` and `data stats` do, train a tiny speaker, and generate and score
//! instructions for the demo buildings it did not train on.

use crate::cmd::demo::WorldArgs;
use crate::Outcome;
use aigen_data::annotations::load_episodes;
use aigen_data::demo::DemoWorld;
use aigen_data::objects::ObjectTable;
use aigen_data::stats::file_stats;
use aigen_data::validate::validate_episodes;
use aigen_data::{DataRoot, GraphSet};
use anyhow::{bail, Context};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Working directory for the demo world and everything the pipeline writes.
    #[arg(long, default_value = "aigen-quickstart")]
    pub out: PathBuf,
    #[command(flatten)]
    pub world: WorldArgs,
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let data = args.out.join("data");
    let world = DemoWorld::generate(args.world.config());
    world
        .write(&data)
        .with_context(|| format!("writing the demo world to {}", data.display()))?;
    eprintln!(
        "[1/4] wrote the SYNTHETIC demo world (seed {}, {} buildings) to {}",
        args.world.seed,
        world.connectivity.len(),
        data.display()
    );

    let mut graphs = GraphSet::new(DataRoot::new(&data).connectivity());
    let objects = ObjectTable::load_reverie_merged(&DataRoot::new(&data).reverie_boxes())?;
    let mut problems = 0;
    println!(
        "{:<34} {:>6} {:>8} {:>7} {:>9} {:>8}",
        "file", "items", "instr", "scans", "len (m)", "findings"
    );
    for dataset in ["REVERIE", "R2R"] {
        for split in ["train", "val_seen", "val_unseen", "test"] {
            let rel = format!("{dataset}/{dataset}_{split}.json");
            let path = data.join(&rel);
            let episodes = load_episodes(&path)?;
            let findings = validate_episodes(&rel, &episodes, &mut graphs, Some(&objects))?;
            for f in &findings {
                eprintln!("{f}");
            }
            problems += findings.len();
            let st = file_stats(&rel, &episodes, Some(&mut graphs), Some(&objects))?;
            let len = st
                .path_length_m
                .as_ref()
                .filter(|l| l.count > 0)
                .map(|l| format!("{:.2}", l.mean))
                .unwrap_or_else(|| "-".into());
            println!(
                "{:<34} {:>6} {:>8} {:>7} {:>9} {:>8}",
                rel,
                st.items,
                st.instructions,
                st.scans,
                len,
                findings.len()
            );
        }
    }
    if problems > 0 {
        bail!("the demo world failed its own validation with {problems} finding(s): this is a bug in aigen");
    }
    eprintln!("[2/4] validated the demo world: every path connected, every target visible");
    #[cfg(feature = "model")]
    train_generate_score(&args, &data)?;
    Ok(Outcome::Ok)
}

/// Trains the `demo` preset (MLE, then a short adversarial stage), generates instructions for
/// the held-out val_unseen buildings and scores them against the templated references.
#[cfg(feature = "model")]
fn train_generate_score(args: &Args, data: &std::path::Path) -> anyhow::Result<()> {
    use aigen_data::sample::Trajectory;
    use aigen_infer::conditioning::Conditioning;
    use aigen_infer::{GenerateOptions, Model};
    use aigen_metrics::evaluate::{evaluate, Metric, Options, Score};
    use aigen_metrics::protocol::MatchedSet;
    use aigen_model::decode::DecodeOptions;
    use aigen_train::{Limits, TrainConfig, Trainer};

    let mut config = TrainConfig::preset("demo").expect("the demo preset exists");
    config.data.demo_seed = args.world.seed;
    let run_dir = args.out.join("run");
    let resume = run_dir.join("checkpoints/latest.json").exists();
    let mut trainer = Trainer::new(config, &run_dir, resume)?;
    let mut progress = crate::cmd::progress::Progress::new();
    trainer.run(&mut progress, Limits::default())?;
    drop(progress);
    eprintln!(
        "[3/4] trained in {} (best validation CIDEr-D {:.3})",
        run_dir.display(),
        trainer.state.best_cider
    );

    let model = Model::load(&run_dir.join("best"), tch::Device::Cpu, true)?;
    let val = DataRoot::new(data).reverie_v1("val_unseen");
    let episodes = load_episodes(&val)?;
    let items: Vec<Trajectory> = episodes
        .iter()
        .map(|e| Trajectory::from_episode(e, None))
        .collect();
    let mut conditioning = Conditioning {
        graphs: GraphSet::new(DataRoot::new(data).connectivity()),
        objects: Some(objects_of(data)?),
        features: None,
        options: model.prefix.clone(),
    };
    let options = GenerateOptions {
        decode: DecodeOptions::greedy(40),
        batch_size: 32,
        score: true,
        candidates: 1,
        lm_weight: 0.0,
        mbr: false,
    };
    let generated = model.generate(
        &mut conditioning,
        &items,
        0,
        &options,
        "REVERIE_val_unseen.json",
    )?;
    let set = MatchedSet {
        keys: episodes.iter().map(|e| e.item_id.clone()).collect(),
        candidates: generated.iter().map(|g| g.instruction.clone()).collect(),
        references: episodes.iter().map(|e| e.instructions.clone()).collect(),
    };
    let report = evaluate(
        &set,
        &Options {
            metrics: vec![Metric::Bleu, Metric::RougeL, Metric::CiderD],
            ..Default::default()
        },
    );
    let score = |s: Score| match report.corpus(s) {
        Some(corpus) => format!("{corpus:.3}"),
        None => "-".into(),
    };
    eprintln!(
        "[4/4] generated {} instructions for unseen demo buildings",
        generated.len()
    );
    println!();
    println!(
        "held-out (val_unseen) scores: BLEU-1 {}  BLEU-4 {}  ROUGE-L {}  CIDEr-D {}  Div-2 {:.3}",
        score(Score::Bleu1),
        score(Score::Bleu4),
        score(Score::RougeL),
        score(Score::Cider),
        report.diversity.div2
    );
    for (g, e) in generated.iter().zip(&episodes).take(3) {
        println!(
            "- {} ({} steps, D={:.2}): {}",
            g.id,
            e.path.len(),
            g.score.unwrap_or(f64::NAN),
            g.instruction
        );
        println!("    human: {}", e.instructions[0]);
    }
    Ok(())
}

#[cfg(feature = "model")]
fn objects_of(data: &std::path::Path) -> anyhow::Result<ObjectTable> {
    Ok(ObjectTable::load_reverie_merged(
        &DataRoot::new(data).reverie_boxes(),
    )?)
}
