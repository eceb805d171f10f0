//! The robot's learnt internal models (the paper's section 3): what its own motor commands do
//! to the image, learnt from motor babbling.
//!
//! - The forward model maps (zoom state, command) to the motion vision then reports.
//! - The inverse model maps (zoom state, desired motion) to the command that makes it.
//!
//! Each is built two ways: K nearest neighbours with Gaussian distance weighting on a kd-tree
//! (the paper's method, [`knn`]), and a radial-basis-function network fitted by least squares
//! ([`rbf`]). Both read and answer in the same units: the zoom state as the logarithm of the
//! field of view, motion in image widths per second (so that neither the frame size nor the
//! frame rate is part of the model), commands in degrees per second.
//!
//! A model file holds the babbling samples and both fitted models, as versioned JSON written
//! atomically; see [`ModelFile`].

pub mod knn;
pub mod rbf;

use std::path::{Path, PathBuf};

use pitchcam_messages::{Features, flags};
use serde::{Deserialize, Serialize};

pub use knn::Knn;
pub use rbf::Rbf;

/// The file format's name, first key of every model file.
pub const FORMAT: &str = "pitchcam-internal-model";
/// The file format's version: a file of another version is refused, not guessed at.
pub const VERSION: u32 = 1;

/// Inputs and outputs of every model: four numbers in, three out.
pub type Input = [f64; 4];
pub type Output = [f64; 3];

/// The camera's motion between two frames, free of frame size and rate.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    /// Image motion at the centre, image widths per second, x right.
    pub x: f64,
    /// Image motion at the centre, image widths per second, y down.
    pub y: f64,
    /// Zoom: the logarithm of the image scale change per second (positive zooms in).
    pub zoom: f64,
}

impl Motion {
    /// The camera motion a features message reports, spread over `interval_secs`: the
    /// similarity transform when vision found one, else the mean flow (then without zoom).
    pub fn from_features(features: &Features, interval_secs: f64) -> Option<Self> {
        if interval_secs <= 0.0 || features.image_width == 0 {
            return None;
        }
        let width = features.image_width as f64;
        let (dx, dy, scale) = if features.flags & flags::MOTION_VALID != 0 {
            (
                features.motion_centre_dx_px as f64,
                features.motion_centre_dy_px as f64,
                features.motion_scale as f64,
            )
        } else if features.flags & flags::FLOW_VALID != 0 {
            (features.flow_dx_px as f64, features.flow_dy_px as f64, 1.0)
        } else {
            return None;
        };
        if !(scale > 0.0 && dx.is_finite() && dy.is_finite() && scale.is_finite()) {
            return None;
        }
        Some(Self {
            x: dx / width / interval_secs,
            y: dy / width / interval_secs,
            zoom: scale.ln() / interval_secs,
        })
    }

    pub fn as_array(&self) -> Output {
        [self.x, self.y, self.zoom]
    }

    pub fn from_array(a: Output) -> Self {
        Self {
            x: a[0],
            y: a[1],
            zoom: a[2],
        }
    }
}

/// A PTZ velocity command, degrees per second.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Command {
    pub pan_dps: f64,
    pub tilt_dps: f64,
    pub fov_dps: f64,
}

impl Command {
    pub fn as_array(&self) -> Output {
        [self.pan_dps, self.tilt_dps, self.fov_dps]
    }

    pub fn from_array(a: Output) -> Self {
        Self {
            pan_dps: a[0],
            tilt_dps: a[1],
            fov_dps: a[2],
        }
    }
}

/// One babbling sample: the command, the field of view it was given at, and the motion the
/// robot's vision then reported.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub fov_deg: f64,
    pub command: Command,
    pub motion: Motion,
}

impl Sample {
    pub fn forward_input(&self) -> Input {
        forward_input(self.fov_deg, self.command)
    }
    pub fn inverse_input(&self) -> Input {
        inverse_input(self.fov_deg, self.motion)
    }
}

/// The forward model's input: zoom state and command.
pub fn forward_input(fov_deg: f64, command: Command) -> Input {
    [
        fov_deg.max(1e-3).ln(),
        command.pan_dps,
        command.tilt_dps,
        command.fov_dps,
    ]
}

