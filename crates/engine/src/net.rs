//! The job's `cable_net` elastic model: the net (inline, from a file, or generated and
//! form-found on the job's truss) solved over the deployment into the C1 Hermite curve
//! `E_c(phi)` the dynamics use, plus the net's summary and tension histories.
//!
//! A job's net is prepared once ([`prepare`] into a [`PreparedNet`]): an inline net is
//! checked against the truss and compiled, a generated one is generated and its tension
//! selection checked; a generated net is form-found once, when the job first runs
//! ([`PreparedNet::solvable`]), since form finding is part of the computation (cancellable,
//! under the job's time limit), not of its validation. This module needs only the truss's
//! geometry ([`TrussParams`]) and the motion, not the job.
//!
//! The curve runs from the motion's lowest angle up to the design angle 90 deg, solved
//! downward from the design state by [`meshdeploy_model::net::deployment_curve`] with exact
//! slopes `dE_c/dphi` (envelope result, `docs/model.md`, "Cable net"). Progress is
//! reported as [`Phase::NetCurve`] through the run's callback, and the cancellation flag is
//! checked after every solved angle.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use serde::{Deserialize, Serialize};

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use crate::{EngineError, JobError, Phase, RunContext};
use meshdeploy_model::ModelError;
use meshdeploy_model::elastic::HermiteCurve;
use meshdeploy_model::motion::Motion;
use meshdeploy_model::net::{
    Callbacks, CurveError, CurveOptions, EquilibriumSolver, ErrorEstimate, FormFindReport,
    GenerateSpec, Net, NetFile, NetTruss, Paraboloid, RestLengths, SolverOptions, deployment_curve,
    form_find, generate,
};
use meshdeploy_model::truss::{Truss, TrussParams};

/// The `cable_net` elastic model of a job: exactly one of `net`, `file`, `generate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct CableNetSpec {
    /// The net inline (the net file format of the README).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub net: Option<NetFile>,
    /// Path of a net file, relative to the job file (command line only: `meshdeploy run`
    /// inlines it; the service rejects it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// A generated net on the job's truss, form-found at 90 deg (boxed: the spec is large
    /// beside the other sources).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub generate: Option<Box<GenerateSpec>>,
    /// Which element tension histories to output. Default none.
    #[serde(default)]
    pub tensions: TensionSelection,
    /// Relative energy tolerance of the adaptive angle stepping, in `[1e-10, 1e-2]`.
    /// Default 1e-5.
    #[cfg_attr(feature = "openapi", schema(minimum = 1e-10, maximum = 1e-2))]
    #[serde(default = "default_energy_tolerance")]
    pub energy_tolerance: f64,
    /// How the stepping estimates the curve's interpolation error: `"neighbour"` (default;
    /// cheap, from the neighbouring pieces, so it overshoots the tolerance where elements
    /// change state) or `"quintic"` (from each piece's own `E''`; closer to the tolerance,
    /// at a cost in angles that depends on the net). Left out of the job's canonical form
    /// when default, so a job that leaves it out and one that sets `"neighbour"` have the
    /// same parameter hash.
    #[serde(default, skip_serializing_if = "ErrorEstimate::is_default")]
    pub error_estimate: ErrorEstimate,
}

fn default_energy_tolerance() -> f64 {
    1e-5
}

/// Element tension histories to output.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PeakTension {
    /// Tension [N].
    pub value: f64,
    /// Element id and group.
    pub element: u64,
    pub group: String,
    /// Angle where it occurs [rad].
    pub phi: f64,
}

/// One element group's history on the solved angles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct GroupHistory {
    /// The group (`front`, `rear`, `tie`, `edge` for a generated net; a net file's own).
    pub group: String,
    /// Its elements.
    pub elements: usize,
    /// Its largest element tension at each solved angle [N].
    pub max_tension: Vec<f64>,
    /// Its taut elements at each solved angle.
    pub taut: Vec<usize>,
}

/// Every element group's largest tension and taut count on the solved angles: the net's
/// tension history by group, which every net job's summary has (element by element
/// histories are [`TensionHistory`], on request).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct GroupTensions {
    /// Solved angles, increasing [rad].
    pub phi: Vec<f64>,
    /// First time the predesigned motion reaches each angle [s] (`null` if never).
    pub t: Vec<Option<f64>>,
    /// The groups, in the order of their first element.
    pub groups: Vec<GroupHistory>,
}

