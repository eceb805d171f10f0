//! Control: features in, PTZ commands out.
//!
//! The demonstrator's camera motion (vision's features of his frames) goes through an inverse
//! model to become the robot's velocity command. The model is the robot's own, learnt from
//! motor babbling ([`model`]: K nearest neighbours or an RBF network, queried at the robot's
//! zoom state, which the head reports on `pitchcam/<camera>/pose`), or the hand-written
//! pinhole model as a fallback.
//!
//! In `anchored` mode the robot's view, processed by a second vision worker, is registered to
//! the demonstrator's frame of the same capture time ([`anchor`]); the smoothed pointing error
//! adds a bounded correction to the command, so that error cannot accumulate. Every features
//! message of the demonstrator is used, in order: a skipped one would be camera motion lost.

pub mod anchor;
pub mod autonomous;
pub mod framing;
mod inverse;
pub mod model;

use std::collections::VecDeque;

use pitchcam_messages::{
    CameraId, CameraIdError, Features, HeadPose, PtzCommand, TopicError, commands_topic,
    features_topic, flags, pose_topic, tracks_topic,
};
use pitchcam_runtime::config::{ControlConfig, Fallback, ImitationMode, InverseModelKind};
use pitchcam_runtime::ipc::NodeSetupError;
use pitchcam_runtime::service::{ExitKind, ServiceContext};
use pitchcam_runtime::worker::{Flow, WaitError, Wake, on_any_wakeup};
use pitchcam_runtime::{ServiceStats, monotonic_ns};

pub use inverse::HandInverseModel;
use model::{InternalModels, Method, ModelError, ModelFile, Motion};

