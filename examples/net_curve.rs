//! Full deployment curve of a generated net of the paper's family (`bays = 6 (R+1)`, 4.8 m
//! aperture, F = 1.5 m), printing its size, time and solver figures; for peak-memory
//! measurements (`/usr/bin/time -v cargo run --release --example net_curve -- 68`).
//! `NET_TRACE=1` also prints the continuation's debug events (each solved angle with its
//! energy, slope, slack elements, iterations and the factorisations so far; each rejected
//! step and why; each interior-point run; `NET_TRACE=2` each interior-point iteration too);
//! the service and the CLI log the same events
//! under `RUST_LOG=meshdeploy_model::net=debug`. `NET_SPLIT_MIN_FREE=N` sets
//! `SolverOptions::split_min_free` (0 splits any net in two domains, a large number none);
//! `NET_ESTIMATE=quintic` runs the step control with `ErrorEstimate::Quintic`.

use std::time::Instant;

use meshdeploy::model::net::{
    CurveOptions, EquilibriumSolver, ErrorEstimate, GenerateSpec, NoObserver, RestLengths,
    SolverOptions, deployment_curve, generate_form_found,
};
use meshdeploy::model::truss::{Truss, TrussParams};

fn main() {
    let rings: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(2);
    let bays = 6 * (rings + 1);
    let mut p = TrussParams::paper_18_bay();
    p.bays = bays;
    p.longeron_length = 4.8 * (std::f64::consts::PI / bays as f64).sin();
    let truss = match Truss::new(p) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    let mut spec = GenerateSpec::paper(bays);
    spec.rings = rings;
    let t0 = Instant::now();
    let (file, report) = match generate_form_found(&truss, &spec) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let t_ff = t0.elapsed();
    // NET_TRACE=1 prints the continuation's debug events on stderr: every solved angle
    // (with the factorisations so far), every rejected step and every interior-point run.
    // NET_TRACE=2 adds every interior-point iteration (its complementarity, affine step,
    // centring, step and slack count).
    if let Some(level) = std::env::var_os("NET_TRACE") {
        let filter = if level == "2" {
            "meshdeploy_model::net=trace"
        } else {
            "meshdeploy_model::net=debug"
        };
        tracing_subscriber::fmt()
            .with_writer(std::io::stderr)
            .with_env_filter(tracing_subscriber::EnvFilter::new(filter))
            .init();
    }
    let run = || -> Result<(), String> {
        let net = file
            .compile(bays, RestLengths::Required)
            .map_err(|e| e.to_string())?;
        let mut options = SolverOptions::default();
        if let Some(v) = std::env::var("NET_SPLIT_MIN_FREE")
            .ok()
            .and_then(|v| v.parse().ok())
        {
            options.split_min_free = v;
        }
        let mut solver =
            EquilibriumSolver::new(&net, &truss, options).map_err(|e| e.to_string())?;
        let mut x: Vec<f64> = net
            .free_positions
            .iter()
            .flat_map(|p| [p.x, p.y, p.z])
            .collect();
        let t1 = Instant::now();
        let curve = deployment_curve(
            &mut solver,
            &mut x,
            &{
                let mut c = CurveOptions::default();
                if std::env::var("NET_ESTIMATE").as_deref() == Ok("quintic") {
                    c.error_estimate = ErrorEstimate::Quintic;
                }
                c
            },
            &[],
            &mut NoObserver,
        )
        .map_err(|e| e.to_string())?;
        let (nnz, lnnz) = solver.sparsity();
        println!(
            "rings {rings} bays {bays} elements {} free nodes {} | form finding {:.3} s, front RMS {:.2e} m | curve {:.3} s, {} angles, {} factorisations ({:.2}/angle), {} Newton iterations, {} rejected, {} inexact, max residual {:.2e} N | nnz(H) {nnz}, nnz(L) {lnnz}, {:.3e} flops per factorisation, separator {} dofs",
            net.elements.len(),
            net.free_count(),
            t_ff.as_secs_f64(),
            report.front_rms.unwrap_or(f64::NAN),
            t1.elapsed().as_secs_f64(),
            curve.points.len(),
            curve.factorisations,
            curve.factorisations_per_angle(),
            curve.newton_iterations,
            curve.rejected_steps,
            curve.inexact_angles,
            curve
                .points
                .iter()
                .map(|p| p.state.max_residual)
                .fold(0.0, f64::max),
            solver.factor_flops(),
            solver.separator_dofs(),
        );
        Ok(())
    };
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
