//! `meshdeploy net generate`, `meshdeploy net formfind` and `meshdeploy equilibrium`.
//!
//! - `net generate --bays N --batten-length R1 --longeron-length R2 --rings R
//!   --focal-length F [...]` writes a form-found net (JSON) to stdout or `--out`, and the
//!   form-finding report to stderr (unless `--quiet`).
//! - `net import --nodes NODES.csv --elements ELEMENTS.csv [--out PATH]` makes a net file
//!   from two tables (`meshdeploy_engine::net_table`), errors naming file, line and column.
//! - `net formfind NET.json [--out PATH]` form-finds a net with positions and target
//!   tensions on the truss recorded in the file (or given by flags), prints the report
//!   (JSON) on stdout and writes the net with rest lengths.
//! - `equilibrium JOB.json --phi-deg 90,85,82` solves the job's net at those angles
//!   (continuation from the design state at 90 deg) and prints `{"states": [...]}`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use serde::Serialize;

use super::progress::Reporter;
use super::run::load_job;
use super::{CliError, write_atomically};
use meshdeploy_engine::net::{build_net, geometry_truss, net_warnings};
use meshdeploy_engine::net_table::{Table, net_from_tables};
use meshdeploy_engine::spec::ElasticSpec;
use meshdeploy_engine::{Phase, Progress};
use meshdeploy_model::net::{
    Callbacks, CurveOptions, EdgeCables, EquilibriumSolver, GenerateSpec, Net, NetFile, NetTruss,
    Paraboloid, RestLengths, SolverOptions, TieLayout, equilibria_at, form_find,
    generate_form_found,
};
use meshdeploy_model::truss::Truss;

#[derive(Debug, Subcommand)]
pub enum NetCommand {
    /// Generate a form-found AstroMesh-style net (front, rear, ties).
    Generate(GenerateArgs),
    /// Form-find a net: tensions at the design and rest lengths.
    Formfind(FormfindArgs),
    /// Make a net file from a node table and an element table (CSV).
    Import(ImportArgs),
}

/// A snake_case name of one of `T`'s variants, as the job's JSON spells it.
fn parse_name<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, String> {
    serde_json::from_value(serde_json::Value::String(text.to_string())).map_err(|e| {
        // serde's message lists the names it expects.
        e.to_string()
    })
}

#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// Number of bays n (even, >= 4).
    #[arg(long)]
    pub bays: usize,
    /// Batten length R1 [m].
    #[arg(long)]
    pub batten_length: f64,
    /// Longeron length R2 [m].
    #[arg(long)]
    pub longeron_length: f64,
    /// Rings of free nodes R (the paper's family has bays = 6 (R+1)).
    #[arg(long)]
    pub rings: usize,
    /// Focal length F of the front paraboloid [m].
    #[arg(long)]
    pub focal_length: f64,
    /// Spring constant of every element [N/m].
    #[arg(long, default_value_t = 15_000.0)]
    pub stiffness: f64,
    /// Target tension of the front net [N].
    #[arg(long, default_value_t = 20.0)]
    pub front_tension: f64,
    /// Target tension of the rear net [N] (default front_tension D_f / D_r).
    #[arg(long)]
    pub rear_tension: Option<f64>,
    /// Depth of the rear paraboloid D_r [m] (default min(D_f/2, (R1 - D_f)/2)).
    #[arg(long)]
    pub rear_depth: Option<f64>,
    /// Rings of free nodes of the rear net (default --rings).
    #[arg(long)]
    pub rear_rings: Option<usize>,
    /// Which front nodes get ties: all, every_other_ring (rings R, R-2, ...) or rim (ring
    /// R only).
    #[arg(long, default_value = "all", value_parser = parse_name::<TieLayout>)]
    pub ties: TieLayout,
    /// Spring constant of the ties [N/m] (default --stiffness).
    #[arg(long)]
    pub tie_stiffness: Option<f64>,
    /// Cables between neighbouring batten ends: none, front (tops), rear (bottoms), both.
    #[arg(long, default_value = "none", value_parser = parse_name::<EdgeCables>)]
    pub edge_cables: EdgeCables,
    /// Spring constant of the edge cables [N/m] (default --stiffness).
    #[arg(long)]
    pub edge_stiffness: Option<f64>,
    /// Target tension of the edge cables [N] (default that of the net they border).
    #[arg(long)]
    pub edge_tension: Option<f64>,
    /// Write the net here instead of stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No report on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

