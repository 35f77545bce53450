//! One analysis: the inverse dynamics of the predesigned motion on an even time grid.
//!
//! At each output time the motion gives `(phi, phidot, phiddot)` and Eq. 30 the moment
//! `Q_phi` and the cable force. The cumulative drive work `int Q_phi phidot dt` and the
//! dissipated energy `int 4 n xi phidot^2 dt` are integrated independently of the energies
//! (three-point Gauss-Legendre on every interval, split where the motion or the elastic
//! curve is not smooth), so that `drive_work = dT + dE_c + dE_g + dissipated` is a real
//! check of the model, reported as the energy-balance residual. A step of `E_c` (a
//! polynomial not zero at its onset) is work the drive must deliver as an impulse; it is
//! added to `drive_work` where the motion crosses it, and a warning says so.

use std::sync::Arc;

use nalgebra::Vector3;

use crate::net::PreparedNet;
use crate::output::{
    ActualSummary, Column, Energies, Evaluation, Extremum, Feasibility, Interval, RunOutput,
    Series, Summary,
};
use crate::spec::{JobSpec, KineticModel, MotionSpec};
use crate::{EngineError, JobError, MODEL_VERSION, Phase, RunContext};
use meshdeploy_model::actual;
use meshdeploy_model::dynamics::Dynamics;
use meshdeploy_model::elastic::ElasticCurve;
use meshdeploy_model::gravity::Gravity;
use meshdeploy_model::inertia::{Inertia, Kinetics};
use meshdeploy_model::motion::Motion;
use meshdeploy_model::ode::{OdeError, Tolerances};
use meshdeploy_model::truss::Truss;

/// The names of the predesigned series, in output order.
pub const SERIES: [&str; 14] = [
    "t",
    "phi",
    "phi_dot",
    "phi_ddot",
    "kinetic_energy",
    "elastic_energy",
    "gravity_energy",
    "dissipated_energy",
    "drive_work",
    "generalized_moment",
    "driving_force",
    "cable_payout",
    "cable_speed",
    "feasible",
];

/// Builds the dynamics model of a job with a given elastic curve.
pub fn dynamics(job: &JobSpec, elastic: ElasticCurve) -> Result<Dynamics, JobError> {
    let truss = Truss::new(job.truss.clone()).map_err(|e| JobError::from(e.under("truss")))?;
    let kinetics = match job.kinetic_model {
        KineticModel::RigidRod => Kinetics::RigidRod,
        KineticModel::LumpedMass => Kinetics::LumpedMass,
    };
    Ok(Dynamics {
        inertia: Inertia::new(&truss, kinetics),
        gravity: Gravity::new(&truss, Vector3::from(job.gravity)),
        truss,
        elastic,
        xi: job.damping.xi_si(),
        diagonals: f64::from(job.drive.diagonals),
    })
}

/// Checks and runs a job: [`crate::PreparedJob::new`] then [`crate::PreparedJob::run`],
/// without copying the spec.
pub fn run(job: &JobSpec, ctx: &RunContext) -> Result<RunOutput, EngineError> {
    let motion = job.validate_except_net()?;
    let net = crate::prepared::prepare_net(job, &motion)?;
    run_prepared(job, &motion, net.as_ref(), ctx)
}

