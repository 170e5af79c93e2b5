//! Project automation in Rust (the cargo-xtask pattern): `cargo xtask <task>`.
//!
//! - `cargo xtask ci`: what `.ci/run` does (format check, clippy with
//!   warnings as errors, the workspace tests).
//!
//! Dependencies: `anyhow` for the error plumbing of a binary.

use std::process::Command;

use anyhow::{Context, Result, bail};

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

/// The checks of `.ci/run`, in the same order.
fn ci() -> Result<()> {
    cargo(&["fmt", "--all", "--", "--check"])?;
    cargo(&["clippy", "--workspace", "--all-targets", "--", "-D", "warnings"])?;
    cargo(&["test", "--workspace"])
}

fn main() -> Result<()> {
    let task = std::env::args().nth(1);
    match task.as_deref() {
        Some("ci") => ci(),
        Some(other) => bail!("unknown task `{other}`; tasks: ci"),
        None => bail!("usage: cargo xtask <task>; tasks: ci"),
    }
}
