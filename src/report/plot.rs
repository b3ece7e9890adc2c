//! The pictures a surveyor looks at, as PNG: line charts ([`line_chart`]), raster maps with
//! colour bars ([`raster_panels`]) and overlaid histograms ([`histogram`]).
//!
//! Every function renders into an in-memory RGB buffer, encodes it with `png` and writes the
//! file atomically ([`crate::io::atomic::write_atomic`]), so a failed plot leaves no partial
//! file. `plotters` draws the axes, grid lines, series and bars; text is drawn here with
//! `ab_glyph` from DejaVu Sans embedded in the binary (the `dejavu` crate), because plotters'
//! own ab_glyph text path ignores glyph side bearings and spaces letters unevenly. No system
//! font library is needed and the pictures look the same on every machine.
//!
//! Bad data does not panic. Non-finite values are skipped (a line breaks at them); a plot with
//! nothing finite to show says "no data"; a zero range is widened around its value.
//! Structurally broken input (a raster whose value count is not width × height, a cell size
//! that is not positive) is an [`Error::Internal`]: it is the caller's bug, not the survey's.
//!
//! Sizes: charts and histograms are [`CHART_WIDTH`] × [`CHART_HEIGHT`] pixels; each raster map
//! has its longest side at most [`MAX_PANEL_PX`] pixels (larger rasters are block-averaged,
//! smaller ones enlarged with square cells), and a picture never exceeds [`MAX_IMAGE_PIXELS`].

use std::path::Path;
use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use crate::{Error, Result};

/// Width of a line chart or histogram, pixels.
pub const CHART_WIDTH: u32 = 1200;
/// Height of a line chart or histogram, pixels.
pub const CHART_HEIGHT: u32 = 700;
/// The longest side of one raster map, pixels.
pub const MAX_PANEL_PX: u32 = 900;
/// The most pixels one picture may have (3 bytes each while it is drawn).
pub const MAX_IMAGE_PIXELS: u64 = 12_000_000;
/// The most bins a histogram draws.
pub const MAX_BINS: usize = 1000;
/// The colour of raster cells without data.
pub const NO_DATA_RGB: [u8; 3] = [200, 200, 200];

/// The family name under which the embedded font is registered with plotters.
const FONT: &str = "sans-serif";
// Font sizes in pixels per em (as CSS font-size).
const TITLE_PX: f32 = 24.0;
const PANEL_TITLE_PX: f32 = 20.0;
const DESC_PX: f32 = 18.0;
const TICK_PX: f32 = 16.0;
const LEGEND_PX: f32 = 16.0;
const INK: [u8; 3] = [20, 20, 20];
const GRID: RGBColor = RGBColor(225, 225, 225);
const AXIS: RGBColor = RGBColor(40, 40, 40);
const FRAME: [u8; 3] = [40, 40, 40];
const TICK_LEN: i64 = 6;
/// Matplotlib's "tab10", the series colours (cycled past ten series).
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

type DrawResult<T = ()> = std::result::Result<T, Box<dyn std::error::Error>>;

/// One line of a line chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// The legend entry; an empty name has none.
    pub name: String,
    /// (x, y) in drawing order; a non-finite coordinate breaks the line there.
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A named series.
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Series {
        Series {
            name: name.into(),
            points,
        }
    }
}

/// A north-up grid of values: row 0 is the southern-most row (least y), column 0 the western-most
/// (least x); NaN means no data.
#[derive(Debug, Clone, PartialEq)]
pub struct Raster {
    /// x, y of the lower-left (south-west) corner of cell (0, 0), m.
    pub origin: [f64; 2],
    /// The side of a (square) cell, m.
    pub cell: f64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major values, `width * height` of them: index `row * width + col`.
    pub values: Vec<f32>,
}

impl Raster {
    /// A raster with no data (all NaN).
    ///
    /// # Panics
    /// If `width * height` overflows `usize`.
    pub fn new(origin: [f64; 2], cell: f64, width: usize, height: usize) -> Raster {
        let n = width
            .checked_mul(height)
            .expect("raster width * height overflows usize");
        Raster {
            origin,
            cell,
            width,
            height,
            values: vec![f32::NAN; n],
        }
    }

    /// The index of (`col`, `row`) in [`Raster::values`], `None` outside the grid.
    pub fn index(&self, col: usize, row: usize) -> Option<usize> {
        (col < self.width && row < self.height).then(|| row * self.width + col)
    }

    /// The value of (`col`, `row`) (NaN: no data), `None` outside the grid.
    pub fn get(&self, col: usize, row: usize) -> Option<f32> {
        self.index(col, row)
            .and_then(|i| self.values.get(i).copied())
    }

    /// Sets the value of (`col`, `row`).
    ///
    /// # Panics
    /// If (`col`, `row`) is outside the grid, as slice indexing does.
    pub fn set(&mut self, col: usize, row: usize, value: f32) {
        let i = self.index(col, row).unwrap_or_else(|| {
            panic!(
                "raster cell ({col}, {row}) outside {} x {}",
                self.width, self.height
            )
        });
        self.values[i] = value;
    }

    /// The (col, row) of the cell holding the point (`x`, `y`), `None` outside the grid.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let c = ((x - self.origin[0]) / self.cell).floor();
        let r = ((y - self.origin[1]) / self.cell).floor();
        (c >= 0.0 && r >= 0.0 && c < self.width as f64 && r < self.height as f64)
            .then_some((c as usize, r as usize))
    }

    /// The centre (x, y) of cell (`col`, `row`), m.
    pub fn cell_centre(&self, col: usize, row: usize) -> [f64; 2] {
        [
            self.origin[0] + (col as f64 + 0.5) * self.cell,
            self.origin[1] + (row as f64 + 0.5) * self.cell,
        ]
    }

    /// The least and greatest finite value, `None` when no value is finite.
    pub fn finite_range(&self) -> Option<(f32, f32)> {
        self.values
            .iter()
            .filter(|v| v.is_finite())
            .fold(None, |acc, &v| match acc {
                None => Some((v, v)),
                Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
            })
    }

    /// Why this raster cannot be drawn, if it cannot.
    fn check(&self) -> std::result::Result<(), String> {
        if Some(self.values.len()) != self.width.checked_mul(self.height) {
            return Err(format!(
                "{} values for {} x {} cells",
                self.values.len(),
                self.width,
                self.height
            ));
        }
        if !(self.cell.is_finite() && self.cell > 0.0) {
            return Err(format!("cell size {} is not a positive length", self.cell));
        }
        let far = [
            self.origin[0] + self.width as f64 * self.cell,
            self.origin[1] + self.height as f64 * self.cell,
        ];
        if !self.origin.iter().chain(&far).all(|v| v.is_finite()) {
            return Err(format!(
                "origin {:?} with {} x {} cells of {} m is not a finite extent",
                self.origin, self.width, self.height, self.cell
            ));
        }
        Ok(())
    }
}

/// How values map to colours.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColourScale {
    /// Viridis (dark purple → blue → green → yellow), from the least to the greatest finite value
    /// (or the panel's range): for magnitudes such as THU and TVU.
    Sequential,
    /// Blue → white → red, symmetric about 0 (±the greatest magnitude of the values or of the
    /// panel's range): for signed differences.
    Diverging,
}

/// Matplotlib's viridis at 0, 1/8, ..., 1.
const VIRIDIS: [[u8; 3]; 9] = [
    [68, 1, 84],
    [72, 40, 120],
    [62, 73, 137],
    [49, 104, 142],
    [38, 130, 142],
    [31, 158, 137],
    [53, 183, 121],
    [110, 206, 88],
    [253, 231, 37],
];

/// ColorBrewer's RdBu, reversed (blue for negative), at 0, 1/8, ..., 1.
const BLUE_WHITE_RED: [[u8; 3]; 9] = [
    [33, 102, 172],
    [67, 147, 195],
    [146, 197, 222],
    [209, 229, 240],
    [247, 247, 247],
    [253, 219, 199],
    [244, 165, 130],
    [214, 96, 77],
    [178, 24, 43],
];

impl ColourScale {
    /// The colour at `t` in [0, 1] along the scale (clamped; NaN gives [`NO_DATA_RGB`]).
    pub fn colour(self, t: f64) -> [u8; 3] {
        if t.is_nan() {
            return NO_DATA_RGB;
        }
        let stops = match self {
            ColourScale::Sequential => &VIRIDIS,
            ColourScale::Diverging => &BLUE_WHITE_RED,
        };
        let x = t.clamp(0.0, 1.0) * (stops.len() - 1) as f64;
        let i = (x.floor() as usize).min(stops.len() - 2);
        let f = x - i as f64;
        let (a, b) = (stops[i], stops[i + 1]);
        std::array::from_fn(|k| (a[k] as f64 + (b[k] as f64 - a[k] as f64) * f).round() as u8)
    }

    /// The colour range for finite values spanning `data` (`None`: no finite value) and an
    /// optional requested range (ignored unless both ends are finite).
    fn range(self, requested: Option<(f64, f64)>, data: Option<(f64, f64)>) -> (f64, f64) {
        let (lo, hi) = match requested {
            Some((a, b)) if a.is_finite() && b.is_finite() && (b - a).is_finite() => {
                (a.min(b), a.max(b))
            }
            _ => data.unwrap_or((0.0, 1.0)),
        };
        match self {
            ColourScale::Sequential => widen((lo, hi), 0.0).unwrap_or((0.0, 1.0)),
            ColourScale::Diverging => {
                let m = lo.abs().max(hi.abs());
                let m = if m.is_finite() && m > 0.0 { m } else { 1.0 };
                (-m, m)
            }
        }
    }
}

