//! The figures of a run (plotters; each written as PNG and SVG): the
//! return per iteration, and a predicted trajectory with its 95% band
//! beside real rollouts of the same policy; and of many runs, the learning
//! curves of each setting with their spread over seeds.
//!
//! Each figure is drawn once per backend by a function generic over
//! plotters' `DrawingBackend`, into a temporary file that is then renamed,
//! like every other file of a run directory.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::{PilcoError, Result};
use crate::metrics::IterationMetrics;
use crate::planner::PredictedTrajectory;

/// Pixel size of one panel.
const PANEL: (u32, u32) = (800, 300);

/// Colours of the real rollouts, the prediction and its band.
const REAL: RGBColor = RGBColor(200, 80, 30);
const PREDICTED: RGBColor = RGBColor(30, 90, 180);

type DrawResult<DB> = std::result::Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// Writes `stem.png` and `stem.svg` with `draw`, each atomically.
fn write_both(
    stem: &Path,
    size: (u32, u32),
    draw_png: impl Fn(&DrawingArea<BitMapBackend<'_>, Shift>) -> std::result::Result<(), String>,
    draw_svg: impl Fn(&DrawingArea<SVGBackend<'_>, Shift>) -> std::result::Result<(), String>,
) -> Result<()> {
    let fail = |path: &Path, e: String| PilcoError::Figure {
        path: path.to_path_buf(),
        message: e,
    };
    let png = with_ext(stem, "png");
    let tmp = with_ext(stem, "tmp.png");
    {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        draw_png(&root).map_err(|e| fail(&png, e))?;
        root.present().map_err(|e| fail(&png, e.to_string()))?;
    }
    rename(&tmp, &png)?;
    let svg = with_ext(stem, "svg");
    let tmp = with_ext(stem, "tmp.svg");
    {
        let root = SVGBackend::new(&tmp, size).into_drawing_area();
        draw_svg(&root).map_err(|e| fail(&svg, e))?;
        root.present().map_err(|e| fail(&svg, e.to_string()))?;
    }
    rename(&tmp, &svg)
}

fn with_ext(stem: &Path, ext: &str) -> PathBuf {
    let mut s = stem.as_os_str().to_owned();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}

fn rename(from: &Path, to: &Path) -> Result<()> {
    std::fs::rename(from, to).map_err(PilcoError::io(to))
}

/// `[lo, hi]` of the finite values, widened a little (and made non-empty).
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9 * (1.0 + lo.abs()));
    (lo - pad, hi + pad)
}

/// A chart of `f64` against `f64` on `DB`.
type IterationChart<'a, DB> =
    ChartContext<'a, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>;

/// The legend of a chart's labelled series, in one style for every figure.
fn legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut IterationChart<'a, DB>,
    position: SeriesLabelPosition,
) -> DrawResult<DB> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
}

/// A white chart of a value against the iteration (0: the random
/// trials), its mesh drawn.
fn iteration_chart<'a, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, Shift>,
    caption: &str,
    y_desc: &str,
    (xhi, ylo, yhi): (f64, f64, f64),
) -> std::result::Result<IterationChart<'a, DB>, DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.2..xhi + 0.2, ylo..yhi)?;
    chart
        .configure_mesh()
        .x_desc("iteration (0: random trials)")
        .y_desc(y_desc)
        .draw()?;
    Ok(chart)
}

