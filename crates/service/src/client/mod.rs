//! Clients of a running meshdeploy server: [`RestClient`] (HTTP/JSON, server-sent events)
//! and [`GrpcClient`] (`meshdeploy.v1`, server streams). Both speak the wire formats of
//! [`crate::api`] and nothing else; both report failures as one [`ClientError`], which
//! keeps what the server said: the problem document's `detail` and `field` over REST, the
//! status code, message and `retry-after` over gRPC.
//!
//! They serve the normal paths of `meshdeploy submit`, `meshdeploy jobs`, the benches and
//! the tests; a test that sends deliberately malformed bytes talks HTTP or gRPC itself.
//!
//! ```no_run
//! # async fn example() -> Result<(), meshdeploy_service::client::ClientError> {
//! use meshdeploy_service::client::RestClient;
//! use meshdeploy_service::store::JobStatus;
//!
//! let client = RestClient::new("http://127.0.0.1:8080")?;
//! let job = client.submit(r#"{"truss": {"bays": 18}}"#).await?;
//! let done = client.wait_until(&job.id, |j| j.status.is_terminal()).await?;
//! assert_eq!(done.status, JobStatus::Succeeded);
//! let series = client.series(&done.id).await?;
//! println!("{} samples", series.len());
//! # Ok(())
//! # }
//! ```

mod error;
pub mod grpc;
pub mod rest;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::store::JobStatus;
use meshdeploy_engine::output::Series;

pub use error::{ClientError, Problem};
pub use grpc::{GrpcClient, GrpcEvents, SeriesBuilder};
pub use rest::{Event, Events, RestClient};

/// Progress of a job, as `GET /v1/jobs/{id}` shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Current phase (`net_curve`, `time_series` or `actual_motion`); `None` before the
    /// first progress report.
    pub phase: Option<String>,
    /// Fraction of the whole job done, 0..=1.
    pub fraction: f64,
}

/// A job as the REST API shows it (the `JobView` document of `GET /v1/jobs/{id}`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Job {
    pub id: String,
    /// Parameter hash (SHA-256 hex of the normalised job and the model version).
    pub hash: String,
    pub status: JobStatus,
    /// The result came from the cache: nothing was computed for this submission.
    pub cached: bool,
    /// Only in submission answers: the submission joined an identical queued or running
    /// job, and this is that job.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attached: Option<bool>,
    pub name: Option<String>,
    pub batch_id: Option<String>,
    pub progress: Progress,
    /// Claims of the job by a worker so far.
    pub attempts: i64,
    /// A cancel was requested while the job was running.
    pub cancel_requested: bool,
    /// Milliseconds since the Unix epoch.
    pub created_at_ms: i64,
    pub started_at_ms: Option<i64>,
    pub finished_at_ms: Option<i64>,
    /// Samples of the series, once succeeded.
    pub samples: Option<i64>,
    /// The engine summary, once succeeded (in `GET /v1/jobs/{id}` answers and `done`
    /// events).
    pub summary: Option<Value>,
    /// Why the job failed or was cancelled.
    pub error: Option<String>,
}

/// A page of jobs, newest first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobPage {
    pub jobs: Vec<Job>,
    /// Pass as [`ListQuery::cursor`] for the next page; `None` on the last page.
    pub next_cursor: Option<String>,
}

/// The jobs of a batch, in submission order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Batch {
    pub batch_id: String,
    pub jobs: Vec<Job>,
}

/// A stored result, by parameter hash.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct StoredResult {
    pub hash: String,
    pub samples: i64,
    pub summary: Value,
    pub series: Series,
}

/// Which jobs [`RestClient::list`] asks for. The default is the server's: every status,
/// 100 jobs, the first page.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ListQuery {
    /// Only jobs of this status; `None` for all.
    pub status: Option<JobStatus>,
    /// Page size, 1..=1000; `None` for the server's default of 100.
    pub limit: Option<u32>,
    /// [`JobPage::next_cursor`] of the previous page; `None` for the first page.
    pub cursor: Option<String>,
}

/// A format of `GET /v1/jobs/{id}/series`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeriesFormat {
    /// `application/json`: one object of equal-length columns.
    Json,
    /// `text/csv`: a header line, then one line per sample.
    Csv,
    /// `application/x-ndjson`: one JSON object per sample.
    Ndjson,
}

impl SeriesFormat {
    /// The `format` query value.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Json => "json",
            Self::Csv => "csv",
            Self::Ndjson => "ndjson",
        }
    }
}

/// One `series` event of a REST event stream: rows `offset..offset + rows` of every
/// column.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct SeriesChunk {
    /// Index of the chunk's first sample.
    pub offset: usize,
    pub rows: usize,
    pub series: Series,
}
