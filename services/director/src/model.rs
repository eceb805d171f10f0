//! The director's model, learnt by counting, and its file (versioned JSON written
//! atomically, as the other models' files are).
//!
//! Two things end a shot: its length, drawn from those seen of its camera, or play entering a
//! penalty area, which a director may cut on at once. The cuts seen at an entry are counted
//! apart ([`AreaCuts`]), and the shots they ended are lengths not reached (censored): each
//! camera's lengths are weighed as the Kaplan-Meier estimate weighs them, so that a shot cut
//! short by play does not make the camera's shots look short.

use std::path::{Path, PathBuf};

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::broadcast::BroadcastRuns;
use crate::game::{AREAS, AreaWatch, ZONES, zone_of};
use crate::score::runs;

/// The file format's name, first key of every director file.
pub const FORMAT: &str = "pitchcam-director";
/// The file format's version: a file of another version is refused, not guessed at.
/// 2: cuts at play entering a penalty area, and weighed shot lengths.
pub const VERSION: u32 = 2;
/// No shot is held for less than this, seconds.
pub const MIN_SHOT_S: f64 = 1.0;
/// The weight, in cuts, of the transitions pooled over every zone in each zone's estimate.
const POOLED_WEIGHT: f64 = 2.0;
/// A cut this soon after play entered a penalty area is put down to the entry, seconds.
pub const AREA_CUT_WINDOW_S: f64 = 0.2;
/// The longest a recording's ball may show play entering an area late, seconds
/// ([`Labelled::entry_lag_s`]).
pub const MAX_ENTRY_LAG_S: f64 = 1.0;
/// Entries a camera must have been seen on air at before its cuts there are followed.
const AREA_MIN_ENTRIES: u64 = 3;

/// A recording the director learns from: the camera on air and where the ball is on the
/// pitch (`[x, y]` metres, `None` when not seen), one entry per frame at `fps`.
#[derive(Debug, Clone, PartialEq)]
pub struct Labelled {
    pub fps: f64,
    pub on_air: Vec<usize>,
    pub ball: Vec<Option<[f64; 2]>>,
    /// How late `ball` may show play entering an area, seconds: 0 when it is the truth; a
    /// ball placed by vision is seen in the area a few frames after it entered, when the
    /// director may already have cut. A cut this long before an entry seen is put down to
    /// it too, and the camera on air is the one before that.
    pub entry_lag_s: f64,
}

impl Labelled {
    /// The ball's zone at each frame.
    pub fn zones(&self) -> impl Iterator<Item = Option<usize>> + '_ {
        self.ball.iter().map(|b| zone_of(b.map(|b| b[0])))
    }
}

/// How long each camera's shots last, and what play entering a penalty area does: per state,
/// the lengths seen (seconds, sorted) and the weight of each (the Kaplan-Meier estimate's
/// mass, summing to 1; equal when no shot of the camera was cut short by play), and the cuts
/// seen at an entry, one [`AreaCuts`] per area of [`AREAS`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    pub name: String,
    pub shot_lengths_s: Vec<Vec<f64>>,
    pub shot_weights: Vec<Vec<f64>>,
    /// Per state: the shots cut short by play entering an area (lengths not reached).
    pub shots_cut_by_play: Vec<u64>,
    pub area_cuts: Vec<AreaCuts>,
}

impl Profile {
    /// A profile of shots each seen to its end (`complete[state]`, seconds) and of shots cut
    /// short at a length (`cut_short[state]`, seconds), with play entering the areas as
    /// `entries` saw it.
    pub(crate) fn weighed(
        name: &str,
        complete: Vec<Vec<f64>>,
        cut_short: &[Vec<f64>],
        entries: &[SeenEntry],
    ) -> Self {
        let n = complete.len();
        let mut shot_lengths_s = Vec::with_capacity(n);
        let mut shot_weights = Vec::with_capacity(n);
        for (state, lengths) in complete.into_iter().enumerate() {
            let (l, w) = kaplan_meier(lengths, cut_short.get(state).map_or(&[], |c| c));
            shot_lengths_s.push(l);
            shot_weights.push(w);
        }
        let mut profile = Self {
            name: name.into(),
            shot_lengths_s,
            shot_weights,
            shots_cut_by_play: (0..n)
                .map(|s| cut_short.get(s).map_or(0, |c| c.len() as u64))
                .collect(),
            area_cuts: Vec::new(),
        };
        profile.area_cuts = (0..AREAS.len())
            .map(|area| AreaCuts::count(area, n, entries, &profile))
            .collect();
        profile
    }

