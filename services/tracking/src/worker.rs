//! The tracking worker: a camera's features (every message, in order, as vision published
//! them) and its frames (for the players' colours, read where the grabber wrote them) in, the
//! tracks of every frame out on `pitchcam/<camera>/tracks`.

use iceoryx2::prelude::ipc;
use iceoryx2::sample::Sample;
use pitchcam_messages::{
    BallTrack, Features, FrameHeader, MAX_TRACKS, TopicError, TopicSubscriber, TrackState, Tracks,
    ball_flags, ball_state, features_topic, flags, frames_topic, track_flags, tracks_topic,
};
use pitchcam_runtime::config::TrackingConfig;
use pitchcam_runtime::ipc::NodeSetupError;
use pitchcam_runtime::service::{ExitKind, ServiceContext};
use pitchcam_runtime::worker::{Flow, WaitError, on_any_wakeup};
use pitchcam_runtime::{LatencyHistogram, ServiceStats, monotonic_ns};

use crate::appearance::{FrameImage, GrassColour};
use crate::ball::{BallConfig, BallEstimate, BallSighting, BallStatus, BallTracker, BallView};
use crate::filter::{CameraMotion, Detection, Ground, Tracker, TrackerConfig};
use crate::ground::Homography;

/// What can stop tracking.
#[derive(Debug, thiserror::Error)]
pub enum TrackingError {
    #[error(transparent)]
    Node(#[from] NodeSetupError),
    #[error(transparent)]
    Topic(#[from] TopicError),
    #[error(transparent)]
    Wait(#[from] WaitError),
}

impl ExitKind for TrackingError {}

/// The filter's settings from the pipeline's `[tracking]` section.
pub fn tracker_config(c: &TrackingConfig) -> TrackerConfig {
    TrackerConfig {
        particles: c.particles as usize,
        position_noise_px: c.position_noise_px as f32,
        velocity_noise_px: c.velocity_noise_px as f32,
        position_noise_m: c.position_noise_m as f32,
        velocity_noise_m: c.velocity_noise_m as f32,
        max_unseen: c.max_unseen_frames,
        position_sigma_heights: c.position_sigma_heights as f32,
        appearance_power: c.appearance_power as f32,
        confirm_hits: c.confirm_hits,
        max_misses: c.max_misses,
        seed: c.seed,
    }
}

type FrameSample = Sample<ipc::Service, [u8], FrameHeader>;

/// The frame period assumed when the source gives no rate, seconds.
const DEFAULT_FRAME_SECS: f64 = 0.04;

/// The trackers (players and ball) and the frame they may read colours from.
#[derive(Debug)]
pub struct TrackingStage {
    tracker: Tracker,
    ball: BallTracker,
    /// The sequence of the last features tracked: the ball's time step spans the frames
    /// skipped since.
    last_sequence: Option<u64>,
    players_on_pitch: Vec<(u32, [f64; 2])>,
    grass: GrassColour,
    /// The newest frame received, held until features of a later frame arrive.
    held: Option<FrameSample>,
    /// Features whose frame had been overwritten before they arrived: tracked by position.
    pub colours_missed: u64,
    /// Scratch space kept between frames: the frame's detections, the tracks' order.
    detections: Vec<Detection>,
    order: Vec<usize>,
}

impl TrackingStage {
    pub fn new(config: TrackerConfig) -> Self {
        Self {
            tracker: Tracker::new(config),
            ball: BallTracker::new(BallConfig::default()),
            last_sequence: None,
            players_on_pitch: Vec::new(),
            grass: GrassColour::default(),
            held: None,
            colours_missed: 0,
            detections: Vec::new(),
            order: Vec::new(),
        }
    }

    /// The frame of `sequence`, if it is still in the subscriber's one-sample buffer: the
    /// held frame is let go for a newer one only once features have caught up with it.
    fn frame_of(
        &mut self,
        frames: &TopicSubscriber<[u8], FrameHeader>,
        sequence: u64,
    ) -> Result<Option<&FrameSample>, TopicError> {
        let held_sequence = self.held.as_ref().map(|s| s.user_header().stamp.sequence);
        if held_sequence.is_none_or(|h| h < sequence) {
            // Let go first: a frame subscriber may borrow one sample.
            self.held = None;
            self.held = frames.receive_newest()?;
        }
        Ok(self
            .held
            .as_ref()
            .filter(|s| s.user_header().stamp.sequence == sequence))
    }

    /// Tracks one features message (and its frame's colours when the frame is still there).
    pub fn track(
        &mut self,
        frames: &TopicSubscriber<[u8], FrameHeader>,
        features: &Features,
    ) -> Result<Tracks, TopicError> {
        let (width, height) = (features.image_width as f32, features.image_height as f32);
        let grass = self.grass;
        let mut detections = std::mem::take(&mut self.detections);
        detections.clear();
        detections.extend(
            features
                .players()
                .iter()
                .map(|b| Detection::new(b.x0, b.y0, b.x1, b.y1)),
        );
        let frame = self.frame_of(frames, features.stamp.sequence)?;
        let colours_read = match frame {
            Some(sample) => {
                let header = *sample.user_header();
                let payload = sample.payload();
                if let Ok(format) = header.validate(payload.len())
                    && header.width == features.image_width
                    && header.height == features.image_height
                {
                    let image = FrameImage {
                        data: payload,
                        width: header.width as usize,
                        height: header.height as usize,
                        stride_bytes: header.stride_bytes as usize,
                        format,
                    };
                    for d in &mut detections {
                        let [x0, y0, x1, y1] = image.refine([d.x0, d.y0, d.x1, d.y1], &grass);
                        *d = Detection {
                            appearance: image.appearance([x0, y0, x1, y1], &grass),
                            ..Detection::new(x0, y0, x1, y1)
                        };
                    }
                    true
                } else {
                    false
                }
            }
            None => false,
        };
        if !colours_read {
            self.colours_missed += 1;
        }
        let cut = features.flags & flags::CUT != 0;
        let motion = if cut {
            self.tracker.reset();
            CameraMotion::NONE
        } else if features.flags & flags::MOTION_VALID != 0 {
            CameraMotion {
                scale: features.motion_scale,
                rotation_rad: features.motion_rotation_rad,
                centre: [width / 2.0, height / 2.0],
                shift: [features.motion_centre_dx_px, features.motion_centre_dy_px],
            }
        } else {
            CameraMotion::NONE
        };
        if width > 0.0 && height > 0.0 {
            self.tracker.set_view(width, height);
        }
        // A frame vision registered to the pitch is tracked on it, in metres, through its own
        // homography (never the truth's); one without a registration, in the image.
        match registered_ground(features) {
            Some(h) if !cut => self.tracker.step_on(&Ground::Pitch(h), &detections),
            _ => self.tracker.step(&motion, &detections),
        }
        self.detections = detections;
        let ball = self.track_ball(features);
        let mut message = self.message(features, cut, colours_read);
        message.ball = ball_message(&ball);
        Ok(message)
    }

    /// Steps the ball's filter on to this frame: the ball and its shadow as vision found
    /// them, placed through the frame's registration, the players on the pitch to hold it.
    fn track_ball(&mut self, features: &Features) -> BallEstimate {
        let frame_secs = match features.fps_millihertz {
            0 => DEFAULT_FRAME_SECS,
            mhz => 1000.0 / f64::from(mhz),
        };
        let frames = self.last_sequence.map_or(1, |last| {
            features.stamp.sequence.saturating_sub(last).max(1)
        });
        self.last_sequence = Some(features.stamp.sequence);
        let view = registered_view(features);
        let seen = (features.flags & flags::BALL_SEEN != 0).then(|| BallSighting {
            image_px: [f64::from(features.ball_x_px), f64::from(features.ball_y_px)],
            shadow_px: (features.flags & flags::BALL_SHADOW != 0).then(|| {
                [
                    f64::from(features.ball_shadow_x_px),
                    f64::from(features.ball_shadow_y_px),
                ]
            }),
        });
        self.tracker.players_on_pitch(&mut self.players_on_pitch);
        self.ball.step(
            frame_secs * frames as f64,
            view.as_ref(),
            seen.as_ref(),
            &self.players_on_pitch,
        )
    }

    /// The tracks message: confirmed tracks first, then tentative ones, as many as fit.
    fn message(&mut self, features: &Features, cut: bool, colours_read: bool) -> Tracks {
        let mut message = Tracks {
            stamp: features.stamp,
            features_ns: features.features_ns,
            flags: if cut { flags::CUT } else { 0 },
            tracks_in_view: 0,
            colours_read: colours_read.into(),
            ..Tracks::default()
        };
        let tracks = self.tracker.tracks();
        let mut order = std::mem::take(&mut self.order);
        order.clear();
        order.extend((0..tracks.len()).filter(|&i| !tracks[i].out_of_view()));
        order.sort_by_key(|&i| (!tracks[i].confirmed, tracks[i].id));
        for (slot, t) in message
            .tracks
            .iter_mut()
            .zip(order.iter().take(MAX_TRACKS).map(|&i| &tracks[i]))
        {
            let b = t.bounds();
            let (_, v) = t.estimate();
            let pitch = t.pitch_position();
            let mut bits = 0;
            if pitch.is_some() {
                bits |= track_flags::PITCH_VALID;
            }
            if t.confirmed {
                bits |= track_flags::CONFIRMED;
            }
            if t.misses > 0 {
                bits |= track_flags::PREDICTED;
            }
            if t.is_reported() {
                bits |= track_flags::REPORTED;
            }
            *slot = TrackState {
                id: t.id,
                team: t.team,
                x0: b.x0,
                y0: b.y0,
                x1: b.x1,
                y1: b.y1,
                pitch_x_m: pitch.map_or(0.0, |p| p[0]),
                pitch_y_m: pitch.map_or(0.0, |p| p[1]),
                velocity_x_px: v[0],
                velocity_y_px: v[1],
                confidence: t.confidence(),
                flags: bits,
            };
        }
        message.tracks_in_view = order.len() as u32;
        message.track_count = order.len().min(MAX_TRACKS) as u32;
        self.order = order;
        message.tracks_ns = monotonic_ns();
        message
    }
}

/// Runs tracking until the end of the stream or SIGINT/SIGTERM.
pub fn run(ctx: &ServiceContext) -> Result<ServiceStats, TrackingError> {
    let node = &ctx.node;
    let features = features_topic(node, &ctx.camera)?.subscriber()?;
    let frames = frames_topic(node, &ctx.camera)?.subscriber()?;
    let tracks = tracks_topic(node, &ctx.camera)?.publisher()?;
    let mut stage = TrackingStage::new(tracker_config(&ctx.config.tracking));
    let mut stats = ServiceStats::new(ctx.name);
    let mut latency = LatencyHistogram::new();
    let mut upstream = pitchcam_runtime::stats::Upstream::default();
    ctx.announce_ready();
    tracing::info!(
        features = features.name(),
        particles = ctx.config.tracking.particles,
        "tracking attached"
    );
    // Woken by features; a frame alone has nothing to track yet (its features follow).
    on_any_wakeup(
        &[features.listener()],
        None,
        |_| -> Result<Flow, TrackingError> {
            while let Some(message) = features.receive_value()? {
                if message.is_end_of_stream() {
                    tracks.send_value(Tracks {
                        stamp: message.stamp,
                        features_ns: message.features_ns,
                        tracks_ns: monotonic_ns(),
                        flags: flags::END_OF_STREAM,
                        ..Tracks::default()
                    })?;
                    stats.ended = true;
                    ctx.publish_live(&stats);
                    return Ok(Flow::Stop);
                }
                if stats.already_seen(message.stamp.sequence) {
                    ctx.publish_live(&stats);
                    continue;
                }
                stats.overflowed += upstream.overflowed(&message, stats.last_sequence);
                stats.received += 1;
                let out = stage.track(&frames, &message)?;
                tracks.send_value(out)?;
                stats.published += 1;
                stats.note_sequence(message.stamp.sequence);
                stats.last_capture_ns = message.stamp.capture_ns;
                stats.note_output(out.tracks_ns);
                latency.record_between(message.stamp.capture_ns, out.tracks_ns);
                ctx.publish_live(&stats);
                tracing::trace!(
                    sequence = message.stamp.sequence,
                    tracks = out.track_count,
                    colours = out.colours_read,
                    "tracks"
                );
            }
            Ok(Flow::Continue)
        },
    )?;
    stats
        .extra
        .insert("colours_missed".into(), stage.colours_missed as f64);
    stats
        .latency_us
        .insert("capture_to_tracks".into(), latency.summary());
    stats.histograms.insert("capture_to_tracks".into(), latency);
    Ok(stats)
}

/// The ball's message from its estimate.
fn ball_message(b: &BallEstimate) -> BallTrack {
    let (state, holder_id) = match b.status {
        BallStatus::Lost => (ball_state::LOST, 0),
        BallStatus::Seen => (ball_state::SEEN, 0),
        BallStatus::Predicted => (ball_state::PREDICTED, 0),
        BallStatus::Held(id) => (ball_state::HELD, id),
    };
    let mut bits = 0;
    let [x, y, z] = b.position_m.unwrap_or_default();
    if b.position_m.is_some() {
        bits |= ball_flags::PITCH_VALID;
    }
    if b.height_measured {
        bits |= ball_flags::HEIGHT_MEASURED;
    }
    if b.in_flight() {
        bits |= ball_flags::IN_FLIGHT;
    }
    let [px, py] = b.image_px.unwrap_or_default();
    if b.image_px.is_some() {
        bits |= ball_flags::IN_IMAGE;
    }
    BallTrack {
        state,
        flags: bits,
        x_px: px as f32,
        y_px: py as f32,
        pitch_x_m: x as f32,
        pitch_y_m: y as f32,
        height_m: z as f32,
        velocity_x_mps: b.velocity_mps[0] as f32,
        velocity_y_mps: b.velocity_mps[1] as f32,
        velocity_z_mps: b.velocity_mps[2] as f32,
        holder_id,
        frames_unseen: b.frames_unseen,
    }
}

/// The ball's view of a frame vision registered to the pitch: its homography and pose.
fn registered_view(features: &Features) -> Option<BallView> {
    BallView::new(
        &nalgebra::Matrix3::from_row_slice(&registered_matrix(features)?),
        f64::from(features.fov_deg),
        f64::from(features.image_width),
        f64::from(features.image_height),
    )
}

/// The ground homography of a frame vision registered to the pitch (registered, or its pose
/// predicted from the last one), when it can be inverted.
fn registered_ground(features: &Features) -> Option<Homography> {
    let m = registered_matrix(features)?;
    Homography::new([[m[0], m[1], m[2]], [m[3], m[4], m[5]], [m[6], m[7], m[8]]])
}

/// The image-from-pitch matrix, row-major, of a frame vision registered (or predicted).
fn registered_matrix(features: &Features) -> Option<[f64; 9]> {
    use pitchcam_messages::registration;
    matches!(
        features.registration,
        registration::REGISTERED | registration::PREDICTED
    )
    .then(|| features.image_from_pitch.map(f64::from))
}
