//! A planned motion (`"motion": {"plan": {...}}`): the job's motion is the time-optimal
//! one within the given limits ([`meshdeploy_model::plan`]), evaluated afterwards like any
//! other motion; the summary gains `plan` with the corridor, the least latch speed and the
//! verdict.
//!
//! Infeasible limits are an answer, not an error: the job succeeds with
//! `summary.plan.feasible = false`, the reason, the corridor up to where it closes and the
//! least latch speed, and an empty series (no half-planned motion).

use std::sync::Arc as Shared;

use serde::{Deserialize, Serialize};

use crate::JobError;
use crate::spec::{DriveSpec, MotionSpec};
use meshdeploy_model::ModelError;
use meshdeploy_model::dynamics::Dynamics;
use meshdeploy_model::motion::{Motion, PhaseTable};
use meshdeploy_model::plan::{
    Active, Closest, ExactMotion, Grid, Limits, Planned, TimeOptimal, exact_motion, plan_closest,
    plan_min_time,
};

fn default_start_deg() -> f64 {
    1.0
}
fn default_end_deg() -> f64 {
    90.0
}

/// Grid points of a plan when the job gives none: 2001 (cells of 0.0445 deg over 1-90 deg).
pub const DEFAULT_GRID: usize = 2001;

/// Most grid points a plan may ask for.
pub const MAX_GRID: usize = 1_000_000;

/// What the plan optimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// The fastest motion that meets every limit (default).
    #[default]
    MinTime,
    /// The motion that meets every limit closest to `reference` in speed over angle
    /// (least squares of `phidot(phi) - phidot_ref(phi)`), no longer than the reference
    /// with `keep_duration`.
    Closest,
}

/// The limits of a planned motion (`motion.plan.limits`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct PlanLimits {
    /// Cable capacity [N], above `min_force`. Required.
    pub max_force: f64,
    /// Least cable force [N]. Default `drive.min_tension`; negative only for a drive that
    /// can brake (a cable cannot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_force: Option<f64>,
    /// Greatest speed at the latch [deg/s], >= 0. Default: no latch limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latch_speed_deg: Option<f64>,
    /// Greatest speed [deg/s], > 0. Default: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_speed_deg: Option<f64>,
    /// Greatest |phiddot| [deg/s^2], > 0. Default: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_accel_deg: Option<f64>,
    /// Greatest cable reel-in speed `k |dL_d/dphi| phidot` [m/s], > 0. Default: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_cable_speed: Option<f64>,
    /// Share of the force range `max_force - min_force` kept free at both ends when
    /// planning, in [0, 0.5): headroom against scatter in damping and net stiffness.
    /// Default 0.
    #[cfg_attr(feature = "openapi", schema(minimum = 0, exclusive_maximum = 0.5))]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub margin: Option<f64>,
}

/// A planned motion (`motion.plan`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct PlanSpec {
    /// Start angle [deg], where the truss is at rest, in (0, end_deg). Default 1.
    #[serde(default = "default_start_deg")]
    pub start_deg: f64,
    /// Latch angle [deg], in (start_deg, 90]. Default 90.
    #[serde(default = "default_end_deg")]
    pub end_deg: f64,
    /// Default `"min_time"`.
    #[serde(default)]
    pub objective: Objective,
    /// The ideal motion to stay near (`closest` only): a `three_stage`, `table` or `phase`
    /// motion covering the plan's angles.
    #[cfg_attr(feature = "openapi", schema(no_recursion))]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<Box<MotionSpec>>,
    /// No longer than the reference (`closest` only). Default true.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep_duration: Option<bool>,
    pub limits: PlanLimits,
    /// Grid points, uniform in angle, in [3, 1,000,000]. Default 2001.
    #[cfg_attr(feature = "openapi", schema(minimum = 3, maximum = 1_000_000))]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid: Option<usize>,
}

fn err(path: &str, e: ModelError) -> JobError {
    JobError::from(e.under(path))
}

const PATH: &str = "motion.plan";

