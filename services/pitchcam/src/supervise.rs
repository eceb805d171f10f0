//! `pitchcam run`: starts each service of a pipeline as its own process, downstream first so
//! that no frame is published before its consumers listen, supervises them (a process that
//! exits before the end of the stream, however it exits, is started again and carries on;
//! the others go on), and stops them cleanly on Ctrl-C/SIGTERM or when the source ends.
//! Waiting is on events only: child exits, ready lines and signals arrive on one bounded
//! channel.
//!
//! Each process incarnation keeps its counters on a live board (an iceoryx2 blackboard) the
//! supervisor created for it, so the report accounts for every frame even after a `kill -9`.

use pitchcam_messages::clock::realtime_ns;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crossbeam::channel::{self, Receiver, Sender};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pitchcam_messages::{CameraId, LiveBoard, LiveError, live_service_name};
use pitchcam_runtime::ipc::{Claim, ClaimError};
use pitchcam_runtime::sched::Placement;
use pitchcam_runtime::service::EXIT_SOURCE_FAILED;
use pitchcam_runtime::start_gate::StartGate;
use pitchcam_runtime::{PipelineConfig, ServiceStats, monotonic_ns};

use crate::report::{ProcessRecord, Report, ServiceRun};
use crate::status_line::StatusLine;

const GRABBER: &str = "pitchcam-grabber";
const CAMERA: &str = "pitchcam-camera";

/// The name the robot's vision worker is reported under: `pitchcam-vision` on the camera
/// `camera_head.view_camera`.
pub const ROBOT_VISION: &str = "pitchcam-vision@robot";

/// The tracking worker's name.
pub const TRACKING: &str = "pitchcam-tracking";

/// The monitor's name.
pub const MONITOR: &str = "pitchcam-monitor";

/// The bridge's name.
pub const BRIDGE: &str = "pitchcam-bridge";

/// One process to start: its report name, its binary, and its extra arguments.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceSpec {
    pub label: String,
    pub binary: &'static str,
    pub args: Vec<String>,
}

impl ServiceSpec {
    pub fn new(binary: &'static str) -> Self {
        Self {
            label: binary.into(),
            binary,
            args: Vec::new(),
        }
    }

    /// The vision worker of the robot's own view.
    pub fn robot_vision(config: &PipelineConfig) -> Self {
        Self {
            label: ROBOT_VISION.into(),
            binary: "pitchcam-vision",
            args: vec!["--camera".into(), config.camera_head.view_camera.clone()],
        }
    }

    /// A pipeline's services in start order (each one's subscribers before their
    /// publisher): the bridge when `[bridge]` carries topics, the camera, control, tracking when `tracking.enabled`, the monitor when
    /// `monitor.listen` or `monitor.record` is set, vision of the robot's view when the head
    /// renders it (and control imitates), vision, and the grabber.
    pub fn pipeline(config: &PipelineConfig) -> Vec<Self> {
        let mut services = Vec::new();
        // The bridge first: it subscribes to what it exports before anything is published.
        if config.bridge.enabled() {
            services.push(Self::new(BRIDGE));
        }
        services.extend([Self::new("pitchcam-camera"), Self::new("pitchcam-control")]);
        if config.tracking.enabled {
            services.push(Self::new(TRACKING));
        }
        if config.monitor.enabled() {
            services.push(Self::new(MONITOR));
        }
        // The robot's view is analysed for anchored imitation; in policy mode it is only the
        // programme, and nothing reads its features.
        if config.camera_head.render_view
            && config.control.mode != pitchcam_runtime::config::ImitationMode::Policy
        {
            services.push(Self::robot_vision(config));
        }
        services.push(Self::new("pitchcam-vision"));
        services.push(Self::new(GRABBER));
        services
    }
}

