//! The engine's tests, as one test binary (they build without the service): the physics
//! core against independent computations ([`physics`]) and jobs with a cable net
//! ([`net`]). `cargo test --release -p meshdeploy-engine --test engine`.

mod net;
mod physics;
