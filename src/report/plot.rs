//! Line/point charts, stacked charts and particle side views, each saved as PNG and SVG.
//!
//! Every figure is drawn by one function generic over the plotters backend, once into a
//! [`BitMapBackend`] (`<stem>.png`) and once into an [`SVGBackend`] (`<stem>.svg`), so the two
//! files always show the same thing. Text uses the DejaVu Sans font compiled into the binary.

use std::fmt::Display;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::{Error, Result};

/// The font compiled into the binary (DejaVu Sans, see `assets/DejaVuSans-LICENSE.txt`).
const FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
/// The only font family used by the plots.
const FAMILY: &str = "sans-serif";
/// Title font size in pixels.
const TITLE_PX: u32 = 24;
/// Axis description font size in pixels.
const LABEL_PX: u32 = 18;
/// Tick label, legend and annotation font size in pixels.
const TICK_PX: u32 = 15;
/// Default image size.
const DEFAULT_SIZE: (u32, u32) = (1000, 650);

/// Okabe-Ito colour-blind-safe palette, ordered so that the first colours contrast best on white.
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(213, 94, 0),    // vermillion
    RGBColor(0, 158, 115),   // bluish green
    RGBColor(230, 159, 0),   // orange
    RGBColor(204, 121, 167), // reddish purple
    RGBColor(86, 180, 233),  // sky blue
    RGBColor(0, 0, 0),       // black
    RGBColor(240, 228, 66),  // yellow
];
const GRID_BOLD: RGBColor = RGBColor(215, 215, 215);
const GRID_LIGHT: RGBColor = RGBColor(240, 240, 240);
const DARK_GREY: RGBColor = RGBColor(64, 64, 64);
const FIT_RED: RGBColor = RGBColor(200, 20, 20);
const SAND: RGBColor = RGBColor(214, 178, 120);

fn palette(index: usize) -> RGBColor {
    PALETTE[index % PALETTE.len()]
}

/// Registers the embedded font once; `false` if the embedded bytes are not a valid font.
fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, FONT_BYTES).is_ok()
    })
}

fn io_err(path: &Path, e: impl Display) -> Error {
    Error::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    }
}

fn es<E: Display>(e: E) -> String {
    e.to_string()
}

fn font(px: u32) -> TextStyle<'static> {
    (FAMILY, px).into_font().color(&BLACK)
}

/// Creates the parent directory of `stem` and returns the `.png` and `.svg` paths.
fn prepare(stem: &Path) -> Result<(PathBuf, PathBuf)> {
    if !font_ready() {
        return Err(io_err(
            stem,
            "embedded font DejaVuSans.ttf is not a valid font",
        ));
    }
    if let Some(parent) = stem.parent() {
        if !parent.as_os_str().is_empty() {
            std::fs::create_dir_all(parent).map_err(|source| Error::Io {
                path: parent.to_path_buf(),
                source,
            })?;
        }
    }
    let with_ext = |ext: &str| {
        let mut s = stem.as_os_str().to_os_string();
        s.push(".");
        s.push(ext);
        PathBuf::from(s)
    };
    Ok((with_ext("png"), with_ext("svg")))
}

/// Something drawn identically into any plotters backend.
trait Figure {
    /// Draws the whole figure (background included) into `root`.
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String>;
}

/// Draws the same figure into a PNG and an SVG file, each drawn into a temporary file beside
/// it (same extension: the PNG encoder goes by it) and renamed into place, so a failed drawing
/// leaves the old picture whole.
fn render_both(stem: &Path, size: (u32, u32), fig: &impl Figure) -> Result<Vec<PathBuf>> {
    let (png, svg) = prepare(stem)?;
    let size = (size.0.max(50), size.1.max(50));
    let temp = |path: &Path| {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        path.with_file_name(format!(".tmp-{}-{name}", std::process::id()))
    };
    let place = |tmp: &Path, path: &Path, drawn: Result<()>| {
        let placed = drawn.and_then(|()| {
            std::fs::rename(tmp, path).map_err(|source| Error::Io {
                path: path.to_path_buf(),
                source,
            })
        });
        if placed.is_err() {
            let _ = std::fs::remove_file(tmp);
        }
        placed
    };
    let png_tmp = temp(&png);
    let drawn = {
        let root = BitMapBackend::new(&png_tmp, size).into_drawing_area();
        fig.draw(&root)
            .map_err(|e| io_err(&png, e))
            .and_then(|()| root.present().map_err(|e| io_err(&png, e)))
    };
    place(&png_tmp, &png, drawn)?;
    let svg_tmp = temp(&svg);
    let drawn = {
        let root = SVGBackend::new(&svg_tmp, size).into_drawing_area();
        fig.draw(&root)
            .map_err(|e| io_err(&svg, e))
            .and_then(|()| root.present().map_err(|e| io_err(&svg, e)))
    };
    place(&svg_tmp, &svg, drawn)?;
    Ok(vec![png, svg])
}

// ---------------------------------------------------------------------------------------------
// Chart
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Line,
    Points,
    LinePoints,
}

/// One named data series of a [`Chart`]: a line, markers, or both.
#[derive(Debug, Clone)]
#[must_use]
pub struct Series {
    name: String,
    points: Vec<(f64, f64)>,
    kind: Kind,
    color: Option<usize>,
    highlight: bool,
    /// Half-heights of error bars, one per point (0 or non-finite: none).
    errors: Vec<f64>,
}

impl Series {
    fn new(name: &str, points: Vec<(f64, f64)>, kind: Kind) -> Self {
        Self {
            name: name.to_string(),
            points,
            kind,
            color: None,
            highlight: false,
            errors: Vec::new(),
        }
    }

    /// Error bars: `y +- e` at each point, in the order of the points.
    pub fn error_bars(mut self, errors: Vec<f64>) -> Self {
        self.errors = errors;
        self
    }

