//! The report end to end: sites written for the demo world are valid and complete, frontal
//! views are copied, training curves drawn, bad input named; headless Chromium renders the
//! index (its script sorts and filters) and an item page (map and instructions); a real-data
//! page uses the sample views of `$AIGEN_DATA` (skipped loudly without it).

use aigen_data::annotations::{load_episodes, Episode};
use aigen_data::demo::{DemoConfig, DemoWorld};
use aigen_data::objects::ObjectTable;
use aigen_data::trajectory::trajectory_views;
use aigen_data::GraphSet;
use aigen_metrics::evaluate::{Metric, Options};
use aigen_report::{check_report, write_report, ReportConfig, Summary};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn small_world(dir: &Path) -> PathBuf {
    let data = dir.join("data");
    DemoWorld::generate(DemoConfig {
        seed: 11,
        train_buildings: 3,
        unseen_buildings: 1,
        train_episodes_per_building: 2,
        val_episodes_per_building: 8,
    })
    .write(&data)
    .unwrap();
    data
}

/// Predictions for every episode of a REVERIE split: an exact human instruction, a shortened
/// one, or another item's, so per-item scores differ; a discriminator score per record.
fn predictions(split: &Path, out: &Path, scores: bool) -> Vec<Episode> {
    let episodes = load_episodes(split).unwrap();
    let n = episodes.len();
    let records: Vec<Value> = episodes
        .iter()
        .enumerate()
        .map(|(i, ep)| {
            let text = match i % 3 {
                0 => ep.instructions[0].clone(),
                1 => ep.instructions[0]
                    .split_whitespace()
                    .step_by(2)
                    .collect::<Vec<_>>()
                    .join(" "),
                _ => episodes[(i + 1) % n].instructions[0].clone(),
            };
            let mut r = json!({"id": ep.item_id, "instruction": text});
            if scores {
                r["score"] = json!(((i * 37) % 100) as f64 / 100.0);
            }
            r
        })
        .collect();
    std::fs::write(out, serde_json::to_string(&records).unwrap()).unwrap();
    episodes
}

fn config(data: &Path, split: &Path, preds: &Path) -> ReportConfig {
    ReportConfig {
        split: split.to_path_buf(),
        predictions: preds.to_path_buf(),
        grouping: None,
        connectivity: data.join("Matterport3D/connectivity"),
        objects: Some(ObjectTable::load_reverie_merged(&data.join("REVERIE/BBoxes.json")).unwrap()),
        images: None,
        run: None,
        evaluation: Options {
            metrics: vec![Metric::Bleu, Metric::RougeL, Metric::CiderD],
            ..Options::default()
        },
        title: Some("Demo <report> & test".into()),
        prompts: None,
        provenance: None,
    }
}

