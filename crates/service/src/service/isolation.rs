//! Jobs computed in worker processes: each worker of the service owns one child process
//! (`meshdeploy worker`), started once and reused job after job, which computes under its
//! own memory limit, so that a job that aborts, runs out of memory or never returns takes
//! down its own process only. The parent survives whatever a child does: it reads the
//! child's death from its exit status and its last lines on stderr, starts a new child for
//! the next job, and fails or retries that one job with the cause.
//!
//! The protocol over the child's stdin and stdout is a sequence of frames, each one byte
//! of kind, eight bytes of length (little-endian) and the payload:
//! - kind 1: a message, JSON: [`Request`] from the parent, [`Reply`] from the child;
//! - kind 2: a block of a stored series ([`crate::store::series`]): chunk and column
//!   (eight bytes each, little-endian) and the block's bytes. A [`Reply::Done`] is
//!   followed by exactly its `blocks` of these.
//!
//! The child encodes the series into the store's blocks itself, so the parent holds a
//! result compressed (about a third of its raw size) and never decodes it.
//!
//! The memory limit is `RLIMIT_DATA` (the process's data segment and private writable
//! mappings, the heap included); an allocation beyond it fails, and the child dies with
//! Rust's "memory allocation of N bytes failed". The child also asks the kernel to kill
//! it if its parent dies (`PR_SET_PDEATHSIG`), so no child outlives its server.

use std::collections::VecDeque;
use std::ffi::OsString;
use std::io::{BufRead, BufReader, BufWriter, Read, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, ChildStdout, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::engine::{Engine, RunHooks};
use super::worker::{Outcome, compute};
use super::{Running, lock};
use crate::store::series::{Block, EncodedSeries, SeriesLayout};
use meshdeploy_engine::Phase;
use meshdeploy_engine::cost::human_bytes;

const KIND_MESSAGE: u8 = 1;
const KIND_BLOCK: u8 = 2;

/// Largest message frame accepted [bytes]: a job's text or a summary, far below it.
const MAX_MESSAGE: u64 = 1 << 30;

/// How long a child may take to stop after it was asked to (cancellation, time limit,
/// shutdown) before it is killed.
pub const KILL_GRACE: Duration = Duration::from_secs(2);

/// Least interval between two progress messages of a child.
const PROGRESS_INTERVAL: Duration = Duration::from_millis(50);

/// Lines of a child's stderr kept to explain its death.
const STDERR_LINES: usize = 20;

/// How the service runs its worker processes.
#[derive(Debug, Clone, PartialEq)]
pub struct Isolation {
    /// The program and arguments that start a worker process (`meshdeploy worker ...`).
    pub program: PathBuf,
    pub args: Vec<OsString>,
    /// The memory limit of each worker process [bytes], which the arguments pass on;
    /// named in the error of a job that reaches it.
    pub memory_limit: Option<u64>,
}

/// A message from the parent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Request {
    /// Compute this job (its JSON text).
    Run { job: String },
    /// Stop the job being computed.
    Cancel,
}

/// A message from the child.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reply {
    Progress {
        phase: Phase,
        fraction: f64,
    },
    /// The job succeeded; `blocks` block frames follow.
    Done {
        summary: String,
        layout: SeriesLayout,
        blocks: usize,
    },
    Failed {
        message: String,
    },
    Cancelled,
}

fn write_frame(w: &mut impl Write, kind: u8, parts: &[&[u8]]) -> std::io::Result<()> {
    let len: usize = parts.iter().map(|p| p.len()).sum();
    w.write_all(&[kind])?;
    w.write_all(&(len as u64).to_le_bytes())?;
    for part in parts {
        w.write_all(part)?;
    }
    Ok(())
}

fn write_message(w: &mut impl Write, message: &impl Serialize) -> std::io::Result<()> {
    let text = serde_json::to_vec(message).map_err(std::io::Error::other)?;
    write_frame(w, KIND_MESSAGE, &[&text])?;
    w.flush()
}

fn write_block(w: &mut impl Write, block: &Block) -> std::io::Result<()> {
    write_frame(
        w,
        KIND_BLOCK,
        &[
            &(block.chunk as u64).to_le_bytes(),
            &(block.column as u64).to_le_bytes(),
            &block.data,
        ],
    )
}

