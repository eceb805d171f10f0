//! The camera controller process: PTZ commands in, a moving camera out. It is the end of the
//! pipeline and where latency is measured: from the frame's capture to the command arriving
//! here. It can attach to and detach from a running pipeline at any time.

use pitchcam_messages::clock::realtime_ns;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use crossbeam::channel::{self, Receiver, RecvTimeoutError, Sender, TrySendError};

use pitchcam_messages::{
    CameraId, HeadPose, Programme, PtzCommand, TopicError, TopicPublisher, TopicSubscriber,
    commands_topic, pose_topic, programme_topic,
};
use pitchcam_runtime::config::CameraHeadConfig;
use pitchcam_runtime::ipc::NodeSetupError;
use pitchcam_runtime::service::{ExitKind, ServiceContext};
use pitchcam_runtime::stats::FramingCounts;
use pitchcam_runtime::worker::{Flow, WaitError, Wake, on_wakeups};
use pitchcam_runtime::{LatencyHistogram, LatencySummary, ServiceStats, monotonic_ns};
use pitchcam_sim::FramingJudge;

mod view;

use pitchcam_ptz::backend::{ListeningHead, PtzBackend, StreamHead, ViscaCamera};
use pitchcam_ptz::driver::{Drive, DriverConfig};
use pitchcam_ptz::guard::{Checked, CommandGuard};
pub use pitchcam_ptz::visca;
use pitchcam_ptz::{AxisLimits, CameraProfile, MotorLimits, PtzHead, PtzState};
pub use view::{Rendered, RobotView, ViewThread};