fn assert_valid(site: &Path) {
    let check = check_report(site).unwrap();
    let problems: Vec<String> = check.problems.iter().map(|p| p.to_string()).collect();
    assert!(
        problems.is_empty(),
        "{} problems: {problems:#?}",
        problems.len()
    );
    assert!(check.pages > 1 && check.local_references > 0);
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// What `esc` does to instruction text, to find it in a page.
fn escaped(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&#39;")
        .replace(['\r', '\n'], " ")
}

#[test]
fn demo_site_is_valid_and_complete() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_world(dir.path());
    let split = data.join("REVERIE/REVERIE_val_seen.json");
    let preds = dir.path().join("preds.json");
    let episodes = predictions(&split, &preds, true);
    let site = dir.path().join("site");
    let summary = write_report(&config(&data, &split, &preds), &site).unwrap();
    assert_eq!(summary.items, episodes.len());
    assert_eq!(summary.pages, episodes.len() + 1);
    // At most one layer per scan and set of levels (3 buildings of at most 3 levels).
    assert!(summary.maps >= 3 && summary.maps <= 3 * 6, "{summary:?}");
    assert_eq!((summary.images_copied, summary.charts), (0, 0));
    assert_valid(&site);

    let index = read(&site.join("index.html"));
    assert!(index.contains("<title>Demo &lt;report&gt; &amp; test</title>"));
    for label in [
        "CIDEr-D",
        "BLEU-4",
        "ROUGE-L",
        "discriminator score (mean)",
        "Div-1",
    ] {
        assert!(index.contains(label), "index lacks {label}");
    }
    assert!(index.contains("unavailable") || !index.contains("METEOR"));
    assert_eq!(
        index.matches("<tr><td class=\"n\" data-v=").count(),
        episodes.len()
    );
    assert!(index.contains("data-key=\"score\""));

    // Item 0 generated the human instruction exactly: its CIDEr-D is among the best.
    let ep = &episodes[0];
    let page = read(&site.join(format!("items/{}.html", ep.item_id)));
    assert!(page.contains("<svg class=\"map\""));
    assert!(page.contains("id=\"route\""), "no route drawn");
    assert!(page.contains("id=\"start\"") && page.contains("id=\"goal\""));
    assert!(page.contains("<image href=\"../maps/"));
    for text in &ep.instructions {
        assert!(
            page.contains(&escaped(text.trim())),
            "human instruction missing"
        );
    }
    assert!(page.contains(&format!(
        "<blockquote class=\"generated\" id=\"generated\" aria-labelledby=\"gen-h\"><p>{}</p>",
        escaped(&ep.instructions[0])
    )));
    assert!(page.contains("<strong id=\"discriminator\">0.0000</strong>"));
    assert!(page.contains("(target)"), "target object not marked");
    assert_eq!(
        page.matches("<tr><th scope=\"row\" class=\"n\">").count(),
        ep.path.len(),
        "one row per step"
    );
    // One arrow per move long enough to carry one; the demo's moves all are.
    let arrows = page.split("class=\"arrows\"").nth(1).unwrap();
    let arrows = &arrows[..arrows.find("</g>").unwrap()];
    assert_eq!(arrows.matches("<polygon").count(), ep.path.len() - 1);
    // The shared map layer is a standalone SVG with every node on the path's levels.
    let layer = page.split("<image href=\"../").nth(1).unwrap();
    let layer = &layer[..layer.find('"').unwrap()];
    let svg = read(&site.join(layer));
    assert!(svg.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\""));
    assert!(svg.matches("<circle").count() >= ep.path.len());

    // A rerun replaces the earlier site; a directory with other files is refused.
    let again = write_report(&config(&data, &split, &preds), &site).unwrap();
    assert_eq!(again, summary);
    let foreign = dir.path().join("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "mine").unwrap();
    let e = write_report(&config(&data, &split, &preds), &foreign)
        .unwrap_err()
        .to_string();
    assert!(e.contains("refusing"), "{e}");
    assert_eq!(read(&foreign.join("notes.txt")), "mine");
}

/// The generation job's provenance appears on the index, escaped like everything else.
#[test]
fn provenance_of_the_generation_job_is_shown() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_world(dir.path());
    let split = data.join("REVERIE/REVERIE_val_seen.json");
    let preds = dir.path().join("preds.json");
    predictions(&split, &preds, true);
    let prov = dir.path().join("gen.provenance.json");
    std::fs::write(
        &prov,
        r#"{"aigen_version":"0.1.0","model":"runs/<b>x</b>/best","model_weights_sha256":"ab","setting":"known_goal","input":"paths.jsonl","input_sha256":"cd","decoding":"greedy","seed":3,"score":false,"candidates":1,"min_score":null,"chunk_size":256,"dtype":"bf16","empty_instructions":0}"#,
    )
    .unwrap();
    let mut cfg = config(&data, &split, &preds);
    cfg.provenance = Some(aigen_data::provenance::Provenance::read(&prov).unwrap());
    let site = dir.path().join("site");
    write_report(&cfg, &site).unwrap();
    assert_valid(&site);
    let index = read(&site.join("index.html"));
    assert!(index.contains("id=\"provenance\""));
    assert!(
        index.contains("runs/&lt;b&gt;x&lt;/b&gt;/best"),
        "unescaped model path"
    );
    assert!(
        index.contains("<dt>dtype</dt><dd>bf16</dd>") && index.contains("<dt>seed</dt><dd>3</dd>")
    );
    assert!(
        !index.contains("<dt>min_score</dt>"),
        "absent fields are left out"
    );
    // A damaged provenance file is an error naming it.
    std::fs::write(&prov, r#"{"model": 3}"#).unwrap();
    let e = aigen_data::provenance::Provenance::read(&prov)
        .unwrap_err()
        .to_string();
    assert!(e.contains("gen.provenance.json"), "{e}");
}