/// One frame: its kind and payload; `None` at the end of the stream.
fn read_frame(r: &mut impl Read, max: u64) -> std::io::Result<Option<(u8, Vec<u8>)>> {
    let mut head = [0u8; 9];
    match r.read_exact(&mut head[..1]) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(None),
        Err(e) => return Err(e),
    }
    r.read_exact(&mut head[1..])?;
    let len = u64::from_le_bytes(head[1..].try_into().unwrap_or_default());
    if len > max {
        return Err(std::io::Error::other(format!(
            "a frame of {len} bytes, more than the {max} accepted"
        )));
    }
    let mut payload = vec![0u8; len as usize];
    r.read_exact(&mut payload)?;
    Ok(Some((head[0], payload)))
}

fn parse_message<T: for<'de> Deserialize<'de>>(kind: u8, payload: &[u8]) -> std::io::Result<T> {
    if kind != KIND_MESSAGE {
        return Err(std::io::Error::other(format!(
            "a frame of kind {kind} where a message was expected"
        )));
    }
    serde_json::from_slice(payload).map_err(std::io::Error::other)
}

fn parse_block(kind: u8, payload: Vec<u8>) -> std::io::Result<Block> {
    if kind != KIND_BLOCK || payload.len() < 16 {
        return Err(std::io::Error::other("a malformed series block frame"));
    }
    let word = |at: usize| u64::from_le_bytes(payload[at..at + 8].try_into().unwrap_or_default());
    let (chunk, column) = (word(0) as usize, word(8) as usize);
    Ok(Block {
        chunk,
        column,
        data: payload[16..].to_vec(),
    })
}

// ---------------------------------------------------------------------------------------
// The child.

/// Sets this process's memory limit (`RLIMIT_DATA`) and asks to be killed with its parent.
fn confine(memory_limit: Option<u64>) -> Result<(), String> {
    #[cfg(target_os = "linux")]
    // SAFETY: prctl(2) with integer arguments only.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
    }
    if let Some(limit) = memory_limit {
        let rlim = libc::rlimit {
            rlim_cur: limit as libc::rlim_t,
            rlim_max: limit as libc::rlim_t,
        };
        // SAFETY: setrlimit(2) reads the struct we pass.
        if unsafe { libc::setrlimit(libc::RLIMIT_DATA, &rlim) } != 0 {
            return Err(format!(
                "setting the memory limit of {}: {}",
                human_bytes(limit),
                std::io::Error::last_os_error()
            ));
        }
    }
    Ok(())
}

/// Test hook: with `MESHDEPLOY_FAULT_INJECTION=1` in the environment, a job named
/// `fault: abort` aborts its worker process, and one named `fault: hang` computes forever
/// without looking at its cancel flag: the faults the service must survive.
fn inject_fault(job_json: &str) {
    if std::env::var_os("MESHDEPLOY_FAULT_INJECTION").is_none_or(|v| v != "1") {
        return;
    }
    let name = serde_json::from_str::<serde_json::Value>(job_json)
        .ok()
        .and_then(|v| v.get("name").and_then(|n| n.as_str()).map(str::to_owned));
    match name.as_deref() {
        Some("fault: abort") => std::process::abort(),
        Some("fault: hang") => loop {
            std::hint::spin_loop();
        },
        _ => {}
    }
}

