//! `meshdeploy serve` as a child process: started on ephemeral ports (`--http 127.0.0.1:0
//! --grpc 127.0.0.1:0`), its addresses read from the first line it prints (`listening
//! http=ADDR grpc=ADDR`), killed when dropped, so that a failed assertion leaks no server.
//! The benches include this file too.

use std::ffi::OsString;
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::Instant;

use meshdeploy::client::RestClient;

use super::limits::{EXIT_LIMIT, POLL, START_LIMIT};

/// The `meshdeploy` binary of this build.
pub const EXE: &str = env!("CARGO_BIN_EXE_meshdeploy");

/// How to start a server: its database, options and log.
#[derive(Debug, Clone)]
pub struct Serve {
    program: OsString,
    args: Vec<OsString>,
    hold: Option<PathBuf>,
    faults: bool,
    log: Option<PathBuf>,
    filter: String,
}

impl Serve {
    /// A server on `database` (`sqlite:PATH` or a PostgreSQL URL) with the defaults of
    /// `meshdeploy serve`, logging warnings to nowhere.
    pub fn new(database: &str) -> Self {
        let args = ["serve", "--http", "127.0.0.1:0", "--grpc", "127.0.0.1:0"];
        let mut args: Vec<OsString> = args.iter().map(OsString::from).collect();
        args.extend(["--database".into(), database.into()]);
        Serve {
            program: EXE.into(),
            args,
            hold: None,
            faults: false,
            log: None,
            filter: "warn".into(),
        }
    }

    /// Runs `program` (another build of `meshdeploy`) instead of [`EXE`].
    pub fn program(mut self, program: impl Into<OsString>) -> Self {
        self.program = program.into();
        self
    }

    /// One more option and its value (`--lease`, `1`).
    pub fn option(mut self, name: &str, value: impl ToString) -> Self {
        self.args.push(name.into());
        self.args.push(value.to_string().into());
        self
    }

    /// `--workers n`.
    pub fn workers(self, n: usize) -> Self {
        self.option("--workers", n)
    }

    /// `--lease SECONDS`.
    pub fn lease(self, seconds: f64) -> Self {
        self.option("--lease", seconds)
    }

    /// Claimed jobs wait, marked running, until `file` exists (the server's test hook,
    /// `MESHDEPLOY_HOLD_FILE`).
    pub fn held(mut self, file: &Path) -> Self {
        self.hold = Some(file.to_path_buf());
        self
    }

    /// The worker processes' fault injection (`MESHDEPLOY_FAULT_INJECTION=1`): a job named
    /// `fault: abort` aborts its process, one named `fault: hang` never returns.
    pub fn faults(mut self) -> Self {
        self.faults = true;
        self
    }

    /// The server's log (stderr) goes to `file`, filtered by `filter` (`RUST_LOG`).
    pub fn log(mut self, file: &Path, filter: &str) -> Self {
        self.log = Some(file.to_path_buf());
        self.filter = filter.into();
        self
    }

    /// The command that starts this server (stdout piped for the `listening` line).
    pub fn command(&self) -> Command {
        let mut cmd = Command::new(&self.program);
        cmd.args(&self.args)
            .env("RUST_LOG", &self.filter)
            .stdin(Stdio::null())
            .stdout(Stdio::piped());
        match &self.log {
            Some(file) => cmd.stderr(std::fs::File::create(file).expect("creating the server log")),
            None => cmd.stderr(Stdio::null()),
        };
        match &self.hold {
            Some(file) => cmd.env("MESHDEPLOY_HOLD_FILE", file),
            None => cmd.env_remove("MESHDEPLOY_HOLD_FILE"),
        };
        if self.faults {
            cmd.env("MESHDEPLOY_FAULT_INJECTION", "1");
        } else {
            cmd.env_remove("MESHDEPLOY_FAULT_INJECTION");
        }
        cmd
    }

    /// Starts the server and waits for its `listening` line.
    pub fn spawn(&self) -> ServerProcess {
        ServerProcess::start(self.command(), self.log.clone())
    }
}

