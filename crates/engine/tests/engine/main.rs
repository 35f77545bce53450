//! The engine's tests, as one test binary (they build without the service): the physics
//! core against independent computations ([`physics`]), jobs with a cable net ([`net`]),
//! the net's state at an angle ([`net_state`]), planned motions run as jobs ([`plan`]),
//! the physical ranges of a job's fields ([`ranges`]) and the parsers over arbitrary JSON
//! ([`parsers`]).
//! `cargo test --release -p meshdeploy-engine --test engine`.

mod net;
mod net_state;
mod parsers;
mod physics;
mod plan;
mod ranges;
