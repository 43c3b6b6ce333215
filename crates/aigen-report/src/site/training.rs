//! The training page: one chart per numeric field of the run's `log.jsonl`.

use super::Site;
use crate::curves::{chart_html, RunLog};
use crate::html::{close_page, esc};
use std::fmt::Write;

impl Site {
    pub(super) fn training_page(&self, log: &RunLog, title: &str) -> String {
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
