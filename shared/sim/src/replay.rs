//! Replay of recorded tracking data: Hawk-Eye `*.football.samples.centroids` files (people at
//! 50 Hz, metres from the centre spot) with their `*.football.samples.ball` companion, read
//! as they are shipped (for example in the `kloppy` wheel's test files).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::football::{MatchState, Person, Side};

/// Why tracking data cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("cannot read tracking file {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("tracking file {path} is not Hawk-Eye JSON: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("tracking file {path} has no samples")]
    Empty { path: PathBuf },
    #[error("{path} is not a Hawk-Eye centroids file (expected a name ending in .centroids)")]
    NotCentroids { path: PathBuf },
}

#[derive(Deserialize)]
struct Id {
    #[serde(rename = "heId")]
    he_id: String,
}

#[derive(Deserialize)]
struct Role {
    name: String,
}

#[derive(Deserialize)]
struct PlayerDetails {
    #[serde(rename = "teamId")]
    team_id: Id,
    #[serde(rename = "jerseyNumber")]
    jersey_number: String,
    id: Id,
}

#[derive(Deserialize)]
struct TeamDetails {
    id: Id,
    home: bool,
}

#[derive(Deserialize)]
struct Details {
    players: Vec<PlayerDetails>,
    teams: Vec<TeamDetails>,
}

#[derive(Deserialize)]
struct Sample {
    pos: Vec<f64>,
    time: f64,
}

#[derive(Deserialize)]
struct PersonSamples {
    centroid: Vec<Sample>,
    #[serde(rename = "personId")]
    person_id: Id,
    role: Role,
}

#[derive(Deserialize)]
struct PeopleSamples {
    people: Vec<PersonSamples>,
}

#[derive(Deserialize)]
struct CentroidsFile {
    details: Details,
    samples: PeopleSamples,
}

#[derive(Deserialize)]
struct BallSamples {
    ball: Vec<Sample>,
}

#[derive(Deserialize)]
struct BallFile {
    samples: BallSamples,
}

#[derive(Debug, Clone)]
struct Track {
    /// (time, position), sorted by time.
    samples: Vec<(f64, [f64; 2])>,
}

