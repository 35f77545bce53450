//! `meshdeploy study STUDY.json`: every point of a design study run locally on a pool of
//! threads, the ranking on stderr and the table of points as CSV or JSON.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use serde::ser::SerializeMap;
use serde_json::Value;

use super::CliError;
use meshdeploy_engine::study::{self, Goal, Point, StudySpec};
use meshdeploy_engine::{PreparedJob, RunContext};

#[derive(Debug, Args)]
pub struct StudyArgs {
    /// The study file (JSON).
    pub study: PathBuf,
    /// Write the table here, as CSV (`.csv`) or JSON (`.json`); JSON on stdout without it.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Points run at once. Default: the number of cores.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub workers: Option<u32>,
    /// Largest number of points the study may have.
    #[arg(long, default_value_t = study::DEFAULT_MAX_POINTS)]
    pub max_points: usize,
    /// No progress on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

/// How a point ended.
#[derive(Debug, Clone, PartialEq)]
enum Outcome {
    Succeeded {
        metrics: Vec<Value>,
        /// The objective and the constraints, for a ranked study.
        rank: Option<(Value, Vec<Value>)>,
        warnings: Vec<String>,
    },
    Failed(String),
}

/// One row of the table.
struct Row<'a> {
    index: usize,
    study: &'a StudySpec,
    values: &'a [Value],
    outcome: &'a Outcome,
}

impl Serialize for Row<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(None)?;
        map.serialize_entry("index", &self.index)?;
        for (axis, v) in self.study.axes.iter().zip(self.values) {
            map.serialize_entry(&axis.path, v)?;
        }
        match self.outcome {
            Outcome::Succeeded {
                metrics, warnings, ..
            } => {
                for (m, v) in self.study.metrics.iter().zip(metrics) {
                    map.serialize_entry(m, v)?;
                }
                map.serialize_entry("status", "succeeded")?;
                map.serialize_entry("error", &Value::Null)?;
                map.serialize_entry("warnings", warnings)?;
            }
            Outcome::Failed(e) => {
                for m in &self.study.metrics {
                    map.serialize_entry(m, &Value::Null)?;
                }
                map.serialize_entry("status", "failed")?;
                map.serialize_entry("error", e)?;
                map.serialize_entry("warnings", &[] as &[String])?;
            }
        }
        map.end()
    }
}

/// The ranking as JSON: the goal, the objective and the ranked points, best first.
struct Ranking<'a> {
    goal: Goal,
    objective: &'a str,
    ranked: &'a [study::Ranked],
}

impl Serialize for Ranking<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Entry {
            index: usize,
            value: f64,
        }
        let mut map = s.serialize_map(Some(2))?;
        let goal = match self.goal {
            Goal::Minimize => "minimize",
            Goal::Maximize => "maximize",
        };
        map.serialize_entry(goal, self.objective)?;
        let points: Vec<Entry> = self
            .ranked
            .iter()
            .map(|r| Entry {
                index: r.index,
                value: r.objective,
            })
            .collect();
        map.serialize_entry("points", &points)?;
        map.end()
    }
}