    /// The points and the ends of their error bars (what the y range must hold).
    fn extent(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.points
            .iter()
            .enumerate()
            .flat_map(move |(i, &(x, y))| {
                let e = self
                    .errors
                    .get(i)
                    .copied()
                    .filter(|e| e.is_finite())
                    .unwrap_or(0.0);
                [(x, y - e), (x, y + e)]
            })
    }

    /// A polyline through the points (broken at non-finite points).
    pub fn line(name: &str, points: Vec<(f64, f64)>) -> Self {
        Self::new(name, points, Kind::Line)
    }

    /// Markers only.
    pub fn points(name: &str, points: Vec<(f64, f64)>) -> Self {
        Self::new(name, points, Kind::Points)
    }

    /// A polyline with a marker at every point.
    pub fn line_points(name: &str, points: Vec<(f64, f64)>) -> Self {
        Self::new(name, points, Kind::LinePoints)
    }

    /// Palette index (Okabe-Ito, colour-blind safe); default is the series' position in the chart.
    pub fn color(mut self, index: usize) -> Self {
        self.color = Some(index);
        self
    }

    /// Thicker stroke and bigger markers, e.g. for a Pareto front.
    pub fn highlight(mut self) -> Self {
        self.highlight = true;
        self
    }
}

/// A line/point chart: the workhorse for time series, convergence curves and trade-off plots.
#[derive(Debug, Clone)]
#[must_use]
pub struct Chart {
    title: String,
    x_label: String,
    y_label: String,
    series: Vec<Series>,
    bands: Vec<(f64, f64, String)>,
    hlines: Vec<(f64, String)>,
    vlines: Vec<(f64, String)>,
    annotations: Vec<(f64, f64, String)>,
    log_x: bool,
    x_range: Option<(f64, f64)>,
    y_range: Option<(f64, f64)>,
    size: (u32, u32),
}

impl Chart {
    /// An empty chart with a title and axis descriptions.
    pub fn new(title: &str, x_label: &str, y_label: &str) -> Self {
        Self {
            title: title.to_string(),
            x_label: x_label.to_string(),
            y_label: y_label.to_string(),
            series: Vec::new(),
            bands: Vec::new(),
            hlines: Vec::new(),
            vlines: Vec::new(),
            annotations: Vec::new(),
            log_x: false,
            x_range: None,
            y_range: None,
            size: DEFAULT_SIZE,
        }
    }

    /// Adds a data series.
    pub fn series(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }

    /// Adds a shaded horizontal band from `lo` to `hi` (e.g. target +- tolerance).
    pub fn hband(mut self, lo: f64, hi: f64, label: &str) -> Self {
        let (lo, hi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        self.bands.push((lo, hi, label.to_string()));
        self
    }

    /// Adds a dashed horizontal line.
    pub fn hline(mut self, y: f64, label: &str) -> Self {
        self.hlines.push((y, label.to_string()));
        self
    }

    /// Adds a vertical marker (e.g. a detected onset) with its label near the top.
    pub fn vline(mut self, x: f64, label: &str) -> Self {
        self.vlines.push((x, label.to_string()));
        self
    }

    /// Uses a log10 x axis (non-positive x values are skipped).
    pub fn log_x(mut self, on: bool) -> Self {
        self.log_x = on;
        self
    }

    /// Fixes the x range (else automatic with a 5% margin).
    pub fn x_range(mut self, lo: f64, hi: f64) -> Self {
        self.x_range = Some((lo, hi));
        self
    }

    /// Fixes the y range (else automatic with a 5% margin).
    pub fn y_range(mut self, lo: f64, hi: f64) -> Self {
        self.y_range = Some((lo, hi));
        self
    }

    /// Image size in pixels (default 1000x650).
    pub fn size(mut self, w: u32, h: u32) -> Self {
        self.size = (w, h);
        self
    }

    /// Adds a text label at a data point (e.g. preset names on a Pareto plot).
    pub fn annotate(mut self, x: f64, y: f64, text: &str) -> Self {
        self.annotations.push((x, y, text.to_string()));
        self
    }

    /// Writes `<stem>.png` and `<stem>.svg`, creating parent directories; returns both paths.
    pub fn save(&self, stem: &Path) -> Result<Vec<PathBuf>> {
        render_both(stem, self.size, self)
    }

    fn x_ok(&self, x: f64) -> bool {
        x.is_finite() && (!self.log_x || x > 0.0)
    }

    /// The (x, y) ranges actually plotted, each within [`MAX_AXIS`] (plotters' tick search
    /// never ends on a span that overflows).
    fn ranges(&self) -> ((f64, f64), (f64, f64)) {
        let (xr, yr) = self.raw_ranges();
        (bounded(xr, self.log_x), bounded(yr, false))
    }

    fn raw_ranges(&self) -> ((f64, f64), (f64, f64)) {
        let pts = || {
            self.series
                .iter()
                .flat_map(|s| s.extent())
                .chain(self.annotations.iter().map(|a| (a.0, a.1)))
                .filter(|&(x, y)| self.x_ok(x) && y.is_finite())
        };
        let xr = match self.x_range {
            Some((lo, hi)) if lo < hi && self.x_ok(lo) && hi.is_finite() => (lo, hi),
            _ => {
                let xs = pts()
                    .map(|p| p.0)
                    .chain(self.vlines.iter().map(|v| v.0).filter(|&x| self.x_ok(x)));
                auto_range(xs, self.log_x)
            }
        };
        let yr = match self.y_range {
            Some((lo, hi)) if lo < hi && lo.is_finite() && hi.is_finite() => (lo, hi),
            _ => {
                let ys = pts()
                    .map(|p| p.1)
                    .chain(self.bands.iter().flat_map(|b| [b.0, b.1]))
                    .chain(self.hlines.iter().map(|h| h.0))
                    .filter(|y| y.is_finite());
                auto_range(ys, false)
            }
        };
        (xr, yr)
    }
}

/// Largest magnitude an axis shows: a span of twice it stays finite through plotters' tick
/// arithmetic (a range near 1e308 made it loop forever).
pub const MAX_AXIS: f64 = 1e100;

/// `r` clamped to [`MAX_AXIS`] (and above 1 / `MAX_AXIS` on a log axis), never empty.
fn bounded((lo, hi): (f64, f64), log: bool) -> (f64, f64) {
    let min = if log { 1.0 / MAX_AXIS } else { -MAX_AXIS };
    let clamp = |v: f64| {
        if v.is_nan() {
            0.0
        } else {
            v.clamp(min, MAX_AXIS)
        }
    };
    let (lo, hi) = (clamp(lo), clamp(hi));
    if lo < hi {
        (lo, hi)
    } else if log {
        (1.0, 10.0)
    } else {
        (0.0, 1.0)
    }
}

/// Range of the finite values with a 5% margin; robust to no values and to zero span.
fn auto_range(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        if v.is_finite() && (!log || v > 0.0) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if !lo.is_finite() {
        return if log { (1.0, 10.0) } else { (0.0, 1.0) };
    }
    if log {
        let (l, h) = (lo.log10(), hi.log10());
        let (l, h) = if h - l < 1e-9 {
            (l - 0.5, h + 0.5)
        } else {
            (l - 0.05 * (h - l), h + 0.05 * (h - l))
        };
        // Less than a decade would leave the axis without labelled ticks: widen to whole decades.
        let (l, h) = if h - l < 1.0 {
            (l.floor().min(l), h.ceil().max(h))
        } else {
            (l, h)
        };
        return (10f64.powf(l), 10f64.powf(h));
    }
    let span = hi - lo;
    let scale = lo.abs().max(hi.abs());
    if span <= 1e-12 * scale || span == 0.0 {
        let d = if scale > 0.0 { 0.1 * scale } else { 1.0 };
        (lo - d, hi + d)
    } else {
        (lo - 0.05 * span, hi + 0.05 * span)
    }
}

/// The tick step plotters will use on a linear axis over `lo..hi` with at most `max_ticks`
/// ticks: the smallest of 1, 2 or 5 times a power of ten that gives no more ticks than that.
fn nice_step(lo: f64, hi: f64, max_ticks: usize) -> f64 {
    let span = hi - lo;
    if !(span.is_finite() && span > 0.0) {
        return 1.0;
    }
    let count = |step: f64| ((hi / step).floor() - (lo / step).ceil() + 1.0).max(0.0) as usize;
    let e = span.log10().floor() as i32;
    let mut best = 10f64.powi(e + 2);
    'outer: for k in (e - 3..=e + 1).rev() {
        for m in [5.0, 2.0, 1.0] {
            let step = m * 10f64.powi(k);
            if count(step) > max_ticks.max(1) {
                break 'outer;
            }
            best = step;
        }
    }
    best
}

