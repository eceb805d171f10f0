//! `[source]`: where the grabber's frames come from, and who sets their pace.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::ConfigError;
use super::check::{check_count, check_range, invalid};

/// Who sets the pace of the frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pace {
    /// The source: a live stream or capture is read as fast as it delivers (the read blocks
    /// until its next frame), and each frame's capture time is its presentation time on the
    /// source's own clock. The default for streams and GStreamer pipelines.
    Source,
    /// The grabber's own timer, one frame per frame interval (the video's rate, or `fps`):
    /// for files and the simulator, which have no pace of their own. The default for them.
    #[serde(alias = "realtime")]
    Timer,
    /// Nobody: frames as fast as they can be made (benchmarks); slow workers skip frames.
    #[serde(alias = "fast")]
    Unpaced,
}

impl Pace {
    /// The configuration's name of the mode.
    pub fn name(self) -> &'static str {
        match self {
            Pace::Source => "source",
            Pace::Timer => "timer",
            Pace::Unpaced => "unpaced",
        }
    }
}

/// The pixel format the grabber publishes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FramePixels {
    /// BGR, converted from what the source gives once, where it arrives.
    #[default]
    Bgr,
    /// The source's own format, as it lies (a `raw:` NV12 or UYVY file; a y4m's 4:2:0 is laid
    /// out as NV12 once at load; a file decoded directly, 4:2:0, as NV12): no whole-frame
    /// conversion on the frame path; readers that want BGR convert.
    Source,
}

/// What decodes a video file.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Decoder {
    /// OpenCV's FFmpeg backend, which converts each picture into a buffer of its own and
    /// copies that into the frame.
    #[default]
    Opencv,
    /// FFmpeg driven by the grabber, each picture converted (and scaled) by swscale straight
    /// into the loaned sample: no copy beside the conversion. Files only.
    Direct,
}

/// The grabber's source of frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceConfig {
    /// `sim` (the built-in simulator), `file:PATH`, or any URL OpenCV's FFmpeg backend opens
    /// (`rtsp://...`, `udp://...`, a path to an mp4/mkv/ts file).
    pub uri: String,
    /// Frame size. Required for `sim`; for video, frames are scaled to it when set, and keep
    /// the video's own size when not.
    pub width: Option<u32>,
    pub height: Option<u32>,
    /// Frames per second. Required for `sim`; for a file, overrides the video's own rate;
    /// for a live source, only the rate it is announced at (its own times set the pace).
    pub fps: Option<f64>,
    /// `source`, `timer` or `unpaced` ([`Pace`]); when unset, `source` for a live source and
    /// `timer` for a file or the simulator.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pace: Option<Pace>,
    /// Start a video again from the beginning when it ends.
    #[serde(default, rename = "loop")]
    pub loop_video: bool,
    /// Stop after this many frames (unlimited when not set).
    pub frames: Option<u64>,
    /// Seed of the simulator's random processes.
    #[serde(default)]
    pub seed: u64,
    /// Simulator: one of [`SIM_FEEDS`]: `main` (the main camera, no cuts), `broadcast` (the
    /// director's cut), `master` (one fixed wide camera that sees the whole pitch), or
    /// `tight`, `behind-goal`, `crowd` (that broadcast camera alone, as its operator films).
    #[serde(default = "default_feed")]
    pub feed: String,
    /// Simulator: the main camera's operator: `classic` (40 m back, 15 m up, framing wide:
    /// 14-42 deg) or `broadcast` (calibrated to a real match's main camera: 67 m back, 16 m
    /// up, 12-19.5 deg).
    #[serde(default = "default_cameraman")]
    pub cameraman: String,
    /// Simulator: `synthetic` (a seeded game) or `hawkeye:PATH` (replay a Hawk-Eye
    /// `.centroids` file and its `.ball` companion).
    #[serde(default = "default_match", rename = "match")]
    pub match_spec: String,
    /// OpenCV worker threads in the grabber (0: OpenCV decides).
    #[serde(default = "one")]
    pub opencv_threads: i32,
    /// Simulator: how the pitch and the light look (`[source.look]`).
    #[serde(default)]
    pub look: LookConfig,
    /// A stream that sends no frame within this many seconds of being opened fails, naming
    /// its URL and this timeout (also the longest wait for one frame of a running stream).
    #[serde(default = "default_open_timeout")]
    pub open_timeout_secs: f64,
    /// A live stream (a URL) that stalls or breaks off mid-run is opened again up to this many
    /// times in a row, each attempt logged and counted; 0 gives up at once.
    #[serde(default = "default_reopen_attempts")]
    pub reopen_attempts: u32,
    /// The wait before the first reopen; it doubles with each attempt in a row.
    #[serde(default = "default_reopen_backoff")]
    pub reopen_backoff_secs: f64,
    /// Processes beyond the pipeline's own that subscribe to its frames (a tool or a test
    /// attached to `pitchcam/<camera>/frames`), 0 to 8: each costs two frames of shared
    /// memory.
    #[serde(default)]
    pub extra_frame_readers: u32,
    /// `bgr` (the default) or `source` ([`FramePixels`]: a `raw:` source's NV12 or UYVY
    /// published as it lies, or a directly decoded file's 4:2:0 as NV12).
    #[serde(default)]
    pub pixel_format: FramePixels,
    /// A file's decoder: `opencv` (the default) or `direct` ([`Decoder`]).
    #[serde(default)]
    pub decoder: Decoder,
    /// A source paced by the grabber's timer delivers its frames on CLOCK_MONOTONIC's grid
    /// of the frame interval, this many microseconds after each of its instants (below the
    /// interval): pipelines of one rate and phase deliver together, as genlocked cameras
    /// do, and different phases spread them. Unset: the frames start when the source opens.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_phase_us: Option<u64>,
}

