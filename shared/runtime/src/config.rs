//! The typed pipeline configuration: one TOML file configures every process of a pipeline,
//! each reading its own section. Unknown keys and wrong types are errors that name the key.

use std::path::{Path, PathBuf};

use pitchcam_messages::CameraId;
use serde::{Deserialize, Serialize};

/// Why a configuration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("config file {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("config value {key} = {value}: {reason}")]
    Invalid {
        key: &'static str,
        value: String,
        reason: String,
    },
}

/// A whole pipeline: one camera's grabber, vision, control and camera processes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    /// The camera id; every service of the pipeline is named `pitchcam/<camera>/...`.
    #[serde(default = "default_camera")]
    pub camera: String,
    /// A frame whose command arrives later than this after capture is over budget.
    #[serde(default = "default_budget_us")]
    pub budget_us: u64,
    pub source: SourceConfig,
    #[serde(default)]
    pub vision: VisionConfig,
    #[serde(default)]
    pub control: ControlConfig,
    #[serde(default)]
    pub camera_head: CameraHeadConfig,
    #[serde(default)]
    pub tracking: TrackingConfig,
    #[serde(default)]
    pub metrics: MetricsConfig,
    #[serde(default)]
    pub monitor: MonitorConfig,
    #[serde(default)]
    pub supervisor: SupervisorConfig,
}

/// The monitor (`pitchcam-monitor`): the pipeline's view drawn over its frames. It runs
/// when `listen` or `record` is set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MonitorConfig {
    /// Serve the drawing here (IP:PORT): an HTML page at `/`, MJPEG at `/stream.mjpg`, the
    /// latest drawing at `/frame.jpg`.
    pub listen: Option<String>,
    /// Write the drawing to this video file (MPEG-4), at `fps`.
    pub record: Option<PathBuf>,
    /// Drawings a second; the frames between are not drawn (counted as skipped).
    pub fps: f64,
    /// JPEG quality of the served drawing, 1-100.
    pub jpeg_quality: u32,
}

impl Default for MonitorConfig {
    fn default() -> Self {
        Self {
            listen: None,
            record: None,
            fps: 10.0,
            jpeg_quality: 80,
        }
    }
}

impl MonitorConfig {
    /// Whether the monitor runs.
    pub fn enabled(&self) -> bool {
        self.listen.is_some() || self.record.is_some()
    }

    fn validate(&self) -> Result<(), ConfigError> {
        if let Some(a) = &self.listen
            && a.parse::<std::net::SocketAddr>().is_err()
        {
            return Err(ConfigError::Invalid {
                key: "monitor.listen",
                value: format!("{a:?}"),
                reason: "expected IP:PORT, e.g. \"127.0.0.1:8090\"".into(),
            });
        }
        check_range("monitor.fps", self.fps, 0.1..=60.0)?;
        check_count("monitor.jpeg_quality", self.jpeg_quality, 1..=100)?;
        Ok(())
    }
}

/// Prometheus metrics of `pitchcam run`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetricsConfig {
    /// Serve `/metrics` here (HOST:PORT, e.g. "127.0.0.1:9464"); off when unset.
    pub listen: Option<String>,
    /// After the run, go on serving its last figures this long (seconds), so that a
    /// scraper sees the end; 0 stops at once.
    pub linger_secs: f64,
}

impl MetricsConfig {
    /// The address to serve on, when metrics are on.
    pub fn addr(&self) -> Result<Option<std::net::SocketAddr>, ConfigError> {
        self.listen
            .as_deref()
            .map(|a| {
                a.parse().map_err(|_| ConfigError::Invalid {
                    key: "metrics.listen",
                    value: format!("{a:?}"),
                    reason: "expected IP:PORT, e.g. \"127.0.0.1:9464\"".into(),
                })
            })
            .transpose()
    }
}

fn default_camera() -> String {
    "main".into()
}
fn default_budget_us() -> u64 {
    10_000
}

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
    /// Simulator: `main` (the main camera, no cuts) or `broadcast` (the director's cut).
    #[serde(default = "default_feed")]
    pub feed: String,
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

/// The one check of a numeric value: finite and within `range` (NaN and infinities are
/// refused by name, never passed on to a `clamp` or a `Duration` that would panic).
pub fn check_range(
    key: &'static str,
    value: f64,
    range: std::ops::RangeInclusive<f64>,
) -> Result<f64, ConfigError> {
    if value.is_finite() && range.contains(&value) {
        Ok(value)
    } else {
        Err(ConfigError::Invalid {
            key,
            value: value.to_string(),
            reason: format!(
                "must be a finite number within {}..={}",
                range.start(),
                range.end()
            ),
        })
    }
}

/// [`check_range`] for a count or a duration in whole units, of any integer type.
pub fn check_count<T: PartialOrd + std::fmt::Display + Copy>(
    key: &'static str,
    value: T,
    range: std::ops::RangeInclusive<T>,
) -> Result<T, ConfigError> {
    if range.contains(&value) {
        Ok(value)
    } else {
        Err(ConfigError::Invalid {
            key,
            value: value.to_string(),
            reason: format!("must be within {}..={}", range.start(), range.end()),
        })
    }
}

fn default_feed() -> String {
    "main".into()
}
fn default_match() -> String {
    "synthetic".into()
}
fn one() -> i32 {
    1
}