/// Why a pipeline could not run.
#[derive(Debug, thiserror::Error)]
pub enum SuperviseError {
    #[error(
        "service binary {path} not found (build with `cargo build --release`, or pass --bin-dir)"
    )]
    MissingBinary { path: PathBuf },
    #[error("cannot start {name}: {source}")]
    Spawn {
        name: String,
        source: std::io::Error,
    },
    #[error("{name} did not become ready: {reason}")]
    NotReady { name: String, reason: String },
    #[error(transparent)]
    Gate(#[from] pitchcam_runtime::start_gate::GateError),
    #[error("cannot prepare the run directory: {0}")]
    RunDir(std::io::Error),
    #[error("cannot install signal handlers: {0}")]
    Signals(std::io::Error),
    #[error(transparent)]
    Claim(#[from] ClaimError),
    #[error(transparent)]
    Live(#[from] LiveError),
    #[error(transparent)]
    Config(#[from] pitchcam_runtime::ConfigError),
    #[error("{0}")]
    Metrics(String),
    #[error("the supervisor of camera {camera} panicked")]
    Panicked { camera: String },
    #[error("cannot start a supervisor's thread: {0}")]
    Thread(std::io::Error),
}

/// What the supervisor is told.
#[derive(Debug)]
enum Event {
    Ready {
        slot: usize,
        generation: u32,
    },
    Exited {
        slot: usize,
        generation: u32,
        pid: u32,
        status: std::io::Result<ExitStatus>,
        /// When the waiter saw the exit (CLOCK_MONOTONIC ns).
        at_ns: u64,
    },
    Signal(i32),
    /// `run_driven`'s driver has finished.
    DriverDone,
    /// The metrics server wants the page as it stands.
    Scrape(crate::metrics::Scrape),
    /// The status line wants the run's figures as they stand.
    Status(Sender<String>),
}

/// One service and its current process.
#[derive(Debug)]
struct Slot {
    name: String,
    binary: &'static str,
    args: Vec<String>,
    pid: u32,
    generation: u32,
    running: bool,
    restarts: u32,
    last_error: Arc<Mutex<Option<String>>>,
    /// Each incarnation's live board, in generation order.
    boards: Vec<LiveBoard>,
    /// Each incarnation's stats file.
    stats_files: Vec<PathBuf>,
    /// When each incarnation but the last exited (a restart follows each).
    exits_ns: Vec<u64>,
    /// When each restart happened, for the limit per window.
    restarted_at: Vec<Instant>,
    failed: bool,
    source_failed: bool,
    /// How the process is to be scheduled (`[priority]`), and how the kernel scheduled its
    /// last incarnation.
    placement: Placement,
    granted: String,
}

/// A running supervisor's metrics page, on request (another thread's).
#[derive(Debug, Clone)]
pub struct Scraper(Sender<Event>);

impl Scraper {
    /// The status line's figures as they stand; `None` once the supervisor has stopped
    /// answering (or did not within 5 s).
    pub fn status(&self) -> Option<String> {
        let (tx, rx) = channel::bounded(1);
        self.0.send(Event::Status(tx)).ok()?;
        rx.recv_timeout(Duration::from_secs(5)).ok()
    }

    /// The page as it stands; `None` once the supervisor has stopped answering.
    pub fn scrape(&self) -> Option<String> {
        let (tx, rx) = channel::bounded(1);
        self.0.send(Event::Scrape(tx)).ok()?;
        rx.recv_timeout(Duration::from_secs(5)).ok()
    }
}

/// Everything a run needs besides the configuration.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub bin_dir: PathBuf,
    /// The gate several cameras of one run start at: each grabber whose frames its own
    /// clock paces holds, ready, until every camera's pipeline has started (or failed to).
    pub start_gate: Option<Arc<StartGate>>,
}

impl RunOptions {
    /// A run of one pipeline (or of several not started together).
    pub fn new(bin_dir: PathBuf) -> Self {
        Self {
            bin_dir,
            start_gate: None,
        }
    }
}

#[derive(Debug)]
pub struct Supervisor {
    config: PipelineConfig,
    camera: CameraId,
    options: RunOptions,
    run_dir: tempfile::TempDir,
    config_path: PathBuf,
    events_tx: Sender<Event>,
    events: Receiver<Event>,
    slots: Vec<Slot>,
    records: Vec<ProcessRecord>,
    services: Vec<ServiceSpec>,
    /// The supervisor's claim on the camera id under the prefix (a lock held while it lives),
    /// and its node, which holds the live boards.
    claim: Claim,
    /// When the run started, for the report's duration, and as UTC (ns since the epoch).
    started: Instant,
    started_unix_ns: u64,
    /// The stats files as last read, by path, with their modification times.
    stats_cache: Mutex<std::collections::HashMap<PathBuf, (std::time::SystemTime, ServiceStats)>>,
    /// Whether it keeps a status line on the terminal.
    status_line: bool,
    /// The run's request against deep idle states (`priority.cpu_dma_latency_us`), when the
    /// configuration asks: held until the supervisor ends (none when refused), and what the
    /// kernel made of it.
    wake_latency: Option<(
        Option<crate::priority::WakeLatency>,
        crate::priority::WakeLatencyRecord,
    )>,
}

/// The run folders live here, one per supervisor: `pitchcam-run-*`.
const RUN_DIR_PREFIX: &str = "pitchcam-run-";
/// The file in a run folder that names the supervisor that owns it.
const PID_FILE: &str = "supervisor.pid";

/// Removes the run folders of supervisors that are gone (killed: nothing removed them). A
/// folder without a pid file is left for a minute, in case its supervisor is just starting.
fn clean_stale_run_dirs(dir: &Path) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let mut removed = 0;
    for entry in entries.flatten() {
        let name = entry.file_name();
        if !name.to_string_lossy().starts_with(RUN_DIR_PREFIX) {
            continue;
        }
        let path = entry.path();
        let owner = std::fs::read_to_string(path.join(PID_FILE))
            .ok()
            .and_then(|t| t.trim().parse::<i32>().ok());
        let stale = match owner {
            Some(pid) => !supervisor_alive(pid),
            None => entry
                .metadata()
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.elapsed().ok())
                .is_some_and(|age| age > Duration::from_secs(60)),
        };
        if stale && std::fs::remove_dir_all(&path).is_ok() {
            tracing::debug!(path = %path.display(), "removed a dead run's folder");
            removed += 1;
        }
    }
    removed
}