/// What the summary of a run with a cable net gains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
    /// The tension history by element group (absent from results stored before it was).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub group_tensions: Option<GroupTensions>,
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
    /// The net's warnings, for the run's summary.
    pub warnings: Vec<String>,
}

/// The curve's group states as histories, group by group.
fn group_tensions(
    curve: &meshdeploy_model::net::DeploymentCurve,
    net: &Net,
    phi: &[f64],
    t: &[Option<f64>],
) -> GroupTensions {
    let groups = curve
        .groups
        .iter()
        .enumerate()
        .map(|(g, name)| GroupHistory {
            group: name.clone(),
            elements: net.groups.iter().filter(|n| *n == name).count(),
            max_tension: curve
                .group_states
                .iter()
                .map(|r| r[g].max_tension)
                .collect(),
            taut: curve.group_states.iter().map(|r| r[g].taut).collect(),
        })
        .collect();
    GroupTensions {
        phi: phi.to_vec(),
        t: t.to_vec(),
        groups,
    }
}

fn jerr(path: &str, e: ModelError) -> JobError {
    JobError::from(e.under(path))
}

const BASE: &str = "elastic.cable_net";

/// Exactly one source, and the tolerance in range.
fn check_sources(spec: &CableNetSpec) -> Result<(), JobError> {
    let sources =
        spec.net.is_some() as u8 + spec.file.is_some() as u8 + spec.generate.is_some() as u8;
    if sources != 1 {
        return Err(JobError {
            path: BASE.into(),
            message: format!("needs exactly one of `net`, `file`, `generate`; {sources} given"),
        });
    }
    if !(spec.energy_tolerance >= 1e-10 && spec.energy_tolerance <= 1e-2) {
        return Err(JobError {
            path: format!("{BASE}.energy_tolerance"),
            message: format!("must be in [1e-10, 1e-2], got {}", spec.energy_tolerance),
        });
    }
    Ok(())
}

pub(crate) fn unresolved_file() -> JobError {
    JobError {
        path: format!("{BASE}.file"),
        message: "net file references are resolved by the command line only; inline the net \
                  as `net`"
            .into(),
    }
}

/// Form-finds a generated net on `truss` at 90 deg with the front paraboloid of its
/// focal length: the file gains its rest lengths. Errors name `elastic.cable_net.generate`.
fn form_find_generated(
    mut file: NetFile,
    spec: &GenerateSpec,
    truss: &Truss,
) -> Result<(NetFile, FormFindReport), JobError> {
    let path = format!("{BASE}.generate");
    let net = file
        .compile(truss.bays(), RestLengths::Optional)
        .map_err(|e| jerr(&path, e))?;
    let surface = Paraboloid::front(truss, spec.focal_length);
    let found = form_find(&net, truss, std::f64::consts::FRAC_PI_2, Some(&surface))
        .map_err(|e| jerr(&path, e))?;
    Net::write_rest_lengths(&mut file, &found.rest_lengths);
    Ok((file, found.report))
}

/// A net file with rest lengths, checked against the truss it was made for and compiled,
/// its tension selection checked. `path` is the file's JSON path (`elastic.cable_net.net`
/// or `.generate`). Returns the net and the number of elements selected.
fn compile_checked(
    file: &NetFile,
    truss: &Truss,
    path: &str,
    selection: &TensionSelection,
) -> Result<(Net, usize), JobError> {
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
        .map_err(|e| jerr(path, e))?;
    let selected = check_selection(selection, &net.element_ids, &net.groups)?;
    Ok((net, selected))
}

/// The warnings about `net` on `truss` at the design angle (free nodes whose elements are
/// coplanar with them, [`Net::stability_warnings`]), each naming the net's JSON `path`.
pub fn net_warnings(net: &Net, truss: &Truss, path: &str) -> Vec<String> {
    let boundary: Vec<_> = net
        .boundary
        .iter()
        .map(|r| truss.node_position(r.batten, r.end, std::f64::consts::FRAC_PI_2))
        .collect();
    net.stability_warnings(&boundary)
        .into_iter()
        .map(|w| format!("{path}: {w}"))
        .collect()
}

