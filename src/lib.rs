//! meshdeploy: deployment dynamics of mesh reflector antennas (AstroMesh-type ring truss
//! with front net, rear net and tension ties).
//!
//! The workspace's crates are its layers, and each points inward only:
//! `meshdeploy-model` is the physics (pure, synchronous, no I/O or service crates),
//! `meshdeploy-engine` turns a job into a result with progress and cancellation, and
//! `meshdeploy-service` puts the engine behind a persisted job queue (store, workers,
//! REST and gRPC). This crate is the `meshdeploy` command line over all three; it
//! re-exports them under their layer names ([`model`], [`engine`], [`store`], [`service`],
//! [`api`], and [`client`] for talking to a running server) so that one path names each
//! layer.

pub mod cli;

pub use meshdeploy_engine as engine;
pub use meshdeploy_model as model;
pub use meshdeploy_service::{api, auth, client, service, store, tls};
