//! Top-down SVG maps of a scan's navigation graph.
//!
//! A map is drawn in two layers so that 5,000 item pages stay small: the graph itself (the
//! levels the path visits in full, the other levels faded) is one SVG file per scan and level set
//! under `maps/`, shared by every item on those levels; each item page draws only its route on
//! top of it, inline: the path with an arrow on each move, the start (a circle with its heading)
//! and the goal (a square).
//!
//! Coordinates: the building frame has x east, y north, z up (metres); the map looks down with
//! north up, so the SVG y axis is `-y`.

use crate::html::esc;
use aigen_data::NavGraph;
use std::fmt::Write;

/// Largest width and height of a map in SVG units (CSS pixels at full size).
const MAX_W: f64 = 640.0;
const MAX_H: f64 = 520.0;
/// Margin around the nodes, in SVG units.
const PAD: f64 = 24.0;
/// The smallest extent drawn (metres), so a one-node graph still gets a sensible scale.
const MIN_EXTENT_M: f64 = 4.0;

pub const ROUTE_COLOUR: &str = "#1358c4";
pub const START_COLOUR: &str = "#16702e";
pub const GOAL_COLOUR: &str = "#b3261e";

/// Where the highlighted levels of a scan fall on the page.
#[derive(Clone, Debug, PartialEq)]
pub struct MapFrame {
    /// Levels drawn in full (the path's); every other level is faded.
    pub levels: Vec<usize>,
    min_x: f64,
    max_y: f64,
    scale: f64,
    pub width: f64,
    pub height: f64,
}

impl MapFrame {
    /// Fits the nodes on `levels` (all nodes when none is on them).
    pub fn new(graph: &NavGraph, levels: &[usize]) -> MapFrame {
        let on: Vec<&[f64; 3]> = graph
            .nodes()
            .iter()
            .filter(|n| levels.contains(&n.level))
            .map(|n| &n.position)
            .collect();
        let points: Vec<&[f64; 3]> = if on.is_empty() {
            graph.nodes().iter().map(|n| &n.position).collect()
        } else {
            on
        };
        MapFrame::fit(levels, &points, 0.0, MIN_EXTENT_M)
    }

    /// A close-up of a route: its viewpoints plus `margin_m` on every side.
    pub fn around(graph: &NavGraph, levels: &[usize], nodes: &[usize], margin_m: f64) -> MapFrame {
        let points: Vec<&[f64; 3]> = nodes.iter().map(|&i| &graph.nodes()[i].position).collect();
        MapFrame::fit(levels, &points, margin_m, 2.0 * MIN_EXTENT_M)
    }

    fn fit(levels: &[usize], points: &[&[f64; 3]], margin_m: f64, min_extent_m: f64) -> MapFrame {
        let (mut min_x, mut max_x, mut min_y, mut max_y) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in points {
            min_x = min_x.min(p[0] - margin_m);
            max_x = max_x.max(p[0] + margin_m);
            min_y = min_y.min(p[1] - margin_m);
            max_y = max_y.max(p[1] + margin_m);
        }
        if points.is_empty() {
            (min_x, max_x, min_y, max_y) = (0.0, 0.0, 0.0, 0.0);
        }
        let grow = |lo: &mut f64, hi: &mut f64| {
            let extent = *hi - *lo;
            if extent < min_extent_m {
                let extra = (min_extent_m - extent) / 2.0;
                *lo -= extra;
                *hi += extra;
            }
        };
        grow(&mut min_x, &mut max_x);
        grow(&mut min_y, &mut max_y);
        let scale =
            ((MAX_W - 2.0 * PAD) / (max_x - min_x)).min((MAX_H - 2.0 * PAD) / (max_y - min_y));
        MapFrame {
            levels: levels.to_vec(),
            min_x,
            max_y,
            scale,
            width: ((max_x - min_x) * scale + 2.0 * PAD).round(),
            height: ((max_y - min_y) * scale + 2.0 * PAD).round(),
        }
    }

