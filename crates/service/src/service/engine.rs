//! The seam between the service and the analysis engine, and the parameter hash.
//!
//! The service needs three things of a job: validation (an invalid job never enters the
//! queue), a parameter hash (the cache key), and a run with progress and cancellation.
//! [`Engine`] is that seam: [`Engine::prepare`] parses and checks the job text once into
//! the engine's own prepared job ([`Engine::Job`]) with its hash, and [`Engine::run`] runs
//! that prepared job. The service hands a job prepared at submission to the worker of the
//! same process that runs it, so a job is prepared once per process.
//! [`PhysicsEngine`](super::physics::PhysicsEngine) implements the seam with
//! [`meshdeploy_engine`], the engine of `meshdeploy run`, and tests substitute engines whose
//! timing they control (to hold a job running, or to run until cancelled).
//!
//! Parameter hash: SHA-256 (hex) of `meshdeploy-job\n{model_version}\n{canonical}` where
//! `canonical` is the JSON text of the normalised job (defaults filled in, units in SI,
//! label dropped: [`meshdeploy_engine::spec::JobSpec::normalized`]) with object keys sorted at
//! every level and numbers in serde_json's shortest round-trip form. Two jobs that differ
//! only in key order, number spelling (`1e3` and `1000.0`), label or defaults left out
//! hash alike; a new model version changes every hash. A job of a tenant (submitted with
//! an API key) has the hash [`tenant_hash`] of that hash and the tenant's name, so no two
//! tenants share a hash, and so no cached result.

use std::any::Any;
use std::sync::atomic::AtomicBool;

use serde_json::Value;
use sha2::{Digest, Sha256};

use meshdeploy_engine::Phase;
use meshdeploy_engine::net_state::NetState;
use meshdeploy_engine::output::Series;

/// A validated job: the engine's prepared job `J`, and what the queue stores besides the
/// job text.
#[derive(Debug, Clone, PartialEq)]
pub struct Prepared<J> {
    /// Parameter hash (64 hex digits).
    pub hash: String,
    /// The job's `name`, if it has one.
    pub name: Option<String>,
    /// The engine's parsed and checked job, which [`Engine::run`] runs.
    pub job: J,
}

/// Why a job was rejected at submission: the JSON path of the field and the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", if path.is_empty() { message.clone() } else { format!("{path}: {message}") })]
pub struct InvalidJob {
    pub path: String,
    pub message: String,
}

/// What a successful run produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Computed {
    /// The engine summary, as JSON.
    pub summary: Value,
    pub series: Series,
}

/// Why a run did not produce a result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunFailure {
    /// The cancel flag was raised and the engine stopped.
    #[error("cancelled")]
    Cancelled,
    /// The job is valid but could not be computed (numerical failure, infeasible input).
    #[error("{0}")]
    Failed(String),
}

/// Why an engine gave no net state ([`Engine::net_state`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NetStateFailure {
    /// The engine computes no net states (the default of [`Engine::net_state`]).
    #[error("this server's engine does not compute net states")]
    NotSupported,
    /// The job has no cable net: why, naming `elastic.cable_net`.
    #[error("{0}")]
    NoNet(String),
    /// A bad angle: the field (`phi_deg`) and why, naming the job's range.
    #[error("{0}")]
    Angle(InvalidJob),
    /// The cancel flag was raised and the engine stopped.
    #[error("cancelled")]
    Cancelled,
    /// The net could not be solved.
    #[error("{0}")]
    Failed(String),
}

/// Progress and cancellation for one run. `progress(phase, fraction)` takes the phase and
/// the fraction of the whole job done, 0..=1; the engine stops with
/// [`RunFailure::Cancelled`] soon after `cancel` is set.
pub struct RunHooks<'a> {
    pub progress: &'a (dyn Fn(Phase, f64) + Send + Sync),
    pub cancel: &'a AtomicBool,
}

