//! Frame sources: the simulator, or a video file or stream decoded by OpenCV's FFmpeg backend.

use std::path::PathBuf;

use opencv::core::{Mat, MatTraitConst, Size};
use opencv::imgproc;
use opencv::prelude::{VideoCaptureTrait, VideoCaptureTraitConst};
use opencv::videoio::{self, VideoCapture};
use pitchcam_runtime::config::{SourceConfig, SourceKind};
use pitchcam_sim::{SimConfig, SimError, SimFeed};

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
    #[error("simulator: {0}")]
    Sim(#[from] SimError),
    #[error("OpenCV error on {uri}: {source}")]
    OpenCv { uri: String, source: opencv::Error },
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
    /// Decoded frames land here first only when they must be scaled.
    scratch: Mat,
    /// A frame decoded while opening, to prove the file decodes; published first.
    pending_first: bool,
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
                Ok(Self::Video(Box::new(Video::open(
                    &path.to_string_lossy(),
                    config,
                )?)))
            }
            SourceKind::Url(url) => Ok(Self::Video(Box::new(Video::open(&url, config)?))),
        }
    }

    pub fn is_simulated(&self) -> bool {
        matches!(self, Self::Sim { .. })
    }

    pub fn width(&self) -> u32 {
        match self {
            Self::Sim { width, .. } => *width,
            Self::Video(v) => v.width,
        }
    }

    pub fn height(&self) -> u32 {
        match self {
            Self::Sim { height, .. } => *height,
            Self::Video(v) => v.height,
        }
    }

    pub fn fps(&self) -> f64 {
        match self {
            Self::Sim { fps, .. } => *fps,
            Self::Video(v) => v.fps,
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
        }
    }
}

impl Video {
    fn open(uri: &str, config: &SourceConfig) -> Result<Self, SourceError> {
        let cv = |source| SourceError::OpenCv {
            uri: uri.to_owned(),
            source,
        };
        let mut capture = VideoCapture::from_file(uri, videoio::CAP_FFMPEG).map_err(cv)?;
        if !capture.is_opened().map_err(cv)? {
            return Err(SourceError::CannotOpen {
                uri: uri.to_owned(),
            });
        }
        // Decode one frame now: a corrupt file should fail at start, with its name, not later.
        let mut scratch = Mat::default();
        if !capture.read(&mut scratch).map_err(cv)? || scratch.empty() {
            return Err(SourceError::NoFrame {
                uri: uri.to_owned(),
            });
        }
        let native = scratch.size().map_err(cv)?;
        if native.width <= 0 || native.height <= 0 || scratch.typ() != opencv::core::CV_8UC3 {
            return Err(SourceError::NoSize {
                uri: uri.to_owned(),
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
            uri: uri.to_owned(),
            capture,
            native,
            width,
            height,
            fps,
            loop_video: config.loop_video,
            scratch,
            pending_first: true,
        })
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
            if !read_next(
                &mut self.capture,
                &self.uri,
                self.loop_video,
                &mut self.scratch,
            )? {
                return Ok(false);
            }
            self.write_scratch(sequence, dst)?;
        } else if !read_next(&mut self.capture, &self.uri, self.loop_video, dst)? {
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

/// Reads the next frame into `into`, starting the video again when it ended and loops.
fn read_next(
    capture: &mut VideoCapture,
    uri: &str,
    loop_video: bool,
    into: &mut Mat,
) -> Result<bool, SourceError> {
    let cv = |source| SourceError::OpenCv {
        uri: uri.to_owned(),
        source,
    };
    if capture.read(into).map_err(cv)? {
        return Ok(true);
    }
    if !loop_video {
        return Ok(false);
    }
    tracing::debug!(uri, "looping to the start");
    capture.set(videoio::CAP_PROP_POS_FRAMES, 0.0).map_err(cv)?;
    capture.read(into).map_err(cv)
}
