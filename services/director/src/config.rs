//! The director's configuration (`config/director.toml`): its model, the cameras it chooses
//! between and which model state each films, and the master view it reads the game from.

use std::path::{Path, PathBuf};

use pitchcam_messages::{CameraId, MAX_PROGRAMME_CAMERAS};
use serde::Deserialize;

use crate::DirectorModel;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DirectorConfig {
    /// The director file (`pitchcam learn-director`).
    pub model: PathBuf,
    /// Whose shot lengths and cuts at play entering a penalty area: `broadcast` (a real
    /// broadcast's) or `simulator`.
    #[serde(default = "default_profile")]
    pub profile: String,
    /// The camera whose tracks tell the game (the ball's zone): one of `camera`.
    pub master: String,
    /// The seed of the director's draws.
    #[serde(default)]
    pub seed: u64,
    /// A camera whose features or pose have not come for this long is down, seconds.
    #[serde(default = "default_up_timeout")]
    pub up_timeout_secs: f64,
    /// How often the director steps on its own clock when no tracks come, milliseconds.
    #[serde(default = "default_clock_step")]
    pub clock_step_ms: u64,
    /// The cameras, each with the model state it films (`main`, `tight`, `behind-goal`,
    /// `crowd`).
    #[serde(rename = "camera")]
    pub cameras: Vec<CameraEntry>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraEntry {
    pub id: String,
    pub state: String,
}

fn default_profile() -> String {
    "broadcast".into()
}

fn default_up_timeout() -> f64 {
    0.5
}

fn default_clock_step() -> u64 {
    100
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("director configuration {path}: cannot read it: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("director configuration {path}: {detail}")]
    Parse { path: PathBuf, detail: String },
    #[error("director configuration {path}: {key}: {reason}")]
    Invalid {
        path: PathBuf,
        key: String,
        reason: String,
    },
    #[error(transparent)]
    Model(#[from] crate::ModelError),
}

impl DirectorConfig {
    /// Reads and checks the configuration at `path`, and the model it names.
    pub fn load(path: &Path) -> Result<(Self, DirectorModel), ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        let config: Self = toml::from_str(&text).map_err(|e| ConfigError::Parse {
            path: path.to_owned(),
            detail: e.to_string(),
        })?;
        config
            .check()
            .map_err(|(key, reason)| ConfigError::Invalid {
                path: path.to_owned(),
                key,
                reason,
            })?;
        let model = DirectorModel::load(&config.model)?;
        config
            .check_against(&model)
            .map_err(|(key, reason)| ConfigError::Invalid {
                path: path.to_owned(),
                key,
                reason,
            })?;
        Ok((config, model))
    }

    /// Every value in range; `Err((key, reason))` names the first that is not.
    pub fn check(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, reason: String| Err((key.to_owned(), reason));
        if !(self.up_timeout_secs.is_finite() && (0.04..=10.0).contains(&self.up_timeout_secs)) {
            return bad(
                "up_timeout_secs",
                format!("{}: give 0.04 to 10 seconds", self.up_timeout_secs),
            );
        }
        if !(10..=1000).contains(&self.clock_step_ms) {
            return bad(
                "clock_step_ms",
                format!("{}: give 10 to 1000 milliseconds", self.clock_step_ms),
            );
        }
        if self.cameras.is_empty() || self.cameras.len() > MAX_PROGRAMME_CAMERAS {
            return bad(
                "camera",
                format!(
                    "{} cameras: give 1 to {MAX_PROGRAMME_CAMERAS} [[camera]] entries",
                    self.cameras.len()
                ),
            );
        }
        for (i, c) in self.cameras.iter().enumerate() {
            if let Err(e) = CameraId::new(&c.id) {
                return bad(&format!("camera[{i}].id"), e.to_string());
            }
            if self.cameras[..i].iter().any(|o| o.id == c.id) {
                return bad(
                    &format!("camera[{i}].id"),
                    format!("{:?} is listed twice", c.id),
                );
            }
            if self.cameras[..i].iter().any(|o| o.state == c.state) {
                return bad(
                    &format!("camera[{i}].state"),
                    format!("{:?} is filmed by two cameras; give each its own", c.state),
                );
            }
        }
        if !self.cameras.iter().any(|c| c.id == self.master) {
            return bad(
                "master",
                format!("{:?} is not one of the [[camera]] ids", self.master),
            );
        }
        Ok(())
    }

    fn check_against(&self, model: &DirectorModel) -> Result<(), (String, String)> {
        if model.profile(&self.profile).is_none() {
            let names: Vec<&str> = model.profiles.iter().map(|p| p.name.as_str()).collect();
            return Err((
                "profile".into(),
                format!("{:?}: the model has {names:?}", self.profile),
            ));
        }
        for (i, c) in self.cameras.iter().enumerate() {
            if model.state(&c.state).is_none() {
                return Err((
                    format!("camera[{i}].state"),
                    format!("{:?}: the model's cameras are {:?}", c.state, model.states),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(extra: &str, cameras: &str) -> Result<DirectorConfig, String> {
        let text = format!("model = \"m\"\nmaster = \"main\"\n{extra}\n{cameras}");
        let c: DirectorConfig = toml::from_str(&text).map_err(|e| e.to_string())?;
        c.check().map_err(|(k, r)| format!("{k}: {r}"))?;
        Ok(c)
    }

    const TWO: &str = "[[camera]]\nid = \"main\"\nstate = \"main\"\n[[camera]]\nid = \"tight\"\nstate = \"tight\"\n";

    #[test]
    fn a_good_configuration_has_its_defaults() {
        let c = config("", TWO).unwrap();
        assert_eq!(c.profile, "broadcast");
        assert_eq!(c.up_timeout_secs, 0.5);
        assert_eq!(c.clock_step_ms, 100);
        assert_eq!(c.cameras.len(), 2);
        // TOML's integers are i64: its largest is the largest seed a file can give.
        assert!(config("seed = 9223372036854775807", TWO).is_ok());
    }

    #[test]
    fn every_value_out_of_range_is_named() {
        for (extra, key) in [
            ("up_timeout_secs = 0.0", "up_timeout_secs"),
            ("up_timeout_secs = -1.0", "up_timeout_secs"),
            ("up_timeout_secs = nan", "up_timeout_secs"),
            ("up_timeout_secs = inf", "up_timeout_secs"),
            (
                "up_timeout_secs = 1.7976931348623157e308",
                "up_timeout_secs",
            ),
            ("clock_step_ms = 0", "clock_step_ms"),
            ("clock_step_ms = -1", "clock_step_ms"),
            ("clock_step_ms = 18446744073709551615", "clock_step_ms"),
            ("seed = -1", "seed"),
            ("seed = 18446744073709551615", "seed"),
        ] {
            let e = config(extra, TWO).unwrap_err();
            assert!(e.contains(key), "{extra}: {e}");
        }
        let e = config("", "camera = []").unwrap_err();
        assert!(e.contains("camera"), "{e}");
        let e = config("", &TWO.replace("\"tight\"\nstate", "\"main\"\nstate")).unwrap_err();
        assert!(e.contains("listed twice"), "{e}");
        let e = config("", &TWO.replace("state = \"tight\"", "state = \"main\"")).unwrap_err();
        assert!(e.contains("two cameras"), "{e}");
        let e = config("", &TWO.replace("id = \"main\"", "id = \"Main!\"")).unwrap_err();
        assert!(e.contains("camera[0].id"), "{e}");
        let e = config("", &TWO.replace("id = \"main\"", "id = \"wide\"")).unwrap_err();
        assert!(e.contains("master"), "{e}");
        let e = config("colour = 1", TWO).unwrap_err();
        assert!(e.contains("colour"), "{e}");
    }
}
