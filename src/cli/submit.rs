//! `meshdeploy submit` (batch submission to a running server, REST by default or gRPC)
//! and `meshdeploy jobs list|get|cancel`.
//!
//! For scripts: results go to `OUT/NAME.json` (`{"summary": ..., "series": ...}`, as
//! `meshdeploy run --format json`) or `OUT/NAME.csv` (the series), `NAME` being the job
//! file's stem; stdout gets one JSON line per job (`file`, `id`, `hash`, `status`,
//! `cached`, `output`, `error`) unless `--quiet`; progress bars go to stderr when it is a
//! terminal. Exit status: 0 when every job succeeded; 1 when any job was rejected,
//! failed or was cancelled (each named on stderr); 2 for a bad command line or an
//! unreadable job file or `--ca-cert`; 3 when the server cannot be reached (or its
//! `https://` certificate is not trusted) or answers nonsense. Both commands talk to the
//! server through [`meshdeploy_service::client`].

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::{Args, Subcommand, ValueEnum};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde_json::{Value, json};

use meshdeploy_service::api::grpc::{pb, phase_name, status_name};
use meshdeploy_service::client::{
    ClientError, GrpcClient, Job, ListQuery, RestClient, SeriesBuilder, SeriesFormat,
};
use meshdeploy_service::store::JobStatus;
use meshdeploy_service::tls::CaCert;

/// Output format of `submit`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    Json,
    Csv,
}

/// Options of `meshdeploy submit`.
#[derive(Debug, Clone, Args)]
pub struct SubmitArgs {
    /// Server URL: the REST base URL, or with `--grpc` the gRPC one. Default
    /// `http://127.0.0.1:8080`, with `--grpc` `http://127.0.0.1:50051` (the ports
    /// `meshdeploy serve` listens on by default).
    #[arg(long, env = "MESHDEPLOY_SERVER")]
    pub server: Option<String>,
    /// Use gRPC (`Analyze`) instead of REST.
    #[arg(long)]
    pub grpc: bool,
    /// API key for a server that asks for one (`meshdeploy keys create`).
    #[arg(long, env = "MESHDEPLOY_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Certificates (PEM) an `https://` server's certificate is checked against in place
    /// of the system's roots: a self-signed server certificate or its CA.
    #[arg(long, env = "MESHDEPLOY_CA_CERT", value_name = "FILE")]
    pub ca_cert: Option<PathBuf>,
    /// Directory for the results (created if missing).
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value_t = Format::Json)]
    pub format: Format,
    /// No progress bars and no per-job lines on stdout; errors still go to stderr.
    #[arg(long, short)]
    pub quiet: bool,
    /// Job files (the JSON of `meshdeploy run`).
    #[arg(required = true)]
    pub jobs: Vec<PathBuf>,
}

/// The default REST and gRPC addresses of `meshdeploy serve`.
const DEFAULT_REST: &str = "http://127.0.0.1:8080";
const DEFAULT_GRPC: &str = "http://127.0.0.1:50051";

impl SubmitArgs {
    /// The server to submit to: `--server`, else the default of the transport.
    pub fn server_url(&self) -> &str {
        match (&self.server, self.grpc) {
            (Some(url), _) => url,
            (None, true) => DEFAULT_GRPC,
            (None, false) => DEFAULT_REST,
        }
    }
}

/// Options of `meshdeploy jobs`.
#[derive(Debug, Clone, Args)]
pub struct JobsArgs {
    /// REST base URL of the server.
    #[arg(long, env = "MESHDEPLOY_SERVER", default_value = DEFAULT_REST)]
    pub server: String,
    /// API key for a server that asks for one (`meshdeploy keys create`).
    #[arg(long, env = "MESHDEPLOY_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Certificates (PEM) an `https://` server's certificate is checked against in place
    /// of the system's roots: a self-signed server certificate or its CA.
    #[arg(long, env = "MESHDEPLOY_CA_CERT", value_name = "FILE")]
    pub ca_cert: Option<PathBuf>,
    #[command(subcommand)]
    pub action: JobsAction,
}

