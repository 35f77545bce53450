//! A design study: one base job, axes of values set at dotted paths of the job's JSON, a
//! design that combines them into points, metrics read from each point's summary, a
//! ranking of the points and, on a grid, the frontier where a boolean metric flips.
//!
//! ```json
//! {"name": "duration x samples",
//!  "base": {"truss": {...}, "motion": {"three_stage": {"duration": 100}}},
//!  "axes": [{"path": "motion.three_stage.duration", "values": [100, 1000]},
//!           {"path": "samples", "range": [101, 201], "steps": 3}],
//!  "design": "grid",
//!  "metrics": ["summary.peak_driving_force.value", "summary.feasibility.feasible"],
//!  "rank": {"minimize": "summary.peak_driving_force.value",
//!           "subject_to": ["summary.feasibility.feasible"]},
//!  "frontier": {"axis": "motion.three_stage.duration",
//!               "metric": "summary.feasibility.feasible", "tolerance": 10}}
//! ```
//!
//! [`StudySpec::from_json`] parses a study (unknown fields and wrong types named by their
//! JSON path) and checks its values; [`StudySpec::points`] expands the design into jobs
//! and checks each with the job parser and [`JobSpec::validate`]. Running the points is
//! the caller's: [`StudySpec::row_values`] reads a run's [`columns`](StudySpec::columns)
//! into a [`Row`], the table writers ([`StudySpec::csv`], [`StudySpec::row_json`]) and
//! [`StudySpec::ranking`] take the rows, and [`StudySpec::frontier_round`] proposes the
//! frontier's next points from them ([`frontier`]).

use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::JobError;
use crate::spec::{JobSpec, plain_words};

pub mod frontier;
pub mod sobol;
pub mod table;

pub use frontier::{Crossing, FrontierLine, FrontierRound, FrontierSpec};
pub use table::{PointKind, Ranked, Ranking, Row};

/// Default largest number of points a study may have.
pub const DEFAULT_MAX_POINTS: usize = 10_000;

/// A study as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudySpec {
    /// Optional label.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The job every point starts from.
    pub base: Value,
    /// What varies.
    pub axes: Vec<AxisSpec>,
    /// How the axes combine: `"grid"` (default), `"zip"` or `{"sample": "lhs" | "sobol",
    /// "count": N, "seed": S}`.
    #[serde(default = "default_design")]
    pub design: Value,
    /// Dotted paths into `{"summary": ...}` of each point's result.
    #[serde(default)]
    pub metrics: Vec<String>,
    /// How to order the points.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rank: Option<RankSpec>,
    /// Where a boolean metric flips along one axis of a grid, located by bisection.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frontier: Option<FrontierSpec>,
}

fn default_design() -> Value {
    Value::String("grid".into())
}

/// One axis: a path and its values, given (`values`) or spread over a range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisSpec {
    /// Dotted path into the job's JSON (`motion.three_stage.duration`, `gravity[1]`).
    pub path: String,
    /// The values (JSON scalars).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub values: Option<Vec<Value>>,
    /// `[a, b]`: the first and last value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range: Option<[f64; 2]>,
    /// Number of values of a range, >= 2 (not for a sampled design).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps: Option<usize>,
    /// Spacing of a range: `"linear"` (default) or `"log"` (a, b > 0).
    #[serde(default)]
    pub scale: Scale,
}

/// Spacing of a range axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scale {
    #[default]
    Linear,
    Log,
}

/// The ranking: one objective and the boolean metrics a point must satisfy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RankSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub minimize: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub maximize: Option<String>,
    /// Boolean metrics that must be `true`.
    #[serde(default)]
    pub subject_to: Vec<String>,
}

/// How the axes combine into points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Design {
    /// The Cartesian product, first axis slowest.
    Grid,
    /// The axes side by side (equal lengths).
    Zip,
    /// A Latin hypercube of `count` points over range axes, from `seed`.
    Lhs { count: usize, seed: u64 },
    /// The first `count` points of the Sobol' sequence over range axes, digitally shifted
    /// by `seed` ([`sobol`]).
    Sobol { count: usize, seed: u64 },
}

impl Design {
    /// Whether the design samples the axes' ranges (a Latin hypercube or Sobol').
    pub fn samples(self) -> bool {
        matches!(self, Design::Lhs { .. } | Design::Sobol { .. })
    }
}

/// One point of a study: its axis values and its job.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// The value of each axis, in the order of the axes.
    pub values: Vec<Value>,
    /// The job as JSON (the base with the values set).
    pub job: Value,
    /// The job parsed, checked and with its net file (if any) inlined.
    pub spec: JobSpec,
}

/// The ranking's direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Goal {
    Minimize,
    Maximize,
}

/// A step of a dotted path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Step {
    Key(String),
    Index(usize),
}

fn err(path: impl Into<String>, message: impl Into<String>) -> JobError {
    JobError {
        path: path.into(),
        message: message.into(),
    }
}

