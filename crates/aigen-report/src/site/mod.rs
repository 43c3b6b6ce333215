//! Writing the site: read the split, the predictions and the graphs, score the predictions, and
//! write `index.html`, one page per item under `items/`, the shared map layers under `maps/`,
//! the copied frontal views under `views/` and, for a run directory, `training.html`.
//!
//! The pages follow the reference grouping of the metrics (metrics-protocol.md): one item per
//! reference key, drawn with the path of the first episode of that key (episodes grouped under
//! one `path_id` share their path).

mod index;
mod item;
mod training;

use crate::check;
use crate::curves::load_run_log;
use crate::error::{ReportError, Result};
use crate::html::{open_page, slug, STYLE};
use crate::map::{graph_layer, MapFrame};
use aigen_data::annotations::{load_episodes, Episode, Grouping};
use aigen_data::objects::ObjectTable;
use aigen_data::prompt::{load_prompts_jsonl, PromptExplanation};
use aigen_data::trajectory::{trajectory_views, TrajectoryViews};
use aigen_data::GraphSet;
use aigen_metrics::evaluate::{evaluate_full, MeteorOptions, Options, Outcome, Report, Score};
use aigen_metrics::protocol::{load_candidates, load_references, match_sets};
use aigen_metrics::text::{TextInputs, TextOptions};
use index::{IndexPage, IndexRow};
use item::ItemPage;
use serde_json::Value;
use std::collections::{BTreeMap, HashMap, HashSet};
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
    let episodes = load_episodes(&config.split)?;
    // The text measures: paths from the split's records, object names from the table.
    let text = TextInputs {
        episodes: episodes.first().map(|ep| {
            let grouping = config
                .grouping
                .unwrap_or_else(|| ep.dataset.default_grouping());
            (episodes.as_slice(), grouping)
        }),
        objects: config.objects.as_ref(),
        options: TextOptions::default(),
    };
    let report = evaluate_full(
        &set,
        &config.evaluation,
        &MeteorOptions::default(),
        None,
        &text,
    )
    .map_err(|message| ReportError::field(&config.split, "text measures", "records", message))?;
    let metrics = Metrics::new(&report);
    let scores = discriminator_scores(config, &cands, &set)?;
    let has_scores = scores.iter().any(Option::is_some);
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
    let site = Site {
        has_run: run.is_some(),
    };
    let items = Items {
        config,
        set: &set,
        metrics: &metrics,
        scores: &scores,
        episodes: &episodes,
        episode_of: &episode_of,
        prompts: prompts.as_ref(),
        files: item_files(&set.keys),
        ranks: cider_ranks(&metrics),
    };
    let mut written = Written::new(&config.connectivity);
    let rows = items.write(&site, out, &mut written)?;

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
        images_copied: written.copied.len(),
        steps_without_image: written.steps_without_image,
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
        maps: written.maps.len(),
        images_copied: written.copied.len(),
        steps_without_image: written.steps_without_image,
        charts,
    })
}

/// The predictions file's optional discriminator `score` of each matched item.
fn discriminator_scores(
    config: &ReportConfig,
    cands: &aigen_metrics::protocol::Candidates,
    set: &aigen_metrics::protocol::MatchedSet,
) -> Result<Vec<Option<f64>>> {
    let scores_by_id = load_scores(&config.predictions)?;
    let mut score_of: HashMap<&str, f64> = HashMap::new();
    for (key, original, _) in &cands.entries {
        if let Some(s) = scores_by_id.get(original) {
            score_of.insert(key.as_str(), *s);
        }
    }
    Ok(set
        .keys
        .iter()
        .map(|k| score_of.get(k.as_str()).copied())
        .collect())
}

/// Page file names, unique even when two ids differ only in characters `slug` replaces.
fn item_files(keys: &[String]) -> Vec<String> {
    let mut used: HashSet<String> = HashSet::new();
    keys.iter()
        .enumerate()
        .map(|(i, k)| {
            let mut name = slug(k);
            if !used.insert(name.clone()) {
                name = format!("{name}-{i}");
                used.insert(name.clone());
            }
            format!("{name}.html")
        })
        .collect()
}