/// Whether `pid` is a live `pitchcam` process (not a zombie, not a reused pid).
fn supervisor_alive(pid: i32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    // The state follows the command name in parentheses: "pid (comm) S ...".
    let after = stat
        .rsplit_once(')')
        .map_or("", |(_, rest)| rest.trim_start());
    let comm = stat
        .split_once('(')
        .and_then(|(_, rest)| rest.rsplit_once(')'))
        .map_or("", |(comm, _)| comm);
    !after.starts_with('Z') && comm.starts_with("pitchcam")
}

impl Supervisor {
    /// A supervisor of the whole pipeline the configuration describes.
    pub fn new(config: PipelineConfig, options: RunOptions) -> Result<Self, SuperviseError> {
        let services = ServiceSpec::pipeline(&config);
        Self::with_services(config, options, services)
    }

    /// A supervisor of the given services (started in this order).
    pub fn with_services(
        config: PipelineConfig,
        options: RunOptions,
        services: Vec<ServiceSpec>,
    ) -> Result<Self, SuperviseError> {
        for spec in &services {
            let path = options.bin_dir.join(spec.binary);
            if !path.is_file() {
                return Err(SuperviseError::MissingBinary { path });
            }
        }
        let camera = config.camera_id()?;
        let claim = pitchcam_runtime::ipc::claim_pipeline(&config.camera)?;
        if claim.dead_nodes_cleaned > 0 {
            tracing::info!(
                nodes = claim.dead_nodes_cleaned,
                "removed the shared-memory leftovers of dead processes"
            );
        }
        let tmp = std::env::temp_dir();
        let stale = clean_stale_run_dirs(&tmp);
        if stale > 0 {
            tracing::info!(folders = stale, "removed the run folders of dead pipelines");
        }
        let run_dir = tempfile::Builder::new()
            .prefix(RUN_DIR_PREFIX)
            .tempdir_in(&tmp)
            .map_err(SuperviseError::RunDir)?;
        std::fs::write(
            run_dir.path().join(PID_FILE),
            std::process::id().to_string(),
        )
        .map_err(SuperviseError::RunDir)?;
        let config_path = run_dir.path().join("pipeline.toml");
        std::fs::write(&config_path, config.to_toml()).map_err(SuperviseError::RunDir)?;
        let (events_tx, events) = channel::bounded(64);
        Ok(Self {
            config,
            camera,
            options,
            run_dir,
            config_path,
            events_tx,
            events,
            slots: Vec::new(),
            records: Vec::new(),
            services,
            claim,
            started: Instant::now(),
            started_unix_ns: realtime_ns(),
            stats_cache: Mutex::default(),
            status_line: true,
            wake_latency: None,
        })
    }

    /// Without a status line of its own (one of several pipelines in a run).
    pub fn without_status_line(mut self) -> Self {
        self.status_line = false;
        self
    }

    /// The pipeline's camera id.
    pub fn camera_name(&self) -> String {
        self.config.camera.clone()
    }

    /// Asks this supervisor, while it runs, for its metrics page as it stands.
    pub fn scraper(&self) -> Scraper {
        Scraper(self.events_tx.clone())
    }

    /// Runs the pipeline to its end and returns the report.
    pub fn run(mut self) -> Result<Report, SuperviseError> {
        let signals_tx = self.events_tx.clone();
        let mut signals = signal_hook::iterator::Signals::new([
            signal_hook::consts::SIGINT,
            signal_hook::consts::SIGTERM,
        ])
        .map_err(SuperviseError::Signals)?;
        let signals_handle = signals.handle();
        std::thread::spawn(move || {
            for signal in signals.forever() {
                if signals_tx.send(Event::Signal(signal)).is_err() {
                    break;
                }
            }
        });

        let metrics = match self.config.metrics.addr()? {
            Some(addr) => {
                let events = self.events_tx.clone();
                let server = crate::metrics::MetricsServer::start(addr, move |reply| {
                    events.send(Event::Scrape(reply)).is_ok()
                })
                .map_err(SuperviseError::Metrics)?;
                tracing::info!(addr = %server.addr, "serving metrics at /metrics");
                Some(server)
            }
            None => None,
        };
        self.started = Instant::now();
        self.started_unix_ns = realtime_ns();
        let status = self.status_line.then(|| {
            let scraper = self.scraper();
            StatusLine::start(move || Some(scraper.status().into_iter().collect()))
        });
        let outcome = self.start_all().map(|()| self.supervise());
        if let Some(status) = status {
            status.stop();
        }
        if outcome.is_err() {
            self.stop_all();
        }
        signals_handle.close();
        let report = outcome.map(|()| self.report(self.started.elapsed()));
        if let Some(server) = metrics {
            if let Ok(r) = &report
                && let Ok(page) = crate::metrics::render(r)
            {
                server.finish(page);
                let linger = self.config.metrics.linger_secs;
                if linger > 0.0 {
                    tracing::info!(linger, "serving the run's last metrics");
                    std::thread::sleep(Duration::from_secs_f64(linger));
                }
            }
            server.stop();
        }
        report
    }

