//! The service end to end, as one test binary (one link of the service for all of them):
//! the store's queue semantics on SQLite and PostgreSQL, the REST and gRPC APIs against a
//! real server with the test engine, the real engine through every front end, durability
//! across restarts of the binary, several instances scaling out on PostgreSQL, and TLS on
//! both ports.
//!
//! `cargo test --release --test service` runs them; `-- store::` (or `rest::`, `browser::`,
//! `grpc::`, `openapi::`, `net_state::`, `physics::`, `restart::`, `scale_out::`, `storage::`,
//! `isolation::`, `outage::`, `studies::`, `tenants::`, `tls::`) one subject.

mod common;

mod auth;
mod browser;
mod grpc;
mod isolation;
mod net_state;
mod openapi;
mod outage;
mod physics;
mod rest;
mod restart;
mod scale_out;
mod storage;
mod store;
mod studies;
mod tenants;
mod tls;
