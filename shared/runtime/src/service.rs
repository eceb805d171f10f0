//! The common entry point of the service binaries: parse the shared options, start tracing,
//! load the configuration, run the stage, write its counters, map the error to an exit code.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use pitchcam_messages::CameraId;

use crate::config::PipelineConfig;
use crate::stats::ServiceStats;

/// Options every service binary takes.
#[derive(Debug, Clone, clap::Args)]
pub struct ServiceArgs {
    /// Pipeline configuration file (TOML).
    #[arg(long, default_value = "config/demo.toml")]
    pub config: PathBuf,
    /// Camera id, overriding the configuration's `camera`.
    #[arg(long)]
    pub camera: Option<String>,
    /// Write this service's counters as JSON to this file when it stops.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    /// Print "ready" on standard output once every port is open (used by `pitchcam run`).
    #[arg(long)]
    pub announce_ready: bool,
}

/// What a stage's `run` gets.
#[derive(Debug)]
pub struct ServiceContext {
    /// The binary's name, also its iceoryx2 node name.
    pub name: &'static str,
    pub config: PipelineConfig,
    pub camera: CameraId,
    announce_ready: bool,
}

impl ServiceContext {
    pub fn new(name: &'static str, config: PipelineConfig) -> Result<Self, crate::ConfigError> {
        let camera = config.camera_id()?;
        Ok(Self {
            name,
            config,
            camera,
            announce_ready: false,
        })
    }

    /// Tells the supervisor that every port is open and the stage is waiting for input.
    pub fn announce_ready(&self) {
        if self.announce_ready {
            let mut out = std::io::stdout().lock();
            // The supervisor treats a missing line as a failed start; nothing more to do here.
            let _ = writeln!(out, "ready").and_then(|()| out.flush());
        }
    }
}

/// Starts tracing on standard error; the level comes from `PITCHCAM_LOG` (default `info`).
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("PITCHCAM_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// Prints an error and its causes the way every pitchcam binary does.
pub fn print_error(name: &str, error: &dyn std::error::Error) {
    let mut text = format!("{name}: error: {error}");
    let mut cause = error.source();
    while let Some(c) = cause {
        text.push_str(&format!("\n  caused by: {c}"));
        cause = c.source();
    }
    eprintln!("{text}");
}

/// Runs a service stage as a process: exit code 0 on success, 2 for a configuration error,
/// 1 for any other error.
pub fn run_service<E, F>(name: &'static str, args: ServiceArgs, run: F) -> ExitCode
where
    E: std::error::Error,
    F: FnOnce(&ServiceContext) -> Result<ServiceStats, E>,
{
    init_tracing();
    let context = match load(name, &args) {
        Ok(c) => c,
        Err(e) => {
            print_error(name, &e);
            return ExitCode::from(2);
        }
    };
    match run(&context) {
        Ok(stats) => {
            tracing::info!(
                received = stats.received,
                published = stats.published,
                skipped = stats.skipped,
                "stopped"
            );
            if let Some(path) = &args.stats
                && let Err(e) = stats.write_json(path)
            {
                eprintln!(
                    "{name}: error: cannot write stats to {}: {e}",
                    path.display()
                );
                return ExitCode::FAILURE;
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            print_error(name, &e);
            ExitCode::FAILURE
        }
    }
}

fn load(name: &'static str, args: &ServiceArgs) -> Result<ServiceContext, crate::ConfigError> {
    let mut config = PipelineConfig::load(&args.config)?;
    if let Some(camera) = &args.camera {
        config.camera = camera.clone();
    }
    let mut context = ServiceContext::new(name, config)?;
    context.announce_ready = args.announce_ready;
    Ok(context)
}