    /// The status line: frames, p99, skips, losses and restarts as they stand.
    fn answer_status(&self, reply: &Sender<String>) {
        let r = self.report(self.started.elapsed());
        let f = &r.frames;
        let restarts: u32 = r.faults.restarts.values().sum();
        let _ = reply.send(format!(
            "{} frames, {} commanded, p99 {:.1} ms, {} skipped, {} lost or in flight, {} restarts",
            f.published,
            f.commands_received,
            r.latency_us.capture_to_command.p99 / 1000.0,
            f.skipped,
            f.lost,
            restarts
        ));
    }

    /// Answers a scrape with the metrics page of the run as it stands.
    fn answer_scrape(&self, reply: &crate::metrics::Scrape) {
        match crate::metrics::render(&self.report(self.started.elapsed())) {
            Ok(page) => {
                let _ = reply.send(page);
            }
            Err(e) => tracing::warn!(error = %e, "cannot encode the metrics"),
        }
    }

    /// Starts the services, then runs `driver` on its own thread while supervising them
    /// (the driver is the pipeline's source, as `pitchcam learn`'s babbling is); returns the
    /// report when every process has exited, with the driver's result. A driver that fails
    /// stops the services.
    pub fn run_driven<T: Send>(
        mut self,
        driver: impl FnOnce() -> T + Send,
    ) -> Result<(Report, T), SuperviseError> {
        let started = Instant::now();
        if let Err(e) = self.start_all() {
            self.stop_all();
            return Err(e);
        }
        let events = self.events_tx.clone();
        let result = std::thread::scope(|scope| {
            let handle = scope.spawn(move || {
                let result = driver();
                // Whatever the driver did, the services must end: a stop request (like
                // Ctrl-C) if they have not ended on their own.
                let _ = events.send(Event::DriverDone);
                result
            });
            self.supervise();
            handle.join()
        });
        match result {
            Ok(value) => Ok((self.report(started.elapsed()), value)),
            Err(panic) => std::panic::resume_unwind(panic),
        }
    }

    /// Holds the cores awake if the configuration asks (`priority.cpu_dma_latency_us`, for
    /// as long as the supervisor lives), starts the services, and then arrives at the run's
    /// start gate if it has one, started or not, so that the other cameras are let go all the
    /// same.
    fn start_all(&mut self) -> Result<(), SuperviseError> {
        if let Some(us) = self.config.priority.cpu_dma_latency_us {
            self.wake_latency = Some(crate::priority::hold_wake_latency(
                Path::new(crate::priority::CPU_DMA_LATENCY),
                us,
            ));
        }
        let started = self.start_services();
        if let Some(gate) = &self.options.start_gate {
            match gate.arrived() {
                Ok(Some(reached)) => {
                    tracing::info!(
                        gate = gate.name(),
                        grabbers = reached,
                        "every camera is ready: go"
                    )
                }
                Ok(None) => tracing::debug!(
                    camera = %self.config.camera,
                    waiting_for = gate.remaining(),
                    "ready; waiting for the run's other cameras"
                ),
                // This camera stops; the grabbers held would wait until the run is stopped
                // (SIGTERM ends a wait at the gate).
                Err(e) => {
                    tracing::error!(error = %e, "cannot let the run's cameras go");
                    return started.and(Err(SuperviseError::Gate(e)));
                }
            }
        }
        started
    }

    fn start_services(&mut self) -> Result<(), SuperviseError> {
        let timeout = Duration::from_millis(self.config.supervisor.ready_timeout_ms);
        for spec in self.services.clone() {
            let slot = self.slots.len();
            let placement = self
                .config
                .priority
                .placement(crate::priority::role_of(&spec.label, &self.config));
            self.slots.push(Slot {
                placement,
                granted: String::new(),
                name: spec.label,
                binary: spec.binary,
                args: spec.args,
                pid: 0,
                generation: 0,
                running: false,
                restarts: 0,
                last_error: Arc::new(Mutex::new(None)),
                boards: Vec::new(),
                stats_files: Vec::new(),
                exits_ns: Vec::new(),
                restarted_at: Vec::new(),
                failed: false,
                source_failed: false,
            });
            self.spawn(slot)?;
            self.wait_ready(slot, timeout)?;
        }
        tracing::info!(camera = %self.config.camera, "pipeline running");
        Ok(())
    }

