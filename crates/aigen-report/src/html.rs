//! HTML text helpers and the page shell shared by every page: one stylesheet file for the whole
//! site (so 5,000 item pages do not each carry it), a skip link, semantic landmarks.

use std::fmt::Write;

/// Escapes text for element content and double-quoted attribute values alike.
pub fn esc(text: &str) -> String {
    let mut out = String::with_capacity(text.len() + 8);
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            // Raw instructions keep `\r\n` as published; in HTML text a line break is a space.
            '\r' | '\n' => out.push(' '),
            c if c.is_control() => {}
            c => out.push(c),
        }
    }
    out
}

/// A file-name-safe form of an item id: ASCII letters, digits, `-` and `_` kept, the rest `-`.
pub fn slug(id: &str) -> String {
    let s: String = id
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '-'
            }
        })
        .collect();
    if s.is_empty() {
        "item".to_string()
    } else {
        s
    }
}

/// A number for display; `-` for a missing or non-finite value.
pub fn num(v: Option<f64>, decimals: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.decimals$}"),
        _ => "-".to_string(),
    }
}

/// Starts a page: doctype, head (charset, viewport, title, stylesheet), skip link, header with
/// the site navigation, and opens `<main>`. `root` is the relative path to the site root
/// (`""` or `"../"`).
pub fn open_page(out: &mut String, title: &str, root: &str, nav: &[(&str, &str)]) {
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <meta name=\"generator\" content=\"aigen report\">\n\
         <title>{}</title>\n<link rel=\"stylesheet\" href=\"{root}style.css\">\n</head>\n<body>\n\
         <a class=\"skip\" href=\"#main\">Skip to content</a>\n<header>\n<nav aria-label=\"Site\">\n<ul>\n",
        esc(title)
    );
    for (href, label) in nav {
        let _ = writeln!(out, "<li><a href=\"{}\">{}</a></li>", esc(href), esc(label));
    }
    out.push_str("</ul>\n</nav>\n</header>\n<main id=\"main\">\n");
}

/// Closes what [`open_page`] opened, after an optional inline script.
pub fn close_page(out: &mut String, script: Option<&str>) {
    out.push_str("</main>\n<footer><p>Made by <code>aigen report</code>; a static site that needs no network.</p></footer>\n");
    if let Some(js) = script {
        out.push_str("<script>\n");
        out.push_str(js);
        out.push_str("\n</script>\n");
    }
    out.push_str("</body>\n</html>\n");
}

/// The site's one stylesheet. Colours meet WCAG AA contrast on white (text #1b1b1b, links
/// #0b4f9c, muted #555); layouts fall back to one column below 60rem.
pub const STYLE: &str = r#":root { color-scheme: light; --fg: #1b1b1b; --muted: #555; --line: #c8c8c8; --link: #0b4f9c; --band: #f3f5f8; }
* { box-sizing: border-box; }
body { margin: 0; font: 16px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; color: var(--fg); background: #fff; }
header, main, footer { max-width: 76rem; margin: 0 auto; padding: 0 1.25rem; }
header { border-bottom: 1px solid var(--line); }
header ul { list-style: none; display: flex; flex-wrap: wrap; gap: 1.25rem; margin: 0; padding: .6rem 0; }
footer { color: var(--muted); font-size: .875rem; border-top: 1px solid var(--line); margin-top: 2rem; }
a { color: var(--link); }
a:focus-visible, button:focus-visible, input:focus-visible { outline: 3px solid #c25400; outline-offset: 2px; }
.skip { position: absolute; left: -999px; top: 0; background: #fff; padding: .5rem; }
.skip:focus { left: .5rem; }
h1 { font-size: 1.6rem; margin: 1rem 0 .5rem; }
h2 { font-size: 1.25rem; margin: 1.75rem 0 .5rem; }
h3 { font-size: 1.05rem; margin: 1rem 0 .4rem; }
.muted { color: var(--muted); }
table { border-collapse: collapse; margin: .5rem 0; }
th, td { border: 1px solid var(--line); padding: .3rem .55rem; text-align: left; vertical-align: top; }
thead th { background: var(--band); }
td.n, th.n { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
caption { text-align: left; font-weight: 600; padding: .25rem 0; }
.scroll { overflow-x: auto; max-width: 100%; }
.facts { display: grid; grid-template-columns: repeat(auto-fill, minmax(11rem, 1fr)); gap: .5rem 1rem; margin: .5rem 0; padding: 0; }
.facts div { background: var(--band); padding: .4rem .6rem; border-radius: 4px; }
.facts dt { font-size: .8rem; color: var(--muted); }
.facts dd { margin: 0; font-weight: 600; font-variant-numeric: tabular-nums; overflow-wrap: anywhere; }
.pair { display: grid; grid-template-columns: minmax(0, 1fr) minmax(0, 1fr); gap: 1.5rem; }
@media (max-width: 60rem) { .pair { grid-template-columns: minmax(0, 1fr); } }
blockquote { margin: .25rem 0; padding: .5rem .75rem; border-left: 4px solid #2a6ebb; background: var(--band); }
blockquote.generated { border-left-color: #b34700; }
ol.human li { margin: .35rem 0; }
figure { margin: .5rem 0; }
figcaption { font-size: .9rem; color: var(--muted); }
svg.map { max-width: 100%; height: auto; border: 1px solid var(--line); background: #fff; }
svg.chart { width: 100%; max-width: 44rem; height: auto; }
nav.charts ul { display: flex; flex-wrap: wrap; gap: .25rem 1.25rem; padding: 0; list-style: none; }
.maps { display: flex; flex-wrap: wrap; gap: 1rem 1.5rem; align-items: flex-start; }
.maps figure { flex: 1 1 28rem; max-width: 100%; }
ul.legend { list-style: none; padding: 0; display: flex; flex-wrap: wrap; gap: .25rem 1.25rem; font-size: .9rem; }
.swatch { display: inline-block; width: 1.6em; height: .7em; margin-right: .35em; vertical-align: middle; border: 1px solid #333; }
.steps img { display: block; width: 16rem; max-width: 40vw; height: auto; }
#items { width: 100%; }
#items thead th { position: sticky; top: 0; z-index: 1; }
#items th button { white-space: nowrap; font: inherit; font-weight: 600; background: none; border: 0; padding: 0; color: var(--link); cursor: pointer; text-decoration: underline; }
#items th[aria-sort="ascending"] button::after { content: " \25B2"; }
#items th[aria-sort="descending"] button::after { content: " \25BC"; }
#items td.text { max-width: 34rem; }
.controls { display: flex; flex-wrap: wrap; gap: .5rem 1.5rem; align-items: center; margin: .5rem 0; }
.controls input { font: inherit; padding: .3rem .5rem; min-width: 18rem; border: 1px solid #767676; border-radius: 3px; }
.target { font-weight: 700; }
.pager { display: flex; justify-content: space-between; gap: 1rem; margin: 1rem 0; }
"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup_and_line_breaks() {
        assert_eq!(
            esc("a<b & \"c\" 'd'\r\ne"),
            "a&lt;b &amp; &quot;c&quot; &#39;d&#39;  e"
        );
        assert_eq!(slug("12_3/../x y"), "12_3----x-y");
        assert_eq!(slug(""), "item");
        assert_eq!(num(Some(f64::NAN), 2), "-");
        assert_eq!(num(Some(1.23456), 3), "1.235");
    }
}