/// Runs a checked job with its motion and prepared net.
pub(crate) fn run_prepared(
    job: &JobSpec,
    motion: &Motion,
    prepared_net: Option<&PreparedNet>,
    ctx: &RunContext,
) -> Result<RunOutput, EngineError> {
    let mut net = None;
    let elastic = match (job.simple_elastic_curve()?, prepared_net) {
        (Some(c), _) => c,
        (None, Some(prepared)) => {
            let n = crate::net::net_curve(prepared, motion, job.samples, ctx, 0.5)?;
            let curve = ElasticCurve::Table(n.curve.clone());
            net = Some(n);
            curve
        }
        (None, None) => {
            return Err(EngineError::Numerical(
                "this elastic model has no curve".into(),
            ));
        }
    };
    let model = dynamics(job, elastic)?;
    ctx.check()?;
    let mut warnings = Vec::new();
    for d in model.elastic.discontinuities() {
        warnings.push(format!(
            "the elastic energy jumps by {:.6e} J at phi = {:.6} rad (the polynomial is not \
             zero at its onset): the drive must deliver that work as an impulse there; it is \
             included in drive_work but not in driving_force",
            d.jump, d.phi
        ));
    }
    if let Some(n) = &net {
        warnings.extend(n.warnings.iter().cloned());
    }
    if let Some(n) = &net
        && let (Some(onset), None) = (n.summary.onset_angle, n.summary.onset_slack_below)
    {
        warnings.push(format!(
            "the net is already taut at the start angle ({:.4} deg): some of its elements \
             carry tension there, so the antenna cannot be stowed as specified",
            onset.to_degrees()
        ));
    }
    let planned;
    let mut plan_summary = None;
    let motion = match &job.motion {
        MotionSpec::Plan(spec) => {
            let outcome = crate::plan::plan(&model, spec, &job.drive)?;
            warnings.extend(outcome.warnings);
            let Some(m) = outcome.motion else {
                let out = unplanned(job, outcome.summary, net, warnings);
                finite_or_failed(&out)?;
                return Ok(out);
            };
            planned = m;
            plan_summary = Some(outcome.summary);
            if let Some(t) = net.as_mut().and_then(|n| n.tensions.as_mut()) {
                t.t = t
                    .phi
                    .iter()
                    .map(|&p| crate::net::time_at(&planned, p, job.samples))
                    .collect();
            }
            &planned
        }
        spec if spec.holds_forces() => {
            planned = spec.build_on("motion", &Arc::new(model.clone()))?;
            &planned
        }
        _ => motion,
    };
    let tolerance = force_tolerance(&job.motion);
    let series = time_series(&model, motion, job, ctx)?;
    let mut summary = summarize(job, &series, warnings);
    summary.plan = plan_summary;
    let mut net_tensions = None;
    if let Some(n) = net {
        summary.cable_net = Some(n.summary);
        net_tensions = n.tensions;
    }
    let mut series = series.into_series();
    if job.actual_motion {
        ctx.report(Phase::ActualMotion, 0.5);
        let times = series.f64("t").map(<[f64]>::to_vec).unwrap_or_default();
        let tol = Tolerances::default();
        let am =
            actual::simulate(&model, motion, &times, &tol, tolerance, ctx.cancel).map_err(|e| {
                match e {
                    OdeError::Cancelled => EngineError::Cancelled,
                    e => EngineError::Numerical(format!("actual motion: {e}")),
                }
            })?;
        summary.actual_motion = Some(actual_summary(&am, motion));
        push_actual(&mut series, &am, &model);
    }
    ctx.report(Phase::TimeSeries, 1.0);
    let out = RunOutput {
        summary,
        series,
        net_tensions,
    };
    finite_or_failed(&out)?;
    Ok(out)
}

/// Fails a run with a non-finite number anywhere in its result: the first sample of the
/// series with one (the quantity, time and angle named), else the first in the summary or
/// the net's tension histories (named by its path).
fn finite_or_failed(out: &RunOutput) -> Result<(), EngineError> {
    use crate::finite::{first_non_finite, first_non_finite_sample};
    if let Some((column, i)) = first_non_finite_sample(&out.series) {
        let at = |name: &str| out.series.f64(name).map_or(f64::NAN, |c| c[i]);
        return Err(EngineError::Numerical(format!(
            "the result is not finite: {column} = {} at t = {} s, phi = {} deg (sample {i}); \
             the job's inputs are at the edge of what the model can represent",
            at(column),
            at("t"),
            at("phi").to_degrees()
        )));
    }
    let summary = first_non_finite(&out.summary).map(|p| format!("summary.{p}"));
    let tensions = || first_non_finite(&out.net_tensions).map(|p| format!("net_tensions.{p}"));
    match summary.or_else(tensions) {
        Some(path) => Err(EngineError::Numerical(format!(
            "the result is not finite: {path}; the job's inputs are at the edge of what the \
             model can represent"
        ))),
        None => Ok(()),
    }
}

/// Share of the largest force a motion is held at [-] by which its force may fall below
/// `drive.min_tension` and still count as feasible and taut: the rounding of an arc held
/// at the least force.
const HELD_FORCE_TOLERANCE: f64 = 1e-9;

/// How far below `drive.min_tension` a motion's force may be and count as at it [N]: for
/// a planned motion or a table with held cells, [`HELD_FORCE_TOLERANCE`] of the largest
/// force it holds; zero otherwise.
fn force_tolerance(motion: &MotionSpec) -> f64 {
    let largest = match motion {
        MotionSpec::Plan(p) => p.limits.max_force.abs(),
        MotionSpec::Phase {
            force_n: Some(f), ..
        } => f.iter().flatten().fold(0.0, |m: f64, f| m.max(f.abs())),
        _ => 0.0,
    };
    HELD_FORCE_TOLERANCE * largest
}

