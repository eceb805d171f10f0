//! The boundary between the pipeline and a head: every command is checked here once, before
//! any backend (the simulated head, its VISCA endpoint, a real camera) sees it. A value that
//! is not finite is refused; the time step is bounded; a drive heading out of an axis's
//! range is slowed so that it stops at the end, allowing for how far the head goes before
//! the next pose reading; and a speed change is slewed to the axis's acceleration, so that
//! a sign flip between frames never goes out as a full-speed reversal.

use crate::driver::Drive;
use crate::head::{AxisLimits, MotorLimits, PtzState};

/// What the guard did to a command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Checked {
    /// Passed as it was.
    Passed(Drive),
    /// Cut short by a range or slew limit.
    Limited(Drive),
    /// Refused (a value not finite): the head is told to stop instead, slewed.
    Refused(Drive),
}

impl Checked {
    /// The drive that goes to the head.
    pub fn drive(self) -> Drive {
        match self {
            Checked::Passed(d) | Checked::Limited(d) | Checked::Refused(d) => d,
        }
    }
}

/// Checks commands against a head's limits.
#[derive(Debug, Clone)]
pub struct CommandGuard {
    limits: MotorLimits,
    /// How long the pose the guard is given may be old when the head acts on a command (a
    /// real camera's read-back interval; a frame for the simulated head), seconds.
    pose_age_secs: f64,
    /// The longest time step a command may move a simulated head: past the watchdog's time,
    /// a head without commands would have stopped.
    max_step_secs: f64,
    /// The speeds last sent, and when (CLOCK_MONOTONIC ns).
    last: Option<([f64; 3], u64)>,
    pub refused: u64,
    pub limited: u64,
}

impl CommandGuard {
    pub fn new(limits: MotorLimits, pose_age_secs: f64, max_step_secs: f64) -> Self {
        Self {
            limits,
            pose_age_secs: pose_age_secs.max(0.0),
            max_step_secs,
            last: None,
            refused: 0,
            limited: 0,
        }
    }

    /// Bounds a simulated head's time step: finite, not negative, at most the watchdog's.
    pub fn step_secs(&self, dt_secs: f64) -> f64 {
        if dt_secs.is_finite() {
            dt_secs.clamp(0.0, self.max_step_secs)
        } else {
            0.0
        }
    }

    /// Checks `drive`, applied at `now_ns`, with the head last seen at `pose`: for a head
    /// in wall-clock time (a real camera), the slew allows for the time since the last
    /// command.
    pub fn check(&mut self, drive: Drive, pose: Option<PtzState>, now_ns: u64) -> Checked {
        // A first command starts from rest, as if the watchdog's time had passed.
        let since_secs = self.last.map_or(self.max_step_secs, |(_, at)| {
            now_ns.saturating_sub(at) as f64 / 1e9
        });
        self.check_after(drive, pose, since_secs, now_ns)
    }

    /// [`CommandGuard::check`] for the simulated head in stream time: its motor model
    /// already limits its acceleration to the same limits, in the stream's time, so the
    /// command is not slewed again (which would make the head slower to answer than the
    /// model the robot learnt by babbling); the other checks are the same.
    pub fn check_in_stream_time(&mut self, drive: Drive, pose: Option<PtzState>) -> Checked {
        self.check_after(drive, pose, f64::INFINITY, 0)
    }

    fn check_after(
        &mut self,
        drive: Drive,
        pose: Option<PtzState>,
        since_secs: f64,
        now_ns: u64,
    ) -> Checked {
        let wanted = [drive.pan_dps, drive.tilt_dps, drive.fov_dps];
        let finite = wanted.iter().all(|v| v.is_finite());
        let axes = [self.limits.pan, self.limits.tilt, self.limits.fov];
        let position = pose.map(|p| [p.pan_deg, p.tilt_deg, p.fov_deg]);
        let previous = self.last.map_or([0.0; 3], |(speeds, _)| speeds);
        let mut out = [0.0; 3];
        let mut limited = false;
        for i in 0..3 {
            let want = if finite { wanted[i] } else { 0.0 };
            let mut v = want.clamp(-axes[i].max_speed_dps, axes[i].max_speed_dps);
            if let Some(p) = position.map(|p| p[i]).filter(|p| p.is_finite()) {
                // The motors' lag carries the head on for about its time constant more, and
                // their acceleration limit after it: four times the lag leaves room for both.
                let ahead = self.pose_age_secs + 4.0 * self.limits.lag_secs;
                v = within_range(v, p, &axes[i], ahead);
            }
            // The speed moves toward the wanted one no faster than the axis accelerates.
            if since_secs.is_finite() {
                let step = axes[i].max_accel_dps2 * since_secs.min(self.max_step_secs);
                v = v.clamp(previous[i] - step, previous[i] + step);
            }
            limited |= (v - want).abs() > 1e-9;
            out[i] = v;
        }
        self.last = Some((out, now_ns));
        let sent = Drive {
            pan_dps: out[0],
            tilt_dps: out[1],
            fov_dps: out[2],
            capture_ns: drive.capture_ns,
        };
        if !finite {
            self.refused += 1;
            Checked::Refused(sent)
        } else if limited {
            self.limited += 1;
            Checked::Limited(sent)
        } else {
            Checked::Passed(sent)
        }
    }
}

