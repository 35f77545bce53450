//! The `meshdeploy` binary end to end, as one test binary: `run` and the server commands
//! without a server ([`run`]), and the net commands ([`net`]).
//!
//! `cargo test --release --test cli`.

mod net;
mod run;
