//! Vision: frames in, features out. Each frame is read where the grabber wrote it (an OpenCV
//! `Mat` header over the shared-memory sample), always the newest one; what it skipped to get
//! there is counted.

mod analysis;
pub mod ball;
mod borders;
mod colour;
mod corners;
pub mod eval;
pub mod field;
mod hist;
mod hs;
mod hsv;
mod lk;
mod masks;
mod motion;
mod players;
mod polygon;
mod reduce;
mod regions;
#[cfg(target_arch = "x86_64")]
mod shuffle;
mod yuv;

/// Frames of the simulator's main camera (seed 3) as KLT sees them: gray, 640x360.
#[cfg(test)]
fn simulated_grays(frames: &[u64]) -> Vec<opencv::core::Mat> {
    use opencv::core::{CV_8UC3, Mat, Scalar};
    use opencv::imgproc;
    let (w, h) = (640, 360);
    let mut feed = pitchcam_sim::SimFeed::new(&pitchcam_sim::SimConfig::new(w, h, 25.0, 3))
        .expect("the simulator");
    let mut bgr = Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC3, Scalar::all(0.0))
        .expect("a frame");
    frames
        .iter()
        .map(|&frame| {
            feed.render(frame, &mut bgr).expect("a rendered frame");
            let mut gray = Mat::default();
            imgproc::cvt_color(&bgr, &mut gray, imgproc::COLOR_BGR2GRAY, 0).expect("gray");
            gray
        })
        .collect()
}

use pitchcam_messages::{
    Features, FrameHeader, PlayerBox, TopicError, features_topic, flags, frames_topic, pose_topic,
};
use pitchcam_runtime::ipc::NodeSetupError;
use pitchcam_runtime::ratelimit::RateLimit;
use pitchcam_runtime::service::{ExitKind, ServiceContext};
use pitchcam_runtime::worker::{Flow, WaitError, on_wakeups};
use pitchcam_runtime::{ServiceStats, monotonic_ns};

pub use analysis::{
    CameraMotion, FrameAnalysis, MAX_HULL_POINTS, MAX_PLAYERS, STEPS, Shot, Vision,
};

/// Frames smaller than this in either direction cannot be analysed (refused and counted).
pub const MIN_FRAME_SIDE_PX: u32 = 32;

