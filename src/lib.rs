//! meshdeploy: deployment dynamics of mesh reflector antennas (AstroMesh-type ring truss
//! with front net, rear net and tension ties).
//!
//! Layers point inward: [`model`] is the physics (pure, synchronous, no I/O); [`engine`]
//! turns a job into a result with progress and cancellation; the command line in [`cli`]
//! is a thin adapter over both. The service puts the engine behind a persisted job queue:
//! [`store`] (SQLite or PostgreSQL), [`service`] (workers, cache, progress, cancellation)
//! and [`api`] (REST and gRPC), started by `meshdeploy serve`.

pub mod api;
pub mod cli;
pub mod engine;
pub mod model;
pub mod service;
pub mod store;
