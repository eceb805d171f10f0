//! The director: cuts between the broadcast cameras as a match director does. Each shot lasts
//! a time typical of its camera; the next camera depends on the play (a tight shot of the
//! player on the ball, the camera behind the goal when play is near it, a crowd shot now and
//! then) and the wide camera is always the one returned to.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::football::MatchState;
use crate::pitch::LENGTH_M;

/// The broadcast cameras.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum CameraRole {
    /// The main camera on the halfway line: the cameraman the robot imitates.
    Main,
    /// A tight camera on the player with the ball.
    Tight,
    /// Behind the left-hand goal.
    BehindGoal,
    /// A close-up of the crowd.
    Crowd,
}

impl CameraRole {
    pub const ALL: [CameraRole; 4] = [
        CameraRole::Main,
        CameraRole::Tight,
        CameraRole::BehindGoal,
        CameraRole::Crowd,
    ];

    pub fn name(self) -> &'static str {
        match self {
            CameraRole::Main => "main",
            CameraRole::Tight => "tight",
            CameraRole::BehindGoal => "behind-goal",
            CameraRole::Crowd => "crowd",
        }
    }

    /// Shot lengths this camera is held for, seconds.
    fn shot_secs(self) -> (f64, f64) {
        match self {
            CameraRole::Main => (6.0, 14.0),
            CameraRole::Tight => (2.5, 5.0),
            CameraRole::BehindGoal => (2.5, 4.5),
            CameraRole::Crowd => (1.5, 3.0),
        }
    }
}

/// The director's state.
#[derive(Debug, Clone)]
pub struct Director {
    rng: ChaCha8Rng,
    on_air: CameraRole,
    shot_ends: f64,
}

impl Director {
    pub fn new(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xd1ec7);
        let (lo, hi) = CameraRole::Main.shot_secs();
        let shot_ends = rng.gen_range(lo..hi);
        Self {
            rng,
            on_air: CameraRole::Main,
            shot_ends,
        }
    }

    pub fn on_air(&self) -> CameraRole {
        self.on_air
    }

    /// The camera on air at `t_secs`, and whether this is a cut.
    pub fn step(&mut self, state: &MatchState, t_secs: f64) -> (CameraRole, bool) {
        if t_secs < self.shot_ends {
            return (self.on_air, false);
        }
        let next = if self.on_air != CameraRole::Main {
            CameraRole::Main
        } else {
            let near_left_goal = state.ball_m[0] < -LENGTH_M / 2.0 + 30.0;
            let roll: f64 = self.rng.r#gen();
            // The tight camera follows the player on the ball, or the ball in flight.
            if near_left_goal && roll < 0.45 {
                CameraRole::BehindGoal
            } else if roll < 0.55 {
                CameraRole::Tight
            } else if roll < 0.67 {
                CameraRole::Crowd
            } else {
                CameraRole::Main
            }
        };
        let (lo, hi) = next.shot_secs();
        self.shot_ends = t_secs + self.rng.gen_range(lo..hi);
        let cut = next != self.on_air;
        self.on_air = next;
        (next, cut)
    }
}
