//! The clock the benchmarks read: criterion's wall clock, or, with
//! `BENCH_CLOCK=cpu`, the CPU time of the benchmark thread (the scheduler's
//! run time in `/proc/thread-self/schedstat`, in nanoseconds), which on a
//! machine shared with other jobs is closer to the time the work itself
//! needs (it still includes the slowdown from jobs on the other core:
//! shared caches, memory bandwidth). The CPU clock cannot see a second
//! thread: benchmarks of two-thread variants skip them under it.

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{Criterion, Throughput};

/// Whether `BENCH_CLOCK=cpu` asks for the benchmark thread's CPU time.
pub fn cpu_clock() -> bool {
    std::env::var("BENCH_CLOCK").is_ok_and(|v| v == "cpu")
}

/// CPU time of the calling thread in nanoseconds (Linux).
///
/// # Panics
///
/// If `/proc/thread-self/schedstat` cannot be read (not Linux).
pub fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .expect("/proc/thread-self/schedstat is readable (Linux)")
}

/// Criterion measurement: CPU time of the benchmark thread, in nanoseconds.
#[derive(Debug, Clone, Copy, Default)]
pub struct ThreadCpu;

/// Shows [`ThreadCpu`]'s nanoseconds in the unit that suits them.
struct NanosFormatter;

impl NanosFormatter {
    fn unit(typical: f64) -> (f64, &'static str) {
        if typical < 1e3 {
            (1.0, "ns")
        } else if typical < 1e6 {
            (1e-3, "µs")
        } else if typical < 1e9 {
            (1e-6, "ms")
        } else {
            (1e-9, "s")
        }
    }
}

impl ValueFormatter for NanosFormatter {
    fn scale_values(&self, typical: f64, values: &mut [f64]) -> &'static str {
        let (f, unit) = Self::unit(typical);
        values.iter_mut().for_each(|v| *v *= f);
        unit
    }

    fn scale_throughputs(&self, _: f64, _: &Throughput, values: &mut [f64]) -> &'static str {
        values.iter_mut().for_each(|v| *v = 1e9 / *v);
        "elem/s"
    }

    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

impl Measurement for ThreadCpu {
    type Intermediate = u64;
    type Value = u64;

    fn start(&self) -> u64 {
        thread_cpu_ns()
    }

    fn end(&self, i: u64) -> u64 {
        thread_cpu_ns().saturating_sub(i)
    }

    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }

    fn zero(&self) -> u64 {
        0
    }

    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }

    fn formatter(&self) -> &dyn ValueFormatter {
        &NanosFormatter
    }
}

/// The `main` of a benchmark binary: runs `wall` with criterion's wall
/// clock, or `cpu` with [`ThreadCpu`] under `BENCH_CLOCK=cpu` (the same
/// generic function instantiated twice), with criterion's command-line
/// options, then criterion's summary.
pub fn main(wall: fn(&mut Criterion<WallTime>), cpu: fn(&mut Criterion<ThreadCpu>)) {
    if cpu_clock() {
        let mut c = Criterion::default().with_measurement(ThreadCpu).configure_from_args();
        cpu(&mut c);
        c.final_summary();
    } else {
        let mut c = Criterion::default().configure_from_args();
        wall(&mut c);
        c.final_summary();
    }
}