/// Vision: the pitch model, players, skin, camera motion and shots. The pitch colour is
/// learnt from the picture, not configured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisionConfig {
    /// Frames are analysed at this width (height keeps the aspect ratio), decimated in place;
    /// everything is reported in full-resolution pixels.
    pub work_width: u32,
    /// Most points KLT tracks at once.
    pub max_points: u32,
    /// Below this many tracked points, the whole image is seeded at once.
    pub min_points: u32,
    /// New points are sought in one of this many horizontal bands per frame, in turn.
    pub seed_bands: u32,
    /// Fewer tracked points than this make the flow estimate invalid.
    pub min_flow_points: u32,
    /// Regions shorter than this (working pixels) are never players.
    pub min_player_height_px: f64,
    /// Weight of each frame's pitch histogram in the recursively updated model, 0..1.
    pub pitch_update_rate: f64,
    /// A colour-histogram (Bhattacharyya) distance between consecutive frames above this is a
    /// cut, 0..1.
    pub cut_histogram_distance: f64,
    /// A change of the visible pitch fraction above this between consecutive frames, with a
    /// colour change, is a cut, 0..1.
    pub cut_pitch_jump: f64,
    /// A skin fraction above this makes a close-up, 0..1.
    pub close_up_skin_fraction: f64,
    pub opencv_threads: i32,
}

impl Default for VisionConfig {
    fn default() -> Self {
        Self {
            work_width: 640,
            max_points: 150,
            min_points: 60,
            seed_bands: 6,
            min_flow_points: 8,
            min_player_height_px: 6.0,
            pitch_update_rate: 0.03,
            cut_histogram_distance: 0.3,
            cut_pitch_jump: 0.15,
            close_up_skin_fraction: 0.012,
            opencv_threads: 1,
        }
    }
}

/// Which inverse model control uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InverseModelKind {
    /// The hand-written pinhole model with a fixed demonstrator field of view.
    Hand,
    /// The learnt K-nearest-neighbour model of `model_path`.
    Knn,
    /// The learnt radial-basis-function model of `model_path`.
    Rbf,
}

/// How control imitates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ImitationMode {
    /// The paper's method: the demonstrator's motion through the inverse model, nothing else.
    Flow,
    /// Flow, plus the robot's view registered to the demonstrator's frame of the same capture
    /// time as an absolute reference that error cannot accumulate against.
    Anchored,
}

/// Control: the inverse model that turns image motion into PTZ commands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// `hand`, `knn` or `rbf`.
    pub inverse_model: InverseModelKind,
    /// The learnt model file (`pitchcam learn --model PATH`), for `knn` and `rbf`.
    pub model_path: Option<PathBuf>,
    /// When the learnt model file does not exist: `hand` falls back to the hand-written model
    /// (with a warning), `none` is an error. A file that exists but cannot be read, is
    /// corrupt or of another version is always an error.
    pub fallback: Fallback,
    /// `flow` or `anchored` (which needs `camera_head.render_view`).
    pub mode: ImitationMode,
    /// Horizontal field of view of the camera whose motion is imitated (the demonstrator),
    /// for the hand-written model only: the learnt models use the robot's own zoom state.
    pub demonstrator_fov_deg: f64,
    /// Commands are clamped to these speeds.
    pub max_pan_dps: f64,
    pub max_tilt_dps: f64,
    pub max_fov_dps: f64,
    /// Time constant of a first-order smoothing of the commands, seconds (0: none): the
    /// frame-to-frame noise of measured motion would otherwise shake the head.
    pub command_smoothing_secs: f64,
    /// Anchored mode: correction speed per degree of measured error, per second.
    pub anchor_gain_per_sec: f64,
    /// Anchored mode: time constant smoothing the measured error, seconds.
    pub anchor_smoothing_secs: f64,
    /// Anchored mode: the correction never exceeds this speed, degrees per second.
    pub anchor_max_dps: f64,
}

/// What control does without its learnt model file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fallback {
    Hand,
    None,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            inverse_model: InverseModelKind::Hand,
            model_path: None,
            fallback: Fallback::None,
            mode: ImitationMode::Flow,
            demonstrator_fov_deg: 30.0,
            max_pan_dps: 90.0,
            max_tilt_dps: 45.0,
            max_fov_dps: 20.0,
            command_smoothing_secs: 0.0,
            anchor_gain_per_sec: 2.0,
            anchor_smoothing_secs: 0.2,
            anchor_max_dps: 10.0,
        }
    }
}

/// The camera (controller) process and its PTZ backend.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraHeadConfig {
    /// `sim`: the simulated PTZ head; `visca`: a camera driven over VISCA over IP at
    /// `visca.addr`.
    pub backend: String,
    /// The camera's profile: its VISCA units, speed tables and zoom curve. A built-in name
    /// (`pitchcam-sim`, `ptzoptics-pt20x-ndi`) or a profile file.
    pub profile: String,
    /// Stop the camera when no command has come for this long, seconds. The simulated head's
    /// VISCA endpoint stops itself after this long without a datagram.
    pub watchdog_secs: f64,
    pub visca: ViscaConfig,
    pub max_pan_dps: f64,
    pub max_tilt_dps: f64,
    pub max_fov_dps: f64,
    /// Acceleration limits, degrees per second squared.
    pub max_pan_dps2: f64,
    pub max_tilt_dps2: f64,
    pub pan_range_deg: [f64; 2],
    pub tilt_range_deg: [f64; 2],
    pub fov_range_deg: [f64; 2],
    /// Time constant of the motors' response to a command, seconds.
    pub lag_secs: f64,
    /// Where the head starts.
    pub start_pan_deg: f64,
    pub start_tilt_deg: f64,
    pub start_fov_deg: f64,
    /// Write one CSV line per command received (sequence and latencies) to this file.
    pub latency_csv: Option<PathBuf>,
    /// Log a latency line at INFO this often (0: never).
    pub report_interval_secs: f64,
    /// Render what the simulated head sees, in the simulator's world (the match of
    /// `source.seed` and `source.match`, seen from the main camera's position), and publish it
    /// as frames of camera `view_camera`, one per command.
    pub render_view: bool,
    /// The camera id the robot's view is published under (`pitchcam/<view_camera>/frames`).
    pub view_camera: String,
}

