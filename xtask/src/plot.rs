//! The figures of the experiments, drawn with plotters to PNG and SVG.
//!
//! A [`Figure`] is a grid of [`Panel`]s: line plots with optional 95% bands
//! ([`LinePlot`]), scatter plots coloured by a value (phase portraits
//! coloured by the action, [`Scatter`]) and heat maps with optional
//! overlaid points ([`HeatMap`]). Log axes are drawn by plotting `log10` of
//! the values on a linear axis (the axis label says so), which keeps one
//! code path for every panel. [`qq_points`] gives the normal quantiles of a
//! Q-Q plot (statrs' inverse normal CDF).

use std::path::Path;

use anyhow::{Context, Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use statrs::distribution::{ContinuousCDF, Normal};

/// Default size of a one-panel figure (pixels).
pub const SIZE: (u32, u32) = (800, 500);

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Style {
    /// A solid line.
    Line,
    /// A dashed line.
    Dashed,
    /// Small filled circles.
    Points,
    /// A line with circle markers.
    LinePoints,
}

/// One series of a line plot.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// `(x, y)` points.
    pub points: Vec<(f64, f64)>,
    /// Optional band `(x, low, high)` drawn shaded behind the line.
    pub band: Option<Vec<(f64, f64, f64)>>,
    /// Drawing style.
    pub style: Style,
    /// Palette index of the colour.
    pub colour: usize,
}

impl Series {
    /// A solid line of palette colour `colour`.
    pub fn line(name: impl Into<String>, points: Vec<(f64, f64)>, colour: usize) -> Self {
        Self {
            name: name.into(),
            points,
            band: None,
            style: Style::Line,
            colour,
        }
    }

    /// The same series drawn as `style`.
    pub fn with_style(mut self, style: Style) -> Self {
        self.style = style;
        self
    }

    /// The same series with a shaded band.
    pub fn with_band(mut self, band: Vec<(f64, f64, f64)>) -> Self {
        self.band = Some(band);
        self
    }
}

/// A line plot.
#[derive(Debug, Clone, Default)]
pub struct LinePlot {
    /// Panel title.
    pub title: String,
    /// Horizontal axis label.
    pub x_label: String,
    /// Vertical axis label.
    pub y_label: String,
    /// Plot `log10(x)`.
    pub log_x: bool,
    /// Plot `log10(y)`.
    pub log_y: bool,
    /// The series.
    pub series: Vec<Series>,
    /// Vertical reference lines `(x, label)` (dashed, grey).
    pub vlines: Vec<(f64, String)>,
}

/// Points coloured by a value in `[c_min, c_max]` (viridis).
#[derive(Debug, Clone, Default)]
pub struct Scatter {
    /// Panel title.
    pub title: String,
    /// Horizontal axis label.
    pub x_label: String,
    /// Vertical axis label.
    pub y_label: String,
    /// `(x, y, value)`.
    pub points: Vec<(f64, f64, f64)>,
    /// Range of the colour scale.
    pub c_range: (f64, f64),
    /// Vertical reference lines (e.g. the goal at 0.45).
    pub vlines: Vec<f64>,
    /// Fixed axis ranges (else from the data).
    pub x_range: Option<(f64, f64)>,
    /// Fixed axis ranges (else from the data).
    pub y_range: Option<(f64, f64)>,
}

/// A heat map over a regular grid, with optional overlaid points.
#[derive(Debug, Clone, Default)]
pub struct HeatMap {
    /// Panel title.
    pub title: String,
    /// Horizontal axis label.
    pub x_label: String,
    /// Vertical axis label.
    pub y_label: String,
    /// Grid cell centres along x.
    pub xs: Vec<f64>,
    /// Grid cell centres along y.
    pub ys: Vec<f64>,
    /// `values[i][j]` at `(xs[i], ys[j])`.
    pub values: Vec<Vec<f64>>,
    /// Range of the colour scale.
    pub c_range: (f64, f64),
    /// Points drawn on top (white, black outline).
    pub overlay: Vec<(f64, f64)>,
}

/// One panel of a figure.
#[derive(Debug, Clone)]
pub enum Panel {
    /// Lines with bands.
    Line(LinePlot),
    /// Coloured points.
    Scatter(Scatter),
    /// A heat map.
    Heat(HeatMap),
}

/// A grid of panels.
#[derive(Debug, Clone)]
pub struct Figure {
    /// The panels, row by row.
    pub panels: Vec<Panel>,
    /// Panels per row.
    pub cols: usize,
    /// Pixel size of the whole figure.
    pub size: (u32, u32),
}

