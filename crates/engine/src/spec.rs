//! The job: everything one analysis needs, as JSON (`meshdeploy run JOB.json`, `POST
//! /v1/jobs`). Units are SI unless a field says otherwise; angles in jobs are in degrees
//! where the field name ends in `_deg`, else radians.
//!
//! Parsing goes through [`JobSpec::from_json`], which rejects unknown fields and wrong
//! types with the JSON path of the offending field; [`JobSpec::validate`] checks every
//! value, and [`crate::PreparedJob::new`] checks them and prepares the job's net in one
//! go. [`parse_job`] is parsing and validation together.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::JobError;
use meshdeploy_model::dynamics::Dynamics;
use meshdeploy_model::elastic::{ElasticCurve, HermiteCurve, OnsetPolynomial};
use meshdeploy_model::motion::{Motion, PhaseTable, Spline, ThreeStage};
use meshdeploy_model::truss::TrussParams;

/// Kinetic-energy model of the truss.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum KineticModel {
    /// Rods as homogeneous rigid bodies with their true angular velocity (default).
    #[default]
    RigidRod,
    /// Rod masses lumped at their centroids, no rotation (the paper's curve B).
    LumpedMass,
}

/// Elastic energy of the net (`elastic`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ElasticSpec {
    /// No net: `{"none": {}}`.
    None {},
    /// `E_c = sum c_i phi^i` above `onset` [rad], zero below [J] (the paper's Eq. 33 form).
    Polynomial {
        /// `c_0, c_1, ...` [J/rad^i].
        coefficients: Vec<f64>,
        /// Onset angle phi0 [rad].
        onset: f64,
    },
    /// A table interpolated by a C1 cubic Hermite curve.
    Table {
        /// Angles [rad], strictly increasing, covering the motion's range.
        phi: Vec<f64>,
        /// Energies [J].
        energy: Vec<f64>,
        /// dE/dphi [J/rad]; estimated by finite differences when absent.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        derivative: Option<Vec<f64>>,
    },
    /// A cable net solved over the deployment (`{"cable_net": {"net": {...}}}`, `{"file":
    /// "net.json"}` or `{"generate": {...}}`; see [`super::net::CableNetSpec`]).
    CableNet(super::net::CableNetSpec),
}

impl Default for ElasticSpec {
    fn default() -> Self {
        Self::None {}
    }
}

/// Unit of the hinge damping coefficient.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum DampingUnit {
    /// N*m*s/rad (SI, default).
    #[default]
    #[serde(rename = "N*m*s/rad")]
    NewtonMetreSecondPerRad,
    /// N*m/(deg/s), the paper's unit: 1 N*m/(deg/s) = 180/pi N*m*s/rad.
    #[serde(rename = "N*m/(deg/s)")]
    NewtonMetrePerDegPerSecond,
}

/// Viscous hinge damping: moment `4 n xi phidot` (Eq. 28).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct DampingSpec {
    /// Damping coefficient xi of one hinge, >= 0, in `unit`, at most 1e9 N*m*s/rad. Default 0.
    #[cfg_attr(feature = "openapi", schema(minimum = 0))]
    pub hinge: f64,
    /// Unit of `hinge`. Default `"N*m*s/rad"`.
    #[serde(default)]
    pub unit: DampingUnit,
}

impl DampingSpec {
    /// xi in N*m*s/rad.
    pub fn xi_si(&self) -> f64 {
        match self.unit {
            DampingUnit::NewtonMetreSecondPerRad => self.hinge,
            DampingUnit::NewtonMetrePerDegPerSecond => self.hinge * 180.0 / std::f64::consts::PI,
        }
    }
}

fn default_start_deg() -> f64 {
    1.0
}
fn default_end_deg() -> f64 {
    90.0
}
fn default_ramp_fraction() -> f64 {
    0.2
}

/// How a tabulated motion's spline ends (`ends`): `"natural"` (default) or `"rest"` for
/// both ends, or each end on its own, `{"start": END, "end": END}` with END `"rest"`
/// (`phidot = 0`), `"free"` (`phiddot = 0`) or `{"speed_deg": v}` (`phidot = v` [deg/s]).
/// The string forms serialise as strings, so their parameter hashes stay as they are.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(try_from = "serde_json::Value", into = "serde_json::Value")]
pub enum SplineEnds {
    /// Zero second derivative at both ends (default).
    #[default]
    Natural,
    /// Zero first derivative at both ends: the truss starts and latches at rest.
    Rest,
    /// Each end its own condition.
    Each { start: SplineEnd, end: SplineEnd },
}

