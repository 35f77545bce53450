//! `meshdeploy study STUDY.json`: every point of a design study run locally on a pool of
//! threads, then the frontier's bisection rounds (when the study has a frontier); the
//! ranking and the frontier's crossings on stderr, the table of points as CSV or JSON and
//! an optional SVG map of the study.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use serde_json::Value;

use super::CliError;
use meshdeploy_engine::study::table::{FAILED, SUCCEEDED};
use meshdeploy_engine::study::{
    self, FrontierLine, FrontierSpec, Goal, Point, PointKind, Ranking, Row, StudySpec,
};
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
    /// Largest number of points the study may have, the frontier's bisection points
    /// included.
    #[arg(long, default_value_t = study::DEFAULT_MAX_POINTS)]
    pub max_points: usize,
    /// Draw the study as SVG here: each numeric metric over a one-axis study, a heatmap of
    /// the first numeric metric over a two-axis grid.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// No progress on stderr.
    #[arg(long, short)]
    pub quiet: bool,
    /// Compute the study on the server at this REST URL (`meshdeploy serve`) instead of
    /// locally: its points become the server's jobs, cached and shared like any.
    #[arg(long, env = "MESHDEPLOY_SERVER", conflicts_with_all = ["workers", "max_points"])]
    pub server: Option<String>,
    /// API key for a server that asks for one (`meshdeploy keys create`).
    #[arg(
        long,
        env = "MESHDEPLOY_TOKEN",
        hide_env_values = true,
        requires = "server"
    )]
    pub token: Option<String>,
    /// Certificates (PEM) an `https://` server's certificate is checked against in place
    /// of the system's roots.
    #[arg(
        long,
        env = "MESHDEPLOY_CA_CERT",
        value_name = "FILE",
        requires = "server"
    )]
    pub ca_cert: Option<PathBuf>,
}

