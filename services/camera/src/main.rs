use std::process::ExitCode;

use clap::Parser;
use pitchcam_runtime::service::{ServiceArgs, run_service_with};

/// The camera controller: subscribes to a camera's PTZ commands, drives the configured
/// backend (the simulated PTZ head, or a camera over VISCA over IP), and records the latency
/// of every frame from capture to command received. It may be started and stopped while the
/// pipeline runs.
#[derive(Debug, Parser)]
#[command(name = "pitchcam-camera", version)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
    /// The head to drive: `sim` (the simulated head) or `visca` (a camera at --addr);
    /// overrides `camera_head.backend`.
    #[arg(long)]
    backend: Option<String>,
    /// The VISCA camera's HOST:PORT; overrides `camera_head.visca.addr`.
    #[arg(long, value_name = "HOST:PORT")]
    addr: Option<String>,
    /// With the sim backend: answer VISCA controllers on HOST:PORT; overrides
    /// `camera_head.visca.listen`.
    #[arg(long, value_name = "HOST:PORT")]
    visca_listen: Option<String>,
    /// The camera profile, a built-in name or a file; overrides `camera_head.profile`.
    #[arg(long)]
    profile: Option<String>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let Cli {
        service,
        backend,
        addr,
        visca_listen,
        profile,
    } = cli;
    run_service_with(
        "pitchcam-camera",
        service,
        |config| {
            let h = &mut config.camera_head;
            if let Some(b) = backend {
                h.backend = b;
            }
            if addr.is_some() {
                h.visca.addr = addr;
            }
            if visca_listen.is_some() {
                h.visca.listen = visca_listen;
            }
            if let Some(p) = profile {
                h.profile = p;
            }
        },
        pitchcam_camera::run,
    )
}