/// Parses a dotted path: keys separated by dots, each optionally followed by `[k]`
/// indices (`motion.phase.speed_deg[2]`).
pub fn parse_path(path: &str) -> Result<Vec<Step>, String> {
    if path.is_empty() {
        return Err("must be a dotted path such as \"truss.bays\", got \"\"".into());
    }
    let mut steps = Vec::new();
    for part in path.split('.') {
        let (key, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if key.is_empty() {
            return Err(format!("{path:?} has an empty key"));
        }
        steps.push(Step::Key(key.to_string()));
        while !rest.is_empty() {
            let close = rest
                .find(']')
                .filter(|_| rest.starts_with('['))
                .ok_or_else(|| format!("{path:?} has a malformed index"))?;
            let index = rest[1..close]
                .parse::<usize>()
                .map_err(|_| format!("{path:?} has an index that is not a whole number >= 0"))?;
            steps.push(Step::Index(index));
            rest = &rest[close + 1..];
        }
    }
    Ok(steps)
}

/// Sets `value` at `steps` in `doc`. Every step but the last must exist; the last may be
/// a key missing from an existing object (a default field) but not an index past an
/// array's end.
pub fn set_path(doc: &mut Value, steps: &[Step], value: Value) -> Result<(), String> {
    let Some((last, parents)) = steps.split_last() else {
        return Err("is empty".into());
    };
    let mut here = doc;
    let mut walked = String::new();
    for step in parents {
        here = match (step, here) {
            (Step::Key(k), Value::Object(o)) => o
                .get_mut(k)
                .ok_or_else(|| format!("the base job has no {}", join(&walked, step)))?,
            (Step::Index(i), Value::Array(a)) => {
                let len = a.len();
                a.get_mut(*i).ok_or_else(|| {
                    format!(
                        "{} is past the end of an array of {len}",
                        join(&walked, step)
                    )
                })?
            }
            (step, _) => return Err(not_container(&walked, step)),
        };
        walked = join(&walked, step);
    }
    match (last, here) {
        (Step::Key(k), Value::Object(o)) => {
            o.insert(k.clone(), value);
            Ok(())
        }
        (Step::Index(i), Value::Array(a)) => {
            let len = a.len();
            let slot = a.get_mut(*i).ok_or_else(|| {
                format!(
                    "{} is past the end of an array of {len}",
                    join(&walked, last)
                )
            })?;
            *slot = value;
            Ok(())
        }
        (step, _) => Err(not_container(&walked, step)),
    }
}

/// The value at `steps` in `doc`, `None` where it is missing.
pub fn get_path<'a>(doc: &'a Value, steps: &[Step]) -> Option<&'a Value> {
    steps.iter().try_fold(doc, |here, step| match (step, here) {
        (Step::Key(k), Value::Object(o)) => o.get(k),
        (Step::Index(i), Value::Array(a)) => a.get(*i),
        _ => None,
    })
}

fn join(walked: &str, step: &Step) -> String {
    match step {
        Step::Key(k) if walked.is_empty() => k.clone(),
        Step::Key(k) => format!("{walked}.{k}"),
        Step::Index(i) => format!("{walked}[{i}]"),
    }
}

fn not_container(walked: &str, step: &Step) -> String {
    let what = match step {
        Step::Key(_) => "an object",
        Step::Index(_) => "an array",
    };
    let at = if walked.is_empty() {
        "the base job".to_string()
    } else {
        format!("{walked} in the base job")
    };
    format!("{at} is not {what}")
}

/// A number as JSON: whole numbers as integers (so that they fit integer fields such as
/// `samples`), others as floats.
pub fn number(x: f64) -> Value {
    const EXACT: f64 = 9_007_199_254_740_992.0; // 2^53
    if x.fract() == 0.0 && x.abs() <= EXACT {
        Value::from(x as i64)
    } else {
        serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number)
    }
}

/// The `k`-th of `n` values from `a` to `b`, evenly in `scale`; the ends exactly `a`, `b`.
fn spread(a: f64, b: f64, scale: Scale, t: f64) -> f64 {
    if t <= 0.0 {
        return a;
    }
    if t >= 1.0 {
        return b;
    }
    match scale {
        Scale::Linear => a + (b - a) * t,
        Scale::Log => (a.ln() + (b.ln() - a.ln()) * t).exp(),
    }
}

/// The splitmix64 generator: a small, seeded, deterministic source of random bits.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in 0..n (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }
}

