//! Writing the site: read the split, the predictions and the graphs, score the predictions, and
//! write `index.html`, one page per item under `items/`, the shared map layers under `maps/`,
//! the copied frontal views under `views/` and, for a run directory, `training.html`.
//!
//! The pages follow the reference grouping of the metrics (metrics-protocol.md): one item per
//! reference key, drawn with the path of the first episode of that key (episodes grouped under
//! one `path_id` share their path).

use crate::check;
use crate::curves::{chart_html, load_run_log, RunLog};
use crate::error::{ReportError, Result};
use crate::html::{close_page, esc, open_page, slug, STYLE};
use crate::map::{
    graph_layer, graph_layer_body, route_svg, Layer, MapFrame, Route, GOAL_COLOUR, ROUTE_COLOUR,
    START_COLOUR,
};
use aigen_data::annotations::{load_episodes, Episode, Grouping};
use aigen_data::objects::{ObjectSource, ObjectTable};
use aigen_data::prompt::{load_prompts_jsonl, PromptExplanation};
use aigen_data::trajectory::{trajectory_views, TrajectoryViews};
use aigen_data::{GraphSet, NavGraph};
use aigen_metrics::evaluate::{evaluate, Options, Outcome, Report, Score};
use aigen_metrics::protocol::{load_candidates, load_references, match_sets};
use serde_json::Value;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// The file that marks a directory as written by this crate, so a rerun may replace it.
pub const MARKER: &str = ".aigen-report";

/// What to report on.
#[derive(Clone, Debug)]
pub struct ReportConfig {
    /// The R2R/REVERIE annotation file the predictions were made for.
    pub split: PathBuf,
    /// Predictions in `aigen eval`'s format; an optional numeric `score` per record is the
    /// discriminator's.
    pub predictions: PathBuf,
    /// Reference grouping; `None` is each dataset's default.
    pub grouping: Option<Grouping>,
    /// Directory of `<scan>_connectivity.json`.
    pub connectivity: PathBuf,
    /// Objects near each viewpoint (REVERIE boxes), listed for the final viewpoint.
    pub objects: Option<ObjectTable>,
    /// Frontal views as `<images>/<scan>/<viewpoint>_rgb/<view index>.jpg`.
    pub images: Option<PathBuf>,
    /// A run directory with `log.jsonl`, drawn as training curves.
    pub run: Option<PathBuf>,
    /// Metrics to compute (native ones are fast; METEOR/SPICE need Java).
    pub evaluation: Options,
    /// Page title; default names the split and predictions files.
    pub title: Option<String>,
    /// `<out>.prompts.jsonl` of `aigen generate --explain`: each trajectory's prompt in words,
    /// shown on its page; it must hold a prompt for every item of the predictions.
    pub prompts: Option<PathBuf>,
    /// How the instructions were made (`aigen generate`'s `<out>.provenance.json`), shown on
    /// the index page.
    pub provenance: Option<aigen_data::provenance::Provenance>,
}

/// What was written.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub index: PathBuf,
    pub items: usize,
    /// HTML pages, index and training page included.
    pub pages: usize,
    /// Shared map layers (one per scan and level set).
    pub maps: usize,
    pub images_copied: usize,
    /// Steps whose frontal view was not in `--images` (0 without `--images`).
    pub steps_without_image: usize,
    /// Training charts (0 without a run directory).
    pub charts: usize,
}

/// Margin of the close-up map drawn when a path covers a small part of its level.
const CLOSE_UP_MARGIN_M: f64 = 2.0;
/// Per-item metric columns of the index, in this order when available.
const INDEX_METRICS: [Score; 5] = [
    Score::Cider,
    Score::Bleu4,
    Score::Meteor,
    Score::RougeL,
    Score::Spice,
];

/// Display names: the toolkit's keys as papers print them ([`Score::label`]); a key the
/// metrics crate does not know is shown as it is.
pub fn metric_label(key: &str) -> String {
    match Score::from_key(key) {
        Some(s) => s.label().to_string(),
        None => key.to_string(),
    }
}

struct Metrics<'a> {
    /// `(key, per-item scores, corpus)` of the available metrics, display order.
    available: Vec<(&'a str, &'a [f64], f64)>,
}

