//! `momad data …`: dataset commands.

use std::path::PathBuf;

use clap::Subcommand;

use super::CliError;

/// Dataset subcommands.
#[derive(Debug, Subcommand)]
pub enum DataCommand {
    /// Write the synthetic nuScenes world (nuScenes v1.0 layout) into a folder.
    Synth {
        /// Output folder (created; refuses to overwrite a folder it did not create).
        #[arg(long)]
        out: PathBuf,
    },
}

/// Runs a dataset subcommand.
pub fn run(cmd: DataCommand) -> Result<(), CliError> {
    match cmd {
        DataCommand::Synth { out } => Err(CliError::Failed(anyhow::anyhow!(
            "data synth is being implemented; cannot write {}",
            out.display()
        ))),
    }
}