impl Default for CameraHeadConfig {
    fn default() -> Self {
        Self {
            backend: "sim".into(),
            profile: "pitchcam-sim".into(),
            watchdog_secs: 0.25,
            visca: ViscaConfig::default(),
            max_pan_dps: 60.0,
            max_tilt_dps: 30.0,
            max_fov_dps: 20.0,
            max_pan_dps2: 120.0,
            max_tilt_dps2: 60.0,
            pan_range_deg: [-170.0, 170.0],
            tilt_range_deg: [-40.0, 30.0],
            fov_range_deg: [3.0, 60.0],
            lag_secs: 0.05,
            start_pan_deg: 0.0,
            start_tilt_deg: -12.0,
            start_fov_deg: 30.0,
            latency_csv: None,
            report_interval_secs: 5.0,
            render_view: false,
            view_camera: "robot".into(),
        }
    }
}

/// VISCA over IP: the driver's camera, and the simulated head's endpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViscaConfig {
    /// The camera the `visca` backend drives, `HOST:PORT` (port 52381 for most cameras).
    pub addr: Option<String>,
    /// With the `sim` backend: answer VISCA controllers on this `HOST:PORT`.
    pub listen: Option<String>,
    /// The source addresses that may drive the endpoint.
    pub allow: Vec<String>,
    /// How long the driver waits for a reply before it sends again, milliseconds.
    pub reply_timeout_ms: u64,
    /// How many times the driver sends a message again before it gives it up.
    pub retries: u32,
    /// How often the driver reads the camera's position back, milliseconds.
    pub poll_ms: u64,
}

impl Default for ViscaConfig {
    fn default() -> Self {
        Self {
            addr: None,
            listen: None,
            allow: vec!["127.0.0.1".into()],
            reply_timeout_ms: 100,
            retries: 3,
            poll_ms: 100,
        }
    }
}

/// Tracking: a particle filter per player (`pitchcam-tracking`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackingConfig {
    /// Start the tracking worker with the pipeline.
    pub enabled: bool,
    /// Particles per player.
    pub particles: u32,
    /// Noise of the constant-velocity motion per frame in the image: position, pixels, and
    /// velocity, pixels per frame.
    pub position_noise_px: f64,
    pub velocity_noise_px: f64,
    /// The same on the pitch plane (when the ground homography is known): metres, and
    /// metres per frame.
    pub position_noise_m: f64,
    pub velocity_noise_m: f64,
    /// Standard deviation of the position likelihood, in player heights.
    pub position_sigma_heights: f64,
    /// How much the players' colours count (0: not at all).
    pub appearance_power: f64,
    /// Detections in a row a new track needs to be confirmed (and published).
    pub confirm_hits: u32,
    /// Frames without a detection after which a track ends.
    pub max_misses: u32,
    /// On the pitch plane: frames a player may be out of the view and still be found again
    /// under his id when the camera comes back.
    pub max_unseen_frames: u32,
    /// Seed of the filter's random numbers: a seeded run is reproducible.
    pub seed: u64,
}

impl Default for TrackingConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            particles: 200,
            position_noise_px: 1.5,
            velocity_noise_px: 0.4,
            position_noise_m: 0.05,
            velocity_noise_m: 0.02,
            position_sigma_heights: 0.2,
            appearance_power: 3.0,
            confirm_hits: 3,
            max_misses: 12,
            max_unseen_frames: 250,
            seed: 1,
        }
    }
}

impl TrackingConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        check_count("tracking.particles", self.particles, 1..=100_000)?;
        check_count("tracking.confirm_hits", self.confirm_hits, 1..=1000)?;
        check_count("tracking.max_misses", self.max_misses, 0..=10_000)?;
        check_count(
            "tracking.max_unseen_frames",
            self.max_unseen_frames,
            0..=1_000_000,
        )?;
        check_range(
            "tracking.position_noise_m",
            self.position_noise_m,
            0.0..=100.0,
        )?;
        check_range(
            "tracking.velocity_noise_m",
            self.velocity_noise_m,
            0.0..=100.0,
        )?;
        check_range(
            "tracking.position_noise_px",
            self.position_noise_px,
            0.0..=1000.0,
        )?;
        check_range(
            "tracking.velocity_noise_px",
            self.velocity_noise_px,
            0.0..=1000.0,
        )?;
        check_range(
            "tracking.position_sigma_heights",
            self.position_sigma_heights,
            0.01..=100.0,
        )?;
        check_range(
            "tracking.appearance_power",
            self.appearance_power,
            0.0..=100.0,
        )?;
        Ok(())
    }
}

/// How `pitchcam run` supervises its processes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// How long a process may take to announce it is ready.
    pub ready_timeout_ms: u64,
    /// After the source ends, how long the workers may take to finish the frames in flight.
    pub drain_timeout_ms: u64,
    /// After SIGTERM, how long a process may take to exit before it is killed.
    pub stop_timeout_ms: u64,
    /// Start a process again when it exits before the end of the stream, at most this many
    /// times per process within `restart_window_secs`; one more and it has failed for good.
    pub max_restarts: u32,
    /// The window the restart limit counts in: a match-long run survives sporadic crashes,
    /// a process that keeps crashing is given up.
    pub restart_window_secs: f64,
    /// The longest a stage may stall (paused, descheduled, slow) before its input buffer of
    /// features, commands, poses or tracks overflows: each buffer holds this long of the
    /// source's frames (at least 64 messages). What overflows is counted as `overflowed`.
    pub longest_stall_secs: f64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            ready_timeout_ms: 15_000,
            drain_timeout_ms: 5_000,
            stop_timeout_ms: 3_000,
            max_restarts: 3,
            restart_window_secs: 60.0,
            longest_stall_secs: 2.0,
        }
    }
}