    fn spawn(&mut self, slot: usize) -> Result<(), SuperviseError> {
        let name = self.slots[slot].name.clone();
        let generation = self.slots[slot].generation;
        let stats_path = self
            .run_dir
            .path()
            .join(format!("{name}-{generation}.json"));
        let board_name = live_service_name(&self.camera, slot, generation);
        let board = LiveBoard::create(self.claim.node(), &board_name)?;
        let mut command = Command::new(self.options.bin_dir.join(self.slots[slot].binary));
        command
            .args(&self.slots[slot].args)
            .arg("--config")
            .arg(&self.config_path)
            .arg("--stats")
            .arg(&stats_path)
            .arg("--live")
            .arg(&board_name)
            .arg("--announce-ready");
        // The first grabber of a camera started with others holds at their gate; one
        // started again goes at once, and a live source is paced by its own clock, not held.
        if let Some(gate) = &self.options.start_gate
            && generation == 0
            && self.slots[slot].name == GRABBER
            && self.config.source.pace() == pitchcam_runtime::config::Pace::Timer
        {
            command.arg("--start-gate").arg(gate.name());
        }
        // A restarted process carries on from the last incarnation that got somewhere (one
        // that died at start has nothing to hand on).
        if let Some(previous) = self.slots[slot].boards.iter().rev().find(|b| {
            let c = b.read();
            c.sequences().is_some() || c.has_pose == 1
        }) {
            command.arg("--resume-from").arg(previous.name());
        }
        command
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        die_with_parent(&mut command);
        crate::priority::place(
            &mut command,
            &self.slots[slot].placement,
            self.config.priority.command_path_nice,
        );
        let mut child = command.spawn().map_err(|source| SuperviseError::Spawn {
            name: name.clone(),
            source,
        })?;
        self.slots[slot].boards.push(board);
        self.slots[slot].stats_files.push(stats_path);
        let pid = child.id();
        tracing::debug!(name, pid, generation, "started");
        self.slots[slot].pid = pid;
        self.slots[slot].running = true;
        // Set before its program started: what the kernel granted is there already (a
        // real-time policy comes once it is ready, `on_ready`).
        let start = pitchcam_runtime::sched::at_start(
            &self.slots[slot].placement,
            self.config.priority.command_path_nice,
        );
        self.slots[slot].granted = crate::priority::granted(&name, pid, &start);
        forward_output(
            &mut child,
            slot,
            generation,
            &self.slots[slot].last_error,
            name,
            &self.events_tx,
        );
        let tx = self.events_tx.clone();
        std::thread::spawn(move || {
            let status = child.wait();
            let at_ns = monotonic_ns();
            let _ = tx.send(Event::Exited {
                slot,
                generation,
                pid,
                status,
                at_ns,
            });
        });
        Ok(())
    }

