//! Frame sources: the simulator, a video file or stream decoded by OpenCV's FFmpeg backend,
//! a GStreamer pipeline (capture cards, V4L2 devices, SRT, NDI...) through OpenCV's
//! GStreamer backend, or raw frames in memory, delivered as a capture card would ([`crate::raw`]).

use std::net::{TcpStream, ToSocketAddrs};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use opencv::core::{Mat, MatTrait, MatTraitConst, Size};
use opencv::imgproc;
use opencv::prelude::{VideoCaptureTrait, VideoCaptureTraitConst};
use opencv::videoio::{self, VideoCapture};
use pitchcam_messages::PixelFormat;
use pitchcam_runtime::config::{Decoder, SourceConfig, SourceKind};
use pitchcam_runtime::monotonic_ns;
use pitchcam_sim::{SimConfig, SimError, SimFeed};

use crate::clock::Stamp;
use crate::direct::DirectVideo;
use crate::live::{LiveReader, Verdict};
use crate::raw::RawFrames;

/// Why a source cannot give frames.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error(transparent)]
    Config(#[from] pitchcam_runtime::ConfigError),
    #[error("video file not found: {0}")]
    NotFound(PathBuf),
    #[error(
        "cannot open video {uri}: OpenCV's FFmpeg backend refused it (not a video, or a codec it lacks)"
    )]
    CannotOpen { uri: String },
    #[error(
        "cannot open stream {uri}: OpenCV's FFmpeg backend could not open it (no such stream on the server, or a protocol it lacks)"
    )]
    CannotOpenStream { uri: String },
    #[error(
        "stream {uri}: the connection to {addr} was refused (is the camera or encoder running?)"
    )]
    Refused { uri: String, addr: String },
    #[error("stream {uri}: cannot reach {addr}: {reason}")]
    Unreachable {
        uri: String,
        addr: String,
        reason: String,
    },
    #[error("stream {uri}: no frame within {secs} s (source.open_timeout_secs)")]
    Timeout { uri: String, secs: f64 },
    #[error(
        "video {uri} is truncated: it ended at frame {frame}, its container declares {declared} frames"
    )]
    Truncated {
        uri: String,
        frame: u64,
        declared: u64,
    },
    #[error("stream {uri} stopped at frame {frame} and could not be opened again: {last}")]
    Stalled {
        uri: String,
        frame: u64,
        last: String,
    },
    #[error("video {uri}: no frame could be decoded (corrupt or empty file?)")]
    NoFrame { uri: String },
    #[error("video {uri} reports no usable frame size ({width}x{height})")]
    NoSize {
        uri: String,
        width: f64,
        height: f64,
    },
    #[error(
        "video {uri}: frame {sequence} is {got_width}x{got_height}, the stream started at {width}x{height}"
    )]
    SizeChanged {
        uri: String,
        sequence: u64,
        width: i32,
        height: i32,
        got_width: i32,
        got_height: i32,
    },
    #[error(
        "GStreamer pipeline {pipeline:?}: GStreamer has no element {element:?} (a typo, or its plugin is not installed: gst-inspect-1.0 {element})"
    )]
    GstElement { pipeline: String, element: String },
    #[error(
        "GStreamer pipeline {pipeline:?}: OpenCV's GStreamer backend could not start it (check it with gst-launch-1.0 {pipeline} ! fakesink)"
    )]
    CannotOpenGst { pipeline: String },
    #[error("simulator: {0}")]
    Sim(#[from] SimError),
    #[error(transparent)]
    Raw(#[from] crate::raw::RawError),
    #[error("OpenCV error on {uri}: {source}")]
    OpenCv { uri: String, source: opencv::Error },
    #[error("video {uri}: FFmpeg (source.decoder = \"direct\"): {reason}")]
    Decode { uri: String, reason: String },
    #[error("cannot open video {uri}: FFmpeg refused it (source.decoder = \"direct\"): {reason}")]
    CannotOpenDirect { uri: String, reason: String },
}

impl SourceError {
    /// Whether starting the grabber again would meet the same failure (a missing, truncated,
    /// refused or silent source): the run then ends, failed, instead of restarting it.
    pub fn is_permanent(&self) -> bool {
        !matches!(
            self,
            SourceError::OpenCv { .. } | SourceError::Decode { .. }
        )
    }
}

/// Where frames come from.
#[derive(Debug)]
pub enum FrameSource {
    Sim {
        feed: Box<SimFeed>,
        width: u32,
        height: u32,
        fps: f64,
    },
    Video(Box<Video>),
    /// A file decoded straight into the sample (`source.decoder = "direct"`).
    Direct(Box<DirectVideo>),
    Raw(Box<RawFrames>),
}

/// A decoded video: file or stream.
#[derive(Debug)]
pub struct Video {
    uri: String,
    capture: VideoCapture,
    /// The decoder's own frame size.
    native: Size,
    /// The published frame size.
    width: u32,
    height: u32,
    fps: f64,
    loop_video: bool,
    /// A stream (a URL), opened again when it stalls; a file is not.
    stream: bool,
    /// A GStreamer pipeline: it cannot seek, and its end is the end of the source.
    gst: bool,
    /// The frame count the container declares (0: unknown, as for a stream).
    declared_frames: u64,
    /// Frames of the video read so far (its position).
    position: u64,
    /// Decoded frames land here first only when they must be scaled.
    scratch: Mat,
    /// A frame decoded while opening, to prove the file decodes; published first.
    pending_first: bool,
    /// A live source's presentation time of its previous frame read, ms (none yet).
    last_pts_ms: Option<f64>,
    /// The source gives no usable presentation times: its frames are stamped when read.
    no_pts: bool,
    /// Times a live source changed its frame size mid-run.
    format_changes: u64,
    /// Times a live FFmpeg stream was opened again at a discontinuity.
    discontinuity_reopens: u64,
}

impl FrameSource {
    pub fn open(config: &SourceConfig) -> Result<Self, SourceError> {
        match config.kind()? {
            SourceKind::Sim => {
                let sim = SimConfig::from_source(config)?;
                let (width, height, fps) = (sim.width, sim.height, sim.fps);
                let feed = SimFeed::new(&sim)?;
                Ok(Self::Sim {
                    feed: Box::new(feed),
                    width,
                    height,
                    fps,
                })
            }
            SourceKind::File(path) => {
                if !path.is_file() {
                    return Err(SourceError::NotFound(path));
                }
                let path = path.to_string_lossy();
                Ok(match config.decoder {
                    Decoder::Opencv => Self::Video(Box::new(Video::open(&path, config, false)?)),
                    Decoder::Direct => Self::Direct(Box::new(DirectVideo::open(&path, config)?)),
                })
            }
            SourceKind::Url(url) => {
                check_reachable(&url, Duration::from_secs_f64(config.open_timeout_secs))?;
                Ok(Self::Video(Box::new(Video::open(&url, config, true)?)))
            }
            SourceKind::Gst(pipeline) => {
                Ok(Self::Video(Box::new(Video::open_gst(&pipeline, config)?)))
            }
            SourceKind::Raw(path) => {
                let given = crate::raw::Given {
                    width: config.width,
                    height: config.height,
                    fps: config.fps,
                };
                Ok(Self::Raw(Box::new(RawFrames::open(
                    &path,
                    given,
                    config.pixel_format,
                )?)))
            }
        }
    }

    /// Makes `frame` the next one produced (a restarted grabber carrying on). The simulator
    /// needs nothing: it renders the match at whatever frame it is asked for. A file seeks; a
    /// live stream just goes on from where it is.
    pub fn seek(&mut self, frame: u64) -> Result<(), SourceError> {
        match self {
            Self::Sim { .. } | Self::Raw(_) => Ok(()),
            Self::Video(v) => v.seek(frame),
            Self::Direct(d) => d.seek(frame),
        }
    }

    /// A live stream, which is opened again when it stalls.
    pub fn is_stream(&self) -> bool {
        matches!(self, Self::Video(v) if v.stream)
    }

    /// Opens a stalled stream again.
    pub fn reopen(&mut self, config: &SourceConfig) -> Result<(), SourceError> {
        match self {
            Self::Sim { .. } | Self::Raw(_) | Self::Direct(_) => Ok(()),
            Self::Video(v) => v.reopen(config),
        }
    }

    /// The URI, for messages.
    pub fn uri(&self) -> &str {
        match self {
            Self::Sim { .. } => "sim",
            Self::Video(v) => &v.uri,
            Self::Direct(d) => &d.uri,
            Self::Raw(r) => &r.uri,
        }
    }

    pub fn is_simulated(&self) -> bool {
        matches!(self, Self::Sim { .. })
    }

    /// Raw frames in memory, delivered as a capture card would.
    pub fn is_raw(&self) -> bool {
        matches!(self, Self::Raw(_))
    }

    pub fn width(&self) -> u32 {
        match self {
            Self::Sim { width, .. } => *width,
            Self::Video(v) => v.width,
            Self::Direct(d) => d.width,
            Self::Raw(r) => r.width,
        }
    }

    pub fn height(&self) -> u32 {
        match self {
            Self::Sim { height, .. } => *height,
            Self::Video(v) => v.height,
            Self::Direct(d) => d.height,
            Self::Raw(r) => r.height,
        }
    }

    pub fn fps(&self) -> f64 {
        match self {
            Self::Sim { fps, .. } => *fps,
            Self::Video(v) => v.fps,
            Self::Direct(d) => d.fps,
            Self::Raw(r) => r.fps,
        }
    }

    /// The pixel format the frames are published in: BGR, or a raw source's own, or a
    /// directly decoded file's 4:2:0 as NV12.
    pub fn pixel_format(&self) -> PixelFormat {
        match self {
            Self::Sim { .. } | Self::Video(_) => PixelFormat::Bgr8,
            Self::Direct(d) => d.format,
            Self::Raw(r) => r.format,
        }
    }

    /// Reads a live source's next frame at its own pace into `dst` (the frame's sample):
    /// blocks until the source delivers, and drops the frames the grabber is behind on
    /// (`reader` judges each). `None` when the source ended or stalled.
    pub fn produce_live(
        &mut self,
        reader: &mut LiveReader,
        config: &SourceConfig,
        dst: &mut Mat,
    ) -> Result<Option<Stamp>, SourceError> {
        match self {
            Self::Sim { .. } | Self::Raw(_) | Self::Direct(_) => Ok(None),
            Self::Video(v) => v.produce_live(reader, config, dst),
        }
    }

    /// How many times a live FFmpeg stream was opened again at a discontinuity of its
    /// presentation times (a new stream, perhaps of another size).
    pub fn discontinuity_reopens(&self) -> u64 {
        match self {
            Self::Sim { .. } | Self::Raw(_) | Self::Direct(_) => 0,
            Self::Video(v) => v.discontinuity_reopens,
        }
    }

    /// How many times a live source changed its frame size or format mid-run (each one
    /// rescaled to the published size).
    pub fn format_changes(&self) -> u64 {
        match self {
            Self::Sim { .. } | Self::Raw(_) | Self::Direct(_) => 0,
            Self::Video(v) => v.format_changes,
        }
    }

    /// Writes frame `sequence` into `dst` (the frame's sample); false when the source ended.
    pub fn produce(&mut self, sequence: u64, dst: &mut Mat) -> Result<bool, SourceError> {
        match self {
            Self::Sim { feed, .. } => {
                feed.render(sequence, dst)?;
                Ok(true)
            }
            Self::Video(v) => v.produce(sequence, dst),
            Self::Direct(d) => d.produce(sequence, dst),
            Self::Raw(r) => {
                r.produce(sequence, dst)
                    .map_err(|source| SourceError::OpenCv {
                        uri: r.uri.clone(),
                        source,
                    })?;
                Ok(true)
            }
        }
    }
}

/// The frame of a file to seek to for the stream's frame `frame`: within the file when it
/// loops and declares its count; past a declared count, the file is truncated.
pub(crate) fn file_frame(
    uri: &str,
    frame: u64,
    loops: bool,
    declared: u64,
) -> Result<u64, SourceError> {
    let target = match (loops, declared) {
        (true, n) if n > 0 => frame % n,
        _ => frame,
    };
    if declared > 0 && target >= declared {
        return Err(SourceError::Truncated {
            uri: uri.to_owned(),
            frame: target,
            declared,
        });
    }
    Ok(target)
}

/// A file that ended after `position` frames, short of the count it declares, is truncated
/// (one frame of slack: some containers declare a count rounded from their duration).
pub(crate) fn ended_early(uri: &str, position: u64, declared: u64) -> Result<(), SourceError> {
    if declared > 0 && position + 1 < declared {
        return Err(SourceError::Truncated {
            uri: uri.to_owned(),
            frame: position,
            declared,
        });
    }
    Ok(())
}

/// For a stream over TCP, whose host and port the URL names: connects once before OpenCV
/// opens it, so that a refused or unreachable camera is told as such (OpenCV only says it
/// could not open the stream).
fn check_reachable(uri: &str, timeout: Duration) -> Result<(), SourceError> {
    let Some((scheme, rest)) = uri.split_once("://") else {
        return Ok(());
    };
    let default_port = match scheme {
        "rtsp" => 554,
        "rtsps" => 322,
        "rtmp" => 1935,
        "http" => 80,
        "https" => 443,
        "tcp" => 0,
        // UDP, RTP and SRT have no connection to try: a silent one is caught by the timeout.
        _ => return Ok(()),
    };
    let authority = rest.split(['/', '?']).next().unwrap_or_default();
    let host_port = authority.rsplit('@').next().unwrap_or_default();
    let addr = if host_port
        .rsplit_once(':')
        .is_some_and(|(_, p)| p.parse::<u16>().is_ok())
    {
        host_port.to_owned()
    } else {
        format!("{host_port}:{default_port}")
    };
    let unreachable = |reason: String| SourceError::Unreachable {
        uri: uri.to_owned(),
        addr: addr.clone(),
        reason,
    };
    let resolved = addr
        .to_socket_addrs()
        .map_err(|e| unreachable(format!("cannot resolve it: {e}")))?
        .next()
        .ok_or_else(|| unreachable("it resolves to no address".into()))?;
    match TcpStream::connect_timeout(&resolved, timeout) {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => Err(SourceError::Refused {
            uri: uri.to_owned(),
            addr,
        }),
        Err(e) if e.kind() == std::io::ErrorKind::TimedOut => Err(unreachable(format!(
            "no answer within {} s (source.open_timeout_secs)",
            timeout.as_secs_f64()
        ))),
        Err(e) => Err(unreachable(e.to_string())),
    }
}

/// The elements a GStreamer pipeline description names: the first word of each `!`-separated
/// part that is not caps (`video/x-raw,...`) or a property (`name=value`).
pub fn gst_elements(pipeline: &str) -> Vec<&str> {
    pipeline
        .split('!')
        .filter_map(|part| part.split_whitespace().next())
        .filter(|word| !word.contains('/') && !word.contains('=') && !word.contains('('))
        .collect()
}

/// The first element of `pipeline` GStreamer does not have, asked of `gst-inspect-1.0` (none
/// when the tool is missing: OpenCV's own failure then says what it can).
fn missing_gst_element(pipeline: &str) -> Option<String> {
    gst_elements(pipeline).into_iter().find_map(|element| {
        let status = std::process::Command::new("gst-inspect-1.0")
            .args(["--exists", element])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status()
            .ok()?;
        (!status.success()).then(|| element.to_owned())
    })
}

impl Video {
    /// A GStreamer pipeline, ended with a BGR appsink unless it has one: OpenCV's backend
    /// pulls each buffer from the appsink and copies it into the frame it is given.
    fn open_gst(pipeline: &str, config: &SourceConfig) -> Result<Self, SourceError> {
        if let Some(element) = missing_gst_element(pipeline) {
            return Err(SourceError::GstElement {
                pipeline: pipeline.to_owned(),
                element,
            });
        }
        let full = if pipeline.contains("appsink") {
            pipeline.to_owned()
        } else {
            format!("{pipeline} ! videoconvert ! video/x-raw,format=BGR ! appsink sync=false")
        };
        let cv = |source| SourceError::OpenCv {
            uri: format!("gst:{pipeline}"),
            source,
        };
        let capture = VideoCapture::from_file(&full, videoio::CAP_GSTREAMER).map_err(cv)?;
        if !capture.is_opened().map_err(cv)? {
            return Err(SourceError::CannotOpenGst {
                pipeline: pipeline.to_owned(),
            });
        }
        let mut video = Self::started(format!("gst:{pipeline}"), capture, config, false)?;
        video.gst = true;
        // GStreamer knows no frame count; the pipeline's end is the source's.
        video.declared_frames = 0;
        Ok(video)
    }

    fn open(uri: &str, config: &SourceConfig, stream: bool) -> Result<Self, SourceError> {
        let cv = |source| SourceError::OpenCv {
            uri: uri.to_owned(),
            source,
        };
        let timeout_ms = (config.open_timeout_secs * 1000.0).round() as i32;
        let params = opencv::core::Vector::<i32>::from_slice(&[
            videoio::CAP_PROP_OPEN_TIMEOUT_MSEC,
            timeout_ms,
            videoio::CAP_PROP_READ_TIMEOUT_MSEC,
            timeout_ms,
        ]);
        let started = Instant::now();
        let timed_out =
            || stream && started.elapsed().as_secs_f64() >= config.open_timeout_secs * 0.9;
        let timeout = || SourceError::Timeout {
            uri: uri.to_owned(),
            secs: config.open_timeout_secs,
        };
        let capture =
            VideoCapture::from_file_with_params(uri, videoio::CAP_FFMPEG, &params).map_err(cv)?;
        if !capture.is_opened().map_err(cv)? {
            return Err(if timed_out() {
                timeout()
            } else if stream {
                SourceError::CannotOpenStream {
                    uri: uri.to_owned(),
                }
            } else {
                SourceError::CannotOpen {
                    uri: uri.to_owned(),
                }
            });
        }
        Self::started(uri.to_owned(), capture, config, stream).map_err(|e| match e {
            SourceError::NoFrame { .. } if timed_out() => timeout(),
            e => e,
        })
    }

    /// A capture that opened: one frame decoded now (a corrupt file should fail at start,
    /// with its name, not later), its size and rate.
    fn started(
        uri: String,
        mut capture: VideoCapture,
        config: &SourceConfig,
        stream: bool,
    ) -> Result<Self, SourceError> {
        let cv = |source| SourceError::OpenCv {
            uri: uri.clone(),
            source,
        };
        let mut scratch = Mat::default();
        if !capture.read(&mut scratch).map_err(cv)? || scratch.empty() {
            return Err(SourceError::NoFrame { uri });
        }
        let declared = capture.get(videoio::CAP_PROP_FRAME_COUNT).map_err(cv)?;
        let declared_frames = if !stream && declared.is_finite() && declared >= 1.0 {
            declared.round() as u64
        } else {
            0
        };
        let native = scratch.size().map_err(cv)?;
        if native.width <= 0 || native.height <= 0 || scratch.typ() != opencv::core::CV_8UC3 {
            return Err(SourceError::NoSize {
                uri: uri.clone(),
                width: native.width as f64,
                height: native.height as f64,
            });
        }
        let (width, height) = match (config.width, config.height) {
            (Some(w), Some(h)) => (w, h),
            _ => (native.width as u32, native.height as u32),
        };
        let reported_fps = capture.get(videoio::CAP_PROP_FPS).map_err(cv)?;
        let fps = config
            .fps
            .or_else(|| {
                (reported_fps.is_finite() && reported_fps > 0.0 && reported_fps <= 1000.0)
                    .then_some(reported_fps)
            })
            .unwrap_or(25.0);
        Ok(Self {
            uri,
            capture,
            native,
            width,
            height,
            fps,
            loop_video: config.loop_video,
            stream,
            gst: false,
            declared_frames,
            position: 1,
            scratch,
            pending_first: true,
            last_pts_ms: None,
            no_pts: false,
            format_changes: 0,
            discontinuity_reopens: 0,
        })
    }

    /// Opens the stream again, publishing at the same size: a stream that comes back at
    /// another frame size is rescaled to the published one, and the change counted.
    fn reopen(&mut self, config: &SourceConfig) -> Result<(), SourceError> {
        // The old capture lets go of its socket first (a UDP port would be in use).
        self.capture
            .release()
            .map_err(|source| SourceError::OpenCv {
                uri: self.uri.clone(),
                source,
            })?;
        let fresh = Self::open(&self.uri, config, self.stream)?;
        let mut format_changes = self.format_changes;
        if fresh.native != self.native {
            tracing::warn!(
                uri = self.uri,
                from = format!("{}x{}", self.native.width, self.native.height),
                to = format!("{}x{}", fresh.native.width, fresh.native.height),
                published = format!("{}x{}", self.width, self.height),
                "the stream came back at another frame size: rescaled to the published size"
            );
            format_changes += 1;
        }
        *self = Self {
            width: self.width,
            height: self.height,
            fps: self.fps,
            format_changes,
            discontinuity_reopens: self.discontinuity_reopens,
            ..fresh
        };
        Ok(())
    }

    fn seek(&mut self, frame: u64) -> Result<(), SourceError> {
        // A live stream goes on from where it is; a GStreamer pipeline starts again.
        if self.stream || self.gst || frame == 0 {
            return Ok(());
        }
        let target = file_frame(&self.uri, frame, self.loop_video, self.declared_frames)?;
        self.capture
            .set(videoio::CAP_PROP_POS_FRAMES, target as f64)
            .map_err(|source| SourceError::OpenCv {
                uri: self.uri.clone(),
                source,
            })?;
        self.pending_first = false;
        self.position = target;
        Ok(())
    }

    /// Reads the next frame into `into`: at a file's end, starts again when it loops, and
    /// tells a file that ended before its declared frame count from a complete one.
    fn read_next(&mut self, into_scratch: bool, dst: &mut Mat) -> Result<bool, SourceError> {
        let uri = self.uri.clone();
        let cv = |source| SourceError::OpenCv {
            uri: uri.clone(),
            source,
        };
        let into = if into_scratch {
            &mut self.scratch
        } else {
            &mut *dst
        };
        if self.capture.read(into).map_err(cv)? {
            self.position += 1;
            return Ok(true);
        }
        ended_early(&self.uri, self.position, self.declared_frames)?;
        if !self.loop_video || self.stream || self.gst {
            return Ok(false);
        }
        tracing::debug!(uri = self.uri, "looping to the start");
        self.capture
            .set(videoio::CAP_PROP_POS_FRAMES, 0.0)
            .map_err(cv)?;
        self.position = 0;
        let into = if into_scratch { &mut self.scratch } else { dst };
        let read = self.capture.read(into).map_err(cv)?;
        self.position += u64::from(read);
        Ok(read)
    }

    /// See [`FrameSource::produce_live`]. A dropped frame is only decoded (`grab`), never
    /// converted to colour or copied (`retrieve`).
    fn produce_live(
        &mut self,
        reader: &mut LiveReader,
        config: &SourceConfig,
        dst: &mut Mat,
    ) -> Result<Option<Stamp>, SourceError> {
        let uri = self.uri.clone();
        let cv = |source| SourceError::OpenCv {
            uri: uri.clone(),
            source,
        };
        loop {
            // The frame decoded while opening waited for the stream's probe: the reader
            // judges it first (as a first frame, it is dropped).
            if !std::mem::take(&mut self.pending_first) {
                if !self.capture.grab().map_err(cv)? {
                    return Ok(None);
                }
                self.position += 1;
            }
            let read_ns = monotonic_ns();
            let pts_ns = self.presentation_ns(read_ns)?;
            let reanchors = reader.reanchors();
            let verdict = reader.judge(pts_ns, read_ns);
            if reader.reanchors() != reanchors && self.connectionless() {
                // A new presentation-time line on a connectionless stream (UDP, RTP): a new
                // stream on the same address (an encoder restarted, a sender switched), which
                // may be of another frame size. OpenCV's FFmpeg backend keeps converting at
                // the size it opened with (its scaler is not set up again: the frames would
                // freeze), so the stream is opened again, and probed afresh. A connection's
                // new stream comes with a new connection (the old one ends, and a reopen
                // after it is rescaled the same way); GStreamer renegotiates by itself.
                tracing::warn!(
                    uri = self.uri,
                    "the stream's presentation times jumped: a new stream, opened again"
                );
                self.discontinuity_reopens += 1;
                if let Err(e) = self.reopen(config) {
                    tracing::warn!(uri = self.uri, error = %e, "could not open the stream again");
                    return Ok(None);
                }
                reader.reopened();
                continue;
            }
            let stamp = match verdict {
                Verdict::Drop(stamp) => {
                    tracing::trace!(
                        queued_us = stamp.queued_ns / 1000,
                        "frame dropped to catch up"
                    );
                    continue;
                }
                Verdict::Publish(stamp) => stamp,
            };
            self.retrieve_live(dst)?;
            return Ok(Some(stamp));
        }
    }

    /// The presentation time of the frame just grabbed, in ns of the stream's clock; the read
    /// time when the backend gives none (a warning says so once).
    fn presentation_ns(&mut self, read_ns: u64) -> Result<i64, SourceError> {
        let pts_ms = self
            .capture
            .get(videoio::CAP_PROP_POS_MSEC)
            .map_err(|source| SourceError::OpenCv {
                uri: self.uri.clone(),
                source,
            })?;
        let usable = pts_ms.is_finite()
            && pts_ms.abs() < 1e13
            && !(pts_ms <= 0.0 && self.last_pts_ms.is_some_and(|l| l <= 0.0));
        if !self.no_pts && !usable && self.last_pts_ms.is_some() {
            tracing::warn!(
                uri = self.uri,
                "the source gives no presentation times: frames are stamped when read, and the time they queued before is not seen"
            );
            self.no_pts = true;
        }
        self.last_pts_ms = Some(pts_ms);
        Ok(if self.no_pts || !usable {
            read_ns as i64
        } else {
            (pts_ms * 1e6).round() as i64
        })
    }

    /// Converts the grabbed frame into `dst`, rescaled when the source's size is not the
    /// published one (set at the start, or changed by the source since: counted).
    fn retrieve_live(&mut self, dst: &mut Mat) -> Result<(), SourceError> {
        let uri = self.uri.clone();
        let cv = |source| SourceError::OpenCv {
            uri: uri.clone(),
            source,
        };
        let (rows, cols, into_sample) = (dst.rows(), dst.cols(), dst.data_mut());
        if !self.scaled() {
            if !self.capture.retrieve(dst, 0).map_err(cv)? {
                return Err(SourceError::NoFrame { uri });
            }
            if dst.data() == into_sample.cast_const() && dst.typ() == opencv::core::CV_8UC3 {
                return Ok(());
            }
            // OpenCV gave the frame a buffer of its own: the source changed its size or
            // format. The frame goes to the scratch frame, and `dst` is the sample again.
            // SAFETY: `into_sample` is the sample `dst` was a header over, `rows` x `cols`
            // BGR bytes that stay loaned to this call's caller until it returns.
            let sample = unsafe {
                Mat::new_rows_cols_with_data_unsafe(
                    rows,
                    cols,
                    opencv::core::CV_8UC3,
                    into_sample.cast::<std::ffi::c_void>(),
                    cols as usize * 3,
                )
            }
            .map_err(cv)?;
            self.scratch = std::mem::replace(dst, sample);
        } else if !self.capture.retrieve(&mut self.scratch, 0).map_err(cv)? {
            return Err(SourceError::NoFrame { uri });
        }
        let size = self.scratch.size().map_err(cv)?;
        if size != self.native || self.scratch.typ() != opencv::core::CV_8UC3 {
            self.changed_format(size)?;
        }
        let size = Size::new(self.width as i32, self.height as i32);
        imgproc::resize(&self.scratch, dst, size, 0.0, 0.0, imgproc::INTER_AREA).map_err(cv)?;
        if dst.data() != into_sample.cast_const() {
            return Err(SourceError::SizeChanged {
                uri: self.uri.clone(),
                sequence: self.position,
                width: self.width as i32,
                height: self.height as i32,
                got_width: dst.cols(),
                got_height: dst.rows(),
            });
        }
        Ok(())
    }

    fn changed_format(&mut self, size: Size) -> Result<(), SourceError> {
        let cv = |source| SourceError::OpenCv {
            uri: self.uri.clone(),
            source,
        };
        if self.scratch.typ() != opencv::core::CV_8UC3 {
            let mut bgr = Mat::default();
            match self.scratch.channels() {
                1 => imgproc::cvt_color_def(&self.scratch, &mut bgr, imgproc::COLOR_GRAY2BGR),
                4 => imgproc::cvt_color_def(&self.scratch, &mut bgr, imgproc::COLOR_BGRA2BGR),
                _ => {
                    return Err(SourceError::NoSize {
                        uri: self.uri.clone(),
                        width: size.width as f64,
                        height: size.height as f64,
                    });
                }
            }
            .map_err(cv)?;
            self.scratch = bgr;
        }
        if size != self.native {
            tracing::warn!(
                uri = self.uri,
                from = format!("{}x{}", self.native.width, self.native.height),
                to = format!("{}x{}", size.width, size.height),
                published = format!("{}x{}", self.width, self.height),
                "the source changed its frame size: rescaled to the published size"
            );
            self.native = size;
            self.format_changes += 1;
        }
        Ok(())
    }

    /// A stream without a connection, where a new sender can take over the address.
    fn connectionless(&self) -> bool {
        !self.gst && (self.uri.starts_with("udp://") || self.uri.starts_with("rtp://"))
    }

    fn scaled(&self) -> bool {
        self.native.width as u32 != self.width || self.native.height as u32 != self.height
    }

    fn produce(&mut self, sequence: u64, dst: &mut Mat) -> Result<bool, SourceError> {
        let into_sample = dst.data();
        if std::mem::take(&mut self.pending_first) {
            // Decoded while opening; this one copy (or scaling) into the sample is its only one.
            self.write_scratch(sequence, dst)?;
        } else if self.scaled() {
            if !self.read_next(true, dst)? {
                return Ok(false);
            }
            self.write_scratch(sequence, dst)?;
        } else if !self.read_next(false, dst)? {
            return Ok(false);
        }
        // OpenCV reallocates an output of the wrong size: the frame would then not be in the
        // sample. That happens when a stream changes its frame size.
        if dst.data() != into_sample
            || dst.cols() != self.width as i32
            || dst.rows() != self.height as i32
        {
            return Err(SourceError::SizeChanged {
                uri: self.uri.clone(),
                sequence,
                width: self.width as i32,
                height: self.height as i32,
                got_width: dst.cols(),
                got_height: dst.rows(),
            });
        }
        Ok(true)
    }

    /// Puts the scratch frame into `dst`, scaling it when sizes differ.
    fn write_scratch(&mut self, sequence: u64, dst: &mut Mat) -> Result<(), SourceError> {
        let cv = |source| SourceError::OpenCv {
            uri: self.uri.clone(),
            source,
        };
        let size = self.scratch.size().map_err(cv)?;
        if size != self.native {
            return Err(SourceError::SizeChanged {
                uri: self.uri.clone(),
                sequence,
                width: self.native.width,
                height: self.native.height,
                got_width: size.width,
                got_height: size.height,
            });
        }
        if self.scaled() {
            let size = Size::new(self.width as i32, self.height as i32);
            imgproc::resize(&self.scratch, dst, size, 0.0, 0.0, imgproc::INTER_AREA).map_err(cv)
        } else {
            self.scratch.copy_to(dst).map_err(cv)
        }
    }
}
