//! A broadcast's main-camera runs, from a tracking file that lists players only while the
//! main camera is on air (SkillCorner's broadcast tracking: the Bayern-Dortmund sample in
//! the kloppy wheel, at 10 fps). A frame of a period with players is on the main camera; one
//! without is a cut-away.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde::de::IgnoredAny;

/// SkillCorner's frames per second.
const FPS: f64 = 10.0;

/// Runs on and off the main camera, seconds, each complete (the first and last of a period
/// are cut short by its start and end, and are not counted).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BroadcastRuns {
    pub on_s: Vec<f64>,
    pub off_s: Vec<f64>,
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
    data: Vec<IgnoredAny>,
}

/// The runs of `period` (1 or 2) in SkillCorner structured data at `path`.
pub fn main_camera_runs(path: &Path, period: u8) -> Result<BroadcastRuns, BroadcastError> {
    let bytes = std::fs::read(path).map_err(|source| BroadcastError::Read {
        path: path.to_owned(),
        source,
    })?;
    let frames: Vec<Frame> =
        serde_json::from_slice(&bytes).map_err(|e| BroadcastError::Format {
            path: path.to_owned(),
            detail: e.to_string(),
        })?;
    let mut on_air: Vec<(u64, bool)> = frames
        .iter()
        .filter(|f| f.period == Some(period))
        .map(|f| (f.frame, !f.data.is_empty()))
        .collect();
    if on_air.is_empty() {
        return Err(BroadcastError::NoPeriod {
            path: path.to_owned(),
            period,
        });
    }
    on_air.sort_by_key(|(frame, _)| *frame);
    // (on, frames) per run, a missing frame number ending one.
    let mut runs: Vec<(bool, u64)> = Vec::new();
    let mut last_frame = None;
    for (frame, on) in on_air {
        let continues = last_frame == Some(frame.wrapping_sub(1));
        match runs.last_mut() {
            Some((state, n)) if *state == on && continues => *n += 1,
            _ => runs.push((on, 1)),
        }
        last_frame = Some(frame);
    }
    let mut out = BroadcastRuns::default();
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
        let runs = main_camera_runs(f.path(), 1).unwrap();
        assert_eq!(runs.on_s, vec![0.1]);
        assert_eq!(runs.off_s, vec![0.3]);
        assert!(matches!(
            main_camera_runs(f.path(), 2),
            Err(BroadcastError::NoPeriod { period: 2, .. })
        ));
    }

    #[test]
    fn a_file_that_is_not_tracking_data_is_named() {
        let f = write("{\"not\": 1}");
        let e = main_camera_runs(f.path(), 1).unwrap_err().to_string();
        assert!(e.contains("not SkillCorner"), "{e}");
        assert!(e.contains(&f.path().display().to_string()), "{e}");
    }
}
