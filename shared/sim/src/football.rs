//! The match: 22 players, the officials and the ball. A seeded synthetic game is the default
//! (possession, dribbles, passes and shots; a team shape that follows the ball; pressing;
//! footballers' speeds), and recorded tracking data can be replayed instead (`replay.rs`).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::pitch::{GOAL_HALF_WIDTH_M, LENGTH_M, WIDTH_M};

/// Which side a person is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    Home,
    Away,
    Official,
}

/// One person on the pitch.
#[derive(Debug, Clone, PartialEq)]
pub struct Person {
    /// Stable id, 1-based, over the whole match.
    pub id: u32,
    pub side: Side,
    pub number: u32,
    pub goalkeeper: bool,
    pub position_m: [f64; 2],
    pub velocity_mps: [f64; 2],
}

/// Everything on the pitch at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct MatchState {
    pub time_secs: f64,
    pub people: Vec<Person>,
    /// Ball position, metres (z up).
    pub ball_m: [f64; 3],
    /// Index into `people` of the player in possession, if any.
    pub carrier: Option<usize>,
}

impl MatchState {
    /// Players (not officials), with their indices.
    pub fn players(&self) -> impl Iterator<Item = (usize, &Person)> {
        self.people
            .iter()
            .enumerate()
            .filter(|(_, p)| p.side != Side::Official)
    }
}

/// Step of the synthetic game's simulation, seconds.
const DT: f64 = 0.02;
const SPRINT_MPS: f64 = 7.5;
const JOG_MPS: f64 = 4.0;
const DRIBBLE_MPS: f64 = 4.5;
const ACCEL_MPS2: f64 = 4.0;

/// Base 4-4-2 slots, in metres from the centre spot, for a team attacking towards +x.
const SLOTS: [[f64; 2]; 11] = [
    [-49.0, 0.0],
    [-34.0, -22.0],
    [-36.0, -8.0],
    [-36.0, 8.0],
    [-34.0, 22.0],
    [-16.0, -24.0],
    [-18.0, -8.0],
    [-18.0, 8.0],
    [-16.0, 24.0],
    [-2.0, -8.0],
    [-2.0, 8.0],
];

#[derive(Debug, Clone, Copy, PartialEq)]
enum Ball {
    /// At a player's feet.
    Held { carrier: usize, release_at: f64 },
    /// In the air or rolling from `from` to `to`, arriving at `arrive_at`; `to_player` is the
    /// intended receiver.
    Flying {
        from: [f64; 3],
        to: [f64; 2],
        start: f64,
        arrive_at: f64,
        loft_m: f64,
        to_player: Option<usize>,
    },
}

/// A seeded synthetic football game.
#[derive(Debug, Clone)]
pub struct SyntheticMatch {
    rng: ChaCha8Rng,
    state: MatchState,
    ball: Ball,
}

