//! The parts of the OpenAPI document that no handler attribute states: the error answers
//! every authenticated path shares ([`SharedErrors`]), the closed objects of the job
//! schema ([`ClosedJobObjects`]) and the links from a submission's answer to the job's
//! other operations ([`JobLinks`]).

use std::collections::BTreeSet;

use utoipa::openapi::content::ContentBuilder;
use utoipa::openapi::header::HeaderBuilder;
use utoipa::openapi::path::Operation;
use utoipa::openapi::response::ResponseBuilder;
use utoipa::openapi::schema::{AdditionalProperties, ArrayItems, ObjectBuilder, Schema, Type};
use utoipa::openapi::{OpenApi, Ref, RefOr};

/// The shared error answers: each a component response with a problem document, by
/// status.
const SHARED: [(&str, &str); 4] = [
    ("401", "Unauthenticated"),
    ("403", "Forbidden"),
    ("429", "TooManyRequests"),
    ("503", "Unavailable"),
];

fn problem_response(
    description: &str,
    retry_after: Option<&str>,
) -> RefOr<utoipa::openapi::Response> {
    let mut response = ResponseBuilder::new().description(description).content(
        "application/problem+json",
        ContentBuilder::new()
            .schema(Some(Ref::from_schema_name("Problem")))
            .build(),
    );
    if let Some(why) = retry_after {
        response = response.header(
            "Retry-After",
            HeaderBuilder::new()
                .schema(Some(
                    ObjectBuilder::new()
                        .schema_type(Type::Integer)
                        .minimum(Some(0)),
                ))
                .description(Some(why))
                .build(),
        );
    }
    response.build().into()
}

/// Declares 401, 403, 429 and 503 on every path that needs an API key (every path but the
/// open ones, whose `security` is the empty requirement): each of those reads or writes
/// the database, and each is counted against the key's quota.
pub struct SharedErrors;

impl utoipa::Modify for SharedErrors {
    fn modify(&self, openapi: &mut OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        let unauthenticated = ResponseBuilder::new()
            .description(
                "No API key, or one unknown or revoked (`unauthenticated`); with \
                 `WWW-Authenticate: Bearer`",
            )
            .header(
                "WWW-Authenticate",
                HeaderBuilder::new()
                    .schema(Some(ObjectBuilder::new().schema_type(Type::String)))
                    .description(Some("`Bearer`"))
                    .build(),
            )
            .content(
                "application/problem+json",
                ContentBuilder::new()
                    .schema(Some(Ref::from_schema_name("Problem")))
                    .build(),
            )
            .build();
        components
            .responses
            .insert("Unauthenticated".into(), unauthenticated.into());
        components.responses.insert(
            "Forbidden".into(),
            problem_response("The API key lacks the request's scope (`forbidden`)", None),
        );
        components.responses.insert(
            "TooManyRequests".into(),
            problem_response(
                "Over the key's quota (`quota-exceeded`) or the queue is full (`queue-full`)",
                Some("Seconds to wait before retrying"),
            ),
        );
        components.responses.insert(
            "Unavailable".into(),
            problem_response(
                "The database cannot be reached (`database-unavailable`; nothing was \
                 accepted), or the server is shutting down (`shutting-down`)",
                Some("Seconds to wait before retrying (an unreachable database)"),
            ),
        );
        for item in openapi.paths.paths.values_mut() {
            for op in [
                &mut item.get,
                &mut item.put,
                &mut item.post,
                &mut item.delete,
                &mut item.patch,
            ]
            .into_iter()
            .flatten()
            {
                if is_open(op) {
                    continue;
                }
                for (status, name) in SHARED {
                    op.responses
                        .responses
                        .insert(status.into(), Ref::from_response_name(name).into());
                }
            }
        }
    }
}

/// Whether an operation needs no key: its own security is the empty requirement.
fn is_open(op: &Operation) -> bool {
    op.security.as_ref().is_some_and(|reqs| {
        reqs.iter()
            .all(|r| serde_json::to_value(r).is_ok_and(|v| v == serde_json::json!({})))
    })
}

