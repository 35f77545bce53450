//! Latency at a fixed request rate of fetching a finished job's summary, against the
//! service's target (at least 10,000 requests/s from 100 concurrent clients, p99 under
//! 10 ms), with an open-loop load generator that does not share a core with the server:
//!
//!     cargo bench --bench rest_load [-- DURATION_S [RATE [CONNECTIONS]]]
//!
//! (or `LOAD_DURATION`, `LOAD_RATE`, `LOAD_CONNECTIONS`; defaults 10 s, 10,000 requests/s,
//! 100 connections; `LOAD_SERVER_BIN` runs another build of the server instead).
//!
//! - Starts the release binary (`CARGO_BIN_EXE_meshdeploy`, built by `cargo bench`) as
//!   `serve` on free loopback ports with a temporary SQLite database and `RUST_LOG=warn`,
//!   pinned to CPU 0 before it starts (so its runtime sizes itself to that one core); this
//!   generator pins itself to CPU 1 and runs on a single-threaded tokio runtime.
//! - Submits `examples/paper-18-bay.json` and polls `GET /v1/jobs/{id}` until it succeeded.
//! - Then, for `GET /v1/jobs/{id}` and for `GET /healthz` (the harness's own floor): C
//!   keep-alive HTTP/1.1 connections (hyper), each sending one request every C/RATE seconds
//!   on a fixed schedule (a timerfd per connection: tokio's own timers have a resolution of
//!   1 ms), the connections' schedules staggered evenly. Open loop: each
//!   request's latency runs from its *scheduled* send time to the end of its response body,
//!   so a stalled server (or a late generator) shows up as latency instead of as fewer
//!   requests (no coordinated omission). Each response must be 200 with a non-empty body.
//!   The first 2 s are a warm-up, not counted.
//! - Prints the achieved rate, p50/p90/p99/p99.9/max, errors, how late the generator's
//!   requests went out after their scheduled time, the generator's and the server's CPU
//!   time and that of everything else on the machine (figures taken while something else
//!   ran are not this service's), the server's RSS before and after, and the load average;
//!   then stops the server with SIGTERM.
//!
//! Measure on an otherwise idle machine: a CPU-bound program running beside it (unpinned,
//! so on one of the two cores) puts its scheduler slices of a few milliseconds into the
//! tail, of the server and of the generator alike, and starves the generator at times.
//!
//! The load itself goes out as raw HTTP/1.1 (hyper) on connections this file controls;
//! the set-up (the finished job) goes through `meshdeploy::client`.

use std::net::SocketAddr;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::process::CommandExt;
use std::process::Stdio;
use std::time::Duration;

use bytes::Bytes;
use http_body_util::{BodyExt, Empty};
use hyper::client::conn::http1;
use hyper::{Request, StatusCode};
use hyper_util::rt::TokioIo;
use meshdeploy::client::RestClient;
use meshdeploy::store::JobStatus;
use tokio::io::unix::AsyncFd;
use tokio::net::TcpStream;

#[path = "../tests/service/common/limits.rs"]
#[allow(dead_code, reason = "the bench uses a part of the test harness")]
mod limits;
#[path = "../tests/service/common/process.rs"]
#[allow(dead_code, reason = "the bench uses a part of the test harness")]
mod process;

use process::{Serve, ServerProcess};

const WARMUP: Duration = Duration::from_secs(2);
/// A request not answered within this is an error.
const TIMEOUT: Duration = Duration::from_secs(5);
const SERVER_CPU: usize = 0;
const GENERATOR_CPU: usize = 1;

struct Args {
    duration: Duration,
    rate: f64,
    connections: usize,
}

fn args() -> Args {
    // `cargo bench` passes `--bench`; numbers are positional.
    let pos: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let pick = |i: usize, env: &str, default: f64| -> f64 {
        let v = pos
            .get(i)
            .cloned()
            .or_else(|| std::env::var(env).ok())
            .map(|s| {
                s.replace([',', '_'], "")
                    .parse::<f64>()
                    .unwrap_or_else(|_| panic!("{env}: not a number: {s:?}"))
            })
            .unwrap_or(default);
        assert!(v > 0.0, "{env} must be positive");
        v
    };
    Args {
        duration: Duration::from_secs_f64(pick(0, "LOAD_DURATION", 10.0)),
        rate: pick(1, "LOAD_RATE", 10_000.0),
        connections: pick(2, "LOAD_CONNECTIONS", 100.0) as usize,
    }
}

