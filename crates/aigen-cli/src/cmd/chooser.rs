//! `aigen chooser fit`: the two-stage benchmark speaker (a goal chooser over what a detector
//! gives, then a known-goal speaker), written as one model directory `aigen generate` runs.

use crate::Outcome;
use aigen_data::annotations::load_episodes;
use aigen_data::objects::display_name;
use aigen_infer::chooser::{candidates, final_heading_bin, Chooser, TwoStage, CHOOSER, TWO_STAGE};
use aigen_infer::conditioning::Conditioning;
use anyhow::Context;
use std::path::{Component, Path, PathBuf};

#[derive(clap::Subcommand)]
pub enum ChooserCommand {
    /// Count a chooser on a training file and write the two-stage model directory.
    Fit(FitArgs),
}

#[derive(clap::Args)]
pub struct FitArgs {
    /// REVERIE training records (targets and paths), e.g. REVERIE/data_v2/REVERIE_train.json.
    #[arg(long)]
    train: PathBuf,
    /// The known-goal speaker the chosen name is given to (a model directory).
    #[arg(long)]
    speaker: PathBuf,
    /// The two-stage model directory to write (`two_stage.json`, `chooser.json`).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    data: super::DataArgs,
}

pub fn run(c: ChooserCommand) -> anyhow::Result<Outcome> {
    match c {
        ChooserCommand::Fit(a) => fit(a),
    }
}

fn fit(a: FitArgs) -> anyhow::Result<Outcome> {
    let speaker =
        aigen_infer::model::read_prefix_options(&a.speaker.join(aigen_infer::model::TRAIN_CONFIG))
            .with_context(|| format!("--speaker {}", a.speaker.display()))?;
    if speaker.setting != aigen_infer::conditioning::Setting::KnownGoal {
        anyhow::bail!(
            "--speaker {}: trained in the `{}` setting; a two-stage speaker needs a known-goal one",
            a.speaker.display(),
            speaker.setting.name()
        );
    }
    let boxes = a
        .data
        .bboxes_path()
        .context("the chooser needs the object boxes: give --bboxes or --data-root")?;
    let objects = super::load_objects(&boxes, &a.data.detections)?;
    let episodes = load_episodes(&a.train)?;
    let mut conditioning = Conditioning {
        graphs: aigen_data::GraphSet::new(a.data.connectivity_dir()?),
        objects: None,
        features: None,
        options: speaker,
    };
    let mut chooser = Chooser::default();
    let mut with_target = 0;
    let mut unlisted = 0;
    for ep in &episodes {
        let Some(obj) = ep.obj_id else { continue };
        let context = format!("{} record {}", a.train.display(), ep.item_id);
        with_target += 1;
        // A target the boxes do not list at the goal cannot be chosen there: counted, reported.
        let Some(name) = objects.object_name(&ep.scan, ep.goal(), &obj.to_string()) else {
            unlisted += 1;
            continue;
        };
        let bin = final_heading_bin(
            &mut conditioning,
            &ep.scan,
            &ep.path,
            ep.heading_rad,
            &context,
        )?;
        chooser.count(
            &candidates(&objects, &ep.scan, ep.goal(), bin),
            &display_name(name),
        );
    }
    if chooser.items == 0 {
        anyhow::bail!(
            "{}: no record has its target among its final panorama's objects ({with_target} with a target)",
            a.train.display()
        );
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("{}", a.out.display()))?;
    let spec = TwoStage {
        speaker: relative(&a.out, &a.speaker)?,
    };
    aigen_data::json::write_atomic(
        &a.out.join(CHOOSER),
        serde_json::to_string_pretty(&chooser)?.as_bytes(),
    )?;
    aigen_data::json::write_atomic(
        &a.out.join(TWO_STAGE),
        serde_json::to_string_pretty(&spec)?.as_bytes(),
    )?;
    println!(
        "wrote {}: chooser counted on {} of {with_target} targets of {} ({unlisted} not listed at their goal in the boxes, the rest not visible in their final panorama); speaker {}",
        a.out.display(),
        chooser.items,
        a.train.display(),
        spec.speaker
    );
    Ok(Outcome::Ok)
}

/// `target` as a path relative to `from` (both made absolute), so the pair can move together.
fn relative(from: &Path, target: &Path) -> anyhow::Result<String> {
    let abs = |p: &Path| -> anyhow::Result<PathBuf> {
        std::fs::canonicalize(p).with_context(|| format!("{}", p.display()))
    };
    let (from, target) = (abs(from)?, abs(target)?);
    let f: Vec<Component> = from.components().collect();
    let t: Vec<Component> = target.components().collect();
    let common = f.iter().zip(&t).take_while(|(a, b)| a == b).count();
    let mut parts: Vec<String> = vec!["..".to_string(); f.len() - common];
    parts.extend(
        t[common..]
            .iter()
            .map(|c| c.as_os_str().to_string_lossy().into_owned()),
    );
    Ok(if parts.is_empty() {
        ".".into()
    } else {
        parts.join("/")
    })
}
