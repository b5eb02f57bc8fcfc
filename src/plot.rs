//! Figures for the examples: line charts written as SVG and PNG side by side.
//!
//! Text is laid out with a TrueType font read at run time from `SHEPHERD_FONT` or the usual
//! DejaVu/Liberation locations; without one, [`Figure::save`] returns [`PlotError::NoFont`].

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

/// Errors while drawing.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The backend failed.
    #[error("plotting {path}: {msg}")]
    Draw {
        /// File being written.
        path: String,
        /// Backend message.
        msg: String,
    },
    /// Nothing to draw.
    #[error("figure '{0}' has no data")]
    Empty(String),
    /// No TrueType font was found for the text (set `SHEPHERD_FONT` to a .ttf file).
    #[error("no TrueType font found for figure text; set SHEPHERD_FONT=/path/to/font.ttf")]
    NoFont,
}

/// One line of a chart.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label (empty: no legend entry).
    pub label: String,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// RGB colour.
    pub color: (u8, u8, u8),
    /// Draw dots instead of a line.
    pub dots: bool,
    /// Optional shaded band `(x, low, high)` (e.g. mean ± std).
    pub band: Option<Vec<(f64, f64, f64)>>,
    /// Dashed-looking thin line (drawn thinner).
    pub thin: bool,
}

impl Series {
    /// A raw, unlabelled series drawn 1 px wide (wide strokes through thousands of zig-zags
    /// overshoot the frame at their joins in PNGs).
    pub fn raw(points: Vec<(f64, f64)>, color: (u8, u8, u8)) -> Self {
        Series {
            thin: true,
            ..Series::line("", points, color)
        }
    }

    /// A solid line.
    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>, color: (u8, u8, u8)) -> Self {
        Series {
            label: label.into(),
            points,
            color,
            dots: false,
            band: None,
            thin: false,
        }
    }
}

/// Blue (herders), magenta (targets), orange, black, as in the paper's figures.
pub const BLUE: (u8, u8, u8) = (31, 90, 200);
/// Targets' colour.
pub const MAGENTA: (u8, u8, u8) = (200, 30, 160);
/// Secondary axis colour.
pub const ORANGE: (u8, u8, u8) = (205, 102, 57);
/// Reference lines.
pub const BLACK: (u8, u8, u8) = (0, 0, 0);

/// A 2-D chart: line series in data coordinates.
#[derive(Debug, Clone)]
pub struct Figure {
    /// Title.
    pub title: String,
    /// X label.
    pub x_label: String,
    /// Y label.
    pub y_label: String,
    /// Series.
    pub series: Vec<Series>,
    /// Equal aspect (trajectory plots).
    pub equal_aspect: bool,
    /// Size in pixels.
    pub size: (u32, u32),
}

