use std::process::ExitCode;

use clap::Parser;
use pitchcam_runtime::service::{ServiceArgs, run_service};

/// Subscribes to a camera's features and frames and publishes the players' tracks for each
/// frame (service `pitchcam/<camera>/tracks`): a particle filter per player.
#[derive(Debug, Parser)]
#[command(name = "pitchcam-tracking", version)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    run_service(
        "pitchcam-tracking",
        cli.service,
        pitchcam_tracking::worker::run,
    )
}
