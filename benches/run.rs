//! The paper's 18-bay run (Eq. 33 energy, Eq. 32 motion over 10,000 s) at 10,001 samples,
//! and the scaling of a run in samples and in bays.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use meshdeploy::engine::{self, JobSpec, RunContext, parse_job};

fn paper() -> JobSpec {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/paper-18-bay.json");
    parse_job(&std::fs::read_to_string(path).expect("example file")).expect("valid example")
}

fn bench(c: &mut Criterion) {
    let mut job = paper();
    job.samples = 10_001;
    c.bench_function("paper_18_bay_10001_samples", |b| {
        b.iter(|| engine::run(&job, &RunContext::silent()).expect("runs"))
    });
    let mut g = c.benchmark_group("samples");
    for n in [1_001, 10_001, 100_001] {
        let mut job = paper();
        job.samples = n;
        g.bench_with_input(BenchmarkId::from_parameter(n), &job, |b, job| {
            b.iter(|| engine::run(job, &RunContext::silent()).expect("runs"))
        });
    }
    g.finish();
    let mut g = c.benchmark_group("bays");
    for n in [6, 18, 60, 180] {
        let mut job = paper();
        job.samples = 10_001;
        job.truss.bays = n;
        g.bench_with_input(BenchmarkId::from_parameter(n), &job, |b, job| {
            b.iter(|| engine::run(job, &RunContext::silent()).expect("runs"))
        });
    }
    g.finish();
    let mut job = paper();
    job.samples = 10_001;
    job.gravity = [0.0, -9.8, 0.0];
    job.actual_motion = true;
    c.bench_function("paper_18_bay_gravity_actual_motion_10001", |b| {
        b.iter(|| engine::run(&job, &RunContext::silent()).expect("runs"))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
