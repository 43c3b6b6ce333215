//! `aigen eval --follower`: the caption metrics of `aigen eval`, then a navigation-grounded
//! score of the same instructions: a trained follower walks the generated instruction of each
//! reference path, and the human instructions of the same paths for comparison.

use crate::Outcome;
use aigen_infer::follower::score::{grounded_score, GroundedScore};
use aigen_infer::follower::FollowerModelDir;
use anyhow::Context;
use std::path::PathBuf;

/// Named apart from `eval::Args`, which it flattens: clap names each argument group after its
/// struct, and two groups called `Args` in one command are refused.
#[derive(clap::Args)]
pub struct FollowerEvalArgs {
    #[command(flatten)]
    eval: super::eval::Args,
    /// A follower model directory (`aigen follower train`'s `<run>/best`): it walks each
    /// reference path's generated instruction and the human ones of the same paths.
    #[arg(long)]
    follower: Option<PathBuf>,
    /// Where the follower walks: `cpu` or `cuda:N`.
    #[arg(long, default_value = "cpu", requires = "follower")]
    device: String,
    /// Instructions the follower walks at once (at least 1).
    #[arg(long, default_value_t = 128, requires = "follower",
          value_parser = clap::value_parser!(u64).range(1..))]
    batch_size: u64,
}

pub fn run(args: FollowerEvalArgs) -> anyhow::Result<Outcome> {
    let FollowerEvalArgs {
        eval,
        follower,
        device,
        batch_size,
    } = args;
    // Checked before the caption metrics run, which take a while.
    let walker = match follower {
        Some(dir) => Some(Walker {
            device: aigen_model::device::open_device(&device)?,
            connectivity: eval.data.connectivity_dir()?,
            batch_size: batch_size as usize,
            dir,
        }),
        None => None,
    };
    super::eval::run_with(eval, |eval, set| match &walker {
        Some(w) => Ok(Some(serde_json::to_value(follower_score(eval, w, set)?)?)),
        None => Ok(None),
    })
}

/// The follower and where and how it walks.
struct Walker {
    dir: PathBuf,
    device: tch::Device,
    connectivity: PathBuf,
    batch_size: usize,
}

/// The navigation-grounded score: a follower walks each reference path's generated
/// instruction and, for comparison, the human instructions of the same paths.
fn follower_score(
    args: &super::eval::Args,
    walker: &Walker,
    set: &aigen_metrics::protocol::MatchedSet,
) -> anyhow::Result<GroundedScore> {
    let episodes = aigen_data::annotations::load_episodes(&args.refs).with_context(|| {
        format!(
            "--follower needs --refs to be an annotation file with paths ({})",
            args.refs.display()
        )
    })?;
    let Some(first) = episodes.first() else {
        anyhow::bail!("{}: no episodes", args.refs.display());
    };
    let grouping = args.grouping.unwrap_or(first.dataset.default_grouping());
    let model = FollowerModelDir::load(&walker.dir, walker.device)?;
    let objects = args.data.objects()?;
    if first.dataset == aigen_data::Dataset::Reverie && objects.is_none() {
        anyhow::bail!(
            "REVERIE scores need the object boxes: give --bboxes or --data-root with REVERIE/BBoxes.json"
        );
    }
    let scans = episodes.iter().map(|e| e.scan.0.clone()).collect();
    let env = model.env(&walker.connectivity, &scans, objects.as_ref(), None)?;
    let generated: std::collections::HashMap<String, String> = set
        .keys
        .iter()
        .cloned()
        .zip(set.candidates.iter().cloned())
        .collect();
    let obj2vps = objects
        .as_ref()
        .map(|o| o.object_viewpoints())
        .unwrap_or_default();
    let mut graphs = aigen_data::GraphSet::new(walker.connectivity.clone());
    let score = grounded_score(
        &model,
        &env,
        &args.refs,
        &episodes,
        &generated,
        grouping,
        &obj2vps,
        &mut graphs,
        walker.batch_size,
    )?;
    print_score(&walker.dir, &score);
    Ok(score)
}

fn print_score(dir: &std::path::Path, score: &GroundedScore) {
    println!();
    println!("follower {} (navigation-grounded score)", dir.display());
    println!(
        "{:<22} {:>8} {:>8} {:>8} {:>8} {:>8}",
        "instructions", "SR", "SPL", "OSR", "TL", "RGS"
    );
    for (name, s) in [
        ("generated", &score.generated),
        ("human (same paths)", &score.human),
    ] {
        println!(
            "{name:<22} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8}",
            100.0 * s.success_rate,
            100.0 * s.spl,
            100.0 * s.oracle_success_rate,
            s.trajectory_length_m,
            s.rgs
                .map_or("-".to_string(), |g| format!("{:.2}", 100.0 * g))
        );
    }
    println!("{:<22} {:>8.3}", "SR generated / human", score.sr_ratio);
}
