//! The director's model, learnt by counting, and its file (versioned JSON written
//! atomically, as the other models' files are).

use std::path::{Path, PathBuf};

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::broadcast::BroadcastRuns;
use crate::game::ZONES;
use crate::score::runs;

/// The file format's name, first key of every director file.
pub const FORMAT: &str = "pitchcam-director";
/// The file format's version: a file of another version is refused, not guessed at.
pub const VERSION: u32 = 1;
/// No shot is held for less than this, seconds.
pub const MIN_SHOT_S: f64 = 1.0;
/// The weight, in cuts, of the transitions pooled over every zone in each zone's estimate.
const POOLED_WEIGHT: f64 = 2.0;

/// A recording the director learns from: the camera on air and the ball's zone, one entry
/// per frame at `fps`.
#[derive(Debug, Clone, PartialEq)]
pub struct Labelled {
    pub fps: f64,
    pub on_air: Vec<usize>,
    pub zone: Vec<Option<usize>>,
}

/// How long each camera's shots last: the lengths seen, seconds, sorted, per state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    pub name: String,
    pub shot_lengths_s: Vec<Vec<f64>>,
}

impl Profile {
    /// A shot length for `state`, drawn from the lengths seen (their distribution, linearly
    /// interpolated), never under [`MIN_SHOT_S`]; `None` when none was seen.
    pub fn draw(&self, state: usize, rng: &mut impl Rng) -> Option<f64> {
        let seen = self.shot_lengths_s.get(state)?;
        let last = seen.len().checked_sub(1)?;
        let at = rng.r#gen::<f64>() * last as f64;
        let (i, frac) = (at.floor() as usize, at.fract());
        let next = seen[(i + 1).min(last)];
        Some((seen[i] + (next - seen[i]) * frac).max(MIN_SHOT_S))
    }

    /// The mean length of `state`'s shots seen, seconds.
    pub fn mean_s(&self, state: usize) -> Option<f64> {
        let seen = self.shot_lengths_s.get(state)?;
        (!seen.is_empty()).then(|| seen.iter().sum::<f64>() / seen.len() as f64)
    }
}

/// Where the model was learnt from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// Seeds of the simulated matches whose director's cut was learnt from, and their
    /// length each.
    pub seeds: Vec<u64>,
    pub secs_per_match: f64,
    /// Shots counted in them (the first and last of each, cut by the recording, are not).
    pub sim_shots: u64,
    /// The broadcast whose main-camera runs gave the `broadcast` profile, and its runs.
    pub broadcast_file: String,
    pub broadcast_runs_on: u64,
    pub broadcast_runs_off: u64,
    /// What told the camera on air: `truth` (the simulator's), or `video WxH` (vision on
    /// the broadcast feed's pictures). Files from before it say nothing: truth.
    #[serde(default = "truth")]
    pub labels: String,
}

fn truth() -> String {
    "truth".into()
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DirectorModel {
    pub format: String,
    pub version: u32,
    /// The cameras, by name; `main` is the one a broadcast's main-camera runs are of.
    pub states: Vec<String>,
    pub main: usize,
    pub provenance: Provenance,
    /// Cuts counted, `[from][zone][to]`; zone `ZONES` is a ball not seen.
    pub transition_counts: Vec<Vec<Vec<u64>>>,
    /// `simulator`: every camera's shot lengths from the simulator's director's cut;
    /// `broadcast`: the main camera's from the broadcast's main-camera runs and every other
    /// camera's from its cut-aways.
    pub profiles: Vec<Profile>,
}

/// Why a director file cannot be learnt, read or used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("director {path}: cannot read it: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "director {path}: not a pitchcam director ({detail}); make one with `pitchcam learn-director`"
    )]
    NotADirector { path: PathBuf, detail: String },
    #[error(
        "director {path}: format version {found}, this build reads version {VERSION}; learn it again with `pitchcam learn-director`"
    )]
    Version { path: PathBuf, found: u32 },
    #[error("director {path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
    #[error("director {path}: cannot write it: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot learn a director: {0}")]
    Learn(String),
}

