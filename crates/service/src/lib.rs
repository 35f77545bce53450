//! The meshdeploy service: the engine of `meshdeploy-engine` behind a persisted job queue.
//!
//! [`store`] keeps jobs and results (one trait; SQLite and PostgreSQL behind it),
//! [`service`] runs the worker pool, the result cache, progress and cancellation, and
//! [`api`] puts REST (axum) and gRPC (tonic) in front of it. Nothing here computes physics:
//! the service reaches the engine through one trait, [`service::Engine`]. [`client`] talks
//! to a running server over both front ends. [`auth`] defines API keys, which the store
//! keeps as hashes. [`tls`] puts both front ends and both clients on TLS (rustls).

pub mod api;
pub mod auth;
pub mod client;
pub mod service;
pub mod store;
pub mod tls;