    /// True when a route covers so little of this frame that a close-up helps (real scans are
    /// tens of metres across; a path a few metres).
    pub fn wants_close_up(&self, graph: &NavGraph, nodes: &[usize]) -> bool {
        let pts: Vec<(f64, f64)> = nodes
            .iter()
            .map(|&i| self.point(&graph.nodes()[i].position))
            .collect();
        let span = |f: fn(&(f64, f64)) -> f64| {
            let lo = pts.iter().map(f).fold(f64::INFINITY, f64::min);
            let hi = pts.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
            hi - lo
        };
        !pts.is_empty() && span(|p| p.0) < 0.4 * self.width && span(|p| p.1) < 0.4 * self.height
    }

    /// SVG coordinates of a building position.
    pub fn point(&self, p: &[f64; 3]) -> (f64, f64) {
        (
            (p[0] - self.min_x) * self.scale + PAD,
            (self.max_y - p[1]) * self.scale + PAD,
        )
    }

    fn inside(&self, (x, y): (f64, f64)) -> bool {
        (-PAD..=self.width + PAD).contains(&x) && (-PAD..=self.height + PAD).contains(&y)
    }

    /// Metres per 100 SVG units, for the scale bar.
    pub fn metres_per_unit(&self) -> f64 {
        1.0 / self.scale
    }
}

/// The shared layer: a standalone SVG file with the graph's edges and viewpoints; the nodes of
/// `frame.levels` in full, the rest faded. Nodes far outside the frame are left out.
pub fn graph_layer(graph: &NavGraph, frame: &MapFrame) -> String {
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {w} {h}\" width=\"{w}\" height=\"{h}\">\n{}</svg>\n",
        graph_layer_body(graph, frame),
        w = frame.width,
        h = frame.height
    )
}

/// The elements of [`graph_layer`], to draw inline (close-ups, which are not shared).
pub fn graph_layer_body(graph: &NavGraph, frame: &MapFrame) -> String {
    let nodes = graph.nodes();
    let on = |i: usize| frame.levels.contains(&nodes[i].level);
    let pts: Vec<(f64, f64)> = nodes.iter().map(|n| frame.point(&n.position)).collect();
    let mut out = String::with_capacity(64 * nodes.len() + 512);
    let _ = writeln!(
        out,
        "<rect width=\"{w}\" height=\"{h}\" fill=\"#ffffff\"/>",
        w = frame.width,
        h = frame.height
    );
    for faded in [true, false] {
        let (edge, node_fill, node_stroke, r) = if faded {
            ("#e4e4e4", "#ececec", "#d0d0d0", 2.5)
        } else {
            ("#8c8c8c", "#ffffff", "#3d3d3d", 3.5)
        };
        let _ = writeln!(
            out,
            "<g stroke=\"{edge}\" stroke-width=\"{}\">",
            if faded { 1.0 } else { 1.6 }
        );
        for a in 0..nodes.len() {
            for &(b, _) in graph.neighbours(a) {
                // Each undirected edge once; an edge belongs to the highlighted layer when
                // either end does (stairs into a highlighted level stay visible).
                if b <= a || (on(a) || on(b)) == faded {
                    continue;
                }
                if !frame.inside(pts[a]) && !frame.inside(pts[b]) {
                    continue;
                }
                let _ = writeln!(
                    out,
                    "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\"/>",
                    pts[a].0, pts[a].1, pts[b].0, pts[b].1
                );
            }
        }
        out.push_str("</g>\n");
        let _ = writeln!(
            out,
            "<g fill=\"{node_fill}\" stroke=\"{node_stroke}\" stroke-width=\"1.2\">"
        );
        for (i, p) in pts.iter().enumerate() {
            if on(i) == faded || !frame.inside(*p) {
                continue;
            }
            let _ = writeln!(
                out,
                "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"{r}\"/>",
                p.0, p.1
            );
        }
        out.push_str("</g>\n");
    }
    // A 1 m / 5 m scale bar in the lower left corner.
    let bar_m = if frame.scale * 5.0 <= frame.width / 3.0 {
        5.0
    } else {
        1.0
    };
    let bar = bar_m * frame.scale;
    let y = frame.height - 8.0;
    let _ = write!(
        out,
        "<g stroke=\"#1b1b1b\" stroke-width=\"2\"><line x1=\"8\" y1=\"{y}\" x2=\"{x2:.1}\" y2=\"{y}\"/></g>\n\
         <text x=\"8\" y=\"{ty}\" font-family=\"sans-serif\" font-size=\"11\" fill=\"#1b1b1b\">{bar_m} m</text>\n",
        x2 = 8.0 + bar,
        ty = y - 5.0
    );
    out
}

