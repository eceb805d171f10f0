//! The camera controller process: PTZ commands in, a moving camera out. It is the end of the
//! pipeline and where latency is measured: from the frame's capture to the command arriving
//! here. It can attach to and detach from a running pipeline at any time.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::time::Duration;

use pitchcam_messages::{
    HeadPose, PtzCommand, TopicError, TopicPublisher, commands_topic, pose_topic,
};
use pitchcam_runtime::config::CameraHeadConfig;
use pitchcam_runtime::ipc::NodeSetupError;
use pitchcam_runtime::service::ServiceContext;
use pitchcam_runtime::worker::{Flow, WaitError, Wake, on_wakeups};
use pitchcam_runtime::{LatencyHistogram, ServiceStats, monotonic_ns};

mod view;

use pitchcam_sim::{AxisLimits, MotorLimits, PtzHead, PtzState};
pub use view::RobotView;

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
}

/// Runs the camera until the end of the stream or SIGINT/SIGTERM.
pub fn run(ctx: &ServiceContext) -> Result<ServiceStats, CameraError> {
    let config = &ctx.config.camera_head;
    let node = pitchcam_runtime::ipc::node(ctx.name)?;
    let commands = commands_topic(&node, &ctx.camera)?.subscriber()?;
    let report_interval = (config.report_interval_secs > 0.0)
        .then(|| Duration::from_secs_f64(config.report_interval_secs));
    let mut camera = CameraLoop::new(ctx, config)?;
    camera.pose = Some(pose_topic(&node, &ctx.camera)?.publisher()?);
    if config.render_view {
        camera.view = Some(RobotView::new(&node, &ctx.config)?);
        tracing::info!(view = %config.view_camera, "rendering the robot's view");
    }
    ctx.announce_ready();
    tracing::info!(commands = commands.name(), backend = %config.backend, "camera attached");
    on_wakeups(
        commands.listener(),
        report_interval,
        |wake| -> Result<Flow, CameraError> {
            if wake == Wake::Interval {
                camera.log_interval();
                return Ok(Flow::Continue);
            }
            while let Some(command) = commands.receive_value()? {
                if command.is_end_of_stream() {
                    if let Some(view) = &camera.view {
                        view.send_end_of_stream()?;
                    }
                    return Ok(Flow::Stop);
                }
                camera.apply(&command)?;
            }
            Ok(Flow::Continue)
        },
    )?;
    camera.finish()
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

fn start(config: &CameraHeadConfig) -> PtzState {
    PtzState {
        pan_deg: config.start_pan_deg,
        tilt_deg: config.start_tilt_deg,
        fov_deg: config.start_fov_deg,
    }
}

/// The stages of a frame's way to a command, as the report names them.
pub const STAGES: [&str; 6] = [
    "produce",
    "grab",
    "frame_transport",
    "vision",
    "control",
    "command_transport",
];

/// The camera's state: the head, the latency histograms and the optional per-frame log.
struct CameraLoop {
    head: PtzHead,
    budget_ns: u64,
    stats: ServiceStats,
    capture_to_features: LatencyHistogram,
    capture_to_command: LatencyHistogram,
    /// Each stage's share, in [`STAGES`] order.
    stages: [LatencyHistogram; STAGES.len()],
    interval: LatencyHistogram,
    /// The previous frame's sequence and capture time.
    previous: Option<(u64, u64)>,
    csv: Option<(String, BufWriter<File>)>,
    view: Option<RobotView>,
    views_published: u64,
    /// Where the head reports its pose after each command.
    pose: Option<TopicPublisher<HeadPose, ()>>,
}

impl CameraLoop {
    fn new(ctx: &ServiceContext, config: &CameraHeadConfig) -> Result<Self, CameraError> {
        let csv = match &config.latency_csv {
            Some(path) => {
                let name = path.display().to_string();
                let file = File::create(path).map_err(|source| CameraError::LatencyLog {
                    path: name.clone(),
                    source,
                })?;
                let mut w = BufWriter::new(file);
                writeln!(w, "sequence,capture_ns,capture_to_features_us,capture_to_command_us,pan_deg,tilt_deg,fov_deg")
                    .map_err(|source| CameraError::LatencyLog { path: name.clone(), source })?;
                Some((name, w))
            }
            None => None,
        };
        Ok(Self {
            head: PtzHead::new(&motor_limits(config), start(config)),
            budget_ns: ctx.config.budget_us * 1000,
            stats: ServiceStats::new(ctx.name),
            capture_to_features: LatencyHistogram::new(),
            capture_to_command: LatencyHistogram::new(),
            stages: std::array::from_fn(|_| LatencyHistogram::new()),
            interval: LatencyHistogram::new(),
            previous: None,
            csv,
            view: None,
            views_published: 0,
            pose: None,
        })
    }

    fn apply(&mut self, command: &PtzCommand) -> Result<(), CameraError> {
        let received_ns = monotonic_ns();
        let capture_ns = command.stamp.capture_ns;
        self.capture_to_features
            .record_between(capture_ns, command.features_ns);
        self.capture_to_command
            .record_between(capture_ns, received_ns);
        // Stage by stage: what made the frame (decode or render; before capture for the
        // simulator, whose capture is its read-out), the grabber's write and send (a video's
        // decode too: its capture is the start of decoding), the frame's transport, vision,
        // control (with the features' transport), and the command's transport.
        let [
            produce,
            grab,
            frame_transport,
            vision,
            control,
            command_transport,
        ] = &mut self.stages;
        produce.record_ns(command.frame_produce_us as u64 * 1000);
        grab.record_between(capture_ns, command.frame_published_ns);
        frame_transport.record_between(command.frame_published_ns, command.vision_received_ns);
        vision.record_between(command.vision_received_ns, command.features_ns);
        control.record_between(command.features_ns, command.command_ns);
        command_transport.record_between(command.command_ns, received_ns);
        let latency_ns = received_ns.saturating_sub(capture_ns);
        if latency_ns > self.budget_ns {
            self.stats.over_budget += 1;
        }
        self.stats.received += 1;
        self.stats.note_sequence(command.stamp.sequence);
        // The head moves in stream time, as the world it films does: one frame interval per
        // frame of a paced source (the robot's view renders the world at the frame's
        // sequence), else from one frame's capture to the next.
        if let Some((previous_sequence, previous_capture)) = self.previous {
            let dt = if command.fps_millihertz > 0 {
                command.stamp.sequence.saturating_sub(previous_sequence) as f64 * 1000.0
                    / command.fps_millihertz as f64
            } else {
                capture_ns.saturating_sub(previous_capture) as f64 / 1e9
            };
            self.head.step(
                command.pan_dps as f64,
                command.tilt_dps as f64,
                command.fov_dps as f64,
                dt,
            );
        }
        self.previous = Some((command.stamp.sequence, capture_ns));
        if let Some(publisher) = &self.pose {
            let state = self.head.state();
            publisher.send_value(HeadPose {
                stamp: command.stamp,
                pan_deg: state.pan_deg as f32,
                tilt_deg: state.tilt_deg as f32,
                fov_deg: state.fov_deg as f32,
                flags: 0,
            })?;
        }
        if let Some(view) = &mut self.view
            && view.publish(command.stamp, self.head.state())?
        {
            self.views_published += 1;
        }
        self.interval.record_between(capture_ns, received_ns);
        tracing::trace!(
            sequence = command.stamp.sequence,
            latency_us = latency_ns / 1000,
            "command applied"
        );
        if let Some((path, w)) = &mut self.csv {
            writeln!(
                w,
                "{},{},{:.1},{:.1},{:.4},{:.4},{:.4}",
                command.stamp.sequence,
                capture_ns,
                command.features_ns.saturating_sub(capture_ns) as f64 / 1000.0,
                latency_ns as f64 / 1000.0,
                self.head.state().pan_deg,
                self.head.state().tilt_deg,
                self.head.state().fov_deg
            )
            .map_err(|source| CameraError::LatencyLog {
                path: path.clone(),
                source,
            })?;
        }
        Ok(())
    }

    /// The live readout: latency since the last report.
    fn log_interval(&mut self) {
        if self.interval.is_empty() {
            return;
        }
        let s = self.interval.summary();
        tracing::info!(
            frames = s.count,
            p50_us = s.p50,
            p99_us = s.p99,
            max_us = s.max,
            pan_deg = format!("{:.2}", self.head.state().pan_deg),
            "capture to command"
        );
        self.interval = LatencyHistogram::new();
    }

    fn finish(mut self) -> Result<ServiceStats, CameraError> {
        if let Some((path, mut w)) = self.csv.take() {
            w.flush()
                .map_err(|source| CameraError::LatencyLog { path, source })?;
        }
        let mut stats = self.stats;
        // What this process publishes: the robot's view frames, when it renders them.
        stats.published = self.views_published;
        stats.latency_us.insert(
            "capture_to_features".into(),
            self.capture_to_features.summary(),
        );
        stats.latency_us.insert(
            "capture_to_command".into(),
            self.capture_to_command.summary(),
        );
        for (name, histogram) in STAGES.iter().zip(&self.stages) {
            stats
                .latency_us
                .insert(format!("stage_{name}"), histogram.summary());
        }
        stats
            .extra
            .insert("pan_deg".into(), self.head.state().pan_deg);
        stats
            .extra
            .insert("tilt_deg".into(), self.head.state().tilt_deg);
        stats
            .extra
            .insert("fov_deg".into(), self.head.state().fov_deg);
        Ok(stats)
    }
}
