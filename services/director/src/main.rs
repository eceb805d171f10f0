use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// The director: reads the master view's tracks and every camera's features and pose, and
/// publishes the programme (the camera on air, since when, and why) on `pitchcam/programme`.
/// A camera whose pipeline is down is never put on air.
#[derive(Debug, Parser)]
#[command(name = "pitchcam-director", version)]
struct Cli {
    /// The director's configuration (see config/director.toml).
    #[arg(long)]
    config: PathBuf,
    /// Write what the director did here as JSON when it stops.
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Log each cut here, CSV, as it happens.
    #[arg(long)]
    programme_log: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let _log = pitchcam_runtime::service::init_tracing();
    let result =
        pitchcam_director::live::run(&cli.config, cli.programme_log.as_deref()).and_then(|stats| {
            if let Some(path) = &cli.stats {
                pitchcam_director::live::write_stats(path, &stats)?;
            }
            tracing::info!(cuts = stats.cuts, steps = stats.steps, ended = %stats.ended, "stopped");
            Ok(())
        });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            pitchcam_runtime::service::print_error("pitchcam-director", &e);
            ExitCode::from(2)
        }
    }
}