/// The graph layer under a route: the shared file, or drawn inline.
pub enum Layer<'a> {
    Href(&'a str),
    Inline(String),
}

/// What the route layer needs besides the graph.
pub struct Route<'a> {
    /// Node indices of the path in `graph`, in order.
    pub nodes: &'a [usize],
    /// The episode's start heading (radians, clockwise from +y).
    pub start_heading_rad: f64,
    /// The graph under the route.
    pub layer: Layer<'a>,
    /// Prefix of the element ids (`route`, `start`, `goal`, title and description), so two
    /// maps can share a page.
    pub id_prefix: &'a str,
    /// Short title and longer description for assistive technology.
    pub title: &'a str,
    pub description: &'a str,
}

/// The inline SVG of one item: the shared graph layer as an image, then the route with
/// direction arrows, numbered intermediate viewpoints, start and goal.
pub fn route_svg(graph: &NavGraph, frame: &MapFrame, route: &Route) -> String {
    let pts: Vec<(f64, f64)> = route
        .nodes
        .iter()
        .map(|&i| frame.point(&graph.nodes()[i].position))
        .collect();
    let mut out = String::with_capacity(2048);
    let (w, h) = (frame.width, frame.height);
    let id = route.id_prefix;
    let _ = write!(
        out,
        "<svg class=\"map\" xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {w} {h}\" width=\"{w}\" height=\"{h}\" \
         role=\"img\" aria-labelledby=\"{id}map-title {id}map-desc\">\n\
         <title id=\"{id}map-title\">{}</title>\n<desc id=\"{id}map-desc\">{}</desc>\n",
        esc(route.title),
        esc(route.description),
    );
    match &route.layer {
        Layer::Href(href) => {
            let _ = writeln!(
                out,
                "<image href=\"{}\" x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\"/>",
                esc(href)
            );
        }
        Layer::Inline(body) => out.push_str(body),
    }
    if pts.len() > 1 {
        let mut d = String::new();
        for (k, (x, y)) in pts.iter().enumerate() {
            let _ = write!(d, "{}{x:.1} {y:.1}", if k == 0 { "M" } else { " L" });
        }
        // A white casing under the route keeps it readable over edges of the graph.
        let _ = write!(
            out,
            "<path d=\"{d}\" fill=\"none\" stroke=\"#ffffff\" stroke-width=\"8\" stroke-linejoin=\"round\" stroke-linecap=\"round\"/>\n\
             <path id=\"{id}route\" class=\"route\" d=\"{d}\" fill=\"none\" stroke=\"{ROUTE_COLOUR}\" stroke-width=\"4\" stroke-linejoin=\"round\" stroke-linecap=\"round\"/>\n"
        );
        let _ = writeln!(
            out,
            "<g class=\"arrows\" fill=\"{ROUTE_COLOUR}\" stroke=\"#ffffff\" stroke-width=\"1\">"
        );
        for seg in pts.windows(2) {
            if let Some(points) = arrow(seg[0], seg[1]) {
                let _ = writeln!(out, "<polygon points=\"{points}\"/>");
            }
        }
        out.push_str("</g>\n");
    }
    let font = "font-family=\"sans-serif\" font-weight=\"700\" text-anchor=\"middle\"";
    // Intermediate viewpoints, numbered as in the steps table (the start is step 1).
    for (k, p) in pts
        .iter()
        .enumerate()
        .take(pts.len().saturating_sub(1))
        .skip(1)
    {
        let _ = writeln!(
            out,
            "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"6.5\" fill=\"{ROUTE_COLOUR}\" stroke=\"#ffffff\" stroke-width=\"1.5\"/>\
             <text x=\"{x:.1}\" y=\"{ty:.1}\" {font} font-size=\"9\" fill=\"#ffffff\">{n}</text>",
            x = p.0,
            y = p.1,
            ty = p.1 + 3.2,
            n = k + 1
        );
    }
    if let Some(&(x, y)) = pts.first() {
        let hd = route.start_heading_rad;
        let (hx, hy) = (x + 20.0 * hd.sin(), y - 20.0 * hd.cos());
        let _ = write!(
            out,
            "<g id=\"{id}start\" class=\"start\">\n\
             <line x1=\"{x:.1}\" y1=\"{y:.1}\" x2=\"{hx:.1}\" y2=\"{hy:.1}\" stroke=\"{START_COLOUR}\" stroke-width=\"3\" stroke-linecap=\"round\"/>\n\
             <circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"9\" fill=\"{START_COLOUR}\" stroke=\"#ffffff\" stroke-width=\"2\"/>\n\
             <text x=\"{x:.1}\" y=\"{ty:.1}\" {font} font-size=\"11\" fill=\"#ffffff\">S</text>\n</g>\n",
            ty = y + 4.0
        );
    }
    if pts.len() > 1 {
        if let Some(&(x, y)) = pts.last() {
            let _ = write!(
                out,
                "<g id=\"{id}goal\" class=\"goal\">\n\
                 <rect x=\"{rx:.1}\" y=\"{ry:.1}\" width=\"18\" height=\"18\" fill=\"{GOAL_COLOUR}\" stroke=\"#ffffff\" stroke-width=\"2\"/>\n\
                 <text x=\"{x:.1}\" y=\"{ty:.1}\" {font} font-size=\"11\" fill=\"#ffffff\">G</text>\n</g>\n",
                rx = x - 9.0,
                ry = y - 9.0,
                ty = y + 4.0
            );
        }
    }
    out.push_str("</svg>\n");
    out
}

