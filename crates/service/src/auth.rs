//! API keys: who may use the service, for which tenant, with which scopes.
//!
//! A key's token is `mdk_<id>_<secret>`: `id` (12 hex digits) names the key in listings
//! and revocations, `secret` is 256 bits of randomness (as 64 hex digits). The token is
//! shown once, when `meshdeploy keys create` makes it; the store keeps only its SHA-256
//! ([`token_hash`]), by which a request's token is looked up, so a copy of the database
//! gives no usable token.
//!
//! With [`AuthMode::Required`] every request but the open ones (`/healthz`, `/readyz`,
//! `/openapi.json`, the dashboard's `GET /` and `GET /ui/...`, gRPC health and reflection)
//! carries a token (REST: `Authorization: Bearer <token>`; gRPC: the `authorization`
//! metadata, same form), and the
//! [`Authenticator`] answers 401 / `UNAUTHENTICATED` for a missing, unknown or revoked
//! key and 403 / `PERMISSION_DENIED` for a key without the request's [`Scope`].
//!
//! A key reaches the jobs of its tenant only ([`Principal::tenant`]), and it has quotas
//! ([`Quotas`]): requests per second, checked here per instance (a token bucket of one
//! second's requests, answered 429 / `RESOURCE_EXHAUSTED` with a retry hint beyond it),
//! and queued plus running jobs, checked by the service at submission.

use std::collections::HashMap;
use std::num::NonZeroU32;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::http::Method;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::service::ServiceError;
use crate::store::Store;

meshdeploy_engine::named_enum! {
    /// What a key may do.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
    pub enum Scope {
        /// Submit and cancel jobs.
        Submit => "submit",
        /// Read jobs, results, series and events.
        Read => "read",
        /// Operate the server: metrics.
        Admin => "admin",
    }
}

/// A key as the store lists it (never its token).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ApiKey {
    pub id: String,
    pub tenant: String,
    pub scopes: Vec<Scope>,
    /// Milliseconds since the Unix epoch.
    pub created_at: i64,
    pub revoked_at: Option<i64>,
    /// The key's own request rate [requests/s]; `None`: the server's default.
    pub rate_limit: Option<f64>,
    /// The key's own limit of queued plus running jobs; `None`: the server's default.
    pub queue_limit: Option<i64>,
}

impl ApiKey {
    /// The scopes as the store keeps them: comma-separated names.
    pub fn scopes_text(&self) -> String {
        self.scopes
            .iter()
            .map(|s| s.as_str())
            .collect::<Vec<_>>()
            .join(",")
    }
}

/// Why a key cannot be made as asked.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct KeyError {
    pub field: &'static str,
    pub message: String,
}

/// Longest tenant name.
pub const MAX_TENANT: usize = 64;

/// Checks a tenant name: 1 to [`MAX_TENANT`] letters, digits, `-`, `_` or `.`.
pub fn check_tenant(tenant: &str) -> Result<(), KeyError> {
    let ok = !tenant.is_empty()
        && tenant.len() <= MAX_TENANT
        && tenant
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if ok {
        Ok(())
    } else {
        Err(KeyError {
            field: "tenant",
            message: format!(
                "must be 1 to {MAX_TENANT} letters, digits, '-', '_' or '.', got {tenant:?}"
            ),
        })
    }
}

/// Parses comma-separated scope names (`submit,read`), at least one, each once.
pub fn parse_scopes(text: &str) -> Result<Vec<Scope>, KeyError> {
    let mut scopes = Vec::new();
    for name in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let scope: Scope = name.parse().map_err(|_| KeyError {
            field: "scope",
            message: format!("unknown scope {name:?}; the scopes are submit, read and admin"),
        })?;
        if !scopes.contains(&scope) {
            scopes.push(scope);
        }
    }
    if scopes.is_empty() {
        return Err(KeyError {
            field: "scope",
            message: "name at least one scope: submit, read, admin".into(),
        });
    }
    scopes.sort();
    Ok(scopes)
}

/// The hex SHA-256 of a token, as the store keeps it.
pub fn token_hash(token: &str) -> String {
    hex::encode(Sha256::digest(token.as_bytes()))
}

