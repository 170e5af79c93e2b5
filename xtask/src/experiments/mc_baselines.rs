//! Thesis Figure 4-5: the policies of the model-free baselines SAC and TD3
//! on Gymnasium's MountainCarContinuous-v0, beside DKL-PILCO's of Figure
//! 4-4, with the environment steps each needed.
//!
//! The thesis took agents the RL Zoo had trained with Stable-Baselines3;
//! their model files are not reachable from here, so both agents are
//! trained here by the same library with the Zoo's tuned hyperparameters
//! for this environment (`xtask/python/sb3_baselines.py`: SAC 50 000 steps,
//! TD3 300 000), in the Python interpreter of `PILCO_PYTHON`, else
//! `target/pyenv` (`bash .ci/python-env --baselines` installs PyTorch and
//! Stable-Baselines3 there), else `python3`. Each agent's result is kept in
//! `<out>/_runs/sb3_<algo>_<seed>.json` and reused when its settings match
//! (not under `--quick` or `--fresh`).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use super::Ctx;
use super::mc_policy_maps::{POS, VEL, grid_centres, grid_rows, grid_size, heat};
use super::runs::{Method, Noise, Start, evaluate, read_json, runs};
use crate::output::{OutDir, Section, figure, mean_sd, table};
use crate::plot::{Figure, HeatMap, Panel};

/// A model-free baseline of the thesis's Figure 4-5.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Algo {
    Sac,
    Td3,
}

impl Algo {
    const ALL: [Algo; 2] = [Algo::Sac, Algo::Td3];

    /// The script's `--algo`.
    fn id(self) -> &'static str {
        match self {
            Algo::Sac => "sac",
            Algo::Td3 => "td3",
        }
    }

    fn name(self) -> &'static str {
        match self {
            Algo::Sac => "SAC",
            Algo::Td3 => "TD3",
        }
    }

    /// Training steps: the RL Zoo's budgets for this environment (the
    /// thesis's Figure 4-2), or 500 in quick mode (enough to exercise the
    /// pipeline, learning included, not to learn the task).
    fn steps(self, quick: bool) -> usize {
        match (self, quick) {
            (Algo::Sac, false) => 50_000,
            (Algo::Td3, false) => 300_000,
            (_, true) => 500,
        }
    }
}

/// What the script writes (`xtask/python/sb3_baselines.py`).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Agent {
    algo: String,
    seed: u64,
    steps: usize,
    hyperparameters: serde_json::Value,
    train_seconds: f64,
    versions: Versions,
    positions: Vec<f64>,
    velocities: Vec<f64>,
    /// One row per position.
    actions: Vec<Vec<f64>>,
    returns: Vec<f64>,
    terminated: Vec<bool>,
    episode_steps: Vec<usize>,
}

/// The library versions that trained an agent.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Versions {
    stable_baselines3: String,
    torch: String,
    gymnasium: String,
    numpy: String,
}

impl std::fmt::Display for Versions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Stable-Baselines3 {}, PyTorch {}, Gymnasium {}, NumPy {}",
            self.stable_baselines3, self.torch, self.gymnasium, self.numpy
        )
    }
}

/// One training request.
#[derive(Debug, Clone, Copy)]
struct Request {
    algo: Algo,
    steps: usize,
    seed: u64,
    episodes: usize,
    grid: (usize, usize),
}

impl Request {
    /// Whether `a` is the result of this request: its settings, and its
    /// map on the grid of [`grid_centres`] (DKL-PILCO's map's grid).
    fn matches(&self, a: &Agent) -> bool {
        let (xs, ys) = grid_centres(self.grid.0, self.grid.1);
        let same = |got: &[f64], want: &[f64]| {
            got.len() == want.len() && got.iter().zip(want).all(|(g, w)| (g - w).abs() <= 1e-12)
        };
        a.algo == self.algo.id()
            && a.steps == self.steps
            && a.seed == self.seed
            && a.returns.len() == self.episodes
            && same(&a.positions, &xs)
            && same(&a.velocities, &ys)
            && a.actions.len() == self.grid.0
            && a.actions.iter().all(|row| row.len() == self.grid.1)
    }
}

/// The interpreter for the script: `PILCO_PYTHON`, else the project's
/// venv, else `python3`.
fn interpreter(root: &Path) -> PathBuf {
    if let Some(p) = std::env::var_os(envs::gymnasium::PYTHON_ENV_VAR) {
        return PathBuf::from(p);
    }
    let venv = root.join("target").join("pyenv").join("bin").join("python");
    if venv.exists() { venv } else { PathBuf::from("python3") }
}

