//! Project automation in Rust (the cargo-xtask pattern): `cargo xtask <task>`.
//!
//! - `cargo xtask ci`: what `.ci/run` does (format check, clippy with
//!   warnings as errors, the workspace tests), then
//!   `cargo xtask reproduce all --quick` so the experiments cannot rot
//!   (the Python environment of `.ci/run` is not made here: run `bash
//!   .ci/python-env --baselines` once first).
//! - `cargo xtask reproduce <id> [--quick] [--seeds N] [--out DIR]`: one
//!   experiment of the thesis (maths.md section 9, Figures 4-5 and 4-17;
//!   module [`experiments`]) or
//!   `all` of them, writing data, figures and a markdown section under
//!   `target/experiments/<id>/`; `all` without `--quick` also writes
//!   `docs/experiments.md`.
//! - `cargo xtask tasks [--first-seed F] [--seeds N] [--tasks a,b]
//!   [--methods m] [--jobs J] [--out DIR] [--quick] [--docs]`: the
//!   benchmark of tasks (module [`tasks`]), each a short config of
//!   `configs/tasks/` run by each method's defaults, as one sweep; writes
//!   `<out>/tasks.md` (and with `--docs`, `docs/tasks.md`).
//!
//! Dependencies: `anyhow` for the error plumbing of a binary; `clap` for the
//! command line; `rayon` and `indicatif` to run seeds in parallel behind a
//! progress bar; `plotters` for the figures and `statrs` for the normal
//! quantiles of Q-Q plots; `serde`/`serde_json` for the data files;
//! `rand`/`rand_xoshiro` for the Monte Carlo samples of Table 3-2; `faer` for
//! matrices; and the workspace's own crates, whose public APIs the
//! experiments drive. One experiment, `mc-baselines`, also drives Python:
//! the SAC and TD3 agents of Figure 4-5 are trained by Stable-Baselines3
//! (`xtask/python/sb3_baselines.py`, in the interpreter that `bash
//! .ci/python-env --baselines` prepares), the library the thesis's agents
//! came from, rather than by a reimplementation here.

use std::path::PathBuf;
use std::process::Command;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};

mod experiments;
mod output;
mod plot;
mod tasks;

#[derive(Parser)]
#[command(name = "cargo xtask", about = "Project automation: CI and the thesis experiments")]
struct Cli {
    #[command(subcommand)]
    task: Task,
}

#[derive(Subcommand)]
enum Task {
    /// The checks of `.ci/run`, then `reproduce all --quick`.
    Ci,
    /// Runs one experiment of the thesis (or `all`).
    Reproduce {
        /// Experiment id (maths.md section 9) or `all`.
        id: String,
        /// Reduced sizes (every experiment in a few minutes in total).
        #[arg(long)]
        quick: bool,
        /// Repeat the learning runs even when `<out>/_runs/` holds them
        /// (always so with `--quick`).
        #[arg(long)]
        fresh: bool,
        /// Seeds of the learning experiments (default 10, quick 2).
        #[arg(long)]
        seeds: Option<usize>,
        /// Output root (default `target/experiments`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// The DKL-PILCO config instead of `configs/mountain_car_dkl.toml`
        /// (to measure a variant by the same experiments).
        #[arg(long)]
        dkl_config: Option<PathBuf>,
        /// The PILCO config instead of `configs/mountain_car_pilco.toml`.
        #[arg(long)]
        pilco_config: Option<PathBuf>,
    },
    /// The benchmark of tasks: every task of `configs/tasks/` by every
    /// method of `configs/methods/`, over seeds, as one sweep.
    Tasks(tasks::Cli),
}

fn cargo(args: &[&str]) -> Result<()> {
    eprintln!("== cargo {}", args.join(" "));
    let status = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .args(args)
        .status()
        .with_context(|| format!("could not start cargo {}", args.join(" ")))?;
    if !status.success() {
        bail!("cargo {} failed ({status})", args.join(" "));
    }
    Ok(())
}

/// The checks of `.ci/run`, in the same order, then the quick experiments.
fn ci() -> Result<()> {
    cargo(&["fmt", "--all", "--", "--check"])?;
    cargo(&["clippy", "--workspace", "--all-targets", "--", "-D", "warnings"])?;
    cargo(&["test", "--workspace"])?;
    experiments::reproduce("all", true, true, None, None, experiments::Configs::default())
}

fn main() -> Result<()> {
    match Cli::parse().task {
        Task::Ci => ci(),
        Task::Reproduce {
            id,
            quick,
            fresh,
            seeds,
            out,
            dkl_config,
            pilco_config,
        } => experiments::reproduce(
            &id,
            quick,
            fresh,
            seeds,
            out,
            experiments::Configs {
                dkl: dkl_config,
                pilco: pilco_config,
            },
        ),
        Task::Tasks(cli) => {
            let root = experiments::workspace_root();
            tasks::run(&root, &cli.args(&root))
        }
    }
}
