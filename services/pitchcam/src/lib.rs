//! The `pitchcam` command line: `run` starts and supervises a pipeline and reports its
//! latency; `bench` measures the transport.

pub mod report;
pub mod supervise;

pub use report::Report;
pub use supervise::{RunOptions, Supervisor};