/// Trains (or reuses) the agent of `req`.
fn agent(ctx: &Ctx, req: Request) -> Result<Agent> {
    let suffix = if ctx.quick { "_quick" } else { "" };
    let file = ctx
        .out_root
        .join("_runs")
        .join(format!("sb3_{}_{}{suffix}.json", req.algo.id(), req.seed));
    if !ctx.fresh
        && let Some(a) = read_json::<Agent>(&file)
        && req.matches(&a)
    {
        ctx.reused.lock().expect("reuse log").push(a.train_seconds);
        return Ok(a);
    }
    std::fs::create_dir_all(file.parent().context("the run directory")?)
        .with_context(|| format!("creating the directory of {}", file.display()))?;
    let python = interpreter(&ctx.root);
    let script = ctx.root.join("xtask").join("python").join("sb3_baselines.py");
    eprintln!(
        "   training {} for {} steps ({})",
        req.algo.name(),
        req.steps,
        python.display()
    );
    let output = Command::new(&python)
        .arg(&script)
        .args(["--algo", req.algo.id()])
        .args(["--steps", &req.steps.to_string()])
        .args(["--seed", &req.seed.to_string()])
        .args(["--episodes", &req.episodes.to_string()])
        .args(["--grid", &req.grid.0.to_string(), &req.grid.1.to_string()])
        .args(["--positions", &POS.0.to_string(), &POS.1.to_string()])
        .args(["--velocities", &VEL.0.to_string(), &VEL.1.to_string()])
        .arg("--out")
        .arg(&file)
        .output()
        .with_context(|| {
            format!(
                "could not start the Python interpreter {} (set {} to one with stable-baselines3, \
                 or run `bash .ci/python-env --baselines`)",
                python.display(),
                envs::gymnasium::PYTHON_ENV_VAR
            )
        })?;
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        let lines: Vec<&str> = stderr.lines().collect();
        let tail = &lines[lines.len().saturating_sub(12)..];
        let hint = if stderr.contains("No module named") {
            format!(
                "\n{} lacks a module the baselines need: `bash .ci/python-env --baselines` installs \
                 PyTorch and Stable-Baselines3 into target/pyenv (or point {} at an interpreter that has them)",
                python.display(),
                envs::gymnasium::PYTHON_ENV_VAR
            )
        } else {
            String::new()
        };
        bail!(
            "{} training failed ({}; {} {}):\n{}{hint}",
            req.algo.name(),
            output.status,
            python.display(),
            script.display(),
            tail.join("\n")
        );
    }
    let a: Agent = read_json(&file)
        .with_context(|| format!("{} wrote no readable result to {}", req.algo.name(), file.display()))?;
    if !req.matches(&a) {
        bail!(
            "{}: {} does not hold what was asked ({} steps, seed {}, {} episodes, a {} x {} grid)",
            req.algo.name(),
            file.display(),
            req.steps,
            req.seed,
            req.episodes,
            req.grid.0,
            req.grid.1
        );
    }
    Ok(a)
}

/// The agent's policy map as a heat map.
fn agent_heat(algo: Algo, a: &Agent) -> HeatMap {
    HeatMap {
        title: format!("{} policy ({} steps, seed {})", algo.name(), a.steps, a.seed),
        x_label: "position".into(),
        y_label: "velocity".into(),
        xs: a.positions.clone(),
        ys: a.velocities.clone(),
        values: a.actions.clone(),
        c_range: (-1.0, 1.0),
        overlay: Vec::new(),
    }
}

/// Mean absolute difference of the actions of neighbouring grid cells
/// (along both axes): small for a smooth map, large for a ragged one.
fn roughness(values: &[Vec<f64>]) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for (i, row) in values.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            if let Some(&right) = row.get(j + 1) {
                sum += (right - v).abs();
                n += 1;
            }
            if let Some(&up) = values.get(i + 1).and_then(|r| r.get(j)) {
                sum += (up - v).abs();
                n += 1;
            }
        }
    }
    if n == 0 { 0.0 } else { sum / n as f64 }
}

/// Share of grid cells where two maps push the same way (both actions of
/// the same sign, or both within `0.1` of zero).
fn same_direction(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    let side = |v: f64| {
        if v.abs() < 0.1 {
            0
        } else if v > 0.0 {
            1
        } else {
            -1
        }
    };
    let (mut alike, mut cells) = (0usize, 0usize);
    for (&x, &y) in a.iter().zip(b).flat_map(|(ra, rb)| ra.iter().zip(rb)) {
        alike += usize::from(side(x) == side(y));
        cells += 1;
    }
    alike as f64 / cells.max(1) as f64
}

