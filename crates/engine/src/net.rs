//! The job's `cable_net` elastic model: the net (inline, from a file, or generated and
//! form-found on the job's truss) solved over the deployment into the C1 Hermite curve
//! `E_c(phi)` the dynamics use, plus the net's summary and tension histories.
//!
//! The curve runs from the motion's lowest angle up to the design angle 90 deg, solved
//! downward from the design state by [`meshdeploy_model::net::deployment_curve`] with exact
//! slopes `dE_c/dphi` (envelope result, model notes "Potential energy"). Progress is
//! reported as [`Phase::NetCurve`] through the run's callback, and the cancellation flag is
//! checked after every solved angle.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::spec::JobSpec;
use super::{EngineError, JobError, Phase, RunContext};
use meshdeploy_model::ModelError;
use meshdeploy_model::elastic::HermiteCurve;
use meshdeploy_model::motion::Motion;
use meshdeploy_model::net::{
    Callbacks, CurveError, CurveOptions, EquilibriumSolver, ErrorEstimate, FormFindReport,
    GenerateSpec, Net, NetFile, RestLengths, SolverOptions, deployment_curve, generate_form_found,
};
use meshdeploy_model::truss::Truss;

/// The `cable_net` elastic model of a job: exactly one of `net`, `file`, `generate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CableNetSpec {
    /// The net inline (the net file format of the README).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub net: Option<NetFile>,
    /// Path of a net file, relative to the job file (command line only: `meshdeploy run`
    /// inlines it; the service rejects it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// A generated net on the job's truss, form-found at 90 deg.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub generate: Option<GenerateSpec>,
    /// Which element tension histories to output. Default none.
    #[serde(default)]
    pub tensions: TensionSelection,
    /// Relative energy tolerance of the adaptive angle stepping, in `[1e-10, 1e-2]`.
    /// Default 1e-5.
    #[serde(default = "default_energy_tolerance")]
    pub energy_tolerance: f64,
    /// How the stepping estimates the curve's interpolation error: `"neighbour"` (default;
    /// cheap, its curves measured at 1.1-5 times the tolerance where elements change
    /// state) or `"quintic"` (from each piece's own `E''`; measured at 0.7-1.8 times it,
    /// at a mixed cost in angles). Left out of the job's canonical form when default, so the parameter hash of
    /// a job that does not set it is what it was before the field existed.
    #[serde(default, skip_serializing_if = "ErrorEstimate::is_default")]
    pub error_estimate: ErrorEstimate,
}

fn default_energy_tolerance() -> f64 {
    1e-5
}

/// Element tension histories to output.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum TensionSelection {
    /// `"none"` (default).
    #[default]
    None,
    /// `"all"`: every element.
    All,
    /// `{"group": "front"}`: the elements of one group.
    Group(String),
    /// `{"ids": [1, 2, 3]}`: these element ids.
    Ids(Vec<u64>),
}

/// Peak element tension over the solved angles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeakTension {
    /// Tension [N].
    pub value: f64,
    /// Element id and group.
    pub element: u64,
    pub group: String,
    /// Angle where it occurs [rad].
    pub phi: f64,
}

/// What the summary of a run with a cable net gains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetSummary {
    /// Elements and free nodes.
    pub elements: usize,
    pub free_nodes: usize,
    /// Angle where the first element becomes taut as the truss deploys [rad] (the lowest
    /// solved angle with a taut element); absent if the net is slack throughout.
    pub onset_angle: Option<f64>,
    /// The highest solved angle below `onset_angle`, where every element is slack [rad]:
    /// the onset lies between the two. `None` when the net is taut at the start angle or
    /// slack throughout.
    #[serde(default)]
    pub onset_slack_below: Option<f64>,
    /// Lowest angle from which every element is taut up to 90 deg [rad].
    pub fully_taut_angle: Option<f64>,
    /// Largest element tension over the solved angles.
    pub peak_tension: Option<PeakTension>,
    /// Solved angles, sparse factorisations in all and per angle, rejected steps.
    pub solved_angles: usize,
    pub factorisations: usize,
    pub factorisations_per_angle: f64,
    pub rejected_steps: usize,
    /// Angles whose solve stalled short of the solver tolerance (residual within 1e-8 of
    /// the tension scale) and were kept; 0 for the paper's nets.
    pub inexact_angles: usize,
    /// Largest free-node force residual over the solved angles [N].
    pub max_residual: f64,
    /// The form-finding report of a generated net.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub form_finding: Option<FormFindReport>,
}

