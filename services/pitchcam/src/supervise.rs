//! `pitchcam run`: starts each service of a pipeline as its own process, downstream first so
//! that no frame is published before its consumers listen, supervises them (a crashed worker
//! is started again, the others go on), and stops them cleanly on Ctrl-C/SIGTERM or when the
//! source ends. Waiting is on events only: child exits, ready lines and signals arrive on one
//! bounded channel.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crossbeam::channel::{self, Receiver, Sender};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pitchcam_runtime::{PipelineConfig, ServiceStats};

use crate::report::{ProcessRecord, Report};

const GRABBER: &str = "pitchcam-grabber";

/// The name the robot's vision worker is reported under: `pitchcam-vision` on the camera
/// `camera_head.view_camera`.
pub const ROBOT_VISION: &str = "pitchcam-vision@robot";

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

    /// A pipeline's services in start order: the camera, control, vision of the robot's view
    /// when the head renders it, vision, and the grabber.
    pub fn pipeline(config: &PipelineConfig) -> Vec<Self> {
        let mut services = vec![Self::new("pitchcam-camera"), Self::new("pitchcam-control")];
        if config.camera_head.render_view {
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
    #[error("cannot prepare the run directory: {0}")]
    RunDir(std::io::Error),
    #[error("cannot install signal handlers: {0}")]
    Signals(std::io::Error),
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
    },
    Signal(i32),
    /// `run_driven`'s driver has finished.
    DriverDone,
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
}

/// Everything a run needs besides the configuration.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub bin_dir: PathBuf,
}

#[derive(Debug)]
pub struct Supervisor {
    config: PipelineConfig,
    options: RunOptions,
    run_dir: tempfile::TempDir,
    config_path: PathBuf,
    events_tx: Sender<Event>,
    events: Receiver<Event>,
    slots: Vec<Slot>,
    records: Vec<ProcessRecord>,
    stats_files: Vec<(String, PathBuf)>,
    services: Vec<ServiceSpec>,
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
        let run_dir = tempfile::Builder::new()
            .prefix("pitchcam-run-")
            .tempdir()
            .map_err(SuperviseError::RunDir)?;
        let config_path = run_dir.path().join("pipeline.toml");
        std::fs::write(&config_path, config.to_toml()).map_err(SuperviseError::RunDir)?;
        let (events_tx, events) = channel::bounded(64);
        Ok(Self {
            config,
            options,
            run_dir,
            config_path,
            events_tx,
            events,
            slots: Vec::new(),
            records: Vec::new(),
            stats_files: Vec::new(),
            services,
        })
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

        let started = Instant::now();
        let outcome = self.start_all().map(|()| self.supervise());
        if outcome.is_err() {
            self.stop_all();
        }
        signals_handle.close();
        outcome?;
        Ok(self.report(started.elapsed()))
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

