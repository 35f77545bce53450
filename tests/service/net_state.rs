//! `GET /v1/jobs/{id}/net` with the real engine: the net of a succeeded job at two angles
//! is the engine's answer for the same job, number for number; a bad angle is 422 naming
//! `phi_deg`, a missing one 400, an unknown job 404, a job without a net 409.

use std::sync::Arc;

use crate::common::{paper_job, test_config, wait_status};
use meshdeploy::api::server::start;
use meshdeploy::client::RestClient;
use meshdeploy::engine::net_state::NetState;
use meshdeploy::engine::{PreparedJob, RunContext};
use meshdeploy::service::physics::PhysicsEngine;
use meshdeploy::store::JobStatus;
use serde_json::Value;

/// The 12-bay example with its generated one-ring net, 101 samples.
fn net_job() -> String {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/paper-12-bay-net.json"
    ))
    .unwrap();
    let mut v: Value = serde_json::from_str(&text).unwrap();
    v["samples"] = Value::from(101);
    v.to_string()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_net_at_an_angle_is_the_engines_for_the_job() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(test_config(dir.path()), Arc::new(PhysicsEngine::default()))
        .await
        .unwrap();
    let http = server.http_url();
    let rest = RestClient::new(&http).unwrap();
    let raw = crate::common::raw_http();
    let get = async |path: String| {
        let response = raw.get(format!("{http}{path}")).send().await.unwrap();
        let code = response.status().as_u16();
        let content_type = response
            .headers()
            .get("content-type")
            .map(|v| v.to_str().unwrap().to_string())
            .unwrap_or_default();
        let body: Value = response.json().await.unwrap_or(Value::Null);
        (code, content_type, body)
    };

    let job = net_job();
    let id = rest.submit(&job).await.unwrap().id;
    wait_status(&rest, &id, JobStatus::Succeeded).await;
    let engine = PreparedJob::from_json(&job).unwrap();
    for phi_deg in [82.5, 90.0] {
        let (code, _, body) = get(format!("/v1/jobs/{id}/net?phi_deg={phi_deg}")).await;
        assert_eq!(code, 200, "{body}");
        let served: NetState = serde_json::from_value(body).unwrap();
        let expected = engine.net_state(phi_deg, &RunContext::silent()).unwrap();
        // Every number as the engine computes it (JSON round-trips f64 exactly).
        assert_eq!(served, expected, "{phi_deg} deg");
        assert!(served.energy > 0.0);
        assert_eq!(served.phi_range_deg, [1.0, 90.0]);
    }

    // Out of range, or not finite: 422 naming `phi_deg` and the range.
    for bad in ["95", "0.5", "NaN", "inf"] {
        let (code, content_type, body) = get(format!("/v1/jobs/{id}/net?phi_deg={bad}")).await;
        assert_eq!(code, 422, "{bad}: {body}");
        assert_eq!(content_type, "application/problem+json");
        assert_eq!(body["field"], "phi_deg", "{body}");
        assert_eq!(body["type"], "urn:meshdeploy:problem:invalid-job");
        assert!(
            body["detail"].as_str().unwrap().contains("[1, 90]"),
            "{body}"
        );
    }
    // Missing or not a number: 400, like any bad query.
    for query in ["", "?phi_deg=steep"] {
        let (code, _, body) = get(format!("/v1/jobs/{id}/net{query}")).await;
        assert_eq!(code, 400, "{query}: {body}");
        assert_eq!(body["type"], "urn:meshdeploy:problem:bad-query");
    }
    // An unknown job: 404.
    let missing = "00000000-0000-0000-0000-000000000000";
    let (code, _, body) = get(format!("/v1/jobs/{missing}/net?phi_deg=80")).await;
    assert_eq!(code, 404, "{body}");
    assert_eq!(body["type"], "urn:meshdeploy:problem:not-found");
    // A job without a net: 409, naming `elastic.cable_net`.
    let plain = rest.submit(&paper_job(101)).await.unwrap().id;
    wait_status(&rest, &plain, JobStatus::Succeeded).await;
    let (code, _, body) = get(format!("/v1/jobs/{plain}/net?phi_deg=80")).await;
    assert_eq!(code, 409, "{body}");
    assert_eq!(body["type"], "urn:meshdeploy:problem:conflict");
    assert!(
        body["detail"]
            .as_str()
            .unwrap()
            .contains("elastic.cable_net"),
        "{body}"
    );
    server.shutdown().await;
}