impl PlanSpec {
    /// The planner's limits in SI, the margin applied. `drive` gives the default least
    /// force.
    pub fn limits(&self, drive: &DriveSpec) -> Result<Limits, JobError> {
        let l = &self.limits;
        let rad = |v: Option<f64>| v.map(f64::to_radians);
        let mut limits = Limits {
            max_force: l.max_force,
            min_force: l.min_force.unwrap_or(drive.min_tension),
            latch_speed: rad(l.latch_speed_deg),
            max_speed: rad(l.max_speed_deg),
            max_accel: rad(l.max_accel_deg),
            max_cable_speed: l.max_cable_speed,
        };
        limits
            .validate()
            .map_err(|e| err(&format!("{PATH}.limits"), e))?;
        let margin = l.margin.unwrap_or(0.0);
        if !(0.0..0.5).contains(&margin) {
            return Err(err(
                &format!("{PATH}.limits"),
                ModelError::new("margin", format!("must be in [0, 0.5), got {margin}")),
            ));
        }
        let span = limits.max_force - limits.min_force;
        limits.max_force -= margin * span;
        limits.min_force += margin * span;
        Ok(limits)
    }

    /// The reference motion of a `closest` plan (`None` for `min_time`), checked to cover
    /// the plan's angles.
    pub fn reference(&self) -> Result<Option<Motion>, JobError> {
        let only = |field: &str| {
            err(
                PATH,
                ModelError::new(field, "is only for the objective \"closest\""),
            )
        };
        match self.objective {
            Objective::MinTime => {
                if self.reference.is_some() {
                    return Err(only("reference"));
                }
                if self.keep_duration.is_some() {
                    return Err(only("keep_duration"));
                }
                Ok(None)
            }
            Objective::Closest => {
                let Some(reference) = &self.reference else {
                    return Err(err(
                        PATH,
                        ModelError::new("reference", "is required for the objective \"closest\""),
                    ));
                };
                let path = format!("{PATH}.reference");
                let motion = reference.build(&path)?;
                let (lo, hi) = motion.angle_range();
                let (s, e) = (self.start_deg.to_radians(), self.end_deg.to_radians());
                if lo > s + 1e-9 || hi < e - 1e-9 {
                    return Err(JobError {
                        path,
                        message: format!(
                            "spans {:.6} to {:.6} deg but the plan runs from {} to {} deg",
                            lo.to_degrees(),
                            hi.to_degrees(),
                            self.start_deg,
                            self.end_deg
                        ),
                    });
                }
                Ok(Some(motion))
            }
        }
    }

    /// The plan's grid.
    pub fn grid(&self) -> Result<Grid, JobError> {
        let points = self.grid.unwrap_or(DEFAULT_GRID);
        if !(3..=MAX_GRID).contains(&points) {
            return Err(err(
                PATH,
                ModelError::new(
                    "grid",
                    format!("must be between 3 and {MAX_GRID} points, got {points}"),
                ),
            ));
        }
        Ok(Grid {
            phi_start: self.start_deg.to_radians(),
            phi_end: self.end_deg.to_radians(),
            cells: points - 1,
        })
    }

    /// Checks every field and returns a motion that stands for the plan until it is
    /// planned: over the plan's angles (all that validation and a net's preparation ask of
    /// the motion), at a constant speed of 1 deg/s.
    pub fn placeholder(&self, drive: &DriveSpec) -> Result<Motion, JobError> {
        let (s, e) = (self.start_deg, self.end_deg);
        if !s.is_finite() || s <= 0.0 {
            return Err(err(
                PATH,
                ModelError::new(
                    "start_deg",
                    format!("must be > 0 deg (the driving force is singular at 0), got {s}"),
                ),
            ));
        }
        if !e.is_finite() || e > 90.0 || e <= s {
            return Err(err(
                PATH,
                ModelError::new(
                    "end_deg",
                    format!("must be in (start_deg, 90] = ({s}, 90] deg, got {e}"),
                ),
            ));
        }
        self.limits(drive)?;
        self.grid()?;
        self.reference()?;
        PhaseTable::new(&[s, e], &[1.0, 1.0])
            .map(Motion::Phase)
            .map_err(|e| err(PATH, e))
    }
}

/// A force at an angle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ForceAt {
    /// [N].
    pub value: f64,
    /// [deg].
    pub phi_deg: f64,
}