/// CIDEr-D rank of each item (1 = best), for the item pages.
fn cider_ranks(metrics: &Metrics) -> Option<Vec<usize>> {
    metrics.get(Score::Cider.key()).map(|c| {
        let mut order: Vec<usize> = (0..c.len()).collect();
        order.sort_by(|&a, &b| c[b].total_cmp(&c[a]).then(a.cmp(&b)));
        let mut rank = vec![0; c.len()];
        for (r, &i) in order.iter().enumerate() {
            rank[i] = r + 1;
        }
        rank
    })
}

/// What writing the item pages accumulates: graphs read, map layers and views written.
struct Written {
    graphs: GraphSet,
    maps: HashMap<(String, Vec<usize>), (String, MapFrame)>,
    copied: HashSet<PathBuf>,
    steps_without_image: usize,
}

impl Written {
    fn new(connectivity: &Path) -> Self {
        Written {
            graphs: GraphSet::new(connectivity),
            maps: HashMap::new(),
            copied: HashSet::new(),
            steps_without_image: 0,
        }
    }
}

/// Everything the item pages are made from.
struct Items<'a> {
    config: &'a ReportConfig,
    set: &'a aigen_metrics::protocol::MatchedSet,
    metrics: &'a Metrics<'a>,
    scores: &'a [Option<f64>],
    episodes: &'a [Episode],
    episode_of: &'a HashMap<String, usize>,
    prompts: Option<&'a BTreeMap<String, PromptExplanation>>,
    files: Vec<String>,
    ranks: Option<Vec<usize>>,
}

impl<'a> Items<'a> {
    /// Writes every item's page (and the map layers and views they use); the index's rows.
    fn write(&'a self, site: &Site, out: &Path, w: &mut Written) -> Result<Vec<IndexRow<'a>>> {
        let (config, set) = (self.config, self.set);
        let mut rows: Vec<IndexRow> = Vec::with_capacity(set.keys.len());
        for (i, key) in set.keys.iter().enumerate() {
            let Some(&e) = self.episode_of.get(key) else {
                return Err(ReportError::field(
                    &config.split,
                    format!("item `{key}`"),
                    "<item>",
                    "references without an episode (the split and the grouping disagree)",
                ));
            };
            let ep = &self.episodes[e];
            let context = format!("{}: item `{key}`", config.split.display());
            let graph = w.graphs.get(&ep.scan, &context)?;
            let nodes = graph.resolve(&ep.path, &context)?;
            let views = trajectory_views(graph, &ep.path, ep.heading_rad, &context)?;
            let mut levels: Vec<usize> = nodes.iter().map(|&n| graph.nodes()[n].level).collect();
            levels.sort_unstable();
            levels.dedup();
            let map_key = (ep.scan.0.clone(), levels.clone());
            if !w.maps.contains_key(&map_key) {
                let frame = MapFrame::new(graph, &levels);
                let level_tag: Vec<String> = levels.iter().map(usize::to_string).collect();
                let name = format!("{}_L{}.svg", slug(&ep.scan.0), level_tag.join("-"));
                write_file(&out.join("maps").join(&name), &graph_layer(graph, &frame))?;
                w.maps.insert(map_key.clone(), (name, frame));
            }
            let (map_name, frame) = &w.maps[&map_key];
            let images = match &config.images {
                Some(dir) => Some(copy_views(
                    dir,
                    out,
                    ep,
                    &views,
                    &mut w.copied,
                    &mut w.steps_without_image,
                )?),
                None => None,
            };
            let files = &self.files;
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
                scores: self
                    .metrics
                    .available
                    .iter()
                    .map(|(k, per, corpus)| (*k, per[i], *corpus))
                    .collect(),
                discriminator: self.scores[i],
                cider_rank: self.ranks.as_ref().map(|r| (r[i], set.keys.len())),
                objects: config.objects.as_ref(),
                prompt: self.prompts.and_then(|m| m.get(&ep.item_id)),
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
        Ok(rows)
    }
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

/// What every page of the site shares: its navigation.
struct Site {
    has_run: bool,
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
}
