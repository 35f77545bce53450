//! Jobs with a cable net through the engine: runs of the paper examples (energy balance,
//! summary, tension histories), progress and cancellation of the net curve, and bad nets in
//! jobs naming the field.

use std::sync::atomic::{AtomicBool, Ordering};

use meshdeploy_engine::net::TensionSelection;
use meshdeploy_engine::spec::ElasticSpec;
use meshdeploy_engine::{EngineError, RunContext, parse_job};
use meshdeploy_model::net::{GenerateSpec, RestLengths, generate_form_found};
use meshdeploy_model::truss::{Truss, TrussParams};

/// The paper's truss with `bays` bays and the 4.8 m aperture.
fn paper_truss(bays: usize) -> Truss {
    let mut p = TrussParams::paper_18_bay();
    p.bays = bays;
    p.longeron_length = 4.8 * (std::f64::consts::PI / bays as f64).sin();
    Truss::new(p).unwrap()
}

fn example(name: &str) -> meshdeploy_engine::JobSpec {
    let path = format!("{}/../../examples/{name}", env!("CARGO_MANIFEST_DIR"));
    let mut job = parse_job(&std::fs::read_to_string(path).unwrap()).unwrap();
    job.samples = 401;
    job
}

#[test]
fn paper_examples_run_with_energy_balance_and_net_outputs() {
    for name in ["paper-12-bay-net.json", "paper-18-bay-net.json"] {
        let job = example(name);
        let out = meshdeploy_engine::run(&job, &RunContext::silent()).unwrap();
        let s = &out.summary;
        assert!(
            s.evaluated().unwrap().energy_balance_relative.abs() <= 1e-6,
            "{name}: {s:?}"
        );
        let net = s.cable_net.as_ref().unwrap();
        let onset = net.onset_angle.unwrap();
        let taut = net.fully_taut_angle.unwrap();
        assert!(onset < taut, "{name}");
        assert!(net.max_residual <= 1e-8, "{name}: {}", net.max_residual);
        let peak = net.peak_tension.as_ref().unwrap();
        assert!(peak.value > 0.0);
        // The series' elastic energy is zero before the onset and matches the design
        // energy of form finding at the end.
        let phi = out.series.f64("phi").unwrap();
        let e = out.series.f64("elastic_energy").unwrap();
        // The Hermite piece that rises from the last slack angle stays non-negative.
        assert!(e.iter().all(|v| *v >= 0.0), "{name}: negative E_c");
        for (p, e) in phi.iter().zip(e) {
            if *p < onset - 1e-3 {
                assert!(e.abs() <= 1e-12, "{name}: E_c = {e} at {p}");
            }
        }
        assert!(e[e.len() - 1] > 0.0);
        // Tension histories: the time given for each angle is when the motion reaches it.
        let hist = out.net_tensions.as_ref().unwrap();
        let motion = job.build_motion().unwrap();
        for (p, t) in hist.phi.iter().zip(&hist.t) {
            let t = t.unwrap();
            assert!((motion.eval(t).phi - p).abs() <= 1e-9, "{name}: {p} at {t}");
        }
        // `"all"`: every element of the (generated) net, by id, one value per solved
        // angle; a group: exactly its elements, with the same histories.
        let bays = if name.contains("12") { 12 } else { 18 };
        let (file, _) =
            generate_form_found(&paper_truss(bays), &GenerateSpec::paper(bays)).unwrap();
        let selected = |sel: TensionSelection| {
            let mut j = job.clone();
            if let ElasticSpec::CableNet(net) = &mut j.elastic {
                net.tensions = sel;
            }
            meshdeploy_engine::run(&j, &RunContext::silent())
                .unwrap()
                .net_tensions
                .unwrap()
        };
        let all = selected(TensionSelection::All);
        let mut ids: Vec<u64> = file.elements.iter().map(|e| e.id).collect();
        ids.sort_unstable();
        assert_eq!(all.elements.keys().copied().collect::<Vec<_>>(), ids);
        assert!(all.elements.values().all(|h| h.len() == all.phi.len()));
        let ties = selected(TensionSelection::Group("tie".into()));
        let tie_ids: Vec<u64> = file
            .elements
            .iter()
            .filter(|e| e.group == "tie")
            .map(|e| e.id)
            .collect();
        assert_eq!(tie_ids.len(), if bays == 12 { 7 } else { 19 });
        assert_eq!(ties.elements.keys().copied().collect::<Vec<_>>(), tie_ids);
        for id in &tie_ids {
            assert_eq!(ties.elements[id], all.elements[id]);
        }
        // The energy balance at every 50th sample, not only at the end.
        let col = |s: &meshdeploy_engine::Series, n: &str| s.f64(n).unwrap().to_vec();
        let [w, kin, el, grav, dis] = [
            "drive_work",
            "kinetic_energy",
            "elastic_energy",
            "gravity_energy",
            "dissipated_energy",
        ]
        .map(|n| col(&out.series, n));
        let last = w.len() - 1;
        let scale = w[last].abs().max(el[last].abs());
        for i in (0..=last).step_by(50) {
            let rhs = kin[i] - kin[0] + el[i] - el[0] + grav[i] - grav[0] + dis[i];
            assert!((w[i] - rhs).abs() <= 1e-6 * scale, "{name} @ {i}");
        }
        // The net's share of the generalized moment is dE_c/dphi: the same job without the
        // net differs from it by that at every sample (the motion is the same). Checked
        // against the series' E_c alone: the central difference over two sample intervals
        // is the mean of dE_c/dphi there, so it lies between the shares at the ends of the
        // interval wherever dE_c/dphi is monotone across it (all but the samples around
        // its peak; 1e-3 of the largest share is allowed for those).
        let mut bare = job.clone();
        bare.elastic = ElasticSpec::None {};
        let out0 = meshdeploy_engine::run(&bare, &RunContext::silent()).unwrap();
        let (q, q0) = (
            col(&out.series, "generalized_moment"),
            col(&out0.series, "generalized_moment"),
        );
        assert_eq!(col(&out0.series, "phi"), phi.to_vec());
        let share: Vec<f64> = q.iter().zip(&q0).map(|(a, b)| a - b).collect();
        let peak = share.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
        assert!(peak > 0.0, "{name}: the net changes the moment");
        let mut checked = 0;
        for i in 1..last {
            let dphi = phi[i + 1] - phi[i - 1];
            if dphi <= 0.0 {
                continue;
            }
            let fd = (e[i + 1] - e[i - 1]) / dphi;
            let lo = share[i - 1].min(share[i]).min(share[i + 1]);
            let hi = share[i - 1].max(share[i]).max(share[i + 1]);
            assert!(
                fd >= lo - 1e-3 * peak && fd <= hi + 1e-3 * peak,
                "{name} @ {i} (phi {}): dE_c/dphi {fd} by differences, shares {lo}..{hi}",
                phi[i]
            );
            checked += 1;
        }
        assert!(checked > last / 2, "{name}: {checked} samples checked");
    }
}