/// A new key for `tenant` with `scopes`, created at `now_ms`: the key, its token (to show
/// once) and the token's hash (to store).
pub fn generate(
    tenant: &str,
    scopes: Vec<Scope>,
    own: Quotas<Option<f64>, Option<i64>>,
    now_ms: i64,
) -> Result<(ApiKey, String, String), KeyError> {
    check_tenant(tenant)?;
    if let Some(rate) = own.rate {
        check_rate(rate).map_err(|message| KeyError {
            field: "rate",
            message,
        })?;
    }
    if let Some(queue) = own.queue {
        check_queue(queue).map_err(|message| KeyError {
            field: "queue",
            message,
        })?;
    }
    let id = uuid::Uuid::new_v4().simple().to_string()[..12].to_string();
    let secret = format!(
        "{}{}",
        uuid::Uuid::new_v4().simple(),
        uuid::Uuid::new_v4().simple()
    );
    let token = format!("mdk_{id}_{secret}");
    let hash = token_hash(&token);
    let key = ApiKey {
        id,
        tenant: tenant.to_string(),
        scopes,
        created_at: now_ms,
        revoked_at: None,
        rate_limit: own.rate,
        queue_limit: own.queue,
    };
    Ok((key, token, hash))
}

/// A key's quotas: requests per second and queued plus running jobs. The server's
/// defaults are `Quotas<f64, i64>`; a key's own, each optional, `Quotas<Option<f64>,
/// Option<i64>>`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Quotas<R = f64, Q = i64> {
    /// Requests per second [1/s]; a burst of one second's requests (at least one) passes.
    pub rate: R,
    /// Queued plus running jobs.
    pub queue: Q,
}

impl Quotas {
    /// The server's defaults: 50 requests per second, 200 active jobs per key.
    pub const DEFAULT: Quotas = Quotas {
        rate: 50.0,
        queue: 200,
    };

    /// A key's quotas: its own where it has them, these defaults otherwise.
    pub fn of(&self, key: &ApiKey) -> Quotas {
        Quotas {
            rate: key.rate_limit.unwrap_or(self.rate),
            queue: key.queue_limit.unwrap_or(self.queue),
        }
    }
}

/// Highest request rate a quota may state [1/s].
pub const MAX_RATE: f64 = 1e6;

/// Lowest request rate a quota may state [1/s]: one request a day.
pub const MIN_RATE: f64 = 1.0 / 86_400.0;

/// Checks a request rate [1/s]: from [`MIN_RATE`] (one a day) to [`MAX_RATE`].
pub fn check_rate(rate: f64) -> Result<(), String> {
    if (MIN_RATE..=MAX_RATE).contains(&rate) {
        Ok(())
    } else {
        Err(format!(
            "must be a number of requests per second from 1/86400 (one a day) to {MAX_RATE:e}, \
             got {rate}"
        ))
    }
}

/// Checks a queue quota: at least one job.
pub fn check_queue(queue: i64) -> Result<(), String> {
    if queue >= 1 {
        Ok(())
    } else {
        Err(format!("must be at least 1 job, got {queue}"))
    }
}

/// Whether a server asks for keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AuthMode {
    /// Every request is let in (a server on loopback, or behind a proxy that
    /// authenticates).
    #[default]
    Off,
    /// Every request but the open ones needs a key with its scope.
    Required,
}

/// Who made a request: the key, its tenant and its scopes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Principal {
    pub key_id: String,
    pub tenant: String,
    pub scopes: Vec<Scope>,
    /// Most queued plus running jobs of this key.
    pub queue_limit: i64,
}

/// How long a looked-up key is trusted before the store is asked again: a revocation
/// takes effect within this time on every instance.
pub const KEY_CACHE: Duration = Duration::from_secs(2);

/// Most looked-up tokens kept (the map is emptied when full).
const KEY_CACHE_ENTRIES: usize = 10_000;

type Limiter = governor::DefaultDirectRateLimiter;

/// Checks the tokens of requests against the store's keys, and their request rates.
pub struct Authenticator {
    mode: AuthMode,
    store: Arc<dyn Store>,
    quotas: Quotas,
    /// Looked-up token hashes: when, and the key found (`None`: no such key).
    cache: Mutex<HashMap<String, (Instant, Option<ApiKey>)>>,
    /// Each key's token bucket, by key id, with the rate it was made for.
    limiters: Mutex<HashMap<String, (f64, Arc<Limiter>)>>,
}