/// The analysis engine as the service sees it. Both calls are synchronous; `prepare` runs
/// at submission (it should be cheap: parsing and checks), `run` is CPU-bound and is only
/// ever called on a worker thread, never on the async runtime.
pub trait Engine: Send + Sync + 'static {
    /// The engine's prepared job: parsed, checked, ready to run.
    type Job: Send + Sync + 'static;
    /// Parses and validates the job JSON of `meshdeploy run` and computes its parameter
    /// hash.
    fn prepare(&self, job_json: &str) -> Result<Prepared<Self::Job>, InvalidJob>;
    /// Runs a job that [`Engine::prepare`] made.
    fn run(&self, job: &Self::Job, hooks: &RunHooks) -> Result<Computed, RunFailure>;
    /// Memory a prepared job holds beyond its JSON text [bytes], roughly: the service keeps
    /// prepared jobs for its workers up to a budget
    /// ([`HANDOFF_BYTES`](super::HANDOFF_BYTES)) and prepares again the ones it cannot
    /// keep. Default 0.
    fn size_hint(&self, job: &Self::Job) -> usize {
        let _ = job;
        0
    }
    /// The state of a prepared job's cable net at `phi_deg` [deg] (CPU-bound like
    /// [`Engine::run`], and called off the async runtime likewise): the angle checked
    /// first, before anything is solved; stops with [`NetStateFailure::Cancelled`] soon
    /// after `cancel` is set. Default [`NetStateFailure::NotSupported`].
    fn net_state(
        &self,
        job: &Self::Job,
        phi_deg: f64,
        cancel: &AtomicBool,
    ) -> Result<NetState, NetStateFailure> {
        let _ = (job, phi_deg, cancel);
        Err(NetStateFailure::NotSupported)
    }
}

/// A prepared job whose type only its engine knows, as the service carries it from
/// submission to a worker.
pub(crate) struct AnyJob {
    job: Box<dyn Any + Send + Sync>,
    /// The job's JSON text and [`Engine::size_hint`] [bytes].
    pub size: usize,
}

/// An [`Engine`] with its job type erased, as the service holds it.
pub(crate) trait AnyEngine: Send + Sync + 'static {
    fn prepare(&self, job_json: &str) -> Result<Prepared<AnyJob>, InvalidJob>;
    fn run(&self, job: &AnyJob, hooks: &RunHooks) -> Result<Computed, RunFailure>;
    fn net_state(
        &self,
        job: &AnyJob,
        phi_deg: f64,
        cancel: &AtomicBool,
    ) -> Result<NetState, NetStateFailure>;
}

impl<E: Engine> AnyEngine for E {
    fn prepare(&self, job_json: &str) -> Result<Prepared<AnyJob>, InvalidJob> {
        let prepared = Engine::prepare(self, job_json)?;
        let size = job_json.len() + self.size_hint(&prepared.job);
        Ok(Prepared {
            hash: prepared.hash,
            name: prepared.name,
            job: AnyJob {
                job: Box::new(prepared.job),
                size,
            },
        })
    }

    fn run(&self, job: &AnyJob, hooks: &RunHooks) -> Result<Computed, RunFailure> {
        // The service holds one engine and runs only jobs that engine prepared, so the
        // type always matches; a mismatch would be a bug of the service, reported as a
        // failed job rather than a panic.
        match job.job.downcast_ref::<E::Job>() {
            Some(job) => Engine::run(self, job, hooks),
            None => Err(RunFailure::Failed(ANOTHER_ENGINE.into())),
        }
    }

    fn net_state(
        &self,
        job: &AnyJob,
        phi_deg: f64,
        cancel: &AtomicBool,
    ) -> Result<NetState, NetStateFailure> {
        match job.job.downcast_ref::<E::Job>() {
            Some(job) => Engine::net_state(self, job, phi_deg, cancel),
            None => Err(NetStateFailure::Failed(ANOTHER_ENGINE.into())),
        }
    }
}

