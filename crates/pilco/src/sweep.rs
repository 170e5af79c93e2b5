//! Sweeps: one or more base configs, a grid of overrides by key path, and
//! a list of seeds; every combination is a cell, an ordinary run directory
//! under one sweep directory.
//!
//! A sweep file (TOML):
//!
//! ```toml
//! # Base configs, relative to this file (left out: the default run).
//! configs = ["../configs/mountain_car_dkl.toml", "../configs/mountain_car_pilco.toml"]
//! # The seeds of every setting: a list, or `{ first = 10, count = 10 }`.
//! seeds = [0, 1, 2]
//! # Overrides by key path; every combination of the lists is a setting.
//! [grid]
//! "planning.horizon" = [30, 40]
//! ```
//!
//! The sweep directory holds `cells.txt` (one cell per line, the line
//! number less one is its Slurm array index), each cell's config
//! `<setting>/seed-<s>.toml` (the base file with the overrides and the
//! seed; values it leaves out are derived by the run, whose resolved
//! config is the run directory's `config.toml`) and its run directory
//! `<setting>/seed-<s>/`, with `<setting>/seed-<s>.log` (a line per
//! iteration) and, after a failure, `<setting>/seed-<s>.failed` (why).
//!
//! Run here ([`Sweep::run`]), cells go side by side on worker threads,
//! each cell in a rayon pool of its own share of the cores, so that the
//! cells' model training does not oversubscribe them. A rerun skips
//! finished cells and resumes interrupted ones (each iteration is saved
//! atomically, and a resumed run reproduces the uninterrupted one); a
//! failed cell is recorded and the others go on. On a cluster,
//! [`Sweep::slurm_script`] is a job array over the same cells, each array
//! task a `pilco run` on its cell's directory.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use ad_core::optim::Control;
use serde::Deserialize;

use crate::config::RunConfig;
use crate::error::{PilcoError, Result, parse_toml};
use crate::learner::{Event, Learner};
use crate::run_dir::{RunDir, write_atomic};
use crate::summary::RunRecord;

/// The seeds of a sweep file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum Seeds {
    /// These seeds.
    List(Vec<u64>),
    /// `count` consecutive seeds from `first`.
    Range {
        /// The first seed.
        first: u64,
        /// How many.
        count: u64,
    },
}

impl Seeds {
    /// The seeds, in order.
    pub fn values(&self) -> Vec<u64> {
        match self {
            Seeds::List(v) => v.clone(),
            Seeds::Range { first, count } => (*first..first.saturating_add(*count)).collect(),
        }
    }
}

/// A sweep file as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// Base configs, relative to the sweep file (empty: the default run,
    /// [`RunConfig::mountain_car_dkl`]).
    #[serde(default)]
    pub configs: Vec<PathBuf>,
    /// The seeds of every setting.
    pub seeds: Seeds,
    /// Overrides: a config key path (`planning.horizon`) and the values it
    /// takes; every combination is a setting.
    #[serde(default)]
    pub grid: BTreeMap<String, Vec<toml::Value>>,
}

/// A setting of a sweep: a name (its directory) and a config table.
#[derive(Debug, Clone, PartialEq)]
pub struct Setting {
    /// The setting's name, its directory under the sweep's.
    pub name: String,
    /// Where its config came from, for error messages.
    pub origin: String,
    /// The config, as a TOML table (the seed is set per cell).
    pub config: toml::Table,
}

/// One cell: a setting and a seed.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// `<setting>/seed-<s>`, relative to the sweep directory.
    pub name: String,
    /// The setting: the base config's file stem and the overrides.
    pub setting: String,
    /// The seed.
    pub seed: u64,
    /// The cell's config as TOML (the base file, the overrides, the seed).
    pub config_toml: String,
}

/// What became of a cell in [`Sweep::run`].
#[derive(Debug, Clone, PartialEq)]
pub enum CellStatus {
    /// Finished in an earlier run of the sweep; not run again.
    Skipped,
    /// Run (or resumed) to the end, in this many seconds.
    Done {
        /// Wall-clock seconds of this call.
        seconds: f64,
        /// Whether it continued an interrupted run.
        resumed: bool,
    },
    /// Failed; the others went on.
    Failed {
        /// Why (also in `<cell>.failed`).
        message: String,
    },
}