/// One end of a tabulated motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SplineEnd {
    /// At rest: `phidot = 0`.
    Rest,
    /// Free: `phiddot = 0`.
    Free,
    /// At a given speed [deg/s].
    Speed(f64),
}

const ENDS_FORMS: &str = "must be \"natural\", \"rest\" or {\"start\": END, \"end\": END} \
                          with END \"rest\", \"free\" or {\"speed_deg\": v}";

impl SplineEnd {
    fn from_json(v: &serde_json::Value) -> Result<Self, String> {
        match v {
            serde_json::Value::String(s) if s == "rest" => Ok(Self::Rest),
            serde_json::Value::String(s) if s == "free" => Ok(Self::Free),
            serde_json::Value::Object(o) if o.len() == 1 => match o.get("speed_deg") {
                Some(serde_json::Value::Number(n)) => n
                    .as_f64()
                    .filter(|v| v.is_finite())
                    .map(Self::Speed)
                    .ok_or_else(|| "speed_deg must be a finite speed in deg/s".to_string()),
                _ => Err(ENDS_FORMS.to_string()),
            },
            _ => Err(ENDS_FORMS.to_string()),
        }
    }

    fn to_json(self) -> serde_json::Value {
        match self {
            Self::Rest => "rest".into(),
            Self::Free => "free".into(),
            Self::Speed(v) => serde_json::json!({ "speed_deg": v }),
        }
    }

    /// The model's end condition.
    pub fn condition(self) -> meshdeploy_model::motion::SplineEnd {
        use meshdeploy_model::motion::SplineEnd as End;
        match self {
            Self::Rest => End::Speed(0.0),
            Self::Free => End::Natural,
            Self::Speed(v) => End::Speed(v.to_radians()),
        }
    }
}

impl SplineEnds {
    /// The start and end conditions.
    pub fn each(self) -> (SplineEnd, SplineEnd) {
        match self {
            Self::Natural => (SplineEnd::Free, SplineEnd::Free),
            Self::Rest => (SplineEnd::Rest, SplineEnd::Rest),
            Self::Each { start, end } => (start, end),
        }
    }
}

impl TryFrom<serde_json::Value> for SplineEnds {
    type Error = String;

    fn try_from(v: serde_json::Value) -> Result<Self, String> {
        match &v {
            serde_json::Value::String(s) if s == "natural" => Ok(Self::Natural),
            serde_json::Value::String(s) if s == "rest" => Ok(Self::Rest),
            serde_json::Value::Object(o)
                if o.len() == 2 && o.contains_key("start") && o.contains_key("end") =>
            {
                Ok(Self::Each {
                    start: SplineEnd::from_json(&o["start"]).map_err(|e| format!("start: {e}"))?,
                    end: SplineEnd::from_json(&o["end"]).map_err(|e| format!("end: {e}"))?,
                })
            }
            _ => Err(format!("{ENDS_FORMS}, got {v}")),
        }
    }
}

impl From<SplineEnds> for serde_json::Value {
    fn from(e: SplineEnds) -> Self {
        match e {
            SplineEnds::Natural => "natural".into(),
            SplineEnds::Rest => "rest".into(),
            SplineEnds::Each { start, end } => {
                serde_json::json!({"start": start.to_json(), "end": end.to_json()})
            }
        }
    }
}