impl StudySpec {
    /// Parses a JSON study and checks its values (not yet its points: see
    /// [`StudySpec::points`]). Errors name the field by its JSON path.
    pub fn from_json(json: &str) -> Result<StudySpec, JobError> {
        let de = &mut serde_json::Deserializer::from_str(json);
        let study: StudySpec = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            err(
                if path == "." { String::new() } else { path },
                plain_words(&e.into_inner().to_string()),
            )
        })?;
        study.check()?;
        Ok(study)
    }

    /// The design, checked.
    pub fn design(&self) -> Result<Design, JobError> {
        match &self.design {
            Value::String(s) if s == "grid" => Ok(Design::Grid),
            Value::String(s) if s == "zip" => Ok(Design::Zip),
            Value::Object(o) => {
                for key in o.keys() {
                    if !["sample", "count", "seed"].contains(&key.as_str()) {
                        return Err(err(
                            format!("design.{key}"),
                            "unknown field, expected one of `sample`, `count`, `seed`",
                        ));
                    }
                }
                let is_sobol = match o.get("sample") {
                    Some(Value::String(s)) if s == "lhs" => false,
                    Some(Value::String(s)) if s == "sobol" => true,
                    _ => return Err(err("design.sample", "must be \"lhs\" or \"sobol\"")),
                };
                let count = o
                    .get("count")
                    .and_then(Value::as_u64)
                    .filter(|&c| c >= 1)
                    .ok_or_else(|| err("design.count", "must be a whole number >= 1"))?;
                if is_sobol && count > sobol::MAX_POINTS {
                    return Err(err(
                        "design.count",
                        format!(
                            "a Sobol' design has at most 2^32 = {} points",
                            sobol::MAX_POINTS
                        ),
                    ));
                }
                let seed = match o.get("seed") {
                    None => 0,
                    Some(v) => v
                        .as_u64()
                        .ok_or_else(|| err("design.seed", "must be a whole number >= 0"))?,
                };
                let count = usize::try_from(count).unwrap_or(usize::MAX);
                Ok(if is_sobol {
                    Design::Sobol { count, seed }
                } else {
                    Design::Lhs { count, seed }
                })
            }
            _ => Err(err(
                "design",
                "must be \"grid\", \"zip\" or {\"sample\": \"lhs\" | \"sobol\", \"count\": N, \
                 \"seed\": S}",
            )),
        }
    }

    /// The ranking's objective and direction, if the study ranks.
    pub fn goal(&self) -> Option<(Goal, &str)> {
        let rank = self.rank.as_ref()?;
        match (&rank.minimize, &rank.maximize) {
            (Some(m), _) => Some((Goal::Minimize, m)),
            (None, Some(m)) => Some((Goal::Maximize, m)),
            (None, None) => None,
        }
    }

    fn check(&self) -> Result<(), JobError> {
        if !self.base.is_object() {
            return Err(err("base", "must be a job (an object)"));
        }
        if self.axes.is_empty() {
            return Err(err("axes", "must have at least one axis"));
        }
        let design = self.design()?;
        for (i, axis) in self.axes.iter().enumerate() {
            let at = |f: &str| format!("axes[{i}].{f}");
            parse_path(&axis.path).map_err(|m| err(at("path"), m))?;
            if self.axes[..i].iter().any(|a| a.path == axis.path) {
                return Err(err(at("path"), format!("{:?} is on two axes", axis.path)));
            }
            match (&axis.values, &axis.range) {
                (Some(_), Some(_)) => {
                    return Err(err(
                        at("range"),
                        "an axis has `values` or `range`, not both",
                    ));
                }
                (None, None) => {
                    return Err(err(format!("axes[{i}]"), "needs `values` or `range`"));
                }
                (Some(values), None) => {
                    if values.is_empty() {
                        return Err(err(at("values"), "must have at least one value"));
                    }
                    if let Some(k) = values.iter().position(|v| v.is_object() || v.is_array()) {
                        return Err(err(
                            format!("axes[{i}].values[{k}]"),
                            "must be a number, a string, true, false or null",
                        ));
                    }
                    if axis.steps.is_some() {
                        return Err(err(at("steps"), "belongs to a `range`"));
                    }
                    if axis.scale != Scale::Linear {
                        return Err(err(at("scale"), "belongs to a `range`"));
                    }
                    if design.samples() {
                        return Err(err(
                            at("values"),
                            "a sampled design takes `range` axes only",
                        ));
                    }
                }
                (None, Some([a, b])) => {
                    if !a.is_finite() || !b.is_finite() {
                        return Err(err(at("range"), "must be two finite numbers"));
                    }
                    if axis.scale == Scale::Log && !(*a > 0.0 && *b > 0.0) {
                        return Err(err(
                            at("range"),
                            format!("a log range needs a, b > 0, got [{a}, {b}]"),
                        ));
                    }
                    match (design.samples(), axis.steps) {
                        (true, Some(_)) => {
                            return Err(err(
                                at("steps"),
                                "has no meaning in a sampled design (`design.count` sets the \
                                 points)",
                            ));
                        }
                        (true, None) => {}
                        (_, Some(s)) if s >= 2 => {}
                        (_, Some(s)) => {
                            return Err(err(at("steps"), format!("must be >= 2, got {s}")));
                        }
                        (_, None) => return Err(err(at("steps"), "a range needs `steps` >= 2")),
                    }
                }
            }
        }
        if matches!(design, Design::Sobol { .. }) && self.axes.len() > sobol::MAX_DIMENSIONS {
            return Err(err(
                "axes",
                format!(
                    "a Sobol' design has at most {} axes, got {}",
                    sobol::MAX_DIMENSIONS,
                    self.axes.len()
                ),
            ));
        }
        if design == Design::Zip {
            let len = self.axis_len(0);
            if let Some(i) = (1..self.axes.len()).find(|&i| self.axis_len(i) != len) {
                return Err(err(
                    format!("axes[{i}]"),
                    format!(
                        "has {} values but axes[0] has {len}; \"zip\" needs axes of equal length",
                        self.axis_len(i)
                    ),
                ));
            }
        }
        for (i, m) in self.metrics.iter().enumerate() {
            check_metric(m).map_err(|msg| err(format!("metrics[{i}]"), msg))?;
        }
        if let Some(rank) = &self.rank {
            match (&rank.minimize, &rank.maximize) {
                (Some(_), Some(_)) => {
                    return Err(err(
                        "rank.maximize",
                        "a ranking has `minimize` or `maximize`, not both",
                    ));
                }
                (None, None) => return Err(err("rank", "needs `minimize` or `maximize`")),
                (Some(m), None) => check_metric(m).map_err(|msg| err("rank.minimize", msg))?,
                (None, Some(m)) => check_metric(m).map_err(|msg| err("rank.maximize", msg))?,
            }
            for (i, m) in rank.subject_to.iter().enumerate() {
                check_metric(m).map_err(|msg| err(format!("rank.subject_to[{i}]"), msg))?;
            }
        }
        if let Some(frontier) = &self.frontier {
            self.check_frontier(frontier, design)?;
        }
        Ok(())
    }

    fn check_frontier(&self, f: &FrontierSpec, design: Design) -> Result<(), JobError> {
        if design != Design::Grid {
            return Err(err(
                "frontier",
                "bisects a grid: the study's `design` must be \"grid\"",
            ));
        }
        let Some(i) = self.axes.iter().position(|a| a.path == f.axis) else {
            let paths: Vec<String> = self.axes.iter().map(|a| format!("{:?}", a.path)).collect();
            return Err(err(
                "frontier.axis",
                format!(
                    "must be the path of one of the axes ({}), got {:?}",
                    paths.join(", "),
                    f.axis
                ),
            ));
        };
        let values = self.axes[i].values.as_deref().unwrap_or_default();
        if let Some(k) = values.iter().position(|v| v.as_f64().is_none()) {
            return Err(err(
                "frontier.axis",
                format!(
                    "bisects a numeric axis, but axes[{i}].values[{k}] is {}",
                    values[k]
                ),
            ));
        }
        if self.axis_len(i) < 2 {
            return Err(err(
                "frontier.axis",
                format!(
                    "needs an axis of at least two values to bracket a flip; axes[{i}] has one"
                ),
            ));
        }
        if !(f.tolerance.is_finite() && f.tolerance > 0.0) {
            return Err(err(
                "frontier.tolerance",
                format!(
                    "must be a number > 0 (in the axis's units), got {}",
                    f.tolerance
                ),
            ));
        }
        check_metric(&f.metric).map_err(|msg| err("frontier.metric", msg))
    }

    /// The number of values of axis `i` in a grid or zip.
    fn axis_len(&self, i: usize) -> usize {
        let axis = &self.axes[i];
        match &axis.values {
            Some(v) => v.len(),
            None => axis.steps.unwrap_or(0),
        }
    }

    /// The values of axis `i` in a grid or zip.
    pub fn axis_values(&self, i: usize) -> Vec<Value> {
        let axis = &self.axes[i];
        if let Some(v) = &axis.values {
            return v.clone();
        }
        let [a, b] = axis.range.unwrap_or([0.0, 0.0]);
        let n = axis.steps.unwrap_or(2).max(2);
        (0..n)
            .map(|k| number(spread(a, b, axis.scale, k as f64 / (n - 1) as f64)))
            .collect()
    }

    /// The number of points of the design (saturating).
    pub fn point_count(&self) -> Result<usize, JobError> {
        Ok(match self.design()? {
            Design::Grid => (0..self.axes.len())
                .map(|i| self.axis_len(i))
                .fold(1usize, usize::saturating_mul),
            Design::Zip => self.axis_len(0),
            Design::Lhs { count, .. } | Design::Sobol { count, .. } => count,
        })
    }

    /// The axis values of every point, in order, without building the jobs.
    pub fn point_values(&self, max_points: usize) -> Result<Vec<Vec<Value>>, JobError> {
        let n = self.point_count()?;
        if n > max_points {
            return Err(err(
                "axes",
                format!(
                    "the design has {} points, more than the limit of {max_points}",
                    if n == usize::MAX {
                        "too many".to_string()
                    } else {
                        n.to_string()
                    }
                ),
            ));
        }
        Ok(match self.design()? {
            Design::Grid => {
                let columns: Vec<Vec<Value>> =
                    (0..self.axes.len()).map(|i| self.axis_values(i)).collect();
                (0..n)
                    .map(|mut k| {
                        let mut row = vec![Value::Null; columns.len()];
                        for (slot, column) in row.iter_mut().zip(&columns).rev() {
                            *slot = column[k % column.len()].clone();
                            k /= column.len();
                        }
                        row
                    })
                    .collect()
            }
            Design::Zip => {
                let columns: Vec<Vec<Value>> =
                    (0..self.axes.len()).map(|i| self.axis_values(i)).collect();
                (0..n)
                    .map(|k| columns.iter().map(|c| c[k].clone()).collect())
                    .collect()
            }
            Design::Lhs { count, seed } => {
                let mut rng = SplitMix64::new(seed);
                let columns: Vec<Vec<Value>> = self
                    .axes
                    .iter()
                    .map(|axis| {
                        let [a, b] = axis.range.unwrap_or([0.0, 0.0]);
                        let mut strata: Vec<usize> = (0..count).collect();
                        for j in (1..count).rev() {
                            strata.swap(j, rng.below(j + 1));
                        }
                        strata
                            .into_iter()
                            .map(|s| {
                                let t = (s as f64 + rng.next_f64()) / count as f64;
                                number(spread(a, b, axis.scale, t.min(1.0)))
                            })
                            .collect()
                    })
                    .collect();
                (0..count)
                    .map(|k| columns.iter().map(|c| c[k].clone()).collect())
                    .collect()
            }
            Design::Sobol { count, seed } => sobol::sobol_points(count, self.axes.len(), seed)
                .into_iter()
                .map(|t| {
                    self.axes
                        .iter()
                        .zip(t)
                        .map(|(axis, t)| {
                            let [a, b] = axis.range.unwrap_or([0.0, 0.0]);
                            number(spread(a, b, axis.scale, t))
                        })
                        .collect()
                })
                .collect(),
        })
    }

    /// The parsed path of each axis, named `axes[i].path` where one does not parse.
    fn axis_steps(&self) -> Result<Vec<Vec<Step>>, JobError> {
        self.axes
            .iter()
            .enumerate()
            .map(|(i, a)| parse_path(&a.path).map_err(|m| err(format!("axes[{i}].path"), m)))
            .collect()
    }

    /// Every point of the design: the base job with the axis values set, each checked as
    /// [`StudySpec::point`] checks one (labelled `points[k]`). An axis path the base job
    /// cannot take is named `axes[i].path`; an invalid point refuses the study as
    /// `points[k] (axis values): field: reason`. With a frontier, a bisection point (the
    /// midpoint of the frontier axis's first two values) is checked too, so that an axis
    /// that takes no fractional value is refused before any point runs.
    pub fn points(&self, max_points: usize, base_dir: &Path) -> Result<Vec<Point>, JobError> {
        // Each path is tried on the base job first, so that a path it cannot take is the
        // axis's error rather than every point's.
        for (i, steps) in self.axis_steps()?.iter().enumerate() {
            let mut probe = self.base.clone();
            set_path(&mut probe, steps, Value::Null)
                .map_err(|m| err(format!("axes[{i}].path"), m))?;
        }
        let points = self
            .point_values(max_points)?
            .into_iter()
            .enumerate()
            .map(|(k, values)| self.point(&format!("points[{k}]"), values, base_dir))
            .collect::<Result<Vec<_>, _>>()?;
        if let Some(f) = &self.frontier {
            let i = self.axes.iter().position(|a| a.path == f.axis);
            if let (Some(i), Some(first)) = (i, points.first()) {
                let axis = self.axis_values(i);
                let (a, b) = (axis[0].as_f64(), axis[1].as_f64());
                if let (Some(a), Some(b)) = (a, b) {
                    let mut values = first.values.clone();
                    values[i] = number(0.5 * (a + b));
                    self.point("a bisection point", values, base_dir)
                        .map_err(|e| err("frontier.axis", e.to_string()))?;
                }
            }
        }
        Ok(points)
    }

    /// One point: the base job with `values` (one per axis, in axis order) set, parsed
    /// with the job parser and checked with [`JobSpec::validate`] (a net `file` read
    /// relative to `base_dir`). An invalid point is `label (axis values): field: reason`.
    pub fn point(
        &self,
        label: &str,
        values: Vec<Value>,
        base_dir: &Path,
    ) -> Result<Point, JobError> {
        if values.len() != self.axes.len() {
            return Err(err(
                label,
                format!("has {} values for {} axes", values.len(), self.axes.len()),
            ));
        }
        let mut job = self.base.clone();
        for (i, (steps, v)) in self.axis_steps()?.iter().zip(&values).enumerate() {
            set_path(&mut job, steps, v.clone()).map_err(|m| err(format!("axes[{i}].path"), m))?;
        }
        let spec = check_point(&job, base_dir).map_err(|e| {
            let field = if e.path.is_empty() {
                e.message
            } else {
                e.to_string()
            };
            err(format!("{label} ({})", self.describe(&values)), field)
        })?;
        Ok(Point { values, job, spec })
    }

    /// `path=value, ...` of a point's axis values.
    pub fn describe(&self, values: &[Value]) -> String {
        self.axes
            .iter()
            .zip(values)
            .map(|(a, v)| format!("{}={v}", a.path))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// Parses and checks one point's job as `meshdeploy run` would read it from a file.
fn check_point(job: &Value, base_dir: &std::path::Path) -> Result<JobSpec, JobError> {
    let mut spec = JobSpec::from_json(&job.to_string())?;
    spec.validate()?;
    let names_a_file = matches!(
        &spec.elastic,
        crate::spec::ElasticSpec::CableNet(net) if net.file.is_some()
    );
    if names_a_file {
        spec.resolve_files(base_dir)?;
        spec.validate()?;
    }
    Ok(spec)
}

fn check_metric(path: &str) -> Result<(), String> {
    let steps = parse_path(path)?;
    if steps.first() != Some(&Step::Key("summary".into())) {
        return Err(format!(
            "must be a path into the result's summary, such as \
             \"summary.peak_driving_force.value\", got {path:?}"
        ));
    }
    Ok(())
}

/// A metric that is an object or an array: the study's metrics must name scalars.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{metric} is {what}, not a number, a string, true, false or null")]
pub struct NotScalar {
    pub metric: String,
    pub what: &'static str,
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn base() -> Value {
        json!({
            "truss": {"bays": 18, "batten_length": 1.6, "longeron_length": 0.8335,
                      "masses": {"batten": 0.168, "longeron": 0.0875, "diagonal": 0.24,
                                 "hinge_3d": 0.36, "hinge_5d": 0.48, "sleeve": 0.1}},
            "motion": {"three_stage": {"duration": 100}},
            "samples": 11
        })
    }

    fn study(axes: Value, design: Value) -> Result<StudySpec, JobError> {
        StudySpec::from_json(
            &json!({"base": base(), "axes": axes, "design": design,
                    "metrics": ["summary.peak_driving_force.value"]})
            .to_string(),
        )
    }

    fn here() -> &'static std::path::Path {
        std::path::Path::new(".")
    }

    #[test]
    fn a_grid_is_the_product_with_the_first_axis_slowest() {
        let s = study(
            json!([{"path": "motion.three_stage.duration", "values": [100, 200, 300]},
                   {"path": "samples", "range": [11, 21], "steps": 2}]),
            json!("grid"),
        )
        .unwrap();
        let points = s.points(DEFAULT_MAX_POINTS, here()).unwrap();
        let values: Vec<_> = points.iter().map(|p| p.values.clone()).collect();
        assert_eq!(
            values,
            [
                [json!(100), json!(11)],
                [json!(100), json!(21)],
                [json!(200), json!(11)],
                [json!(200), json!(21)],
                [json!(300), json!(11)],
                [json!(300), json!(21)],
            ]
        );
        assert_eq!(
            points[3].job["motion"]["three_stage"]["duration"],
            json!(200)
        );
        assert_eq!(points[3].spec.samples, 21);
    }

    #[test]
    fn a_zip_puts_the_axes_side_by_side_and_refuses_unequal_lengths() {
        let s = study(
            json!([{"path": "motion.three_stage.duration", "values": [100, 200]},
                   {"path": "samples", "values": [11, 31]}]),
            json!("zip"),
        )
        .unwrap();
        let values: Vec<_> = s.point_values(10).unwrap();
        assert_eq!(values, [[json!(100), json!(11)], [json!(200), json!(31)]]);
        let e = study(
            json!([{"path": "motion.three_stage.duration", "values": [100, 200]},
                   {"path": "samples", "values": [11, 21, 31]}]),
            json!("zip"),
        )
        .unwrap_err();
        assert_eq!(e.path, "axes[1]");
        assert!(e.message.contains("equal length"), "{e}");
    }

    #[test]
    fn a_log_range_is_geometric_with_exact_ends() {
        let s = study(
            json!([{"path": "motion.three_stage.duration", "range": [5, 80], "steps": 16,
                    "scale": "log"}]),
            json!("grid"),
        )
        .unwrap();
        let v: Vec<f64> = s
            .axis_values(0)
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(v.len(), 16);
        assert_eq!((v[0], v[15]), (5.0, 80.0));
        for (k, x) in v.iter().enumerate() {
            let want = 5.0 * 16f64.powf(k as f64 / 15.0);
            assert!(((x - want) / want).abs() < 1e-12, "{k}: {x} vs {want}");
        }
        let lin = study(
            json!([{"path": "samples", "range": [11, 51], "steps": 5}]),
            json!("grid"),
        )
        .unwrap();
        assert_eq!(
            lin.axis_values(0),
            [json!(11), json!(21), json!(31), json!(41), json!(51)]
        );
    }

    #[test]
    fn a_latin_hypercube_hits_each_stratum_once_per_axis_and_repeats_with_its_seed() {
        let axes = json!([{"path": "motion.three_stage.duration", "range": [100, 200]},
                          {"path": "damping.hinge", "range": [0.01, 1], "scale": "log"}]);
        let s = study(
            axes.clone(),
            json!({"sample": "lhs", "count": 20, "seed": 7}),
        )
        .unwrap();
        let points = s.point_values(100).unwrap();
        assert_eq!(points.len(), 20);
        let stratum = |x: f64, axis: usize| -> usize {
            let t = if axis == 0 {
                (x - 100.0) / 100.0
            } else {
                (x.ln() - 0.01f64.ln()) / (1f64.ln() - 0.01f64.ln())
            };
            ((t * 20.0).floor() as usize).min(19)
        };
        for axis in 0..2 {
            let mut hit: Vec<usize> = points
                .iter()
                .map(|p| stratum(p[axis].as_f64().unwrap(), axis))
                .collect();
            hit.sort();
            assert_eq!(hit, (0..20).collect::<Vec<_>>(), "axis {axis}");
        }
        assert_eq!(s.point_values(100).unwrap(), points);
        let again = study(
            axes.clone(),
            json!({"sample": "lhs", "count": 20, "seed": 7}),
        )
        .unwrap();
        assert_eq!(again.point_values(100).unwrap(), points);
        let other = study(axes, json!({"sample": "lhs", "count": 20, "seed": 8})).unwrap();
        assert_ne!(other.point_values(100).unwrap(), points);
    }

    #[test]
    fn paths_set_keys_default_fields_and_indices() {
        let mut doc = json!({"motion": {"phase": {"speed_deg": [0, 1, 2]}}, "drive": {}});
        set_path(
            &mut doc,
            &parse_path("motion.phase.speed_deg[2]").unwrap(),
            json!(5),
        )
        .unwrap();
        set_path(
            &mut doc,
            &parse_path("drive.min_tension").unwrap(),
            json!(3.5),
        )
        .unwrap();
        set_path(&mut doc, &parse_path("samples").unwrap(), json!(11)).unwrap();
        assert_eq!(
            doc,
            json!({"motion": {"phase": {"speed_deg": [0, 1, 5]}},
                   "drive": {"min_tension": 3.5}, "samples": 11})
        );
        let e = set_path(&mut doc, &parse_path("damping.hinge").unwrap(), json!(1)).unwrap_err();
        assert!(e.contains("no damping"), "{e}");
        let e = set_path(
            &mut doc,
            &parse_path("motion.phase.speed_deg[3]").unwrap(),
            json!(1),
        )
        .unwrap_err();
        assert!(e.contains("past the end"), "{e}");
        let e = set_path(&mut doc, &parse_path("samples.x").unwrap(), json!(1)).unwrap_err();
        assert!(e.contains("not an object"), "{e}");
        assert_eq!(
            parse_path("a[1][2].b").unwrap(),
            [
                Step::Key("a".into()),
                Step::Index(1),
                Step::Index(2),
                Step::Key("b".into())
            ]
        );
        for bad in ["", "a..b", "a[x]", "a[1", ".a"] {
            assert!(parse_path(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn refusals_name_the_field() {
        let cases = [
            (
                json!([{"path": "damping.hinge", "values": [1]}]),
                json!("grid"),
                "axes[0].path",
            ),
            (
                json!([{"path": "samples", "values": [[1]]}]),
                json!("grid"),
                "axes[0].values[0]",
            ),
            (
                json!([{"path": "samples", "range": [1, 2]}]),
                json!("grid"),
                "axes[0].steps",
            ),
            (
                json!([{"path": "samples", "range": [1, 2], "steps": 1}]),
                json!("grid"),
                "axes[0].steps",
            ),
            (
                json!([{"path": "samples", "range": [0, 2], "steps": 3, "scale": "log"}]),
                json!("grid"),
                "axes[0].range",
            ),
            (
                json!([{"path": "samples", "values": [1], "stride": 2}]),
                json!("grid"),
                "axes[0]",
            ),
            (
                json!([{"path": "samples", "values": [11]}]),
                json!("cube"),
                "design",
            ),
            (
                json!([{"path": "samples", "values": [11]}]),
                json!({"sample": "sobol", "count": 4}),
                "axes[0].values",
            ),
            (
                json!([{"path": "samples", "range": [11, 21], "steps": 2}]),
                json!({"sample": "sobol", "count": 4}),
                "axes[0].steps",
            ),
            (
                json!([{"path": "samples", "range": [11, 21]}]),
                json!({"sample": "halton", "count": 4}),
                "design.sample",
            ),
            (
                json!([{"path": "samples", "values": [11]}]),
                json!({"sample": "lhs", "count": 4}),
                "axes[0].values",
            ),
            (json!([]), json!("grid"), "axes"),
        ];
        for (axes, design, field) in cases {
            let e = study(axes.clone(), design)
                .and_then(|s| s.points(DEFAULT_MAX_POINTS, here()).map(|_| ()))
                .unwrap_err();
            assert!(e.path.starts_with(field), "{axes}: {e}");
        }
        let many: Vec<Value> = (0..=sobol::MAX_DIMENSIONS)
            .map(|k| json!({"path": format!("gravity{k}"), "range": [0, 1]}))
            .collect();
        let e = study(json!(many), json!({"sample": "sobol", "count": 4})).unwrap_err();
        assert_eq!(e.path, "axes");
        assert!(e.message.contains("at most 32 axes, got 33"), "{e}");
        let metric = StudySpec::from_json(
            &json!({"base": base(), "axes": [{"path": "samples", "values": [11]}],
                    "metrics": ["peak_driving_force"]})
            .to_string(),
        )
        .unwrap_err();
        assert_eq!(metric.path, "metrics[0]");
    }

    #[test]
    fn an_invalid_point_refuses_the_study_naming_the_point_and_field() {
        let s = study(
            json!([{"path": "truss.bays", "values": [18, 17]},
                   {"path": "samples", "values": [11]}]),
            json!("grid"),
        )
        .unwrap();
        let e = s.points(DEFAULT_MAX_POINTS, here()).unwrap_err();
        assert_eq!(e.path, "points[1] (truss.bays=17, samples=11)");
        assert!(e.message.starts_with("truss.bays: "), "{e}");
    }

    #[test]
    fn too_many_points_are_refused() {
        let s = study(
            json!([{"path": "motion.three_stage.duration", "range": [100, 200], "steps": 100},
                   {"path": "samples", "range": [11, 211], "steps": 101}]),
            json!("grid"),
        )
        .unwrap();
        let e = s.point_values(DEFAULT_MAX_POINTS).unwrap_err();
        assert!(
            e.message
                .contains("10100 points, more than the limit of 10000"),
            "{e}"
        );
        assert_eq!(s.point_values(20_000).unwrap().len(), 10_100);
    }

    #[test]
    fn a_sobol_design_spreads_the_shifted_sequence_over_the_ranges() {
        let axes = json!([{"path": "motion.three_stage.duration", "range": [100, 200]},
                          {"path": "motion.three_stage.start_deg", "range": [0.5, 5],
                           "scale": "log"}]);
        let s = study(
            axes.clone(),
            json!({"sample": "sobol", "count": 16, "seed": 3}),
        )
        .unwrap();
        let points = s.point_values(100).unwrap();
        let t = sobol::sobol_points(16, 2, 3);
        assert_eq!(points.len(), 16);
        for (p, t) in points.iter().zip(&t) {
            let duration = p[0].as_f64().unwrap();
            let start = p[1].as_f64().unwrap();
            assert!((duration - (100.0 + 100.0 * t[0])).abs() < 1e-9, "{p:?}");
            let want = 0.5 * 10f64.powf(t[1]);
            assert!(((start - want) / want).abs() < 1e-12, "{p:?}");
        }
        // 16 = 2^4 points: one in each sixteenth of each axis (the log axis in log units).
        let mut sixteenths: Vec<usize> = points
            .iter()
            .map(|p| ((p[0].as_f64().unwrap() - 100.0) / 100.0 * 16.0) as usize)
            .collect();
        sixteenths.sort_unstable();
        assert_eq!(sixteenths, (0..16).collect::<Vec<_>>());
        assert_eq!(
            study(
                axes.clone(),
                json!({"sample": "sobol", "count": 16, "seed": 3})
            )
            .unwrap()
            .point_values(100)
            .unwrap(),
            points
        );
        let other = study(axes, json!({"sample": "sobol", "count": 16, "seed": 4})).unwrap();
        assert_ne!(other.point_values(100).unwrap(), points);
        let jobs = s.points(100, here()).unwrap();
        assert_eq!(duration(&jobs[5].spec), points[5][0].as_f64());
    }

    fn duration(spec: &JobSpec) -> Option<f64> {
        match spec.motion {
            crate::spec::MotionSpec::ThreeStage { duration, .. } => Some(duration),
            _ => None,
        }
    }

    fn with_frontier(frontier: Value, design: Value) -> Result<StudySpec, JobError> {
        StudySpec::from_json(
            &json!({"base": base(),
                    "axes": [{"path": "motion.three_stage.duration", "values": [100, 200]},
                             {"path": "samples", "values": [11, 21]},
                             {"path": "name", "values": ["a", "b"]}],
                    "design": design,
                    "metrics": ["summary.peak_driving_force.value"],
                    "frontier": frontier})
            .to_string(),
        )
    }

    #[test]
    fn a_frontier_is_refused_naming_its_field() {
        let ok = json!({"axis": "motion.three_stage.duration",
                        "metric": "summary.feasibility.feasible", "tolerance": 1});
        with_frontier(ok.clone(), json!("grid")).unwrap();
        let cases = [
            (
                json!({"axis": "drive.min_tension"}),
                "grid",
                "frontier.axis",
                "one of the axes",
            ),
            (
                json!({"axis": "name"}),
                "grid",
                "frontier.axis",
                "numeric axis",
            ),
            (json!({"tolerance": 0}), "grid", "frontier.tolerance", "> 0"),
            (
                json!({"tolerance": -1.5}),
                "grid",
                "frontier.tolerance",
                "> 0",
            ),
            (
                json!({"metric": "feasible"}),
                "grid",
                "frontier.metric",
                "summary",
            ),
            (json!({}), "zip", "frontier", "\"grid\""),
            (json!({"step": 2}), "grid", "frontier.step", "unknown field"),
            (
                json!({"tolerance": "1"}),
                "grid",
                "frontier.tolerance",
                "number",
            ),
        ];
        for (change, design, field, want) in cases {
            let mut f = ok.clone();
            for (k, v) in change.as_object().unwrap() {
                f[k] = v.clone();
            }
            let e = with_frontier(f, json!(design)).unwrap_err();
            assert_eq!(e.path, field, "{change}: {e}");
            assert!(e.message.contains(want), "{change}: {e}");
        }
        // An axis whose bisection point the job refuses (`samples` takes whole numbers).
        let mut f = ok;
        f["axis"] = json!("samples");
        let s = StudySpec::from_json(
            &json!({"base": base(), "axes": [{"path": "samples", "values": [11, 12]}],
                    "frontier": f})
            .to_string(),
        )
        .unwrap();
        let e = s.points(100, here()).unwrap_err();
        assert_eq!(e.path, "frontier.axis", "{e}");
        assert!(e.message.contains("samples=11.5"), "{e}");
    }

    #[test]
    fn a_point_is_the_base_with_its_values_set_and_checked() {
        let s = study(
            json!([{"path": "motion.three_stage.duration", "values": [100, 200]}]),
            json!("grid"),
        )
        .unwrap();
        let p = s.point("frontier[0]", vec![json!(150.5)], here()).unwrap();
        assert_eq!(p.job["motion"]["three_stage"]["duration"], json!(150.5));
        assert_eq!(duration(&p.spec), Some(150.5));
        let e = s.point("frontier[1]", vec![json!(-1)], here()).unwrap_err();
        assert_eq!(e.path, "frontier[1] (motion.three_stage.duration=-1)");
        let e = s.point("frontier[2]", vec![], here()).unwrap_err();
        assert!(e.message.contains("0 values for 1 axes"), "{e}");
    }
}
