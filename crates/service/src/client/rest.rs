//! The REST client: the `/v1` routes of [`crate::api::rest`] over HTTP/1.1 (reqwest), the
//! event stream of `GET /v1/jobs/{id}/events` parsed into [`Event`]s.

use std::pin::Pin;
use std::time::Duration;

use futures::{Stream, StreamExt};
use reqwest::Url;
use reqwest::header::{CONTENT_TYPE, RETRY_AFTER};
use serde::de::DeserializeOwned;

use super::error::error_chain;
use super::{
    Batch, ClientError, Job, JobPage, ListQuery, Problem, SeriesChunk, SeriesFormat, StoredResult,
};
use crate::tls::CaCert;
use meshdeploy_engine::output::Series;

/// Default interval between two polls of [`RestClient::wait_until`].
pub const DEFAULT_POLL: Duration = Duration::from_millis(100);

/// A client of the REST API of one server. Cheap to clone (the connection pool is shared).
///
/// ```no_run
/// # async fn example() -> Result<(), meshdeploy_service::client::ClientError> {
/// use meshdeploy_service::client::{Event, RestClient};
///
/// let client = RestClient::new("http://127.0.0.1:8080")?;
/// let job = client.submit(r#"{"truss": {"bays": 18}}"#).await?;
/// let mut events = client.events(&job.id, Some(500)).await?;
/// let mut rows = 0;
/// while let Some(event) = events.next().await {
///     match event? {
///         Event::Series(chunk) => rows += chunk.rows,
///         Event::Done(done) => assert_eq!(done.samples, Some(rows as i64)),
///         _ => {}
///     }
/// }
/// # Ok(())
/// # }
/// ```
#[derive(Debug, Clone)]
pub struct RestClient {
    http: reqwest::Client,
    base: Url,
    poll: Duration,
    /// An API key sent as `Authorization: Bearer` with every request.
    token: Option<String>,
    /// How long one request may wait in all for the server's `Retry-After` hints of 429
    /// answers (a full queue, a key over its quota) before the 429 is the answer.
    patience: Duration,
}

impl RestClient {
    /// A client of the server at `base` (`http://host:port` or, for TLS,
    /// `https://host:port`, optionally with a path prefix), with a connection pool of its
    /// own. An `https://` server's certificate is checked against the system's root
    /// certificates.
    pub fn new(base: &str) -> Result<Self, ClientError> {
        Self::connect_with(base, None)
    }

    /// A client of the server at `base`; an `https://` server's certificate is checked
    /// against `ca` when given (a self-signed certificate or its CA), else against the
    /// system's root certificates.
    pub fn connect_with(base: &str, ca: Option<&CaCert>) -> Result<Self, ClientError> {
        crate::tls::install_crypto_provider();
        let mut builder = reqwest::Client::builder();
        if let Some(ca) = ca {
            let certs = reqwest::Certificate::from_pem_bundle(ca.pem()).map_err(|e| {
                ClientError::Tls(format!("{}: {}", ca.path().display(), error_chain(&e)))
            })?;
            builder = builder.tls_certs_only(certs);
        }
        let http = builder
            .build()
            .map_err(|e| ClientError::Tls(error_chain(&e)))?;
        Self::with_http(base, http)
    }

    /// A client of the server at `base` that sends its requests through `http`. A
    /// `reqwest::Client` takes its TLS from the process's default crypto provider:
    /// [`crate::tls::install_crypto_provider`] installs it before the client is built.
    pub fn with_http(base: &str, http: reqwest::Client) -> Result<Self, ClientError> {
        let invalid = |reason: String| ClientError::InvalidUrl {
            url: base.to_string(),
            reason,
        };
        let base_url = Url::parse(base).map_err(|e| invalid(e.to_string()))?;
        if base_url.cannot_be_a_base() || !matches!(base_url.scheme(), "http" | "https") {
            return Err(invalid("not an http:// or https:// URL".into()));
        }
        Ok(Self {
            http,
            base: base_url,
            poll: DEFAULT_POLL,
            token: None,
            patience: Duration::ZERO,
        })
    }