/// One raster map of [`raster_panels`].
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    /// Shown above the map.
    pub title: String,
    /// The values.
    pub raster: &'a Raster,
    /// How values map to colours.
    pub scale: ColourScale,
    /// The colour range (values beyond it take the end colours); `None`: from the data.
    pub range: Option<(f64, f64)>,
}

impl<'a> Panel<'a> {
    /// A panel whose colour range comes from its data.
    pub fn new(title: impl Into<String>, raster: &'a Raster, scale: ColourScale) -> Panel<'a> {
        Panel {
            title: title.into(),
            raster,
            scale,
            range: None,
        }
    }

    /// The same panel with the colour range fixed to `lo..hi` (to compare panels on one scale).
    pub fn with_range(mut self, lo: f64, hi: f64) -> Panel<'a> {
        self.range = Some((lo, hi));
        self
    }
}

/// A line chart (σ east/north/up across the swath, residuals along a strip, ...), with a legend,
/// axis labels and grid lines, [`CHART_WIDTH`] × [`CHART_HEIGHT`] pixels. Give units in the
/// labels, e.g. "σ (m)". Non-finite points break their line; a chart without any finite point
/// says "no data".
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<()> {
    let fonts = fonts()?;
    let mut canvas = Canvas::new(CHART_WIDTH, CHART_HEIGHT);
    let labels = draw_line_chart(&mut canvas, fonts, title, x_label, y_label, series)
        .map_err(|e| drawing_error(path, e))?;
    canvas.write_labels(fonts, &labels);
    canvas.save(path)
}

/// Overlaid histograms (residuals before and after an adjustment, ...): semi-transparent bars on
/// shared bins over the finite values of all series, counts on y, and a legend with each
/// series' count, mean and standard deviation. `bins` = 0 chooses a count from the data; at most
/// [`MAX_BINS`] are drawn.
pub fn histogram(
    path: &Path,
    title: &str,
    x_label: &str,
    series: &[(&str, &[f64])],
    bins: usize,
) -> Result<()> {
    let fonts = fonts()?;
    let mut canvas = Canvas::new(CHART_WIDTH, CHART_HEIGHT);
    let labels = draw_histogram(&mut canvas, fonts, title, x_label, series, bins)
        .map_err(|e| drawing_error(path, e))?;
    canvas.write_labels(fonts, &labels);
    canvas.save(path)
}

/// One or more raster maps side by side (three to a row), north up with square cells, each
/// with its own colour bar labelled with `unit`. Axes are easting and northing in metres,
/// relative to a round origin named in the axis label (e.g. "easting − 512000 (m)"). Cells
/// without data are grey (a swatch under the colour bar says so); a map without any finite
/// value says "no data".
pub fn raster_panels(path: &Path, title: &str, unit: &str, panels: &[Panel]) -> Result<()> {
    let fonts = fonts()?;
    let plan = plan_panels(fonts, title, unit, panels)?;
    let mut canvas = Canvas::new(plan.width, plan.height);
    let labels = draw_panels(&mut canvas, &plan, title, unit, panels);
    canvas.write_labels(fonts, &labels);
    canvas.save(path)
}

// ---------------------------------------------------------------------------------------------
// Fonts and text.

/// The embedded faces.
struct Fonts {
    regular: FontRef<'static>,
    bold: FontRef<'static>,
}

/// Loads the embedded font once; also registers it with plotters, which lays out its (empty)
/// tick labels with it.
fn fonts() -> Result<&'static Fonts> {
    static FONTS: OnceLock<Option<Fonts>> = OnceLock::new();
    FONTS
        .get_or_init(|| {
            register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).ok()?;
            Some(Fonts {
                regular: FontRef::try_from_slice(dejavu::sans::regular()).ok()?,
                bold: FontRef::try_from_slice(dejavu::sans::bold()).ok()?,
            })
        })
        .as_ref()
        .ok_or_else(|| Error::Internal("the embedded DejaVu Sans font could not be loaded".into()))
}

/// Where a text's anchor point sits on it, along one direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Align {
    /// Left edge, or top.
    Start,
    Middle,
    /// Right edge, or bottom.
    End,
}

/// How one text is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Style {
    px: f32,
    bold: bool,
    /// Along the text, then across it.
    align: (Align, Align),
    /// Turned to read from bottom to top (a y-axis label).
    upwards: bool,
}

impl Style {
    fn new(px: f32, along: Align, across: Align) -> Style {
        Style {
            px,
            bold: false,
            align: (along, across),
            upwards: false,
        }
    }
    fn bold(self) -> Style {
        Style { bold: true, ..self }
    }
    fn upwards(self) -> Style {
        Style {
            upwards: true,
            ..self
        }
    }
}

/// A text to draw at an anchor point, in picture pixels.
#[derive(Debug, Clone, PartialEq)]
struct Label {
    text: String,
    at: (i64, i64),
    style: Style,
}

fn label(text: impl Into<String>, at: (i64, i64), style: Style) -> Label {
    Label {
        text: text.into(),
        at,
        style,
    }
}