/// The worker process: reads jobs from stdin, computes each with `engine` and answers on
/// stdout, until stdin closes. Returns the process's exit status.
pub fn worker_main<E: Engine>(engine: E, memory_limit: Option<u64>) -> std::process::ExitCode {
    if let Err(e) = confine(memory_limit) {
        eprintln!("meshdeploy worker: {e}");
        return std::process::ExitCode::from(1);
    }
    let cancel = Arc::new(AtomicBool::new(false));
    let (jobs_tx, jobs_rx) = std::sync::mpsc::channel::<String>();
    // Requests are read on their own thread, so that a cancellation arrives while the
    // engine computes; the end of stdin (the parent gone or done) ends the process.
    let reader_cancel = Arc::clone(&cancel);
    std::thread::spawn(move || {
        let mut stdin = BufReader::new(std::io::stdin().lock());
        while let Ok(Some((kind, payload))) = read_frame(&mut stdin, MAX_MESSAGE) {
            match parse_message::<Request>(kind, &payload) {
                Ok(Request::Run { job }) => {
                    reader_cancel.store(false, Ordering::SeqCst);
                    if jobs_tx.send(job).is_err() {
                        break;
                    }
                }
                Ok(Request::Cancel) => reader_cancel.store(true, Ordering::SeqCst),
                Err(e) => {
                    eprintln!("meshdeploy worker: unreadable request: {e}");
                    break;
                }
            }
        }
    });
    let stdout = Mutex::new(BufWriter::with_capacity(1 << 20, std::io::stdout()));
    for job in jobs_rx {
        inject_fault(&job);
        let last = Mutex::new((None::<Phase>, Instant::now()));
        let progress = |phase: Phase, fraction: f64| {
            let mut last = lock(&last);
            if last.0 == Some(phase) && last.1.elapsed() < PROGRESS_INTERVAL {
                return;
            }
            *last = (Some(phase), Instant::now());
            let _ = write_message(&mut *lock(&stdout), &Reply::Progress { phase, fraction });
        };
        let hooks = RunHooks {
            progress: &progress,
            cancel: &cancel,
        };
        let outcome = compute(&engine, &job, None, &hooks);
        let mut out = lock(&stdout);
        let written = match outcome {
            Outcome::Done { summary, series } => write_message(
                &mut *out,
                &Reply::Done {
                    summary,
                    layout: series.layout.clone(),
                    blocks: series.blocks.len(),
                },
            )
            .and_then(|()| {
                series
                    .blocks
                    .iter()
                    .try_for_each(|b| write_block(&mut *out, b))
            })
            .and_then(|()| out.flush()),
            Outcome::Failed(message) | Outcome::Died(message) => {
                write_message(&mut *out, &Reply::Failed { message })
            }
            Outcome::Cancelled => write_message(&mut *out, &Reply::Cancelled),
        };
        if written.is_err() {
            // The parent is gone.
            break;
        }
    }
    std::process::ExitCode::SUCCESS
}

// ---------------------------------------------------------------------------------------
// The parent.

/// A started worker process.
struct Started {
    child: Child,
    stdin: Arc<Mutex<ChildStdin>>,
    stdout: BufReader<ChildStdout>,
    stderr: Arc<Mutex<VecDeque<String>>>,
    /// Reads stderr until the pipe closes, when the process has ended.
    stderr_reader: std::thread::JoinHandle<()>,
}

/// One worker's process, started when first needed and again after it died.
pub(crate) struct WorkerProcess {
    isolation: Isolation,
    name: String,
    started: Option<Started>,
}

impl WorkerProcess {
    pub(crate) fn new(isolation: Isolation, name: String) -> Self {
        Self {
            isolation,
            name,
            started: None,
        }
    }

    /// Starts the process ahead of its first job, so that no job waits for it.
    pub(crate) fn warm(&mut self) {
        if let Err(e) = self.start() {
            tracing::error!(worker = %self.name, error = %e, "the worker process could not start");
        }
    }

