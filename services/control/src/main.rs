use std::process::ExitCode;

use clap::Parser;
use pitchcam_runtime::service::{ServiceArgs, run_service};

/// Subscribes to a camera's features and publishes a PTZ command for each
/// (service `pitchcam/<camera>/commands`), through the inverse model.
#[derive(Debug, Parser)]
#[command(name = "pitchcam-control", version)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    run_service("pitchcam-control", cli.service, pitchcam_control::run)
}