/// The smallest distance of the planned force from its bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ForceMargin {
    /// [N], to the nearer of `min_force` and `max_force` (the unmargined limits).
    pub value: f64,
    /// The same as a share of `max_force - min_force`.
    pub fraction: f64,
    /// [deg].
    pub phi_deg: f64,
}

/// An angle interval and the limit that decides the motion on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "openapi", schema(as = PlanArc))]
pub struct Arc {
    /// [deg].
    pub from_deg: f64,
    /// [deg].
    pub to_deg: f64,
    /// The limit's field name (`max_force`, `min_force`, `max_accel_deg`, `max_decel`,
    /// `max_speed_deg`, `max_cable_speed`), `none` where the motion switches.
    pub limit: String,
}

/// The corridor per grid angle: the least and greatest speed from which a motion within
/// every limit still reaches the latch (`null` where there is none).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CorridorSummary {
    pub phi_deg: Vec<f64>,
    pub speed_min_deg: Vec<Option<f64>>,
    pub speed_max_deg: Vec<Option<f64>>,
}

/// A motion as a table in time (`{"t": [...], "phi_deg": [...]}`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TimeTable {
    /// [s].
    pub t: Vec<f64>,
    /// [deg].
    pub phi_deg: Vec<f64>,
}

/// `summary.plan`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PlanSummary {
    /// A motion meets every limit.
    pub feasible: bool,
    /// Why none does (with the limit and the figures that decide it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Where the corridor closes [deg].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closes_at_deg: Option<f64>,
    /// Infimum of the latch speed over motions within every other limit [deg/s]; `null`
    /// when no motion reaches the latch.
    pub least_latch_speed_deg: Option<f64>,
    /// Duration of the planned motion [s].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<f64>,
    /// RMS difference of the planned speed from the reference's over the angle [deg/s]
    /// (`closest`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_distance_deg: Option<f64>,
    /// Duration of the reference [s] (`closest`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_duration: Option<f64>,
    /// Speed of the planned motion at the latch [deg/s].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latch_speed_deg: Option<f64>,
    /// Largest planned force at a grid node.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peak_force: Option<ForceAt>,
    /// Smallest distance of the planned force from the limits at a grid node.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub least_force_margin: Option<ForceMargin>,
    /// The deciding limit over each angle interval.
    pub arcs: Vec<Arc>,
    /// Angles where the deciding limit changes [deg].
    pub switching_deg: Vec<f64>,
    /// The force-limited arcs are integrated along their limit (`true`), or the grid's
    /// cells at constant acceleration stand for them because integrating failed (`false`,
    /// with a warning); absent for an infeasible plan.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exact_arcs: Option<bool>,
    /// Grid points: the job's `grid`, and the geometric division of the first and last
    /// cell (see [`meshdeploy_model::plan::Grid`]).
    pub grid: usize,
    pub corridor: CorridorSummary,
    /// The planned motion as a `phase` motion, ready to paste into a job.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<MotionSpec>,
    /// The planned motion as a table in time, for other tools.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub table: Option<TimeTable>,
}

/// A plan: its summary, and its motion when it is feasible.
#[derive(Debug, Clone)]
pub struct PlanOutcome {
    pub summary: PlanSummary,
    pub motion: Option<Motion>,
    /// What the job's warnings gain.
    pub warnings: Vec<String>,
}

/// Plans the job's motion on its dynamics.
pub fn plan(
    dynamics: &Dynamics,
    spec: &PlanSpec,
    drive: &DriveSpec,
) -> Result<PlanOutcome, JobError> {
    let limits = spec.limits(drive)?;
    let grid = spec.grid()?;
    let reference = spec.reference()?;
    let speed = |phi: f64| reference.as_ref().map_or(0.0, |r| reference_speed(r, phi));
    let planned = match &reference {
        None => plan_min_time(dynamics, &limits, &grid),
        Some(r) => {
            let keep = spec.keep_duration.unwrap_or(true);
            let target = Closest {
                reference: &speed,
                max_duration: keep.then(|| r.t_end() - r.t_start()),
            };
            plan_closest(dynamics, &limits, &grid, &target)
        }
    }
    .map_err(|e| err(PATH, e))?;
    let unmargined = Limits {
        max_force: spec.limits.max_force,
        min_force: spec.limits.min_force.unwrap_or(drive.min_tension),
        ..limits
    };
    let shared = Shared::new(dynamics.clone());
    let exact = planned
        .outcome
        .as_ref()
        .ok()
        .map(|m| exact_motion(&shared, &limits, m).map_err(|e| e.under(PATH)));
    let mut outcome = summarize(&planned, exact, &unmargined, spec);
    if let Some(r) = &reference {
        outcome.summary.reference_duration = Some(r.t_end() - r.t_start());
        if let Ok(m) = &planned.outcome {
            outcome.summary.reference_distance_deg = Some(rms_difference(m, &speed).to_degrees());
        }
    }
    Ok(outcome)
}

