//! `cargo xtask reproduce <id>`: the experiments of the thesis's chapter 4
//! (and Table 3-2), maths.md section 9, one module each, and one beyond maths.md's
//! list: `swimmer-policy` (Figure 4-17, DKL-PILCO learning the swimmer)
//! and `mc-baselines` (Figure 4-5, SAC's and TD3's policies).
//!
//! Every experiment gets a [`Ctx`] (quick mode, number of seeds, output
//! root, the memo of shared learning runs) and an output directory
//! `<out>/<id>/`, writes its data (CSV/JSON) and figures (PNG and SVG)
//! there, and returns a [`Section`] of markdown that is also written to
//! `<out>/<id>/section.md`. `reproduce all` runs them in order and, unless
//! `--quick`, assembles `docs/experiments.md` and copies the PNG figures to
//! `docs/experiments/<id>/`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::{Context, Result, bail};

use crate::output::{OutDir, Section, write};

pub mod complexity;
pub mod condition;
pub mod gait;
pub mod loss_curves;
pub mod mc_baselines;
pub mod mc_efficiency;
pub mod mc_policy_maps;
pub mod mc_prediction;
pub mod mc_reward;
pub mod mc_robust_init;
pub mod mc_robust_noise;
pub mod runs;
pub mod swimmer_policy;
pub mod swimmer_prediction;
pub mod ut_vs_mc;

/// What every experiment can see.
pub struct Ctx {
    /// Reduced sizes (CI).
    pub quick: bool,
    /// Seeds of the learning experiments.
    pub seeds: usize,
    /// Output root (`target/experiments` by default).
    pub out_root: PathBuf,
    /// The workspace root (configs are read from there).
    pub root: PathBuf,
    /// Ignore the run files of earlier invocations.
    pub fresh: bool,
    /// Wall times (s) of the learning runs reused from earlier invocations.
    pub reused: Mutex<Vec<f64>>,
    /// Configs replacing the shipped ones.
    pub configs: Configs,
    /// Finished learning runs by (method, start, seed).
    pub cache: Mutex<HashMap<(runs::Method, runs::Start, u64), Arc<runs::RunOutcome>>>,
}

impl Ctx {
    /// The command line that reproduces experiment `id` with these settings.
    pub fn command(&self, id: &str) -> String {
        let mut s = format!("cargo xtask reproduce {id}");
        if self.quick {
            s.push_str(" --quick");
        }
        if self.seeds != default_seeds(self.quick) {
            s.push_str(&format!(" --seeds {}", self.seeds));
        }
        if let Some(p) = &self.configs.dkl {
            s.push_str(&format!(" --dkl-config {}", p.display()));
        }
        if let Some(p) = &self.configs.pilco {
            s.push_str(&format!(" --pilco-config {}", p.display()));
        }
        s
    }

    /// The output root as the report names it: relative to the workspace
    /// root when it lies inside it (the default `target/experiments`), else
    /// the `--out` value as given, so that no report holds the absolute
    /// path of the machine that made it.
    pub fn shown_out_root(&self) -> PathBuf {
        self.out_root
            .strip_prefix(&self.root)
            .map(Path::to_path_buf)
            .unwrap_or_else(|_| self.out_root.clone())
    }
}

/// Config files replacing the shipped `configs/mountain_car_{dkl,pilco}.toml`
/// (`--dkl-config`, `--pilco-config`).
#[derive(Debug, Clone, Default)]
pub struct Configs {
    /// DKL-PILCO's.
    pub dkl: Option<PathBuf>,
    /// PILCO's.
    pub pilco: Option<PathBuf>,
}

/// The default number of seeds (10 as the thesis, 2 in quick mode).
pub fn default_seeds(quick: bool) -> usize {
    if quick { 2 } else { 10 }
}

/// An experiment: id, and the function that runs it.
type Run = fn(&Ctx, &OutDir) -> Result<Section>;

/// Every experiment, in report order.
pub const EXPERIMENTS: &[(&str, Run)] = &[
    ("ut-vs-mc", ut_vs_mc::run),
    ("mc-efficiency", mc_efficiency::run),
    ("mc-reward", mc_reward::run),
    ("mc-robust-init", mc_robust_init::run),
    ("mc-robust-noise", mc_robust_noise::run),
    ("mc-policy-maps", mc_policy_maps::run),
    ("mc-baselines", mc_baselines::run),
    ("mc-prediction", mc_prediction::run),
    ("condition", condition::run),
    ("swimmer-prediction", swimmer_prediction::run),
    ("swimmer-policy", swimmer_policy::run),
    ("loss-curves", loss_curves::run),
    ("complexity", complexity::run),
];