#[test]
fn r2r_split_without_scores_or_objects() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_world(dir.path());
    let split = data.join("R2R/R2R_val_unseen.json");
    let episodes = load_episodes(&split).unwrap();
    // R2R predictions keyed by instruction id `<path_id>_<k>`, in the `{id: text}` form.
    let preds: serde_json::Map<String, Value> = episodes
        .iter()
        .map(|e| (e.instr_ids[1].0.clone(), json!(e.instructions[1])))
        .collect();
    let preds_path = dir.path().join("preds.json");
    std::fs::write(&preds_path, Value::Object(preds).to_string()).unwrap();
    let mut cfg = config(&data, &split, &preds_path);
    cfg.objects = None;
    cfg.title = None;
    let site = dir.path().join("site");
    let summary = write_report(&cfg, &site).unwrap();
    assert_eq!(summary.items, episodes.len());
    assert_valid(&site);
    let index = read(&site.join("index.html"));
    assert!(index.contains("<title>preds.json on R2R_val_unseen.json</title>"));
    assert!(
        !index.contains("data-key=\"score\""),
        "no score column without scores"
    );
    let page = read(&site.join(format!("items/{}.html", episodes[0].item_id)));
    assert!(page.contains("No object boxes were given"));
    assert!(!page.contains("id=\"discriminator\""));
}

/// The index shows the text block: the model's row beside the human one, and the phrases a
/// one-template speaker over-produces.
#[test]
fn text_block_shows_model_and_human_rows_and_over_produced_phrases() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_world(dir.path());
    let split = data.join("REVERIE/REVERIE_val_seen.json");
    let episodes = load_episodes(&split).unwrap();
    assert!(episodes.len() >= 10, "{} episodes", episodes.len());
    let records: Vec<Value> = episodes
        .iter()
        .map(
            |ep| json!({"id": ep.item_id, "instruction": "Walk to the purple zebra lamp and wait"}),
        )
        .collect();
    let preds = dir.path().join("preds.json");
    std::fs::write(&preds, serde_json::to_string(&records).unwrap()).unwrap();
    let site = dir.path().join("site");
    write_report(&config(&data, &split, &preds), &site).unwrap();
    assert_valid(&site);
    let index = read(&site.join("index.html"));
    let block = index
        .split("<table id=\"text\">")
        .nth(1)
        .expect("no text table");
    let block = &block[..block.find("</table>").unwrap()];
    assert!(block.contains("<th scope=\"col\" class=\"n\">model</th>"));
    assert!(block.contains("<th scope=\"col\" class=\"n\">human</th>"));
    // One string for every item: 1/n distinct, the top-20 share and the opening all 1.
    let distinct = format!("{:.4}", 1.0 / episodes.len() as f64);
    assert!(
        block.contains(&format!(
            "distinct outputs per item</th><td class=\"n\">{distinct}</td>"
        )),
        "{block}"
    );
    assert!(block.contains("top-20 outputs&#39; share</th><td class=\"n\">1.0000</td>"));
    assert!(block.contains("over-produced 4-token phrases</th><td class=\"n\">1.0000</td>"));
    assert!(index.contains("Known words: English words and the object table&#39;s names"));
    let phrases = index
        .split("<table id=\"over-produced\">")
        .nth(1)
        .expect("no phrases");
    assert!(
        phrases.contains("<th scope=\"row\">walk to the purple</th>"),
        "{phrases}"
    );
    assert!(phrases.contains("purple zebra lamp and"));
}

