//! The service end to end, as one test binary (one link of the service for all of them):
//! the store's queue semantics on SQLite and PostgreSQL, the REST and gRPC APIs against a
//! real server with the test engine, the real engine through every front end, durability
//! across restarts of the binary, several instances scaling out on PostgreSQL, and TLS on
//! both ports.
//!
//! `cargo test --release --test service` runs them; `-- store::` (or `rest::`, `grpc::`,
//! `openapi::`, `physics::`, `restart::`, `scale_out::`, `storage::`, `isolation::`, `outage::`,
//! `tenants::`, `tls::`) one subject.

mod common;

mod auth;
mod grpc;
mod isolation;
mod openapi;
mod outage;
mod physics;
mod rest;
mod restart;
mod scale_out;
mod storage;
mod store;
mod tenants;
mod tls;
