use std::process::ExitCode;

use clap::Parser;
use pitchcam_runtime::service::{ServiceArgs, run_service};

/// Publishes frames from a video file, a stream or the simulator into shared memory
/// (service `pitchcam/<camera>/frames`): a live source at its own pace, stamped with its own
/// clock; a file or the simulator at its frame rate (source.pace).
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
