//! A framing policy file: the samples it was learnt from and both fitted policies, as
//! versioned JSON written atomically (as the internal models' files are).

use std::path::{Path, PathBuf};

use pitchcam_runtime::config::FramingStyle;
use serde::{Deserialize, Serialize};

use super::policy::{Knn, Policy, PolicyKind, Sample, lead_targets, learn_dynamics};

/// The file format's name, first key of every policy file.
pub const FORMAT: &str = "pitchcam-framing-policy";
/// The file format's version: a file of another version is refused, not guessed at.
pub const VERSION: u32 = 1;

/// Where the samples came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// What the samples framed (files from before styles say nothing: wide).
    #[serde(default)]
    pub style: FramingStyle,
    pub seed: u64,
    /// Seconds of the simulated cameraman, and the samples they gave.
    pub sim_secs: f64,
    pub sim_samples: u64,
    /// Frames of the real match's first half, and the samples they gave.
    pub real_file: String,
    pub real_samples: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyFile {
    pub format: String,
    pub version: u32,
    pub provenance: Provenance,
    pub samples: Vec<Sample>,
    /// The autoregressive policy's learnt time constants: aim along, aim across, width.
    pub tau_s: [f64; 3],
}

/// Why a policy file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum PolicyFileError {
    #[error("framing policy {path}: cannot read it: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "framing policy {path}: not a pitchcam framing policy ({detail}); make one with `pitchcam learn-framing`"
    )]
    NotAPolicy { path: PathBuf, detail: String },
    #[error(
        "framing policy {path}: format version {found}, this build reads version {VERSION}; learn it again with `pitchcam learn-framing`"
    )]
    Version { path: PathBuf, found: u32 },
    #[error("framing policy {path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
    #[error("framing policy {path}: cannot write it: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

impl PolicyFile {
    /// Learns both policies from `samples` (sorted by run, then time).
    pub fn learn(provenance: Provenance, samples: Vec<Sample>) -> Self {
        let tau_s = learn_dynamics(&Knn::fit(&samples), &samples);
        Self {
            format: FORMAT.into(),
            version: VERSION,
            provenance,
            samples,
            tau_s,
        }
    }

    /// The policy of `kind`, ready to run.
    pub fn policy(&self, kind: PolicyKind) -> Policy {
        let knn = Knn::fit(&self.samples);
        match kind {
            PolicyKind::Knn => Policy::knn(knn),
            PolicyKind::Autoregressive => {
                let features: Vec<_> = self.samples.iter().map(|s| s.features).collect();
                let lead = lead_targets(&self.samples, self.tau_s);
                Policy::autoregressive(knn.with_targets(&features, &lead), self.tau_s)
            }
        }
    }

    /// Writes the file atomically: a temporary file beside it, synced, renamed over `path`.
    pub fn save(&self, path: &Path) -> Result<(), PolicyFileError> {
        pitchcam_runtime::files::save_json(path, self).map_err(|source| PolicyFileError::Write {
            path: path.to_owned(),
            source,
        })
    }

    pub fn load(path: &Path) -> Result<Self, PolicyFileError> {
        use pitchcam_runtime::files::{Refused, load_versioned};
        let file: PolicyFile = load_versioned(path, FORMAT, VERSION).map_err(|r| {
            let path = path.to_owned();
            match r {
                Refused::Read(source) => PolicyFileError::Read { path, source },
                Refused::OtherFormat(detail) => PolicyFileError::NotAPolicy { path, detail },
                Refused::Version(found) => PolicyFileError::Version { path, found },
                Refused::Corrupt(e) => PolicyFileError::Invalid {
                    path,
                    reason: format!("truncated or corrupt: {e}"),
                },
            }
        })?;
        let invalid = |reason: String| PolicyFileError::Invalid {
            path: path.to_owned(),
            reason,
        };
        if file.samples.is_empty() {
            return Err(invalid("no samples".into()));
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if let Some(i) = file
            .samples
            .iter()
            .position(|s| !finite(&s.features) || !finite(&s.target) || !s.t_s.is_finite())
        {
            return Err(invalid(format!("sample {i} is not finite")));
        }
        if file
            .tau_s
            .iter()
            .any(|t| !(t.is_finite() && (0.01..=100.0).contains(t)))
        {
            return Err(invalid(format!(
                "tau_s {:?}: each must be within 0.01..=100 s",
                file.tau_s
            )));
        }
        Ok(file)
    }
}
