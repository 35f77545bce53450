//! Full deployment curve `E_c(phi)` (1 deg to 90 deg) of generated nets of the paper's
//! family (`bays = 6 (R+1)`, 4.8 m aperture, F = 1.5 m, k = 15 N/mm), from the form-found
//! design state: the paper's 163-element net and larger ones. Each benchmark also prints
//! the solver figures of one run (angles, factorisations per angle).
//!
//! `cargo bench --bench net_curve` runs R = 2, 6, 12 and 21 (163, 967, 3433 and 9967
//! elements); `NET_BENCH_LARGE=1` adds R = 68 (99,361 elements): ten curves, one per
//! sample (flat sampling; one curve takes about a minute on the 2-core machine; `cargo
//! bench --bench net_curve -- '99361_elements$'` runs it without its whole twin). Nets that
//! the default options split in two domains on two threads (`split_min_free`; R = 21 and
//! 68) are also run whole (`_whole`), on one thread.

use std::time::Duration;

use criterion::{Criterion, SamplingMode, criterion_group, criterion_main};
use meshdeploy::model::net::{
    CurveOptions, EquilibriumSolver, GenerateSpec, Net, NoObserver, RestLengths, SolverOptions,
    deployment_curve, generate_form_found,
};
use meshdeploy::model::truss::{Truss, TrussParams};

fn setup(rings: usize) -> (Truss, Net) {
    let bays = 6 * (rings + 1);
    let mut p = TrussParams::paper_18_bay();
    p.bays = bays;
    p.longeron_length = 4.8 * (std::f64::consts::PI / bays as f64).sin();
    let truss = Truss::new(p).expect("a valid truss: even bays >= 18, positive lengths");
    let mut spec = GenerateSpec::paper(bays);
    spec.rings = rings;
    let (file, _) = generate_form_found(&truss, &spec).expect("the family form-finds");
    let net = file
        .compile(bays, RestLengths::Required)
        .expect("form finding wrote every rest length");
    (truss, net)
}

fn curve(truss: &Truss, net: &Net, options: SolverOptions) -> (usize, usize) {
    let mut solver = EquilibriumSolver::new(net, truss, options).expect("the pattern analyses");
    let mut x: Vec<f64> = net
        .free_positions
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .collect();
    let c = deployment_curve(
        &mut solver,
        &mut x,
        &CurveOptions::default(),
        &[],
        &mut NoObserver,
    )
    .expect("the continuation reaches the start angle");
    (c.points.len(), c.factorisations)
}

fn bench(c: &mut Criterion) {
    let mut rings = vec![2usize, 6, 12, 21];
    if std::env::var_os("NET_BENCH_LARGE").is_some() {
        rings.push(68);
    }
    let mut group = c.benchmark_group("net_curve");
    for r in rings {
        let (truss, net) = setup(r);
        let defaults = SolverOptions::default();
        let (angles, fact) = curve(&truss, &net, defaults);
        eprintln!(
            "net_curve R = {r}: {} elements, {} free nodes, {angles} angles, {fact} factorisations ({:.2} per angle)",
            net.elements.len(),
            net.free_count(),
            fact as f64 / angles as f64
        );
        if r >= 68 {
            // Ten curves of one iteration each (linear sampling would run 55).
            group.sample_size(10);
            group.sampling_mode(SamplingMode::Flat);
            group.measurement_time(Duration::from_secs(300));
        } else if r >= 12 {
            group.sample_size(10);
            group.measurement_time(Duration::from_secs(75));
        } else {
            group.sample_size(20);
            group.measurement_time(Duration::from_secs(if r >= 6 { 25 } else { 5 }));
        }
        group.bench_function(format!("{}_elements", net.elements.len()), |b| {
            b.iter(|| curve(&truss, &net, defaults))
        });
        // Nets that the defaults split in two domains, also factorised whole.
        if net.free_count() >= defaults.split_min_free {
            let whole = SolverOptions {
                split_min_free: usize::MAX,
                ..defaults
            };
            group.bench_function(format!("{}_elements_whole", net.elements.len()), |b| {
                b.iter(|| curve(&truss, &net, whole))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
