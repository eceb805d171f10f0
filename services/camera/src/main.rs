use std::process::ExitCode;

use clap::Parser;
use pitchcam_runtime::service::{ServiceArgs, run_service};

/// The camera controller: subscribes to a camera's PTZ commands, drives the configured
/// backend (a simulated PTZ head), and records the latency of every frame from capture to
/// command received. It may be started and stopped while the pipeline runs.
#[derive(Debug, Parser)]
#[command(name = "pitchcam-camera", version)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    run_service("pitchcam-camera", cli.service, pitchcam_camera::run)
}
