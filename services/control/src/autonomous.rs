//! Policy mode: the robot films on its own. Each tracks message (players and ball on the
//! pitch, from the master view) becomes a moment of play; the framing policy answers where
//! to aim and how wide; that pose, for the robot's head at its mount, less the pose the head
//! last reported, is the error the head closes over `control.policy_settle_secs`, through
//! the inverse model (the rate each axis must turn at, as image motion at the head's zoom).

use pitchcam_messages::{HeadPose, PtzCommand, Tracks, ball_flags, ball_state, flags, track_flags};
use pitchcam_runtime::config::{ControlConfig, FramingPolicyKind};
use pitchcam_runtime::monotonic_ns;

use crate::framing::{Moment, Mount, Policy, PolicyFile, PolicyFileError, PolicyKind, View};
use crate::model::Motion;
use crate::{CommandSmoother, Inverse};

/// The fields of view a policy's pose is kept within, degrees.
const FOV_RANGE_DEG: [f64; 2] = [2.0, 90.0];
/// Without the ball, a moment with fewer players on the pitch than this (tracks not yet
/// confirmed, the master view not yet calibrated) says too little of where play is: the
/// policy's last pose is held (the head's own, before the first).
const MIN_PLAYERS_WITHOUT_BALL: usize = 8;

/// Turns tracks into commands through the framing policy.
#[derive(Debug)]
pub struct Autonomous {
    policy: Policy,
    mount: Mount,
    inverse: Inverse,
    settle_secs: f64,
    max: [f64; 3],
    /// The head's last reported pose (its start pose before the first report).
    pose: View,
    /// The policy's last pose.
    pub target: Option<View>,
    /// Frames the tracks skipped (gaps in their sequences), so far.
    pub skipped: u64,
    last_sequence: Option<u64>,
    /// `control.command_smoothing_secs`, over the tracks' capture times.
    smoother: CommandSmoother,
    last_capture_ns: Option<u64>,
}

impl Autonomous {
    pub fn from_config(
        config: &ControlConfig,
        inverse: Inverse,
        start: View,
    ) -> Result<Self, PolicyFileError> {
        // The configuration's check requires the path in policy mode; an empty one fails to
        // load, naming itself.
        let path = config.policy_path.clone().unwrap_or_default();
        let file = PolicyFile::load(&path)?;
        let style = file.provenance.style;
        if style != config.policy_style {
            return Err(PolicyFileError::Invalid {
                path,
                reason: format!(
                    "a {} policy, and control.policy_style is {:?}: learn one with `pitchcam learn-framing --style {}`, or set control.policy_style = {:?}",
                    style.name(),
                    config.policy_style.name(),
                    config.policy_style.name(),
                    style.name()
                ),
            });
        }
        let kind = match config.policy_kind {
            FramingPolicyKind::Autoregressive => PolicyKind::Autoregressive,
            FramingPolicyKind::Knn => PolicyKind::Knn,
        };
        tracing::info!(
            policy = %path.display(),
            kind = kind.name(),
            style = style.name(),
            samples = file.samples.len(),
            "framing policy"
        );
        Ok(Self {
            policy: file.policy(kind),
            mount: Mount(config.robot_mount_m),
            inverse,
            settle_secs: config.policy_settle_secs,
            max: [config.max_pan_dps, config.max_tilt_dps, config.max_fov_dps],
            pose: start,
            target: None,
            skipped: 0,
            last_sequence: None,
            smoother: CommandSmoother::new(config.command_smoothing_secs),
            last_capture_ns: None,
        })
    }

    /// The head's reported pose after a command.
    pub fn note_pose(&mut self, pose: &HeadPose) {
        let v = View {
            pan_deg: f64::from(pose.pan_deg),
            tilt_deg: f64::from(pose.tilt_deg),
            fov_deg: f64::from(pose.fov_deg),
        };
        if v.pan_deg.is_finite()
            && v.tilt_deg.is_finite()
            && v.fov_deg.is_finite()
            && v.fov_deg > 0.0
        {
            self.pose = v;
        }
    }

    /// The moment of play a tracks message tells: the ball where it is tracked on the pitch,
    /// the reported players with pitch positions.
    pub fn moment(tracks: &Tracks) -> Moment {
        let b = &tracks.ball;
        let ball = (b.state != ball_state::LOST && b.flags & ball_flags::PITCH_VALID != 0)
            .then(|| [f64::from(b.pitch_x_m), f64::from(b.pitch_y_m)])
            .filter(|p| p.iter().all(|v| v.is_finite()));
        let players = tracks
            .tracks()
            .iter()
            .filter(|t| {
                t.flags & track_flags::REPORTED != 0 && t.flags & track_flags::PITCH_VALID != 0
            })
            .map(|t| {
                [
                    f64::from(t.pitch_x_m),
                    f64::from(t.pitch_y_m),
                    f64::from(t.team),
                ]
            })
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .collect();
        Moment {
            t_s: tracks.stamp.capture_ns as f64 / 1e9,
            ball,
            players,
        }
    }