/// What can stop the camera process.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    #[error(transparent)]
    Node(#[from] NodeSetupError),
    #[error(transparent)]
    Topic(#[from] TopicError),
    #[error("cannot write the latency log {path}: {source}")]
    LatencyLog {
        path: String,
        source: std::io::Error,
    },
    #[error(transparent)]
    Wait(#[from] WaitError),
    #[error("robot view: {0}")]
    Sim(#[from] pitchcam_sim::SimError),
    #[error("robot view camera id: {0}")]
    ViewCamera(#[from] pitchcam_messages::CameraIdError),
    #[error("robot view: OpenCV error: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("the latency recorder thread panicked")]
    Recorder,
    #[error("cannot start the robot view's thread: {0}")]
    ViewThread(std::io::Error),
    #[error("the robot view's thread panicked")]
    ViewPanicked,
    #[error("the robot view's thread stopped")]
    ViewStopped,
    #[error(transparent)]
    Profile(#[from] pitchcam_ptz::ProfileError),
    #[error("camera_head.visca.addr: the visca backend needs the camera's HOST:PORT")]
    NoAddress,
    #[error(transparent)]
    Driver(#[from] pitchcam_ptz::driver::DriverError),
    #[error(transparent)]
    Endpoint(#[from] pitchcam_ptz::endpoint::EndpointError),
    #[error(transparent)]
    SharedMemory(#[from] pitchcam_runtime::ipc::ShmShortfall),
}

impl ExitKind for CameraError {
    fn exit_code(&self) -> u8 {
        match self {
            CameraError::Profile(_)
            | CameraError::NoAddress
            | CameraError::SharedMemory(_)
            | CameraError::Endpoint(pitchcam_ptz::endpoint::EndpointError::Taken { .. }) => {
                pitchcam_runtime::service::EXIT_CONFIG
            }
            _ => 1,
        }
    }
}

/// Runs the camera until the end of the stream or SIGINT/SIGTERM.
pub fn run(ctx: &ServiceContext) -> Result<ServiceStats, CameraError> {
    let config = &ctx.config.camera_head;
    let node = &ctx.node;
    let commands = commands_topic(node, &ctx.camera)?.subscriber()?;
    // The director's programme, when one runs: the head's tally lamp follows it.
    let programme = programme_topic(node)?.subscriber()?;
    let report_interval = (config.report_interval_secs > 0.0)
        .then(|| Duration::from_secs_f64(config.report_interval_secs));
    let mut camera = CameraLoop::new(ctx, config)?;
    camera.pose = Some(pose_topic(node, &ctx.camera)?.publisher()?);
    if config.render_view {
        camera.view = Some(ViewThread::spawn(&ctx.config)?);
        tracing::info!(view = %config.view_camera, "rendering the robot's view");
    }
    ctx.announce_ready();
    tracing::info!(
        commands = commands.name(),
        backend = camera.backend.name(),
        "camera attached"
    );
    on_wakeups(
        commands.listener(),
        report_interval,
        |wake| -> Result<Flow, CameraError> {
            if wake == Wake::Interval {
                camera.note_framing();
                camera.log_interval();
                camera.note_link();
                ctx.publish_live(&camera.stats);
                return Ok(Flow::Continue);
            }
            while let Some(command) = commands.receive_value()? {
                if command.is_end_of_stream() {
                    camera.stats.ended = true;
                    ctx.publish_live(&camera.stats);
                    return Ok(Flow::Stop);
                }
                if !camera.stats.already_seen(command.stamp.sequence) {
                    camera.apply(&command)?;
                }
                ctx.publish_live(&camera.stats);
            }
            camera.follow_programme(&programme, &ctx.camera)?;
            Ok(Flow::Continue)
        },
    )?;
    camera.finish()
}

/// Puts the calling thread among the work that can wait (`priority.background_nice`,
/// SCHED_OTHER), behind the process's command path.
pub(crate) fn wait_behind_the_command_path(
    thread: &str,
    config: &pitchcam_runtime::PipelineConfig,
) {
    let nice = config.priority.background_nice;
    if let Err(e) = pitchcam_runtime::sched::demote_this_thread(nice) {
        tracing::warn!(thread, nice, error = %e, "cannot lower the thread's priority");
    }
}

/// The simulated head's limits, from the configuration.
pub fn motor_limits(config: &CameraHeadConfig) -> MotorLimits {
    MotorLimits {
        pan: AxisLimits {
            max_speed_dps: config.max_pan_dps,
            max_accel_dps2: config.max_pan_dps2,
            range_deg: config.pan_range_deg,
        },
        tilt: AxisLimits {
            max_speed_dps: config.max_tilt_dps,
            max_accel_dps2: config.max_tilt_dps2,
            range_deg: config.tilt_range_deg,
        },
        fov: AxisLimits {
            max_speed_dps: config.max_fov_dps,
            max_accel_dps2: config.max_fov_dps * 4.0,
            range_deg: config.fov_range_deg,
        },
        lag_secs: config.lag_secs,
    }
}

/// The configured backend, its head at `start` (the simulated one; a real camera is where it
/// is).
fn backend(config: &CameraHeadConfig, start: PtzState) -> Result<Box<dyn PtzBackend>, CameraError> {
    let profile = CameraProfile::load(&config.profile)?;
    let watchdog = Duration::from_secs_f64(config.watchdog_secs);
    let v = &config.visca;
    // The configuration has checked every address.
    let parse = |a: &Option<String>| a.as_deref().and_then(|a| a.parse().ok());
    if config.backend == "visca" {
        let Some(addr) = parse(&v.addr) else {
            return Err(CameraError::NoAddress);
        };
        let camera = ViscaCamera::connect(DriverConfig {
            addr,
            profile,
            reply_timeout: Duration::from_millis(v.reply_timeout_ms),
            retries: v.retries,
            poll: Duration::from_millis(v.poll_ms),
            watchdog,
            max_dps: [config.max_pan_dps, config.max_tilt_dps, config.max_fov_dps],
        })?;
        return Ok(Box::new(camera));
    }
    let head = PtzHead::new(&motor_limits(config), start);
    match parse(&v.listen) {
        Some(listen) => {
            let allow = v.allow.iter().filter_map(|a| a.parse().ok()).collect();
            Ok(Box::new(ListeningHead::start(
                head, profile, watchdog, listen, allow,
            )?))
        }
        None => Ok(Box::new(StreamHead(head))),
    }
}

fn start(config: &CameraHeadConfig) -> PtzState {
    PtzState {
        pan_deg: config.start_pan_deg,
        tilt_deg: config.start_tilt_deg,
        fov_deg: config.start_fov_deg,
    }
}

/// The stages of a frame's way to a command, as the report names them.
pub const STAGES: [&str; 7] = [
    "source_queue",
    "produce",
    "grab",
    "frame_transport",
    "vision",
    "control",
    "command_transport",
];

/// The camera's state: the head, its counters and the recorder thread that keeps the
/// latency histograms and the per-frame log off the command's path.
struct CameraLoop {
    backend: Box<dyn PtzBackend>,
    /// Every command passes it before the backend sees it.
    guard: CommandGuard,
    /// What the stages upstream accounted for, to tell this buffer's overflow.
    upstream: pitchcam_runtime::stats::Upstream,
    /// From a frame's capture to the first VISCA datagram that carries its command.
    to_datagram: LatencyHistogram,
    budget_ns: u64,
    stats: ServiceStats,
    interval: LatencyHistogram,
    /// The previous frame's sequence and capture time.
    previous: Option<(u64, u64)>,
    rows: Option<Sender<Row>>,
    recorder: Option<std::thread::JoinHandle<Result<Recorded, CameraError>>>,
    /// Rows the recorder could not take (its queue was full): missing from the log.
    rows_dropped: u64,
    view: Option<ViewThread>,
    /// Where the head reports its pose after each command.
    pose: Option<TopicPublisher<HeadPose, ()>>,
    /// The framing so far, as the recorder judges it (a robot filming a simulated match on
    /// its own).
    framing: Arc<Mutex<FramingCounts>>,
    tally: Tally,
}

/// The head's tally lamp as the programme says: lit while this camera is on air.
#[derive(Debug, Default)]
struct Tally {
    /// What the lamp was last asked to show.
    lit: Option<bool>,
    /// Times it was switched, and programmes read.
    changes: u64,
    programmes: u64,
    /// The head has no lamp (said once).
    none: bool,
}

impl CameraLoop {
    fn new(ctx: &ServiceContext, config: &CameraHeadConfig) -> Result<Self, CameraError> {
        // A restarted camera carries on: its log goes on in the same file, and the simulated
        // head is where the previous process left it (its pose outlived that process on its
        // live board, in shared memory), as a real head would be.
        let resumed = ctx.resumed;
        let csv = match &config.latency_csv {
            Some(path) => Some(open_log(path, resumed.is_some())?),
            None => None,
        };
        let mut start = start(config);
        let mut previous = None;
        if let Some(r) = resumed {
            if r.has_pose == 1 {
                start = PtzState {
                    pan_deg: r.pan_deg,
                    tilt_deg: r.tilt_deg,
                    fov_deg: r.fov_deg,
                };
                tracing::info!(
                    pan_deg = r.pan_deg,
                    tilt_deg = r.tilt_deg,
                    fov_deg = r.fov_deg,
                    "the head is where the previous camera process left it"
                );
            }
            previous = r.sequences().map(|(_, last)| (last, r.last_capture_ns));
        }
        let (rows, queue) = channel::bounded(RECORDER_QUEUE);
        let checkpoint = ctx.stats_path.clone();
        let name = ctx.name;
        let judge = FramingJudge::of_pipeline(&ctx.config)?;
        if judge.is_some() {
            tracing::info!("the robot's framing is judged against the simulated cameraman's");
        }
        let framing = Arc::new(Mutex::new(FramingCounts::default()));
        let judged = Judging {
            judge,
            counts: Arc::clone(&framing),
        };
        let pipeline = ctx.config.clone();
        let recorder = std::thread::Builder::new()
            .name("latency-recorder".into())
            .spawn(move || {
                wait_behind_the_command_path("latency-recorder", &pipeline);
                record(&queue, csv, checkpoint, name, judged)
            })
            .map_err(|source| CameraError::LatencyLog {
                path: "(recorder thread)".into(),
                source,
            })?;
        let mut stats = ServiceStats::new(ctx.name);
        // The pose is handed on even by a process that dies before its first command.
        stats.pose = Some([start.pan_deg, start.tilt_deg, start.fov_deg]);
        // The guard's pose may be as old as the read-back interval of a real camera (and its
        // reply time), or a frame for the simulated head.
        let pose_age_secs = if config.backend == "visca" {
            (config.visca.poll_ms + config.visca.reply_timeout_ms) as f64 / 1000.0
        } else {
            0.04
        };
        Ok(Self {
            upstream: pitchcam_runtime::stats::Upstream::default(),
            guard: CommandGuard::new(motor_limits(config), pose_age_secs, config.watchdog_secs),
            backend: backend(config, start)?,
            to_datagram: LatencyHistogram::new(),
            budget_ns: ctx.config.budget_us * 1000,
            stats,
            interval: LatencyHistogram::new(),
            previous,
            rows: Some(rows),
            recorder: Some(recorder),
            rows_dropped: 0,
            view: None,
            pose: None,
            framing,
            tally: Tally::default(),
        })
    }

    /// Reads the programmes that came and switches the tally lamp when this camera goes on
    /// air or off it.
    fn follow_programme(
        &mut self,
        programme: &TopicSubscriber<Programme, ()>,
        camera: &CameraId,
    ) -> Result<(), CameraError> {
        let mut newest = None;
        while let Some(p) = programme.receive_value()? {
            newest = Some(p);
            self.tally.programmes += 1;
        }
        let Some(p) = newest else {
            return Ok(());
        };
        let on = p.on_air == *camera;
        if self.tally.lit == Some(on) || self.tally.none {
            return Ok(());
        }
        if self.backend.set_tally(on) {
            self.tally.lit = Some(on);
            self.tally.changes += 1;
            tracing::info!(on, "tally");
        } else {
            self.tally.none = true;
            tracing::info!(
                backend = self.backend.name(),
                "a director's programme came, but the head has no tally lamp this pitchcam drives"
            );
        }
        Ok(())
    }

    /// Brings the framing the recorder judged into the counters the live board shows.
    fn note_framing(&mut self) {
        self.stats.framing = *self.framing.lock().unwrap_or_else(PoisonError::into_inner);
    }

    fn apply(&mut self, command: &PtzCommand) -> Result<(), CameraError> {
        let received_ns = monotonic_ns();
        let capture_ns = command.stamp.capture_ns;
        let latency_ns = received_ns.saturating_sub(capture_ns);
        if latency_ns > self.budget_ns {
            self.stats.over_budget += 1;
        }
        self.stats.received += 1;
        self.stats.overflowed += self.upstream.overflowed_before(
            command.stamp.sequence,
            command.upstream_skipped_total,
            u64::from(command.vision_pid) << 32 | u64::from(command.control_pid),
            self.stats.last_sequence,
        );
        self.stats.note_sequence(command.stamp.sequence);
        self.stats.last_capture_ns = capture_ns;
        self.stats.note_output(received_ns);
        // The simulated head moves in stream time, as the world it films does: one frame
        // interval per frame of a paced source (the robot's view renders the world at the
        // frame's sequence), else from one frame's capture to the next. The first command
        // moves nothing and sets the velocity.
        // A rate below 1 Hz or above 1 kHz is no frame rate: the capture times tell the step.
        let paced = (1_000..=1_000_000).contains(&command.fps_millihertz);
        let dt = match self.previous {
            Some((previous_sequence, _)) if paced => {
                command.stamp.sequence.saturating_sub(previous_sequence) as f64 * 1000.0
                    / command.fps_millihertz as f64
            }
            Some((_, previous_capture)) => capture_ns.saturating_sub(previous_capture) as f64 / 1e9,
            None => 0.0,
        };
        let wanted = Drive {
            pan_dps: command.pan_dps as f64,
            tilt_dps: command.tilt_dps as f64,
            fov_dps: command.fov_dps as f64,
            capture_ns,
        };
        // The simulated head moves in stream time, and its motor model limits its own
        // acceleration; a head in wall-clock time gets its speed changes slewed here.
        let checked = if self.backend.in_stream_time() {
            self.guard.check_in_stream_time(wanted, self.backend.pose())
        } else {
            self.guard.check(wanted, self.backend.pose(), received_ns)
        };
        match checked {
            Checked::Passed(_) => {}
            Checked::Limited(_) => self.stats.limited += 1,
            Checked::Refused(_) => {
                self.stats.refused += 1;
                if self.stats.refused.is_power_of_two() {
                    tracing::warn!(
                        sequence = command.stamp.sequence,
                        pan_dps = command.pan_dps,
                        tilt_dps = command.tilt_dps,
                        fov_dps = command.fov_dps,
                        refused = self.stats.refused,
                        "a command that is not finite was refused: the head is stopped instead"
                    );
                }
            }
        }
        // At most the watchdog's time: a head without commands for longer has stopped.
        self.backend
            .drive(checked.drive(), self.guard.step_secs(dt));
        self.previous = Some((command.stamp.sequence, capture_ns));
        let to_datagram = &mut self.to_datagram;
        self.backend
            .take_sent(&mut |s| to_datagram.record_between(s.capture_ns, s.sent_ns));
        self.note_link();
        let pose = self.backend.pose();
        if let (Some(publisher), Some(state)) = (&self.pose, pose) {
            publisher.send_value(HeadPose {
                stamp: command.stamp,
                pan_deg: state.pan_deg as f32,
                tilt_deg: state.tilt_deg as f32,
                fov_deg: state.fov_deg as f32,
                flags: 0,
            })?;
        }
        if let (Some(view), Some(state)) = (&mut self.view, pose) {
            view.hand(command.stamp, state)?;
        }
        self.interval.record_between(capture_ns, received_ns);
        tracing::trace!(
            sequence = command.stamp.sequence,
            latency_us = latency_ns / 1000,
            "command applied"
        );
        if let Some(state) = pose {
            self.stats.pose = Some([state.pan_deg, state.tilt_deg, state.fov_deg]);
        }
        self.note_framing();
        if let Some(rows) = &self.rows {
            let row = Row {
                command: *command,
                received_ns,
                pose: pose.unwrap_or(PtzState {
                    pan_deg: f64::NAN,
                    tilt_deg: f64::NAN,
                    fov_deg: f64::NAN,
                }),
            };
            match rows.try_send(row) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) => {
                    if self.rows_dropped == 0 {
                        tracing::warn!(
                            capacity = RECORDER_QUEUE,
                            "the latency recorder is behind (a slow disk?); rows are dropped from the log and the histograms, and counted"
                        );
                    }
                    self.rows_dropped += 1;
                }
                // The recorder ended on an error, which `finish` reports.
                Err(TrySendError::Disconnected(_)) => self.rows = None,
            }
        }
        Ok(())
    }

    /// The live readout: latency since the last report.
    fn log_interval(&mut self) {
        if self.interval.is_empty() {
            return;
        }
        let s = self.interval.summary();
        let framing = &self.stats.framing;
        tracing::info!(
            frames = s.count,
            p50_us = s.p50,
            p99_us = s.p99,
            max_us = s.max,
            pan_deg = format!("{:.2}", self.stats.pose.map_or(f64::NAN, |p| p[0])),
            framing_iou = format!("{:.3}", framing.last_iou.unwrap_or(f64::NAN)),
            framing_iou_mean = format!("{:.3}", framing.iou_mean().unwrap_or(f64::NAN)),
            "capture to command"
        );
        self.interval = LatencyHistogram::new();
    }

    /// Puts a real camera's link health where the live board (and `/metrics`) reads it.
    fn note_link(&mut self) {
        if let Some(link) = self.backend.link() {
            self.stats.link_retries = link.retries;
            self.stats.link_timeouts = link.timeouts;
            self.stats.link_error_replies = link.error_replies;
            self.stats.link_last_reply_ns = link.last_reply_ns;
        }
    }

    fn finish(mut self) -> Result<ServiceStats, CameraError> {
        drop(self.rows.take());
        let recorded = match self.recorder.take().map(|r| r.join()) {
            Some(Ok(result)) => result?,
            Some(Err(_)) => return Err(CameraError::Recorder),
            None => Recorded::new(""),
        };
        self.note_framing();
        let mut stats = self.stats;
        // What this process publishes: the robot's view frames, when it renders them (and
        // their end of stream, once the last pending pose is rendered).
        if let Some(view) = self.view.take() {
            let rendered = view.finish()?;
            stats.published = rendered.published;
            stats
                .extra
                .insert("views_superseded".into(), rendered.superseded as f64);
        }
        recorded.put_into(&mut stats);
        // A camera that stops while on air puts its lamp out: the head no longer films for
        // the programme.
        if self.tally.lit == Some(true) && self.backend.set_tally(false) {
            self.tally.lit = Some(false);
            self.tally.changes += 1;
            stats.extra.insert("tally_off_at_stop".into(), 1.0);
            tracing::info!("tally put out: the camera process stops");
        }
        if self.tally.programmes > 0 {
            stats
                .extra
                .insert("tally_changes".into(), self.tally.changes as f64);
            stats
                .extra
                .insert("tally_programmes".into(), self.tally.programmes as f64);
        }
        let finished = self.backend.finish();
        if let Some(state) = finished.pose {
            stats.extra.insert("pan_deg".into(), state.pan_deg);
            stats.extra.insert("tilt_deg".into(), state.tilt_deg);
            stats.extra.insert("fov_deg".into(), state.fov_deg);
        }
        for (key, value) in finished.counters {
            stats.extra.insert(key.into(), value);
        }
        if !self.to_datagram.is_empty() {
            stats
                .latency_us
                .insert("capture_to_datagram".into(), self.to_datagram.summary());
            stats
                .histograms
                .insert("capture_to_datagram".into(), self.to_datagram);
        }
        stats
            .extra
            .insert("log_rows_dropped".into(), self.rows_dropped as f64);
        Ok(stats)
    }
}

/// Rows the recorder may be behind by before the camera drops them (about a minute at 50
/// fps).
const RECORDER_QUEUE: usize = 4096;

/// The shortest time between two saves of the recorder's histograms (compact JSON, a few
/// hundred kilobytes): a killed camera process leaves them behind for the report, short of
/// at most this long of rows, which the report counts as commands without latency.
const CHECKPOINT_EVERY: Duration = Duration::from_secs(1);

/// One applied command, as the recorder gets it.
#[derive(Debug, Clone, Copy)]
struct Row {
    command: PtzCommand,
    received_ns: u64,
    pose: PtzState,
}

/// The recorder's histograms, kept in the stats record they are saved in, under their
/// report names (`capture_to_features`, `capture_to_command`, `stage_<STAGES>`): a save
/// writes them where they are, with no copy.
#[derive(Debug)]
struct Recorded {
    stats: ServiceStats,
}

impl Recorded {
    fn new(name: &str) -> Self {
        let mut stats = ServiceStats::new(name);
        let keys = [
            "capture_to_features".to_owned(),
            "capture_to_command".to_owned(),
        ]
        .into_iter()
        .chain(STAGES.iter().map(|s| format!("stage_{s}")));
        for key in keys {
            stats
                .latency_us
                .insert(key.clone(), LatencySummary::default());
            stats.histograms.insert(key, LatencyHistogram::new());
        }
        Self { stats }
    }

    fn record(&mut self, key: &str, from_ns: u64, to_ns: u64) {
        if let Some(h) = self.stats.histograms.get_mut(key) {
            h.record_between(from_ns, to_ns);
        }
    }

    fn add(&mut self, row: &Row) {
        let c = &row.command;
        let capture_ns = c.stamp.capture_ns;
        self.record("capture_to_features", capture_ns, c.features_ns);
        self.record("capture_to_command", capture_ns, row.received_ns);
        // Stage by stage: what made the frame (decode or render; before capture for the
        // simulator, whose capture is its read-out), the grabber's write and send (a video's
        // decode too: its capture is the start of decoding), the frame's transport, vision,
        // control (with the features' transport), and the command's transport.
        // A live frame's capture is its presentation time on the source's clock: the time it
        // queued before the grabber read it is the first stage, and the grabber's own work
        // starts at the read.
        let queued_ns = u64::from(c.frame_queue_us) * 1000;
        self.record("stage_source_queue", 0, queued_ns);
        self.record("stage_produce", 0, c.frame_produce_us as u64 * 1000);
        // A command made from tracks (control's policy mode) does not carry the frame's
        // publish and receive times: those stages are not told, and its control stage
        // takes in the tracking worker.
        if c.frame_published_ns != 0 && c.vision_received_ns != 0 {
            self.record("stage_grab", capture_ns + queued_ns, c.frame_published_ns);
            self.record(
                "stage_frame_transport",
                c.frame_published_ns,
                c.vision_received_ns,
            );
            self.record("stage_vision", c.vision_received_ns, c.features_ns);
        }
        self.record("stage_control", c.features_ns, c.command_ns);
        self.record("stage_command_transport", c.command_ns, row.received_ns);
    }

    /// The record with its summaries brought up to date.
    fn summarised(&mut self) -> &ServiceStats {
        let ServiceStats {
            latency_us,
            histograms,
            ..
        } = &mut self.stats;
        for (key, summary) in latency_us.iter_mut() {
            if let Some(h) = histograms.get(key) {
                *summary = h.summary();
            }
        }
        &self.stats
    }

    /// Moves the histograms and their summaries into `stats`.
    fn put_into(mut self, stats: &mut ServiceStats) {
        self.summarised();
        stats.latency_us = self.stats.latency_us;
        stats.histograms = self.stats.histograms;
    }
}

/// Opens the per-frame log: a new file for a new run, the same file, appended to, for a
/// camera process that carries on from a crashed one.
fn open_log(
    path: &std::path::Path,
    append: bool,
) -> Result<(String, BufWriter<File>), CameraError> {
    let name = path.display().to_string();
    let failed = |source| CameraError::LatencyLog {
        path: name.clone(),
        source,
    };
    let file = if append {
        OpenOptions::new().create(true).append(true).open(path)
    } else {
        File::create(path)
    }
    .map_err(failed)?;
    let empty = file.metadata().map_err(failed)?.len() == 0;
    let mut w = BufWriter::new(file);
    if empty {
        writeln!(w, "sequence,capture_ns,capture_to_features_us,capture_to_command_us,pan_deg,tilt_deg,fov_deg,source_queue_us,frame_age_us,capture_utc_ns")
            .map_err(failed)?;
    }
    Ok((name, w))
}

/// The framing judge the recorder runs, if any, and where it puts what it judged.
struct Judging {
    judge: Option<FramingJudge>,
    counts: Arc<Mutex<FramingCounts>>,
}

impl Judging {
    fn judge(&mut self, row: &Row) {
        let sequence = row.command.stamp.sequence;
        if let Some(j) = self
            .judge
            .as_mut()
            .and_then(|j| j.judge(sequence, row.pose))
        {
            tracing::trace!(
                sequence,
                iou = j.iou,
                pan_error_deg = j.pan_error_deg,
                "framing judged"
            );
            self.counts
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .add(j.iou, j.pan_error_deg);
        }
    }
}

/// The recorder thread: records each row's latencies, judges its framing, writes its log line (flushed whenever
/// it has caught up, so a killed process loses no line it had written), and saves the
/// histograms whenever it has caught up, at most every [`CHECKPOINT_EVERY`].
fn record(
    rows: &Receiver<Row>,
    mut csv: Option<(String, BufWriter<File>)>,
    checkpoint: Option<PathBuf>,
    name: &str,
    mut judging: Judging,
) -> Result<Recorded, CameraError> {
    let mut recorded = Recorded::new(name);
    // UTC of a capture, for lining the log up with a broadcast's as-run log: CLOCK_REALTIME
    // less CLOCK_MONOTONIC, read once (a clock step during the run is not followed).
    let utc_offset_ns = realtime_ns() as i128 - monotonic_ns() as i128;
    let mut saved = Instant::now();
    let mut dirty = false;
    loop {
        // Asleep until a row comes; with a save pending, no longer than its spacing.
        let row = if dirty {
            match rows.recv_timeout(CHECKPOINT_EVERY) {
                Ok(row) => Some(row),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => break,
            }
        } else {
            match rows.recv() {
                Ok(row) => Some(row),
                Err(_) => break,
            }
        };
        if let Some(row) = row {
            recorded.add(&row);
            judging.judge(&row);
            dirty = true;
            if let Some((path, w)) = &mut csv {
                let c = &row.command;
                let capture_ns = c.stamp.capture_ns;
                writeln!(
                    w,
                    "{},{},{:.1},{:.1},{:.4},{:.4},{:.4},{},{:.1},{}",
                    c.stamp.sequence,
                    capture_ns,
                    c.features_ns.saturating_sub(capture_ns) as f64 / 1000.0,
                    row.received_ns.saturating_sub(capture_ns) as f64 / 1000.0,
                    row.pose.pan_deg,
                    row.pose.tilt_deg,
                    row.pose.fov_deg,
                    c.frame_queue_us,
                    c.frame_published_ns.saturating_sub(capture_ns) as f64 / 1000.0,
                    i128::from(capture_ns) + utc_offset_ns,
                )
                .and_then(|()| if rows.is_empty() { w.flush() } else { Ok(()) })
                .map_err(|source| CameraError::LatencyLog {
                    path: path.clone(),
                    source,
                })?;
            }
        }
        if dirty && rows.is_empty() && saved.elapsed() >= CHECKPOINT_EVERY {
            if let Some(path) = &checkpoint
                && let Err(e) = recorded.summarised().write_json(path)
            {
                tracing::debug!(path = %path.display(), error = %e, "cannot save the histograms");
            }
            saved = Instant::now();
            dirty = false;
        }
    }
    if let Some((path, mut w)) = csv {
        w.flush()
            .map_err(|source| CameraError::LatencyLog { path, source })?;
    }
    Ok(recorded)
}