/// The inverse model's input: zoom state and desired motion.
pub fn inverse_input(fov_deg: f64, motion: Motion) -> Input {
    [fov_deg.max(1e-3).ln(), motion.x, motion.y, motion.zoom]
}

/// Per-dimension centring and scaling, so that distances weigh every input alike.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Standardise {
    pub mean: Input,
    pub scale: Input,
}

impl Standardise {
    pub fn fit(inputs: &[Input]) -> Self {
        let n = inputs.len().max(1) as f64;
        let mut mean = [0.0; 4];
        for x in inputs {
            for (m, v) in mean.iter_mut().zip(x) {
                *m += v / n;
            }
        }
        let mut scale = [0.0; 4];
        for x in inputs {
            for ((s, v), m) in scale.iter_mut().zip(x).zip(&mean) {
                *s += (v - m) * (v - m) / n;
            }
        }
        for s in &mut scale {
            *s = if *s > 1e-18 { s.sqrt() } else { 1.0 };
        }
        Self { mean, scale }
    }

    pub fn apply(&self, x: &Input) -> Input {
        std::array::from_fn(|i| (x[i] - self.mean[i]) / self.scale[i])
    }
}

/// Which way a model is built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Knn,
    Rbf,
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Method::Knn => "knn",
            Method::Rbf => "rbf",
        })
    }
}

/// A fitted regression from four numbers to three.
#[derive(Debug, Clone)]
pub enum Regressor {
    Knn(Knn),
    Rbf(Rbf),
}

impl Regressor {
    pub fn fit(method: Method, inputs: &[Input], outputs: &[Output], seed: u64) -> Self {
        match method {
            Method::Knn => Regressor::Knn(Knn::fit(inputs, outputs)),
            Method::Rbf => Regressor::Rbf(Rbf::fit(inputs, outputs, seed)),
        }
    }

    pub fn predict(&self, x: &Input) -> Output {
        match self {
            Regressor::Knn(m) => m.predict(x),
            Regressor::Rbf(m) => m.predict(x),
        }
    }
}

/// The forward model's inputs and outputs, then the inverse model's, from the samples.
type TrainingSets = (Vec<Input>, Vec<Output>, Vec<Input>, Vec<Output>);

fn training_sets(samples: &[Sample]) -> TrainingSets {
    (
        samples.iter().map(Sample::forward_input).collect(),
        samples.iter().map(|s| s.motion.as_array()).collect(),
        samples.iter().map(Sample::inverse_input).collect(),
        samples.iter().map(|s| s.command.as_array()).collect(),
    )
}

/// The inverse network's seed: another stream than the forward network's.
fn inverse_seed(seed: u64) -> u64 {
    seed ^ 0x9e37_79b9
}

/// A forward and an inverse model built one way.
#[derive(Debug, Clone)]
pub struct InternalModels {
    pub forward: Regressor,
    pub inverse: Regressor,
}

impl InternalModels {
    pub fn fit(method: Method, samples: &[Sample], seed: u64) -> Self {
        let (fx, fy, ix, iy) = training_sets(samples);
        Self {
            forward: Regressor::fit(method, &fx, &fy, seed),
            inverse: Regressor::fit(method, &ix, &iy, inverse_seed(seed)),
        }
    }

    /// The motion a command is expected to make at a field of view.
    pub fn expected_motion(&self, fov_deg: f64, command: Command) -> Motion {
        Motion::from_array(self.forward.predict(&forward_input(fov_deg, command)))
    }

