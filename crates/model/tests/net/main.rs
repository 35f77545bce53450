//! The net's integration tests, one module by subject, in one test binary (linking
//! dominates their build): closed forms, generated nets, form finding, slopes, the
//! continuation, the collapse through the interior point, and the trace.
//!
//! The case of about 1e5 elements (form finding of the largest benchmark net, about 2 s in a
//! release build and far longer in a debug one)
//! is ignored by default; run it with
//! `cargo test --release -p meshdeploy-model --test net -- --include-ignored`.

mod closed_form;
mod common;
mod continuation;
mod form_finding;
mod generate;
mod interior_point;
mod slopes;
mod trace;
mod variations;
