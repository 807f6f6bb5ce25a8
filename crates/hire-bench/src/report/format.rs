//! Text helpers every table shares: percentages, optional numbers, CSV quoting, and the
//! Markdown header row and cells (`| a | b |`, `|---|---|`, ` – |` for a missing value).

use std::fmt::Write as _;

/// `x` (0..1) as a percentage with one decimal.
pub(crate) fn pct(x: f64) -> String {
    format!("{:.1}", 100.0 * x)
}

/// A CSV field, quoted when it holds a comma, a quote or a newline.
pub(crate) fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// `x` with `digits` decimals, `–` when absent.
pub(crate) fn opt(x: Option<f64>, digits: usize) -> String {
    x.map_or("–".into(), |v| format!("{v:.digits$}"))
}

/// A Markdown table header: `| first | c1 | … |` and its `|---|…|` rule, each ending a line.
pub(crate) fn md_header(s: &mut String, first: &str, cols: impl IntoIterator<Item = String>) {
    let _ = write!(s, "| {first} |");
    let mut n = 0;
    for c in cols {
        let _ = write!(s, " {c} |");
        n += 1;
    }
    s.push_str("\n|---|");
    for _ in 0..n {
        s.push_str("---|");
    }
    s.push('\n');
}

/// One Markdown cell: ` text |`, or ` – |` when there is no value.
pub(crate) fn md_cell(s: &mut String, text: Option<String>) {
    match text {
        Some(t) => {
            let _ = write!(s, " {t} |");
        }
        None => s.push_str(" – |"),
    }
}
