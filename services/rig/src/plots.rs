//! PNG time-history plots in the style of the paper's figures (plotters, bitmap backend,
//! text through ab_glyph with a TrueType font read from the system — no fontconfig).
//!
//! The font is the first of `$HIL_RIG_FONT` and the usual DejaVu Sans / Liberation Sans
//! paths that exists (Debian: package `fonts-dejavu-core`).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{anyhow, bail};
use plotters::prelude::*;

/// Font family name the plots use (registered by [`ensure_font`]).
const FAMILY: &str = "sans-serif";

/// Candidate font files, after `$HIL_RIG_FONT`.
const FONT_PATHS: [&str; 5] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
];

/// Registers the plots' font once; the error names what was tried.
pub fn ensure_font() -> anyhow::Result<()> {
    static DONE: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    let r = DONE.get_or_init(|| {
        let mut tried: Vec<PathBuf> = Vec::new();
        if let Some(p) = std::env::var_os("HIL_RIG_FONT") {
            tried.push(PathBuf::from(p));
        }
        tried.extend(FONT_PATHS.iter().map(PathBuf::from));
        for p in &tried {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font(FAMILY, FontStyle::Normal, bytes).is_ok() {
                    return Ok(p.clone());
                }
            }
        }
        Err(format!(
            "no usable TrueType font for the plots (tried {}): install fonts-dejavu-core or set HIL_RIG_FONT",
            tried
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ))
    });
    match r {
        Ok(_) => Ok(()),
        Err(m) => bail!("{m}"),
    }
}

/// One curve: (x, y) points.
pub type Curve = Vec<(f64, f64)>;

/// One panel of a figure: thin lines for the runs, a thick black line for the nominal.
pub struct Panel<'a> {
    /// Title (caption).
    pub title: &'a str,
    /// x-axis label with unit.
    pub x_label: &'a str,
    /// y-axis label with unit.
    pub y_label: &'a str,
    /// The runs' curves.
    pub runs: &'a [Curve],
    /// Legend text of the runs (e.g. "MC campaign: 100 runs"); empty: no legend entry.
    pub runs_label: &'a str,
    /// Nominal (optimal) curve, drawn over the runs.
    pub nominal: Option<&'a Curve>,
    /// Legend text of the nominal curve.
    pub nominal_label: &'a str,
    /// x positions of the run's scripted events (starts and ends), drawn as dashed
    /// vertical lines; empty: none.
    pub markers: &'a [f64],
    /// The y range covers the points with x ≥ this (a transient before it is clipped;
    /// `f64::NEG_INFINITY`: all points).
    pub y_from_x: f64,
    /// One legend text per run curve (each its own colour in the legend); empty: the
    /// single `runs_label`.
    pub run_labels: &'a [String],
    /// Legend text of the markers; empty: "scripted event (start/end)".
    pub markers_label: &'a str,
    /// The curves' x values are log10 of the quantity: a log axis, ticks at the decades,
    /// labelled with the quantity.
    pub log_x: bool,
    /// The same for y.
    pub log_y: bool,
}

impl Default for Panel<'_> {
    fn default() -> Self {
        Self {
            title: "",
            x_label: "",
            y_label: "",
            runs: &[],
            runs_label: "",
            nominal: None,
            nominal_label: "",
            markers: &[],
            y_from_x: f64::NEG_INFINITY,
            run_labels: &[],
            markers_label: "",
            log_x: false,
            log_y: false,
        }
    }
}

/// Tick label of a log10 axis value: the quantity 10^v (`1`, `10`, `1000`, `1e+06`, `0.1`).
fn log_tick_label(v: f64) -> String {
    let q = 10f64.powf(v);
    if (1e-3..1e5).contains(&q) {
        let digits = if q >= 1.0 {
            0
        } else {
            (-q.log10()).ceil() as usize
        };
        format!("{q:.digits$}")
    } else {
        format!("{q:.0e}")
    }
}

fn err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> anyhow::Error + '_ {
    move |e| anyhow!("{}: {e}", path.display())
}

