//! The grabber: the head of the pipeline. It writes each frame once, straight into a loaned
//! shared-memory sample (the simulator renders into it, the decoder decodes into it), stamps
//! it with its sequence number and capture time, sends it and wakes the subscribers. It never
//! waits for a subscriber: a slow one loses old frames.

pub mod clock;
pub mod direct;
pub mod live;
pub mod raw;
mod source;

use std::time::Duration;

use pitchcam_messages::{FrameHeader, FrameStamp, TopicError, frames_topic};
use pitchcam_runtime::config::{ConfigError, Pace};
use pitchcam_runtime::ipc::NodeSetupError;
use pitchcam_runtime::service::{EXIT_SOURCE_FAILED, ExitKind, ServiceContext};
use pitchcam_runtime::start_gate::{GateListener, Opened};
use pitchcam_runtime::worker::{Ended, Flow, WaitError, paced_on_grid};
use pitchcam_runtime::{ServiceStats, monotonic_ns};

use crate::live::LiveReader;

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
    #[error(transparent)]
    SharedMemory(#[from] pitchcam_runtime::ipc::ShmShortfall),
    #[error(transparent)]
    Gate(#[from] pitchcam_runtime::start_gate::GateError),
}

impl ExitKind for GrabberError {
    fn exit_code(&self) -> u8 {
        match self {
            GrabberError::Source(e) if e.is_permanent() => EXIT_SOURCE_FAILED,
            // Starting again would find no more room.
            GrabberError::SharedMemory(_) => pitchcam_runtime::service::EXIT_CONFIG,
            _ => 1,
        }
    }
}

/// Runs the grabber until the source ends, the frame limit is reached, or SIGINT/SIGTERM.
/// A grabber that carries on from a crashed one starts at the frame after the last one it
/// published: the simulator resumes its match there, a file seeks there.
pub fn run(ctx: &ServiceContext) -> Result<ServiceStats, GrabberError> {
    let source_config = &ctx.config.source;
    opencv::core::set_num_threads(source_config.opencv_threads)?;
    let mut source = FrameSource::open(source_config)?;
    let (width, height, fps) = (source.width(), source.height(), source.fps());
    let format = source.pixel_format();
    let frame_bytes = format.frame_bytes(width as usize, height as usize);
    let start = ctx
        .resumed
        .and_then(|r| r.sequences())
        .map_or(0, |(_, last)| last + 1);
    if start > 0 {
        source.seek(start)?;
        tracing::info!(frame = start, "carrying on from the previous grabber");
    }

    let mut stats = ServiceStats::new(ctx.name);
    stats.extra.insert("width".into(), width as f64);
    stats.extra.insert("height".into(), height as f64);
    stats.extra.insert("fps".into(), fps);
    // The source's figures reach the report even if this process dies or its source fails.
    if let Some(path) = &ctx.stats_path
        && let Err(e) = stats.write_json(path)
    {
        tracing::debug!(path = %path.display(), error = %e, "cannot write the stats file");
    }

    let needed = (pitchcam_messages::frames_in_shared_memory() * frame_bytes) as u64;
    pitchcam_runtime::ipc::check_shm_room(
        pitchcam_runtime::ipc::SHM_DIR,
        needed,
        &format!(
            "the frames of camera {} ({} frames of {width}x{height} for {} readers)",
            ctx.camera,
            pitchcam_messages::frames_in_shared_memory(),
            pitchcam_messages::frame_readers()
        ),
    )?;
    let topic = frames_topic(&ctx.node, &ctx.camera)?;
    let publisher = topic.publisher(frame_bytes)?;
    let pace = source_config.pace();
    tracing::info!(source = %source_config.uri, width, height, fps, pixel_format = format.name(), pace = pace.name(), service = topic.name(), "grabbing");

    let phase = source_config
        .frame_phase_us
        .map(|us| pitchcam_runtime::config::frame_phase(us, fps))
        .transpose()?;
    let live = (pace == Pace::Source).then(|| LiveReader::new((1e9 / fps) as u64));
    let mut grabber = Grabber {
        source: &mut source,
        publisher: &publisher,
        camera: ctx.camera,
        // A live source is not paced by the grabber: its consumers take the time between
        // frames from their capture times.
        fps_millihertz: if live.is_some() {
            0
        } else {
            (fps * 1000.0).round() as u32
        },
        limit: source_config.frames,
        next: start,
        stats,
        ctx,
        live,
        queue_warned_ns: 0,
        due_ns: None,
        ahead: None,
        written_ahead: 0,
    };
    // Opened before the ready line, so that the run's go cannot come before it listens.
    let gate = ctx
        .start_gate
        .as_deref()
        .map(|name| GateListener::open(&ctx.node, name))
        .transpose()?;
    ctx.announce_ready();
    if let Some(gate) = &gate {
        tracing::info!(
            gate = gate.name(),
            "ready: holding until the run's other cameras are"
        );
        match gate.wait()? {
            Opened::Go(waited) => {
                tracing::info!(
                    waited_ms = waited.as_secs_f64() * 1e3,
                    "let go with the run's other cameras"
                );
                grabber
                    .stats
                    .extra
                    .insert("held_at_start_ms".into(), waited.as_secs_f64() * 1e3);
            }
            Opened::Terminated => {
                tracing::info!("termination requested at the start gate");
                pitchcam_runtime::worker::leave_real_time_at_the_end();
                grabber.send_end_of_stream()?;
                grabber.stats.ended = true;
                return Ok(grabber.stats);
            }
        }
    }

    let grabbed = match pace {
        Pace::Timer => {
            let interval = Duration::from_secs_f64(1.0 / fps);
            let period_ns = interval.as_nanos() as u64;
            paced_on_grid(interval, phase, |due_ns| {
                grabber.tick(due_ns, period_ns);
                grabber.grab_one()
            })
            .map(|ended| {
                if ended == Ended::Terminated {
                    tracing::info!("termination requested");
                }
            })
        }
        Pace::Source | Pace::Unpaced => {
            // The source's read blocks until its next frame (or, unpaced, returns at once):
            // the only other wait is the check for a termination request.
            let mut result = Ok(());
            while ctx.node.wait(Duration::ZERO).is_ok() {
                match grabber.grab_one() {
                    Ok(Flow::Continue) => {}
                    Ok(Flow::Stop) => break,
                    Err(e) => {
                        result = Err(e);
                        break;
                    }
                }
            }
            pitchcam_runtime::worker::leave_real_time_at_the_end();
            result
        }
    };
    if grabber.written_ahead > 0 {
        grabber
            .stats
            .extra
            .insert("written_ahead".into(), grabber.written_ahead as f64);
    }
    // The workers end with the stream, whether it ended or failed for good; a grabber that
    // fails otherwise is started again and carries on, so it sends nothing.
    match &grabbed {
        Ok(()) => {
            grabber.send_end_of_stream()?;
            grabber.stats.ended = true;
            ctx.publish_live(&grabber.stats);
        }
        Err(e) if e.exit_code() == EXIT_SOURCE_FAILED => {
            grabber.send_end_of_stream()?;
            // What it counted (its source's reopens, size changes, clock re-anchors) is
            // the report's even though it fails.
            if let Some(path) = &ctx.stats_path
                && let Err(e) = grabber.stats.write_json(path)
            {
                tracing::warn!(path = %path.display(), error = %e, "cannot write the stats");
            }
        }
        Err(_) => {}
    }
    grabbed?;
    Ok(grabber.stats)
}

struct Grabber<'a> {
    source: &'a mut FrameSource,
    publisher: &'a pitchcam_messages::TopicPublisher<[u8], FrameHeader>,
    camera: pitchcam_messages::CameraId,
    fps_millihertz: u32,
    /// The pipeline's frame limit: frames 0 to limit - 1, over every incarnation.
    limit: Option<u64>,
    /// The next frame's sequence number.
    next: u64,
    stats: ServiceStats,
    ctx: &'a ServiceContext,
    /// A live source's pacing: which frames it delivered to publish.
    live: Option<LiveReader>,
    /// When the growing source queue was last warned of (CLOCK_MONOTONIC ns).
    queue_warned_ns: u64,
    /// A raw source's: the instant the timer's tick for this frame was due (CLOCK_MONOTONIC
    /// ns).
    due_ns: Option<u64>,
    /// A raw source's next frame, already in its sample (see [`Grabber::write_ahead`]).
    ahead: Option<Ahead>,
    /// Frames sent that were written ahead (the report's `frames.written_ahead`).
    written_ahead: u64,
}

