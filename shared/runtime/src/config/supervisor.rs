//! `[supervisor]`: how `pitchcam run` starts, restarts and stops its processes.

use serde::{Deserialize, Serialize};

use super::ConfigError;
use super::check::{check_count, check_range};

/// How `pitchcam run` supervises its processes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// How long a process may take to announce it is ready.
    pub ready_timeout_ms: u64,
    /// After the source ends, how long the workers may take to finish the frames in flight.
    pub drain_timeout_ms: u64,
    /// After SIGTERM, how long a process may take to exit before it is killed.
    pub stop_timeout_ms: u64,
    /// Start a process again when it exits before the end of the stream, at most this many
    /// times per process within `restart_window_secs`; one more and it has failed for good.
    pub max_restarts: u32,
    /// The window the restart limit counts in: a match-long run survives sporadic crashes,
    /// a process that keeps crashing is given up.
    pub restart_window_secs: f64,
    /// The longest a stage may stall (paused, descheduled, slow) before its input buffer of
    /// features, commands, poses or tracks overflows: each buffer holds this long of the
    /// source's frames (at least 64 messages). What overflows is counted as `overflowed`.
    pub longest_stall_secs: f64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            ready_timeout_ms: 15_000,
            drain_timeout_ms: 5_000,
            stop_timeout_ms: 3_000,
            max_restarts: 3,
            restart_window_secs: 60.0,
            longest_stall_secs: 2.0,
        }
    }
}

impl SupervisorConfig {
    /// Every timeout at least 1 ms (0 would fail every start) and at most 10 minutes (a
    /// deadline `now + timeout` never overflows), and a bounded restart limit.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (key, value) in [
            ("supervisor.ready_timeout_ms", self.ready_timeout_ms),
            ("supervisor.drain_timeout_ms", self.drain_timeout_ms),
            ("supervisor.stop_timeout_ms", self.stop_timeout_ms),
        ] {
            check_count(key, value, 1..=600_000)?;
        }
        // A soak asks for as many as 100000 in its window.
        check_count("supervisor.max_restarts", self.max_restarts, 0..=1_000_000)?;
        check_range(
            "supervisor.restart_window_secs",
            self.restart_window_secs,
            1.0..=86_400.0,
        )?;
        check_range(
            "supervisor.longest_stall_secs",
            self.longest_stall_secs,
            0.1..=60.0,
        )?;
        Ok(())
    }
}