/// Range of the points with x in [x0, x1], padded by 4 % (a flat curve gets ±1 or ±10 %).
fn y_range<'a>(curves: impl Iterator<Item = &'a Curve>, x0: f64, x1: f64) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for c in curves {
        for &(x, y) in c {
            if x >= x0 && x <= x1 && y.is_finite() {
                lo = lo.min(y);
                hi = hi.max(y);
            }
        }
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    if hi - lo <= 1e-12 * hi.abs().max(lo.abs()) {
        let d = if hi == 0.0 { 1.0 } else { 0.1 * hi.abs() };
        return (lo - d, hi + d);
    }
    let pad = 0.04 * (hi - lo);
    (lo - pad, hi + pad)
}

fn x_range<'a>(curves: impl Iterator<Item = &'a Curve>) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for c in curves {
        for &(x, _) in c {
            lo = lo.min(x);
            hi = hi.max(x);
        }
    }
    if !lo.is_finite() || hi <= lo {
        return (0.0, 1.0);
    }
    (lo, hi)
}

/// Axis tick labels with as many significant digits as the axis span needs.
fn tick_label(v: &f64, span: f64) -> String {
    let a = v.abs();
    // A tick at zero computed as a tiny residue (e.g. -1.1e-16) prints as 0.
    if a <= 1e-9 * span.abs() {
        return "0".into();
    }
    if !(1e-3..1e6).contains(&a) {
        return format!("{v:.2e}");
    }
    let digits = if span <= 0.0 {
        2
    } else {
        (1.0 - span.log10().floor()).clamp(0.0, 8.0) as usize
    };
    format!("{v:.digits$}")
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    fig: &Panel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let xr = x_range(fig.runs.iter().chain(fig.nominal));
    let all = fig.runs.iter().chain(fig.nominal);
    let yr = y_range(all, fig.y_from_x.max(xr.0), xr.1);
    let mut chart = ChartBuilder::on(area)
        .caption(fig.title, (FAMILY, 26))
        .margin(14)
        .x_label_area_size(56)
        .y_label_area_size(96)
        .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)?;
    let (xs, ys) = (xr.1 - xr.0, yr.1 - yr.0);
    chart
        .configure_mesh()
        .x_desc(fig.x_label)
        .y_desc(fig.y_label)
        // Log axes: a tick per decade (the range spans whole decades, see `latency_png`).
        .x_labels(if fig.log_x {
            (xs.ceil() as usize + 1).max(2)
        } else {
            10
        })
        .y_labels(if fig.log_y {
            (ys.ceil() as usize + 1).max(2)
        } else {
            10
        })
        .label_style((FAMILY, 17))
        .axis_desc_style((FAMILY, 20))
        .x_label_formatter(&|v| {
            if fig.log_x {
                log_tick_label(*v)
            } else {
                tick_label(v, xs)
            }
        })
        .y_label_formatter(&|v| {
            if fig.log_y {
                log_tick_label(*v)
            } else {
                tick_label(v, ys)
            }
        })
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(205, 205, 205))
        .draw()?;
    let n = fig.runs.len();
    // Width 1 only: wider strokes of steep segments escape the plotting area in the
    // bitmap backend (plotters issue #549).
    let width = 1;
    for (k, c) in fig.runs.iter().enumerate() {
        let color = Palette99::pick(k).mix(if n > 20 { 0.55 } else { 0.9 });
        // Points beyond the y range (a transient outside `y_from_x`) are drawn at its edge:
        // the bitmap backend does not clip lines to the plotting area.
        let pts = c
            .iter()
            .filter(|(x, _)| *x >= xr.0 && *x <= xr.1)
            .map(|&(x, y)| (x, y.clamp(yr.0, yr.1)));
        let s = chart.draw_series(LineSeries::new(pts, color.stroke_width(width)))?;
        if let Some(label) = fig.run_labels.get(k) {
            s.label(label.as_str()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
            });
        } else if k == 0 && !fig.runs_label.is_empty() {
            s.label(fig.runs_label).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
            });
        }
    }
    if let Some(nom) = fig.nominal {
        let pts = nom
            .iter()
            .filter(|(x, _)| *x >= xr.0 && *x <= xr.1)
            .map(|&(x, y)| (x, y.clamp(yr.0, yr.1)));
        chart
            .draw_series(LineSeries::new(pts, BLACK.stroke_width(1)))?
            .label(fig.nominal_label)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], BLACK.stroke_width(2)));
    }
    let shown: Vec<f64> = fig
        .markers
        .iter()
        .copied()
        .filter(|x| *x >= xr.0 && *x <= xr.1)
        .collect();
    let mark = RGBColor(20, 60, 200);
    for (k, &x) in shown.iter().enumerate() {
        // Dashes: short segments along the line (the bitmap backend has no dash style).
        let steps = 60;
        let seg = (yr.1 - yr.0) / steps as f64;
        let s = chart.draw_series((0..steps).step_by(2).map(|i| {
            let y0 = yr.0 + i as f64 * seg;
            PathElement::new(vec![(x, y0), (x, y0 + seg)], mark.stroke_width(1))
        }))?;
        if k == 0 {
            let label = if fig.markers_label.is_empty() {
                "scripted event (start/end)"
            } else {
                fig.markers_label
            };
            s.label(label).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], mark.stroke_width(2))
            });
        }
    }
    let labelled = (n > 0 && (!fig.runs_label.is_empty() || !fig.run_labels.is_empty()))
        || fig.nominal.is_some()
        || !shown.is_empty();
    if labelled {
        chart
            .configure_series_labels()
            .label_font((FAMILY, 17))
            .border_style(BLACK)
            .background_style(WHITE.mix(0.85))
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
    }
    Ok(())
}