    /// The same client, sending `token` (an API key) with every request.
    pub fn with_token(mut self, token: &str) -> Self {
        self.token = Some(token.to_string());
        self
    }

    fn request(&self, method: reqwest::Method, url: Url) -> reqwest::RequestBuilder {
        let request = self.http.request(method, url);
        match &self.token {
            Some(token) => request.bearer_auth(token),
            None => request,
        }
    }

    /// The same client, retrying a request the server answers 429 (a full queue, a key
    /// over its request rate or queue quota) after the answer's `Retry-After` (1 s
    /// without one), as long as the waits add up to at most `patience`. Such an answer
    /// accepted nothing, so retrying a submission cannot submit twice.
    pub fn with_patience(mut self, patience: Duration) -> Self {
        self.patience = patience;
        self
    }

    /// The same client, polling every `interval` in [`RestClient::wait_until`] (default
    /// [`DEFAULT_POLL`]).
    pub fn with_poll_interval(mut self, interval: Duration) -> Self {
        self.poll = interval;
        self
    }

    /// The server's base URL.
    pub fn base(&self) -> &Url {
        &self.base
    }

    /// The URL of the route made of `segments` (each one escaped as a path segment).
    fn url(&self, segments: &[&str]) -> Url {
        let mut url = self.base.clone();
        if let Ok(mut path) = url.path_segments_mut() {
            path.pop_if_empty().extend(segments);
        }
        url
    }

    /// Submits one job (the JSON job of `meshdeploy run`): queued, attached to an
    /// identical queued or running job, or answered from the cache.
    pub async fn submit(&self, job_json: &str) -> Result<Job, ClientError> {
        let request = self
            .request(reqwest::Method::POST, self.url(&["v1", "jobs"]))
            .header(CONTENT_TYPE, "application/json")
            .body(job_json.to_string());
        json(self.send(request).await?)
    }

    /// Submits several jobs as one batch (sent as a JSON array of the job texts). The
    /// server validates every job before it queues any; an invalid one is a 422 problem
    /// whose `field` is `jobs[i].<path>`.
    pub async fn submit_batch<S: AsRef<str>>(&self, jobs: &[S]) -> Result<Batch, ClientError> {
        let mut body = String::from("[");
        for (i, job) in jobs.iter().enumerate() {
            if i > 0 {
                body.push(',');
            }
            body.push_str(job.as_ref());
        }
        body.push(']');
        let request = self
            .request(reqwest::Method::POST, self.url(&["v1", "batches"]))
            .header(CONTENT_TYPE, "application/json")
            .body(body);
        json(self.send(request).await?)
    }

    /// The jobs of a batch, in submission order.
    pub async fn batch(&self, batch_id: &str) -> Result<Batch, ClientError> {
        json(
            self.send(self.request(reqwest::Method::GET, self.url(&["v1", "batches", batch_id])))
                .await?,
        )
    }

    /// One job, with its summary once succeeded.
    pub async fn job(&self, id: &str) -> Result<Job, ClientError> {
        json(
            self.send(self.request(reqwest::Method::GET, self.url(&["v1", "jobs", id])))
                .await?,
        )
    }

    /// One page of jobs, newest first.
    pub async fn list(&self, query: &ListQuery) -> Result<JobPage, ClientError> {
        let mut params: Vec<(&str, String)> = Vec::new();
        if let Some(status) = query.status {
            params.push(("status", status.as_str().to_string()));
        }
        if let Some(limit) = query.limit {
            params.push(("limit", limit.to_string()));
        }
        if let Some(cursor) = &query.cursor {
            params.push(("cursor", cursor.clone()));
        }
        let request = self
            .request(reqwest::Method::GET, self.url(&["v1", "jobs"]))
            .query(&params);
        json(self.send(request).await?)
    }

