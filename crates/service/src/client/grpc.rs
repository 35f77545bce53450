//! The gRPC client: the `meshdeploy.v1.Meshdeploy` service of [`crate::api::grpc`] (tonic),
//! its server streams read as [`GrpcEvents`], their series chunks assembled by
//! [`SeriesBuilder`].

use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};

use super::ClientError;
use super::error::error_chain;
use crate::api::grpc::pb;
use crate::api::grpc::pb::meshdeploy_client::MeshdeployClient;
use crate::tls::CaCert;
use meshdeploy_engine::output::{Column, Series};

/// Largest message the client accepts [bytes]: a series chunk of the default 500 rows is
/// far below it; a stream asked for very large chunks of a long series can reach it.
pub const MAX_MESSAGE: usize = 64 * 1024 * 1024;

/// A client of the gRPC API of one server. Cheap to clone (the channel is shared).
///
/// ```no_run
/// # async fn example() -> Result<(), meshdeploy_service::client::ClientError> {
/// use meshdeploy_service::api::grpc::pb;
/// use meshdeploy_service::client::{GrpcClient, SeriesBuilder};
///
/// let client = GrpcClient::connect("http://127.0.0.1:50051").await?;
/// let mut events = client.analyze(r#"{"truss": {"bays": 18}}"#, 0).await?;
/// let mut series = SeriesBuilder::default();
/// while let Some(event) = events.next().await? {
///     match event {
///         pb::job_event::Event::Chunk(chunk) => series.append(chunk)?,
///         pb::job_event::Event::Done(job) => assert_eq!(job.samples, series.rows() as u64),
///         pb::job_event::Event::Status(_) => {}
///     }
/// }
/// # Ok(())
/// # }
/// ```
#[derive(Debug, Clone)]
pub struct GrpcClient {
    inner: MeshdeployClient<Channel>,
    /// `Bearer <API key>`, sent as `authorization` metadata with every call.
    token: Option<tonic::metadata::MetadataValue<tonic::metadata::Ascii>>,
}

impl GrpcClient {
    /// Connects to the server at `url` (`http://host:port`, or `https://host:port` for
    /// TLS, trusting the system's root certificates).
    pub async fn connect(url: &str) -> Result<Self, ClientError> {
        Self::connect_with(url, None).await
    }

    /// Connects to the server at `url`; an `https://` server's certificate is checked
    /// against `ca` when given (a self-signed certificate or its CA), else against the
    /// system's root certificates.
    pub async fn connect_with(url: &str, ca: Option<&CaCert>) -> Result<Self, ClientError> {
        let invalid = |reason: String| ClientError::InvalidUrl {
            url: url.to_string(),
            reason,
        };
        let mut endpoint =
            Endpoint::from_shared(url.to_string()).map_err(|e| invalid(error_chain(&e)))?;
        match endpoint.uri().scheme_str() {
            Some("https") => {
                crate::tls::install_crypto_provider();
                let tls = match ca {
                    Some(ca) => {
                        ClientTlsConfig::new().ca_certificate(Certificate::from_pem(ca.pem()))
                    }
                    None => ClientTlsConfig::new().with_native_roots(),
                };
                endpoint = endpoint
                    .tls_config(tls)
                    .map_err(|e| ClientError::Tls(error_chain(&e)))?;
            }
            Some("http") => {}
            _ => return Err(invalid("not an http:// or https:// URL".into())),
        }
        let channel = endpoint.connect().await.map_err(transport_error)?;
        Ok(Self::new(channel))
    }

    /// A client over an open channel.
    pub fn new(channel: Channel) -> Self {
        Self {
            inner: MeshdeployClient::new(channel).max_decoding_message_size(MAX_MESSAGE),
            token: None,
        }
    }

    /// The same client, sending `token` (an API key) as `authorization: Bearer <token>`
    /// metadata with every call.
    pub fn with_token(mut self, token: &str) -> Result<Self, ClientError> {
        let value = format!("Bearer {token}")
            .parse()
            .map_err(|_| ClientError::Transport("the API key is not valid metadata".into()))?;
        self.token = Some(value);
        Ok(self)
    }

    fn authorized<T>(&self, message: T) -> tonic::Request<T> {
        let mut request = tonic::Request::new(message);
        if let Some(token) = &self.token {
            request
                .metadata_mut()
                .insert("authorization", token.clone());
        }
        request
    }

    /// The generated tonic client, for calls this wrapper does not cover.
    pub fn raw(&self) -> MeshdeployClient<Channel> {
        self.inner.clone()
    }

    /// Validates and enqueues one job (or attaches it, or answers from the cache).
    pub async fn submit(&self, job_json: &str) -> Result<pb::Job, ClientError> {
        let request = pb::SubmitJobRequest {
            job_json: job_json.to_string(),
        };
        Ok(self
            .raw()
            .submit_job(self.authorized(request))
            .await?
            .into_inner())
    }

    /// Validates every job, then enqueues all of them as one batch.
    pub async fn submit_batch(
        &self,
        jobs: Vec<String>,
    ) -> Result<pb::SubmitBatchResponse, ClientError> {
        let request = pb::SubmitBatchRequest { jobs_json: jobs };
        Ok(self
            .raw()
            .submit_batch(self.authorized(request))
            .await?
            .into_inner())
    }

    /// One job, with its summary once succeeded.
    pub async fn job(&self, id: &str) -> Result<pb::Job, ClientError> {
        let request = pb::GetJobRequest { id: id.to_string() };
        Ok(self
            .raw()
            .get_job(self.authorized(request))
            .await?
            .into_inner())
    }

