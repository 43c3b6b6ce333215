//! The index page: the corpus's metrics and the table of items, one small renderer per section
//! over the [`IndexPage`] view model.

use super::{file_name, metric_label, Metrics, ReportConfig, Site, INDEX_METRICS};
use crate::html::{close_page, esc};
use aigen_metrics::evaluate::{Outcome, Report, Score};
use aigen_metrics::text::TextRow;
use std::fmt::Write;

/// One row of the items table.
pub(super) struct IndexRow<'a> {
    pub key: &'a str,
    pub file: &'a str,
    pub scan: &'a str,
    pub length_m: f64,
    pub generated: &'a str,
}

pub(super) struct IndexPage<'a> {
    pub title: &'a str,
    pub config: &'a ReportConfig,
    pub report: &'a Report,
    pub metrics: &'a Metrics<'a>,
    pub rows: &'a [IndexRow<'a>],
    pub scores: Option<&'a [Option<f64>]>,
    pub scans: usize,
    pub images_copied: usize,
    pub steps_without_image: usize,
}

impl Site {
    pub(super) fn index_page(&self, page: &IndexPage) -> String {
        let mut out = String::with_capacity(400 * page.rows.len() + 8192);
        self.open(&mut out, page.title, "");
        for section in [facts, corpus, diversity, text, items] {
            section(&mut out, page);
        }
        close_page(&mut out, Some(INDEX_JS));
        out
    }
}

/// The title, the facts of the input and how the instructions were made.
fn facts(out: &mut String, page: &IndexPage) {
    let n = page.rows.len();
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
}

/// The corpus metrics, each with what computed it.
fn corpus(out: &mut String, page: &IndexPage) {
    let n = page.rows.len();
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
}

/// The diversity of the generated instructions.
fn diversity(out: &mut String, page: &IndexPage) {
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
}

/// How many over-produced phrases the index lists (the JSON of `aigen eval` has all).
const PHRASES_SHOWN: usize = 20;

/// The text measures, the model's beside the human row, and the phrases the model
/// over-produces.
fn text(out: &mut String, page: &IndexPage) {
    let t = &page.report.text;
    let (m, h, o) = (&t.model, &t.human, &t.options);
    let words = if t.object_names {
        "English words and the object table's names"
    } else {
        "English words only (no object table)"
    };
    let _ = write!(
        out,
        "<section aria-labelledby=\"text-h\">\n<h2 id=\"text-h\">Text</h2>\n\
         <p class=\"muted\">Does the writing read like people's? Each measure for the generated \
         instructions and, the same way, for the human ones (each item's first reference, against \
         the others). Known words: {}.</p>\n\
         <table id=\"text\">\n<caption>Text measures (fractions of instructions)</caption>\n\
         <thead><tr><th scope=\"col\">measure</th><th scope=\"col\" class=\"n\">model</th>\
         <th scope=\"col\" class=\"n\">human</th></tr></thead>\n<tbody>\n",
        esc(words)
    );
    let row = |out: &mut String, name: &str, f: &dyn Fn(&TextRow) -> Option<f64>| {
        let cell = |r: &TextRow| f(r).map_or_else(|| "-".to_string(), |x| format!("{x:.4}"));
        let _ = writeln!(
            out,
            "<tr><th scope=\"row\">{}</th><td class=\"n\">{}</td><td class=\"n\">{}</td></tr>",
            esc(name),
            cell(m),
            cell(h)
        );
    };
    row(out, "distinct outputs per item", &|r| {
        Some(r.distinct_per_item)
    });
    row(
        out,
        &format!("distinct outputs per path ({} paths)", m.paths),
        &|r| Some(r.distinct_per_path),
    );
    row(out, &format!("top-{} outputs' share", o.top_k), &|r| {
        Some(r.top_k_share)
    });
    row(
        out,
        &format!(
            "most frequent opening (model \u{201c}{}\u{201d}, human \u{201c}{}\u{201d})",
            m.opening.text, h.opening.text
        ),
        &|r| Some(r.opening.share),
    );
    row(
        out,
        &format!("a content word {}+ times", o.repeat_min),
        &|r| Some(r.repeated_content_words),
    );
    row(out, "unknown words", &|r| Some(r.unknown_words));
    row(out, "garbled copies of a prompt name", &|r| r.garbled);
    row(
        out,
        &format!("over-produced {}-token phrases", o.phrase_len),
        &|r| r.over_produced,
    );
    out.push_str("</tbody>\n</table>\n");
    if let Some(reason) = &t.garbled_unavailable {
        let _ = writeln!(
            out,
            "<p class=\"muted\">Garbled copies unavailable: {}.</p>",
            esc(reason)
        );
    }
    if !m.garbled_words.is_empty() {
        let words: Vec<String> = m
            .garbled_words
            .iter()
            .take(PHRASES_SHOWN)
            .map(|g| format!("{} ({}) {}", g.word, g.name, g.count))
            .collect();
        let _ = writeln!(
            out,
            "<p id=\"garbled\">Garbled copies (word, the name it resembles, outputs): {}</p>",
            esc(&words.join(", "))
        );
    }
    over_produced(out, m);
    out.push_str("</section>\n");
}

/// The model's over-produced phrases with their counts.
fn over_produced(out: &mut String, m: &TextRow) {
    if m.over_produced_phrases.is_empty() {
        return;
    }
    let _ = write!(
        out,
        "<table id=\"over-produced\">\n<caption>Phrases the model over-produces: {} in all, \
         the first {} (outputs of {}, references of {})</caption>\n\
         <thead><tr><th scope=\"col\">phrase</th><th scope=\"col\" class=\"n\">outputs</th>\
         <th scope=\"col\" class=\"n\">references</th><th scope=\"col\" class=\"n\">ratio</th></tr></thead>\n<tbody>\n",
        m.over_produced_phrases.len(),
        m.over_produced_phrases.len().min(PHRASES_SHOWN),
        m.outputs,
        m.references
    );
    for p in m.over_produced_phrases.iter().take(PHRASES_SHOWN) {
        let _ = writeln!(
            out,
            "<tr><th scope=\"row\">{}</th><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{:.1}</td></tr>",
            esc(&p.phrase),
            p.outputs,
            p.references,
            p.ratio
        );
    }
    out.push_str("</tbody>\n</table>\n");
}

/// The sortable, filterable table of items with their per-item scores.
fn items(out: &mut String, page: &IndexPage) {
    let n = page.rows.len();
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