#[test]
fn frontal_views_are_copied_into_the_site() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_world(dir.path());
    let split = data.join("REVERIE/REVERIE_val_unseen.json");
    let preds = dir.path().join("preds.json");
    let episodes = predictions(&split, &preds, false);
    // Views for the first item's steps only, with distinct bytes per file.
    let images = dir.path().join("views");
    let mut graphs = GraphSet::new(data.join("Matterport3D/connectivity"));
    let ep = &episodes[0];
    let graph = graphs.get(&ep.scan, "test").unwrap();
    let views = trajectory_views(graph, &ep.path, ep.heading_rad, "test").unwrap();
    let mut expected = Vec::new();
    for s in &views.steps {
        let rel = format!("{}/{}_rgb/{}.jpg", ep.scan, s.viewpoint, s.view_index);
        let p = images.join(&rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        let bytes = format!("fake jpeg of {rel}");
        std::fs::write(&p, &bytes).unwrap();
        expected.push((rel, bytes));
    }
    // A view of another index at the same viewpoint must not be copied.
    let s0 = &views.steps[0];
    let unused = images.join(format!(
        "{}/{}_rgb/{}.jpg",
        ep.scan,
        s0.viewpoint,
        (s0.view_index + 1) % 36
    ));
    std::fs::write(&unused, "unused").unwrap();

    let mut cfg = config(&data, &split, &preds);
    cfg.images = Some(images.clone());
    let site = dir.path().join("site");
    let summary: Summary = write_report(&cfg, &site).unwrap();
    assert_eq!(summary.images_copied, expected.len());
    let total_steps: usize = episodes.iter().map(|e| e.path.len()).sum();
    // Other items may pass the same viewpoints facing the same way; the rest have no image.
    assert!(summary.steps_without_image <= total_steps - expected.len());
    assert!(summary.steps_without_image > 0);
    for (rel, bytes) in &expected {
        let copy = site.join("views").join(rel);
        assert_eq!(read(&copy), *bytes, "{rel}");
        assert!(!copy.is_symlink());
    }
    let copied_files = walk(&site.join("views"));
    assert_eq!(copied_files, expected.len());
    let page = read(&site.join(format!("items/{}.html", ep.item_id)));
    for (k, (rel, _)) in expected.iter().enumerate() {
        assert!(
            page.contains(&format!("<img src=\"../views/{rel}\"")),
            "{rel}"
        );
        assert!(page.contains(&format!("alt=\"Step {}: frontal view", k + 1)));
    }
    assert_valid(&site);
    let other = read(&site.join(format!("items/{}.html", episodes[1].item_id)));
    assert!(other.contains("frontal view</th>") && other.contains("no image"));
}

fn walk(dir: &Path) -> usize {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p)
            } else {
                1
            }
        })
        .sum()
}

fn write_run(dir: &Path) -> PathBuf {
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    let mut log = String::new();
    for step in 0..300 {
        let s = step as f64;
        let line = if step < 150 {
            json!({"step": step, "stage": "mle", "loss": 4.0 / (1.0 + s / 20.0), "lr": 1e-4})
        } else {
            json!({"step": step, "stage": "adversarial", "loss": 1.5 - s / 1000.0,
                   "d_real": 0.7 + 0.1 * (s / 7.0).sin(), "d_fake": 0.3, "g_loss": 0.9,
                   "d_loss": 1.2, "custom": {"temperature": 1.0 - s / 600.0}, "note": "text is ignored"})
        };
        log.push_str(&line.to_string());
        log.push('\n');
        if step % 50 == 49 {
            log.push_str(
                &json!({"step": step, "stage": "val", "val_CIDEr": s / 300.0}).to_string(),
            );
            log.push('\n');
        }
    }
    std::fs::write(run.join("log.jsonl"), log).unwrap();
    run
}

#[test]
fn training_curves_from_a_run_directory() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_world(dir.path());
    let split = data.join("REVERIE/REVERIE_val_seen.json");
    let preds = dir.path().join("preds.json");
    predictions(&split, &preds, true);
    let mut cfg = config(&data, &split, &preds);
    cfg.run = Some(write_run(dir.path()));
    let site = dir.path().join("site");
    let summary = write_report(&cfg, &site).unwrap();
    // loss, lr, d_real, d_fake, g_loss, d_loss, custom.temperature, val_CIDEr.
    assert_eq!(summary.charts, 8);
    assert_valid(&site);
    let page = read(&site.join("training.html"));
    assert_eq!(page.matches("<svg class=\"chart\"").count(), 8);
    for field in ["loss", "d_real", "val_CIDEr", "custom.temperature"] {
        assert!(page.contains(&format!(">{field}</h2>")), "{field}");
    }
    // `loss` has one line per stage it appears in.
    let loss = page.split(">loss</h2>").nth(1).unwrap();
    let loss = &loss[..loss.find("</section>").unwrap()];
    assert_eq!(loss.matches("<polyline class=\"series\"").count(), 2);
    assert!(loss.contains("<th scope=\"row\">") && loss.contains(" mle</th>"));
    assert!(read(&site.join("index.html")).contains("href=\"training.html\""));

    // A bad log line is named.
    std::fs::write(
        cfg.run.as_ref().unwrap().join("log.jsonl"),
        "{\"step\": 0, \"loss\": 1}\n{\"stage\": \"mle\", \"loss\": 2}\n",
    )
    .unwrap();
    let e = write_report(&cfg, &site).unwrap_err().to_string();
    assert!(
        e.contains("log.jsonl") && e.contains("line 2") && e.contains("`step`"),
        "{e}"
    );
}

