use std::process::ExitCode;

use clap::Parser;
use pitchcam_runtime::service::{ServiceArgs, run_service};

/// Subscribes to a camera's frames and publishes features for each
/// (service `pitchcam/<camera>/features`): pitch fraction and the optical flow of pitch points.
#[derive(Debug, Parser)]
#[command(name = "pitchcam-vision", version)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    run_service("pitchcam-vision", cli.service, pitchcam_vision::run)
}