    /// Cancels a job: a queued one at once, a running one within a second. Answers the
    /// job as it is right after the request.
    pub async fn cancel(&self, id: &str) -> Result<Job, ClientError> {
        json(
            self.send(self.request(reqwest::Method::DELETE, self.url(&["v1", "jobs", id])))
                .await?,
        )
    }

    /// The series of a succeeded job.
    pub async fn series(&self, id: &str) -> Result<Series, ClientError> {
        json(self.series_bytes(id, SeriesFormat::Json).await?)
    }

    /// The series of a succeeded job as the server sends it in `format`.
    pub async fn series_text(&self, id: &str, format: SeriesFormat) -> Result<String, ClientError> {
        String::from_utf8(self.series_bytes(id, format).await?).map_err(ClientError::decode)
    }

    async fn series_bytes(&self, id: &str, format: SeriesFormat) -> Result<Vec<u8>, ClientError> {
        let request = self
            .request(
                reqwest::Method::GET,
                self.url(&["v1", "jobs", id, "series"]),
            )
            .query(&[("format", format.as_str())]);
        self.send(request).await
    }

    /// A stored result by parameter hash.
    pub async fn result(&self, hash: &str) -> Result<StoredResult, ClientError> {
        json(
            self.send(self.request(reqwest::Method::GET, self.url(&["v1", "results", hash])))
                .await?,
        )
    }

    /// Submits a design study (the JSON study of `meshdeploy study`): its answer
    /// (`{"id", "points", "cached", "to_compute", ...}`).
    pub async fn submit_study(&self, study_json: &str) -> Result<serde_json::Value, ClientError> {
        let request = self
            .request(reqwest::Method::POST, self.url(&["v1", "studies"]))
            .header(CONTENT_TYPE, "application/json")
            .body(study_json.to_string());
        json(self.send(request).await?)
    }

    /// A study's overview (`GET /v1/studies/{id}`): state, progress, counts, ranking,
    /// frontier.
    pub async fn study(&self, id: &str) -> Result<serde_json::Value, ClientError> {
        json(
            self.send(self.request(reqwest::Method::GET, self.url(&["v1", "studies", id])))
                .await?,
        )
    }

    /// Cancels a running study.
    pub async fn cancel_study(&self, id: &str) -> Result<serde_json::Value, ClientError> {
        json(
            self.send(self.request(reqwest::Method::DELETE, self.url(&["v1", "studies", id])))
                .await?,
        )
    }

    /// A study's table as the server writes it in `format` (`json`, `csv` or `ndjson`).
    pub async fn study_table(&self, id: &str, format: &str) -> Result<Vec<u8>, ClientError> {
        let request = self
            .request(
                reqwest::Method::GET,
                self.url(&["v1", "studies", id, "table"]),
            )
            .query(&[("format", format)]);
        self.send(request).await
    }

    /// Polls a study every poll interval, calling `progress` with each overview, until it
    /// is no longer running; answers that overview.
    pub async fn wait_for_study(
        &self,
        id: &str,
        progress: impl Fn(&serde_json::Value),
    ) -> Result<serde_json::Value, ClientError> {
        loop {
            let study = self.study(id).await?;
            progress(&study);
            if study["state"] != "running" {
                return Ok(study);
            }
            tokio::time::sleep(self.poll).await;
        }
    }

    /// The Prometheus metrics text of `GET /metrics`.
    pub async fn metrics(&self) -> Result<String, ClientError> {
        let bytes = self
            .send(self.request(reqwest::Method::GET, self.url(&["metrics"])))
            .await?;
        String::from_utf8(bytes).map_err(ClientError::decode)
    }