/// A truss geometry by flags, all three or none.
#[derive(Debug, Args)]
pub struct TrussFlags {
    /// Truss bays n (with --batten-length and --longeron-length).
    #[arg(long)]
    pub bays: Option<usize>,
    /// Batten length R1 [m].
    #[arg(long)]
    pub batten_length: Option<f64>,
    /// Longeron length R2 [m].
    #[arg(long)]
    pub longeron_length: Option<f64>,
}

impl TrussFlags {
    /// The geometry of the three flags, `None` without them; an error names them when only
    /// some are given.
    fn geometry(&self) -> Result<Option<NetTruss>, CliError> {
        match (self.bays, self.batten_length, self.longeron_length) {
            (Some(bays), Some(r1), Some(r2)) => Ok(Some(NetTruss {
                bays,
                batten_length: r1,
                longeron_length: r2,
            })),
            (None, None, None) => Ok(None),
            _ => Err(CliError::Input(
                "--bays, --batten-length and --longeron-length go together: give all three \
                 or none"
                    .into(),
            )),
        }
    }
}

#[derive(Debug, Args)]
pub struct ImportArgs {
    /// The node table (CSV): id, x, y, z [m], batten, end.
    #[arg(long)]
    pub nodes: PathBuf,
    /// The element table (CSV): id, node_a, node_b, stiffness [N/m], and optionally
    /// rest_length [m], target_tension [N], group.
    #[arg(long)]
    pub elements: PathBuf,
    /// Write the net file here instead of stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The truss recorded in the net file (its batten indices checked against its bays).
    #[command(flatten)]
    pub truss: TrussFlags,
    /// No warnings on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Debug, Args)]
pub struct FormfindArgs {
    /// The net file (JSON) with free-node positions and target tensions.
    pub net: PathBuf,
    /// Where to write the net with rest lengths (default NET stem + `.formfound.json`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The truss, if the file records none.
    #[command(flatten)]
    pub truss: TrussFlags,
    /// Focal length of the front paraboloid [m], for the surface RMS in the report.
    #[arg(long)]
    pub focal_length: Option<f64>,
    /// Target tension [N] of the elements of group `front` that have no
    /// `target_tension` in the file.
    #[arg(long)]
    pub front_tension: Option<f64>,
    /// Target tension [N] of the elements of group `rear` that have no `target_tension`
    /// in the file.
    #[arg(long)]
    pub rear_tension: Option<f64>,
}

#[derive(Debug, Args)]
pub struct EquilibriumArgs {
    /// The job file (JSON) whose `elastic` is a `cable_net`.
    pub job: PathBuf,
    /// Angles [deg], comma separated, each in (0, 90].
    #[arg(long, value_delimiter = ',', required = true)]
    pub phi_deg: Vec<f64>,
    /// No progress on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

fn truss_of(geom: &NetTruss) -> Result<Truss, CliError> {
    geom.truss()
        .map_err(|e| CliError::Input(format!("--{}: {}", e.path.replace('_', "-"), e.message)))
}

fn to_json<T: Serialize>(v: &T) -> Result<Vec<u8>, CliError> {
    let mut b =
        serde_json::to_vec_pretty(v).map_err(|e| CliError::Failure(format!("serialising: {e}")))?;
    b.push(b'\n');
    Ok(b)
}

pub fn run(cmd: &NetCommand) -> Result<(), CliError> {
    match cmd {
        NetCommand::Generate(a) => generate(a),
        NetCommand::Formfind(a) => formfind(a),
        NetCommand::Import(a) => import(a),
    }
}

fn generate(a: &GenerateArgs) -> Result<(), CliError> {
    let truss = truss_of(&NetTruss {
        bays: a.bays,
        batten_length: a.batten_length,
        longeron_length: a.longeron_length,
    })?;
    let spec = GenerateSpec {
        rings: a.rings,
        focal_length: a.focal_length,
        stiffness: a.stiffness,
        front_tension: a.front_tension,
        rear_tension: a.rear_tension,
        rear_depth: a.rear_depth,
        rear_rings: a.rear_rings,
        ties: a.ties,
        tie_stiffness: a.tie_stiffness,
        edge_cables: a.edge_cables,
        edge_stiffness: a.edge_stiffness,
        edge_tension: a.edge_tension,
    };
    let (file, report) = generate_form_found(&truss, &spec).map_err(|e| {
        if e.path.contains(['[', '.']) || e.path.is_empty() {
            // Not a flag: a place in the generated net (form finding).
            CliError::Input(format!("generated net: {e}"))
        } else {
            CliError::Input(format!("--{}: {}", e.path.replace('_', "-"), e.message))
        }
    })?;
    if !a.quiet {
        let text = serde_json::to_string(&report)
            .map_err(|e| CliError::Failure(format!("serialising: {e}")))?;
        eprintln!("form finding: {text}");
        warn(&file, &truss, "generated net");
    }
    super::emit(a.out.as_deref(), &to_json(&file)?)
}

/// Prints the warnings about `file`'s net on `truss` to stderr, each after `name`.
fn warn(file: &NetFile, truss: &Truss, name: &str) {
    if let Ok(net) = file.compile(truss.bays(), RestLengths::Optional) {
        for w in net_warnings(&net, truss, name) {
            eprintln!("warning: {w}");
        }
    }
}

fn import(a: &ImportArgs) -> Result<(), CliError> {
    let read = |path: &Path| {
        std::fs::read_to_string(path)
            .map_err(|e| CliError::Input(format!("{}: cannot read: {e}", path.display())))
    };
    let (nodes, elements) = (read(&a.nodes)?, read(&a.elements)?);
    let geom = a.truss.geometry()?;
    let truss = geom.as_ref().map(truss_of).transpose()?;
    let (nodes_name, elements_name) = (
        a.nodes.display().to_string(),
        a.elements.display().to_string(),
    );
    let file = net_from_tables(
        Table {
            name: &nodes_name,
            text: &nodes,
        },
        Table {
            name: &elements_name,
            text: &elements,
        },
        geom,
    )
    .map_err(|e| CliError::Input(e.to_string()))?;
    if let Some(truss) = &truss
        && !a.quiet
    {
        warn(&file, truss, &nodes_name);
    }
    super::emit(a.out.as_deref(), &to_json(&file)?)
}

fn read_net(path: &Path) -> Result<NetFile, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::Input(format!("{}: cannot read: {e}", path.display())))?;
    let de = &mut serde_json::Deserializer::from_str(&text);
    serde_path_to_error::deserialize(de)
        .map_err(|e| CliError::Input(format!("{}: {}: {}", path.display(), e.path(), e.inner())))
}

