//! Aggregation of finished runs: what each run achieved
//! ([`RunSummary`], from its metrics alone), and each setting's runs over
//! their seeds ([`SettingSummary`]: seeds solved, trials and interaction
//! time to the first success, final return, wall time, each as mean, sd,
//! min and max). `pilco summary` writes these for run and sweep
//! directories; `cargo xtask reproduce` aggregates its runs with the same
//! functions.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::config::RunConfig;
use crate::error::{PilcoError, Result, parse_toml};
use crate::metrics::IterationMetrics;
use crate::run_dir::{RunDir, write_atomic};

/// Mean, sample standard deviation, minimum and maximum of some values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    /// How many values.
    pub n: usize,
    /// Their mean (NaN for none).
    pub mean: f64,
    /// Their sample standard deviation (`n - 1` in the denominator; 0 for
    /// one value, NaN for none).
    pub sd: f64,
    /// The smallest (NaN for none).
    pub min: f64,
    /// The largest (NaN for none).
    pub max: f64,
}

impl Stat {
    /// The statistics of `values`.
    pub fn of(values: &[f64]) -> Self {
        let n = values.len();
        if n == 0 {
            return Self {
                n,
                mean: f64::NAN,
                sd: f64::NAN,
                min: f64::NAN,
                max: f64::NAN,
            };
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let sd = if n < 2 {
            0.0
        } else {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        };
        Self {
            n,
            mean,
            sd,
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }

    /// `mean +- sd` with `digits` decimals (empty for no values).
    pub fn mean_sd(&self, digits: usize) -> String {
        if self.n == 0 {
            return String::new();
        }
        format!("{:.digits$} +- {:.digits$}", self.mean, self.sd)
    }

    /// `[min, max]` with `digits` decimals (empty for no values).
    pub fn range(&self, digits: usize) -> String {
        if self.n == 0 {
            return String::new();
        }
        format!("[{:.digits$}, {:.digits$}]", self.min, self.max)
    }
}

/// What one run achieved, read from its per-iteration metrics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// Learning iterations done (the random trials not counted).
    pub iterations: usize,
    /// Trials on the system, random ones included, up to and including the
    /// first successful one (`None`: no learned trial succeeded).
    pub trials_to_success: Option<usize>,
    /// Steps (decisions) on the system up to and including that trial.
    pub steps_to_success: Option<usize>,
    /// Seconds of interaction up to and including that trial.
    pub seconds_to_success: Option<f64>,
    /// Learned trials that succeeded.
    pub successes: usize,
    /// The return of the last trial.
    pub final_return: f64,
    /// Wall-clock seconds of all its iterations.
    pub wall_seconds: f64,
    /// Predicted covariances repaired, over all iterations.
    pub repairs: usize,
    /// Iterations after which the loop went back to the previous policy.
    pub kept_policies: usize,
    /// Policy-optimisation starts cut short by a failed evaluation.
    pub policy_failures: usize,
    /// Iterations whose model training failed (the previous model kept).
    pub model_failures: usize,
}

impl RunSummary {
    /// The summary of a run's metrics (iteration 0, the random trials,
    /// first).
    pub fn from_metrics(metrics: &[IterationMetrics]) -> Self {
        let first = metrics.iter().skip(1).find(|m| m.success);
        Self {
            iterations: metrics.len().saturating_sub(1),
            trials_to_success: first.map(|m| m.trials),
            steps_to_success: first.map(|m| m.interaction_steps),
            seconds_to_success: first.map(|m| m.interaction_seconds),
            successes: metrics.iter().skip(1).filter(|m| m.success).count(),
            final_return: metrics.last().map_or(f64::NAN, |m| m.real_return),
            wall_seconds: metrics.iter().map(|m| m.seconds).sum(),
            repairs: metrics.iter().map(|m| m.covariance_repairs).sum(),
            kept_policies: metrics.iter().filter(|m| m.kept_previous_policy).count(),
            policy_failures: metrics.iter().map(|m| m.policy_failures.len()).sum(),
            model_failures: metrics.iter().filter(|m| m.model_failure.is_some()).count(),
        }
    }