    /// Polls the job every poll interval until `done` holds for it; answers that state.
    /// Never gives up by itself: wrap it in a timeout where one is wanted.
    pub async fn wait_until(
        &self,
        id: &str,
        done: impl Fn(&Job) -> bool,
    ) -> Result<Job, ClientError> {
        loop {
            let job = self.job(id).await?;
            if done(&job) {
                return Ok(job);
            }
            tokio::time::sleep(self.poll).await;
        }
    }

    /// Follows a job's events (`GET /v1/jobs/{id}/events`): its progress while it runs,
    /// then for a succeeded job its series in chunks of at most `chunk_rows` rows
    /// (`None`: the server's default of 500) and `done`; for a failed or cancelled job
    /// [`Event::Ended`] instead.
    pub async fn events(&self, id: &str, chunk_rows: Option<usize>) -> Result<Events, ClientError> {
        let mut request = self.request(
            reqwest::Method::GET,
            self.url(&["v1", "jobs", id, "events"]),
        );
        if let Some(rows) = chunk_rows {
            request = request.query(&[("chunk_rows", rows)]);
        }
        let response = self.response(request).await?;
        Ok(Events {
            body: Box::pin(response.bytes_stream()),
            buffer: Vec::new(),
            ended: false,
        })
    }
}

impl RestClient {
    /// Sends a request; the body of a success, the problem of an error status.
    async fn send(&self, request: reqwest::RequestBuilder) -> Result<Vec<u8>, ClientError> {
        let response = self.response(request).await?;
        let body = response
            .bytes()
            .await
            .map_err(|e| ClientError::transport_chain(&e))?;
        Ok(body.to_vec())
    }

    /// Sends a request, again after each 429's hint within the client's patience; the
    /// response of a success, the problem of an error status.
    async fn response(
        &self,
        mut request: reqwest::RequestBuilder,
    ) -> Result<reqwest::Response, ClientError> {
        let mut waited = Duration::ZERO;
        loop {
            let again = request.try_clone();
            let response = request_send(request).await?;
            match success(response).await {
                Err(ClientError::Problem(problem)) if problem.status == 429 => {
                    let wait = Duration::from_secs(problem.retry_after.unwrap_or(1).max(1));
                    match again {
                        Some(next) if waited + wait <= self.patience => {
                            tokio::time::sleep(wait).await;
                            waited += wait;
                            request = next;
                        }
                        _ => return Err(ClientError::Problem(problem)),
                    }
                }
                other => return other,
            }
        }
    }
}

async fn request_send(request: reqwest::RequestBuilder) -> Result<reqwest::Response, ClientError> {
    request
        .send()
        .await
        .map_err(|e| ClientError::transport_chain(&e))
}

/// The response if its status is a success, else its problem.
async fn success(response: reqwest::Response) -> Result<reqwest::Response, ClientError> {
    let status = response.status();
    if status.is_success() {
        return Ok(response);
    }
    let retry_after = response
        .headers()
        .get(RETRY_AFTER)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse().ok());
    let body = response
        .bytes()
        .await
        .map_err(|e| ClientError::transport_chain(&e))?;
    Err(ClientError::Problem(Box::new(Problem::from_response(
        status.as_u16(),
        &body,
        retry_after,
    ))))
}

fn json<T: DeserializeOwned>(body: Vec<u8>) -> Result<T, ClientError> {
    serde_json::from_slice(&body).map_err(ClientError::decode)
}

/// One event of a job's REST event stream.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// `progress`: the job's status or progress changed.
    Progress(Job),
    /// `series`: the next rows of the series of a succeeded job.
    Series(SeriesChunk),
    /// `done`: the last event of a succeeded job, the job with its summary.
    Done(Job),
    /// `failed` or `cancelled`: the last event of a job that did not succeed.
    Ended(Job),
}

impl Event {
    /// The SSE event name (`progress`, `series`, `done`, or the status of an ended job).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Progress(_) => "progress",
            Self::Series(_) => "series",
            Self::Done(_) => "done",
            Self::Ended(job) => job.status.as_str(),
        }
    }
}

