//! The engine's tests, as one test binary (they build without the service): the physics
//! core against independent computations ([`physics`]), jobs with a cable net ([`net`])
//! and planned motions run as jobs ([`plan`]).
//! `cargo test --release -p meshdeploy-engine --test engine`.

mod net;
mod physics;
mod plan;