/// Formats a tick value with as many decimals as the tick step needs.
fn fmt_linear(v: f64, step: f64) -> String {
    let a = v.abs().max(step.abs());
    if a >= 1e6 || (a < 1e-4 && a > 0.0) {
        let s = format!("{:.2e}", v);
        return tidy_sci(&s);
    }
    let decimals = if step > 0.0 {
        (-(step.log10() + 1e-9).floor()).max(0.0) as usize
    } else {
        2
    };
    let s = format!("{:.*}", decimals.min(8), v);
    strip_neg_zero(s)
}

/// Formats a tick value of a log axis compactly (0.01, 0.5, 1, 20, 1000, 1e6).
fn fmt_log(v: f64) -> String {
    if !(v.is_finite() && v > 0.0) {
        return String::new();
    }
    if !(1e-4..1e6).contains(&v) {
        return tidy_sci(&format!("{:.0e}", v));
    }
    let mag = v.log10().floor();
    let decimals = (-mag).max(0.0) as usize;
    format!("{:.*}", decimals, v)
}

fn tidy_sci(s: &str) -> String {
    // "1.50e3" -> "1.5e3", "2.00e-5" -> "2e-5"
    match s.split_once('e') {
        Some((m, e)) => {
            let m = if m.contains('.') {
                m.trim_end_matches('0').trim_end_matches('.')
            } else {
                m
            };
            format!("{m}e{e}")
        }
        None => s.to_string(),
    }
}

fn strip_neg_zero(s: String) -> String {
    if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
        s[1..].to_string()
    } else {
        s
    }
}

/// Position of a value across the axis, 0 at the low end and 1 at the high end.
fn frac(v: f64, r: (f64, f64), log: bool) -> f64 {
    if log {
        (v.log10() - r.0.log10()) / (r.1.log10() - r.0.log10())
    } else {
        (v - r.0) / (r.1 - r.0)
    }
}

/// The legend corner that hides the fewest data points.
fn legend_corner(
    pts: impl Iterator<Item = (f64, f64)>,
    xr: (f64, f64),
    yr: (f64, f64),
    log_x: bool,
) -> SeriesLabelPosition {
    // upper right, upper left, lower right, lower left
    let mut counts = [0usize; 4];
    for (x, y) in pts {
        let (fx, fy) = (frac(x, xr, log_x), frac(y, yr, false));
        if !(fx.is_finite() && fy.is_finite()) {
            continue;
        }
        let right = fx > 0.55;
        let left = fx < 0.45;
        let up = fy > 0.6;
        let down = fy < 0.4;
        if up && right {
            counts[0] += 1;
        }
        if up && left {
            counts[1] += 1;
        }
        if down && right {
            counts[2] += 1;
        }
        if down && left {
            counts[3] += 1;
        }
    }
    let mut best = 0;
    for i in 1..4 {
        if counts[i] < counts[best] {
            best = i;
        }
    }
    match best {
        0 => SeriesLabelPosition::UpperRight,
        1 => SeriesLabelPosition::UpperLeft,
        2 => SeriesLabelPosition::LowerRight,
        _ => SeriesLabelPosition::LowerLeft,
    }
}