/// The schema of [`SplineEnds`], written out: serde parses it through `serde_json::Value`
/// (`try_from`), so there is nothing for the derive to read.
#[cfg(feature = "openapi")]
impl utoipa::PartialSchema for SplineEnds {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{AdditionalProperties, ObjectBuilder, OneOfBuilder, Type};
        let words = |words: &[&str]| {
            ObjectBuilder::new()
                .schema_type(Type::String)
                .enum_values(Some(words.iter().copied()))
        };
        let closed = || {
            ObjectBuilder::new()
                .schema_type(Type::Object)
                .additional_properties(Some(AdditionalProperties::FreeForm(false)))
        };
        let end = || {
            OneOfBuilder::new()
                .description(Some(
                    "`\"rest\"` (phidot = 0), `\"free\"` (phiddot = 0) or `{\"speed_deg\": v}` \
                     (phidot = v [deg/s])",
                ))
                .item(words(&["rest", "free"]))
                .item(
                    closed()
                        .property("speed_deg", ObjectBuilder::new().schema_type(Type::Number))
                        .required("speed_deg"),
                )
        };
        OneOfBuilder::new()
            .description(Some(
                "How the spline ends: `\"natural\"` (default) or `\"rest\"` for both ends, or \
                 each end on its own, `{\"start\": END, \"end\": END}`",
            ))
            .item(words(&["natural", "rest"]))
            .item(
                closed()
                    .property("start", end())
                    .property("end", end())
                    .required("start")
                    .required("end"),
            )
            .into()
    }
}

#[cfg(feature = "openapi")]
impl utoipa::ToSchema for SplineEnds {}

/// The predesigned motion `phi(t)` (`motion`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum MotionSpec {
    /// The paper's Eq. 32, generalised: quintic-smoothstep speed ramps of
    /// `ramp_fraction * duration` at both ends, constant speed between.
    ThreeStage {
        /// Total duration T [s], > 0.
        #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0))]
        duration: f64,
        /// Start angle [deg], in (0, end_deg). Default 1.
        #[cfg_attr(
            feature = "openapi",
            schema(exclusive_minimum = 0, exclusive_maximum = 90)
        )]
        #[serde(default = "default_start_deg")]
        start_deg: f64,
        /// End (latching) angle [deg], in (start_deg, 90]. Default 90.
        #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0, maximum = 90))]
        #[serde(default = "default_end_deg")]
        end_deg: f64,
        /// Each ramp's share of the duration, in (0, 0.5]. Default 0.2 (Eq. 32).
        #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0, maximum = 0.5))]
        #[serde(default = "default_ramp_fraction")]
        ramp_fraction: f64,
    },
    /// A table fitted by a C2 cubic spline.
    Table {
        /// Times [s], strictly increasing, starting anywhere; at least two.
        #[cfg_attr(feature = "openapi", schema(min_items = 2))]
        t: Vec<f64>,
        /// Angles [deg], each in (0, 90], as many as times.
        #[cfg_attr(feature = "openapi", schema(min_items = 2))]
        phi_deg: Vec<f64>,
        /// Spline end conditions ([`SplineEnds`]). Default `"natural"`.
        #[serde(default)]
        ends: SplineEnds,
    },
    /// The time-optimal motion within cable, speed, acceleration and latch limits,
    /// planned on the job's dynamics (see [`crate::plan`]).
    Plan(crate::plan::PlanSpec),
    /// Speed over angle, each cell at constant acceleration or held at a cable force (the
    /// form of a planned motion, which may switch between limits abruptly).
    Phase {
        /// Angles [deg], strictly increasing, each in (0, 90]; at least two.
        #[cfg_attr(feature = "openapi", schema(min_items = 2))]
        phi_deg: Vec<f64>,
        /// Speeds at those angles [deg/s], >= 0, never zero at two angles in a row (but
        /// across a held cell).
        speed_deg: Vec<f64>,
        /// Per cell (one fewer than the angles): the cable force [N] the cell is held at,
        /// its motion the equation of motion's under that force from the cell's first
        /// speed (its last speed must agree to 1e-6); `null` for constant acceleration.
        /// Default: every cell at constant acceleration.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        force_n: Option<Vec<Option<f64>>>,
    },
}