    fn start_all(&mut self) -> Result<(), SuperviseError> {
        let timeout = Duration::from_millis(self.config.supervisor.ready_timeout_ms);
        for spec in self.services.clone() {
            let slot = self.slots.len();
            self.slots.push(Slot {
                name: spec.label,
                binary: spec.binary,
                args: spec.args,
                pid: 0,
                generation: 0,
                running: false,
                restarts: 0,
                last_error: Arc::new(Mutex::new(None)),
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
        let mut command = Command::new(self.options.bin_dir.join(self.slots[slot].binary));
        command
            .args(&self.slots[slot].args)
            .arg("--config")
            .arg(&self.config_path)
            .arg("--stats")
            .arg(&stats_path)
            .arg("--announce-ready")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        die_with_parent(&mut command);
        let mut child = command.spawn().map_err(|source| SuperviseError::Spawn {
            name: name.clone(),
            source,
        })?;
        self.stats_files.push((name.clone(), stats_path));
        let pid = child.id();
        tracing::debug!(name, pid, generation, "started");
        self.slots[slot].pid = pid;
        self.slots[slot].running = true;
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
            let _ = tx.send(Event::Exited {
                slot,
                generation,
                pid,
                status,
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
                    return Ok(());
                }
                Ok(Event::Exited {
                    slot: s,
                    generation,
                    pid,
                    status,
                }) => {
                    let reason = self.on_exit(s, generation, pid, status);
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

    /// Records a process exit; returns its description.
    fn on_exit(
        &mut self,
        slot: usize,
        generation: u32,
        pid: u32,
        status: std::io::Result<ExitStatus>,
    ) -> String {
        let s = &mut self.slots[slot];
        let exit = describe_exit(&status, &s.last_error);
        if generation == s.generation {
            s.running = false;
        }
        self.records.push(ProcessRecord {
            name: s.name.to_owned(),
            pid,
            exit: exit.clone(),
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
                }) => {
                    let ok = status.as_ref().is_ok_and(|s| s.success());
                    let current = generation == self.slots[slot].generation;
                    let exit = self.on_exit(slot, generation, pid, status);
                    if !current {
                        continue;
                    }
                    if self.slots[slot].name == GRABBER {
                        tracing::debug!(exit, "source finished; draining");
                        draining.get_or_insert_with(Instant::now);
                    } else if !ok && stopping.is_none() && draining.is_none() {
                        self.restart(slot, &exit);
                    }
                }
                Some(Event::Signal(signal)) => {
                    tracing::info!(signal, "stopping the pipeline");
                    if stopping.is_none() {
                        stopping = Some(Instant::now());
                        self.signal_all(Signal::SIGTERM);
                    }
                }
                Some(Event::Ready { .. }) => {}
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
                    self.signal_all(Signal::SIGKILL);
                }
                None => {
                    // Killed processes are reaped by their waiter threads; wait for them.
                    stopping = Some(Instant::now());
                }
            }
        }
    }

    fn restart(&mut self, slot: usize, exit: &str) {
        let max = self.config.supervisor.max_restarts;
        let s = &mut self.slots[slot];
        if s.restarts >= max {
            tracing::error!(
                name = %s.name,
                exit,
                "worker failed; restart limit {max} reached, the others go on"
            );
            return;
        }
        s.restarts += 1;
        s.generation += 1;
        tracing::warn!(
            name = %s.name,
            exit,
            restart = s.restarts,
            "worker failed; starting it again"
        );
        if let Err(e) = self.spawn(slot) {
            tracing::error!(error = %e, "restart failed");
        }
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
                }) => {
                    self.on_exit(slot, generation, pid, status);
                }
                Ok(_) => {}
                Err(_) => {
                    self.signal_all(Signal::SIGKILL);
                    break;
                }
            }
        }
    }

    fn report(&self, elapsed: Duration) -> Report {
        let mut by_service: BTreeMap<String, Vec<ServiceStats>> = BTreeMap::new();
        for (name, path) in &self.stats_files {
            match ServiceStats::read_json(path) {
                Ok(stats) => by_service.entry(name.clone()).or_default().push(stats),
                Err(e) => tracing::debug!(name, path = %path.display(), error = %e, "no stats"),
            }
        }
        Report::build(&self.config, &by_service, self.records.clone(), elapsed)
    }
}

/// Makes the child get SIGTERM when the supervisor dies, however it dies (a `kill -9` leaves
/// no chance to stop it): a worker left behind would run on, forever on an endless source,
/// and a new run with the same prefix would merge with it. The death signal follows the
/// thread that forks, so the supervisor starts its children from the thread that supervises
/// them. If the supervisor died between the fork and the `prctl`, the child is already
/// orphaned and does not start.
fn die_with_parent(command: &mut Command) {
    use std::os::unix::process::CommandExt;
    let supervisor = nix::unistd::getpid();
    // SAFETY: the closure runs in the forked child before exec and only makes two system
    // calls (prctl, getppid), which are async-signal-safe; it allocates nothing.
    unsafe {
        command.pre_exec(move || {
            nix::sys::prctl::set_pdeathsig(Signal::SIGTERM).map_err(std::io::Error::from)?;
            if nix::unistd::getppid() != supervisor {
                return Err(std::io::Error::other("the supervisor is gone"));
            }
            Ok(())
        });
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
                eprintln!("{line}");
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