fn default_open_timeout() -> f64 {
    5.0
}

fn default_reopen_attempts() -> u32 {
    3
}

fn default_reopen_backoff() -> f64 {
    0.5
}

/// How the simulated pitch and its lighting look, as an operator describes them. The
/// defaults are the simulator's standard grass, BGR (40, 130, 50).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LookConfig {
    /// Grass hue, degrees on a 0..=360 scale.
    pub grass_hue_deg: f64,
    /// Grass saturation and value, 0..=1.
    pub grass_saturation: f64,
    pub grass_value: f64,
    /// Contrast of the mowing stripes, 0..=1.
    pub stripes: f64,
    /// Overall lighting, a multiplier of every pixel, 0.3..=1.5.
    pub light: f64,
    /// Change of the lighting from the start of the clip to its end, -0.9..=2 (-0.3: ends
    /// 30 % darker). In a pipeline the clip is `source.frames` long.
    pub light_drift: f64,
}

impl Default for LookConfig {
    fn default() -> Self {
        Self {
            grass_hue_deg: 113.333_333,
            grass_saturation: 0.692_308,
            grass_value: 0.509_804,
            stripes: 0.12,
            light: 1.0,
            light_drift: 0.0,
        }
    }
}

impl LookConfig {
    /// Checks every value; `source.look.` names them in errors.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range("source.look.grass_hue_deg", self.grass_hue_deg, 0.0..=360.0)?;
        check_range(
            "source.look.grass_saturation",
            self.grass_saturation,
            0.0..=1.0,
        )?;
        check_range("source.look.grass_value", self.grass_value, 0.0..=1.0)?;
        check_range("source.look.stripes", self.stripes, 0.0..=1.0)?;
        check_range("source.look.light", self.light, 0.3..=1.5)?;
        check_range("source.look.light_drift", self.light_drift, -0.9..=2.0)?;
        Ok(())
    }
}

/// The simulator's feeds by name (`source.feed`).
pub const SIM_FEEDS: [&str; 6] = [
    "main",
    "broadcast",
    "master",
    "tight",
    "behind-goal",
    "crowd",
];

fn default_feed() -> String {
    "main".into()
}
fn default_cameraman() -> String {
    "classic".into()
}
fn default_match() -> String {
    "synthetic".into()
}
fn one() -> i32 {
    1
}

