//! The table of a study: one [`Row`] per point (its axis values, how it ended, the values
//! of the study's [`columns`](StudySpec::columns)), written as CSV or as one JSON object a
//! row, and the [`Ranking`] of its rows.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::{Goal, NotScalar, Step, StudySpec, get_path, parse_path};

/// What put a point in the study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointKind {
    /// A point of the design: of the grid, the zip, the Latin hypercube or the Sobol'
    /// sequence.
    Grid,
    /// A bisection point of the frontier ([`StudySpec::frontier_round`]).
    Frontier,
}

impl PointKind {
    /// The name in tables: `grid`, `frontier`.
    pub fn as_str(self) -> &'static str {
        match self {
            PointKind::Grid => "grid",
            PointKind::Frontier => "frontier",
        }
    }
}

/// A row's status while it waits.
pub const QUEUED: &str = "queued";
/// A row's status while its job runs.
pub const RUNNING: &str = "running";
/// The status of a row whose job succeeded (its metrics are set).
pub const SUCCEEDED: &str = "succeeded";
/// The status of a row whose job failed (`error` says why).
pub const FAILED: &str = "failed";
/// The status of a row whose job was cancelled.
pub const CANCELLED: &str = "cancelled";

/// Whether a status is final: `succeeded`, `failed` or `cancelled`.
pub fn is_terminal(status: &str) -> bool {
    [SUCCEEDED, FAILED, CANCELLED].contains(&status)
}

/// One point of a study and how it ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// The point's place in the study: the design's points first (0..), then the frontier's
    /// in the order they were made.
    pub index: usize,
    pub kind: PointKind,
    /// The value of each axis, in the order of the axes.
    pub values: Vec<Value>,
    /// `queued`, `running`, `succeeded`, `failed` or `cancelled`.
    pub status: String,
    /// One value per [`StudySpec::columns`]; `null` unless succeeded (and where the
    /// summary has no such field).
    pub metrics: Vec<Value>,
    /// Why the point failed.
    pub error: Option<String>,
    /// The summary's warnings, when succeeded.
    pub warnings: Vec<String>,
    /// The service's job id; `None` for a point run locally.
    pub job_id: Option<String>,
}

impl Row {
    /// Whether the row's job succeeded.
    pub fn succeeded(&self) -> bool {
        self.status == SUCCEEDED
    }
}

/// A ranked row: its index and its objective.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Ranked {
    pub index: usize,
    /// The objective's value.
    #[serde(rename = "value")]
    pub objective: f64,
}

/// The ranking of a study's succeeded rows: `{"minimize": path, "points": [{"index",
/// "value"}, ...]}` (or `"maximize"`), best first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(into = "RankingRepr", try_from = "RankingRepr")]
pub struct Ranking {
    pub goal: Goal,
    /// The objective's metric path.
    pub objective: String,
    pub points: Vec<Ranked>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RankingRepr {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    minimize: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    maximize: Option<String>,
    points: Vec<Ranked>,
}

impl From<Ranking> for RankingRepr {
    fn from(r: Ranking) -> Self {
        let (minimize, maximize) = match r.goal {
            Goal::Minimize => (Some(r.objective), None),
            Goal::Maximize => (None, Some(r.objective)),
        };
        RankingRepr {
            minimize,
            maximize,
            points: r.points,
        }
    }
}

impl TryFrom<RankingRepr> for Ranking {
    type Error = String;
    fn try_from(r: RankingRepr) -> Result<Self, String> {
        let (goal, objective) = match (r.minimize, r.maximize) {
            (Some(m), None) => (Goal::Minimize, m),
            (None, Some(m)) => (Goal::Maximize, m),
            _ => return Err("a ranking has `minimize` or `maximize`, one of them".into()),
        };
        Ok(Ranking {
            goal,
            objective,
            points: r.points,
        })
    }
}

/// A row of a study as a JSON object, keys in table order: see [`StudySpec::row_object`].
#[derive(Debug, Clone, Copy)]
pub struct RowObject<'a> {
    study: &'a StudySpec,
    row: &'a Row,
}

