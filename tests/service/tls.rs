//! TLS on both ports, with a self-signed certificate for `localhost` and 127.0.0.1 made
//! at test time (rcgen): jobs submitted over REST `https://` and over gRPC with TLS give
//! the same hashes, summaries and series as over plain HTTP; plain HTTP and plain gRPC to
//! the TLS ports get no answer; a client that does not trust the certificate gets a
//! certificate error; `meshdeploy serve --tls-cert --tls-key` serves `meshdeploy submit
//! --ca-cert` and `meshdeploy jobs` (`MESHDEPLOY_CA_CERT`); shutdown stays graceful.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use meshdeploy::api::grpc::pb;
use meshdeploy::client::{ClientError, GrpcClient, RestClient};
use meshdeploy::store::JobStatus;
use meshdeploy::tls::{CaCert, TlsConfig};
use serde_json::Value;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use crate::common::limits::{POLL, WAIT_LIMIT};
use crate::common::process::Serve;
use crate::common::*;

/// A self-signed certificate and its key (PEM) for `localhost` and 127.0.0.1.
struct SelfSigned {
    cert: String,
    key: String,
}

fn self_signed() -> SelfSigned {
    let made = rcgen::generate_simple_self_signed(vec!["localhost".into(), "127.0.0.1".into()])
        .expect("a self-signed certificate");
    SelfSigned {
        cert: made.cert.pem(),
        key: made.signing_key.serialize_pem(),
    }
}

impl SelfSigned {
    fn tls(&self) -> TlsConfig {
        TlsConfig::from_pem(
            Path::new("cert.pem"),
            self.cert.clone().into_bytes(),
            Path::new("key.pem"),
            self.key.clone().into_bytes(),
        )
        .expect("the certificate and key belong together")
    }

    fn ca(&self) -> CaCert {
        CaCert::from_pem(Path::new("cert.pem"), self.cert.clone().into_bytes()).unwrap()
    }

    /// Writes `cert.pem` and `key.pem` into `dir`.
    fn write(&self, dir: &Path) -> (PathBuf, PathBuf) {
        let (cert, key) = (dir.join("cert.pem"), dir.join("key.pem"));
        std::fs::write(&cert, &self.cert).unwrap();
        std::fs::write(&key, &self.key).unwrap();
        (cert, key)
    }
}

async fn tls_server(certificate: &SelfSigned) -> TestServer {
    let tls = certificate.tls();
    start_test_server(move |c| c.tls = Some(tls)).await
}

/// A REST client of `s` that trusts `ca`.
fn rest(s: &TestServer, ca: &CaCert) -> RestClient {
    RestClient::connect_with(&s.http, Some(ca))
        .unwrap()
        .with_poll_interval(POLL)
}

/// Polls the job over gRPC until it is terminal.
async fn grpc_wait_done(client: &GrpcClient, id: &str) -> pb::Job {
    let deadline = tokio::time::Instant::now() + WAIT_LIMIT;
    loop {
        let job = client.job(id).await.expect("GetJob over TLS");
        if job.status == pb::JobStatus::Succeeded as i32 {
            return job;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "job {id} not done within {WAIT_LIMIT:?}: {job:?}"
        );
        tokio::time::sleep(POLL).await;
    }
}