impl Figure {
    /// An empty figure.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Figure {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            equal_aspect: false,
            size: (900, 500),
        }
    }

    /// Adds a series.
    pub fn with(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }

    /// Writes `<stem>.svg` and `<stem>.png`; returns the files written.
    pub fn save(&self, stem: impl AsRef<Path>) -> Result<Vec<PathBuf>, PlotError> {
        let stem = stem.as_ref();
        if !font_registered() {
            return Err(PlotError::NoFont);
        }
        let svg = stem.with_extension("svg");
        let mut out = Vec::new();
        {
            let root = SVGBackend::new(&svg, self.size).into_drawing_area();
            self.draw(&root, &svg)?;
            root.present().map_err(|e| err(&svg, e))?;
        }
        out.push(svg);
        let png = stem.with_extension("png");
        {
            let root = BitMapBackend::new(&png, self.size).into_drawing_area();
            self.draw(&root, &png)?;
            root.present().map_err(|e| err(&png, e))?;
        }
        out.push(png);
        Ok(out)
    }

    fn bounds(&self) -> Option<(f64, f64, f64, f64)> {
        let mut b = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for s in &self.series {
            for &(x, y) in &s.points {
                if x.is_finite() && y.is_finite() {
                    b = (b.0.min(x), b.1.max(x), b.2.min(y), b.3.max(y));
                }
            }
            for &(x, lo, hi) in s.band.iter().flatten() {
                if x.is_finite() && lo.is_finite() && hi.is_finite() {
                    b = (b.0.min(x), b.1.max(x), b.2.min(lo), b.3.max(hi));
                }
            }
        }
        if !b.0.is_finite() {
            return None;
        }
        let pad = |lo: f64, hi: f64| {
            let d = (hi - lo).abs().max(1e-9) * 0.05;
            (lo - d, hi + d)
        };
        let (x0, x1) = pad(b.0, b.1);
        let (y0, y1) = pad(b.2, b.3);
        if self.equal_aspect {
            let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            let h = (x1 - x0).max(y1 - y0) / 2.0;
            return Some((cx - h, cx + h, cy - h, cy + h));
        }
        Some((x0, x1, y0, y1))
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        path: &Path,
    ) -> Result<(), PlotError>
    where
        DB::ErrorType: 'static,
    {
        let (x0, x1, y0, y1) = self
            .bounds()
            .ok_or_else(|| PlotError::Empty(self.title.clone()))?;
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| err(path, e))?;
        let mut legend = false;
        for s in &self.series {
            let c = RGBColor(s.color.0, s.color.1, s.color.2);
            if let Some(band) = &s.band {
                let mut poly: Vec<(f64, f64)> = band.iter().map(|&(x, _, hi)| (x, hi)).collect();
                poly.extend(band.iter().rev().map(|&(x, lo, _)| (x, lo)));
                chart
                    .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.2).filled())))
                    .map_err(|e| err(path, e))?;
            }
            let anno = if s.dots {
                chart
                    .draw_series(s.points.iter().map(|&p| Circle::new(p, 2, c.filled())))
                    .map_err(|e| err(path, e))?
            } else {
                chart
                    .draw_series(LineSeries::new(
                        s.points.iter().copied(),
                        c.stroke_width(if s.thin { 1 } else { 2 }),
                    ))
                    .map_err(|e| err(path, e))?
            };
            if !s.label.is_empty() {
                legend = true;
                anno.label(s.label.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            }
        }
        if legend {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(plotters::style::colors::BLACK)
                .draw()
                .map_err(|e| err(path, e))?;
        }
        Ok(())
    }
}

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw {
        path: path.display().to_string(),
        msg: e.to_string(),
    }
}

