//! Results of any admitted size are stored and served: series stored in blocks of 2^16
//! rows are read back through every front end bit for bit, across block boundaries, and
//! the documented maximum of samples (10^7: 1.1 GB of numbers, 2.3 GB as JSON, beyond
//! SQLite's limit of 1 GB per value) is stored on SQLite and streamed back whole.

use std::path::Path;
use std::time::Duration;

use futures::StreamExt;

use crate::common::process::{Serve, ServerProcess};
use crate::common::{paper_job, reference_series, wait_status};
use meshdeploy::client::{Event, SeriesFormat};
use meshdeploy::engine::output::{Column, Series};
use meshdeploy::store::JobStatus;

fn serve(dir: &Path) -> ServerProcess {
    let database = format!("sqlite:{}", dir.join("jobs.db").display());
    let log = dir.join("stderr.log");
    Serve::new(&database).workers(1).log(&log, "warn").spawn()
}

/// Parses CSV text as the server writes it (a header, then numbers and booleans).
fn parse_csv(text: &str) -> Series {
    let mut lines = text.lines();
    let names: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let mut columns: Vec<Vec<&str>> = vec![Vec::new(); names.len()];
    for line in lines {
        for (k, cell) in line.split(',').enumerate() {
            columns[k].push(cell);
        }
    }
    let mut s = Series::new();
    for (name, cells) in names.into_iter().zip(columns) {
        let column = if cells.iter().all(|c| *c == "true" || *c == "false") && !cells.is_empty() {
            Column::Bool(cells.iter().map(|c| *c == "true").collect())
        } else {
            Column::F64(cells.iter().map(|c| c.parse().expect("a number")).collect())
        };
        s.push(name, column);
    }
    s
}

/// A series of four stored chunks (200,001 rows: three full, one of 3,393) comes back
/// the same as JSON, CSV, NDJSON, SSE pieces that straddle the chunks, an SSE stream
/// resumed in the middle, and the result by hash.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_series_of_several_chunks_reads_back_the_same_everywhere() {
    let dir = tempfile::tempdir().unwrap();
    let p = serve(dir.path());
    let job = paper_job(200_001);
    let id = p.rest.submit(&job).await.unwrap().id;
    let done = wait_status(&p.rest, &id, JobStatus::Succeeded).await;
    let reference = reference_series(&job);
    assert_eq!(reference.len(), 200_001);

    assert_eq!(p.rest.series(&id).await.unwrap(), reference, "JSON");
    let csv = p.rest.series_text(&id, SeriesFormat::Csv).await.unwrap();
    assert_eq!(parse_csv(&csv), reference, "CSV");
    let ndjson = p.rest.series_text(&id, SeriesFormat::Ndjson).await.unwrap();
    let lines: Vec<serde_json::Value> = ndjson
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 200_001);
    for i in [0, 65_535, 65_536, 131_072, 200_000] {
        assert_eq!(
            lines[i]["driving_force"].as_f64().unwrap().to_bits(),
            reference.f64("driving_force").unwrap()[i].to_bits(),
            "NDJSON row {i}"
        );
    }
    let by_hash = p.rest.result(&done.hash).await.unwrap();
    assert_eq!(by_hash.series, reference, "result by hash");

    // SSE in pieces of 50,000 rows: every piece whole although the stored chunks are cut
    // at multiples of 65,536.
    let mut events = p.rest.events(&id, Some(50_000)).await.unwrap();
    let mut streamed = Series::new();
    let mut pieces = Vec::new();
    while let Some(event) = events.next().await {
        if let Event::Series(chunk) = event.unwrap() {
            assert_eq!(chunk.offset, streamed.len());
            pieces.push(chunk.rows);
            assert!(streamed.append(&chunk.series));
        }
    }
    assert_eq!(pieces, [50_000, 50_000, 50_000, 50_000, 1]);
    assert_eq!(streamed, reference, "SSE");

    // Resumed after row 131,000 (`Last-Event-ID`): the rest only.
    let response = crate::common::raw_http()
        .get(format!("{}/v1/jobs/{id}/events?chunk_rows=100000", p.http))
        .header("Last-Event-ID", "131000")
        .send()
        .await
        .unwrap();
    let text = response.text().await.unwrap();
    let data: Vec<serde_json::Value> = text
        .split("\n\n")
        .filter(|e| e.contains("event: series"))
        .filter_map(|e| e.lines().find_map(|l| l.strip_prefix("data: ")))
        .map(|d| serde_json::from_str(d).unwrap())
        .collect();
    assert_eq!(data.len(), 1);
    assert_eq!(
        (data[0]["offset"].as_u64(), data[0]["rows"].as_u64()),
        (Some(131_000), Some(69_001))
    );
    let t: Vec<f64> = serde_json::from_value(data[0]["series"]["t"].clone()).unwrap();
    assert_eq!(t, reference.f64("t").unwrap()[131_000..]);
}

/// The documented maximum of samples on SQLite: the job succeeds (its series could not
/// be one database value), and its CSV streams back with every number of the engine.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "10^7 samples: about a minute and 8 GB of memory in release"]
async fn the_documented_maximum_of_samples_is_stored_and_streamed() {
    const SAMPLES: usize = 10_000_000;
    let dir = tempfile::tempdir().unwrap();
    let p = serve(dir.path());
    let job = paper_job(SAMPLES);
    let id = p.rest.submit(&job).await.unwrap().id;
    let reference = {
        let job = job.clone();
        tokio::task::spawn_blocking(move || reference_series(&job))
    };
    let done = tokio::time::timeout(
        Duration::from_secs(600),
        p.rest.wait_until(&id, |j| j.status.is_terminal()),
    )
    .await
    .expect("the job ends within 10 minutes")
    .unwrap();
    assert_eq!(
        (done.status, done.error.as_deref()),
        (JobStatus::Succeeded, None),
        "log:\n{}",
        p.log()
    );
    assert_eq!(done.samples, Some(SAMPLES as i64));
    let reference = reference.await.unwrap();

    // The CSV, line by line as it arrives: each number parses back to the engine's bits.
    let response = reqwest::get(format!("{}/v1/jobs/{id}/series?format=csv", p.http))
        .await
        .unwrap();
    assert_eq!(response.status(), 200);
    let mut body = response.bytes_stream();
    let mut pending: Vec<u8> = Vec::new();
    let mut row: Option<usize> = None;
    let columns: Vec<&[f64]> = reference
        .columns()
        .iter()
        .filter_map(|(_, c)| c.as_f64())
        .collect();
    let mut check = |line: &[u8]| {
        let line = std::str::from_utf8(line).unwrap();
        match row {
            None => assert!(line.starts_with("t,phi,"), "header {line:?}"),
            Some(i) => {
                for (k, cell) in line.split(',').take(columns.len()).enumerate() {
                    let value: f64 = cell.parse().unwrap();
                    assert_eq!(
                        value.to_bits(),
                        columns[k][i].to_bits(),
                        "row {i} column {k}"
                    );
                }
            }
        }
        row = Some(row.map_or(0, |i| i + 1));
    };
    while let Some(bytes) = body.next().await {
        pending.extend_from_slice(&bytes.unwrap());
        let mut start = 0;
        while let Some(end) = pending[start..].iter().position(|&b| b == b'\n') {
            check(&pending[start..start + end]);
            start += end + 1;
        }
        pending.drain(..start);
    }
    assert!(pending.is_empty(), "the CSV ends with a line break");
    assert_eq!(row, Some(SAMPLES), "a header and every sample");
}
