//! `pilco sweep` and `pilco summary` on small pendulum cells: every cell
//! runs, a rerun skips finished cells, a sweep killed mid-way (SIGKILL)
//! and rerun gives the uninterrupted sweep's results, a failed cell is
//! recorded while the others go on, one Slurm array task run by hand runs
//! its cell, and a bad sweep writes nothing.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use pilco::IterationMetrics;

/// The base config of the test sweeps: three learned trials, 4 Adam steps.
fn base() -> String {
    super::short_pendulum(3, 4, None)
}

/// A sweep file of 2 settings x 2 seeds (and its base) in `dir`.
fn sweep_file(dir: &Path) -> PathBuf {
    std::fs::write(dir.join("small.toml"), base()).expect("base config");
    let file = dir.join("sweep.toml");
    std::fs::write(
        &file,
        "configs = [\"small.toml\"]\nseeds = [0, 1]\n[grid]\n\"planning.horizon\" = [4, 6]\n",
    )
    .expect("sweep file");
    file
}

fn pilco(args: &[&str], dirs: &[&Path]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pilco"));
    c.args(args);
    for d in dirs {
        c.arg(d);
    }
    c
}

fn sweep(file: &Path, out: &Path, jobs: &str) -> Output {
    pilco(&["sweep"], &[file])
        .arg("--out")
        .arg(out)
        .args(["--jobs", jobs])
        .output()
        .expect("the pilco binary runs")
}

const CELLS: [&str; 4] = [
    "small+planning.horizon=4/seed-0",
    "small+planning.horizon=4/seed-1",
    "small+planning.horizon=6/seed-0",
    "small+planning.horizon=6/seed-1",
];

/// Every cell's metrics without their timings (which no two runs share).
fn results(out: &Path) -> Vec<Vec<IterationMetrics>> {
    CELLS
        .iter()
        .map(|c| {
            let text = std::fs::read_to_string(out.join(c).join("metrics.json")).expect("metrics.json");
            let mut m: Vec<IterationMetrics> = serde_json::from_str(&text).expect("metrics");
            for it in &mut m {
                it.model_seconds = 0.0;
                it.policy_seconds = 0.0;
                it.seconds = 0.0;
            }
            m
        })
        .collect()
}