    /// The chance that a shot of `state` on air for `on_air_s` ends within the next
    /// `window_s` by its length alone: of the weight of lengths over `on_air_s`, the share
    /// not over `on_air_s + window_s` (1 past the longest seen).
    pub fn ends_by_length_soon(&self, state: usize, on_air_s: f64, window_s: f64) -> f64 {
        let (Some(lengths), Some(weights)) =
            (self.shot_lengths_s.get(state), self.shot_weights.get(state))
        else {
            return 1.0;
        };
        let over = |t: f64| -> f64 {
            lengths
                .iter()
                .zip(weights)
                .filter(|(l, _)| **l > t)
                .map(|(_, w)| *w)
                .sum()
        };
        let alive = over(on_air_s);
        if alive <= 0.0 {
            return 1.0;
        }
        ((alive - over(on_air_s + window_s)) / alive).clamp(0.0, 1.0)
    }

    /// The camera to cut to from `from` as play enters `area`, and the chance of a cut to it:
    /// when play entering cut `from` (on air for `on_air_s`) more often than not (at least
    /// `AREA_MIN_ENTRIES` entries seen), the camera most cut to (the first of equals).
    /// The chance play entering cuts is what the entries' cuts show beyond those the shots'
    /// lengths would have made anyway: with `c` cuts seen at `n` entries where `e` were
    /// expected by length alone, `(c - e) / (n - e)`.
    pub fn area_cut(&self, from: usize, area: usize, on_air_s: f64) -> Option<(usize, f64)> {
        let cuts = self.area_cuts.get(area)?;
        let entries = *cuts.entries.get(from)? as f64;
        if on_air_s < *cuts.after_s.get(from)? || entries < AREA_MIN_ENTRIES as f64 {
            return None;
        }
        let row = &cuts.cuts[from];
        let seen: f64 = row.iter().sum();
        let expected = cuts.by_length[from].min(seen);
        let chance = if entries - expected > 0.0 {
            (seen - expected) / (entries - expected)
        } else {
            0.0
        };
        if chance < 0.5 {
            return None;
        }
        let (to, count) = row.iter().enumerate().filter(|(to, _)| *to != from).fold(
            None,
            |best: Option<(usize, f64)>, (to, c)| match best {
                Some((_, b)) if b >= *c => best,
                _ => Some((to, *c)),
            },
        )?;
        Some((to, chance * count / seen))
    }