#[derive(Debug, Clone, Subcommand)]
pub enum JobsAction {
    /// One JSON line per job, newest first; the last line is `{"next_cursor": ...}` when
    /// more pages exist.
    List {
        /// queued, running, succeeded, failed or cancelled.
        #[arg(long)]
        status: Option<String>,
        #[arg(long, default_value_t = 100)]
        limit: u32,
        #[arg(long)]
        cursor: Option<String>,
    },
    /// The job as JSON.
    Get { id: String },
    /// Cancels the job; prints it as JSON.
    Cancel { id: String },
}

const EXIT_JOB_FAILED: u8 = 1;
const EXIT_USAGE: u8 = 2;
const EXIT_SERVER: u8 = 3;
/// Interval between two polls of one submitted job's state over REST, with one job.
const POLL: Duration = Duration::from_millis(100);
/// Longest interval between two polls of one job.
const POLL_MAX: Duration = Duration::from_secs(2);
/// How long one request waits in all for the server's 429 retry hints (a full queue, a
/// key over its quota) before the job counts as rejected.
const PATIENCE: Duration = Duration::from_secs(600);

/// The poll interval of each of `jobs` jobs followed at once: [`POLL`] per job up to
/// [`POLL_MAX`], so that following many jobs asks about ten states a second in all and
/// stays within a key's request rate.
fn poll_interval(jobs: usize) -> Duration {
    POLL.saturating_mul(u32::try_from(jobs.max(1)).unwrap_or(u32::MAX))
        .min(POLL_MAX)
}

/// A failure of the whole command, with its exit status.
struct Fatal(u8, String);

/// The certificates of `--ca-cert`, if given.
fn ca_cert(path: Option<&Path>) -> Result<Option<CaCert>, Fatal> {
    path.map(|p| CaCert::read(p).map_err(|e| Fatal(EXIT_USAGE, format!("--ca-cert: {e}"))))
        .transpose()
}

fn server_error(e: impl std::fmt::Display) -> Fatal {
    Fatal(EXIT_SERVER, format!("server: {e}"))
}

/// A failure of a request: with exit status 1 when the server refused it (its problem or
/// status says why), 3 when no usable answer came.
fn request_error(e: ClientError) -> Fatal {
    match e {
        ClientError::Problem(_) | ClientError::Grpc { .. } => Fatal(EXIT_JOB_FAILED, e.to_string()),
        other => server_error(other),
    }
}

/// One job of the batch and how it ended.
struct Outcome {
    file: PathBuf,
    id: Option<String>,
    hash: Option<String>,
    status: String,
    cached: bool,
    output: Option<PathBuf>,
    error: Option<String>,
}

impl Outcome {
    fn rejected(file: &Path, error: String) -> Self {
        Self {
            file: file.to_path_buf(),
            id: None,
            hash: None,
            status: "rejected".into(),
            cached: false,
            output: None,
            error: Some(error),
        }
    }
    fn line(&self) -> Value {
        json!({
            "file": self.file.display().to_string(),
            "id": self.id, "hash": self.hash, "status": self.status, "cached": self.cached,
            "output": self.output.as_ref().map(|p| p.display().to_string()),
            "error": self.error,
        })
    }
}

fn runtime() -> Result<tokio::runtime::Runtime, Fatal> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| Fatal(EXIT_SERVER, format!("cannot start the async runtime: {e}")))
}

fn finish(result: Result<ExitCode, Fatal>) -> ExitCode {
    match result {
        Ok(code) => code,
        Err(Fatal(code, message)) => {
            eprintln!("error: {message}");
            ExitCode::from(code)
        }
    }
}

/// Runs `meshdeploy submit`.
pub fn submit(args: &SubmitArgs) -> ExitCode {
    finish(runtime().and_then(|rt| rt.block_on(submit_all(args))))
}

/// Runs `meshdeploy jobs`.
pub fn jobs(args: &JobsArgs) -> ExitCode {
    finish(runtime().and_then(|rt| rt.block_on(jobs_command(args))))
}

