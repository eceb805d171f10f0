//! The director live: one step a frame, the camera on air, since when, and why.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::game::{AreaWatch, zone_of};
use crate::model::{DirectorModel, MIN_SHOT_S, Profile};

/// Why the camera on air is on air.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Why {
    /// The programme opened on it.
    Opening,
    /// The shot before reached its drawn length.
    ShotEnded,
    /// Play entered a penalty area (an index of [`crate::game::AREAS`]).
    PlayEntered(usize),
    /// The camera on air before went down.
    CameraDown,
    /// No camera is up.
    NoneUp,
}

impl Why {
    pub fn name(self) -> &'static str {
        match self {
            Why::Opening => "opening",
            Why::ShotEnded => "drawn",
            Why::PlayEntered(0) => "play entered the left area",
            Why::PlayEntered(_) => "play entered the right area",
            Why::CameraDown => "down",
            Why::NoneUp => "none up",
        }
    }
}

/// The camera on air after a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnAir {
    /// The camera (a state of the model); `None` when every camera is down.
    pub camera: Option<usize>,
    /// When its shot began, seconds.
    pub since_s: f64,
    /// Whether this step cut to it.
    pub cut: bool,
    /// The chance the model gave the cut to it from the camera before, given the ball's
    /// zone or play entering an area (1 for the first shot, and for the only camera up).
    pub probability: f64,
    /// The ball's zone the cut was chosen in.
    pub zone: Option<usize>,
    pub why: Why,
}

