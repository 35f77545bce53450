//! The TLS options without a running server: `serve` takes `--tls-cert` and `--tls-key`
//! together or not at all, and names the flag that is missing; a certificate or key file
//! that cannot be read, holds no certificate or key, or whose key is not the
//! certificate's, is an error naming the file (exit status 2, before anything listens);
//! `--ca-cert` of the client commands likewise.

use std::path::Path;
use std::process::{Command, Output};

fn bin() -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_meshdeploy"));
    for var in [
        "MESHDEPLOY_TLS_CERT",
        "MESHDEPLOY_TLS_KEY",
        "MESHDEPLOY_CA_CERT",
        "MESHDEPLOY_DATABASE",
        "MESHDEPLOY_HTTP",
        "MESHDEPLOY_GRPC",
    ] {
        cmd.env_remove(var);
    }
    cmd
}

/// `meshdeploy serve --tls-cert CERT --tls-key KEY` on ephemeral ports and a database in
/// `dir`.
fn serve(dir: &Path, cert: &Path, key: &Path) -> Output {
    let database = format!("sqlite:{}", dir.join("jobs.db").display());
    bin()
        .args(["serve", "--http", "127.0.0.1:0", "--grpc", "127.0.0.1:0"])
        .args(["--database", &database])
        .arg("--tls-cert")
        .arg(cert)
        .arg("--tls-key")
        .arg(key)
        .output()
        .expect("meshdeploy serve")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn assert_usage_error(out: &Output, needles: &[&str]) {
    let text = stderr(out);
    assert_eq!(out.status.code(), Some(2), "{text}");
    for needle in needles {
        assert!(text.contains(needle), "{needle:?} not in: {text}");
    }
    assert!(out.stdout.is_empty(), "nothing listened: {:?}", out.stdout);
}

#[test]
fn serve_wants_both_tls_flags_or_neither() {
    let dir = tempfile::tempdir().unwrap();
    let made = rcgen::generate_simple_self_signed(vec!["localhost".into()]).unwrap();
    let (cert, key) = (dir.path().join("cert.pem"), dir.path().join("server.key"));
    std::fs::write(&cert, made.cert.pem()).unwrap();
    std::fs::write(&key, made.signing_key.serialize_pem()).unwrap();

    let only_cert = bin()
        .args(["serve", "--http", "127.0.0.1:0", "--grpc", "127.0.0.1:0"])
        .arg("--tls-cert")
        .arg(&cert)
        .output()
        .unwrap();
    assert_usage_error(&only_cert, &["--tls-key"]);
    let only_key = bin()
        .args(["serve", "--http", "127.0.0.1:0", "--grpc", "127.0.0.1:0"])
        .arg("--tls-key")
        .arg(&key)
        .output()
        .unwrap();
    assert_usage_error(&only_key, &["--tls-cert"]);
    assert!(!dir.path().join("jobs.db").exists());
}

#[test]
fn unusable_tls_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let made = rcgen::generate_simple_self_signed(vec!["localhost".into()]).unwrap();
    let other = rcgen::generate_simple_self_signed(vec!["localhost".into()]).unwrap();
    let cert = d.join("cert.pem");
    let key = d.join("server.key");
    let other_key = d.join("other.key");
    let text = d.join("notes.pem");
    std::fs::write(&cert, made.cert.pem()).unwrap();
    std::fs::write(&key, made.signing_key.serialize_pem()).unwrap();
    std::fs::write(&other_key, other.signing_key.serialize_pem()).unwrap();
    std::fs::write(&text, "no PEM here\n").unwrap();
    let missing = d.join("missing.pem");
    let missing_key = d.join("missing.key");

    let named = |out: Output, flag: &str, file: &Path, what: &str| {
        assert_usage_error(&out, &[flag, &file.display().to_string(), what]);
    };
    named(
        serve(d, &missing, &key),
        "--tls-cert",
        &missing,
        "cannot read",
    );
    named(
        serve(d, &cert, &missing_key),
        "--tls-key",
        &missing_key,
        "cannot read",
    );
    named(serve(d, &text, &key), "TLS", &text, "no PEM certificate");
    // A certificate is no key.
    let cert_as_key = d.join("cert-copy.key");
    std::fs::copy(&cert, &cert_as_key).unwrap();
    named(
        serve(d, &cert, &cert_as_key),
        "TLS",
        &cert_as_key,
        "no PEM private key",
    );
    // Another certificate's key.
    named(serve(d, &cert, &other_key), "TLS", &other_key, "cert.pem");
    assert!(!d.join("jobs.db").exists(), "no database was opened");

    // The client commands' --ca-cert.
    let jobs = bin()
        .args(["jobs", "--server", "https://127.0.0.1:9", "--ca-cert"])
        .arg(&missing)
        .args(["get", "x"])
        .output()
        .unwrap();
    assert_usage_error(&jobs, &["--ca-cert", &missing.display().to_string()]);
    let job = d.join("job.json");
    std::fs::write(&job, "{}").unwrap();
    let submit = bin()
        .args([
            "submit",
            "--quiet",
            "--server",
            "https://127.0.0.1:9",
            "--ca-cert",
        ])
        .arg(&text)
        .arg("--out")
        .arg(d.join("out"))
        .arg(&job)
        .output()
        .unwrap();
    assert_usage_error(
        &submit,
        &[
            "--ca-cert",
            &text.display().to_string(),
            "no PEM certificate",
        ],
    );
}