fn attack_dir(side: Side) -> f64 {
    if side == Side::Home { 1.0 } else { -1.0 }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

impl SyntheticMatch {
    pub fn new(seed: u64) -> Self {
        let mut people = Vec::with_capacity(25);
        for (side, numbers) in [(Side::Home, 1..=11), (Side::Away, 1..=11)] {
            for (slot, number) in SLOTS.iter().zip(numbers) {
                let d = attack_dir(side);
                people.push(Person {
                    id: people.len() as u32 + 1,
                    side,
                    number,
                    goalkeeper: number == 1,
                    position_m: [slot[0] * d * 0.9, slot[1] * d],
                    velocity_mps: [0.0, 0.0],
                });
            }
        }
        for (number, position_m) in [
            (1, [-5.0, -10.0]),
            (2, [0.0, -WIDTH_M / 2.0 - 1.0]),
            (3, [0.0, WIDTH_M / 2.0 + 1.0]),
        ] {
            people.push(Person {
                id: people.len() as u32 + 1,
                side: Side::Official,
                number,
                goalkeeper: false,
                position_m,
                velocity_mps: [0.0, 0.0],
            });
        }
        // Kick-off: home's first forward has the ball on the centre spot.
        let carrier = 9;
        people[carrier].position_m = [0.0, 0.0];
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let release_at = rng.gen_range(0.5..1.5);
        Self {
            rng,
            state: MatchState {
                time_secs: 0.0,
                people,
                ball_m: [0.0, 0.0, 0.11],
                carrier: Some(carrier),
            },
            ball: Ball::Held {
                carrier,
                release_at,
            },
        }
    }

    /// The state at `t_secs`; time only moves forward (an earlier time returns the current state).
    pub fn advance_to(&mut self, t_secs: f64) -> &MatchState {
        while self.state.time_secs + DT / 2.0 <= t_secs {
            self.step();
        }
        &self.state
    }

    pub fn state(&self) -> &MatchState {
        &self.state
    }

    fn step(&mut self) {
        let t = self.state.time_secs + DT;
        self.update_ball(t);
        self.move_people();
        self.state.time_secs = t;
    }

    fn update_ball(&mut self, t: f64) {
        match self.ball {
            Ball::Held {
                carrier,
                release_at,
            } => {
                let p = &self.state.people[carrier];
                let speed = (p.velocity_mps[0].powi(2) + p.velocity_mps[1].powi(2))
                    .sqrt()
                    .max(1e-6);
                let ahead = 0.6 / speed;
                self.state.ball_m = [
                    p.position_m[0] + p.velocity_mps[0] * ahead,
                    p.position_m[1] + p.velocity_mps[1] * ahead,
                    0.11,
                ];
                self.state.carrier = Some(carrier);
                if t >= release_at {
                    self.release(carrier, t);
                }
            }
            Ball::Flying {
                from,
                to,
                start,
                arrive_at,
                loft_m,
                to_player,
            } => {
                let f = ((t - start) / (arrive_at - start)).clamp(0.0, 1.0);
                let z = 0.11 + loft_m * 4.0 * f * (1.0 - f);
                self.state.ball_m = [
                    from[0] + (to[0] - from[0]) * f,
                    from[1] + (to[1] - from[1]) * f,
                    z,
                ];
                self.state.carrier = None;
                if f >= 1.0 {
                    self.arrive(to, to_player, t);
                }
            }
        }
    }

    /// The carrier passes or shoots.
    fn release(&mut self, carrier: usize, t: f64) {
        let people = &self.state.people;
        let me = &people[carrier];
        let d = attack_dir(me.side);
        let goal = [d * LENGTH_M / 2.0, 0.0];
        let from = self.state.ball_m;
        if dist(me.position_m, goal) < 24.0 && self.rng.gen_bool(0.35) {
            let aim = [
                goal[0],
                self.rng.gen_range(-GOAL_HALF_WIDTH_M..GOAL_HALF_WIDTH_M),
            ];
            let flight = dist([from[0], from[1]], aim) / 25.0;
            let keeper = people
                .iter()
                .position(|p| p.goalkeeper && p.side != me.side);
            self.ball = Ball::Flying {
                from,
                to: aim,
                start: t,
                arrive_at: t + flight,
                loft_m: 1.0,
                to_player: keeper,
            };
            return;
        }
        // Pass: prefer teammates ahead and not marked, within reach.
        let mut best = None;
        let mut best_score = f64::MIN;
        for (i, p) in people.iter().enumerate() {
            if i == carrier || p.side != me.side {
                continue;
            }
            let range = dist(me.position_m, p.position_m);
            if !(6.0..=45.0).contains(&range) {
                continue;
            }
            let gain = (p.position_m[0] - me.position_m[0]) * d;
            let marking = people
                .iter()
                .filter(|o| o.side != me.side && o.side != Side::Official)
                .map(|o| dist(o.position_m, p.position_m))
                .fold(f64::MAX, f64::min);
            let score =
                gain * 0.5 + marking.min(10.0) * 1.5 - range * 0.15 + self.rng.gen_range(0.0..6.0);
            if score > best_score {
                best_score = score;
                best = Some(i);
            }
        }
        let Some(receiver) = best else {
            self.ball = Ball::Held {
                carrier,
                release_at: t + 0.5,
            };
            return;
        };
        let target = people[receiver].position_m;
        let range = dist([from[0], from[1]], target);
        let (speed, loft_m) = if range > 28.0 {
            (20.0, range * 0.18)
        } else {
            (14.0, 0.0)
        };
        // Lead the receiver: aim where they will be.
        let flight = range / speed;
        let v = people[receiver].velocity_mps;
        let to = [
            target[0] + v[0] * flight * 0.5,
            target[1] + v[1] * flight * 0.5,
        ];
        self.ball = Ball::Flying {
            from,
            to: clamp_to_pitch(to),
            start: t,
            arrive_at: t + flight,
            loft_m,
            to_player: Some(receiver),
        };
    }

    /// The ball arrives: the intended receiver controls it, or whoever is nearest wins it.
    fn arrive(&mut self, at: [f64; 2], to_player: Option<usize>, t: f64) {
        let nearest = |people: &[Person], exclude: Option<Side>| {
            people
                .iter()
                .enumerate()
                .filter(|(_, p)| p.side != Side::Official && Some(p.side) != exclude)
                .min_by(|a, b| dist(a.1.position_m, at).total_cmp(&dist(b.1.position_m, at)))
                .map(|(i, _)| i)
        };
        let people = &self.state.people;
        let carrier = match to_player {
            Some(r) if dist(people[r].position_m, at) < 4.0 && self.rng.gen_bool(0.85) => r,
            Some(r) => nearest(people, None).unwrap_or(r),
            None => nearest(people, None).unwrap_or(0),
        };
        let hold = if people[carrier].goalkeeper {
            2.5
        } else {
            self.rng.gen_range(0.8..3.5)
        };
        self.ball = Ball::Held {
            carrier,
            release_at: t + hold,
        };
    }

    fn move_people(&mut self) {
        let ball = [self.state.ball_m[0], self.state.ball_m[1]];
        let people = &self.state.people;
        let carrier = match self.ball {
            Ball::Held { carrier, .. } => Some(carrier),
            Ball::Flying { .. } => None,
        };
        let receiver = match self.ball {
            Ball::Flying { to_player, to, .. } => to_player.map(|r| (r, to)),
            Ball::Held { .. } => None,
        };
        let in_possession = carrier
            .map(|c| people[c].side)
            .or(receiver.map(|(r, _)| people[r].side));
        // The nearest outfield player of the side without the ball presses it.
        let presser = people
            .iter()
            .enumerate()
            .filter(|(_, p)| {
                p.side != Side::Official && !p.goalkeeper && Some(p.side) != in_possession
            })
            .min_by(|a, b| dist(a.1.position_m, ball).total_cmp(&dist(b.1.position_m, ball)))
            .map(|(i, _)| i);
        let last_defender_x = |side: Side| {
            let mut xs: Vec<f64> = people
                .iter()
                .filter(|p| p.side == side)
                .map(|p| p.position_m[0] * attack_dir(side))
                .collect();
            xs.sort_by(f64::total_cmp);
            xs.get(1).copied().unwrap_or(0.0) * attack_dir(side)
        };
        let targets: Vec<([f64; 2], f64)> = people
            .iter()
            .enumerate()
            .map(|(i, p)| {
                if Some(i) == carrier {
                    let d = attack_dir(p.side);
                    let wander = (self.state.time_secs * 0.7 + i as f64).sin() * 6.0;
                    return (
                        [
                            p.position_m[0] + d * 10.0,
                            (p.position_m[1] + wander).clamp(-30.0, 30.0),
                        ],
                        DRIBBLE_MPS,
                    );
                }
                if let Some((r, to)) = receiver
                    && r == i
                {
                    return (to, SPRINT_MPS);
                }
                if Some(i) == presser {
                    return (ball, SPRINT_MPS);
                }
                match p.side {
                    Side::Official if p.number == 1 => {
                        ([ball[0] - 8.0, ball[1] - 12.0], SPRINT_MPS)
                    }
                    Side::Official => {
                        // Assistants follow the second-last defender on their touchline.
                        let (x, y) = if p.number == 2 {
                            (last_defender_x(Side::Away).max(0.0), -WIDTH_M / 2.0 - 1.0)
                        } else {
                            (last_defender_x(Side::Home).min(0.0), WIDTH_M / 2.0 + 1.0)
                        };
                        ([x, y], SPRINT_MPS)
                    }
                    side => (
                        shape_slot(p, side, ball, in_possession == Some(side)),
                        JOG_MPS,
                    ),
                }
            })
            .collect();
        for (p, (target, max_speed)) in self.state.people.iter_mut().zip(targets) {
            steer(p, clamp_to_pitch_wide(target), max_speed);
        }
    }
}

/// Where a player stands in the team shape: the slot shifted with the ball along the pitch,
/// drawn towards it across, pushed up when the team has the ball.
fn shape_slot(p: &Person, side: Side, ball: [f64; 2], attacking: bool) -> [f64; 2] {
    let d = attack_dir(side);
    let slot = SLOTS[(p.number as usize - 1).min(10)];
    if p.goalkeeper {
        return [
            d * (slot[0] + 3.0 + (ball[0] * d).max(0.0) * 0.08),
            (ball[1] * 0.15).clamp(-6.0, 6.0),
        ];
    }
    let push = if attacking { 12.0 } else { -2.0 };
    let x = d * (slot[0] * 0.75 + push) + ball[0] * 0.55;
    let y = slot[1] * 0.8 + ball[1] * 0.3;
    [x, y]
}

fn steer(p: &mut Person, target: [f64; 2], max_speed: f64) {
    let to = [target[0] - p.position_m[0], target[1] - p.position_m[1]];
    let distance = (to[0].powi(2) + to[1].powi(2)).sqrt();
    // Arrive: slow down within a couple of metres instead of overshooting.
    let speed = max_speed.min(distance * 1.5);
    let desired = if distance > 1e-6 {
        [to[0] / distance * speed, to[1] / distance * speed]
    } else {
        [0.0, 0.0]
    };
    let dv = [
        desired[0] - p.velocity_mps[0],
        desired[1] - p.velocity_mps[1],
    ];
    let dv_norm = (dv[0].powi(2) + dv[1].powi(2)).sqrt();
    let limit = ACCEL_MPS2 * DT;
    let scale = if dv_norm > limit {
        limit / dv_norm
    } else {
        1.0
    };
    p.velocity_mps = [
        p.velocity_mps[0] + dv[0] * scale,
        p.velocity_mps[1] + dv[1] * scale,
    ];
    p.position_m = [
        p.position_m[0] + p.velocity_mps[0] * DT,
        p.position_m[1] + p.velocity_mps[1] * DT,
    ];
}

fn clamp_to_pitch(p: [f64; 2]) -> [f64; 2] {
    [
        p[0].clamp(-LENGTH_M / 2.0 + 0.5, LENGTH_M / 2.0 - 0.5),
        p[1].clamp(-WIDTH_M / 2.0 + 0.5, WIDTH_M / 2.0 - 0.5),
    ]
}

/// Officials may stand just outside the lines.
fn clamp_to_pitch_wide(p: [f64; 2]) -> [f64; 2] {
    [
        p[0].clamp(-LENGTH_M / 2.0 - 1.5, LENGTH_M / 2.0 + 1.5),
        p[1].clamp(-WIDTH_M / 2.0 - 1.5, WIDTH_M / 2.0 + 1.5),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_plays_the_same_match() {
        let mut a = SyntheticMatch::new(5);
        let mut b = SyntheticMatch::new(5);
        assert_eq!(a.advance_to(30.0), b.advance_to(30.0));
        let mut c = SyntheticMatch::new(6);
        assert_ne!(a.state().people, c.advance_to(30.0).people);
    }

    #[test]
    fn the_match_has_22_players_three_officials_and_footballers_speeds() {
        let mut m = SyntheticMatch::new(1);
        let mut max_speed: f64 = 0.0;
        let mut ball_travel = 0.0;
        let mut last_ball = m.state().ball_m;
        let mut possession_changes = 0;
        let mut last_side = None;
        for step in 1..=3000 {
            let s = m.advance_to(step as f64 * DT);
            assert_eq!(s.players().count(), 22);
            assert_eq!(
                s.people.iter().filter(|p| p.side == Side::Official).count(),
                3
            );
            for p in &s.people {
                max_speed =
                    max_speed.max((p.velocity_mps[0].powi(2) + p.velocity_mps[1].powi(2)).sqrt());
                assert!(
                    p.position_m[0].abs() <= LENGTH_M / 2.0 + 1.5
                        && p.position_m[1].abs() <= WIDTH_M / 2.0 + 1.5
                );
            }
            ball_travel += dist([s.ball_m[0], s.ball_m[1]], [last_ball[0], last_ball[1]]);
            last_ball = s.ball_m;
            let side = s.carrier.map(|c| s.people[c].side);
            if side.is_some() && side != last_side {
                possession_changes += 1;
                last_side = side;
            }
        }
        assert!(
            max_speed <= SPRINT_MPS + 1e-9 && max_speed > 5.0,
            "{max_speed}"
        );
        // One minute of play moves the ball hundreds of metres and changes hands now and then.
        assert!(ball_travel > 300.0, "{ball_travel}");
        assert!(possession_changes >= 2, "{possession_changes}");
    }
}