impl DirectorModel {
    /// Counts the shots and cuts of `recordings` (the camera on air per frame, and the ball's
    /// zone), and takes the broadcast profile from `broadcast`'s runs.
    pub fn learn(
        states: Vec<String>,
        main: usize,
        recordings: &[Labelled],
        broadcast: &BroadcastRuns,
        provenance: Provenance,
    ) -> Result<Self, ModelError> {
        let n = states.len();
        if main >= n {
            return Err(ModelError::Learn(format!(
                "the main camera (state {main}) is not one of the {n} states"
            )));
        }
        let mut counts = vec![vec![vec![0u64; n]; ZONES + 1]; n];
        let mut lengths = vec![Vec::new(); n];
        let mut shots = 0u64;
        for rec in recordings {
            if !(rec.fps.is_finite() && rec.fps > 0.0) || rec.zone.len() != rec.on_air.len() {
                return Err(ModelError::Learn(format!(
                    "a recording at {} fps has {} frames on air and {} zones",
                    rec.fps,
                    rec.on_air.len(),
                    rec.zone.len()
                )));
            }
            if let Some(bad) = rec.on_air.iter().find(|s| **s >= n) {
                return Err(ModelError::Learn(format!(
                    "a recording puts state {bad} on air, of {n}"
                )));
            }
            let shots_here = runs(&rec.on_air, rec.fps);
            let mut frame = 0usize;
            for (i, run) in shots_here.iter().enumerate() {
                frame += run.frames;
                // The recording cuts the first and last shots short: their lengths are not
                // the director's.
                if i > 0 && i + 1 < shots_here.len() {
                    lengths[run.state].push(run.length_s);
                    shots += 1;
                }
                if let Some(next) = shots_here.get(i + 1) {
                    let zone = rec.zone[frame].unwrap_or(ZONES);
                    counts[run.state][zone][next.state] += 1;
                }
            }
        }
        if shots == 0 {
            return Err(ModelError::Learn(
                "the recordings hold no complete shot".into(),
            ));
        }
        if broadcast.on_s.is_empty() || broadcast.off_s.is_empty() {
            return Err(ModelError::Learn(
                "the broadcast has no complete run on and off its main camera".into(),
            ));
        }
        let sorted = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v
        };
        let simulator = Profile {
            name: "simulator".into(),
            shot_lengths_s: lengths.into_iter().map(sorted).collect(),
        };
        let broadcast = Profile {
            name: "broadcast".into(),
            shot_lengths_s: (0..n)
                .map(|s| {
                    sorted(if s == main {
                        broadcast.on_s.clone()
                    } else {
                        broadcast.off_s.clone()
                    })
                })
                .collect(),
        };
        let model = Self {
            format: FORMAT.into(),
            version: VERSION,
            states,
            main,
            provenance: Provenance {
                sim_shots: shots,
                ..provenance
            },
            transition_counts: counts,
            profiles: vec![simulator, broadcast],
        };
        model
            .check()
            .map_err(|reason| ModelError::Learn(reason.to_string()))?;
        Ok(model)
    }

    /// The profile called `name`.
    pub fn profile(&self, name: &str) -> Option<&Profile> {
        self.profiles.iter().find(|p| p.name == name)
    }

    /// The state called `name`.
    pub fn state(&self, name: &str) -> Option<usize> {
        self.states.iter().position(|s| s == name)
    }

    /// The chance of each camera being cut to from `from` with the ball in `zone` (`None`:
    /// not seen): the zone's cuts counted, with the cuts pooled over every zone weighing
    /// [`POOLED_WEIGHT`] cuts. A camera is never cut to itself.
    pub fn transition(&self, from: usize, zone: Option<usize>) -> Vec<f64> {
        let n = self.states.len();
        let Some(by_zone) = self.transition_counts.get(from) else {
            return vec![0.0; n];
        };
        let row = &by_zone[zone.unwrap_or(ZONES).min(ZONES)];
        let mut pooled = vec![0.0; n];
        for z in by_zone {
            for (to, c) in z.iter().enumerate() {
                pooled[to] += *c as f64;
            }
        }
        pooled[from] = 0.0;
        let pooled_total: f64 = pooled.iter().sum();
        let here_total: f64 = row
            .iter()
            .enumerate()
            .filter(|(to, _)| *to != from)
            .map(|(_, c)| *c as f64)
            .sum();
        let weight = if pooled_total > 0.0 {
            POOLED_WEIGHT
        } else {
            0.0
        };
        let total = here_total + weight;
        (0..n)
            .map(|to| {
                if to == from || total <= 0.0 {
                    0.0
                } else {
                    (row[to] as f64 + weight * pooled[to] / pooled_total.max(1.0)) / total
                }
            })
            .collect()
    }

    fn check(&self) -> Result<(), String> {
        let n = self.states.len();
        if n < 2 {
            return Err(format!("{n} cameras: a director needs at least two"));
        }
        if self.main >= n {
            return Err(format!("main camera {} of {n}", self.main));
        }
        if self.transition_counts.len() != n
            || self
                .transition_counts
                .iter()
                .any(|z| z.len() != ZONES + 1 || z.iter().any(|r| r.len() != n))
        {
            return Err(format!(
                "the transition counts are not {n} x {} x {n}",
                ZONES + 1
            ));
        }
        for p in &self.profiles {
            if p.shot_lengths_s.len() != n {
                return Err(format!(
                    "profile {:?} has shot lengths for {} cameras, not {n}",
                    p.name,
                    p.shot_lengths_s.len()
                ));
            }
            for (s, lengths) in p.shot_lengths_s.iter().enumerate() {
                if lengths.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
                    return Err(format!(
                        "profile {:?}: a shot length of {} is not a positive number of seconds",
                        p.name, self.states[s]
                    ));
                }
                if lengths.windows(2).any(|w| w[0] > w[1]) {
                    return Err(format!(
                        "profile {:?}: {}'s shot lengths are not sorted",
                        p.name, self.states[s]
                    ));
                }
            }
            if p.shot_lengths_s[self.main].is_empty() {
                return Err(format!(
                    "profile {:?}: no shot of the main camera was seen",
                    p.name
                ));
            }
        }
        for name in ["simulator", "broadcast"] {
            if self.profile(name).is_none() {
                return Err(format!("no {name:?} profile"));
            }
        }
        Ok(())
    }

    /// Writes the file atomically: a temporary file beside it, synced, renamed over `path`.
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        pitchcam_runtime::files::save_json(path, self).map_err(|source| ModelError::Write {
            path: path.to_owned(),
            source,
        })
    }

    pub fn load(path: &Path) -> Result<Self, ModelError> {
        use pitchcam_runtime::files::{Refused, load_versioned};
        let invalid = |reason: String| ModelError::Invalid {
            path: path.to_owned(),
            reason,
        };
        let model: Self = load_versioned(path, FORMAT, VERSION).map_err(|r| match r {
            Refused::Read(source) => ModelError::Read {
                path: path.to_owned(),
                source,
            },
            Refused::OtherFormat(detail) => ModelError::NotADirector {
                path: path.to_owned(),
                detail,
            },
            Refused::Version(found) => ModelError::Version {
                path: path.to_owned(),
                found,
            },
            Refused::Corrupt(e) => invalid(format!("truncated or corrupt: {e}")),
        })?;
        model.check().map_err(invalid)?;
        Ok(model)
    }
}