/// Width in pixels of the widest of `labels` in the tick font.
fn max_text_width<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    labels: impl Iterator<Item = String>,
) -> u32 {
    let style = font(TICK_PX);
    labels
        .filter_map(|l| area.estimate_text_size(&l, &style).ok())
        .map(|(w, _)| w)
        .max()
        .unwrap_or(30)
}

/// Tick labels the y axis will show (for sizing the label area).
fn y_tick_labels(yr: (f64, f64), n: usize) -> Vec<String> {
    let step = nice_step(yr.0, yr.1, n);
    let mut out = Vec::new();
    let mut v = (yr.0 / step).ceil() * step;
    while v <= yr.1 && out.len() < 50 {
        out.push(fmt_linear(v, step));
        v += step;
    }
    out
}

const X_TICKS: usize = 10;
const Y_TICKS: usize = 8;

fn draw_chart<DB: DrawingBackend>(
    c: &Chart,
    area: &DrawingArea<DB, Shift>,
) -> std::result::Result<(), String> {
    let (xr, yr) = c.ranges();
    let y_area = max_text_width(area, y_tick_labels(yr, Y_TICKS).into_iter()) + 48;
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(12)
        .margin_right(28)
        .x_label_area_size(56)
        .y_label_area_size(y_area);
    if !c.title.is_empty() {
        builder.caption(&c.title, font(TITLE_PX));
    }
    if c.log_x {
        let mut ctx = builder
            .build_cartesian_2d((xr.0..xr.1).log_scale(), yr.0..yr.1)
            .map_err(es)?;
        draw_chart_body(c, &mut ctx, xr, yr, &|v: &f64| fmt_log(*v))
    } else {
        let mut ctx = builder
            .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
            .map_err(es)?;
        let step = nice_step(xr.0, xr.1, X_TICKS);
        draw_chart_body(c, &mut ctx, xr, yr, &move |v: &f64| fmt_linear(*v, step))
    }
}

/// Splits a polyline at non-drawable points.
fn segments(points: &[(f64, f64)], log_x: bool) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut cur = Vec::new();
    for &(x, y) in points {
        if x.is_finite() && y.is_finite() && (!log_x || x > 0.0) {
            cur.push((x, y));
        } else if !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// Where a boxed label sits relative to its anchor point, in pixels.
#[derive(Debug, Clone, Copy)]
enum Place {
    /// Box top-left corner at this offset.
    TopLeft(i32, i32),
    /// Box top-right corner at this offset.
    TopRight(i32, i32),
    /// Box centre this far from the anchor along the unit vector (pixel y points down),
    /// plus enough to keep the whole box off the anchor.
    Away(f64, f64, f64),
}

/// Draws a text label with a translucent white box behind it, placed relative to `at`.
fn boxed_text<DB, CT>(
    area: &DrawingArea<DB, CT>,
    at: (f64, f64),
    text: &str,
    place: Place,
    color: RGBColor,
) -> std::result::Result<(), String>
where
    DB: DrawingBackend,
    CT: CoordTranslate<From = (f64, f64)>,
{
    let style = font(TICK_PX).color(&color);
    let (w, h) = area
        .estimate_text_size(text, &style)
        .unwrap_or((8 * text.len() as u32, TICK_PX));
    let (w, h) = (w as i32, h as i32);
    let (x0, y0) = match place {
        Place::TopLeft(x, y) => (x, y),
        Place::TopRight(x, y) => (x - w, y),
        Place::Away(nx, ny, gap) => {
            let reach = gap + 0.5 * (nx.abs() * w as f64 + ny.abs() * h as f64);
            let (cx, cy) = (nx * reach, ny * reach);
            (cx.round() as i32 - w / 2, cy.round() as i32 - h / 2)
        }
    };
    let element = EmptyElement::at(at)
        + Rectangle::new(
            [(x0 - 3, y0 - 2), (x0 + w + 3, y0 + h + 2)],
            WHITE.mix(0.8).filled(),
        )
        + Text::new(
            text.to_string(),
            (x0, y0),
            style.pos(Pos::new(HPos::Left, VPos::Top)),
        );
    area.draw(&element).map_err(es)
}

/// A chart's x axis: linear or logarithmic, over f64.
trait XAxis: Ranged<ValueType = f64> + ValueFormatter<f64> {}
impl<T: Ranged<ValueType = f64> + ValueFormatter<f64>> XAxis for T {}

/// A chart's drawing context over an [`XAxis`] and a linear y axis.
type Axes<'a, DB, X> = ChartContext<'a, DB, Cartesian2d<X, RangedCoordf64>>;

/// The legend of the labelled series, in `corner`.
fn draw_legend<'a, DB: DrawingBackend + 'a, X: XAxis>(
    ctx: &mut Axes<'a, DB, X>,
    corner: SeriesLabelPosition,
) -> std::result::Result<(), String> {
    ctx.configure_series_labels()
        .position(corner)
        .margin(12)
        .legend_area_size(30)
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(170, 170, 170))
        .label_font(font(TICK_PX))
        .draw()
        .map_err(es)
}

