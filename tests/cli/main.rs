//! The `meshdeploy` binary end to end, as one test binary: `run` and the server commands
//! without a server ([`run`]), the net commands ([`net`]), `plan` ([`plan`]) and the API
//! keys ([`keys`]).
//!
//! `cargo test --release --test cli`.

mod keys;
mod net;
mod plan;
mod run;