    /// The command expected to make a motion at a field of view.
    ///
    /// KNN answers as the paper's does, from the samples reversed. The RBF inverse network's
    /// answer is refined by inverting the forward network (Gauss-Newton, three steps): a
    /// network fitted from measured motion to command learns a gain too low by the share of
    /// measurement noise in the motion (regression dilution), while the forward network is
    /// fitted the other way round, from exact commands, and is not biased so.
    pub fn command_for(&self, fov_deg: f64, motion: Motion) -> Command {
        let mut c = self.inverse.predict(&inverse_input(fov_deg, motion));
        if let Regressor::Rbf(forward) = &self.forward {
            let target = motion.as_array();
            let z = fov_deg.max(1e-3).ln();
            let f = |c: &Output| forward.predict(&[z, c[0], c[1], c[2]]);
            for _ in 0..3 {
                let y = f(&c);
                let r: Output = std::array::from_fn(|i| target[i] - y[i]);
                // Jacobian by forward differences, 0.05 deg/s a step.
                let h = 0.05;
                let mut j = nalgebra::Matrix3::<f64>::zeros();
                for k in 0..3 {
                    let mut ck = c;
                    ck[k] += h;
                    let yk = f(&ck);
                    for i in 0..3 {
                        j[(i, k)] = (yk[i] - y[i]) / h;
                    }
                }
                let Some(step) = j.lu().solve(&nalgebra::Vector3::from(r)) else {
                    break;
                };
                // A step beyond 20 deg/s means the forward model is flat here: keep the
                // inverse network's answer.
                if !step.iter().all(|v| v.is_finite() && v.abs() < 20.0) {
                    break;
                }
                for k in 0..3 {
                    c[k] += step[k];
                }
            }
        }
        Command::from_array(c)
    }
}

/// Samples the forward model cannot explain: a measurement where vision tracked something
/// else in both measured frames (they agree with each other, and are wrong together). A
/// forward RBF network is fitted to all the samples, and those whose residual on any output
/// exceeds `k` robust standard deviations (1.4826 median absolute deviations) are dropped;
/// twice, since one far outlier bends the first fit. Returns the kept samples and how many
/// were dropped.
pub fn reject_outliers(samples: &[Sample], seed: u64, k: f64) -> (Vec<Sample>, usize) {
    let mut kept = samples.to_vec();
    for _ in 0..2 {
        if kept.len() < 20 {
            break;
        }
        let x: Vec<Input> = kept.iter().map(Sample::forward_input).collect();
        let y: Vec<Output> = kept.iter().map(|s| s.motion.as_array()).collect();
        let net = Rbf::fit(&x, &y, seed);
        let residuals: Vec<Output> = x
            .iter()
            .zip(&y)
            .map(|(xi, yi)| {
                let p = net.predict(xi);
                std::array::from_fn(|i| (yi[i] - p[i]).abs())
            })
            .collect();
        let sigma: [f64; 3] = std::array::from_fn(|i| {
            let mut r: Vec<f64> = residuals.iter().map(|r| r[i]).collect();
            r.sort_by(f64::total_cmp);
            (1.4826 * r[r.len() / 2]).max(1e-9)
        });
        let before = kept.len();
        kept = kept
            .into_iter()
            .zip(&residuals)
            .filter(|(_, r)| (0..3).all(|i| r[i] <= k * sigma[i]))
            .map(|(s, _)| s)
            .collect();
        if kept.len() == before {
            break;
        }
    }
    let dropped = samples.len() - kept.len();
    (kept, dropped)
}

/// What the babbling was: where, how, and how much.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Babbling {
    pub seed: u64,
    /// The robot's frames: size and rate.
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    /// Command ranges babbled, degrees per second: `[-max, max]` each.
    pub max_pan_dps: f64,
    pub max_tilt_dps: f64,
    pub max_fov_dps: f64,
    /// Fields of view babbled within, degrees.
    pub fov_range_deg: [f64; 2],
    /// Commands whose motion the robot's vision could not measure (no pitch in view, or the
    /// two measured frames disagreed).
    pub unmeasured: u64,
    /// Measured samples dropped as outliers by [`reject_outliers`].
    #[serde(default)]
    pub outliers: u64,
}

/// The RBF networks as stored: refitting on load would give the same, but the file holds the
/// model it was evaluated as.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoredRbf {
    pub forward: Rbf,
    pub inverse: Rbf,
}

/// A model file: the samples, and the RBF networks fitted to all of them. The KNN models are
/// the samples themselves (rebuilt into a kd-tree on load).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    pub format: String,
    pub version: u32,
    pub babbling: Babbling,
    pub samples: Vec<Sample>,
    pub rbf: StoredRbf,
}

/// Why a model file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("model file {path}: cannot read it: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("model file {path}: not a pitchcam model ({detail}); make one with `pitchcam learn`")]
    NotAModel { path: PathBuf, detail: String },
    #[error(
        "model file {path}: truncated or corrupt ({detail}); learn it again with `pitchcam learn`"
    )]
    Corrupt { path: PathBuf, detail: String },
    #[error(
        "model file {path}: format version {found}, this build reads version {VERSION}; learn it again with `pitchcam learn`"
    )]
    Version { path: PathBuf, found: u32 },
    #[error("model file {path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
    #[error("model file {path}: cannot write it: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