#[test]
fn bad_predictions_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_world(dir.path());
    let split = data.join("REVERIE/REVERIE_val_seen.json");
    let preds = dir.path().join("preds.json");
    let episodes = predictions(&split, &preds, true);
    let mut records: Vec<Value> = serde_json::from_str(&read(&preds)).unwrap();
    records[2]["score"] = json!("high");
    std::fs::write(&preds, Value::Array(records.clone()).to_string()).unwrap();
    let site = dir.path().join("site");
    let e = write_report(&config(&data, &split, &preds), &site)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("preds.json") && e.contains("`score`") && e.contains(&episodes[2].item_id),
        "{e}"
    );
    // A missing item is the metrics protocol's error.
    records[2]["score"] = json!(0.5);
    records.remove(0);
    std::fs::write(&preds, Value::Array(records).to_string()).unwrap();
    let e = write_report(&config(&data, &split, &preds), &site)
        .unwrap_err()
        .to_string();
    assert!(e.contains(&episodes[0].item_id), "{e}");
}

/// Generation time for 5,000 demo items (printed; bounded generously so the test can fail).
#[test]
fn five_thousand_items() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    DemoWorld::generate(DemoConfig {
        seed: 5,
        train_buildings: 6,
        unseen_buildings: 2,
        train_episodes_per_building: 1,
        val_episodes_per_building: 840,
    })
    .write(&data)
    .unwrap();
    let full = data.join("REVERIE/REVERIE_val_seen.json");
    let mut records: Vec<Value> = serde_json::from_str(&read(&full)).unwrap();
    assert!(records.len() >= 5000, "{}", records.len());
    records.truncate(5000);
    let split = dir.path().join("REVERIE_5000.json");
    std::fs::write(&split, Value::Array(records).to_string()).unwrap();
    let preds = dir.path().join("preds.json");
    predictions(&split, &preds, true);
    let site = dir.path().join("site");
    let started = Instant::now();
    let summary = write_report(&config(&data, &split, &preds), &site).unwrap();
    let elapsed = started.elapsed();
    assert_eq!(summary.items, 5000);
    let bytes = dir_bytes(&site);
    eprintln!(
        "report of 5000 items: {:.2} s, {} pages, {} maps, {:.1} MB",
        elapsed.as_secs_f64(),
        summary.pages,
        summary.maps,
        bytes as f64 / 1e6
    );
    assert!(elapsed < Duration::from_secs(120), "{elapsed:?}");
    let started = Instant::now();
    assert_valid(&site);
    eprintln!(
        "site check of 5000 items: {:.2} s",
        started.elapsed().as_secs_f64()
    );
    if let Some(chromium) = chromium() {
        // The browser must load and sort the 5000-row index.
        let dom = dump_dom(&chromium, &site.join("index.html"), "#sort=CIDEr&dir=desc");
        assert!(
            dom.contains("Showing 5000 of 5000 items"),
            "script did not run"
        );
    }
}

fn dir_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            if p.is_dir() {
                dir_bytes(&p)
            } else {
                p.metadata().unwrap().len()
            }
        })
        .sum()
}

// ----- headless Chromium ---------------------------------------------------------------------

const CHROMIUM: &str = "/usr/bin/chromium";

fn chromium() -> Option<PathBuf> {
    let p = PathBuf::from(CHROMIUM);
    if p.is_file() {
        Some(p)
    } else {
        eprintln!(
            "SKIPPED: {CHROMIUM} is absent (apt-get install chromium); the browser checks did not run"
        );
        None
    }
}

