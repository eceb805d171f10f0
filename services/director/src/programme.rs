//! The director live: one step a frame, the camera on air, since when, and why.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::model::{DirectorModel, MIN_SHOT_S, Profile};

/// The camera on air after a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnAir {
    /// The camera (a state of the model); `None` when every camera is down.
    pub camera: Option<usize>,
    /// When its shot began, seconds.
    pub since_s: f64,
    /// Whether this step cut to it.
    pub cut: bool,
    /// Why: the chance the model gave the cut to it from the camera before, given the
    /// ball's zone (1 for the first shot, and for the only camera up).
    pub probability: f64,
    /// The ball's zone the cut was chosen in.
    pub zone: Option<usize>,
}

/// The director: which camera is on air, frame by frame.
#[derive(Debug, Clone)]
pub struct Director {
    model: DirectorModel,
    profile: Profile,
    rng: ChaCha8Rng,
    on_air: OnAir,
    ends_s: f64,
}

impl Director {
    /// A director with `profile`'s shot lengths, opening on the main camera at `t_s`.
    pub fn new(model: DirectorModel, profile: &str, seed: u64, t_s: f64) -> Option<Self> {
        let profile = model.profile(profile)?.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let main = model.main;
        let ends_s = t_s + profile.draw(main, &mut rng)?;
        Some(Self {
            rng,
            on_air: OnAir {
                camera: Some(main),
                since_s: t_s,
                cut: true,
                probability: 1.0,
                zone: None,
            },
            ends_s,
            model,
            profile,
        })
    }

    pub fn model(&self) -> &DirectorModel {
        &self.model
    }

    pub fn on_air(&self) -> OnAir {
        self.on_air
    }