/// `stem.{png,svg}`: the real and the predicted return of every iteration.
pub fn returns_figure(stem: &Path, metrics: &[IterationMetrics]) -> Result<()> {
    let real: Vec<(f64, f64)> = metrics.iter().map(|m| (m.iteration as f64, m.real_return)).collect();
    let predicted: Vec<(f64, f64)> = metrics
        .iter()
        .filter_map(|m| m.predicted_return.map(|p| (m.iteration as f64, p)))
        .collect();
    let (ylo, yhi) = range(real.iter().chain(&predicted).map(|p| p.1));
    let xhi = metrics.len().max(2) as f64 - 1.0;
    fn draw<DB: DrawingBackend>(
        root: &DrawingArea<DB, Shift>,
        real: &[(f64, f64)],
        predicted: &[(f64, f64)],
        (xhi, ylo, yhi): (f64, f64, f64),
    ) -> DrawResult<DB> {
        let mut chart = iteration_chart(root, "Return per iteration", "return", (xhi, ylo, yhi))?;
        chart
            .draw_series(LineSeries::new(real.iter().copied(), REAL.stroke_width(2)))?
            .label("real (environment)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], REAL));
        chart.draw_series(real.iter().map(|&p| Circle::new(p, 3, REAL.filled())))?;
        chart
            .draw_series(LineSeries::new(predicted.iter().copied(), PREDICTED.stroke_width(2)))?
            .label("predicted J")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], PREDICTED));
        chart.draw_series(predicted.iter().map(|&p| Circle::new(p, 3, PREDICTED.filled())))?;
        legend(&mut chart, SeriesLabelPosition::MiddleRight)
    }
    let b = (xhi, ylo, yhi);
    write_both(
        stem,
        (PANEL.0, PANEL.1 + 100),
        |r| draw(r, &real, &predicted, b).map_err(|e| e.to_string()),
        |r| draw(r, &real, &predicted, b).map_err(|e| e.to_string()),
    )
}

/// Colours of the settings in [`learning_curves_figure`].
const PALETTE: [RGBColor; 6] = [
    PREDICTED,
    REAL,
    RGBColor(40, 150, 60),
    RGBColor(140, 60, 170),
    RGBColor(120, 120, 120),
    RGBColor(200, 160, 0),
];

