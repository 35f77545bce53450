//! The store's queue semantics, run against SQLite (always) and PostgreSQL (when
//! `MESHDEPLOY_TEST_DATABASE_URL` is set; `.ci/run` sets it, so CI never skips them). Each
//! PostgreSQL test works in a schema of its own, dropped at the end.

use std::collections::HashSet;
use std::sync::Arc;

use meshdeploy::engine::output::{Column, Series};
use meshdeploy::store::series::decode_chunk;
use meshdeploy::store::{
    EncodedSeries, Ending, Heartbeat, JobStatus, NewJob, NewResult, SqliteStore, Store, Submission,
};

use crate::common::postgres::TestDatabase;

/// A store under test and what it lives in: a temporary SQLite file or a PostgreSQL schema
/// of its own (the common fixture), dropped at the end.
struct Db {
    store: Arc<dyn Store>,
    _dir: Option<tempfile::TempDir>,
    postgres: Option<TestDatabase>,
}

impl Db {
    async fn cleanup(self) {
        if let Some(db) = self.postgres {
            db.drop().await;
        }
    }
}

async fn sqlite() -> Db {
    let dir = tempfile::tempdir().unwrap();
    let store = SqliteStore::open(dir.path().join("s.db").to_str().unwrap())
        .await
        .unwrap();
    Db {
        store: Arc::new(store),
        _dir: Some(dir),
        postgres: None,
    }
}

async fn postgres() -> Option<Db> {
    let db = TestDatabase::create().await?;
    Some(Db {
        store: Arc::new(db.store().await),
        _dir: None,
        postgres: Some(db),
    })
}

fn new_job(hash: &str) -> NewJob {
    NewJob {
        id: uuid::Uuid::new_v4().to_string(),
        hash: hash.into(),
        name: Some(format!("job {hash}")),
        batch_id: None,
        spec: format!("{{\"h\":\"{hash}\"}}"),
        timeout_ms: 60_000,
        tenant: String::new(),
        key_id: None,
    }
}

fn two_samples() -> Series {
    let mut s = Series::new();
    s.push("t", Column::F64(vec![0.0, 0.5]));
    s
}

fn result(hash: &str, who: &str) -> NewResult {
    NewResult {
        hash: hash.into(),
        summary: format!("{{\"by\":\"{who}\"}}"),
        series: EncodedSeries::encode(&two_samples()),
    }
}

/// The whole stored series of `hash`, read a chunk at a time.
async fn read_series(s: &Arc<dyn Store>, hash: &str) -> Series {
    let layout = s.get_result(hash).await.unwrap().unwrap().layout;
    let mut whole = layout.empty_series();
    for chunk in 0..layout.chunks() {
        let blocks = s.series_chunk(hash, chunk).await.unwrap();
        assert!(whole.append(&decode_chunk(&layout, chunk, &blocks).unwrap()));
    }
    whole
}

macro_rules! store_tests {
    ($($name:ident),* $(,)?) => {
        mod on_sqlite {
            $(#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn $name() {
                let db = super::sqlite().await;
                super::$name(&db.store).await;
                db.cleanup().await;
            })*
        }
        mod on_postgres {
            $(#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn $name() {
                if let Some(db) = super::postgres().await {
                    super::$name(&db.store).await;
                    db.cleanup().await;
                }
            })*
        }
    };
}

store_tests!(
    submit_attaches_then_caches,
    lease_fencing_protects_the_new_owner,
    attempts_count_claims,
    cancel_queued_and_running,
    requeue_and_recover,
    list_pages_and_counts,
    concurrent_claims_take_each_job_once,
    concurrent_identical_submissions_queue_one_job,
    series_are_stored_in_blocks,
    retention_and_least_recently_used_eviction,
    api_keys_are_found_by_their_token_hash,
    jobs_are_listed_per_tenant_and_counted_per_key,
);