/// Gives the elements of `group` without a target tension the target `t` of `flag`.
fn set_group_targets(
    file: &mut NetFile,
    group: &str,
    flag: &str,
    t: Option<f64>,
) -> Result<(), CliError> {
    let Some(t) = t else {
        return Ok(());
    };
    if !(t.is_finite() && t > 0.0) {
        return Err(CliError::Input(format!(
            "--{flag}: must be a finite value > 0 N, got {t}"
        )));
    }
    let mut members = 0;
    for el in file.elements.iter_mut().filter(|el| el.group == group) {
        members += 1;
        el.target_tension.get_or_insert(t);
    }
    if members == 0 {
        return Err(CliError::Input(format!(
            "--{flag}: no element of the net is in group {group:?}"
        )));
    }
    Ok(())
}

fn formfind(a: &FormfindArgs) -> Result<(), CliError> {
    let mut file = read_net(&a.net)?;
    set_group_targets(&mut file, "front", "front-tension", a.front_tension)?;
    set_group_targets(&mut file, "rear", "rear-tension", a.rear_tension)?;
    if file.elements.iter().all(|el| el.target_tension.is_none()) {
        return Err(CliError::Input(format!(
            "{}: no element has a target_tension: give --front-tension and --rear-tension \
             (targets of the groups `front` and `rear`) or target tensions in the file",
            a.net.display()
        )));
    }
    let geom = match (a.truss.geometry()?, file.truss) {
        (Some(flags), _) => flags,
        (None, Some(t)) => t,
        (None, None) => {
            return Err(CliError::Input(format!(
                "{}: the file records no truss: give --bays, --batten-length and \
                 --longeron-length",
                a.net.display()
            )));
        }
    };
    let truss = truss_of(&geom)?;
    let bad =
        |e: meshdeploy_model::ModelError| CliError::Input(format!("{}: {e}", a.net.display()));
    let net: Net = file
        .compile(geom.bays, RestLengths::Optional)
        .map_err(bad)?;
    let surface = a.focal_length.map(|f| Paraboloid::front(&truss, f));
    let found =
        form_find(&net, &truss, std::f64::consts::FRAC_PI_2, surface.as_ref()).map_err(bad)?;
    for w in net_warnings(&net, &truss, &a.net.display().to_string()) {
        eprintln!("warning: {w}");
    }
    Net::write_rest_lengths(&mut file, &found.rest_lengths);
    file.truss = Some(geom);
    let out = a.out.clone().unwrap_or_else(|| {
        let stem = a
            .net
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "net".into());
        a.net.with_file_name(format!("{stem}.formfound.json"))
    });
    write_atomically(&out, &to_json(&file)?)?;
    super::emit(None, &to_json(&found.report)?)
}