impl MotionSpec {
    /// The motion of a predesigned (not planned) motion spec; errors under `path`.
    pub fn build(&self, path: &str) -> Result<Motion, JobError> {
        let under = |e: meshdeploy_model::ModelError, variant: &str| {
            JobError::from(e.under(&format!("{path}.{variant}")))
        };
        match self {
            MotionSpec::ThreeStage {
                duration,
                start_deg,
                end_deg,
                ramp_fraction,
            } => ThreeStage::new(*duration, *start_deg, *end_deg, *ramp_fraction)
                .map(Motion::ThreeStage)
                .map_err(|e| under(e, "three_stage")),
            MotionSpec::Table { t, phi_deg, ends } => {
                let (start, end) = ends.each();
                Spline::new(
                    t.clone(),
                    phi_deg.clone(),
                    start.condition(),
                    end.condition(),
                )
                .map(Motion::Spline)
                .map_err(|e| under(e, "table"))
            }
            // Held cells need the dynamics ([`Self::build_on`]); until then they stand at
            // constant acceleration, for the table's angles and its checks.
            MotionSpec::Phase {
                phi_deg,
                speed_deg,
                force_n,
            } => PhaseTable::checked(phi_deg, speed_deg, force_n.as_deref())
                .map(Motion::Phase)
                .map_err(|e| under(e, "phase")),
            MotionSpec::Plan(_) => Err(JobError {
                path: path.to_string(),
                message: "must be a predesigned motion (three_stage, table or phase), not a plan"
                    .into(),
            }),
        }
    }
}

impl MotionSpec {
    /// The motion on the job's dynamics: a `phase` motion's held cells integrated on
    /// them, any other motion as [`Self::build`] gives it.
    pub fn build_on(&self, path: &str, dynamics: &Arc<Dynamics>) -> Result<Motion, JobError> {
        match self {
            MotionSpec::Phase {
                phi_deg,
                speed_deg,
                force_n: Some(force_n),
            } => PhaseTable::with_forces(phi_deg, speed_deg, force_n, Arc::clone(dynamics))
                .map(Motion::Phase)
                .map_err(|e| JobError::from(e.under(&format!("{path}.phase")))),
            other => other.build(path),
        }
    }

    /// Whether the motion holds cells at a force (and so needs [`Self::build_on`]).
    pub fn holds_forces(&self) -> bool {
        matches!(self, MotionSpec::Phase { force_n: Some(f), .. } if f.iter().any(Option::is_some))
    }
}

fn default_diagonals() -> u32 {
    1
}

/// The drive (`drive`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct DriveSpec {
    /// Number of diagonals k the motor cable shortens at once, >= 1. Default 1 (Eq. 31).
    #[cfg_attr(feature = "openapi", schema(minimum = 1))]
    #[serde(default = "default_diagonals")]
    pub diagonals: u32,
    /// Least cable tension counted as feasible [N], from 0 to 1e12. Default 0.
    #[cfg_attr(feature = "openapi", schema(minimum = 0, maximum = 1e12))]
    #[serde(default)]
    pub min_tension: f64,
}

impl Default for DriveSpec {
    fn default() -> Self {
        Self {
            diagonals: 1,
            min_tension: 0.0,
        }
    }
}

fn default_samples() -> usize {
    1001
}

/// One analysis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    /// Optional label, echoed in results; not part of the parameter hash.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The ring truss.
    pub truss: TrussParams,
    /// Kinetic-energy model. Default `"rigid_rod"`.
    #[serde(default)]
    pub kinetic_model: KineticModel,
    /// Gravity vector in the truss frame [m/s^2]. Default `[0, 0, 0]`; the paper's ground
    /// test is `[0, -9.8, 0]`. Each component from -1e3 to 1e3.
    #[cfg_attr(feature = "openapi", schema(min_items = 3, max_items = 3))]
    #[serde(default)]
    pub gravity: [f64; 3],
    /// Elastic energy of the net. Default none.
    #[serde(default)]
    pub elastic: ElasticSpec,
    /// Hinge damping. Default none.
    #[serde(default)]
    pub damping: DampingSpec,
    /// The predesigned motion.
    pub motion: MotionSpec,
    /// The drive.
    #[serde(default)]
    pub drive: DriveSpec,
    /// Number of output times, from 2 to 10,000,000. Default 1001.
    #[cfg_attr(feature = "openapi", schema(minimum = 2, maximum = 10_000_000))]
    #[serde(default = "default_samples")]
    pub samples: usize,
    /// Where the samples go: `"time"` (evenly in time, default), `"angle"` (evenly in
    /// angle) or `"adaptive"` (dense where the force or the speed changes fast).
    #[serde(default, skip_serializing_if = "crate::sampling::Sampling::is_default")]
    pub sampling: crate::sampling::Sampling,
    /// Also compute the actual motion under a cable that cannot push. Default false.
    #[serde(default)]
    pub actual_motion: bool,
}

