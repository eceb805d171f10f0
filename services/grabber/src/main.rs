use std::process::ExitCode;

use clap::Parser;
use pitchcam_runtime::service::{ServiceArgs, run_service};

/// Publishes frames from a video file, a stream or the simulator into shared memory
/// (service `pitchcam/<camera>/frames`), paced at the source's frame rate.
#[derive(Debug, Parser)]
#[command(name = "pitchcam-grabber", version)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    run_service("pitchcam-grabber", cli.service, pitchcam_grabber::run)
}