    fn wait_ready(&mut self, slot: usize, timeout: Duration) -> Result<(), SuperviseError> {
        let deadline = Instant::now() + timeout;
        let name = self.slots[slot].name.clone();
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.events.recv_timeout(left) {
                Ok(Event::Ready {
                    slot: s,
                    generation,
                }) if s == slot && generation == self.slots[slot].generation => {
                    self.on_ready(slot);
                    return Ok(());
                }
                Ok(Event::Exited {
                    slot: s,
                    generation,
                    pid,
                    status,
                    ..
                }) => {
                    let reason = self.on_exit(s, generation, pid, status, false);
                    if s == slot {
                        return Err(SuperviseError::NotReady {
                            name: name.clone(),
                            reason,
                        });
                    }
                }
                Ok(Event::Signal(signal)) => {
                    return Err(SuperviseError::NotReady {
                        name: name.clone(),
                        reason: format!("interrupted by signal {signal}"),
                    });
                }
                Ok(Event::Scrape(reply)) => self.answer_scrape(&reply),
                Ok(Event::Status(reply)) => self.answer_status(&reply),
                Ok(Event::Ready {
                    slot: s,
                    generation,
                }) if generation == self.slots[s].generation => self.on_ready(s),
                Ok(Event::Ready { .. } | Event::DriverDone) => {}
                Err(_) => {
                    return Err(SuperviseError::NotReady {
                        name: name.clone(),
                        reason: format!("no ready line within {timeout:?}"),
                    });
                }
            }
        }
    }

    /// A process said it is ready: the real-time policy asked for, which its start-up ran
    /// without, and what it then runs as.
    fn on_ready(&mut self, slot: usize) {
        let s = &self.slots[slot];
        if !s.running {
            return;
        }
        let granted = crate::priority::once_ready(
            &s.name,
            s.pid,
            &s.placement,
            self.config.priority.command_path_nice,
        );
        self.slots[slot].granted = granted;
    }

    /// Records a process exit; returns its description.
    fn on_exit(
        &mut self,
        slot: usize,
        generation: u32,
        pid: u32,
        status: std::io::Result<ExitStatus>,
        early: bool,
    ) -> String {
        let s = &mut self.slots[slot];
        let exit = if early {
            "error: exit code 0 before the end of the stream (stopped from outside?)".to_owned()
        } else {
            describe_exit(&status, &s.last_error)
        };
        if generation == s.generation {
            s.running = false;
        }
        // A process killed leaves its node and its tags in the services it used: cleaned
        // now, while those services are open, not at the end, when a tag of a service every
        // process has closed can no longer be removed (the soak found one of the pose's).
        if !matches!(&status, Ok(st) if st.success()) {
            let (cleaned, failed) = self.claim.clean_dead_nodes();
            if cleaned + failed > 0 {
                tracing::debug!(cleaned, failed, "cleaned the nodes of dead processes");
            }
        }
        let s = &mut self.slots[slot];
        self.records.push(ProcessRecord {
            name: s.name.to_owned(),
            pid,
            exit: exit.clone(),
            scheduling: s.granted.clone(),
        });
        exit
    }

    /// The main loop: until every process has exited.
    fn supervise(&mut self) {
        let mut stopping: Option<Instant> = None;
        let mut draining: Option<Instant> = None;
        let mut killed = false;
        while self.slots.iter().any(|s| s.running) {
            let deadline = match (stopping, draining) {
                (Some(t), _) => {
                    Some(t + Duration::from_millis(self.config.supervisor.stop_timeout_ms))
                }
                (None, Some(t)) => {
                    Some(t + Duration::from_millis(self.config.supervisor.drain_timeout_ms))
                }
                _ => None,
            };
            let event = match deadline {
                Some(d) => self.events.recv_deadline(d).ok(),
                None => self.events.recv().ok(),
            };
            match event {
                Some(Event::Exited {
                    slot,
                    generation,
                    pid,
                    status,
                    at_ns,
                }) => {
                    let code = status.as_ref().ok().and_then(|s| s.code());
                    let ok = code == Some(0);
                    let current = generation == self.slots[slot].generation;
                    let ended = self.slots[slot]
                        .boards
                        .get(generation as usize)
                        .is_some_and(|b| b.read().ended == 1);
                    let winding_down = stopping.is_some() || draining.is_some();
                    // A clean exit before the end of the stream, not asked for, is a fault
                    // too (a SIGTERM from outside): the record says so.
                    let early = ok && !ended && !winding_down;
                    let exit = self.on_exit(slot, generation, pid, status, early);
                    if self.slots[slot].binary == CAMERA && !(ok && ended) {
                        self.stop_head(&exit);
                    }
                    if !current {
                        continue;
                    }
                    if self.slots[slot].name == GRABBER && ok && ended {
                        tracing::debug!(exit, "source finished; draining");
                        draining.get_or_insert_with(Instant::now);
                    } else if self.slots[slot].name == GRABBER
                        && code == Some(i32::from(EXIT_SOURCE_FAILED))
                    {
                        tracing::error!(exit, "the source failed; the run ends");
                        self.slots[slot].source_failed = true;
                        draining.get_or_insert_with(Instant::now);
                    } else if ended || winding_down {
                        // Its end of the stream, or the pipeline is stopping.
                    } else if !self.restart(slot, &exit, at_ns) && self.slots[slot].name == GRABBER
                    {
                        // No frame will come again: the others finish what they have.
                        draining.get_or_insert_with(Instant::now);
                    }
                }
                Some(Event::Signal(signal)) => {
                    // The first request stops the source only: the grabber ends the stream,
                    // and the workers finish the frames in flight, so that none is lost to
                    // the stop. A second request, or no source to stop, stops everything.
                    let grabber = self
                        .slots
                        .iter()
                        .find(|s| s.name == GRABBER && s.running)
                        .map(|s| s.pid);
                    match grabber {
                        Some(pid) if draining.is_none() && stopping.is_none() => {
                            tracing::info!(signal, "stopping the source; the workers finish");
                            let _ = kill(Pid::from_raw(pid as i32), Signal::SIGTERM);
                            draining = Some(Instant::now());
                        }
                        _ if stopping.is_none() => {
                            tracing::info!(signal, "stopping the pipeline");
                            stopping = Some(Instant::now());
                            self.signal_all(Signal::SIGTERM);
                        }
                        _ => {}
                    }
                }
                Some(Event::Ready { slot, generation })
                    if generation == self.slots[slot].generation =>
                {
                    self.on_ready(slot)
                }
                Some(Event::Ready { .. }) => {}
                Some(Event::Scrape(reply)) => self.answer_scrape(&reply),
                Some(Event::Status(reply)) => self.answer_status(&reply),
                Some(Event::DriverDone) => {
                    tracing::debug!("driver finished; draining");
                    draining.get_or_insert_with(Instant::now);
                }
                None if stopping.is_none() => {
                    // Drain time is over: whoever still runs did not get the end of stream.
                    stopping = Some(Instant::now());
                    self.signal_all(Signal::SIGTERM);
                }
                None if !killed => {
                    tracing::warn!("processes did not stop in time; killing them");
                    killed = true;
                    for s in self.slots.iter_mut().filter(|s| s.running) {
                        s.failed = true;
                    }
                    self.signal_all(Signal::SIGKILL);
                }
                None => {
                    // Killed processes are reaped by their waiter threads; wait for them.
                    stopping = Some(Instant::now());
                }
            }
            // The stream is over and only the bridge runs: an import-only bridge has no end
            // of its own to see, and nothing more will come for it to carry.
            let running: Vec<&Slot> = self.slots.iter().filter(|s| s.running).collect();
            if draining.is_some()
                && stopping.is_none()
                && !running.is_empty()
                && running.iter().all(|s| s.binary == BRIDGE)
            {
                for s in running {
                    let _ = kill(Pid::from_raw(s.pid as i32), Signal::SIGTERM);
                }
                stopping = Some(Instant::now());
            }
        }
    }

    /// A camera process that drove a real head died: the head is told to stop now, before
    /// the restart, so that it does not run on under its last command (a head without a
    /// watchdog of its own would run into its mechanical stop).
    fn stop_head(&self, exit: &str) {
        let head = &self.config.camera_head;
        let Some(addr) = head.visca.addr.as_deref().and_then(|a| a.parse().ok()) else {
            return;
        };
        if head.backend != "visca" {
            return;
        }
        match pitchcam_ptz::driver::emergency_stop(addr) {
            Ok(()) => {
                tracing::warn!(%addr, exit, "the camera process died: the head was told to stop")
            }
            Err(e) => {
                tracing::error!(%addr, error = %e, "the camera process died and the head could not be told to stop")
            }
        }
    }

    /// Starts a process that exited before the end of the stream again; false when its
    /// restart limit is reached (it has then failed for good).
    fn restart(&mut self, slot: usize, exit: &str, exited_ns: u64) -> bool {
        let max = self.config.supervisor.max_restarts;
        let window = Duration::from_secs_f64(self.config.supervisor.restart_window_secs);
        let s = &mut self.slots[slot];
        let now = Instant::now();
        let recent = s
            .restarted_at
            .iter()
            .filter(|t| now.duration_since(**t) < window)
            .count();
        if recent >= max as usize {
            tracing::error!(
                name = %s.name,
                exit,
                "process failed for good: {max} restarts within {window:?} already; the others go on"
            );
            s.failed = true;
            return false;
        }
        s.restarted_at.push(now);
        s.restarts += 1;
        s.generation += 1;
        s.exits_ns.push(exited_ns);
        tracing::warn!(
            name = %s.name,
            exit,
            restart = s.restarts,
            "process exited before the end of the stream; starting it again"
        );
        if let Err(e) = self.spawn(slot) {
            tracing::error!(error = %e, "restart failed");
            self.slots[slot].failed = true;
            return false;
        }
        true
    }

    fn signal_all(&self, signal: Signal) {
        for s in self.slots.iter().filter(|s| s.running) {
            // The process may have exited since; a failed kill only means that.
            let _ = kill(Pid::from_raw(s.pid as i32), signal);
        }
    }

    fn stop_all(&mut self) {
        self.signal_all(Signal::SIGTERM);
        let deadline =
            Instant::now() + Duration::from_millis(self.config.supervisor.stop_timeout_ms);
        while self.slots.iter().any(|s| s.running) {
            match self.events.recv_deadline(deadline) {
                Ok(Event::Exited {
                    slot,
                    generation,
                    pid,
                    status,
                    ..
                }) => {
                    self.on_exit(slot, generation, pid, status, false);
                }
                Ok(_) => {}
                Err(_) => {
                    self.signal_all(Signal::SIGKILL);
                    break;
                }
            }
        }
    }

    /// An incarnation's stats file, parsed again only when it changed (the camera saves its
    /// histograms once a second; the status line and scrapes ask twice a second and more).
    fn stats_file(&self, path: &Path, binary: &str) -> ServiceStats {
        let modified = std::fs::metadata(path).and_then(|m| m.modified()).ok();
        let mut cache = self
            .stats_cache
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let (Some(m), Some((at, stats))) = (modified, cache.get(path))
            && *at == m
        {
            return stats.clone();
        }
        let stats = ServiceStats::read_json(path).unwrap_or_else(|e| {
            tracing::debug!(path = %path.display(), error = %e, "no stats file");
            ServiceStats::new(binary)
        });
        if let Some(m) = modified {
            cache.insert(path.to_owned(), (m, stats.clone()));
        }
        stats
    }

    fn report(&self, elapsed: Duration) -> Report {
        let services: Vec<ServiceRun> = self
            .slots
            .iter()
            .map(|slot| {
                let incarnations: Vec<ServiceStats> = slot
                    .boards
                    .iter()
                    .zip(&slot.stats_files)
                    .map(|(board, path)| {
                        // The board's counters are exact, even for a killed process; its
                        // stats file (written at exit, or the camera's last checkpoint) holds
                        // the latency histograms and final figures when there is one.
                        self.stats_file(path, slot.binary).with_live(&board.read())
                    })
                    .collect();
                let restart_ms = slot
                    .exits_ns
                    .iter()
                    .zip(incarnations.iter().skip(1))
                    .map(|(exit, next)| {
                        next.first_output_ns
                            .map(|first| crate::round(first.saturating_sub(*exit) as f64 / 1e6, 1))
                    })
                    .collect();
                ServiceRun {
                    label: slot.name.clone(),
                    incarnations,
                    restart_ms,
                    failed: slot.failed,
                    source_failed: slot.source_failed,
                }
            })
            .collect();
        let mut report = Report::build(&self.config, &services, self.records.clone(), elapsed)
            .started_at(self.started_unix_ns);
        report.cpu_dma_latency = self.wake_latency.as_ref().map(|(_, record)| record.clone());
        report
    }
}

