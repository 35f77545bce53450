//! `meshdeploy serve`: the analysis service (REST and gRPC on a persisted job queue).
//!
//! Every flag has an environment twin; the defaults work on a fresh machine (HTTP on
//! 127.0.0.1:8080, gRPC on 127.0.0.1:50051, SQLite file `meshdeploy.db` in the current
//! directory, created and migrated on first start). SIGTERM or SIGINT: stop accepting,
//! checkpoint running jobs back to the queue, exit 0.
//!
//! With `--tls-cert FILE --tls-key FILE` both ports speak TLS only (`https://` for REST
//! clients, TLS for gRPC clients).
//!
//! On start it prints one line to stdout, `listening http=ADDR grpc=ADDR`, with the bound
//! addresses (useful with port 0).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use clap::Args;

use meshdeploy_engine::cost::parse_bytes;
use meshdeploy_service::api::server::{ServerConfig, start};
use meshdeploy_service::auth::{AuthMode, Quotas};
use meshdeploy_service::service::ServiceConfig;
use meshdeploy_service::service::isolation::Isolation;
use meshdeploy_service::service::physics::{Budgets, PhysicsEngine};
use meshdeploy_service::tls::TlsConfig;

/// Options of `meshdeploy serve`.
#[derive(Debug, Clone, Args)]
pub struct ServeArgs {
    /// HTTP (REST) listen address.
    #[arg(long, env = "MESHDEPLOY_HTTP", default_value = "127.0.0.1:8080")]
    pub http: SocketAddr,
    /// gRPC listen address.
    #[arg(long, env = "MESHDEPLOY_GRPC", default_value = "127.0.0.1:50051")]
    pub grpc: SocketAddr,
    /// Database: `postgres://USER@HOST:PORT/DB` for PostgreSQL, or `sqlite:PATH` / a file
    /// path for SQLite (created if missing).
    #[arg(
        long,
        env = "MESHDEPLOY_DATABASE",
        default_value = "sqlite:meshdeploy.db"
    )]
    pub database: String,
    /// Worker threads computing jobs [default: the number of cores]. 0 queues jobs
    /// without computing any.
    #[arg(long, env = "MESHDEPLOY_WORKERS")]
    pub workers: Option<usize>,
    /// Queued plus running jobs beyond which submissions get HTTP 429 /
    /// RESOURCE_EXHAUSTED.
    #[arg(long, env = "MESHDEPLOY_QUEUE_LIMIT", default_value_t = 1000)]
    pub queue_limit: i64,
    /// Most points of one design study, frontier points included; a larger study gets
    /// HTTP 422 / INVALID_ARGUMENT.
    #[arg(long, env = "MESHDEPLOY_STUDY_LIMIT", default_value_t = meshdeploy_service::service::study::DEFAULT_STUDY_LIMIT as u32,
          value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    pub study_limit: u32,
    /// Per-job time limit [s]; a job still computing then fails.
    #[arg(long, env = "MESHDEPLOY_JOB_TIMEOUT", default_value_t = 600.0)]
    pub job_timeout: f64,
    /// Lease of a claimed job [s], renewed four times a second while it runs; a job whose
    /// worker died is taken again after it expires (PostgreSQL; SQLite requeues at start).
    #[arg(long, env = "MESHDEPLOY_LEASE", default_value_t = 30.0)]
    pub lease: f64,
    /// Request body / gRPC message size limit [bytes].
    #[arg(long, env = "MESHDEPLOY_BODY_LIMIT", default_value_t = meshdeploy_service::api::rest::DEFAULT_BODY_LIMIT)]
    pub body_limit: usize,
    /// Largest estimated memory of one job (bytes, or with K, M, G: `8GiB`) [default: half
    /// the machine's memory divided by the workers]; a larger job is refused at submission
    /// with the field that decides it.
    #[arg(long, env = "MESHDEPLOY_MAX_JOB_MEMORY")]
    pub max_job_memory: Option<String>,
    /// Largest estimated stored result of one job (bytes, or with K, M, G) [default: what
    /// the maximum of 10^7 samples with every column takes, about 4 GiB].
    #[arg(long, env = "MESHDEPLOY_MAX_RESULT_BYTES")]
    pub max_result_bytes: Option<String>,
    /// Where jobs are computed: `process`, each worker in a worker process of its own
    /// under `--worker-memory`, so that a job that aborts, runs out of memory or hangs
    /// fails alone; or `thread`, on the server's own threads.
    #[arg(long, env = "MESHDEPLOY_ISOLATION", value_enum, default_value_t = IsolationMode::Process)]
    pub isolation: IsolationMode,
    /// Memory limit of each worker process (bytes, or with K, M, G) [default: one and a
    /// half times --max-job-memory, the slack for a job whose estimate falls short].
    #[arg(long, env = "MESHDEPLOY_WORKER_MEMORY")]
    pub worker_memory: Option<String>,
    /// Finished job records older than this are deleted (seconds, or with s, m, h, d:
    /// `30d`); their results stay in the cache [default: kept].
    #[arg(long, env = "MESHDEPLOY_RETENTION")]
    pub retention: Option<String>,
    /// Size limit of the result cache (bytes, or with K, M, G): beyond it the least
    /// recently used results are evicted, except those of queued and running jobs and of
    /// jobs finished in the last 10 minutes [default: no limit].
    #[arg(long, env = "MESHDEPLOY_CACHE_SIZE")]
    pub cache_size: Option<String>,
    /// Interval of the clean-ups of --retention and --cache-size [s].
    #[arg(
        long,
        env = "MESHDEPLOY_MAINTENANCE_INTERVAL",
        default_value_t = 60.0,
        hide = true
    )]
    pub maintenance_interval: f64,
    /// API keys (`meshdeploy keys`): `required` for every request but health, readiness
    /// and the OpenAPI document; `off`; `auto` is `required` whenever the server listens
    /// on an address other than loopback.
    #[arg(long, env = "MESHDEPLOY_AUTH", value_enum, default_value_t = AuthChoice::Auto)]
    pub auth: AuthChoice,
    /// Requests per second of each API key (a burst of one second's passes; beyond it,
    /// HTTP 429 / RESOURCE_EXHAUSTED with a retry hint), unless the key has its own rate
    /// (`keys create --rate`). Counted per server instance.
    #[arg(long, env = "MESHDEPLOY_KEY_RATE", default_value_t = Quotas::DEFAULT.rate)]
    pub key_rate: f64,
    /// Queued plus running jobs of each API key beyond which its submissions get HTTP 429,
    /// unless the key has its own quota (`keys create --queue`).
    #[arg(long, env = "MESHDEPLOY_KEY_QUEUE", default_value_t = Quotas::DEFAULT.queue)]
    pub key_queue: i64,
    /// TLS certificate chain (PEM, leaf first): with --tls-key, both the HTTP and the
    /// gRPC port speak TLS only.
    #[arg(
        long,
        env = "MESHDEPLOY_TLS_CERT",
        value_name = "FILE",
        requires = "tls_key"
    )]
    pub tls_cert: Option<PathBuf>,
    /// TLS private key (PEM: PKCS#8, PKCS#1 or SEC1) of --tls-cert.
    #[arg(
        long,
        env = "MESHDEPLOY_TLS_KEY",
        value_name = "FILE",
        requires = "tls_cert"
    )]
    pub tls_key: Option<PathBuf>,
    /// Test hook: claimed jobs wait, marked running, until this file exists.
    #[arg(long, env = "MESHDEPLOY_HOLD_FILE", hide = true)]
    pub hold_file: Option<PathBuf>,
}

