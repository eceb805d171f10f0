//! The programme recorder: follows the director's programme (`pitchcam/programme`) and
//! writes the picture of the camera on air, frame by frame as that camera delivers them, to
//! one video file: the cut the director makes, as a viewer would see it. Each frame is read
//! where its grabber wrote it (a `Mat` over the shared-memory sample), scaled to the
//! recording's size and labelled with its camera; the other cameras' frames are let go
//! unread.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use opencv::core::{CV_8UC3, Mat, Point, Scalar, Size};
use opencv::imgproc;
use opencv::prelude::*;
use opencv::videoio::VideoWriter;
use pitchcam_messages::{
    CameraId, FrameView, PixelFormat, TopicError, TopicSubscriber, frames_topic, programme_topic,
    set_frame_readers,
};
use pitchcam_runtime::PipelineConfig;
use pitchcam_runtime::config::ConfigError;
use pitchcam_runtime::ipc::NodeSetupError;
use pitchcam_runtime::worker::{Flow, WaitError, on_any_wakeup};
use serde::{Deserialize, Serialize};

/// What to record.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// The pipelines whose cameras may be on air.
    pub configs: Vec<PathBuf>,
    pub out: PathBuf,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
}

/// What was recorded.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Recorded {
    pub out: PathBuf,
    pub frames_written: u64,
    /// Frames written, by camera.
    pub frames_by_camera: BTreeMap<String, u64>,
    /// Cuts followed: the camera on air changed between two frames written.
    pub cuts_followed: u64,
    /// Programme messages read; and frames let go because their camera was not on air.
    pub programmes: u64,
    pub frames_off_air: u64,
    /// Frames whose header did not match their sample (refused, not written).
    pub frames_refused: u64,
    /// Every camera's stream ended (rather than a stop request).
    pub ended: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Node(#[from] NodeSetupError),
    #[error(
        "camera {camera}'s frames: {source}; a recorder is one more reader of them: set source.extra_frame_readers = 1 in that pipeline's configuration"
    )]
    Frames { camera: String, source: TopicError },
    #[error(transparent)]
    Topic(#[from] TopicError),
    #[error(transparent)]
    Wait(#[from] WaitError),
    #[error("OpenCV error: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("cannot write {path}: OpenCV's FFmpeg backend has no H.264 encoder for it")]
    Writer { path: PathBuf },
    #[error("--size {width}x{height} and --fps {fps}: give 64x36 to 3840x2160 at 1 to 120 fps")]
    Options { width: u32, height: u32, fps: f64 },
    #[error("no pipeline configuration given")]
    NoCameras,
}

struct Camera {
    id: CameraId,
    name: String,
    frames: TopicSubscriber<[u8], pitchcam_messages::FrameHeader>,
}

/// Records until every camera's stream has ended, or SIGINT/SIGTERM; the file is finished
/// either way.
pub fn run(options: &RecordOptions) -> Result<Recorded, RecordError> {
    let (w, h, fps) = (options.width, options.height, options.fps);
    if !((64..=3840).contains(&w) && (36..=2160).contains(&h) && (1.0..=120.0).contains(&fps)) {
        return Err(RecordError::Options {
            width: w,
            height: h,
            fps,
        });
    }
    if options.configs.is_empty() {
        return Err(RecordError::NoCameras);
    }
    let node = pitchcam_runtime::ipc::node("pitchcam-programme")?;
    let mut cameras = Vec::new();
    for path in &options.configs {
        let config = PipelineConfig::load(path)?;
        let id = config.camera_id()?;
        // Opened with the pipeline's own settings, so that whichever process comes first
        // makes the service the others expect.
        set_frame_readers(config.frame_readers());
        let frames = frames_topic(&node, &id)
            .and_then(|t| t.subscriber())
            .map_err(|source| RecordError::Frames {
                camera: config.camera.clone(),
                source,
            })?;
        cameras.push(Camera {
            id,
            name: config.camera.clone(),
            frames,
        });
    }
    let programme = programme_topic(&node)?.subscriber()?;
    let out = options.out.to_string_lossy().into_owned();
    let size = Size::new(w as i32, h as i32);
    let mut writer = VideoWriter::new(
        &out,
        VideoWriter::fourcc('a', 'v', 'c', '1')?,
        fps,
        size,
        true,
    )?;
    if !writer.is_opened()? {
        return Err(RecordError::Writer {
            path: options.out.clone(),
        });
    }
    let mut converted = Mat::default();
    let mut picture =
        Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC3, Scalar::all(0.0))?;
    let mut recorded = Recorded {
        out: options.out.clone(),
        ..Recorded::default()
    };
    let mut on_air: Option<CameraId> = None;
    let mut last_written: Option<usize> = None;
    tracing::info!(out = %options.out.display(), cameras = cameras.len(), "recording the programme");
    let mut ended = vec![false; cameras.len()];
    let mut listeners = vec![programme.listener()];
    listeners.extend(cameras.iter().map(|c| c.frames.listener()));
    on_any_wakeup(&listeners, None, |_| -> Result<Flow, RecordError> {
        while let Some(p) = programme.receive_value()? {
            recorded.programmes += 1;
            on_air = (!p.on_air.as_str().is_empty()).then_some(p.on_air);
        }
        for (index, camera) in cameras.iter().enumerate() {
            let Some(sample) = camera.frames.receive_newest()? else {
                continue;
            };
            let header = *sample.user_header();
            if header.is_end_of_stream() {
                ended[index] = true;
                continue;
            }
            if on_air != Some(camera.id) {
                recorded.frames_off_air += 1;
                continue;
            }
            let Ok(view) = FrameView::new(&sample)? else {
                recorded.frames_refused += 1;
                continue;
            };
            // A card's own format is made BGR first (the writer takes BGR).
            let frame = if view.format() == PixelFormat::Bgr8 {
                view.image()
            } else {
                view.to_bgr(&mut converted)?;
                &converted
            };
            draw(frame, &camera.name, &mut picture)?;
            writer.write(&picture)?;
            if last_written.is_some_and(|l| l != index) {
                recorded.cuts_followed += 1;
            }
            last_written = Some(index);
            recorded.frames_written += 1;
            *recorded
                .frames_by_camera
                .entry(camera.name.clone())
                .or_default() += 1;
            tracing::trace!(camera = %camera.name, sequence = header.stamp.sequence, "programme frame");
        }
        if ended.iter().all(|e| *e) {
            recorded.ended = true;
            return Ok(Flow::Stop);
        }
        Ok(Flow::Continue)
    })?;
    writer.release()?;
    tracing::info!(
        frames = recorded.frames_written,
        cuts = recorded.cuts_followed,
        "programme recorded"
    );
    Ok(recorded)
}

/// `frame` scaled into `picture`, its camera named in the corner.
fn draw(frame: &Mat, camera: &str, picture: &mut Mat) -> opencv::Result<()> {
    let size = picture.size()?;
    imgproc::resize(frame, picture, size, 0.0, 0.0, imgproc::INTER_AREA)?;
    let scale = (f64::from(size.width) / 1280.0).max(0.4);
    for (colour, thick) in [(0.0, 4), (255.0, 1)] {
        imgproc::put_text(
            picture,
            &format!("programme: {camera}"),
            Point::new(12, (32.0 * scale) as i32),
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.8 * scale.max(0.6),
            Scalar::all(colour),
            thick,
            imgproc::LINE_AA,
            false,
        )?;
    }
    Ok(())
}

/// Writes what was recorded as JSON.
pub fn write_stats(path: &Path, recorded: &Recorded) -> std::io::Result<()> {
    pitchcam_runtime::files::save_json(path, recorded)
}
