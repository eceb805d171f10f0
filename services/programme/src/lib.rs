//! The programme recorder: follows the director's programme (`pitchcam/programme`) and
//! writes the picture of the camera on air to one video file: the cut the director makes, as
//! a viewer would see it. Each frame is read where its grabber wrote it (a `Mat` over the
//! shared-memory sample; for a robot filming on its own, its rendered view, where its camera
//! process wrote it), scaled to the recording's size and labelled with its camera; the
//! other cameras' frames are let go unread. The file keeps the cameras' clock: a frame goes
//! to the file's frame of its capture time (a faster camera's extra frames are dropped, and
//! a gap, a slower camera or a frame skipped upstream holds the last picture), so the file
//! plays at the speed of the match, whatever each camera's rate.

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
    /// Frames written, by camera (each once; `frames_repeated` holds them longer).
    pub frames_by_camera: BTreeMap<String, u64>,
    /// Frames of the file that repeat the picture before them: no frame of the camera on
    /// air was captured in their time (a slower camera, a frame skipped, nothing on air).
    #[serde(default)]
    pub frames_repeated: u64,
    /// Frames of the camera on air not written: captured in a frame of the file already
    /// written (a camera faster than the file).
    #[serde(default)]
    pub frames_dropped: u64,
    /// Capture time from the first frame written to the last, in seconds: the file lasts
    /// this and a frame more.
    #[serde(default)]
    pub span_s: f64,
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
        let frames = frames_topic(&node, &config.picture_camera_id()?)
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
    let mut pacer = Pacer::new(fps);
    let mut first_capture_ns: Option<u64> = None;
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
            let repeats = match pacer.place(header.stamp.capture_ns) {
                Place::Drop => {
                    recorded.frames_dropped += 1;
                    continue;
                }
                Place::Write { repeats } => repeats,
            };
            for _ in 0..repeats {
                writer.write(&picture)?;
            }
            recorded.frames_repeated += repeats;
            recorded.frames_written += repeats;
            draw(frame, &camera.name, &mut picture)?;
            writer.write(&picture)?;
            let first = *first_capture_ns.get_or_insert(header.stamp.capture_ns);
            recorded.span_s = header.stamp.capture_ns.saturating_sub(first) as f64 / 1e9;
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

/// The longest gap the file holds its last picture over, in seconds; after a longer one (a
/// stream that stopped and started again) the file's clock starts again from the next frame.
const MAX_HOLD_SECS: f64 = 60.0;

/// Puts frames on the file's clock: a frame captured at `t` belongs to the file's frame
/// `round((t - t0) * fps)`, `t0` the first frame's capture time (CLOCK_MONOTONIC, the same
/// for every camera on the machine).
#[derive(Debug, Clone, Copy)]
struct Pacer {
    fps: f64,
    first_ns: Option<u64>,
    /// The file's next frame.
    next: u64,
}

/// Where a frame goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Place {
    /// Its frame of the file is written already.
    Drop,
    /// Written after `repeats` copies of the last picture, for the frames of the file
    /// before it that nothing filled.
    Write { repeats: u64 },
}

impl Pacer {
    fn new(fps: f64) -> Self {
        Self {
            fps,
            first_ns: None,
            next: 0,
        }
    }

    fn place(&mut self, capture_ns: u64) -> Place {
        let first = *self.first_ns.get_or_insert(capture_ns);
        if capture_ns < first {
            return Place::Drop;
        }
        let slot = ((capture_ns - first) as f64 * self.fps / 1e9).round() as u64;
        if slot < self.next {
            return Place::Drop;
        }
        let mut repeats = slot - self.next;
        if repeats as f64 > MAX_HOLD_SECS * self.fps {
            tracing::warn!(
                gap_s = repeats as f64 / self.fps,
                "no frame on air for longer than {MAX_HOLD_SECS} s: the recording's clock starts again"
            );
            self.first_ns = Some(capture_ns - (self.next as f64 * 1e9 / self.fps) as u64);
            repeats = 0;
            self.next += 1;
            return Place::Write { repeats };
        }
        self.next = slot + 1;
        Place::Write { repeats }
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The places of frames captured every `period_ms` from `start_ms`, into a file of `fps`.
    fn places(fps: f64, start_ms: f64, period_ms: f64, n: usize) -> Vec<Place> {
        let mut pacer = Pacer::new(fps);
        (0..n)
            .map(|i| pacer.place(((start_ms + i as f64 * period_ms) * 1e6) as u64))
            .collect()
    }

    const W: Place = Place::Write { repeats: 0 };

    #[test]
    fn a_camera_at_the_files_rate_fills_each_frame_once() {
        assert_eq!(places(25.0, 1000.0, 40.0, 6), vec![W; 6]);
        // Jitter under half a frame changes nothing.
        let mut pacer = Pacer::new(25.0);
        let jittered = [0.0, 52.0, 71.0, 125.0, 158.0];
        let got: Vec<Place> = jittered
            .iter()
            .map(|ms| pacer.place((5e9 + ms * 1e6) as u64))
            .collect();
        assert_eq!(got, vec![W; 5]);
    }

    #[test]
    fn a_faster_camera_drops_and_a_slower_one_holds() {
        // 50 fps into 25: every other frame.
        // 50 fps into 25: 11 frames over 200 ms fill the file's 6 frames of that time once
        // each, and the other 5 are dropped.
        let fast = places(25.0, 3.0, 20.0, 11);
        assert_eq!(fast.iter().filter(|p| **p == W).count(), 6, "{fast:?}");
        assert_eq!(fast.iter().filter(|p| **p == Place::Drop).count(), 5);
        // 12.5 fps into 25: each frame after the first holds the one before for a frame.
        let slow = places(25.0, 0.0, 80.0, 4);
        assert_eq!(slow[0], W);
        assert!(slow[1..].iter().all(|p| *p == Place::Write { repeats: 1 }));
    }

    #[test]
    fn a_gap_holds_the_last_picture_for_its_length_and_a_long_one_restarts_the_clock() {
        let mut pacer = Pacer::new(25.0);
        assert_eq!(pacer.place(0), W);
        // 2 s later: 49 frames of the file had nothing.
        assert_eq!(pacer.place(2_000_000_000), Place::Write { repeats: 49 });
        // Ten minutes later: no hold, the next frame follows on.
        assert_eq!(pacer.place(602_000_000_000), W);
        assert_eq!(pacer.place(602_040_000_000), W);
        // A frame from before the first one's time is not written.
        let mut pacer = Pacer::new(25.0);
        assert_eq!(pacer.place(1_000_000_000), W);
        assert_eq!(pacer.place(500_000_000), Place::Drop);
    }
}
