//! The one error of the clients: what the server refused (with its own words), or why no
//! answer came.

use serde::Deserialize;

/// An RFC 9457 problem document as the REST API sends it (`application/problem+json`),
/// with the HTTP status and the `Retry-After` hint of the response that carried it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// HTTP status of the response.
    pub status: u16,
    /// Stable problem kind, `urn:meshdeploy:problem:<code>`; empty when the body was not a
    /// problem document.
    pub kind: String,
    /// Short title of the kind (`Invalid job`).
    pub title: String,
    /// What went wrong (`truss.bays: must be even, got 17`); the body's text when it was
    /// not a problem document.
    pub detail: String,
    /// JSON path of the offending field, for invalid jobs and queries.
    pub field: Option<String>,
    /// Seconds to wait before retrying (`Retry-After`, sent with 429).
    pub retry_after: Option<u64>,
}

/// The body of a problem document.
#[derive(Deserialize)]
struct ProblemBody {
    #[serde(rename = "type", default)]
    kind: String,
    #[serde(default)]
    title: String,
    #[serde(default)]
    detail: String,
    #[serde(default)]
    field: Option<String>,
}

/// Longest piece of a non-problem error body kept in [`Problem::detail`] [bytes].
const DETAIL_LIMIT: usize = 500;

impl Problem {
    /// The problem of an error response: its problem document, or its text when the body
    /// is not one.
    pub(crate) fn from_response(status: u16, body: &[u8], retry_after: Option<u64>) -> Self {
        match serde_json::from_slice::<ProblemBody>(body) {
            Ok(p) => Self {
                status,
                kind: p.kind,
                title: p.title,
                detail: p.detail,
                field: p.field,
                retry_after,
            },
            Err(_) => {
                let text = String::from_utf8_lossy(body);
                let mut end = text.len().min(DETAIL_LIMIT);
                while !text.is_char_boundary(end) {
                    end -= 1;
                }
                Self {
                    status,
                    kind: String::new(),
                    title: String::new(),
                    detail: text[..end].trim().to_string(),
                    field: None,
                    retry_after,
                }
            }
        }
    }

    /// The `<code>` of [`Problem::kind`] (`invalid-job`), if it is one of the API's.
    pub fn code(&self) -> Option<&str> {
        self.kind.strip_prefix("urn:meshdeploy:problem:")
    }
}

/// A failed request of [`super::RestClient`] or [`super::GrpcClient`].
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The server URL does not parse.
    #[error("invalid server URL {url:?}: {reason}")]
    InvalidUrl { url: String, reason: String },
    /// No answer: the server cannot be reached, or the connection broke.
    #[error("cannot reach the server: {0}")]
    Transport(String),
    /// The REST API answered with an error status and this problem.
    #[error("{} {}: {}", .0.status, .0.title, .0.detail)]
    Problem(Box<Problem>),
    /// The gRPC API answered with a status other than OK.
    #[error("{code:?}: {message}")]
    Grpc {
        code: tonic::Code,
        message: String,
        /// Seconds to wait before retrying (`retry-after` metadata, sent with
        /// `RESOURCE_EXHAUSTED`).
        retry_after: Option<u64>,
    },
    /// The server's event stream reported an error and ended.
    #[error("the event stream ended with an error: {0}")]
    Stream(String),
    /// The answer is not what the API sends.
    #[error("unexpected answer from the server: {0}")]
    Decode(String),
    /// The client's TLS cannot be set up with the certificates it was given.
    #[error("TLS: {0}")]
    Tls(String),
}

impl ClientError {
    /// [`ClientError::Transport`] of an error and its sources.
    pub(crate) fn transport_chain(e: &(dyn std::error::Error + 'static)) -> Self {
        Self::Transport(error_chain(e))
    }

    pub(crate) fn decode(e: impl std::fmt::Display) -> Self {
        Self::Decode(e.to_string())
    }

    /// The problem document, for errors the REST API answered with.
    pub fn problem(&self) -> Option<&Problem> {
        match self {
            Self::Problem(p) => Some(p),
            _ => None,
        }
    }

    /// The status code, for errors the gRPC API answered with.
    pub fn grpc_code(&self) -> Option<tonic::Code> {
        match self {
            Self::Grpc { code, .. } => Some(*code),
            _ => None,
        }
    }

    /// The server's own words: the problem's `detail`, or the gRPC status message.
    pub fn detail(&self) -> Option<&str> {
        match self {
            Self::Problem(p) => Some(&p.detail),
            Self::Grpc { message, .. } => Some(message),
            _ => None,
        }
    }
}

/// An error and its sources, each once (`error sending request: client error (Connect):
/// invalid peer certificate: UnknownIssuer`).
pub(crate) fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(cause) = source {
        let cause_text = cause.to_string();
        if !text.ends_with(&cause_text) {
            text.push_str(": ");
            text.push_str(&cause_text);
        }
        source = cause.source();
    }
    text
}

impl From<tonic::Status> for ClientError {
    fn from(s: tonic::Status) -> Self {
        let retry_after = s
            .metadata()
            .get("retry-after")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.parse().ok());
        Self::Grpc {
            code: s.code(),
            message: s.message().to_string(),
            retry_after,
        }
    }
}