/// Registers a TrueType font for PNG text once; `false` if none could be found.
pub fn font_registered() -> bool {
    static DONE: OnceLock<bool> = OnceLock::new();
    *DONE.get_or_init(|| {
        let mut candidates: Vec<PathBuf> = std::env::var_os("SHEPHERD_FONT")
            .map(PathBuf::from)
            .into_iter()
            .collect();
        candidates.extend(
            [
                "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
                "/usr/share/fonts/TTF/DejaVuSans.ttf",
                "/usr/share/fonts/dejavu/DejaVuSans.ttf",
                "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
                "/Library/Fonts/Arial.ttf",
            ]
            .map(PathBuf::from),
        );
        for c in candidates {
            if let Ok(bytes) = std::fs::read(&c) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// Moving average over a trailing window of `w` points (the paper smooths learning curves with 100).
pub fn moving_average(v: &[f64], w: usize) -> Vec<f64> {
    let w = w.max(1);
    let mut out = Vec::with_capacity(v.len());
    let mut sum = 0.0;
    for i in 0..v.len() {
        sum += v[i];
        if i >= w {
            sum -= v[i - w];
        }
        out.push(sum / (i + 1).min(w) as f64);
    }
    out
}

/// A heatmap over a categorical grid (rows × columns), with a value printed in every cell and a
/// colour bar; `None` cells are drawn grey with their `missing` text.
#[derive(Debug, Clone)]
pub struct Heatmap {
    /// Title.
    pub title: String,
    /// Label of the columns' axis (x).
    pub x_label: String,
    /// Label of the rows' axis (y).
    pub y_label: String,
    /// Column labels, left to right.
    pub columns: Vec<String>,
    /// Row labels, bottom to top.
    pub rows: Vec<String>,
    /// `values[row][column]`.
    pub values: Vec<Vec<Option<f64>>>,
    /// Text for a cell with no value (e.g. "–" or "n/a").
    pub missing: Vec<Vec<String>>,
    /// Colour scale `(low, high)`; values are clamped into it for colour only.
    pub range: (f64, f64),
    /// Label of the colour bar.
    pub colour_label: String,
    /// Reverse the colour scale (low values bright).
    pub reverse: bool,
    /// How a value is printed in its cell.
    pub format: fn(f64) -> String,
    /// Size in pixels.
    pub size: (u32, u32),
}

impl Heatmap {
    /// Writes `<stem>.svg` and `<stem>.png`; returns the files written.
    pub fn save(&self, stem: impl AsRef<Path>) -> Result<Vec<PathBuf>, PlotError> {
        let stem = stem.as_ref();
        if !font_registered() {
            return Err(PlotError::NoFont);
        }
        if self.rows.is_empty() || self.columns.is_empty() {
            return Err(PlotError::Empty(self.title.clone()));
        }
        let svg = stem.with_extension("svg");
        {
            let root = SVGBackend::new(&svg, self.size).into_drawing_area();
            self.draw(&root, &svg)?;
            root.present().map_err(|e| err(&svg, e))?;
        }
        let png = stem.with_extension("png");
        {
            let root = BitMapBackend::new(&png, self.size).into_drawing_area();
            self.draw(&root, &png)?;
            root.present().map_err(|e| err(&png, e))?;
        }
        Ok(vec![svg, png])
    }

    fn colour(&self, v: f64) -> RGBColor {
        use plotters::style::colors::colormaps::ViridisRGB;
        let (lo, hi) = self.range;
        let mut h = if hi > lo { (v - lo) / (hi - lo) } else { 0.5 };
        h = h.clamp(0.0, 1.0);
        if self.reverse {
            h = 1.0 - h;
        }
        ViridisRGB::get_color(h)
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        path: &Path,
    ) -> Result<(), PlotError>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let (w, _) = root.dim_in_pixel();
        let (main, bar) = root.split_horizontally(w.saturating_sub(110));
        let (nc, nr) = (self.columns.len(), self.rows.len());
        let mut chart = ChartBuilder::on(&main)
            .caption(&self.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..nc as f64, 0f64..nr as f64)
            .map_err(|e| err(path, e))?;
        let cols = self.columns.clone();
        let rows = self.rows.clone();
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .axis_desc_style(("sans-serif", 16))
            .label_style(("sans-serif", 14))
            .x_labels(nc * 2 + 1)
            .y_labels(nr * 2 + 1)
            .x_label_formatter(&move |x| label_at(&cols, *x))
            .y_label_formatter(&move |y| label_at(&rows, *y))
            .draw()
            .map_err(|e| err(path, e))?;
        for r in 0..nr {
            for c in 0..nc {
                let v = self
                    .values
                    .get(r)
                    .and_then(|row| row.get(c))
                    .copied()
                    .flatten();
                let fill = v.map(|v| self.colour(v)).unwrap_or(RGBColor(215, 215, 215));
                let (x0, y0) = (c as f64, r as f64);
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(x0, y0), (x0 + 1.0, y0 + 1.0)],
                        fill.filled(),
                    )))
                    .map_err(|e| err(path, e))?;
                let text = match v {
                    Some(v) => (self.format)(v),
                    None => self
                        .missing
                        .get(r)
                        .and_then(|row| row.get(c))
                        .cloned()
                        .unwrap_or_default(),
                };
                // Dark text on the bright end of the scale, white on the dark end.
                let bright = v.is_none() || {
                    let RGBColor(rr, gg, bb) = fill;
                    0.299 * rr as f64 + 0.587 * gg as f64 + 0.114 * bb as f64 > 140.0
                };
                let colour = if bright {
                    RGBColor(0, 0, 0)
                } else {
                    RGBColor(255, 255, 255)
                };
                let style = TextStyle::from(("sans-serif", 13).into_font())
                    .color(&colour)
                    .pos(plotters::style::text_anchor::Pos::new(
                        plotters::style::text_anchor::HPos::Center,
                        plotters::style::text_anchor::VPos::Center,
                    ));
                chart
                    .draw_series(std::iter::once(Text::new(
                        text,
                        (x0 + 0.5, y0 + 0.5),
                        style,
                    )))
                    .map_err(|e| err(path, e))?;
            }
        }
        // Colour bar.
        let (lo, hi) = self.range;
        let mut cb = ChartBuilder::on(&bar)
            .margin_top(40)
            .margin_bottom(57)
            .margin_right(10)
            .y_label_area_size(55)
            .build_cartesian_2d(0f64..1.0, lo..hi)
            .map_err(|e| err(path, e))?;
        cb.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_desc(&self.colour_label)
            .axis_desc_style(("sans-serif", 15))
            .label_style(("sans-serif", 13))
            .y_labels(6)
            .y_label_formatter(&|y| {
                format!("{y:.3}")
                    .trim_end_matches('0')
                    .trim_end_matches('.')
                    .to_string()
            })
            .draw()
            .map_err(|e| err(path, e))?;
        let steps = 100;
        cb.draw_series((0..steps).map(|i| {
            let a = lo + (hi - lo) * i as f64 / steps as f64;
            let b = lo + (hi - lo) * (i + 1) as f64 / steps as f64;
            Rectangle::new([(0.0, a), (1.0, b)], self.colour((a + b) / 2.0).filled())
        }))
        .map_err(|e| err(path, e))?;
        Ok(())
    }
}

