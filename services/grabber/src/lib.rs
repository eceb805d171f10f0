//! The grabber: the head of the pipeline. It writes each frame once, straight into a loaned
//! shared-memory sample (the simulator renders into it, the decoder decodes into it), stamps
//! it with its sequence number and capture time, sends it and wakes the subscribers. It never
//! waits for a subscriber: a slow one loses old frames.

mod source;

use std::ffi::c_void;
use std::time::Duration;

use opencv::core::{CV_8UC3, Mat};
use pitchcam_messages::{FrameHeader, FrameStamp, PixelFormat, TopicError, flags, frames_topic};
use pitchcam_runtime::config::{ConfigError, Pace};
use pitchcam_runtime::ipc::NodeSetupError;
use pitchcam_runtime::service::ServiceContext;
use pitchcam_runtime::worker::{Ended, Flow, WaitError, paced};
use pitchcam_runtime::{ServiceStats, monotonic_ns};

pub use source::{FrameSource, SourceError};

/// What can stop the grabber.
#[derive(Debug, thiserror::Error)]
pub enum GrabberError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Source(#[from] SourceError),
    #[error(transparent)]
    Node(#[from] NodeSetupError),
    #[error(transparent)]
    Topic(#[from] TopicError),
    #[error("cannot loan a {bytes} B frame sample: {reason}")]
    Loan { bytes: usize, reason: String },
    #[error("OpenCV error: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error(transparent)]
    Wait(#[from] WaitError),
}

/// Runs the grabber until the source ends, the frame limit is reached, or SIGINT/SIGTERM.
pub fn run(ctx: &ServiceContext) -> Result<ServiceStats, GrabberError> {
    let source_config = &ctx.config.source;
    opencv::core::set_num_threads(source_config.opencv_threads)?;
    let mut source = FrameSource::open(source_config)?;
    let (width, height, fps) = (source.width(), source.height(), source.fps());
    let frame_bytes = width as usize * height as usize * PixelFormat::Bgr8.bytes_per_pixel();

    let node = pitchcam_runtime::ipc::node(ctx.name)?;
    let topic = frames_topic(&node, &ctx.camera)?;
    let publisher = topic.publisher(frame_bytes)?;
    tracing::info!(source = %source_config.uri, width, height, fps, service = topic.name(), "grabbing");

    let mut grabber = Grabber {
        source: &mut source,
        publisher: &publisher,
        camera: ctx.camera,
        frame_bytes,
        fps_millihertz: (fps * 1000.0).round() as u32,
        limit: source_config.frames,
        stats: ServiceStats::new(ctx.name),
    };
    ctx.announce_ready();

    match source_config.pace {
        Pace::Realtime => {
            let interval = Duration::from_secs_f64(1.0 / fps);
            if paced(interval, || grabber.grab_one())? == Ended::Terminated {
                tracing::info!("termination requested");
            }
        }
        Pace::Fast => {
            // Unpaced: the only wait is the check for a termination request.
            while node.wait(Duration::ZERO).is_ok() && grabber.grab_one()? == Flow::Continue {}
        }
    }
    grabber.send_end_of_stream()?;
    let mut stats = grabber.stats;
    stats.extra.insert("width".into(), width as f64);
    stats.extra.insert("height".into(), height as f64);
    stats.extra.insert("fps".into(), fps);
    Ok(stats)
}

struct Grabber<'a> {
    source: &'a mut FrameSource,
    publisher: &'a pitchcam_messages::TopicPublisher<[u8], FrameHeader>,
    camera: pitchcam_messages::CameraId,
    frame_bytes: usize,
    fps_millihertz: u32,
    limit: Option<u64>,
    stats: ServiceStats,
}

impl Grabber<'_> {
    /// Grabs and publishes one frame, unless the source or the frame limit has ended.
    fn grab_one(&mut self) -> Result<Flow, GrabberError> {
        let limit_reached = self
            .limit
            .is_some_and(|limit| self.stats.published >= limit);
        if limit_reached || !self.publish_frame()? {
            return Ok(Flow::Stop);
        }
        Ok(Flow::Continue)
    }

    fn publish_frame(&mut self) -> Result<bool, GrabberError> {
        let sequence = self.stats.published;
        // A decoded stream's capture is when the grabber starts decoding (decode is on the
        // latency path, as it would be for a real feed); a simulated frame's is when its
        // rendering is done, like a sensor read-out: the simulation itself is not pipeline work.
        let mut capture_ns = monotonic_ns();
        let mut sample = self
            .publisher
            .port()
            .loan_slice_uninit(self.frame_bytes)
            .map_err(|e| GrabberError::Loan {
                bytes: self.frame_bytes,
                reason: format!("{e:?}"),
            })?;
        let (w, h) = (self.source.width(), self.source.height());
        let produced = {
            let payload = sample.payload_mut();
            debug_assert_eq!(payload.len(), self.frame_bytes);
            // SAFETY: the Mat header borrows the loaned sample's `frame_bytes` bytes for this
            // block only; OpenCV writes every pixel of it (render or decode) before it is read.
            let mut image = unsafe {
                Mat::new_rows_cols_with_data_unsafe(
                    h as i32,
                    w as i32,
                    CV_8UC3,
                    payload.as_mut_ptr().cast::<c_void>(),
                    w as usize * 3,
                )
            }?;
            self.source.produce(sequence, &mut image)?
        };
        if !produced {
            return Ok(false);
        }
        if self.source.is_simulated() {
            capture_ns = monotonic_ns();
        }
        // SAFETY: `produce` returned true, so every byte of the frame was written.
        let mut sample = unsafe { sample.assume_init() };
        *sample.user_header_mut() = FrameHeader {
            stamp: FrameStamp {
                sequence,
                capture_ns,
            },
            width: w,
            height: h,
            stride_bytes: w * 3,
            pixel_format: PixelFormat::Bgr8 as u32,
            fps_millihertz: self.fps_millihertz,
            flags: 0,
            camera: self.camera,
        };
        self.publisher.send(sample)?;
        self.stats.published += 1;
        self.stats.note_sequence(sequence);
        tracing::trace!(sequence, "frame published");
        Ok(true)
    }

    /// Tells the subscribers that no frame will follow, so that they finish and stop.
    fn send_end_of_stream(&mut self) -> Result<(), GrabberError> {
        let sample =
            self.publisher
                .port()
                .loan_slice_uninit(0)
                .map_err(|e| GrabberError::Loan {
                    bytes: 0,
                    reason: format!("{e:?}"),
                })?;
        // SAFETY: an empty slice has nothing to initialise.
        let mut sample = unsafe { sample.assume_init() };
        *sample.user_header_mut() = FrameHeader {
            stamp: FrameStamp {
                sequence: self.stats.published,
                capture_ns: monotonic_ns(),
            },
            pixel_format: PixelFormat::Bgr8 as u32,
            fps_millihertz: self.fps_millihertz,
            flags: flags::END_OF_STREAM,
            camera: self.camera,
            ..FrameHeader::default()
        };
        self.publisher.send(sample)?;
        Ok(())
    }
}