async fn submit_attaches_then_caches(s: &Arc<dyn Store>) {
    let a = new_job("h1");
    let Submission::Queued(first) = s.submit(&a, 1000).await.unwrap() else {
        panic!("not queued")
    };
    assert_eq!(first.status(), JobStatus::Queued);
    assert_eq!(first.name.as_deref(), Some("job h1"));
    let Submission::Attached(same) = s.submit(&new_job("h1"), 1001).await.unwrap() else {
        panic!("not attached")
    };
    assert_eq!(same.id, a.id);
    assert_eq!(s.count_active().await.unwrap(), 1);

    let claimed = s.claim("w1", 2000, 10_000).await.unwrap().unwrap();
    assert_eq!((claimed.id.as_str(), claimed.attempts), (a.id.as_str(), 1));
    assert_eq!(claimed.spec, "{\"h\":\"h1\"}");
    // While running, an identical submission still attaches.
    assert!(matches!(
        s.submit(&new_job("h1"), 2001).await.unwrap(),
        Submission::Attached(_)
    ));
    assert!(
        s.heartbeat(&a.id, "w1", 13_000, Some(("time_series", 0.25)))
            .await
            .unwrap()
            == Heartbeat::Held {
                cancel_requested: false
            }
    );
    let running = s.get_job(&a.id).await.unwrap().unwrap();
    assert_eq!(
        (running.phase.as_deref(), running.progress),
        (Some("time_series"), 0.25)
    );
    assert!(
        s.complete(&a.id, "w1", Some(&result("h1", "w1")), 3000)
            .await
            .unwrap()
    );

    let done = s.get_job(&a.id).await.unwrap().unwrap();
    assert_eq!(done.status(), JobStatus::Succeeded);
    assert_eq!(
        (done.progress, done.finished_at, done.samples),
        (1.0, Some(3000), Some(2))
    );
    assert_eq!(done.summary.as_deref(), Some("{\"by\":\"w1\"}"));
    let Submission::Cached(hit) = s.submit(&new_job("h1"), 4000).await.unwrap() else {
        panic!("not cached")
    };
    assert_ne!(hit.id, a.id);
    assert!(hit.cached);
    assert_eq!(hit.status(), JobStatus::Succeeded);
    assert_eq!(
        s.get_job(&hit.id)
            .await
            .unwrap()
            .unwrap()
            .summary
            .as_deref(),
        Some("{\"by\":\"w1\"}")
    );
    assert_eq!(s.count_active().await.unwrap(), 0);
    assert_eq!(s.result_samples("h1").await.unwrap(), Some(2));
    assert_eq!(read_series(s, "h1").await, two_samples());
    assert!(s.get_result("h2").await.unwrap().is_none());
    assert!(s.get_job("nope").await.unwrap().is_none());
    // The job's text as submitted, for the original and the cached job alike.
    assert_eq!(
        s.job_spec(&a.id).await.unwrap().as_deref(),
        Some("{\"h\":\"h1\"}")
    );
    assert_eq!(
        s.job_spec(&hit.id).await.unwrap(),
        s.job_spec(&a.id).await.unwrap()
    );
    assert_eq!(s.job_spec("nope").await.unwrap(), None);
}

async fn lease_fencing_protects_the_new_owner(s: &Arc<dyn Store>) {
    let a = new_job("h2");
    s.submit(&a, 0).await.unwrap();
    let first = s.claim("w1", 1000, 100).await.unwrap().unwrap();
    assert_eq!(first.attempts, 1);
    // Lease still valid at 1050: nothing to claim.
    assert!(s.claim("w2", 1050, 100).await.unwrap().is_none());
    // Expired at 2000: w2 takes it over.
    let second = s.claim("w2", 2000, 100).await.unwrap().unwrap();
    assert_eq!((second.id.as_str(), second.attempts), (a.id.as_str(), 2));
    // The stalled w1 can neither renew, nor finish, nor complete.
    assert_eq!(
        s.heartbeat(&a.id, "w1", 5000, None).await.unwrap(),
        Heartbeat::Lost
    );
    assert!(
        !s.complete(&a.id, "w1", Some(&result("h2", "w1")), 2050)
            .await
            .unwrap()
    );
    assert!(
        !s.finish(&a.id, "w1", Ending::Failed, "stale", 2050)
            .await
            .unwrap()
    );
    assert!(!s.requeue(&a.id, "w1").await.unwrap());
    assert!(
        s.get_result("h2").await.unwrap().is_none(),
        "the loser wrote nothing"
    );
    assert!(
        s.complete(&a.id, "w2", Some(&result("h2", "w2")), 2060)
            .await
            .unwrap()
    );
    assert_eq!(
        s.get_result("h2").await.unwrap().unwrap().summary,
        "{\"by\":\"w2\"}"
    );
    // Once finished, even the owner's late calls are no-ops.
    assert!(
        !s.complete(&a.id, "w2", Some(&result("h2", "again")), 2070)
            .await
            .unwrap()
    );
    assert_eq!(
        s.get_result("h2").await.unwrap().unwrap().summary,
        "{\"by\":\"w2\"}"
    );
}