impl ModelFile {
    pub fn new(babbling: Babbling, samples: Vec<Sample>) -> Self {
        let (fx, fy, ix, iy) = training_sets(&samples);
        let rbf = StoredRbf {
            forward: Rbf::fit(&fx, &fy, babbling.seed),
            inverse: Rbf::fit(&ix, &iy, inverse_seed(babbling.seed)),
        };
        Self {
            format: FORMAT.into(),
            version: VERSION,
            babbling,
            samples,
            rbf,
        }
    }

    /// The models built one way: KNN from the samples, RBF as stored.
    pub fn models(&self, method: Method) -> InternalModels {
        match method {
            Method::Rbf => InternalModels {
                forward: Regressor::Rbf(self.rbf.forward.clone()),
                inverse: Regressor::Rbf(self.rbf.inverse.clone()),
            },
            Method::Knn => InternalModels::fit(Method::Knn, &self.samples, self.babbling.seed),
        }
    }

    /// Writes the file atomically: to a temporary file beside it, synced, then renamed over
    /// `path`, so that a reader sees the old file or the new one, never half of one.
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        pitchcam_runtime::files::save_json(path, self).map_err(|source| ModelError::Write {
            path: path.to_owned(),
            source,
        })
    }

    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let bytes = std::fs::read(path).map_err(|source| ModelError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&bytes, path)
    }

    /// Parses a model file's bytes; `path` names it in errors.
    pub fn parse(bytes: &[u8], path: &Path) -> Result<Self, ModelError> {
        use pitchcam_runtime::files::{Refused, parse_versioned};
        let path = path.to_owned();
        let file: ModelFile = parse_versioned(bytes, FORMAT, VERSION).map_err(|r| match r {
            Refused::Read(source) => ModelError::Read {
                path: path.clone(),
                source,
            },
            Refused::OtherFormat(detail) => ModelError::NotAModel {
                path: path.clone(),
                detail,
            },
            Refused::Version(found) => ModelError::Version {
                path: path.clone(),
                found,
            },
            Refused::Corrupt(detail) => ModelError::Corrupt {
                path: path.clone(),
                detail,
            },
        })?;
        file.check(&path)?;
        Ok(file)
    }

    fn check(&self, path: &Path) -> Result<(), ModelError> {
        let invalid = |reason: String| ModelError::Invalid {
            path: path.to_owned(),
            reason,
        };
        if self.samples.len() < 10 {
            return Err(invalid(format!(
                "{} samples; a model needs at least 10",
                self.samples.len()
            )));
        }
        let finite = |a: &[f64]| a.iter().all(|v| v.is_finite());
        if let Some(i) = self.samples.iter().position(|s| {
            !(s.fov_deg > 0.0
                && finite(&s.command.as_array())
                && finite(&s.motion.as_array())
                && s.fov_deg.is_finite())
        }) {
            return Err(invalid(format!(
                "sample {i} is not finite or has no field of view"
            )));
        }
        for (name, net) in [
            ("forward", &self.rbf.forward),
            ("inverse", &self.rbf.inverse),
        ] {
            net.check()
                .map_err(|e| invalid(format!("RBF {name} model: {e}")))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    /// Samples from a pinhole camera (the hand-written model's physics): enough to test the
    /// learning machinery. The learnt models themselves are tested on real babbling in
    /// `tests/tests/imitation.rs`.
    pub(crate) fn pinhole_samples(n: usize, seed: u64) -> Vec<Sample> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let fov_deg: f64 = rng.gen_range(12.0..48.0);
                let command = Command {
                    pan_dps: rng.gen_range(-30.0..30.0),
                    tilt_dps: rng.gen_range(-8.0..8.0),
                    fov_dps: rng.gen_range(-8.0..8.0),
                };
                let f = 0.5 / (fov_deg.to_radians() / 2.0).tan();
                let zoom = -(command.fov_dps.to_radians() / 2.0)
                    / (fov_deg.to_radians() / 2.0).sin()
                    / (fov_deg.to_radians() / 2.0).cos();
                Sample {
                    fov_deg,
                    command,
                    motion: Motion {
                        x: -f * command.pan_dps.to_radians(),
                        y: f * command.tilt_dps.to_radians(),
                        zoom,
                    },
                }
            })
            .collect()
    }

    fn babbling() -> Babbling {
        Babbling {
            seed: 3,
            width: 640,
            height: 360,
            fps: 25.0,
            max_pan_dps: 30.0,
            max_tilt_dps: 8.0,
            max_fov_dps: 8.0,
            fov_range_deg: [12.0, 48.0],
            unmeasured: 0,
            outliers: 0,
        }
    }

    #[test]
    fn both_inverse_models_undo_the_forward_physics_on_held_out_samples() {
        let train = pinhole_samples(1500, 1);
        let test = pinhole_samples(200, 2);
        for (method, tolerance_dps) in [(Method::Knn, 2.0), (Method::Rbf, 0.5)] {
            let models = InternalModels::fit(method, &train, 7);
            let mut sq = 0.0;
            for s in &test {
                let c = models.command_for(s.fov_deg, s.motion);
                sq += (c.pan_dps - s.command.pan_dps).powi(2);
            }
            let rmse = (sq / test.len() as f64).sqrt();
            // 10 % of the 30 deg/s range would be 3 deg/s: both must do far better.
            assert!(rmse < tolerance_dps, "{method}: pan RMSE {rmse:.3} deg/s");
        }
    }

    #[test]
    fn an_outlier_is_dropped_and_good_samples_are_kept() {
        // Measured motion is noisy: 0.02 image widths per second, about what vision gives.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut samples = pinhole_samples(800, 9);
        for s in &mut samples {
            s.motion.x += rng.gen_range(-0.02..0.02);
            s.motion.y += rng.gen_range(-0.02..0.02);
            s.motion.zoom += rng.gen_range(-0.02..0.02);
        }
        let clean = samples.len();
        samples[17].motion = Motion {
            x: -9.0,
            y: 6.0,
            zoom: 4.6,
        };
        let (kept, dropped) = reject_outliers(&samples, 1, 40.0);
        assert_eq!(dropped, 1, "exactly the bad one");
        assert_eq!(kept.len(), clean - 1);
        assert!(!kept.contains(&samples[17]));
    }

    #[test]
    fn a_file_round_trips_and_bad_files_are_told_apart() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("robot.model");
        let file = ModelFile::new(babbling(), pinhole_samples(300, 5));
        file.save(&path).unwrap();
        let loaded = ModelFile::load(&path).unwrap();
        assert_eq!(loaded, file);

        let bytes = std::fs::read(&path).unwrap();
        let truncated = ModelFile::parse(&bytes[..bytes.len() / 2], &path).unwrap_err();
        assert!(
            matches!(truncated, ModelError::Corrupt { .. }),
            "{truncated}"
        );
        assert!(truncated.to_string().contains("robot.model"), "{truncated}");

        let text = String::from_utf8(bytes).unwrap();
        let other = text.replacen("\"version\":1", "\"version\":2", 1);
        let e = ModelFile::parse(other.as_bytes(), &path).unwrap_err();
        assert!(matches!(e, ModelError::Version { found: 2, .. }), "{e}");

        let e = ModelFile::parse(b"\x89PNG\r\n", &path).unwrap_err();
        assert!(matches!(e, ModelError::NotAModel { .. }), "{e}");
        let e =
            ModelFile::parse(b"{\"format\":\"something-else\",\"version\":1}", &path).unwrap_err();
        assert!(matches!(e, ModelError::NotAModel { .. }), "{e}");

        let e = ModelFile::load(&dir.path().join("missing.model")).unwrap_err();
        assert!(matches!(e, ModelError::Read { .. }), "{e}");
        assert!(e.to_string().contains("missing.model"), "{e}");
    }

    #[test]
    fn saving_replaces_the_file_whole() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.json");
        std::fs::write(&path, "old").unwrap();
        ModelFile::new(babbling(), pinhole_samples(50, 1))
            .save(&path)
            .unwrap();
        assert!(ModelFile::load(&path).is_ok());
        // Nothing but the model is left in the folder: the temporary file was renamed.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
