//! `[tracking]`: the particle-filter tracking worker.

use serde::{Deserialize, Serialize};

use super::ConfigError;
use super::check::{check_count, check_range};

/// Tracking: a particle filter per player (`pitchcam-tracking`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackingConfig {
    /// Start the tracking worker with the pipeline.
    pub enabled: bool,
    /// Particles per player.
    pub particles: u32,
    /// Noise of the constant-velocity motion per frame in the image: position, pixels, and
    /// velocity, pixels per frame.
    pub position_noise_px: f64,
    pub velocity_noise_px: f64,
    /// The same on the pitch plane (when the ground homography is known): metres, and
    /// metres per frame.
    pub position_noise_m: f64,
    pub velocity_noise_m: f64,
    /// Standard deviation of the position likelihood, in player heights.
    pub position_sigma_heights: f64,
    /// How much the players' colours count (0: not at all).
    pub appearance_power: f64,
    /// Detections in a row a new track needs to be confirmed (and published).
    pub confirm_hits: u32,
    /// Frames without a detection after which a track ends.
    pub max_misses: u32,
    /// On the pitch plane: frames a player may be out of the view and still be found again
    /// under his id when the camera comes back.
    pub max_unseen_frames: u32,
    /// Seed of the filter's random numbers: a seeded run is reproducible.
    pub seed: u64,
}

impl Default for TrackingConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            particles: 200,
            position_noise_px: 1.5,
            velocity_noise_px: 0.4,
            position_noise_m: 0.05,
            velocity_noise_m: 0.02,
            position_sigma_heights: 0.2,
            appearance_power: 3.0,
            confirm_hits: 3,
            max_misses: 12,
            max_unseen_frames: 250,
            seed: 1,
        }
    }
}

impl TrackingConfig {
    /// Checks the section's values (`tracking.*`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_count("tracking.particles", self.particles, 1..=100_000)?;
        check_count("tracking.confirm_hits", self.confirm_hits, 1..=1000)?;
        check_count("tracking.max_misses", self.max_misses, 0..=10_000)?;
        check_count(
            "tracking.max_unseen_frames",
            self.max_unseen_frames,
            0..=1_000_000,
        )?;
        check_range(
            "tracking.position_noise_m",
            self.position_noise_m,
            0.0..=100.0,
        )?;
        check_range(
            "tracking.velocity_noise_m",
            self.velocity_noise_m,
            0.0..=100.0,
        )?;
        check_range(
            "tracking.position_noise_px",
            self.position_noise_px,
            0.0..=1000.0,
        )?;
        check_range(
            "tracking.velocity_noise_px",
            self.velocity_noise_px,
            0.0..=1000.0,
        )?;
        check_range(
            "tracking.position_sigma_heights",
            self.position_sigma_heights,
            0.01..=100.0,
        )?;
        check_range(
            "tracking.appearance_power",
            self.appearance_power,
            0.0..=100.0,
        )?;
        Ok(())
    }
}
