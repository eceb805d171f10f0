//! Runtime helpers shared by every pitchcam process: the monotonic clock every timestamp comes
//! from, latency statistics, the typed pipeline configuration, iceoryx2 node setup and the
//! common entry point of the service binaries.

pub mod clock;
pub mod config;
pub mod files;
pub mod instant_timer;
pub mod ipc;
pub mod latency;
pub mod ratelimit;
pub mod sched;
pub mod service;
pub mod start_gate;
pub mod stats;
pub mod worker;

pub use clock::monotonic_ns;
pub use config::{ConfigError, PipelineConfig};
pub use latency::{LatencyHistogram, LatencySummary};
pub use stats::ServiceStats;

/// Parses `WIDTHxHEIGHT`.
pub fn parse_size(text: &str) -> Result<(u32, u32), String> {
    let (w, h) = text
        .split_once('x')
        .ok_or_else(|| format!("{text:?}: expected WIDTHxHEIGHT, e.g. 1280x720"))?;
    let n = |s: &str| s.parse::<u32>().map_err(|e| format!("{text:?}: {e}"));
    Ok((n(w)?, n(h)?))
}