    /// Whether a learned trial succeeded.
    pub fn solved(&self) -> bool {
        self.trials_to_success.is_some()
    }
}

/// One run directory, read for a summary.
#[derive(Debug, Clone)]
pub struct RunRecord {
    /// The directory.
    pub path: PathBuf,
    /// Its resolved config.
    pub config: RunConfig,
    /// Its metrics so far.
    pub metrics: Vec<IterationMetrics>,
    /// Whether the run is finished (the iteration budget spent, or solved
    /// when the config stops on success).
    pub finished: bool,
}

impl RunRecord {
    /// Reads the run in `path` (its `config.toml` and `metrics.json`; a run
    /// that has not finished its random trials has no metrics yet).
    pub fn read(path: &Path) -> Result<Self> {
        let dir = RunDir::open(path)?;
        let text = dir.read_text("config.toml")?;
        // Parsed, not validated: validation builds the system (for a
        // Gymnasium one, a Python process), which a summary does not need.
        let config: RunConfig = parse_toml(&text, &dir.file("config.toml").display().to_string())?;
        let metrics: Vec<IterationMetrics> = if dir.file("metrics.json").exists() {
            dir.read_json("metrics.json")?
        } else {
            Vec::new()
        };
        let finished = config.task.finished(&metrics);
        Ok(Self {
            path: path.to_path_buf(),
            config,
            metrics,
            finished,
        })
    }

    /// The summary of its metrics.
    pub fn summary(&self) -> RunSummary {
        RunSummary::from_metrics(&self.metrics)
    }

    /// Its config without the seed, as TOML: runs that differ only by the
    /// seed share it, and are one setting.
    fn setting_key(&self) -> String {
        let mut c = self.config.clone();
        c.seed = 0;
        c.to_toml().unwrap_or_default()
    }

    /// The name of its setting: the directory above a sweep cell
    /// (`<setting>/seed-<s>`), or the run directory's name without a
    /// trailing `-<seed>`.
    fn setting_label(&self) -> String {
        let name = self
            .path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        if name.strip_prefix("seed-").is_some_and(|s| s.parse::<u64>().is_ok())
            && let Some(parent) = self.path.parent().and_then(|p| p.file_name())
        {
            return parent.to_string_lossy().into_owned();
        }
        match name.rsplit_once('-') {
            Some((stem, seed)) if !stem.is_empty() && seed.parse::<u64>().is_ok() => stem.to_string(),
            _ => name,
        }
    }
}

/// The runs of one setting (one config, many seeds), aggregated.
#[derive(Debug, Clone, Serialize)]
pub struct SettingSummary {
    /// The setting's name.
    pub label: String,
    /// Its runs' seeds, in order.
    pub seeds: Vec<u64>,
    /// How many of its runs are finished.
    pub finished: usize,
    /// How many solved the task (a learned trial succeeded).
    pub solved: usize,
    /// Trials to the first success, random ones included (solved runs).
    pub trials_to_success: Stat,
    /// Seconds of interaction to the first success (solved runs).
    pub seconds_to_success: Stat,
    /// Return of each run's last trial.
    pub final_return: Stat,
    /// Wall-clock seconds per run.
    pub wall_seconds: Stat,
    /// Repaired covariances, all runs.
    pub repairs: usize,
    /// Kept previous policies, all runs.
    pub kept_policies: usize,
    /// Failed optimisation starts, all runs.
    pub policy_failures: usize,
    /// Failed model trainings, all runs.
    pub model_failures: usize,
    /// Mean, min and max of the real return at each iteration, over the
    /// runs that reached it.
    pub curve: Vec<(f64, f64, f64)>,
}

impl SettingSummary {
    /// The aggregate of `runs` (one setting), named `label`.
    pub fn of(label: String, runs: &[&RunRecord]) -> Self {
        let sums: Vec<RunSummary> = runs.iter().map(|r| r.summary()).collect();
        let solved: Vec<&RunSummary> = sums.iter().filter(|s| s.solved()).collect();
        let values = |f: &dyn Fn(&RunSummary) -> Option<f64>| -> Vec<f64> { sums.iter().filter_map(f).collect() };
        let longest = runs.iter().map(|r| r.metrics.len()).max().unwrap_or(0);
        let curve = (0..longest)
            .map(|k| {
                let at: Vec<f64> = runs
                    .iter()
                    .filter_map(|r| r.metrics.get(k).map(|m| m.real_return))
                    .collect();
                let s = Stat::of(&at);
                (s.mean, s.min, s.max)
            })
            .collect();
        Self {
            label,
            seeds: runs.iter().map(|r| r.config.seed).collect(),
            finished: runs.iter().filter(|r| r.finished).count(),
            solved: solved.len(),
            trials_to_success: Stat::of(&values(&|s| s.trials_to_success.map(|t| t as f64))),
            seconds_to_success: Stat::of(&values(&|s| s.seconds_to_success)),
            final_return: Stat::of(&values(&|s| Some(s.final_return).filter(|r| r.is_finite()))),
            wall_seconds: Stat::of(&values(&|s| Some(s.wall_seconds))),
            repairs: sums.iter().map(|s| s.repairs).sum(),
            kept_policies: sums.iter().map(|s| s.kept_policies).sum(),
            policy_failures: sums.iter().map(|s| s.policy_failures).sum(),
            model_failures: sums.iter().map(|s| s.model_failures).sum(),
            curve,
        }
    }