    pub fn command(&mut self, tracks: &Tracks) -> PtzCommand {
        let mut command = PtzCommand {
            stamp: tracks.stamp,
            features_ns: tracks.features_ns,
            ..PtzCommand::default()
        };
        let sequence = tracks.stamp.sequence;
        if let Some(last) = self.last_sequence
            && sequence > last + 1
        {
            self.skipped += sequence - last - 1;
        }
        self.last_sequence = Some(sequence);
        if tracks.flags & flags::END_OF_STREAM != 0 {
            command.flags = flags::END_OF_STREAM;
            command.command_ns = monotonic_ns();
            return command;
        }
        let moment = Self::moment(tracks);
        let now = self.pose;
        let target = if moment.ball.is_none() && moment.players.len() < MIN_PLAYERS_WITHOUT_BALL {
            self.target.unwrap_or(now)
        } else {
            let framing = self.policy.step(&moment);
            tracing::trace!(
                sequence,
                aim_x = framing.aim[0],
                aim_y = framing.aim[1],
                width_m = framing.width_m,
                "framing"
            );
            let mut view = self.mount.view_framing(framing.aim, framing.width_m);
            view.fov_deg = view.fov_deg.clamp(FOV_RANGE_DEG[0], FOV_RANGE_DEG[1]);
            view
        };
        let error = [
            (target.pan_deg - now.pan_deg + 540.0).rem_euclid(360.0) - 180.0,
            target.tilt_deg - now.tilt_deg,
            target.fov_deg - now.fov_deg,
        ];
        let rate: [f64; 3] =
            std::array::from_fn(|k| (error[k] / self.settle_secs).clamp(-self.max[k], self.max[k]));
        let velocity = match &self.inverse {
            Inverse::Hand(_) => rate,
            Inverse::Learnt { models, .. } => {
                // The image motion those rates make at the head's zoom: widths per second
                // at the centre, and the log of the scale per second.
                let half = (now.fov_deg.to_radians() / 2.0).tan();
                let motion = Motion {
                    x: -rate[0].to_radians().tan() / (2.0 * half),
                    y: rate[1].to_radians().tan() / (2.0 * half),
                    zoom: -rate[2].to_radians() / now.fov_deg.to_radians().sin(),
                };
                models.command_for(now.fov_deg, motion).as_array()
            }
        };
        let finite = velocity.iter().all(|v| v.is_finite());
        let mut velocity = if finite { velocity } else { [0.0; 3] };
        let capture_ns = tracks.stamp.capture_ns;
        if self.smoother.secs > 0.0
            && let Some(last) = self.last_capture_ns
            && capture_ns > last
        {
            self.smoother
                .smooth(&mut velocity, (capture_ns - last) as f64 / 1e9);
        }
        self.last_capture_ns = Some(capture_ns);
        let [pan, tilt, fov] = velocity;
        command.pan_dps = pan.clamp(-self.max[0], self.max[0]) as f32;
        command.tilt_dps = tilt.clamp(-self.max[1], self.max[1]) as f32;
        command.fov_dps = fov.clamp(-self.max[2], self.max[2]) as f32;
        self.target = Some(target);
        command.command_ns = monotonic_ns();
        tracing::trace!(sequence, pan_err_deg = error[0], "command");
        command
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::framing::{Provenance, Sample};
    use pitchcam_runtime::config::FramingStyle;

    /// A small policy file of `style`: a ball crossing the pitch, framed 7 m wide.
    fn policy_file(dir: &std::path::Path, style: FramingStyle) -> std::path::PathBuf {
        let samples = (0..200)
            .map(|i| {
                let x = -50.0 + f64::from(i) * 0.5;
                Sample {
                    run: 0,
                    t_s: f64::from(i) * 0.1,
                    features: [x, 0.0, 5.0, 0.0, 0.0, 12.0, 1.0],
                    target: [x, 0.0, 7.0],
                }
            })
            .collect();
        let provenance = Provenance {
            style,
            seed: 1,
            sim_secs: 20.0,
            sim_samples: 200,
            real_file: "none".into(),
            real_samples: 0,
        };
        let path = dir.join(format!("{}.policy", style.name()));
        PolicyFile::learn(provenance, samples).save(&path).unwrap();
        path
    }

    #[test]
    fn a_policy_of_another_style_than_configured_is_refused_naming_both() {
        let dir = tempfile::tempdir().unwrap();
        let tight = policy_file(dir.path(), FramingStyle::Tight);
        let mut config = ControlConfig {
            policy_path: Some(tight.clone()),
            ..ControlConfig::default()
        };
        let start = View {
            pan_deg: 0.0,
            tilt_deg: -10.0,
            fov_deg: 6.0,
        };
        let inverse = || Inverse::from_config(&ControlConfig::default()).unwrap();
        let refused = Autonomous::from_config(&config, inverse(), start).unwrap_err();
        let text = refused.to_string();
        assert!(
            text.contains("a tight policy") && text.contains("control.policy_style is \"wide\""),
            "{text}"
        );
        config.policy_style = FramingStyle::Tight;
        assert!(Autonomous::from_config(&config, inverse(), start).is_ok());
        // A file from before styles says nothing, and is a wide one.
        let text = std::fs::read_to_string(&tight)
            .unwrap()
            .replace("\"style\":\"tight\",", "");
        let old = dir.path().join("old.policy");
        std::fs::write(&old, text).unwrap();
        let old_file = PolicyFile::load(&old).unwrap();
        assert_eq!(old_file.provenance.style, FramingStyle::Wide);
    }
}
