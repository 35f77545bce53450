//! The network front ends over [`crate::service`]: REST ([`rest`], axum), the web
//! dashboard on it ([`dashboard`]) and gRPC ([`grpc`], tonic). Both are thin adapters; each builds its errors from the one table of
//! error codes ([`codes`]).

pub mod codes;
pub mod dashboard;
pub mod grpc;
pub mod openapi;
pub mod rest;
pub mod server;
pub mod studies;
