//! What every experiment writes: CSV and JSON data files, and a markdown
//! [`Section`] for `docs/experiments.md`.
//!
//! Figures are referenced from a section's markdown as `{FIG}/name.png`;
//! the placeholder becomes `.` in the experiment's own `section.md` (the
//! figures sit beside it) and `experiments/<id>` in `docs/experiments.md`
//! (where `reproduce all` copies them).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::Serialize;

/// The placeholder for the figure directory in section markdown.
pub const FIG: &str = "{FIG}";

/// Where one experiment writes.
#[derive(Debug, Clone)]
pub struct OutDir {
    /// `target/experiments/<id>` (or `--out`/`<id>`).
    pub dir: PathBuf,
}

impl OutDir {
    /// Creates the directory.
    pub fn create(dir: PathBuf) -> Result<Self> {
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(Self { dir })
    }

    /// A path inside it.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Writes a CSV file: `header` then one line per row.
    pub fn csv(&self, name: &str, header: &[&str], rows: &[Vec<String>]) -> Result<()> {
        let mut s = header.join(",");
        s.push('\n');
        for r in rows {
            s.push_str(&r.join(","));
            s.push('\n');
        }
        write(&self.path(name), &s)
    }

    /// Writes a value as pretty JSON.
    pub fn json<T: Serialize>(&self, name: &str, value: &T) -> Result<()> {
        let s = serde_json::to_string_pretty(value).with_context(|| format!("serialising {name}"))?;
        write(&self.path(name), &s)
    }
}

/// Writes a text file, naming it in the error.
pub fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// One experiment's part of the report.
#[derive(Debug, Clone)]
pub struct Section {
    /// Experiment id (`mc-reward`).
    pub id: String,
    /// Heading.
    pub title: String,
    /// The thesis tables and figures it reproduces.
    pub thesis: String,
    /// Markdown body (tables, figures as `{FIG}/name.png`, discussion).
    pub body: String,
    /// The command that produced it.
    pub command: String,
    /// Wall time of the experiment (s).
    pub seconds: f64,
    /// Figure files (names inside the experiment's directory, PNG).
    pub figures: Vec<String>,
}

impl Section {
    /// The markdown, with figures under `fig_dir`.
    pub fn markdown(&self, fig_dir: &str) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "## {} (`{}`)\n", self.title, self.id);
        let _ = writeln!(s, "Thesis: {}.\n", self.thesis);
        let _ = writeln!(s, "Command: `{}` (wall time {:.1} s).\n", self.command, self.seconds);
        s.push_str(&self.body.replace(FIG, fig_dir));
        if !s.ends_with('\n') {
            s.push('\n');
        }
        s
    }
}

/// Mean and sample standard deviation (0 for one value, NaN for none):
/// the aggregation of `pilco summary` ([`pilco::summary::Stat`]).
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    let s = pilco::summary::Stat::of(v);
    (s.mean, s.sd)
}

/// A number in short scientific notation (`2.19e-3`).
pub fn sci(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    format!("{v:.2e}")
}

/// A markdown table.
pub fn table(header: &[&str], rows: &[Vec<String>]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "| {} |", header.join(" | "));
    let _ = writeln!(s, "|{}", " --- |".repeat(header.len()));
    for r in rows {
        let _ = writeln!(s, "| {} |", r.join(" | "));
    }
    s.push('\n');
    s
}

/// `![alt]({FIG}/name)` on its own paragraph.
pub fn figure(alt: &str, name: &str) -> String {
    format!("![{alt}]({FIG}/{name})\n\n")
}
