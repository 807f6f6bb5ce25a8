//! PNG plots for Fig. 3 and Fig. 5 with plotters' bitmap backend.
//!
//! plotters' `ab_glyph` text backend loads no system fonts: text can only be drawn with
//! fonts registered through `plotters::style::register_font`. We embed a small subset of
//! DejaVu Sans (`assets/DejaVuSans-subset.ttf`, Bitstream Vera licence, 21 kB: Basic Latin plus
//! ° ± µ · × – — − ≤ ≥ ‖ ρ δ ⊥ →) and register it as `sans-serif`, so plots render the same on
//! a fresh CI machine without any fonts installed.

use super::{Report, FIG3_INPUTS, FIG3_SHUFFLED_AT_TEST};
use crate::cell::WrenchTrace;
use crate::{Error, Result};
use plotters::coord::{CoordTranslate, Shift};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{register_font, FontStyle};
use std::path::Path;
use std::sync::OnceLock;

/// The embedded font file.
pub static FONT_TTF: &[u8] = include_bytes!("../../assets/DejaVuSans-subset.ttf");
/// The family name the embedded font is registered under.
pub const FONT_FAMILY: &str = "sans-serif";

const COLORS: [RGBColor; 7] = [
    RGBColor(120, 120, 120),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
];

/// Register the embedded font (once per process). Errors if the font cannot be parsed.
pub fn ensure_font() -> std::result::Result<(), String> {
    static ONCE: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    ONCE.get_or_init(|| {
        for style in [FontStyle::Normal, FontStyle::Bold] {
            register_font(FONT_FAMILY, style, FONT_TTF)
                .map_err(|_| "the embedded font is not a valid TrueType font".to_string())?;
        }
        Ok(())
    })
    .clone()
}

fn perr(path: &Path) -> impl Fn(String) -> Error + '_ {
    move |message| Error::Plot {
        path: path.into(),
        message,
    }
}

/// The series legend both figures draw: upper left, on a translucent white box with a black
/// border, in the embedded font at `size` px.
fn legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    size: u32,
) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB: DrawingBackend + 'a,
    CT: CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT_FAMILY, size))
        .draw()
}

/// Fig. 3: grouped bars of balanced accuracy per task for the five inputs and the
/// shuffled-at-test input.
pub fn fig3(report: &Report, path: &Path) -> Result<()> {
    let err = perr(path);
    ensure_font().map_err(&err)?;
    let tasks: Vec<&str> = report
        .tasks
        .iter()
        .map(|(t, _)| t.as_str())
        .filter(|t| report.fig3.iter().any(|r| r.task == *t))
        .collect();
    let root = BitMapBackend::new(path, (960, 540)).into_drawing_area();
    draw_fig3(&root, report, &tasks).map_err(&err)?;
    root.present().map_err(|e| err(e.to_string()))
}

fn draw_fig3<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    report: &Report,
    tasks: &[&str],
) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
{
    let s = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(s)?;
    let n = tasks.len().max(1) as f64;
    let mut chart = ChartBuilder::on(root)
        .caption(
            "Fig. 3 — balanced accuracy on aliased decision states",
            (FONT_FAMILY, 24),
        )
        .margin(16)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..n, 0f64..1.4f64)
        .map_err(s)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_desc("balanced accuracy")
        .y_label_formatter(&|y| {
            if *y <= 1.0 + 1e-9 {
                format!("{:.0}%", y * 100.0)
            } else {
                String::new()
            }
        })
        .label_style((FONT_FAMILY, 15))
        .draw()
        .map_err(s)?;
    let inputs: Vec<_> = FIG3_INPUTS
        .iter()
        .chain(std::iter::once(&FIG3_SHUFFLED_AT_TEST))
        .collect();
    let width = 0.8 / inputs.len() as f64;
    let text =
        TextStyle::from((FONT_FAMILY, 13).into_font()).pos(Pos::new(HPos::Center, VPos::Bottom));
    for (j, (key, label, variant)) in inputs.into_iter().enumerate() {
        let color = COLORS[j + 1];
        let bars: Vec<(f64, f64)> = tasks
            .iter()
            .enumerate()
            .filter_map(|(i, t)| {
                report
                    .fig3
                    .iter()
                    .find(|r| r.task == *t && r.input == *key)
                    .map(|r| (i as f64 + 0.1 + j as f64 * width, r.balanced_accuracy))
            })
            .collect();
        if bars.is_empty() {
            continue;
        }
        chart
            .draw_series(
                bars.iter().map(|(x, y)| {
                    Rectangle::new([(*x, 0.0), (*x + width * 0.92, *y)], color.filled())
                }),
            )
            .map_err(s)?
            .label(format!("{label} ({variant})"))
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], color.filled()));
        chart
            .draw_series(bars.iter().map(|(x, y)| {
                Text::new(
                    format!("{:.0}", y * 100.0),
                    (*x + width * 0.46, *y + 0.01),
                    text.clone(),
                )
            }))
            .map_err(s)?;
    }
    legend(&mut chart, 14).map_err(s)?;
    let label =
        TextStyle::from((FONT_FAMILY, 17).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
    for (i, t) in tasks.iter().enumerate() {
        let (px, py) = chart.backend_coord(&(i as f64 + 0.5, 0.0));
        root.draw(&Text::new(t.to_string(), (px, py + 8), label.clone()))
            .map_err(s)?;
    }
    Ok(())
}

