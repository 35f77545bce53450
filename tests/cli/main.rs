//! The `meshdeploy` binary end to end, as one test binary: `run` and the server commands
//! without a server ([`run`]), the net commands ([`net`]) and `plan` ([`plan`]).
//!
//! `cargo test --release --test cli`.

mod net;
mod plan;
mod run;