/// One solved angle of `meshdeploy equilibrium`.
#[derive(Debug, Serialize)]
pub struct StateOut {
    /// Angle [rad] and [deg].
    pub phi: f64,
    pub phi_deg: f64,
    /// `E_c` [J] and `dE_c/dphi` [J/rad].
    pub elastic_energy: f64,
    pub elastic_energy_derivative: f64,
    /// Largest free-node force residual [N].
    pub max_residual: f64,
    pub slack_elements: usize,
    /// Tensions [N] by element id.
    pub tensions: BTreeMap<u64, f64>,
    /// Free node positions [m] by node id.
    pub positions: BTreeMap<u64, [f64; 3]>,
}

pub fn equilibrium(a: &EquilibriumArgs) -> Result<(), CliError> {
    let job = load_job(&a.job)?;
    let ElasticSpec::CableNet(spec) = &job.elastic else {
        return Err(CliError::Input(format!(
            "{}: elastic: the job has no cable_net",
            a.job.display()
        )));
    };
    let input =
        |e: meshdeploy_engine::JobError| CliError::Input(format!("{}: {e}", a.job.display()));
    let truss = geometry_truss(&job.truss).map_err(input)?;
    let mut angles = Vec::with_capacity(a.phi_deg.len());
    for (i, &d) in a.phi_deg.iter().enumerate() {
        if !(d.is_finite() && d > 0.0 && d <= 90.0) {
            return Err(CliError::Input(format!(
                "--phi-deg[{i}]: must be an angle in (0, 90] deg, got {d}"
            )));
        }
        angles.push(d.to_radians());
    }
    let reporter = Reporter::new(a.quiet);
    let (_, net, _) = build_net(spec, &truss).map_err(input)?;
    let mut solver = EquilibriumSolver::new(&net, &truss, SolverOptions::default())
        .map_err(|e| CliError::Failure(format!("cable net: {e}")))?;
    let x: Vec<f64> = net
        .free_positions
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .collect();
    // One continuation from the design down to the lowest angle asked for, each angle
    // solved from its nearest state; the design's largest tension is the tension scale of
    // every solve (what counts as slack and as converged), whichever angles are asked for.
    let lowest = angles
        .iter()
        .copied()
        .fold(std::f64::consts::FRAC_PI_2, f64::min);
    let span = (std::f64::consts::FRAC_PI_2 - lowest).max(1e-12);
    let options = CurveOptions {
        energy_tolerance: spec.energy_tolerance,
        error_estimate: spec.error_estimate,
        ..CurveOptions::default()
    };
    let mut progress = Callbacks {
        stop: || false,
        on_angle: |p: &meshdeploy_model::net::CurvePoint, _: f64| {
            reporter.report(Progress {
                phase: Phase::NetCurve,
                fraction: (std::f64::consts::FRAC_PI_2 - p.state.phi) / span,
            });
        },
    };
    let solved = equilibria_at(&mut solver, &x, &options, &angles, &mut progress)
        .map_err(|e| CliError::Failure(format!("cable net: {e}")))?;
    let states: Vec<StateOut> = solved
        .iter()
        .zip(&angles)
        .map(|((state, x), &phi)| StateOut {
            phi,
            phi_deg: phi.to_degrees(),
            elastic_energy: state.energy,
            elastic_energy_derivative: state.derivative,
            max_residual: state.max_residual,
            slack_elements: state.slack,
            tensions: net
                .element_ids
                .iter()
                .copied()
                .zip(solver.tensions(x, phi))
                .collect(),
            positions: net
                .free_ids
                .iter()
                .enumerate()
                .map(|(k, &id)| (id, [x[3 * k], x[3 * k + 1], x[3 * k + 2]]))
                .collect(),
        })
        .collect();
    reporter.finish();
    #[derive(Serialize)]
    struct Out {
        states: Vec<StateOut>,
    }
    let out = Out { states };
    super::emit(None, &to_json(&out)?)
}