    /// Runs in this setting.
    pub fn runs(&self) -> usize {
        self.seeds.len()
    }
}

/// How well one iteration's model predicted the trial that followed it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ModelAccuracy {
    /// The iteration whose model it is (trained on every trial before
    /// that iteration's own).
    pub iteration: usize,
    /// Transitions it was trained on.
    pub train_points: usize,
    /// Transitions of the unseen trial it was tested on.
    pub test_points: usize,
    /// Negative log predictive density per transition and output, under
    /// the predictive variance of a noisy observation.
    pub nlpd: f64,
    /// Mean squared error over the test targets' variance, averaged over
    /// the outputs.
    pub smse: f64,
}

/// The one-step accuracy of every model a run saved (`model_<k>.json`,
/// trained before trial `k`) on the transitions of trial `k`, which it had
/// not seen: the measure of a model where the loop uses it. Read from the
/// run directory alone (its config, data and models).
pub fn one_step_accuracy(path: &Path) -> Result<Vec<ModelAccuracy>> {
    let record = RunRecord::read(path)?;
    let dir = RunDir::open(path)?;
    let trials: Vec<envs::Trajectory> = dir.read_json("data.json")?;
    let Some(d) = trials.first().and_then(|t| t.observations.first()).map(Vec::len) else {
        return Ok(Vec::new());
    };
    let features = crate::Features::new(d, &record.config.features.angles, &record.config.features.scale);
    let (x, y) = crate::training_data(&features, &trials)?;
    let lengths: Vec<usize> = trials.iter().map(|t| t.len()).collect();
    let random = record.config.task.initial_rollouts;
    let mut out = Vec::new();
    for k in 1..record.metrics.len() {
        let name = format!("model_{k:03}.json");
        let test = random + k - 1;
        if !dir.file(&name).exists() || test >= lengths.len() {
            continue;
        }
        let model = crate::DynamicsModel::from_json(&record.config.model, &dir.read_text(&name)?).map_err(|e| {
            PilcoError::CorruptFile {
                path: dir.file(&name),
                message: e.to_string(),
            }
        })?;
        let ntr: usize = lengths[..test].iter().sum();
        let nte = lengths[test];
        if nte == 0 {
            continue;
        }
        let xte = x.subrows(ntr, nte).to_owned();
        let (mu, var) = model.predict_with(&xte, gp::VarianceKind::Noisy)?;
        let outputs = y.ncols();
        let (mut nlpd, mut smse) = (0.0, 0.0);
        for j in 0..outputs {
            let targets: Vec<f64> = (0..nte).map(|i| y[(ntr + i, j)]).collect();
            let spread = Stat::of(&targets).sd.powi(2);
            let mut se = 0.0;
            for (i, t) in targets.iter().enumerate() {
                let v = var[(i, j)].max(f64::MIN_POSITIVE);
                let e = t - mu[(i, j)];
                se += e * e;
                nlpd += 0.5 * ((2.0 * std::f64::consts::PI * v).ln() + e * e / v);
            }
            // A target the trial never moved (variance 0) is scaled by 1.
            smse += se / nte as f64 / if spread > 0.0 { spread } else { 1.0 };
        }
        out.push(ModelAccuracy {
            iteration: k,
            train_points: ntr,
            test_points: nte,
            nlpd: nlpd / (nte * outputs) as f64,
            smse: smse / outputs as f64,
        });
    }
    Ok(out)
}

