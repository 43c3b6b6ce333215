//! `aigen plot <run-dir>`: the run's `log.jsonl` as four figures drawn with `plotters`, each in
//! PNG and/or SVG: `mle` (loss, learning rate, gradient norm), `adversarial` (L_D and L_G,
//! D(real) and D(fake)), `validation` (CIDEr-D; BLEU-4, METEOR, ROUGE-L; Div-1, Div-2; length;
//! unigrams), `adversarial-diagnostics` (what the discriminator may be reading: accuracy,
//! softness, length, confidence, entropy, the two gradient terms) and, for `aigen follower
//! train` runs, `follower` (losses, accuracy, SR/SPL/OSR, RGS/RGSPL and TL per split). Field names are those of
//! the typed records in `aigen_data::trainlog` (a test holds them together).
//! The x axis is the global step (`order`), so MLE and adversarial evaluations share one axis.
//! Text is drawn with DejaVu Sans compiled into the binary (no system fonts, no fontconfig).

use crate::Outcome;
use aigen_data::json::write_atomic;
use aigen_report::curves::{parse_run_log, RunLog};
use anyhow::{anyhow, bail, Context};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::collections::HashMap;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A run directory written by `aigen train` (holds `log.jsonl`).
    pub run: PathBuf,
    /// Output directory [default: <run>/plots].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Which files to write per figure.
    #[arg(long, value_enum, default_value_t = Format::Both)]
    pub format: Format,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Png,
    Svg,
    Both,
}

/// Pixel size of one panel; a figure stacks its panels vertically.
pub const PANEL_WIDTH: u32 = 900;
pub const PANEL_HEIGHT: u32 = 300;

/// A figure: output file stem and panels; each panel is a caption and `(log field, legend)`.
type Group = (
    &'static str,
    &'static [(&'static str, &'static [(&'static str, &'static str)])],
);

/// What both trainers log (the records of `aigen_data::trainlog`), grouped by scale.
const GROUPS: &[Group] = &[
    (
        "mle",
        &[
            ("MLE loss", &[("loss", "loss")]),
            ("learning rate", &[("lr", "lr")]),
            ("gradient norm", &[("grad_norm", "grad norm")]),
        ],
    ),
    (
        "adversarial",
        &[
            (
                "adversarial losses",
                &[("d_loss", "L_D"), ("g_loss", "L_G")],
            ),
            (
                "discriminator outputs",
                &[("d_real", "D(real)"), ("d_fake", "D(fake)")],
            ),
        ],
    ),
    (
        "validation",
        &[
            ("CIDEr-D", &[("val_CIDEr", "CIDEr-D")]),
            (
                "BLEU-4, METEOR, ROUGE-L",
                &[
                    ("val_Bleu_4", "BLEU-4"),
                    ("val_METEOR", "METEOR"),
                    ("val_ROUGE_L", "ROUGE-L"),
                ],
            ),
            ("diversity", &[("val_div1", "Div-1"), ("val_div2", "Div-2")]),
            ("mean length (words)", &[("val_mean_length", "length")]),
            ("distinct unigrams", &[("val_unigrams", "unigrams")]),
        ],
    ),
    (
        "adversarial-diagnostics",
        &[
            (
                "D accuracy",
                &[("d_acc_real", "on reals"), ("d_acc_fake", "on fakes")],
            ),
            (
                "D on the same fakes: as fed vs as hard ids (a gap = D reads softness)",
                &[("d_fake_soft", "as fed"), ("d_fake_hard", "hard ids")],
            ),
            (
                "length in tokens (p10, p50, p90)",
                &[
                    ("fake_len_p10", "fake p10"),
                    ("fake_len_p50", "fake p50"),
                    ("fake_len_p90", "fake p90"),
                    ("real_len_p50", "real p50"),
                    ("real_len_p90", "real p90"),
                ],
            ),
            (
                "share at the rollout cap",
                &[
                    ("fake_capped", "fakes capped"),
                    ("real_over_cap", "reals longer"),
                ],
            ),
            (
                "D(fake) by fake length",
                &[
                    ("d_fake_len_1", "<= 12"),
                    ("d_fake_len_2", "13-24"),
                    ("d_fake_len_3", "25-36"),
                    ("d_fake_len_4", "> 36"),
                ],
            ),
            (
                "relaxed samples",
                &[
                    ("fake_max_prob", "max probability"),
                    ("fake_eos_mass", "EOS mass before end"),
                ],
            ),
            (
                "generator entropy (nats)",
                &[
                    ("entropy_rollout", "rollout"),
                    ("entropy_teacher", "teacher-forced"),
                ],
            ),
            (
                "generator gradient norms",
                &[("grad_norm_adv", "adversarial"), ("grad_norm_ce", "CE")],
            ),
        ],
    ),
    (
        "follower",
        &[
            (
                "follower losses",
                &[
                    ("loss", "total"),
                    ("nav_loss", "navigation"),
                    ("ground_loss", "grounding"),
                ],
            ),
            ("follower learning rate", &[("lr", "lr")]),
            ("follower gradient norm", &[("grad_norm", "grad norm")]),
            (
                "decisions equal to the teacher's",
                &[("accuracy", "accuracy")],
            ),
            (
                "success and SPL",
                &[("sr", "SR"), ("spl", "SPL"), ("osr", "OSR")],
            ),
            ("grounding", &[("rgs", "RGS"), ("rgspl", "RGSPL")]),
            ("trajectory length (m)", &[("tl", "TL")]),
        ],
    ),
];

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