/// A recorded match, sampled at any time by linear interpolation.
#[derive(Debug, Clone)]
pub struct Replay {
    tracks: Vec<Track>,
    ball: Vec<(f64, [f64; 3])>,
    state: MatchState,
    start_secs: f64,
    duration_secs: f64,
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, ReplayError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReplayError::Read {
        path: path.to_owned(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| ReplayError::Parse {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

fn interpolate<const N: usize>(samples: &[(f64, [f64; N])], t: f64) -> [f64; N] {
    let i = samples.partition_point(|(time, _)| *time <= t);
    if i == 0 {
        return samples[0].1;
    }
    if i == samples.len() {
        return samples[i - 1].1;
    }
    let ((t0, a), (t1, b)) = (samples[i - 1], samples[i]);
    let f = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
    let mut out = [0.0; N];
    for k in 0..N {
        out[k] = a[k] + (b[k] - a[k]) * f;
    }
    out
}

impl Replay {
    /// Reads a Hawk-Eye centroids file and the ball file beside it (`.centroids` -> `.ball`).
    pub fn hawkeye(centroids: &Path) -> Result<Self, ReplayError> {
        let name = centroids.to_string_lossy();
        let Some(stem) = name.strip_suffix(".centroids") else {
            return Err(ReplayError::NotCentroids {
                path: centroids.to_owned(),
            });
        };
        let ball_path = PathBuf::from(format!("{stem}.ball"));
        let people: CentroidsFile = read_json(centroids)?;
        let ball: BallFile = read_json(&ball_path)?;

        let home: HashMap<&str, bool> = people
            .details
            .teams
            .iter()
            .map(|t| (t.id.he_id.as_str(), t.home))
            .collect();
        let roster: HashMap<&str, (Side, u32)> = people
            .details
            .players
            .iter()
            .map(|p| {
                let side = if home.get(p.team_id.he_id.as_str()).copied().unwrap_or(false) {
                    Side::Home
                } else {
                    Side::Away
                };
                (
                    p.id.he_id.as_str(),
                    (side, p.jersey_number.parse().unwrap_or(0)),
                )
            })
            .collect();

        // The file lists one entry per person per sample; gather them into tracks.
        let mut by_person: HashMap<&str, (Person, Track)> = HashMap::new();
        let mut officials = 0;
        for entry in &people.samples.people {
            let key = entry.person_id.he_id.as_str();
            let track = by_person.entry(key).or_insert_with(|| {
                let (side, number) = roster.get(key).copied().unwrap_or_else(|| {
                    officials += 1;
                    (Side::Official, officials)
                });
                let person = Person {
                    id: 0,
                    side,
                    number,
                    goalkeeper: entry.role.name == "Goalkeeper",
                    position_m: [0.0, 0.0],
                    velocity_mps: [0.0, 0.0],
                };
                (
                    person,
                    Track {
                        samples: Vec::new(),
                    },
                )
            });
            for c in &entry.centroid {
                if let [x, y, ..] = c.pos[..] {
                    track.1.samples.push((c.time, [x, y]));
                }
            }
        }
        let mut people_tracks: Vec<(Person, Track)> = by_person
            .into_values()
            .filter(|(_, t)| !t.samples.is_empty())
            .collect();
        if people_tracks.is_empty() {
            return Err(ReplayError::Empty {
                path: centroids.to_owned(),
            });
        }
        let side_order = |s: Side| match s {
            Side::Home => 0,
            Side::Away => 1,
            Side::Official => 2,
        };
        people_tracks.sort_by_key(|(p, _)| (side_order(p.side), p.number));
        for (i, (p, t)) in people_tracks.iter_mut().enumerate() {
            p.id = i as u32 + 1;
            t.samples.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        let mut ball: Vec<(f64, [f64; 3])> = ball
            .samples
            .ball
            .iter()
            .filter_map(|s| match s.pos[..] {
                [x, y, z, ..] => Some((s.time, [x, y, z])),
                _ => None,
            })
            .collect();
        if ball.is_empty() {
            return Err(ReplayError::Empty { path: ball_path });
        }
        ball.sort_by(|a, b| a.0.total_cmp(&b.0));
        let start_secs = people_tracks
            .iter()
            .map(|(_, t)| t.samples[0].0)
            .fold(f64::MAX, f64::min);
        let end_secs = people_tracks
            .iter()
            .map(|(_, t)| t.samples[t.samples.len() - 1].0)
            .fold(f64::MIN, f64::max);
        let (persons, tracks): (Vec<Person>, Vec<Track>) = people_tracks.into_iter().unzip();
        let mut replay = Self {
            tracks,
            ball,
            state: MatchState {
                time_secs: 0.0,
                people: persons,
                ball_m: [0.0; 3],
                carrier: None,
            },
            start_secs,
            duration_secs: end_secs - start_secs,
        };
        replay.advance_to(0.0);
        Ok(replay)
    }

    /// Length of the recording, seconds.
    pub fn duration_secs(&self) -> f64 {
        self.duration_secs
    }

    /// The state `t_secs` into the recording (held at its last sample beyond the end).
    pub fn advance_to(&mut self, t_secs: f64) -> &MatchState {
        let t = self.start_secs + t_secs;
        for (person, track) in self.state.people.iter_mut().zip(&self.tracks) {
            let now = interpolate(&track.samples, t);
            let soon = interpolate(&track.samples, t + 0.04);
            person.velocity_mps = [(soon[0] - now[0]) / 0.04, (soon[1] - now[1]) / 0.04];
            person.position_m = now;
        }
        self.state.ball_m = interpolate(&self.ball, t);
        self.state.time_secs = t_secs;
        let ball = self.state.ball_m;
        self.state.carrier = (ball[2] < 1.0)
            .then(|| {
                self.state
                    .players()
                    .map(|(i, p)| {
                        (
                            i,
                            (p.position_m[0] - ball[0]).hypot(p.position_m[1] - ball[1]),
                        )
                    })
                    .filter(|(_, d)| *d < 1.5)
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .map(|(i, _)| i)
            })
            .flatten();
        &self.state
    }
}
