//! meshdeploy: deployment dynamics of mesh reflector antennas (AstroMesh-type ring truss
//! with front net, rear net and tension ties).
//!
//! Layers point inward: [`model`] is the physics (pure, synchronous, no I/O); [`engine`]
//! turns a job into a result with progress and cancellation; the command line in [`cli`]
//! is a thin adapter over both.

pub mod api;
pub mod cli;
pub mod engine;
pub mod model;
pub mod service;
pub mod store;