impl Authenticator {
    /// Checks keys if `mode` asks for them, with `quotas` for keys without their own.
    pub fn new(mode: AuthMode, store: Arc<dyn Store>, quotas: Quotas) -> Self {
        Self {
            mode,
            store,
            quotas,
            cache: Mutex::new(HashMap::new()),
            limiters: Mutex::new(HashMap::new()),
        }
    }

    /// Takes one request from key `id`'s bucket (`rate` requests per second, a burst of
    /// one second's): the seconds to wait if it is empty.
    fn throttle(&self, id: &str, rate: f64) -> Option<f64> {
        let limiter = {
            let mut limiters = crate::service::lock(&self.limiters);
            if limiters.len() >= KEY_CACHE_ENTRIES && !limiters.contains_key(id) {
                limiters.clear();
            }
            let entry = limiters
                .entry(id.to_string())
                .or_insert_with(|| (rate, Arc::new(limiter(rate))));
            if entry.0 != rate {
                *entry = (rate, Arc::new(limiter(rate)));
            }
            Arc::clone(&entry.1)
        };
        let refused = limiter.check().err()?;
        let wait = refused.wait_time_from(governor::clock::Clock::now(limiter.clock()));
        Some(wait.as_secs_f64())
    }

    pub fn mode(&self) -> AuthMode {
        self.mode
    }

    async fn key(&self, hash: &str) -> Result<Option<ApiKey>, ServiceError> {
        if let Some((at, key)) = crate::service::lock(&self.cache).get(hash)
            && at.elapsed() < KEY_CACHE
        {
            return Ok(key.clone());
        }
        let key = self.store.key_by_token_hash(hash).await?;
        let mut cache = crate::service::lock(&self.cache);
        if cache.len() >= KEY_CACHE_ENTRIES {
            cache.clear();
        }
        cache.insert(hash.to_string(), (Instant::now(), key.clone()));
        Ok(key)
    }

    /// Checks the `authorization` value of a request that needs `scope`: the caller, or
    /// why not (`Ok(None)` when keys are off).
    pub async fn check(
        &self,
        authorization: Option<&str>,
        scope: Scope,
    ) -> Result<Option<Principal>, ServiceError> {
        if self.mode == AuthMode::Off {
            return Ok(None);
        }
        let token = authorization
            .and_then(|v| v.trim().strip_prefix("Bearer "))
            .map(str::trim)
            .filter(|t| !t.is_empty())
            .ok_or_else(|| {
                ServiceError::Unauthenticated(
                    "this server needs an API key: send `Authorization: Bearer <token>` \
                     (gRPC: the `authorization` metadata); `meshdeploy keys create` makes one"
                        .into(),
                )
            })?;
        let key = self
            .key(&token_hash(token))
            .await?
            .ok_or_else(|| ServiceError::Unauthenticated("unknown API key".into()))?;
        if key.revoked_at.is_some() {
            return Err(ServiceError::Unauthenticated(format!(
                "API key {} has been revoked",
                key.id
            )));
        }
        if !key.scopes.contains(&scope) {
            return Err(ServiceError::Forbidden(format!(
                "API key {} has the scopes {}, and this request needs {}",
                key.id,
                key.scopes_text(),
                scope.as_str()
            )));
        }
        let quotas = self.quotas.of(&key);
        if let Some(wait) = self.throttle(&key.id, quotas.rate) {
            return Err(ServiceError::QuotaExceeded {
                message: format!(
                    "API key {} is over its rate of {} requests per second",
                    key.id, quotas.rate
                ),
                retry_after_secs: retry_secs(wait),
            });
        }
        Ok(Some(Principal {
            key_id: key.id,
            tenant: key.tenant,
            scopes: key.scopes,
            queue_limit: quotas.queue,
        }))
    }
}

/// A token bucket of `rate` requests per second holding one second's requests (at least
/// one).
fn limiter(rate: f64) -> Limiter {
    // A rate the checks let through is in range; one edited into the store by hand is
    // brought into it, a NaN taken as the lowest rate.
    let rate = if rate.is_nan() {
        MIN_RATE
    } else {
        rate.clamp(MIN_RATE, MAX_RATE)
    };
    let period = Duration::from_secs_f64(1.0 / rate);
    // `rate` is at most MAX_RATE, so the burst fits; at least one request passes.
    let burst =
        NonZeroU32::new(rate.floor().clamp(1.0, MAX_RATE) as u32).unwrap_or(NonZeroU32::MIN);
    let quota = governor::Quota::with_period(period)
        .unwrap_or_else(|| governor::Quota::per_second(NonZeroU32::MIN))
        .allow_burst(burst);
    governor::RateLimiter::direct(quota)
}