fn summary(json: &str) -> Value {
    serde_json::from_str(json).expect("the summary is JSON")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_rest_and_grpc_give_the_plain_servers_numbers() {
    let certificate = self_signed();
    let s = tls_server(&certificate).await;
    assert!(s.http.starts_with("https://127.0.0.1:"), "{}", s.http);
    assert!(s.grpc.starts_with("https://127.0.0.1:"), "{}", s.grpc);
    let plain = start_test_server(|_| {}).await;
    let ca = certificate.ca();

    // REST over https: 20 samples of x = 2 t^2, peak 2 (0.1 * 19)^2 = 7.22.
    let client = rest(&s, &ca);
    let submitted = client.submit(&job("quick", 20, 2.0)).await.unwrap();
    let done = wait_status(&client, &submitted.id, JobStatus::Succeeded).await;
    assert_eq!(done.samples, Some(20));
    let peak = done.summary.as_ref().unwrap()["peak_x"].as_f64().unwrap();
    assert!((peak - 7.22).abs() < 1e-12, "{peak}");
    let series = client.series(&done.id).await.unwrap();
    assert_eq!(series, expected_series(20, 2.0));
    let reference = plain.submit(&job("quick", 20, 2.0)).await;
    let reference = plain.wait_status(&reference.id, JobStatus::Succeeded).await;
    assert_eq!(done.hash, reference.hash);
    assert_eq!(done.summary, reference.summary);

    // The same name also verifies: the certificate is for localhost too.
    let by_name = format!(
        "https://localhost:{}",
        s.server.as_ref().unwrap().http_addr.port()
    );
    let named = RestClient::connect_with(&by_name, Some(&ca)).unwrap();
    assert_eq!(named.job(&done.id).await.unwrap().hash, done.hash);

    // gRPC over TLS: 30 samples of x = 1.5 t^2, peak 1.5 (0.1 * 29)^2 = 12.615.
    let grpc = GrpcClient::connect_with(&s.grpc, Some(&ca)).await.unwrap();
    let job_json = job("quick", 30, 1.5);
    let submitted = grpc.submit(&job_json).await.unwrap();
    let done = grpc_wait_done(&grpc, &submitted.id).await;
    assert_eq!(done.samples, 30);
    let numbers = summary(&done.summary_json);
    let peak = numbers["peak_x"].as_f64().unwrap();
    assert!((peak - 12.615).abs() < 1e-12, "{peak}");
    let reference = plain.grpc_client().await.submit(&job_json).await.unwrap();
    let reference = grpc_wait_done(&plain.grpc_client().await, &reference.id).await;
    assert_eq!(done.hash, reference.hash);
    assert_eq!(numbers, summary(&reference.summary_json));
    // The series streamed over TLS: every chunk arrives.
    let mut events = grpc.analyze(&job_json, 7).await.unwrap();
    let mut series = meshdeploy::client::SeriesBuilder::default();
    while let Some(event) = events.next().await.unwrap() {
        if let pb::job_event::Event::Chunk(chunk) = event {
            series.append(chunk).unwrap();
        }
    }
    assert_eq!(series.rows(), 30);

    // Graceful shutdown closes the TLS listeners: neither answers a TLS client trusting the
    // server's certificate any more. (Not a bare TCP connect: with the tests running in
    // parallel, another test's server may already listen on a freed port.)
    let (http, grpc_url) = (s.http.clone(), s.grpc.clone());
    tokio::time::timeout(Duration::from_secs(15), s.stop())
        .await
        .expect("the TLS server stops within 15 s");
    let after = RestClient::connect_with(&http, Some(&ca)).unwrap();
    assert!(
        after.job(&done.id).await.is_err(),
        "{http} still answers over TLS after shutdown"
    );
    match GrpcClient::connect_with(&grpc_url, Some(&ca)).await {
        Err(_) => {}
        Ok(client) => assert!(
            client.job(&done.id).await.is_err(),
            "{grpc_url} still answers over TLS after shutdown"
        ),
    }
    plain.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plain_http_and_grpc_to_the_tls_ports_get_no_answer() {
    let certificate = self_signed();
    let s = tls_server(&certificate).await;
    let server = s.server.as_ref().unwrap();
    let (http_addr, grpc_addr) = (server.http_addr, server.grpc_addr);

    // An HTTP client speaking plain HTTP gets no response, only a broken connection.
    let plain = raw_http()
        .get(format!("http://{http_addr}/healthz"))
        .timeout(Duration::from_secs(10))
        .send()
        .await;
    assert!(plain.is_err(), "plain HTTP got an answer: {plain:?}");
    let e = plain.unwrap_err();
    assert!(e.status().is_none() && !e.is_timeout(), "{e:?}");

    // The bytes of a plain request: what comes back is no HTTP response (at most a TLS
    // alert record) and the connection closes.
    for addr in [http_addr, grpc_addr] {
        let mut tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
        tcp.write_all(b"GET /healthz HTTP/1.1\r\nhost: x\r\n\r\n")
            .await
            .unwrap();
        let mut answer = Vec::new();
        tokio::time::timeout(Duration::from_secs(10), tcp.read_to_end(&mut answer))
            .await
            .expect("the server closes the connection")
            .ok();
        assert!(
            !String::from_utf8_lossy(&answer).contains("HTTP/1."),
            "{addr}: an HTTP answer to plain HTTP: {answer:?}"
        );
        assert!(answer.len() < 64, "{addr}: {} bytes answered", answer.len());
        if let Some(&first) = answer.first() {
            assert_eq!(first, 0x15, "{addr}: not a TLS alert record: {answer:?}");
        }
    }

    // A gRPC client without TLS gets no call through: the connection closes under it,
    // which its channel reports as one of these codes (no status came from the server).
    let call = async {
        let client = GrpcClient::connect(&format!("http://{grpc_addr}")).await?;
        client.job("x").await
    };
    match tokio::time::timeout(Duration::from_secs(10), call).await {
        Ok(Err(ClientError::Transport(_))) => {}
        Ok(Err(ClientError::Grpc { code, message, .. })) => assert!(
            matches!(
                code,
                tonic::Code::Unavailable
                    | tonic::Code::Unknown
                    | tonic::Code::Internal
                    | tonic::Code::Cancelled
            ),
            "{code:?}: {message}"
        ),
        other => panic!("plain gRPC to the TLS port: {other:?}"),
    }

    // The TLS port still serves TLS clients after those failed handshakes.
    let metrics = rest(&s, &certificate.ca()).metrics().await;
    assert!(metrics.is_ok(), "{metrics:?}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_does_not_trust_the_certificate_gets_a_certificate_error() {
    let certificate = self_signed();
    let s = tls_server(&certificate).await;
    let other = self_signed().ca();

    // Trusting another self-signed certificate, or the system's roots only.
    for (label, ca) in [("another CA", Some(&other)), ("system roots", None)] {
        let rest = RestClient::connect_with(&s.http, ca).unwrap();
        let e = rest.submit(&job("quick", 5, 1.0)).await.unwrap_err();
        let text = e.to_string();
        assert!(matches!(e, ClientError::Transport(_)), "{label}: {e:?}");
        assert!(text.contains("certificate"), "{label}: REST: {text}");

        let e = GrpcClient::connect_with(&s.grpc, ca).await.unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("certificate") || (ca.is_none() && text.contains("no native certs")),
            "{label}: gRPC: {text}"
        );
    }
    // Nothing was submitted.
    let trusted = rest(&s, &certificate.ca());
    assert!(
        trusted
            .list(&Default::default())
            .await
            .unwrap()
            .jobs
            .is_empty()
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_with_tls_files_serves_submit_and_jobs_with_ca_cert() {
    let dir = tempfile::tempdir().unwrap();
    let certificate = self_signed();
    let (cert, key) = certificate.write(dir.path());
    let database = format!("sqlite:{}", dir.path().join("jobs.db").display());
    let p = Serve::new(&database)
        .workers(1)
        .option("--tls-cert", cert.display())
        .option("--tls-key", key.display())
        .log(&dir.path().join("stderr.log"), "warn")
        .spawn();
    let https = format!("https://localhost:{}", p.http_addr.port());
    let grpcs = format!("https://localhost:{}", p.grpc_addr.port());
    let job_file = dir.path().join("paper.json");
    std::fs::write(&job_file, paper_job(200)).unwrap();
    let submit = |server: &str, grpc: bool, out: &str| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_meshdeploy"));
        cmd.args(["submit", "--quiet", "--server", server, "--ca-cert"])
            .arg(&cert)
            .arg("--out")
            .arg(dir.path().join(out))
            .arg(&job_file)
            .env_remove("MESHDEPLOY_CA_CERT")
            .env_remove("MESHDEPLOY_TOKEN");
        if grpc {
            cmd.arg("--grpc");
        }
        cmd.output().unwrap()
    };
    let over_rest = submit(&https, false, "rest");
    assert!(
        over_rest.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&over_rest.stderr),
        p.log()
    );
    let over_grpc = submit(&grpcs, true, "grpc");
    assert!(
        over_grpc.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&over_grpc.stderr),
        p.log()
    );
    let result = |out: &str| -> Value {
        let text = std::fs::read_to_string(dir.path().join(out).join("paper.json")).unwrap();
        serde_json::from_str(&text).unwrap()
    };
    let (a, b) = (result("rest"), result("grpc"));
    assert_eq!(a["summary"], b["summary"]);
    // Both carry the engine's own numbers.
    let reference = serde_json::to_value(reference_series(&paper_job(200))).unwrap();
    let driving_force = reference["driving_force"].as_array().unwrap();
    assert_eq!(driving_force.len(), 200);
    for (transport, written) in [("REST", &a), ("gRPC", &b)] {
        assert!(
            written["series"] == reference,
            "the series written over {transport} is not the engine's"
        );
    }

    // `jobs` with the CA from the environment; without it, a certificate error (exit 3).
    let jobs = |ca: Option<&Path>| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_meshdeploy"));
        cmd.args(["jobs", "--server", &https, "list"])
            .env_remove("MESHDEPLOY_TOKEN");
        match ca {
            Some(ca) => cmd.env("MESHDEPLOY_CA_CERT", ca),
            None => cmd.env_remove("MESHDEPLOY_CA_CERT"),
        };
        cmd.output().unwrap()
    };
    let listed = jobs(Some(&cert));
    assert!(
        listed.status.success(),
        "{}",
        String::from_utf8_lossy(&listed.stderr)
    );
    let lines = String::from_utf8(listed.stdout).unwrap();
    let jobs_listed: Vec<Value> = lines
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .filter(|j: &Value| j.get("id").is_some())
        .collect();
    // The gRPC submission of the same job was a cache hit of the REST one.
    assert_eq!(jobs_listed.len(), 2, "{lines}");
    assert!(
        jobs_listed.iter().all(|j| j["status"] == "succeeded"),
        "{lines}"
    );
    assert_eq!(jobs_listed[0]["hash"], jobs_listed[1]["hash"]);
    let refused = jobs(None);
    assert_eq!(refused.status.code(), Some(3));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("certificate"), "{stderr}");

    p.signal(libc::SIGTERM);
    let mut p = p;
    assert!(p.wait_exit().success(), "{}", p.log());
}
