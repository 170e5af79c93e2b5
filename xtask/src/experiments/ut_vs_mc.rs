//! Thesis Table 3-2 (section 3-3-1): the unscented transform against Monte
//! Carlo for `y = exp(x)`, `x ~ N([1, 0.5], diag(0.1, 0.05))`.
//!
//! The pseudo-ground truth is the sample mean and covariance of `10^6`
//! transformed samples (as the thesis; `10^5` in quick mode); the "normed
//! residual" is the Euclidean norm of the mean's difference and the
//! Frobenius norm of the covariance's (what NumPy's `norm` gives). MC
//! estimates with `n = 10, 100, 1000` samples are repeated with independent
//! seeds (the thesis shows one draw) so that their spread is visible; the UT
//! uses the maths.md defaults `(alpha, beta, kappa) = (1, 0, 0)`, 5 points, and
//! `ut::unscented_transform` on the tape. The exact lognormal moments are
//! given as a second reference.

use ad_core::{Mat, Tape};
use anyhow::{Context, Result};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use ut::{UtParams, unscented_transform};

use super::Ctx;
use crate::output::{OutDir, Section, figure, mean_sd, sci, table};
use crate::plot::{Figure, LinePlot, Panel, Series, Style};

const MU: [f64; 2] = [1.0, 0.5];
const VAR: [f64; 2] = [0.1, 0.05];
/// The thesis's UT row.
const THESIS_UT: (f64, f64) = (2.19e-3, 4.31e-2);
/// The thesis's MC rows (one draw each): samples, mean, covariance residual.
const THESIS_MC: [(usize, f64, f64); 3] = [
    (10, 1.52e-1, 2.77e-1),
    (100, 1.11e-1, 1.00e-1),
    (1000, 2.13e-2, 1.12e-1),
];

/// Mean (2) and covariance (2 x 2) of `exp(x)` from `n` samples.
fn mc(seed: u64, n: usize) -> ([f64; 2], [[f64; 2]; 2]) {
    let mut r = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut sum = [0.0; 2];
    let mut ys = Vec::with_capacity(n);
    for _ in 0..n {
        // Box-Muller, two independent normals.
        let u1: f64 = 1.0 - r.random::<f64>();
        let u2: f64 = r.random::<f64>();
        let rad = (-2.0 * u1.ln()).sqrt();
        let z = [
            rad * (std::f64::consts::TAU * u2).cos(),
            rad * (std::f64::consts::TAU * u2).sin(),
        ];
        let y = [
            (MU[0] + VAR[0].sqrt() * z[0]).exp(),
            (MU[1] + VAR[1].sqrt() * z[1]).exp(),
        ];
        sum[0] += y[0];
        sum[1] += y[1];
        ys.push(y);
    }
    let m = [sum[0] / n as f64, sum[1] / n as f64];
    let mut c = [[0.0; 2]; 2];
    for y in &ys {
        for i in 0..2 {
            for j in 0..2 {
                c[i][j] += (y[i] - m[i]) * (y[j] - m[j]);
            }
        }
    }
    let denom = (n.max(2) - 1) as f64;
    for row in &mut c {
        for v in row.iter_mut() {
            *v /= denom;
        }
    }
    (m, c)
}

fn exact() -> ([f64; 2], [[f64; 2]; 2]) {
    let m = [(MU[0] + VAR[0] / 2.0).exp(), (MU[1] + VAR[1] / 2.0).exp()];
    let p = [[VAR[0], 0.0], [0.0, VAR[1]]];
    let mut c = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            c[i][j] = (MU[i] + MU[j] + (p[i][i] + p[j][j]) / 2.0).exp() * p[i][j].exp_m1();
        }
    }
    (m, c)
}