    /// One page of jobs, newest first.
    pub async fn list(
        &self,
        request: pb::ListJobsRequest,
    ) -> Result<pb::ListJobsResponse, ClientError> {
        Ok(self
            .raw()
            .list_jobs(self.authorized(request))
            .await?
            .into_inner())
    }

    /// Cancels a job: a queued one at once, a running one within a second.
    pub async fn cancel(&self, id: &str) -> Result<pb::Job, ClientError> {
        let request = pb::CancelJobRequest { id: id.to_string() };
        Ok(self
            .raw()
            .cancel_job(self.authorized(request))
            .await?
            .into_inner())
    }

    /// Follows a job: progress, then the series in chunks of `chunk_rows` rows (0: the
    /// server's default of 500), then the job with its summary.
    pub async fn stream_series(
        &self,
        id: &str,
        chunk_rows: u32,
    ) -> Result<GrpcEvents, ClientError> {
        let request = pb::StreamSeriesRequest {
            id: id.to_string(),
            chunk_rows,
        };
        let stream = self
            .raw()
            .stream_series(self.authorized(request))
            .await?
            .into_inner();
        Ok(GrpcEvents { stream })
    }

    /// Submits a job and follows it in one call, as [`GrpcClient::stream_series`].
    pub async fn analyze(
        &self,
        job_json: &str,
        chunk_rows: u32,
    ) -> Result<GrpcEvents, ClientError> {
        let request = pb::AnalyzeRequest {
            job_json: job_json.to_string(),
            chunk_rows,
        };
        let stream = self
            .raw()
            .analyze(self.authorized(request))
            .await?
            .into_inner();
        Ok(GrpcEvents { stream })
    }
}

/// A connection failure, with the causes tonic keeps behind its own message.
fn transport_error(e: tonic::transport::Error) -> ClientError {
    ClientError::transport_chain(&e)
}

/// The events of one job's gRPC stream.
pub struct GrpcEvents {
    stream: tonic::Streaming<pb::JobEvent>,
}

impl GrpcEvents {
    /// The next event; `Ok(None)` when the stream ended with OK (a succeeded job), the
    /// stream's status as [`ClientError::Grpc`] otherwise (`CANCELLED` for a cancelled
    /// job, `ABORTED` for a failed one).
    pub async fn next(&mut self) -> Result<Option<pb::job_event::Event>, ClientError> {
        loop {
            match self.stream.message().await? {
                None => return Ok(None),
                Some(pb::JobEvent { event: Some(event) }) => return Ok(Some(event)),
                Some(pb::JobEvent { event: None }) => {}
            }
        }
    }
}

/// Assembles a [`Series`] from the chunks of a gRPC stream, checking that they are
/// contiguous and that every column keeps its type.
#[derive(Debug, Clone, Default)]
pub struct SeriesBuilder {
    columns: Vec<(String, Column)>,
}

impl SeriesBuilder {
    /// Rows assembled so far.
    pub fn rows(&self) -> usize {
        self.columns.first().map_or(0, |(_, c)| c.len())
    }

    /// Appends the next chunk; an error if it does not start where the last one ended, or
    /// if a column changes type.
    pub fn append(&mut self, chunk: pb::SeriesChunk) -> Result<(), ClientError> {
        let have = self.rows();
        if chunk.offset != have as u64 {
            return Err(ClientError::Decode(format!(
                "chunk at offset {} after {have} rows",
                chunk.offset
            )));
        }
        for (i, column) in chunk.columns.into_iter().enumerate() {
            let values = column.values.ok_or_else(|| {
                ClientError::Decode(format!("column {} without values", column.name))
            })?;
            if self.columns.len() <= i {
                let empty = match values {
                    pb::column::Values::F64(_) => Column::F64(Vec::new()),
                    pb::column::Values::Bool(_) => Column::Bool(Vec::new()),
                };
                self.columns.push((column.name.clone(), empty));
            }
            match (&mut self.columns[i].1, values) {
                (Column::F64(v), pb::column::Values::F64(more)) => v.extend(more.values),
                (Column::Bool(v), pb::column::Values::Bool(more)) => v.extend(more.values),
                _ => {
                    return Err(ClientError::Decode(format!(
                        "column {} changed type",
                        column.name
                    )));
                }
            }
        }
        Ok(())
    }

    /// The series assembled.
    pub fn finish(self) -> Series {
        let mut series = Series::new();
        for (name, column) in self.columns {
            series.push(name, column);
        }
        series
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(offset: u64, t: &[f64], even: &[bool]) -> pb::SeriesChunk {
        pb::SeriesChunk {
            offset,
            rows: t.len() as u64,
            columns: vec![
                pb::Column {
                    name: "t".into(),
                    values: Some(pb::column::Values::F64(pb::DoubleValues {
                        values: t.to_vec(),
                    })),
                },
                pb::Column {
                    name: "even".into(),
                    values: Some(pb::column::Values::Bool(pb::BoolValues {
                        values: even.to_vec(),
                    })),
                },
            ],
        }
    }

    #[test]
    fn contiguous_chunks_make_one_series_and_a_gap_is_refused() {
        let mut series = SeriesBuilder::default();
        series
            .append(chunk(0, &[0.0, 0.1], &[true, false]))
            .unwrap();
        series.append(chunk(2, &[0.2], &[true])).unwrap();
        assert!(series.append(chunk(5, &[0.5], &[false])).is_err());
        let series = series.finish();
        assert_eq!(series.f64("t"), Some(&[0.0, 0.1, 0.2][..]));
        assert_eq!(
            series.column("even"),
            Some(&Column::Bool(vec![true, false, true]))
        );
    }
}