/// Height (px) of the first panel and of each further one; width of all.
const FIRST_H: u32 = 800;
const NEXT_H: u32 = 560;
const WIDTH: u32 = 1400;

/// Draws the panels, stacked top to bottom, into a PNG at `path`.
pub fn draw(path: &Path, panels: &[Panel]) -> anyhow::Result<()> {
    ensure_font()?;
    let e = err(path);
    let n = panels.len().max(1) as u32;
    let root = BitMapBackend::new(path, (WIDTH, FIRST_H + (n - 1) * NEXT_H)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let mut rest = root.clone();
    for (k, p) in panels.iter().enumerate() {
        let h = if k == 0 { FIRST_H } else { NEXT_H };
        let (area, below) = rest.split_vertically(h);
        panel(&area, p).map_err(&e)?;
        rest = below;
    }
    root.present().map_err(&e)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_carry_the_digits_the_span_needs() {
        assert_eq!(tick_label(&50.31, 60.0), "50");
        assert_eq!(tick_label(&50.31, 6.0), "50.3");
        assert_eq!(tick_label(&0.126, 0.5), "0.13");
        assert_eq!(tick_label(&2.0e-5, 1e-4), "2.00e-5");
        assert_eq!(tick_label(&0.0, 1e-4), "0");
        assert_eq!(tick_label(&-1.1e-16, 0.3), "0");
        assert_eq!(log_tick_label(0.0), "1");
        assert_eq!(log_tick_label(2.0), "100");
        assert_eq!(log_tick_label(-1.0), "0.1");
        assert_eq!(log_tick_label(6.0), "1e6");
    }

    #[test]
    fn y_range_pads_and_handles_flat_curves() {
        let c: Curve = vec![(0.0, 1.0), (1.0, 3.0), (2.0, 100.0)];
        let (lo, hi) = y_range([&c].into_iter(), 0.0, 1.0);
        assert!(lo < 1.0 && hi > 3.0 && hi < 4.0, "{lo} {hi}");
        let flat: Curve = vec![(0.0, 0.0), (1.0, 0.0)];
        assert_eq!(y_range([&flat].into_iter(), 0.0, 1.0), (-1.0, 1.0));
    }
}