/// Largest number of output samples a job may ask for.
pub const MAX_SAMPLES: usize = 10_000_000;

/// Largest magnitude of a gravity component [m/s^2]: a hundred times the Earth's.
pub const MAX_GRAVITY: f64 = 1e3;

/// Largest hinge damping coefficient [N m s/rad].
pub const MAX_HINGE_DAMPING: f64 = 1e9;

/// Largest magnitude of a force a job names [N] (a tension, a force limit).
pub const MAX_FORCE: f64 = 1e12;

/// Parses and validates a JSON job. Type errors and unknown fields name their JSON path.
pub fn parse_job(json: &str) -> Result<JobSpec, JobError> {
    let spec = JobSpec::from_json(json)?;
    spec.validate()?;
    Ok(spec)
}

/// The identifier `s` starts with.
fn leading_word(s: &str) -> &str {
    let end = s
        .find(|c: char| !(c.is_alphanumeric() || c == '_'))
        .unwrap_or(s.len());
    &s[..end]
}

/// A parser's message in the job's own terms: the Rust types serde names (`expected struct
/// TrussParams`, `expected u32`) said as JSON values.
pub fn plain_words(message: &str) -> String {
    const TYPES: [(&str, &str); 14] = [
        ("f64", "a number"),
        ("f32", "a number"),
        ("usize", "a whole number >= 0"),
        ("u64", "a whole number >= 0"),
        ("u32", "a whole number >= 0"),
        ("u16", "a whole number >= 0"),
        ("u8", "a whole number >= 0"),
        ("isize", "a whole number"),
        ("i64", "a whole number"),
        ("i32", "a whole number"),
        ("i16", "a whole number"),
        ("i8", "a whole number"),
        ("bool", "true or false"),
        ("char", "a one-character string"),
    ];
    let mut out = String::with_capacity(message.len());
    let mut rest = message;
    while let Some(i) = rest.find("expected ") {
        out.push_str(&rest[..i + "expected ".len()]);
        rest = &rest[i + "expected ".len()..];
        for (prefix, said) in [
            ("struct ", "an object"),
            ("tuple struct ", "an array"),
            ("unit struct ", "null"),
            ("enum ", "one of the documented forms"),
        ] {
            if let Some(tail) = rest.strip_prefix(prefix) {
                let name = leading_word(tail);
                out.push_str(said);
                rest = &tail[name.len()..];
                break;
            }
        }
        if let Some((ty, said)) = TYPES.iter().find(|(ty, _)| leading_word(rest) == *ty) {
            out.push_str(said);
            rest = &rest[ty.len()..];
        }
    }
    out.push_str(rest);
    out
}

fn err(path: impl Into<String>, message: impl Into<String>) -> JobError {
    JobError {
        path: path.into(),
        message: message.into(),
    }
}