impl Fonts {
    fn face(&self, bold: bool) -> &FontRef<'static> {
        if bold { &self.bold } else { &self.regular }
    }

    /// The ab_glyph scale (line height) for `px` pixels per em.
    fn scale(&self, bold: bool, px: f32) -> PxScale {
        let f = self.face(bold);
        let em = f.units_per_em().unwrap_or(2048.0);
        PxScale::from(px * f.height_unscaled() / em)
    }

    /// The advance width of `text`, pixels.
    fn width(&self, text: &str, px: f32, bold: bool) -> u32 {
        let f = self.face(bold).as_scaled(self.scale(bold, px));
        let mut x = 0.0;
        let mut prev = None;
        for c in text.chars() {
            let id = f.glyph_id(c);
            if let Some(p) = prev {
                x += f.kern(p, id);
            }
            x += f.h_advance(id);
            prev = Some(id);
        }
        x.ceil() as u32
    }

    /// Renders `l` into `canvas`, blending glyph coverage over what is there.
    fn draw(&self, canvas: &mut Canvas, l: &Label) {
        let s = l.style;
        let f = self.face(s.bold).as_scaled(self.scale(s.bold, s.px));
        let w = self.width(&l.text, s.px, s.bold) as f32;
        let (ascent, height) = (f.ascent(), f.ascent() - f.descent());
        let u0 = match s.align.0 {
            Align::Start => 0.0,
            Align::Middle => -w / 2.0,
            Align::End => -w,
        };
        let v0 = match s.align.1 {
            Align::Start => 0.0,
            Align::Middle => -height / 2.0,
            Align::End => -height,
        };
        let baseline = (v0 + ascent).round();
        let mut x = u0.round();
        let mut prev = None;
        for c in l.text.chars() {
            let id = f.glyph_id(c);
            if let Some(p) = prev {
                x += f.kern(p, id);
            }
            prev = Some(id);
            let glyph = id.with_scale_and_position(f.scale(), point(x, baseline));
            x += f.h_advance(id);
            let Some(outline) = f.outline_glyph(glyph) else {
                continue;
            };
            let b = outline.px_bounds();
            outline.draw(|gx, gy, coverage| {
                let (u, v) = (b.min.x as i64 + gx as i64, b.min.y as i64 + gy as i64);
                let (px, py) = if s.upwards {
                    (l.at.0 + v, l.at.1 - u)
                } else {
                    (l.at.0 + u, l.at.1 + v)
                };
                canvas.blend(px, py, INK, coverage);
            });
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Canvas.

fn drawing_error(path: &Path, e: Box<dyn std::error::Error>) -> Error {
    Error::Internal(format!("drawing {}: {e}", path.display()))
}

/// An RGB picture in memory.
struct Canvas {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

impl Canvas {
    /// A white picture.
    fn new(width: u32, height: u32) -> Canvas {
        Canvas {
            width,
            height,
            rgb: vec![255; width as usize * height as usize * 3],
        }
    }

    /// A plotters drawing area over the whole picture.
    fn area(&mut self) -> Area<'_> {
        BitMapBackend::with_buffer(&mut self.rgb, (self.width, self.height)).into_drawing_area()
    }

    fn offset(&self, x: i64, y: i64) -> Option<usize> {
        (x >= 0 && y >= 0 && x < self.width as i64 && y < self.height as i64)
            .then(|| (y as usize * self.width as usize + x as usize) * 3)
    }

    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if let Some(i) = self.offset(x, y) {
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Mixes `c` over the pixel with weight `alpha` in [0, 1].
    fn blend(&mut self, x: i64, y: i64, c: [u8; 3], alpha: f32) {
        if let Some(i) = self.offset(x, y) {
            let a = alpha.clamp(0.0, 1.0);
            for (old, new) in self.rgb[i..i + 3].iter_mut().zip(c) {
                let o = *old as f32;
                *old = (o + (new as f32 - o) * a).round() as u8;
            }
        }
    }

    fn fill(&mut self, r: Rect, c: [u8; 3]) {
        for y in r.y..r.bottom() {
            for x in r.x..r.right() {
                self.put(x, y, c);
            }
        }
    }

    /// A one-pixel outline just outside `r`.
    fn frame(&mut self, r: Rect, c: [u8; 3]) {
        let (x0, y0, x1, y1) = (r.x - 1, r.y - 1, r.right(), r.bottom());
        for x in x0..=x1 {
            self.put(x, y0, c);
            self.put(x, y1, c);
        }
        for y in y0..=y1 {
            self.put(x0, y, c);
            self.put(x1, y, c);
        }
    }

    fn write_labels(&mut self, fonts: &Fonts, labels: &[Label]) {
        for l in labels.iter().filter(|l| !l.text.is_empty()) {
            fonts.draw(self, l);
        }
    }

    fn png(&self) -> Result<Vec<u8>> {
        let err = |e: png::EncodingError| Error::Internal(format!("encoding PNG: {e}"));
        let mut out = Vec::new();
        let mut encoder = png::Encoder::new(&mut out, self.width, self.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().map_err(err)?;
        writer.write_image_data(&self.rgb).map_err(err)?;
        writer.finish().map_err(err)?;
        Ok(out)
    }

    fn save(&self, path: &Path) -> Result<()> {
        crate::io::atomic::write_atomic(path, &self.png()?)
    }
}

/// A pixel rectangle: top-left corner and size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Rect {
    x: i64,
    y: i64,
    w: u32,
    h: u32,
}

impl Rect {
    fn right(&self) -> i64 {
        self.x + self.w as i64
    }
    fn bottom(&self) -> i64 {
        self.y + self.h as i64
    }
    fn centre_x(&self) -> i64 {
        self.x + self.w as i64 / 2
    }
    fn centre_y(&self) -> i64 {
        self.y + self.h as i64 / 2
    }
    fn moved(self, dx: i64, dy: i64) -> Rect {
        Rect {
            x: self.x + dx,
            y: self.y + dy,
            ..self
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Numbers and ticks.

/// The least and greatest of the finite values, `None` when there are none.
fn finite_bounds(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// `lo..hi` widened by `frac` of its span on each side; a zero span is widened around its value.
/// `None` when the span is not a finite number.
fn widen((lo, hi): (f64, f64), frac: f64) -> Option<(f64, f64)> {
    let span = hi - lo;
    if !span.is_finite() || span < 0.0 {
        return None;
    }
    let pad = if span > 0.0 {
        span * frac
    } else {
        let d = lo.abs() * 0.1;
        if d.is_normal() { d } else { 1.0 }
    };
    let (a, b) = (lo - pad, hi + pad);
    (a.is_finite() && b.is_finite() && (b - a).is_finite() && b > a).then_some((a, b))
}

/// A round step (1, 2 or 5 × 10^k) giving about `target` intervals over `span`.
fn nice_step(span: f64, target: usize) -> f64 {
    let raw = span / target.max(1) as f64;
    if !(raw.is_finite() && raw > 0.0) {
        return f64::NAN;
    }
    let mag = 10f64.powf(raw.log10().floor());
    let m = raw / mag;
    let nice = if m <= 1.0 + 1e-9 {
        1.0
    } else if m <= 2.0 + 1e-9 {
        2.0
    } else if m <= 5.0 + 1e-9 {
        5.0
    } else {
        10.0
    };
    nice * mag
}

/// How tick labels (and statistics beside them) are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum NumberFormat {
    /// Fixed point with this many decimals.
    Fixed(usize),
    /// Scientific with this many mantissa decimals.
    Scientific(usize),
}

/// What an axis measures, which decides how its ticks are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Measure {
    /// Positions, angles, times: as many decimals as the step needs.
    Coordinate,
    /// Values such as σ or residuals: one decimal more below 1 (0.01 m steps read "0.050").
    Value,
    /// Counts: whole steps.
    Count,
}

impl NumberFormat {
    /// Labels for values of magnitude up to `max_abs` spaced `step` apart: integers from 1,
    /// decimals below (one more for a [`Measure::Value`]), scientific past 1e7 or below 1e-4.
    fn for_step(step: f64, max_abs: f64, measure: Measure) -> NumberFormat {
        if !(step.is_finite() && step > 0.0) {
            return NumberFormat::Fixed(3);
        }
        if max_abs >= 1e7 || (max_abs > 0.0 && max_abs < 1e-4) {
            let digits = (max_abs / step).log10().ceil();
            return NumberFormat::Scientific(if digits.is_finite() {
                digits.clamp(1.0, 6.0) as usize
            } else {
                2
            });
        }
        if step >= 1.0 - 1e-9 {
            NumberFormat::Fixed(0)
        } else {
            let needed = (-(step.log10() + 1e-9).floor()) as usize;
            NumberFormat::Fixed((needed + usize::from(measure == Measure::Value)).min(9))
        }
    }

    fn format(self, v: f64) -> String {
        let s = match self {
            NumberFormat::Fixed(d) => format!("{v:.d$}"),
            NumberFormat::Scientific(d) => format!("{v:.d$e}"),
        };
        // "-0.00" reads as a sign error; a real minus sign reads better than a hyphen.
        match s.strip_prefix('-') {
            Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
            Some(rest) => format!("−{rest}"),
            None => s,
        }
    }
}

/// Tick values and how to label them.
#[derive(Debug, Clone, PartialEq)]
struct Ticks {
    values: Vec<f64>,
    format: NumberFormat,
}

impl Ticks {
    /// Round ticks inside `lo..=hi`, about `target` intervals apart.
    fn new(lo: f64, hi: f64, target: usize, measure: Measure) -> Ticks {
        let mut step = nice_step(hi - lo, target);
        if measure == Measure::Count && step < 1.0 {
            step = 1.0;
        }
        let format = NumberFormat::for_step(step, lo.abs().max(hi.abs()), measure);
        let mut values = Vec::new();
        if step.is_finite() && step > 0.0 {
            let k0 = (lo / step - 1e-9).ceil();
            let k1 = (hi / step + 1e-9).floor();
            if k0.is_finite() && k1.is_finite() && k1 - k0 <= 200.0 {
                let mut k = k0;
                while k <= k1 {
                    let v = k * step;
                    values.push(if v.abs() < step * 1e-9 { 0.0 } else { v });
                    k += 1.0;
                }
            }
        }
        Ticks { values, format }
    }

    fn labels(&self) -> Vec<String> {
        self.values.iter().map(|&v| self.format.format(v)).collect()
    }

    fn max_label_width(&self, fonts: &Fonts) -> u32 {
        self.labels()
            .iter()
            .map(|s| fonts.width(s, TICK_PX, false))
            .max()
            .unwrap_or(0)
    }

    /// Keeps the ticks whose positions (from `pos`, pixels) are at least `gap` apart.
    fn thin(&mut self, gap: f64, pos: impl Fn(f64) -> f64) {
        let mut last = f64::NEG_INFINITY;
        self.values.retain(|&v| {
            let p = pos(v);
            let keep = (p - last).abs() >= gap;
            if keep {
                last = p;
            }
            keep
        });
    }
}

/// A linear f64 axis whose grid lines are exactly the given ticks.
struct TickAxis {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
}

impl TickAxis {
    fn new((lo, hi): (f64, f64), ticks: &Ticks) -> TickAxis {
        TickAxis {
            lo,
            hi,
            ticks: ticks.values.clone(),
        }
    }
}

impl Ranged for TickAxis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let t = (v - self.lo) / (self.hi - self.lo);
        let span = (limit.1 - limit.0) as f64;
        // Far outside values saturate; the plotting area clips them.
        let p = (span * t.clamp(-100.0, 100.0)).round();
        if p.is_finite() {
            limit.0 + p as i32
        } else {
            limit.0
        }
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            vec![]
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

/// Splits points into runs of finite points.
fn finite_runs(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut runs = vec![];
    let mut run = vec![];
    for &(x, y) in points {
        if x.is_finite() && y.is_finite() {
            run.push((x, y));
        } else if !run.is_empty() {
            runs.push(std::mem::take(&mut run));
        }
    }
    if !run.is_empty() {
        runs.push(run);
    }
    runs
}

// ---------------------------------------------------------------------------------------------
// Line chart and histogram.

const CHART_MARGIN: u32 = 16;
const CHART_TITLE_BAND: u32 = 52;

/// What a legend entry shows beside its text.
#[derive(Debug, Clone, Copy)]
enum Swatch {
    /// A line, with a dot where the series has markers.
    Line(RGBColor, bool),
    /// A semi-transparent box.
    Fill(RGBColor),
}

/// The axes of a chart: plotters draws grid, axis lines and tick marks on the data ranges; the
/// tick labels and axis names are drawn as [`Label`]s.
struct ChartFrame {
    x: (f64, f64),
    y: (f64, f64),
    x_ticks: Ticks,
    y_ticks: Ticks,
    y_band: u32,
    x_band: u32,
}

impl ChartFrame {
    fn new(fonts: &Fonts, x: ((f64, f64), Measure), y: ((f64, f64), Measure)) -> ChartFrame {
        let ((x, xm), (y, ym)) = (x, y);
        let x_ticks = Ticks::new(x.0, x.1, 10, xm);
        let y_ticks = Ticks::new(y.0, y.1, 8, ym);
        let y_band = y_ticks.max_label_width(fonts) + DESC_PX as u32 + 36;
        let x_band = TICK_PX as u32 + DESC_PX as u32 + 34;
        ChartFrame {
            x,
            y,
            x_ticks,
            y_ticks,
            y_band,
            x_band,
        }
    }

    /// Builds the plotters chart and draws its grid and axes.
    fn build<'a, 'b>(
        &self,
        root: &'a Area<'b>,
        title: &str,
    ) -> DrawResult<ChartContext<'a, BitMapBackend<'b>, Cartesian2d<TickAxis, TickAxis>>> {
        let top = if title.is_empty() {
            CHART_MARGIN + 8
        } else {
            CHART_TITLE_BAND
        };
        let mut chart = ChartBuilder::on(root)
            .margin(CHART_MARGIN)
            .margin_top(top)
            .margin_right(40)
            .x_label_area_size(self.x_band)
            .y_label_area_size(self.y_band)
            .build_cartesian_2d(
                TickAxis::new(self.x, &self.x_ticks),
                TickAxis::new(self.y, &self.y_ticks),
            )?;
        chart
            .configure_mesh()
            .bold_line_style(GRID)
            .light_line_style(TRANSPARENT)
            .axis_style(AXIS)
            .set_all_tick_mark_size(TICK_LEN as u32)
            .label_style((FONT, TICK_PX as u32))
            .x_label_formatter(&|_| String::new())
            .y_label_formatter(&|_| String::new())
            .draw()?;
        Ok(chart)
    }

    /// The title, tick labels and axis names around a plotting area `plot`.
    fn labels(
        &self,
        fonts: &Fonts,
        plot: Rect,
        title: &str,
        x_desc: &str,
        y_desc: &str,
    ) -> Vec<Label> {
        let mut out = vec![label(
            title,
            (CHART_WIDTH as i64 / 2, CHART_TITLE_BAND as i64 / 2 + 2),
            Style::new(TITLE_PX, Align::Middle, Align::Middle).bold(),
        )];
        let tick = |ax: (f64, f64), v: f64, len: u32| {
            ((v - ax.0) / (ax.1 - ax.0) * len as f64).round() as i64
        };
        for (&v, text) in self.x_ticks.values.iter().zip(self.x_ticks.labels()) {
            let x = plot.x + tick(self.x, v, plot.w);
            out.push(label(
                text,
                (x, plot.bottom() + TICK_LEN + 4),
                Style::new(TICK_PX, Align::Middle, Align::Start),
            ));
        }
        for (&v, text) in self.y_ticks.values.iter().zip(self.y_ticks.labels()) {
            let y = plot.bottom() - tick(self.y, v, plot.h);
            out.push(label(
                text,
                (plot.x - TICK_LEN - 6, y),
                Style::new(TICK_PX, Align::End, Align::Middle),
            ));
        }
        out.push(label(
            x_desc,
            (
                plot.centre_x(),
                plot.bottom() + TICK_LEN + 12 + TICK_PX as i64,
            ),
            Style::new(DESC_PX, Align::Middle, Align::Start),
        ));
        let y_w = self.y_ticks.max_label_width(fonts) as i64;
        out.push(label(
            y_desc,
            (plot.x - TICK_LEN - 6 - y_w - 14, plot.centre_y()),
            Style::new(DESC_PX, Align::Middle, Align::End).upwards(),
        ));
        out
    }
}

/// The pixel rectangle of a chart's plotting area.
fn plot_rect<X: Ranged, Y: Ranged>(
    chart: &ChartContext<'_, BitMapBackend<'_>, Cartesian2d<X, Y>>,
) -> Rect {
    let area = chart.plotting_area();
    let (x, y) = area.get_base_pixel();
    let (w, h) = area.dim_in_pixel();
    Rect {
        x: x as i64,
        y: y as i64,
        w,
        h,
    }
}

/// Draws a legend box in the corner of `plot` that hides the fewest of `points` (fractions of
/// the plot, 0..1 left to right and bottom to top); returns its texts.
fn legend(
    root: &Area,
    fonts: &Fonts,
    plot: Rect,
    entries: &[(String, Swatch)],
    points: &[(f64, f64)],
) -> DrawResult<Vec<Label>> {
    if entries.is_empty() {
        return Ok(vec![]);
    }
    let row = LEGEND_PX as i64 + 10;
    let text_w = entries
        .iter()
        .map(|(t, _)| fonts.width(t, LEGEND_PX, false))
        .max()
        .unwrap_or(0) as i64;
    let (w, h) = (
        12 + 30 + 10 + text_w + 14,
        8 + entries.len() as i64 * row + 8,
    );
    let inset = 12;
    // The box and a clearance of 10 pixels around it.
    let fw = (w + inset + 10) as f64 / plot.w.max(1) as f64;
    let fh = (h + inset + 10) as f64 / plot.h.max(1) as f64;
    // Corners first, then the middles of the top and bottom, then of the sides.
    const PLACES: [(Align, Align); 8] = [
        (Align::End, Align::Start),
        (Align::Start, Align::Start),
        (Align::End, Align::End),
        (Align::Start, Align::End),
        (Align::Middle, Align::Start),
        (Align::Middle, Align::End),
        (Align::End, Align::Middle),
        (Align::Start, Align::Middle),
    ];
    // The fraction interval a box of `f` covers at `a` (Start: left or top).
    let span = |a: Align, f: f64| match a {
        Align::Start => (0.0, f),
        Align::Middle => (0.5 - f / 2.0, 0.5 + f / 2.0),
        Align::End => (1.0 - f, 1.0),
    };
    let mut best = (PLACES[0], usize::MAX);
    for (ha, va) in PLACES {
        let (u0, u1) = span(ha, fw);
        // Fractions run bottom to top, the picture top to bottom.
        let (t0, t1) = span(va, fh);
        let (v0, v1) = (1.0 - t1, 1.0 - t0);
        let hidden = points
            .iter()
            .filter(|&&(u, v)| u >= u0 && u <= u1 && v >= v0 && v <= v1)
            .count();
        if hidden < best.1 {
            best = ((ha, va), hidden);
        }
        if hidden == 0 {
            break;
        }
    }
    let (ha, va) = best.0;
    let x0 = match ha {
        Align::Start => plot.x + inset,
        Align::Middle => plot.centre_x() - w / 2,
        Align::End => plot.right() - inset - w,
    };
    let y0 = match va {
        Align::Start => plot.y + inset,
        Align::Middle => plot.centre_y() - h / 2,
        Align::End => plot.bottom() - inset - h,
    };
    let p = |x: i64, y: i64| (x as i32, y as i32);
    root.draw(&Rectangle::new(
        [p(x0, y0), p(x0 + w, y0 + h)],
        WHITE.mix(0.9).filled(),
    ))?;
    root.draw(&Rectangle::new(
        [p(x0, y0), p(x0 + w, y0 + h)],
        RGBColor(170, 170, 170).stroke_width(1),
    ))?;
    let mut labels = vec![];
    for (i, (text, swatch)) in entries.iter().enumerate() {
        let cy = y0 + 8 + i as i64 * row + row / 2;
        let sx = x0 + 12;
        match *swatch {
            Swatch::Line(c, marker) => {
                root.draw(&PathElement::new(
                    [p(sx, cy), p(sx + 30, cy)],
                    c.stroke_width(2),
                ))?;
                if marker {
                    root.draw(&Circle::new(p(sx + 15, cy), 3, c.filled()))?;
                }
            }
            Swatch::Fill(c) => {
                let r = [p(sx, cy - 7), p(sx + 30, cy + 7)];
                root.draw(&Rectangle::new(r, c.mix(0.3).filled()))?;
                root.draw(&Rectangle::new(r, c.stroke_width(2)))?;
            }
        }
        labels.push(label(
            text.clone(),
            (sx + 40, cy),
            Style::new(LEGEND_PX, Align::Start, Align::Middle),
        ));
    }
    Ok(labels)
}

fn no_data_label(r: Rect) -> Label {
    label(
        "no data",
        (r.centre_x(), r.centre_y()),
        Style::new(DESC_PX + 4.0, Align::Middle, Align::Middle),
    )
}

fn draw_line_chart(
    canvas: &mut Canvas,
    fonts: &Fonts,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> DrawResult<Vec<Label>> {
    let finite: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| &s.points)
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    let xb = finite_bounds(finite.iter().map(|p| p.0));
    let yb = finite_bounds(finite.iter().map(|p| p.1));
    let (has_data, xr, yr) = match (xb, yb) {
        (Some(xb), Some(yb)) => {
            let xr = widen(xb, 0.0).ok_or("x values span more than a float can hold")?;
            let yr = widen(yb, 0.06).ok_or("y values span more than a float can hold")?;
            (true, xr, yr)
        }
        _ => (false, (0.0, 1.0), (0.0, 1.0)),
    };
    let frame = ChartFrame::new(fonts, (xr, Measure::Coordinate), (yr, Measure::Value));

    let root = canvas.area();
    let mut chart = frame.build(&root, title)?;
    let plot = plot_rect(&chart);
    let mut entries = vec![];
    for (i, s) in series.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let line = colour.stroke_width(2);
        let runs = finite_runs(&s.points);
        let markers = s.points.len() <= 40;
        chart.draw_series(
            runs.iter()
                .filter(|r| r.len() >= 2)
                .map(|r| PathElement::new(r.clone(), line)),
        )?;
        chart.draw_series(
            runs.iter()
                .filter(|r| markers || r.len() == 1)
                .flatten()
                .map(|&p| Circle::new(p, 3, colour.filled())),
        )?;
        if !s.name.is_empty() {
            entries.push((s.name.clone(), Swatch::Line(colour, markers)));
        }
    }
    let mut labels = frame.labels(fonts, plot, title, x_label, y_label);
    if has_data {
        // The lines, sampled between sparse points, to keep the legend off them.
        let sparse = finite.len() < 5000;
        let frac = |(x, y): (f64, f64)| ((x - xr.0) / (xr.1 - xr.0), (y - yr.0) / (yr.1 - yr.0));
        let mut fractions = vec![];
        for run in series.iter().flat_map(|s| finite_runs(&s.points)) {
            fractions.push(frac(run[0]));
            for w in run.windows(2) {
                let (a, b) = (frac(w[0]), frac(w[1]));
                let n = if sparse {
                    (((b.0 - a.0).abs() + (b.1 - a.1).abs()) * 100.0)
                        .ceil()
                        .min(200.0) as usize
                } else {
                    1
                };
                for k in 1..=n.max(1) {
                    let t = k as f64 / n.max(1) as f64;
                    fractions.push((a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t));
                }
            }
        }
        labels.extend(legend(&root, fonts, plot, &entries, &fractions)?);
    } else {
        labels.push(no_data_label(plot));
    }
    root.present()?;
    Ok(labels)
}

/// Count, mean and sample standard deviation of the finite values, and how many were not finite.
fn stats(values: &[f64]) -> (usize, f64, f64, usize) {
    let finite = values.iter().filter(|v| v.is_finite());
    let n = finite.clone().count();
    let mean = finite.clone().sum::<f64>() / n.max(1) as f64;
    let ss: f64 = finite.map(|v| (v - mean) * (v - mean)).sum();
    let sd = if n > 1 {
        (ss / (n - 1) as f64).sqrt()
    } else {
        0.0
    };
    (n, mean, sd, values.len() - n)
}

fn draw_histogram(
    canvas: &mut Canvas,
    fonts: &Fonts,
    title: &str,
    x_label: &str,
    series: &[(&str, &[f64])],
    bins: usize,
) -> DrawResult<Vec<Label>> {
    let bounds = finite_bounds(series.iter().flat_map(|(_, v)| v.iter().copied()));
    let most = series
        .iter()
        .map(|(_, v)| v.iter().filter(|x| x.is_finite()).count())
        .max()
        .unwrap_or(0);
    let bins = if bins == 0 {
        ((most as f64).sqrt().ceil() as usize).clamp(10, 100)
    } else {
        bins.min(MAX_BINS)
    };
    let edges = match bounds {
        Some(b) => Some(widen(b, 0.0).ok_or("values span more than a float can hold")?),
        None => None,
    };
    let counts: Vec<Vec<u64>> = series
        .iter()
        .map(|(_, values)| {
            let mut c = vec![0u64; bins];
            if let Some((lo, hi)) = edges {
                for &v in values.iter().filter(|v| v.is_finite()) {
                    let i = ((v - lo) / (hi - lo) * bins as f64).floor();
                    c[(i.max(0.0) as usize).min(bins - 1)] += 1;
                }
            }
            c
        })
        .collect();
    let top = counts.iter().flatten().copied().max().unwrap_or(0).max(1) as f64;
    let xr = match edges {
        Some(e) => widen(e, 0.03).ok_or("values span more than a float can hold")?,
        None => (0.0, 1.0),
    };
    let yr = (0.0, top * 1.12);
    let frame = ChartFrame::new(fonts, (xr, Measure::Value), (yr, Measure::Count));

    let root = canvas.area();
    let mut chart = frame.build(&root, title)?;
    let plot = plot_rect(&chart);
    let mut labels = frame.labels(fonts, plot, title, x_label, "count");
    let Some((lo, hi)) = edges else {
        labels.push(no_data_label(plot));
        root.present()?;
        return Ok(labels);
    };
    let width = (hi - lo) / bins as f64;
    let edge = |i: usize| lo + i as f64 * width;
    let stat_format = NumberFormat::for_step(
        nice_step(hi - lo, 20),
        lo.abs().max(hi.abs()),
        Measure::Value,
    );
    let mut entries = vec![];
    for (k, ((name, values), counts)) in series.iter().zip(&counts).enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        let fill = colour.mix(0.3).filled();
        chart.draw_series(
            counts
                .iter()
                .enumerate()
                .filter(|(_, c)| **c > 0)
                .map(|(i, &c)| Rectangle::new([(edge(i), 0.0), (edge(i + 1), c as f64)], fill)),
        )?;
        let mut outline = vec![(lo, 0.0)];
        for (i, &c) in counts.iter().enumerate() {
            outline.push((edge(i), c as f64));
            outline.push((edge(i + 1), c as f64));
        }
        outline.push((hi, 0.0));
        chart.draw_series(std::iter::once(PathElement::new(
            outline,
            colour.stroke_width(2),
        )))?;
        let (n, mean, sd, bad) = stats(values);
        let mut text = if n == 0 {
            format!("{name}: no finite values")
        } else {
            format!(
                "{name}: n = {n}, mean {}, σ {}",
                stat_format.format(mean),
                stat_format.format(sd)
            )
        };
        if bad > 0 {
            text.push_str(&format!(" ({bad} not finite, left out)"));
        }
        entries.push((text, Swatch::Fill(colour)));
    }
    // Keep the legend off the bars: sample each bar's area as points.
    let fractions: Vec<(f64, f64)> = counts
        .iter()
        .flat_map(|c| c.iter().enumerate())
        .filter(|(_, n)| **n > 0)
        .flat_map(|(i, &n)| {
            (0..=4).flat_map(move |a| {
                (0..=8).map(move |b| {
                    let x = edge(i) + width * a as f64 / 4.0;
                    let y = n as f64 * b as f64 / 8.0;
                    ((x - xr.0) / (xr.1 - xr.0), (y - yr.0) / (yr.1 - yr.0))
                })
            })
        })
        .collect();
    labels.extend(legend(&root, fonts, plot, &entries, &fractions)?);
    root.present()?;
    Ok(labels)
}

// ---------------------------------------------------------------------------------------------
// Raster panels.

const MARGIN: u32 = 20;
const TITLE_BAND: u32 = 50;
const PANEL_TITLE_BAND: u32 = 40;
const PANEL_GAP: u32 = 36;
const X_TICK_BAND: u32 = TICK_PX as u32 + 16;
const BOTTOM_BAND: u32 = X_TICK_BAND + DESC_PX as u32 + 18;
const BAR_GAP: u32 = 22;
const BAR_W: u32 = 22;
const BAR_MIN: u32 = 240;
const SWATCH: u32 = 16;
const PANELS_PER_ROW: usize = 3;

/// The axes of one map, in metres relative to a round base.
#[derive(Debug, Clone, PartialEq)]
struct MapAxes {
    x: (f64, f64),
    y: (f64, f64),
    x_ticks: Ticks,
    y_ticks: Ticks,
    x_desc: String,
    y_desc: String,
}

/// Where everything of one panel goes, in picture pixels.
#[derive(Debug, Clone, PartialEq)]
struct PanelPlan {
    /// The panel's cell of the picture.
    bounds: Rect,
    map: Rect,
    /// `None` when the raster has no finite value.
    bar: Option<Rect>,
    /// The colour range.
    range: (f64, f64),
    bar_ticks: Ticks,
    bar_label_w: u32,
    axes: Option<MapAxes>,
    /// Some cells have no data (a swatch explains the grey).
    has_gaps: bool,
    /// No cell has data.
    empty: bool,
    /// The y-axis name: turned beside the map, or level where the map is too short for that.
    y_desc: Option<Label>,
}

#[derive(Debug, Clone, PartialEq)]
struct PanelsPlan {
    width: u32,
    height: u32,
    panels: Vec<PanelPlan>,
}

/// A round base below `v0` for coordinates spanning `extent` from it (0 for small coordinates).
fn axis_base(v0: f64, extent: f64) -> f64 {
    if v0.abs().max((v0 + extent).abs()) < 1e4 {
        return 0.0;
    }
    let r = 10f64.powf(extent.max(1.0).log10().ceil());
    (v0 / r).floor() * r
}

fn axis_desc(name: &str, base: f64) -> String {
    if base == 0.0 {
        format!("{name} (m)")
    } else {
        format!("{name} − {base:.0} (m)")
    }
}

/// The map size for a raster whose longest side gets about `long_px` pixels: a whole number of
/// pixels per cell where that fills at least 60 % of it, else scaled (block-averaged).
fn map_size(r: &Raster, long_px: u32) -> (u32, u32) {
    if r.width == 0 || r.height == 0 {
        return (long_px, long_px * 2 / 3);
    }
    let long = r.width.max(r.height) as u64;
    let l = long_px as u64;
    if long <= l {
        let k = l / long;
        if long * k * 10 >= l * 6 {
            return ((r.width as u64 * k) as u32, (r.height as u64 * k) as u32);
        }
    }
    let s = long_px as f64 / long as f64;
    (
        ((r.width as f64 * s).round() as u32).clamp(1, long_px),
        ((r.height as f64 * s).round() as u32).clamp(1, long_px),
    )
}

/// One panel's plan with its cell's top-left corner at (0, 0).
fn plan_panel(fonts: &Fonts, panel: &Panel, unit: &str, long_px: u32) -> Result<PanelPlan> {
    let r = panel.raster;
    r.check()
        .map_err(|e| Error::Internal(format!("raster panel '{}': {e}", panel.title)))?;
    let (map_w, map_h) = map_size(r, long_px);
    let data = r.finite_range().map(|(lo, hi)| (lo as f64, hi as f64));
    let empty = data.is_none();
    let has_gaps = !empty && r.values.iter().any(|v| !v.is_finite());
    let range = panel.scale.range(panel.range, data);
    let bar_h = map_h.max(BAR_MIN);
    let tick_gap = TICK_PX as f64 + 6.0;

    let axes = (r.width > 0 && r.height > 0).then(|| {
        let ex = r.width as f64 * r.cell;
        let ey = r.height as f64 * r.cell;
        let bx = axis_base(r.origin[0], ex);
        let by = axis_base(r.origin[1], ey);
        let x = (r.origin[0] - bx, r.origin[0] - bx + ex);
        let y = (r.origin[1] - by, r.origin[1] - by + ey);
        let mut x_ticks = Ticks::new(
            x.0,
            x.1,
            (map_w as usize / 110).clamp(2, 8),
            Measure::Coordinate,
        );
        let mut y_ticks = Ticks::new(
            y.0,
            y.1,
            (map_h as usize / 60).clamp(2, 10),
            Measure::Coordinate,
        );
        let gap = x_ticks.max_label_width(fonts) as f64 + 14.0;
        let at = |v: f64| (v - x.0) / (x.1 - x.0) * map_w as f64;
        x_ticks.thin(gap, at);
        // A label may reach past the map's right edge, not into the colour bar.
        let format = x_ticks.format;
        x_ticks.values.retain(|&v| {
            let half = fonts.width(&format.format(v), TICK_PX, false) as f64 / 2.0;
            at(v) + half <= (map_w + BAR_GAP) as f64 - 6.0
        });
        y_ticks.thin(tick_gap, |v| (v - y.0) / (y.1 - y.0) * map_h as f64);
        MapAxes {
            x,
            y,
            x_ticks,
            y_ticks,
            x_desc: axis_desc("easting", bx),
            y_desc: axis_desc("northing", by),
        }
    });
    let mut bar_ticks = Ticks::new(
        range.0,
        range.1,
        (bar_h as usize / 50).clamp(3, 10),
        Measure::Value,
    );
    bar_ticks.thin(tick_gap, |v| {
        (v - range.0) / (range.1 - range.0) * bar_h as f64
    });
    let bar_label_w = bar_ticks.max_label_width(fonts);

    // Left to right: y-axis name, y tick labels, map, colour bar, its labels, the unit.
    let (y_tick_w, x_desc_w, y_desc_w) = match &axes {
        Some(a) => (
            a.y_ticks.max_label_width(fonts),
            fonts.width(&a.x_desc, DESC_PX, false),
            fonts.width(&a.y_desc, DESC_PX, false),
        ),
        None => (0, 0, 0),
    };
    let level_y_desc = map_h < y_desc_w + 20;
    let y_desc_band = if level_y_desc {
        y_desc_w + 12
    } else {
        DESC_PX as u32 + 14
    };
    let left = y_desc_band + y_tick_w + TICK_LEN as u32 + 6;
    let swatch_w = if has_gaps {
        SWATCH + 6 + fonts.width("no data", TICK_PX, false)
    } else {
        0
    };
    let unit_w = if unit.is_empty() {
        0
    } else {
        12 + DESC_PX as u32
    };
    let bar_col = BAR_GAP + (BAR_W + TICK_LEN as u32 + 4 + bar_label_w + unit_w).max(swatch_w) + 8;
    // The title and the x-axis name are centred on the map: make room on both sides.
    // (A very long title may overflow rather than widen the picture without bound.)
    let half_text = (fonts
        .width(&panel.title, PANEL_TITLE_PX, false)
        .max(x_desc_w)
        / 2
        + 4)
    .min(map_w / 2 + 300);
    let centre = left + map_w / 2;
    let shift = half_text.saturating_sub(centre);
    let right_of_centre = (map_w - map_w / 2 + bar_col).max(half_text);
    let width = shift + centre + right_of_centre;
    let swatch_h = if has_gaps { 14 + SWATCH + 8 } else { 8 };
    let content_h = (map_h + BOTTOM_BAND)
        .max(bar_h + swatch_h)
        .max(if level_y_desc { 0 } else { y_desc_w + 16 });
    let height = PANEL_TITLE_BAND + content_h;

    let map = Rect {
        x: (shift + left) as i64,
        y: PANEL_TITLE_BAND as i64,
        w: map_w,
        h: map_h,
    };
    let bar = (!empty).then_some(Rect {
        x: map.right() + BAR_GAP as i64,
        y: map.y,
        w: BAR_W,
        h: bar_h,
    });
    let y_desc = axes.as_ref().map(|a| {
        let x = shift as i64 + 4;
        if level_y_desc {
            label(
                a.y_desc.as_str(),
                (x, map.centre_y()),
                Style::new(DESC_PX, Align::Start, Align::Middle),
            )
        } else {
            label(
                a.y_desc.as_str(),
                (x + DESC_PX as i64 / 2, map.centre_y()),
                Style::new(DESC_PX, Align::Middle, Align::Middle).upwards(),
            )
        }
    });
    Ok(PanelPlan {
        bounds: Rect {
            x: 0,
            y: 0,
            w: width,
            h: height,
        },
        map,
        bar,
        range,
        bar_ticks,
        bar_label_w,
        axes,
        has_gaps,
        empty,
        y_desc,
    })
}

/// Lays out the panels, three to a row, shrinking the maps until the picture fits
/// [`MAX_IMAGE_PIXELS`].
fn plan_panels(fonts: &Fonts, title: &str, unit: &str, panels: &[Panel]) -> Result<PanelsPlan> {
    let mut long_px: u32 = match panels.len() {
        0 | 1 => 760,
        2 => 620,
        _ => 500,
    }
    .min(MAX_PANEL_PX);
    let top = MARGIN + if title.is_empty() { 0 } else { TITLE_BAND };
    loop {
        let mut plans = panels
            .iter()
            .map(|p| plan_panel(fonts, p, unit, long_px))
            .collect::<Result<Vec<_>>>()?;
        let mut width = 2 * MARGIN + fonts.width(title, TITLE_PX, true).min(2000);
        let mut y = top;
        for row in plans.chunks_mut(PANELS_PER_ROW) {
            let mut x = MARGIN;
            let row_h = row.iter().map(|p| p.bounds.h).max().unwrap_or(0);
            for p in row {
                let (dx, dy) = (x as i64, y as i64);
                p.bounds = p.bounds.moved(dx, dy);
                p.map = p.map.moved(dx, dy);
                p.bar = p.bar.map(|b| b.moved(dx, dy));
                if let Some(l) = &mut p.y_desc {
                    l.at = (l.at.0 + dx, l.at.1 + dy);
                }
                x += p.bounds.w + PANEL_GAP;
            }
            width = width.max(x - PANEL_GAP + MARGIN);
            y += row_h + PANEL_GAP;
        }
        let (width, height) = if plans.is_empty() {
            (width.max(600), top + 200)
        } else {
            (width, y - PANEL_GAP + MARGIN)
        };
        if (width as u64) * (height as u64) <= MAX_IMAGE_PIXELS {
            return Ok(PanelsPlan {
                width,
                height,
                panels: plans,
            });
        }
        if long_px <= 120 {
            return Err(Error::Internal(format!(
                "{} raster panels do not fit one picture of at most {MAX_IMAGE_PIXELS} pixels",
                panels.len()
            )));
        }
        long_px = (long_px as f64 * 0.85) as u32;
    }
}

/// Cell index ranges (`start..end`, non-empty) covered by each of `pixels` pixels over `cells`.
fn blocks(pixels: u32, cells: usize) -> Vec<(usize, usize)> {
    let (p, c) = (pixels as u64, cells as u64);
    (0..p)
        .map(|i| {
            let a = (i * c / p).min(c - 1);
            let b = ((i + 1) * c / p).clamp(a + 1, c);
            (a as usize, b as usize)
        })
        .collect()
}

/// Paints the map: each pixel the colour of the mean of the finite values it covers.
fn paint_map(canvas: &mut Canvas, plan: &PanelPlan, panel: &Panel) {
    let map = plan.map;
    let r = panel.raster;
    if plan.empty || r.width == 0 || r.height == 0 {
        canvas.fill(map, NO_DATA_RGB);
        return;
    }
    let cols = blocks(map.w, r.width);
    let rows = blocks(map.h, r.height);
    let (lo, hi) = plan.range;
    for (py, &(r0, r1)) in rows.iter().enumerate() {
        for (px, &(c0, c1)) in cols.iter().enumerate() {
            let (mut sum, mut n) = (0.0f64, 0u32);
            // Picture rows run north to south, raster rows south to north.
            for rr in r0..r1 {
                let row = (r.height - 1 - rr) * r.width;
                for v in &r.values[row + c0..row + c1] {
                    if v.is_finite() {
                        sum += *v as f64;
                        n += 1;
                    }
                }
            }
            let c = if n == 0 {
                NO_DATA_RGB
            } else {
                panel.scale.colour((sum / n as f64 - lo) / (hi - lo))
            };
            canvas.put(map.x + px as i64, map.y + py as i64, c);
        }
    }
}

/// The no-data swatch under a colour bar.
fn swatch(bar: Rect) -> Rect {
    Rect {
        x: bar.x,
        y: bar.bottom() + 14,
        w: SWATCH,
        h: SWATCH,
    }
}

/// Paints maps, colour bars and ticks; returns the texts to draw over them.
fn draw_panels(
    canvas: &mut Canvas,
    plan: &PanelsPlan,
    title: &str,
    unit: &str,
    panels: &[Panel],
) -> Vec<Label> {
    let tick_px = TICK_LEN;
    let mut labels = vec![label(
        title,
        (
            plan.width as i64 / 2,
            MARGIN as i64 + TITLE_BAND as i64 / 2 - 6,
        ),
        Style::new(TITLE_PX, Align::Middle, Align::Middle).bold(),
    )];
    if panels.is_empty() {
        labels.push(no_data_label(Rect {
            x: 0,
            y: 0,
            w: plan.width,
            h: plan.height,
        }));
    }
    let small = |along, across| Style::new(TICK_PX, along, across);
    for (p, panel) in plan.panels.iter().zip(panels) {
        let map = p.map;
        paint_map(canvas, p, panel);
        canvas.frame(map, FRAME);
        labels.push(label(
            panel.title.as_str(),
            (map.centre_x(), p.bounds.y + PANEL_TITLE_BAND as i64 / 2 - 2),
            Style::new(PANEL_TITLE_PX, Align::Middle, Align::Middle),
        ));
        if p.empty {
            labels.push(no_data_label(map));
        }
        if let Some(a) = &p.axes {
            for (&v, text) in a.x_ticks.values.iter().zip(a.x_ticks.labels()) {
                let x = map.x + ((v - a.x.0) / (a.x.1 - a.x.0) * map.w as f64).round() as i64;
                let y = map.bottom() + 1;
                canvas.fill(
                    Rect {
                        x,
                        y,
                        w: 1,
                        h: tick_px as u32,
                    },
                    FRAME,
                );
                labels.push(label(
                    text,
                    (x, y + tick_px + 3),
                    small(Align::Middle, Align::Start),
                ));
            }
            for (&v, text) in a.y_ticks.values.iter().zip(a.y_ticks.labels()) {
                let y =
                    map.bottom() - ((v - a.y.0) / (a.y.1 - a.y.0) * map.h as f64).round() as i64;
                let x = map.x - 1 - tick_px;
                canvas.fill(
                    Rect {
                        x,
                        y,
                        w: tick_px as u32,
                        h: 1,
                    },
                    FRAME,
                );
                labels.push(label(text, (x - 5, y), small(Align::End, Align::Middle)));
            }
            labels.push(label(
                a.x_desc.as_str(),
                (map.centre_x(), map.bottom() + X_TICK_BAND as i64 + 6),
                Style::new(DESC_PX, Align::Middle, Align::Start),
            ));
        }
        labels.extend(p.y_desc.clone());
        let Some(bar) = p.bar else { continue };
        for j in 0..bar.h {
            let t = 1.0 - (j as f64 + 0.5) / bar.h as f64;
            let row = Rect {
                y: bar.y + j as i64,
                h: 1,
                ..bar
            };
            canvas.fill(row, panel.scale.colour(t));
        }
        canvas.frame(bar, FRAME);
        let (lo, hi) = p.range;
        for (&v, text) in p.bar_ticks.values.iter().zip(p.bar_ticks.labels()) {
            let y = bar.bottom() - ((v - lo) / (hi - lo) * bar.h as f64).round() as i64;
            let x = bar.right() + 1;
            canvas.fill(
                Rect {
                    x,
                    y,
                    w: tick_px as u32,
                    h: 1,
                },
                FRAME,
            );
            labels.push(label(
                text,
                (x + tick_px + 4, y),
                small(Align::Start, Align::Middle),
            ));
        }
        labels.push(label(
            unit,
            (
                bar.right() + tick_px + 4 + p.bar_label_w as i64 + 12 + DESC_PX as i64 / 2,
                bar.centre_y(),
            ),
            Style::new(DESC_PX, Align::Middle, Align::Middle).upwards(),
        ));
        if p.has_gaps {
            let sw = swatch(bar);
            canvas.fill(sw, NO_DATA_RGB);
            canvas.frame(sw, FRAME);
            labels.push(label(
                "no data",
                (sw.right() + 6, sw.centre_y()),
                small(Align::Start, Align::Middle),
            ));
        }
    }
    labels
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Decodes a PNG: (width, height, RGB bytes).
    fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
        let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
        let mut reader = png::Decoder::new(file).read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        assert_eq!(info.bit_depth, png::BitDepth::Eight);
        buf.truncate(info.buffer_size());
        (info.width, info.height, buf)
    }

    fn pixel(img: &(u32, u32, Vec<u8>), x: i64, y: i64) -> [u8; 3] {
        let i = (y as usize * img.0 as usize + x as usize) * 3;
        [img.2[i], img.2[i + 1], img.2[i + 2]]
    }

    fn colours(img: &(u32, u32, Vec<u8>)) -> usize {
        let mut set = std::collections::HashSet::new();
        for c in img.2.chunks_exact(3) {
            set.insert([c[0], c[1], c[2]]);
        }
        set.len()
    }

    fn close(a: [u8; 3], b: [u8; 3], tol: i32) -> bool {
        a.iter()
            .zip(b)
            .all(|(&x, y)| (x as i32 - y as i32).abs() <= tol)
    }

    /// Copies the picture into the folder named by `RIGOR_PLOT_SAMPLES`, if set, for a person to
    /// look at (e.g. `RIGOR_PLOT_SAMPLES=/tmp/plots cargo test report::plot`).
    fn keep(path: &Path) {
        let Some(dir) = std::env::var_os("RIGOR_PLOT_SAMPLES") else {
            return;
        };
        let dir = Path::new(&dir);
        if std::fs::create_dir_all(dir).is_ok() {
            let _ = std::fs::copy(path, dir.join(path.file_name().unwrap()));
        }
    }

    fn swath(f: impl Fn(f64) -> f64) -> Vec<(f64, f64)> {
        (0..=60)
            .map(|i| i as f64 - 30.0)
            .map(|a| (a, f(a)))
            .collect()
    }

    #[test]
    fn line_chart_draws_series_and_legend() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("line_sigma.png");
        let series = [
            Series::new("σ east", swath(|a| 0.02 + 0.00002 * a * a)),
            Series::new("σ north", swath(|a| 0.025 + 0.00001 * a * a)),
            Series::new("σ up", swath(|a| 0.04 + 0.00004 * a * a)),
        ];
        line_chart(
            &path,
            "Uncertainty across the swath",
            "scan angle (°)",
            "σ (m)",
            &series,
        )
        .unwrap();
        keep(&path);
        let img = decode(&path);
        assert_eq!((img.0, img.1), (CHART_WIDTH, CHART_HEIGHT));
        assert!(colours(&img) > 20);
        // The series colours appear.
        for c in &PALETTE[..3] {
            assert!(
                img.2
                    .chunks_exact(3)
                    .any(|p| close([p[0], p[1], p[2]], [c.0, c.1, c.2], 2)),
                "colour {c:?} missing"
            );
        }
    }

    #[test]
    fn line_chart_edge_cases_do_not_panic() {
        let dir = tempfile::tempdir().unwrap();
        let cases: Vec<(&str, Vec<Series>)> = vec![
            ("line_none.png", vec![]),
            ("line_empty.png", vec![Series::new("empty", vec![])]),
            ("line_one.png", vec![Series::new("one", vec![(1.0, 2.0)])]),
            (
                "line_const.png",
                vec![Series::new(
                    "flat",
                    vec![(0.0, 5.0), (1.0, 5.0), (2.0, 5.0)],
                )],
            ),
            (
                "line_nan.png",
                vec![
                    Series::new(
                        "gaps",
                        vec![
                            (0.0, 1.0),
                            (1.0, f64::NAN),
                            (2.0, 3.0),
                            (f64::INFINITY, 1.0),
                            (3.0, 2.0),
                            (4.0, 2.5),
                        ],
                    ),
                    Series::new("all nan", vec![(f64::NAN, f64::NAN)]),
                ],
            ),
            (
                "line_big.png",
                vec![Series::new(
                    "gps time",
                    vec![(345_600.0, 1e-6), (346_000.0, 3e-6)],
                )],
            ),
        ];
        for (name, series) in cases {
            let path = dir.path().join(name);
            line_chart(&path, name, "x", "y", &series).unwrap();
            keep(&path);
            let img = decode(&path);
            assert_eq!((img.0, img.1), (CHART_WIDTH, CHART_HEIGHT));
            assert!(colours(&img) > 2, "{name}");
        }
        // A span no float can hold is an error, not a panic.
        let path = dir.path().join("huge.png");
        let huge = [Series::new("huge", vec![(0.0, -1e308), (1.0, 1e308)])];
        assert!(matches!(
            line_chart(&path, "t", "x", "y", &huge),
            Err(Error::Internal(_))
        ));
        assert!(!path.exists());
    }

    #[test]
    fn histogram_overlays_series() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("hist_residuals.png");
        // Deterministic, roughly normal samples (sum of uniforms).
        let mut state = 12345u64;
        let mut uniform = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut normal = |m: f64, s: f64| {
            let z: f64 = (0..12).map(|_| uniform()).sum::<f64>() - 6.0;
            m + s * z
        };
        let before: Vec<f64> = (0..5000).map(|_| normal(0.03, 0.04)).collect();
        let mut after: Vec<f64> = (0..5000).map(|_| normal(0.0, 0.012)).collect();
        after.push(f64::NAN);
        histogram(
            &path,
            "Strip differences",
            "dz (m)",
            &[("before", &before), ("after", &after)],
            60,
        )
        .unwrap();
        keep(&path);
        let img = decode(&path);
        assert_eq!((img.0, img.1), (CHART_WIDTH, CHART_HEIGHT));
        assert!(colours(&img) > 20);
    }

    #[test]
    fn histogram_edge_cases_do_not_panic() {
        let dir = tempfile::tempdir().unwrap();
        let one = [0.05];
        let constant = [2.0; 10];
        let bad = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
        type Case<'a> = (&'a str, Vec<(&'a str, &'a [f64])>, usize);
        let cases: Vec<Case> = vec![
            ("hist_none.png", vec![], 10),
            ("hist_empty.png", vec![("empty", &[])], 10),
            ("hist_one.png", vec![("one", &one)], 10),
            ("hist_const.png", vec![("constant", &constant)], 0),
            (
                "hist_bad.png",
                vec![("bad", &bad), ("one", &one)],
                1_000_000,
            ),
            ("hist_allbad.png", vec![("bad", &bad)], 0),
        ];
        for (name, series, bins) in cases {
            let path = dir.path().join(name);
            histogram(&path, name, "x (m)", &series, bins).unwrap();
            keep(&path);
            let img = decode(&path);
            assert_eq!((img.0, img.1), (CHART_WIDTH, CHART_HEIGHT));
            assert!(colours(&img) > 2, "{name}");
        }
    }

    /// A 60 x 40 raster at UTM-like coordinates: a smooth bowl with a hole and one hot cell.
    fn thu() -> Raster {
        let mut r = Raster::new([512_345.0, 5_401_230.0], 5.0, 60, 40);
        for row in 0..40 {
            for col in 0..60 {
                let (dx, dy) = (col as f32 - 30.0, row as f32 - 20.0);
                r.set(col, row, 0.03 + 0.00002 * (dx * dx + dy * dy));
            }
        }
        for row in 30..36 {
            for col in 5..12 {
                r.set(col, row, f32::NAN);
            }
        }
        r.set(50, 5, 0.2);
        r
    }

    /// The pixel at the centre of cell (`col`, `row`) of a panel's map.
    fn cell_pixel(p: &PanelPlan, r: &Raster, col: usize, row: usize) -> (i64, i64) {
        let m = p.map;
        let x = m.x + ((col as f64 + 0.5) / r.width as f64 * m.w as f64) as i64;
        // North up: raster row `row` is picture row `height - 1 - row` from the top.
        let y = m.y + (((r.height - row) as f64 - 0.5) / r.height as f64 * m.h as f64) as i64;
        (x, y)
    }

    #[test]
    fn raster_panels_colour_cells() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("raster_thu_tvu.png");
        let thu = thu();
        let mut diff = Raster::new([512_345.0, 5_401_230.0], 5.0, 60, 40);
        for row in 0..40 {
            for col in 0..60 {
                diff.set(col, row, (col as f32 - 30.0) * 0.002);
            }
        }
        diff.set(59, 39, 0.5);
        let panels = [
            Panel::new("THU (95 %)", &thu, ColourScale::Sequential),
            Panel::new("dz, strip 3 − strip 4", &diff, ColourScale::Diverging),
        ];
        raster_panels(&path, "Uncertainty and strip differences", "m", &panels).unwrap();
        keep(&path);
        let img = decode(&path);
        let plan = plan_panels(
            fonts().unwrap(),
            "Uncertainty and strip differences",
            "m",
            &panels,
        )
        .unwrap();
        assert_eq!((img.0, img.1), (plan.width, plan.height));
        assert!(colours(&img) > 50);
        for p in &plan.panels {
            assert!(p.map.w.max(p.map.h) <= MAX_PANEL_PX);
            // Square cells: the map keeps the raster's aspect ratio.
            assert_eq!(p.map.w * 40, p.map.h * 60);
        }
        let (p0, p1) = (&plan.panels[0], &plan.panels[1]);
        // The hot cell is yellow (viridis' top), the bowl's centre dark, the hole grey.
        let (x, y) = cell_pixel(p0, &thu, 50, 5);
        assert!(
            close(pixel(&img, x, y), VIRIDIS[8], 3),
            "{:?}",
            pixel(&img, x, y)
        );
        let (x, y) = cell_pixel(p0, &thu, 30, 20);
        assert!(close(pixel(&img, x, y), VIRIDIS[0], 3));
        let (x, y) = cell_pixel(p0, &thu, 8, 33);
        assert_eq!(pixel(&img, x, y), NO_DATA_RGB);
        // North up: the hot north-east cell of the difference is red, the west blue.
        let (x, y) = cell_pixel(p1, &diff, 59, 39);
        assert!(close(pixel(&img, x, y), BLUE_WHITE_RED[8], 3));
        let (x, y) = cell_pixel(p1, &diff, 0, 20);
        let [r, _, b] = pixel(&img, x, y);
        assert!(b > r + 50);
        // The colour bar's top is the scale's top.
        let bar = p0.bar.unwrap();
        assert!(close(pixel(&img, bar.centre_x(), bar.y + 1), VIRIDIS[8], 8));
        assert!(close(
            pixel(&img, bar.centre_x(), bar.bottom() - 2),
            VIRIDIS[0],
            8
        ));
    }

    #[test]
    fn large_raster_is_block_averaged() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("raster_large.png");
        // 3040 x 1200 cells (4 x 4 to a pixel): alternate columns 0 and 1 average to 0.5 (viridis' middle).
        let mut r = Raster::new([0.0, 0.0], 0.5, 3040, 1200);
        for row in 0..1200 {
            for col in 0..3040 {
                r.set(col, row, (col % 2) as f32);
            }
        }
        let panels = [Panel::new("checker", &r, ColourScale::Sequential)];
        raster_panels(&path, "Block average", "m", &panels).unwrap();
        keep(&path);
        let img = decode(&path);
        let plan = plan_panels(fonts().unwrap(), "Block average", "m", &panels).unwrap();
        let m = plan.panels[0].map;
        assert!(m.w.max(m.h) <= MAX_PANEL_PX);
        assert!(close(
            pixel(&img, m.centre_x(), m.centre_y()),
            VIRIDIS[4],
            3
        ));
    }

    #[test]
    fn raster_edge_cases_do_not_panic() {
        let dir = tempfile::tempdir().unwrap();
        let all_nan = Raster::new([0.0, 0.0], 1.0, 20, 10);
        let mut constant = Raster::new([0.0, 0.0], 1.0, 20, 10);
        constant.values.fill(0.05);
        let mut single = Raster::new([100_000.0, 200_000.0], 2.0, 1, 1);
        single.set(0, 0, 1.5);
        let mut infs = Raster::new([0.0, 0.0], 1.0, 3, 3);
        infs.values = vec![
            f32::INFINITY,
            f32::NEG_INFINITY,
            1.0,
            2.0,
            f32::NAN,
            3.0,
            0.0,
            0.0,
            0.0,
        ];
        let empty = Raster::new([0.0, 0.0], 1.0, 0, 0);
        let mut strip = Raster::new([512_000.0, 5_400_000.0], 1.0, 4000, 30);
        strip
            .values
            .iter_mut()
            .enumerate()
            .for_each(|(i, v)| *v = (i % 4000) as f32 * 1e-4);
        let mut tall = Raster::new([512_000.0, 5_400_000.0], 1.0, 40, 800);
        tall.values
            .iter_mut()
            .enumerate()
            .for_each(|(i, v)| *v = ((i / 40) as f32 * 0.01).sin());
        let zeros = Raster::new([0.0, 0.0], 1.0, 5, 5);
        let mut zeros = zeros;
        zeros.values.fill(0.0);
        let cases: Vec<(&str, Vec<Panel>)> = vec![
            ("raster_none.png", vec![]),
            (
                "raster_allnan.png",
                vec![Panel::new("all NaN", &all_nan, ColourScale::Sequential)],
            ),
            (
                "raster_const.png",
                vec![
                    Panel::new("constant", &constant, ColourScale::Sequential),
                    Panel::new("zeros", &zeros, ColourScale::Diverging),
                ],
            ),
            (
                "raster_single.png",
                vec![Panel::new("single", &single, ColourScale::Sequential)],
            ),
            (
                "raster_inf.png",
                vec![Panel::new("inf", &infs, ColourScale::Diverging).with_range(f64::NAN, 1.0)],
            ),
            (
                "raster_empty.png",
                vec![Panel::new("0 x 0", &empty, ColourScale::Sequential)],
            ),
            (
                "raster_strip.png",
                vec![
                    Panel::new("long strip", &strip, ColourScale::Sequential),
                    Panel::new("tall strip", &tall, ColourScale::Diverging),
                ],
            ),
        ];
        for (name, panels) in cases {
            let path = dir.path().join(name);
            raster_panels(&path, name, "m", &panels).unwrap();
            keep(&path);
            let img = decode(&path);
            assert!(colours(&img) > 2, "{name}");
        }
        // Many panels shrink to fit; a broken raster is an error.
        let many: Vec<Panel> = (0..40)
            .map(|i| Panel::new(format!("{i}"), &constant, ColourScale::Sequential))
            .collect();
        let plan = plan_panels(fonts().unwrap(), "many", "m", &many).unwrap();
        assert!(plan.width as u64 * plan.height as u64 <= MAX_IMAGE_PIXELS);
        let mut broken = constant.clone();
        broken.values.pop();
        let path = dir.path().join("broken.png");
        let r = raster_panels(
            &path,
            "t",
            "m",
            &[Panel::new("b", &broken, ColourScale::Sequential)],
        );
        assert!(matches!(r, Err(Error::Internal(_))));
        let mut bad_cell = constant.clone();
        bad_cell.cell = 0.0;
        let r = raster_panels(
            &path,
            "t",
            "m",
            &[Panel::new("c", &bad_cell, ColourScale::Sequential)],
        );
        assert!(matches!(r, Err(Error::Internal(_))));
        assert!(!path.exists());
    }

    #[test]
    fn tick_labels_have_sensible_precision() {
        let t = Ticks::new(0.0, 0.1, 10, Measure::Value);
        assert!(
            t.labels().contains(&"0.050".to_string()),
            "{:?}",
            t.labels()
        );
        let t = Ticks::new(-30.0, 30.0, 6, Measure::Coordinate);
        assert_eq!(t.labels(), ["−30", "−20", "−10", "0", "10", "20", "30"]);
        let t = Ticks::new(0.0, 5e-6, 5, Measure::Value);
        assert!(t.labels()[1].contains('e'));
        assert_eq!(NumberFormat::Fixed(2).format(-0.001), "0.00");
        let t = Ticks::new(0.0, 1.1, 6, Measure::Count);
        assert_eq!(t.labels(), ["0", "1"]);
        let t = Ticks::new(0.0, 5.0, 10, Measure::Coordinate);
        assert_eq!(t.labels()[1], "0.5");
    }

    #[test]
    fn raster_accessors() {
        let mut r = Raster::new([10.0, 20.0], 2.0, 3, 2);
        assert!(r.get(0, 0).unwrap().is_nan());
        assert_eq!(r.get(3, 0), None);
        r.set(2, 1, 4.0);
        assert_eq!(r.values[5], 4.0);
        assert_eq!(r.cell_of(15.9, 23.9), Some((2, 1)));
        assert_eq!(r.cell_of(16.0, 20.0), None);
        assert_eq!(r.cell_centre(2, 1), [15.0, 23.0]);
        assert_eq!(r.finite_range(), Some((4.0, 4.0)));
        assert_eq!(ColourScale::Sequential.colour(f64::NAN), NO_DATA_RGB);
        assert_eq!(ColourScale::Diverging.colour(0.5), BLUE_WHITE_RED[4]);
        assert_eq!(
            ColourScale::Diverging.range(None, Some((-0.2, 0.1))),
            (-0.2, 0.2)
        );
    }
}
