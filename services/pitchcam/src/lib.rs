//! The `pitchcam` command line: `run` starts and supervises a pipeline and reports its
//! latency; `bench` measures the transport.

pub mod report;
pub mod sim;
pub mod supervise;

pub use report::Report;
pub use supervise::{RunOptions, Supervisor};

/// Parses `WIDTHxHEIGHT`.
pub fn parse_size(text: &str) -> Result<(u32, u32), String> {
    let (w, h) = text
        .split_once('x')
        .ok_or_else(|| format!("{text:?}: expected WIDTHxHEIGHT, e.g. 1280x720"))?;
    let n = |s: &str| s.parse::<u32>().map_err(|e| format!("{text:?}: {e}"));
    Ok((n(w)?, n(h)?))
}