impl Serialize for RowObject<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let row = self.row;
        let mut map = s.serialize_map(None)?;
        map.serialize_entry("index", &row.index)?;
        map.serialize_entry("kind", &row.kind)?;
        for (axis, v) in self.study.axes.iter().zip(&row.values) {
            map.serialize_entry(&axis.path, v)?;
        }
        for (i, column) in self.study.columns().iter().enumerate() {
            map.serialize_entry(column, row.metrics.get(i).unwrap_or(&Value::Null))?;
        }
        map.serialize_entry("status", &row.status)?;
        map.serialize_entry("error", &row.error)?;
        map.serialize_entry("warnings", &row.warnings)?;
        map.serialize_entry("job_id", &row.job_id)?;
        map.end()
    }
}

/// A cell of the CSV table: numbers in shortest round-trip form, `null` empty.
fn cell(v: &Value) -> String {
    match v {
        Value::Null => String::new(),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

impl StudySpec {
    /// The metric paths a row carries: `metrics`, then the ranking's objective and
    /// `subject_to`, then the frontier's metric, each once.
    pub fn columns(&self) -> Vec<String> {
        let mut columns: Vec<String> = Vec::new();
        let rank = self.rank.iter().flat_map(|r| {
            r.minimize
                .iter()
                .chain(&r.maximize)
                .chain(&r.subject_to)
                .cloned()
        });
        let frontier = self.frontier.iter().map(|f| f.metric.clone());
        for m in self.metrics.iter().cloned().chain(rank).chain(frontier) {
            if !columns.contains(&m) {
                columns.push(m);
            }
        }
        columns
    }

    /// The field of the study that first names metric `path` (`metrics[1]`,
    /// `rank.minimize`, `rank.subject_to[0]`, `frontier.metric`), for an error about it.
    pub fn metric_field(&self, path: &str) -> String {
        if let Some(i) = self.metrics.iter().position(|m| m == path) {
            return format!("metrics[{i}]");
        }
        if let Some(r) = &self.rank {
            if r.minimize.as_deref() == Some(path) {
                return "rank.minimize".into();
            }
            if r.maximize.as_deref() == Some(path) {
                return "rank.maximize".into();
            }
            if let Some(i) = r.subject_to.iter().position(|m| m == path) {
                return format!("rank.subject_to[{i}]");
            }
        }
        if self.frontier.as_ref().is_some_and(|f| f.metric == path) {
            return "frontier.metric".into();
        }
        "metrics".into()
    }

    /// The value of each of [`columns`](StudySpec::columns) in a run's summary (the
    /// summary's JSON object; `null` where it has no such field). A path naming an
    /// object or an array is refused.
    pub fn row_values(&self, summary: &Value) -> Result<Vec<Value>, NotScalar> {
        self.columns()
            .into_iter()
            .map(|metric| {
                let value = parse_path(&metric)
                    .ok()
                    .and_then(|steps| match steps.split_first() {
                        Some((Step::Key(k), rest)) if k == "summary" => get_path(summary, rest),
                        _ => None,
                    })
                    .cloned()
                    .unwrap_or(Value::Null);
                let what = match value {
                    Value::Object(_) => "an object",
                    Value::Array(_) => "an array",
                    _ => return Ok(value),
                };
                Err(NotScalar { metric, what })
            })
            .collect()
    }

    /// The table as CSV: a header of `index`, `kind`, the axis paths, the
    /// [`columns`](StudySpec::columns), `status`, `error`, `warnings` (joined by `; `) and
    /// `job_id`, then one line per row; numbers in shortest round-trip form, `null` empty.
    pub fn csv(&self, rows: &[Row]) -> Vec<u8> {
        let columns = self.columns();
        let mut header = vec!["index".to_string(), "kind".to_string()];
        header.extend(self.axes.iter().map(|a| a.path.clone()));
        header.extend(columns.iter().cloned());
        header.extend(["status", "error", "warnings", "job_id"].map(String::from));
        let mut records = vec![header];
        for row in rows {
            let mut record = vec![row.index.to_string(), row.kind.as_str().to_string()];
            record.extend(row.values.iter().map(cell));
            record.extend(
                (0..columns.len()).map(|i| row.metrics.get(i).map_or_else(String::new, cell)),
            );
            record.extend([
                row.status.clone(),
                row.error.clone().unwrap_or_default(),
                row.warnings.join("; "),
                row.job_id.clone().unwrap_or_default(),
            ]);
            records.push(record);
        }
        let mut w = csv::Writer::from_writer(Vec::new());
        for record in &records {
            // Writing to a Vec cannot fail: the csv writer's only errors are its sink's.
            w.write_record(record)
                .expect("a CSV record written to memory");
        }
        w.into_inner()
            .expect("a CSV writer over memory flushes without error")
    }

    /// A row as a JSON object: `index`, `kind`, each axis path, each of
    /// [`columns`](StudySpec::columns), `status`, `error`, `warnings`, `job_id`: the rows of
    /// a JSON or NDJSON table. As a [`Value`] its keys are sorted (serde_json's map);
    /// [`StudySpec::row_object`] serialises the same object in the order above.
    pub fn row_json(&self, row: &Row) -> Value {
        // A map of string keys and JSON values always converts: the fallback is unreachable.
        serde_json::to_value(self.row_object(row)).unwrap_or(Value::Null)
    }

    /// A row as a serialisable JSON object, keys in the order of
    /// [`row_json`](StudySpec::row_json).
    pub fn row_object<'a>(&'a self, row: &'a Row) -> RowObject<'a> {
        RowObject { study: self, row }
    }

    /// The metrics a feasible point has `true`: `rank.subject_to`, or the frontier's metric
    /// when the ranking constrains nothing; empty when the study has neither.
    pub fn feasible_when(&self) -> Vec<String> {
        match &self.rank {
            Some(r) if !r.subject_to.is_empty() => r.subject_to.clone(),
            _ => self.frontier.iter().map(|f| f.metric.clone()).collect(),
        }
    }

    /// Whether a row satisfies every constraint of the ranking (`subject_to` all `true`):
    /// `false` for a row that did not succeed, `true` for a succeeded row of a study
    /// without constraints.
    pub fn feasible(&self, row: &Row) -> bool {
        if !row.succeeded() {
            return false;
        }
        let Some(rank) = &self.rank else { return true };
        let columns = self.columns();
        rank.subject_to.iter().all(|m| {
            columns
                .iter()
                .position(|c| c == m)
                .and_then(|i| row.metrics.get(i))
                == Some(&Value::Bool(true))
        })
    }

    /// The ranking: the succeeded rows whose `subject_to` metrics are all `true` and whose
    /// objective is a number, best first (ties by index); `None` for a study that does
    /// not rank.
    pub fn ranking(&self, rows: &[Row]) -> Option<Ranking> {
        let (goal, objective) = self.goal()?;
        let columns = self.columns();
        let at = columns.iter().position(|c| c == objective)?;
        let mut points: Vec<Ranked> = rows
            .iter()
            .filter(|row| self.feasible(row))
            .filter_map(|row| {
                Some(Ranked {
                    index: row.index,
                    objective: row.metrics.get(at)?.as_f64()?,
                })
            })
            .collect();
        points.sort_by(|a, b| {
            let order = match goal {
                Goal::Minimize => a.objective.total_cmp(&b.objective),
                Goal::Maximize => b.objective.total_cmp(&a.objective),
            };
            order.then(a.index.cmp(&b.index))
        });
        Some(Ranking {
            goal,
            objective: objective.to_string(),
            points,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn spec() -> StudySpec {
        StudySpec::from_json(
            &json!({
                "base": {},
                "axes": [{"path": "a", "values": [1, 2.5]}, {"path": "b", "values": ["x"]}],
                "metrics": ["summary.peak.value", "summary.ok"],
                "rank": {"minimize": "summary.peak.value",
                         "subject_to": ["summary.ok", "summary.latched"]},
                "frontier": {"axis": "a", "metric": "summary.ok", "tolerance": 0.1}
            })
            .to_string(),
        )
        .unwrap()
    }

    fn row(index: usize, peak: Value, ok: bool, latched: bool) -> Row {
        Row {
            index,
            kind: PointKind::Grid,
            values: vec![json!(index), json!("x")],
            status: SUCCEEDED.into(),
            metrics: vec![peak, Value::Bool(ok), Value::Bool(latched)],
            error: None,
            warnings: Vec::new(),
            job_id: None,
        }
    }

    #[test]
    fn the_columns_are_the_metrics_then_the_ranking_and_frontier_metrics_each_once() {
        assert_eq!(
            spec().columns(),
            ["summary.peak.value", "summary.ok", "summary.latched"]
        );
        assert_eq!(spec().metric_field("summary.latched"), "rank.subject_to[1]");
        assert_eq!(spec().metric_field("summary.ok"), "metrics[1]");
    }

    #[test]
    fn row_values_are_scalars_or_null_and_an_object_or_array_is_refused() {
        let s = spec();
        let summary = json!({"peak": {"value": 2.5}, "ok": true});
        assert_eq!(
            s.row_values(&summary).unwrap(),
            [json!(2.5), json!(true), Value::Null]
        );
        let e = s.row_values(&json!({"peak": {"value": [1]}})).unwrap_err();
        assert_eq!(
            (e.metric.as_str(), e.what),
            ("summary.peak.value", "an array")
        );
        let e = s.row_values(&json!({"peak": 1, "ok": {}})).unwrap_err();
        assert_eq!((e.metric.as_str(), e.what), ("summary.ok", "an object"));
    }

    #[test]
    fn the_ranking_keeps_succeeded_rows_that_meet_every_constraint_best_first() {
        let s = spec();
        let mut rows = vec![
            row(0, json!(3.0), true, true),
            row(1, json!(1.0), false, true),
            row(2, json!(0.5), true, false),
            row(3, json!(2.0), true, true),
            row(4, Value::Null, true, true),
            row(5, json!(2.0), true, true),
            row(6, json!(0.1), true, true),
        ];
        rows[6].status = FAILED.into();
        let r = s.ranking(&rows).unwrap();
        let order: Vec<usize> = r.points.iter().map(|p| p.index).collect();
        assert_eq!(order, [3, 5, 0]);
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(
            json,
            json!({"minimize": "summary.peak.value", "points": [
                {"index": 3, "value": 2.0}, {"index": 5, "value": 2.0},
                {"index": 0, "value": 3.0}]})
        );
        assert_eq!(serde_json::from_value::<Ranking>(json).unwrap(), r);
        let mut max = s.clone();
        max.rank.as_mut().unwrap().maximize = max.rank.as_mut().unwrap().minimize.take();
        let order: Vec<usize> = max
            .ranking(&rows)
            .unwrap()
            .points
            .iter()
            .map(|p| p.index)
            .collect();
        assert_eq!(order, [0, 3, 5]);
        let mut none = s;
        none.rank = None;
        assert_eq!(none.ranking(&rows), None);
    }

    #[test]
    fn the_csv_and_json_rows_carry_every_column_in_shortest_form() {
        let s = spec();
        let mut failed = row(1, Value::Null, false, false);
        failed.values = vec![json!(2.5), json!("x")];
        failed.kind = PointKind::Frontier;
        failed.status = FAILED.into();
        failed.metrics = vec![Value::Null; 3];
        failed.error = Some("diverged, at t = 3".into());
        failed.job_id = Some("j-7".into());
        let mut ok = row(0, json!(0.1 + 0.2), true, false);
        ok.values = vec![json!(1), json!("x")];
        ok.warnings = vec!["w1".into(), "w2".into()];
        let text = String::from_utf8(s.csv(&[ok.clone(), failed.clone()])).unwrap();
        assert_eq!(
            text,
            "index,kind,a,b,summary.peak.value,summary.ok,summary.latched,status,error,warnings,job_id\n\
             0,grid,1,x,0.30000000000000004,true,false,succeeded,,w1; w2,\n\
             1,frontier,2.5,x,,,,failed,\"diverged, at t = 3\",,j-7\n"
        );
        let json = s.row_json(&failed);
        assert_eq!(
            json,
            json!({"index": 1, "kind": "frontier", "a": 2.5, "b": "x",
                   "summary.peak.value": null, "summary.ok": null, "summary.latched": null,
                   "status": "failed", "error": "diverged, at t = 3", "warnings": [],
                   "job_id": "j-7"})
        );
        let text = serde_json::to_string(&s.row_object(&failed)).unwrap();
        assert!(
            text.starts_with(
                r#"{"index":1,"kind":"frontier","a":2.5,"b":"x","summary.peak.value""#
            ) && text.ends_with(
                r#""status":"failed","error":"diverged, at t = 3","warnings":[],"job_id":"j-7"}"#
            ),
            "{text}"
        );
        let row_back: Row = serde_json::from_value(serde_json::to_value(&ok).unwrap()).unwrap();
        assert_eq!(row_back, ok);
        assert_eq!(
            serde_json::to_value(PointKind::Frontier).unwrap(),
            json!("frontier")
        );
    }
}