    fn start(&mut self) -> std::io::Result<&mut Started> {
        if self.started.is_none() {
            let mut child = Command::new(&self.isolation.program)
                .args(&self.isolation.args)
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()?;
            let (Some(stdin), Some(stdout), Some(stderr)) =
                (child.stdin.take(), child.stdout.take(), child.stderr.take())
            else {
                let _ = child.kill();
                let _ = child.wait();
                return Err(std::io::Error::other("the worker process has no pipes"));
            };
            let lines = Arc::new(Mutex::new(VecDeque::new()));
            let kept = Arc::clone(&lines);
            let name = self.name.clone();
            let pid = child.id();
            // The child's stderr goes to the log, its last lines kept to explain a death.
            let stderr_reader = std::thread::spawn(move || {
                for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                    tracing::warn!(worker = %name, pid, "{line}");
                    let mut kept = lock(&kept);
                    if kept.len() == STDERR_LINES {
                        kept.pop_front();
                    }
                    kept.push_back(line);
                }
            });
            tracing::debug!(worker = %self.name, pid, "worker process started");
            self.started = Some(Started {
                child,
                stdin: Arc::new(Mutex::new(stdin)),
                stdout: BufReader::with_capacity(1 << 20, stdout),
                stderr: lines,
                stderr_reader,
            });
        }
        self.started
            .as_mut()
            .ok_or_else(|| std::io::Error::other("the worker process did not start"))
    }

    /// Computes `job` (its JSON text) in the worker process, reporting its progress into
    /// `running` and stopping it when `running`'s cancel flag rises.
    pub(crate) fn run(&mut self, job: &str, running: &Running) -> Outcome {
        let started = match self.start() {
            Ok(started) => started,
            Err(e) => {
                return Outcome::Died(format!("the worker process could not start: {e}"));
            }
        };
        let sent = write_message(
            &mut *lock(&started.stdin),
            &Request::Run {
                job: job.to_string(),
            },
        );
        let finished = AtomicBool::new(false);
        let killed = AtomicBool::new(false);
        let pid = started.child.id();
        let stdin = Arc::clone(&started.stdin);
        let read = sent.and_then(|()| {
            std::thread::scope(|scope| {
                let watcher = scope.spawn(|| watch(running, &finished, &killed, pid, &stdin));
                let result = read_reply(&mut started.stdout, running);
                finished.store(true, Ordering::SeqCst);
                let _ = watcher.join();
                result
            })
        });
        let killed = killed.load(Ordering::SeqCst);
        match read {
            Ok(Some(outcome)) => outcome,
            // The stream ended: the process died or was killed.
            Ok(None) => self.bury(killed),
            Err(e) => {
                tracing::warn!(worker = %self.name, error = %e, "the worker process's answer is unreadable");
                if let Some(started) = &mut self.started {
                    let _ = started.child.kill();
                }
                self.bury(killed)
            }
        }
    }

    /// Waits for the dead process and says why it died (`killed`: by the watcher, after
    /// the job was asked to stop).
    fn bury(&mut self, killed: bool) -> Outcome {
        let Some(mut started) = self.started.take() else {
            return Outcome::Died("the worker process is gone".into());
        };
        drop(started.stdin);
        let status = started.child.wait();
        // Its last lines: the reader ends once the dead process's pipe is drained.
        let _ = started.stderr_reader.join();
        let tail: Vec<String> = lock(&started.stderr).iter().cloned().collect();
        if killed {
            return Outcome::Cancelled;
        }
        let cause = match status {
            Ok(status) => death(status, &tail, self.isolation.memory_limit),
            Err(e) => format!("the worker process could not be waited for: {e}"),
        };
        tracing::warn!(worker = %self.name, %cause, "worker process died");
        Outcome::Died(cause)
    }
}

impl Drop for WorkerProcess {
    fn drop(&mut self) {
        if let Some(mut started) = self.started.take() {
            // Closing stdin ends the child's loop.
            drop(started.stdin);
            if started.child.try_wait().ok().flatten().is_none() {
                std::thread::sleep(Duration::from_millis(20));
                if started.child.try_wait().ok().flatten().is_none() {
                    let _ = started.child.kill();
                }
            }
            let _ = started.child.wait();
        }
    }
}

