//! The director: cuts between the broadcast cameras as a match director does. Each shot lasts
//! a time typical of its camera; the next camera depends on the play (a tight shot of the
//! player on the ball, the camera behind the goal when play is near it, a crowd shot now and
//! then) and the wide camera is always the one returned to. Play entering the penalty area in
//! front of the behind-goal camera is cut to at once, more often than not, once the wide shot
//! has been on for [`AREA_CUT_AFTER_S`].

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::football::MatchState;
use pitchcam_messages::pitch::{End, penalty_area_of};

use crate::pitch::LENGTH_M;

/// The chance of a cut behind the goal when play enters the left penalty area on the wide shot.
pub const AREA_CUT_CHANCE: f64 = 0.7;
/// How long the wide shot must have been on before play entering the area cuts it, seconds.
pub const AREA_CUT_AFTER_S: f64 = 2.0;

/// Whether the ball (`[x, y]`, metres) is in the left penalty area, the one in front of the
/// behind-goal camera.
pub fn in_left_penalty_area(ball_m: [f64; 2]) -> bool {
    penalty_area_of(ball_m) == Some(End::Left)
}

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
    since: f64,
    shot_ends: f64,
    ball_in_area: bool,
}

impl Director {
    pub fn new(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xd1ec7);
        let (lo, hi) = CameraRole::Main.shot_secs();
        let shot_ends = rng.gen_range(lo..hi);
        Self {
            rng,
            on_air: CameraRole::Main,
            since: 0.0,
            shot_ends,
            ball_in_area: false,
        }
    }

    pub fn on_air(&self) -> CameraRole {
        self.on_air
    }

    /// The camera on air at `t_secs`, and whether this is a cut.
    pub fn step(&mut self, state: &MatchState, t_secs: f64) -> (CameraRole, bool) {
        let in_area = in_left_penalty_area([state.ball_m[0], state.ball_m[1]]);
        let entered = in_area && !self.ball_in_area;
        self.ball_in_area = in_area;
        if entered
            && self.on_air == CameraRole::Main
            && t_secs - self.since >= AREA_CUT_AFTER_S
            && self.rng.r#gen::<f64>() < AREA_CUT_CHANCE
        {
            return self.cut_to(CameraRole::BehindGoal, t_secs);
        }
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
        self.cut_to(next, t_secs)
    }

    /// Puts `next` on air at `t_secs` for a length drawn from its camera's.
    fn cut_to(&mut self, next: CameraRole, t_secs: f64) -> (CameraRole, bool) {
        let (lo, hi) = next.shot_secs();
        self.shot_ends = t_secs + self.rng.gen_range(lo..hi);
        let cut = next != self.on_air;
        if cut {
            self.since = t_secs;
        }
        self.on_air = next;
        (next, cut)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ball_at(x: f64, y: f64) -> MatchState {
        MatchState {
            time_secs: 0.0,
            people: Vec::new(),
            ball_m: [x, y, 0.0],
            carrier: None,
        }
    }

    /// Steps `d` at 25 fps from `from_s` to `to_s` with the ball at `ball`; the cuts made.
    fn run(d: &mut Director, ball: &MatchState, from_s: f64, to_s: f64) -> Vec<(f64, CameraRole)> {
        let mut cuts = Vec::new();
        let mut t = from_s;
        while t < to_s {
            let (on, cut) = d.step(ball, t);
            if cut {
                cuts.push((t, on));
            }
            t += 0.04;
        }
        cuts
    }

    #[test]
    fn the_area_is_the_left_one() {
        assert!(in_left_penalty_area([-50.0, 0.0]));
        assert!(in_left_penalty_area([-36.1, 20.0]));
        assert!(!in_left_penalty_area([-35.9, 0.0]));
        assert!(!in_left_penalty_area([-50.0, 20.2]));
        assert!(!in_left_penalty_area([50.0, 0.0]));
    }

    #[test]
    fn play_entering_the_area_cuts_behind_the_goal_more_often_than_not() {
        let (outside, inside) = (ball_at(-30.0, 0.0), ball_at(-45.0, 5.0));
        let (mut entries, mut cut_at_once) = (0, 0);
        for seed in 0..200 {
            let mut d = Director::new(seed);
            // The main camera opens; the ball waits outside until a wide shot has been on for
            // long enough, then enters.
            let mut t = 0.0;
            loop {
                run(&mut d, &outside, t, t + 0.04);
                t += 0.04;
                if d.on_air == CameraRole::Main && t - d.since >= AREA_CUT_AFTER_S + 0.1 {
                    break;
                }
            }
            entries += 1;
            let cuts = run(&mut d, &inside, t, t + 0.04);
            if cuts == [(t, CameraRole::BehindGoal)] {
                cut_at_once += 1;
            }
        }
        let share = f64::from(cut_at_once) / f64::from(entries);
        assert!((share - AREA_CUT_CHANCE).abs() < 0.1, "{share}");
    }

    #[test]
    fn a_young_wide_shot_is_not_cut_for_the_area() {
        let (outside, inside) = (ball_at(-30.0, 0.0), ball_at(-45.0, 5.0));
        for seed in 0..50 {
            let mut d = Director::new(seed);
            let mut t = 0.0;
            // Until a cut back to the main camera has just been made.
            loop {
                let cuts = run(&mut d, &outside, t, t + 0.04);
                t += 0.04;
                if cuts.last().is_some_and(|c| c.1 == CameraRole::Main) {
                    break;
                }
            }
            let cuts = run(&mut d, &inside, t, t + 0.04);
            assert!(cuts.is_empty(), "seed {seed}: {cuts:?} at {t}");
        }
    }
}