/// Runs Chromium headless with a fresh profile and no network services, killing it after 90 s.
fn run_chromium(chromium: &Path, args: &[String]) -> std::process::Output {
    let profile = tempfile::tempdir().unwrap();
    let mut child = Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            "--hide-scrollbars",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start chromium");
    // Drain the pipes while waiting: a DOM larger than the pipe buffer would block Chromium.
    let drain = |mut r: Box<dyn std::io::Read + Send>| {
        std::thread::spawn(move || {
            let mut buf = Vec::new();
            let _ = r.read_to_end(&mut buf);
            buf
        })
    };
    let stdout = drain(Box::new(child.stdout.take().unwrap()));
    let stderr = drain(Box::new(child.stderr.take().unwrap()));
    let deadline = Instant::now() + Duration::from_secs(90);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("chromium did not finish in 90 s: {args:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    std::process::Output {
        status,
        stdout: stdout.join().unwrap(),
        stderr: stderr.join().unwrap(),
    }
}

fn url(page: &Path, fragment: &str) -> String {
    format!(
        "file://{}{fragment}",
        page.canonicalize().unwrap().display()
    )
}

fn dump_dom(chromium: &Path, page: &Path, fragment: &str) -> String {
    let out = run_chromium(chromium, &["--dump-dom".to_string(), url(page, fragment)]);
    let dom = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        dom.contains("</html>"),
        "no DOM from chromium for {}: {}",
        page.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    dom
}

