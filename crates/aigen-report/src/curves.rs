//! Training curves from a run directory's `log.jsonl`, drawn as inline SVG line charts.
//!
//! Each line of the log is one JSON object with a numeric `step`, an optional `stage` (for
//! example `mle` or `adversarial`) and any other fields. Every numeric field (nested objects
//! flattened as `outer.inner`) becomes one chart, one line per stage; strings, booleans and
//! nulls are ignored, so new fields need no change here.

use crate::error::{ReportError, Result};
use crate::html::esc;
use serde_json::Value;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// One numeric field over the steps, split by stage.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub field: String,
    /// `(stage, [(step, value)])`, stages in first-seen order, points in log order.
    pub lines: Vec<(String, Vec<(f64, f64)>)>,
}

/// A parsed `log.jsonl`.
#[derive(Clone, Debug, PartialEq)]
pub struct RunLog {
    pub path: PathBuf,
    pub records: usize,
    /// Fields in first-seen order.
    pub series: Vec<Series>,
}

/// Stage name of records without a `stage` field.
pub const NO_STAGE: &str = "run";

/// Reads `<dir>/log.jsonl`. Blank lines are skipped; a line that is not a JSON object, or lacks
/// a finite numeric `step`, is an error naming the file and line.
pub fn load_run_log(dir: &Path) -> Result<RunLog> {
    let path = dir.join("log.jsonl");
    let text = std::fs::read_to_string(&path).map_err(|source| ReportError::Read {
        path: path.clone(),
        source,
    })?;
    parse_run_log(&path, &text)
}

/// Parses log text; `path` is used in errors.
pub fn parse_run_log(path: &Path, text: &str) -> Result<RunLog> {
    let mut series: Vec<Series> = Vec::new();
    let mut records = 0;
    for (index, line) in text.lines().enumerate() {
        let line_no = index + 1;
        if line.trim().is_empty() {
            continue;
        }
        let record = format!("line {line_no}");
        let value: Value = serde_json::from_str(line).map_err(|e| ReportError::Json {
            path: path.to_path_buf(),
            line: line_no,
            column: e.column(),
            message: e.to_string(),
        })?;
        let Value::Object(map) = &value else {
            return Err(ReportError::field(
                path,
                record,
                "<line>",
                "expected a JSON object",
            ));
        };
        let step = map
            .get("step")
            .ok_or_else(|| ReportError::field(path, &record, "step", "missing"))?
            .as_f64()
            .filter(|s| s.is_finite())
            .ok_or_else(|| ReportError::field(path, &record, "step", "expected a number"))?;
        let stage = match map.get("stage") {
            None | Some(Value::Null) => NO_STAGE.to_string(),
            Some(Value::String(s)) => s.clone(),
            Some(_) => {
                return Err(ReportError::field(
                    path,
                    &record,
                    "stage",
                    "expected a string",
                ))
            }
        };
        let mut numeric = Vec::new();
        for (k, v) in map {
            if k != "step" && k != "stage" {
                flatten(k, v, &mut numeric);
            }
        }
        for (field, v) in numeric {
            let at = match series.iter().position(|s| s.field == field) {
                Some(i) => i,
                None => {
                    series.push(Series {
                        field,
                        lines: Vec::new(),
                    });
                    series.len() - 1
                }
            };
            let lines = &mut series[at].lines;
            match lines.iter_mut().find(|(s, _)| *s == stage) {
                Some((_, pts)) => pts.push((step, v)),
                None => lines.push((stage.clone(), vec![(step, v)])),
            }
        }
        records += 1;
    }
    Ok(RunLog {
        path: path.to_path_buf(),
        records,
        series,
    })
}

fn flatten(name: &str, v: &Value, out: &mut Vec<(String, f64)>) {
    match v {
        Value::Number(n) => {
            if let Some(x) = n.as_f64().filter(|x| x.is_finite()) {
                out.push((name.to_string(), x));
            }
        }
        Value::Object(m) => {
            for (k, inner) in m {
                flatten(&format!("{name}.{k}"), inner, out);
            }
        }
        _ => {}
    }
}

/// At most this many points are drawn per line; longer runs keep each bucket's extremes.
pub const MAX_POINTS: usize = 1500;

