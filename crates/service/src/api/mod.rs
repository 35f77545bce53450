//! The network front ends over [`crate::service`]: REST ([`rest`], axum) and gRPC
//! ([`grpc`], tonic). Both are thin adapters; each builds its errors from the one table of
//! error codes ([`codes`]).

pub mod codes;
pub mod grpc;
pub mod openapi;
pub mod rest;
pub mod server;