async fn attempts_count_claims(s: &Arc<dyn Store>) {
    let a = new_job("h3");
    s.submit(&a, 0).await.unwrap();
    for attempt in 1..=4 {
        let c = s.claim("w", attempt * 1000, 10).await.unwrap().unwrap();
        assert_eq!(c.attempts, attempt);
    }
    assert!(
        s.finish(&a.id, "w", Ending::Failed, "gave up", 9000)
            .await
            .unwrap()
    );
    let j = s.get_job(&a.id).await.unwrap().unwrap();
    assert_eq!(
        (j.status(), j.attempts, j.error.as_deref()),
        (JobStatus::Failed, 4, Some("gave up"))
    );
    // A failed job is not active: the same hash can be submitted anew.
    assert!(matches!(
        s.submit(&new_job("h3"), 9500).await.unwrap(),
        Submission::Queued(_)
    ));
}

async fn cancel_queued_and_running(s: &Arc<dyn Store>) {
    let a = new_job("h4");
    let b = new_job("h5");
    s.submit(&a, 0).await.unwrap();
    s.submit(&b, 1).await.unwrap();
    let c = s.claim("w", 10, 10_000).await.unwrap().unwrap();
    assert_eq!(c.id, a.id, "oldest first");
    assert!(
        s.cancel(&b.id, 20).await.unwrap(),
        "queued: cancelled at once"
    );
    let jb = s.get_job(&b.id).await.unwrap().unwrap();
    assert_eq!(
        (jb.status(), jb.finished_at),
        (JobStatus::Cancelled, Some(20))
    );
    assert!(
        !s.cancel(&a.id, 30).await.unwrap(),
        "running: flagged for its worker"
    );
    assert_eq!(
        s.heartbeat(&a.id, "w", 20_000, None).await.unwrap(),
        Heartbeat::Held {
            cancel_requested: true
        }
    );
    assert!(
        s.finish(&a.id, "w", Ending::Cancelled, "cancelled by request", 40)
            .await
            .unwrap()
    );
    assert_eq!(
        s.get_job(&a.id).await.unwrap().unwrap().status(),
        JobStatus::Cancelled
    );
    assert!(
        s.claim("w", 50, 10_000).await.unwrap().is_none(),
        "a cancelled job is never claimed"
    );
}

async fn requeue_and_recover(s: &Arc<dyn Store>) {
    let a = new_job("h6");
    s.submit(&a, 0).await.unwrap();
    s.claim("w", 10, 60_000).await.unwrap().unwrap();
    assert!(s.requeue(&a.id, "w").await.unwrap());
    let j = s.get_job(&a.id).await.unwrap().unwrap();
    assert_eq!(
        (j.status(), j.attempts),
        (JobStatus::Queued, 0),
        "a checkpoint is not an attempt"
    );
    s.claim("w", 20, 60_000).await.unwrap().unwrap();
    let recovered = s.recover().await.unwrap();
    let j = s.get_job(&a.id).await.unwrap().unwrap();
    if s.backend() == "sqlite" {
        assert_eq!(recovered, 1);
        assert_eq!((j.status(), j.attempts), (JobStatus::Queued, 1));
    } else {
        // PostgreSQL: other instances may own running jobs; only expired leases return.
        assert_eq!(recovered, 0);
        assert_eq!(j.status(), JobStatus::Running);
        assert!(s.claim("other", 30, 1000).await.unwrap().is_none());
        assert_eq!(
            s.claim("other", 70_000, 1000)
                .await
                .unwrap()
                .unwrap()
                .attempts,
            2
        );
    }
}

async fn list_pages_and_counts(s: &Arc<dyn Store>) {
    let mut ids = Vec::new();
    for k in 0..7 {
        let j = new_job(&format!("L{k}"));
        s.submit(&j, k).await.unwrap();
        ids.push(j.id);
    }
    s.add_batch("B", &ids[2..5]).await.unwrap();
    let batch: Vec<String> = s
        .batch_jobs("B")
        .await
        .unwrap()
        .into_iter()
        .map(|j| j.id)
        .collect();
    assert_eq!(batch, ids[2..5]);
    let c = s.claim("w", 100, 10_000).await.unwrap().unwrap();
    assert_eq!(c.id, ids[0]);
    let page1 = s.list_jobs(None, None, None, 3).await.unwrap();
    let got: Vec<&str> = page1.iter().map(|j| j.id.as_str()).collect();
    assert_eq!(got, [ids[6].as_str(), ids[5].as_str(), ids[4].as_str()]);
    let page2 = s
        .list_jobs(None, None, Some(page1[2].seq), 10)
        .await
        .unwrap();
    assert_eq!(page2.len(), 4);
    assert_eq!(page2[3].id, ids[0]);
    let running = s
        .list_jobs(None, Some(JobStatus::Running), None, 10)
        .await
        .unwrap();
    assert_eq!(running.len(), 1);
    let counts = s.count_by_status().await.unwrap();
    let count = |st| counts.iter().find(|(s, _)| *s == st).map_or(0, |(_, n)| *n);
    assert_eq!(
        (
            count(JobStatus::Queued),
            count(JobStatus::Running),
            count(JobStatus::Succeeded)
        ),
        (6, 1, 0)
    );
    assert_eq!(s.count_active().await.unwrap(), 7);
    s.ping().await.unwrap();
}

