//! The time limits of the service tests, in one place. Each is generous for a loaded
//! 2-core machine running several test binaries at once: a limit that is reached means
//! something hangs, not that the machine is slow.

use std::time::Duration;

/// How long a job may take to reach a state a test waits for: the slowest such job is a
/// paper example of a few thousand samples (well under a second alone), or a job taken
/// over after a lease of 1 s expires.
pub const WAIT_LIMIT: Duration = Duration::from_secs(60);

/// Interval between two polls of a job's state.
pub const POLL: Duration = Duration::from_millis(20);

/// How long `meshdeploy serve` may take from its start to its `listening` line (opening
/// and migrating the database).
pub const START_LIMIT: Duration = Duration::from_secs(60);

/// How long a server may take to exit after SIGKILL or SIGTERM (a checkpoint on SIGTERM
/// is one store write).
pub const EXIT_LIMIT: Duration = Duration::from_secs(60);
