//! The framing error of a robot that films on its own, while it films: each pose its head
//! reports, against the simulated cameraman's pose at the same frame of the same match (the
//! grabber's simulation, run again here without rendering), as footprint IoU on the pitch
//! and as pan and field-of-view error.

use pitchcam_ptz::ground::{Mount, View, iou};
use pitchcam_runtime::PipelineConfig;
use pitchcam_runtime::config::{FramingStyle, ImitationMode};

use crate::{CameraRole, PtzState, SimConfig, SimError, SimFeed};

/// One frame judged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Judged {
    pub sequence: u64,
    /// Footprint IoU of the robot's view against the cameraman's, 0..1.
    pub iou: f64,
    /// The robot's pose less the cameraman's, degrees.
    pub pan_error_deg: f64,
    pub fov_error_deg: f64,
}

/// The simulator's camera whose operator a framing style is learnt from and judged against:
/// the calibrated main cameraman, or the tight operator on the player with the ball.
pub fn role_of_style(style: FramingStyle) -> CameraRole {
    match style {
        FramingStyle::Wide => CameraRole::Main,
        FramingStyle::Tight => CameraRole::Tight,
    }
}

/// Judges a robot's poses against the cameraman of a simulated source.
pub struct FramingJudge {
    feed: SimFeed,
    /// The camera whose operator the robot is judged against.
    role: CameraRole,
    cameraman: Mount,
    robot: Mount,
}

impl core::fmt::Debug for FramingJudge {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("FramingJudge")
            .field("cameraman", &self.cameraman)
            .field("robot", &self.robot)
            .finish_non_exhaustive()
    }
}

impl FramingJudge {
    /// A judge for a pipeline whose robot films on its own (`control.mode = "policy"`) from a
    /// simulated source, judged against the cameraman of its policy's style
    /// (`control.policy_style`: the main camera's, or the tight camera's); `None` for any
    /// other pipeline (there is no cameraman to judge against, or the robot copies one).
    pub fn of_pipeline(config: &PipelineConfig) -> Result<Option<Self>, SimError> {
        if config.source.uri != "sim" || config.control.mode != ImitationMode::Policy {
            return Ok(None);
        }
        let sim = SimConfig::from_source(&config.source)?;
        let role = role_of_style(config.control.policy_style);
        let feed = SimFeed::new(&sim)?;
        let p = feed.camera(role).position_m;
        Ok(Some(Self {
            feed,
            role,
            cameraman: Mount([p.x, p.y, p.z]),
            robot: Mount(config.control.robot_mount_m),
        }))
    }

