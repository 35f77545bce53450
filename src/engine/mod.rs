//! A job spec in, a result out, with progress and cancellation.

pub mod output;