/// Every run directory at or below `path` (a run directory holds
/// `run.json`; the search does not enter one), sorted.
pub fn find_runs(path: &Path) -> Result<Vec<PathBuf>> {
    if !path.is_dir() {
        return Err(PilcoError::RunDir {
            path: path.to_path_buf(),
            message: "does not exist (pilco summary reads run and sweep directories)".into(),
        });
    }
    if path.join("run.json").exists() {
        return Ok(vec![path.to_path_buf()]);
    }
    let mut found = Vec::new();
    let mut entries: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(PilcoError::io(path))?
        .map(|e| e.map(|e| e.path()).map_err(PilcoError::io(path)))
        .collect::<Result<_>>()?;
    entries.sort();
    for e in entries.into_iter().filter(|e| e.is_dir()) {
        found.extend(find_runs(&e)?);
    }
    Ok(found)
}

/// The runs grouped into settings (runs whose configs differ only by the
/// seed), in the order their first run was found; runs sorted by seed.
pub fn settings(runs: &[RunRecord]) -> Vec<SettingSummary> {
    let mut order: Vec<String> = Vec::new();
    let mut groups: BTreeMap<String, Vec<&RunRecord>> = BTreeMap::new();
    for r in runs {
        let key = r.setting_key();
        if !groups.contains_key(&key) {
            order.push(key.clone());
        }
        groups.entry(key).or_default().push(r);
    }
    let mut labels: Vec<String> = Vec::new();
    order
        .iter()
        .map(|key| {
            let mut group = groups.remove(key).unwrap_or_default();
            group.sort_by_key(|r| r.config.seed);
            let base = group.first().map(|r| r.setting_label()).unwrap_or_default();
            // Two settings may share a directory name; the second is told apart.
            let mut label = base.clone();
            let mut k = 2;
            while labels.contains(&label) {
                label = format!("{base} ({k})");
                k += 1;
            }
            labels.push(label.clone());
            SettingSummary::of(label, &group)
        })
        .collect()
}

/// Every run at or below each of `dirs` ([`find_runs`]), read; a path
/// found twice is read once.
pub fn read_runs(dirs: &[PathBuf]) -> Result<Vec<RunRecord>> {
    let mut paths: Vec<PathBuf> = Vec::new();
    for d in dirs {
        for p in find_runs(d)? {
            if !paths.contains(&p) {
                paths.push(p);
            }
        }
    }
    paths.iter().map(|p| RunRecord::read(p)).collect()
}

/// Writes `summary.csv`, `summary.md` and `learning_curves.{png,svg}` of
/// `settings` into `dir` (made if needed).
pub fn write(dir: &Path, settings: &[SettingSummary]) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(PilcoError::io(dir))?;
    write_atomic(&dir.join("summary.csv"), to_csv(settings).as_bytes())?;
    write_atomic(&dir.join("summary.md"), to_markdown(settings).as_bytes())?;
    crate::figures::learning_curves_figure(&dir.join("learning_curves"), settings)
}