async fn concurrent_claims_take_each_job_once(s: &Arc<dyn Store>) {
    let n = 24;
    for k in 0..n {
        s.submit(&new_job(&format!("C{k}")), k).await.unwrap();
    }
    let mut tasks = Vec::new();
    for w in 0..6 {
        let s = Arc::clone(s);
        tasks.push(tokio::spawn(async move {
            let mut mine = Vec::new();
            while let Some(c) = s.claim(&format!("w{w}"), 1000, 60_000).await.unwrap() {
                mine.push(c.id);
            }
            mine
        }));
    }
    let mut all = Vec::new();
    for t in tasks {
        all.extend(t.await.unwrap());
    }
    assert_eq!(all.len(), n as usize);
    assert_eq!(
        all.iter().collect::<HashSet<_>>().len(),
        n as usize,
        "no job claimed twice"
    );
}

async fn concurrent_identical_submissions_queue_one_job(s: &Arc<dyn Store>) {
    let mut tasks = Vec::new();
    for _ in 0..10 {
        let s = Arc::clone(s);
        tasks.push(tokio::spawn(async move {
            s.submit(&new_job("same"), 5).await.unwrap()
        }));
    }
    let mut queued = 0;
    let mut ids = HashSet::new();
    for t in tasks {
        match t.await.unwrap() {
            Submission::Queued(j) => {
                queued += 1;
                ids.insert(j.id);
            }
            Submission::Attached(j) => {
                ids.insert(j.id);
            }
            Submission::Cached(_) => panic!("nothing was computed"),
        }
    }
    assert_eq!(queued, 1);
    assert_eq!(ids.len(), 1, "everyone got the same job");
    assert_eq!(s.count_active().await.unwrap(), 1);
}

/// A series of several chunks (the last one short) and both column kinds is stored in
/// blocks and read back bit for bit, a chunk or a block at a time; the first result of a
/// hash keeps its blocks.
async fn series_are_stored_in_blocks(s: &Arc<dyn Store>) {
    let rows = 1000;
    let mut series = Series::new();
    series.push(
        "t",
        Column::F64((0..rows).map(|i| i as f64 / 7.0).collect()),
    );
    series.push(
        "taut",
        Column::Bool((0..rows).map(|i| i % 5 == 0).collect()),
    );
    let a = new_job("hs");
    s.submit(&a, 0).await.unwrap();
    s.claim("w", 1, 10_000).await.unwrap().unwrap();
    let result = NewResult {
        hash: "hs".into(),
        summary: "{}".into(),
        series: EncodedSeries::encode_in_chunks(&series, 300),
    };
    assert!(s.complete(&a.id, "w", Some(&result), 2).await.unwrap());
    let stored = s.get_result("hs").await.unwrap().unwrap();
    assert_eq!((stored.samples, stored.layout.chunks()), (1000, 4));
    assert_eq!(read_series(s, "hs").await, series);
    let block = s.series_block("hs", 3, 1).await.unwrap().unwrap();
    assert_eq!(block, result.series.blocks[7].data);
    assert!(s.series_chunk("hs", 4).await.unwrap().is_empty());
    assert!(s.series_block("hs", 0, 2).await.unwrap().is_none());

    // A second job of the same hash completing with other numbers changes nothing.
    let b = new_job("hs");
    s.submit(&b, 3).await.unwrap();
    let other = NewResult {
        series: EncodedSeries::encode(&two_samples()),
        ..result.clone()
    };
    if s.claim("w", 4, 10_000).await.unwrap().is_some() {
        assert!(s.complete(&b.id, "w", Some(&other), 5).await.unwrap());
    }
    assert_eq!(read_series(s, "hs").await, series);
}