/// What the source URI names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceKind {
    Sim,
    /// A local video file.
    File(PathBuf),
    /// A URL handed to OpenCV's FFmpeg backend as it is.
    Url(String),
    /// A GStreamer pipeline (`gst:PIPELINE`, or `v4l2:/dev/videoN` for `v4l2src`), opened
    /// through OpenCV's GStreamer backend; the grabber ends it with a BGR appsink.
    Gst(String),
    /// Raw frames (`raw:PATH`: `.y4m`, `.uyvy`, `.nv12` or `.bgr`) loaded into memory once
    /// and delivered at the frame rate, as a capture card would.
    Raw(PathBuf),
}

impl SourceConfig {
    /// Who sets the pace: as configured, else the source if it is live, else the timer.
    pub fn pace(&self) -> Pace {
        self.pace.unwrap_or(match self.kind() {
            Ok(SourceKind::Url(_) | SourceKind::Gst(_)) => Pace::Source,
            _ => Pace::Timer,
        })
    }

    /// Whether the source is live: it delivers frames at its own pace (a stream, a capture
    /// card, a GStreamer pipeline), rather than whenever it is asked (a file, the simulator).
    pub fn is_live(&self) -> bool {
        matches!(self.kind(), Ok(SourceKind::Url(_) | SourceKind::Gst(_)))
    }

    pub fn kind(&self) -> Result<SourceKind, ConfigError> {
        let uri = self.uri.trim();
        if uri == "sim" {
            Ok(SourceKind::Sim)
        } else if let Some(path) = uri.strip_prefix("file:") {
            Ok(SourceKind::File(PathBuf::from(path)))
        } else if let Some(path) = uri.strip_prefix("raw:") {
            if path.trim().is_empty() {
                return Err(ConfigError::Invalid {
                    key: "source.uri",
                    value: format!("{uri:?}"),
                    reason: "raw: needs a file of raw frames, e.g. \"raw:match.y4m\"".into(),
                });
            }
            Ok(SourceKind::Raw(PathBuf::from(path)))
        } else if let Some(pipeline) = uri.strip_prefix("gst:") {
            if pipeline.trim().is_empty() {
                return Err(ConfigError::Invalid {
                    key: "source.uri",
                    value: format!("{uri:?}"),
                    reason:
                        "gst: needs a GStreamer pipeline, e.g. \"gst:videotestsrc ! videoconvert\""
                            .into(),
                });
            }
            Ok(SourceKind::Gst(pipeline.trim().to_owned()))
        } else if let Some(device) = uri.strip_prefix("v4l2:") {
            if !device.starts_with("/dev/") || device.contains(char::is_whitespace) {
                return Err(ConfigError::Invalid {
                    key: "source.uri",
                    value: format!("{uri:?}"),
                    reason: "v4l2: needs a device path, e.g. \"v4l2:/dev/video0\"".into(),
                });
            }
            Ok(SourceKind::Gst(format!("v4l2src device={device}")))
        } else if let Some((scheme, _)) = uri.split_once("://")
            && [
                "rtsp", "rtsps", "rtmp", "udp", "tcp", "http", "https", "srt", "rtp",
            ]
            .contains(&scheme)
        {
            Ok(SourceKind::Url(uri.to_owned()))
        } else {
            Err(ConfigError::Invalid {
                key: "source.uri",
                value: format!("{uri:?}"),
                reason: "unknown source: expected \"sim\", \"file:PATH\", \"raw:PATH\", \"gst:PIPELINE\", \"v4l2:/dev/videoN\" or a stream URL (rtsp://, udp://, http://, srt://...)".into(),
            })
        }
    }

