//! The job and net parsers over arbitrary JSON: whatever a client sends, preparing the job
//! never panics, and every rejection names the field it is about (its JSON path, or, for
//! the document as a whole, the missing field in the message).
//!
//! The inputs are the paper's jobs with one value anywhere replaced by arbitrary JSON
//! (so the parser gets past the fields before it and reaches every depth), inline nets
//! built from the net file's own field names, and arbitrary documents.

use meshdeploy_engine::{JobError, PreparedJob};
use proptest::prelude::*;
use serde_json::{Map, Value};

/// Field names of jobs and nets, so that arbitrary objects hit real fields too.
const NAMES: &[&str] = &[
    "truss",
    "bays",
    "batten_length",
    "longeron_length",
    "masses",
    "batten",
    "motion",
    "three_stage",
    "duration",
    "table",
    "t",
    "phi_deg",
    "phase",
    "speed_deg",
    "force_n",
    "plan",
    "limits",
    "max_force",
    "grid",
    "elastic",
    "polynomial",
    "coefficients",
    "onset",
    "cable_net",
    "net",
    "generate",
    "rings",
    "focal_length",
    "nodes",
    "elements",
    "id",
    "position",
    "attach",
    "end",
    "rest_length",
    "stiffness",
    "group",
    "samples",
    "drive",
    "diagonals",
    "gravity",
    "damping",
    "hinge",
    "unit",
    "ends",
    "start",
    "speed_deg",
];

/// Arbitrary JSON, numbers from the ordinary to the absurd.
fn json() -> impl Strategy<Value = Value> {
    let number = prop_oneof![
        any::<i64>().prop_map(Value::from),
        any::<u64>().prop_map(Value::from),
        (-1e3f64..1e3).prop_map(Value::from),
        prop_oneof![
            Just(1e308),
            Just(-1e308),
            Just(1e-300),
            Just(0.0),
            Just(-0.0)
        ]
        .prop_map(Value::from),
    ];
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::from),
        number,
        prop_oneof![
            proptest::sample::select(NAMES).prop_map(String::from),
            ".{0,8}"
        ]
        .prop_map(Value::from),
    ];
    leaf.prop_recursive(4, 48, 6, |inner| {
        prop_oneof![
            proptest::collection::vec(inner.clone(), 0..6).prop_map(Value::from),
            proptest::collection::vec(
                (
                    proptest::sample::select(NAMES).prop_map(String::from),
                    inner
                ),
                0..6
            )
            .prop_map(|kv| Value::Object(kv.into_iter().collect::<Map<_, _>>())),
        ]
    })
}

fn example(name: &str) -> Value {
    let path = format!("{}/../../examples/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Every JSON pointer of `v`, the root's children and deeper.
fn pointers(v: &Value, at: String, out: &mut Vec<String>) {
    match v {
        Value::Object(m) => {
            for (k, child) in m {
                let p = format!("{at}/{k}");
                out.push(p.clone());
                pointers(child, p, out);
            }
        }
        Value::Array(a) => {
            for (i, child) in a.iter().enumerate() {
                let p = format!("{at}/{i}");
                out.push(p.clone());
                pointers(child, p, out);
            }
        }
        _ => {}
    }
}

/// Prepares `job`: it must not panic, and a refusal must name its field.
fn check(job: &Value) -> Result<(), TestCaseError> {
    let text = job.to_string();
    let result = std::panic::catch_unwind(|| PreparedJob::from_json(&text).map(|_| ()));
    let Ok(result) = result else {
        return Err(TestCaseError::fail(format!("preparing panicked on {text}")));
    };
    if let Err(JobError { path, message }) = result {
        // The document as a whole: not an object, or a field missing at the top.
        let whole = !job.is_object() || message.contains('`');
        prop_assert!(
            !path.is_empty() || whole,
            "a refusal without its field: {message} for {text}"
        );
        prop_assert!(
            !message.contains("struct ")
                && !message.contains("expected u")
                && !message.contains("f64"),
            "a Rust type in the message: {message}"
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// The paper's jobs (a predesigned motion, a plan, a generated net) with one value
    /// anywhere replaced.
    #[test]
    fn a_job_with_any_value_replaced_is_prepared_or_refused_by_field(
        which in 0usize..3,
        pick in any::<proptest::sample::Index>(),
        value in json(),
    ) {
        let mut job = example(
            ["paper-18-bay.json", "paper-12-bay-net-plan.json", "paper-18-bay-net.json"][which],
        );
        let mut all = Vec::new();
        pointers(&job, String::new(), &mut all);
        let at = pick.get(&all).clone();
        *job.pointer_mut(&at).unwrap() = value;
        check(&job)?;
    }

    /// Inline nets made of arbitrary nodes and elements.
    #[test]
    fn an_arbitrary_inline_net_is_prepared_or_refused_by_field(
        nodes in proptest::collection::vec(json(), 0..6),
        elements in proptest::collection::vec(json(), 0..6),
    ) {
        let mut job = example("paper-18-bay.json");
        job["elastic"] = serde_json::json!({"cable_net": {"net": {
            "nodes": nodes, "elements": elements}}});
        check(&job)?;
    }

    /// Arbitrary documents.
    #[test]
    fn an_arbitrary_document_is_refused_by_field(doc in json()) {
        check(&doc)?;
    }
}
