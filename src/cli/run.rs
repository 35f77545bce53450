//! `meshdeploy run JOB.json`: one analysis, JSON or CSV out, an optional SVG or PNG plot.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use super::{CliError, progress::Reporter, write_atomically};
use meshdeploy_engine::spec::ElasticSpec;
use meshdeploy_engine::{self as engine, PreparedJob, RunContext, RunOutput};

/// Output format of `run`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// `{"summary": {...}, "series": {"t": [...], ...}}`.
    Json,
    /// The series, with a header of the series names and their units (`t [s]`).
    Csv,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// The job file (JSON).
    pub job: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Json)]
    pub format: Format,
    /// Write the result here instead of stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also draw the driving force and the energies, against time and against the angle,
    /// into this file: SVG or PNG by its extension (`.svg`, `.png`).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// No progress on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Reads a job file and inlines its net file, if it names one (read relative to the job
/// file, after the job's other values are checked). Errors name the file and the field.
fn read_job(path: &std::path::Path) -> Result<engine::JobSpec, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::Input(format!("{}: cannot read: {e}", path.display())))?;
    let mut job = engine::JobSpec::from_json(&text).map_err(|e| bad_job(path, e))?;
    let names_a_file = matches!(&job.elastic, ElasticSpec::CableNet(net) if net.file.is_some());
    if names_a_file {
        job.validate().map_err(|e| bad_job(path, e))?;
        let base = path.parent().unwrap_or(std::path::Path::new("."));
        job.resolve_files(base).map_err(|e| bad_job(path, e))?;
    }
    Ok(job)
}

fn bad_job(path: &std::path::Path, e: engine::JobError) -> CliError {
    if e.path.is_empty() {
        CliError::Input(format!("{}: {}", path.display(), e.message))
    } else {
        CliError::Input(format!("{}: {e}", path.display()))
    }
}

/// Reads and validates a job file; errors name the file and the field.
pub fn load_job(path: &std::path::Path) -> Result<engine::JobSpec, CliError> {
    let job = read_job(path)?;
    job.validate().map_err(|e| bad_job(path, e))?;
    Ok(job)
}

/// Reads and prepares a job file, ready to run (its net generated once, if generated).
pub fn prepare_job(path: &std::path::Path) -> Result<PreparedJob, CliError> {
    PreparedJob::new(read_job(path)?).map_err(|e| bad_job(path, e))
}

/// Runs a job with progress on stderr.
pub fn compute(job: &PreparedJob, quiet: bool) -> Result<RunOutput, CliError> {
    let reporter = Reporter::new(quiet);
    let report = |p| reporter.report(p);
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let ctx = RunContext {
        progress: &report,
        cancel: &cancel,
    };
    let out = job.run(&ctx).map_err(|e| match e {
        engine::EngineError::Invalid(e) => CliError::Input(e.to_string()),
        other => CliError::Failure(other.to_string()),
    });
    reporter.finish();
    out
}

pub fn run(args: &RunArgs) -> Result<(), CliError> {
    let plot_format = args
        .plot
        .as_deref()
        .map(super::plot::Format::of)
        .transpose()
        .map_err(CliError::Input)?;
    let job = prepare_job(&args.job)?;
    let out = compute(&job, args.quiet)?;
    let bytes = match args.format {
        Format::Json => {
            let mut b = serde_json::to_vec(&out)
                .map_err(|e| CliError::Failure(format!("serialising the result: {e}")))?;
            b.push(b'\n');
            b
        }
        Format::Csv => {
            let mut b = Vec::new();
            out.series
                .write_csv_with_units(&mut b)
                .map_err(|e| CliError::Failure(format!("writing CSV: {e}")))?;
            b
        }
    };
    // The plot first: a failing plot leaves no result behind either.
    if let (Some(p), Some(format)) = (&args.plot, plot_format) {
        let stem = args.job.file_stem().unwrap_or_default().to_string_lossy();
        let bytes = super::plot::plot(&out, &stem, format).map_err(CliError::Failure)?;
        write_atomically(p, &bytes)?;
    }
    super::emit(args.out.as_deref(), &bytes)
}
