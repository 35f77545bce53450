//! The `meshdeploy` command line.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Deployment dynamics of mesh reflector antennas.
#[derive(Debug, Parser)]
#[command(name = "meshdeploy", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {}

pub fn main() -> ExitCode {
    let _cli = Cli::parse();
    ExitCode::SUCCESS
}
