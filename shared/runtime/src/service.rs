//! The common entry point of the service binaries: parse the shared options, start tracing,
//! load the configuration, create the process's iceoryx2 node, run the stage, keep its
//! counters on its live board, write them at the end, map the error to an exit code.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;
use pitchcam_messages::{CameraId, LiveCounters, LiveError, LiveWriter};

use crate::config::PipelineConfig;
use crate::ipc::NodeSetupError;
use crate::stats::ServiceStats;

/// Exit code of a bad configuration or command line.
pub const EXIT_CONFIG: u8 = 2;
/// Exit code of a source that failed for good (missing, truncated, unreachable): starting
/// the process again would not help, so the supervisor does not.
pub const EXIT_SOURCE_FAILED: u8 = 3;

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
    /// Keep this process's counters, live, on this iceoryx2 blackboard (created by
    /// `pitchcam run` for each process it starts).
    #[arg(long, value_name = "SERVICE")]
    pub live: Option<String>,
    /// Carry on from a previous incarnation of this process, whose live board this is: the
    /// grabber continues with the next frame, the camera finds the head where it was.
    #[arg(long, value_name = "SERVICE")]
    pub resume_from: Option<String>,
    /// Once ready, hold until this iceoryx2 event says go (`pitchcam run` gives it to each
    /// camera's grabber when it starts several cameras, so that their frames begin
    /// together; see `pitchcam_runtime::start_gate`). Only the grabber holds.
    #[arg(long, value_name = "SERVICE")]
    pub start_gate: Option<String>,
}

/// What a stage's `run` gets.
#[derive(Debug)]
pub struct ServiceContext {
    /// The binary's name, also its iceoryx2 node name.
    pub name: &'static str,
    pub config: PipelineConfig,
    pub camera: CameraId,
    /// When this process serves the robot's own view (`--camera` is
    /// `camera_head.view_camera`): the pipeline's camera, whose head reports the pose.
    pub head_camera: Option<CameraId>,
    /// This process's iceoryx2 node.
    pub node: Node<ipc::Service>,
    /// The previous incarnation's last counters, when this process carries on from one.
    pub resumed: Option<LiveCounters>,
    /// Where the counters go at the end (`--stats`).
    pub stats_path: Option<PathBuf>,
    /// The run's start gate, when it holds its cameras until every one is ready
    /// (`--start-gate`).
    pub start_gate: Option<String>,
    announce_ready: bool,
    live: Option<LiveWriter>,
}