/// Forwards a raised cancel flag to the child, and kills it if it has not stopped
/// [`KILL_GRACE`] later.
fn watch(
    running: &Running,
    finished: &AtomicBool,
    killed: &AtomicBool,
    pid: u32,
    stdin: &Mutex<ChildStdin>,
) {
    let mut asked: Option<Instant> = None;
    while !finished.load(Ordering::SeqCst) {
        match asked {
            None if running.cancel.load(Ordering::SeqCst) => {
                let _ = write_message(&mut *lock(stdin), &Request::Cancel);
                asked = Some(Instant::now());
            }
            Some(at) if at.elapsed() > KILL_GRACE => {
                killed.store(true, Ordering::SeqCst);
                // SAFETY: kill(2) of our own child, which has not been waited for.
                unsafe {
                    libc::kill(pid as libc::pid_t, libc::SIGKILL);
                }
                return;
            }
            _ => {}
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Reads the child's replies to one job: progress into `running`, then its outcome;
/// `None` when the stream ends first.
fn read_reply(
    stdout: &mut BufReader<ChildStdout>,
    running: &Running,
) -> std::io::Result<Option<Outcome>> {
    loop {
        let Some((kind, payload)) = read_frame(stdout, MAX_MESSAGE)? else {
            return Ok(None);
        };
        match parse_message::<Reply>(kind, &payload)? {
            Reply::Progress { phase, fraction } => {
                *lock(&running.progress) = Some((phase, fraction.clamp(0.0, 1.0)));
            }
            Reply::Done {
                summary,
                layout,
                blocks,
            } => {
                let mut series = EncodedSeries {
                    layout,
                    blocks: Vec::with_capacity(blocks),
                };
                for _ in 0..blocks {
                    let Some((kind, payload)) = read_frame(stdout, u64::MAX)? else {
                        return Ok(None);
                    };
                    series.blocks.push(parse_block(kind, payload)?);
                }
                return Ok(Some(Outcome::Done { summary, series }));
            }
            Reply::Failed { message } => return Ok(Some(Outcome::Failed(message))),
            Reply::Cancelled => return Ok(Some(Outcome::Cancelled)),
        }
    }
}

/// Why a worker process ended, from its exit status and its last lines on stderr.
fn death(status: ExitStatus, stderr: &[String], memory_limit: Option<u64>) -> String {
    use std::os::unix::process::ExitStatusExt;
    let last = stderr.iter().rev().find(|l| !l.trim().is_empty());
    // The first failed allocation; a second one may follow while the first is reported.
    let out_of_memory = stderr.iter().find(|l| l.contains("memory allocation of"));
    if let Some(line) = out_of_memory {
        let limit = memory_limit.map_or_else(
            || "the machine's".to_string(),
            |l| format!("limit {}", human_bytes(l)),
        );
        return format!("ran out of memory: {limit} ({})", line.trim());
    }
    let said = last.map(|l| format!(": {}", l.trim())).unwrap_or_default();
    match (status.signal(), status.code()) {
        (Some(libc::SIGKILL), _) => format!(
            "the worker process was killed (SIGKILL; the kernel's out-of-memory killer sends \
             it when the machine runs out of memory){said}"
        ),
        (Some(signal), _) => format!(
            "the worker process died of signal {signal} ({}){said}",
            signal_name(signal)
        ),
        (None, Some(code)) => format!("the worker process exited with status {code}{said}"),
        (None, None) => format!("the worker process ended{said}"),
    }
}

fn signal_name(signal: i32) -> &'static str {
    match signal {
        libc::SIGABRT => "SIGABRT, an abort",
        libc::SIGSEGV => "SIGSEGV, an invalid memory access",
        libc::SIGBUS => "SIGBUS",
        libc::SIGILL => "SIGILL",
        libc::SIGFPE => "SIGFPE",
        libc::SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::ExitStatusExt;

    #[test]
    fn frames_round_trip() {
        let mut bytes = Vec::new();
        write_message(&mut bytes, &Request::Run { job: "{}".into() }).unwrap();
        let block = Block {
            chunk: 3,
            column: 7,
            data: vec![1, 2, 3],
        };
        write_block(&mut bytes, &block).unwrap();
        let mut r = bytes.as_slice();
        let (kind, payload) = read_frame(&mut r, MAX_MESSAGE).unwrap().unwrap();
        assert_eq!(
            parse_message::<Request>(kind, &payload).unwrap(),
            Request::Run { job: "{}".into() }
        );
        let (kind, payload) = read_frame(&mut r, MAX_MESSAGE).unwrap().unwrap();
        assert_eq!(parse_block(kind, payload).unwrap(), block);
        assert!(
            read_frame(&mut r, MAX_MESSAGE).unwrap().is_none(),
            "end of stream"
        );
        // A truncated frame and an oversized one are errors.
        assert!(read_frame(&mut &bytes[..5], MAX_MESSAGE).is_err());
        assert!(read_frame(&mut bytes.as_slice(), 1).is_err());
    }

    /// Deaths in words: the allocation failure with the limit, a signal by name, an exit
    /// status with the last line the process wrote.
    #[test]
    fn deaths_are_explained() {
        let abort = ExitStatus::from_raw(libc::SIGABRT);
        let oom = death(
            abort,
            &["memory allocation of 80000000 bytes failed".into()],
            Some(1 << 30),
        );
        assert_eq!(
            oom,
            "ran out of memory: limit 1.0 GiB (memory allocation of 80000000 bytes failed)"
        );
        assert_eq!(
            death(abort, &[], None),
            "the worker process died of signal 6 (SIGABRT, an abort)"
        );
        let exit = ExitStatus::from_raw(3 << 8);
        assert_eq!(
            death(
                exit,
                &["first".into(), "last words".into(), " ".into()],
                None
            ),
            "the worker process exited with status 3: last words"
        );
        assert!(death(ExitStatus::from_raw(libc::SIGKILL), &[], None).contains("SIGKILL"));
    }
}