/// The fastest speed toward an end of the range that still stops there: the head goes on
/// for up to `pose_age_secs` before it is seen again, then needs `v^2 / 2a` to stop.
fn within_range(v: f64, position: f64, axis: &AxisLimits, pose_age_secs: f64) -> f64 {
    let [lo, hi] = axis.range_deg;
    let room = if v > 0.0 {
        hi - position
    } else {
        position - lo
    };
    if room <= 0.0 {
        return 0.0;
    }
    // Largest s with s * t + s^2 / 2a <= room, planned at half the axis's acceleration so
    // that the slew of the commands and the motors' own lag can both follow it.
    let (a, t) = (axis.max_accel_dps2 / 2.0, pose_age_secs);
    let s = a * (-t + (t * t + 2.0 * room / a).sqrt());
    v.clamp(-s, s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::head::PtzHead;

    fn drive(pan: f64, tilt: f64, fov: f64) -> Drive {
        Drive {
            pan_dps: pan,
            tilt_dps: tilt,
            fov_dps: fov,
            capture_ns: 0,
        }
    }

    fn narrow() -> MotorLimits {
        let mut l = MotorLimits::default();
        l.pan.range_deg = [-5.0, 5.0];
        l
    }

    #[test]
    fn a_value_that_is_not_finite_is_refused_and_the_pose_stays_finite() {
        let limits = MotorLimits::default();
        let start = PtzState {
            pan_deg: 0.0,
            tilt_deg: -10.0,
            fov_deg: 30.0,
        };
        let mut head = PtzHead::new(&limits, start);
        let mut guard = CommandGuard::new(limits, 0.04, 0.25);
        let mut now = 0;
        for (i, bad) in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 10.0]
            .into_iter()
            .enumerate()
        {
            now += 40_000_000;
            let checked = guard.check(drive(bad, 1.0, -1.0), Some(head.state()), now);
            assert_eq!(matches!(checked, Checked::Refused(_)), i < 3, "{checked:?}");
            let d = checked.drive();
            head.step(d.pan_dps, d.tilt_dps, d.fov_dps, guard.step_secs(0.04));
            let s = head.state();
            assert!(s.pan_deg.is_finite() && s.tilt_deg.is_finite() && s.fov_deg.is_finite());
        }
        assert_eq!(guard.refused, 3);
        assert_eq!(guard.step_secs(f64::NAN), 0.0);
        assert_eq!(guard.step_secs(1000.0), 0.25);
        assert_eq!(guard.step_secs(-1.0), 0.0);
    }

    /// A drive past the range's end stops at it: the simulated head, with no range of its
    /// own wider than the guard's, ends within 0.5 degrees of the end, never past it.
    #[test]
    fn a_drive_past_the_range_stops_at_its_end() {
        let mut wide = MotorLimits::default();
        wide.pan.range_deg = [-170.0, 170.0];
        let start = PtzState {
            pan_deg: 0.0,
            tilt_deg: -10.0,
            fov_deg: 30.0,
        };
        for pose_age in [0.04, 0.1] {
            let mut head = PtzHead::new(&wide, start);
            let mut guard = CommandGuard::new(narrow(), pose_age, 0.25);
            let mut pan_max: f64 = 0.0;
            // 3 s at 60 deg/s to the right: 180 degrees wanted.
            for k in 1..=75u64 {
                let d = guard
                    .check(drive(60.0, 0.0, 0.0), Some(head.state()), k * 40_000_000)
                    .drive();
                head.step(d.pan_dps, d.tilt_dps, d.fov_dps, 0.04);
                pan_max = pan_max.max(head.state().pan_deg);
            }
            assert!(pan_max <= 5.0 + 1e-6, "past the end: {pan_max}");
            assert!(pan_max >= 4.5, "stopped short: {pan_max}");
            assert!(guard.limited > 0);
        }
    }

    /// A sign flip between two frames is slewed at the axis's acceleration.
    #[test]
    fn a_sign_flip_is_slewed() {
        let limits = MotorLimits::default();
        let mut guard = CommandGuard::new(limits, 0.04, 0.25);
        let mut speeds = Vec::new();
        for k in 0..40u64 {
            let want = if k < 20 { 30.0 } else { -30.0 };
            speeds.push(
                guard
                    .check(drive(want, 0.0, 0.0), None, k * 40_000_000)
                    .drive()
                    .pan_dps,
            );
        }
        let step = limits.pan.max_accel_dps2 * 0.04;
        for w in speeds.windows(2).skip(1) {
            assert!((w[1] - w[0]).abs() <= step + 1e-9, "{speeds:?}");
        }
        assert!((speeds[19] - 30.0).abs() < 1e-9, "{speeds:?}");
        assert!((speeds[39] + 30.0).abs() < 1e-9, "{speeds:?}");
    }
}
