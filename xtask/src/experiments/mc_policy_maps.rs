//! Thesis Figures 4-4, 4-6, 4-7 and 4-8: the learned mountain-car policies
//! as heat maps of the action over (position, velocity) (Figure 4-4), and
//! phase portraits of trajectories coloured by the action, from
//! `U[-0.1, 0.1]` (Figure 4-6) and from the valley `U[-0.6, -0.4]`
//! (Figure 4-7), and DKL-PILCO's valley trajectories drawn over its policy
//! (Figure 4-8). The policies are those of seed 0 learned from
//! `U[-0.1, 0.1]`, as in the thesis's section 4-2-1.

use anyhow::Result;
use policies::Policy;

use super::Ctx;
use super::runs::{Method, Noise, RunOutcome, Start, runs, trajectories};
use crate::output::{OutDir, Section, figure, table};
use crate::plot::{Figure, HeatMap, Panel, Scatter};

/// The range of the policy maps' positions: the environment's whole range.
pub(crate) const POS: (f64, f64) = (-1.2, 0.6);
/// The range of their velocities.
pub(crate) const VEL: (f64, f64) = (-0.07, 0.07);

/// Cells of the policy maps along (position, velocity).
pub(crate) fn grid_size(quick: bool) -> (usize, usize) {
    if quick { (40, 30) } else { (120, 90) }
}

/// The cell centres of an `nx x ny` grid over [`POS`] x [`VEL`].
pub(crate) fn grid_centres(nx: usize, ny: usize) -> (Vec<f64>, Vec<f64>) {
    let centres = |(lo, hi): (f64, f64), n: usize| -> Vec<f64> {
        (0..n).map(|i| lo + (hi - lo) * (i as f64 + 0.5) / n as f64).collect()
    };
    (centres(POS, nx), centres(VEL, ny))
}

/// The policy's action on a grid of (position, velocity).
pub(crate) fn heat(r: &RunOutcome, nx: usize, ny: usize) -> Result<HeatMap> {
    let features = r.features();
    let (xs, ys) = grid_centres(nx, ny);
    let mut z = Vec::new();
    let mut u = [0.0];
    let mut values = vec![vec![0.0; ny]; nx];
    for (i, &x) in xs.iter().enumerate() {
        for (j, &y) in ys.iter().enumerate() {
            features.apply(&[x, y], &mut z);
            r.policy()
                .act(&z, &mut u)
                .map_err(|e| anyhow::anyhow!("{} policy at ({x}, {y}): {e}", r.method.name()))?;
            values[i][j] = u[0];
        }
    }
    Ok(HeatMap {
        title: format!("{} policy (seed {})", r.method.name(), r.seed),
        x_label: "position".into(),
        y_label: "velocity".into(),
        xs,
        ys,
        values,
        c_range: (-1.0, 1.0),
        overlay: Vec::new(),
    })
}

/// The CSV rows `(method, position, velocity, action)` of a policy map.
pub(crate) fn grid_rows(method: &str, h: &HeatMap) -> Vec<Vec<String>> {
    let mut rows = Vec::new();
    for (i, x) in h.xs.iter().enumerate() {
        for (j, y) in h.ys.iter().enumerate() {
            rows.push(vec![
                method.to_string(),
                format!("{x:.5}"),
                format!("{y:.6}"),
                format!("{:.5}", h.values[i][j]),
            ]);
        }
    }
    rows
}

/// Phase-portrait points `(position, velocity, action)` of `episodes`
/// episodes from `start`; also the number that reached the goal.
/// `(position, velocity, action)` points.
type Points = Vec<(f64, f64, f64)>;

fn portrait(r: &RunOutcome, start: Start, episodes: usize) -> Result<(Points, usize)> {
    let ts = trajectories(&r.config, r.policy(), start, Noise::default(), episodes, r.seed, None)?;
    let mut pts = Vec::new();
    let mut goal = 0;
    for t in &ts {
        goal += usize::from(t.terminated);
        for (k, a) in t.actions.iter().enumerate() {
            let o = &t.states[k];
            pts.push((o[0], o[1], a[0].clamp(-1.0, 1.0)));
        }
    }
    Ok((pts, goal))
}