    /// The robot's head at `robot` after frame `sequence`'s command. Frames come in order; one
    /// older than the last judged is not judged (`None`), nor is a pose that is not finite.
    pub fn judge(&mut self, sequence: u64, robot: PtzState) -> Option<Judged> {
        let robot = View {
            pan_deg: robot.pan_deg,
            tilt_deg: robot.tilt_deg,
            fov_deg: robot.fov_deg,
        };
        let finite = [robot.pan_deg, robot.tilt_deg, robot.fov_deg]
            .iter()
            .all(|v| v.is_finite());
        if !finite || robot.fov_deg <= 0.0 {
            return None;
        }
        self.feed.advance_to(sequence).ok()?;
        let ptz = self.feed.camera(self.role).ptz;
        let theirs = View {
            pan_deg: ptz.pan_deg,
            tilt_deg: ptz.tilt_deg,
            fov_deg: ptz.fov_deg,
        };
        Some(Judged {
            sequence,
            iou: iou(
                &self.robot.footprint(robot),
                &self.cameraman.footprint(theirs),
            ),
            pan_error_deg: robot.pan_deg - theirs.pan_deg,
            fov_error_deg: robot.fov_deg - theirs.fov_deg,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pitchcam_runtime::stats::FramingCounts;

    fn config(seed: u64, uri: &str, mode: &str) -> PipelineConfig {
        let text = format!(
            r#"
camera = "master"
[source]
uri = "{uri}"
width = 64
height = 36
fps = 25
seed = {seed}
feed = "master"
cameraman = "broadcast"
[control]
mode = "{mode}"
policy_path = "framing.policy"
robot_mount_m = [0.0, -101.0, 16.0]
"#
        );
        PipelineConfig::parse(&text, std::path::Path::new("judge.toml")).unwrap()
    }

    fn policy_config(seed: u64) -> PipelineConfig {
        config(seed, "sim", "policy")
    }

    #[test]
    fn only_a_robot_filming_a_simulated_match_on_its_own_is_judged() {
        assert!(
            FramingJudge::of_pipeline(&policy_config(1))
                .unwrap()
                .is_some()
        );
        let copying = config(1, "sim", "flow");
        assert!(FramingJudge::of_pipeline(&copying).unwrap().is_none());
        let filmed = config(1, "file:match.mp4", "policy");
        assert!(FramingJudge::of_pipeline(&filmed).unwrap().is_none());
    }

    #[test]
    fn the_cameramans_own_pose_scores_one_and_a_pose_ten_degrees_off_much_less() {
        let config = policy_config(3);
        let sim = SimConfig::from_source(&config.source).unwrap();
        let mut truth = SimFeed::new(&sim).unwrap();
        let mut judge = FramingJudge::of_pipeline(&config).unwrap().unwrap();
        let mut off = FramingJudge::of_pipeline(&config).unwrap().unwrap();
        let (mut same, mut wrong) = (FramingCounts::default(), FramingCounts::default());
        for sequence in (0..500).step_by(5) {
            truth.advance_to(sequence).unwrap();
            let ptz = truth.camera(CameraRole::Main).ptz;
            let j = judge.judge(sequence, ptz).unwrap();
            same.add(j.iou, j.pan_error_deg);
            let mut shifted = ptz;
            shifted.pan_deg += 10.0;
            let j = off.judge(sequence, shifted).unwrap();
            assert!((j.pan_error_deg - 10.0).abs() < 1e-9, "{j:?}");
            wrong.add(j.iou, j.pan_error_deg);
        }
        // Same mount, same pose: the same footprint.
        assert!(same.iou_mean().unwrap() > 0.999, "{same:?}");
        assert_eq!(same.good_share(), Some(1.0));
        // Ten degrees of pan at 100 m moves the view about 18 m: well under the target.
        assert!(wrong.iou_mean().unwrap() < 0.75, "{wrong:?}");
        // Not finite, or older than the last frame judged: not judged.
        let nan = PtzState {
            pan_deg: f64::NAN,
            ..truth.camera(CameraRole::Main).ptz
        };
        assert_eq!(judge.judge(600, nan), None);
        assert_eq!(judge.judge(10, truth.camera(CameraRole::Main).ptz), None);
    }

    #[test]
    fn a_tight_robot_is_judged_against_the_tight_operator() {
        let text = format!(
            "{}policy_style = \"tight\"\n",
            "camera = \"tight\"\n[source]\nuri = \"sim\"\nwidth = 64\nheight = 36\nfps = 25\nseed = 4\nfeed = \"master\"\n[control]\nmode = \"policy\"\npolicy_path = \"t.policy\"\nrobot_mount_m = [-6.0, -58.0, 9.0]\n"
        );
        let config = PipelineConfig::parse(&text, std::path::Path::new("judge.toml")).unwrap();
        let sim = SimConfig::from_source(&config.source).unwrap();
        let mut truth = SimFeed::new(&sim).unwrap();
        let mut judge = FramingJudge::of_pipeline(&config).unwrap().unwrap();
        let (mut tight, mut main) = (FramingCounts::default(), FramingCounts::default());
        let mut as_wide = FramingJudge::of_pipeline(
            &PipelineConfig::parse(
                &text.replace("policy_style = \"tight\"\n", ""),
                std::path::Path::new("judge.toml"),
            )
            .unwrap(),
        )
        .unwrap()
        .unwrap();
        for sequence in (0..500).step_by(5) {
            truth.advance_to(sequence).unwrap();
            let ptz = truth.camera(CameraRole::Tight).ptz;
            let j = judge.judge(sequence, ptz).unwrap();
            tight.add(j.iou, j.pan_error_deg);
            let j = as_wide.judge(sequence, ptz).unwrap();
            main.add(j.iou, j.pan_error_deg);
        }
        // The tight operator's own pose from his mount: his footprint.
        assert!(tight.iou_mean().unwrap() > 0.999, "{tight:?}");
        // The same pose judged against the main camera's wide view: far from it.
        assert!(main.iou_mean().unwrap() < 0.5, "{main:?}");
    }
}