/// The speed of a reference motion where it first reaches `phi` [rad/s] (0 if never).
fn reference_speed(reference: &Motion, phi: f64) -> f64 {
    crate::net::time_at(reference, phi, 1001).map_or(0.0, |t| reference.eval(t).phi_dot)
}

impl PlanSpec {
    /// The reference's speed at each of the angles `phi_deg` [deg/s], for a `closest`
    /// plan (to draw it beside the plan).
    pub fn reference_speeds_deg(&self, phi_deg: &[f64]) -> Result<Option<Vec<f64>>, JobError> {
        Ok(self.reference()?.map(|r| {
            phi_deg
                .iter()
                .map(|p| reference_speed(&r, p.to_radians()).to_degrees())
                .collect()
        }))
    }
}

/// RMS difference of a planned motion's speed from `reference` over the angle
/// (trapezoidal) [rad/s].
fn rms_difference(m: &TimeOptimal, reference: &dyn Fn(f64) -> f64) -> f64 {
    let d: Vec<f64> = m
        .phi
        .iter()
        .zip(&m.speed)
        .map(|(&p, &v)| (v - reference(p)).powi(2))
        .collect();
    let sum: f64 = (1..d.len())
        .map(|i| 0.5 * (m.phi[i] - m.phi[i - 1]) * (d[i] + d[i - 1]))
        .sum();
    (sum / (m.phi[m.phi.len() - 1] - m.phi[0])).sqrt()
}

fn summarize(
    planned: &Planned,
    exact: Option<Result<ExactMotion, ModelError>>,
    limits: &Limits,
    spec: &PlanSpec,
) -> PlanOutcome {
    let corridor = &planned.corridor;
    let bounds: Vec<Option<(f64, f64)>> = (0..corridor.phi.len())
        .map(|i| corridor.speed_bounds(i))
        .collect();
    let corridor_summary = CorridorSummary {
        phi_deg: grid_degrees(spec, &corridor.phi),
        speed_min_deg: bounds.iter().map(|b| b.map(|b| b.0.to_degrees())).collect(),
        speed_max_deg: bounds.iter().map(|b| b.map(|b| b.1.to_degrees())).collect(),
    };
    let mut summary = PlanSummary {
        feasible: false,
        reason: None,
        closes_at_deg: None,
        least_latch_speed_deg: planned.least_latch_speed.map(f64::to_degrees),
        duration: None,
        reference_distance_deg: None,
        reference_duration: None,
        latch_speed_deg: None,
        peak_force: None,
        least_force_margin: None,
        arcs: Vec::new(),
        switching_deg: Vec::new(),
        exact_arcs: None,
        grid: corridor.phi.len(),
        corridor: corridor_summary,
        motion: None,
        table: None,
    };
    let mut warnings = Vec::new();
    let motion = match (&planned.outcome, exact) {
        (Err(why), _) => {
            summary.reason = Some(why.reason.clone());
            summary.closes_at_deg = Some(why.phi.to_degrees());
            None
        }
        (Ok(m), Some(Ok(exact))) => {
            describe(&mut summary, m, limits);
            describe_exact(&mut summary, &exact, m, spec);
            Some(Motion::Phase(exact.table))
        }
        (Ok(m), failed) => {
            if let Some(Err(e)) = failed {
                warnings.push(format!(
                    "the plan's force-limited arcs could not be integrated ({e}); its grid \
                     cells at constant acceleration stand for them, so the force meets its \
                     limits at the grid's angles only"
                ));
            }
            describe(&mut summary, m, limits);
            describe_grid(&mut summary, m, grid_degrees(spec, &m.phi));
            Some(Motion::Phase(PhaseTable::from_radians(
                m.phi.clone(),
                m.speed.clone(),
            )))
        }
    };
    PlanOutcome {
        summary,
        motion,
        warnings,
    }
}