/// Element tension histories on the solved angles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TensionHistory {
    /// Solved angles, increasing [rad].
    pub phi: Vec<f64>,
    /// First time the predesigned motion reaches each angle [s] (`null` if never).
    pub t: Vec<Option<f64>>,
    /// Tensions [N] by element id.
    pub elements: BTreeMap<u64, Vec<f64>>,
}

/// The net's contribution to a run.
#[derive(Debug, Clone, PartialEq)]
pub struct NetCurve {
    pub curve: HermiteCurve,
    pub summary: NetSummary,
    pub tensions: Option<TensionHistory>,
}

fn jerr(path: &str, e: ModelError) -> JobError {
    JobError::from(e.under(path))
}

/// Exactly one source, and the tolerance in range.
fn check_sources(spec: &CableNetSpec) -> Result<(), JobError> {
    let base = "elastic.cable_net";
    let sources =
        spec.net.is_some() as u8 + spec.file.is_some() as u8 + spec.generate.is_some() as u8;
    if sources != 1 {
        return Err(JobError {
            path: base.into(),
            message: format!("needs exactly one of `net`, `file`, `generate`; {sources} given"),
        });
    }
    if !(spec.energy_tolerance >= 1e-10 && spec.energy_tolerance <= 1e-2) {
        return Err(JobError {
            path: format!("{base}.energy_tolerance"),
            message: format!("must be in [1e-10, 1e-2], got {}", spec.energy_tolerance),
        });
    }
    Ok(())
}

/// The net of a spec on a truss, compiled, with its file and the form-finding report of
/// a generated one. Errors name the JSON path below `elastic.cable_net`.
pub fn build_net(
    spec: &CableNetSpec,
    truss: &Truss,
) -> Result<(NetFile, Net, Option<FormFindReport>), JobError> {
    let base = "elastic.cable_net";
    check_sources(spec)?;
    let (file, report) = if let Some(g) = &spec.generate {
        let (file, report) =
            generate_form_found(truss, g).map_err(|e| jerr(&format!("{base}.generate"), e))?;
        (file, Some(report))
    } else if let Some(net) = &spec.net {
        (net.clone(), None)
    } else {
        return Err(JobError {
            path: format!("{base}.file"),
            message: "net file references are resolved by the command line only; inline the \
                      net as `net`"
                .into(),
        });
    };
    let path = if spec.generate.is_some() {
        format!("{base}.generate")
    } else {
        format!("{base}.net")
    };
    if let Some(t) = &file.truss {
        let p = truss.params();
        if t.bays != p.bays
            || (t.batten_length - p.batten_length).abs() > 1e-12 * p.batten_length
            || (t.longeron_length - p.longeron_length).abs() > 1e-12 * p.longeron_length
        {
            return Err(JobError {
                path: format!("{path}.truss"),
                message: format!(
                    "the net was made for {} bays, R1 = {} m, R2 = {} m, not the job's truss \
                     ({} bays, R1 = {} m, R2 = {} m)",
                    t.bays,
                    t.batten_length,
                    t.longeron_length,
                    p.bays,
                    p.batten_length,
                    p.longeron_length
                ),
            });
        }
    }
    let net = file
        .compile(truss.bays(), RestLengths::Required)
        .map_err(|e| jerr(&path, e))?;
    check_selection(&spec.tensions, &net.element_ids, &net.groups)?;
    Ok((file, net, report))
}

/// The tension selection against the net's element ids and groups: an id that no element
/// has, or a group that no element is in (a misspelling: it would give no histories), is
/// refused by its path. Returns the number of elements selected.
fn check_selection(
    selection: &TensionSelection,
    ids: &[u64],
    groups: &[String],
) -> Result<usize, JobError> {
    let base = "elastic.cable_net.tensions";
    Ok(match selection {
        TensionSelection::None => 0,
        TensionSelection::All => ids.len(),
        TensionSelection::Ids(selected) => {
            let known: std::collections::HashSet<u64> = ids.iter().copied().collect();
            if let Some((i, id)) = selected
                .iter()
                .enumerate()
                .find(|(_, id)| !known.contains(id))
            {
                return Err(JobError {
                    path: format!("{base}.ids[{i}]"),
                    message: format!("no element has id {id}"),
                });
            }
            selected.len()
        }
        TensionSelection::Group(g) => match groups.iter().filter(|x| *x == g).count() {
            0 => {
                let names: std::collections::BTreeSet<&str> =
                    groups.iter().map(String::as_str).collect();
                return Err(JobError {
                    path: format!("{base}.group"),
                    message: format!(
                        "no element is in group {g:?}; the net's groups are {}",
                        names.into_iter().collect::<Vec<_>>().join(", ")
                    ),
                });
            }
            n => n,
        },
    })
}