/// The director: which camera is on air, frame by frame.
#[derive(Debug, Clone)]
pub struct Director {
    model: DirectorModel,
    profile: Profile,
    rng: ChaCha8Rng,
    on_air: OnAir,
    ends_s: f64,
    areas: AreaWatch,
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
                why: Why::Opening,
            },
            ends_s,
            areas: AreaWatch::default(),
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

    /// The camera on air at `t_s` (steps go forward in time), with the ball at `ball`
    /// (`[x, y]` metres on the pitch, `None`: not seen) and `up[c]` whether camera `c`'s
    /// pipeline runs. A shot ends when its drawn length is reached, when play enters a
    /// penalty area and the profile cuts there more often than not ([`Profile::area_cut`]),
    /// or at once when its camera goes down; at its end the next is drawn from the model's
    /// transitions among the cameras up. No shot of a camera that stays up is cut before
    /// [`MIN_SHOT_S`].
    pub fn step(&mut self, t_s: f64, ball: Option<[f64; 2]>, up: &[bool]) -> OnAir {
        let is_up = |c: usize| up.get(c).copied().unwrap_or(false);
        let zone = zone_of(ball.map(|b| b[0]));
        let entered = self.areas.step(ball);
        self.on_air.cut = false;
        let current = self.on_air.camera;
        let down = current.is_none_or(|c| !is_up(c));
        let on_air_s = t_s - self.on_air.since_s;
        if !down
            && let (Some(from), Some(area)) = (current, entered)
            && let Some((to, chance)) = self.profile.area_cut(from, area, on_air_s)
            && is_up(to)
            && !self.profile.shot_lengths_s[to].is_empty()
        {
            return self.put_on_air(to, t_s, current, chance, zone, Why::PlayEntered(area));
        }
        if !down && (t_s < self.ends_s || on_air_s < MIN_SHOT_S) {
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
                let why = if down {
                    Why::CameraDown
                } else {
                    Why::ShotEnded
                };
                self.put_on_air(camera, t_s, current, probability, zone, why);
            }
            None if down => {
                self.on_air = OnAir {
                    camera: None,
                    since_s: t_s,
                    cut: current.is_some(),
                    probability: 1.0,
                    zone,
                    why: Why::NoneUp,
                };
            }
            None => {
                self.ends_s = t_s + self.profile.draw(from, &mut self.rng).unwrap_or(MIN_SHOT_S);
            }
        }
        self.on_air
    }

    /// Puts `camera` on air at `t_s` for a length drawn from its shots.
    fn put_on_air(
        &mut self,
        camera: usize,
        t_s: f64,
        current: Option<usize>,
        probability: f64,
        zone: Option<usize>,
        why: Why,
    ) -> OnAir {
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
            why,
        };
        self.on_air
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::broadcast::BroadcastRuns;
    use crate::model::{Labelled, Provenance};

    /// The ball in `zone`, by the touchline (outside the penalty areas).
    fn in_zone(zone: usize) -> Option<[f64; 2]> {
        Some([-52.5 + 10.5 * (zone as f64 + 0.5), 30.0])
    }

    /// A model learnt from a made-up cut: main 4 s, then behind-goal (state 2) when the ball
    /// is in zone 0 and tight (state 1) elsewhere, 2 s each, back to main.
    fn model() -> DirectorModel {
        let fps = 10.0;
        let (mut on_air, mut ball) = (Vec::new(), Vec::new());
        for k in 0..200 {
            let left = k % 2 == 0;
            for _ in 0..40 {
                on_air.push(0);
                ball.push(in_zone(if left { 0 } else { 5 }));
            }
            for _ in 0..20 {
                on_air.push(if left { 2 } else { 1 });
                ball.push(in_zone(if left { 0 } else { 5 }));
            }
        }
        learnt(Labelled {
            fps,
            on_air,
            ball,
            entry_lag_s: 0.0,
        })
    }

    fn provenance() -> Provenance {
        Provenance {
            seeds: vec![],
            secs_per_match: 0.0,
            sim_shots: 0,
            broadcast_file: String::new(),
            broadcast_runs_on: 1,
            broadcast_runs_off: 1,
            labels: "truth".into(),
        }
    }

    fn learnt(rec: Labelled) -> DirectorModel {
        learning(rec).unwrap()
    }

    fn learning(rec: Labelled) -> Result<DirectorModel, crate::ModelError> {
        DirectorModel::learn(
            vec!["main".into(), "tight".into(), "behind-goal".into()],
            0,
            &[rec],
            &BroadcastRuns {
                on_s: vec![9.0, 10.0],
                off_s: vec![3.0],
                entries: Vec::new(),
            },
            provenance(),
        )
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
            let ball = in_zone(if t < 150.0 { 0 } else { 5 });
            on_air.push(d.step(t, ball, &up).camera.unwrap());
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
            assert_eq!(d.step(t, in_zone(5), &up).camera, Some(0));
        }
        // The main camera goes down mid-shot: the cut is at once, to a camera up.
        let on = d.step(60.0, in_zone(5), &[false, true, false]);
        assert_eq!(on.camera, Some(1));
        assert!(on.cut);
        assert_eq!(on.why, Why::CameraDown);
        let none = d.step(60.1, in_zone(5), &[false, false, false]);
        assert_eq!(none.camera, None);
        let back = d.step(60.2, in_zone(5), &[true, false, false]);
        assert_eq!(back.camera, Some(0));
    }

    /// A made-up cut where play enters the left area during each main shot of 8 s, 3 s into
    /// it; at three entries of four the director cuts behind the goal (state 2) at once, for
    /// 2 s; the other main shots end at 8 s, cut to tight (state 1) for 2 s.
    fn area_model() -> DirectorModel {
        learnt(area_recording(0))
    }

    /// [`area_model`]'s recording, with the ball seen entering `late` frames after it did
    /// (as vision places it), the recording saying by how much it may be late.
    fn area_recording(late: usize) -> Labelled {
        let fps = 10.0;
        let (mut on_air, mut ball) = (Vec::new(), Vec::new());
        let outside = Some([-30.0, 0.0]);
        let inside = Some([-45.0, 0.0]);
        for k in 0..100 {
            let cut_there = k % 4 != 3;
            for f in 0..80 {
                if cut_there && f >= 30 {
                    break;
                }
                on_air.push(0);
                ball.push(if f < 30 + late { outside } else { inside });
            }
            for f in 0..20 {
                on_air.push(if cut_there { 2 } else { 1 });
                let seen_inside = (late..10).contains(&f);
                ball.push(if cut_there && seen_inside {
                    inside
                } else {
                    outside
                });
            }
        }
        Labelled {
            fps,
            on_air,
            ball,
            entry_lag_s: late as f64 / fps,
        }
    }

    /// Play seen entering 0.2 s late, after the cut it made: put down to the entry all the
    /// same when the recording says its entries may be that late, and learnt as from the
    /// truth; taken as an entry on the camera cut to, with no cut, when it does not.
    #[test]
    fn a_cut_just_before_play_is_seen_entering_is_put_down_to_the_entry() {
        let truth = area_model();
        let late = learnt(area_recording(2));
        assert_eq!(
            late.profile("simulator").unwrap().area_cuts,
            truth.profile("simulator").unwrap().area_cuts
        );
        let mut unsaid = area_recording(2);
        unsaid.entry_lag_s = 0.0;
        let unsaid = learnt(unsaid);
        let left = &unsaid.profile("simulator").unwrap().area_cuts[0];
        assert_eq!(left.entries[0], 25, "{left:?}");
        assert_eq!(left.cuts[0][2], 0.0, "{left:?}");
        // The other 75 were seen 0.2 s into behind-goal shots: too young to count.
        assert_eq!(left.entries[2], 0, "{left:?}");
        for bad in [-0.1, 1.5, f64::NAN, f64::INFINITY] {
            let mut rec = area_recording(2);
            rec.entry_lag_s = bad;
            let err = learning(rec).unwrap_err().to_string();
            assert!(
                err.contains("late") && err.contains("0 to 1"),
                "{bad}: {err}"
            );
        }
    }

    #[test]
    fn cuts_at_play_entering_an_area_are_learnt_apart() {
        let m = area_model();
        let sim = m.profile("simulator").unwrap();
        let left = &sim.area_cuts[0];
        assert!((left.after_s[0] - 3.0).abs() < 1e-9, "{:?}", left.after_s);
        assert_eq!(left.after_s[1], MIN_SHOT_S, "no cut from tight seen");
        // The first main shot opens the recording: its entry is counted, its length is not.
        assert_eq!(left.entries[0], 100);
        assert_eq!(left.cuts[0][2], 75.0);
        assert_eq!(sim.area_cuts[1].entries.iter().sum::<u64>(), 0);
        let (to, chance) = sim.area_cut(0, 0, 3.0).unwrap();
        assert_eq!(to, 2);
        assert!((chance - 0.75).abs() < 0.01, "{chance}");
        assert_eq!(
            sim.area_cut(0, 0, 2.9),
            None,
            "a shot younger than any cut there"
        );
        assert_eq!(
            sim.area_cut(1, 0, 5.0),
            None,
            "never seen on air at an entry"
        );
        // The broadcast's profile has the broadcast's entries: none here, so no cut.
        let broadcast = m.profile("broadcast").unwrap();
        assert_eq!(broadcast.area_cut(0, 0, 3.0), None);
        // The main shots cut by play are not counted as cuts at a shot's end: those all go
        // to the tight camera.
        assert_eq!(m.transition(0, Some(2))[1], 1.0);
        // Nor do they make the main camera's shots look short: its complete shots are 8 s.
        assert_eq!(sim.shots_cut_by_play[0], 74);
        assert!((sim.mean_s(0).unwrap() - 8.0).abs() < 1e-9);
    }

    #[test]
    fn the_broadcasts_cut_aways_at_an_entry_are_its_profiles() {
        use crate::broadcast::BroadcastEntry;
        let entry = |cut_away| BroadcastEntry {
            area: 1,
            on_air_s: 4.0,
            cut_away,
        };
        let runs = |entries| BroadcastRuns {
            on_s: vec![9.0, 10.0],
            off_s: vec![3.0],
            entries,
        };
        let learn = |runs: &BroadcastRuns| {
            DirectorModel::learn(
                vec!["main".into(), "tight".into(), "behind-goal".into()],
                0,
                &[Labelled {
                    fps: 10.0,
                    on_air: [1; 20].into_iter().chain([0; 50]).chain([1; 20]).collect(),
                    ball: vec![in_zone(5); 90],
                    entry_lag_s: 0.0,
                }],
                runs,
                provenance(),
            )
            .unwrap()
        };
        // Cut away at 3 entries of 5: a cut, shared between the two other cameras.
        let m = learn(&runs(vec![
            entry(true),
            entry(true),
            entry(false),
            entry(true),
            entry(false),
        ]));
        let b = m.profile("broadcast").unwrap();
        assert_eq!(b.area_cuts[1].entries, vec![5, 0, 0]);
        assert_eq!(b.area_cuts[1].cuts[0], vec![0.0, 1.5, 1.5]);
        assert_eq!(b.area_cut(0, 1, 4.0), Some((1, 0.3)));
        assert_eq!(m.profile("simulator").unwrap().area_cut(0, 1, 4.0), None);
        // Cut away at 2 of 5: no cut.
        let m = learn(&runs(vec![
            entry(true),
            entry(true),
            entry(false),
            entry(false),
            entry(false),
        ]));
        assert_eq!(m.profile("broadcast").unwrap().area_cut(0, 1, 4.0), None);
    }

    #[test]
    fn an_entry_just_before_a_shots_end_is_not_taken_for_its_cause() {
        // Main 4 s, tight 2 s; play enters the left area 1.9 s into each tight shot, and the
        // shot ends 0.1 s later, at its length, as every tight shot does.
        let (mut on_air, mut ball) = (Vec::new(), Vec::new());
        for _ in 0..50 {
            for _ in 0..40 {
                on_air.push(0);
                ball.push(Some([-30.0, 0.0]));
            }
            for f in 0..20 {
                on_air.push(1);
                ball.push(Some(if f < 19 { [-30.0, 0.0] } else { [-45.0, 0.0] }));
            }
        }
        let m = learnt(Labelled {
            fps: 10.0,
            on_air,
            ball,
            entry_lag_s: 0.0,
        });
        let sim = m.profile("simulator").unwrap();
        let left = &sim.area_cuts[0];
        // Every entry was followed by a cut within the window (but the recording's last)...
        assert_eq!(left.cuts[1][0], left.entries[1] as f64 - 1.0);
        assert!(left.entries[1] >= 48, "{left:?}");
        // ...which the tight shots' length alone explains: no cut for play entering.
        assert!(
            (left.by_length[1] - left.entries[1] as f64).abs() < 1e-9,
            "{left:?}"
        );
        assert_eq!(sim.area_cut(1, 0, 1.9), None);
    }

    #[test]
    fn play_entering_the_area_is_cut_to_once_the_shot_is_old_enough() {
        let up = [true; 3];
        let (outside, inside) = (Some([-30.0, 0.0]), Some([-45.0, 0.0]));
        let mut d = Director::new(area_model(), "simulator", 3, 0.0).unwrap();
        d.step(0.0, outside, &up);
        // 2 s into the opening shot (younger than 3 s): no cut.
        let young = d.step(2.0, inside, &up);
        assert_eq!((young.camera, young.cut), (Some(0), false));
        // Out and in again at 3.5 s: cut behind the goal, saying why.
        d.step(3.4, outside, &up);
        let cut = d.step(3.5, inside, &up);
        assert_eq!(
            (cut.camera, cut.cut, cut.why),
            (Some(2), true, Why::PlayEntered(0))
        );
        assert!((cut.probability - 0.75).abs() < 0.01);
        // The behind-goal camera down: no cut to it at an entry.
        let mut d = Director::new(area_model(), "simulator", 3, 0.0).unwrap();
        d.step(3.4, outside, &up);
        let held = d.step(3.5, inside, &[true, true, false]);
        assert_eq!((held.camera, held.cut), (Some(0), false));
    }

    #[test]
    fn kaplan_meier_hands_a_cut_short_shots_weight_to_longer_ones() {
        let mut m = area_model();
        let p = m
            .profiles
            .iter_mut()
            .find(|p| p.name == "simulator")
            .unwrap();
        // Lengths 1, 2, 3 s seen to their end; one cut short at 1.5 s: 1 s keeps 1/4, the
        // quarter of the cut-short one goes a half each to 2 and 3 s.
        *p = Profile::weighed("simulator", vec![vec![3.0, 1.0, 2.0]], &[vec![1.5]], &[]);
        assert_eq!(p.shot_lengths_s[0], vec![1.0, 2.0, 3.0]);
        let w = &p.shot_weights[0];
        assert!(
            (w[0] - 0.25).abs() < 1e-12 && (w[1] - 0.375).abs() < 1e-12,
            "{w:?}"
        );
        assert!((p.mean_s(0).unwrap() - (0.25 + 0.75 + 1.125)).abs() < 1e-12);
        // Draws follow the weights, each length at its cumulative weight.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 40_000;
        let under_2 = (0..n)
            .filter(|_| p.draw(0, &mut rng).unwrap() < 2.0)
            .count();
        let share = under_2 as f64 / n as f64;
        // Length i sits at (C_i - w_0) / (1 - w_0): 2 s at 0.375 / 0.75 = 0.5.
        assert!((share - 0.5).abs() < 0.01, "{share}");
        // Equal weights draw as before: the lengths are quantiles at even steps.
        let even = Profile::weighed("x", vec![vec![1.0, 2.0, 3.0, 4.0, 5.0]], &[], &[]);
        let under_2 = (0..n)
            .filter(|_| even.draw(0, &mut rng).unwrap() < 2.0)
            .count();
        assert!((under_2 as f64 / n as f64 - 0.25).abs() < 0.01);
    }
}