impl SupervisorConfig {
    /// Every timeout at least 1 ms (0 would fail every start) and at most 10 minutes (a
    /// deadline `now + timeout` never overflows), and a bounded restart limit.
    fn validate(&self) -> Result<(), ConfigError> {
        for (key, value) in [
            ("supervisor.ready_timeout_ms", self.ready_timeout_ms),
            ("supervisor.drain_timeout_ms", self.drain_timeout_ms),
            ("supervisor.stop_timeout_ms", self.stop_timeout_ms),
        ] {
            check_count(key, value, 1..=600_000)?;
        }
        // A soak asks for as many as 100000 in its window.
        check_count("supervisor.max_restarts", self.max_restarts, 0..=1_000_000)?;
        check_range(
            "supervisor.longest_stall_secs",
            self.longest_stall_secs,
            0.1..=60.0,
        )?;
        Ok(())
    }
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
                reason: "unknown source: expected \"sim\", \"file:PATH\", \"gst:PIPELINE\", \"v4l2:/dev/videoN\" or a stream URL (rtsp://, udp://, http://, srt://...)".into(),
            })
        }
    }
}

impl PipelineConfig {
    /// Reads and checks a configuration file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and checks configuration text; `path` only names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        config.validate()?;
        Ok(config)
    }

    pub fn to_toml(&self) -> String {
        // Every field is a plain value, table or option: serialisation cannot fail.
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// How many messages a subscriber buffers: `supervisor.longest_stall_secs` of frames at
    /// the source's rate (50 fps, the fastest broadcast rate, when a live source's is not
    /// configured), within the messages crate's bounds.
    pub fn message_buffer(&self) -> usize {
        let fps = self.source.fps.unwrap_or(50.0);
        (fps * self.supervisor.longest_stall_secs).ceil() as usize
    }

    /// How many processes read a camera's frames: vision, the tracking worker and the
    /// monitor when they run, and `source.extra_frame_readers` more (a tool or a test
    /// attached to the frames). The frames service allows that many subscribers, and its
    /// shared memory is sized for them.
    pub fn frame_readers(&self) -> usize {
        1 + usize::from(self.tracking.enabled)
            + usize::from(self.monitor.enabled())
            + self.source.extra_frame_readers as usize
    }

    pub fn camera_id(&self) -> Result<CameraId, ConfigError> {
        CameraId::new(&self.camera).map_err(|e| ConfigError::Invalid {
            key: "camera",
            value: format!("{:?}", self.camera),
            reason: e.to_string(),
        })
    }

    /// Checks values that parse but cannot work.
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn invalid(key: &'static str, value: impl std::fmt::Display, reason: &str) -> ConfigError {
            ConfigError::Invalid {
                key,
                value: value.to_string(),
                reason: reason.into(),
            }
        }
        self.camera_id()?;
        let kind = self.source.kind()?;
        // At most 10 s: every deadline computed from it (in ns) stays far from overflow.
        if !(1..=10_000_000).contains(&self.budget_us) {
            return Err(invalid(
                "budget_us",
                self.budget_us,
                "must be within 1..=10000000 (10 s)",
            ));
        }
        self.supervisor.validate()?;
        match (self.source.width, self.source.height) {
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
        match self.source.fps {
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
        if !["main", "broadcast"].contains(&self.source.feed.as_str()) {
            return Err(invalid(
                "source.feed",
                format!("{:?}", self.source.feed),
                "expected \"main\" or \"broadcast\"",
            ));
        }
        if self.source.match_spec != "synthetic" && !self.source.match_spec.starts_with("hawkeye:")
        {
            return Err(invalid(
                "source.match",
                format!("{:?}", self.source.match_spec),
                "expected \"synthetic\" or \"hawkeye:PATH\"",
            ));
        }
        self.source.look.validate()?;
        check_count(
            "source.extra_frame_readers",
            self.source.extra_frame_readers,
            0..=8,
        )?;
        if self.source.pace == Some(Pace::Source) && !self.source.is_live() {
            return Err(invalid(
                "source.pace",
                "\"source\"",
                "only a live source (a stream URL, gst: or v4l2:) has a pace of its own: use \"timer\" or \"unpaced\" for a file or the simulator",
            ));
        }
        check_range(
            "supervisor.restart_window_secs",
            self.supervisor.restart_window_secs,
            1.0..=86_400.0,
        )?;
        check_range(
            "source.open_timeout_secs",
            self.source.open_timeout_secs,
            0.1..=600.0,
        )?;
        check_range(
            "source.reopen_backoff_secs",
            self.source.reopen_backoff_secs,
            0.01..=60.0,
        )?;
        if self.source.reopen_attempts > 100 {
            return Err(invalid(
                "source.reopen_attempts",
                self.source.reopen_attempts,
                "must be within 0..=100",
            ));
        }
        if self.source.frames == Some(0) {
            return Err(invalid(
                "source.frames",
                0,
                "must be positive (leave it out for no limit)",
            ));
        }
        let v = &self.vision;
        if !(64..=3840).contains(&v.work_width) {
            return Err(invalid(
                "vision.work_width",
                v.work_width,
                "must be within 64..=3840",
            ));
        }
        if v.min_points > v.max_points || v.max_points == 0 {
            return Err(invalid(
                "vision.min_points",
                v.min_points,
                "must be at most vision.max_points, which must be positive",
            ));
        }
        check_count("vision.max_points", v.max_points, 1..=10_000)?;
        check_count(
            "vision.min_flow_points",
            v.min_flow_points,
            1..=v.max_points.max(1),
        )?;
        if v.seed_bands == 0 || v.seed_bands > 64 {
            return Err(invalid(
                "vision.seed_bands",
                v.seed_bands,
                "must be within 1..=64",
            ));
        }
        check_range(
            "vision.min_player_height_px",
            v.min_player_height_px,
            2.0..=500.0,
        )?;
        check_range("vision.pitch_update_rate", v.pitch_update_rate, 0.0..=1.0)?;
        check_range(
            "vision.cut_histogram_distance",
            v.cut_histogram_distance,
            0.01..=1.0,
        )?;
        check_range("vision.cut_pitch_jump", v.cut_pitch_jump, 0.01..=1.0)?;
        check_range(
            "vision.close_up_skin_fraction",
            v.close_up_skin_fraction,
            0.0..=1.0,
        )?;
        if !(0..=64).contains(&v.opencv_threads) {
            return Err(invalid(
                "vision.opencv_threads",
                v.opencv_threads,
                "must be within 0..=64",
            ));
        }
        self.tracking.validate()?;
        self.metrics.addr()?;
        self.monitor.validate()?;
        check_range(
            "metrics.linger_secs",
            self.metrics.linger_secs,
            0.0..=3600.0,
        )?;
        let c = &self.control;
        check_range(
            "control.demonstrator_fov_deg",
            c.demonstrator_fov_deg,
            0.1..=179.0,
        )?;
        check_range("control.max_pan_dps", c.max_pan_dps, 0.01..=1000.0)?;
        check_range("control.max_tilt_dps", c.max_tilt_dps, 0.01..=1000.0)?;
        check_range("control.max_fov_dps", c.max_fov_dps, 0.01..=1000.0)?;
        check_range(
            "control.command_smoothing_secs",
            c.command_smoothing_secs,
            0.0..=10.0,
        )?;
        check_range(
            "control.anchor_gain_per_sec",
            c.anchor_gain_per_sec,
            0.0..=50.0,
        )?;
        check_range(
            "control.anchor_smoothing_secs",
            c.anchor_smoothing_secs,
            0.0..=60.0,
        )?;
        check_range("control.anchor_max_dps", c.anchor_max_dps, 0.0..=1000.0)?;
        if c.inverse_model != InverseModelKind::Hand && c.model_path.is_none() {
            return Err(invalid(
                "control.model_path",
                "(none)",
                "a learnt inverse model (knn or rbf) needs its file: make one with `pitchcam learn --model PATH`",
            ));
        }
        if c.mode == ImitationMode::Anchored && self.source.is_live() {
            return Err(invalid(
                "control.mode",
                "\"anchored\"",
                "anchored imitation registers the robot's simulated view to the demonstrator's frame, and a live source has no simulated world: use \"flow\"",
            ));
        }
        if c.mode == ImitationMode::Anchored && !self.camera_head.render_view {
            return Err(invalid(
                "control.mode",
                "\"anchored\"",
                "needs camera_head.render_view = true: the robot's own view is the reference",
            ));
        }
        let h = &self.camera_head;
        match h.backend.as_str() {
            "sim" => {}
            "visca" => {
                if h.visca.addr.is_none() {
                    return Err(invalid(
                        "camera_head.visca.addr",
                        "(none)",
                        "the visca backend needs the camera's HOST:PORT",
                    ));
                }
                if h.render_view {
                    return Err(invalid(
                        "camera_head.render_view",
                        true,
                        "the robot's view is rendered from the simulated head: not with the visca backend",
                    ));
                }
            }
            other => {
                return Err(invalid(
                    "camera_head.backend",
                    format!("{other:?}"),
                    "unknown backend: expected \"sim\" or \"visca\"",
                ));
            }
        }
        if h.profile.trim().is_empty() {
            return Err(invalid(
                "camera_head.profile",
                "\"\"",
                "a profile name or file",
            ));
        }
        check_range("camera_head.watchdog_secs", h.watchdog_secs, 0.01..=60.0)?;
        let v = &h.visca;
        for (key, addr) in [
            ("camera_head.visca.addr", &v.addr),
            ("camera_head.visca.listen", &v.listen),
        ] {
            if let Some(a) = addr
                && a.parse::<std::net::SocketAddr>().is_err()
            {
                return Err(invalid(
                    key,
                    format!("{a:?}"),
                    "not an IP address and port, such as 192.168.0.50:52381",
                ));
            }
        }
        for a in &v.allow {
            if a.parse::<std::net::IpAddr>().is_err() {
                return Err(invalid(
                    "camera_head.visca.allow",
                    format!("{a:?}"),
                    "not an IP address",
                ));
            }
        }
        for (key, value, range) in [
            (
                "camera_head.visca.reply_timeout_ms",
                v.reply_timeout_ms,
                1..=10_000,
            ),
            ("camera_head.visca.retries", u64::from(v.retries), 0..=20),
            ("camera_head.visca.poll_ms", v.poll_ms, 10..=60_000),
        ] {
            if !range.contains(&value) {
                return Err(invalid(
                    key,
                    value,
                    &format!("must be within {}..={}", range.start(), range.end()),
                ));
            }
        }
        for (key, [lo, hi]) in [
            ("camera_head.pan_range_deg", h.pan_range_deg),
            ("camera_head.tilt_range_deg", h.tilt_range_deg),
            ("camera_head.fov_range_deg", h.fov_range_deg),
        ] {
            if !(lo.is_finite() && hi.is_finite()) || lo >= hi {
                return Err(invalid(
                    key,
                    format!("[{lo}, {hi}]"),
                    "both ends must be finite and the low end below the high end",
                ));
            }
        }
        check_range("camera_head.start_pan_deg", h.start_pan_deg, -360.0..=360.0)?;
        check_range("camera_head.start_tilt_deg", h.start_tilt_deg, -90.0..=90.0)?;
        check_range("camera_head.start_fov_deg", h.start_fov_deg, 0.1..=179.0)?;
        check_range(
            "camera_head.report_interval_secs",
            h.report_interval_secs,
            0.0..=3600.0,
        )?;
        if h.render_view {
            CameraId::new(&h.view_camera).map_err(|e| {
                invalid(
                    "camera_head.view_camera",
                    format!("{:?}", h.view_camera),
                    &e.to_string(),
                )
            })?;
            if h.view_camera == self.camera {
                return Err(invalid(
                    "camera_head.view_camera",
                    format!("{:?}", h.view_camera),
                    "must differ from camera",
                ));
            }
        }
        if h.lag_secs.is_nan() || !(0.0..=2.0).contains(&h.lag_secs) {
            return Err(invalid(
                "camera_head.lag_secs",
                h.lag_secs,
                "must be within 0..=2 seconds",
            ));
        }
        for (key, value) in [
            ("camera_head.max_pan_dps", h.max_pan_dps),
            ("camera_head.max_tilt_dps", h.max_tilt_dps),
            ("camera_head.max_fov_dps", h.max_fov_dps),
            ("camera_head.max_pan_dps2", h.max_pan_dps2),
            ("camera_head.max_tilt_dps2", h.max_tilt_dps2),
        ] {
            check_range(key, value, 1e-3..=1e5)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEMO: &str = r#"
camera = "main"
budget_us = 10000
[source]
uri = "sim"
width = 1280
height = 720
fps = 50
"#;

    fn parse(text: &str) -> Result<PipelineConfig, ConfigError> {
        PipelineConfig::parse(text, Path::new("test.toml"))
    }

    #[test]
    fn demo_config_parses_with_defaults() {
        let c = parse(DEMO).unwrap();
        assert_eq!(c.source.kind().unwrap(), SourceKind::Sim);
        assert_eq!(c.source.pace(), Pace::Timer);
        assert_eq!(c.vision, VisionConfig::default());
        assert_eq!(c.budget_us, 10_000);
    }

    #[test]
    fn the_shipped_demo_config_is_valid() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/demo.toml");
        let c = PipelineConfig::load(&path).unwrap();
        assert_eq!(c.control.mode, ImitationMode::Anchored);
        assert_eq!(c.control.inverse_model, InverseModelKind::Rbf);
        assert_eq!(c.control.fallback, Fallback::Hand);
        assert!(c.camera_head.render_view);
    }

    #[test]
    fn the_shipped_live_config_drives_a_visca_camera_from_a_live_source() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/live.toml");
        let c = PipelineConfig::load(&path).unwrap();
        assert!(c.source.is_live());
        assert_eq!(c.source.pace(), Pace::Source);
        assert_eq!(c.camera_head.backend, "visca");
        assert!(!c.camera_head.render_view);
        assert_eq!(c.control.mode, ImitationMode::Flow);
        // What --print-config prints reads back as the same configuration.
        assert_eq!(parse(&c.to_toml()).unwrap(), c);
    }

    #[test]
    fn control_values_are_range_checked_and_combinations_checked() {
        for (key, value) in [
            ("anchor_gain_per_sec", "-1.0"),
            ("anchor_gain_per_sec", "nan"),
            ("anchor_smoothing_secs", "inf"),
            ("anchor_max_dps", "-0.5"),
            ("command_smoothing_secs", "-0.1"),
            ("max_fov_dps", "0.0"),
            ("max_pan_dps", "nan"),
            ("demonstrator_fov_deg", "0.0"),
        ] {
            let err = parse(&format!("{DEMO}[control]\n{key} = {value}\n")).unwrap_err();
            assert!(
                err.to_string().contains(&format!("control.{key}")),
                "{key}: {err}"
            );
        }
        let err = parse(&format!("{DEMO}[control]\ninverse_model = \"rbf\"\n")).unwrap_err();
        assert!(err.to_string().contains("control.model_path"), "{err}");
        let err = parse(&format!("{DEMO}[control]\nmode = \"anchored\"\n")).unwrap_err();
        assert!(err.to_string().contains("render_view"), "{err}");
        let ok = parse(&format!(
            "{DEMO}[control]\nmode = \"anchored\"\n[camera_head]\nrender_view = true\n"
        ));
        assert!(ok.is_ok(), "{ok:?}");
        let err = parse(&format!("{DEMO}[control]\nmode = \"drifting\"\n")).unwrap_err();
        assert!(err.to_string().contains("mode"), "{err}");
    }

    /// Every numeric key, fed a negative number, zero, NaN and both infinities: NaN and the
    /// infinities are refused naming the key, and a refused value names its key; nothing
    /// panics.
    #[test]
    fn every_numeric_key_refuses_nan_and_infinity_by_name() {
        let base: toml::Value = toml::from_str(&parse(DEMO).unwrap().to_toml()).unwrap();
        let mut keys = Vec::new();
        fn walk(v: &toml::Value, path: String, keys: &mut Vec<String>) {
            match v {
                toml::Value::Table(t) => {
                    for (k, v) in t {
                        let p = if path.is_empty() {
                            k.clone()
                        } else {
                            format!("{path}.{k}")
                        };
                        walk(v, p, keys);
                    }
                }
                toml::Value::Float(_) | toml::Value::Integer(_) => keys.push(path),
                toml::Value::Array(a) => {
                    for (i, v) in a.iter().enumerate() {
                        if matches!(v, toml::Value::Float(_) | toml::Value::Integer(_)) {
                            keys.push(format!("{path}[{i}]"));
                        }
                    }
                }
                _ => {}
            }
        }
        walk(&base, String::new(), &mut keys);
        assert!(keys.len() > 40, "{keys:?}");
        let mut failures = Vec::new();
        for key in &keys {
            let (path, index) = match key.split_once('[') {
                Some((p, i)) => (p, i.trim_end_matches(']').parse::<usize>().ok()),
                None => (key.as_str(), None),
            };
            let integer = {
                let mut v = &base;
                for part in path.split('.') {
                    v = &v[part];
                }
                let v = index.map_or(v, |i| &v[i]);
                v.is_integer()
            };
            let bad: &[f64] = if integer {
                &[-1.0, 0.0, i64::MAX as f64]
            } else {
                &[-1.0, 0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY]
            };
            for &value in bad {
                let mut doc = base.clone();
                let mut v = &mut doc;
                for part in path.split('.') {
                    v = &mut v[part];
                }
                if let Some(i) = index {
                    v = &mut v[i];
                }
                *v = if integer {
                    toml::Value::Integer(value as i64)
                } else {
                    toml::Value::Float(value)
                };
                let text = toml::to_string(&doc).unwrap();
                let result = std::panic::catch_unwind(|| parse(&text));
                let name = path.to_string();
                match result {
                    Err(_) => failures.push(format!("{key} = {value}: panicked")),
                    Ok(Err(e)) => {
                        // A value of the wrong type (a negative count) is refused by the
                        // TOML parser, which shows the line: the leaf name is in it.
                        let leaf = name.rsplit('.').next().unwrap_or(&name);
                        if !e.to_string().contains(leaf) {
                            failures.push(format!("{key} = {value}: error does not name it: {e}"));
                        }
                    }
                    Ok(Ok(_)) if !value.is_finite() => {
                        failures.push(format!("{key} = {value}: accepted"));
                    }
                    Ok(Ok(_)) => {}
                }
            }
        }
        assert!(failures.is_empty(), "{}", failures.join("\n"));
    }

    #[test]
    fn config_round_trips_through_toml() {
        let c = parse(DEMO).unwrap();
        assert_eq!(parse(&c.to_toml()).unwrap(), c);
    }

    #[test]
    fn unknown_key_is_an_error_naming_it() {
        let err = parse(&format!("{DEMO}\nframe_rate = 3\n"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("frame_rate"), "{err}");
    }

    #[test]
    fn wrong_type_is_an_error_naming_the_key() {
        let err = parse(&DEMO.replace("fps = 50", "fps = \"fifty\""))
            .unwrap_err()
            .to_string();
        assert!(err.contains("fps"), "{err}");
    }

    #[test]
    fn unknown_source_is_an_error() {
        let err = parse(&DEMO.replace("\"sim\"", "\"webcam\""))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("source.uri") && err.contains("webcam"),
            "{err}"
        );
    }

    #[test]
    fn source_kinds_are_recognised() {
        let kind = |uri: &str| {
            SourceConfig {
                uri: uri.into(),
                ..parse(DEMO).unwrap().source
            }
            .kind()
        };
        assert_eq!(
            kind("file:/a/b.mp4").unwrap(),
            SourceKind::File("/a/b.mp4".into())
        );
        assert_eq!(
            kind("rtsp://cam/stream").unwrap(),
            SourceKind::Url("rtsp://cam/stream".into())
        );
        assert_eq!(
            kind("gst: videotestsrc ! videoconvert ").unwrap(),
            SourceKind::Gst("videotestsrc ! videoconvert".into())
        );
        assert_eq!(
            kind("v4l2:/dev/video2").unwrap(),
            SourceKind::Gst("v4l2src device=/dev/video2".into())
        );
        assert!(kind("/a/b.mp4").is_err());
        for bad in ["gst:", "gst:   ", "v4l2:video0", "v4l2:/dev/video0 ! x"] {
            let err = kind(bad).unwrap_err().to_string();
            assert!(err.contains("source.uri"), "{bad}: {err}");
        }
    }

    #[test]
    fn visca_values_are_checked_by_name() {
        for (fragment, key) in [
            (
                "[camera_head]\nbackend = \"visca\"\n",
                "camera_head.visca.addr",
            ),
            (
                "[camera_head]\nbackend = \"pelco\"\n",
                "camera_head.backend",
            ),
            (
                "[camera_head]\nwatchdog_secs = 0.0\n",
                "camera_head.watchdog_secs",
            ),
            ("[camera_head]\nprofile = \" \"\n", "camera_head.profile"),
            (
                "[camera_head.visca]\naddr = \"camera.local\"\n",
                "camera_head.visca.addr",
            ),
            (
                "[camera_head.visca]\nlisten = \"127.0.0.2\"\n",
                "camera_head.visca.listen",
            ),
            (
                "[camera_head.visca]\nallow = [\"localhost\"]\n",
                "camera_head.visca.allow",
            ),
            (
                "[camera_head.visca]\nreply_timeout_ms = 0\n",
                "camera_head.visca.reply_timeout_ms",
            ),
            (
                "[camera_head.visca]\nretries = 21\n",
                "camera_head.visca.retries",
            ),
            (
                "[camera_head.visca]\npoll_ms = 5\n",
                "camera_head.visca.poll_ms",
            ),
            (
                "[camera_head]\nbackend = \"visca\"\nrender_view = true\n[camera_head.visca]\naddr = \"127.0.0.1:52381\"\n",
                "camera_head.render_view",
            ),
        ] {
            let err = parse(&format!("{DEMO}{fragment}")).unwrap_err().to_string();
            assert!(err.contains(key), "{fragment}: {err}");
        }
        let fine = "[camera_head]\nbackend = \"visca\"\n[camera_head.visca]\naddr = \"192.168.0.50:52381\"\nallow = [\"10.0.0.7\", \"::1\"]\n";
        let c = parse(&format!("{DEMO}{fine}")).unwrap();
        assert_eq!(
            c.camera_head.visca.addr.as_deref(),
            Some("192.168.0.50:52381")
        );
    }

    #[test]
    fn monitor_values_are_checked_by_name() {
        for (fragment, key) in [
            ("listen = \"localhost:8090\"", "monitor.listen"),
            ("fps = 0.0", "monitor.fps"),
            ("fps = inf", "monitor.fps"),
            ("fps = -3.0", "monitor.fps"),
            ("jpeg_quality = 0", "monitor.jpeg_quality"),
            ("jpeg_quality = 101", "monitor.jpeg_quality"),
        ] {
            let err = parse(&format!("{DEMO}\n[monitor]\n{fragment}\n"))
                .unwrap_err()
                .to_string();
            assert!(err.contains(key), "{fragment}: {err}");
        }
        let c = parse(&format!("{DEMO}\n[monitor]\nlisten = \"127.0.0.1:8090\"\n")).unwrap();
        assert!(c.monitor.enabled());
        assert!(!parse(DEMO).unwrap().monitor.enabled());
    }

    #[test]
    fn metrics_values_are_checked_by_name() {
        for (fragment, key) in [
            ("listen = \"localhost:9464\"", "metrics.listen"),
            ("listen = \"127.0.0.1\"", "metrics.listen"),
            ("linger_secs = -1.0", "metrics.linger_secs"),
            ("linger_secs = nan", "metrics.linger_secs"),
        ] {
            let err = parse(&format!("{DEMO}\n[metrics]\n{fragment}\n"))
                .unwrap_err()
                .to_string();
            assert!(err.contains(key), "{fragment}: {err}");
        }
        let c = parse(&format!("{DEMO}\n[metrics]\nlisten = \"127.0.0.1:9464\"\n")).unwrap();
        assert_eq!(
            c.metrics.addr().unwrap(),
            Some("127.0.0.1:9464".parse().unwrap())
        );
        assert_eq!(parse(DEMO).unwrap().metrics.addr().unwrap(), None);
    }

    #[test]
    fn tracking_values_are_checked_by_name() {
        for (fragment, key) in [
            ("particles = 0", "tracking.particles"),
            ("confirm_hits = 0", "tracking.confirm_hits"),
            ("max_misses = 20000", "tracking.max_misses"),
            ("position_noise_px = -1.0", "tracking.position_noise_px"),
            ("velocity_noise_px = inf", "tracking.velocity_noise_px"),
            ("position_noise_m = -0.1", "tracking.position_noise_m"),
            ("velocity_noise_m = nan", "tracking.velocity_noise_m"),
            ("max_unseen_frames = 2000000", "tracking.max_unseen_frames"),
            (
                "position_sigma_heights = 0.0",
                "tracking.position_sigma_heights",
            ),
            (
                "position_sigma_heights = nan",
                "tracking.position_sigma_heights",
            ),
            ("appearance_power = -0.5", "tracking.appearance_power"),
            ("speed = 1", "unknown field"),
        ] {
            let err = parse(&format!("{DEMO}\n[tracking]\n{fragment}\n"))
                .unwrap_err()
                .to_string();
            assert!(err.contains(key), "{fragment}: {err}");
        }
        let c = parse(&format!(
            "{DEMO}\n[tracking]\nenabled = false\nparticles = 50\n"
        ))
        .unwrap();
        assert!(!c.tracking.enabled);
        assert_eq!(c.tracking.particles, 50);
    }

    /// Integer keys and timeouts at 0, at the type's maximum and past it: refused by name,
    /// never a panic or an overflow further on.
    #[test]
    fn integer_keys_and_timeouts_are_range_checked_at_zero_and_the_maximum() {
        for (section, key, bad) in [
            ("supervisor", "ready_timeout_ms", "0"),
            ("supervisor", "ready_timeout_ms", "9223372036854775807"),
            ("supervisor", "drain_timeout_ms", "0"),
            ("supervisor", "stop_timeout_ms", "9223372036854775807"),
            ("supervisor", "max_restarts", "4294967295"),
            ("vision", "max_points", "0"),
            ("vision", "max_points", "4294967295"),
            ("vision", "min_flow_points", "0"),
            ("vision", "min_flow_points", "100000"),
        ] {
            let err = parse(&format!("{DEMO}[{section}]\n{key} = {bad}\n")).unwrap_err();
            assert!(
                err.to_string().contains(&format!("{section}.{key}")),
                "{key} = {bad}: {err}"
            );
        }
        for bad in ["0", "9223372036854775807"] {
            let err = parse(&DEMO.replace("budget_us = 10000", &format!("budget_us = {bad}")))
                .unwrap_err();
            assert!(err.to_string().contains("budget_us"), "{bad}: {err}");
        }
    }

    #[test]
    fn anchored_imitation_of_a_live_source_is_refused() {
        let text = DEMO.replace("uri = \"sim\"", "uri = \"udp://127.0.0.1:5000\"")
            + "[control]\nmode = \"anchored\"\n[camera_head]\nrender_view = true\n";
        let err = parse(&text).unwrap_err().to_string();
        assert!(
            err.contains("control.mode") && err.contains("live source"),
            "{err}"
        );
    }

    #[test]
    fn a_pace_of_its_own_is_refused_for_the_simulator() {
        let err = parse(&DEMO.replace("fps = 50", "fps = 50\npace = \"source\""))
            .unwrap_err()
            .to_string();
        assert!(err.contains("source.pace"), "{err}");
        let c = parse(&DEMO.replace("fps = 50", "fps = 50\npace = \"realtime\"")).unwrap();
        assert_eq!(c.source.pace(), Pace::Timer);
        let live = DEMO.replace("uri = \"sim\"", "uri = \"udp://127.0.0.1:5000\"");
        assert_eq!(parse(&live).unwrap().source.pace(), Pace::Source);
    }

    #[test]
    fn values_that_cannot_work_are_refused() {
        for (from, to, key) in [
            ("width = 1280", "width = 1281", "source.width"),
            ("fps = 50", "fps = -1", "source.fps"),
            ("camera = \"main\"", "camera = \"Main Camera\"", "camera"),
            ("budget_us = 10000", "budget_us = 0", "budget_us"),
        ] {
            let err = parse(&DEMO.replace(from, to)).unwrap_err().to_string();
            assert!(err.contains(key), "{to}: {err}");
        }
    }
}
