//! The `momad` command line: argument definitions and dispatch. Errors are printed once, at the
//! top, as `momad: {err:#}`; exit codes are 0 (ok), 1 (the run failed), 2 (usage or config error),
//! 130 / 143 (training stopped by SIGINT / SIGTERM after writing its stop checkpoint).

mod bench;
mod bench_hosts;
mod cli_executor;
mod data;
mod eval;
mod pipeline;
mod report;
mod sweep;
mod train;
#[cfg(feature = "mpi")]
mod train_mpi;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Train and evaluate MomAD-style end-to-end driving planners with data-parallel worker processes.
#[derive(Debug, Parser)]
#[command(
    name = "momad",
    version,
    about = "Train and evaluate MomAD-style end-to-end driving planners with data-parallel worker processes",
    propagate_version = true
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Datasets: generate the synthetic world, inspect, validate, split, pack, k-means anchors.
    #[command(subcommand)]
    Data(data::DataCommand),
    /// Train with data-parallel worker processes (stage 1 or 2, from the config).
    Train(train::TrainArgs),
    /// Evaluate a trained run on the validation and Turning splits; writes the report.
    Eval(eval::EvalArgs),
    /// Stage 1, then stage-2 runs from it, each evaluated, and a comparison (resumable).
    Pipeline(pipeline::PipelineArgs),
    /// Run every point of a sweep file (resumable) and summarise it.
    Sweep(sweep::SweepArgs),
    /// Reports: compare evaluated runs side by side.
    #[command(subcommand)]
    Report(report::ReportCommand),
    /// Benchmarks (loader, model, all-reduce, training step).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Model presets: module tree and parameter counts.
    #[command(subcommand)]
    Model(ModelCommand),
    /// A worker process (started by `momad train`; not for direct use).
    #[command(hide = true)]
    Worker {
        /// Run directory.
        #[arg(long)]
        run_dir: std::path::PathBuf,
        /// Rank (global).
        #[arg(long)]
        rank: usize,
        /// Workers in the job (on every host).
        #[arg(long)]
        world_size: usize,
        /// iceoryx2 job id of this host's workers.
        #[arg(long)]
        job_id: String,
        /// Hosts of the job (`momad train --launcher mpi`).
        #[arg(long, default_value_t = 1)]
        hosts: usize,
        /// This worker's host.
        #[arg(long, default_value_t = 0)]
        host: usize,
        /// Resume from the newest checkpoint.
        #[arg(long)]
        resume: bool,
        /// Stop after this many steps (with a checkpoint).
        #[arg(long)]
        stop_after: Option<u64>,
        /// Run an evaluation plan (`<run>/eval/plan.json`) instead of training.
        #[arg(long)]
        eval: Option<std::path::PathBuf>,
    },
}

/// `momad model …`.
#[derive(Debug, Subcommand)]
enum ModelCommand {
    /// Print the module tree with parameter counts.
    Info {
        /// `tiny` or `paper`.
        #[arg(long, default_value = "tiny")]
        preset: String,
    },
}

/// The `[model]` numbers of a named preset (`tiny`, `paper`).
pub(crate) fn model_preset(name: &str) -> Result<momad_model::ModelConfig, CliError> {
    match name {
        "tiny" => Ok(momad_model::ModelConfig::preset(momad_model::Preset::Tiny)),
        "paper" => Ok(momad_model::ModelConfig::preset(momad_model::Preset::Paper)),
        other => Err(CliError::Usage(anyhow::anyhow!(
            "unknown preset `{other}`; allowed: tiny, paper"
        ))),
    }
}

/// Options shared by the commands that run several trainings (`pipeline`, `sweep`).
#[derive(Debug, clap::Args)]
pub(crate) struct MultiRunArgs {
    /// The pipeline or sweep file (e.g. configs/synth-tiny/quickstart.toml); `--config FILE` is
    /// the same.
    #[arg(
        value_name = "FILE",
        required_unless_present = "config",
        conflicts_with = "config"
    )]
    file: Option<std::path::PathBuf>,
    /// The pipeline or sweep file, as `momad train --config` takes its config.
    #[arg(long, value_name = "FILE")]
    config: Option<std::path::PathBuf>,
    /// Root folder of the runs (default: runs/<name in the file>).
    #[arg(long)]
    pub root: Option<std::path::PathBuf>,
    /// Override a config key in every run, applied last, e.g. --set train.steps=20 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Worker processes of every run (overrides train.world_size).
    #[arg(long)]
    pub world_size: Option<usize>,
    /// Print a line every few seconds instead of progress bars.
    #[arg(long)]
    pub no_progress: bool,
}

