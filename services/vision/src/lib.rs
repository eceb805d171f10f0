//! Vision: frames in, features out. Each frame is read where the grabber wrote it (an OpenCV
//! `Mat` header over the shared-memory sample), always the newest one; what it skipped to get
//! there is counted.

mod analysis;

use std::ffi::c_void;

use iceoryx2::prelude::{CallbackProgression, WaitSetBuilder, ipc};
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError};
use opencv::core::{CV_8UC3, Mat};
use pitchcam_messages::{Features, FrameHeader, TopicError, features_topic, flags, frames_topic};
use pitchcam_runtime::ipc::NodeSetupError;
use pitchcam_runtime::service::ServiceContext;
use pitchcam_runtime::{ServiceStats, monotonic_ns};

pub use analysis::{FrameAnalysis, Vision};

/// What can stop vision.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    #[error(transparent)]
    Node(#[from] NodeSetupError),
    #[error(transparent)]
    Topic(#[from] TopicError),
    #[error("OpenCV error: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("cannot create the WaitSet: {0:?}")]
    WaitSetCreate(WaitSetCreateError),
    #[error("cannot attach the frames listener: {0:?}")]
    WaitSetAttach(WaitSetAttachmentError),
    #[error("WaitSet failed: {0:?}")]
    WaitSetRun(WaitSetRunError),
}

/// Runs vision until the end of the stream or SIGINT/SIGTERM.
pub fn run(ctx: &ServiceContext) -> Result<ServiceStats, VisionError> {
    opencv::core::set_num_threads(ctx.config.vision.opencv_threads)?;
    let node = pitchcam_runtime::ipc::node(ctx.name)?;
    let frames = frames_topic(&node, &ctx.camera)?.subscriber()?;
    let features = features_topic(&node, &ctx.camera)?.publisher()?;
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(VisionError::WaitSetCreate)?;
    let guard = waitset
        .attach_notification(frames.listener())
        .map_err(VisionError::WaitSetAttach)?;

    let mut vision = Vision::new(&ctx.config.vision);
    let mut stats = ServiceStats::new(ctx.name);
    let mut failure = None;
    ctx.announce_ready();
    tracing::info!(frames = frames.name(), "waiting for frames");

    waitset
        .wait_and_process(|id| {
            if !id.has_event_from(&guard) {
                return CallbackProgression::Continue;
            }
            frames.drain_wakeups();
            match step(&frames, &features, &mut vision, &mut stats) {
                Ok(Step::Continue) => CallbackProgression::Continue,
                Ok(Step::EndOfStream) => CallbackProgression::Stop,
                Err(e) => {
                    failure = Some(e);
                    CallbackProgression::Stop
                }
            }
        })
        .map_err(VisionError::WaitSetRun)?;
    match failure {
        Some(e) => Err(e),
        None => Ok(stats),
    }
}

enum Step {
    Continue,
    EndOfStream,
}

fn step(
    frames: &pitchcam_messages::TopicSubscriber<[u8], FrameHeader>,
    features: &pitchcam_messages::TopicPublisher<Features, ()>,
    vision: &mut Vision,
    stats: &mut ServiceStats,
) -> Result<Step, VisionError> {
    let Some((sample, _passed_over)) = frames.receive_newest()? else {
        return Ok(Step::Continue);
    };
    let header = *sample.user_header();
    if header.is_end_of_stream() {
        features.send_value(Features {
            stamp: header.stamp,
            features_ns: monotonic_ns(),
            skipped_total: stats.skipped,
            flags: flags::END_OF_STREAM,
            ..Features::default()
        })?;
        return Ok(Step::EndOfStream);
    }
    let payload = sample.payload();
    if let Err(e) = header.validate(payload.len()) {
        // A malformed frame is refused and counted; the stream goes on.
        stats.rejected += 1;
        tracing::warn!(error = %e, "frame refused");
        return Ok(Step::Continue);
    }
    stats.received += 1;
    let previous = stats.last_sequence;
    stats.note_sequence(header.stamp.sequence);
    // SAFETY: `validate` checked that the payload holds `height` rows of `stride_bytes`; the
    // Mat header only reads the sample's memory and is dropped before the sample.
    let image = unsafe {
        Mat::new_rows_cols_with_data_unsafe(
            header.height as i32,
            header.width as i32,
            CV_8UC3,
            payload.as_ptr().cast_mut().cast::<c_void>(),
            header.stride_bytes as usize,
        )
    }?;
    let analysis = vision.process(&image)?;
    drop(image);
    let span = previous.map_or(1, |p| header.stamp.sequence.saturating_sub(p).max(1));
    features.send_value(Features {
        stamp: header.stamp,
        features_ns: monotonic_ns(),
        skipped_total: stats.skipped,
        pitch_fraction: analysis.pitch_fraction,
        flow_dx_px: analysis.flow_dx_px,
        flow_dy_px: analysis.flow_dy_px,
        flow_points: analysis.flow_points,
        flow_span_frames: span as u32,
        image_width: header.width,
        image_height: header.height,
        fps_millihertz: header.fps_millihertz,
        flags: if analysis.flow_valid {
            flags::FLOW_VALID
        } else {
            0
        },
    })?;
    stats.published += 1;
    tracing::trace!(
        sequence = header.stamp.sequence,
        pitch = analysis.pitch_fraction,
        dx = analysis.flow_dx_px,
        "features"
    );
    Ok(Step::Continue)
}