/// What a job of the wrong type answers (a bug of the service, not a panic).
const ANOTHER_ENGINE: &str = "internal error: a job prepared by another engine";

/// The parameter hash of a normalised job (see the module documentation).
pub fn parameter_hash(normalized: &Value, model_version: &str) -> String {
    let mut text = String::new();
    write_canonical(normalized, &mut text);
    let mut hasher = Sha256::new();
    hasher.update(b"meshdeploy-job\n");
    hasher.update(model_version.as_bytes());
    hasher.update(b"\n");
    hasher.update(text.as_bytes());
    hex::encode(hasher.finalize())
}

/// The hash of a tenant's job of parameter hash `hash`: SHA-256 (hex) of
/// `meshdeploy-tenant\n{tenant}\n{hash}`; `hash` itself for the empty tenant (a server
/// without keys), so that such a server's results stay where they are.
pub fn tenant_hash(hash: &str, tenant: &str) -> String {
    if tenant.is_empty() {
        return hash.to_string();
    }
    let mut hasher = Sha256::new();
    hasher.update(b"meshdeploy-tenant\n");
    hasher.update(tenant.as_bytes());
    hasher.update(b"\n");
    hasher.update(hash.as_bytes());
    hex::encode(hasher.finalize())
}

/// JSON text with object keys sorted at every level, whatever the map implementation.
pub fn write_canonical(value: &Value, out: &mut String) {
    match value {
        Value::Object(map) => {
            let mut keys: Vec<&String> = map.keys().collect();
            keys.sort();
            out.push('{');
            for (i, k) in keys.into_iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&Value::String(k.clone()).to_string());
                out.push(':');
                write_canonical(&map[k], out);
            }
            out.push('}');
        }
        Value::Array(items) => {
            out.push('[');
            for (i, v) in items.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                write_canonical(v, out);
            }
            out.push(']');
        }
        other => out.push_str(&other.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_tenant_hash_is_the_digest_of_the_tenant_and_the_hash() {
        let h = "ab".repeat(32);
        assert_eq!(tenant_hash(&h, ""), h, "no tenant: the hash itself");
        let text = format!("meshdeploy-tenant\nlab-a\n{h}");
        assert_eq!(
            tenant_hash(&h, "lab-a"),
            hex::encode(Sha256::digest(text.as_bytes()))
        );
        assert_ne!(tenant_hash(&h, "lab-a"), tenant_hash(&h, "lab-b"));
        assert_ne!(tenant_hash(&h, "lab-a"), h);
        assert_eq!(tenant_hash(&h, "lab-a").len(), 64);
    }

    #[test]
    fn hash_ignores_key_order_and_follows_model_version() {
        let a = json!({"b": 1.5, "a": {"y": [1, 2], "x": true}});
        let b: Value = serde_json::from_str(r#"{"a":{"x":true,"y":[1,2]},"b":1.5}"#).unwrap();
        assert_eq!(parameter_hash(&a, "1"), parameter_hash(&b, "1"));
        assert_ne!(parameter_hash(&a, "1"), parameter_hash(&a, "2"));
        let c = json!({"b": 1.5000001, "a": {"y": [1, 2], "x": true}});
        assert_ne!(parameter_hash(&a, "1"), parameter_hash(&c, "1"));
        let mut text = String::new();
        write_canonical(&a, &mut text);
        assert_eq!(text, r#"{"a":{"x":true,"y":[1,2]},"b":1.5}"#);
        // SHA-256 is 32 bytes, 64 hex digits.
        assert_eq!(parameter_hash(&a, "1").len(), 64);
    }

    #[test]
    fn hash_is_sha256_of_the_documented_text() {
        // Independent check: hash the documented preimage directly.
        let v = json!({"k": 1});
        let expected = hex::encode(Sha256::digest(b"meshdeploy-job\nv9\n{\"k\":1}"));
        assert_eq!(parameter_hash(&v, "v9"), expected);
    }
}