/// A running `meshdeploy serve`; killed (SIGKILL) when dropped while it runs.
pub struct ServerProcess {
    pub child: Child,
    pub http_addr: SocketAddr,
    pub grpc_addr: SocketAddr,
    /// `http://ADDR` of the REST API.
    pub http: String,
    /// `http://ADDR` of the gRPC API.
    pub grpc: String,
    /// A REST client of this server, polling every [`POLL`].
    pub rest: RestClient,
    log: Option<PathBuf>,
}

impl ServerProcess {
    /// `GET path` of the REST API, expected 200 with a JSON body.
    pub async fn get_json(&self, path: &str) -> serde_json::Value {
        let res = reqwest::get(format!("{}{path}", self.http))
            .await
            .unwrap_or_else(|e| panic!("GET {path}: {e}"));
        assert_eq!(res.status(), 200, "GET {path}");
        res.json()
            .await
            .unwrap_or_else(|e| panic!("GET {path}: {e}"))
    }

    /// Starts `cmd` (a `meshdeploy serve` with stdout piped) and reads its addresses from
    /// its first line, for at most [`START_LIMIT`].
    pub fn start(mut cmd: Command, log: Option<PathBuf>) -> Self {
        let mut child = cmd.spawn().expect("starting meshdeploy serve");
        let stdout = child.stdout.take().expect("stdout is piped");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let read = BufReader::new(stdout).read_line(&mut line);
            let _ = tx.send(read.map(|_| line));
        });
        let line = match rx.recv_timeout(START_LIMIT) {
            Ok(Ok(line)) => line,
            other => {
                let _ = child.kill();
                let _ = child.wait();
                panic!(
                    "no listening line within {START_LIMIT:?} ({other:?}); log:\n{}",
                    read_log(log.as_deref())
                );
            }
        };
        let address = |key: &str| -> SocketAddr {
            line.split_whitespace()
                .find_map(|w| w.strip_prefix(key))
                .and_then(|a| a.parse().ok())
                .unwrap_or_else(|| {
                    panic!(
                        "no {key}ADDR in {line:?}; log:\n{}",
                        read_log(log.as_deref())
                    )
                })
        };
        let (http_addr, grpc_addr) = (address("http="), address("grpc="));
        let http = format!("http://{http_addr}");
        let rest = RestClient::new(&http)
            .expect("the server's own address is a URL")
            .with_poll_interval(POLL);
        ServerProcess {
            child,
            http_addr,
            grpc_addr,
            grpc: format!("http://{grpc_addr}"),
            http,
            rest,
            log,
        }
    }

    /// Sends `signal` (`libc::SIGTERM`, `SIGSTOP`, ...) to the server.
    pub fn signal(&self, signal: i32) {
        // SAFETY: kill(2) on our own child's pid.
        let rc = unsafe { libc::kill(self.child.id() as libc::pid_t, signal) };
        assert_eq!(
            rc,
            0,
            "signal {signal}: {}",
            std::io::Error::last_os_error()
        );
    }

    /// SIGKILL, then waits for the exit.
    pub fn kill(&mut self) -> ExitStatus {
        self.child.kill().expect("SIGKILL");
        self.wait_exit()
    }

    /// Waits at most [`EXIT_LIMIT`] for the server to exit, so that a server that ignores
    /// its signal fails the test instead of hanging it.
    pub fn wait_exit(&mut self) -> ExitStatus {
        let deadline = Instant::now() + EXIT_LIMIT;
        loop {
            if let Some(status) = self.child.try_wait().expect("waiting for the server") {
                return status;
            }
            assert!(
                Instant::now() < deadline,
                "the server did not exit within {EXIT_LIMIT:?}"
            );
            std::thread::sleep(POLL);
        }
    }

    /// What the server has logged so far (empty without a log file).
    pub fn log(&self) -> String {
        read_log(self.log.as_deref())
    }
}

fn read_log(file: Option<&Path>) -> String {
    file.and_then(|f| std::fs::read_to_string(f).ok())
        .unwrap_or_default()
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
