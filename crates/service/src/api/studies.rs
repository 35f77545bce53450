//! The REST handlers of design studies (see [`crate::service::study`]): submit, list,
//! overview, table (JSON, CSV, NDJSON), event stream and cancellation.

use std::sync::Arc;
use std::time::Duration;

use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use futures::StreamExt;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::rest::{ApiResult, Caller, Problem, bad_query, utf8, who};
use crate::service::study::{StudyAccepted, StudyEvent, StudyOverview, StudyState, StudyTable};
use crate::service::{Service, ServiceError};
use crate::store::StudyRecord;

/// A study's answer to its submission.
#[derive(Debug, Serialize, ToSchema)]
pub struct StudyAcceptedView {
    pub id: String,
    pub name: Option<String>,
    /// `running` (points are computed by the workers of every instance).
    pub state: StudyState,
    /// Points of the design (frontier points come later).
    pub points: i64,
    /// Points whose result is already stored: answered from the cache, nothing computed.
    pub cached: usize,
    /// Points to compute (`points - cached`).
    pub to_compute: i64,
    pub created_at_ms: i64,
}

impl StudyAcceptedView {
    fn of(a: StudyAccepted) -> Self {
        let cached = i64::try_from(a.cached).unwrap_or(0);
        Self {
            id: a.study.id,
            name: a.study.name,
            state: StudyState::Running,
            points: a.study.points,
            cached: a.cached,
            to_compute: (a.study.points - cached).max(0),
            created_at_ms: a.study.created_at,
        }
    }
}

/// A study as listed.
#[derive(Debug, Serialize, ToSchema)]
pub struct StudyListItem {
    pub id: String,
    pub name: Option<String>,
    pub state: StudyState,
    pub error: Option<String>,
    /// Points so far.
    pub points: i64,
    /// Points recorded as finished.
    pub done: i64,
    pub created_at_ms: i64,
    pub finished_at_ms: Option<i64>,
}

impl StudyListItem {
    fn of(r: StudyRecord) -> Self {
        Self {
            state: r.state.parse().unwrap_or(StudyState::Running),
            id: r.id,
            name: r.name,
            error: r.error,
            points: r.points,
            done: r.recorded,
            created_at_ms: r.created_at,
            finished_at_ms: r.finished_at,
        }
    }
}

/// Studies, newest first.
#[derive(Debug, Serialize, ToSchema)]
pub struct StudyList {
    pub studies: Vec<StudyListItem>,
}

/// A study's progress and what is known so far.
#[derive(Debug, Serialize, ToSchema)]
pub struct StudyView {
    pub id: String,
    pub name: Option<String>,
    pub state: StudyState,
    /// Why the study failed or was cancelled.
    pub error: Option<String>,
    /// Points so far (design points, then frontier points).
    pub points: usize,
    /// Points whose job has finished.
    pub done: usize,
    /// Points by status: `pending` (not yet queued), `queued`, `running`, `succeeded`,
    /// `failed`, `cancelled`.
    #[schema(value_type = Object)]
    pub counts: std::collections::BTreeMap<String, usize>,
    /// Points answered from the result cache.
    pub cached: usize,
    /// The points that satisfy `rank.subject_to`, best first (at most 100; the table has
    /// them all): `{"minimize" | "maximize": metric, "points": [{"index", "value"}]}`.
    #[schema(value_type = Option<Object>)]
    pub ranking: Option<serde_json::Value>,
    /// The frontier so far: `{"axis", "metric", "tolerance", "lines": [{"fixed",
    /// "crossings": [{"below", "above", "estimate", "from", "to", "converged"}]}]}`.
    #[schema(value_type = Option<Object>)]
    pub frontier: Option<serde_json::Value>,
    /// The study's layout, for drawing its table: the axes, whether the design is a grid,
    /// the metric columns of a row, and the metrics a feasible point has `true`.
    pub layout: StudyLayout,
    pub created_at_ms: i64,
    pub finished_at_ms: Option<i64>,
}

/// One axis of a study: its path and spacing (`linear` or `log`).
#[derive(Debug, Serialize, ToSchema)]
pub struct StudyAxisView {
    pub path: String,
    pub scale: String,
}

/// How a study's rows are laid out (see [`StudyView::layout`]).
#[derive(Debug, Serialize, ToSchema)]
pub struct StudyLayout {
    pub axes: Vec<StudyAxisView>,
    /// The design is `grid` (a frontier and a heatmap need one).
    pub grid: bool,
    /// The metric columns of each row, in table order.
    pub columns: Vec<String>,
    /// `rank.subject_to`, or the frontier's metric when there is no ranking constraint.
    pub feasible_when: Vec<String>,
}