/// Runs the experiment.
pub fn run(ctx: &Ctx, out: &OutDir) -> Result<Section> {
    let (nx, ny) = grid_size(ctx.quick);
    let episodes = if ctx.quick { 5 } else { 20 };
    let mut heats = Vec::new();
    let mut phase = Vec::new();
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    let mut csv = Vec::new();
    let mut dkl_overlay = None;
    for method in [Method::Dkl, Method::Pilco] {
        let rs = match runs(ctx, method, Start::Centre)? {
            Err(why) => {
                notes.push(format!("{}: not run, {why}.", method.name()));
                continue;
            }
            Ok(rs) => rs,
        };
        let r = &rs[0];
        let h = heat(r, nx, ny)?;
        csv.extend(grid_rows(method.name(), &h));
        let left = h.values.iter().flatten().filter(|v| **v < -0.5).count() as f64 / (nx * ny) as f64;
        let right = h.values.iter().flatten().filter(|v| **v > 0.5).count() as f64 / (nx * ny) as f64;
        let mut cells = Vec::new();
        for start in [Start::Centre, Start::Valley] {
            let (pts, goal) = portrait(r, start, episodes)?;
            cells.push(format!("{goal} of {episodes}"));
            if method == Method::Dkl && start == Start::Valley {
                dkl_overlay = Some(pts.iter().map(|p| (p.0, p.1)).collect::<Vec<_>>());
            }
            phase.push(Panel::Scatter(Scatter {
                title: format!("{}, start {}", method.name(), start.label()),
                x_label: "position".into(),
                y_label: "velocity".into(),
                points: pts,
                c_range: (-1.0, 1.0),
                vlines: vec![0.45],
                x_range: Some(POS),
                y_range: Some(VEL),
            }));
        }
        rows.push(vec![
            method.name().into(),
            format!("{:.0}%", 100.0 * left),
            format!("{:.0}%", 100.0 * right),
            cells[0].clone(),
            cells[1].clone(),
        ]);
        heats.push((method, h));
    }
    out.csv("policy_grid.csv", &["method", "position", "velocity", "action"], &csv)?;
    let mut figures = Vec::new();
    let mut body = String::new();
    if !heats.is_empty() {
        let n = heats.len();
        Figure {
            panels: heats.iter().map(|(_, h)| Panel::Heat(h.clone())).collect(),
            cols: n,
            size: (if n > 1 { 1000 } else { 800 }, 500),
        }
        .save(&out.path("policy_maps"))?;
        let n_phase = phase.len();
        Figure {
            panels: phase,
            cols: 2,
            size: (1000, if n_phase > 2 { 800 } else { 450 }),
        }
        .save(&out.path("phase_portraits"))?;
        figures.push("policy_maps.png".to_string());
        figures.push("phase_portraits.png".to_string());
        body.push_str(&table(
            &[
                "method",
                "grid cells with action < -0.5",
                "with action > 0.5",
                "episodes at the goal from [-0.1, 0.1]",
                "from [-0.6, -0.4]",
            ],
            &rows,
        ));
        body.push_str(&figure(
            "policies over (position, velocity); dark blue -1, yellow +1 (Figure 4-4)",
            "policy_maps.png",
        ));
        body.push_str(&figure(
            "phase portraits coloured by the action (Figures 4-6 and 4-7); dashed: the goal at 0.45",
            "phase_portraits.png",
        ));
    }
    if let (Some((_, h)), Some(overlay)) = (heats.iter().find(|(m, _)| *m == Method::Dkl), dkl_overlay) {
        let mut h = h.clone();
        h.title = "DKL-PILCO: valley trajectories over its policy".into();
        h.overlay = overlay;
        Figure::single(Panel::Heat(h)).save(&out.path("trajectories_over_policy"))?;
        figures.push("trajectories_over_policy.png".to_string());
        body.push_str(&figure(
            "DKL-PILCO trajectories from the valley (white) over its policy (Figure 4-8)",
            "trajectories_over_policy.png",
        ));
    }
    for n in &notes {
        body.push_str(&format!("- {n}\n"));
    }
    body.push_str(
        "\nThe thesis shows these as figures; it describes DKL-PILCO's policy as splitting the plane \
         into two zones, full push left or full push right depending on the velocity, and PILCO's as \
         more complex. The table's shares of grid cells with a saturated action measure how close \
         ours is to such a bang-bang split (the rest of the plane has intermediate actions). Our \
         policies are those of seed 0; other seeds learn other maps, so the \
         shapes are not expected to match the thesis's cell for cell.\n",
    );
    Ok(Section {
        id: "mc-policy-maps".into(),
        title: "Mountain car: policies and phase portraits".into(),
        thesis: "Figures 4-4, 4-6, 4-7, 4-8".into(),
        body,
        command: String::new(),
        seconds: 0.0,
        figures,
    })
}
