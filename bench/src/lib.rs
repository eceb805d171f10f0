//! pitchcam benchmarks. Each writes JSON and measures its baseline in the same run, so that
//! ratios, not absolute figures from a shared machine, carry the result.

pub mod cameras;
pub mod framing;
pub mod models;
pub mod render;
pub mod tracking;
pub mod transport;
pub mod vision;