impl MultiRunArgs {
    /// The pipeline or sweep file, given as `FILE` or `--config FILE`.
    pub fn file(&self) -> &std::path::Path {
        self.file
            .as_deref()
            .or(self.config.as_deref())
            .unwrap_or(std::path::Path::new(""))
    }

    /// The `--set` overrides, `--world-size` last.
    pub fn all_sets(&self) -> Vec<String> {
        let mut sets = self.sets.clone();
        if let Some(n) = self.world_size {
            sets.push(format!("train.world_size={n}"));
        }
        sets
    }
}

/// An error with the exit code it maps to.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Bad usage, config key or value (exit code 2).
    #[error("{0:#}")]
    Usage(anyhow::Error),
    /// The requested work failed (exit code 1).
    #[error("{0:#}")]
    Failed(anyhow::Error),
}

impl From<anyhow::Error> for CliError {
    fn from(e: anyhow::Error) -> Self {
        CliError::Failed(e)
    }
}

/// Parses the process arguments, runs the command and maps the outcome to an exit code.
pub fn main() -> ExitCode {
    let argv: Vec<String> = std::env::args().collect();
    if argv.get(1).map(String::as_str) == Some(momad_worker::collective::bench::RANK_SUBCOMMAND) {
        // A rank of `momad bench allreduce` (hidden; started by the benchmark itself).
        return momad_worker::collective::bench::bench_rank_main(&argv[2..]);
    }
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    init_logging();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(CliError::Usage(e)) => {
            eprintln!("momad: {e:#}");
            ExitCode::from(2)
        }
        Err(CliError::Failed(e)) => {
            eprintln!("momad: {e:#}");
            // A run stopped by SIGINT / SIGTERM (with its stop checkpoint) exits 130 / 143.
            let code = e
                .chain()
                .find_map(|c| c.downcast_ref::<crate::coordinator::TrainError>())
                .map_or(1, crate::coordinator::TrainError::exit_code);
            ExitCode::from(code)
        }
    }
}

fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Data(cmd) => data::run(cmd),
        Command::Train(args) => train::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Pipeline(args) => pipeline::run(args),
        Command::Sweep(args) => sweep::run(args),
        Command::Report(cmd) => report::run(cmd),
        Command::Bench(cmd) => bench::run(cmd),
        Command::Model(ModelCommand::Info { preset }) => {
            let cfg = model_preset(&preset)?;
            println!("{}", momad_model::describe(&cfg));
            Ok(())
        }
        Command::Worker {
            run_dir,
            rank,
            world_size,
            job_id,
            hosts,
            host,
            resume,
            stop_after,
            eval,
        } => {
            let args = momad_worker::process::WorkerArgs {
                run_dir,
                rank,
                world_size,
                job_id,
                hosts,
                host,
                resume,
                stop_after,
            };
            let code = match eval {
                Some(plan) => momad_worker::eval_worker::main_eval(&args, &plan),
                None => momad_worker::process::main(&args),
            };
            if code == std::process::ExitCode::SUCCESS {
                Ok(())
            } else {
                std::process::exit(if code == std::process::ExitCode::from(3) {
                    3
                } else {
                    1
                });
            }
        }
    }
}

fn init_logging() {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_env("MOMAD_LOG").unwrap_or_else(|_| EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        // worker logs go to files: colour codes only on a terminal
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr)
        // A log that cannot be written (a worker's log on a full disk) must not turn into a
        // panic from reporting that failure on the same stderr: the error that matters travels
        // to the coordinator on the control plane.
        .log_internal_errors(false)
        .try_init();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file_of(args: &[&str]) -> Result<std::path::PathBuf, String> {
        let cli = Cli::try_parse_from(args).map_err(|e| e.kind().to_string())?;
        match cli.command {
            Command::Pipeline(a) => Ok(a.runs.file().to_path_buf()),
            Command::Sweep(a) => Ok(a.runs.file().to_path_buf()),
            other => Err(format!("{other:?}")),
        }
    }

    #[test]
    fn pipeline_and_sweep_take_their_file_both_ways() {
        for cmd in ["pipeline", "sweep"] {
            for form in [vec![cmd, "f.toml"], vec![cmd, "--config", "f.toml"]] {
                let args: Vec<&str> = std::iter::once("momad").chain(form.clone()).collect();
                assert_eq!(
                    file_of(&args).as_deref(),
                    Ok(std::path::Path::new("f.toml")),
                    "{form:?}"
                );
            }
            assert!(file_of(&["momad", cmd]).is_err(), "{cmd} without a file");
            assert!(
                file_of(&["momad", cmd, "a.toml", "--config", "b.toml"]).is_err(),
                "{cmd} with two files"
            );
        }
    }
}