/// The header of [`to_csv`]'s table.
pub const CSV_HEADER: &str = "setting,runs,finished,solved,trials_mean,trials_sd,trials_min,trials_max,seconds_mean,seconds_sd,seconds_min,seconds_max,final_return_mean,final_return_sd,final_return_min,final_return_max,wall_mean,wall_sd,wall_min,wall_max,repairs,kept_policies,policy_failures,model_failures,seeds";

/// One row per setting (empty fields where no run solved).
pub fn to_csv(settings: &[SettingSummary]) -> String {
    let mut s = String::from(CSV_HEADER);
    s.push('\n');
    let four = |st: &Stat| {
        if st.n == 0 {
            ",,,".to_string()
        } else {
            format!("{},{},{},{}", st.mean, st.sd, st.min, st.max)
        }
    };
    for g in settings {
        let seeds: Vec<String> = g.seeds.iter().map(u64::to_string).collect();
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            g.label.replace(',', ";"),
            g.runs(),
            g.finished,
            g.solved,
            four(&g.trials_to_success),
            four(&g.seconds_to_success),
            four(&g.final_return),
            four(&g.wall_seconds),
            g.repairs,
            g.kept_policies,
            g.policy_failures,
            g.model_failures,
            seeds.join(" ")
        );
    }
    s
}

