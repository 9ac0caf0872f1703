//! PNG figures: a generic multi-panel line chart, and the font it needs.
//!
//! Every figure of the command line is "a few panels side by side (or in a grid), each a
//! set of labelled curves over a shared kind of x axis": pressure sweeps now, simulated
//! tube runs (position / pressure / phase against time) later. [`Figure`] describes one
//! and [`render_png`] draws it; callers never touch plotters directly.
//!
//! Text needs a TrueType font read at run time (plotters' `ab_glyph` backend, so no C
//! font libraries): `SOFTWORM_FONT` if set, else the first of [`FONT_CANDIDATES`] that
//! exists.

use crate::error::bad_input;
use anyhow::{Context, Result, anyhow};
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::io::Read;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Environment variable naming a `.ttf`/`.otf` file to use for plot text.
pub const FONT_ENV: &str = "SOFTWORM_FONT";

/// Where fonts usually are (Debian/Ubuntu, Arch, Fedora; DejaVu, then Liberation).
pub const FONT_CANDIDATES: [&str; 5] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// The family name the font is registered under; plotters looks fonts up by it.
const FAMILY: &str = "sans-serif";

/// One curve.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text; curves with the same label in different panels share a colour and
    /// one legend entry.
    pub label: String,
    /// `(x, y)` points in drawing order; non-finite points are skipped (they break the
    /// curve rather than stretching the axes).
    pub points: Vec<(f64, f64)>,
    /// Colour; `None` picks one from a categorical palette by label.
    pub color: Option<RGBColor>,
}

/// One chart.
#[derive(Clone, Debug)]
pub struct Panel {
    /// Caption above the chart.
    pub title: String,
    /// x axis description, with units.
    pub x_label: String,
    /// y axis description, with units.
    pub y_label: String,
    /// The curves.
    pub series: Vec<Series>,
    /// Draw a dot at every point too (for coarse sweeps, where the points are the data).
    pub markers: bool,
    /// Dashed vertical lines, e.g. where the segment loses stability.
    pub vertical_lines: Vec<f64>,
    /// Fixed x axis range; `None` fits the data. A sweep that stops short of its
    /// requested end (instability) should still show the whole requested range.
    pub x_range: Option<(f64, f64)>,
}

/// A whole image: panels in a grid, with an optional shared legend at the right, outside
/// every chart so it never covers a curve.
#[derive(Clone, Debug)]
pub struct Figure {
    /// Title across the top.
    pub title: String,
    /// The charts, filled row by row.
    pub panels: Vec<Panel>,
    /// Panels per row.
    pub columns: usize,
    /// Size of one panel (px).
    pub panel_size_px: (u32, u32),
    /// Heading of the shared legend; `None` draws no legend (one curve per panel needs
    /// none: the panel title says what it is).
    pub legend_title: Option<String>,
}

/// Registers the plot font once per process; later calls return the first outcome.
/// A bad `SOFTWORM_FONT` is a configuration error (exit code 2); no font at all is
/// reported as an environment failure.
pub fn ensure_font() -> Result<()> {
    static REGISTERED: OnceLock<Result<PathBuf, (bool, String)>> = OnceLock::new();
    match REGISTERED.get_or_init(register_font) {
        Ok(path) => {
            tracing::debug!(font = %path.display(), "plot font registered");
            Ok(())
        }
        Err((true, message)) => Err(bad_input(message.clone())),
        Err((false, message)) => Err(anyhow!("{message}")),
    }
}