    /// The camera on air at `t_s` (steps go forward in time), with the ball in `zone` and
    /// `up[c]` whether camera `c`'s pipeline runs: a shot ends when its drawn length is
    /// reached, or at once when its camera goes down; the next is drawn from the model's
    /// transitions among the cameras up. No shot of a camera that stays up is cut before
    /// [`MIN_SHOT_S`].
    pub fn step(&mut self, t_s: f64, zone: Option<usize>, up: &[bool]) -> OnAir {
        let is_up = |c: usize| up.get(c).copied().unwrap_or(false);
        self.on_air.cut = false;
        let current = self.on_air.camera;
        let down = current.is_none_or(|c| !is_up(c));
        if !down && (t_s < self.ends_s || t_s - self.on_air.since_s < MIN_SHOT_S) {
            return self.on_air;
        }
        let from = current.unwrap_or(self.model.main);
        let mut chances = self.model.transition(from, zone);
        for (c, p) in chances.iter_mut().enumerate() {
            if !is_up(c) || self.profile.shot_lengths_s[c].is_empty() {
                *p = 0.0;
            }
        }
        let total: f64 = chances.iter().sum();
        let next = if total > 0.0 {
            let mut roll = self.rng.r#gen::<f64>() * total;
            let mut pick = None;
            for (c, p) in chances.iter().enumerate() {
                if *p > 0.0 {
                    pick = Some((c, *p / total));
                    if roll < *p {
                        break;
                    }
                    roll -= *p;
                }
            }
            pick
        } else if !down {
            // Nowhere to cut to: the shot goes on.
            None
        } else {
            // The camera on air went down and the model knows no cut from it to one up: the
            // main camera if it is up, else any camera up.
            std::iter::once(self.model.main)
                .chain(0..self.model.states.len())
                .find(|c| is_up(*c) && !self.profile.shot_lengths_s[*c].is_empty())
                .map(|c| (c, 1.0))
        };
        match next {
            Some((camera, probability)) => {
                self.ends_s = t_s
                    + self
                        .profile
                        .draw(camera, &mut self.rng)
                        .unwrap_or(MIN_SHOT_S);
                self.on_air = OnAir {
                    camera: Some(camera),
                    since_s: t_s,
                    cut: current != Some(camera),
                    probability,
                    zone,
                };
            }
            None if down => {
                self.on_air = OnAir {
                    camera: None,
                    since_s: t_s,
                    cut: current.is_some(),
                    probability: 1.0,
                    zone,
                };
            }
            None => {
                self.ends_s = t_s + self.profile.draw(from, &mut self.rng).unwrap_or(MIN_SHOT_S);
            }
        }
        self.on_air
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::broadcast::BroadcastRuns;
    use crate::model::{Labelled, Provenance};

    /// A model learnt from a made-up cut: main 4 s, then behind-goal (state 2) when the ball
    /// is in zone 0 and tight (state 1) elsewhere, 2 s each, back to main.
    fn model() -> DirectorModel {
        let fps = 10.0;
        let (mut on_air, mut zone) = (Vec::new(), Vec::new());
        for k in 0..200 {
            let left = k % 2 == 0;
            for _ in 0..40 {
                on_air.push(0);
                zone.push(Some(if left { 0 } else { 5 }));
            }
            for _ in 0..20 {
                on_air.push(if left { 2 } else { 1 });
                zone.push(Some(if left { 0 } else { 5 }));
            }
        }
        let provenance = Provenance {
            seeds: vec![],
            secs_per_match: 0.0,
            sim_shots: 0,
            broadcast_file: String::new(),
            broadcast_runs_on: 1,
            broadcast_runs_off: 1,
            labels: "truth".into(),
        };
        DirectorModel::learn(
            vec!["main".into(), "tight".into(), "behind-goal".into()],
            0,
            &[Labelled { fps, on_air, zone }],
            &BroadcastRuns {
                on_s: vec![9.0, 10.0],
                off_s: vec![3.0],
            },
            provenance,
        )
        .unwrap()
    }

    #[test]
    fn the_learnt_transitions_follow_the_ball() {
        let m = model();
        let from_main_left = m.transition(0, Some(0));
        assert!(from_main_left[2] > 0.95, "{from_main_left:?}");
        let from_main_mid = m.transition(0, Some(5));
        assert!(from_main_mid[1] > 0.95, "{from_main_mid:?}");
        // A zone never seen falls back on the pooled cuts: half each.
        let unseen = m.transition(0, Some(8));
        assert!((unseen[1] - 0.5).abs() < 0.01, "{unseen:?}");
        assert_eq!(m.transition(1, Some(5))[0], 1.0);
        assert_eq!(m.transition(0, Some(0))[0], 0.0);
        let mean = m.profile("simulator").unwrap().mean_s(0).unwrap();
        assert!((mean - 4.0).abs() < 1e-9, "{mean}");
    }

    #[test]
    fn shots_last_as_learnt_and_cut_where_the_ball_is() {
        let mut d = Director::new(model(), "simulator", 7, 0.0).unwrap();
        let up = [true; 3];
        let mut on_air = Vec::new();
        for frame in 0..3000 {
            let t = f64::from(frame) * 0.1;
            let zone = Some(if t < 150.0 { 0 } else { 5 });
            on_air.push(d.step(t, zone, &up).camera.unwrap());
        }
        let runs = crate::score::runs(&on_air, 10.0);
        for r in &runs[..runs.len() - 1] {
            let want = if r.state == 0 { 4.0 } else { 2.0 };
            assert!((r.length_s - want).abs() < 0.11, "{r:?}");
        }
        assert!(runs.iter().any(|r| r.state == 2));
        assert!(runs.iter().any(|r| r.state == 1));
        let early_tight = crate::score::runs(&on_air[..1400], 10.0)
            .iter()
            .any(|r| r.state == 1);
        assert!(!early_tight, "tight cut to with the ball by the left goal");
    }

    #[test]
    fn a_camera_down_is_never_on_air() {
        let mut d = Director::new(model(), "simulator", 7, 0.0).unwrap();
        let up = [true, false, false];
        for frame in 0..600 {
            let t = f64::from(frame) * 0.1;
            assert_eq!(d.step(t, Some(5), &up).camera, Some(0));
        }
        // The main camera goes down mid-shot: the cut is at once, to a camera up.
        let on = d.step(60.0, Some(5), &[false, true, false]);
        assert_eq!(on.camera, Some(1));
        assert!(on.cut);
        let none = d.step(60.1, Some(5), &[false, false, false]);
        assert_eq!(none.camera, None);
        let back = d.step(60.2, Some(5), &[true, false, false]);
        assert_eq!(back.camera, Some(0));
    }
}
