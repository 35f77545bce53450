//! The net's state at a deployment angle ([`PreparedJob::net_state`]) against independent
//! computations: the design tensions of form finding at 90 deg, free-node equilibrium from
//! the returned positions and tensions, the elements' law, the energy against its sum and
//! the job's own energy curve and tension histories, boundary nodes on the truss, and the
//! named errors.

use meshdeploy_engine::net_state::{NetState, NetStateError};
use meshdeploy_engine::{PreparedJob, RunContext};
use meshdeploy_model::net::Net;
use meshdeploy_model::net::file::NodeIndex;
use meshdeploy_model::truss::{End, Truss};
use nalgebra::Vector3;

/// The 12-bay example with its generated one-ring net, 201 samples, every tension history.
fn net_job() -> PreparedJob {
    let path = format!(
        "{}/../../examples/paper-12-bay-net.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["samples"] = serde_json::json!(201);
    PreparedJob::from_json(&v.to_string()).unwrap()
}

fn state(job: &PreparedJob, phi_deg: f64) -> NetState {
    job.net_state(phi_deg, &RunContext::silent()).unwrap()
}

fn position(s: &NetState, id: u64) -> Vector3<f64> {
    let n = s.nodes.iter().find(|n| n.id == id).unwrap();
    Vector3::new(n.x, n.y, n.z)
}

/// The compiled net of the job (form-found once) and its truss.
fn net_of(job: &PreparedJob) -> (std::sync::Arc<meshdeploy_engine::net::SolvableNet>, Truss) {
    let prepared = job.net().unwrap();
    (prepared.solvable().unwrap(), prepared.truss().clone())
}

/// Largest force sum at a free node [N], from the returned positions and tensions: each
/// element pulls its ends toward each other with its tension.
fn max_free_force(s: &NetState) -> f64 {
    let mut force: std::collections::HashMap<u64, Vector3<f64>> = s
        .nodes
        .iter()
        .filter(|n| n.free)
        .map(|n| (n.id, Vector3::zeros()))
        .collect();
    for e in &s.elements {
        let [a, b] = e.nodes;
        let d = position(s, b) - position(s, a);
        let f = d / d.norm() * e.tension;
        if let Some(fa) = force.get_mut(&a) {
            *fa += f;
        }
        if let Some(fb) = force.get_mut(&b) {
            *fb -= f;
        }
    }
    force.values().map(|f| f.norm()).fold(0.0, f64::max)
}

/// At 90 deg the tensions are the design tensions of form finding, `k (L_design - l)` at
/// the design positions, within 1e-9 of the largest (the design solve may move the nodes
/// by the report's `solve_max_displacement`; measured 0 here), each within its group's
/// range of the report.
#[test]
fn at_the_design_angle_the_tensions_are_the_form_found_ones() {
    let job = net_job();
    let s = state(&job, 90.0);
    let (solvable, truss) = net_of(&job);
    let net: &Net = &solvable.net;
    let at_design = |ix: NodeIndex| match ix {
        NodeIndex::Free(i) => net.free_positions[i],
        NodeIndex::Boundary(i) => {
            let r = net.boundary[i];
            truss.node_position(r.batten, r.end, std::f64::consts::FRAC_PI_2)
        }
    };
    let design: Vec<f64> = net
        .elements
        .iter()
        .map(|e| e.stiffness * ((at_design(e.b) - at_design(e.a)).norm() - e.rest_length))
        .collect();
    let largest = design.iter().copied().fold(0.0, f64::max);
    assert!(largest > 0.0);
    let report = solvable.form_finding.as_ref().unwrap();
    for ((e, t), id) in s.elements.iter().zip(&design).zip(&net.element_ids) {
        assert_eq!(e.id, *id);
        assert!(e.taut, "element {id} slack at the design");
        assert!(
            (e.tension - t).abs() <= 1e-9 * largest,
            "element {id}: {} N against the design's {t} N",
            e.tension
        );
        let g = report.groups.iter().find(|g| g.group == e.group).unwrap();
        let margin = 1e-9 * largest;
        assert!(e.tension >= g.min_tension - margin && e.tension <= g.max_tension + margin);
    }
    assert_eq!(s.slack_elements, 0);
    assert_eq!(s.phi_range_deg, [1.0, 90.0]);
}

/// At taut, partly slack and slack angles: every free node in equilibrium (force sum at
/// most 1e-8 of the design's largest tension, from the returned positions and tensions);
/// each element's tension `k (L - l)` when taut (1e-9 relative), 0 with `L <= l` when
/// slack, its length that of its nodes' positions; the energy `sum 0.5 k (L - l)^2` (1e-9
/// relative); boundary nodes and truss joints where the truss puts them (1e-12 m). (The
/// force sums measured at most 7e-11 of the design's largest tension.)
#[test]
fn every_angle_is_an_equilibrium_with_the_elements_law() {
    let job = net_job();
    let (solvable, truss) = net_of(&job);
    let net = &solvable.net;
    let design_max = state(&job, 90.0)
        .elements
        .iter()
        .map(|e| e.tension)
        .fold(0.0, f64::max);
    let mut seen_slack = false;
    let mut seen_taut = false;
    for phi_deg in [1.0, 30.0, 60.0, 70.0, 75.0, 80.0, 85.0, 88.5, 90.0] {
        let s = state(&job, phi_deg);
        let phi = f64::to_radians(phi_deg);
        assert_eq!(s.phi_deg, phi_deg);
        let residual = max_free_force(&s);
        assert!(
            residual <= 1e-8 * design_max,
            "{phi_deg} deg: force sum {residual} N against {design_max} N"
        );
        let mut energy = 0.0;
        for (k, e) in s.elements.iter().enumerate() {
            let stiffness = net.elements[k].stiffness;
            let rest = net.elements[k].rest_length;
            assert_eq!((e.stiffness, e.rest_length), (stiffness, rest));
            let length = (position(&s, e.nodes[1]) - position(&s, e.nodes[0])).norm();
            assert!((e.length - length).abs() <= 1e-12 * length);
            if e.taut {
                let t = stiffness * (length - rest);
                assert!((e.tension - t).abs() <= 1e-9 * t.abs().max(1e-9 * design_max));
                energy += 0.5 * stiffness * (length - rest).powi(2);
                seen_taut = true;
            } else {
                assert_eq!(e.tension, 0.0);
                assert!(length <= rest);
                seen_slack = true;
            }
        }
        assert!(
            (s.energy - energy).abs() <= 1e-9 * energy.max(1e-12),
            "{phi_deg} deg: {} J against the sum {energy} J",
            s.energy
        );
        for n in s.nodes.iter().filter(|n| !n.free) {
            let a = n.attach.unwrap();
            let p = truss.node_position(a.batten, a.end, phi);
            assert!((Vector3::new(n.x, n.y, n.z) - p).norm() <= 1e-12);
        }
        assert_eq!(s.truss.joints.len(), 24);
        assert_eq!(s.truss.members.len(), 48);
        for j in &s.truss.joints {
            let p = truss.node_position(j.batten, j.end, phi);
            assert!((Vector3::new(j.x, j.y, j.z) - p).norm() <= 1e-12);
        }
        let first = &s.truss.joints[s.truss.members[0].joints[1]];
        assert_eq!((first.batten, first.end), (1, End::Bottom));
    }
    assert!(seen_slack && seen_taut);
    assert_eq!(state(&job, 1.0).energy, 0.0);
}

/// The state is the job's: its energy is the run's `E_c(phi)` (the series'
/// `elastic_energy`) at sampled angles within 5 times the curve's tolerance (1e-5 of the
/// largest energy; the default error estimate overshoots it up to 5 times), and at the
/// curve's own solved angles its tensions are the run's tension histories within 1e-9 of
/// the design's largest tension (measured equal: the angle in degrees converts back to the
/// curve's, whose state is taken as it is).
#[test]
fn the_state_is_that_of_the_jobs_curve() {
    let job = net_job();
    let out = job.run(&RunContext::silent()).unwrap();
    let phi = out.series.f64("phi").unwrap();
    let e_c = out.series.f64("elastic_energy").unwrap();
    let e_max = e_c.iter().copied().fold(0.0, f64::max);
    let tolerance = 5.0 * 1e-5 * e_max;
    let onset = out.summary.cable_net.as_ref().unwrap().onset_angle.unwrap();
    let mut compared = 0;
    for (i, (&p, &e)) in phi.iter().zip(e_c).enumerate() {
        if i % 10 != 5 || p < onset {
            continue;
        }
        let s = state(&job, p.to_degrees());
        assert!(
            (s.energy - e).abs() <= tolerance,
            "{} deg: {} J against the curve's {e} J",
            p.to_degrees(),
            s.energy
        );
        compared += 1;
    }
    assert!(compared >= 3, "{compared} sampled angles compared");
    let history = out.net_tensions.as_ref().unwrap();
    let last = history.phi.len() - 1;
    let design_max = history
        .elements
        .values()
        .map(|h| h[last])
        .fold(0.0, f64::max);
    for k in [last, last - 1, last / 2] {
        let s = state(&job, history.phi[k].to_degrees());
        for e in &s.elements {
            let t = history.elements[&e.id][k];
            assert!(
                (e.tension - t).abs() <= 1e-9 * design_max,
                "element {} at {} rad: {} N against the run's {t} N",
                e.id,
                history.phi[k],
                e.tension
            );
        }
    }
}

/// An angle outside `[start_deg, 90]` or not finite is refused naming `phi_deg` and the
/// range, before any solve (the net is not form-found for it); a job without a net is
/// refused naming `elastic.cable_net`.
#[test]
fn bad_angles_and_net_less_jobs_are_refused_by_name() {
    let job = net_job();
    for bad in [0.5, 90.5, -10.0, f64::NAN, f64::INFINITY] {
        match job.net_state(bad, &RunContext::silent()) {
            Err(NetStateError::Angle(e)) => {
                assert_eq!(e.path, "phi_deg");
                assert!(e.message.contains("[1, 90]"), "{}", e.message);
            }
            other => panic!("{bad} deg: {other:?}"),
        }
    }
    assert_eq!(job.net_counts().form_findings, 0, "refused before solving");
    let path = format!(
        "{}/../../examples/paper-18-bay.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let plain = PreparedJob::from_json(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert_eq!(plain.net_phi_range_deg(), None);
    let e = plain.net_state(80.0, &RunContext::silent()).unwrap_err();
    assert!(matches!(e, NetStateError::NoNet(_)), "{e:?}");
    assert!(e.to_string().starts_with("elastic.cable_net: "), "{e}");
}