/// Makes the child get SIGTERM when the supervisor dies, however it dies (a `kill -9` leaves
/// no chance to stop it): a worker left behind would run on, forever on an endless source,
/// and a new run with the same prefix would merge with it. The death signal follows the
/// thread that forks, so the supervisor starts its children from the thread that supervises
/// them. If the supervisor died between the fork and the `prctl`, the child is already
/// orphaned and does not start.
pub(crate) fn die_with_parent(command: &mut Command) {
    use std::os::unix::process::CommandExt;
    let supervisor = nix::unistd::getpid();
    // SAFETY: the closure runs in the forked child before exec and only makes three system
    // calls (prctl, setpgid, getppid), which are async-signal-safe; it allocates nothing.
    unsafe {
        command.pre_exec(move || {
            nix::sys::prctl::set_pdeathsig(Signal::SIGTERM).map_err(std::io::Error::from)?;
            // Its own process group: a Ctrl-C in the terminal reaches the supervisor only,
            // which stops the pipeline in order (source first) instead of every process at
            // once with frames in flight.
            nix::unistd::setpgid(Pid::from_raw(0), Pid::from_raw(0))
                .map_err(std::io::Error::from)?;
            if nix::unistd::getppid() != supervisor {
                return Err(std::io::Error::other("the supervisor is gone"));
            }
            Ok(())
        });
    }
}