impl StudyLayout {
    fn of(spec: &meshdeploy_engine::study::StudySpec) -> Self {
        Self {
            axes: spec
                .axes
                .iter()
                .map(|a| StudyAxisView {
                    path: a.path.clone(),
                    scale: match a.scale {
                        meshdeploy_engine::study::Scale::Linear => "linear",
                        meshdeploy_engine::study::Scale::Log => "log",
                    }
                    .into(),
                })
                .collect(),
            grid: matches!(spec.design(), Ok(meshdeploy_engine::study::Design::Grid)),
            columns: spec.columns(),
            feasible_when: spec.feasible_when(),
        }
    }
}

impl StudyView {
    pub fn of(t: &StudyTable) -> Self {
        let StudyOverview {
            points,
            done,
            counts,
            cached,
            ranking,
            frontier,
        } = t.overview();
        Self {
            id: t.record.id.clone(),
            name: t.record.name.clone(),
            state: t.state(),
            error: t.record.error.clone(),
            points,
            done,
            counts,
            cached,
            ranking: ranking.and_then(|r| serde_json::to_value(r).ok()),
            frontier: frontier.and_then(|f| serde_json::to_value(f).ok()),
            layout: StudyLayout::of(&t.spec),
            created_at_ms: t.record.created_at,
            finished_at_ms: t.record.finished_at,
        }
    }
}

/// Submit a design study: every point is checked first (an invalid one refuses the study,
/// `field` naming `points[k] (path=value, ...)` and the job's field), then the points are
/// computed as ordinary jobs, the cached ones answered at once.
#[utoipa::path(post, path = "/v1/studies",
    request_body(content = super::openapi::StudyBody, description = "A design study", content_type = "application/json"),
    responses(
        (status = 202, description = "Accepted; its points are being computed", body = StudyAcceptedView),
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body over the limit", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "An invalid study or point, or more points than the server's study limit; `field` names it", body = Problem, content_type = "application/problem+json"),
    ))]
pub(super) async fn submit_study(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    body: Result<Bytes, BytesRejection>,
) -> ApiResult<Response> {
    let body = body?;
    let accepted = svc.submit_study(utf8(&body)?, who(&caller)).await?;
    let location = format!("/v1/studies/{}", accepted.study.id);
    let mut res = (
        StatusCode::ACCEPTED,
        axum::Json(StudyAcceptedView::of(accepted)),
    )
        .into_response();
    if let Ok(v) = HeaderValue::from_str(&location) {
        res.headers_mut().insert(header::LOCATION, v);
    }
    Ok(res)
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub(super) struct StudyListQuery {
    /// At most this many, 1..=1000 (default 100).
    #[param(minimum = 1, maximum = 1000)]
    limit: Option<u32>,
}

/// Studies, newest first.
#[utoipa::path(get, path = "/v1/studies", params(StudyListQuery),
    responses((status = 200, description = "Studies, newest first", body = StudyList),
        (status = 400, description = "A bad query parameter", body = Problem, content_type = "application/problem+json")))]
pub(super) async fn list_studies(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    q: Result<Query<StudyListQuery>, QueryRejection>,
) -> ApiResult<axum::Json<StudyList>> {
    let Query(q) = q?;
    let limit = q.limit.unwrap_or(100);
    if !(1..=1000).contains(&limit) {
        return Err(bad_query(
            "limit",
            format!("must be in 1..=1000, got {limit}"),
        ));
    }
    let studies = svc.list_studies(who(&caller), limit).await?;
    Ok(axum::Json(StudyList {
        studies: studies.into_iter().map(StudyListItem::of).collect(),
    }))
}

/// A study: progress (`done` of `points`), counts by status, the ranking and the frontier
/// so far.
#[utoipa::path(get, path = "/v1/studies/{id}", params(("id" = String, Path)),
    responses((status = 200, description = "The study", body = StudyView),
        (status = 404, description = "No such study", body = Problem, content_type = "application/problem+json")))]
pub(super) async fn get_study(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    Path(id): Path<String>,
) -> ApiResult<axum::Json<StudyView>> {
    let table = svc.study(&id, who(&caller)).await?;
    Ok(axum::Json(StudyView::of(&table)))
}

