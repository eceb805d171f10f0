//! The motor model of a robotic PTZ head: velocity commands reach the motors after a short
//! first-order lag, and move each axis within its speed, acceleration and range limits. The
//! simulated broadcast cameras and the simulated robot camera both move through it.

/// Pan, tilt and zoom of a head, in degrees: pan positive to the right, tilt positive up,
/// zoom as the horizontal field of view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PtzState {
    pub pan_deg: f64,
    pub tilt_deg: f64,
    pub fov_deg: f64,
}

/// Limits of one axis, in degrees (fov for zoom).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisLimits {
    pub max_speed_dps: f64,
    pub max_accel_dps2: f64,
    pub range_deg: [f64; 2],
}

/// Limits of a whole head.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorLimits {
    pub pan: AxisLimits,
    pub tilt: AxisLimits,
    pub fov: AxisLimits,
    /// Time constant of the command lag, seconds (0: none).
    pub lag_secs: f64,
}

impl Default for MotorLimits {
    /// A broadcast robotic head: 60 deg/s pan, 30 deg/s tilt, zoom 3 to 60 degrees.
    fn default() -> Self {
        Self {
            pan: AxisLimits {
                max_speed_dps: 60.0,
                max_accel_dps2: 120.0,
                range_deg: [-170.0, 170.0],
            },
            tilt: AxisLimits {
                max_speed_dps: 30.0,
                max_accel_dps2: 60.0,
                range_deg: [-40.0, 30.0],
            },
            fov: AxisLimits {
                max_speed_dps: 20.0,
                max_accel_dps2: 80.0,
                range_deg: [3.0, 60.0],
            },
            lag_secs: 0.05,
        }
    }
}

/// Position, velocity and lagged command of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Axis {
    limits: AxisLimits,
    position: f64,
    velocity: f64,
    /// The command as the motor sees it, after the lag.
    lagged_command: f64,
}

impl Axis {
    fn command(&mut self, command: AxisCommand, lag_secs: f64, dt_secs: f64) {
        match command {
            AxisCommand::Velocity(v) => self.step(v, lag_secs, dt_secs),
            AxisCommand::Position { target, speed_dps } => {
                let [lo, hi] = self.limits.range_deg;
                let speed = speed_dps.clamp(0.0, self.limits.max_speed_dps);
                let step =
                    (target.clamp(lo, hi) - self.position).clamp(-speed * dt_secs, speed * dt_secs);
                self.position += step;
                self.velocity = if dt_secs > 0.0 { step / dt_secs } else { 0.0 };
                self.lagged_command = self.velocity;
            }
        }
    }

    fn new(limits: AxisLimits, position: f64) -> Self {
        Self {
            limits,
            position: position.clamp(limits.range_deg[0], limits.range_deg[1]),
            velocity: 0.0,
            lagged_command: 0.0,
        }
    }

    fn step(&mut self, command_dps: f64, lag_secs: f64, dt_secs: f64) {
        let max = self.limits.max_speed_dps;
        let command = command_dps.clamp(-max, max);
        // Exact first-order lag over the step, so the result does not depend on step size.
        let keep = if lag_secs > 0.0 {
            (-dt_secs / lag_secs).exp()
        } else {
            0.0
        };
        self.lagged_command = command + (self.lagged_command - command) * keep;
        let a = self.limits.max_accel_dps2 * dt_secs;
        let v0 = self.velocity;
        self.velocity += (self.lagged_command - self.velocity).clamp(-a, a);
        self.position += (v0 + self.velocity) / 2.0 * dt_secs;
        let [lo, hi] = self.limits.range_deg;
        if self.position <= lo || self.position >= hi {
            self.position = self.position.clamp(lo, hi);
            self.velocity = 0.0;
            self.lagged_command = 0.0;
        }
    }
}

/// What one axis is told for a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AxisCommand {
    /// A velocity, through the motor model (its lag, acceleration and speed limits).
    Velocity(f64),
    /// A position to reach, straight, at up to a speed: a VISCA position move or preset
    /// recall, which a real head's own servo loop runs.
    Position { target: f64, speed_dps: f64 },
}

/// A simulated PTZ head driven by velocity commands.
#[derive(Debug, Clone, PartialEq)]
pub struct PtzHead {
    pan: Axis,
    tilt: Axis,
    fov: Axis,
    lag_secs: f64,
}

impl PtzHead {
    pub fn new(limits: &MotorLimits, start: PtzState) -> Self {
        Self {
            pan: Axis::new(limits.pan, start.pan_deg),
            tilt: Axis::new(limits.tilt, start.tilt_deg),
            fov: Axis::new(limits.fov, start.fov_deg),
            lag_secs: limits.lag_secs,
        }
    }

    /// Moves the head for `dt_secs` under a velocity command (degrees per second).
    pub fn step(&mut self, pan_dps: f64, tilt_dps: f64, fov_dps: f64, dt_secs: f64) {
        let dt = dt_secs.max(0.0);
        self.pan.step(pan_dps, self.lag_secs, dt);
        self.tilt.step(tilt_dps, self.lag_secs, dt);
        self.fov.step(fov_dps, self.lag_secs, dt);
    }

