//! `[control]`: the inverse model and how control imitates.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::ConfigError;
use super::check::{check_range, invalid};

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
    /// No demonstrator: the robot films on its own. The tracks' pitch positions (players and
    /// ball, of `control.policy_tracks_camera`: the master view) go through the learnt
    /// framing policy (`control.policy_path`) to a pose for the robot's head at
    /// `control.robot_mount_m`, which the inverse model drives it to.
    Policy,
}

/// Which learnt framing policy drives the head in `policy` mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FramingPolicyKind {
    Autoregressive,
    Knn,
}

/// What a framing policy frames: how the cameraman it learnt from filmed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FramingStyle {
    /// Play, wide: the calibrated main cameraman's framing, and the real main camera's.
    #[default]
    Wide,
    /// The player on the ball, tight: the simulator's tight operator's framing, about 7 m
    /// across at the player (the simulator alone: the real match's is a main camera).
    Tight,
}

impl FramingStyle {
    pub fn name(self) -> &'static str {
        match self {
            Self::Wide => "wide",
            Self::Tight => "tight",
        }
    }
}

impl std::str::FromStr for FramingStyle {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "wide" => Ok(Self::Wide),
            "tight" => Ok(Self::Tight),
            other => Err(format!(
                "{other:?} is not a framing style: \"wide\" (play, as the main camera) or \"tight\" (the player on the ball)"
            )),
        }
    }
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
    /// Policy mode: the framing policy file (`pitchcam learn-framing --model PATH`).
    pub policy_path: Option<PathBuf>,
    /// Policy mode: `autoregressive` or `knn`.
    pub policy_kind: FramingPolicyKind,
    /// Policy mode: what the robot frames, `wide` (play) or `tight` (the player on the
    /// ball). The policy file must be of this style (`pitchcam learn-framing --style`); a
    /// simulated run is judged against that style's cameraman (the main camera's, or the
    /// tight camera's).
    pub policy_style: FramingStyle,
    /// Policy mode: the camera whose tracks (with pitch positions) feed the policy; unset:
    /// the pipeline's own.
    pub policy_tracks_camera: Option<String>,
    /// Policy mode: where the robot's head stands, metres (x along the pitch from the centre
    /// spot, y across it away from the main stand, z up).
    pub robot_mount_m: [f64; 3],
    /// Policy mode: the head closes its error to the policy's pose with this time constant,
    /// seconds.
    pub policy_settle_secs: f64,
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
            policy_path: None,
            policy_kind: FramingPolicyKind::Autoregressive,
            policy_style: FramingStyle::Wide,
            policy_tracks_camera: None,
            robot_mount_m: [0.0, -101.0, 16.0],
            policy_settle_secs: 0.3,
        }
    }
}

impl ControlConfig {
    /// Checks the section's values (`control.*`); its combinations with other sections are the pipeline's.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let c = self;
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
        for (key, value, range) in [
            (
                "control.robot_mount_m[0]",
                c.robot_mount_m[0],
                -500.0..=500.0,
            ),
            (
                "control.robot_mount_m[1]",
                c.robot_mount_m[1],
                -500.0..=500.0,
            ),
            ("control.robot_mount_m[2]", c.robot_mount_m[2], 0.5..=500.0),
        ] {
            check_range(key, value, range)?;
        }
        check_range(
            "control.policy_settle_secs",
            c.policy_settle_secs,
            0.01..=10.0,
        )?;
        if c.mode == ImitationMode::Policy && c.policy_path.is_none() {
            return Err(invalid(
                "control.policy_path",
                "(none)",
                "policy mode needs the framing policy's file: make one with `pitchcam learn-framing --model PATH`",
            ));
        }
        if c.inverse_model != InverseModelKind::Hand && c.model_path.is_none() {
            return Err(invalid(
                "control.model_path",
                "(none)",
                "a learnt inverse model (knn or rbf) needs its file: make one with `pitchcam learn --model PATH`",
            ));
        }
        Ok(())
    }
}