/// One chart's contents on its axes: the mesh, bands, horizontal lines, series, vertical lines,
/// annotations and the legend, in that order (each drawn over the ones before).
fn draw_chart_body<'a, DB, X>(
    c: &Chart,
    ctx: &mut ChartContext<'a, DB, Cartesian2d<X, RangedCoordf64>>,
    xr: (f64, f64),
    yr: (f64, f64),
    x_fmt: &dyn Fn(&f64) -> String,
) -> std::result::Result<(), String>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let y_step = nice_step(yr.0, yr.1, Y_TICKS);
    let y_fmt = move |v: &f64| fmt_linear(*v, y_step);
    ctx.configure_mesh()
        .x_desc(c.x_label.as_str())
        .y_desc(c.y_label.as_str())
        .axis_desc_style(font(LABEL_PX))
        .label_style(font(TICK_PX))
        .bold_line_style(GRID_BOLD)
        .light_line_style(GRID_LIGHT)
        .max_light_lines(1)
        .axis_style(DARK_GREY)
        .x_labels(X_TICKS)
        .y_labels(Y_TICKS)
        .x_label_formatter(x_fmt)
        .y_label_formatter(&y_fmt)
        .draw()
        .map_err(es)?;

    let bands = draw_bands(c, ctx, xr, yr)?;
    let hlines = draw_hlines(c, ctx, xr)?;
    let series = draw_series(c, ctx)?;
    draw_vlines(c, ctx, xr, yr)?;
    draw_annotations(c, ctx, xr)?;
    if bands || hlines || series {
        let pts = c
            .series
            .iter()
            .flat_map(|s| s.points.iter().copied())
            .chain(c.annotations.iter().map(|a| (a.0, a.1)));
        draw_legend(ctx, legend_corner(pts, xr, yr, c.log_x))?;
    }
    Ok(())
}

/// The chart's bands (drawn first, so that everything else is over them); whether any is in
/// the legend.
fn draw_bands<'a, DB: DrawingBackend + 'a, X: XAxis>(
    c: &Chart,
    ctx: &mut Axes<'a, DB, X>,
    xr: (f64, f64),
    yr: (f64, f64),
) -> std::result::Result<bool, String> {
    let mut has_legend = false;
    for (i, (lo, hi, label)) in c.bands.iter().enumerate() {
        if !(lo.is_finite() && hi.is_finite()) {
            continue;
        }
        let col = palette(2 + i);
        let (lo, hi) = (lo.max(yr.0), hi.min(yr.1));
        if lo > hi {
            continue;
        }
        let anno = ctx
            .draw_series(std::iter::once(Rectangle::new(
                [(xr.0, lo), (xr.1, hi)],
                col.mix(0.15).filled(),
            )))
            .map_err(es)?;
        if !label.is_empty() {
            has_legend = true;
            anno.label(label.as_str()).legend(move |(x, y)| {
                Rectangle::new([(x, y - 7), (x + 22, y + 7)], col.mix(0.3).filled())
            });
        }
    }

    Ok(has_legend)
}

/// The chart's dashed horizontal lines; whether any is in the legend.
fn draw_hlines<'a, DB: DrawingBackend + 'a, X: XAxis>(
    c: &Chart,
    ctx: &mut Axes<'a, DB, X>,
    xr: (f64, f64),
) -> std::result::Result<bool, String> {
    let mut has_legend = false;
    for (y, label) in &c.hlines {
        if !y.is_finite() {
            continue;
        }
        let style = ShapeStyle {
            color: DARK_GREY.to_rgba(),
            filled: false,
            stroke_width: 2,
        };
        let anno = ctx
            .draw_series(DashedLineSeries::new(
                vec![(xr.0, *y), (xr.1, *y)],
                10,
                6,
                style,
            ))
            .map_err(es)?;
        if !label.is_empty() {
            has_legend = true;
            anno.label(label.as_str()).legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (8, 0)], style)
                    + PathElement::new(vec![(14, 0), (22, 0)], style)
            });
        }
    }

    Ok(has_legend)
}

/// The chart's series: error bars, lines, markers; whether any is in the legend.
fn draw_series<'a, DB: DrawingBackend + 'a, X: XAxis>(
    c: &Chart,
    ctx: &mut Axes<'a, DB, X>,
) -> std::result::Result<bool, String> {
    let mut has_legend = false;
    for (i, s) in c.series.iter().enumerate() {
        let col = palette(s.color.unwrap_or(i));
        let stroke = if s.highlight { 4 } else { 2 };
        let marker = if s.highlight { 6 } else { 4 };
        let line_style = col.stroke_width(stroke);
        let segs = segments(&s.points, c.log_x);
        let bars = s
            .points
            .iter()
            .zip(&s.errors)
            .filter(|(p, e)| e.is_finite() && **e > 0.0 && c.x_ok(p.0) && p.1.is_finite());
        for (&(x, y), &e) in bars {
            ctx.draw_series(LineSeries::new(
                [(x, y - e), (x, y + e)],
                col.stroke_width(2),
            ))
            .map_err(es)?;
            for end in [y - e, y + e] {
                ctx.draw_series(std::iter::once(
                    EmptyElement::at((x, end))
                        + PathElement::new(vec![(-5, 0), (5, 0)], col.stroke_width(2)),
                ))
                .map_err(es)?;
            }
        }
        if s.kind != Kind::Points {
            for seg in &segs {
                ctx.draw_series(LineSeries::new(seg.iter().copied(), line_style))
                    .map_err(es)?;
            }
        }
        if s.kind != Kind::Line {
            let edge = if s.highlight { BLACK } else { col };
            ctx.draw_series(segs.iter().flatten().map(|&p| {
                EmptyElement::at(p)
                    + Circle::new((0, 0), marker, col.filled())
                    + Circle::new((0, 0), marker, edge.stroke_width(1))
            }))
            .map_err(es)?;
        }
        if !s.name.is_empty() {
            has_legend = true;
            let anno = ctx
                .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                .map_err(es)?
                .label(s.name.as_str());
            match s.kind {
                Kind::Line => {
                    anno.legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 22, y)], line_style)
                    });
                }
                Kind::Points => {
                    anno.legend(move |(x, y)| Circle::new((x + 11, y), marker, col.filled()));
                }
                Kind::LinePoints => {
                    anno.legend(move |(x, y)| {
                        EmptyElement::at((x, y))
                            + PathElement::new(vec![(0, 0), (22, 0)], line_style)
                            + Circle::new((11, 0), marker, col.filled())
                    });
                }
            }
        }
    }

    Ok(has_legend)
}