/// `summary.csv` without its wall-time columns.
fn summary_without_wall_time(out: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(out.join("summary.csv")).expect("summary.csv");
    let header: Vec<&str> = text.lines().next().expect("header").split(',').collect();
    text.lines()
        .map(|l| {
            l.split(',')
                .zip(&header)
                .filter(|(_, h)| !h.starts_with("wall_"))
                .map(|(v, _)| v)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_sweep_runs_every_cell_side_by_side_and_a_rerun_skips_them() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let file = sweep_file(tmp.path());
    let out = tmp.path().join("out");
    let first = sweep(&file, &out, "2");
    assert!(first.status.success(), "{}", stderr(&first));
    let list = std::fs::read_to_string(out.join("cells.txt")).expect("cells.txt");
    assert_eq!(list.lines().collect::<Vec<_>>(), CELLS);
    for c in CELLS {
        let run = out.join(c);
        assert!(run.join("state.json").exists(), "{c}");
        // The resolved config of an ordinary run directory, and the cell's config beside it.
        let resolved: pilco::RunConfig =
            toml::from_str(&std::fs::read_to_string(run.join("config.toml")).expect("config.toml")).expect("parses");
        assert_eq!(resolved.planning.initial_mean.len(), 3, "{c}: the belief is resolved");
        assert!(out.join(format!("{c}.toml")).exists());
    }
    let m = results(&out);
    assert!(
        m.iter().all(|r| r.len() == 4),
        "three learned iterations after the random trial"
    );
    assert_eq!(
        toml::from_str::<pilco::RunConfig>(&std::fs::read_to_string(out.join(CELLS[2]).join("config.toml")).unwrap())
            .unwrap()
            .planning
            .horizon,
        Some(6)
    );
    for f in [
        "summary.csv",
        "summary.md",
        "learning_curves.png",
        "learning_curves.svg",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let md = std::fs::read_to_string(out.join("summary.md")).expect("summary.md");
    assert!(md.contains("| small+planning.horizon=4 | "), "{md}");

    let again = sweep(&file, &out, "2");
    assert!(again.status.success(), "{}", stderr(&again));
    assert_eq!(
        stdout(&again).matches("finished earlier, skipped").count(),
        4,
        "{}",
        stdout(&again)
    );
    assert_eq!(results(&out), m);

    // One cell run alone by `pilco run` gives the same numbers as in the sweep.
    let alone = tmp.path().join("alone");
    let o = pilco(&["run", "--config"], &[&out.join(format!("{}.toml", CELLS[1]))])
        .arg("--out")
        .arg(&alone)
        .output()
        .expect("pilco run");
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(alone.join("metrics.json")).expect("metrics.json");
    let mut a: Vec<IterationMetrics> = serde_json::from_str(&text).expect("metrics");
    for it in &mut a {
        (it.model_seconds, it.policy_seconds, it.seconds) = (0.0, 0.0, 0.0);
    }
    assert_eq!(a, m[1]);

    // `pilco summary` of the sweep directory writes the same table.
    let s = pilco(&["summary"], &[&out]).output().expect("pilco summary");
    assert!(s.status.success(), "{}", stderr(&s));
    assert!(stdout(&s).contains("4 runs in 2 settings"), "{}", stdout(&s));
}

#[test]
fn a_sweep_killed_mid_way_resumes_to_the_uninterrupted_results() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let file = sweep_file(tmp.path());
    let whole = tmp.path().join("whole");
    let o = sweep(&file, &whole, "1");
    assert!(o.status.success(), "{}", stderr(&o));

    let out = tmp.path().join("killed");
    let mut child = pilco(&["sweep"], &[&file])
        .arg("--out")
        .arg(&out)
        .args(["--jobs", "1"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("the pilco binary starts");
    // Killed once the second cell has saved an iteration, so that the
    // first cell is finished and the second is cut short.
    let state = out.join(CELLS[1]).join("state.json");
    let t0 = Instant::now();
    while !state.exists() {
        assert!(t0.elapsed() < Duration::from_secs(120), "the second cell never started");
        assert!(
            child.try_wait().expect("wait").is_none(),
            "the sweep ended before it was killed"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().expect("SIGKILL");
    child.wait().expect("reaped");
    let done_before: Vec<bool> = CELLS
        .iter()
        .map(|c| {
            let metrics = out.join(c).join("metrics.json");
            metrics.exists()
                && serde_json::from_str::<Vec<IterationMetrics>>(&std::fs::read_to_string(metrics).unwrap())
                    .is_ok_and(|m| m.len() == 4)
        })
        .collect();
    assert!(done_before[0], "the first cell finished before the kill");
    assert!(!done_before[2] && !done_before[3], "the last cells had not begun");

    let rerun = sweep(&file, &out, "1");
    assert!(rerun.status.success(), "{}", stderr(&rerun));
    let text = stdout(&rerun);
    assert!(
        text.contains(&format!("{}: finished earlier, skipped", CELLS[0])),
        "{text}"
    );
    if !done_before[1] {
        assert!(text.contains(&format!("{}: resumed and done", CELLS[1])), "{text}");
    }
    assert_eq!(results(&out), results(&whole));
    assert_eq!(summary_without_wall_time(&out), summary_without_wall_time(&whole));
}

#[test]
fn a_failed_cell_is_recorded_and_the_others_go_on() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let file = sweep_file(tmp.path());
    let out = tmp.path().join("out");
    // A file where the cell's run directory should go: it cannot be made.
    std::fs::create_dir_all(out.join("small+planning.horizon=4")).unwrap();
    std::fs::write(out.join(CELLS[1]), "in the way").unwrap();
    let o = sweep(&file, &out, "2");
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stdout(&o).contains(&format!("{}: FAILED", CELLS[1])), "{}", stdout(&o));
    assert!(stderr(&o).contains("1 of 4 cells failed"), "{}", stderr(&o));
    let why = std::fs::read_to_string(out.join(format!("{}.failed", CELLS[1]))).expect("the .failed file");
    assert!(!why.trim().is_empty());
    for c in [CELLS[0], CELLS[2], CELLS[3]] {
        assert!(out.join(c).join("state.json").exists(), "{c} ran");
    }
    std::fs::remove_file(out.join(CELLS[1])).unwrap();
    let o = sweep(&file, &out, "2");
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!out.join(format!("{}.failed", CELLS[1])).exists());
    assert!(out.join(CELLS[1]).join("state.json").exists());
}

#[test]
fn one_slurm_array_task_run_by_hand_runs_its_cell() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let file = sweep_file(tmp.path());
    let out = tmp.path().join("out");
    let o = pilco(&["sweep"], &[&file])
        .arg("--out")
        .arg(&out)
        .args(["--emit", "slurm"])
        .output()
        .expect("pilco sweep --emit slurm");
    assert!(o.status.success(), "{}", stderr(&o));
    let script = out.join("slurm.sh");
    assert!(
        stdout(&o).contains(&format!("sbatch {}", script.display())),
        "{}",
        stdout(&o)
    );
    let text = std::fs::read_to_string(&script).expect("slurm.sh");
    for line in ["#SBATCH --array=0-3", "#SBATCH --requeue", "#SBATCH --cpus-per-task=1"] {
        assert!(text.lines().any(|l| l == line), "{line} in\n{text}");
    }
    assert!(!out.join(CELLS[2]).exists(), "emitting runs nothing");
    let task = |id: &str| {
        Command::new("bash")
            .arg(&script)
            .env("SLURM_ARRAY_TASK_ID", id)
            .env("PILCO", env!("CARGO_BIN_EXE_pilco"))
            .output()
            .expect("bash runs the script")
    };
    let o = task("2");
    assert!(o.status.success(), "{}", stderr(&o));
    let m: Vec<IterationMetrics> =
        serde_json::from_str(&std::fs::read_to_string(out.join(CELLS[2]).join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m.len(), 4);
    for c in [CELLS[0], CELLS[1], CELLS[3]] {
        assert!(!out.join(c).exists(), "task 2 ran only its cell, not {c}");
    }
    // Requeued: the finished cell is resumed, and returns at once.
    let o = task("2");
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("done: 3 iterations"), "{}", stdout(&o));
    let o = task("4");
    assert_eq!(o.status.code(), Some(2), "no cell 4");
    // The local sweep then runs the other three and skips the one done.
    let o = sweep(&file, &out, "2");
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains(&format!("{}: finished earlier, skipped", CELLS[2])));
}

#[test]
fn a_bad_sweep_is_refused_before_anything_is_written() {
    let tmp = tempfile::tempdir().expect("temp dir");
    std::fs::write(tmp.path().join("small.toml"), base()).unwrap();
    let cases = [
        ("configs = [\"small.toml\"]\nseeds = [0]\nunknown = 1\n", "unknown"),
        ("configs = [\"small.toml\"]\nseeds = []\n", "seeds"),
        ("configs = [\"small.toml\"]\nseeds = [0, 0]\n", "listed twice"),
        ("configs = [\"missing.toml\"]\nseeds = [0]\n", "missing.toml"),
        (
            "configs = [\"small.toml\"]\nseeds = [0]\n[grid]\n\"task.iterations.x\" = [1]\n",
            "task.iterations",
        ),
        (
            "configs = [\"small.toml\"]\nseeds = [0]\n[grid]\n\"planning.horizon\" = [0]\n",
            "planning.horizon",
        ),
        (
            "configs = [\"small.toml\"]\nseeds = [0]\n[grid]\n\"planning.horizont\" = [5]\n",
            "horizont",
        ),
    ];
    for (i, (text, names)) in cases.iter().enumerate() {
        let file = tmp.path().join(format!("bad{i}.toml"));
        std::fs::write(&file, text).unwrap();
        let out = tmp.path().join(format!("out{i}"));
        let o = sweep(&file, &out, "1");
        assert_eq!(o.status.code(), Some(2), "case {i}: {}", stderr(&o));
        let err = stderr(&o);
        assert_eq!(err.trim().lines().count(), 1, "case {i}: one line: {err}");
        assert!(err.contains(names), "case {i}: {err}");
        assert!(!out.exists(), "case {i}: nothing written");
    }
}

#[test]
fn the_shipped_sweep_lays_out_its_cells() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/sweeps/mountain_car.toml");
    let tmp = tempfile::tempdir().expect("temp dir");
    let sweep = pilco::sweep::Sweep::from_file(&file, &tmp.path().join("mc")).expect("the shipped sweep");
    let names: Vec<&str> = sweep.cells().iter().map(|c| c.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "mountain_car_dkl/seed-0",
            "mountain_car_dkl/seed-1",
            "mountain_car_dkl/seed-2",
            "mountain_car_pilco/seed-0",
            "mountain_car_pilco/seed-1",
            "mountain_car_pilco/seed-2",
        ]
    );
    let c: pilco::RunConfig = toml::from_str(&sweep.cells()[4].config_toml).expect("a cell's config");
    assert_eq!(c.seed, 1);
    assert!(!tmp.path().join("mc").exists(), "laying out writes nothing");
}