/// The supervisor's own standard error, as its children's lines reach it: one writer thread
/// behind a bounded queue, so that a terminal that is not read (or a stderr that is closed)
/// never stops the threads that read the children's pipes. What does not fit is dropped and
/// counted, and the count said when the writer catches up.
#[derive(Debug)]
struct LossyStderr {
    lines: Sender<String>,
    dropped: std::sync::atomic::AtomicU64,
}

/// Lines the writer may be behind by.
const STDERR_QUEUE: usize = 4096;

fn terminal_stderr() -> &'static LossyStderr {
    static WRITER: std::sync::OnceLock<LossyStderr> = std::sync::OnceLock::new();
    WRITER.get_or_init(|| {
        let (lines, queue) = channel::bounded::<String>(STDERR_QUEUE);
        std::thread::spawn(move || {
            use std::io::Write as _;
            for line in queue {
                let mut err = std::io::stderr().lock();
                let dropped = terminal_stderr()
                    .dropped
                    .swap(0, std::sync::atomic::Ordering::Relaxed);
                if dropped > 0 {
                    let _ = writeln!(
                        err,
                        "pitchcam run: {dropped} log lines dropped (standard error was not read)"
                    );
                }
                // A closed standard error: the line goes nowhere.
                let _ = writeln!(err, "{line}");
            }
        });
        LossyStderr {
            lines,
            dropped: std::sync::atomic::AtomicU64::new(0),
        }
    })
}

impl LossyStderr {
    fn pass(&self, line: &str) {
        if self.lines.try_send(line.to_owned()).is_err() {
            self.dropped
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
    }
}

/// Reads a child's stdout for its ready line and passes its stderr through, remembering the
/// last error line for the report.
fn forward_output(
    child: &mut Child,
    slot: usize,
    generation: u32,
    last_error: &Arc<Mutex<Option<String>>>,
    name: String,
    tx: &Sender<Event>,
) {
    if let Some(stdout) = child.stdout.take() {
        let tx = tx.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if line.trim() == "ready" {
                    let _ = tx.send(Event::Ready { slot, generation });
                }
            }
        });
    }
    if let Some(stderr) = child.stderr.take() {
        let last_error = Arc::clone(last_error);
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                terminal_stderr().pass(&line);
                let error = match line.find("error: ") {
                    Some(pos) => Some(&line[pos + "error: ".len()..]),
                    None if line.contains(" ERROR ") || line.contains("panicked") => {
                        Some(line.trim())
                    }
                    None => None,
                };
                if let (Some(error), Ok(mut last)) = (error, last_error.lock()) {
                    *last = Some(error.to_owned());
                }
            }
            tracing::trace!(name, "stderr closed");
        });
    }
}

fn describe_exit(
    status: &std::io::Result<ExitStatus>,
    last_error: &Arc<Mutex<Option<String>>>,
) -> String {
    use std::os::unix::process::ExitStatusExt;
    let message = last_error.lock().ok().and_then(|mut e| e.take());
    match status {
        Ok(s) if s.success() => "ok".into(),
        Ok(s) => {
            let how = match (s.code(), s.signal()) {
                (Some(code), _) => format!("exit code {code}"),
                (None, Some(signal)) => format!("killed by signal {signal}"),
                _ => "unknown exit".into(),
            };
            match message {
                Some(m) => format!("error: {how}: {m}"),
                None => format!("error: {how}"),
            }
        }
        Err(e) => format!("error: cannot wait for the process: {e}"),
    }
}