/// Links from the answers of `POST /v1/jobs` and `POST /v1/batches` to the operations on
/// what they made: the job by its `id` (get, cancel, its series), its result by its
/// `hash`, the batch by its `batch_id`. Clients and contract testers (schemathesis's
/// stateful phase) follow them from a submission to the job's own paths. The event stream
/// has no link: it stays open while a job is queued.
pub struct JobLinks;

impl utoipa::Modify for JobLinks {
    fn modify(&self, openapi: &mut OpenApi) {
        use utoipa::openapi::link::LinkBuilder;
        let link = |operation: &str, parameter: &str, field: &str| {
            LinkBuilder::new()
                .operation_id(operation)
                .parameter(parameter, format!("$response.body#/{field}"))
                .build()
        };
        let submitted = [
            ("GetJob", link("get_job", "id", "id")),
            ("CancelJob", link("cancel_job", "id", "id")),
            ("GetSeries", link("get_series", "id", "id")),
            ("GetResult", link("get_result", "hash", "hash")),
        ];
        let batch = [("GetBatch", link("get_batch", "id", "batch_id"))];
        for (path, links) in [("/v1/jobs", &submitted[..]), ("/v1/batches", &batch[..])] {
            let Some(RefOr::T(accepted)) = openapi
                .paths
                .paths
                .get_mut(path)
                .and_then(|item| item.post.as_mut())
                .and_then(|op| op.responses.responses.get_mut("202"))
            else {
                continue;
            };
            for (name, link) in links {
                accepted.links.insert((*name).into(), link.clone().into());
            }
        }
    }
}

/// Closes every object of the job schema (`JobSpec` and every schema it references) to
/// other properties: every type of the job rejects unknown fields
/// (`#[serde(deny_unknown_fields)]`), and an externally tagged enum's object takes its one
/// variant's key only, which the derive states for structs but not for the objects of enum
/// variants.
pub struct ClosedJobObjects;

impl utoipa::Modify for ClosedJobObjects {
    fn modify(&self, openapi: &mut OpenApi) {
        let Some(components) = openapi.components.as_mut() else {
            return;
        };
        let mut todo = vec!["JobSpec".to_string()];
        let mut seen = BTreeSet::new();
        while let Some(name) = todo.pop() {
            if !seen.insert(name.clone()) {
                continue;
            }
            if let Some(schema) = components.schemas.get_mut(&name) {
                close(schema, &mut todo);
            }
        }
    }
}

/// Closes the objects of `schema` and pushes the names of the schemas it references.
fn close(schema: &mut RefOr<Schema>, refs: &mut Vec<String>) {
    let schema = match schema {
        RefOr::Ref(r) => {
            if let Some(name) = r.ref_location.strip_prefix("#/components/schemas/") {
                refs.push(name.to_string());
            }
            return;
        }
        RefOr::T(schema) => schema,
    };
    match schema {
        Schema::Object(o) => {
            let is_object = match &o.schema_type {
                utoipa::openapi::schema::SchemaType::Type(t) => *t == Type::Object,
                utoipa::openapi::schema::SchemaType::Array(ts) => ts.contains(&Type::Object),
                utoipa::openapi::schema::SchemaType::AnyValue => false,
            };
            if is_object && o.additional_properties.is_none() {
                o.additional_properties = Some(Box::new(AdditionalProperties::FreeForm(false)));
            }
            for p in o.properties.values_mut() {
                close(p, refs);
            }
        }
        Schema::Array(a) => {
            if let ArrayItems::RefOrSchema(items) = &mut a.items {
                close(items, refs);
            }
        }
        Schema::OneOf(s) => s.items.iter_mut().for_each(|i| close(i, refs)),
        Schema::AllOf(s) => s.items.iter_mut().for_each(|i| close(i, refs)),
        Schema::AnyOf(s) => s.items.iter_mut().for_each(|i| close(i, refs)),
        _ => {}
    }
}

/// The body of `POST /v1/batches`: a JSON array of jobs, or an object with the jobs as
/// `jobs` (its other members are ignored); at least one job either way.
pub struct BatchBody;