/// The grid's angles [deg], with the ends the job's own numbers (an exported motion
/// then ends at exactly `end_deg`).
fn grid_degrees(spec: &PlanSpec, phi: &[f64]) -> Vec<f64> {
    let mut deg: Vec<f64> = phi.iter().map(|p| p.to_degrees()).collect();
    let last = deg.len() - 1;
    deg[0] = spec.start_deg;
    deg[last] = spec.end_deg;
    deg
}

/// The feasible plan's figures at the grid's nodes.
fn describe(summary: &mut PlanSummary, m: &TimeOptimal, limits: &Limits) {
    summary.feasible = true;
    let deg = |i: usize| m.phi[i].to_degrees();
    let peak = (0..m.force.len())
        .max_by(|&a, &b| m.force[a].total_cmp(&m.force[b]))
        .unwrap_or(0);
    summary.peak_force = Some(ForceAt {
        value: m.force[peak],
        phi_deg: deg(peak),
    });
    let span = limits.max_force - limits.min_force;
    let margin = |f: f64| (limits.max_force - f).min(f - limits.min_force);
    let tight = (0..m.force.len())
        .min_by(|&a, &b| margin(m.force[a]).total_cmp(&margin(m.force[b])))
        .unwrap_or(0);
    summary.least_force_margin = Some(ForceMargin {
        value: margin(m.force[tight]),
        fraction: margin(m.force[tight]) / span,
        phi_deg: deg(tight),
    });
}

/// The arcs as the summary lists them, and the angles between them.
fn arcs_of(summary: &mut PlanSummary, arcs: &[(f64, f64, Active)]) {
    summary.switching_deg = arcs.iter().skip(1).map(|a| a.0.to_degrees()).collect();
    summary.arcs = arcs
        .iter()
        .map(|&(from, to, limit)| Arc {
            from_deg: from.to_degrees(),
            to_deg: to.to_degrees(),
            limit: limit.name().to_string(),
        })
        .collect();
}

/// The motion with its force-limited arcs integrated: its duration, latch speed, arcs,
/// and both exported forms (the table in time at the grid's angles).
fn describe_exact(
    summary: &mut PlanSummary,
    exact: &ExactMotion,
    grid: &TimeOptimal,
    spec: &PlanSpec,
) {
    let table = &exact.table;
    summary.exact_arcs = Some(true);
    summary.duration = Some(table.times()[table.times().len() - 1]);
    summary.latch_speed_deg = table.speeds().last().map(|v| v.to_degrees());
    arcs_of(summary, &exact.arcs());
    let mut phi_deg: Vec<f64> = table.angles().iter().map(|p| p.to_degrees()).collect();
    let last = phi_deg.len() - 1;
    (phi_deg[0], phi_deg[last]) = (spec.start_deg, spec.end_deg);
    summary.motion = Some(MotionSpec::Phase {
        phi_deg,
        speed_deg: table.speeds().iter().map(|v| v.to_degrees()).collect(),
        force_n: table.forces().map(<[Option<f64>]>::to_vec),
    });
    summary.table = Some(TimeTable {
        t: table.times_at(&grid.phi),
        phi_deg: grid_degrees(spec, &grid.phi),
    });
}

/// The grid's motion as the plan's: its duration, latch speed, arcs and exported forms.
fn describe_grid(summary: &mut PlanSummary, m: &TimeOptimal, deg: Vec<f64>) {
    summary.exact_arcs = Some(false);
    summary.duration = Some(m.duration());
    summary.latch_speed_deg = m.speed.last().map(|v| v.to_degrees());
    arcs_of(summary, &m.arcs());
    summary.motion = Some(MotionSpec::Phase {
        phi_deg: deg.clone(),
        speed_deg: m.speed.iter().map(|v| v.to_degrees()).collect(),
        force_n: None,
    });
    summary.table = Some(TimeTable {
        t: m.time.clone(),
        phi_deg: deg,
    });
}