fn style() -> ProgressStyle {
    ProgressStyle::with_template("{prefix:>20} [{bar:30}] {percent:>3}% {msg}")
        .map(|s| s.progress_chars("=> "))
        .unwrap_or_else(|_| ProgressStyle::default_bar())
}

async fn submit_all(args: &SubmitArgs) -> Result<ExitCode, Fatal> {
    let mut texts = Vec::new();
    for file in &args.jobs {
        let text = std::fs::read_to_string(file)
            .map_err(|e| Fatal(EXIT_USAGE, format!("{}: {e}", file.display())))?;
        texts.push(text);
    }
    std::fs::create_dir_all(&args.out)
        .map_err(|e| Fatal(EXIT_USAGE, format!("{}: {e}", args.out.display())))?;
    // A result written over its own job file would lose the job.
    for file in &args.jobs {
        let output = output_path(args, file);
        if let (Ok(a), Ok(b)) = (output.canonicalize(), file.canonicalize())
            && a == b
        {
            return Err(Fatal(
                EXIT_USAGE,
                format!(
                    "--out: the result of {} would overwrite the job file itself; write the \
                     results to another directory",
                    file.display()
                ),
            ));
        }
    }
    let bars = MultiProgress::with_draw_target(if args.quiet {
        ProgressDrawTarget::hidden()
    } else {
        ProgressDrawTarget::stderr()
    });
    let ca = ca_cert(args.ca_cert.as_deref())?;
    let mut tasks = Vec::new();
    for (file, text) in args.jobs.iter().zip(texts) {
        let bar = bars.add(ProgressBar::new(1000));
        bar.set_style(style());
        bar.set_prefix(stem(file));
        let file = file.clone();
        let args = args.clone();
        let ca = ca.clone();
        tasks.push(tokio::spawn(async move {
            let outcome = if args.grpc {
                run_grpc(&args, ca.as_ref(), &file, text, &bar).await
            } else {
                run_rest(&args, ca.as_ref(), &file, text, &bar).await
            };
            match &outcome {
                Ok(o) => bar.finish_with_message(o.status.clone()),
                Err(_) => bar.abandon_with_message("error"),
            }
            outcome
        }));
    }
    let mut failed = Vec::new();
    for task in tasks {
        let outcome = task
            .await
            .map_err(|e| Fatal(EXIT_SERVER, format!("a submission task died: {e}")))??;
        if !args.quiet {
            println!("{}", outcome.line());
        }
        if outcome.status != "succeeded" {
            eprintln!(
                "{}: {}{}",
                outcome.file.display(),
                outcome.status,
                outcome
                    .error
                    .as_deref()
                    .map(|e| format!(": {e}"))
                    .unwrap_or_default()
            );
            failed.push(outcome.file.display().to_string());
        }
    }
    if failed.is_empty() {
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!(
            "{} of {} jobs did not succeed: {}",
            failed.len(),
            args.jobs.len(),
            failed.join(", ")
        );
        Ok(ExitCode::from(EXIT_JOB_FAILED))
    }
}

fn stem(file: &Path) -> String {
    file.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "job".into())
}

fn output_path(args: &SubmitArgs, file: &Path) -> PathBuf {
    let ext = match args.format {
        Format::Json => "json",
        Format::Csv => "csv",
    };
    args.out.join(format!("{}.{ext}", stem(file)))
}

fn write_output(path: &Path, bytes: &[u8]) -> Result<(), Fatal> {
    super::write_atomically(path, bytes).map_err(|e| Fatal(EXIT_USAGE, e.to_string()))
}

fn show_progress(bar: &ProgressBar, status: &str, phase: Option<&str>, fraction: f64) {
    bar.set_position((fraction.clamp(0.0, 1.0) * 1000.0).round() as u64);
    bar.set_message(match phase {
        Some(p) => format!("{status} ({p})"),
        None => status.to_string(),
    });
}

