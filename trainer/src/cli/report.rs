//! `momad report …`: reports from evaluated runs.

use std::path::PathBuf;

use anyhow::Context as _;

use super::CliError;
use crate::report::{compare, load_run_config, write_report};
use crate::run_queue::read_eval_results;

/// `momad report …`.
#[derive(Debug, clap::Subcommand)]
pub enum ReportCommand {
    /// Rewrite `<run>/report.md` and `<run>/loss.png` from the stored evaluation results.
    Run {
        /// Run directory (evaluated with `momad eval`).
        run_dir: PathBuf,
    },
    /// Print the paper's tables with one row per run (label = directory name, or LABEL=DIR).
    Compare {
        /// Evaluated run directories, optionally as LABEL=DIR.
        #[arg(required = true, num_args = 1..)]
        runs: Vec<String>,
        /// Also write the comparison to this Markdown file.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

fn results_of(dir: &std::path::Path) -> Result<crate::eval::EvalResults, CliError> {
    read_eval_results(dir).ok_or_else(|| {
        CliError::Usage(anyhow::anyhow!(
            "{} has no readable eval/results.json; run `momad eval {}` first",
            dir.display(),
            dir.display()
        ))
    })
}

/// Runs `momad report …`.
pub fn run(cmd: ReportCommand) -> Result<(), CliError> {
    match cmd {
        ReportCommand::Run { run_dir } => {
            let results = results_of(&run_dir)?;
            let config = load_run_config(&run_dir).map_err(|e| CliError::Usage(e.into()))?;
            let path = write_report(&run_dir, &results, &config)
                .with_context(|| format!("cannot write the report of {}", run_dir.display()))?;
            println!("{}", path.display());
            Ok(())
        }
        ReportCommand::Compare { runs, out } => {
            let mut rows = Vec::with_capacity(runs.len());
            for r in &runs {
                let (label, dir) = match r.split_once('=') {
                    Some((l, d)) => (l.to_string(), PathBuf::from(d)),
                    None => {
                        let d = PathBuf::from(r);
                        let l = d
                            .file_name()
                            .map(|n| n.to_string_lossy().to_string())
                            .unwrap_or_else(|| r.clone());
                        (l, d)
                    }
                };
                rows.push((label, results_of(&dir)?));
            }
            let refs: Vec<(&str, &crate::eval::EvalResults)> =
                rows.iter().map(|(l, r)| (l.as_str(), r)).collect();
            let text = compare(&refs);
            if let Some(out) = &out {
                std::fs::write(out, &text)
                    .with_context(|| format!("cannot write {}", out.display()))?;
            }
            println!("{text}");
            Ok(())
        }
    }
}