/// Lines wider than this many points are thinned to each bucket's minimum and maximum.
const MAX_POINTS: usize = 2 * PANEL_WIDTH as usize;

struct Line {
    label: String,
    points: Vec<(f64, f64)>,
}

struct Panel {
    caption: &'static str,
    lines: Vec<Line>,
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let path = args.run.join("log.jsonl");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let log = parse_run_log(&path, &text)?;
    if log.records == 0 {
        bail!("{}: empty log (no records to plot)", path.display());
    }
    let figures = figures(&log);
    if figures.is_empty() {
        bail!(
            "{}: none of the plotted fields (loss, d_loss, val_CIDEr, ...) in {} records",
            path.display(),
            log.records
        );
    }
    register_font()?;
    let out = args.out.clone().unwrap_or_else(|| args.run.join("plots"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let mut written = Vec::new();
    for (stem, panels) in &figures {
        let size = (PANEL_WIDTH, PANEL_HEIGHT * panels.len() as u32);
        if args.format != Format::Svg {
            let file = out.join(format!("{stem}.png"));
            write_atomic(
                &file,
                &png(panels, size).with_context(|| file.display().to_string())?,
            )?;
            written.push(file);
        }
        if args.format != Format::Png {
            let file = out.join(format!("{stem}.svg"));
            write_atomic(
                &file,
                svg(panels, size)
                    .with_context(|| file.display().to_string())?
                    .as_bytes(),
            )?;
            written.push(file);
        }
    }
    for file in &written {
        println!("{}", file.display());
    }
    eprintln!(
        "wrote {} files ({} log records) to {}",
        written.len(),
        log.records,
        out.display()
    );
    Ok(Outcome::Ok)
}

/// The groups with data, each with its non-empty panels; x is the global step where logged.
fn figures(log: &RunLog) -> Vec<(&'static str, Vec<Panel>)> {
    // (stage, step) -> global step, from the `order` field every trainer record carries.
    let order: HashMap<(&str, u64), f64> = log
        .series
        .iter()
        .filter(|s| s.field == "order")
        .flat_map(|s| &s.lines)
        .flat_map(|(stage, pts)| {
            pts.iter()
                .map(move |&(step, o)| ((stage.as_str(), step.to_bits()), o))
        })
        .collect();
    let mut figures = Vec::new();
    for &(stem, panels) in GROUPS {
        let mut built = Vec::new();
        for &(caption, fields) in panels {
            let mut lines = Vec::new();
            for &(field, legend) in fields {
                let Some(series) = log.series.iter().find(|s| s.field == field) else {
                    continue;
                };
                for (stage, pts) in &series.lines {
                    if !belongs(stem, stage) {
                        continue;
                    }
                    let label = if series.lines.len() > 1 {
                        format!("{legend} ({stage})")
                    } else {
                        legend.to_string()
                    };
                    let points = pts
                        .iter()
                        .map(|&(step, v)| {
                            (
                                *order
                                    .get(&(stage.as_str(), step.to_bits()))
                                    .unwrap_or(&step),
                                v,
                            )
                        })
                        .collect::<Vec<_>>();
                    lines.push(Line {
                        label,
                        points: thin(&points),
                    });
                }
            }
            if !lines.is_empty() {
                built.push(Panel { caption, lines });
            }
        }
        if !built.is_empty() {
            figures.push((stem, built));
        }
    }
    figures
}

/// Whether a line of `stage` is drawn in figure `stem`: both trainers log `loss`, `lr` and
/// `grad_norm`, the speaker in stage `mle`, the follower in `teacher`/`student`, so each goes
/// to its own figure (the follower's losses are not MLE losses).
fn belongs(stem: &str, stage: &str) -> bool {
    let follower_step = matches!(stage, "teacher" | "student");
    match stem {
        "follower" => !matches!(stage, "mle" | "adversarial"),
        _ => !follower_step,
    }
}

/// Keeps each bucket's extremes (in log order) so spikes survive on long adversarial runs.
fn thin(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    if points.len() <= MAX_POINTS {
        return points.to_vec();
    }
    let mut out = Vec::with_capacity(MAX_POINTS);
    for chunk in points.chunks(points.len().div_ceil(MAX_POINTS / 2)) {
        let by_value = |a: &&(f64, f64), b: &&(f64, f64)| a.1.total_cmp(&b.1);
        let lo = chunk.iter().min_by(by_value).copied();
        let hi = chunk.iter().max_by(by_value).copied();
        let (Some(lo), Some(hi)) = (lo, hi) else {
            continue;
        };
        let (a, b) = if lo.0 <= hi.0 { (lo, hi) } else { (hi, lo) };
        out.push(a);
        if b != a {
            out.push(b);
        }
    }
    out
}

/// plotters' `ab_glyph` text looks fonts up by family name; charts use `sans-serif`.
fn register_font() -> anyhow::Result<()> {
    plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
        .map_err(|_| anyhow!("the bundled DejaVu Sans font does not parse"))
}

/// Drawn into memory (not plotters' own file writer) so the file can be written atomically.
fn png(panels: &[Panel], (w, h): (u32, u32)) -> anyhow::Result<Vec<u8>> {
    let mut rgb = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        draw(&root, panels).map_err(|e| anyhow!("drawing: {e}"))?;
        root.present().map_err(|e| anyhow!("drawing: {e}"))?;
    }
    let image = image::RgbImage::from_raw(w, h, rgb).context("bitmap size")?;
    let mut bytes = std::io::Cursor::new(Vec::new());
    image.write_to(&mut bytes, image::ImageFormat::Png)?;
    Ok(bytes.into_inner())
}

fn svg(panels: &[Panel], size: (u32, u32)) -> anyhow::Result<String> {
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        draw(&root, panels).map_err(|e| anyhow!("drawing: {e}"))?;
        root.present().map_err(|e| anyhow!("drawing: {e}"))?;
    }
    Ok(text)
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, panels: &[Panel]) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    for (area, panel) in root.split_evenly((panels.len(), 1)).iter().zip(panels) {
        let (x, y) = bounds(panel);
        let mut chart = ChartBuilder::on(area)
            .caption(panel.caption, ("sans-serif", 18))
            .margin(8)
            .margin_right(24)
            .x_label_area_size(34)
            .y_label_area_size(64)
            .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
        chart
            .configure_mesh()
            .x_desc("global step")
            // Steps are whole: at most one label per step, no "31.5".
            .x_labels(((x.1 - x.0).floor() as usize + 1).clamp(2, 10))
            .x_label_formatter(&|x| format!("{x:.0}"))
            .max_light_lines(2)
            .label_style(("sans-serif", 12))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        for (k, line) in panel.lines.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            // Markers too: evaluations are sparse and a single point draws no line.
            let size = if line.points.len() <= 60 { 2 } else { 0 };
            chart
                .draw_series(
                    LineSeries::new(line.points.iter().copied(), colour.stroke_width(2))
                        .point_size(size),
                )?
                .label(line.label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 13))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
    }
    Ok(())
}