/// A wait [s] as a `Retry-After` hint: whole seconds, at least one.
fn retry_secs(wait: f64) -> u64 {
    (wait.ceil() as u64).max(1)
}

/// The scope a REST request needs; `None` for the open endpoints.
pub fn rest_scope(method: &Method, path: &str) -> Option<Scope> {
    match path {
        "/healthz" | "/readyz" | "/openapi.json" => None,
        // The dashboard's page and files: the page sends the key with its API calls.
        "/" if *method == Method::GET => None,
        _ if *method == Method::GET && path.starts_with("/ui/") => None,
        "/metrics" => Some(Scope::Admin),
        _ if *method == Method::POST || *method == Method::DELETE => Some(Scope::Submit),
        _ => Some(Scope::Read),
    }
}

/// The scope a gRPC call needs (by its path, `/package.Service/Method`); `None` for
/// health and reflection.
pub fn grpc_scope(path: &str) -> Option<Scope> {
    let method = path.strip_prefix("/meshdeploy.v1.Meshdeploy/")?;
    Some(match method {
        "SubmitJob" | "SubmitBatch" | "CancelJob" | "Analyze" | "SubmitStudy" | "CancelStudy" => {
            Scope::Submit
        }
        _ => Scope::Read,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_request_needs_its_scope() {
        assert_eq!(rest_scope(&Method::GET, "/healthz"), None);
        assert_eq!(rest_scope(&Method::GET, "/openapi.json"), None);
        assert_eq!(rest_scope(&Method::GET, "/"), None);
        assert_eq!(rest_scope(&Method::GET, "/ui/app.js"), None);
        assert_eq!(rest_scope(&Method::POST, "/"), Some(Scope::Submit));
        assert_eq!(rest_scope(&Method::GET, "/v1/jobs"), Some(Scope::Read));
        assert_eq!(rest_scope(&Method::GET, "/metrics"), Some(Scope::Admin));
        assert_eq!(rest_scope(&Method::POST, "/v1/jobs"), Some(Scope::Submit));
        assert_eq!(
            rest_scope(&Method::DELETE, "/v1/jobs/x"),
            Some(Scope::Submit)
        );
        assert_eq!(
            rest_scope(&Method::GET, "/v1/jobs/x/series"),
            Some(Scope::Read)
        );
        assert_eq!(grpc_scope("/grpc.health.v1.Health/Check"), None);
        assert_eq!(
            grpc_scope("/meshdeploy.v1.Meshdeploy/Analyze"),
            Some(Scope::Submit)
        );
        assert_eq!(
            grpc_scope("/meshdeploy.v1.Meshdeploy/GetJob"),
            Some(Scope::Read)
        );
    }

    #[test]
    fn tokens_are_unique_and_only_their_hash_is_kept() {
        let (key, token, hash) =
            generate("team-a", vec![Scope::Read], Quotas::default(), 1).unwrap();
        assert!(token.starts_with(&format!("mdk_{}_", key.id)));
        assert_eq!(token.len(), 4 + 12 + 1 + 64);
        assert_eq!(hash, token_hash(&token));
        assert_eq!(hash.len(), 64);
        assert!(
            !hash.contains(&token[17..]),
            "the hash does not hold the secret"
        );
        let (other, token2, _) =
            generate("team-a", vec![Scope::Read], Quotas::default(), 1).unwrap();
        assert_ne!((key.id, token), (other.id, token2));
        // An independent check of the digest: SHA-256("abc").
        assert_eq!(
            token_hash("abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn scopes_and_tenants_are_checked() {
        assert_eq!(
            parse_scopes("read, submit,read").unwrap(),
            [Scope::Submit, Scope::Read]
        );
        assert_eq!(parse_scopes("write").unwrap_err().field, "scope");
        assert!(parse_scopes(" , ").is_err());
        assert!(check_tenant("lab.antenna_2").is_ok());
        for bad in ["", "a b", "x/y", &"t".repeat(65)] {
            assert_eq!(check_tenant(bad).unwrap_err().field, "tenant", "{bad:?}");
        }
    }
}