/// The chart's vertical lines with their boxed labels.
fn draw_vlines<'a, DB: DrawingBackend + 'a, X: XAxis>(
    c: &Chart,
    ctx: &mut Axes<'a, DB, X>,
    xr: (f64, f64),
    yr: (f64, f64),
) -> std::result::Result<(), String> {
    for (x, label) in &c.vlines {
        if !(c.x_ok(*x) && *x >= xr.0 && *x <= xr.1) {
            continue;
        }
        let col = RGBColor(150, 0, 90);
        ctx.draw_series(LineSeries::new(
            vec![(*x, yr.0), (*x, yr.1)],
            col.stroke_width(2),
        ))
        .map_err(es)?;
        if !label.is_empty() {
            let place = if frac(*x, xr, c.log_x) > 0.75 {
                Place::TopRight(-6, 6)
            } else {
                Place::TopLeft(6, 6)
            };
            boxed_text(ctx.plotting_area(), (*x, yr.1), label, place, col)?;
        }
    }

    Ok(())
}

/// The chart's text annotations.
fn draw_annotations<'a, DB: DrawingBackend + 'a, X: XAxis>(
    c: &Chart,
    ctx: &mut Axes<'a, DB, X>,
    xr: (f64, f64),
) -> std::result::Result<(), String> {
    for (x, y, text) in &c.annotations {
        if !(c.x_ok(*x) && y.is_finite()) || text.is_empty() {
            continue;
        }
        let right = frac(*x, xr, c.log_x) > 0.8;
        let style = font(TICK_PX).pos(Pos::new(
            if right { HPos::Right } else { HPos::Left },
            VPos::Bottom,
        ));
        let dx = if right { -6 } else { 6 };
        ctx.draw_series(std::iter::once(
            EmptyElement::at((*x, *y)) + Text::new(text.clone(), (dx, -4), style),
        ))
        .map_err(es)?;
    }

    Ok(())
}

/// Several charts stacked vertically in one image, sharing nothing but the file (e.g. chute angle over bulk displacement; parameter over measured value against iteration).
pub fn save_stacked(
    charts: &[Chart],
    stem: &Path,
    width: u32,
    height_each: u32,
) -> Result<Vec<PathBuf>> {
    let n = charts.len().max(1);
    let height = height_each.max(50).saturating_mul(n as u32);
    render_both(stem, (width, height), &Stacked(charts))
}

/// Charts stacked vertically, one equal-height cell each.
struct Stacked<'a>(&'a [Chart]);

impl Figure for Stacked<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String> {
        root.fill(&WHITE).map_err(es)?;
        let n = self.0.len().max(1);
        for (chart, cell) in self.0.iter().zip(root.split_evenly((n, 1))) {
            draw_chart(chart, &cell)?;
        }
        Ok(())
    }
}

impl Figure for Chart {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String> {
        root.fill(&WHITE).map_err(es)?;
        draw_chart(self, root)
    }
}

impl Figure for SideView {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String> {
        root.fill(&WHITE).map_err(es)?;
        draw_side_view(self, root)
    }
}

// ---------------------------------------------------------------------------------------------
// SideView
// ---------------------------------------------------------------------------------------------

/// A fitted line of a [`SideView`]: two end points (m) and a label.
type FitLine = ((f64, f64), (f64, f64), String);

/// A side view of a particle packing: circles (x, z, radius) in metres projected on a vertical plane, optional fixture outlines as polylines, optional fitted lines; equal aspect ratio; axis in mm.
#[derive(Debug, Clone)]
#[must_use]
pub struct SideView {
    title: String,
    circles: Vec<(f64, f64, f64)>,
    values: Option<Vec<f64>>,
    outlines: Vec<(Vec<(f64, f64)>, String)>,
    fits: Vec<FitLine>,
    bounds: Option<(f64, f64, f64, f64)>,
    size: (u32, u32),
}

impl SideView {
    /// An empty side view with a title.
    pub fn new(title: &str) -> Self {
        Self {
            title: title.to_string(),
            circles: Vec::new(),
            values: None,
            outlines: Vec::new(),
            fits: Vec::new(),
            bounds: None,
            size: DEFAULT_SIZE,
        }
    }

    /// The particles as circles (x, z, radius) in metres, sand-coloured unless [`Self::particle_colors`] is set.
    pub fn particles(mut self, circles: Vec<(f64, f64, f64)>) -> Self {
        self.circles = circles;
        self
    }

    /// One scalar per particle (e.g. depth or speed), mapped to a viridis colour scale.
    pub fn particle_colors(mut self, values: Vec<f64>) -> Self {
        self.values = Some(values);
        self
    }

    /// A fixture wall as a polyline in metres, drawn in dark grey.
    pub fn outline(mut self, polyline: Vec<(f64, f64)>, label: &str) -> Self {
        self.outlines.push((polyline, label.to_string()));
        self
    }

    /// A red fitted line from `a` to `b` in metres, labelled at its middle (e.g. "32.1 deg").
    pub fn fit_line(mut self, a: (f64, f64), b: (f64, f64), label: &str) -> Self {
        self.fits.push((a, b, label.to_string()));
        self
    }

    /// The visible region in metres (else from the data); widened to keep the aspect ratio equal.
    pub fn bounds(mut self, xmin: f64, xmax: f64, zmin: f64, zmax: f64) -> Self {
        self.bounds = Some((xmin, xmax, zmin, zmax));
        self
    }

    /// Image size in pixels (default 1000x650).
    pub fn size(mut self, w: u32, h: u32) -> Self {
        self.size = (w, h);
        self
    }

    /// Writes `<stem>.png` and `<stem>.svg`, creating parent directories; returns both paths.
    pub fn save(&self, stem: &Path) -> Result<Vec<PathBuf>> {
        render_both(stem, self.size, self)
    }