/// Whether a server asks for API keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AuthChoice {
    /// Required unless both listen addresses are loopback.
    Auto,
    Required,
    Off,
}

/// Where a server computes its jobs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum IsolationMode {
    /// In worker processes, one per worker.
    Process,
    /// On the server's threads.
    Thread,
}

/// A duration: seconds, or a number with `s`, `m`, `h` or `d`.
fn duration(name: &str, text: &str) -> Result<Duration, String> {
    let text = text.trim();
    let (number, unit) = match text.char_indices().find(|(_, c)| c.is_ascii_alphabetic()) {
        Some((at, _)) => text.split_at(at),
        None => (text, "s"),
    };
    let scale = match unit {
        "s" => 1.0,
        "m" => 60.0,
        "h" => 3600.0,
        "d" => 86_400.0,
        other => {
            return Err(format!(
                "--{name}: unknown unit {other:?} in {text:?}; use s, m, h or d"
            ));
        }
    };
    let value: f64 = number
        .trim()
        .parse()
        .map_err(|_| format!("--{name}: {text:?} is not a duration (e.g. 3600, 90m, 30d)"))?;
    seconds(name, value * scale)
}

fn seconds(name: &str, v: f64) -> Result<Duration, String> {
    if v.is_finite() && v > 0.0 && v < 1e9 {
        Ok(Duration::from_secs_f64(v))
    } else {
        Err(format!(
            "--{name}: must be a positive number of seconds, got {v}"
        ))
    }
}