/// A small arrowhead at the middle of a move, pointing from `a` to `b`; none for moves too
/// short on the map to carry one.
fn arrow(a: (f64, f64), b: (f64, f64)) -> Option<String> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = (dx * dx + dy * dy).sqrt();
    if len < 16.0 {
        return None;
    }
    let (ux, uy) = (dx / len, dy / len);
    let (mx, my) = ((a.0 + b.0) / 2.0, (a.1 + b.1) / 2.0);
    let (tip, back, half) = (6.5, 5.0, 6.0);
    let p = |x: f64, y: f64| format!("{x:.1},{y:.1}");
    Some(format!(
        "{} {} {}",
        p(mx + ux * tip, my + uy * tip),
        p(mx - ux * back - uy * half, my - uy * back + ux * half),
        p(mx - ux * back + uy * half, my - uy * back - ux * half)
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrows_point_along_the_move() {
        // A move to the east: the tip is the rightmost point.
        let pts = arrow((0.0, 0.0), (100.0, 0.0)).unwrap();
        let xs: Vec<f64> = pts
            .split(' ')
            .map(|p| p.split(',').next().unwrap().parse().unwrap())
            .collect();
        assert_eq!(xs[0], 56.5);
        assert!(xs[1] < xs[0] && xs[2] < xs[0]);
        assert!(arrow((0.0, 0.0), (5.0, 5.0)).is_none());
    }
}