type ByteStream = Pin<Box<dyn Stream<Item = reqwest::Result<bytes::Bytes>> + Send>>;

/// The events of one job, in the order the server sends them ([`RestClient::events`]).
pub struct Events {
    body: ByteStream,
    /// Received bytes not yet parsed into an event.
    buffer: Vec<u8>,
    /// The server's stream reported an error: nothing follows.
    ended: bool,
}

impl Events {
    /// The next event; `None` once the server has closed the stream.
    pub async fn next(&mut self) -> Option<Result<Event, ClientError>> {
        if self.ended {
            return None;
        }
        loop {
            while let Some(block) = self.take_block() {
                if let Some(event) = parse_block(&block) {
                    self.ended = event.is_err();
                    return Some(event);
                }
            }
            match self.body.next().await {
                Some(Ok(bytes)) => self.buffer.extend_from_slice(&bytes),
                Some(Err(e)) => {
                    self.ended = true;
                    return Some(Err(ClientError::transport_chain(&e)));
                }
                None => return None,
            }
        }
    }

    /// The next complete event block (up to a blank line), without its terminator.
    fn take_block(&mut self) -> Option<String> {
        let end = self.buffer.windows(2).position(|w| w == b"\n\n")?;
        let block = String::from_utf8_lossy(&self.buffer[..end]).into_owned();
        self.buffer.drain(..end + 2);
        Some(block)
    }
}

/// The event of one SSE block; `None` for a block without data (a keep-alive comment).
fn parse_block(block: &str) -> Option<Result<Event, ClientError>> {
    let mut name = "message";
    let mut data = String::new();
    for line in block.lines() {
        if let Some(value) = line.strip_prefix("event:") {
            name = value.trim();
        } else if let Some(value) = line.strip_prefix("data:") {
            if !data.is_empty() {
                data.push('\n');
            }
            data.push_str(value.strip_prefix(' ').unwrap_or(value));
        }
    }
    if data.is_empty() {
        return None;
    }
    let job = |data: &str| serde_json::from_str::<Job>(data).map_err(ClientError::decode);
    Some(match name {
        "progress" => job(&data).map(Event::Progress),
        "series" => serde_json::from_str(&data)
            .map(Event::Series)
            .map_err(ClientError::decode),
        "done" => job(&data).map(Event::Done),
        "failed" | "cancelled" => job(&data).map(Event::Ended),
        "error" => Err(ClientError::Stream(data)),
        other => Err(ClientError::Decode(format!("unknown event {other:?}"))),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_event_block_with_several_data_lines_and_a_comment() {
        let block = ": keep-alive\nevent: error\ndata: first\ndata:second";
        match parse_block(block) {
            Some(Err(ClientError::Stream(text))) => assert_eq!(text, "first\nsecond"),
            other => panic!("{other:?}"),
        }
        assert!(parse_block(": keep-alive").is_none());
    }

    #[test]
    fn a_series_event_parses_into_its_chunk() {
        let block = "event: series\ndata: {\"offset\":3,\"rows\":2,\"series\":{\"t\":[0.3,0.4],\"even\":[false,true]}}";
        let Some(Ok(Event::Series(chunk))) = parse_block(block) else {
            panic!("not a series event")
        };
        assert_eq!((chunk.offset, chunk.rows), (3, 2));
        assert_eq!(chunk.series.f64("t"), Some(&[0.3, 0.4][..]));
    }

    #[test]
    fn route_segments_are_escaped() {
        let client = RestClient::new("http://127.0.0.1:9/prefix/").unwrap();
        let url = client.url(&["v1", "jobs", "a/b?c"]);
        assert_eq!(url.as_str(), "http://127.0.0.1:9/prefix/v1/jobs/a%2Fb%3Fc");
        assert!(RestClient::new("not a url").is_err());
    }
}
