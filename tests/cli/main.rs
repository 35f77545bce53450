//! The `meshdeploy` binary end to end, as one test binary: `run` and the server commands
//! without a server ([`run`]), `run --plot` and its CSV ([`plot`]), the net commands
//! ([`net`]), `plan` ([`plan`]), design studies ([`study`]), the API keys ([`keys`]) and
//! the TLS options ([`tls`]).
//!
//! `cargo test --release --test cli`.

mod keys;
mod net;
mod plan;
mod plot;
mod run;
mod study;
mod tls;