/// Keeps the minimum and maximum of each of `MAX_POINTS / 2` buckets, in step order, so spikes
/// survive thinning.
fn thin(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    if points.len() <= MAX_POINTS {
        return points.to_vec();
    }
    let buckets = MAX_POINTS / 2;
    let size = points.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(MAX_POINTS);
    for chunk in points.chunks(size) {
        let lo = chunk
            .iter()
            .enumerate()
            .min_by(|a, b| a.1 .1.total_cmp(&b.1 .1))
            .map(|(i, _)| i)
            .unwrap_or(0);
        let hi = chunk
            .iter()
            .enumerate()
            .max_by(|a, b| a.1 .1.total_cmp(&b.1 .1))
            .map(|(i, _)| i)
            .unwrap_or(0);
        let (first, second) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        out.push(chunk[first]);
        if second != first {
            out.push(chunk[second]);
        }
    }
    out
}

/// Round tick values covering `[lo, hi]`, about `count` of them.
pub fn ticks(lo: f64, hi: f64, count: usize) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite()) || hi <= lo {
        return vec![lo];
    }
    let raw = (hi - lo) / count.max(1) as f64;
    let magnitude = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * magnitude)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * magnitude);
    let start = (lo / step).ceil() * step;
    let mut out = Vec::new();
    let mut k = 0.0;
    while start + k * step <= hi + step * 1e-9 {
        out.push(start + k * step);
        k += 1.0;
    }
    out
}

fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.1e}")
    } else {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// Colours (readable on white) and dash patterns, so lines differ without colour too.
const STYLES: &[(&str, &str)] = &[
    ("#1358c4", ""),
    ("#b34700", "6 3"),
    ("#16702e", "2 3"),
    ("#7b2fa8", "8 3 2 3"),
    ("#444444", "1 2"),
];

/// One chart: an inline SVG (role img with title and description) and a summary table.
pub fn chart_html(series: &Series, id: &str) -> String {
    let (w, h) = (640.0, 240.0);
    let (left, right, top, bottom) = (64.0, 12.0, 12.0, 36.0);
    let all = series.lines.iter().flat_map(|(_, p)| p.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x1 <= x0 {
        x0 -= 1.0;
        x1 += 1.0;
    }
    if y1 <= y0 {
        let pad = if y0 == 0.0 { 1.0 } else { y0.abs() * 0.1 };
        y0 -= pad;
        y1 += pad;
    }
    let px = |x: f64| left + (x - x0) / (x1 - x0) * (w - left - right);
    let py = |y: f64| top + (y1 - y) / (y1 - y0) * (h - top - bottom);
    let field = esc(&series.field);
    let mut desc = String::new();
    for (stage, pts) in &series.lines {
        let last = pts.last().map(|p| p.1).unwrap_or(f64::NAN);
        let min = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let max = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        let _ = write!(
            desc,
            "{stage}: {} points, last {}, min {}, max {}. ",
            pts.len(),
            tick_label(last),
            tick_label(min),
            tick_label(max)
        );
    }
    let mut out = String::new();
    let _ = write!(
        out,
        "<figure>\n<svg class=\"chart\" xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {w} {h}\" width=\"{w}\" height=\"{h}\" \
         role=\"img\" aria-labelledby=\"{id}-t {id}-d\">\n<title id=\"{id}-t\">{field} by step</title>\n<desc id=\"{id}-d\">{}</desc>\n",
        esc(&desc)
    );
    out.push_str("<g font-family=\"sans-serif\" font-size=\"11\" fill=\"#333333\">\n");
    for t in ticks(y0, y1, 5) {
        let y = py(t);
        let _ = writeln!(
            out,
            "<line x1=\"{left}\" x2=\"{:.1}\" y1=\"{y:.1}\" y2=\"{y:.1}\" stroke=\"#e2e2e2\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            w - right,
            left - 6.0,
            y + 4.0,
            tick_label(t)
        );
    }
    for t in ticks(x0, x1, 6) {
        let x = px(t);
        let _ = writeln!(
            out,
            "<line x1=\"{x:.1}\" x2=\"{x:.1}\" y1=\"{:.1}\" y2=\"{:.1}\" stroke=\"#8c8c8c\"/>\
             <text x=\"{x:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>",
            h - bottom,
            h - bottom + 4.0,
            h - bottom + 16.0,
            tick_label(t)
        );
    }
    let _ = writeln!(
        out,
        "<line x1=\"{left}\" x2=\"{:.1}\" y1=\"{:.1}\" y2=\"{:.1}\" stroke=\"#555555\"/>\
         <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">step</text>\n</g>",
        w - right,
        h - bottom,
        h - bottom,
        (left + w - right) / 2.0,
        h - 4.0
    );
    for (k, (_, pts)) in series.lines.iter().enumerate() {
        let (colour, dash) = STYLES[k % STYLES.len()];
        let dash_attr = if dash.is_empty() {
            String::new()
        } else {
            format!(" stroke-dasharray=\"{dash}\"")
        };
        let drawn = thin(pts);
        if drawn.len() == 1 {
            let _ = writeln!(
                out,
                "<circle class=\"series\" cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{colour}\"/>",
                px(drawn[0].0),
                py(drawn[0].1)
            );
            continue;
        }
        let mut points = String::with_capacity(drawn.len() * 12);
        for (x, y) in &drawn {
            let _ = write!(points, "{:.1},{:.1} ", px(*x), py(*y));
        }
        let _ = writeln!(
            out,
            "<polyline class=\"series\" points=\"{}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"1.8\"{dash_attr}/>",
            points.trim_end()
        );
    }
    out.push_str("</svg>\n");
    let _ = writeln!(
        out,
        "<figcaption>{field} against training step.</figcaption>\n</figure>"
    );
    // Legend and numbers as a table: the accessible form of the chart.
    let _ = writeln!(
        out,
        "<table>\n<caption>{field}: summary by stage</caption>\n<thead><tr><th scope=\"col\">stage</th>\
         <th scope=\"col\" class=\"n\">points</th><th scope=\"col\" class=\"n\">first step</th><th scope=\"col\" class=\"n\">last step</th>\
         <th scope=\"col\" class=\"n\">last</th><th scope=\"col\" class=\"n\">min</th><th scope=\"col\" class=\"n\">max</th></tr></thead>\n<tbody>"
    );
    for (k, (stage, pts)) in series.lines.iter().enumerate() {
        let (colour, dash) = STYLES[k % STYLES.len()];
        let min = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let max = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        let first = pts.first().map(|p| p.0).unwrap_or(f64::NAN);
        let (last_step, last) = pts.last().copied().unwrap_or((f64::NAN, f64::NAN));
        let _ = writeln!(
            out,
            "<tr><th scope=\"row\"><svg width=\"28\" height=\"10\" aria-hidden=\"true\"><line x1=\"0\" y1=\"5\" x2=\"28\" y2=\"5\" \
             stroke=\"{colour}\" stroke-width=\"2.5\"{}/></svg> {}</th><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td>\
             <td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td></tr>",
            if dash.is_empty() {
                String::new()
            } else {
                format!(" stroke-dasharray=\"{dash}\"")
            },
            esc(stage),
            pts.len(),
            tick_label(first),
            tick_label(last_step),
            tick_label(last),
            tick_label(min),
            tick_label(max)
        );
    }
    out.push_str("</tbody>\n</table>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_fields_become_series_by_stage() {
        let text = "{\"step\": 0, \"stage\": \"mle\", \"loss\": 3.5, \"note\": \"x\"}\n\n\
                    {\"step\": 1, \"stage\": \"mle\", \"loss\": 3.0, \"lr\": {\"g\": 0.1}}\n\
                    {\"step\": 2, \"stage\": \"adv\", \"loss\": 2.0, \"d_real\": 0.7, \"ok\": true}\n";
        let log = parse_run_log(Path::new("log.jsonl"), text).unwrap();
        assert_eq!(log.records, 3);
        let names: Vec<&str> = log.series.iter().map(|s| s.field.as_str()).collect();
        assert_eq!(names, ["loss", "lr.g", "d_real"]);
        assert_eq!(
            log.series[0].lines,
            vec![
                ("mle".to_string(), vec![(0.0, 3.5), (1.0, 3.0)]),
                ("adv".to_string(), vec![(2.0, 2.0)])
            ]
        );
    }

    #[test]
    fn bad_lines_name_the_line_and_field() {
        let e = parse_run_log(Path::new("r/log.jsonl"), "{\"step\": 1}\n{\"loss\": 2}\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("`step`"), "{e}");
        let e = parse_run_log(Path::new("r/log.jsonl"), "{\"step\": 1}\n[1]\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2"), "{e}");
        let e = parse_run_log(Path::new("r/log.jsonl"), "{\"step\": 1,\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 1"), "{e}");
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(
            ticks(0.0, 1.0, 5),
            vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        let t = ticks(0.0, 9999.0, 6);
        assert_eq!(t.first(), Some(&0.0));
        assert_eq!(t[1], 2000.0);
        assert_eq!(ticks(1.0, 1.0, 5), vec![1.0]);
    }

    #[test]
    fn thinning_keeps_extremes() {
        let mut pts: Vec<(f64, f64)> = (0..10_000).map(|i| (i as f64, 1.0)).collect();
        pts[4321].1 = 50.0;
        pts[777].1 = -3.0;
        let t = thin(&pts);
        assert!(t.len() <= MAX_POINTS);
        assert!(t.contains(&(4321.0, 50.0)) && t.contains(&(777.0, -3.0)));
        assert!(t.windows(2).all(|w| w[0].0 < w[1].0));
    }
}