    /// Checks the section's values (`source.*`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let kind = self.kind()?;
        match (self.width, self.height) {
            (Some(w), Some(h)) => {
                if !(16..=8192).contains(&w) || w % 2 != 0 {
                    return Err(invalid(
                        "source.width",
                        w,
                        "must be even and within 16..=8192",
                    ));
                }
                if !(16..=8192).contains(&h) || h % 2 != 0 {
                    return Err(invalid(
                        "source.height",
                        h,
                        "must be even and within 16..=8192",
                    ));
                }
            }
            (None, None) if kind != SourceKind::Sim => {}
            (None, None) => {
                return Err(invalid(
                    "source.width",
                    "(unset)",
                    "the sim source needs width and height",
                ));
            }
            _ => {
                return Err(invalid(
                    "source.width",
                    "(one of width, height)",
                    "set both width and height, or neither",
                ));
            }
        }
        match self.fps {
            Some(fps) if !(fps.is_finite() && fps > 0.0 && fps <= 1000.0) => {
                return Err(invalid("source.fps", fps, "must be within (0, 1000]"));
            }
            None if kind == SourceKind::Sim => {
                return Err(invalid(
                    "source.fps",
                    "(unset)",
                    "the sim source needs a frame rate",
                ));
            }
            _ => {}
        }
        if !["classic", "broadcast"].contains(&self.cameraman.as_str()) {
            return Err(invalid(
                "source.cameraman",
                format!("{:?}", self.cameraman),
                "expected \"classic\" or \"broadcast\"",
            ));
        }
        if !SIM_FEEDS.contains(&self.feed.as_str()) {
            return Err(invalid(
                "source.feed",
                format!("{:?}", self.feed),
                "expected \"main\", \"broadcast\", \"master\", \"tight\", \"behind-goal\" or \"crowd\"",
            ));
        }
        if self.match_spec != "synthetic" && !self.match_spec.starts_with("hawkeye:") {
            return Err(invalid(
                "source.match",
                format!("{:?}", self.match_spec),
                "expected \"synthetic\" or \"hawkeye:PATH\"",
            ));
        }
        self.look.validate()?;
        check_count(
            "source.extra_frame_readers",
            self.extra_frame_readers,
            0..=8,
        )?;
        let own_pixels = match kind {
            SourceKind::Raw(_) => true,
            SourceKind::File(_) => self.decoder == Decoder::Direct,
            _ => false,
        };
        if self.pixel_format == FramePixels::Source && !own_pixels {
            return Err(invalid(
                "source.pixel_format",
                "\"source\"",
                "only a raw: source, or a file decoded with decoder = \"direct\", publishes its own pixel format (other files, streams, GStreamer and the simulator decode to BGR): use \"bgr\"",
            ));
        }
        if self.decoder == Decoder::Direct && !matches!(kind, SourceKind::File(_)) {
            return Err(invalid(
                "source.decoder",
                "\"direct\"",
                "only a file (file:PATH) is decoded directly; streams and GStreamer pipelines go through OpenCV's backends, raw: and the simulator are not decoded: use \"opencv\"",
            ));
        }
        if self.pace == Some(Pace::Source) && !self.is_live() {
            return Err(invalid(
                "source.pace",
                "\"source\"",
                "only a live source (a stream URL, gst: or v4l2:) has a pace of its own: use \"timer\" or \"unpaced\" for a file or the simulator",
            ));
        }
        check_range(
            "source.open_timeout_secs",
            self.open_timeout_secs,
            0.1..=600.0,
        )?;
        check_range(
            "source.reopen_backoff_secs",
            self.reopen_backoff_secs,
            0.01..=60.0,
        )?;
        check_count("source.reopen_attempts", self.reopen_attempts, 0..=100)?;
        if self.frames == Some(0) {
            return Err(invalid(
                "source.frames",
                0,
                "must be positive (leave it out for no limit)",
            ));
        }
        if let Some(phase) = self.frame_phase_us {
            let pace = self.pace();
            if pace != Pace::Timer {
                return Err(invalid(
                    "source.frame_phase_us",
                    phase,
                    &format!(
                        "only a source paced by the grabber's timer (pace = \"timer\") has a phase; this one's pace is \"{}\"",
                        pace.name()
                    ),
                ));
            }
            if let Some(fps) = self.fps {
                frame_phase(phase, fps)?;
            }
        }
        Ok(())
    }
}

/// The frame phase `phase_us` as a duration, checked against the frame interval of `fps`
/// (the grabber checks it again with the rate a file gives): the phase must be below it.
pub fn frame_phase(phase_us: u64, fps: f64) -> Result<std::time::Duration, ConfigError> {
    let interval_us = 1e6 / fps;
    if (phase_us as f64) >= interval_us {
        return Err(invalid(
            "source.frame_phase_us",
            phase_us,
            &format!("must be below the frame interval ({interval_us:.0} us at {fps} fps)"),
        ));
    }
    Ok(std::time::Duration::from_micros(phase_us))
}