fn bad_study(path: &Path, e: meshdeploy_engine::JobError) -> CliError {
    if e.path.is_empty() {
        CliError::Input(format!("{}: {}", path.display(), e.message))
    } else {
        CliError::Input(format!("{}: {e}", path.display()))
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

enum OutFormat {
    Csv,
    Json,
}

fn out_format(path: &Path) -> Result<OutFormat, CliError> {
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("csv") => Ok(OutFormat::Csv),
        Some(e) if e.eq_ignore_ascii_case("json") => Ok(OutFormat::Json),
        _ => Err(CliError::Input(format!(
            "--out {}: must end in .csv or .json",
            path.display()
        ))),
    }
}

/// Runs one point; a metric that is not a scalar is the study's error.
fn run_point(
    study: &StudySpec,
    point: &Point,
    cancel: &AtomicBool,
) -> Result<Outcome, study::NotScalar> {
    let ctx = RunContext {
        progress: &|_| {},
        cancel,
    };
    let out = match PreparedJob::new(point.spec.clone()) {
        Ok(job) => job.run(&ctx),
        Err(e) => Err(e.into()),
    };
    let out = match out {
        Ok(out) => out,
        Err(e) => return Ok(Outcome::Failed(e.to_string())),
    };
    let doc = serde_json::json!({ "summary": out.summary });
    let metric = |m: &str| study::metric_value(m, &doc);
    let metrics = study
        .metrics
        .iter()
        .map(|m| metric(m))
        .collect::<Result<Vec<_>, _>>()?;
    let rank = match (study.goal(), &study.rank) {
        (Some((_, objective)), Some(r)) => Some((
            metric(objective)?,
            r.subject_to
                .iter()
                .map(|m| metric(m))
                .collect::<Result<Vec<_>, _>>()?,
        )),
        _ => None,
    };
    Ok(Outcome::Succeeded {
        metrics,
        rank,
        warnings: out.summary.warnings,
    })
}

/// Runs every point on `workers` threads; the first metric that is not a scalar stops
/// the study.
fn run_points(
    study: &StudySpec,
    points: &[Point],
    workers: usize,
    bar: &ProgressBar,
) -> Result<Vec<Outcome>, study::NotScalar> {
    let next = AtomicUsize::new(0);
    let cancel = AtomicBool::new(false);
    let outcomes: Mutex<Vec<Option<Outcome>>> = Mutex::new(vec![None; points.len()]);
    let refusal: Mutex<Option<study::NotScalar>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..workers.min(points.len()).max(1) {
            scope.spawn(|| {
                loop {
                    if cancel.load(Ordering::Relaxed) {
                        return;
                    }
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(point) = points.get(k) else { return };
                    match run_point(study, point, &cancel) {
                        Ok(outcome) => {
                            outcomes.lock().unwrap_or_else(|e| e.into_inner())[k] = Some(outcome);
                            bar.inc(1);
                        }
                        Err(e) => {
                            cancel.store(true, Ordering::Relaxed);
                            refusal
                                .lock()
                                .unwrap_or_else(|e| e.into_inner())
                                .get_or_insert(e);
                            return;
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = refusal.into_inner().unwrap_or_else(|e| e.into_inner()) {
        return Err(e);
    }
    Ok(outcomes
        .into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_iter()
        .map(|o| o.unwrap_or_else(|| Outcome::Failed("not run".into())))
        .collect())
}

fn progress_bar(len: usize, quiet: bool) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len as u64);
    if let Ok(style) = ProgressStyle::with_template("points [{bar:40}] {pos}/{len} {elapsed}") {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

fn csv_table(study: &StudySpec, points: &[Point], outcomes: &[Outcome]) -> Result<Vec<u8>, String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header = vec!["index".to_string()];
    header.extend(study.axes.iter().map(|a| a.path.clone()));
    header.extend(study.metrics.iter().cloned());
    header.extend(["status", "error", "warnings"].map(String::from));
    w.write_record(&header).map_err(|e| e.to_string())?;
    for (k, (point, outcome)) in points.iter().zip(outcomes).enumerate() {
        let mut record = vec![k.to_string()];
        record.extend(point.values.iter().map(cell));
        match outcome {
            Outcome::Succeeded {
                metrics, warnings, ..
            } => {
                record.extend(metrics.iter().map(cell));
                record.extend(["succeeded".into(), String::new(), warnings.join("; ")]);
            }
            Outcome::Failed(e) => {
                record.extend(study.metrics.iter().map(|_| String::new()));
                record.extend(["failed".into(), e.clone(), String::new()]);
            }
        }
        w.write_record(&record).map_err(|e| e.to_string())?;
    }
    w.into_inner().map_err(|e| e.to_string())
}

pub fn study(args: &StudyArgs) -> Result<(), CliError> {
    let path = &args.study;
    let format = args.out.as_deref().map(out_format).transpose()?;
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::Input(format!("{}: cannot read: {e}", path.display())))?;
    let spec = StudySpec::from_json(&text).map_err(|e| bad_study(path, e))?;
    let base_dir = path.parent().unwrap_or(Path::new("."));
    let points = spec
        .points(args.max_points, base_dir)
        .map_err(|e| bad_study(path, e))?;
    let workers = args.workers.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |n| n as usize,
    );
    let bar = progress_bar(points.len(), args.quiet);
    let outcomes = run_points(&spec, &points, workers, &bar);
    bar.finish_and_clear();
    let outcomes = outcomes.map_err(|e| {
        let i = spec.metrics.iter().position(|m| *m == e.metric);
        let field = i.map_or_else(|| "rank".to_string(), |i| format!("metrics[{i}]"));
        CliError::Input(format!("{}: {field}: {e}", path.display()))
    })?;

    let ranking = spec.goal().map(|(goal, objective)| {
        let inputs: Vec<_> = outcomes
            .iter()
            .map(|o| match o {
                Outcome::Succeeded { rank, .. } => rank.clone(),
                Outcome::Failed(_) => None,
            })
            .collect();
        (goal, objective, study::rank(goal, &inputs))
    });
    let failed = outcomes
        .iter()
        .filter(|o| matches!(o, Outcome::Failed(_)))
        .count();
    eprintln!(
        "{} points: {} succeeded, {failed} failed",
        points.len(),
        points.len() - failed
    );
    if let Some((goal, objective, ranked)) = &ranking {
        let goal_name = match goal {
            Goal::Minimize => "minimize",
            Goal::Maximize => "maximize",
        };
        eprintln!(
            "ranking ({goal_name} {objective}; {} points qualify):",
            ranked.len()
        );
        for (place, r) in ranked.iter().take(10).enumerate() {
            eprintln!(
                "{:>4}. points[{}] ({}): {}",
                place + 1,
                r.index,
                spec.describe(&points[r.index].values),
                r.objective
            );
        }
    }

    let bytes = match format {
        Some(OutFormat::Csv) => csv_table(&spec, &points, &outcomes)
            .map_err(|e| CliError::Failure(format!("writing CSV: {e}")))?,
        Some(OutFormat::Json) | None => {
            let rows: Vec<Row> = points
                .iter()
                .zip(&outcomes)
                .enumerate()
                .map(|(index, (p, outcome))| Row {
                    index,
                    study: &spec,
                    values: &p.values,
                    outcome,
                })
                .collect();
            let ranking = ranking.as_ref().map(|(goal, objective, ranked)| Ranking {
                goal: *goal,
                objective,
                ranked,
            });
            #[derive(Serialize)]
            struct Table<'a> {
                name: &'a Option<String>,
                rows: Vec<Row<'a>>,
                ranking: Option<Ranking<'a>>,
            }
            let doc = Table {
                name: &spec.name,
                rows,
                ranking,
            };
            let mut b = serde_json::to_vec(&doc)
                .map_err(|e| CliError::Failure(format!("serialising the table: {e}")))?;
            b.push(b'\n');
            b
        }
    };
    super::emit(args.out.as_deref(), &bytes)
}