/// Finds, reads and registers the font; the error's flag tells a configuration error.
fn register_font() -> Result<PathBuf, (bool, String)> {
    let (path, from_env) = match std::env::var_os(FONT_ENV) {
        Some(p) if !p.is_empty() => (PathBuf::from(p), true),
        _ => match FONT_CANDIDATES.iter().map(Path::new).find(|p| p.is_file()) {
            Some(p) => (p.to_path_buf(), false),
            None => {
                return Err((
                    false,
                    format!(
                        "no TrueType font found for plot text (looked for {}): install the \
                         fonts-dejavu-core package or set {FONT_ENV} to a .ttf file",
                        FONT_CANDIDATES[0]
                    ),
                ));
            }
        },
    };
    let source = if from_env {
        format!("{FONT_ENV}={}", path.display())
    } else {
        path.display().to_string()
    };
    // Capped: SOFTWORM_FONT=/dev/zero must not read until memory runs out.
    let mut bytes = Vec::new();
    softworm_runtime::input::open_regular(&path)
        .and_then(|f| f.take(MAX_FONT_BYTES + 1).read_to_end(&mut bytes))
        .map_err(|e| (from_env, format!("cannot read font {source}: {e}")))?;
    if bytes.len() as u64 > MAX_FONT_BYTES {
        return Err((
            from_env,
            format!(
                "{source} is larger than {} MiB, too large for a font",
                MAX_FONT_BYTES >> 20
            ),
        ));
    }
    // plotters keeps registered fonts for the life of the process and wants them
    // 'static; this happens once per process, so leaking the bytes is the honest way.
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    plotters::style::register_font(FAMILY, FontStyle::Normal, bytes).map_err(|_| {
        (
            from_env,
            format!("{source} is not a TrueType/OpenType font"),
        )
    })?;
    Ok(path)
}

/// Largest font file read (bytes): 64 MiB, above any TrueType font with CJK glyphs.
const MAX_FONT_BYTES: u64 = 64 << 20;

/// Categorical palette (Tableau 10), for curves that are not an ordered family.
pub fn categorical_color(index: usize) -> RGBColor {
    const TAB10: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    let (r, g, b) = TAB10[index % TAB10.len()];
    RGBColor(r, g, b)
}