impl Figure {
    /// One panel at the default size.
    pub fn single(panel: Panel) -> Self {
        Self {
            panels: vec![panel],
            cols: 1,
            size: SIZE,
        }
    }

    /// A grid of panels at the default size.
    pub fn grid(panels: Vec<Panel>, cols: usize) -> Self {
        Self {
            panels,
            cols: cols.max(1),
            size: SIZE,
        }
    }

    /// Writes `<stem>.png` and `<stem>.svg`.
    pub fn save(&self, stem: &Path) -> Result<()> {
        let png = stem.with_extension("png");
        let svg = stem.with_extension("svg");
        {
            let root = BitMapBackend::new(&png, self.size).into_drawing_area();
            self.draw(root).with_context(|| format!("drawing {}", png.display()))?;
        }
        {
            let root = SVGBackend::new(&svg, self.size).into_drawing_area();
            self.draw(root).with_context(|| format!("drawing {}", svg.display()))?;
        }
        Ok(())
    }

    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(err)?;
        let rows = self.panels.len().div_ceil(self.cols);
        let areas = root.split_evenly((rows, self.cols));
        for (panel, area) in self.panels.iter().zip(areas) {
            match panel {
                Panel::Line(p) => draw_lines(&area, p)?,
                Panel::Scatter(p) => draw_scatter(&area, p)?,
                Panel::Heat(p) => draw_heat(&area, p)?,
            }
        }
        root.present().map_err(err)?;
        Ok(())
    }
}

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("plotters: {e:?}")
}

/// The palette of line colours.
pub fn palette(i: usize) -> RGBColor {
    const P: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];
    P[i % P.len()]
}

/// Viridis-like colour of `t` in `[0, 1]` (dark blue to bright yellow).
pub fn viridis(t: f64) -> RGBColor {
    const A: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let s = t * (A.len() - 1) as f64;
    let i = (s.floor() as usize).min(A.len() - 2);
    let f = s - i as f64;
    let lerp = |a: f64, b: f64| (a + (b - a) * f).round() as u8;
    RGBColor(
        lerp(A[i].0, A[i + 1].0),
        lerp(A[i].1, A[i + 1].1),
        lerp(A[i].2, A[i + 1].2),
    )
}

fn tx(v: f64, log: bool) -> f64 {
    if log { v.log10() } else { v }
}

/// A padded range of finite values (a unit range around a constant).
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-300_f64.max(1e-12 * hi.abs()) {
        return (lo - 0.5 * lo.abs().max(1.0), hi + 0.5 * hi.abs().max(1.0));
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

fn axis_label(label: &str, log: bool) -> String {
    if log {
        format!("log10 {label}")
    } else {
        label.to_string()
    }
}

fn draw_lines<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &LinePlot) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let xs = p.series.iter().flat_map(|s| s.points.iter().map(|q| tx(q.0, p.log_x)));
    let (x0, x1) = range(xs.chain(p.vlines.iter().map(|v| tx(v.0, p.log_x))));
    let ys = p.series.iter().flat_map(|s| {
        s.points.iter().map(|q| tx(q.1, p.log_y)).chain(
            s.band
                .iter()
                .flatten()
                .flat_map(|b| [tx(b.1, p.log_y), tx(b.2, p.log_y)]),
        )
    });
    let (y0, y1) = range(ys);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(axis_label(&p.x_label, p.log_x))
        .y_desc(axis_label(&p.y_label, p.log_y))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(err)?;
    for s in &p.series {
        let colour = palette(s.colour);
        if let Some(band) = &s.band {
            let mut poly: Vec<(f64, f64)> = band.iter().map(|b| (tx(b.0, p.log_x), tx(b.2, p.log_y))).collect();
            poly.extend(band.iter().rev().map(|b| (tx(b.0, p.log_x), tx(b.1, p.log_y))));
            poly.retain(|q| q.0.is_finite() && q.1.is_finite());
            chart
                .draw_series(std::iter::once(Polygon::new(poly, colour.mix(0.2).filled())))
                .map_err(err)?;
        }
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .map(|q| (tx(q.0, p.log_x), tx(q.1, p.log_y)))
            .filter(|q| q.0.is_finite() && q.1.is_finite())
            .collect();
        let legend_colour = colour;
        // An unnamed series (a reference line) stays out of the legend.
        let named = !s.name.is_empty();
        match s.style {
            Style::Line | Style::LinePoints => {
                let drawn = chart
                    .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                    .map_err(err)?;
                if named {
                    drawn.label(&s.name).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 16, y)], legend_colour.stroke_width(2))
                    });
                }
                if s.style == Style::LinePoints {
                    chart
                        .draw_series(pts.iter().map(|&q| Circle::new(q, 3, colour.filled())))
                        .map_err(err)?;
                }
            }
            Style::Dashed => {
                let drawn = chart
                    .draw_series(DashedLineSeries::new(pts.clone(), 6, 4, colour.stroke_width(2)))
                    .map_err(err)?;
                if named {
                    drawn.label(&s.name).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 16, y)], legend_colour.stroke_width(1))
                    });
                }
            }
            Style::Points => {
                let drawn = chart
                    .draw_series(pts.iter().map(|&q| Circle::new(q, 2, colour.mix(0.7).filled())))
                    .map_err(err)?;
                if named {
                    drawn
                        .label(&s.name)
                        .legend(move |(x, y)| Circle::new((x + 8, y), 3, legend_colour.filled()));
                }
            }
        }
    }
    for (x, label) in &p.vlines {
        let x = tx(*x, p.log_x);
        chart
            .draw_series(DashedLineSeries::new(
                vec![(x, y0), (x, y1)],
                5,
                5,
                BLACK.mix(0.5).stroke_width(1),
            ))
            .map_err(err)?
            .label(label)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.mix(0.5)));
    }
    if p.series.iter().any(|s| !s.name.is_empty()) {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK.mix(0.3))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

