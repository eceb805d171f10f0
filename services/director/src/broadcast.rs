//! A broadcast's main-camera runs, from a tracking file that lists players only while the
//! main camera is on air (SkillCorner's broadcast tracking: the Bayern-Dortmund sample in
//! the kloppy wheel, at 10 fps). A frame of a period with players is on the main camera; one
//! without is a cut-away. Where the ball's object is known, play entering a penalty area on
//! the main camera is found too, and whether the broadcast cut away at it.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::game::AreaWatch;
use crate::model::AREA_CUT_WINDOW_S;

/// SkillCorner's frames per second.
const FPS: f64 = 10.0;

/// Runs on and off the main camera, seconds, each complete (the first and last of a period
/// are cut short by its start and end, and are not counted).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BroadcastRuns {
    pub on_s: Vec<f64>,
    pub off_s: Vec<f64>,
    /// Play entering a penalty area while the main camera was on air.
    pub entries: Vec<BroadcastEntry>,
}

/// Play entering a penalty area on the main camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BroadcastEntry {
    /// The area, an index of [`crate::game::AREAS`].
    pub area: usize,
    /// How long the main camera had been on air, seconds.
    pub on_air_s: f64,
    /// Whether the broadcast cut away within [`AREA_CUT_WINDOW_S`].
    pub cut_away: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum BroadcastError {
    #[error("{path}: cannot read it: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not SkillCorner structured tracking data: {detail}")]
    Format { path: PathBuf, detail: String },
    #[error("{path}: period {period} has no frame")]
    NoPeriod { path: PathBuf, period: u8 },
}

#[derive(Debug, Deserialize)]
struct Frame {
    frame: u64,
    period: Option<u8>,
    data: Vec<Object>,
}

#[derive(Debug, Deserialize)]
struct Object {
    trackable_object: Option<u64>,
    x: Option<f64>,
    y: Option<f64>,
}

impl Frame {
    /// The ball on the pitch, `[x, y]` metres from the centre spot, if this frame has it.
    fn ball(&self, ball: Option<u64>) -> Option<[f64; 2]> {
        let ball = ball?;
        let o = self
            .data
            .iter()
            .find(|o| o.trackable_object == Some(ball))?;
        Some([o.x?, o.y?])
    }
}

