//! The network front ends over [`crate::service`]: REST ([`rest`], axum) and gRPC
//! ([`grpc`], tonic). Both are thin adapters; each maps the service's errors once.

pub mod grpc;
pub mod rest;
pub mod server;