fn screenshot(chromium: &Path, page: &Path, png: &Path, height: u32) {
    let _ = std::fs::remove_file(png);
    let out = run_chromium(
        chromium,
        &[
            format!("--screenshot={}", png.display()),
            format!("--window-size=1280,{height}"),
            url(page, ""),
        ],
    );
    let size = png.metadata().map(|m| m.len()).unwrap_or(0);
    assert!(
        size > 10_000,
        "screenshot {} is {size} bytes: {}",
        png.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("screenshot: {}", png.display());
}

fn screenshot_dir() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("report-screenshots");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The numbers in one column of the rendered items table, in row order.
fn column(dom: &str, key: &str) -> Vec<f64> {
    let head = &dom[dom.find("<table id=\"items\"").unwrap()..];
    let header = &head[..head.find("</thead>").unwrap()];
    let col = header
        .split("<th ")
        .skip(1)
        .position(|h| h.contains(&format!("data-key=\"{key}\"")))
        .unwrap();
    let body = &head[head.find("<tbody>").unwrap()..head.find("</tbody>").unwrap()];
    body.split("<tr")
        .skip(1)
        .filter(|r| !r.starts_with(" hidden"))
        .map(|r| {
            let cell = r.split("<td").nth(col + 1).unwrap();
            let v = cell.split("data-v=\"").nth(1).unwrap();
            v[..v.find('"').unwrap()].parse().unwrap()
        })
        .collect()
}

#[test]
fn browser_renders_index_and_item_page() {
    let Some(chromium) = chromium() else { return };
    let dir = tempfile::tempdir().unwrap();
    let data = small_world(dir.path());
    let split = data.join("REVERIE/REVERIE_val_seen.json");
    let preds = dir.path().join("preds.json");
    let episodes = predictions(&split, &preds, true);
    let mut cfg = config(&data, &split, &preds);
    cfg.run = Some(write_run(dir.path()));
    let site = dir.path().join("site");
    write_report(&cfg, &site).unwrap();
    let n = episodes.len();

    // The script ran: the status line is its text, and sorting by the fragment works.
    let dom = dump_dom(&chromium, &site.join("index.html"), "#sort=CIDEr&dir=desc");
    assert!(dom.contains("data-ready=\"true\""), "script did not finish");
    assert!(dom.contains(&format!("Showing {n} of {n} items")));
    assert!(dom.contains("aria-sort=\"descending\""));
    let cider = column(&dom, "CIDEr");
    assert_eq!(cider.len(), n);
    assert!(cider.windows(2).all(|w| w[0] >= w[1]), "{cider:?}");
    assert!(cider[0] > cider[n - 1]);
    let dom = dump_dom(&chromium, &site.join("index.html"), "#sort=score&dir=asc");
    let score = column(&dom, "score");
    assert!(score.windows(2).all(|w| w[0] <= w[1]), "{score:?}");
    // Filtering keeps the rows with every word: one item id.
    let wanted = &episodes[3].item_id;
    let dom = dump_dom(&chromium, &site.join("index.html"), &format!("#q={wanted}"));
    assert!(
        dom.contains(&format!("Showing 1 of {n} items")),
        "filter by {wanted}"
    );

    // The item page: the map with the route, and the instructions, in the rendered DOM.
    let ep = &episodes[0];
    let item = site.join(format!("items/{}.html", ep.item_id));
    let dom = dump_dom(&chromium, &item, "");
    assert!(dom.contains("<svg class=\"map\""));
    assert!(dom.contains("id=\"route\""));
    assert!(dom.contains("id=\"generated\""));
    for text in &ep.instructions {
        assert!(
            dom.contains(&escaped(text.trim())),
            "instruction not rendered"
        );
    }

    let shots = screenshot_dir();
    screenshot(
        &chromium,
        &site.join("index.html"),
        &shots.join("index.png"),
        900,
    );
    screenshot(&chromium, &item, &shots.join("item.png"), 900);
    screenshot(&chromium, &item, &shots.join("item-full.png"), 2200);
    screenshot(
        &chromium,
        &site.join("training.html"),
        &shots.join("training.png"),
        900,
    );
}

#[test]
fn real_data_page_with_sample_views() {
    let Some(root) = aigen_testutil::real_data("real-data report page with the sample views")
    else {
        return;
    };
    let sample_vp = "10c252c90fa24ef3b698c6f54d984c5c";
    let dir = tempfile::tempdir().unwrap();
    let all: Vec<Value> =
        serde_json::from_str(&read(&root.join("REVERIE/REVERIE_val_seen.json"))).unwrap();
    let records: Vec<Value> = all
        .into_iter()
        .filter(|r| r["path"].as_array().unwrap().iter().any(|v| v == sample_vp))
        .collect();
    assert!(
        records.len() >= 2,
        "{} records pass the sample viewpoint",
        records.len()
    );
    let split = dir.path().join("REVERIE_val_seen_sample.json");
    std::fs::write(&split, Value::Array(records.clone()).to_string()).unwrap();
    // The "generated" instruction of each item is another item's human one.
    let preds: Vec<Value> = records
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let other = &records[(i + 1) % records.len()];
            json!({"id": r["id"], "instruction": other["instructions"][0], "score": 0.5 + i as f64 / 10.0})
        })
        .collect();
    let preds_path = dir.path().join("preds.json");
    std::fs::write(&preds_path, Value::Array(preds).to_string()).unwrap();
    let cfg = ReportConfig {
        split: split.clone(),
        predictions: preds_path,
        grouping: None,
        connectivity: root.join("Matterport3D/connectivity"),
        objects: Some(ObjectTable::load_reverie_merged(&root.join("REVERIE/BBoxes.json")).unwrap()),
        images: Some(root.join("Matterport3D/view_images_sample")),
        run: None,
        evaluation: Options {
            metrics: vec![Metric::Bleu, Metric::RougeL, Metric::CiderD],
            ..Options::default()
        },
        title: Some("REVERIE val_seen items through the sample viewpoint".into()),
        prompts: None,
        provenance: None,
    };
    let site = dir.path().join("site");
    let summary = write_report(&cfg, &site).unwrap();
    assert_eq!(summary.items, records.len());
    assert!(summary.images_copied >= 1, "{summary:?}");
    assert_valid(&site);
    let id = records[0]["id"].as_str().unwrap();
    let item = site.join(format!("items/{id}.html"));
    let page = read(&item);
    assert!(page.contains(&format!("<img src=\"../views/17DRP5sb8fy/{sample_vp}_rgb/")));
    assert!(page.contains("id=\"route\""));
    let copied = walk(&site.join("views"));
    assert_eq!(copied, summary.images_copied);
    if let Some(chromium) = chromium() {
        let dom = dump_dom(&chromium, &item, "");
        assert!(dom.contains("id=\"route\"") && dom.contains(sample_vp));
        let shots = screenshot_dir();
        screenshot(&chromium, &item, &shots.join("real-item.png"), 2600);
    }
}
