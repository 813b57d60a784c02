//! `momad train`: resolve the config, prepare the data and the shard plan, launch and supervise
//! the workers.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use momad_synth::SynthProgress;
use momad_worker::plan::ShardPlan;

use super::CliError;
use crate::config::{self, ResolvedConfig};
use crate::coordinator::{self, TrainOptions, TrainOutcome};
use crate::run_dir::RunDir;
use crate::run_inputs;

/// How `momad train` starts its workers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Launcher {
    /// Every worker on this machine (the default).
    #[default]
    Local,
    /// One agent per host under `mpirun -np HOSTS` or `srun --ntasks-per-node=1`, each starting
    /// `train.world_size / HOSTS` workers (build feature `mpi`; `docs/multi_host.md`).
    Mpi,
}

/// Arguments of `momad train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Experiment config (TOML).
    #[arg(long, required_unless_present = "resume")]
    pub config: Option<PathBuf>,
    /// Worker processes (overrides train.world_size).
    #[arg(long)]
    pub world_size: Option<usize>,
    /// Run directory (default: runs/<config name>).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Override a config key, e.g. --set train.steps=20 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Continue the run in this directory from its newest checkpoint.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = ["config", "run_dir"])]
    pub resume: Option<PathBuf>,
    /// Print a line every few seconds instead of a progress bar.
    #[arg(long)]
    pub no_progress: bool,
    /// Stop with a checkpoint after this many steps (continue later with --resume); the
    /// learning-rate schedule still spans train.steps.
    #[arg(long, value_name = "STEPS")]
    pub stop_after: Option<u64>,
    /// How the workers are started: `local` (this machine) or `mpi` (one agent per host under
    /// mpirun/srun; train.world_size counts the workers of every host).
    #[arg(long, value_enum, default_value_t = Launcher::Local)]
    pub launcher: Launcher,
}

/// Resolves the config of a new or resumed run and its directory.
pub(crate) fn resolve(args: &TrainArgs) -> Result<(ResolvedConfig, PathBuf), CliError> {
    let mut sets = args.sets.clone();
    if let Some(n) = args.world_size {
        sets.push(format!("train.world_size={n}"));
    }
    if let Some(dir) = &args.resume {
        let run = RunDir::new(dir);
        let text = std::fs::read_to_string(run.config()).with_context(|| {
            format!(
                "--resume {}: no config.toml there (is it a run directory?)",
                dir.display()
            )
        })?;
        let resolved = config::load_run_str(&run.config().display().to_string(), &text, &sets)
            .map_err(|e| CliError::Usage(e.into()))?;
        return Ok((resolved, dir.clone()));
    }
    let cfg_path = args.config.clone().unwrap_or_default();
    let resolved = config::load(&cfg_path, &sets).map_err(|e| CliError::Usage(e.into()))?;
    let run_dir = args.run_dir.clone().unwrap_or_else(|| {
        let stem = cfg_path
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_else(|| "run".into());
        let parent = cfg_path
            .parent()
            .and_then(|p| p.file_name())
            .map(|s| s.to_string_lossy().to_string());
        PathBuf::from("runs").join(match parent {
            Some(p) if p != "configs" => format!("{p}-{stem}"),
            _ => stem,
        })
    });
    if RunDir::new(&run_dir).has_run() {
        return Err(CliError::Usage(anyhow::anyhow!(
            "run directory {} already holds a run; continue it with `momad train --resume {}` or start a new one with --run-dir",
            run_dir.display(),
            run_dir.display()
        )));
    }
    Ok((resolved, run_dir))
}

/// Writes the run directory's inputs ([`crate::run_inputs::prepare_run`]), with a progress bar
/// while the synthetic dataset is generated.
pub(crate) fn prepare_run(resolved: &ResolvedConfig, run_dir: &Path) -> anyhow::Result<ShardPlan> {
    let data = &resolved.config.data;
    let generating = run_inputs::needs_generation(data);
    if generating {
        eprintln!(
            "momad: {} is missing; generating the synthetic dataset there",
            data.root.display()
        );
    }
    let mut bar = generating.then(super::data::stage_bar);
    let plan = run_inputs::prepare_run(resolved, run_dir, &mut |p: SynthProgress| {
        if let Some(bar) = bar.as_mut() {
            bar(p.stage, p.done, p.total);
        }
    })?;
    if let Some(mut bar) = bar {
        bar("done", 0, 0);
    }
    Ok(plan)
}

/// Runs `momad train`.
pub fn run(args: TrainArgs) -> Result<(), CliError> {
    let (resolved, run_dir) = resolve(&args)?;
    let resume = args.resume.is_some();
    let outcome = match args.launcher {
        Launcher::Local => train_resolved(
            &resolved,
            &run_dir,
            resume,
            !args.no_progress,
            args.stop_after,
        )?,
        Launcher::Mpi => {
            let agent = train_mpi(
                &resolved,
                &run_dir,
                resume,
                !args.no_progress,
                args.stop_after,
            )?;
            if agent.host != 0 {
                return Ok(());
            }
            agent.outcome
        }
    };
    println!(
        "trained {} steps in {} ({} restarts, {} skipped); parameters {:016x}; checkpoint {}",
        outcome.steps,
        run_dir.display(),
        outcome.restarts,
        outcome.skipped_steps,
        outcome.params_hash,
        outcome
            .checkpoint
            .as_deref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "-".into())
    );
    Ok(())
}

#[cfg(feature = "mpi")]
use super::train_mpi::train_across_hosts as train_mpi;

/// Without the `mpi` feature: the error that says how to get it.
#[cfg(not(feature = "mpi"))]
fn train_mpi(
    _: &ResolvedConfig,
    _: &Path,
    _: bool,
    _: bool,
    _: Option<u64>,
) -> Result<AgentOutcome, CliError> {
    Err(CliError::Usage(anyhow::anyhow!(
        "--launcher mpi needs a momad built with the `mpi` feature: install OpenMPI \
         (scripts/install-mpi.sh) and build with `cargo build --release --features mpi`"
    )))
}

/// What one agent of `--launcher mpi` got: the outcome (the same on every host) and its host.
pub(crate) struct AgentOutcome {
    pub outcome: TrainOutcome,
    pub host: usize,
}

/// Prepares and trains (used by `train`, `pipeline` and `sweep`).
pub(crate) fn train_resolved(
    resolved: &ResolvedConfig,
    run_dir: &Path,
    resume: bool,
    progress: bool,
    stop_after: Option<u64>,
) -> Result<TrainOutcome, CliError> {
    let lock = coordinator::RunLock::acquire(&RunDir::new(run_dir))
        .map_err(|e| CliError::Failed(e.into()))?;
    prepare_run(resolved, run_dir)?;
    let exe = std::env::current_exe().context("cannot find the momad binary to start workers")?;
    let opts = TrainOptions {
        exe,
        run_dir: run_dir.to_path_buf(),
        resume,
        progress,
        stop_after,
        host: None,
    };
    coordinator::train(resolved, &opts, &lock).map_err(|e| CliError::Failed(e.into()))
}