/// A result of an earlier version, its series JSON text in `results.series`.
const LEGACY_INSERT: &str = "INSERT INTO results (hash, summary, series, samples, created_at) \
     VALUES ('old', '{\"peak\":1}', '{\"t\":[0.0,0.25,1e-7],\"taut\":[true,false,true]}', 3, 0)";

fn legacy_series() -> Series {
    let mut s = Series::new();
    s.push("t", Column::F64(vec![0.0, 0.25, 1e-7]));
    s.push("taut", Column::Bool(vec![true, false, true]));
    s
}

/// Results stored as JSON text before series were stored in blocks are converted when
/// the store opens, and read like any other.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sqlite_converts_series_stored_as_text() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.db");
    let path = path.to_str().unwrap();
    drop(SqliteStore::open(path).await.unwrap());
    let pool = sqlx::SqlitePool::connect(&format!("sqlite:{path}"))
        .await
        .unwrap();
    sqlx::query(LEGACY_INSERT).execute(&pool).await.unwrap();
    pool.close().await;
    let store: Arc<dyn Store> = Arc::new(SqliteStore::open(path).await.unwrap());
    let stored = store.get_result("old").await.unwrap().unwrap();
    assert_eq!(
        (stored.summary.as_str(), stored.samples),
        ("{\"peak\":1}", 3)
    );
    assert_eq!(read_series(&store, "old").await, legacy_series());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn postgres_converts_series_stored_as_text() {
    let Some(db) = TestDatabase::create().await else {
        return;
    };
    let pool = sqlx::PgPool::connect(&db.server_url()).await.unwrap();
    sqlx::query(LEGACY_INSERT).execute(&pool).await.unwrap();
    pool.close().await;
    // Two instances opening the store at once convert it once.
    let (a, b) = tokio::join!(db.store(), db.store());
    let (a, b): (Arc<dyn Store>, Arc<dyn Store>) = (Arc::new(a), Arc::new(b));
    assert_eq!(read_series(&a, "old").await, legacy_series());
    assert_eq!(read_series(&b, "old").await, legacy_series());
    db.drop().await;
}

/// Three results of one size, finished at 1 s, 2 s and 3 s: the oldest job records go
/// after the retention; beyond the cache's limit the least recently used result goes
/// first, the one read since stays, and the one finished after the pin time is spared.
async fn retention_and_least_recently_used_eviction(s: &Arc<dyn Store>) {
    let mut ids = Vec::new();
    for (k, hash) in ["ra", "rb", "rc"].into_iter().enumerate() {
        let job = new_job(hash);
        s.submit(&job, 0).await.unwrap();
        let now = 1000 * (k as i64 + 1);
        let claimed = s.claim("w", now - 1, 10_000).await.unwrap().unwrap();
        assert_eq!(claimed.hash, hash);
        assert!(
            s.complete(&job.id, "w", Some(&result(hash, "w")), now)
                .await
                .unwrap()
        );
        ids.push(job.id);
    }
    let one = s.cache_bytes().await.unwrap() / 3;
    assert!(one > 0);
    assert!(s.store_bytes().await.unwrap() > 3 * one);
    // ra is read at 100 s: now the most recently used.
    s.touch_result("ra", 100_000).await.unwrap();
    // Room for two, rc pinned (finished at 3 s, the pin time 2.5 s): rb goes.
    let (n, freed) = s.evict_results(2 * one, 2500).await.unwrap();
    assert_eq!((n, freed), (1, one));
    assert!(s.get_result("rb").await.unwrap().is_none());
    assert!(
        s.series_chunk("rb", 0).await.unwrap().is_empty(),
        "its blocks went with it"
    );
    assert!(s.get_result("ra").await.unwrap().is_some());
    // Room for none: ra goes, rc stays pinned.
    assert_eq!(s.evict_results(0, 2500).await.unwrap(), (1, one));
    assert!(s.get_result("rc").await.unwrap().is_some());
    assert_eq!(s.cache_bytes().await.unwrap(), one);
    // Retention: the records of the jobs finished before 2.5 s go, with their batch entry.
    s.add_batch("b", &ids).await.unwrap();
    assert_eq!(s.expire_jobs(2500).await.unwrap(), 2);
    assert!(s.get_job(&ids[0]).await.unwrap().is_none());
    assert!(s.get_job(&ids[2]).await.unwrap().is_some());
    let batch: Vec<String> = s
        .batch_jobs("b")
        .await
        .unwrap()
        .into_iter()
        .map(|j| j.id)
        .collect();
    assert_eq!(batch, [ids[2].clone()]);
    assert_eq!(s.expire_jobs(2500).await.unwrap(), 0);
}