/// What the roughness of SAC's and TD3's maps says about the thesis's
/// "SAC shows a smoother policy than TD3".
fn smoothness_reading(sac: f64, td3: f64) -> String {
    if sac < td3 {
        format!(
            "SAC's map is the smoother of the two (mean change between neighbouring cells {sac:.3} \
             against TD3's {td3:.3}), as the thesis describes and puts down to SAC's entropy \
             regularisation."
        )
    } else {
        format!(
            "Unlike the thesis's agents, our SAC's map is not smoother than TD3's (mean change \
             between neighbouring cells {sac:.3} against {td3:.3}); the thesis's agents were other \
             training runs than ours, and one seed of each shows one map."
        )
    }
}

/// Runs the experiment.
pub fn run(ctx: &Ctx, out: &OutDir) -> Result<Section> {
    let grid = grid_size(ctx.quick);
    let episodes = if ctx.quick { 5 } else { 100 };
    let seed = 0;
    // The two agents train at once, one thread each (the machine's two cores).
    let agents: Vec<Result<Agent>> = std::thread::scope(|s| {
        let handles: Vec<_> = Algo::ALL
            .iter()
            .map(|&algo| {
                let req = Request {
                    algo,
                    steps: algo.steps(ctx.quick),
                    seed,
                    episodes,
                    grid,
                };
                s.spawn(move || agent(ctx, req))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|_| bail!("a training thread panicked")))
            .collect()
    });
    let agents: Vec<(Algo, Agent)> = Algo::ALL
        .into_iter()
        .zip(agents)
        .map(|(algo, a)| a.map(|a| (algo, a)))
        .collect::<Result<_>>()?;

    let mut panels = Vec::new();
    let mut rows = Vec::new();
    let mut csv = Vec::new();
    for (algo, a) in &agents {
        let h = agent_heat(*algo, a);
        csv.extend(grid_rows(algo.name(), &h));
        let (m, sd) = mean_sd(&a.returns);
        let thesis = match algo {
            Algo::Sac => "50 000 steps (thesis Figure 4-2, from the Zoo)",
            Algo::Td3 => "300 000 steps (thesis Figure 4-2, from the Zoo)",
        };
        rows.push(vec![
            algo.name().into(),
            a.steps.to_string(),
            format!("{:.0}", a.train_seconds),
            format!("{m:.2} +- {sd:.2}"),
            format!(
                "{} of {}",
                a.terminated.iter().filter(|&&t| t).count(),
                a.terminated.len()
            ),
            format!("{:.3}", roughness(&a.actions)),
            thesis.into(),
        ]);
        panels.push(Panel::Heat(h));
    }

    let mut notes = Vec::new();
    // DKL-PILCO's map of Figure 4-4: seed 0 trained from U[-0.1, 0.1].
    let dkl = match runs(ctx, Method::Dkl, Start::Centre)? {
        Ok(rs) => Some(rs[0].clone()),
        Err(why) => {
            notes.push(format!("DKL-PILCO: not run, {why}."));
            None
        }
    };
    if let Some(r) = &dkl {
        let h = heat(r, grid.0, grid.1)?;
        csv.extend(grid_rows(Method::Dkl.name(), &h));
        let repeat = r.config.env.disturbances.action_repeat.max(1);
        let steps: usize = r.trials.iter().map(|t| t.len()).sum::<usize>() * repeat;
        let eps = evaluate(
            &r.config,
            r.policy(),
            Start::Valley,
            Noise::default(),
            episodes,
            r.seed,
            None,
        )?;
        let returns: Vec<f64> = eps.iter().map(|e| e.ret).collect();
        let (m, sd) = mean_sd(&returns);
        rows.push(vec![
            format!("{} (seed {}, trained from [-0.1, 0.1])", Method::Dkl.name(), r.seed),
            steps.to_string(),
            format!("{:.0}", r.seconds),
            format!("{m:.2} +- {sd:.2}"),
            format!("{} of {}", eps.iter().filter(|e| e.success).count(), eps.len()),
            format!("{:.3}", roughness(&h.values)),
            "640 steps (thesis)".into(),
        ]);
        for (algo, a) in &agents {
            notes.push(format!(
                "DKL-PILCO's map pushes the same way as {}'s (both left, both right, or both within \
                 0.1 of zero) in {:.0}% of the grid's cells.",
                algo.name(),
                100.0 * same_direction(&h.values, &a.actions)
            ));
        }
        if let Some(first) = r.steps_to_success(repeat) {
            notes.push(format!(
                "DKL-PILCO's first trial at the goal ended after {first} environment steps (its \
                 random trial included); the table counts every trial of its run."
            ));
        }
        for (algo, a) in &agents {
            if steps < a.steps {
                notes.push(format!(
                    "DKL-PILCO used {steps} environment steps, {:.0} times fewer than {} ({}).",
                    a.steps as f64 / steps as f64,
                    algo.name(),
                    a.steps
                ));
            }
        }
        panels.push(Panel::Heat(h));
    }
    if let [(_, sac), (_, td3)] = agents.as_slice() {
        notes.insert(0, smoothness_reading(roughness(&sac.actions), roughness(&td3.actions)));
    }
    out.csv(
        "baseline_policy_grid.csv",
        &["method", "position", "velocity", "action"],
        &csv,
    )?;
    out.json("baselines.json", &agents.iter().map(|(_, a)| a).collect::<Vec<_>>())?;
    let n = panels.len();
    Figure {
        panels,
        cols: n,
        size: (400 * n as u32 + 100, 450),
    }
    .save(&out.path("baseline_policies"))?;

    let mut body = table(
        &[
            "method",
            "environment steps of training",
            "training wall time (s)",
            &format!("return over {episodes} episodes from [-0.6, -0.4] (ours)"),
            "episodes at the goal",
            "mean change between neighbouring grid cells",
            "thesis",
        ],
        &rows,
    );
    body.push_str(&figure(
        "SAC's and TD3's policies beside DKL-PILCO's over (position, velocity); dark blue -1, yellow +1 (Figure 4-5)",
        "baseline_policies.png",
    ));
    for n in &notes {
        body.push_str(&format!("- {n}\n"));
    }
    let versions = agents.first().map(|(_, a)| a.versions.to_string()).unwrap_or_default();
    body.push_str(&format!(
        "\nThe thesis's agents came trained from the RL Zoo [82]; those files are not reachable \
         from this machine, so ours are trained here by the same library (Stable-Baselines3) with \
         the Zoo's hyperparameters for MountainCarContinuous-v0 (`xtask/python/sb3_baselines.py`; \
         SAC: gSDE exploration, entropy coefficient 0.1, 32 gradient steps every 32 steps, \
         gamma 0.9999; TD3: Ornstein-Uhlenbeck action noise of std 0.5), seed {seed}, on one CPU \
         thread each ({versions}). The maps show each agent's deterministic action; the returns \
         are Gymnasium's own over full episodes from its reset (seeds `seed * 1000 + k`), \
         DKL-PILCO's from the same range in our native environment. One seed per agent: another \
         training run draws another map.\n"
    ));
    Ok(Section {
        id: "mc-baselines".into(),
        title: "Mountain car: the model-free baselines' policies".into(),
        thesis: "Figure 4-5".into(),
        body,
        command: String::new(),
        seconds: 0.0,
        figures: vec!["baseline_policies.png".to_string()],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roughness_is_zero_for_a_constant_map_and_grows_with_jumps() {
        assert_eq!(roughness(&[vec![0.5; 3], vec![0.5; 3]]), 0.0);
        // Of the four neighbour pairs, the two across the jump differ by 2.
        assert_eq!(roughness(&[vec![-1.0, 1.0], vec![-1.0, 1.0]]), 1.0);
        assert_eq!(roughness(&[]), 0.0);
    }

    #[test]
    fn same_direction_counts_cells_pushing_alike() {
        let a = [vec![-1.0, 0.05, 0.8]];
        let b = [vec![-0.3, -0.02, -0.5]];
        assert!((same_direction(&a, &b) - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(same_direction(&a, &a), 1.0);
    }

    #[test]
    fn the_smoothness_reading_follows_the_numbers() {
        assert!(smoothness_reading(0.01, 0.05).contains("as the thesis describes"));
        assert!(smoothness_reading(0.05, 0.01).contains("not smoother"));
    }

    #[test]
    fn a_result_matches_only_its_own_request() {
        let req = Request {
            algo: Algo::Sac,
            steps: 10,
            seed: 0,
            episodes: 2,
            grid: (2, 1),
        };
        let mut a = Agent {
            algo: "sac".into(),
            seed: 0,
            steps: 10,
            hyperparameters: serde_json::Value::Null,
            train_seconds: 1.0,
            versions: Versions::default(),
            positions: grid_centres(2, 1).0,
            velocities: grid_centres(2, 1).1,
            actions: vec![vec![0.1], vec![0.2]],
            returns: vec![1.0, 2.0],
            terminated: vec![false, true],
            episode_steps: vec![999, 100],
        };
        assert!(req.matches(&a));
        a.steps = 11;
        assert!(!req.matches(&a));
        a.steps = 10;
        a.positions[1] += 1e-6;
        assert!(!req.matches(&a), "a map on another grid is not the requested one");
        a.positions = grid_centres(2, 1).0;
        a.actions[1].push(0.3);
        assert!(!req.matches(&a), "a ragged grid is not the requested one");
        assert!(!Request { algo: Algo::Td3, ..req }.matches(&Agent {
            actions: vec![vec![0.1], vec![0.2]],
            ..a
        }));
    }
}