/// The runs of `period` (1 or 2) in SkillCorner structured data at `path`, and, with the
/// ball's trackable object (`ball`, from the match data), play entering a penalty area on
/// the main camera.
pub fn main_camera_runs(
    path: &Path,
    period: u8,
    ball: Option<u64>,
) -> Result<BroadcastRuns, BroadcastError> {
    let bytes = std::fs::read(path).map_err(|source| BroadcastError::Read {
        path: path.to_owned(),
        source,
    })?;
    let frames: Vec<Frame> =
        serde_json::from_slice(&bytes).map_err(|e| BroadcastError::Format {
            path: path.to_owned(),
            detail: e.to_string(),
        })?;
    let mut on_air: Vec<(u64, bool, Option<[f64; 2]>)> = frames
        .iter()
        .filter(|f| f.period == Some(period))
        .map(|f| (f.frame, !f.data.is_empty(), f.ball(ball)))
        .collect();
    if on_air.is_empty() {
        return Err(BroadcastError::NoPeriod {
            path: path.to_owned(),
            period,
        });
    }
    on_air.sort_by_key(|(frame, _, _)| *frame);
    // (on, frames) per run, a missing frame number ending one.
    let mut runs: Vec<(bool, u64)> = Vec::new();
    let mut last_frame = None;
    let mut out = BroadcastRuns::default();
    let mut watch = AreaWatch::default();
    let window = (AREA_CUT_WINDOW_S * FPS).round() as usize;
    for (i, &(frame, on, ball)) in on_air.iter().enumerate() {
        let continues = last_frame == Some(frame.wrapping_sub(1));
        match runs.last_mut() {
            Some((state, n)) if *state == on && continues => *n += 1,
            _ => runs.push((on, 1)),
        }
        last_frame = Some(frame);
        if let Some(area) = watch.step(ball).filter(|_| on) {
            // Cut away: a frame off the main camera, or missing, within the window.
            let ahead = &on_air[i..(i + window + 1).min(on_air.len())];
            let cut_away = ahead
                .iter()
                .enumerate()
                .any(|(k, (f, on, _))| !on || *f != frame + k as u64);
            let run_frames = runs.last().map_or(1, |r| r.1);
            out.entries.push(BroadcastEntry {
                area,
                on_air_s: (run_frames - 1) as f64 / FPS,
                cut_away,
            });
        }
    }
    let inner = runs.len().saturating_sub(1);
    for &(on, n) in runs.iter().take(inner).skip(1) {
        let secs = n as f64 / FPS;
        if on {
            out.on_s.push(secs);
        } else {
            out.off_s.push(secs);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(frames: &str) -> tempfile::NamedTempFile {
        let f = tempfile::NamedTempFile::new().unwrap();
        std::fs::write(f.path(), frames).unwrap();
        f
    }

    #[test]
    fn runs_are_counted_per_period_without_the_cut_ends() {
        // Period 1: on 2, off 3, on 1, off 2 (the first and last are cut short).
        let mut frames = Vec::new();
        let pattern = [true, true, false, false, false, true, false, false];
        for (i, on) in pattern.iter().enumerate() {
            let data = if *on { "[{}]" } else { "[]" };
            frames.push(format!(r#"{{"frame":{i},"period":1,"data":{data}}}"#));
        }
        frames.push(r#"{"frame":99,"period":null,"data":[]}"#.into());
        let f = write(&format!("[{}]", frames.join(",")));
        let runs = main_camera_runs(f.path(), 1, None).unwrap();
        assert_eq!(runs.on_s, vec![0.1]);
        assert_eq!(runs.off_s, vec![0.3]);
        assert!(runs.entries.is_empty());
        assert!(matches!(
            main_camera_runs(f.path(), 2, None),
            Err(BroadcastError::NoPeriod { period: 2, .. })
        ));
    }

    #[test]
    fn play_entering_an_area_on_the_main_camera_is_found_with_the_cut_away_after_it() {
        // Ball object 55, with a player (object 7) in each frame on air. On air frames 0-19:
        // the ball outside the left area until frame 10, in it at 10 (an entry 1 s into the
        // run), cut away at 12. On again from 20: outside, then in the right area at 25 with
        // no cut after it (on to frame 39).
        let mut frames = Vec::new();
        for i in 0..40 {
            let on = !(12..20).contains(&i);
            let x = match i {
                0..10 => -30.0,
                10..20 => -45.0,
                20..25 => 30.0,
                _ => 45.0,
            };
            let data = if on {
                format!(
                    r#"[{{"trackable_object":7,"x":0,"y":0}},{{"trackable_object":55,"x":{x},"y":1.0}}]"#
                )
            } else {
                "[]".into()
            };
            frames.push(format!(r#"{{"frame":{i},"period":1,"data":{data}}}"#));
        }
        let f = write(&format!("[{}]", frames.join(",")));
        let runs = main_camera_runs(f.path(), 1, Some(55)).unwrap();
        assert_eq!(
            runs.entries,
            vec![
                BroadcastEntry {
                    area: 0,
                    on_air_s: 1.0,
                    cut_away: true
                },
                BroadcastEntry {
                    area: 1,
                    on_air_s: 0.5,
                    cut_away: false
                },
            ]
        );
        // Without the ball's object, no entry is known.
        assert!(
            main_camera_runs(f.path(), 1, None)
                .unwrap()
                .entries
                .is_empty()
        );
    }

    #[test]
    fn a_file_that_is_not_tracking_data_is_named() {
        let f = write("{\"not\": 1}");
        let e = main_camera_runs(f.path(), 1, None).unwrap_err().to_string();
        assert!(e.contains("not SkillCorner"), "{e}");
        assert!(e.contains(&f.path().display().to_string()), "{e}");
    }
}