fn unscented(params: UtParams) -> Result<([f64; 2], [[f64; 2]; 2])> {
    let mut tape = Tape::new();
    let mu = tape.constant(Mat::from_fn(1, 2, |_, j| MU[j]));
    let p = tape.constant(Mat::from_fn(2, 2, |i, j| if i == j { VAR[i] } else { 0.0 }));
    let out =
        unscented_transform(&mut tape, mu, p, &params, |t, x| Ok(t.exp(x)?)).context("the unscented transform")?;
    let m = tape.value(out.mean).context("UT mean")?;
    let s = tape.value(out.cov).context("UT covariance")?;
    Ok(([m[(0, 0)], m[(0, 1)]], [[s[(0, 0)], s[(0, 1)]], [s[(1, 0)], s[(1, 1)]]]))
}

fn res_mean(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn res_cov(a: &[[f64; 2]; 2], b: &[[f64; 2]; 2]) -> f64 {
    let mut s = 0.0;
    for i in 0..2 {
        for j in 0..2 {
            s += (a[i][j] - b[i][j]).powi(2);
        }
    }
    s.sqrt()
}

/// Runs the experiment.
pub fn run(ctx: &Ctx, out: &OutDir) -> Result<Section> {
    let truth_n = if ctx.quick { 100_000 } else { 1_000_000 };
    let reps = if ctx.quick { 10 } else { 100 };
    let (tm, tc) = mc(1_000_000, truth_n);
    let (em, ec) = exact();
    let (um, uc) = unscented(UtParams::default())?;
    let (am, ac) = unscented(UtParams::new(1.0, 2.0, -1.0))?;
    let sample_sizes: Vec<usize> = vec![10, 30, 100, 300, 1000, 3000, 10_000];
    let mut csv = Vec::new();
    let mut curve_m = Vec::new();
    let mut curve_c = Vec::new();
    let mut rows = Vec::new();
    for &n in &sample_sizes {
        let (mut rm, mut rc) = (Vec::new(), Vec::new());
        for r in 0..reps {
            let (m, c) = mc(10_000 + 1000 * n as u64 + r as u64, n);
            rm.push(res_mean(&tm, &m));
            rc.push(res_cov(&tc, &c));
            csv.push(vec![n.to_string(), r.to_string(), rm[r].to_string(), rc[r].to_string()]);
        }
        let (mm, ms) = mean_sd(&rm);
        let (cm, cs) = mean_sd(&rc);
        curve_m.push((n as f64, mm, ms));
        curve_c.push((n as f64, cm, cs));
        if let Some(&(_, thm, thc)) = THESIS_MC.iter().find(|t| t.0 == n) {
            rows.push(vec![
                format!("MC, {n} samples (mean +- sd of {reps} draws)"),
                format!("{} +- {}", sci(mm), sci(ms)),
                format!("{} +- {}", sci(cm), sci(cs)),
                sci(thm),
                sci(thc),
            ]);
        }
    }
    let (ut_rm, ut_rc) = (res_mean(&tm, &um), res_cov(&tc, &uc));
    rows.push(vec![
        "UT (1, 0, 0), 5 points".into(),
        sci(ut_rm),
        sci(ut_rc),
        sci(THESIS_UT.0),
        sci(THESIS_UT.1),
    ]);
    rows.push(vec![
        "UT (1, 2, -1), 5 points".into(),
        sci(res_mean(&tm, &am)),
        sci(res_cov(&tc, &ac)),
        "".into(),
        "".into(),
    ]);
    rows.push(vec![
        format!("exact lognormal moments vs the {truth_n}-sample truth"),
        sci(res_mean(&tm, &em)),
        sci(res_cov(&tc, &ec)),
        "".into(),
        "".into(),
    ]);
    out.csv(
        "mc_residuals.csv",
        &["samples", "draw", "mean_residual", "cov_residual"],
        &csv,
    )?;
    out.json(
        "ut.json",
        &serde_json::json!({
            "truth_samples": truth_n,
            "truth_mean": tm, "truth_cov": tc,
            "exact_mean": em, "exact_cov": ec,
            "ut_mean": um, "ut_cov": uc,
            "ut_residual_mean": ut_rm, "ut_residual_cov": ut_rc,
            "ut_vs_exact_mean": res_mean(&em, &um), "ut_vs_exact_cov": res_cov(&ec, &uc),
            "thesis_ut": [THESIS_UT.0, THESIS_UT.1],
        }),
    )?;

    let panel = |title: &str, curve: &[(f64, f64, f64)], ut: f64| {
        Panel::Line(LinePlot {
            title: title.into(),
            x_label: "MC samples".into(),
            y_label: "normed residual".into(),
            log_x: true,
            log_y: true,
            series: vec![
                Series::line(
                    "MC (mean over draws, +-1 sd)",
                    curve.iter().map(|c| (c.0, c.1)).collect(),
                    0,
                )
                .with_style(Style::LinePoints)
                .with_band(
                    curve
                        .iter()
                        .map(|c| (c.0, (c.1 - c.2).max(c.1 * 0.05), c.1 + c.2))
                        .collect(),
                ),
                Series::line(
                    "UT, 5 points",
                    vec![(curve[0].0, ut), (curve[curve.len() - 1].0, ut)],
                    1,
                )
                .with_style(Style::Dashed),
            ],
            vlines: vec![],
        })
    };
    let fig = Figure::grid(
        vec![
            panel("mean residual", &curve_m, ut_rm),
            panel("covariance residual (Frobenius)", &curve_c, ut_rc),
        ],
        2,
    );
    fig.save(&out.path("residuals"))?;

    let ut_beats = curve_m
        .iter()
        .zip(&curve_c)
        .take_while(|(m, c)| m.1 > ut_rm && c.1 > ut_rc)
        .last()
        .map(|(m, _)| m.0 as usize);
    let mut body = String::new();
    body.push_str(&table(
        &[
            "method",
            "mean residual (ours)",
            "covariance residual (ours)",
            "mean (thesis)",
            "covariance (thesis)",
        ],
        &rows,
    ));
    body.push_str(&figure(
        "MC residuals against sample size, UT as a dashed line",
        "residuals.png",
    ));
    body.push_str(&format!(
        "Ours against the thesis: the UT's residuals are {} (mean) and {} (covariance) against the \
         thesis's {} and {}. They are of the same order but not equal: the thesis does not give its UT \
         parameters (we use the maths.md defaults; the (1, 2, -1) row shows the variant its text suggests) \
         and the residual is measured against a sampled truth whose own error (the exact-moments row, {:.0}% of the UT's mean residual) \
         makes the last digits sampling noise. {} The \
         thesis's MC rows are single draws; ours are means over {reps} draws, which is why we do not \
         compare them digit for digit: {}\n",
        sci(ut_rm),
        sci(ut_rc),
        sci(THESIS_UT.0),
        sci(THESIS_UT.1),
        100.0 * res_mean(&tm, &em) / ut_rm,
        match ut_beats {
            Some(n) => format!(
                "On average the UT's 5 points beat Monte Carlo on both residuals up to {n} samples, the \
                 thesis's claim (that it beats 10, 100 and 1000 samples) holds {}.",
                if n >= 1000 {
                    "in full"
                } else {
                    "for the smaller sample sizes only: for this mild nonlinearity 1000 samples are of the UT's order"
                }
            ),
            None =>
                "On average Monte Carlo with 10 samples already matches the UT here, unlike the thesis's claim.".into(),
        },
        {
            let outside: Vec<String> = THESIS_MC
                .iter()
                .filter_map(|&(n, thm, thc)| {
                    let i = sample_sizes.iter().position(|&s| s == n)?;
                    let (m, c) = (curve_m[i], curve_c[i]);
                    let far = (thm - m.1).abs() > 2.0 * m.2 || (thc - c.1).abs() > 2.0 * c.2;
                    far.then(|| format!("n = {n}"))
                })
                .collect();
            if outside.is_empty() {
                "every thesis MC value lies within two standard deviations of our mean.".to_string()
            } else {
                format!(
                    "the thesis's values for {} lie more than two of our standard deviations from our mean.",
                    outside.join(", ")
                )
            }
        }
    ));
    Ok(Section {
        id: "ut-vs-mc".into(),
        title: "Unscented transform against Monte Carlo".into(),
        thesis: "Table 3-2".into(),
        body,
        command: String::new(),
        seconds: 0.0,
        figures: vec!["residuals.png".into()],
    })
}
