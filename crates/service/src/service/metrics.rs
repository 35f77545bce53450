//! Prometheus metrics of one service process.
//!
//! Counters count events in this process since it started (sum them over instances):
//! `meshdeploy_jobs_computed_total` (engine runs that produced a result),
//! `meshdeploy_cache_hits_total` (submissions, or claims, answered from a stored result
//! without computing), `meshdeploy_jobs_attached_total` (submissions that joined an
//! identical active job), `meshdeploy_jobs_submitted_total` and
//! `meshdeploy_jobs_finished_total{outcome}`. `meshdeploy_job_duration_seconds` is the
//! histogram of engine run times. The gauges `meshdeploy_jobs{status}` and
//! `meshdeploy_queue_depth` are read from the store at every scrape, so they describe the
//! shared queue, not only this process; so are `meshdeploy_store_bytes` (the whole store:
//! the SQLite file, or the PostgreSQL schema's tables) and `meshdeploy_result_cache_bytes`
//! (the stored results, which `--cache-size` bounds), and `meshdeploy_results_evicted_total`
//! and `meshdeploy_jobs_expired_total` count this process's clean-ups.
//! `meshdeploy_studies_submitted_total` and `meshdeploy_studies_done_total` count design
//! studies accepted and completed by this process.

use prometheus::{
    Encoder, Histogram, HistogramOpts, IntCounter, IntCounterVec, IntGauge, IntGaugeVec, Opts,
    Registry, TextEncoder,
};

use crate::store::JobStatus;

/// The sizes of the store [bytes].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StoreSizes {
    /// The whole store.
    pub store: i64,
    /// The stored results.
    pub results: i64,
}

/// The metrics of one process.
#[derive(Clone)]
pub struct Metrics {
    registry: Registry,
    pub computed: IntCounter,
    pub cache_hits: IntCounter,
    pub attached: IntCounter,
    pub submitted: IntCounter,
    finished_total: IntCounterVec,
    pub duration: Histogram,
    jobs: IntGaugeVec,
    queue_depth: IntGauge,
    store_bytes: IntGauge,
    cache_bytes: IntGauge,
    pub evicted: IntCounter,
    pub expired: IntCounter,
    pub studies_submitted: IntCounter,
    pub studies_done: IntCounter,
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    pub fn new() -> Self {
        // The names and label sets below are fixed and valid, and each is registered once
        // in a fresh registry, so none of these constructors can fail.
        let counter = |name: &str, help: &str| IntCounter::new(name, help).expect("valid metric");
        let computed = counter(
            "meshdeploy_jobs_computed_total",
            "Engine runs that produced a result.",
        );
        let cache_hits = counter(
            "meshdeploy_cache_hits_total",
            "Jobs answered from a stored result without computing.",
        );
        let attached = counter(
            "meshdeploy_jobs_attached_total",
            "Submissions attached to an identical queued or running job.",
        );
        let submitted = counter("meshdeploy_jobs_submitted_total", "Valid submissions.");
        let finished_total = IntCounterVec::new(
            Opts::new(
                "meshdeploy_jobs_finished_total",
                "Jobs finished by this process.",
            ),
            &["outcome"],
        )
        .expect("valid metric");
        let duration = Histogram::with_opts(
            HistogramOpts::new(
                "meshdeploy_job_duration_seconds",
                "Engine run time of computed jobs.",
            )
            .buckets(vec![
                0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0,
            ]),
        )
        .expect("valid metric");
        let jobs = IntGaugeVec::new(
            Opts::new("meshdeploy_jobs", "Jobs in the store by status."),
            &["status"],
        )
        .expect("valid metric");
        let queue_depth = IntGauge::new("meshdeploy_queue_depth", "Queued jobs in the store.")
            .expect("valid metric");
        let gauge = |name: &str, help: &str| IntGauge::new(name, help).expect("valid metric");
        let store_bytes = gauge("meshdeploy_store_bytes", "Bytes the store takes.");
        let cache_bytes = gauge(
            "meshdeploy_result_cache_bytes",
            "Bytes of the stored results (summaries and series).",
        );
        let evicted = counter(
            "meshdeploy_results_evicted_total",
            "Results evicted from the cache beyond its size limit.",
        );
        let expired = counter(
            "meshdeploy_jobs_expired_total",
            "Finished job records deleted after the retention.",
        );
        let studies_submitted = counter(
            "meshdeploy_studies_submitted_total",
            "Design studies accepted.",
        );
        let studies_done = counter(
            "meshdeploy_studies_done_total",
            "Design studies whose every point finished.",
        );
        let registry = Registry::new();
        for g in [&store_bytes, &cache_bytes] {
            registry
                .register(Box::new(g.clone()))
                .expect("registered once");
        }
        for c in [
            &computed,
            &cache_hits,
            &attached,
            &submitted,
            &evicted,
            &expired,
            &studies_submitted,
            &studies_done,
        ] {
            registry
                .register(Box::new(c.clone()))
                .expect("registered once");
        }
        registry
            .register(Box::new(finished_total.clone()))
            .expect("registered once");
        registry
            .register(Box::new(duration.clone()))
            .expect("registered once");
        registry
            .register(Box::new(jobs.clone()))
            .expect("registered once");
        registry
            .register(Box::new(queue_depth.clone()))
            .expect("registered once");
        Self {
            registry,
            computed,
            cache_hits,
            attached,
            submitted,
            finished_total,
            duration,
            jobs,
            queue_depth,
            store_bytes,
            cache_bytes,
            evicted,
            expired,
            studies_submitted,
            studies_done,
        }
    }

    pub(crate) fn finished(&self, outcome: &str) {
        self.finished_total.with_label_values(&[outcome]).inc();
    }

    /// The text exposition format, with the store's job counts and sizes ([`StoreSizes`]).
    pub fn render(&self, counts: &[(JobStatus, i64)], sizes: StoreSizes) -> String {
        self.store_bytes.set(sizes.store);
        self.cache_bytes.set(sizes.results);
        for status in JobStatus::ALL {
            let n = counts
                .iter()
                .find(|(s, _)| *s == status)
                .map_or(0, |(_, n)| *n);
            self.jobs.with_label_values(&[status.as_str()]).set(n);
            if status == JobStatus::Queued {
                self.queue_depth.set(n);
            }
        }
        let mut out = Vec::new();
        // Encoding the in-memory families into a Vec cannot fail.
        let _ = TextEncoder::new().encode(&self.registry.gather(), &mut out);
        String::from_utf8_lossy(&out).into_owned()
    }
}
