//! The service's error codes, one table: each code's slug (the problem type
//! `urn:meshdeploy:problem:<slug>` users see), title, HTTP status and gRPC code in one row.
//! REST builds its `application/problem+json` documents from it ([`super::rest`]), gRPC its
//! statuses ([`super::grpc::status`]); [`Code::of`] gives a service error's code.

use axum::http::StatusCode;

use crate::service::ServiceError;

/// Declares [`Code`] and its accessors from rows `Variant => slug, title, HTTP, gRPC;`.
macro_rules! error_codes {
    ($( $(#[$doc:meta])* $code:ident => $slug:literal, $title:literal, $http:ident, $grpc:ident; )+) => {
        /// An error code of the service (see the module documentation).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum Code {
            $( $(#[$doc])* $code, )+
        }

        impl Code {
            /// Every code, in table order.
            pub const ALL: [Code; [$($slug),+].len()] = [$(Code::$code),+];

            /// The stable slug, the last part of the problem type.
            pub const fn slug(self) -> &'static str {
                match self { $( Code::$code => $slug, )+ }
            }

            /// The problem document's title.
            pub const fn title(self) -> &'static str {
                match self { $( Code::$code => $title, )+ }
            }

            /// The HTTP status of the REST answer.
            pub const fn http(self) -> StatusCode {
                match self { $( Code::$code => StatusCode::$http, )+ }
            }

            /// The status code of the gRPC answer.
            pub const fn grpc(self) -> tonic::Code {
                match self { $( Code::$code => tonic::Code::$grpc, )+ }
            }
        }
    };
}

error_codes! {
    /// Not JSON at all (or not UTF-8).
    MalformedJson => "malformed-json", "Malformed JSON", BAD_REQUEST, InvalidArgument;
    /// JSON, but not a valid job (or query value): the problem's `field` names it.
    InvalidJob => "invalid-job", "Invalid job", UNPROCESSABLE_ENTITY, InvalidArgument;
    /// Too many jobs queued or running; retry after the hint.
    QueueFull => "queue-full", "Queue full", TOO_MANY_REQUESTS, ResourceExhausted;
    /// No such job, batch, result or route.
    NotFound => "not-found", "Not found", NOT_FOUND, NotFound;
    /// The job exists but has no result (yet).
    NoResult => "no-result", "No result", CONFLICT, FailedPrecondition;
    /// The request conflicts with the job's state (cancelling a finished job).
    Conflict => "conflict", "Conflict with the job's state", CONFLICT, FailedPrecondition;
    /// The server is shutting down and takes no new jobs.
    ShuttingDown => "shutting-down", "Shutting down", SERVICE_UNAVAILABLE, Unavailable;
    /// The database cannot be reached (a lost connection, an outage); retry after the
    /// hint, nothing was accepted.
    DatabaseUnavailable => "database-unavailable", "Database unavailable", SERVICE_UNAVAILABLE, Unavailable;
    /// No API key, or one unknown or revoked.
    Unauthenticated => "unauthenticated", "Unauthenticated", UNAUTHORIZED, Unauthenticated;
    /// An API key without the request's scope.
    Forbidden => "forbidden", "Forbidden", FORBIDDEN, PermissionDenied;
    /// An API key over its request rate or its queue quota; retry after the hint.
    QuotaExceeded => "quota-exceeded", "Quota exceeded", TOO_MANY_REQUESTS, ResourceExhausted;
    /// A failure of the server or its database.
    Internal => "internal", "Internal error", INTERNAL_SERVER_ERROR, Internal;
    /// A request body over the limit (REST; gRPC refuses such a message itself).
    BodyTooLarge => "body-too-large", "Request body too large", PAYLOAD_TOO_LARGE, ResourceExhausted;
    /// A request body that could not be read (REST).
    BadBody => "bad-body", "Unreadable request body", BAD_REQUEST, InvalidArgument;
    /// Query parameters of the wrong type (REST).
    BadQuery => "bad-query", "Invalid query parameters", BAD_REQUEST, InvalidArgument;
}

/// The retry hint while the database is unreachable [s].
pub const DATABASE_RETRY_AFTER_SECS: u64 = 5;

impl Code {
    /// The code of a service error.
    pub fn of(e: &ServiceError) -> Code {
        match e {
            ServiceError::Malformed(_) => Code::MalformedJson,
            ServiceError::Invalid(_) => Code::InvalidJob,
            ServiceError::QueueFull { .. } => Code::QueueFull,
            ServiceError::NotFound(_) => Code::NotFound,
            ServiceError::NoResult(_) => Code::NoResult,
            ServiceError::Conflict(_) => Code::Conflict,
            ServiceError::ShuttingDown => Code::ShuttingDown,
            ServiceError::Unauthenticated(_) => Code::Unauthenticated,
            ServiceError::Forbidden(_) => Code::Forbidden,
            ServiceError::QuotaExceeded { .. } => Code::QuotaExceeded,
            ServiceError::Store(e) if e.is_transient() => Code::DatabaseUnavailable,
            ServiceError::Store(_) | ServiceError::Internal(_) => Code::Internal,
        }
    }

    /// The retry hint of an answer with this code to `e` [s]: a full queue's or a
    /// quota's own, or [`DATABASE_RETRY_AFTER_SECS`] while the database is unreachable.
    pub fn retry_after(e: &ServiceError) -> Option<u64> {
        match (e, Code::of(e)) {
            (
                ServiceError::QueueFull {
                    retry_after_secs, ..
                }
                | ServiceError::QuotaExceeded {
                    retry_after_secs, ..
                },
                _,
            ) => Some(*retry_after_secs),
            (_, Code::DatabaseUnavailable) => Some(DATABASE_RETRY_AFTER_SECS),
            _ => None,
        }
    }

    /// The problem type of REST answers, `urn:meshdeploy:problem:<slug>`.
    pub fn problem_type(self) -> String {
        format!("urn:meshdeploy:problem:{}", self.slug())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slugs_are_distinct_and_statuses_are_errors() {
        let slugs: std::collections::HashSet<&str> = Code::ALL.iter().map(|c| c.slug()).collect();
        assert_eq!(slugs.len(), Code::ALL.len());
        for code in Code::ALL {
            assert!(
                code.http().is_client_error() || code.http().is_server_error(),
                "{code:?}"
            );
            assert_ne!(code.grpc(), tonic::Code::Ok, "{code:?}");
        }
        assert_eq!(
            Code::InvalidJob.problem_type(),
            "urn:meshdeploy:problem:invalid-job"
        );
        assert_eq!(Code::QueueFull.http().as_u16(), 429);
    }
}