impl JobSpec {
    /// Parses a JSON job without checking its values. Type errors and unknown fields name
    /// their JSON path (empty for an error of the document as a whole, such as bad syntax).
    pub fn from_json(json: &str) -> Result<JobSpec, JobError> {
        let de = &mut serde_json::Deserializer::from_str(json);
        serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            JobError {
                path: if path == "." { String::new() } else { path },
                message: plain_words(&e.into_inner().to_string()),
            }
        })
    }

    /// Checks every value; the error names the field by its JSON path. A cable net is
    /// checked by preparing it (generating a generated one) and dropping it: to run the job
    /// as well, [`crate::PreparedJob::new`] checks and keeps it.
    pub fn validate(&self) -> Result<(), JobError> {
        let motion = self.validate_except_net()?;
        if let ElasticSpec::CableNet(net) = &self.elastic {
            super::net::prepare(net, &self.truss, &motion)?;
        }
        Ok(())
    }

    /// Every check but the cable net's; returns the job's motion.
    pub(crate) fn validate_except_net(&self) -> Result<Motion, JobError> {
        self.truss
            .validate()
            .map_err(|e| JobError::from(e.under("truss")))?;
        for (i, g) in self.gravity.iter().enumerate() {
            if !(-MAX_GRAVITY..=MAX_GRAVITY).contains(g) {
                return Err(err(
                    format!("gravity[{i}]"),
                    format!(
                        "must be an acceleration from -{MAX_GRAVITY} to {MAX_GRAVITY} m/s^2, got {g:?}"
                    ),
                ));
            }
        }
        let xi = self.damping.xi_si();
        if !(0.0..=MAX_HINGE_DAMPING).contains(&xi) {
            return Err(err(
                "damping.hinge",
                format!(
                    "must be a coefficient from 0 to {MAX_HINGE_DAMPING} N*m*s/rad, got {xi:?} \
                     N*m*s/rad"
                ),
            ));
        }
        let diagonals = self.truss.bays;
        if self.drive.diagonals == 0 || self.drive.diagonals as usize > diagonals {
            return Err(err(
                "drive.diagonals",
                format!(
                    "must be from 1 to the truss's {diagonals} diagonals (one per bay), got {}",
                    self.drive.diagonals
                ),
            ));
        }
        if !(0.0..=MAX_FORCE).contains(&self.drive.min_tension) {
            return Err(err(
                "drive.min_tension",
                format!(
                    "must be a force from 0 to {MAX_FORCE} N, got {}",
                    self.drive.min_tension
                ),
            ));
        }
        if self.samples < 2 || self.samples > MAX_SAMPLES {
            return Err(err(
                "samples",
                format!("must be between 2 and {MAX_SAMPLES}, got {}", self.samples),
            ));
        }
        // Motion and elastic curve validate as they are built.
        let motion = self.build_motion()?;
        if let Some(ElasticCurve::Table(t)) = self.simple_elastic_curve()? {
            let (lo, hi) = motion.angle_range();
            let a = t.angles();
            let tol = 1e-9;
            if a[0] > lo + tol || a[a.len() - 1] < hi - tol {
                return Err(err(
                    "elastic.table.phi",
                    format!(
                        "covers [{:.6}, {:.6}] rad but the motion spans [{lo:.6}, {hi:.6}] rad",
                        a[0],
                        a[a.len() - 1]
                    ),
                ));
            }
        }
        Ok(motion)
    }

    /// The motion of the job (errors under `motion`).
    pub fn build_motion(&self) -> Result<Motion, JobError> {
        match &self.motion {
            MotionSpec::Plan(plan) => plan.placeholder(&self.drive),
            other => other.build("motion"),
        }
    }

    /// The elastic curve of the job when it needs no net solve (`None` for a net).
    pub fn simple_elastic_curve(&self) -> Result<Option<ElasticCurve>, JobError> {
        let c = match &self.elastic {
            ElasticSpec::None {} => Ok(ElasticCurve::None),
            ElasticSpec::Polynomial {
                coefficients,
                onset,
            } => OnsetPolynomial::new(coefficients.clone(), *onset)
                .map(ElasticCurve::Polynomial)
                .map_err(|e| e.under("elastic.polynomial")),
            ElasticSpec::Table {
                phi,
                energy,
                derivative,
            } => HermiteCurve::new(phi.clone(), energy.clone(), derivative.clone())
                .map(ElasticCurve::Table)
                .map_err(|e| e.under("elastic.table")),
            ElasticSpec::CableNet(_) => return Ok(None),
        };
        c.map(Some).map_err(JobError::from)
    }

    /// Inlines a cable net given by `file` (relative to `base_dir`, normally the job
    /// file's folder). The command line calls this; the service does not, and the engine
    /// rejects a job whose file reference is unresolved.
    pub fn resolve_files(&mut self, base_dir: &std::path::Path) -> Result<(), JobError> {
        if let ElasticSpec::CableNet(net) = &mut self.elastic {
            super::net::resolve_file(net, base_dir)?;
        }
        Ok(())
    }

    /// The canonical form used for the parameter hash: the label dropped, defaults filled
    /// (serde does that on parsing) and damping converted to SI.
    pub fn normalized(&self) -> JobSpec {
        let mut n = self.clone();
        n.name = None;
        n.damping = DampingSpec {
            hinge: self.damping.xi_si(),
            unit: DampingUnit::NewtonMetreSecondPerRad,
        };
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIN: &str = r#"{"truss": {"bays": 18, "batten_length": 1.6, "longeron_length": 0.8335,
        "masses": {"batten": 0.168, "longeron": 0.0875, "diagonal": 0.24, "hinge_3d": 0.36,
                   "hinge_5d": 0.48, "sleeve": 0.1}},
        "motion": {"three_stage": {"duration": 100}}}"#;

    #[test]
    fn parse_errors_speak_json_not_rust() {
        for (serde, plain) in [
            (
                "invalid type: string \"x\", expected struct TrussParams",
                "invalid type: string \"x\", expected an object",
            ),
            (
                "invalid value: integer `-1`, expected u32",
                "invalid value: integer `-1`, expected a whole number >= 0",
            ),
            (
                "invalid type: map, expected f64",
                "invalid type: map, expected a number",
            ),
            (
                "expected enum MotionSpec",
                "expected one of the documented forms",
            ),
            ("missing field `truss`", "missing field `truss`"),
        ] {
            assert_eq!(plain_words(serde), plain);
        }
        let job = MIN.replacen(r#""bays": 18"#, r#""bays": -3"#, 1);
        let e = JobSpec::from_json(&job).unwrap_err();
        assert_eq!(e.path, "truss.bays");
        assert!(e.message.contains("a whole number >= 0"), "{}", e.message);
        let e = JobSpec::from_json(r#"{"truss": "x", "motion": {}}"#).unwrap_err();
        assert!(
            e.message.contains("expected an object") && !e.message.contains("TrussParams"),
            "{}",
            e.message
        );
    }

    #[test]
    fn defaults_fill_in() {
        let j = parse_job(MIN).unwrap();
        assert_eq!(j.samples, 1001);
        assert_eq!(j.kinetic_model, KineticModel::RigidRod);
        assert_eq!(j.drive.diagonals, 1);
        assert_eq!(j.gravity, [0.0; 3]);
        match j.motion {
            MotionSpec::ThreeStage {
                start_deg,
                end_deg,
                ramp_fraction,
                ..
            } => assert_eq!((start_deg, end_deg, ramp_fraction), (1.0, 90.0, 0.2)),
            _ => unreachable!("parsed a three-stage motion"),
        }
    }

    fn table_job(ends: &str) -> String {
        MIN.replace(
            r#""motion": {"three_stage": {"duration": 100}}"#,
            &format!(
                r#""motion": {{"table": {{"t": [0, 40, 100], "phi_deg": [1, 30, 90],
                    "ends": {ends}}}}}"#
            ),
        )
    }

    #[test]
    fn each_end_of_a_table_takes_its_own_condition() {
        // The string forms stay strings (their parameter hashes do not change).
        let j = parse_job(&table_job(r#""rest""#)).unwrap();
        assert_eq!(
            serde_json::to_value(&j.motion).unwrap()["table"]["ends"],
            "rest"
        );
        let j = parse_job(&table_job(
            r#"{"start": "rest", "end": {"speed_deg": 0.5}}"#,
        ))
        .unwrap();
        let m = j.build_motion().unwrap();
        assert!(m.eval(0.0).phi_dot.abs() < 1e-15);
        assert!((m.eval(100.0).phi_dot - 0.5f64.to_radians()).abs() < 1e-14);
        let back = serde_json::to_string(&j.motion).unwrap();
        assert!(
            back.contains(r#""ends":{"end":{"speed_deg":0.5},"start":"rest"}"#),
            "{back}"
        );
        let j = parse_job(&table_job(r#"{"start": "rest", "end": "free"}"#)).unwrap();
        let m = j.build_motion().unwrap();
        assert!(m.eval(100.0).phi_ddot.abs() < 1e-12);
        for bad in [
            r#""stopped""#,
            r#"{"start": "rest"}"#,
            r#"{"start": "rest", "end": 3}"#,
        ] {
            let e = parse_job(&table_job(bad)).unwrap_err();
            assert_eq!(e.path, "motion.table.ends", "{bad}");
            assert!(
                e.message.contains("\"natural\", \"rest\""),
                "{bad}: {}",
                e.message
            );
        }
    }

    #[test]
    fn paper_damping_unit_converts_to_si() {
        let d = DampingSpec {
            hinge: 1.0,
            unit: DampingUnit::NewtonMetrePerDegPerSecond,
        };
        assert!((d.xi_si() - 57.295_779_513_082_32).abs() < 1e-12);
    }
}