    /// Data bounds in mm (xmin, xmax, zmin, zmax), before the aspect correction.
    fn data_bounds_mm(&self) -> (f64, f64, f64, f64) {
        if let Some((x0, x1, z0, z1)) = self.bounds {
            if [x0, x1, z0, z1].iter().all(|v| v.is_finite()) && x0 < x1 && z0 < z1 {
                return (x0 * 1e3, x1 * 1e3, z0 * 1e3, z1 * 1e3);
            }
        }
        let (mut x0, mut x1, mut z0, mut z1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        let mut add = |x: f64, z: f64, r: f64| {
            if x.is_finite() && z.is_finite() && r.is_finite() {
                x0 = x0.min(x - r);
                x1 = x1.max(x + r);
                z0 = z0.min(z - r);
                z1 = z1.max(z + r);
            }
        };
        for &(x, z, r) in &self.circles {
            add(x, z, r.abs());
        }
        for (poly, _) in &self.outlines {
            for &(x, z) in poly {
                add(x, z, 0.0);
            }
        }
        for (a, b, _) in &self.fits {
            add(a.0, a.1, 0.0);
            add(b.0, b.1, 0.0);
        }
        if !x0.is_finite() {
            return (0.0, 100.0, 0.0, 100.0);
        }
        let (x0, x1) = pad_mm(x0 * 1e3, x1 * 1e3);
        let (z0, z1) = pad_mm(z0 * 1e3, z1 * 1e3);
        (x0, x1, z0, z1)
    }
}

fn pad_mm(lo: f64, hi: f64) -> (f64, f64) {
    let span = hi - lo;
    if span <= 1e-9 {
        (lo - 5.0, hi + 5.0)
    } else {
        (lo - 0.04 * span, hi + 0.04 * span)
    }
}

/// Viridis colour scale, `t` in [0, 1].
fn viridis(t: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let f = t * (STOPS.len() - 1) as f64;
    let i = (f.floor() as usize).min(STOPS.len() - 2);
    let u = f - i as f64;
    let lerp = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * u).round() as u8;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    RGBColor(lerp(a.0, b.0), lerp(a.1, b.1), lerp(a.2, b.2))
}

fn darker(c: RGBColor) -> RGBColor {
    RGBColor(
        (c.0 as f64 * 0.55) as u8,
        (c.1 as f64 * 0.55) as u8,
        (c.2 as f64 * 0.55) as u8,
    )
}

/// Width of the colour bar on the right of a coloured side view (bar plus tick labels).
const COLORBAR_AREA: u32 = 90;

fn draw_side_view<DB: DrawingBackend>(
    v: &SideView,
    root: &DrawingArea<DB, Shift>,
) -> std::result::Result<(), String> {
    let mut area = if v.title.is_empty() {
        root.clone()
    } else {
        root.margin(10, 0, 0, 0)
            .titled(&v.title, font(TITLE_PX))
            .map_err(es)?
    };
    let range = v.values.as_ref().and_then(|vals| {
        let (lo, hi) = vals
            .iter()
            .filter(|x| x.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
                (l.min(x), h.max(x))
            });
        lo.is_finite().then_some((lo, hi))
    });
    let bar_area = if range.is_some() {
        let (w, _) = area.dim_in_pixel();
        let (main, bar) = area.split_horizontally(w.saturating_sub(COLORBAR_AREA));
        area = main;
        Some(bar)
    } else {
        None
    };

    let (bx0, bx1, bz0, bz1) = v.data_bounds_mm();
    let (margin, x_area, y_area) = (12u32, 56u32, 80u32);
    let build = |xr: (f64, f64), zr: (f64, f64)| {
        ChartBuilder::on(&area)
            .margin(margin)
            .margin_right(24)
            .x_label_area_size(x_area)
            .y_label_area_size(y_area)
            .build_cartesian_2d(xr.0..xr.1, zr.0..zr.1)
            .map_err(es)
    };
    // The plotting area's pixel size does not depend on the ranges: measure it, then widen the
    // data range along one axis so that one mm is the same number of pixels on both axes.
    let (pw, ph) = build((bx0, bx1), (bz0, bz1))?
        .plotting_area()
        .dim_in_pixel();
    let (pw, ph) = (pw.max(1) as f64, ph.max(1) as f64);
    let scale = (pw / (bx1 - bx0)).min(ph / (bz1 - bz0)); // px per mm
    let (cx, cz) = (0.5 * (bx0 + bx1), 0.5 * (bz0 + bz1));
    let (hx, hz) = (0.5 * pw / scale, 0.5 * ph / scale);
    // Keep the bottom of the data at the bottom when widening vertically (piles sit on a floor).
    let zr = if ph / scale > (bz1 - bz0) + 1e-9 {
        (bz0, bz0 + 2.0 * hz)
    } else {
        (cz - hz, cz + hz)
    };
    let xr = (cx - hx, cx + hx);
    let mut ctx = build(xr, zr)?;

    let xs = nice_step(xr.0, xr.1, X_TICKS);
    let zs = nice_step(zr.0, zr.1, Y_TICKS);
    let xf = move |t: &f64| fmt_linear(*t, xs);
    let zf = move |t: &f64| fmt_linear(*t, zs);
    ctx.configure_mesh()
        .x_desc("x [mm]")
        .y_desc("z [mm]")
        .axis_desc_style(font(LABEL_PX))
        .label_style(font(TICK_PX))
        .bold_line_style(GRID_BOLD)
        .light_line_style(GRID_LIGHT)
        .max_light_lines(1)
        .axis_style(DARK_GREY)
        .x_labels(X_TICKS)
        .y_labels(Y_TICKS)
        .x_label_formatter(&xf)
        .y_label_formatter(&zf)
        .draw()
        .map_err(es)?;

    draw_particles(v, &mut ctx, range, scale, (xr, zr))?;

    let mut has_legend = false;
    for (poly, label) in &v.outlines {
        let mm: Vec<(f64, f64)> = poly
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .map(|p| (p.0 * 1e3, p.1 * 1e3))
            .collect();
        let style = DARK_GREY.stroke_width(3);
        let anno = ctx.draw_series(LineSeries::new(mm, style)).map_err(es)?;
        if !label.is_empty() {
            has_legend = true;
            anno.label(label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], style));
        }
    }

    draw_fits(v, &mut ctx)?;

    if has_legend {
        let pts = v.circles.iter().map(|c| (c.0 * 1e3, c.1 * 1e3));
        draw_legend(&mut ctx, legend_corner(pts, xr, zr, false))?;
    }

    if let (Some(bar), Some((lo, hi))) = (bar_area, range) {
        draw_colorbar(&bar, lo, hi, (margin + 4) as i32, (margin + x_area) as i32)?;
    }
    Ok(())
}