/// A key is found by its token's hash and by nothing else; listing never shows the hash;
/// a revoked key is still found, with its revocation, and cannot be revoked twice.
async fn api_keys_are_found_by_their_token_hash(s: &Arc<dyn Store>) {
    use meshdeploy::auth::{self, Scope};
    let (a, token_a, hash_a) = auth::generate(
        "lab-a",
        vec![Scope::Submit, Scope::Read],
        Default::default(),
        10,
    )
    .unwrap();
    let own = auth::Quotas {
        rate: Some(2.5),
        queue: Some(7),
    };
    let (b, _, hash_b) = auth::generate("lab-b", vec![Scope::Admin], own, 20).unwrap();
    s.insert_key(&a, &hash_a).await.unwrap();
    s.insert_key(&b, &hash_b).await.unwrap();
    assert_eq!(
        s.key_by_token_hash(&auth::token_hash(&token_a))
            .await
            .unwrap(),
        Some(a.clone())
    );
    assert_eq!(
        s.key_by_token_hash(&auth::token_hash("mdk_x_y"))
            .await
            .unwrap(),
        None
    );
    assert!(
        s.key_by_token_hash(&token_a).await.unwrap().is_none(),
        "the token is not a key"
    );
    assert_eq!(s.list_keys().await.unwrap(), [a.clone(), b.clone()]);
    assert!(s.revoke_key(&a.id, 30).await.unwrap());
    assert!(!s.revoke_key(&a.id, 40).await.unwrap());
    assert!(!s.revoke_key("nope", 40).await.unwrap());
    let revoked = s.key_by_token_hash(&hash_a).await.unwrap().unwrap();
    assert_eq!(revoked.revoked_at, Some(30));
}

/// A tenant's listing holds its jobs only, newest first, paged; the active jobs of a key
/// are counted by key; a tenant has the hashes of its own jobs only.
async fn jobs_are_listed_per_tenant_and_counted_per_key(s: &Arc<dyn Store>) {
    let mut of = std::collections::HashMap::<&str, Vec<String>>::new();
    for (k, (tenant, key)) in [
        ("a", "ka1"),
        ("b", "kb"),
        ("a", "ka2"),
        ("a", "ka1"),
        ("", ""),
    ]
    .into_iter()
    .enumerate()
    {
        let mut job = new_job(&format!("T{k}"));
        job.tenant = tenant.into();
        job.key_id = (!key.is_empty()).then(|| key.to_string());
        s.submit(&job, i64::try_from(k).unwrap()).await.unwrap();
        of.entry(tenant).or_default().push(job.id);
    }
    let ids = |jobs: Vec<meshdeploy::store::JobRecord>| {
        jobs.into_iter().map(|j| j.id).collect::<Vec<_>>()
    };
    let mut newest_first = of["a"].clone();
    newest_first.reverse();
    assert_eq!(
        ids(s.list_jobs(Some("a"), None, None, 10).await.unwrap()),
        newest_first
    );
    let page = s.list_jobs(Some("a"), None, None, 2).await.unwrap();
    assert_eq!(ids(page.clone()), newest_first[..2]);
    assert_eq!(
        ids(s
            .list_jobs(Some("a"), None, Some(page[1].seq), 10)
            .await
            .unwrap()),
        newest_first[2..]
    );
    assert_eq!(
        ids(s.list_jobs(Some("b"), None, None, 10).await.unwrap()),
        of["b"]
    );
    assert!(
        s.list_jobs(Some("c"), None, None, 10)
            .await
            .unwrap()
            .is_empty()
    );
    assert_eq!(s.list_jobs(None, None, None, 10).await.unwrap().len(), 5);
    let record = s.get_job(&of["b"][0]).await.unwrap().unwrap();
    assert_eq!(record.tenant, "b");
    assert_eq!(s.count_active_by_key("ka1").await.unwrap(), 2);
    assert_eq!(s.count_active_by_key("kb").await.unwrap(), 1);
    s.cancel(&of["a"][0], 10).await.unwrap();
    assert_eq!(s.count_active_by_key("ka1").await.unwrap(), 1);
    assert!(s.tenant_has_hash("a", "T0").await.unwrap());
    assert!(!s.tenant_has_hash("b", "T0").await.unwrap());
    assert!(s.tenant_has_hash("", "T4").await.unwrap());
}