    /// A shot length for `state`, drawn from the lengths seen (their weighed distribution,
    /// linearly interpolated between lengths), never under [`MIN_SHOT_S`]; `None` when none
    /// was seen. With equal weights, the lengths are the distribution's quantiles at even
    /// steps from 0 to 1.
    pub fn draw(&self, state: usize, rng: &mut impl Rng) -> Option<f64> {
        let seen = self.shot_lengths_s.get(state)?;
        let weights = self.shot_weights.get(state)?;
        let last = seen.len().checked_sub(1)?;
        let roll = rng.r#gen::<f64>();
        if last == 0 {
            return Some(seen[0].max(MIN_SHOT_S));
        }
        // Length i sits at the cumulative weight through it, the first at 0 and the last at 1.
        let first = weights[0];
        let span = (1.0 - first).max(f64::MIN_POSITIVE);
        let mut length = seen[last];
        let mut cumulative = first;
        for i in 0..last {
            let next = cumulative + weights[i + 1];
            let (at, to) = ((cumulative - first) / span, (next - first) / span);
            if roll < to || i + 1 == last {
                let frac = if to > at {
                    ((roll - at) / (to - at)).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                length = seen[i] + (seen[i + 1] - seen[i]) * frac;
                break;
            }
            cumulative = next;
        }
        Some(length.max(MIN_SHOT_S))
    }

    /// The mean length of `state`'s shots, seconds (weighed).
    pub fn mean_s(&self, state: usize) -> Option<f64> {
        let seen = self.shot_lengths_s.get(state)?;
        let weights = self.shot_weights.get(state)?;
        (!seen.is_empty()).then(|| seen.iter().zip(weights).map(|(l, w)| l * w).sum::<f64>())
    }
}

/// The Kaplan-Meier estimate of a length's distribution from `complete` lengths and lengths
/// `cut_short` (only known to be longer), by redistribution to the right: each length starts
/// with an equal weight, and a length cut short hands its weight on equally to every length
/// above it. The complete lengths, sorted, and their weights, summing to 1 (the weight of
/// lengths cut short above the longest complete one is shared out in proportion).
fn kaplan_meier(mut complete: Vec<f64>, cut_short: &[f64]) -> (Vec<f64>, Vec<f64>) {
    complete.sort_by(f64::total_cmp);
    if complete.is_empty() {
        return (complete, Vec::new());
    }
    // (length, cut short), ascending; at a tie the complete length comes first.
    let mut all: Vec<(f64, bool)> = complete.iter().map(|l| (*l, false)).collect();
    all.extend(cut_short.iter().map(|l| (*l, true)));
    all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut weight = vec![1.0 / all.len() as f64; all.len()];
    for i in 0..all.len() {
        if all[i].1 && i + 1 < all.len() {
            let share = weight[i] / (all.len() - i - 1) as f64;
            weight[i] = 0.0;
            for w in &mut weight[i + 1..] {
                *w += share;
            }
        }
    }
    let kept: Vec<f64> = all
        .iter()
        .zip(&weight)
        .filter(|((_, cut), _)| !cut)
        .map(|(_, w)| *w)
        .collect();
    let total: f64 = kept.iter().sum();
    (complete, kept.iter().map(|w| w / total).collect())
}

/// The cuts seen as play entered one penalty area.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AreaCuts {
    /// The area, one of [`AREAS`].
    pub area: String,
    /// Per camera on air: the shortest time it had been on air when a cut from it at an
    /// entry was seen, seconds (never under [`MIN_SHOT_S`]; [`MIN_SHOT_S`] when none was);
    /// entries earlier in its shots are not counted.
    pub after_s: Vec<f64>,
    /// Per camera on air: the entries seen with it on air for at least its `after_s`.
    pub entries: Vec<u64>,
    /// `[from][to]`: of those entries, the ones cut from to `to` within
    /// [`AREA_CUT_WINDOW_S`]; a cut away to a camera not known (the broadcast's) counts an
    /// equal share to each camera but `from`.
    pub cuts: Vec<Vec<f64>>,
    /// Per camera on air: the cuts its shots' lengths alone would have made within
    /// [`AREA_CUT_WINDOW_S`] of those entries ([`Profile::ends_by_length_soon`], summed).
    pub by_length: Vec<f64>,
}

/// Play entering an area, seen in a recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SeenEntry {
    pub area: usize,
    /// The camera on air, and how long it had been, seconds.
    pub from: usize,
    pub on_air_s: f64,
    pub cut: SeenCut,
    /// How long after `on_air_s` a cut was looked for: [`AREA_CUT_WINDOW_S`], and the
    /// recording's [`Labelled::entry_lag_s`] before it.
    pub window_s: f64,
}