/// The side view's particles, in mm: a filled circle each (coloured by its value when the view
/// has values in `range`), with a thin darker edge when the circle is big enough to show it.
fn draw_particles<'a, DB: DrawingBackend + 'a>(
    v: &SideView,
    ctx: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    range: Option<(f64, f64)>,
    scale: f64,
    (xr, zr): ((f64, f64), (f64, f64)),
) -> std::result::Result<(), String> {
    let color_of = |i: usize| -> RGBColor {
        match (&v.values, range) {
            (Some(vals), Some((lo, hi))) => {
                let t = vals
                    .get(i)
                    .map_or(0.0, |&x| if hi > lo { (x - lo) / (hi - lo) } else { 0.5 });
                viridis(t)
            }
            _ => SAND,
        }
    };
    let px_radius = |r: f64| ((r.abs() * 1e3 * scale).round() as i32).max(1);
    let visible = |x: f64, z: f64, r: f64| {
        x.is_finite()
            && z.is_finite()
            && r.is_finite()
            && x * 1e3 + r.abs() * 1e3 >= xr.0
            && x * 1e3 - r.abs() * 1e3 <= xr.1
            && z * 1e3 + r.abs() * 1e3 >= zr.0
            && z * 1e3 - r.abs() * 1e3 <= zr.1
    };
    ctx.draw_series(
        v.circles
            .iter()
            .enumerate()
            .filter(|(_, &(x, z, r))| visible(x, z, r))
            .map(|(i, &(x, z, r))| {
                let col = color_of(i);
                let rp = px_radius(r);
                let edge = if rp >= 2 { darker(col) } else { col };
                EmptyElement::at((x * 1e3, z * 1e3))
                    + Circle::new((0, 0), rp, col.filled())
                    + Circle::new((0, 0), rp, edge.stroke_width(1))
            }),
    )
    .map_err(es)?;
    Ok(())
}

/// The side view's fitted lines (mm), each label on the side away from the pile below it.
fn draw_fits<'a, DB: DrawingBackend + 'a>(
    v: &SideView,
    ctx: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
) -> std::result::Result<(), String> {
    for (a, b, label) in &v.fits {
        if ![a.0, a.1, b.0, b.1].iter().all(|t| t.is_finite()) {
            continue;
        }
        let (a, b) = ((a.0 * 1e3, a.1 * 1e3), (b.0 * 1e3, b.1 * 1e3));
        ctx.draw_series(LineSeries::new(vec![a, b], FIT_RED.stroke_width(3)))
            .map_err(es)?;
        if !label.is_empty() {
            let mid = (0.5 * (a.0 + b.0), 0.5 * (a.1 + b.1));
            // Put the label on the upper side of the line (away from a pile below it).
            let (dx, dy) = (b.0 - a.0, -(b.1 - a.1)); // pixel directions (equal scales)
            let len = dx.hypot(dy);
            let (nx, ny) = if len > 0.0 {
                let (nx, ny) = (-dy / len, dx / len);
                if ny > 0.0 || (ny == 0.0 && nx < 0.0) {
                    (-nx, -ny)
                } else {
                    (nx, ny)
                }
            } else {
                (0.0, -1.0)
            };
            boxed_text(
                ctx.plotting_area(),
                mid,
                label,
                Place::Away(nx, ny, 8.0),
                FIT_RED,
            )?;
        }
    }
    Ok(())
}

/// A vertical viridis colour bar with the value range written beside it.
fn draw_colorbar<DB: DrawingBackend>(
    bar: &DrawingArea<DB, Shift>,
    lo: f64,
    hi: f64,
    top: i32,
    bottom_gap: i32,
) -> std::result::Result<(), String> {
    let (_, h) = bar.dim_in_pixel();
    let (x0, x1) = (4, 22);
    let (y0, y1) = (top, h as i32 - bottom_gap);
    if y1 <= y0 + 10 {
        return Ok(());
    }
    let n = (y1 - y0).max(1);
    for i in 0..n {
        let t = 1.0 - i as f64 / n as f64;
        bar.draw(&Rectangle::new(
            [(x0, y0 + i), (x1, y0 + i + 1)],
            viridis(t).filled(),
        ))
        .map_err(es)?;
    }
    bar.draw(&Rectangle::new(
        [(x0, y0), (x1, y1)],
        DARK_GREY.stroke_width(1),
    ))
    .map_err(es)?;
    let step = nice_step(lo, hi, 6);
    let style = font(TICK_PX).pos(Pos::new(HPos::Left, VPos::Center));
    let labels: Vec<(i32, String)> = if hi > lo {
        let mut out = Vec::new();
        let mut t = (lo / step).ceil() * step;
        while t <= hi + 1e-9 * step && out.len() < 20 {
            let y = y1 - ((t - lo) / (hi - lo) * (y1 - y0) as f64).round() as i32;
            out.push((y, fmt_linear(t, step)));
            t += step;
        }
        out
    } else {
        vec![((y0 + y1) / 2, fmt_linear(lo, step))]
    };
    for (y, text) in labels {
        bar.draw(&PathElement::new(vec![(x1, y), (x1 + 4, y)], DARK_GREY))
            .map_err(es)?;
        bar.draw(&Text::new(text, (x1 + 9, y), style.clone()))
            .map_err(es)?;
    }
    Ok(())
}