impl<'a> Metrics<'a> {
    fn new(report: &'a Report) -> Metrics<'a> {
        let mut keys: Vec<&str> = Score::ALL.iter().map(|s| s.key()).collect();
        for k in report.metrics.keys() {
            if !keys.contains(&k.as_str()) {
                keys.push(k);
            }
        }
        let available = keys
            .into_iter()
            .filter_map(|k| match report.metrics.get_key_value(k) {
                Some((
                    key,
                    Outcome::Available {
                        corpus, per_item, ..
                    },
                )) => Some((key.as_str(), per_item.as_slice(), *corpus)),
                _ => None,
            })
            .collect();
        Metrics { available }
    }

    fn get(&self, key: &str) -> Option<&[f64]> {
        self.available
            .iter()
            .find(|(k, _, _)| *k == key)
            .map(|(_, v, _)| *v)
    }
}

/// Writes the site into `out` (created; an earlier site there is replaced, any other non-empty
/// directory refused) and returns what it wrote.
pub fn write_report(config: &ReportConfig, out: &Path) -> Result<Summary> {
    prepare_output(out)?;
    let refs = load_references(&config.split, config.grouping)?;
    let cands = load_candidates(&config.predictions, &refs)?;
    let set = match_sets(&refs, &cands)?;
    let report = evaluate(&set, &config.evaluation);
    let metrics = Metrics::new(&report);

    let scores_by_id = load_scores(&config.predictions)?;
    let mut score_of: HashMap<&str, f64> = HashMap::new();
    for (key, original, _) in &cands.entries {
        if let Some(s) = scores_by_id.get(original) {
            score_of.insert(key.as_str(), *s);
        }
    }
    let scores: Vec<Option<f64>> = set
        .keys
        .iter()
        .map(|k| score_of.get(k.as_str()).copied())
        .collect();
    let has_scores = scores.iter().any(Option::is_some);

    let episodes = load_episodes(&config.split)?;
    let mut episode_of: HashMap<String, usize> = HashMap::new();
    for (i, ep) in episodes.iter().enumerate() {
        let g = config
            .grouping
            .unwrap_or_else(|| ep.dataset.default_grouping());
        episode_of.entry(ep.reference_key(g)).or_insert(i);
    }

    let run = match &config.run {
        Some(dir) => Some(load_run_log(dir)?),
        None => None,
    };
    let prompts = match &config.prompts {
        Some(path) => Some(load_item_prompts(path, &set.keys, &episodes, &episode_of)?),
        None => None,
    };

    // File names, unique even when two ids differ only in characters `slug` replaces.
    let mut used: HashSet<String> = HashSet::new();
    let files: Vec<String> = set
        .keys
        .iter()
        .enumerate()
        .map(|(i, k)| {
            let mut name = slug(k);
            if !used.insert(name.clone()) {
                name = format!("{name}-{i}");
                used.insert(name.clone());
            }
            format!("{name}.html")
        })
        .collect();

    // CIDEr-D rank of each item (1 = best), for the item pages.
    let cider = metrics.get(Score::Cider.key());
    let ranks: Option<Vec<usize>> = cider.map(|c| {
        let mut order: Vec<usize> = (0..c.len()).collect();
        order.sort_by(|&a, &b| c[b].total_cmp(&c[a]).then(a.cmp(&b)));
        let mut rank = vec![0; c.len()];
        for (r, &i) in order.iter().enumerate() {
            rank[i] = r + 1;
        }
        rank
    });

    let mut graphs = GraphSet::new(&config.connectivity);
    let mut maps: HashMap<(String, Vec<usize>), (String, MapFrame)> = HashMap::new();
    let mut copied: HashSet<PathBuf> = HashSet::new();
    let mut steps_without_image = 0;
    let mut rows: Vec<IndexRow> = Vec::with_capacity(set.keys.len());
    let site = Site {
        has_run: run.is_some(),
    };
    for (i, key) in set.keys.iter().enumerate() {
        let Some(&e) = episode_of.get(key) else {
            return Err(ReportError::field(
                &config.split,
                format!("item `{key}`"),
                "<item>",
                "references without an episode (the split and the grouping disagree)",
            ));
        };
        let ep = &episodes[e];
        let context = format!("{}: item `{key}`", config.split.display());
        let graph = graphs.get(&ep.scan, &context)?;
        let nodes = graph.resolve(&ep.path, &context)?;
        let views = trajectory_views(graph, &ep.path, ep.heading_rad, &context)?;
        let mut levels: Vec<usize> = nodes.iter().map(|&n| graph.nodes()[n].level).collect();
        levels.sort_unstable();
        levels.dedup();
        let map_key = (ep.scan.0.clone(), levels.clone());
        if !maps.contains_key(&map_key) {
            let frame = MapFrame::new(graph, &levels);
            let level_tag: Vec<String> = levels.iter().map(usize::to_string).collect();
            let name = format!("{}_L{}.svg", slug(&ep.scan.0), level_tag.join("-"));
            write_file(&out.join("maps").join(&name), &graph_layer(graph, &frame))?;
            maps.insert(map_key.clone(), (name, frame));
        }
        let (map_name, frame) = &maps[&map_key];
        let images = match &config.images {
            Some(dir) => Some(copy_views(
                dir,
                out,
                ep,
                &views,
                &mut copied,
                &mut steps_without_image,
            )?),
            None => None,
        };
        let item = ItemPage {
            key,
            ep,
            graph,
            nodes: &nodes,
            views: &views,
            levels: &levels,
            frame,
            map_href: format!("../maps/{map_name}"),
            generated: &set.candidates[i],
            references: &set.references[i],
            scores: metrics
                .available
                .iter()
                .map(|(k, per, corpus)| (*k, per[i], *corpus))
                .collect(),
            discriminator: scores[i],
            cider_rank: ranks.as_ref().map(|r| (r[i], set.keys.len())),
            objects: config.objects.as_ref(),
            prompt: prompts.as_ref().and_then(|m| m.get(&ep.item_id)),
            images,
            previous: i.checked_sub(1).map(|p| (&set.keys[p], &files[p])),
            next: set.keys.get(i + 1).map(|k| (k, &files[i + 1])),
        };
        write_file(&out.join("items").join(&files[i]), &site.item_page(&item))?;
        rows.push(IndexRow {
            key,
            file: &files[i],
            scan: ep.scan.as_str(),
            length_m: views.length_m(),
            generated: &set.candidates[i],
        });
    }

    let title = config.title.clone().unwrap_or_else(|| {
        format!(
            "{} on {}",
            file_name(&config.predictions),
            file_name(&config.split)
        )
    });
    let index = site.index_page(&IndexPage {
        title: &title,
        config,
        report: &report,
        metrics: &metrics,
        rows: &rows,
        scores: if has_scores { Some(&scores) } else { None },
        scans: rows.iter().map(|r| r.scan).collect::<HashSet<_>>().len(),
        images_copied: copied.len(),
        steps_without_image,
    });
    let index_path = out.join("index.html");
    write_file(&index_path, &index)?;
    let mut pages = rows.len() + 1;
    let mut charts = 0;
    if let Some(log) = &run {
        write_file(&out.join("training.html"), &site.training_page(log, &title))?;
        pages += 1;
        charts = log.series.len();
    }
    write_file(&out.join("style.css"), STYLE)?;
    write_file(
        &out.join(MARKER),
        "This directory was written by `aigen report`; a rerun replaces it.\n",
    )?;
    Ok(Summary {
        index: index_path,
        items: rows.len(),
        pages,
        maps: maps.len(),
        images_copied: copied.len(),
        steps_without_image,
        charts,
    })
}

/// Checks a written site (well-formed pages, local links present, nothing from the network).
pub fn check_report(out: &Path) -> Result<check::SiteCheck> {
    check::check_site(out).map_err(|source| ReportError::Read {
        path: out.to_path_buf(),
        source,
    })
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

fn write_file(path: &Path, text: &str) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|source| ReportError::Write {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    std::fs::write(path, text).map_err(|source| ReportError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// Creates `out`, or clears an earlier site there; refuses a directory with other contents.
fn prepare_output(out: &Path) -> Result<()> {
    let write_err = |source| ReportError::Write {
        path: out.to_path_buf(),
        source,
    };
    if out.exists() {
        let non_empty = std::fs::read_dir(out).map_err(write_err)?.next().is_some();
        if non_empty && !out.join(MARKER).is_file() {
            return Err(ReportError::ForeignOutput {
                path: out.to_path_buf(),
                marker: MARKER,
            });
        }
        for dir in ["items", "maps", "views"] {
            let d = out.join(dir);
            if d.is_dir() {
                std::fs::remove_dir_all(&d).map_err(|source| ReportError::Write {
                    path: d.clone(),
                    source,
                })?;
            }
        }
        for file in ["index.html", "training.html", "style.css"] {
            let f = out.join(file);
            if f.is_file() {
                std::fs::remove_file(&f).map_err(|source| ReportError::Write {
                    path: f.clone(),
                    source,
                })?;
            }
        }
    }
    std::fs::create_dir_all(out).map_err(write_err)
}

/// The optional `score` of each prediction record, by the id written in the file. The file's
/// shape was already checked by `load_candidates`; here only `score` is.
fn load_scores(path: &Path) -> Result<HashMap<String, f64>> {
    let text = std::fs::read_to_string(path).map_err(|source| ReportError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let value: Value = serde_json::from_str(&text).map_err(|e| ReportError::Json {
        path: path.to_path_buf(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    })?;
    let mut out = HashMap::new();
    let Value::Array(list) = value else {
        return Ok(out);
    };
    for (i, rec) in list.iter().enumerate() {
        let Some(obj) = rec.as_object() else { continue };
        let id = ["instr_id", "id", "path_id"]
            .iter()
            .find_map(|f| obj.get(*f))
            .and_then(|v| match v {
                Value::String(s) => Some(s.clone()),
                Value::Number(n) if n.is_u64() || n.is_i64() => Some(n.to_string()),
                _ => None,
            });
        let Some(id) = id else { continue };
        match obj.get("score") {
            None | Some(Value::Null) => {}
            Some(v) => {
                let s = v.as_f64().filter(|s| s.is_finite()).ok_or_else(|| {
                    ReportError::field(
                        path,
                        format!("record {i} (`{id}`)"),
                        "score",
                        format!("expected a finite number, found {v}"),
                    )
                })?;
                out.insert(id, s);
            }
        }
    }
    Ok(out)
}

/// One step's frontal view as copied into the site: relative URL from an item page, or `None`.
type StepImages = Vec<Option<String>>;

/// Copies the frontal view of each step (once per file) into `out/views/` and returns its URL
/// relative to the item pages. Ids that are not plain names (`/`, `..`) never form a path.
fn copy_views(
    images: &Path,
    out: &Path,
    ep: &Episode,
    views: &TrajectoryViews,
    copied: &mut HashSet<PathBuf>,
    missing: &mut usize,
) -> Result<StepImages> {
    let scan = ep.scan.as_str();
    let mut urls = Vec::with_capacity(views.steps.len());
    for step in &views.steps {
        let vp = step.viewpoint.as_str();
        if slug(scan) != scan || slug(vp) != vp {
            *missing += 1;
            urls.push(None);
            continue;
        }
        let rel = format!("{scan}/{vp}_rgb/{}.jpg", step.view_index);
        let source = images.join(&rel);
        let dest = out.join("views").join(&rel);
        if !copied.contains(&dest) {
            if !source.is_file() {
                *missing += 1;
                urls.push(None);
                continue;
            }
            if let Some(dir) = dest.parent() {
                std::fs::create_dir_all(dir).map_err(|source| ReportError::Write {
                    path: dir.to_path_buf(),
                    source,
                })?;
            }
            std::fs::copy(&source, &dest).map_err(|e| ReportError::Write {
                path: dest.clone(),
                source: e,
            })?;
            copied.insert(dest);
        }
        urls.push(Some(format!("../views/{rel}")));
    }
    Ok(urls)
}

struct IndexRow<'a> {
    key: &'a str,
    file: &'a str,
    scan: &'a str,
    length_m: f64,
    generated: &'a str,
}

struct IndexPage<'a> {
    title: &'a str,
    config: &'a ReportConfig,
    report: &'a Report,
    metrics: &'a Metrics<'a>,
    rows: &'a [IndexRow<'a>],
    scores: Option<&'a [Option<f64>]>,
    scans: usize,
    images_copied: usize,
    steps_without_image: usize,
}

/// The prompts file, checked to cover every reported item (a file from another split or
/// another input would otherwise leave the pages silently without it).
fn load_item_prompts(
    path: &Path,
    keys: &[String],
    episodes: &[Episode],
    episode_of: &HashMap<String, usize>,
) -> Result<BTreeMap<String, PromptExplanation>> {
    let prompts = load_prompts_jsonl(path)?;
    for key in keys {
        if let Some(&i) = episode_of.get(key) {
            let id = &episodes[i].item_id;
            if !prompts.contains_key(id) {
                return Err(ReportError::Field {
                    path: path.to_owned(),
                    record: format!("item `{key}`"),
                    field: "id".into(),
                    message: format!(
                        "no prompt for trajectory `{id}` (was this file written for another input?)"
                    ),
                });
            }
        }
    }
    Ok(prompts)
}

struct ItemPage<'a> {
    key: &'a str,
    ep: &'a Episode,
    graph: &'a NavGraph,
    nodes: &'a [usize],
    views: &'a TrajectoryViews,
    levels: &'a [usize],
    frame: &'a MapFrame,
    map_href: String,
    generated: &'a str,
    references: &'a [String],
    /// `(metric, this item, corpus)`.
    scores: Vec<(&'a str, f64, f64)>,
    discriminator: Option<f64>,
    cider_rank: Option<(usize, usize)>,
    objects: Option<&'a ObjectTable>,
    prompt: Option<&'a PromptExplanation>,
    images: Option<StepImages>,
    previous: Option<(&'a String, &'a String)>,
    next: Option<(&'a String, &'a String)>,
}

struct Site {
    has_run: bool,
}

fn levels_text(levels: &[usize]) -> String {
    let names: Vec<String> = levels.iter().map(|l| (l + 1).to_string()).collect();
    format!(
        "level{} {}",
        if levels.len() > 1 { "s" } else { "" },
        names.join(", ")
    )
}

fn degrees(rad: f64) -> String {
    format!("{:.0}°", rad.to_degrees())
}

impl Site {
    fn nav(&self, root: &str) -> Vec<(String, &'static str)> {
        let mut nav = vec![(format!("{root}index.html"), "Items and corpus metrics")];
        if self.has_run {
            nav.push((format!("{root}training.html"), "Training curves"));
        }
        nav
    }

    fn open(&self, out: &mut String, title: &str, root: &str) {
        let nav = self.nav(root);
        let nav: Vec<(&str, &str)> = nav.iter().map(|(h, l)| (h.as_str(), *l)).collect();
        open_page(out, title, root, &nav);
    }

    fn index_page(&self, page: &IndexPage) -> String {
        let n = page.rows.len();
        let mut out = String::with_capacity(400 * n + 8192);
        self.open(&mut out, page.title, "");
        let _ = write!(
            out,
            "<h1>{}</h1>\n<dl class=\"facts\">\n\
             <div><dt>items</dt><dd id=\"item-count\">{n}</dd></div>\n\
             <div><dt>scans</dt><dd>{}</dd></div>\n\
             <div><dt>split</dt><dd>{}</dd></div>\n\
             <div><dt>predictions</dt><dd>{}</dd></div>\n",
            esc(page.title),
            page.scans,
            esc(&file_name(&page.config.split)),
            esc(&file_name(&page.config.predictions)),
        );
        if page.config.images.is_some() {
            let _ = write!(
                out,
                "<div><dt>frontal views copied</dt><dd>{}</dd></div>\n\
                 <div><dt>steps without a view</dt><dd>{}</dd></div>\n",
                page.images_copied, page.steps_without_image
            );
        }
        out.push_str("</dl>\n");
        if let Some(p) = &page.config.provenance {
            out.push_str(
                "<section aria-labelledby=\"made-h\">\n<h2 id=\"made-h\">How these instructions were made</h2>\n<dl class=\"facts\" id=\"provenance\">\n",
            );
            for (k, v) in p.fields() {
                let _ = writeln!(out, "<div><dt>{}</dt><dd>{}</dd></div>", esc(&k), esc(&v));
            }
            out.push_str("</dl>\n</section>\n");
        }

        // Corpus metrics.
        out.push_str(
            "<section aria-labelledby=\"corpus-h\">\n<h2 id=\"corpus-h\">Corpus metrics</h2>\n\
             <table id=\"corpus\">\n<caption>Scores over all items (fractions; CIDEr-D on the toolkit's 0-10 scale)</caption>\n\
             <thead><tr><th scope=\"col\">metric</th><th scope=\"col\" class=\"n\">corpus</th><th scope=\"col\">computed by</th></tr></thead>\n<tbody>\n",
        );
        let mut keys: Vec<&str> = Score::ALL.iter().map(|s| s.key()).collect();
        for k in page.report.metrics.keys() {
            if !keys.contains(&k.as_str()) {
                keys.push(k);
            }
        }
        for k in keys {
            match page.report.metrics.get(k) {
                Some(Outcome::Available { corpus, engine, .. }) => {
                    let _ = writeln!(
                        out,
                        "<tr><th scope=\"row\">{}</th><td class=\"n\">{corpus:.4}</td><td>{}</td></tr>",
                        esc(&metric_label(k)),
                        esc(engine)
                    );
                }
                Some(Outcome::Unavailable { reason }) => {
                    let _ = writeln!(
                        out,
                        "<tr><th scope=\"row\">{}</th><td class=\"n\">-</td><td>unavailable: {}</td></tr>",
                        esc(&metric_label(k)),
                        esc(reason)
                    );
                }
                None => {}
            }
        }
        if let Some(scores) = page.scores {
            let present: Vec<f64> = scores.iter().flatten().copied().collect();
            let mean = present.iter().sum::<f64>() / present.len().max(1) as f64;
            let _ = writeln!(
                out,
                "<tr><th scope=\"row\">discriminator score (mean)</th><td class=\"n\">{mean:.4}</td><td>predictions file, {} of {n} items</td></tr>",
                present.len()
            );
        }
        out.push_str("</tbody>\n</table>\n");
        let d = &page.report.diversity;
        let _ = write!(
            out,
            "<table id=\"diversity\">\n<caption>Diversity of the generated instructions</caption>\n\
             <thead><tr><th scope=\"col\">measure</th><th scope=\"col\" class=\"n\">value</th></tr></thead>\n<tbody>\n\
             <tr><th scope=\"row\">Div-1 (distinct unigrams / words)</th><td class=\"n\">{:.4}</td></tr>\n\
             <tr><th scope=\"row\">Div-2 (distinct bigrams / words)</th><td class=\"n\">{:.4}</td></tr>\n\
             <tr><th scope=\"row\">words per instruction</th><td class=\"n\">{:.2}</td></tr>\n\
             <tr><th scope=\"row\">vocabulary</th><td class=\"n\">{}</td></tr>\n",
            d.div1, d.div2, d.mean_length, d.vocabulary_size
        );
        if let Some(novel) = d.novel {
            let _ = writeln!(
                out,
                "<tr><th scope=\"row\">novel (not in training)</th><td class=\"n\">{novel:.4}</td></tr>"
            );
        }
        out.push_str("</tbody>\n</table>\n</section>\n");

        // The items table.
        let per_item: Vec<(&str, &[f64])> = INDEX_METRICS
            .iter()
            .filter_map(|s| page.metrics.get(s.key()).map(|v| (s.key(), v)))
            .collect();
        let _ = write!(
            out,
            "<section aria-labelledby=\"items-h\">\n<h2 id=\"items-h\">Items</h2>\n\
             <p class=\"muted\">Select a column heading to sort by it (again to reverse); the filter keeps rows containing every word typed.</p>\n\
             <div class=\"controls\">\n<label for=\"filter\">Filter items</label>\n\
             <input id=\"filter\" type=\"search\" placeholder=\"id, scan or words\" autocomplete=\"off\">\n\
             <p id=\"shown\" role=\"status\" aria-live=\"polite\">{n} items</p>\n</div>\n\
             <div class=\"scroll\">\n<table id=\"items\">\n<caption>Items with their per-item scores</caption>\n<thead><tr>\
             <th scope=\"col\" class=\"n\" data-key=\"order\" data-kind=\"num\"><button type=\"button\">#</button></th>\
             <th scope=\"col\" data-key=\"id\"><button type=\"button\">id</button></th>\
             <th scope=\"col\" data-key=\"scan\"><button type=\"button\">scan</button></th>\
             <th scope=\"col\" class=\"n\" data-key=\"length\" data-kind=\"num\"><button type=\"button\">path (m)</button></th>"
        );
        for (k, _) in &per_item {
            let _ = write!(
                out,
                "<th scope=\"col\" class=\"n\" data-key=\"{k}\" data-kind=\"num\"><button type=\"button\">{}</button></th>",
                esc(&metric_label(k))
            );
        }
        if page.scores.is_some() {
            out.push_str("<th scope=\"col\" class=\"n\" data-key=\"score\" data-kind=\"num\"><button type=\"button\">discriminator</button></th>");
        }
        out.push_str("<th scope=\"col\" data-key=\"text\"><button type=\"button\">generated instruction</button></th></tr></thead>\n<tbody>\n");
        for (i, row) in page.rows.iter().enumerate() {
            let _ = write!(
                out,
                "<tr><td class=\"n\" data-v=\"{}\">{}</td><td><a href=\"items/{}\">{}</a></td><td>{}</td><td class=\"n\" data-v=\"{:.2}\">{:.1}</td>",
                i + 1,
                i + 1,
                esc(row.file),
                esc(row.key),
                esc(row.scan),
                row.length_m,
                row.length_m
            );
            for (_, v) in &per_item {
                let _ = write!(
                    out,
                    "<td class=\"n\" data-v=\"{:.6}\">{:.3}</td>",
                    v[i], v[i]
                );
            }
            if let Some(scores) = page.scores {
                match scores[i] {
                    Some(s) => {
                        let _ = write!(out, "<td class=\"n\" data-v=\"{s:.6}\">{s:.3}</td>");
                    }
                    None => out.push_str("<td class=\"n\" data-v=\"\">-</td>"),
                }
            }
            let _ = writeln!(out, "<td class=\"text\">{}</td></tr>", esc(row.generated));
        }
        out.push_str("</tbody>\n</table>\n</div>\n</section>\n");
        close_page(&mut out, Some(INDEX_JS));
        out
    }

    fn item_page(&self, p: &ItemPage) -> String {
        let ep = p.ep;
        let mut out = String::with_capacity(8192);
        let title = format!("Item {} · {}", p.key, ep.scan);
        self.open(&mut out, &title, "../");
        let moves = p.nodes.len().saturating_sub(1);
        let length = p.views.length_m();
        let _ = write!(
            out,
            "<nav aria-label=\"Breadcrumb\"><p><a href=\"../index.html\">All items</a> › item {}</p></nav>\n\
             <h1>Item <span id=\"item-id\">{}</span></h1>\n<dl class=\"facts\">\n\
             <div><dt>scan</dt><dd>{}</dd></div>\n<div><dt>dataset</dt><dd>{}</dd></div>\n\
             <div><dt>path</dt><dd>{} viewpoints, {moves} moves</dd></div>\n\
             <div><dt>length</dt><dd>{length:.1} m</dd></div>\n\
             <div><dt>levels visited</dt><dd>{} of {}</dd></div>\n",
            esc(p.key),
            esc(p.key),
            esc(ep.scan.as_str()),
            ep.dataset.name(),
            p.nodes.len(),
            levels_text(p.levels),
            p.graph.level_heights().len().max(1),
        );
        if let Some(pid) = ep.path_id {
            let _ = writeln!(out, "<div><dt>path id</dt><dd>{pid}</dd></div>");
        }
        if let Some(obj) = ep.obj_id {
            let _ = writeln!(out, "<div><dt>target object id</dt><dd>{obj}</dd></div>");
        }
        out.push_str("</dl>\n");

        // Instructions side by side.
        let _ = write!(
            out,
            "<section aria-labelledby=\"instr-h\">\n<h2 id=\"instr-h\">Instructions</h2>\n<div class=\"pair\">\n\
             <div>\n<h3 id=\"gen-h\">Generated</h3>\n<blockquote class=\"generated\" id=\"generated\" aria-labelledby=\"gen-h\"><p>{}</p></blockquote>\n",
            esc(p.generated)
        );
        if let Some(s) = p.discriminator {
            let _ = writeln!(
                out,
                "<p>Discriminator score: <strong id=\"discriminator\">{s:.4}</strong></p>"
            );
        }
        let _ = write!(
            out,
            "</div>\n<div>\n<h3 id=\"human-h\">Human ({})</h3>\n<ol class=\"human\" id=\"human\" aria-labelledby=\"human-h\">\n",
            p.references.len()
        );
        for r in p.references {
            let _ = writeln!(out, "<li>{}</li>", esc(r.trim()));
        }
        out.push_str("</ol>\n</div>\n</div>\n</section>\n");

        // What the speaker was told (`aigen generate --explain`).
        if let Some(prompt) = p.prompt {
            let _ = write!(
                out,
                "<section aria-labelledby=\"prompt-h\">\n<h2 id=\"prompt-h\">What the speaker was told</h2>\n\
                 <p>Setting: <strong id=\"prompt-setting\">{}</strong>. Object names in prompt order ({}):</p>\n<ol class=\"prompt-objects\" id=\"prompt-objects\">\n",
                esc(&prompt.setting.replace('_', " ")),
                prompt.objects.len()
            );
            for o in &prompt.objects {
                let _ = writeln!(out, "<li>{}</li>", esc(o));
            }
            out.push_str(
                "</ol>\n<table id=\"prompt-steps\">\n<caption>Per-step geometry in the prompt</caption>\n\
                 <thead><tr><th scope=\"col\">step</th><th scope=\"col\">viewpoint</th><th scope=\"col\" class=\"n\">frontal view</th><th scope=\"col\" class=\"n\">turn (°)</th><th scope=\"col\" class=\"n\">elevation (°)</th><th scope=\"col\" class=\"n\">distance (m)</th><th scope=\"col\" class=\"n\">level</th></tr></thead>\n<tbody>\n",
            );
            for (k, st) in prompt.steps.iter().enumerate() {
                let _ = writeln!(
                    out,
                    "<tr><td>{}</td><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{:.1}</td><td class=\"n\">{:.1}</td><td class=\"n\">{:.2}</td><td class=\"n\">{}</td></tr>",
                    k + 1,
                    esc(&st.viewpoint),
                    st.view_index,
                    st.turn_deg,
                    st.elevation_deg,
                    st.distance_m,
                    st.level + 1
                );
            }
            out.push_str("</tbody>\n</table>\n</section>\n");
        }

        // Scores.
        out.push_str(
            "<section aria-labelledby=\"scores-h\">\n<h2 id=\"scores-h\">Scores</h2>\n<table id=\"scores\">\n\
             <caption>This item against the human instructions, and the corpus score</caption>\n\
             <thead><tr><th scope=\"col\">metric</th><th scope=\"col\" class=\"n\">this item</th><th scope=\"col\" class=\"n\">corpus</th></tr></thead>\n<tbody>\n",
        );
        for (k, v, corpus) in &p.scores {
            let _ = writeln!(
                out,
                "<tr><th scope=\"row\">{}</th><td class=\"n\">{v:.4}</td><td class=\"n\">{corpus:.4}</td></tr>",
                esc(&metric_label(k))
            );
        }
        if let Some(s) = p.discriminator {
            let _ = writeln!(
                out,
                "<tr><th scope=\"row\">discriminator score</th><td class=\"n\">{s:.4}</td><td class=\"n\">-</td></tr>"
            );
        }
        out.push_str("</tbody>\n</table>\n");
        if let Some((rank, of)) = p.cider_rank {
            let _ = writeln!(out, "<p>CIDEr-D rank: {rank} of {of} (1 = best).</p>");
        }
        out.push_str("</section>\n");

        // Map.
        let others = p.graph.level_heights().len().saturating_sub(p.levels.len());
        let description = format!(
            "Top-down view of the navigation graph of scan {}, {}{}. The path has {} viewpoints and {moves} moves ({length:.1} m), \
             from the start S (with its heading) to the goal G; intermediate viewpoints are numbered as in the steps table.",
            ep.scan,
            levels_text(p.levels),
            if others > 0 {
                format!("; {others} other level{} faded", if others > 1 { "s" } else { "" })
            } else {
                String::new()
            },
            p.nodes.len()
        );
        let title = format!("Path of item {} on scan {}", p.key, ep.scan);
        let svg = route_svg(
            p.graph,
            p.frame,
            &Route {
                nodes: p.nodes,
                start_heading_rad: ep.heading_rad,
                layer: Layer::Href(&p.map_href),
                id_prefix: "",
                title: &title,
                description: &description,
            },
        );
        let _ = write!(
            out,
            "<section aria-labelledby=\"map-h\">\n<h2 id=\"map-h\">Path on the navigation graph</h2>\n<div class=\"maps\">\n\
             <figure>\n{svg}<figcaption>{}</figcaption>\n</figure>\n",
            esc(&description),
        );
        if p.frame.wants_close_up(p.graph, p.nodes) {
            let close = MapFrame::around(p.graph, p.levels, p.nodes, CLOSE_UP_MARGIN_M);
            let svg = route_svg(
                p.graph,
                &close,
                &Route {
                    nodes: p.nodes,
                    start_heading_rad: ep.heading_rad,
                    layer: Layer::Inline(graph_layer_body(p.graph, &close)),
                    id_prefix: "close-",
                    title: &format!("{title}, close-up"),
                    description: &format!(
                        "The same path, enlarged: {CLOSE_UP_MARGIN_M} m around its viewpoints."
                    ),
                },
            );
            let _ = write!(
                out,
                "<figure>\n{svg}<figcaption>Close-up: {CLOSE_UP_MARGIN_M} m around the path.</figcaption>\n</figure>\n"
            );
        }
        let _ = write!(
            out,
            "</div>\n<ul class=\"legend\" aria-label=\"Map legend\">\n\
             <li><span class=\"swatch\" style=\"background:{ROUTE_COLOUR}\"></span>path, arrows point the way</li>\n\
             <li><span class=\"swatch\" style=\"background:{START_COLOUR}\"></span>S: start (circle; line shows the start heading)</li>\n\
             <li><span class=\"swatch\" style=\"background:{GOAL_COLOUR}\"></span>G: goal (square)</li>\n\
             <li><span class=\"swatch\" style=\"background:#ffffff\"></span>viewpoints on the path's {}</li>\n\
             <li><span class=\"swatch\" style=\"background:#ececec;border-color:#bbbbbb\"></span>viewpoints on other levels</li>\n\
             </ul>\n</section>\n",
            levels_text(p.levels),
        );

        // Steps.
        let _ = write!(
            out,
            "<section aria-labelledby=\"steps-h\">\n<h2 id=\"steps-h\">Steps</h2>\n<div class=\"scroll\">\n<table class=\"steps\" id=\"steps\">\n\
             <caption>Each viewpoint of the path, the move from it and its frontal view (the view facing the next viewpoint)</caption>\n\
             <thead><tr><th scope=\"col\" class=\"n\">step</th><th scope=\"col\">viewpoint</th><th scope=\"col\" class=\"n\">heading</th>\
             <th scope=\"col\" class=\"n\">turn</th><th scope=\"col\" class=\"n\">move (m)</th><th scope=\"col\" class=\"n\">floor change (m)</th>\
             <th scope=\"col\" class=\"n\">level</th><th scope=\"col\" class=\"n\">view</th>{}</tr></thead>\n<tbody>\n",
            if p.images.is_some() {
                "<th scope=\"col\">frontal view</th>"
            } else {
                ""
            }
        );
        let last = p.views.steps.len().saturating_sub(1);
        for (k, s) in p.views.steps.iter().enumerate() {
            let turn = if k == last {
                "stop".to_string()
            } else if s.turn_rad.abs() < 1e-9 {
                "0°".to_string()
            } else {
                format!(
                    "{} {}",
                    degrees(s.turn_rad.abs()),
                    if s.turn_rad > 0.0 { "right" } else { "left" }
                )
            };
            let _ = write!(
                out,
                "<tr><th scope=\"row\" class=\"n\">{}</th><td><code>{}</code></td><td class=\"n\">{}</td><td class=\"n\">{turn}</td>\
                 <td class=\"n\">{:.2}</td><td class=\"n\">{:+.2}</td><td class=\"n\">{}</td><td class=\"n\">{}</td>",
                k + 1,
                esc(s.viewpoint.as_str()),
                degrees(s.heading_rad),
                s.step_length_m,
                s.elevation_change_m,
                s.level + 1,
                s.view_index
            );
            if let Some(images) = &p.images {
                match &images[k] {
                    Some(url) => {
                        let (h, e) = aigen_data::trajectory::view_angles(s.view_index);
                        let _ = write!(
                            out,
                            "<td><img src=\"{}\" width=\"640\" height=\"480\" loading=\"lazy\" \
                             alt=\"Step {}: frontal view {} at viewpoint {} (heading {}, elevation {})\"></td>",
                            esc(url),
                            k + 1,
                            s.view_index,
                            esc(s.viewpoint.as_str()),
                            degrees(h),
                            degrees(e)
                        );
                    }
                    None => out.push_str("<td class=\"muted\">no image</td>"),
                }
            }
            out.push_str("</tr>\n");
        }
        out.push_str("</tbody>\n</table>\n</div>\n</section>\n");

        // Objects at the final viewpoint.
        out.push_str("<section aria-labelledby=\"objects-h\">\n<h2 id=\"objects-h\">Objects at the final viewpoint</h2>\n");
        match p.objects {
            None => out.push_str(
                "<p class=\"muted\">No object boxes were given (<code>--bboxes</code>).</p>\n",
            ),
            Some(table) => {
                let goal = ep.goal();
                let listed = table.viewpoint_objects(&ep.scan, goal);
                let visible = table.panorama_objects(&ep.scan, goal);
                let final_view = p.views.steps.last().map(|s| s.view_index).unwrap_or(12);
                if visible.is_empty() {
                    out.push_str("<p>No object is visible from the final viewpoint.</p>\n");
                } else {
                    let _ = write!(
                        out,
                        "<table id=\"objects\">\n<caption>{} objects visible in the panorama of the final viewpoint</caption>\n\
                         <thead><tr><th scope=\"col\">object</th><th scope=\"col\" class=\"n\">id</th><th scope=\"col\" class=\"n\">views seen in</th>\
                         <th scope=\"col\">in the final frontal view</th></tr></thead>\n<tbody>\n",
                        visible.len()
                    );
                    let target = ep.obj_id.map(|o| o.to_string());
                    for o in &visible {
                        let is_target = target.as_deref() == Some(o.obj_id.as_str());
                        let _ = writeln!(
                            out,
                            "<tr{}><th scope=\"row\">{}{}</th><td class=\"n\">{}</td><td class=\"n\">{}</td><td>{}</td></tr>",
                            if is_target { " class=\"target\"" } else { "" },
                            esc(&o.display_name()),
                            if is_target { " (target)" } else { "" },
                            esc(&o.obj_id),
                            o.views.len(),
                            if o.visible_in(final_view) { "yes" } else { "no" }
                        );
                    }
                    out.push_str("</tbody>\n</table>\n");
                }
                let hidden = listed.len() - visible.len();
                if hidden > 0 {
                    let _ = writeln!(
                        out,
                        "<p class=\"muted\">{hidden} more object{} listed near the viewpoint but visible in no view.</p>",
                        if hidden > 1 { "s" } else { "" }
                    );
                }
            }
        }
        out.push_str("</section>\n");

        out.push_str("<nav class=\"pager\" aria-label=\"Items\">\n");
        match p.previous {
            Some((k, f)) => {
                let _ = writeln!(
                    out,
                    "<a href=\"{}\" rel=\"prev\">← item {}</a>",
                    esc(f),
                    esc(k)
                );
            }
            None => out.push_str("<span></span>\n"),
        }
        match p.next {
            Some((k, f)) => {
                let _ = writeln!(
                    out,
                    "<a href=\"{}\" rel=\"next\">item {} →</a>",
                    esc(f),
                    esc(k)
                );
            }
            None => out.push_str("<span></span>\n"),
        }
        out.push_str("</nav>\n");
        close_page(&mut out, None);
        out
    }

    fn training_page(&self, log: &RunLog, title: &str) -> String {
        let mut out = String::with_capacity(16384);
        self.open(&mut out, &format!("Training curves · {title}"), "");
        let stages: Vec<&str> = {
            let mut s: Vec<&str> = Vec::new();
            for series in &log.series {
                for (stage, _) in &series.lines {
                    if !s.contains(&stage.as_str()) {
                        s.push(stage);
                    }
                }
            }
            s
        };
        let _ = write!(
            out,
            "<h1>Training curves</h1>\n<dl class=\"facts\">\n<div><dt>log</dt><dd>{}</dd></div>\n\
             <div><dt>records</dt><dd>{}</dd></div>\n<div><dt>fields</dt><dd>{}</dd></div>\n\
             <div><dt>stages</dt><dd>{}</dd></div>\n</dl>\n",
            esc(&log.path.display().to_string()),
            log.records,
            log.series.len(),
            esc(&stages.join(", "))
        );
        if log.series.is_empty() {
            out.push_str("<p>The log has no numeric fields besides <code>step</code>.</p>\n");
        } else {
            out.push_str("<nav class=\"charts\" aria-label=\"Charts\"><ul>\n");
            for (k, s) in log.series.iter().enumerate() {
                let _ = writeln!(
                    out,
                    "<li><a href=\"#chart-{k}-h\">{}</a></li>",
                    esc(&s.field)
                );
            }
            out.push_str("</ul></nav>\n");
        }
        for (k, s) in log.series.iter().enumerate() {
            let _ = write!(
                out,
                "<section aria-labelledby=\"chart-{k}-h\">\n<h2 id=\"chart-{k}-h\">{}</h2>\n{}</section>\n",
                esc(&s.field),
                chart_html(s, &format!("chart-{k}"))
            );
        }
        close_page(&mut out, None);
        out
    }
}

/// Sorting and filtering of the items table, in plain JavaScript (no library, no network).
/// State lives in the URL fragment (`#sort=CIDEr&dir=desc&q=kitchen`) so views can be shared.
const INDEX_JS: &str = r#"(function () {
  'use strict';
  var table = document.getElementById('items');
  var tbody = table.tBodies[0];
  var rows = Array.prototype.slice.call(tbody.rows);
  var heads = Array.prototype.slice.call(table.tHead.rows[0].cells);
  var input = document.getElementById('filter');
  var shown = document.getElementById('shown');
  var haystack = rows.map(function (r) { return r.textContent.toLowerCase(); });
  var cache = {};
  var state = { col: -1, desc: false, q: '' };
  function keys(c) {
    if (!cache[c]) {
      var numeric = heads[c].getAttribute('data-kind') === 'num';
      cache[c] = rows.map(function (r) {
        var cell = r.cells[c];
        if (numeric) {
          var v = parseFloat(cell.getAttribute('data-v'));
          return isNaN(v) ? null : v;
        }
        return cell.textContent.toLowerCase();
      });
    }
    return cache[c];
  }
  function render() {
    var order = rows.map(function (_, i) { return i; });
    if (state.col >= 0) {
      var k = keys(state.col), sign = state.desc ? -1 : 1;
      order.sort(function (a, b) {
        var x = k[a], y = k[b];
        if (x === y) { return a - b; }
        if (x === null) { return 1; }
        if (y === null) { return -1; }
        return (x < y ? -1 : 1) * sign;
      });
    }
    var q = state.q.toLowerCase().trim();
    var terms = q ? q.split(/\s+/) : [];
    var fragment = document.createDocumentFragment();
    var n = 0;
    order.forEach(function (i) {
      var keep = terms.every(function (t) { return haystack[i].indexOf(t) >= 0; });
      rows[i].hidden = !keep;
      if (keep) { n += 1; }
      fragment.appendChild(rows[i]);
    });
    tbody.appendChild(fragment);
    heads.forEach(function (h, c) {
      h.setAttribute('aria-sort', c === state.col ? (state.desc ? 'descending' : 'ascending') : 'none');
    });
    shown.textContent = 'Showing ' + n + ' of ' + rows.length + ' items';
    var parts = [];
    if (state.col >= 0) {
      parts.push('sort=' + encodeURIComponent(heads[state.col].getAttribute('data-key')));
      parts.push('dir=' + (state.desc ? 'desc' : 'asc'));
    }
    if (state.q) { parts.push('q=' + encodeURIComponent(state.q)); }
    try {
      history.replaceState(null, '', parts.length ? '#' + parts.join('&') : location.pathname);
    } catch (e) { /* some browsers refuse history on file:// pages; sorting still works */ }
  }
  heads.forEach(function (h, c) {
    var button = h.querySelector('button');
    if (!button) { return; }
    button.addEventListener('click', function () {
      if (state.col === c) { state.desc = !state.desc; }
      else { state.col = c; state.desc = h.getAttribute('data-kind') === 'num' && c > 0; }
      render();
    });
  });
  var timer = null;
  input.addEventListener('input', function () {
    clearTimeout(timer);
    timer = setTimeout(function () { state.q = input.value; render(); }, 120);
  });
  location.hash.replace(/^#/, '').split('&').forEach(function (pair) {
    var at = pair.indexOf('=');
    if (at < 0) { return; }
    var name = pair.slice(0, at), value = decodeURIComponent(pair.slice(at + 1));
    if (name === 'sort') {
      heads.forEach(function (h, c) { if (h.getAttribute('data-key') === value) { state.col = c; } });
    } else if (name === 'dir') { state.desc = value === 'desc'; }
    else if (name === 'q') { state.q = value; input.value = value; }
  });
  render();
  table.setAttribute('data-ready', 'true');
}());"#;