fn cpu_set(cpu: usize) -> libc::cpu_set_t {
    // SAFETY: cpu_set_t is a plain bit array; all zeros is the empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: cpu < CPU_SETSIZE (checked by the caller through `can_pin`).
    unsafe { libc::CPU_SET(cpu, &mut set) };
    set
}

/// Whether this process may run on both CPUs (and so can put the server and itself on one
/// each).
fn can_pin() -> Result<(), String> {
    // SAFETY: as in `cpu_set`.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: `set` is a valid cpu_set_t of the size passed.
    let rc = unsafe { libc::sched_getaffinity(0, size_of::<libc::cpu_set_t>(), &mut set) };
    if rc != 0 {
        return Err(format!(
            "sched_getaffinity: {}",
            std::io::Error::last_os_error()
        ));
    }
    // SAFETY: reads of a valid set with in-range indices.
    let (a, b) = unsafe {
        (
            libc::CPU_ISSET(SERVER_CPU, &set),
            libc::CPU_ISSET(GENERATOR_CPU, &set),
        )
    };
    if a && b {
        Ok(())
    } else {
        Err(format!(
            "CPUs {SERVER_CPU} and {GENERATOR_CPU} are not both available to this process"
        ))
    }
}

/// Pins the calling thread (and the threads it starts later) to `cpu`.
fn pin_self(cpu: usize) -> Result<(), String> {
    let set = cpu_set(cpu);
    // SAFETY: `set` is a valid cpu_set_t of the size passed; pid 0 is the calling thread.
    if unsafe { libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

/// The server under load and its database's directory.
struct Server {
    process: ServerProcess,
    _dir: tempfile::TempDir,
}

fn start_server(pin: bool) -> Server {
    let dir = tempfile::tempdir().expect("temporary directory");
    let database = format!("sqlite:{}", dir.path().join("load.db").display());
    let mut serve = Serve::new(&database);
    // LOAD_SERVER_BIN: another build of the server to compare with.
    if let Some(program) = std::env::var_os("LOAD_SERVER_BIN") {
        serve = serve.program(program);
    }
    let mut cmd = serve.command();
    cmd.stderr(Stdio::inherit());
    if pin {
        let set = cpu_set(SERVER_CPU);
        // SAFETY: between fork and exec only sched_setaffinity (a plain system call, async-
        // signal-safe) runs, on a set copied into the closure. A failure is not fatal here;
        // the affinity actually in force is printed after the start.
        unsafe {
            cmd.pre_exec(move || {
                libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set);
                Ok(())
            });
        }
    }
    Server {
        process: ServerProcess::start(cmd, None),
        _dir: dir,
    }
}

impl Server {
    fn pid(&self) -> u32 {
        self.process.child.id()
    }

    fn http(&self) -> SocketAddr {
        self.process.http_addr
    }

    /// SIGTERM, then waits for the exit.
    fn stop(&mut self) -> std::process::ExitStatus {
        self.process.signal(libc::SIGTERM);
        self.process.wait_exit()
    }
}

fn proc_status(pid: u32, key: &str) -> String {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix(key).map(|v| v.trim().to_string()))
        })
        .unwrap_or_else(|| "?".into())
}

fn rss_mb(pid: u32) -> String {
    let kb: Option<f64> = proc_status(pid, "VmRSS:")
        .split_whitespace()
        .next()
        .and_then(|v| v.parse().ok());
    kb.map_or_else(|| "?".into(), |kb| format!("{:.1} MB", kb / 1000.0))
}