/// A markdown table, one row per setting.
pub fn to_markdown(settings: &[SettingSummary]) -> String {
    let mut s = String::from(
        "| setting | solved | trials to first success | interaction s to first success | final return | wall s per run | repairs / kept / failed starts / failed models |\n\
         | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    let cell = |st: &Stat, digits: usize| {
        if st.n == 0 {
            "-".to_string()
        } else {
            format!("{} {}", st.mean_sd(digits), st.range(digits))
        }
    };
    for g in settings {
        let unfinished = g.runs() - g.finished;
        let _ = writeln!(
            s,
            "| {} | {} of {}{} | {} | {} | {} | {} | {} / {} / {} / {} |",
            g.label,
            g.solved,
            g.runs(),
            if unfinished > 0 {
                format!(" ({unfinished} unfinished)")
            } else {
                String::new()
            },
            cell(&g.trials_to_success, 2),
            cell(&g.seconds_to_success, 1),
            cell(&g.final_return, 2),
            cell(&g.wall_seconds, 1),
            g.repairs,
            g.kept_policies,
            g.policy_failures,
            g.model_failures
        );
    }
    s.push_str("\nEach cell: mean +- sd (sample) [min, max] over the setting's runs; trials count the random ones; trials and seconds over the solved runs only.\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn metric(iteration: usize, success: bool, ret: f64) -> IterationMetrics {
        IterationMetrics {
            iteration,
            trials: iteration + 1,
            random_trials: 1,
            data_size: 30 + 40 * iteration,
            interaction_steps: 30 + 40 * iteration,
            interaction_seconds: (30 + 40 * iteration) as f64 * 0.5,
            real_return: ret,
            predicted_return: (iteration > 0).then_some(ret),
            success,
            model_seconds: 1.0,
            policy_seconds: 2.0,
            seconds: 3.0,
            covariance_repairs: iteration,
            policy_iterations: 0,
            policy_stop: String::new(),
            policy_best_start: None,
            kept_previous_policy: iteration == 3,
            policy_failures: Vec::new(),
            model_objective: None,
            condition_number: None,
            model_failure: None,
        }
    }

    #[test]
    fn a_run_s_first_success_counts_its_trials_steps_and_seconds() {
        let m = [
            metric(0, false, -5.0),
            metric(1, false, -2.0),
            metric(2, true, 90.0),
            metric(3, true, 95.0),
        ];
        let s = RunSummary::from_metrics(&m);
        assert_eq!(s.iterations, 3);
        assert_eq!(s.trials_to_success, Some(3));
        assert_eq!(s.steps_to_success, Some(110));
        assert_eq!(s.seconds_to_success, Some(55.0));
        assert_eq!(s.successes, 2);
        assert_eq!(s.final_return, 95.0);
        assert_eq!(s.wall_seconds, 12.0);
        assert_eq!((s.repairs, s.kept_policies), (6, 1));
        let unsolved = RunSummary::from_metrics(&m[..2]);
        assert!(!unsolved.solved());
        assert_eq!(unsolved.seconds_to_success, None);
        // The random trials never count as a success.
        let mut random = metric(0, true, 1.0);
        random.success = true;
        assert!(!RunSummary::from_metrics(&[random]).solved());
    }

    #[test]
    fn stats_of_few_values() {
        assert!(Stat::of(&[]).mean.is_nan());
        assert_eq!(Stat::of(&[]).mean_sd(2), "");
        let one = Stat::of(&[2.0]);
        assert_eq!((one.mean, one.sd, one.min, one.max), (2.0, 0.0, 2.0, 2.0));
        let s = Stat::of(&[1.0, 2.0, 3.0]);
        assert_eq!(s.mean_sd(2), "2.00 +- 1.00");
        assert_eq!(s.range(1), "[1.0, 3.0]");
    }

    proptest! {
        #[test]
        fn the_mean_lies_within_the_range_and_the_sd_matches_the_definition(
            v in proptest::collection::vec(-1e6f64..1e6, 1..40)
        ) {
            let s = Stat::of(&v);
            prop_assert!(s.min <= s.mean + 1e-9 * s.mean.abs().max(1.0));
            prop_assert!(s.mean <= s.max + 1e-9 * s.mean.abs().max(1.0));
            let n = v.len() as f64;
            let ss: f64 = v.iter().map(|x| x * x).sum::<f64>() - n * s.mean * s.mean;
            if v.len() > 1 {
                let expected = (ss.max(0.0) / (n - 1.0)).sqrt();
                prop_assert!((s.sd - expected).abs() <= 1e-6 * (1.0 + expected) + 1e-3);
            }
        }
    }

    #[test]
    fn settings_group_by_config_without_the_seed_and_are_named_by_their_directories() {
        let record = |path: &str, seed: u64, horizon: usize, solved: bool| {
            let mut config = RunConfig {
                seed,
                ..RunConfig::default()
            };
            config.planning.horizon = Some(horizon);
            RunRecord {
                path: PathBuf::from(path),
                config,
                metrics: vec![metric(0, false, -1.0), metric(1, solved, 10.0 * seed as f64)],
                finished: true,
            }
        };
        let runs = vec![
            record("sw/h30/seed-1", 1, 30, true),
            record("sw/h30/seed-0", 0, 30, false),
            record("sw/h40/seed-0", 0, 40, true),
            record("runs/mc-7", 7, 50, true),
        ];
        let g = settings(&runs);
        let labels: Vec<&str> = g.iter().map(|s| s.label.as_str()).collect();
        assert_eq!(labels, ["h30", "h40", "mc"]);
        assert_eq!(g[0].seeds, [0, 1]);
        assert_eq!((g[0].solved, g[0].runs()), (1, 2));
        assert_eq!(g[0].final_return.mean, 5.0);
        assert_eq!(g[0].curve, vec![(-1.0, -1.0, -1.0), (5.0, 0.0, 10.0)]);
        let csv = to_csv(&g);
        let fields = CSV_HEADER.split(',').count();
        for line in csv.lines() {
            assert_eq!(line.split(',').count(), fields, "{line}");
        }
        let md = to_markdown(&g);
        assert!(md.contains("| h30 | 1 of 2 | 2.00 +- 0.00 [2.00, 2.00] |"), "{md}");
    }
}