/// The net of a spec on a truss, compiled, with its file and the form-finding report of
/// a generated one. Errors name the JSON path below `elastic.cable_net`. A job's run
/// prepares its net with [`prepare`] instead, which keeps the generated net.
pub fn build_net(
    spec: &CableNetSpec,
    truss: &Truss,
) -> Result<(NetFile, Net, Option<FormFindReport>), JobError> {
    check_sources(spec)?;
    if let Some(g) = &spec.generate {
        let generated =
            generate(&NetTruss::of(truss), g).map_err(|e| jerr(&format!("{BASE}.generate"), e))?;
        let (file, report) = form_find_generated(generated, g, truss)?;
        let (net, _) = compile_checked(&file, truss, &format!("{BASE}.generate"), &spec.tensions)?;
        Ok((file, net, Some(report)))
    } else if let Some(file) = &spec.net {
        let (net, _) = compile_checked(file, truss, &format!("{BASE}.net"), &spec.tensions)?;
        Ok((file.clone(), net, None))
    } else {
        Err(unresolved_file())
    }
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

/// A net ready to solve: compiled with its rest lengths, and the form-finding report of a
/// generated one.
#[derive(Debug)]
pub struct SolvableNet {
    pub net: Net,
    pub form_finding: Option<FormFindReport>,
    /// What the run's summary warns about the net ([`net_warnings`]).
    pub warnings: Vec<String>,
}

/// Where a prepared net stands.
#[derive(Debug)]
enum Stage {
    /// Generated, not yet form-found.
    Generated {
        file: NetFile,
        spec: Box<GenerateSpec>,
    },
    /// Compiled and ready (an inline net from the start, a generated one once form-found).
    Solvable(Arc<SolvableNet>),
}

/// A job's cable net, checked against the job's truss and motion: inline nets compiled,
/// generated nets generated (and form-found on first use). Made by [`prepare`]; solved by
/// [`net_curve`].
#[derive(Debug)]
pub struct PreparedNet {
    /// The truss's geometry (no masses: the net needs only the geometry).
    truss: Truss,
    tensions: TensionSelection,
    energy_tolerance: f64,
    error_estimate: ErrorEstimate,
    /// Elements whose tension histories are selected.
    selected: usize,
    /// Elements of the net.
    elements: usize,
    stage: Mutex<Stage>,
    /// Calls of the generator (0 or 1) and of form finding made for this net.
    generations: usize,
    form_findings: AtomicUsize,
}

impl PreparedNet {
    /// Elements whose tension histories the job asks for.
    pub fn selected_elements(&self) -> usize {
        self.selected
    }

    /// Elements of the net.
    pub fn elements(&self) -> usize {
        self.elements
    }

    /// The truss's geometry the net is solved on.
    pub fn truss(&self) -> &Truss {
        &self.truss
    }

    /// The options of the job's deployment curve over `motion`: from the motion's lowest
    /// angle (just below 90 deg at the highest) up to 90 deg, with the job's tolerance and
    /// error estimate.
    pub fn curve_options(&self, motion: &Motion) -> CurveOptions {
        let (lo, _) = motion.angle_range();
        CurveOptions {
            phi_start: lo.min(std::f64::consts::FRAC_PI_2 - 1e-6),
            energy_tolerance: self.energy_tolerance,
            error_estimate: self.error_estimate,
            ..CurveOptions::default()
        }
    }

    /// How often the generator and form finding ran for this net: `(generations,
    /// form_findings)`, each 0 or 1 (1 for a generated net, once it has run).
    pub fn counts(&self) -> (usize, usize) {
        (self.generations, self.form_findings.load(Ordering::SeqCst))
    }

    /// The net ready to solve, form-finding a generated net the first time (later calls,
    /// and calls from other threads meanwhile, share that result). A form finding that
    /// fails is not kept: the next call tries again (and fails alike).
    pub fn solvable(&self) -> Result<Arc<SolvableNet>, JobError> {
        let mut stage = self.stage.lock().unwrap_or_else(PoisonError::into_inner);
        let (file, spec) = match &*stage {
            Stage::Solvable(net) => return Ok(Arc::clone(net)),
            Stage::Generated { file, spec } => (file, spec),
        };
        self.form_findings.fetch_add(1, Ordering::SeqCst);
        let (file, report) = form_find_generated(file.clone(), spec, &self.truss)?;
        let (net, _) = compile_checked(
            &file,
            &self.truss,
            &format!("{BASE}.generate"),
            &self.tensions,
        )?;
        let warnings = net_warnings(&net, &self.truss, &format!("{BASE}.generate"));
        let ready = Arc::new(SolvableNet {
            net,
            form_finding: Some(report),
            warnings,
        });
        *stage = Stage::Solvable(Arc::clone(&ready));
        Ok(ready)
    }
}

/// Checks a `cable_net` spec against the truss and the motion and prepares its net: `None`
/// for a `file` reference, which only the command line resolves
/// ([`resolve_file`]). Errors name the JSON path below `elastic.cable_net` (or `truss`).
pub fn prepare(
    spec: &CableNetSpec,
    truss: &TrussParams,
    motion: &Motion,
) -> Result<Option<PreparedNet>, JobError> {
    let (_, hi) = motion.angle_range();
    if hi > std::f64::consts::FRAC_PI_2 + 1e-9 {
        return Err(JobError {
            path: BASE.into(),
            message: format!(
                "the net is designed at 90 deg; the motion reaches {:.6} deg",
                hi.to_degrees()
            ),
        });
    }
    check_sources(spec)?;
    let truss = geometry_truss(truss)?;
    let (stage, selected, elements, generations) = match (&spec.generate, &spec.net) {
        (Some(g), _) => {
            let file = generate(&NetTruss::of(&truss), g)
                .map_err(|e| jerr(&format!("{BASE}.generate"), e))?;
            let ids: Vec<u64> = file.elements.iter().map(|e| e.id).collect();
            let groups: Vec<String> = file.elements.iter().map(|e| e.group.clone()).collect();
            let selected = check_selection(&spec.tensions, &ids, &groups)?;
            let elements = file.elements.len();
            let stage = Stage::Generated {
                file,
                spec: g.clone(),
            };
            (stage, selected, elements, 1)
        }
        (None, Some(file)) => {
            let (net, selected) =
                compile_checked(file, &truss, &format!("{BASE}.net"), &spec.tensions)?;
            let elements = net.elements.len();
            let warnings = net_warnings(&net, &truss, &format!("{BASE}.net"));
            let ready = SolvableNet {
                net,
                form_finding: None,
                warnings,
            };
            (Stage::Solvable(Arc::new(ready)), selected, elements, 0)
        }
        (None, None) => return Ok(None),
    };
    Ok(Some(PreparedNet {
        truss,
        tensions: spec.tensions.clone(),
        energy_tolerance: spec.energy_tolerance,
        error_estimate: spec.error_estimate,
        selected,
        elements,
        stage: Mutex::new(stage),
        generations,
        form_findings: AtomicUsize::new(0),
    }))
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
pub fn geometry_truss(params: &TrussParams) -> Result<Truss, JobError> {
    NetTruss {
        bays: params.bays,
        batten_length: params.batten_length,
        longeron_length: params.longeron_length,
    }
    .truss()
    .map_err(|e| jerr("truss", e))
}

/// First time the motion reaches `phi` (bisection on the first sample interval that
/// crosses it).
pub(crate) fn time_at(motion: &Motion, phi: f64, samples: usize) -> Option<f64> {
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

/// The free coordinates of the net's design state [m], node-major (the continuation's
/// start).
pub(crate) fn design_coordinates(net: &Net) -> Vec<f64> {
    net.free_positions
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .collect()
}

/// Solves a prepared net over the motion's angle range. `samples` is the job's number of
/// output times (the tension histories' times are found on that grid); `span` is the part
/// of the job's progress fraction this takes.
pub fn net_curve(
    prepared: &PreparedNet,
    motion: &Motion,
    samples: usize,
    ctx: &RunContext,
    span: f64,
) -> Result<NetCurve, EngineError> {
    // Not even the form finding of a generated net for a job cancelled already.
    ctx.check()?;
    let solvable = prepared.solvable()?;
    let net = &solvable.net;
    let truss = &prepared.truss;
    let mut solver = EquilibriumSolver::new(net, truss, SolverOptions::default())
        .map_err(|e| EngineError::Numerical(format!("cable net: {e}")))?;
    let record: Vec<usize> = match &prepared.tensions {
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
    let options = prepared.curve_options(motion);
    let mut x = design_coordinates(net);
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
    // The first time the motion reaches each solved angle, for both kinds of history.
    let t: Vec<Option<f64>> = phi.iter().map(|&p| time_at(motion, p, samples)).collect();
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
        form_finding: solvable.form_finding.clone(),
        group_tensions: Some(group_tensions(&curve, net, &phi, &t)),
    };
    let tensions = (!record.is_empty()).then(|| TensionHistory {
        t: t.clone(),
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
        warnings: solvable.warnings.clone(),
    })
}
