//! The TensorBoard event files of a run, read back by TensorBoard's own
//! reader (`EventAccumulator`). Needs `PILCO_PYTHON` naming an interpreter
//! with tensorboard, so it is ignored by a plain `cargo test`; `.ci/run`
//! makes that interpreter and runs it with `-- --ignored`. Run so, a
//! missing `PILCO_PYTHON` (or module) fails.

use std::process::Command;

/// Prints `tag step value` for every scalar of the run directory.
const READER: &str = r#"
import sys
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
acc = EventAccumulator(sys.argv[1], size_guidance={"scalars": 0})
acc.Reload()
for tag in sorted(acc.Tags()["scalars"]):
    for e in acc.Scalars(tag):
        print(tag, e.step, repr(e.value))
"#;

#[test]
#[ignore = "needs PILCO_PYTHON with tensorboard: .ci/run runs it with -- --ignored"]
fn tensorboard_reads_the_run_s_event_file() {
    let python = std::env::var_os("PILCO_PYTHON")
        .expect("PILCO_PYTHON is not set: run `bash .ci/python-env` and set it to the interpreter it prints");
    let tmp = tempfile::tempdir().expect("temp dir");
    let path = tmp.path().join("run");
    let metrics = super::small_run_in(&path, 2).metrics().to_vec();

    let out = Command::new(&python)
        .args(["-c", READER])
        .arg(&path)
        .output()
        .expect("the interpreter runs");
    assert!(
        out.status.success(),
        "TensorBoard's reader failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let scalars: Vec<(String, i64, f64)> = text
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(' ').collect();
            (
                f[0].to_string(),
                f[1].parse().expect("step"),
                f[2].parse().expect("value"),
            )
        })
        .collect();
    let series = |tag: &str| -> Vec<(i64, f64)> { scalars.iter().filter(|s| s.0 == tag).map(|s| (s.1, s.2)).collect() };
    // Scalars are 32-bit floats in the event file.
    let f32_of = |v: f64| f64::from(v as f32);
    let real: Vec<(i64, f64)> = metrics
        .iter()
        .map(|m| (m.iteration as i64, f32_of(m.real_return)))
        .collect();
    assert_eq!(series("return/real"), real);
    let predicted: Vec<(i64, f64)> = metrics
        .iter()
        .filter_map(|m| m.predicted_return.map(|p| (m.iteration as i64, f32_of(p))))
        .collect();
    assert_eq!(series("return/predicted"), predicted);
    let objective: Vec<(i64, f64)> = metrics
        .iter()
        .filter_map(|m| m.model_objective.map(|p| (m.iteration as i64, f32_of(p))))
        .collect();
    assert_eq!(objective.len(), 2);
    assert_eq!(series("model/objective"), objective);
    let data: Vec<(i64, f64)> = metrics
        .iter()
        .map(|m| (m.iteration as i64, m.data_size as f64))
        .collect();
    assert_eq!(series("data/size"), data);
    assert_eq!(series("covariance/condition_number").len(), 2);
    // Every optimiser step of iteration 1: 10 Adam steps of the warm start
    // and of the restart.
    let steps = series("policy/objective_iteration_001");
    assert!(steps.len() >= 10, "{steps:?}");
    assert!(steps.windows(2).all(|w| w[1].0 == w[0].0 + 1));
}