/// Runs one experiment, timing it and writing its `section.md`.
pub fn run_one(ctx: &Ctx, id: &str) -> Result<Section> {
    let (_, run) = EXPERIMENTS
        .iter()
        .find(|(name, _)| *name == id)
        .with_context(|| format!("unknown experiment `{id}`; known: {}, all", ids().join(", ")))?;
    let out = OutDir::create(ctx.out_root.join(id))?;
    eprintln!("== reproduce {id}");
    let t0 = Instant::now();
    ctx.reused.lock().expect("reuse log").clear();
    let mut section = run(ctx, &out).with_context(|| format!("experiment {id} failed"))?;
    section.seconds = t0.elapsed().as_secs_f64();
    let reused = ctx.reused.lock().expect("reuse log").clone();
    if !reused.is_empty() {
        section.body.push_str(&format!(
            "\n(This section reused {} learning runs of an earlier invocation with the identical \
             config, from `{}/_runs/`; they took {:.0} s of wall time when made, not included \
             above. `--fresh` repeats them.)\n",
            reused.len(),
            ctx.shown_out_root().display(),
            reused.iter().sum::<f64>()
        ));
    }
    section.command = ctx.command(id);
    write(&out.path("section.md"), &section.markdown("."))?;
    eprintln!("   {id} done in {:.1} s", section.seconds);
    Ok(section)
}

/// The ids, in order.
pub fn ids() -> Vec<&'static str> {
    EXPERIMENTS.iter().map(|(id, _)| *id).collect()
}

/// Runs every experiment; without `--quick` assembles `docs/experiments.md`.
pub fn run_all(ctx: &Ctx) -> Result<()> {
    let t0 = Instant::now();
    let mut sections = Vec::new();
    for id in ids() {
        sections.push(run_one(ctx, id)?);
    }
    let total = t0.elapsed().as_secs_f64();
    eprintln!("== all experiments done in {total:.1} s");
    let report = assemble(ctx, &sections, total);
    write(
        &ctx.out_root.join("experiments.md"),
        &report.replace("experiments/", ""),
    )?;
    if !ctx.quick {
        let docs = ctx.root.join("docs");
        for s in &sections {
            let dir = docs.join("experiments").join(&s.id);
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            for f in &s.figures {
                let from = ctx.out_root.join(&s.id).join(f);
                std::fs::copy(&from, dir.join(f))
                    .with_context(|| format!("copying {} to {}", from.display(), dir.display()))?;
            }
        }
        write(&docs.join("experiments.md"), &report)?;
        eprintln!("wrote {}", docs.join("experiments.md").display());
    }
    Ok(())
}

/// The whole report.
fn assemble(ctx: &Ctx, sections: &[Section], total: f64) -> String {
    let mut s = String::new();
    s.push_str("# The thesis's experiments, reproduced\n\n");
    s.push_str(
        "Every number on this page was produced by `cargo xtask reproduce all` (the code in \
         `xtask/src/experiments/`, one module per experiment) on this project's shared 2-core \
         machine; regenerating the page reproduces them up to seed-level noise (wall times vary \
         with the machine's load). The thesis's numbers are quoted as reference values and \
         labelled as such. Each section gives its command, its wall time and, for every thesis \
         table or figure, our number beside the thesis's with a sentence on each difference.\n\n",
    );
    let (n_runs, run_seconds) = {
        let cache = ctx.cache.lock().expect("run cache");
        (cache.len(), cache.values().map(|r| r.seconds).sum::<f64>())
    };
    s.push_str(&format!(
        "Settings: {} seeds per learning experiment{}; total wall time of this invocation {:.0} s. \
         The {n_runs} mountain-car learning runs it uses (DKL-PILCO and PILCO, from two start \
         ranges, one per seed; `configs/mountain_car_dkl.toml` and `configs/mountain_car_pilco.toml`) \
         took {:.0} s of wall time in all, two at a time (a section that reused them from \
         `target/experiments/_runs/` says so; the cache is keyed by the config only, so after a change \
         to the library crates `--fresh` repeats them).\n\n",
        ctx.seeds,
        if ctx.quick { ", quick (reduced) sizes" } else { "" },
        total,
        run_seconds
    ));
    s.push_str("| id | thesis | wall time (s) |\n| --- | --- | --- |\n");
    for sec in sections {
        s.push_str(&format!(
            "| [{}](#{}) | {} | {:.1} |\n",
            sec.id,
            anchor(sec),
            sec.thesis,
            sec.seconds
        ));
    }
    s.push('\n');
    for sec in sections {
        s.push_str(&sec.markdown(&format!("experiments/{}", sec.id)));
        s.push('\n');
    }
    s
}

