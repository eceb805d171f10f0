use std::process::ExitCode;

use clap::Parser;
use pitchcam_runtime::service::{ServiceArgs, run_service};

/// The bridge: carries the pipeline's small messages (features, tracks, commands, pose,
/// programme) between this host's iceoryx2 topics and Zenoh, as `[bridge]` of the
/// configuration says (see config/bridge-camera.toml and config/bridge-control.toml). Frames
/// never cross.
#[derive(Debug, Parser)]
#[command(name = "pitchcam-bridge", version)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    run_service("pitchcam-bridge", cli.service, pitchcam_bridge::run)
}