impl ServeArgs {
    /// The server configuration these options describe.
    pub fn config(&self) -> Result<ServerConfig, String> {
        let defaults = ServiceConfig::default();
        if self.queue_limit < 1 {
            return Err(format!(
                "--queue-limit: must be at least 1, got {}",
                self.queue_limit
            ));
        }
        let auth = match self.auth {
            AuthChoice::Required => AuthMode::Required,
            AuthChoice::Off => AuthMode::Off,
            AuthChoice::Auto if self.http.ip().is_loopback() && self.grpc.ip().is_loopback() => {
                AuthMode::Off
            }
            AuthChoice::Auto => AuthMode::Required,
        };
        meshdeploy_service::auth::check_rate(self.key_rate)
            .map_err(|e| format!("--key-rate: {e}"))?;
        meshdeploy_service::auth::check_queue(self.key_queue)
            .map_err(|e| format!("--key-queue: {e}"))?;
        let tls = match (&self.tls_cert, &self.tls_key) {
            (Some(cert), Some(key)) => {
                let read = |flag: &str, path: &Path| {
                    std::fs::read(path)
                        .map_err(|e| format!("--{flag}: cannot read {}: {e}", path.display()))
                };
                let (cert_pem, key_pem) = (read("tls-cert", cert)?, read("tls-key", key)?);
                Some(
                    TlsConfig::from_pem(cert, cert_pem, key, key_pem)
                        .map_err(|e| format!("TLS: {e}"))?,
                )
            }
            (None, None) => None,
            (Some(_), None) => return Err("--tls-cert needs --tls-key (both or neither)".into()),
            (None, Some(_)) => return Err("--tls-key needs --tls-cert (both or neither)".into()),
        };
        Ok(ServerConfig {
            auth,
            tls,
            quotas: Quotas {
                rate: self.key_rate,
                queue: self.key_queue,
            },
            http: self.http,
            grpc: self.grpc,
            database: self.database.clone(),
            body_limit: self.body_limit,
            service: ServiceConfig {
                workers: self.workers.unwrap_or(defaults.workers),
                queue_limit: self.queue_limit,
                study_limit: self.study_limit as usize,
                job_timeout: seconds("job-timeout", self.job_timeout)?,
                lease: seconds("lease", self.lease)?,
                hold_file: self.hold_file.clone(),
                retention: self
                    .retention
                    .as_deref()
                    .map(|r| duration("retention", r))
                    .transpose()?,
                cache_limit: self
                    .cache_size
                    .as_deref()
                    .map(|c| parse_bytes(c).map_err(|e| format!("--cache-size: {e}")))
                    .transpose()?,
                maintenance: seconds("maintenance-interval", self.maintenance_interval)?,
                ..defaults
            },
        })
    }
}

