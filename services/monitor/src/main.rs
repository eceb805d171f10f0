use std::process::ExitCode;

use clap::Parser;
use pitchcam_runtime::service::{ServiceArgs, run_service};

/// Draws the pipeline's view (pitch outline, players, tracks, flow, shot, cut, the robot's
/// command and the latency) over the newest frame, a few times a second, and serves it as
/// MJPEG with a small HTML page (monitor.listen), or writes it to a file (monitor.record).
#[derive(Debug, Parser)]
#[command(name = "pitchcam-monitor", version)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    run_service("pitchcam-monitor", cli.service, pitchcam_monitor::run)
}