/// The number of elements whose tension histories a `cable_net` spec asks for, with its
/// selection checked against the net (generated, without form finding, or inline); `None`
/// for a `file` reference, which only the command line resolves.
pub fn selected_elements(spec: &CableNetSpec, job: &JobSpec) -> Result<Option<usize>, JobError> {
    check_sources(spec)?;
    let generated;
    let file = match (&spec.generate, &spec.net) {
        (Some(g), _) => {
            let geom = meshdeploy_model::net::NetTruss::of(&geometry_truss(job)?);
            generated = meshdeploy_model::net::generate(&geom, g)
                .map_err(|e| jerr("elastic.cable_net.generate", e))?;
            &generated
        }
        (None, Some(net)) => net,
        (None, None) => return Ok(None),
    };
    let ids: Vec<u64> = file.elements.iter().map(|e| e.id).collect();
    let groups: Vec<String> = file.elements.iter().map(|e| e.group.clone()).collect();
    check_selection(&spec.tensions, &ids, &groups).map(Some)
}

/// Cheap checks of a `cable_net` spec inside [`JobSpec::validate`]: everything but the
/// generated net's form finding and the solve. A `file` reference passes (the command
/// line resolves it before running).
pub fn validate(spec: &CableNetSpec, job: &JobSpec, motion: &Motion) -> Result<(), JobError> {
    let (_, hi) = motion.angle_range();
    if hi > std::f64::consts::FRAC_PI_2 + 1e-9 {
        return Err(JobError {
            path: "elastic.cable_net".into(),
            message: format!(
                "the net is designed at 90 deg; the motion reaches {:.6} deg",
                hi.to_degrees()
            ),
        });
    }
    check_sources(spec)?;
    if spec.file.is_some() {
        return Ok(());
    }
    if spec.generate.is_some() {
        // Generation (and the selection's check on the generated ids and groups) is cheap;
        // form finding runs with the job.
        return selected_elements(spec, job).map(|_| ());
    }
    build_net(spec, &geometry_truss(job)?).map(|_| ())
}

/// Inlines a `file` net reference, the path taken relative to `base_dir`. Errors name
/// `elastic.cable_net.file` and, for a bad file, the JSON path inside it.
pub fn resolve_file(spec: &mut CableNetSpec, base_dir: &Path) -> Result<(), JobError> {
    let Some(rel) = spec.file.take() else {
        return Ok(());
    };
    let path = base_dir.join(&rel);
    let text = std::fs::read_to_string(&path).map_err(|e| JobError {
        path: "elastic.cable_net.file".into(),
        message: format!("{}: cannot read: {e}", path.display()),
    })?;
    let de = &mut serde_json::Deserializer::from_str(&text);
    let net: NetFile = serde_path_to_error::deserialize(de).map_err(|e| JobError {
        path: "elastic.cable_net.file".into(),
        message: format!("{}: {}: {}", path.display(), e.path(), e.inner()),
    })?;
    spec.net = Some(net);
    Ok(())
}

/// A truss of the job's geometry without masses (the net needs only the geometry).
pub fn geometry_truss(job: &JobSpec) -> Result<Truss, JobError> {
    let p = &job.truss;
    meshdeploy_model::net::NetTruss {
        bays: p.bays,
        batten_length: p.batten_length,
        longeron_length: p.longeron_length,
    }
    .truss()
    .map_err(|e| jerr("truss", e))
}