/// The result of a plan that found no motion: the plan's summary (corridor, reason,
/// least latch speed), no evaluation, and the series' columns without rows.
fn unplanned(
    job: &JobSpec,
    plan: crate::plan::PlanSummary,
    net: Option<crate::net::NetCurve>,
    warnings: Vec<String>,
) -> RunOutput {
    let mut series = Series::new();
    for name in SERIES {
        let column = if name == "feasible" {
            Column::Bool(Vec::new())
        } else {
            Column::F64(Vec::new())
        };
        series.push(name, column);
    }
    let (cable_net, net_tensions) = match net {
        Some(n) => (Some(n.summary), n.tensions),
        None => (None, None),
    };
    RunOutput {
        summary: Summary {
            name: job.name.clone(),
            model_version: MODEL_VERSION.to_string(),
            bays: job.truss.bays,
            samples: 0,
            evaluation: None,
            actual_motion: None,
            cable_net,
            plan: Some(plan),
            warnings,
        },
        series,
        net_tensions,
    }
}

/// The predesigned series, column by column.
struct Columns {
    t: Vec<f64>,
    phi: Vec<f64>,
    phi_dot: Vec<f64>,
    phi_ddot: Vec<f64>,
    kinetic: Vec<f64>,
    elastic: Vec<f64>,
    gravity: Vec<f64>,
    dissipated: Vec<f64>,
    drive_work: Vec<f64>,
    moment: Vec<f64>,
    force: Vec<f64>,
    /// Cable reeled in since the start, `k (L_d(phi_0) - L_d(phi))` [m].
    payout: Vec<f64>,
    /// Reel-in speed `k |dL_d/dphi| phidot` [m/s].
    cable_speed: Vec<f64>,
    feasible: Vec<bool>,
}

impl Columns {
    fn into_series(self) -> Series {
        let mut s = Series::new();
        let cols = [
            self.t,
            self.phi,
            self.phi_dot,
            self.phi_ddot,
            self.kinetic,
            self.elastic,
            self.gravity,
            self.dissipated,
            self.drive_work,
            self.moment,
            self.force,
            self.payout,
            self.cable_speed,
        ];
        for (name, c) in SERIES.iter().zip(cols) {
            s.push(*name, Column::F64(c));
        }
        s.push(SERIES[13], Column::Bool(self.feasible));
        s
    }
}

/// Three-point Gauss-Legendre nodes on [0, 1] and weights.
const GAUSS: [(f64, f64); 3] = [
    (0.112_701_665_379_258_31, 5.0 / 18.0),
    (0.5, 8.0 / 18.0),
    (0.887_298_334_620_741_7, 5.0 / 18.0),
];

/// `int (drive power, dissipated power) dt` over `[a, b]`, split at `cuts` inside it.
fn integrate_powers(model: &Dynamics, motion: &Motion, a: f64, b: f64, cuts: &[f64]) -> (f64, f64) {
    let mut w = 0.0;
    let mut d = 0.0;
    let mut lo = a;
    for &hi in cuts
        .iter()
        .filter(|&&c| c > a && c < b)
        .chain(std::iter::once(&b))
    {
        let h = hi - lo;
        for (x, wt) in GAUSS {
            let s = motion.eval(lo + x * h);
            let (pw, pd) = model.powers(s.phi, s.phi_dot, s.phi_ddot);
            w += wt * h * pw;
            d += wt * h * pd;
        }
        lo = hi;
    }
    (w, d)
}