impl std::fmt::Display for CellStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CellStatus::Skipped => f.write_str("finished earlier, skipped"),
            CellStatus::Done { seconds, resumed: true } => write!(f, "resumed and done in {seconds:.1} s"),
            CellStatus::Done {
                seconds,
                resumed: false,
            } => write!(f, "done in {seconds:.1} s"),
            CellStatus::Failed { message } => write!(f, "FAILED: {message}"),
        }
    }
}

/// What the cells of a sweep became, in cell order.
#[derive(Debug, Clone)]
pub struct SweepReport {
    /// Each cell and its status.
    pub cells: Vec<(String, CellStatus)>,
    /// Wall-clock seconds of the whole call.
    pub seconds: f64,
}

impl SweepReport {
    /// Cells that failed.
    pub fn failed(&self) -> usize {
        self.cells
            .iter()
            .filter(|(_, s)| matches!(s, CellStatus::Failed { .. }))
            .count()
    }
}

/// A sweep: its directory and its cells.
#[derive(Debug, Clone)]
pub struct Sweep {
    dir: PathBuf,
    cells: Vec<Cell>,
}

fn sweep_error(path: &Path, message: impl Into<String>) -> PilcoError {
    PilcoError::Sweep {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// A directory-safe rendering of an override's value.
fn value_label(v: &toml::Value) -> String {
    let raw = match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    raw.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._=-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Sets `path` (dot-separated keys) in `table` to `value`, making the
/// tables on the way.
fn set_path(table: &mut toml::Table, path: &str, value: toml::Value) -> std::result::Result<(), String> {
    let keys: Vec<&str> = path.split('.').collect();
    if keys.iter().any(|k| k.is_empty()) {
        return Err("is not a key path (keys joined by dots, e.g. `planning.horizon`)".into());
    }
    let (last, parents) = keys.split_last().ok_or("is empty")?;
    let mut t = table;
    for (i, k) in parents.iter().enumerate() {
        let entry = t
            .entry(k.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = entry
            .as_table_mut()
            .ok_or_else(|| format!("`{}` is a value, not a table", keys[..=i].join(".")))?;
    }
    t.insert(last.to_string(), value);
    Ok(())
}

/// Every combination of the grid's values, in key order (the last key
/// varies fastest).
fn combinations(grid: &BTreeMap<String, Vec<toml::Value>>) -> Vec<Vec<(&str, &toml::Value)>> {
    let mut out: Vec<Vec<(&str, &toml::Value)>> = vec![Vec::new()];
    for (key, values) in grid {
        out = out
            .into_iter()
            .flat_map(|prefix| {
                values.iter().map(move |v| {
                    let mut c = prefix.clone();
                    c.push((key.as_str(), v));
                    c
                })
            })
            .collect();
    }
    out
}

impl Sweep {
    /// Reads the sweep file at `file` and lays out its cells under `dir`
    /// (nothing is written yet). Every setting's config is checked (one
    /// seed each: the seed changes no dimension), so a sweep that cannot
    /// run writes nothing.
    pub fn from_file(file: &Path, dir: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(file).map_err(PilcoError::io(file))?;
        let spec: SweepFile = parse_toml(&text, &file.display().to_string())?;
        let base_dir = file.parent().unwrap_or(Path::new("."));
        let bases: Vec<(String, toml::Table, String)> = if spec.configs.is_empty() {
            let text = RunConfig::mountain_car_dkl().to_toml()?;
            let table = toml::from_str(&text).map_err(|e| sweep_error(file, format!("the default config: {e}")))?;
            vec![("default".to_string(), table, "<default>".to_string())]
        } else {
            spec.configs
                .iter()
                .map(|c| {
                    let path = base_dir.join(c);
                    let text = std::fs::read_to_string(&path).map_err(PilcoError::io(&path))?;
                    let table: toml::Table = parse_toml(&text, &path.display().to_string())?;
                    let stem = path
                        .file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_else(|| "config".into());
                    Ok((stem, table, path.display().to_string()))
                })
                .collect::<Result<_>>()?
        };
        let seeds = spec.seeds.values();
        if let Some((key, _)) = spec.grid.iter().find(|(_, v)| v.is_empty()) {
            return Err(PilcoError::value(
                format!("grid.\"{key}\""),
                format!("{}: lists no value", file.display()),
            ));
        }
        if spec.grid.contains_key("seed") {
            return Err(PilcoError::value(
                "grid.\"seed\"",
                format!("{}: the seeds are the `seeds` key", file.display()),
            ));
        }
        let mut settings = Vec::new();
        for (stem, table, origin) in &bases {
            for combo in combinations(&spec.grid) {
                let mut setting = stem.clone();
                let mut t = table.clone();
                for (key, value) in &combo {
                    set_path(&mut t, key, (*value).clone())
                        .map_err(|why| PilcoError::value(format!("grid.\"{key}\""), format!("{origin}: {why}")))?;
                    let _ = write!(setting, "+{key}={}", value_label(value));
                }
                settings.push(Setting {
                    name: setting,
                    origin: origin.clone(),
                    config: t,
                });
            }
        }
        Self::from_settings(dir, settings, &seeds).map_err(|e| match e {
            PilcoError::Sweep { message, .. } => sweep_error(file, message),
            PilcoError::ConfigValue { key, message } if key == "seeds" => {
                PilcoError::value(key, format!("{}: {message}", file.display()))
            }
            other => other,
        })
    }

    /// A sweep of `settings`, each run for every one of `seeds`, under
    /// `dir` (nothing is written yet). Each setting's config is checked
    /// (with one seed: the seed changes no dimension); setting names must
    /// differ and be usable as directory names.
    pub fn from_settings(dir: &Path, settings: Vec<Setting>, seeds: &[u64]) -> Result<Self> {
        if seeds.is_empty() {
            return Err(PilcoError::value("seeds", "names no seed"));
        }
        let mut seen = std::collections::BTreeSet::new();
        if let Some(s) = seeds.iter().find(|s| !seen.insert(**s)) {
            return Err(PilcoError::value("seeds", format!("seed {s} is listed twice")));
        }
        if let Some(s) = seeds.iter().find(|s| i64::try_from(**s).is_err()) {
            return Err(PilcoError::value(
                "seeds",
                format!("seed {s} is beyond 2^63 - 1, which TOML cannot write"),
            ));
        }
        let mut names = std::collections::BTreeSet::new();
        let mut cells = Vec::new();
        for setting in settings {
            let Setting { name, origin, config } = setting;
            if name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.') {
                return Err(sweep_error(dir, format!("`{name}` cannot name a setting's directory")));
            }
            if !names.insert(name.clone()) {
                return Err(sweep_error(
                    dir,
                    format!(
                        "two settings are both named `{name}` (two base configs with one file name, or values that read alike); rename one"
                    ),
                ));
            }
            for (i, &seed) in seeds.iter().enumerate() {
                let mut t = config.clone();
                t.insert("seed".into(), toml::Value::Integer(seed as i64));
                let config_toml =
                    toml::to_string(&t).map_err(|e| sweep_error(dir, format!("setting `{name}`: {e}")))?;
                if i == 0 {
                    RunConfig::from_toml(&config_toml, &format!("{origin} (sweep setting `{name}`)"))?;
                }
                cells.push(Cell {
                    name: format!("{name}/seed-{seed}"),
                    setting: name.clone(),
                    seed,
                    config_toml,
                });
            }
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            cells,
        })
    }

    /// The sweep directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The cells, in order (the Slurm array index is the position).
    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }

    /// The config file of a cell.
    pub fn cell_config(&self, cell: &Cell) -> PathBuf {
        self.dir.join(format!("{}.toml", cell.name))
    }

    /// The run directory of a cell.
    pub fn cell_dir(&self, cell: &Cell) -> PathBuf {
        self.dir.join(&cell.name)
    }

    fn cell_file(&self, cell: &Cell, ext: &str) -> PathBuf {
        self.dir.join(format!("{}.{ext}", cell.name))
    }

    /// Writes `cells.txt` and every cell's config. A directory that holds
    /// another sweep's cells (a cell config that differs, another cell
    /// list) is refused: finished cells would be mixed with new ones.
    pub fn prepare(&self) -> Result<()> {
        std::fs::create_dir_all(&self.dir).map_err(PilcoError::io(&self.dir))?;
        let list: String = self.cells.iter().map(|c| format!("{}\n", c.name)).collect();
        let list_path = self.dir.join("cells.txt");
        if list_path.exists() {
            let old = std::fs::read_to_string(&list_path).map_err(PilcoError::io(&list_path))?;
            if old != list {
                return Err(sweep_error(
                    &self.dir,
                    "holds another sweep (its cells.txt lists other cells); choose another --out",
                ));
            }
        }
        for cell in &self.cells {
            let path = self.cell_config(cell);
            if path.exists() {
                let old = std::fs::read_to_string(&path).map_err(PilcoError::io(&path))?;
                if old != cell.config_toml {
                    return Err(sweep_error(
                        &self.dir,
                        format!(
                            "cell `{}` was made from another config ({}); choose another --out",
                            cell.name,
                            path.display()
                        ),
                    ));
                }
                continue;
            }
            let parent = path.parent().unwrap_or(&self.dir);
            std::fs::create_dir_all(parent).map_err(PilcoError::io(parent))?;
            write_atomic(&path, cell.config_toml.as_bytes())?;
        }
        write_atomic(&list_path, list.as_bytes())
    }

    /// Whether a cell's run is finished.
    pub fn is_finished(&self, cell: &Cell) -> Result<bool> {
        let dir = self.cell_dir(cell);
        if !dir.join("run.json").exists() || !dir.join("config.toml").exists() {
            return Ok(false);
        }
        Ok(RunRecord::read(&dir)?.finished)
    }

    /// Runs every cell not yet finished, `jobs` side by side (each in a
    /// rayon pool of `max(1, cores / jobs)` threads), resuming interrupted
    /// ones; `on_cell` hears of each cell as it ends (from the worker
    /// threads). Writes `cells.txt` and the cell configs first
    /// ([`prepare`](Self::prepare)).
    pub fn run(&self, jobs: usize, on_cell: &(dyn Fn(&Cell, &CellStatus) + Sync)) -> Result<SweepReport> {
        if jobs == 0 {
            return Err(PilcoError::value("--jobs", "must be at least 1"));
        }
        self.prepare()?;
        let started = Instant::now();
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = (cores / jobs).max(1);
        let next = AtomicUsize::new(0);
        let statuses: Mutex<Vec<Option<CellStatus>>> = Mutex::new(vec![None; self.cells.len()]);
        std::thread::scope(|scope| {
            for _ in 0..jobs.min(self.cells.len()) {
                scope.spawn(|| {
                    loop {
                        let i = next.fetch_add(1, Ordering::SeqCst);
                        let Some(cell) = self.cells.get(i) else { break };
                        let status = self.run_cell(cell, threads);
                        on_cell(cell, &status);
                        if let Ok(mut s) = statuses.lock() {
                            s[i] = Some(status);
                        }
                    }
                });
            }
        });
        let statuses = statuses.into_inner().unwrap_or_default();
        Ok(SweepReport {
            cells: self
                .cells
                .iter()
                .zip(statuses)
                .map(|(c, s)| {
                    let s = s.unwrap_or_else(|| CellStatus::Failed {
                        message: "its worker thread ended before it".into(),
                    });
                    (c.name.clone(), s)
                })
                .collect(),
            seconds: started.elapsed().as_secs_f64(),
        })
    }

    /// One cell, to the end: skipped when finished, resumed when begun;
    /// a failure (an error or a panic) is written to `<cell>.failed`.
    fn run_cell(&self, cell: &Cell, threads: usize) -> CellStatus {
        let failed = self.cell_file(cell, "failed");
        let outcome = match self.is_finished(cell) {
            Ok(true) => Ok(CellStatus::Skipped),
            Ok(false) => {
                let work = || -> Result<CellStatus> {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(threads)
                        .build()
                        .map_err(|e| sweep_error(&self.dir, format!("a thread pool for cell `{}`: {e}", cell.name)))?;
                    pool.install(|| self.learn(cell))
                };
                match std::panic::catch_unwind(std::panic::AssertUnwindSafe(work)) {
                    Ok(r) => r,
                    Err(panic) => {
                        let what = panic
                            .downcast_ref::<&str>()
                            .map(|s| s.to_string())
                            .or_else(|| panic.downcast_ref::<String>().cloned())
                            .unwrap_or_else(|| "a panic".into());
                        Err(sweep_error(&self.cell_dir(cell), format!("panicked: {what}")))
                    }
                }
            }
            Err(e) => Err(e),
        };
        match outcome {
            Ok(status) => {
                if failed.exists() {
                    let _ = std::fs::remove_file(&failed);
                }
                status
            }
            Err(e) => {
                let message = e.to_string();
                let _ = write_atomic(&failed, format!("{message}\n").as_bytes());
                CellStatus::Failed { message }
            }
        }
    }

    /// Runs (or resumes) a cell's learner to the end, a line per iteration
    /// in `<cell>.log`.
    fn learn(&self, cell: &Cell) -> Result<CellStatus> {
        let t0 = Instant::now();
        let dir = self.cell_dir(cell);
        let resumed = dir.join("run.json").exists() && dir.join("config.toml").exists();
        let mut learner = if resumed {
            Learner::resume(RunDir::open(&dir)?)?
        } else {
            if dir.join("run.json").exists() {
                // Made but killed before its config was written: nothing to keep.
                std::fs::remove_dir_all(&dir).map_err(PilcoError::io(&dir))?;
            }
            let config = RunConfig::from_toml(&cell.config_toml, &self.cell_config(cell).display().to_string())?;
            let learner = Learner::new(config, None)?;
            learner.with_run_dir(RunDir::create(&dir)?)?
        };
        let log_path = self.cell_file(cell, "log");
        let mut log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log_path)
            .map_err(PilcoError::io(&log_path))?;
        let mut write_error = None;
        let mut observer = |e: Event<'_>| {
            if let Event::Iteration(m) = e {
                let line = format!(
                    "iteration {}: real return {:.3}, predicted {}, success {}, data {}, {:.2} s\n",
                    m.iteration,
                    m.real_return,
                    m.predicted_return.map_or("-".to_string(), |p| format!("{p:.3}")),
                    m.success,
                    m.data_size,
                    m.seconds
                );
                if let Err(e) = std::io::Write::write_all(&mut log, line.as_bytes()) {
                    write_error.get_or_insert(e);
                }
            }
            Control::Continue
        };
        learner.run(None, &mut observer)?;
        if let Some(source) = write_error {
            return Err(PilcoError::Io { path: log_path, source });
        }
        crate::figures::returns_figure(&dir.join("returns"), learner.metrics())?;
        Ok(CellStatus::Done {
            seconds: t0.elapsed().as_secs_f64(),
            resumed,
        })
    }

    /// A Slurm job-array script over the cells: array task `i` runs cell
    /// `i` (line `i + 1` of `cells.txt`) with `pilco` at `program`, a new
    /// run or, when the cell's directory already holds one (a requeued or
    /// resubmitted task), `pilco run --resume`. Submit it with
    /// [`sbatch_line`](Self::sbatch_line).
    pub fn slurm_script(&self, program: &Path) -> Result<String> {
        let dir = std::path::absolute(&self.dir).map_err(PilcoError::io(&self.dir))?;
        let program = std::path::absolute(program).map_err(PilcoError::io(program))?;
        let name = dir
            .file_name()
            .map_or("sweep".to_string(), |s| s.to_string_lossy().into_owned());
        let last = self.cells.len().saturating_sub(1);
        let quote = |p: &Path| format!("'{}'", p.display().to_string().replace('\'', r"'\''"));
        Ok(format!(
            r#"#!/usr/bin/env bash
# A Slurm job array over the {count} cells of this sweep (written by
# `pilco sweep --emit slurm`): array task i runs cell i, line i + 1 of
# cells.txt, in its own run directory. A requeued or resubmitted task
# resumes its cell; a finished cell returns at once.
#SBATCH --job-name=pilco-{name}
#SBATCH --array=0-{last}
#SBATCH --cpus-per-task=1
#SBATCH --requeue
#SBATCH --output={out}/slurm-%A_%a.out
set -euo pipefail
sweep={dir_q}
default_pilco={program_q}
pilco="${{PILCO:-$default_pilco}}"
task="${{SLURM_ARRAY_TASK_ID:?SLURM_ARRAY_TASK_ID is not set: run this script through sbatch, or set it by hand}}"
cell="$(sed -n "$((task + 1))p" "$sweep/cells.txt")"
if [ -z "$cell" ]; then
  echo "pilco sweep: no cell $task in $sweep/cells.txt" >&2
  exit 2
fi
# The model training's threads: the task's share of the node.
export RAYON_NUM_THREADS="${{SLURM_CPUS_PER_TASK:-1}}"
if [ -f "$sweep/$cell/run.json" ] && [ -f "$sweep/$cell/config.toml" ]; then
  exec "$pilco" run --resume --out "$sweep/$cell"
else
  rm -rf "$sweep/$cell"
  exec "$pilco" run --config "$sweep/$cell.toml" --out "$sweep/$cell"
fi
"#,
            count = self.cells.len(),
            out = dir.display(),
            dir_q = quote(&dir),
            program_q = quote(&program),
        ))
    }

    /// The command that submits `slurm.sh` of the sweep directory.
    pub fn sbatch_line(&self) -> String {
        format!("sbatch {}", self.dir.join("slurm.sh").display())
    }

    /// Writes `cells.txt`, the cell configs and `slurm.sh`.
    pub fn emit_slurm(&self, program: &Path) -> Result<PathBuf> {
        self.prepare()?;
        let path = self.dir.join("slurm.sh");
        write_atomic(&path, self.slurm_script(program)?.as_bytes())?;
        Ok(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_paths_make_their_tables_and_refuse_to_pass_through_a_value() {
        let mut t: toml::Table = toml::from_str("seed = 1\n[planning]\nrestarts = 2\n").unwrap();
        set_path(&mut t, "planning.horizon", toml::Value::Integer(30)).unwrap();
        set_path(&mut t, "model.dkl.training.epochs", toml::Value::Integer(5)).unwrap();
        assert_eq!(t["planning"]["horizon"].as_integer(), Some(30));
        assert_eq!(t["planning"]["restarts"].as_integer(), Some(2));
        assert_eq!(t["model"]["dkl"]["training"]["epochs"].as_integer(), Some(5));
        let err = set_path(&mut t, "seed.x", toml::Value::Integer(1)).unwrap_err();
        assert!(err.contains("`seed` is a value"), "{err}");
        assert!(set_path(&mut t, "planning..horizon", toml::Value::Integer(1)).is_err());
    }

    #[test]
    fn the_grid_is_every_combination_with_the_last_key_fastest() {
        let mut grid = BTreeMap::new();
        grid.insert("a".to_string(), vec![toml::Value::Integer(1), toml::Value::Integer(2)]);
        grid.insert(
            "b".to_string(),
            vec![toml::Value::String("x".into()), toml::Value::String("y".into())],
        );
        let labels: Vec<String> = combinations(&grid)
            .iter()
            .map(|c| {
                c.iter()
                    .map(|(k, v)| format!("{k}={}", value_label(v)))
                    .collect::<Vec<_>>()
                    .join(",")
            })
            .collect();
        assert_eq!(labels, ["a=1,b=x", "a=1,b=y", "a=2,b=x", "a=2,b=y"]);
        assert_eq!(combinations(&BTreeMap::new()).len(), 1);
        assert_eq!(value_label(&toml::Value::Float(0.5)), "0.5");
        assert_eq!(value_label(&toml::Value::String("a/b c".into())), "a_b_c");
    }

    #[test]
    fn seeds_are_a_list_or_a_range() {
        let f: SweepFile = toml::from_str("seeds = { first = 10, count = 3 }").unwrap();
        assert_eq!(f.seeds.values(), [10, 11, 12]);
        let f: SweepFile = toml::from_str("seeds = [4, 2]").unwrap();
        assert_eq!(f.seeds.values(), [4, 2]);
        assert!(toml::from_str::<SweepFile>("seeds = [1]\nunknown = 2").is_err());
    }
}