/// The label of the category whose centre is at `x` (labels are drawn at half-integers only).
fn label_at(labels: &[String], x: f64) -> String {
    let f = x - x.floor();
    if (f - 0.5).abs() > 1e-6 || x < 0.0 {
        return String::new();
    }
    labels.get(x.floor() as usize).cloned().unwrap_or_default()
}

/// A line chart on log–log axes (both axes base 10), points drawn as dots joined by lines;
/// points with a non-positive coordinate are skipped.
pub fn save_log_log(fig: &Figure, stem: impl AsRef<Path>) -> Result<Vec<PathBuf>, PlotError> {
    let stem = stem.as_ref();
    if !font_registered() {
        return Err(PlotError::NoFont);
    }
    let pts = || {
        fig.series
            .iter()
            .flat_map(|s| s.points.iter().copied())
            .filter(|&(x, y)| x > 0.0 && y > 0.0 && x.is_finite() && y.is_finite())
    };
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, 0.0f64, f64::INFINITY, 0.0f64);
    for (x, y) in pts() {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if !x0.is_finite() {
        return Err(PlotError::Empty(fig.title.clone()));
    }
    let (x0, x1, y0, y1) = (x0 / 1.5, x1 * 1.5, y0 / 1.5, y1 * 1.5);
    let svg = stem.with_extension("svg");
    {
        let root = SVGBackend::new(&svg, fig.size).into_drawing_area();
        draw_log_log(fig, &root, &svg, (x0, x1, y0, y1))?;
        root.present().map_err(|e| err(&svg, e))?;
    }
    let png = stem.with_extension("png");
    {
        let root = BitMapBackend::new(&png, fig.size).into_drawing_area();
        draw_log_log(fig, &root, &png, (x0, x1, y0, y1))?;
        root.present().map_err(|e| err(&png, e))?;
    }
    Ok(vec![svg, png])
}

fn draw_log_log<DB: DrawingBackend>(
    fig: &Figure,
    root: &DrawingArea<DB, Shift>,
    path: &Path,
    (x0, x1, y0, y1): (f64, f64, f64, f64),
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let mut chart = ChartBuilder::on(root)
        .caption(&fig.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc(&fig.x_label)
        .y_desc(&fig.y_label)
        .axis_desc_style(("sans-serif", 16))
        .label_style(("sans-serif", 14))
        .x_label_formatter(&|x| format!("{x}"))
        .y_label_formatter(&|y| format!("{y}"))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| err(path, e))?;
    let count = fig.series.len() as u32;
    for (i, s) in fig.series.iter().enumerate() {
        let c = RGBColor(s.color.0, s.color.1, s.color.2);
        // Earlier series drawn wider, so a later one on the same points stays visible inside it.
        let width = 2 * (count - i as u32) + 1;
        let p: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|&(x, y)| x > 0.0 && y > 0.0)
            .collect();
        chart
            .draw_series(p.iter().map(|&q| Circle::new(q, width + 2, c.filled())))
            .map_err(|e| err(path, e))?;
        let anno = chart
            .draw_series(LineSeries::new(
                p.iter().copied(),
                c.stroke_width(if s.dots { 0 } else { width }),
            ))
            .map_err(|e| err(path, e))?;
        if !s.label.is_empty() {
            anno.label(s.label.clone()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
            });
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(plotters::style::colors::BLACK)
        .draw()
        .map_err(|e| err(path, e))?;
    Ok(())
}