/// First time the motion reaches `phi` (bisection on the first sample interval that
/// crosses it).
fn time_at(motion: &Motion, phi: f64, samples: usize) -> Option<f64> {
    let (t0, t1) = (motion.t_start(), motion.t_end());
    let n = samples.max(2);
    let at = |i: usize| t0 + (t1 - t0) * i as f64 / (n - 1) as f64;
    if motion.eval(t0).phi >= phi {
        return Some(t0);
    }
    for i in 1..n {
        let (ta, tb) = (at(i - 1), at(i));
        if motion.eval(tb).phi >= phi {
            let (mut lo, mut hi) = (ta, tb);
            for _ in 0..80 {
                let mid = 0.5 * (lo + hi);
                if motion.eval(mid).phi >= phi {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            return Some(0.5 * (lo + hi));
        }
    }
    // Rounding at the very end of the motion.
    ((motion.eval(t1).phi - phi).abs() <= 1e-9).then_some(t1)
}

/// Solves the job's net over the motion's angle range. `span` is the part of the job's
/// progress fraction this takes.
pub fn net_curve(
    job: &JobSpec,
    spec: &CableNetSpec,
    motion: &Motion,
    ctx: &RunContext,
    span: f64,
) -> Result<NetCurve, EngineError> {
    let truss = geometry_truss(job)?;
    // Not even the form finding of a generated net for a job cancelled already.
    ctx.check()?;
    let (_, net, report) = build_net(spec, &truss)?;
    let (lo, _) = motion.angle_range();
    let mut solver = EquilibriumSolver::new(&net, &truss, SolverOptions::default())
        .map_err(|e| EngineError::Numerical(format!("cable net: {e}")))?;
    let record: Vec<usize> = match &spec.tensions {
        TensionSelection::None => Vec::new(),
        TensionSelection::All => (0..net.elements.len()).collect(),
        TensionSelection::Group(g) => (0..net.elements.len())
            .filter(|&i| &net.groups[i] == g)
            .collect(),
        TensionSelection::Ids(ids) => {
            let index: HashMap<u64, usize> = net
                .element_ids
                .iter()
                .enumerate()
                .map(|(i, &id)| (id, i))
                .collect();
            ids.iter().filter_map(|id| index.get(id).copied()).collect()
        }
    };
    let options = CurveOptions {
        phi_start: lo.min(std::f64::consts::FRAC_PI_2 - 1e-6),
        energy_tolerance: spec.energy_tolerance,
        error_estimate: spec.error_estimate,
        ..CurveOptions::default()
    };
    let mut x: Vec<f64> = net
        .free_positions
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .collect();
    // Progress at every accepted angle; the cancel flag before every solver iteration
    // (the one place it is read, so the engine's cancellation tests go through it).
    let mut observer = Callbacks {
        stop: || ctx.check().is_err(),
        on_angle: |_: &meshdeploy_model::net::CurvePoint, fraction: f64| {
            ctx.report(Phase::NetCurve, span * fraction);
        },
    };
    let curve = deployment_curve(&mut solver, &mut x, &options, &record, &mut observer).map_err(
        |e| match e {
            CurveError::Cancelled => EngineError::Cancelled,
            other => EngineError::Numerical(format!("cable net: {other}")),
        },
    )?;
    let phi: Vec<f64> = curve.points.iter().map(|p| p.state.phi).collect();
    let energy: Vec<f64> = curve.points.iter().map(|p| p.state.energy).collect();
    let slope: Vec<f64> = curve.points.iter().map(|p| p.state.derivative).collect();
    let hermite = HermiteCurve::new(phi.clone(), energy, Some(slope))
        .map_err(|e| EngineError::Numerical(format!("cable net curve: {e}")))?;
    let peak_tension = curve.peak_tension().map(|(value, e, phi)| PeakTension {
        value,
        element: net.element_ids[e],
        group: net.groups[e].clone(),
        phi,
    });
    let summary = NetSummary {
        elements: net.elements.len(),
        free_nodes: net.free_count(),
        onset_angle: curve.onset_angle(),
        onset_slack_below: curve.onset_slack_below(),
        fully_taut_angle: curve.fully_taut_angle(),
        peak_tension,
        solved_angles: curve.points.len(),
        factorisations: curve.factorisations,
        factorisations_per_angle: curve.factorisations_per_angle(),
        rejected_steps: curve.rejected_steps,
        inexact_angles: curve.inexact_angles,
        max_residual: curve
            .points
            .iter()
            .map(|p| p.state.max_residual)
            .fold(0.0, f64::max),
        form_finding: report,
    };
    let tensions = (!record.is_empty()).then(|| TensionHistory {
        t: phi
            .iter()
            .map(|&p| time_at(motion, p, job.samples))
            .collect(),
        phi: phi.clone(),
        elements: record
            .iter()
            .zip(curve.tensions.iter())
            .map(|(&e, h)| (net.element_ids[e], h.clone()))
            .collect(),
    });
    Ok(NetCurve {
        curve: hermite,
        summary,
        tensions,
    })
}