/// Fig. 5: one panel per (task, class) in a grid (a row per task), the force channels of the
/// trace over the time before the aliased decision; panels of a task share the y range.
pub fn fig5(traces: &[(String, Vec<&WrenchTrace>)], path: &Path) -> Result<()> {
    let err = perr(path);
    ensure_font().map_err(&err)?;
    let cols = traces
        .iter()
        .map(|(_, t)| t.len())
        .max()
        .unwrap_or(1)
        .max(1) as u32;
    let rows = traces.len().max(1) as u32;
    let root = BitMapBackend::new(path, (340 * cols, 300 * rows + 40)).into_drawing_area();
    draw_fig5(&root, traces, cols as usize).map_err(&err)?;
    root.present().map_err(|e| err(e.to_string()))
}

fn draw_fig5<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    traces: &[(String, Vec<&WrenchTrace>)],
    cols: usize,
) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
{
    let s = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(s)?;
    let root = root
        .titled(
            "Fig. 5 — wrench-history signatures before aliased decisions",
            (FONT_FAMILY, 20),
        )
        .map_err(s)?;
    let panels = root.split_evenly((traces.len().max(1), cols));
    for (row, (task, trs)) in traces.iter().enumerate() {
        // Shared ranges per task.
        let (mut t0, mut t1, mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64, 0.0f64);
        for tr in trs {
            let idx = tr.force_channels();
            for (t, v) in tr.t_s.iter().zip(&tr.values) {
                for x in idx.iter().filter_map(|i| v.get(*i)) {
                    if t.is_finite() && x.is_finite() {
                        t0 = t0.min(*t);
                        t1 = t1.max(*t);
                        lo = lo.min(*x);
                        hi = hi.max(*x);
                    }
                }
            }
        }
        if t0.is_nan() || t1.is_nan() || t0 >= t1 {
            (t0, t1) = (-1.0, 0.0);
        }
        let pad = ((hi - lo) * 0.08).max(0.1);
        for (col, tr) in trs.iter().enumerate() {
            let Some(panel) = panels.get(row * cols + col) else {
                continue;
            };
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("{task}: {}", tr.class), (FONT_FAMILY, 15))
                .margin(10)
                .x_label_area_size(34)
                .y_label_area_size(44)
                .build_cartesian_2d(t0..t1, (lo - pad)..(hi + pad))
                .map_err(s)?;
            chart
                .configure_mesh()
                .x_desc("time before decision (s)")
                .y_desc(format!("force (N), {}", tr.frame))
                .label_style((FONT_FAMILY, 12))
                .draw()
                .map_err(s)?;
            for (k, ch) in tr.force_channels().into_iter().enumerate() {
                let color = COLORS[(k + 1) % COLORS.len()];
                let pts: Vec<(f64, f64)> = tr
                    .t_s
                    .iter()
                    .zip(&tr.values)
                    .filter_map(|(t, v)| v.get(ch).map(|x| (*t, *x)))
                    .filter(|(t, x)| t.is_finite() && x.is_finite())
                    .collect();
                let name = tr.channels.get(ch).cloned().unwrap_or_default();
                chart
                    .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                    .map_err(s)?
                    .label(name)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
                    });
            }
            legend(&mut chart, 12).map_err(s)?;
        }
    }
    Ok(())
}

/// Draw `text` into an RGB buffer of `w × h` and return the count of non-white pixels: a
/// check that text rendering works on this machine (used by tests and `report --check-fonts`).
pub fn text_ink(text: &str, w: u32, h: u32) -> std::result::Result<usize, String> {
    ensure_font()?;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.draw(&Text::new(
            text.to_string(),
            (4, 4),
            (FONT_FAMILY, 20).into_font().color(&BLACK),
        ))
        .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(buf.chunks(3).filter(|p| p.iter().any(|c| *c < 128)).count())
}