/// `stem.{png,svg}`: the real return per iteration of each setting, its
/// mean over the setting's runs as a line and their min-max spread as a
/// band (settings in the palette's colours, cycled).
pub fn learning_curves_figure(stem: &Path, settings: &[crate::summary::SettingSummary]) -> Result<()> {
    let (ylo, yhi) = range(
        settings
            .iter()
            .flat_map(|s| s.curve.iter().flat_map(|&(_, lo, hi)| [lo, hi])),
    );
    let xhi = settings.iter().map(|s| s.curve.len()).max().unwrap_or(0).max(2) as f64 - 1.0;
    fn draw<DB: DrawingBackend>(
        root: &DrawingArea<DB, Shift>,
        settings: &[crate::summary::SettingSummary],
        (xhi, ylo, yhi): (f64, f64, f64),
    ) -> DrawResult<DB> {
        let mut chart = iteration_chart(
            root,
            "Return per iteration (mean, min-max band)",
            "real return",
            (xhi, ylo, yhi),
        )?;
        for (k, s) in settings.iter().enumerate() {
            let colour = PALETTE[k % PALETTE.len()];
            let band: Vec<(f64, f64)> = s
                .curve
                .iter()
                .enumerate()
                .map(|(i, c)| (i as f64, c.2))
                .chain(s.curve.iter().enumerate().rev().map(|(i, c)| (i as f64, c.1)))
                .collect();
            chart.draw_series(std::iter::once(Polygon::new(band, colour.mix(0.15).filled())))?;
            let mean: Vec<(f64, f64)> = s.curve.iter().enumerate().map(|(i, c)| (i as f64, c.0)).collect();
            chart
                .draw_series(LineSeries::new(mean.iter().copied(), colour.stroke_width(2)))?
                .label(format!("{} ({} runs)", s.label, s.runs()))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
            chart.draw_series(mean.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)
    }
    let b = (xhi, ylo, yhi);
    write_both(
        stem,
        (PANEL.0, PANEL.1 + 200),
        |r| draw(r, settings, b).map_err(|e| e.to_string()),
        |r| draw(r, settings, b).map_err(|e| e.to_string()),
    )
}

/// `stem.{png,svg}`: one panel per state dimension (`labels`), the predicted
/// mean with its 95% band (`+- 1.96 sd`) and every real rollout
/// (`real[episode][t][dim]`), against time in seconds (`dt` per step).
pub fn prediction_figure(
    stem: &Path,
    labels: &[String],
    predicted: &PredictedTrajectory,
    real: &[Vec<Vec<f64>>],
    dt: f64,
) -> Result<()> {
    let d = labels.len();
    let panels: Vec<Panel> = (0..d)
        .map(|k| {
            let mean: Vec<(f64, f64)> = predicted
                .means
                .iter()
                .enumerate()
                .map(|(t, m)| (t as f64 * dt, m[k]))
                .collect();
            let band: Vec<(f64, f64, f64)> = predicted
                .means
                .iter()
                .zip(&predicted.covs)
                .enumerate()
                .map(|(t, (m, s))| {
                    let h = 1.96 * s[(k, k)].max(0.0).sqrt();
                    (t as f64 * dt, m[k] - h, m[k] + h)
                })
                .collect();
            let reals: Vec<Vec<(f64, f64)>> = real
                .iter()
                .map(|ep| ep.iter().enumerate().map(|(t, o)| (t as f64 * dt, o[k])).collect())
                .collect();
            let (ylo, yhi) = range(
                band.iter()
                    .flat_map(|b| [b.1, b.2])
                    .chain(reals.iter().flatten().map(|p| p.1)),
            );
            Panel {
                label: labels[k].clone(),
                mean,
                band,
                reals,
                y: (ylo, yhi),
            }
        })
        .collect();
    let xhi = (predicted.means.len().max(2) - 1) as f64 * dt;
    write_both(
        stem,
        (PANEL.0, PANEL.1 * d.max(1) as u32),
        |r| draw_panels(r, &panels, xhi).map_err(|e| e.to_string()),
        |r| draw_panels(r, &panels, xhi).map_err(|e| e.to_string()),
    )
}

/// One state dimension of [`prediction_figure`].
struct Panel {
    label: String,
    mean: Vec<(f64, f64)>,
    band: Vec<(f64, f64, f64)>,
    reals: Vec<Vec<(f64, f64)>>,
    y: (f64, f64),
}

fn draw_panels<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, panels: &[Panel], xhi: f64) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let areas = root.split_evenly((panels.len().max(1), 1));
    for (area, p) in areas.iter().zip(panels) {
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..xhi, p.y.0..p.y.1)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(p.label.as_str())
            .draw()?;
        let polygon: Vec<(f64, f64)> = p
            .band
            .iter()
            .map(|b| (b.0, b.2))
            .chain(p.band.iter().rev().map(|b| (b.0, b.1)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(polygon, PREDICTED.mix(0.2).filled())))?
            .label("95% band")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], PREDICTED.mix(0.2).filled()));
        chart
            .draw_series(LineSeries::new(p.mean.iter().copied(), PREDICTED.stroke_width(2)))?
            .label("predicted mean")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], PREDICTED));
        for (i, r) in p.reals.iter().enumerate() {
            let s = chart.draw_series(LineSeries::new(r.iter().copied(), REAL.mix(0.8)))?;
            if i == 0 {
                s.label("real rollouts")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], REAL));
            }
        }
        legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_are_written() {
        let dir = tempfile::tempdir().unwrap();
        let m = |i: usize, r: f64, p: Option<f64>| IterationMetrics {
            iteration: i,
            trials: i + 1,
            random_trials: 1,
            data_size: 10 * (i + 1),
            interaction_steps: 10 * (i + 1),
            interaction_seconds: 1.0,
            real_return: r,
            predicted_return: p,
            success: false,
            model_seconds: 0.0,
            policy_seconds: 0.0,
            seconds: 0.0,
            covariance_repairs: 0,
            policy_iterations: 0,
            policy_stop: String::new(),
            policy_best_start: None,
            kept_previous_policy: false,
            policy_failures: Vec::new(),
            model_objective: None,
            condition_number: None,
            model_failure: None,
        };
        let stem = dir.path().join("returns");
        returns_figure(&stem, &[m(0, -3.0, None), m(1, 5.0, Some(4.0))]).unwrap();
        assert!(with_ext(&stem, "png").exists() && with_ext(&stem, "svg").exists());
        let pred = PredictedTrajectory {
            means: vec![vec![0.0, 1.0], vec![0.5, 1.5]],
            covs: vec![faer::Mat::identity(2, 2), faer::Mat::identity(2, 2)],
            rewards: vec![0.0, 0.0],
            condition_numbers: vec![1.0, 1.0],
        };
        let real = vec![vec![vec![0.1, 0.9], vec![0.4, 1.6]]];
        let stem = dir.path().join("prediction");
        prediction_figure(&stem, &["x".into(), "v".into()], &pred, &real, 0.1).unwrap();
        assert!(with_ext(&stem, "png").exists() && with_ext(&stem, "svg").exists());
        assert!(!with_ext(&stem, "tmp.png").exists());
    }
}