/// Axis ranges over all lines, padded so flat or single-point lines stay visible.
fn bounds(panel: &Panel) -> ((f64, f64), (f64, f64)) {
    let pts = panel.lines.iter().flat_map(|l| &l.points);
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in pts {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    let pad = |lo: f64, hi: f64| {
        let d = if hi > lo {
            (hi - lo) * 0.05
        } else {
            lo.abs().max(1.0) * 0.05
        };
        (lo - d, hi + d)
    };
    (pad(x0, x1), pad(y0, y1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn thinning_keeps_spikes_and_bounds_size() {
        let mut pts: Vec<(f64, f64)> = (0..100_000).map(|i| (i as f64, 1.0)).collect();
        pts[54_321].1 = 50.0;
        let t = thin(&pts);
        assert!(t.len() <= MAX_POINTS, "{}", t.len());
        assert!(t.contains(&(54_321.0, 50.0)));
        assert!(t.windows(2).all(|w| w[0].0 < w[1].0));
    }

    /// Both trainers log `loss`: the follower's goes to the follower figure, never under
    /// "MLE loss", and a speaker's never to the follower figure.
    #[test]
    fn each_trainers_loss_is_drawn_in_its_own_figure() {
        let follower = "{\"order\":10,\"stage\":\"teacher\",\"step\":10,\"loss\":2,\"nav_loss\":1.5,\"lr\":0.001}\n";
        let log = parse_run_log(Path::new("log.jsonl"), follower).unwrap();
        let figs = figures(&log);
        assert_eq!(figs.iter().map(|f| f.0).collect::<Vec<_>>(), ["follower"]);
        let captions: Vec<_> = figs[0].1.iter().map(|p| p.caption).collect();
        assert_eq!(captions, ["follower losses", "follower learning rate"]);
        let speaker = "{\"order\":10,\"stage\":\"mle\",\"step\":10,\"loss\":3,\"lr\":0.1}\n";
        let log = parse_run_log(Path::new("log.jsonl"), speaker).unwrap();
        assert_eq!(
            figures(&log).iter().map(|f| f.0).collect::<Vec<_>>(),
            ["mle"]
        );
    }

    #[test]
    fn global_step_joins_the_stages() {
        let text = "{\"order\":10,\"stage\":\"mle\",\"step\":10,\"loss\":3}\n\
            {\"order\":10,\"event\":\"eval\",\"stage\":\"mle\",\"step\":10,\"val_CIDEr\":0.1}\n\
            {\"order\":12,\"stage\":\"adversarial\",\"step\":2,\"d_real\":0.6,\"d_fake\":0.4}\n\
            {\"order\":12,\"event\":\"eval\",\"stage\":\"adversarial\",\"step\":2,\"val_CIDEr\":0.2}\n";
        let log = parse_run_log(Path::new("log.jsonl"), text).unwrap();
        let figs = figures(&log);
        let names: Vec<_> = figs.iter().map(|f| f.0).collect();
        assert_eq!(names, ["mle", "adversarial", "validation"]);
        let cider = &figs[2].1[0];
        assert_eq!(cider.lines[1].label, "CIDEr-D (adversarial)");
        assert_eq!(cider.lines[1].points, [(12.0, 0.2)]);
        assert_eq!(figs[1].1.len(), 1, "no L_D/L_G logged: only the D panel");
    }

    #[test]
    fn every_plotted_field_is_a_field_of_the_log_records() {
        use aigen_data::trainlog::{
            AdversarialStep, EvalRecord, FollowerEval, FollowerStep, MleStep,
        };
        let mut known = std::collections::HashSet::new();
        for v in [
            serde_json::to_value(MleStep::default()).unwrap(),
            serde_json::to_value(AdversarialStep::default()).unwrap(),
            serde_json::to_value(EvalRecord::default()).unwrap(),
            serde_json::to_value(FollowerStep::default()).unwrap(),
            serde_json::to_value(FollowerEval::default()).unwrap(),
        ] {
            known.extend(v.as_object().unwrap().keys().cloned());
        }
        for (stem, panels) in GROUPS {
            for (caption, fields) in *panels {
                for (field, _) in *fields {
                    assert!(
                        known.contains(*field),
                        "{stem}/{caption}: `{field}` is logged by no record"
                    );
                }
            }
        }
    }
}
