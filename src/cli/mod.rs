//! The `meshdeploy` command line: thin adapters over [`meshdeploy_engine`].
//!
//! Exit status: 0 success, 1 a failure while computing or writing, 2 bad input (the
//! message names the file and the field), 4 `plan` found no motion that meets the limits
//! (its report says why).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

pub mod keys;
pub mod net;
pub mod plan;
pub mod plot;
pub mod progress;
pub mod run;
pub mod serve;
pub mod study;
pub mod study_plot;
pub mod study_remote;
pub mod submit;
pub mod svg;
pub mod worker;

/// Deployment dynamics of mesh reflector antennas.
#[derive(Debug, Parser)]
#[command(name = "meshdeploy", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run one analysis from a JSON job file.
    Run(run::RunArgs),
    /// Plan a job's `plan` motion: the report, the motion (`--out`), the phase plane
    /// (`--plot`).
    Plan(plan::PlanArgs),
    /// Run a design study: every point of a base job's axes, ranked, as a table.
    Study(study::StudyArgs),
    /// Serve the analysis over REST and gRPC on a persisted job queue.
    Serve(Box<serve::ServeArgs>),
    /// Submit job files to a running server and collect their results.
    Submit(submit::SubmitArgs),
    /// List, inspect or cancel jobs on a running server.
    Jobs(submit::JobsArgs),
    /// Cable nets: generate, form-find, import from tables.
    #[command(subcommand)]
    Net(net::NetCommand),
    /// Solve a job's cable net at given angles and print the states as JSON.
    Equilibrium(net::EquilibriumArgs),
    /// API keys of a server's store: create (prints the token once), list, revoke.
    Keys(keys::KeysArgs),
    /// A worker process of `meshdeploy serve` (started by the server).
    #[command(hide = true)]
    Worker(worker::WorkerArgs),
}

/// A failure of a command, with the exit status it maps to.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Bad input (exit 2).
    #[error("{0}")]
    Input(String),
    /// A failure while computing or writing (exit 1).
    #[error("{0}")]
    Failure(String),
    /// A plan with no motion that meets its limits (exit 4).
    #[error("no motion meets the limits: {0}")]
    NoMotion(String),
}

impl CliError {
    fn exit_code(&self) -> ExitCode {
        match self {
            Self::Input(_) => ExitCode::from(2),
            Self::Failure(_) => ExitCode::from(1),
            Self::NoMotion(_) => ExitCode::from(4),
        }
    }
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Serve(_)) {
        log_to_stderr();
    }
    let result = match cli.command {
        Command::Run(args) => run::run(&args),
        Command::Plan(args) => plan::plan(&args),
        Command::Study(args) => study::study(&args),
        Command::Serve(args) => return serve::run(&args),
        Command::Worker(args) => return worker::run(&args),
        Command::Submit(args) => return submit::submit(&args),
        Command::Jobs(args) => return submit::jobs(&args),
        Command::Net(cmd) => net::run(&cmd),
        Command::Equilibrium(args) => net::equilibrium(&args),
        Command::Keys(args) => keys::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            e.exit_code()
        }
    }
}

/// The computing commands log to stderr only when `RUST_LOG` asks (e.g.
/// `RUST_LOG=meshdeploy_model::net=debug` for the net continuation's angles, rejected
/// steps and interior-point runs); otherwise stderr carries the progress and errors alone.
/// (`serve` sets up its own log, `info` by default.)
fn log_to_stderr() {
    let Ok(filter) = tracing_subscriber::EnvFilter::try_from_default_env() else {
        return;
    };
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .with_env_filter(filter)
        .try_init();
}

/// Writes `bytes` to `out` atomically ([`write_atomically`]), or to stdout without one.
pub fn emit(out: Option<&std::path::Path>, bytes: &[u8]) -> Result<(), CliError> {
    match out {
        Some(p) => write_atomically(p, bytes),
        None => {
            use std::io::Write;
            std::io::stdout()
                .write_all(bytes)
                .map_err(|e| CliError::Failure(format!("stdout: {e}")))
        }
    }
}

/// Writes `bytes` to `path` atomically (a temporary file in the same folder, then a
/// rename), so that a failure never leaves a half-written result.
pub fn write_atomically(path: &std::path::Path, bytes: &[u8]) -> Result<(), CliError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| CliError::Input(format!("{}: not a file path", path.display())))?;
    let tmp = dir.join(format!(
        ".{}.{}.tmp",
        name.to_string_lossy(),
        std::process::id()
    ));
    let fail = |e: std::io::Error| CliError::Failure(format!("{}: {e}", path.display()));
    std::fs::write(&tmp, bytes).map_err(fail)?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        fail(e)
    })
}