    /// Moves the head for `dt_secs`, each axis as it is told.
    pub fn step_each(&mut self, [pan, tilt, fov]: [AxisCommand; 3], dt_secs: f64) {
        let dt = dt_secs.max(0.0);
        self.pan.command(pan, self.lag_secs, dt);
        self.tilt.command(tilt, self.lag_secs, dt);
        self.fov.command(fov, self.lag_secs, dt);
    }

    /// Puts the head at `state` (each axis within its range), at rest: where a position
    /// move or a preset recall ends.
    pub fn place(&mut self, state: PtzState) {
        for (axis, position) in [
            (&mut self.pan, state.pan_deg),
            (&mut self.tilt, state.tilt_deg),
            (&mut self.fov, state.fov_deg),
        ] {
            *axis = Axis::new(axis.limits, position);
        }
    }

    pub fn state(&self) -> PtzState {
        PtzState {
            pan_deg: self.pan.position,
            tilt_deg: self.tilt.position,
            fov_deg: self.fov.position,
        }
    }

    /// Current velocities (pan, tilt, fov), degrees per second.
    pub fn velocity_dps(&self) -> (f64, f64, f64) {
        (self.pan.velocity, self.tilt.velocity, self.fov.velocity)
    }

    pub fn limits(&self) -> MotorLimits {
        MotorLimits {
            pan: self.pan.limits,
            tilt: self.tilt.limits,
            fov: self.fov.limits,
            lag_secs: self.lag_secs,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const START: PtzState = PtzState {
        pan_deg: 0.0,
        tilt_deg: -12.0,
        fov_deg: 30.0,
    };

    fn head() -> PtzHead {
        PtzHead::new(&MotorLimits::default(), START)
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
        let limits = MotorLimits::default();
        let mut h = head();
        let mut previous = (0.0, 0.0, 0.0);
        // 1 s: full pan speed after 0.5 s, every axis still short of the end of its range.
        for _ in 0..50 {
            h.step(1000.0, -1000.0, 1000.0, 0.02);
            let v = h.velocity_dps();
            assert!(v.0.abs() <= limits.pan.max_speed_dps + 1e-9);
            assert!(v.1.abs() <= limits.tilt.max_speed_dps + 1e-9);
            assert!(v.2.abs() <= limits.fov.max_speed_dps + 1e-9);
            assert!((v.0 - previous.0).abs() <= limits.pan.max_accel_dps2 * 0.02 + 1e-9);
            assert!((v.1 - previous.1).abs() <= limits.tilt.max_accel_dps2 * 0.02 + 1e-9);
            previous = v;
        }
        assert!(
            (previous.0 - limits.pan.max_speed_dps).abs() < 1e-6,
            "reaches full pan speed"
        );
        // The speeds above were the motor's own, not a range's clamp: every axis is still
        // strictly inside its range.
        let s = h.state();
        assert!(s.tilt_deg > limits.tilt.range_deg[0], "{s:?}");
        assert!(s.fov_deg < limits.fov.range_deg[1], "{s:?}");
        assert!(s.pan_deg < limits.pan.range_deg[1], "{s:?}");
    }

    #[test]
    fn the_head_stops_at_the_end_of_its_range() {
        let limits = MotorLimits::default();
        let mut h = head();
        for _ in 0..2000 {
            h.step(60.0, 0.0, 0.0, 0.02);
        }
        assert_eq!(h.state().pan_deg, limits.pan.range_deg[1]);
        assert_eq!(h.velocity_dps().0, 0.0);
    }

    #[test]
    fn the_lag_delays_the_response_to_a_command() {
        let mut lagged = head();
        let mut direct = PtzHead::new(
            &MotorLimits {
                lag_secs: 0.0,
                ..MotorLimits::default()
            },
            START,
        );
        // A command small enough that acceleration does not limit either head.
        for _ in 0..5 {
            lagged.step(2.0, 0.0, 0.0, 0.01);
            direct.step(2.0, 0.0, 0.0, 0.01);
        }
        let (l, d) = (lagged.state().pan_deg, direct.state().pan_deg);
        assert!(l > 0.0 && l < d, "lagged {l}, direct {d}");
    }

    #[test]
    fn without_lag_a_constant_command_integrates_to_the_expected_angle() {
        let mut h = PtzHead::new(
            &MotorLimits {
                lag_secs: 0.0,
                ..MotorLimits::default()
            },
            START,
        );
        // 0.5 s to reach 60 deg/s at 120 deg/s^2 covers 15 deg; then 1.5 s at full speed 90 deg.
        for _ in 0..100 {
            h.step(60.0, 0.0, 0.0, 0.02);
        }
        assert!(
            (h.state().pan_deg - 105.0).abs() < 1e-6,
            "{}",
            h.state().pan_deg
        );
    }

    #[test]
    fn the_result_does_not_depend_on_the_step_size() {
        let mut coarse = head();
        let mut fine = head();
        for _ in 0..50 {
            coarse.step(10.0, 5.0, -2.0, 0.02);
        }
        for _ in 0..100 {
            fine.step(10.0, 5.0, -2.0, 0.01);
        }
        let (c, f) = (coarse.state(), fine.state());
        assert!((c.pan_deg - f.pan_deg).abs() < 0.02, "{c:?} {f:?}");
    }
}
