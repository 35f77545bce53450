//! The OpenAPI document as a contract: the job schema it derives from the engine's types
//! admits every example job and refuses what the parser refuses, and every authenticated
//! path declares the shared error answers.

use std::path::Path;

use crate::common::*;
use serde_json::{Value, json};

/// The job schema of `doc` (`JobSpec` with the document's components) checked against
/// each `(name, job)` with Python's `jsonschema` (Draft 2020-12), by the interpreter that
/// `MESHDEPLOY_TEST_OPENAPI_VALIDATOR` names (openapi-spec-validator brings `jsonschema`):
/// each case's first errors, empty for a job the schema admits. `None` when the variable
/// is unset outside CI.
fn job_schema_errors(doc: &Value, cases: &[(String, Value)]) -> Option<Vec<Vec<String>>> {
    let python = crate::common::configured(
        "MESHDEPLOY_TEST_OPENAPI_VALIDATOR",
        "the job schema check skipped",
    )?;
    let dir = tempfile::tempdir().unwrap();
    let schema = json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$ref": "#/components/schemas/JobSpec",
        "components": doc["components"],
    });
    let jobs: Vec<&Value> = cases.iter().map(|(_, job)| job).collect();
    std::fs::write(dir.path().join("schema.json"), schema.to_string()).unwrap();
    std::fs::write(dir.path().join("jobs.json"), json!(jobs).to_string()).unwrap();
    let out = std::process::Command::new(python)
        .args([
            "-c",
            "import json, sys\n\
             from jsonschema import Draft202012Validator\n\
             schema = json.load(open(sys.argv[1]))\n\
             Draft202012Validator.check_schema(schema)\n\
             v = Draft202012Validator(schema)\n\
             print(json.dumps([[f\"{'/'.join(map(str, e.absolute_path))}: {e.message}\"\n\
                 for e in list(v.iter_errors(job))[:3]] for job in json.load(open(sys.argv[2]))]))",
        ])
        .arg(dir.path().join("schema.json"))
        .arg(dir.path().join("jobs.json"))
        .output()
        .expect("the validator's Python runs");
    assert!(
        out.status.success(),
        "jsonschema: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

fn example_jobs() -> Vec<(String, Value)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    let mut jobs: Vec<(String, Value)> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            let value: Value = serde_json::from_str(&text).unwrap();
            // A design study's job is its base.
            match value.get("base") {
                Some(base) if value.get("axes").is_some() => (format!("{name}#base"), base.clone()),
                _ => (name, value),
            }
        })
        .collect();
    jobs.sort_by(|a, b| a.0.cmp(&b.0));
    assert!(jobs.len() >= 5, "the examples: {jobs:?}");
    jobs
}