impl ServeArgs {
    /// The budgets of a job on a server with `workers` workers.
    pub fn budgets(&self, workers: usize) -> Result<Budgets, String> {
        let mut b = Budgets::for_workers(workers);
        let size = |flag: &str, v: &Option<String>| {
            v.as_deref()
                .map(|v| parse_bytes(v).map_err(|e| format!("--{flag}: {e}")))
                .transpose()
        };
        if let Some(m) = size("max-job-memory", &self.max_job_memory)? {
            b.max_job_memory = m;
        }
        if let Some(r) = size("max-result-bytes", &self.max_result_bytes)? {
            b.max_result_bytes = r;
        }
        Ok(b)
    }

    /// The worker processes of a server whose jobs have `budgets`: this program, run as
    /// `meshdeploy worker` under the memory limit.
    pub fn isolation(&self, budgets: &Budgets) -> Result<Option<Isolation>, String> {
        if self.isolation == IsolationMode::Thread {
            return Ok(None);
        }
        let limit = match self.worker_memory.as_deref() {
            Some(v) => parse_bytes(v).map_err(|e| format!("--worker-memory: {e}"))?,
            None => budgets
                .max_job_memory
                .saturating_add(budgets.max_job_memory / 2),
        };
        let program = std::env::current_exe()
            .map_err(|e| format!("cannot find this program to start worker processes: {e}"))?;
        Ok(Some(Isolation {
            program,
            args: vec![
                "worker".into(),
                "--memory-limit".into(),
                limit.to_string().into(),
            ],
            memory_limit: Some(limit),
        }))
    }
}

/// Runs the server until SIGTERM or SIGINT.
pub fn run(args: &ServeArgs) -> ExitCode {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
    let (config, budgets) = match args.config().and_then(|mut c| {
        let budgets = args.budgets(c.service.workers)?;
        c.service.isolation = args.isolation(&budgets)?;
        Ok((c, budgets))
    }) {
        Ok(both) => both,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    rt.block_on(async move {
        let engine = Arc::new(PhysicsEngine::new(budgets));
        let server = match start(config, engine).await {
            Ok(s) => s,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        };
        println!(
            "listening http={} grpc={}",
            server.http_addr, server.grpc_addr
        );
        wait_for_signal().await;
        tracing::info!("shutting down");
        server.shutdown().await;
        ExitCode::SUCCESS
    })
}

async fn wait_for_signal() {
    use tokio::signal::unix::{SignalKind, signal};
    match (
        signal(SignalKind::terminate()),
        signal(SignalKind::interrupt()),
    ) {
        (Ok(mut term), Ok(mut int)) => {
            tokio::select! {
                _ = term.recv() => {}
                _ = int.recv() => {}
            }
        }
        _ => {
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Probe {
        #[command(flatten)]
        args: ServeArgs,
    }

    #[test]
    fn job_budgets_come_from_their_flags_or_the_machine() {
        let parse = |argv: &[&str]| Probe::try_parse_from(argv).expect("valid arguments").args;
        let given = parse(&[
            "x",
            "--max-job-memory",
            "2GiB",
            "--max-result-bytes",
            "512M",
        ]);
        assert_eq!(
            given.budgets(4),
            Ok(Budgets {
                max_job_memory: 2 << 30,
                max_result_bytes: 512 << 20,
            })
        );
        // By default: half the machine's memory over the workers.
        if std::env::var_os("MESHDEPLOY_MAX_JOB_MEMORY").is_none() {
            let b = parse(&["x"]).budgets(4).unwrap();
            let machine = meshdeploy_service::service::physics::machine_memory();
            assert_eq!(b.max_job_memory, machine / 8);
        }
        assert_eq!(
            duration("retention", "30d"),
            Ok(Duration::from_secs(30 * 86_400))
        );
        assert_eq!(duration("retention", "90m"), Ok(Duration::from_secs(5400)));
        assert_eq!(duration("retention", "45"), Ok(Duration::from_secs(45)));
        assert!(
            duration("retention", "3w")
                .unwrap_err()
                .contains("unknown unit")
        );
        assert!(duration("retention", "-1d").is_err());
        let bad = parse(&["x", "--max-job-memory", "lots"])
            .budgets(1)
            .unwrap_err();
        assert!(bad.starts_with("--max-job-memory:"), "{bad}");
    }
}