fn bad_study(path: &Path, e: meshdeploy_engine::JobError) -> CliError {
    if e.path.is_empty() {
        CliError::Input(format!("{}: {}", path.display(), e.message))
    } else {
        CliError::Input(format!("{}: {e}", path.display()))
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
    index: usize,
    kind: PointKind,
    cancel: &AtomicBool,
) -> Result<Row, study::NotScalar> {
    let mut row = Row {
        index,
        kind,
        values: point.values.clone(),
        status: FAILED.into(),
        metrics: vec![Value::Null; study.columns().len()],
        error: None,
        warnings: Vec::new(),
        job_id: None,
    };
    let ctx = RunContext {
        progress: &|_| {},
        cancel,
    };
    let out = match PreparedJob::new(point.spec.clone()) {
        Ok(job) => job.run(&ctx),
        Err(e) => Err(e.into()),
    };
    match out {
        Ok(out) => {
            let summary = serde_json::to_value(&out.summary).unwrap_or(Value::Null);
            row.metrics = study.row_values(&summary)?;
            row.status = SUCCEEDED.into();
            row.warnings = out.summary.warnings;
        }
        Err(e) => row.error = Some(e.to_string()),
    }
    Ok(row)
}

/// Runs `points` on `workers` threads as rows `first..` of `kind`; the first metric that
/// is not a scalar stops the study.
fn run_points(
    study: &StudySpec,
    points: &[Point],
    (first, kind): (usize, PointKind),
    workers: usize,
    bar: &ProgressBar,
) -> Result<Vec<Row>, study::NotScalar> {
    let next = AtomicUsize::new(0);
    let cancel = AtomicBool::new(false);
    let rows: Mutex<Vec<Option<Row>>> = Mutex::new(vec![None; points.len()]);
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
                    match run_point(study, point, first + k, kind, &cancel) {
                        Ok(row) => {
                            rows.lock().unwrap_or_else(|e| e.into_inner())[k] = Some(row);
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
    Ok(rows
        .into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_iter()
        .zip(points)
        .enumerate()
        .map(|(k, (row, point))| {
            row.unwrap_or_else(|| Row {
                index: first + k,
                kind,
                values: point.values.clone(),
                status: FAILED.into(),
                metrics: vec![Value::Null; study.columns().len()],
                error: Some("not run".into()),
                warnings: Vec::new(),
                job_id: None,
            })
        })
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

/// Runs the design's points, then the frontier's rounds until none is left or the point
/// limit is reached; returns the rows and the frontier's lines (for a study with one).
fn run_study(
    spec: &StudySpec,
    points: &[Point],
    args: &StudyArgs,
    base_dir: &Path,
) -> Result<(Vec<Row>, Option<Vec<FrontierLine>>), CliError> {
    let bar = progress_bar(points.len(), args.quiet);
    let out = run_rounds(spec, points, args, base_dir, &bar);
    bar.finish_and_clear();
    out
}

fn run_rounds(
    spec: &StudySpec,
    points: &[Point],
    args: &StudyArgs,
    base_dir: &Path,
    bar: &ProgressBar,
) -> Result<(Vec<Row>, Option<Vec<FrontierLine>>), CliError> {
    let workers = args.workers.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |n| n as usize,
    );
    let not_scalar = |e: study::NotScalar| {
        CliError::Input(format!(
            "{}: {}: {e}",
            args.study.display(),
            spec.metric_field(&e.metric)
        ))
    };
    let mut rows =
        run_points(spec, points, (0, PointKind::Grid), workers, bar).map_err(not_scalar)?;
    if spec.frontier.is_none() {
        return Ok((rows, None));
    }
    loop {
        let round = spec.frontier_round(&rows, args.max_points.saturating_sub(rows.len()));
        if round.points.is_empty() {
            return Ok((rows, Some(round.lines)));
        }
        let first = rows.len();
        let next: Vec<Point> = round
            .points
            .into_iter()
            .enumerate()
            .map(|(j, values)| spec.point(&format!("points[{}]", first + j), values, base_dir))
            .collect::<Result<_, _>>()
            .map_err(|e| bad_study(&args.study, e))?;
        bar.inc_length(next.len() as u64);
        let more = run_points(spec, &next, (first, PointKind::Frontier), workers, bar)
            .map_err(not_scalar)?;
        rows.extend(more);
    }
}

/// The frontier of the JSON table: the spec and its lines.
#[derive(Serialize)]
struct Frontier<'a> {
    #[serde(flatten)]
    spec: &'a FrontierSpec,
    lines: &'a [FrontierLine],
}

/// The report on stderr: counts, the top 10 of the ranking, each frontier line.
fn report(
    spec: &StudySpec,
    rows: &[Row],
    ranking: Option<&Ranking>,
    lines: Option<&[FrontierLine]>,
) {
    let failed = rows.iter().filter(|r| !r.succeeded()).count();
    let frontier = rows
        .iter()
        .filter(|r| r.kind == PointKind::Frontier)
        .count();
    let of_frontier = if spec.frontier.is_some() {
        format!(" ({frontier} of the frontier)")
    } else {
        String::new()
    };
    eprintln!(
        "{} points{of_frontier}: {} succeeded, {failed} failed",
        rows.len(),
        rows.len() - failed
    );
    if let Some(r) = ranking {
        let goal_name = match r.goal {
            Goal::Minimize => "minimize",
            Goal::Maximize => "maximize",
        };
        eprintln!(
            "ranking ({goal_name} {}; {} points qualify):",
            r.objective,
            r.points.len()
        );
        for (place, p) in r.points.iter().take(10).enumerate() {
            eprintln!(
                "{:>4}. points[{}] ({}): {}",
                place + 1,
                p.index,
                spec.describe(&rows[p.index].values),
                p.objective
            );
        }
    }
    if let (Some(f), Some(lines)) = (&spec.frontier, lines) {
        eprintln!(
            "frontier of {} over {} (tolerance {}):",
            f.metric, f.axis, f.tolerance
        );
        for line in lines {
            let fixed: Vec<String> = spec
                .axes
                .iter()
                .zip(&line.fixed)
                .filter(|(a, _)| a.path != f.axis)
                .map(|(a, v)| format!("{}={v}", a.path))
                .collect();
            let at = if fixed.is_empty() {
                "  ".to_string()
            } else {
                format!("  {}: ", fixed.join(", "))
            };
            if line.crossings.is_empty() {
                eprintln!("{at}no flip on this line");
            }
            for c in &line.crossings {
                eprintln!(
                    "{at}{} -> {} between {} and {}: {} = {}{}",
                    c.from,
                    c.to,
                    c.below,
                    c.above,
                    f.axis,
                    c.estimate,
                    if c.converged {
                        format!(" +/- {}", 0.5 * (c.above - c.below))
                    } else {
                        " (not converged: the point limit is reached)".to_string()
                    }
                );
            }
        }
    }
}

pub fn study(args: &StudyArgs) -> Result<(), CliError> {
    let path = &args.study;
    let format = args.out.as_deref().map(out_format).transpose()?;
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::Input(format!("{}: cannot read: {e}", path.display())))?;
    let spec = StudySpec::from_json(&text).map_err(|e| bad_study(path, e))?;
    if let Some(server) = &args.server {
        return remote(args, &spec, &text, server, format);
    }
    let base_dir = path.parent().unwrap_or(Path::new("."));
    let points = spec
        .points(args.max_points, base_dir)
        .map_err(|e| bad_study(path, e))?;
    let (rows, lines) = run_study(&spec, &points, args, base_dir)?;
    let ranking = spec.ranking(&rows);
    report(&spec, &rows, ranking.as_ref(), lines.as_deref());

    // The plot first: a failing plot leaves no table behind either.
    if let Some(p) = &args.plot {
        super::study_plot::plot_study(&spec, &rows, lines.as_deref(), p)
            .map_err(CliError::Failure)?;
    }
    let bytes = match format {
        Some(OutFormat::Csv) => spec.csv(&rows),
        Some(OutFormat::Json) | None => {
            #[derive(Serialize)]
            struct Table<'a> {
                name: &'a Option<String>,
                rows: Vec<study::table::RowObject<'a>>,
                ranking: Option<Ranking>,
                #[serde(skip_serializing_if = "Option::is_none")]
                frontier: Option<Frontier<'a>>,
            }
            let doc = Table {
                name: &spec.name,
                rows: rows.iter().map(|r| spec.row_object(r)).collect(),
                ranking,
                frontier: spec
                    .frontier
                    .as_ref()
                    .zip(lines.as_deref())
                    .map(|(spec, lines)| Frontier { spec, lines }),
            };
            let mut b = serde_json::to_vec(&doc)
                .map_err(|e| CliError::Failure(format!("serialising the table: {e}")))?;
            b.push(b'\n');
            b
        }
    };
    super::emit(args.out.as_deref(), &bytes)
}

/// `study --server`: the study computed by the server, then reported, plotted and written
/// as a local run would.
fn remote(
    args: &StudyArgs,
    spec: &StudySpec,
    text: &str,
    server: &str,
    format: Option<OutFormat>,
) -> Result<(), CliError> {
    let bar = progress_bar(0, args.quiet);
    let remote = super::study_remote::Remote {
        server,
        token: args.token.as_deref(),
        ca_cert: args.ca_cert.as_deref(),
    };
    let csv = matches!(format, Some(OutFormat::Csv));
    let done = super::study_remote::run(&remote, spec, text, csv, &bar);
    bar.finish_and_clear();
    let done = done.map_err(|e| match e {
        CliError::Input(m) => CliError::Input(format!("{}: {m}", args.study.display())),
        other => other,
    })?;
    if done.overview["state"] != "done" {
        return Err(CliError::Failure(format!(
            "study {} ended {}: {}",
            done.overview["id"], done.overview["state"], done.overview["error"]
        )));
    }
    let ranking = spec.ranking(&done.rows);
    report(spec, &done.rows, ranking.as_ref(), done.frontier.as_deref());
    if let Some(p) = &args.plot {
        super::study_plot::plot_study(spec, &done.rows, done.frontier.as_deref(), p)
            .map_err(CliError::Failure)?;
    }
    let bytes = done.csv.unwrap_or(done.json);
    super::emit(args.out.as_deref(), &bytes)
}