#[test]
fn the_net_curve_reports_progress_and_stops_when_cancelled() {
    let job = example("paper-12-bay-net.json");
    let cancel = AtomicBool::new(false);
    let seen = std::sync::Mutex::new(Vec::new());
    let progress = |p: meshdeploy_engine::Progress| {
        seen.lock().unwrap().push(p);
        if p.phase == meshdeploy_engine::Phase::NetCurve && p.fraction > 0.0 {
            cancel.store(true, Ordering::Relaxed);
        }
    };
    let ctx = RunContext {
        progress: &progress,
        cancel: &cancel,
    };
    assert_eq!(
        meshdeploy_engine::run(&job, &ctx).unwrap_err(),
        EngineError::Cancelled
    );
    let seen = seen.lock().unwrap();
    assert!(
        seen.iter()
            .all(|p| p.phase == meshdeploy_engine::Phase::NetCurve)
    );
    assert!(seen.windows(2).all(|w| w[1].fraction >= w[0].fraction));
    // The flag, raised at the report of the second accepted angle (89.5 deg), stops the
    // next solve: no angle is accepted after it.
    assert_eq!(
        seen.iter().filter(|p| p.fraction > 0.0).count(),
        1,
        "{seen:?}"
    );
}

#[test]
fn bad_nets_in_jobs_name_the_field() {
    let job = std::fs::read_to_string(format!(
        "{}/../../examples/paper-12-bay-net.json",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&job).unwrap();
    let t = Truss::new(parse_job(&job).unwrap().truss).unwrap();
    let (file, _) = generate_form_found(&t, &GenerateSpec::paper(12)).unwrap();
    let net = serde_json::to_value(&file).unwrap();
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(Edit, &str)> = vec![
        (
            Box::new(|n| n["elements"][4]["rest_length"] = (-1.0).into()),
            "elastic.cable_net.net.elements[4].rest_length",
        ),
        (
            Box::new(|n| n["elements"][2]["stiffness"] = 0.0.into()),
            "elastic.cable_net.net.elements[2].stiffness",
        ),
        (
            Box::new(|n| n["elements"][3]["nodes"][1] = 9999.into()),
            "elastic.cable_net.net.elements[3].nodes[1]",
        ),
        (
            Box::new(|n| {
                let a = n["elements"][5]["nodes"][0].clone();
                n["elements"][5]["nodes"][1] = a;
            }),
            "elastic.cable_net.net.elements[5].nodes",
        ),
        (
            Box::new(|n| n["elements"][6]["id"] = n["elements"][0]["id"].clone()),
            "elastic.cable_net.net.elements[6].id",
        ),
        (
            Box::new(|n| n["nodes"][3]["attach"]["batten"] = 13.into()),
            "elastic.cable_net.net.nodes[3].attach.batten",
        ),
        (
            Box::new(|n| n["nodes"][1]["id"] = n["nodes"][0]["id"].clone()),
            "elastic.cable_net.net.nodes[1].id",
        ),
        (
            Box::new(|n| {
                n["nodes"]
                    .as_array_mut()
                    .unwrap()
                    .push(serde_json::json!({"id": 5000, "position": [0.0, 1.0, 0.0]}))
            }),
            "elastic.cable_net.net.nodes[38]",
        ),
        (
            Box::new(|n| n["truss"]["bays"] = 14.into()),
            "elastic.cable_net.net.truss",
        ),
    ];
    for (edit, path) in cases {
        let mut n = net.clone();
        edit(&mut n);
        v["elastic"] = serde_json::json!({"cable_net": {"net": n}});
        let e = parse_job(&v.to_string()).unwrap_err();
        assert_eq!(e.path, path, "{e}");
    }
    // Non-finite numbers cannot be written in JSON; they are caught on the model types.
    let mut bad = file.clone();
    bad.nodes[30].position = Some([f64::NAN, 0.0, 0.0]);
    let e = bad.compile(12, RestLengths::Required).unwrap_err();
    assert_eq!(e.path, "nodes[30].position[0]");
    // More than one source, an unknown tension id, a generate that cannot serve the bays.
    v["elastic"] = serde_json::json!({"cable_net": {"net": net, "generate": {"rings": 1, "focal_length": 1.5}}});
    assert_eq!(
        parse_job(&v.to_string()).unwrap_err().path,
        "elastic.cable_net"
    );
    v["elastic"] = serde_json::json!({"cable_net": {"net": net, "tensions": {"ids": [1, 99999]}}});
    assert_eq!(
        parse_job(&v.to_string()).unwrap_err().path,
        "elastic.cable_net.tensions.ids[1]"
    );
    // A group that no element is in (a misspelling) is refused, and the message lists the
    // net's groups.
    v["elastic"] = serde_json::json!({"cable_net": {"net": net, "tensions": {"group": "frnt"}}});
    let e = parse_job(&v.to_string()).unwrap_err();
    assert_eq!(e.path, "elastic.cable_net.tensions.group");
    assert!(e.message.contains("front, rear, tie"), "{e}");
    v["elastic"] =
        serde_json::json!({"cable_net": {"generate": {"rings": 0, "focal_length": 1.5}}});
    assert_eq!(
        parse_job(&v.to_string()).unwrap_err().path,
        "elastic.cable_net.generate.rings"
    );
    // An unresolved file reference passes validation but the engine refuses it.
    v["elastic"] = serde_json::json!({"cable_net": {"file": "net.json"}});
    let job = parse_job(&v.to_string()).unwrap();
    match meshdeploy_engine::run(&job, &RunContext::silent()).unwrap_err() {
        EngineError::Invalid(e) => assert_eq!(e.path, "elastic.cable_net.file"),
        other => panic!("{other}"),
    }
}

/// A motion that starts where the net already carries tension gets a warning (the antenna
/// cannot be stowed as specified); one that starts where the net is slack does not.
#[test]
fn a_net_taut_at_the_start_angle_is_warned_of() {
    let taut = |warnings: &[String]| warnings.iter().any(|w| w.contains("already taut"));
    let mut job = example("paper-12-bay-net.json");
    let out = meshdeploy_engine::run(&job, &RunContext::silent()).unwrap();
    assert!(!taut(&out.summary.warnings), "{:?}", out.summary.warnings);
    let onset = out.summary.cable_net.as_ref().unwrap().onset_angle.unwrap();
    job.motion = serde_json::from_value(serde_json::json!({"three_stage": {
        "duration": 1000, "start_deg": onset.to_degrees() + 1.0}}))
    .unwrap();
    let out = meshdeploy_engine::run(&job, &RunContext::silent()).unwrap();
    assert!(taut(&out.summary.warnings), "{:?}", out.summary.warnings);
}

/// A job's summary warns about its net: a generated net with edge cables is taut at the
/// start angle (the edge cables keep their tension, the warning the summary gives every
/// net taut there), and the paper's 12-bay net with ties on its rim only has its centre
/// nodes flat among their elements (named by id). The paper's net warns about neither.
#[test]
fn the_summary_warns_about_edge_cables_and_flat_untied_nodes() {
    let warnings = |edit: &dyn Fn(&mut GenerateSpec)| {
        let mut job = example("paper-12-bay-net.json");
        let ElasticSpec::CableNet(net) = &mut job.elastic else {
            panic!("a cable net")
        };
        net.tensions = TensionSelection::None;
        edit(net.generate.as_mut().unwrap());
        let out = meshdeploy_engine::run(&job, &RunContext::silent()).unwrap();
        assert!(
            out.summary
                .evaluated()
                .unwrap()
                .energy_balance_relative
                .abs()
                <= 1e-6
        );
        out.summary.warnings
    };
    assert!(warnings(&|_| {}).is_empty());
    let edge = warnings(&|g| g.edge_cables = meshdeploy_model::net::EdgeCables::Front);
    assert_eq!(edge.len(), 1, "{edge:?}");
    assert!(
        edge[0].contains("already taut at the start angle"),
        "{edge:?}"
    );
    let rim = warnings(&|g| g.ties = meshdeploy_model::net::TieLayout::Rim);
    // 12 bays: boundary ids 1..=24, the front centre 25 and the rear centre 32.
    assert_eq!(
        rim,
        [
            "elastic.cable_net.generate: free nodes 25, 32: the elements of each lie in one \
          plane through it, so only their tension holds it across that plane (it has no \
          stiffness there while they are slack)"
        ]
    );
}
