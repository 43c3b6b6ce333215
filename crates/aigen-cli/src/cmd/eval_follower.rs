//! `aigen eval --follower`: the caption metrics of `aigen eval`, then a navigation-grounded
//! score of the same instructions: a trained follower walks the generated instruction of each
//! reference path, and the human instructions of the same paths for comparison.

use crate::Outcome;
use anyhow::Context;
use std::path::PathBuf;

/// Named apart from `eval::Args`, which it flattens: clap names each argument group after its
/// struct, and two groups called `Args` in one command are refused.
#[derive(clap::Args)]
pub struct FollowerEvalArgs {
    #[command(flatten)]
    eval: super::eval::Args,
    /// A follower model directory (`aigen follower train`'s `<run>/best`).
    #[arg(long)]
    follower: Option<PathBuf>,
}

pub fn run(args: FollowerEvalArgs) -> anyhow::Result<Outcome> {
    let FollowerEvalArgs { eval, follower } = args;
    let data_root = eval.data_root.clone();
    // Checked before the caption metrics run: `aigen eval` has no `--connectivity`, so the
    // graphs can only come from the data root.
    if follower.is_some() && data_root.is_none() {
        anyhow::bail!(
            "--follower walks the reference paths on the Matterport3D graphs: give --data-root \
             <dir> (or set AIGEN_DATA), laid out like ../shared/data"
        );
    }
    super::eval::run_with(eval, |eval, set| match &follower {
        Some(dir) => Ok(Some(serde_json::to_value(follower_score(
            eval,
            data_root.as_deref(),
            dir,
            set,
        )?)?)),
        None => Ok(None),
    })
}

/// The navigation-grounded score: a follower walks each reference path's generated
/// instruction and, for comparison, the human instructions of the same paths.
fn follower_score(
    args: &super::eval::Args,
    data_root: Option<&std::path::Path>,
    dir: &std::path::Path,
    set: &aigen_metrics::protocol::MatchedSet,
) -> anyhow::Result<aigen_train::follower::infer::GroundedScore> {
    use aigen_train::follower::infer::{grounded_score, FollowerModelDir};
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
    let model = FollowerModelDir::load(dir, tch::Device::Cpu)?;
    let connectivity = super::connectivity_dir(None, data_root)?;
    let objects = match super::bboxes_path(args.bboxes.as_deref(), data_root) {
        Some(p) => Some(super::load_objects(&p, &Default::default())?),
        None => None,
    };
    if first.dataset == aigen_data::Dataset::Reverie && objects.is_none() {
        anyhow::bail!(
            "REVERIE scores need the object boxes: give --data-root with REVERIE/BBoxes.json"
        );
    }
    let scans = episodes.iter().map(|e| e.scan.0.clone()).collect();
    let env = model.env(&connectivity, &scans, objects.as_ref(), None)?;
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
    let mut graphs = aigen_data::GraphSet::new(connectivity);
    let score = grounded_score(
        &model,
        &env,
        &args.refs,
        &episodes,
        &generated,
        grouping,
        &obj2vps,
        &mut graphs,
        128,
    )?;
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
    Ok(score)
}
