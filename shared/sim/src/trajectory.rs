//! A first demonstrator camera: a smooth, seeded pan-and-tilt path, as a stand-in for the
//! cameraman model.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::camera::PtzState;

/// Sum-of-sines pan and tilt with seeded phases.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepTrajectory {
    phases: [f64; 3],
    pub fov_deg: f64,
}

impl SweepTrajectory {
    pub fn new(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_7a11);
        let mut phase = || rng.gen_range(0.0..std::f64::consts::TAU);
        Self {
            phases: [phase(), phase(), phase()],
            fov_deg: 30.0,
        }
    }

    /// Where the camera points `t_secs` into the clip.
    pub fn at(&self, t_secs: f64) -> PtzState {
        use std::f64::consts::TAU;
        let [a, b, c] = self.phases;
        PtzState {
            pan_deg: 25.0 * (TAU * t_secs / 14.0 + a).sin() + 8.0 * (TAU * t_secs / 5.3 + b).sin(),
            tilt_deg: -12.0 + 1.5 * (TAU * t_secs / 9.0 + c).sin(),
            fov_deg: self.fov_deg,
        }
    }
}