impl utoipa::PartialSchema for BatchBody {
    fn schema() -> RefOr<Schema> {
        use utoipa::openapi::schema::{ArrayBuilder, OneOfBuilder};
        let jobs = || {
            ArrayBuilder::new()
                .items(Ref::from_schema_name("JobSpec"))
                .min_items(Some(1))
        };
        OneOfBuilder::new()
            .description(Some(
                "`[job, ...]` or `{\"jobs\": [job, ...]}`, at least one job; every job is \
                 validated before any is queued",
            ))
            .item(jobs())
            .item(
                ObjectBuilder::new()
                    .schema_type(Type::Object)
                    .property("jobs", jobs())
                    .required("jobs"),
            )
            .into()
    }
}

impl utoipa::ToSchema for BatchBody {
    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        use utoipa::PartialSchema;
        schemas.push(("JobSpec".into(), meshdeploy_engine::JobSpec::schema()));
        <meshdeploy_engine::JobSpec as utoipa::ToSchema>::schemas(schemas);
    }
}

/// The body of `POST /v1/studies`: a design study. Its `base` is a job (checked point by
/// point with the axis values set, so the schema states only that it is an object).
pub struct StudyBody;

impl utoipa::PartialSchema for StudyBody {
    fn schema() -> RefOr<Schema> {
        use utoipa::openapi::schema::{ArrayBuilder, OneOfBuilder};
        let string = || ObjectBuilder::new().schema_type(Type::String);
        let strings = || ArrayBuilder::new().items(string());
        let scalar = || {
            ObjectBuilder::new().schema_type(utoipa::openapi::schema::SchemaType::Array(vec![
                Type::Number,
                Type::String,
                Type::Boolean,
                Type::Null,
            ]))
        };
        let closed = || AdditionalProperties::FreeForm(false);
        let axis = ObjectBuilder::new()
            .schema_type(Type::Object)
            .property(
                "path",
                string().description(Some(
                    "Dotted path into the job (`truss.bays`, `gravity[1]`)",
                )),
            )
            .required("path")
            .property("values", ArrayBuilder::new().items(scalar()))
            .property(
                "range",
                ArrayBuilder::new()
                    .items(ObjectBuilder::new().schema_type(Type::Number))
                    .min_items(Some(2))
                    .max_items(Some(2)),
            )
            .property(
                "steps",
                ObjectBuilder::new()
                    .schema_type(Type::Integer)
                    .minimum(Some(0)),
            )
            .property("scale", string().enum_values(Some(["linear", "log"])))
            .additional_properties(Some(closed()));
        let sample = ObjectBuilder::new()
            .schema_type(Type::Object)
            .property("sample", string().enum_values(Some(["lhs", "sobol"])))
            .property(
                "count",
                ObjectBuilder::new()
                    .schema_type(Type::Integer)
                    .minimum(Some(0)),
            )
            .property(
                "seed",
                ObjectBuilder::new()
                    .schema_type(Type::Integer)
                    .minimum(Some(0)),
            )
            .additional_properties(Some(closed()));
        let design = OneOfBuilder::new()
            .item(string().enum_values(Some(["grid", "zip"])))
            .item(sample);
        let rank = ObjectBuilder::new()
            .schema_type(Type::Object)
            .property("minimize", string())
            .property("maximize", string())
            .property("subject_to", strings())
            .additional_properties(Some(closed()));
        let frontier = ObjectBuilder::new()
            .schema_type(Type::Object)
            .property("axis", string())
            .property("metric", string())
            .property("tolerance", ObjectBuilder::new().schema_type(Type::Number))
            .additional_properties(Some(closed()));
        ObjectBuilder::new()
            .schema_type(Type::Object)
            .description(Some(
                "A design study: the base job, the axes and how they combine, the metrics \
                 read from each point's summary, the ranking and the frontier",
            ))
            .property("name", string())
            .property(
                "base",
                ObjectBuilder::new()
                    .schema_type(Type::Object)
                    .description(Some("The job every point starts from")),
            )
            .required("base")
            .property("axes", ArrayBuilder::new().items(axis))
            .required("axes")
            .property("design", design)
            .property("metrics", strings())
            .property("rank", rank)
            .property("frontier", frontier)
            .additional_properties(Some(closed()))
            .into()
    }
}

impl utoipa::ToSchema for StudyBody {}
