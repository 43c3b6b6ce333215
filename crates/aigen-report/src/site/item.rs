//! An item's page: small renderers, one per section, over the [`ItemPage`] view model.

use super::{metric_label, Site, StepImages, CLOSE_UP_MARGIN_M};
use crate::html::{close_page, esc};
use crate::map::{
    graph_layer_body, route_svg, Layer, MapFrame, Route, GOAL_COLOUR, ROUTE_COLOUR, START_COLOUR,
};
use aigen_data::annotations::Episode;
use aigen_data::objects::{ObjectSource, ObjectTable};
use aigen_data::prompt::PromptExplanation;
use aigen_data::trajectory::TrajectoryViews;
use aigen_data::NavGraph;
use std::fmt::Write;

/// What an item's page shows.
pub(super) struct ItemPage<'a> {
    pub key: &'a str,
    pub ep: &'a Episode,
    pub graph: &'a NavGraph,
    pub nodes: &'a [usize],
    pub views: &'a TrajectoryViews,
    pub levels: &'a [usize],
    pub frame: &'a MapFrame,
    pub map_href: String,
    pub generated: &'a str,
    pub references: &'a [String],
    /// `(metric, this item, corpus)`.
    pub scores: Vec<(&'a str, f64, f64)>,
    pub discriminator: Option<f64>,
    pub cider_rank: Option<(usize, usize)>,
    pub objects: Option<&'a ObjectTable>,
    pub prompt: Option<&'a PromptExplanation>,
    pub images: Option<StepImages>,
    pub previous: Option<(&'a String, &'a String)>,
    pub next: Option<(&'a String, &'a String)>,
}

impl Site {
    pub(super) fn item_page(&self, p: &ItemPage) -> String {
        let mut out = String::with_capacity(8192);
        let title = format!("Item {} · {}", p.key, p.ep.scan);
        self.open(&mut out, &title, "../");
        for section in [
            facts,
            instructions,
            prompt,
            scores,
            map,
            steps,
            objects,
            pager,
        ] {
            section(&mut out, p);
        }
        close_page(&mut out, None);
        out
    }
}

/// The breadcrumb, the title and the item's facts.
fn facts(out: &mut String, p: &ItemPage) {
    let ep = p.ep;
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
}

/// The generated instruction beside the human ones.
fn instructions(out: &mut String, p: &ItemPage) {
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
}

/// What the speaker was told (`aigen generate --explain`).
fn prompt(out: &mut String, p: &ItemPage) {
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
}

/// This item's scores beside the corpus's.
fn scores(out: &mut String, p: &ItemPage) {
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
}

/// The path on the navigation graph (and a close-up when the path is small on its level).
fn map(out: &mut String, p: &ItemPage) {
    let ep = p.ep;
    let moves = p.nodes.len().saturating_sub(1);
    let length = p.views.length_m();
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
}

/// Each viewpoint of the path, its move and its frontal view.
fn steps(out: &mut String, p: &ItemPage) {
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
}

/// The objects visible at the final viewpoint, the target marked.
fn objects(out: &mut String, p: &ItemPage) {
    let ep = p.ep;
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
}

/// Links to the previous and the next item.
fn pager(out: &mut String, p: &ItemPage) {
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