/// Sequential palette (viridis, cut before its pale yellow end so every curve stays
/// visible on white) for an ordered family of curves; `t` in [0, 1].
pub fn sequential_color(t: f64) -> RGBColor {
    const VIRIDIS: [(f64, f64, f64); 9] = [
        (68.0, 1.0, 84.0),
        (72.0, 40.0, 120.0),
        (62.0, 73.0, 137.0),
        (49.0, 104.0, 142.0),
        (38.0, 130.0, 142.0),
        (31.0, 158.0, 137.0),
        (53.0, 183.0, 121.0),
        (110.0, 206.0, 88.0),
        (181.0, 222.0, 43.0),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (VIRIDIS.len() - 1) as f64;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - i as f64;
    let mix = |a: f64, b: f64| (a + (b - a) * f).round() as u8;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

const LEGEND_WIDTH_PX: u32 = 170;
const TITLE_HEIGHT_PX: u32 = 50;

/// Draws `figure` to a PNG file at `path`. Call [`ensure_font`] first (it is called here
/// too, but checking before any work lets a command fail before it has written anything).
pub fn render_png(figure: &Figure, path: &Path) -> Result<()> {
    ensure_font()?;
    anyhow::ensure!(
        !figure.panels.is_empty(),
        "a figure needs at least one panel"
    );
    let columns = figure.columns.clamp(1, figure.panels.len());
    let rows = figure.panels.len().div_ceil(columns);
    let (pw, ph) = figure.panel_size_px;
    let legend_w = if figure.legend_title.is_some() {
        LEGEND_WIDTH_PX
    } else {
        0
    };
    let size = (
        pw * columns as u32 + legend_w,
        ph * rows as u32 + TITLE_HEIGHT_PX,
    );

    let labels = legend_entries(figure);
    let color_of = |s: &Series| {
        s.color.unwrap_or_else(|| {
            categorical_color(labels.iter().position(|(l, _)| *l == s.label).unwrap_or(0))
        })
    };

    // Drawn to a temporary file beside the destination, which replaces it only when
    // complete (crate::output).
    let staged = crate::output::AtomicOutput::create(path)?;
    let tmp = staged.temp_path_for_writer().to_path_buf();
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        root.fill(&WHITE)?;
        let body = root.titled(&figure.title, (FAMILY, 26))?;
        let (charts, legend) = body.split_horizontally(size.0 - legend_w);
        let cells = charts.split_evenly((rows, columns));
        for (panel, area) in figure.panels.iter().zip(cells.iter()) {
            draw_panel(panel, area, &color_of)?;
        }
        if let Some(title) = &figure.legend_title {
            draw_legend(&legend, title, &labels)?;
        }
        root.present()?;
        Ok(())
    };
    draw()
        .map_err(|e| anyhow!("{}", plain_error(&e.to_string())))
        .with_context(|| format!("cannot write plot {}", path.display()))?;
    staged.commit()
}

/// plotters renders its bitmap errors with `Debug` (`IOError(Os { code: 28, kind:
/// StorageFull, message: "No space left on device" })`): the OS message alone, if there
/// is one.
fn plain_error(text: &str) -> String {
    text.split_once("message: \"")
        .and_then(|(_, rest)| rest.split_once('"'))
        .map_or_else(|| text.to_owned(), |(m, _)| m.to_owned())
}

/// Unique labels in order of first appearance, with the colour of their first curve.
fn legend_entries(figure: &Figure) -> Vec<(String, Option<RGBColor>)> {
    let mut out: Vec<(String, Option<RGBColor>)> = Vec::new();
    for s in figure.panels.iter().flat_map(|p| &p.series) {
        if !out.iter().any(|(l, _)| *l == s.label) {
            out.push((s.label.clone(), s.color));
        }
    }
    out
}

fn draw_panel<DB: DrawingBackend>(
    panel: &Panel,
    area: &DrawingArea<DB, plotters::coord::Shift>,
    color_of: &dyn Fn(&Series) -> RGBColor,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let finite = |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite();
    let xs = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter().filter(|p| finite(p)).map(|p| p.0));
    let ys = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter().filter(|p| finite(p)).map(|p| p.1));
    let x_range = match panel.x_range {
        Some((lo, hi)) if lo.is_finite() && hi.is_finite() && hi > lo => lo..hi,
        _ => padded_range(xs.chain(panel.vertical_lines.iter().copied()), 0.0),
    };
    let y_range = padded_range(ys, 0.06);

    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (FAMILY, 20))
        .margin(12)
        .margin_right(24)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(x_range.clone(), y_range.clone())?;
    chart
        .configure_mesh()
        .x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .axis_desc_style((FAMILY, 16))
        .label_style((FAMILY, 14))
        .light_line_style(RGBColor(244, 244, 244))
        .bold_line_style(RGBColor(210, 210, 210))
        .x_labels(8)
        .y_labels(8)
        .y_label_formatter(&|v| tick_label(*v, y_range.end - y_range.start))
        .x_label_formatter(&|v| tick_label(*v, x_range.end - x_range.start))
        .draw()?;

    for &x in &panel.vertical_lines {
        chart.draw_series(DashedLineSeries::new(
            [(x, y_range.start), (x, y_range.end)],
            6,
            4,
            RGBColor(120, 120, 120).stroke_width(1),
        ))?;
    }
    for s in &panel.series {
        let color = color_of(s);
        // Split at non-finite points so a gap shows as a gap.
        for run in s.points.split(|p| !finite(p)).filter(|r| !r.is_empty()) {
            chart.draw_series(LineSeries::new(run.iter().copied(), color.stroke_width(2)))?;
            if panel.markers {
                chart.draw_series(run.iter().map(|&p| Circle::new(p, 3, color.filled())))?;
            }
        }
    }
    Ok(())
}

fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    entries: &[(String, Option<RGBColor>)],
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let x0 = 10;
    let mut y = 60;
    area.draw(&Text::new(
        title.to_owned(),
        (x0, y),
        (FAMILY, 17).into_font(),
    ))?;
    y += 30;
    for (i, (label, color)) in entries.iter().enumerate() {
        let color = color.unwrap_or_else(|| categorical_color(i));
        area.draw(&PathElement::new(
            [(x0, y + 8), (x0 + 28, y + 8)],
            color.stroke_width(3),
        ))?;
        area.draw(&Text::new(
            label.clone(),
            (x0 + 36, y),
            (FAMILY, 15).into_font(),
        ))?;
        y += 24;
    }
    Ok(())
}

/// Axis range covering `values`, widened by `pad` of the span on each side; a range
/// that would be empty (all values equal, e.g. zero twist) gets a sensible width.
fn padded_range(values: impl Iterator<Item = f64>, pad: f64) -> Range<f64> {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if !(lo.is_finite() && hi.is_finite()) {
        return 0.0..1.0;
    }
    // Glitches near +-1e308 would overflow the span to infinity, and plotters' search for
    // tick positions never ends on an infinite range: the axis stops at a quarter of the
    // largest number, so the span and its padding stay finite.
    let (lo, hi) = (lo.max(-f64::MAX / 4.0), hi.min(f64::MAX / 4.0));
    let span = hi - lo;
    let scale = lo.abs().max(hi.abs());
    if span <= 1e-9 * scale.max(1.0) {
        let c = 0.5 * (lo + hi);
        let half = if c.abs() > 1e-9 { 0.05 * c.abs() } else { 1.0 };
        return (c - half)..(c + half);
    }
    (lo - pad * span)..(hi + pad * span)
}

/// Tick text with as many decimals as the axis span calls for (no "1.0000000002").
fn tick_label(v: f64, span: f64) -> String {
    // About 8 ticks per axis: one decimal more than the span's leading digit needs.
    let decimals = if span > 0.0 {
        (1.0 - span.log10().floor()).clamp(0.0, 8.0) as usize
    } else {
        2
    };
    let s = format!("{v:.decimals$}");
    // "-0.00" reads as a sign error.
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_owned()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plot_errors_read_as_messages() {
        assert_eq!(
            plain_error(
                "Drawing backend error: IOError(Os { code: 28, kind: StorageFull, message: \"No space left on device\" })"
            ),
            "No space left on device"
        );
        assert_eq!(plain_error("font missing"), "font missing");
    }

    #[test]
    fn ranges_are_never_empty() {
        let r = padded_range([0.0, 0.0].into_iter(), 0.05);
        assert!(r.end > r.start);
        let r = padded_range([1.0, 1.0].into_iter(), 0.05);
        assert!(r.start < 1.0 && r.end > 1.0 && r.end - r.start < 0.2);
        let r = padded_range(std::iter::empty(), 0.05);
        assert!(r.end > r.start);
        let r = padded_range([1.0, 3.0].into_iter(), 0.5);
        assert_eq!(r, 0.0..4.0);
        // Glitches at +-1e308: a finite span (plotters' tick search loops on an infinite).
        let r = padded_range([1e308, -1e308, 0.0].into_iter(), 0.05);
        assert!((r.end - r.start).is_finite() && r.end > r.start, "{r:?}");
    }

    #[test]
    fn tick_labels_fit_the_span() {
        assert_eq!(tick_label(1.23456, 0.5), "1.23");
        assert_eq!(tick_label(1.23456, 0.012), "1.235");
        assert_eq!(tick_label(40.0, 60.0), "40");
        assert_eq!(tick_label(-0.0001, 2.0), "0.0");
    }

    #[test]
    fn palettes_stay_in_range() {
        assert_eq!(sequential_color(0.0), RGBColor(68, 1, 84));
        assert_eq!(sequential_color(1.0), RGBColor(181, 222, 43));
        assert_eq!(sequential_color(f64::NAN), sequential_color(0.0));
        assert_eq!(categorical_color(10), categorical_color(0));
    }
}
