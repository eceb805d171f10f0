//! The grabber: the head of the pipeline. It writes each frame once, straight into a loaned
//! shared-memory sample (the simulator renders into it, the decoder decodes into it), stamps
//! it with its sequence number and capture time, sends it and wakes the subscribers. It never
//! waits for a subscriber: a slow one loses old frames.

mod source;

use std::time::Duration;

use pitchcam_messages::{FrameHeader, FrameStamp, PixelFormat, TopicError, frames_topic};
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
        let decode_start_ns = monotonic_ns();
        let (w, h) = (self.source.width(), self.source.height());
        let source = &mut *self.source;
        let simulated = source.is_simulated();
        let (camera, fps_millihertz) = (self.camera, self.fps_millihertz);
        let sent = self.publisher.publish_bgr(
            w,
            h,
            |image| -> Result<bool, GrabberError> { Ok(source.produce(sequence, image)?) },
            || {
                let produced_ns = monotonic_ns();
                FrameHeader {
                    stamp: FrameStamp {
                        sequence,
                        capture_ns: if simulated {
                            produced_ns
                        } else {
                            decode_start_ns
                        },
                    },
                    produce_us: (produced_ns.saturating_sub(decode_start_ns) / 1000) as u32,
                    fps_millihertz,
                    camera,
                    ..FrameHeader::default()
                }
            },
        )?;
        if !sent {
            return Ok(false);
        }
        self.stats.published += 1;
        self.stats.note_sequence(sequence);
        tracing::trace!(sequence, "frame published");
        Ok(true)
    }

    /// Tells the subscribers that no frame will follow, so that they finish and stop.
    fn send_end_of_stream(&mut self) -> Result<(), GrabberError> {
        let stamp = FrameStamp {
            sequence: self.stats.published,
            capture_ns: monotonic_ns(),
        };
        Ok(self.publisher.send_end_of_stream(stamp, self.camera)?)
    }
}