/// `job` with the value at the JSON pointer `at` replaced by `value` (or removed, for
/// `None`).
fn with(job: &Value, at: &str, value: Option<Value>) -> Value {
    let mut job = job.clone();
    let (parent, key) = at.rsplit_once('/').unwrap();
    let object = job.pointer_mut(parent).unwrap().as_object_mut().unwrap();
    match value {
        Some(v) => object.insert(key.to_string(), v),
        None => object.remove(key),
    };
    job
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_example_job_fits_the_job_schema_and_invalid_jobs_do_not() {
    let s = start_test_server(|_| {}).await;
    let (code, doc) = s.get("/openapi.json").await;
    s.stop().await;
    assert_eq!(code, 200);
    // Both submissions take the derived job schema.
    let body =
        &doc["paths"]["/v1/jobs"]["post"]["requestBody"]["content"]["application/json"]["schema"];
    assert_eq!(body["$ref"], "#/components/schemas/JobSpec", "{body}");
    let batch = &doc["paths"]["/v1/batches"]["post"]["requestBody"]["content"]["application/json"]
        ["schema"];
    assert_eq!(batch["$ref"], "#/components/schemas/BatchBody", "{batch}");
    let batch = &doc["components"]["schemas"]["BatchBody"];
    assert_eq!(
        batch["oneOf"][0]["items"]["$ref"], "#/components/schemas/JobSpec",
        "{batch}"
    );
    let spec = &doc["components"]["schemas"]["JobSpec"];
    assert_eq!(spec["additionalProperties"], false, "{spec}");
    assert!(
        spec["properties"]["samples"]["description"]
            .as_str()
            .is_some_and(|d| d.contains("10,000,000")),
        "doc comments describe the fields: {spec}"
    );

    let examples = example_jobs();
    for (name, job) in &examples {
        if let Err(e) = meshdeploy_engine::JobSpec::from_json(&job.to_string()) {
            panic!("{name} does not parse: {e}");
        }
    }
    let base = examples
        .iter()
        .find(|(name, _)| name == "paper-18-bay.json")
        .map(|(_, job)| job.clone())
        .unwrap();
    let three_stage = json!({"three_stage": {"duration": 100}});
    let table = json!({"t": [0, 100], "phi_deg": [1, 90]});
    // Jobs that the parser refuses, each for one reason.
    let invalid: Vec<(String, Value)> = [
        ("an unknown field", with(&base, "/colour", Some(json!("red")))),
        ("no truss", with(&base, "/truss", None)),
        ("no motion", with(&base, "/motion", None)),
        ("a number as text", with(&base, "/samples", Some(json!("1001")))),
        ("a fractional count", with(&base, "/samples", Some(json!(10.5)))),
        ("odd bays", with(&base, "/truss/bays", Some(json!(17)))),
        ("too few bays", with(&base, "/truss/bays", Some(json!(2)))),
        ("a negative mass", with(&base, "/truss/masses/sleeve", Some(json!(-1)))),
        ("an unknown mass", with(&base, "/truss/masses/cable", Some(json!(1)))),
        ("two gravity components", with(&base, "/gravity", Some(json!([0, -9.8])))),
        ("one sample", with(&base, "/samples", Some(json!(1)))),
        ("two motions", with(&base, "/motion", Some(json!({"three_stage": {"duration": 100}, "table": table})))),
        ("an unknown motion field", with(&base, "/motion", Some(json!({"three_stage": {"duration": 100, "speed": 1}})))),
        ("an unknown motion", with(&base, "/motion", Some(json!({"spiral": {}})))),
        ("a motion by name", with(&base, "/motion", Some(json!("three_stage")))),
        ("a ramp over half", with(&base, "/motion", Some(json!({"three_stage": {"duration": 100, "ramp_fraction": 0.6}})))),
        ("a one-row table", with(&base, "/motion", Some(json!({"table": {"t": [0], "phi_deg": [1]}})))),
        ("one end of a table", with(&base, "/motion", Some(json!({"table": {"t": [0, 100], "phi_deg": [1, 90], "ends": {"start": "rest"}}})))),
        ("an unknown end", with(&base, "/motion", Some(json!({"table": {"t": [0, 100], "phi_deg": [1, 90], "ends": "stopped"}})))),
        ("no net as a name", with(&base, "/elastic", Some(json!("none")))),
        ("an unknown elastic field", with(&base, "/elastic", Some(json!({"none": {"x": 1}})))),
        ("an unknown damping unit", with(&base, "/damping", Some(json!({"hinge": 1, "unit": "rad"})))),
        ("no drive diagonal", with(&base, "/drive", Some(json!({"diagonals": 0})))),
        ("an unknown sampling", with(&base, "/sampling", Some(json!("random")))),
        ("a plan without limits", with(&base, "/motion", Some(json!({"plan": {}})))),
        ("a plan margin of half", with(&base, "/motion", Some(json!({"plan": {"limits": {"max_force": 500, "margin": 0.5}}})))),
        ("two tension selections", with(&base, "/elastic", Some(json!({"cable_net": {"generate": {"rings": 2, "focal_length": 1.5}, "tensions": {"group": "front", "ids": [1]}}})))),
        ("no generator rings", with(&base, "/elastic", Some(json!({"cable_net": {"generate": {"rings": 0, "focal_length": 1.5}}})))),
        ("an element of one node", with(&base, "/elastic", Some(json!({"cable_net": {"net": {"nodes": [{"id": 1, "position": [0, 0, 0]}], "elements": [{"id": 1, "nodes": [1], "stiffness": 1}]}}})))),
    ]
    .into_iter()
    .map(|(why, job)| (why.to_string(), job))
    .collect();
    for (why, job) in &invalid {
        assert!(
            meshdeploy_engine::parse_job(&job.to_string()).is_err(),
            "the parser takes {why}: {job}"
        );
    }
    let mut cases = examples.clone();
    cases.push((
        "a three-stage motion".into(),
        with(&base, "/motion", Some(three_stage)),
    ));
    cases.extend(invalid.iter().cloned());
    let Some(errors) = job_schema_errors(&doc, &cases) else {
        return;
    };
    let valid = cases.len() - invalid.len();
    for ((name, _), errors) in cases.iter().zip(&errors).take(valid) {
        assert!(
            errors.is_empty(),
            "{name} does not fit the job schema: {errors:?}"
        );
    }
    for ((why, job), errors) in cases.iter().zip(&errors).skip(valid) {
        assert!(!errors.is_empty(), "the job schema admits {why}: {job}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_authenticated_path_declares_the_shared_errors() {
    let s = start_test_server(|_| {}).await;
    let (code, doc) = s.get("/openapi.json").await;
    s.stop().await;
    assert_eq!(code, 200);
    let mut authenticated = 0;
    for (path, item) in doc["paths"].as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            if op["security"] == json!([{}]) {
                continue;
            }
            authenticated += 1;
            for (status, name) in [
                ("401", "Unauthenticated"),
                ("403", "Forbidden"),
                ("429", "TooManyRequests"),
                ("503", "Unavailable"),
            ] {
                assert_eq!(
                    op["responses"][status]["$ref"],
                    format!("#/components/responses/{name}"),
                    "{method} {path} {status}"
                );
            }
        }
    }
    assert!(authenticated >= 10, "{authenticated}");
    let responses = &doc["components"]["responses"];
    for name in [
        "Unauthenticated",
        "Forbidden",
        "TooManyRequests",
        "Unavailable",
    ] {
        assert_eq!(
            responses[name]["content"]["application/problem+json"]["schema"]["$ref"],
            "#/components/schemas/Problem",
            "{name}"
        );
    }
    assert!(responses["TooManyRequests"]["headers"]["Retry-After"].is_object());
    assert!(responses["Unavailable"]["headers"]["Retry-After"].is_object());
    assert!(responses["Unauthenticated"]["headers"]["WWW-Authenticate"].is_object());
}

/// The links of the submission answers name operations of the document, by parameters
/// those operations have, from fields the answer's schema has.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_links_of_submissions_name_operations_and_their_parameters() {
    let s = start_test_server(|_| {}).await;
    let (code, doc) = s.get("/openapi.json").await;
    s.stop().await;
    assert_eq!(code, 200);
    let mut operations = std::collections::HashMap::new();
    for item in doc["paths"].as_object().unwrap().values() {
        for op in item.as_object().unwrap().values() {
            if let Some(id) = op["operationId"].as_str() {
                operations.insert(id.to_string(), op.clone());
            }
        }
    }
    let mut checked = 0;
    for (path, fields) in [
        ("/v1/jobs", ["id", "hash"].as_slice()),
        ("/v1/batches", ["batch_id"].as_slice()),
    ] {
        let accepted = &doc["paths"][path]["post"]["responses"]["202"];
        let links = accepted["links"].as_object().expect("links");
        for (name, link) in links {
            let target = &operations[link["operationId"].as_str().unwrap()];
            for (parameter, expression) in link["parameters"].as_object().unwrap() {
                let declared = target["parameters"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|p| p["name"] == *parameter && p["in"] == "path");
                assert!(declared, "{path} {name}: {parameter}");
                let field = expression
                    .as_str()
                    .unwrap()
                    .strip_prefix("$response.body#/")
                    .unwrap();
                assert!(fields.contains(&field), "{path} {name}: {field}");
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 5);
    // The statuses in the answers' schema are the names the answers carry.
    assert_eq!(
        doc["components"]["schemas"]["JobStatus"]["enum"],
        json!(["queued", "running", "succeeded", "failed", "cancelled"])
    );
}