fn draw_scatter<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Scatter) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (x0, x1) = p.x_range.unwrap_or_else(|| range(p.points.iter().map(|q| q.0)));
    let (y0, y1) = p.y_range.unwrap_or_else(|| range(p.points.iter().map(|q| q.1)));
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(err)?;
    let (c0, c1) = p.c_range;
    chart
        .draw_series(
            p.points
                .iter()
                .filter(|q| q.0.is_finite() && q.1.is_finite())
                .map(|&(x, y, c)| Circle::new((x, y), 2, viridis((c - c0) / (c1 - c0)).filled())),
        )
        .map_err(err)?;
    for &x in &p.vlines {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(x, y0), (x, y1)],
                5,
                5,
                BLACK.stroke_width(1),
            ))
            .map_err(err)?;
    }
    Ok(())
}

fn draw_heat<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &HeatMap) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let step = |v: &[f64]| if v.len() > 1 { v[1] - v[0] } else { 1.0 };
    let (dx, dy) = (step(&p.xs), step(&p.ys));
    let (x0, x1) = (p.xs[0] - dx / 2.0, p.xs[p.xs.len() - 1] + dx / 2.0);
    let (y0, y1) = (p.ys[0] - dy / 2.0, p.ys[p.ys.len() - 1] + dy / 2.0);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .disable_mesh()
        .draw()
        .map_err(err)?;
    let (c0, c1) = p.c_range;
    let mut cells = Vec::with_capacity(p.xs.len() * p.ys.len());
    for (i, &x) in p.xs.iter().enumerate() {
        for (j, &y) in p.ys.iter().enumerate() {
            let c = viridis((p.values[i][j] - c0) / (c1 - c0));
            cells.push(Rectangle::new(
                [(x - dx / 2.0, y - dy / 2.0), (x + dx / 2.0, y + dy / 2.0)],
                c.filled(),
            ));
        }
    }
    chart.draw_series(cells).map_err(err)?;
    chart
        .draw_series(
            p.overlay
                .iter()
                .filter(|q| q.0 >= x0 && q.0 <= x1 && q.1 >= y0 && q.1 <= y1)
                .map(|&q| Circle::new(q, 2, WHITE.filled())),
        )
        .map_err(err)?;
    Ok(())
}

/// Q-Q points of `residuals` against the standard normal: `(theoretical
/// quantile, standardised sample quantile)`, at most `max_points` of them
/// (evenly spaced in rank). Plotting positions `(i + 0.5) / n`.
pub fn qq_points(residuals: &[f64], max_points: usize) -> Vec<(f64, f64)> {
    let n = residuals.len();
    if n < 2 {
        return Vec::new();
    }
    let mean = residuals.iter().sum::<f64>() / n as f64;
    let sd = (residuals.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    let mut z: Vec<f64> = residuals.iter().map(|r| (r - mean) / sd.max(1e-300)).collect();
    z.sort_by(f64::total_cmp);
    let normal = Normal::standard();
    let stride = n.div_ceil(max_points.max(1)).max(1);
    (0..n)
        .step_by(stride)
        .map(|i| (normal.inverse_cdf((i as f64 + 0.5) / n as f64), z[i]))
        .collect()
}