/// First time in `[a, b]` where `phi(t) = target`, given a sign change of `phi - target`.
fn crossing(motion: &Motion, a: f64, b: f64, target: f64) -> f64 {
    let (mut lo, mut hi) = (a, b);
    let below_at_lo = motion.eval(lo).phi < target;
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if (motion.eval(mid).phi < target) == below_at_lo {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

fn time_series(
    model: &Dynamics,
    motion: &Motion,
    job: &JobSpec,
    ctx: &RunContext,
) -> Result<Columns, EngineError> {
    let n = job.samples;
    // The sample times are the `t` column itself.
    let times = crate::sampling::sample_times(job.sampling, motion, model, n);
    let t0 = times[0];
    let mut c = Columns {
        t: times,
        phi: Vec::with_capacity(n),
        phi_dot: Vec::with_capacity(n),
        phi_ddot: Vec::with_capacity(n),
        kinetic: Vec::with_capacity(n),
        elastic: Vec::with_capacity(n),
        gravity: Vec::with_capacity(n),
        dissipated: Vec::with_capacity(n),
        drive_work: Vec::with_capacity(n),
        moment: Vec::with_capacity(n),
        force: Vec::with_capacity(n),
        payout: Vec::with_capacity(n),
        cable_speed: Vec::with_capacity(n),
        feasible: Vec::with_capacity(n),
    };
    let k = model.diagonals;
    let length_at_start = model.truss.diagonal_length(motion.eval(t0).phi);
    let time_cuts = motion.breakpoints();
    let angle_cuts = model.elastic.breakpoints();
    let jumps = model.elastic.discontinuities();
    // A force held at `min_tension` by a plan is there to rounding.
    let min_tension = job.drive.min_tension - force_tolerance(&job.motion);
    let (mut work, mut dissipated) = (0.0, 0.0);
    let mut cuts: Vec<f64> = Vec::new();
    let chunk = (n / 100).max(1000);
    for i in 0..n {
        let t = c.t[i];
        let s = motion.eval(t);
        if i > 0 {
            let ta = c.t[i - 1];
            let pa = c.phi[i - 1];
            cuts.clear();
            cuts.extend(time_cuts.iter().copied().filter(|&x| x > ta && x < t));
            let (lo, hi) = (pa.min(s.phi), pa.max(s.phi));
            // angle_cuts is sorted: the ones between the two angles.
            let from = angle_cuts.partition_point(|&x| x <= lo);
            for &phi_b in angle_cuts[from..].iter().take_while(|&&x| x < hi) {
                cuts.push(crossing(motion, ta, t, phi_b));
            }
            cuts.sort_by(f64::total_cmp);
            let (w, d) = integrate_powers(model, motion, ta, t, &cuts);
            work += w;
            dissipated += d;
            for j in &jumps {
                if pa <= j.phi && s.phi > j.phi {
                    work += j.jump;
                } else if pa > j.phi && s.phi <= j.phi {
                    work -= j.jump;
                }
            }
        }
        let f = model.forces(s.phi, s.phi_dot, s.phi_ddot);
        c.phi.push(s.phi);
        c.phi_dot.push(s.phi_dot);
        c.phi_ddot.push(s.phi_ddot);
        c.kinetic.push(f.kinetic_energy);
        c.elastic.push(f.elastic_energy);
        c.gravity.push(f.gravity_energy);
        c.dissipated.push(dissipated);
        c.drive_work.push(work);
        c.moment.push(f.generalized_moment);
        c.force.push(f.driving_force);
        c.payout
            .push(k * (length_at_start - model.truss.diagonal_length(s.phi)));
        c.cable_speed
            .push(-k * model.truss.diagonal_length_rate(s.phi) * s.phi_dot);
        c.feasible.push(f.driving_force >= min_tension);
        if i % chunk == chunk - 1 {
            ctx.check()?;
            ctx.report(Phase::TimeSeries, i as f64 / n as f64);
        }
    }
    Ok(c)
}

fn extremum(c: &Columns, values: &[f64], max: bool) -> Extremum {
    let mut k = 0;
    for (i, v) in values.iter().enumerate() {
        if (max && *v > values[k]) || (!max && *v < values[k]) {
            k = i;
        }
    }
    Extremum {
        value: values[k],
        t: c.t[k],
        phi: c.phi[k],
    }
}

fn summarize(job: &JobSpec, c: &Columns, warnings: Vec<String>) -> Summary {
    let last = c.t.len() - 1;
    let d_t = c.kinetic[last] - c.kinetic[0];
    let d_e = c.elastic[last] - c.elastic[0];
    let d_g = c.gravity[last] - c.gravity[0];
    let residual = c.drive_work[last] - (d_t + d_e + d_g + c.dissipated[last]);
    let scale = [c.drive_work[last], d_t, d_e, d_g, c.dissipated[last]]
        .iter()
        .map(|v| v.abs())
        .fold(0.0, f64::max);
    let min_tension = job.drive.min_tension;
    let mut intervals = Vec::new();
    let mut i = 0;
    while i <= last {
        if c.feasible[i] {
            i += 1;
            continue;
        }
        let start = i;
        let mut least = c.force[i];
        while i <= last && !c.feasible[i] {
            least = least.min(c.force[i]);
            i += 1;
        }
        let end = i - 1;
        intervals.push(Interval {
            t_start: c.t[start],
            t_end: c.t[end],
            phi_start: c.phi[start],
            phi_end: c.phi[end],
            min_driving_force: Some(least),
            scheduled_phi_start: None,
            scheduled_phi_end: None,
        });
    }
    let feasible = intervals.is_empty();
    let verdict = if feasible {
        format!("feasible: the cable force stays >= {min_tension} N throughout")
    } else {
        let total: f64 = intervals.iter().map(|iv| iv.t_end - iv.t_start).sum();
        format!(
            "ideal but not feasible: the cable would have to push (force < {min_tension} N) \
             in {} interval(s), {:.4} s in all",
            intervals.len(),
            total
        )
    };
    Summary {
        name: job.name.clone(),
        model_version: MODEL_VERSION.to_string(),
        bays: job.truss.bays,
        samples: c.t.len(),
        evaluation: Some(Evaluation {
            peak_driving_force: extremum(c, &c.force, true),
            min_driving_force: extremum(c, &c.force, false),
            peak_kinetic_energy: extremum(c, &c.kinetic, true),
            final_energies: Energies {
                kinetic: c.kinetic[last],
                elastic: c.elastic[last],
                gravity: c.gravity[last],
                dissipated: c.dissipated[last],
                drive_work: c.drive_work[last],
            },
            energy_balance_residual: residual,
            energy_balance_relative: if scale > 0.0 { residual / scale } else { 0.0 },
            feasibility: Feasibility {
                feasible,
                min_tension,
                infeasible_intervals: intervals,
                verdict,
            },
        }),
        actual_motion: None,
        cable_net: None,
        plan: None,
        warnings,
    }
}

fn actual_summary(am: &actual::ActualMotion, motion: &Motion) -> ActualSummary {
    ActualSummary {
        latch_time: am.latch_time,
        latch_early_by: motion.t_end() - am.latch_time,
        latch_phi_dot: am.latch_phi_dot,
        latch_kinetic_energy: am.latch_kinetic_energy,
        max_lead: am.max_lead,
        max_lead_time: am.max_lead_time,
        slack_intervals: am
            .slack_intervals
            .iter()
            .map(|s| Interval {
                t_start: s.t_start,
                t_end: s.t_end,
                phi_start: s.phi_start,
                phi_end: s.phi_end,
                min_driving_force: None,
                scheduled_phi_start: Some(motion.eval(s.t_start).phi),
                scheduled_phi_end: Some(motion.eval(s.t_end).phi),
            })
            .collect(),
        snaps: am.snaps.clone(),
        integrator_steps: am.steps,
    }
}

fn push_actual(series: &mut Series, am: &actual::ActualMotion, model: &Dynamics) {
    let s = &am.samples;
    series.push("actual_phi", Column::F64(s.iter().map(|x| x.phi).collect()));
    series.push(
        "actual_phi_dot",
        Column::F64(s.iter().map(|x| x.phi_dot).collect()),
    );
    series.push(
        "actual_lead",
        Column::F64(s.iter().map(|x| x.lead).collect()),
    );
    series.push(
        "actual_driving_force",
        Column::F64(s.iter().map(|x| x.cable_force).collect()),
    );
    series.push(
        "actual_kinetic_energy",
        Column::F64(
            s.iter()
                .map(|x| 0.5 * model.inertia.eval(x.phi).0 * x.phi_dot * x.phi_dot)
                .collect(),
        ),
    );
    series.push(
        "cable_slack",
        Column::Bool(s.iter().map(|x| x.slack).collect()),
    );
    series.push(
        "latched",
        Column::Bool(s.iter().map(|x| x.latched).collect()),
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::Column;

    fn paper_run() -> RunOutput {
        let path = format!(
            "{}/../../examples/paper-18-bay.json",
            env!("CARGO_MANIFEST_DIR")
        );
        crate::PreparedJob::from_json(&std::fs::read_to_string(path).unwrap())
            .unwrap()
            .run(&RunContext::silent())
            .unwrap()
    }

    #[test]
    fn a_non_finite_result_fails_with_its_first_quantity_named() {
        let out = paper_run();
        assert_eq!(finite_or_failed(&out), Ok(()));
        // A series: the first sample in time, its time and angle.
        let mut bad = out.clone();
        let mut column = vec![0.0; out.series.len()];
        (column[5], column[9]) = (f64::NAN, f64::INFINITY);
        bad.series.push("bad", Column::F64(column));
        let Err(EngineError::Numerical(why)) = finite_or_failed(&bad) else {
            panic!("a NaN fails the run");
        };
        let t = out.series.f64("t").unwrap()[5];
        assert!(
            why.contains("bad = NaN") && why.contains(&format!("t = {t} s")),
            "{why}"
        );
        assert!(why.contains("(sample 5)"), "{why}");
        // The summary: by its path.
        let mut bad = out;
        bad.summary
            .evaluation
            .as_mut()
            .unwrap()
            .energy_balance_residual = f64::NAN;
        let Err(EngineError::Numerical(why)) = finite_or_failed(&bad) else {
            panic!("a NaN fails the run");
        };
        assert!(why.contains("summary.energy_balance_residual"), "{why}");
    }
}