/// User + system CPU time of a process (all its threads) [s].
fn process_cpu(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the parenthesised command: state is field 3, utime 14, stime 15.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| {
        f.get(i - 3)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    (ticks(14) + ticks(15)) / hz
}

/// User + system CPU time of this process [s].
fn own_cpu() -> f64 {
    // SAFETY: all zeros is a valid rusage; getrusage fills it.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `ru` is a valid rusage.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// CPU time of the whole machine (all CPUs) [s]: busy in processes (user, nice, system,
/// steal), and in interrupts (irq, softirq: loopback TCP's receive side mostly runs there).
fn machine_cpu() -> (f64, f64) {
    let stat = std::fs::read_to_string("/proc/stat").unwrap_or_default();
    let f: Vec<f64> = stat
        .lines()
        .next()
        .unwrap_or("")
        .split_whitespace()
        .skip(1)
        .filter_map(|v| v.parse().ok())
        .collect();
    // user nice system idle iowait irq softirq steal
    let at = |i: usize| f.get(i).copied().unwrap_or(0.0);
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    ((at(0) + at(1) + at(2) + at(7)) / hz, (at(5) + at(6)) / hz)
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

type Sender = http1::SendRequest<Empty<Bytes>>;

async fn connect(addr: SocketAddr) -> std::io::Result<Sender> {
    let stream = TcpStream::connect(addr).await?;
    stream.set_nodelay(true)?;
    let (sender, conn) = http1::handshake(TokioIo::new(stream))
        .await
        .map_err(std::io::Error::other)?;
    tokio::spawn(async move {
        let _ = conn.await;
    });
    Ok(sender)
}

/// One GET on an open connection: the status and the body's length.
async fn get(sender: &mut Sender, host: &str, path: &str) -> Result<(StatusCode, usize), String> {
    sender.ready().await.map_err(|e| e.to_string())?;
    let req = Request::get(path)
        .header(hyper::header::HOST, host)
        .body(Empty::new())
        .map_err(|e| e.to_string())?;
    let res = sender.send_request(req).await.map_err(|e| e.to_string())?;
    let status = res.status();
    let body = res
        .into_body()
        .collect()
        .await
        .map_err(|e| e.to_string())?
        .to_bytes();
    Ok((status, body.len()))
}

/// What one connection saw in the measured window.
#[derive(Default)]
struct Seen {
    /// Latency from the scheduled send time to the end of the body [us].
    latency_us: Vec<u32>,
    /// How late the request went out after its scheduled time [us]: the timer's wake-up,
    /// or the connection's previous request still unanswered.
    lag_us: Vec<u32>,
    /// Responses that ended within the window.
    done_in_window: usize,
    errors: usize,
    first_error: Option<String>,
}

/// CLOCK_MONOTONIC [ns].
fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// A timer of nanosecond resolution: a timerfd on the runtime's reactor. (tokio's own
/// timers tick in whole milliseconds and park in whole milliseconds: requests would go out
/// up to 2 ms after their scheduled time, and that lag would count as latency.)
struct Timer(AsyncFd<OwnedFd>);

impl Timer {
    fn new() -> std::io::Result<Self> {
        // SAFETY: plain system call; the returned descriptor is owned below.
        let fd = unsafe {
            libc::timerfd_create(
                libc::CLOCK_MONOTONIC,
                libc::TFD_NONBLOCK | libc::TFD_CLOEXEC,
            )
        };
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: `fd` is a fresh descriptor that nothing else owns; the OwnedFd keeps it
        // open for as long as the AsyncFd that owns it lives.
        unsafe { AsyncFd::register(OwnedFd::from_raw_fd(fd)) }
            .map(Self)
            .map_err(|e| std::io::Error::other(e.to_string()))
    }

    /// Returns at or (by the wake-up latency) after CLOCK_MONOTONIC `at_ns`.
    async fn sleep_until(&self, at_ns: u64) -> std::io::Result<()> {
        if now_ns() >= at_ns {
            return Ok(());
        }
        let spec = libc::itimerspec {
            it_interval: libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            },
            it_value: libc::timespec {
                tv_sec: (at_ns / 1_000_000_000) as libc::time_t,
                tv_nsec: (at_ns % 1_000_000_000) as libc::c_long,
            },
        };
        let fd = self.0.get_ref().as_raw_fd();
        // SAFETY: valid timerfd and itimerspec; the old value is not asked for.
        let rc = unsafe {
            libc::timerfd_settime(fd, libc::TFD_TIMER_ABSTIME, &spec, std::ptr::null_mut())
        };
        if rc != 0 {
            return Err(std::io::Error::last_os_error());
        }
        loop {
            let mut guard = self.0.readable().await?;
            let mut expirations = 0u64;
            // SAFETY: reads 8 bytes into a u64 from a valid timerfd.
            let n = unsafe { libc::read(fd, (&raw mut expirations).cast(), 8) };
            if n == 8 {
                // Not readable again before the next arming (after this), so the
                // readiness can go: the next wait then does not start with a read that
                // would block.
                guard.clear_ready();
                return Ok(());
            }
            let e = std::io::Error::last_os_error();
            if e.kind() != std::io::ErrorKind::WouldBlock {
                return Err(e);
            }
            guard.clear_ready();
        }
    }
}

struct Plan {
    addr: SocketAddr,
    path: String,
    /// CLOCK_MONOTONIC [ns]: start of the schedule (warm-up included), end of the warm-up,
    /// end of the schedule.
    start: u64,
    measure_from: u64,
    end: u64,
    /// Between two requests of one connection [ns].
    period: u64,
}

async fn connection(plan: std::rc::Rc<Plan>, mut sender: Sender, offset: u64) -> Seen {
    let host = plan.addr.to_string();
    let timer = Timer::new().expect("timerfd");
    let mut seen = Seen::default();
    let us = |ns: u64| (ns / 1000).min(u64::from(u32::MAX)) as u32;
    for k in 0u64.. {
        let scheduled = plan.start + offset + plan.period * k;
        if scheduled >= plan.end {
            break;
        }
        timer.sleep_until(scheduled).await.expect("timerfd");
        let sent = now_ns();
        let outcome = match tokio::time::timeout(TIMEOUT, get(&mut sender, &host, &plan.path)).await
        {
            Ok(Ok((status, len))) if status == StatusCode::OK && len > 0 => Ok(()),
            Ok(Ok((status, len))) => Err(format!("status {status}, {len}-byte body")),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(format!("no answer within {TIMEOUT:?}")),
        };
        let finished = now_ns();
        if outcome.is_err() {
            // A fresh connection for the next request (the old one may be mid-response).
            if let Ok(s) = connect(plan.addr).await {
                sender = s;
            }
        }
        if scheduled < plan.measure_from {
            continue;
        }
        if finished <= plan.end {
            seen.done_in_window += 1;
        }
        match outcome {
            Ok(()) => {
                seen.latency_us.push(us(finished - scheduled));
                seen.lag_us.push(us(sent - scheduled));
            }
            Err(e) => {
                seen.errors += 1;
                seen.first_error.get_or_insert(e);
            }
        }
    }
    seen
}

fn percentile(sorted: &[u32], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    f64::from(sorted[rank.clamp(1, sorted.len()) - 1]) / 1000.0
}

/// One phase: the load on `path`; prints its figures.
async fn phase(server: &Server, path: &str, what: &str, a: &Args) {
    let pid = server.pid();
    let c = a.connections;
    println!(
        "== {what}: GET {path}, {c} connections, {} requests/s, {:.0} s (+{:.0} s warm-up); load average {}",
        a.rate,
        a.duration.as_secs_f64(),
        WARMUP.as_secs_f64(),
        load_average()
    );
    let rss_before = rss_mb(pid);
    let mut senders = Vec::with_capacity(c);
    for _ in 0..c {
        senders.push(connect(server.http()).await.expect("connecting"));
    }
    let secs = |d: Duration| d.as_nanos() as u64;
    let start = now_ns() + 50_000_000;
    let plan = std::rc::Rc::new(Plan {
        addr: server.http(),
        path: path.to_string(),
        start,
        measure_from: start + secs(WARMUP),
        end: start + secs(WARMUP + a.duration),
        period: (c as f64 * 1e9 / a.rate) as u64,
    });
    let (cpu0, server_cpu0, machine0) = (own_cpu(), process_cpu(pid), machine_cpu());
    let local = tokio::task::LocalSet::new();
    let tasks: Vec<_> = senders
        .into_iter()
        .enumerate()
        .map(|(i, s)| {
            // Connection i starts at i/RATE: the union of the schedules is evenly spaced.
            let offset = (i as f64 * 1e9 / a.rate) as u64;
            local.spawn_local(connection(std::rc::Rc::clone(&plan), s, offset))
        })
        .collect();
    let seen = local
        .run_until(async move {
            let mut all = Vec::with_capacity(tasks.len());
            for t in tasks {
                all.push(t.await.expect("connection task"));
            }
            all
        })
        .await;
    let wall = (now_ns() - plan.start) as f64 * 1e-9;
    let (cpu, server_cpu) = (own_cpu() - cpu0, process_cpu(pid) - server_cpu0);
    let machine = machine_cpu();
    let others = (machine.0 - machine0.0 - cpu - server_cpu).max(0.0);
    let interrupts = machine.1 - machine0.1;

    let mut lat: Vec<u32> = seen
        .iter()
        .flat_map(|s| s.latency_us.iter().copied())
        .collect();
    let mut lag: Vec<u32> = seen.iter().flat_map(|s| s.lag_us.iter().copied()).collect();
    lat.sort_unstable();
    lag.sort_unstable();
    let errors: usize = seen.iter().map(|s| s.errors).sum();
    let done: usize = seen.iter().map(|s| s.done_in_window).sum();
    let first_error = seen.iter().find_map(|s| s.first_error.clone());
    println!(
        "achieved {:.0} requests/s ({} responses in the {:.0} s window; {} measured); errors {errors}{}",
        done as f64 / a.duration.as_secs_f64(),
        done,
        a.duration.as_secs_f64(),
        lat.len(),
        first_error.map_or_else(String::new, |e| format!(" (first: {e})"))
    );
    println!(
        "latency [ms]: p50 {:.2}  p90 {:.2}  p99 {:.2}  p99.9 {:.2}  max {:.2}",
        percentile(&lat, 50.0),
        percentile(&lat, 90.0),
        percentile(&lat, 99.0),
        percentile(&lat, 99.9),
        percentile(&lat, 100.0)
    );
    println!(
        "send delay after the scheduled time [ms] (included above): p50 {:.2}  p99 {:.2}  max {:.2}",
        percentile(&lag, 50.0),
        percentile(&lag, 99.0),
        percentile(&lag, 100.0)
    );
    println!(
        "CPU over {wall:.1} s [% of one core]: generator {:.0}, server {:.0}, interrupts (all) {:.0}, other processes {:.0}",
        100.0 * cpu / wall,
        100.0 * server_cpu / wall,
        100.0 * interrupts / wall,
        100.0 * others / wall
    );
    println!(
        "server RSS: {rss_before} before, {} after; load average {}",
        rss_mb(pid),
        load_average()
    );
}

/// Submits the paper example and waits (at most 30 s) until it succeeded; its id and the
/// size of its summary document.
async fn finished_job(http: SocketAddr) -> (String, usize) {
    let client = RestClient::new(&format!("http://{http}")).expect("the server's address");
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/paper-18-bay.json");
    let job = std::fs::read_to_string(path).expect("examples/paper-18-bay.json");
    let id = client.submit(&job).await.expect("POST /v1/jobs").id;
    let wait = client.wait_until(&id, |j| j.status.is_terminal());
    let done = tokio::time::timeout(Duration::from_secs(30), wait)
        .await
        .unwrap_or_else(|_| panic!("job {id} not done after 30 s"))
        .expect("GET /v1/jobs/{id}");
    assert_eq!(done.status, JobStatus::Succeeded, "job {id}: {done:?}");
    // The size of the document the load fetches, as the server sends it.
    let mut sender = connect(http).await.expect("connecting");
    let (status, size) = get(&mut sender, &http.to_string(), &format!("/v1/jobs/{id}"))
        .await
        .expect("GET /v1/jobs/{id}");
    assert_eq!(status, StatusCode::OK);
    (id, size)
}

fn main() {
    let a = args();
    let pin = match can_pin() {
        Ok(()) => true,
        Err(why) => {
            println!("not pinning (server and generator may share cores): {why}");
            false
        }
    };
    let mut server = start_server(pin);
    let pid = server.pid();
    if pin && let Err(why) = pin_self(GENERATOR_CPU) {
        println!("could not pin the generator to CPU {GENERATOR_CPU}: {why}");
    }
    let me = std::process::id();
    println!(
        "server pid {pid} at http://{} on CPUs {} ({} threads); generator on CPUs {}",
        server.http(),
        proc_status(pid, "Cpus_allowed_list:"),
        proc_status(pid, "Threads:"),
        proc_status(me, "Cpus_allowed_list:"),
    );
    println!("idle server RSS after start: {}", rss_mb(pid));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    rt.block_on(async {
        let (id, size) = finished_job(server.http()).await;
        println!("finished job {id}: summary document {size} bytes");
        phase(&server, &format!("/v1/jobs/{id}"), "job summary", &a).await;
        phase(&server, "/healthz", "floor", &a).await;
    });
    drop(rt);
    println!("server stopped: {}", server.stop());
}
