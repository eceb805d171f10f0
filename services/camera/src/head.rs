//! The simulated PTZ head: velocity commands move it through a motor model with speed and
//! acceleration limits, within its pan, tilt and zoom range, as a robotic head does.

use pitchcam_runtime::config::CameraHeadConfig;

/// Position and velocity of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Axis {
    position: f64,
    velocity: f64,
    max_speed: f64,
    max_accel: f64,
    range: [f64; 2],
}

impl Axis {
    /// Advances `dt_secs` towards `target` velocity.
    fn step(&mut self, target: f64, dt_secs: f64) {
        let target = target.clamp(-self.max_speed, self.max_speed);
        let dv =
            (target - self.velocity).clamp(-self.max_accel * dt_secs, self.max_accel * dt_secs);
        let v0 = self.velocity;
        self.velocity += dv;
        self.position += (v0 + self.velocity) / 2.0 * dt_secs;
        if self.position <= self.range[0] || self.position >= self.range[1] {
            self.position = self.position.clamp(self.range[0], self.range[1]);
            self.velocity = 0.0;
        }
    }
}

/// A simulated PTZ head.
#[derive(Debug, Clone, PartialEq)]
pub struct SimHead {
    pan: Axis,
    tilt: Axis,
    fov: Axis,
}

impl SimHead {
    pub fn new(config: &CameraHeadConfig) -> Self {
        Self {
            pan: Axis {
                position: config.start_pan_deg,
                velocity: 0.0,
                max_speed: config.max_pan_dps,
                max_accel: config.max_pan_dps2,
                range: config.pan_range_deg,
            },
            tilt: Axis {
                position: config.start_tilt_deg,
                velocity: 0.0,
                max_speed: config.max_tilt_dps,
                max_accel: config.max_tilt_dps2,
                range: config.tilt_range_deg,
            },
            fov: Axis {
                position: config.start_fov_deg,
                velocity: 0.0,
                max_speed: config.max_fov_dps,
                max_accel: config.max_fov_dps * 4.0,
                range: config.fov_range_deg,
            },
        }
    }

    /// Moves the head for `dt_secs` under a velocity command (degrees per second).
    pub fn step(&mut self, pan_dps: f64, tilt_dps: f64, fov_dps: f64, dt_secs: f64) {
        let dt = dt_secs.max(0.0);
        self.pan.step(pan_dps, dt);
        self.tilt.step(tilt_dps, dt);
        self.fov.step(fov_dps, dt);
    }

    pub fn pan_deg(&self) -> f64 {
        self.pan.position
    }
    pub fn tilt_deg(&self) -> f64 {
        self.tilt.position
    }
    pub fn fov_deg(&self) -> f64 {
        self.fov.position
    }
    pub fn pan_velocity_dps(&self) -> f64 {
        self.pan.velocity
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn head() -> SimHead {
        SimHead::new(&CameraHeadConfig::default())
    }

    #[test]
    fn a_zero_command_holds_the_head_still() {
        let mut h = head();
        let start = h.clone();
        for _ in 0..500 {
            h.step(0.0, 0.0, 0.0, 0.02);
        }
        assert_eq!(h, start);
    }

    #[test]
    fn speed_and_acceleration_stay_within_limits() {
        let config = CameraHeadConfig::default();
        let mut h = head();
        let mut previous = 0.0;
        // 2 s: full speed after 0.5 s, still short of the end of the range.
        for _ in 0..100 {
            h.step(1000.0, -1000.0, 0.0, 0.02);
            let v = h.pan_velocity_dps();
            assert!(v <= config.max_pan_dps + 1e-9);
            assert!((v - previous) <= config.max_pan_dps2 * 0.02 + 1e-9);
            previous = v;
        }
        assert!(
            (previous - config.max_pan_dps).abs() < 1e-9,
            "reaches full speed"
        );
        assert!(h.tilt_deg() >= config.tilt_range_deg[0]);
    }

    #[test]
    fn the_head_stops_at_the_end_of_its_range() {
        let config = CameraHeadConfig::default();
        let mut h = head();
        for _ in 0..2000 {
            h.step(60.0, 0.0, 0.0, 0.02);
        }
        assert_eq!(h.pan_deg(), config.pan_range_deg[1]);
        assert_eq!(h.pan_velocity_dps(), 0.0);
    }

    #[test]
    fn a_constant_command_integrates_to_the_expected_angle() {
        let mut h = head();
        // 0.5 s to reach 60 deg/s at 120 deg/s^2 covers 15 deg; then 1.5 s at full speed 90 deg.
        for _ in 0..100 {
            h.step(60.0, 0.0, 0.0, 0.02);
        }
        assert!((h.pan_deg() - 105.0).abs() < 1e-6, "{}", h.pan_deg());
    }
}
