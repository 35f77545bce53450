//! `meshdeploy study STUDY.json --server URL`: the study computed by a running server
//! (`POST /v1/studies`), followed with a progress bar until it ends, its table then read
//! back in the form `--out` asks for.

use std::path::Path;
use std::time::Duration;

use indicatif::ProgressBar;
use serde_json::Value;

use super::CliError;
use meshdeploy_engine::study::{FrontierLine, PointKind, Row, StudySpec};
use meshdeploy_service::client::{ClientError, RestClient};
use meshdeploy_service::tls::CaCert;

/// How long the client waits in all for a busy server's `Retry-After` hints.
const PATIENCE: Duration = Duration::from_secs(600);
/// Interval of the progress polls.
const POLL: Duration = Duration::from_millis(100);

/// Where and how to reach the server.
pub struct Remote<'a> {
    pub server: &'a str,
    pub token: Option<&'a str>,
    pub ca_cert: Option<&'a Path>,
}

/// A study as the server computed it.
pub struct RemoteStudy {
    /// The study's final overview (`GET /v1/studies/{id}`).
    pub overview: Value,
    /// The JSON table (`{"name", "rows", "ranking", "frontier"}`), as the server wrote it.
    pub json: Vec<u8>,
    /// The CSV table, when asked for.
    pub csv: Option<Vec<u8>>,
    /// The rows, read back from the JSON table.
    pub rows: Vec<Row>,
    /// The frontier's lines, if the study has one.
    pub frontier: Option<Vec<FrontierLine>>,
}

fn server_error(server: &str, e: ClientError) -> CliError {
    match e {
        e @ ClientError::Problem(_) => CliError::Input(e.to_string()),
        other => CliError::Failure(format!("{server}: {other}")),
    }
}

/// Submits the study, follows it on `bar` (points done of all) and reads its table.
pub fn run(
    remote: &Remote,
    spec: &StudySpec,
    text: &str,
    want_csv: bool,
    bar: &ProgressBar,
) -> Result<RemoteStudy, CliError> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Failure(format!("starting the client: {e}")))?;
    runtime.block_on(async {
        let ca = remote
            .ca_cert
            .map(|p| CaCert::read(p).map_err(|e| CliError::Input(format!("--ca-cert: {e}"))))
            .transpose()?;
        let mut client = RestClient::connect_with(remote.server, ca.as_ref())
            .map_err(|e| CliError::Input(format!("--server: {e}")))?
            .with_poll_interval(POLL)
            .with_patience(PATIENCE);
        if let Some(token) = remote.token {
            client = client.with_token(token);
        }
        let err = |e| server_error(remote.server, e);
        let accepted = client.submit_study(text).await.map_err(err)?;
        let id = accepted["id"].as_str().unwrap_or_default().to_string();
        eprintln!(
            "study {id}: {} points, {} answered from the cache",
            accepted["points"], accepted["cached"]
        );
        let overview = client
            .wait_for_study(&id, |s| {
                bar.set_length(s["points"].as_u64().unwrap_or(0));
                bar.set_position(s["done"].as_u64().unwrap_or(0));
            })
            .await
            .map_err(err)?;
        let json = client.study_table(&id, "json").await.map_err(err)?;
        let csv = if want_csv {
            Some(client.study_table(&id, "csv").await.map_err(err)?)
        } else {
            None
        };
        let table: Value = serde_json::from_slice(&json).map_err(|e| {
            CliError::Failure(format!("{}: the table is not JSON: {e}", remote.server))
        })?;
        let rows = table["rows"]
            .as_array()
            .map(|rows| rows.iter().map(|r| row_of(spec, r)).collect())
            .unwrap_or_default();
        let frontier = table["frontier"]
            .get("lines")
            .and_then(|l| serde_json::from_value(l.clone()).ok());
        Ok(RemoteStudy {
            overview,
            json,
            csv,
            rows,
            frontier,
        })
    })
}

/// A row object of the server's table as a row.
fn row_of(spec: &StudySpec, v: &Value) -> Row {
    let text = |key: &str| v.get(key).and_then(Value::as_str).map(str::to_string);
    Row {
        index: v["index"].as_u64().unwrap_or(0) as usize,
        kind: serde_json::from_value(v["kind"].clone()).unwrap_or(PointKind::Grid),
        values: spec
            .axes
            .iter()
            .map(|a| v.get(&a.path).cloned().unwrap_or(Value::Null))
            .collect(),
        status: text("status").unwrap_or_default(),
        metrics: spec
            .columns()
            .iter()
            .map(|c| v.get(c).cloned().unwrap_or(Value::Null))
            .collect(),
        error: text("error"),
        warnings: v["warnings"]
            .as_array()
            .map(|w| {
                w.iter()
                    .filter_map(|s| s.as_str().map(str::to_string))
                    .collect()
            })
            .unwrap_or_default(),
        job_id: text("job_id"),
    }
}
