//! The typed pipeline configuration: one TOML file configures every process of a pipeline,
//! each reading its own section. Unknown keys and wrong types are errors that name the key.
//! Each section checks its own values (`validate`); what spans sections is checked here.

use std::path::{Path, PathBuf};

mod bridge;
mod camera_head;
mod check;
mod control;
mod monitor;
mod priority;
mod source;
mod supervisor;
mod tracking;
mod vision;

pub use bridge::{BRIDGED_TOPICS, BridgeConfig, BridgeMode, BridgeRoute};
pub use camera_head::{CameraHeadConfig, ViscaConfig};
use check::invalid;
pub use check::{check_count, check_range};
pub use control::{
    ControlConfig, Fallback, FramingPolicyKind, FramingStyle, ImitationMode, InverseModelKind,
};
pub use monitor::{MetricsConfig, MonitorConfig};
pub use priority::{MAX_CPU_DMA_LATENCY_US, PriorityConfig};
pub use source::{
    Decoder, FramePixels, LookConfig, Pace, SIM_FEEDS, SourceConfig, SourceKind, frame_phase,
};
pub use supervisor::SupervisorConfig;
pub use tracking::TrackingConfig;
pub use vision::VisionConfig;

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
    #[serde(default)]
    pub priority: PriorityConfig,
    #[serde(default)]
    pub bridge: BridgeConfig,
}

fn default_camera() -> String {
    "main".into()
}
fn default_budget_us() -> u64 {
    10_000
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

    /// Whose frames are this pipeline's picture when a director puts it on air: a robot
    /// filming on its own (policy mode) whose head renders its view, that view's
    /// (`camera_head.view_camera`: the master view it frames from is not what it films);
    /// any other pipeline, its own camera's.
    pub fn picture_camera_id(&self) -> Result<CameraId, ConfigError> {
        if self.camera_head.render_view && self.control.mode == ImitationMode::Policy {
            CameraId::new(&self.camera_head.view_camera).map_err(|e| ConfigError::Invalid {
                key: "camera_head.view_camera",
                value: format!("{:?}", self.camera_head.view_camera),
                reason: e.to_string(),
            })
        } else {
            self.camera_id()
        }
    }

    /// Checks values that parse but cannot work: each section's, then their combinations.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.camera_id()?;
        // At most 10 s: every deadline computed from it (in ns) stays far from overflow.
        check_count("budget_us", self.budget_us, 1..=10_000_000)?;
        self.supervisor.validate()?;
        self.source.validate()?;
        self.vision.validate()?;
        self.tracking.validate()?;
        self.metrics.validate()?;
        self.monitor.validate()?;
        self.priority.validate()?;
        self.bridge.validate()?;
        self.control.validate()?;
        self.camera_head.validate()?;
        let c = &self.control;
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
        if h.render_view && h.view_camera == self.camera {
            return Err(invalid(
                "camera_head.view_camera",
                format!("{:?}", h.view_camera),
                "must differ from camera",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