/// The header of a frame the grabber paced (not a live one): its stamp, how long making it
/// took, and the rate it is paced at.
fn paced_header(
    stamp: FrameStamp,
    produce_us: u32,
    fps_millihertz: u32,
    camera: pitchcam_messages::CameraId,
) -> FrameHeader {
    FrameHeader {
        stamp,
        produce_us,
        fps_millihertz,
        camera,
        ..FrameHeader::default()
    }
}

/// A raw frame written into its sample before its tick, as a card's DMA fills a buffer while
/// the frame comes in: at the tick it is only stamped and sent.
struct Ahead {
    sequence: u64,
    frame: pitchcam_messages::WrittenFrame,
    /// How long the write took, microseconds (the frame header's `produce_us`).
    write_us: u32,
}

impl Grabber<'_> {
    /// The timer's tick for the next frame, due at `due_ns`. A raw source is a card, whose
    /// frames come at every tick whether or not the grabber runs: the ticks it did not get
    /// to since the last (it ran past them, or was stopped) are the card's frames dropped,
    /// counted at the source and logged with the instants they went at.
    fn tick(&mut self, due_ns: u64, period_ns: u64) {
        if !self.source.is_raw() {
            return;
        }
        if let Some(last) = self.due_ns {
            let missed = (due_ns.saturating_sub(last) / period_ns.max(1)).saturating_sub(1);
            if missed > 0 {
                self.stats.dropped_at_source += missed;
                tracing::debug!(
                    after_frame = self.next,
                    missed,
                    from_ns = last + period_ns,
                    to_ns = due_ns - period_ns,
                    "the card's frames went while the grabber did not run"
                );
            }
        }
        self.due_ns = Some(due_ns);
    }

    /// Grabs and publishes one frame, unless the source or the frame limit has ended.
    fn grab_one(&mut self) -> Result<Flow, GrabberError> {
        if self.limit.is_some_and(|limit| self.next >= limit) {
            return Ok(Flow::Stop);
        }
        let started = std::time::Instant::now();
        if self.publish_frame()? {
            return Ok(Flow::Continue);
        }
        if !self.source.is_stream() {
            return Ok(Flow::Stop);
        }
        // A read that failed before the read timeout was told so by the source (RTSP's
        // teardown, a closed TCP or SRT connection): the stream has ended, as at full time.
        // One that timed out stalled: it is opened again.
        let timeout_secs = self.ctx.config.source.open_timeout_secs;
        if self.live.is_some() && started.elapsed().as_secs_f64() < 0.9 * timeout_secs {
            tracing::info!(
                uri = self.source.uri(),
                frame = self.next,
                "the stream ended: its source closed it"
            );
            return Ok(Flow::Stop);
        }
        self.reopen()?;
        Ok(Flow::Continue)
    }

    /// A live stream that stalled (no frame within the read timeout) or broke off: opened
    /// again after a back-off that doubles with each failed attempt, up to
    /// `source.reopen_attempts` times in a row.
    fn reopen(&mut self) -> Result<(), GrabberError> {
        let config = &self.ctx.config.source;
        let uri = self.source.uri().to_owned();
        let mut last = "the stream ended".to_owned();
        for attempt in 1..=config.reopen_attempts {
            let wait = config.reopen_backoff_secs * f64::from(1u32 << (attempt - 1).min(16));
            tracing::warn!(
                uri,
                frame = self.next,
                attempt,
                wait_secs = wait,
                reason = last,
                "stream stalled; opening it again"
            );
            if self.ctx.node.wait(Duration::from_secs_f64(wait)).is_err() {
                // A termination request: the next wait ends the grabber.
                return Ok(());
            }
            match self.source.reopen(config) {
                Ok(()) => {
                    if let Some(live) = &mut self.live {
                        live.reopened();
                    }
                    self.stats.reopens += 1;
                    self.ctx.publish_live(&self.stats);
                    tracing::warn!(uri, frame = self.next, attempt, "stream open again");
                    return Ok(());
                }
                Err(e) => last = e.to_string(),
            }
        }
        Err(SourceError::Stalled {
            uri,
            frame: self.next,
            last,
        }
        .into())
    }

    fn publish_frame(&mut self) -> Result<bool, GrabberError> {
        if self.live.is_some() {
            return self.publish_live_frame();
        }
        let sequence = self.next;
        // A decoded file's capture is when the grabber starts decoding (decode is on the
        // latency path); a simulated frame's is when its rendering is done, like a sensor
        // read-out: the simulation itself is not pipeline work. A raw frame's is the instant
        // its tick was due, when a card's DMA would have finished: the time the grabber then
        // waited for a core counts in its latency. The raw frame itself was written before
        // its tick, after the last frame's send (the first one's, and the first after a
        // restart, at its tick).
        if let Some(ahead) = self.ahead.take()
            && ahead.sequence == sequence
        {
            let header = paced_header(
                FrameStamp {
                    sequence,
                    capture_ns: self.due_ns.unwrap_or_else(monotonic_ns),
                },
                ahead.write_us,
                self.fps_millihertz,
                self.camera,
            );
            self.publisher.send_frame(ahead.frame, header)?;
            self.written_ahead += 1;
            self.published(sequence);
            self.write_ahead()?;
            return Ok(true);
        }
        let decode_start_ns = monotonic_ns();
        let delivered_ns = self.due_ns.unwrap_or(decode_start_ns);
        let (w, h) = (self.source.width(), self.source.height());
        let source = &mut *self.source;
        let simulated = source.is_simulated();
        let (camera, fps_millihertz) = (self.camera, self.fps_millihertz);
        let sent = self.publisher.publish_frame(
            source.pixel_format(),
            w,
            h,
            |image| -> Result<bool, GrabberError> { Ok(source.produce(sequence, image)?) },
            || {
                let produced_ns = monotonic_ns();
                paced_header(
                    FrameStamp {
                        sequence,
                        capture_ns: if simulated { produced_ns } else { delivered_ns },
                    },
                    (produced_ns.saturating_sub(decode_start_ns) / 1000) as u32,
                    fps_millihertz,
                    camera,
                )
            },
        )?;
        if !sent {
            return Ok(false);
        }
        self.published(sequence);
        self.write_ahead()?;
        Ok(true)
    }

    /// A raw source's next frame written into its sample now, to be sent at its tick: the
    /// copy a card's DMA makes while the frame comes in, off the frame's latency path. None
    /// past the frame limit, and none for other sources.
    fn write_ahead(&mut self) -> Result<(), GrabberError> {
        let sequence = self.next;
        if !self.source.is_raw() || self.limit.is_some_and(|limit| sequence >= limit) {
            return Ok(());
        }
        let (w, h) = (self.source.width(), self.source.height());
        let source = &mut *self.source;
        let started_ns = monotonic_ns();
        let frame = self.publisher.write_frame(
            source.pixel_format(),
            w,
            h,
            |image| -> Result<bool, GrabberError> { Ok(source.produce(sequence, image)?) },
        )?;
        self.ahead = frame.map(|frame| Ahead {
            sequence,
            frame,
            write_us: ((monotonic_ns() - started_ns) / 1000) as u32,
        });
        Ok(())
    }

    /// A live source's next frame, read when it delivers it and stamped with its own clock
    /// (its presentation time, mapped to CLOCK_MONOTONIC): the time it waited before the
    /// read is its source queue, and counts in its latency.
    fn publish_live_frame(&mut self) -> Result<bool, GrabberError> {
        let sequence = self.next;
        let (w, h) = (self.source.width(), self.source.height());
        let source = &mut *self.source;
        let Some(reader) = self.live.as_mut() else {
            return Ok(false);
        };
        let source_config = &self.ctx.config.source;
        let camera = self.camera;
        // Both closures see the read's outcome: the first writes it, the second stamps it.
        let stamp = std::cell::Cell::new(None);
        let retrieved = std::cell::Cell::new(0);
        let sent = self.publisher.publish_bgr(
            w,
            h,
            |image| -> Result<bool, GrabberError> {
                stamp.set(source.produce_live(reader, source_config, image)?);
                retrieved.set(monotonic_ns());
                Ok(stamp.get().is_some())
            },
            || {
                let retrieved_ns = retrieved.get();
                let s = stamp.get().unwrap_or(crate::clock::Stamp {
                    capture_ns: retrieved_ns,
                    queued_ns: 0,
                });
                let read_ns = s.capture_ns + s.queued_ns;
                FrameHeader {
                    stamp: FrameStamp {
                        sequence,
                        capture_ns: s.capture_ns,
                    },
                    // The colour conversion and write into the sample after the read.
                    produce_us: (retrieved_ns.saturating_sub(read_ns) / 1000) as u32,
                    queue_us: u32::try_from(s.queued_ns / 1000).unwrap_or(u32::MAX),
                    fps_millihertz: 0,
                    camera,
                    ..FrameHeader::default()
                }
            },
        );
        let (dropped, missing) = (reader.dropped, reader.missing);
        self.stats.dropped_at_source = dropped;
        self.stats.missing_in_stream = missing;
        let reanchors = reader.reanchors();
        if reanchors > 0 {
            self.stats
                .extra
                .insert("source_clock_reanchors".into(), reanchors as f64);
        }
        let reopened = self.source.discontinuity_reopens();
        if reopened > 0 {
            self.stats
                .extra
                .insert("source_discontinuity_reopens".into(), reopened as f64);
        }
        let changes = self.source.format_changes();
        if changes > 0 {
            self.stats
                .extra
                .insert("source_format_changes".into(), changes as f64);
        }
        if !sent? {
            self.ctx.publish_live(&self.stats);
            return Ok(false);
        }
        if let Some(s) = stamp.get() {
            self.note_queue(s.queued_ns);
        }
        self.published(sequence);
        Ok(true)
    }

    /// Keeps the source queue on the live board, and warns (at most every 5 s) while a
    /// frame waited longer than two frame intervals.
    fn note_queue(&mut self, queued_ns: u64) {
        self.stats.source_queue_ns = queued_ns;
        self.stats.source_queue_max_ns = self.stats.source_queue_max_ns.max(queued_ns);
        let interval_ns = self.live.as_ref().map_or(u64::MAX, LiveReader::interval_ns);
        let now = monotonic_ns();
        if queued_ns > 2 * interval_ns && now.saturating_sub(self.queue_warned_ns) > 5_000_000_000 {
            self.queue_warned_ns = now;
            tracing::warn!(
                queued_ms = queued_ns as f64 / 1e6,
                interval_ms = interval_ns as f64 / 1e6,
                dropped_at_source = self.stats.dropped_at_source,
                "frames wait in the source's queue: the grabber is falling behind the source"
            );
        }
    }

    fn published(&mut self, sequence: u64) {
        self.next += 1;
        self.stats.published += 1;
        self.stats.note_sequence(sequence);
        self.stats.note_output(monotonic_ns());
        self.ctx.publish_live(&self.stats);
        tracing::trace!(sequence, "frame published");
    }

    /// Tells the subscribers that no frame will follow, so that they finish and stop.
    fn send_end_of_stream(&mut self) -> Result<(), GrabberError> {
        // A frame written ahead is never sent (its loan, the publisher's one, is returned).
        self.ahead = None;
        let stamp = FrameStamp {
            sequence: self.next,
            capture_ns: monotonic_ns(),
        };
        Ok(self.publisher.send_end_of_stream(stamp, self.camera)?)
    }
}
