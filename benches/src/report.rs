//! Work outside criterion: runs too long to sample (one timed run each)
//! and memory reports, printed to stderr when the command line asks for
//! them.

use std::time::{Duration, Instant};

/// Whether the work outside criterion named `name` (`group/id/...`) was
/// asked for: no filter on the command line, or a filter with an
/// alternative (criterion's filters are regular expressions; `|` separates
/// alternatives) whose literal beginning, up to its first metacharacter,
/// `name` contains. So `horizon/memory`, `state_dim`, `state_dim/mm` and
/// `state_dim/.*` all ask for the names they would match; the test errs
/// towards running.
pub fn wanted(name: &str) -> bool {
    // Criterion's options that take a value (the value is not a filter).
    const WITH_VALUE: [&str; 12] = [
        "--profile-time",
        "--warm-up-time",
        "--measurement-time",
        "--sample-size",
        "--save-baseline",
        "--baseline",
        "--load-baseline",
        "--output-format",
        "--color",
        "--noise-threshold",
        "--significance-level",
        "--nresamples",
    ];
    let mut filters = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if WITH_VALUE.contains(&a.as_str()) {
            args.next();
        } else if !a.starts_with('-') {
            filters.push(a);
        }
    }
    let literal = |alternative: &str| -> String {
        alternative
            .chars()
            .take_while(|c| !".*+?()[]{}^$\\".contains(*c))
            .collect()
    };
    filters.is_empty()
        || filters
            .iter()
            .flat_map(|f| f.split('|'))
            .any(|alternative| name.contains(literal(alternative).as_str()))
}

/// The process's peak resident set size (`VmHWM` of `/proc/self/status`),
/// MB; NaN where it cannot be read.
pub fn peak_rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Runs `f` once; its value, the benchmark thread's CPU time and the wall
/// time it took.
pub fn timed_once<R>(f: impl FnOnce() -> R) -> (R, Duration, Duration) {
    let (c0, w0) = (crate::clock::thread_cpu_ns(), Instant::now());
    let r = std::hint::black_box(f());
    let cpu = Duration::from_nanos(crate::clock::thread_cpu_ns() - c0);
    (r, cpu, w0.elapsed())
}