async fn run_rest(
    args: &SubmitArgs,
    ca: Option<&CaCert>,
    file: &Path,
    text: String,
    bar: &ProgressBar,
) -> Result<Outcome, Fatal> {
    let mut client = RestClient::connect_with(args.server_url(), ca)
        .map_err(|e| Fatal(EXIT_USAGE, e.to_string()))?
        .with_poll_interval(poll_interval(args.jobs.len()))
        .with_patience(PATIENCE);
    if let Some(token) = &args.token {
        client = client.with_token(token);
    }
    let submitted = match client.submit(&text).await {
        Ok(job) => job,
        Err(ClientError::Problem(p)) => {
            return Ok(Outcome::rejected(file, ClientError::Problem(p).to_string()));
        }
        Err(e) => return Err(server_error(e)),
    };
    let show = |job: &Job| {
        show_progress(
            bar,
            job.status.as_str(),
            job.progress.phase.as_deref(),
            job.progress.fraction,
        );
        job.status.is_terminal()
    };
    let cached = submitted.cached;
    let job = if show(&submitted) && submitted.summary.is_some() {
        submitted
    } else if submitted.status.is_terminal() {
        // Submission answers of cached jobs may leave the summary out; the job has it.
        client.job(&submitted.id).await.map_err(server_error)?
    } else {
        client
            .wait_until(&submitted.id, show)
            .await
            .map_err(server_error)?
    };
    let mut outcome = Outcome {
        file: file.to_path_buf(),
        id: Some(job.id.clone()),
        hash: Some(job.hash.clone()),
        status: job.status.as_str().to_string(),
        cached: cached || job.cached,
        output: None,
        error: job.error.clone(),
    };
    if job.status == JobStatus::Succeeded {
        let path = output_path(args, file);
        let bytes = match args.format {
            Format::Csv => client
                .series_text(&job.id, SeriesFormat::Csv)
                .await
                .map_err(server_error)?
                .into_bytes(),
            Format::Json => {
                let series = client.series(&job.id).await.map_err(server_error)?;
                let doc = json!({"summary": job.summary, "series": series});
                let mut b = serde_json::to_vec(&doc).map_err(server_error)?;
                b.push(b'\n');
                b
            }
        };
        write_output(&path, &bytes)?;
        outcome.output = Some(path);
    }
    Ok(outcome)
}

async fn run_grpc(
    args: &SubmitArgs,
    ca: Option<&CaCert>,
    file: &Path,
    text: String,
    bar: &ProgressBar,
) -> Result<Outcome, Fatal> {
    let mut client = GrpcClient::connect_with(args.server_url(), ca)
        .await
        .map_err(server_error)?;
    if let Some(token) = &args.token {
        client = client
            .with_token(token)
            .map_err(|e| Fatal(EXIT_USAGE, e.to_string()))?;
    }
    let mut waited = Duration::ZERO;
    let answer = loop {
        match client.analyze(&text, 0).await {
            // A full queue or a key over its quota: nothing was accepted; wait for the hint.
            Err(ClientError::Grpc {
                code: tonic::Code::ResourceExhausted,
                retry_after: Some(secs),
                ..
            }) if waited + Duration::from_secs(secs.max(1)) <= PATIENCE => {
                let wait = Duration::from_secs(secs.max(1));
                tokio::time::sleep(wait).await;
                waited += wait;
            }
            other => break other,
        }
    };
    let mut events = match answer {
        Ok(events) => events,
        Err(e)
            if matches!(
                e.grpc_code(),
                Some(
                    tonic::Code::InvalidArgument
                        | tonic::Code::ResourceExhausted
                        | tonic::Code::Unauthenticated
                        | tonic::Code::PermissionDenied
                )
            ) =>
        {
            return Ok(Outcome::rejected(file, e.to_string()));
        }
        Err(e) => return Err(server_error(e)),
    };
    let mut series = SeriesBuilder::default();
    let mut last: Option<pb::Job> = None;
    let mut done: Option<pb::Job> = None;
    loop {
        match events.next().await {
            Ok(Some(pb::job_event::Event::Status(job))) => {
                let p = job.progress.unwrap_or_default();
                show_progress(
                    bar,
                    status_name(job.status),
                    phase_name(p.phase),
                    p.fraction,
                );
                last = Some(job);
            }
            Ok(Some(pb::job_event::Event::Chunk(chunk))) => {
                series.append(chunk).map_err(server_error)?;
            }
            Ok(Some(pb::job_event::Event::Done(job))) => done = Some(job),
            Ok(None) => break,
            // A failed or cancelled job: its last status event says how it ended.
            Err(e)
                if matches!(
                    e.grpc_code(),
                    Some(tonic::Code::Aborted | tonic::Code::Cancelled)
                ) =>
            {
                break;
            }
            Err(e) => return Err(server_error(e)),
        }
    }
    let job = done
        .clone()
        .or(last)
        .ok_or_else(|| server_error("the stream ended without events"))?;
    let mut outcome = Outcome {
        file: file.to_path_buf(),
        id: Some(job.id.clone()),
        hash: Some(job.hash.clone()),
        status: status_name(job.status).to_string(),
        cached: job.cached,
        output: None,
        error: Some(job.error.clone()).filter(|e| !e.is_empty()),
    };
    if let Some(job) = done {
        let series = series.finish();
        let path = output_path(args, file);
        let bytes = match args.format {
            Format::Csv => {
                let mut out = Vec::new();
                series.write_csv(&mut out).map_err(server_error)?;
                out
            }
            Format::Json => {
                let summary: Value =
                    serde_json::from_str(&job.summary_json).map_err(server_error)?;
                let mut b = serde_json::to_vec(&json!({"summary": summary, "series": series}))
                    .map_err(server_error)?;
                b.push(b'\n');
                b
            }
        };
        write_output(&path, &bytes)?;
        outcome.output = Some(path);
        bar.set_position(1000);
    }
    Ok(outcome)
}

