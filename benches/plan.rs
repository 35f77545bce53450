//! Motion planning: the planner alone (corridor, time-optimal motion on the grid and its
//! force-limited arcs integrated) on the paper's 18-bay Eq. 33 case at the default grid and
//! at finer ones, the closest motion to the
//! paper's 180 s motion as a whole job, and whole plan jobs (the net
//! curve, the plan and the evaluation) on the paper's 163-element generated net, beside the
//! same job with its three-stage motion. `PLAN_BENCH_LARGE=1` adds the 9,967-element net
//! of the same family (plan and three-stage jobs), to measure what planning adds to a job.

use std::time::Duration;

use criterion::{BenchmarkId, Criterion, SamplingMode, criterion_group, criterion_main};
use meshdeploy::engine::{self, JobSpec, RunContext, parse_job};
use meshdeploy::model::elastic::ElasticCurve;
use std::sync::Arc;

use meshdeploy::model::plan::{Grid, Limits, exact_motion, plan_min_time};

fn example(name: &str) -> JobSpec {
    let path = format!("{}/examples/{name}", env!("CARGO_MANIFEST_DIR"));
    parse_job(&std::fs::read_to_string(path).expect("example file")).expect("valid example")
}

/// A plan motion of a 500 N cable latching at 0.05 deg/s at most.
fn plan_motion() -> engine::spec::MotionSpec {
    serde_json::from_str(r#"{"plan": {"limits": {"max_force": 500.0, "latch_speed_deg": 0.05}}}"#)
        .expect("a plan motion")
}

/// The paper's family of generated nets with `rings` rings (as the net_curve bench).
fn net_job(rings: usize, plan: bool) -> JobSpec {
    let mut job = example("paper-18-bay-net.json");
    let bays = 6 * (rings + 1);
    job.truss.bays = bays;
    job.truss.longeron_length = 4.8 * (std::f64::consts::PI / bays as f64).sin();
    if let engine::spec::ElasticSpec::CableNet(net) = &mut job.elastic
        && let Some(g) = &mut net.generate
    {
        g.rings = rings;
    }
    if plan {
        job.motion = plan_motion();
    }
    job
}

fn bench(c: &mut Criterion) {
    let paper = example("paper-18-bay.json");
    let elastic = paper
        .simple_elastic_curve()
        .expect("valid")
        .unwrap_or(ElasticCurve::None);
    let dynamics = Arc::new(engine::run::dynamics(&paper, elastic).expect("the paper's truss"));
    let limits = Limits {
        max_force: 500.0,
        min_force: 0.0,
        latch_speed: Some(0.05f64.to_radians()),
        max_speed: None,
        max_accel: None,
        max_cable_speed: None,
    };
    let mut g = c.benchmark_group("plan_18_bay_eq33");
    for points in [2001usize, 20_001] {
        let grid = Grid {
            phi_start: 1f64.to_radians(),
            phi_end: 90f64.to_radians(),
            cells: points - 1,
        };
        g.bench_with_input(BenchmarkId::from_parameter(points), &grid, |b, grid| {
            b.iter(|| {
                let plan = plan_min_time(&dynamics, &limits, grid).expect("valid limits");
                let grid_motion = plan.outcome.as_ref().expect("feasible");
                let exact = exact_motion(&dynamics, &limits, grid_motion).expect("exact arcs");
                (plan, exact)
            })
        });
    }
    g.finish();
    // The closest motion to the paper's 180 s three-stage motion (whose end needs the cable
    // to push), no longer than it, in a whole job.
    let mut closest = paper.clone();
    closest.motion = serde_json::from_str(
        r#"{"plan": {"objective": "closest", "reference": {"three_stage": {"duration": 180}},
            "limits": {"max_force": 500.0, "latch_speed_deg": 0.05}}}"#,
    )
    .expect("a closest plan");
    let closest = engine::PreparedJob::new(closest).expect("a valid job");
    c.bench_function("plan_18_bay_eq33_closest_180s_job", |b| {
        b.iter(|| closest.run(&RunContext::silent()).expect("it runs"))
    });
    let mut rings = vec![2usize];
    if std::env::var_os("PLAN_BENCH_LARGE").is_some() {
        rings.push(21);
    }
    let mut g = c.benchmark_group("plan_net_job");
    g.sampling_mode(SamplingMode::Flat)
        .sample_size(10)
        .measurement_time(Duration::from_secs(20));
    for rings in rings {
        for (label, plan) in [("plan", true), ("three_stage", false)] {
            let job = net_job(rings, plan);
            let prepared = engine::PreparedJob::new(job).expect("a valid job");
            let elements = prepared
                .run(&RunContext::silent())
                .expect("it runs")
                .summary
                .cable_net
                .map_or(0, |n| n.elements);
            g.bench_function(format!("{elements}_elements_{label}"), |b| {
                b.iter(|| prepared.run(&RunContext::silent()).expect("it runs"))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