/// What can stop vision.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    #[error(transparent)]
    Node(#[from] NodeSetupError),
    #[error(transparent)]
    Topic(#[from] TopicError),
    #[error("OpenCV error: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error(transparent)]
    Wait(#[from] WaitError),
    #[error("cannot start the field registration's search thread: {0}")]
    SearchThread(std::io::Error),
}

impl ExitKind for VisionError {}

/// Runs vision until the end of the stream or SIGINT/SIGTERM.
pub fn run(ctx: &ServiceContext) -> Result<ServiceStats, VisionError> {
    opencv::core::set_num_threads(ctx.config.vision.opencv_threads)?;
    let frames = frames_topic(&ctx.node, &ctx.camera)?.subscriber()?;
    let features = features_topic(&ctx.node, &ctx.camera)?.publisher()?;
    let mut vision = Vision::new(&ctx.config.vision)?;
    // The robot's own view, registered from the pose its head reads back.
    let mut poses = match &ctx.head_camera {
        Some(head) if ctx.config.vision.head_pose => {
            vision.use_head_pose()?;
            tracing::info!(%head, "registering the robot's view from its head's pose");
            Some(HeadPoses {
                subscriber: pose_topic(&ctx.node, head)?.subscriber()?,
                recent: std::collections::VecDeque::with_capacity(HeadPoses::KEPT),
            })
        }
        _ => None,
    };
    // A full search of the field's pose takes many frames' time: it runs beside the frames.
    vision
        .search_in_background()
        .map_err(VisionError::SearchThread)?;
    let mut stats = ServiceStats::new(ctx.name);
    // One limit per kind of refusal: each kind is told at least once a second.
    let mut refused = [RateLimit::new(std::time::Duration::from_secs(1)); 2];
    ctx.announce_ready();
    tracing::info!(frames = frames.name(), "waiting for frames");
    on_wakeups(frames.listener(), None, |_| {
        let flow = step(
            &frames,
            &features,
            &mut vision,
            poses.as_mut(),
            &mut stats,
            &mut refused,
        );
        ctx.publish_live(&stats);
        flow
    })?;
    Ok(stats)
}

/// The poses the robot's head reported, by the sequence of the command that moved it there:
/// the robot's view of that sequence was rendered (or captured) at that pose.
struct HeadPoses {
    subscriber: pitchcam_messages::TopicSubscriber<pitchcam_messages::HeadPose, ()>,
    recent: std::collections::VecDeque<pitchcam_messages::HeadPose>,
}

impl HeadPoses {
    /// Poses kept to match frames with (a second and more at 50 fps).
    const KEPT: usize = 64;

    /// The pose of frame `sequence`: the one reported for it, else the newest before it.
    fn pose_for(&mut self, sequence: u64) -> Result<Option<field::Pose>, TopicError> {
        while let Some(pose) = self.subscriber.receive_value()? {
            if self.recent.len() == Self::KEPT {
                self.recent.pop_front();
            }
            self.recent.push_back(pose);
        }
        Ok(self
            .recent
            .iter()
            .rev()
            .find(|p| p.stamp.sequence <= sequence)
            .map(|p| field::Pose {
                pan_deg: f64::from(p.pan_deg),
                tilt_deg: f64::from(p.tilt_deg),
                fov_deg: f64::from(p.fov_deg),
            }))
    }
}

fn step(
    frames: &pitchcam_messages::TopicSubscriber<[u8], FrameHeader>,
    features: &pitchcam_messages::TopicPublisher<Features, ()>,
    vision: &mut Vision,
    poses: Option<&mut HeadPoses>,
    stats: &mut ServiceStats,
    refused: &mut [RateLimit; 2],
) -> Result<Flow, VisionError> {
    let Some(sample) = frames.receive_newest()? else {
        return Ok(Flow::Continue);
    };
    let header = *sample.user_header();
    if !header.is_end_of_stream() && stats.already_seen(header.stamp.sequence) {
        return Ok(Flow::Continue);
    }
    if header.is_end_of_stream() {
        stats.note_end(header.stamp.sequence);
        stats.ended = true;
        features.send_value(Features {
            stamp: header.stamp,
            features_ns: monotonic_ns(),
            skipped_total: stats.skipped + stats.rejected,
            publisher_pid: std::process::id(),
            flags: flags::END_OF_STREAM,
            ..Features::default()
        })?;
        return Ok(Flow::Stop);
    }
    let received_ns = monotonic_ns();
    let view = match frames.view(&sample)? {
        Ok(view) => view,
        Err(e) => {
            // A malformed frame is refused and counted (once: as rejected, not also as
            // skipped by the next frame's sequence gap); the stream goes on.
            stats.rejected += 1;
            stats.note_sequence(header.stamp.sequence);
            if let Some(held) = refused[0].allow(received_ns) {
                tracing::warn!(error = %e, more_since_last = held, "frame refused");
            }
            return Ok(Flow::Continue);
        }
    };
    if header.width < MIN_FRAME_SIDE_PX || header.height < MIN_FRAME_SIDE_PX {
        stats.rejected += 1;
        stats.note_sequence(header.stamp.sequence);
        if let Some(held) = refused[1].allow(received_ns) {
            tracing::warn!(
                sequence = header.stamp.sequence,
                width = header.width,
                height = header.height,
                min = MIN_FRAME_SIDE_PX,
                more_since_last = held,
                "frame refused: too small to analyse"
            );
        }
        return Ok(Flow::Continue);
    }
    stats.received += 1;
    let previous = stats.last_sequence;
    stats.note_sequence(header.stamp.sequence);
    stats.last_capture_ns = header.stamp.capture_ns;
    if let Some(poses) = poses
        && let Some(pose) = poses.pose_for(header.stamp.sequence)?
    {
        vision.note_head_pose(pose);
    }
    let analysis = vision.analyse(view.image(), view.format())?;
    drop(view);
    drop(sample);
    let span = previous.map_or(1, |p| header.stamp.sequence.saturating_sub(p).max(1));
    features.send_value(features_message(
        &header,
        analysis,
        FeaturesTiming {
            received_ns,
            skipped_total: stats.skipped + stats.rejected,
            span_frames: span as u32,
        },
    ))?;
    stats.published += 1;
    stats.note_output(monotonic_ns());
    tracing::trace!(
        sequence = header.stamp.sequence,
        pitch = analysis.pitch_fraction,
        dx = analysis.flow_dx_px,
        players = analysis.players.len(),
        cut = analysis.cut,
        "features"
    );
    Ok(Flow::Continue)
}

/// What the worker adds to an analysis besides the frame itself.
#[derive(Debug, Clone, Copy)]
pub struct FeaturesTiming {
    pub received_ns: u64,
    pub skipped_total: u64,
    pub span_frames: u32,
}

/// The features message of one analysed frame.
pub fn features_message(
    header: &FrameHeader,
    analysis: &FrameAnalysis,
    timing: FeaturesTiming,
) -> Features {
    let mut message = Features {
        stamp: header.stamp,
        received_ns: timing.received_ns,
        frame_published_ns: header.published_ns,
        skipped_total: timing.skipped_total,
        pitch_fraction: analysis.pitch_fraction,
        flow_dx_px: analysis.flow_dx_px,
        flow_dy_px: analysis.flow_dy_px,
        flow_points: analysis.flow_points,
        flow_span_frames: timing.span_frames,
        skin_fraction: analysis.skin_fraction,
        shot: analysis.shot.code(),
        framed_width_m: analysis.framed_width_m.unwrap_or(0.0),
        image_width: header.width,
        image_height: header.height,
        fps_millihertz: header.fps_millihertz,
        players_found: analysis.players_found,
        frame_produce_us: header.produce_us,
        frame_queue_us: header.queue_us,
        publisher_pid: std::process::id(),
        ..Features::default()
    };
    if analysis.flow_valid {
        message.flags |= flags::FLOW_VALID;
    }
    if analysis.cut {
        message.flags |= flags::CUT;
    }
    if let Some(m) = analysis.motion {
        message.flags |= flags::MOTION_VALID;
        message.motion_scale = m.scale;
        message.motion_rotation_rad = m.rotation_rad;
        message.motion_centre_dx_px = m.centre_dx_px;
        message.motion_centre_dy_px = m.centre_dy_px;
        message.motion_inliers = m.inliers;
    }
    for (slot, b) in message.players.iter_mut().zip(&analysis.players) {
        *slot = PlayerBox {
            x0: b[0],
            y0: b[1],
            x1: b[2],
            y1: b[3],
        };
    }
    message.player_count = analysis.players.len().min(MAX_PLAYERS) as u32;
    for (slot, p) in message.hull.iter_mut().zip(&analysis.hull) {
        *slot = *p;
    }
    message.hull_count = analysis.hull.len().min(MAX_HULL_POINTS) as u32;
    if let Some(r) = &analysis.registration {
        use field::RegistrationState;
        message.registration = match r.state {
            RegistrationState::Registered => pitchcam_messages::registration::REGISTERED,
            RegistrationState::Predicted => pitchcam_messages::registration::PREDICTED,
            RegistrationState::Lost => pitchcam_messages::registration::LOST,
        };
        if let (Some(p), Some(h)) = (r.pose, r.image_from_pitch) {
            message.pan_deg = p.pan_deg as f32;
            message.tilt_deg = p.tilt_deg as f32;
            message.fov_deg = p.fov_deg as f32;
            for (i, v) in message.image_from_pitch.iter_mut().enumerate() {
                *v = h[(i / 3, i % 3)] as f32;
            }
        }
        message.registration_rms_px = r.rms_px as f32;
        message.registration_inlier_share = r.inlier_share as f32;
        message.registration_mount = r.mount;
    }
    if let Some(b) = &analysis.ball {
        message.flags |= flags::BALL_SEEN;
        message.ball_x_px = b.x_px as f32;
        message.ball_y_px = b.y_px as f32;
        message.ball_radius_px = b.radius_px as f32;
        if let Some([x, y]) = b.ground_m {
            message.flags |= flags::BALL_ON_PITCH;
            message.ball_x_m = x as f32;
            message.ball_y_m = y as f32;
        }
        if let Some([x, y]) = b.shadow_px {
            message.flags |= flags::BALL_SHADOW;
            message.ball_shadow_x_px = x as f32;
            message.ball_shadow_y_px = y as f32;
        }
    }
    message.features_ns = monotonic_ns();
    message
}