async fn jobs_command(args: &JobsArgs) -> Result<ExitCode, Fatal> {
    let ca = ca_cert(args.ca_cert.as_deref())?;
    let mut client = RestClient::connect_with(&args.server, ca.as_ref())
        .map_err(|e| Fatal(EXIT_USAGE, e.to_string()))?;
    if let Some(token) = &args.token {
        client = client.with_token(token);
    }
    let printed = match &args.action {
        JobsAction::List {
            status,
            limit,
            cursor,
        } => {
            let status = match status.as_deref().filter(|s| !s.is_empty()) {
                None => None,
                Some(s) => Some(
                    s.parse::<JobStatus>()
                        .map_err(|e| Fatal(EXIT_USAGE, format!("--status {e}")))?,
                ),
            };
            let query = ListQuery {
                status,
                limit: Some(*limit),
                cursor: cursor.clone(),
            };
            client.list(&query).await.map(|page| {
                for job in &page.jobs {
                    println!("{}", json!(job));
                }
                if let Some(next) = page.next_cursor {
                    println!("{}", json!({ "next_cursor": next }));
                }
            })
        }
        JobsAction::Get { id } => client.job(id).await.map(|job| println!("{}", json!(job))),
        JobsAction::Cancel { id } => client
            .cancel(id)
            .await
            .map(|job| println!("{}", json!(job))),
    };
    match printed {
        Ok(()) => Ok(ExitCode::SUCCESS),
        Err(e) => Err(request_error(e)),
    }
}

#[cfg(test)]
mod default_server {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Probe {
        #[command(flatten)]
        args: SubmitArgs,
    }

    /// `--grpc` talks to the gRPC port unless a server is named.
    #[test]
    fn each_transport_has_its_own_default_address() {
        let parse = |argv: &[&str]| Probe::try_parse_from(argv).expect("valid arguments").args;
        // The variable would override the defaults this test checks.
        if std::env::var_os("MESHDEPLOY_SERVER").is_some() {
            return;
        }
        assert_eq!(parse(&["x", "job.json"]).server_url(), DEFAULT_REST);
        assert_eq!(
            parse(&["x", "--grpc", "job.json"]).server_url(),
            DEFAULT_GRPC
        );
        let named = parse(&["x", "--grpc", "--server", "http://h:1", "job.json"]);
        assert_eq!(named.server_url(), "http://h:1");
    }
}