/// The GitHub-style anchor of a section heading.
fn anchor(sec: &Section) -> String {
    format!("{} ({})", sec.title, sec.id)
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            'a'..='z' | '0'..='9' | '-' | '_' => Some(c),
            ' ' => Some('-'),
            _ => None,
        })
        .collect()
}

/// Entry point of `cargo xtask reproduce`.
pub fn reproduce(
    id: &str,
    quick: bool,
    fresh: bool,
    seeds: Option<usize>,
    out: Option<PathBuf>,
    configs: Configs,
) -> Result<()> {
    let root = workspace_root();
    let ctx = Ctx {
        quick,
        seeds: seeds.unwrap_or_else(|| default_seeds(quick)),
        out_root: out.unwrap_or_else(|| root.join("target").join("experiments")),
        root,
        // Quick runs (CI) never reuse earlier runs: the cache is keyed by
        // the config only, not by the library code that ran it.
        fresh: fresh || quick,
        reused: Mutex::new(Vec::new()),
        configs,
        cache: Mutex::new(HashMap::new()),
    };
    if ctx.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    std::fs::create_dir_all(&ctx.out_root).with_context(|| format!("creating {}", ctx.out_root.display()))?;
    if id == "all" {
        run_all(&ctx)
    } else {
        run_one(&ctx, id).map(|_| ())
    }
}

/// The workspace root: the current directory when it holds `xtask/`
/// (`cargo xtask` runs from the root), else the parent of this crate's
/// manifest directory.
pub fn workspace_root() -> PathBuf {
    if let Ok(cwd) = std::env::current_dir()
        && cwd.join("xtask").join("Cargo.toml").exists()
    {
        return cwd;
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ctx(configs: Configs) -> Ctx {
        Ctx {
            quick: false,
            seeds: 10,
            out_root: PathBuf::from("target/experiments"),
            root: workspace_root(),
            fresh: false,
            reused: Mutex::new(Vec::new()),
            configs,
            cache: Mutex::new(HashMap::new()),
        }
    }

    #[test]
    fn the_report_names_the_output_root_relative_to_the_workspace() {
        let mut c = ctx(Configs::default());
        c.out_root = c.root.join("target").join("experiments");
        assert_eq!(c.shown_out_root(), PathBuf::from("target/experiments"));
        c.out_root = PathBuf::from("elsewhere/exp");
        assert_eq!(c.shown_out_root(), PathBuf::from("elsewhere/exp"));
    }

    #[test]
    fn a_given_config_replaces_the_shipped_one_and_is_in_the_command() {
        let shipped = runs::base_config(&ctx(Configs::default()), runs::Method::Dkl).expect("shipped config");
        let path = std::env::temp_dir().join(format!("xtask-variant-{}.toml", std::process::id()));
        std::fs::write(&path, "seed = 7\n").expect("write the variant");
        let c = ctx(Configs {
            dkl: Some(path.clone()),
            pilco: None,
        });
        let variant = runs::base_config(&c, runs::Method::Dkl).expect("variant config");
        assert_eq!(variant.seed, 7);
        assert_ne!(variant, shipped);
        assert!(
            c.command("mc-reward")
                .ends_with(&format!("--dkl-config {}", path.display()))
        );
        std::fs::remove_file(&path).expect("remove the variant");
        let err = runs::base_config(&c, runs::Method::Dkl).expect_err("missing file");
        assert!(
            err.contains(&path.display().to_string()) && err.contains("does not exist"),
            "{err}"
        );
    }
}