/// Cancel a study: no more of its points are queued, and its queued or running jobs that
/// no other study or job shares are cancelled; a finished study is a conflict (409).
#[utoipa::path(delete, path = "/v1/studies/{id}", params(("id" = String, Path)),
    responses((status = 202, description = "Cancelled", body = StudyView),
        (status = 404, description = "No such study", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The study has ended", body = Problem, content_type = "application/problem+json")))]
pub(super) async fn cancel_study(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    Path(id): Path<String>,
) -> ApiResult<(StatusCode, axum::Json<StudyView>)> {
    let table = svc.cancel_study(&id, who(&caller)).await?;
    Ok((StatusCode::ACCEPTED, axum::Json(StudyView::of(&table))))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub(super) struct TableQuery {
    /// `json` (default), `csv` or `ndjson` (one row object per line).
    #[param(pattern = "^(json|csv|ndjson)$")]
    format: Option<String>,
}

/// A study's table: one row per point (index, kind, the axis values, the metrics, status,
/// error, warnings, job id), as JSON (`{"name", "rows", "ranking", "frontier"}`), CSV or
/// NDJSON.
#[utoipa::path(get, path = "/v1/studies/{id}/table", params(("id" = String, Path), TableQuery),
    responses(
        (status = 200, description = "The table: `application/json`, `text/csv` or `application/x-ndjson`",
            content((Object = "application/json"), (String = "text/csv"), (String = "application/x-ndjson"))),
        (status = 400, description = "A bad query parameter", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such study", body = Problem, content_type = "application/problem+json")))]
pub(super) async fn get_table(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    Path(id): Path<String>,
    q: Result<Query<TableQuery>, QueryRejection>,
) -> ApiResult<Response> {
    let Query(q) = q?;
    let format = match q.format.as_deref().unwrap_or("json") {
        f @ ("json" | "csv" | "ndjson") => f.to_string(),
        other => {
            return Err(bad_query(
                "format",
                format!("must be json, csv or ndjson; got {other:?}"),
            ));
        }
    };
    let table = svc.study(&id, who(&caller)).await?;
    // Serialising thousands of rows is CPU work: off the runtime.
    let (content_type, body) = tokio::task::spawn_blocking(move || table_body(&table, &format))
        .await
        .map_err(|e| ServiceError::Internal(format!("writing a study's table: {e}")))??;
    Ok(([(header::CONTENT_TYPE, content_type)], body).into_response())
}

/// The table of a study in `format` (`json`, `csv` or `ndjson`): its content type and
/// bytes.
pub fn table_body(t: &StudyTable, format: &str) -> Result<(&'static str, Vec<u8>), ServiceError> {
    let internal = |e: String| ServiceError::Internal(format!("writing a study's table: {e}"));
    Ok(match format {
        "csv" => ("text/csv", t.spec.csv(&t.rows)),
        "ndjson" => {
            let mut out = Vec::new();
            for row in &t.rows {
                serde_json::to_writer(&mut out, &t.spec.row_object(row))
                    .map_err(|e| internal(e.to_string()))?;
                out.push(b'\n');
            }
            ("application/x-ndjson", out)
        }
        _ => {
            #[derive(Serialize)]
            struct Table<'a> {
                name: &'a Option<String>,
                rows: Vec<meshdeploy_engine::study::table::RowObject<'a>>,
                ranking: Option<meshdeploy_engine::study::Ranking>,
                frontier: Option<crate::service::study::FrontierView>,
            }
            let doc = Table {
                name: &t.spec.name,
                rows: t.rows.iter().map(|r| t.spec.row_object(r)).collect(),
                ranking: t.spec.ranking(&t.rows),
                frontier: t.frontier(),
            };
            let mut out = serde_json::to_vec(&doc).map_err(|e| internal(e.to_string()))?;
            out.push(b'\n');
            ("application/json", out)
        }
    })
}

/// Server-Sent Events: a `row` event (the row object of the table) for every point as it
/// finishes, then `done` (the study, as `GET /v1/studies/{id}` shows it) once the study has
/// ended. Each `row` event's `id` numbers the finished points from 1; a client that
/// reconnects with `Last-Event-ID` gets the rows after it only.
#[utoipa::path(get, path = "/v1/studies/{id}/events", params(("id" = String, Path)),
    responses((status = 200, description = "An event stream", content_type = "text/event-stream"),
              (status = 400, description = "A bad Last-Event-ID", body = Problem, content_type = "application/problem+json"),
              (status = 404, description = "No such study", body = Problem, content_type = "application/problem+json")))]
pub(super) async fn study_events(
    State(svc): State<Arc<Service>>,
    caller: Caller,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    let after = match headers.get("last-event-id") {
        None => 0,
        Some(v) => v
            .to_str()
            .ok()
            .and_then(|v| v.trim().parse::<i64>().ok())
            .filter(|&n| n >= 0)
            .ok_or_else(|| {
                bad_query(
                    "Last-Event-ID",
                    format!("must be the id of an event of this stream (a count), got {v:?}"),
                )
            })?,
    };
    let record = svc.study_record(&id, who(&caller)).await?;
    let spec = svc.study(&record.id, who(&caller)).await?.spec;
    let events = svc.study_events(id, who(&caller).cloned(), after).map(
        move |e| -> Result<Event, axum::Error> {
            match e {
                Ok(StudyEvent::Row { seq, row }) => Ok(Event::default()
                    .event("row")
                    .id(seq.to_string())
                    .json_data(spec.row_object(&row))?),
                Ok(StudyEvent::Ended(table)) => Event::default()
                    .event("done")
                    .json_data(StudyView::of(&table)),
                Err(e) => Ok(Event::default().event("error").data(e.to_string())),
            }
        },
    );
    Ok(Sse::new(events)
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(15)))
        .into_response())
}