/// What can stop control.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    #[error(transparent)]
    Node(#[from] NodeSetupError),
    #[error(transparent)]
    Topic(#[from] TopicError),
    #[error(transparent)]
    Wait(#[from] WaitError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("camera_head.view_camera: {0}")]
    ViewCamera(#[from] CameraIdError),
    #[error(transparent)]
    Policy(#[from] framing::PolicyFileError),
    #[error("control.policy_tracks_camera: {0}")]
    TracksCamera(CameraIdError),
}

/// The inverse model in use.
#[derive(Debug, Clone)]
pub enum Inverse {
    Hand(HandInverseModel),
    Learnt {
        method: Method,
        models: Box<InternalModels>,
    },
}

impl Inverse {
    /// The configured model: the learnt one from its file, or the hand-written one.
    pub fn from_config(config: &ControlConfig) -> Result<Self, ModelError> {
        let method = match config.inverse_model {
            InverseModelKind::Hand => return Ok(Inverse::Hand(HandInverseModel::new(config))),
            InverseModelKind::Knn => Method::Knn,
            InverseModelKind::Rbf => Method::Rbf,
        };
        let Some(path) = &config.model_path else {
            return Ok(Inverse::Hand(HandInverseModel::new(config)));
        };
        if !path.exists() && config.fallback == Fallback::Hand {
            tracing::warn!(
                model = %path.display(),
                "no learnt model file (make one with `pitchcam learn`); using the hand-written inverse model, as control.fallback says"
            );
            return Ok(Inverse::Hand(HandInverseModel::new(config)));
        }
        let file = ModelFile::load(path)?;
        tracing::info!(
            model = %path.display(),
            %method,
            samples = file.samples.len(),
            "learnt inverse model"
        );
        Ok(Inverse::Learnt {
            method,
            models: Box::new(file.models(method)),
        })
    }

    pub fn name(&self) -> String {
        match self {
            Inverse::Hand(_) => "hand".into(),
            Inverse::Learnt { method, .. } => method.to_string(),
        }
    }
}

impl ExitKind for ControlError {}

/// Runs control until the end of the stream or SIGINT/SIGTERM.
pub fn run(ctx: &ServiceContext) -> Result<ServiceStats, ControlError> {
    if ctx.config.control.mode == ImitationMode::Policy {
        return run_autonomous(ctx);
    }
    let node = &ctx.node;
    let features = features_topic(node, &ctx.camera)?.subscriber()?;
    let commands = commands_topic(node, &ctx.camera)?.publisher()?;
    let poses = pose_topic(node, &ctx.camera)?.subscriber()?;
    let anchored = ctx.config.control.mode == ImitationMode::Anchored;
    let view_camera: CameraId = ctx.config.camera_head.view_camera.parse()?;
    let robot = if anchored {
        Some(features_topic(node, &view_camera)?.subscriber()?)
    } else {
        None
    };
    let inverse = Inverse::from_config(&ctx.config.control)?;
    let mut controller = Controller::new(
        inverse,
        &ctx.config.control,
        ctx.config.camera_head.start_fov_deg,
    );
    let mut stats = ServiceStats::new(ctx.name);
    ctx.announce_ready();
    tracing::info!(
        model = controller.inverse.name(),
        mode = ?ctx.config.control.mode,
        "control attached"
    );
    let mut upstream = pitchcam_runtime::stats::Upstream::default();
    let mut listeners = vec![features.listener(), poses.listener()];
    if let Some(r) = &robot {
        listeners.push(r.listener());
    }
    on_any_wakeup(&listeners, None, |_| -> Result<Flow, ControlError> {
        while let Some(pose) = poses.receive_value()? {
            controller.note_pose(pose);
        }
        if let Some(r) = &robot {
            while let Some(view) = r.receive_value()? {
                if !view.is_end_of_stream() {
                    controller.note_robot_view(&view);
                }
            }
        }
        while let Some(message) = features.receive_value()? {
            if !message.is_end_of_stream() && stats.already_seen(message.stamp.sequence) {
                ctx.publish_live(&stats);
                continue;
            }
            stats.overflowed += upstream.overflowed(&message, stats.last_sequence);
            let mut command = controller.command(&message);
            command.upstream_skipped_total = message.skipped_total + stats.overflowed;
            command.vision_pid = message.publisher_pid;
            command.control_pid = std::process::id();
            commands.send_value(command)?;
            if message.is_end_of_stream() {
                stats.ended = true;
                ctx.publish_live(&stats);
                return Ok(Flow::Stop);
            }
            stats.received += 1;
            stats.published += 1;
            stats.note_sequence(message.stamp.sequence);
            stats.last_capture_ns = message.stamp.capture_ns;
            stats.note_output(command.command_ns);
            ctx.publish_live(&stats);
            tracing::trace!(
                sequence = message.stamp.sequence,
                pan_dps = command.pan_dps,
                tilt_dps = command.tilt_dps,
                fov_dps = command.fov_dps,
                "command"
            );
        }
        Ok(Flow::Continue)
    })?;
    stats
        .extra
        .insert("anchors".into(), controller.anchors as f64);
    stats
        .extra
        .insert("robot_views".into(), controller.robot_views as f64);
    Ok(stats)
}

/// How long without tracks before control says so, and how often it looks.
const TRACKS_SILENT: std::time::Duration = std::time::Duration::from_secs(2);
const TRACKS_SILENCE_CHECK: std::time::Duration = std::time::Duration::from_millis(500);

/// Policy mode: tracks in, commands out, through the framing policy ([`autonomous`]). Every
/// tracks message is used, in order; the frames the tracks skipped are told the camera as
/// upstream skips.
fn run_autonomous(ctx: &ServiceContext) -> Result<ServiceStats, ControlError> {
    let node = &ctx.node;
    let config = &ctx.config.control;
    let tracks_camera: CameraId = match &config.policy_tracks_camera {
        Some(c) => c.parse().map_err(ControlError::TracksCamera)?,
        None => ctx.camera,
    };
    // Another pipeline's tracks (one tracker for several robots): the frames that pipeline
    // skipped (gaps in the tracks' sequences) are this one's frames never commanded, and
    // are counted as this stage's skipped. Its own tracks' gaps are its vision's skips,
    // counted there.
    let foreign_tracks = tracks_camera != ctx.camera;
    let tracks = tracks_topic(node, &tracks_camera)?.subscriber()?;
    let commands = commands_topic(node, &ctx.camera)?.publisher()?;
    let poses = pose_topic(node, &ctx.camera)?.subscriber()?;
    let head = &ctx.config.camera_head;
    let mut autonomous = autonomous::Autonomous::from_config(
        config,
        Inverse::from_config(config)?,
        framing::View {
            pan_deg: head.start_pan_deg,
            tilt_deg: head.start_tilt_deg,
            fov_deg: head.start_fov_deg,
        },
    )?;
    let mut stats = ServiceStats::new(ctx.name);
    ctx.announce_ready();
    tracing::info!(
        tracks = tracks.name(),
        "control attached: filming on its own"
    );
    // Silence on the tracks is told once per silence (a pipeline framing from another's
    // tracks, started without it, would otherwise wait without a word).
    let mut last_tracks = std::time::Instant::now();
    let mut told_silent = false;
    on_any_wakeup(
        &[tracks.listener(), poses.listener()],
        Some(TRACKS_SILENCE_CHECK),
        |wake| -> Result<Flow, ControlError> {
            if wake == Wake::Interval {
                let silent = last_tracks.elapsed();
                if silent >= TRACKS_SILENT && !told_silent {
                    told_silent = true;
                    tracing::warn!(
                        tracks = tracks.name(),
                        silent_s = silent.as_secs(),
                        "no tracks from camera {tracks_camera} for {} s: the head holds its pose; is that camera's pipeline (or a bridge importing its tracks) running?",
                        silent.as_secs()
                    );
                }
                return Ok(Flow::Continue);
            }
            while let Some(pose) = poses.receive_value()? {
                autonomous.note_pose(&pose);
            }
            while let Some(message) = tracks.receive_value()? {
                last_tracks = std::time::Instant::now();
                if told_silent {
                    told_silent = false;
                    tracing::info!(
                        tracks = tracks.name(),
                        "tracks from camera {tracks_camera} again"
                    );
                }
                let end = message.flags & flags::END_OF_STREAM != 0;
                if !end && stats.already_seen(message.stamp.sequence) {
                    continue;
                }
                let mut command = autonomous.command(&message);
                command.upstream_skipped_total = autonomous.skipped;
                command.control_pid = std::process::id();
                commands.send_value(command)?;
                if end {
                    stats.ended = true;
                    ctx.publish_live(&stats);
                    return Ok(Flow::Stop);
                }
                stats.received += 1;
                stats.published += 1;
                if foreign_tracks {
                    stats.skipped = autonomous.skipped;
                }
                stats.note_sequence(message.stamp.sequence);
                stats.last_capture_ns = message.stamp.capture_ns;
                stats.note_output(command.command_ns);
                ctx.publish_live(&stats);
            }
            Ok(Flow::Continue)
        },
    )?;
    Ok(stats)
}

/// Frames of the demonstrator kept for registration with the robot's view, which comes a few
/// frames later.
const KEEP: usize = 64;

/// Smooths velocity commands (pan, tilt, fov): a critically damped alpha-beta tracker.
#[derive(Debug)]
pub struct CommandSmoother {
    /// Its time constant, seconds (0: no smoothing).
    pub secs: f64,
    /// The smoothed command and its rate of change.
    smoothed: [f64; 3],
    rate: [f64; 3],
    started: bool,
    /// The warning that it started over, at most once a second.
    reset_warning: pitchcam_runtime::ratelimit::RateLimit,
}

impl CommandSmoother {
    pub fn new(secs: f64) -> Self {
        Self {
            secs,
            smoothed: [0.0; 3],
            rate: [0.0; 3],
            started: false,
            reset_warning: pitchcam_runtime::ratelimit::RateLimit::new(
                std::time::Duration::from_secs(1),
            ),
        }
    }

    /// Smooths the command with an alpha-beta tracker (a critically damped second-order
    /// filter of natural frequency 1 / `command_smoothing_secs`): it tracks the command and
    /// its rate of change, so a steadily accelerating pan comes through without lag while
    /// frame-to-frame noise is damped.
    pub fn smooth(&mut self, velocity: &mut [f64; 3], dt: f64) {
        // A state that is not finite (a NaN that got in) would stay so for ever: start over.
        let finite = self
            .smoothed
            .iter()
            .chain(&self.rate)
            .all(|v| v.is_finite());
        if !finite {
            if let Some(held) = self.reset_warning.allow(monotonic_ns()) {
                tracing::warn!(
                    more_since_last = held,
                    "the command smoother's state was not finite: it starts over"
                );
            }
            self.started = false;
        }
        if !velocity.iter().all(|v| v.is_finite()) {
            // Nothing to smooth toward: the camera refuses such a command, and the
            // smoother keeps its state for the next.
            return;
        }
        if !self.started {
            self.smoothed = *velocity;
            self.rate = [0.0; 3];
            self.started = true;
            return;
        }
        let w = (dt / self.secs).min(1.0);
        let beta = w * w;
        let alpha = (2.0 * w - beta / 2.0).min(1.0);
        for ((v, s), r) in velocity
            .iter_mut()
            .zip(&mut self.smoothed)
            .zip(&mut self.rate)
        {
            let predicted = *s + *r * dt;
            let residual = *v - predicted;
            *s = predicted + alpha * residual;
            *r += beta / dt * residual;
            *v = *s;
        }
    }
}

/// Turns each features message into a command.
#[derive(Debug)]
pub struct Controller {
    inverse: Inverse,
    mode: ImitationMode,
    max: [f64; 3],
    gain_per_sec: f64,
    smoothing_secs: f64,
    smoother: CommandSmoother,
    anchor_max_dps: f64,
    previous_capture_ns: Option<u64>,
    /// The demonstrator's frame interval, seconds, as the last features message told it.
    interval_secs: f64,
    /// The head's latest reported pose, and its recent ones by frame.
    pose: Option<HeadPose>,
    poses: VecDeque<HeadPose>,
    start_fov_deg: f64,
    /// The demonstrator's recent features, for registration.
    demo: VecDeque<Features>,
    /// The smoothed pointing error (demonstrator minus robot): pan, tilt, fov.
    error: [f64; 3],
    last_anchor_sequence: Option<u64>,
    /// Where the last registration found the views: scale and shift.
    prior: Option<(f64, f64, f64)>,
    /// Registrations made, and robot views seen.
    pub anchors: u64,
    pub robot_views: u64,
}

impl Controller {
    pub fn new(inverse: Inverse, config: &ControlConfig, start_fov_deg: f64) -> Self {
        Self {
            inverse,
            mode: config.mode,
            max: [config.max_pan_dps, config.max_tilt_dps, config.max_fov_dps],
            gain_per_sec: config.anchor_gain_per_sec,
            smoothing_secs: config.anchor_smoothing_secs,
            smoother: CommandSmoother::new(config.command_smoothing_secs),
            anchor_max_dps: config.anchor_max_dps,
            previous_capture_ns: None,
            interval_secs: 0.04,
            pose: None,
            poses: VecDeque::with_capacity(KEEP),
            start_fov_deg,
            demo: VecDeque::with_capacity(KEEP),
            error: [0.0; 3],
            last_anchor_sequence: None,
            prior: None,
            anchors: 0,
            robot_views: 0,
        }
    }

    /// The head's reported pose after a command.
    pub fn note_pose(&mut self, pose: HeadPose) {
        if self.poses.len() == KEEP {
            self.poses.pop_front();
        }
        self.poses.push_back(pose);
        self.pose = Some(pose);
    }

    /// The robot's view of a frame, as its vision saw it: registered to the demonstrator's
    /// frame of the same capture, it updates the pointing error.
    pub fn note_robot_view(&mut self, view: &Features) {
        self.robot_views += 1;
        let sequence = view.stamp.sequence;
        if self.last_anchor_sequence.is_some_and(|s| sequence <= s) {
            return;
        }
        let Some(demo) = self.demo.iter().find(|d| d.stamp.sequence == sequence) else {
            return;
        };
        let Some(pose) = self.poses.iter().find(|p| p.stamp.sequence == sequence) else {
            return;
        };
        let Some(registration) = anchor::register(demo, view, self.prior) else {
            return;
        };
        self.prior = Some((registration.scale, registration.dx_px, registration.dy_px));
        let e =
            registration.pose_error(view.image_width, pose.fov_deg as f64, pose.tilt_deg as f64);
        let dt = self.interval_secs;
        let keep = if self.smoothing_secs > 0.0 {
            (-dt / self.smoothing_secs).exp()
        } else {
            0.0
        };
        let measured = [e.pan_deg, e.tilt_deg, e.fov_deg];
        if !measured.iter().all(|m| m.is_finite()) {
            // A pose or a registration that is not finite measures nothing.
            self.prior = None;
            return;
        }
        for (s, m) in self.error.iter_mut().zip(measured) {
            // A filter state that is not finite starts over from the measurement.
            *s = if s.is_finite() {
                m + (*s - m) * keep
            } else {
                m
            };
        }
        self.last_anchor_sequence = Some(sequence);
        self.anchors += 1;
        tracing::trace!(
            sequence,
            pan_err_deg = e.pan_deg,
            tilt_err_deg = e.tilt_deg,
            fov_err_deg = e.fov_deg,
            matched = registration.matched,
            "anchor"
        );
    }

    pub fn command(&mut self, features: &Features) -> PtzCommand {
        let mut command = PtzCommand {
            stamp: features.stamp,
            frame_published_ns: features.frame_published_ns,
            vision_received_ns: features.received_ns,
            frame_produce_us: features.frame_produce_us,
            frame_queue_us: features.frame_queue_us,
            fps_millihertz: features.fps_millihertz,
            features_ns: features.features_ns,
            ..PtzCommand::default()
        };
        if features.is_end_of_stream() {
            command.flags = flags::END_OF_STREAM;
            command.command_ns = monotonic_ns();
            return command;
        }
        let span = features.flow_span_frames.max(1) as f64;
        let interval_secs = if features.fps_millihertz > 0 {
            1000.0 / features.fps_millihertz as f64
        } else {
            // Unpaced source: the capture clock tells the frame interval.
            self.previous_capture_ns
                .map(|p| features.stamp.capture_ns.saturating_sub(p) as f64 / 1e9 / span)
                .filter(|s| *s > 0.0)
                .unwrap_or(0.02)
        };
        self.previous_capture_ns = Some(features.stamp.capture_ns);
        self.interval_secs = interval_secs;
        if self.mode == ImitationMode::Anchored {
            if self.demo.len() == KEEP {
                self.demo.pop_front();
            }
            self.demo.push_back(*features);
        }
        let mut velocity = [0.0; 3];
        match &self.inverse {
            Inverse::Hand(hand) => {
                if features.flags & flags::FLOW_VALID != 0 {
                    let (pan, tilt) = hand.velocity_for_flow(
                        features.flow_dx_px as f64 / span,
                        features.flow_dy_px as f64 / span,
                        features.image_width,
                        interval_secs,
                    );
                    velocity = [pan, tilt, 0.0];
                }
            }
            Inverse::Learnt { models, .. } => {
                if let Some(motion) = Motion::from_features(features, span * interval_secs) {
                    let fov = self.pose.map_or(self.start_fov_deg, |p| p.fov_deg as f64);
                    velocity = models.command_for(fov, motion).as_array();
                }
            }
        }
        if self.mode == ImitationMode::Anchored {
            for (v, e) in velocity.iter_mut().zip(self.error) {
                *v += (self.gain_per_sec * e).clamp(-self.anchor_max_dps, self.anchor_max_dps);
            }
        }
        if self.smoother.secs > 0.0 {
            self.smoother.smooth(&mut velocity, span * interval_secs);
        }
        let [pan, tilt, fov] = velocity;
        command.pan_dps = pan.clamp(-self.max[0], self.max[0]) as f32;
        command.tilt_dps = tilt.clamp(-self.max[1], self.max[1]) as f32;
        command.fov_dps = fov.clamp(-self.max[2], self.max[2]) as f32;
        command.command_ns = monotonic_ns();
        command
    }
}