/// Why a service could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error(transparent)]
    Config(#[from] crate::ConfigError),
    #[error(transparent)]
    Node(#[from] NodeSetupError),
    #[error(transparent)]
    Live(#[from] LiveError),
}

impl ServiceContext {
    pub fn new(name: &'static str, config: PipelineConfig) -> Result<Self, StartError> {
        let camera = config.camera_id()?;
        // Every process of a pipeline reads the same configuration, so every one opens the
        // message topics with the same buffer depth.
        pitchcam_messages::set_message_buffer(config.message_buffer());
        pitchcam_messages::set_frame_readers(config.frame_readers());
        let node = crate::ipc::node(name)?;
        Ok(Self {
            name,
            config,
            camera,
            head_camera: None,
            node,
            resumed: None,
            stats_path: None,
            start_gate: None,
            announce_ready: false,
            live: None,
        })
    }

    /// Puts the counters on the live board, if the process has one (a few hundred
    /// nanoseconds: a copy into shared memory).
    pub fn publish_live(&self, stats: &ServiceStats) {
        if let Some(live) = &self.live {
            live.write(stats.live());
        }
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
pub fn init_tracing() -> LogGuard {
    let filter = tracing_subscriber::EnvFilter::try_from_env("PITCHCAM_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    // Log lines go through a bounded queue to a writer thread: a standard error that blocks
    // (a supervisor or terminal that does not read it) never holds up the frame path; lines
    // that do not fit are dropped and counted.
    let (writer, guard) = tracing_appender::non_blocking::NonBlockingBuilder::default()
        .lossy(true)
        .buffered_lines_limit(LOG_QUEUE_LINES)
        .thread_name("log-writer")
        .finish(std::io::stderr());
    let dropped = writer.error_counter();
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(writer)
        // A closed standard error (the supervisor died) must not become a panic.
        .log_internal_errors(false)
        .try_init();
    LogGuard {
        _guard: guard,
        dropped,
    }
}

/// Log lines a process may be behind by before it drops them.
pub const LOG_QUEUE_LINES: usize = 4096;

/// Keeps the log writer thread until the process ends (dropping it flushes what is queued),
/// and counts the lines dropped.
#[derive(Debug)]
pub struct LogGuard {
    _guard: tracing_appender::non_blocking::WorkerGuard,
    dropped: tracing_appender::non_blocking::ErrorCounter,
}

impl LogGuard {
    /// Log lines dropped because standard error was not read fast enough.
    pub fn dropped_lines(&self) -> usize {
        self.dropped.dropped_lines()
    }
}

/// Prints an error and its causes the way every pitchcam binary does. A standard error that
/// is gone (the supervisor died) is not a reason to panic: the text goes nowhere.
pub fn print_error(name: &str, error: &dyn std::error::Error) {
    let mut text = format!("{name}: error: {error}");
    let mut cause = error.source();
    while let Some(c) = cause {
        text.push_str(&format!("\n  caused by: {c}"));
        cause = c.source();
    }
    let _ = writeln!(std::io::stderr(), "{text}");
}

/// What a stage's error says about its exit code.
pub trait ExitKind {
    /// The exit code: [`EXIT_SOURCE_FAILED`] for a source that failed for good, 1 otherwise.
    fn exit_code(&self) -> u8 {
        1
    }
}

/// Runs a service stage as a process: exit code 0 on success, 2 for a configuration error,
/// what the error's [`ExitKind`] says otherwise.
pub fn run_service<E, F>(name: &'static str, args: ServiceArgs, run: F) -> ExitCode
where
    E: std::error::Error + ExitKind,
    F: FnOnce(&ServiceContext) -> Result<ServiceStats, E>,
{
    run_service_with(name, args, |_| {}, run)
}

/// As [`run_service`], with the process's own command-line options applied to the
/// configuration (which is then checked again) before it starts.
pub fn run_service_with<E, F>(
    name: &'static str,
    args: ServiceArgs,
    adjust: impl FnOnce(&mut PipelineConfig),
    run: F,
) -> ExitCode
where
    E: std::error::Error + ExitKind,
    F: FnOnce(&ServiceContext) -> Result<ServiceStats, E>,
{
    let log = init_tracing();
    crate::ipc::owner_only_files();
    let context = match load(name, &args, adjust) {
        Ok(c) => c,
        Err(e) => {
            print_error(name, &e);
            return ExitCode::from(match e {
                StartError::Config(_) => EXIT_CONFIG,
                _ => 1,
            });
        }
    };
    match run(&context) {
        Ok(mut stats) => {
            context.publish_live(&stats);
            if let Some(cpu_secs) = cpu_secs() {
                stats.extra.insert("cpu_secs".into(), cpu_secs);
            }
            let dropped = log.dropped_lines();
            if dropped > 0 {
                stats
                    .extra
                    .insert("log_lines_dropped".into(), dropped as f64);
                tracing::warn!(
                    dropped,
                    "log lines were dropped: standard error was not read"
                );
            }
            tracing::info!(
                received = stats.received,
                published = stats.published,
                skipped = stats.skipped,
                "stopped"
            );
            if let Some(path) = &args.stats
                && let Err(e) = stats.write_json(path)
            {
                let _ = writeln!(
                    std::io::stderr(),
                    "{name}: error: cannot write stats to {}: {e}",
                    path.display()
                );
                return ExitCode::FAILURE;
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            print_error(name, &e);
            ExitCode::from(e.exit_code())
        }
    }
}

fn load(
    name: &'static str,
    args: &ServiceArgs,
    adjust: impl FnOnce(&mut PipelineConfig),
) -> Result<ServiceContext, StartError> {
    let mut config = PipelineConfig::load(&args.config)?;
    adjust(&mut config);
    config.validate()?;
    // After the check: the robot's vision worker runs as camera `view_camera`, which the
    // pipeline's configuration must keep apart from its own camera. The id itself is
    // checked when the context is made.
    let mut head_camera = None;
    if let Some(camera) = &args.camera {
        if *camera == config.camera_head.view_camera && *camera != config.camera {
            head_camera = Some(config.camera_id()?);
        }
        config.camera = camera.clone();
    }
    let mut context = ServiceContext::new(name, config)?;
    context.head_camera = head_camera;
    context.announce_ready = args.announce_ready;
    context.stats_path = args.stats.clone();
    context.start_gate = args.start_gate.clone();
    if let Some(board) = &args.resume_from {
        let resumed = pitchcam_messages::live::read_board(&context.node, board)?;
        tracing::info!(
            board,
            last_sequence = resumed.sequences().map(|s| s.1),
            "carrying on from the previous process"
        );
        context.resumed = Some(resumed);
    }
    if let Some(board) = &args.live {
        context.live = Some(LiveWriter::open(&context.node, board)?);
    }
    Ok(context)
}

/// The CPU time this process has used, user and system, seconds (its every thread).
fn cpu_secs() -> Option<f64> {
    let usage = nix::sys::resource::getrusage(nix::sys::resource::UsageWho::RUSAGE_SELF).ok()?;
    let secs = |t: nix::sys::time::TimeVal| t.tv_sec() as f64 + t.tv_usec() as f64 / 1e6;
    Some(secs(usage.user_time()) + secs(usage.system_time()))
}