/// What followed an entry within [`AREA_CUT_WINDOW_S`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum SeenCut {
    None,
    To(usize),
    /// A cut away to a camera not known.
    Away,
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
    /// Cuts at a shot's end counted, `[from][zone][to]`; zone `ZONES` is a ball not seen.
    pub transition_counts: Vec<Vec<Vec<u64>>>,
    /// `simulator`: every camera's shot lengths and cuts at play entering an area from the
    /// simulator's director's cut; `broadcast`: the main camera's lengths from the
    /// broadcast's main-camera runs and every other camera's from its cut-aways, and the
    /// cuts away from the main camera as play entered an area.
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
        let mut cut_short = vec![Vec::new(); n];
        let mut shots = 0u64;
        let mut entries = Vec::new();
        for rec in recordings {
            if !(rec.fps.is_finite() && rec.fps > 0.0) || rec.ball.len() != rec.on_air.len() {
                return Err(ModelError::Learn(format!(
                    "a recording at {} fps has {} frames on air and {} of the ball",
                    rec.fps,
                    rec.on_air.len(),
                    rec.ball.len()
                )));
            }
            if !(0.0..=MAX_ENTRY_LAG_S).contains(&rec.entry_lag_s) {
                return Err(ModelError::Learn(format!(
                    "a recording's entries may be seen {} s late: give 0 to {MAX_ENTRY_LAG_S} s",
                    rec.entry_lag_s
                )));
            }
            if let Some(bad) = rec.on_air.iter().find(|s| **s >= n) {
                return Err(ModelError::Learn(format!(
                    "a recording puts state {bad} on air, of {n}"
                )));
            }
            let seen = area_entries(rec);
            let zones: Vec<Option<usize>> = rec.zones().collect();
            let shots_here = runs(&rec.on_air, rec.fps);
            let mut frame = 0usize;
            for (i, run) in shots_here.iter().enumerate() {
                frame += run.frames;
                let by_play = seen.iter().any(|(_, cut_at)| *cut_at == Some(frame));
                // The recording cuts the first and last shots short: their lengths are not
                // the director's.
                if i > 0 && i + 1 < shots_here.len() {
                    if by_play {
                        cut_short[run.state].push(run.length_s);
                    } else {
                        lengths[run.state].push(run.length_s);
                    }
                    shots += 1;
                }
                if let Some(next) = shots_here.get(i + 1)
                    && !by_play
                {
                    let zone = zones[frame].unwrap_or(ZONES);
                    counts[run.state][zone][next.state] += 1;
                }
            }
            entries.extend(seen.into_iter().map(|(entry, _)| entry));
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
        let simulator = Profile::weighed("simulator", lengths, &cut_short, &entries);
        let broadcast_entries: Vec<SeenEntry> = broadcast
            .entries
            .iter()
            .map(|e| SeenEntry {
                area: e.area,
                from: main,
                on_air_s: e.on_air_s,
                cut: if e.cut_away {
                    SeenCut::Away
                } else {
                    SeenCut::None
                },
                window_s: AREA_CUT_WINDOW_S,
            })
            .collect();
        // The broadcast's runs are whole runs, none taken as cut short: what the camera cut
        // to at an entry is not known, nor how long its run would have been.
        let broadcast = Profile::weighed(
            "broadcast",
            (0..n)
                .map(|s| {
                    if s == main {
                        broadcast.on_s.clone()
                    } else {
                        broadcast.off_s.clone()
                    }
                })
                .collect(),
            &[],
            &broadcast_entries,
        );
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
    /// `POOLED_WEIGHT` cuts. A camera is never cut to itself.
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
            if p.area_cuts.len() != AREAS.len()
                || p.area_cuts.iter().zip(AREAS).any(|(a, name)| {
                    a.area != name
                        || a.after_s.len() != n
                        || a.after_s
                            .iter()
                            .any(|t| !(t.is_finite() && *t >= MIN_SHOT_S))
                        || a.entries.len() != n
                        || a.cuts.len() != n
                        || a.by_length.len() != n
                        || a.by_length.iter().any(|e| !(e.is_finite() && *e >= 0.0))
                        || a.cuts.iter().any(|r| {
                            r.len() != n || r.iter().any(|c| !(c.is_finite() && *c >= 0.0))
                        })
                        || a.cuts
                            .iter()
                            .zip(&a.entries)
                            .any(|(r, e)| r.iter().sum::<f64>() > *e as f64 + 1e-6)
                })
            {
                return Err(format!(
                    "profile {:?}: the area cuts are not one per area ({AREAS:?}) of {n} cameras, each waiting at least {MIN_SHOT_S} s and cutting at most at the entries seen",
                    p.name
                ));
            }
            if p.shot_weights.len() != n || p.shots_cut_by_play.len() != n {
                return Err(format!(
                    "profile {:?} has shot weights or cut-short counts not for {n} cameras",
                    p.name
                ));
            }
            for (s, (l, w)) in p.shot_lengths_s.iter().zip(&p.shot_weights).enumerate() {
                let sum: f64 = w.iter().sum();
                if l.len() != w.len()
                    || w.iter().any(|w| !(w.is_finite() && *w >= 0.0))
                    || (!w.is_empty() && (sum - 1.0).abs() > 1e-6)
                {
                    return Err(format!(
                        "profile {:?}: {}'s shot weights are not one per length, non-negative, summing to 1",
                        p.name, self.states[s]
                    ));
                }
            }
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

/// Every entry of play into a penalty area in `rec`, after its first frame, with the frame of
/// the cut put down to it (the first within [`AREA_CUT_WINDOW_S`], or up to the recording's
/// [`Labelled::entry_lag_s`] before) if one was.
fn area_entries(rec: &Labelled) -> Vec<(SeenEntry, Option<usize>)> {
    let window = (AREA_CUT_WINDOW_S * rec.fps).round() as usize;
    let lag = (rec.entry_lag_s * rec.fps).round() as usize;
    let mut watch = AreaWatch::default();
    let mut out = Vec::new();
    for (frame, ball) in rec.ball.iter().enumerate() {
        if let Some(area) = watch.step(*ball).filter(|_| frame > 0) {
            out.push(entry_at(
                rec,
                area,
                frame.saturating_sub(lag).max(1),
                frame + window,
            ));
        }
    }
    out
}

/// Play entering `area` taken to be at frame `from` (at least 1), with a cut looked for from
/// it to frame `to`.
fn entry_at(rec: &Labelled, area: usize, from: usize, to: usize) -> (SeenEntry, Option<usize>) {
    let end = to.min(rec.on_air.len() - 1);
    let cut_at = (from..=end).find(|&f| rec.on_air[f] != rec.on_air[f - 1]);
    let on_air = rec.on_air[from - 1];
    let shot_start = rec.on_air[..from]
        .iter()
        .rposition(|s| *s != on_air)
        .map_or(0, |i| i + 1);
    let entry = SeenEntry {
        area,
        from: on_air,
        on_air_s: (from - shot_start) as f64 / rec.fps,
        cut: cut_at.map_or(SeenCut::None, |f| SeenCut::To(rec.on_air[f])),
        window_s: (to - from) as f64 / rec.fps,
    };
    (entry, cut_at)
}

impl AreaCuts {
    fn count(area: usize, n: usize, entries: &[SeenEntry], lengths: &Profile) -> Self {
        let here = || entries.iter().filter(move |e| e.area == area && e.from < n);
        let mut after_s = vec![f64::INFINITY; n];
        for e in here().filter(|e| e.cut != SeenCut::None) {
            after_s[e.from] = after_s[e.from].min(e.on_air_s);
        }
        for t in &mut after_s {
            *t = if t.is_finite() {
                t.max(MIN_SHOT_S)
            } else {
                MIN_SHOT_S
            };
        }
        let mut counted = vec![0u64; n];
        let mut cuts = vec![vec![0.0f64; n]; n];
        let mut by_length = vec![0.0f64; n];
        for e in here().filter(|e| e.on_air_s >= after_s[e.from]) {
            counted[e.from] += 1;
            by_length[e.from] += lengths.ends_by_length_soon(e.from, e.on_air_s, e.window_s);
            match e.cut {
                SeenCut::None => {}
                SeenCut::To(to) if to < n => cuts[e.from][to] += 1.0,
                SeenCut::To(_) => {}
                SeenCut::Away => {
                    let share = 1.0 / (n - 1).max(1) as f64;
                    for (to, c) in cuts[e.from].iter_mut().enumerate() {
                        if to != e.from {
                            *c += share;
                        }
                    }
                }
            }
        }
        Self {
            area: AREAS[area].into(),
            after_s,
            entries: counted,
            cuts,
            by_length,
        }
    }
}
