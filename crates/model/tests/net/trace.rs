//! The net continuation's debug events (`meshdeploy_model::net=debug`) against the curve
//! they describe. The only test of the binary that sets the global subscriber.

use meshdeploy_model::net::{
    CurveOptions, EquilibriumSolver, NoObserver, SolverOptions, deployment_curve,
};
use tracing_subscriber::Layer;
use tracing_subscriber::filter::{EnvFilter, FilterExt, dynamic_filter_fn};
use tracing_subscriber::layer::SubscriberExt;

use super::common::family_net;

/// A `tracing` writer into a shared buffer.
#[derive(Clone, Default)]
struct Sink(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

impl std::io::Write for Sink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// The value of field `name` in a logged event line (`name=value`).
fn field<'a>(line: &'a str, name: &str) -> Option<&'a str> {
    let key = format!(" {name}=");
    let at = line.find(&key)? + key.len();
    line[at..].split_whitespace().next()
}

/// The continuation's debug events (`meshdeploy_model::net=debug`) account for the curve:
/// one "angle solved" per kept angle, at its angle, in order, with the factorisations so
/// far rising to the curve's count; one "step rejected" or "solve failed" per rejected
/// step; the interior-point runs at angles the curve tried. On the 3,433-element net, whose
/// collapse goes to the interior-point iteration.
#[test]
fn the_debug_events_account_for_the_curve() {
    let (t, net, mut x) = family_net(12);
    let mut solver = EquilibriumSolver::new(&net, &t, SolverOptions::default()).unwrap();
    let sink = Sink::default();
    let writer = sink.clone();
    // A global subscriber sees every thread's events (a thread-local one can miss callsites
    // another test's thread registered first); it keeps this test's thread's only, as the
    // other tests of the binary run curves of their own at the same time.
    let test_thread = std::thread::current().id();
    let on_this_thread = dynamic_filter_fn(move |_, _| std::thread::current().id() == test_thread);
    let layer = tracing_subscriber::fmt::layer()
        .with_ansi(false)
        .with_writer(move || writer.clone())
        .with_filter(EnvFilter::new("meshdeploy_model::net=debug").and(on_this_thread));
    let subscriber = tracing_subscriber::registry().with(layer);
    tracing::subscriber::set_global_default(subscriber).unwrap();
    let curve = deployment_curve(
        &mut solver,
        &mut x,
        &CurveOptions::default(),
        &[],
        &mut NoObserver,
    )
    .unwrap();
    let log = String::from_utf8(sink.0.lock().unwrap().clone()).unwrap();
    let angles: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("net curve: angle solved"))
        .collect();
    assert_eq!(angles.len(), curve.points.len());
    // Events in descending angle; points are stored ascending.
    let mut last_count = 0;
    for (line, point) in angles.iter().zip(curve.points.iter().rev()) {
        let phi: f64 = field(line, "phi_deg").unwrap().parse().unwrap();
        assert!(
            (phi - point.state.phi.to_degrees()).abs() <= 1e-9,
            "{phi} against {}",
            point.state.phi.to_degrees()
        );
        let count: usize = field(line, "factorisations").unwrap().parse().unwrap();
        assert!(count >= last_count, "factorisations fell at {phi}");
        last_count = count;
    }
    assert_eq!(last_count, curve.factorisations);
    let rejected = log
        .lines()
        .filter(|l| l.contains("net curve: step rejected") || l.contains("solve failed"))
        .count();
    assert_eq!(rejected, curve.rejected_steps);
    assert!(rejected > 0, "the curve has rejected steps to account for");
    let runs: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("equilibrium: interior-point run"))
        .collect();
    assert!(
        !runs.is_empty(),
        "the collapse uses the interior-point iteration"
    );
    let iterations: usize = runs
        .iter()
        .map(|l| {
            field(l, "interior_iterations")
                .unwrap()
                .parse::<usize>()
                .unwrap()
        })
        .sum();
    assert!(
        iterations >= curve.interior_iterations,
        "{iterations} logged against {} counted",
        curve.interior_iterations
    );
}
