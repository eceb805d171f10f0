//! The simulated head as a VISCA camera: it runs in wall-clock time, takes VISCA commands
//! (drives, position moves, zoom, presets) and answers inquiries in the units of its
//! profile, and stops itself when its controller goes quiet.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use crate::head::{AxisCommand, PtzHead, PtzState};
use crate::profile::CameraProfile;
use crate::visca::{Command, ErrorCode, Inquiry, Pan, Tilt};

/// The longest step of the motor model; a longer stretch of time is taken in steps this long.
const STEP: Duration = Duration::from_millis(5);

/// The zoom code that VISCA's "standard speed" tele and wide run at.
const STANDARD_ZOOM_SPEED: u8 = 3;

#[derive(Debug, Clone, Copy, PartialEq)]
enum PanTilt {
    /// Degrees per second.
    Drive { pan: f64, tilt: f64 },
    Move {
        pan: f64,
        tilt: f64,
        pan_dps: f64,
        tilt_dps: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Zoom {
    /// Zoom position units per second, positive towards tele (a VISCA zoom drive).
    Units(f64),
    /// Field of view degrees per second (a pipeline command).
    Fov(f64),
    /// To a field of view at up to this many zoom units per second.
    Move { fov: f64, ups: f64 },
}

/// The simulated head, driven over VISCA.
#[derive(Debug)]
pub struct ViscaHead {
    head: PtzHead,
    profile: CameraProfile,
    pan_tilt: PanTilt,
    zoom: Zoom,
    presets: HashMap<u8, PtzState>,
    /// The time the state is for.
    at: Instant,
    watchdog: Duration,
    last_command: Instant,
    /// How often the watchdog stopped the head.
    pub watchdog_stops: u64,
    /// The tally lamp, and how often it was switched.
    pub tally: bool,
    pub tally_changes: u64,
}

impl ViscaHead {
    /// A head at rest at `head`'s pose, stopped by its watchdog when no command has come for
    /// `watchdog` while it moves.
    pub fn new(head: PtzHead, profile: CameraProfile, watchdog: Duration, now: Instant) -> Self {
        Self {
            head,
            profile,
            pan_tilt: PanTilt::Drive {
                pan: 0.0,
                tilt: 0.0,
            },
            zoom: Zoom::Units(0.0),
            presets: HashMap::new(),
            at: now,
            watchdog,
            last_command: now,
            watchdog_stops: 0,
            tally: false,
            tally_changes: 0,
        }
    }

    pub fn profile(&self) -> &CameraProfile {
        &self.profile
    }

    /// Where the head is at `now`.
    pub fn state(&mut self, now: Instant) -> PtzState {
        self.advance(now);
        self.head.state()
    }

    /// Whether a drive (not a position move, which ends by itself) is running.
    fn driving(&self) -> bool {
        let pan_tilt =
            matches!(self.pan_tilt, PanTilt::Drive { pan, tilt } if pan != 0.0 || tilt != 0.0);
        let zoom = matches!(self.zoom, Zoom::Units(v) | Zoom::Fov(v) if v != 0.0);
        pan_tilt || zoom
    }

    /// When the watchdog will stop the head, if it is driving.
    pub fn watchdog_deadline(&self) -> Option<Instant> {
        self.driving().then(|| self.last_command + self.watchdog)
    }

    /// Runs the motor model up to `now`, stopping the drives at the watchdog's deadline.
    pub fn advance(&mut self, now: Instant) {
        if let Some(deadline) = self.watchdog_deadline()
            && deadline < now
        {
            self.run_until(deadline.max(self.at));
            self.pan_tilt = PanTilt::Drive {
                pan: 0.0,
                tilt: 0.0,
            };
            self.zoom = Zoom::Units(0.0);
            self.watchdog_stops += 1;
            tracing::warn!(
                watchdog_ms = self.watchdog.as_millis() as u64,
                "no VISCA command while the head moved: the watchdog stopped it"
            );
        }
        self.run_until(now);
    }

    fn run_until(&mut self, until: Instant) {
        while self.at < until {
            let dt = (until - self.at).min(STEP);
            let zoom = self.head.state().fov_deg;
            let z = self.profile.zoom_units(zoom);
            // Zoom units to field of view at the current zoom (negative: tele narrows it).
            let per_unit = self.profile.fov_per_unit(z);
            let [pan, tilt] = match self.pan_tilt {
                PanTilt::Drive { pan, tilt } => {
                    [AxisCommand::Velocity(pan), AxisCommand::Velocity(tilt)]
                }
                PanTilt::Move {
                    pan,
                    tilt,
                    pan_dps,
                    tilt_dps,
                } => [
                    AxisCommand::Position {
                        target: pan,
                        speed_dps: pan_dps,
                    },
                    AxisCommand::Position {
                        target: tilt,
                        speed_dps: tilt_dps,
                    },
                ],
            };
            let fov = match self.zoom {
                Zoom::Units(ups) => AxisCommand::Velocity(ups * per_unit),
                Zoom::Fov(dps) => AxisCommand::Velocity(dps),
                Zoom::Move { fov, ups } => AxisCommand::Position {
                    target: fov,
                    speed_dps: ups * per_unit.abs(),
                },
            };
            self.head.step_each([pan, tilt, fov], dt.as_secs_f64());
            self.at += dt;
        }
    }

    /// Takes a velocity command from the pipeline (the sim backend with a VISCA endpoint): as
    /// a drive would, it runs until the next command.
    pub fn drive_dps(&mut self, pan_dps: f64, tilt_dps: f64, fov_dps: f64, now: Instant) {
        self.advance(now);
        self.last_command = now;
        self.pan_tilt = PanTilt::Drive {
            pan: pan_dps,
            tilt: tilt_dps,
        };
        self.zoom = Zoom::Fov(fov_dps);
    }

    /// Carries out a VISCA command; the error is the one VISCA replies with.
    pub fn command(&mut self, command: Command, now: Instant) -> Result<(), ErrorCode> {
        // The lamp moves nothing: it neither feeds the watchdog nor waits for the motors.
        if let Command::Tally(on) = command {
            if on != self.tally {
                self.tally = on;
                self.tally_changes += 1;
                tracing::debug!(on, "VISCA: tally");
            }
            return Ok(());
        }
        self.advance(now);
        self.last_command = now;
        let limits = self.head.limits();
        let p = &self.profile;
        let state = self.head.state();
        match command {
            Command::PanTiltDrive {
                pan_speed,
                tilt_speed,
                pan,
                tilt,
            } => {
                let pan = match pan {
                    Pan::Left => -p.pan_dps(pan_speed),
                    Pan::Right => p.pan_dps(pan_speed),
                    Pan::Stop => 0.0,
                };
                let tilt = match tilt {
                    Tilt::Up => p.tilt_dps(tilt_speed),
                    Tilt::Down => -p.tilt_dps(tilt_speed),
                    Tilt::Stop => 0.0,
                };
                self.pan_tilt = PanTilt::Drive { pan, tilt };
            }
            Command::AbsolutePosition {
                pan_speed,
                tilt_speed,
                pan,
                tilt,
            }
            | Command::RelativePosition {
                pan_speed,
                tilt_speed,
                pan,
                tilt,
            } => {
                let from = match command {
                    Command::RelativePosition { .. } => state,
                    _ => PtzState {
                        pan_deg: 0.0,
                        tilt_deg: 0.0,
                        ..state
                    },
                };
                self.pan_tilt = PanTilt::Move {
                    pan: from.pan_deg + p.pan_deg(pan),
                    tilt: from.tilt_deg + p.tilt_deg(tilt),
                    pan_dps: p.pan_dps(pan_speed),
                    tilt_dps: p.tilt_dps(tilt_speed),
                };
            }
            Command::Home => {
                self.pan_tilt = PanTilt::Move {
                    pan: 0.0,
                    tilt: 0.0,
                    pan_dps: limits.pan.max_speed_dps,
                    tilt_dps: limits.tilt.max_speed_dps,
                };
            }
            Command::ZoomStop => self.zoom = Zoom::Units(0.0),
            Command::ZoomTele(speed) => {
                self.zoom = Zoom::Units(p.zoom_ups(speed.unwrap_or(STANDARD_ZOOM_SPEED)));
            }
            Command::ZoomWide(speed) => {
                self.zoom = Zoom::Units(-p.zoom_ups(speed.unwrap_or(STANDARD_ZOOM_SPEED)));
            }
            Command::ZoomDirect(position) => {
                let [lo, hi] = p.zoom_range();
                if !(lo..=hi).contains(&position) {
                    return Err(ErrorCode::NotExecutable);
                }
                self.zoom = Zoom::Move {
                    fov: p.fov_deg(position),
                    ups: p.zoom_ups(7),
                };
            }
            Command::PresetSet(n) => {
                self.presets.insert(n, state);
            }
            Command::PresetReset(n) => {
                self.presets.remove(&n);
            }
            Command::PresetRecall(n) => {
                let Some(preset) = self.presets.get(&n) else {
                    return Err(ErrorCode::NotExecutable);
                };
                self.pan_tilt = PanTilt::Move {
                    pan: preset.pan_deg,
                    tilt: preset.tilt_deg,
                    pan_dps: limits.pan.max_speed_dps,
                    tilt_dps: limits.tilt.max_speed_dps,
                };
                self.zoom = Zoom::Move {
                    fov: preset.fov_deg,
                    ups: p.zoom_ups(7),
                };
            }
            Command::InterfaceClear | Command::Tally(_) => {}
        }
        Ok(())
    }

    /// The completion data of an inquiry (what follows `y0 50`).
    pub fn inquire(&mut self, inquiry: Inquiry, now: Instant) -> Vec<u8> {
        self.advance(now);
        let s = self.head.state();
        let p = &self.profile;
        match inquiry {
            Inquiry::PanTiltPosition => {
                let mut data = crate::visca::nibbles(p.pan_units(s.pan_deg) as u16).to_vec();
                data.extend(crate::visca::nibbles(p.tilt_units(s.tilt_deg) as u16));
                data
            }
            Inquiry::ZoomPosition => crate::visca::nibbles(p.zoom_units(s.fov_deg)).to_vec(),
            // On, and auto focus: the simulated head has no standby and no focus.
            Inquiry::Power | Inquiry::FocusMode => vec![0x02],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::head::MotorLimits;

    fn head(now: Instant) -> ViscaHead {
        let start = PtzState {
            pan_deg: 0.0,
            tilt_deg: 0.0,
            fov_deg: 30.0,
        };
        ViscaHead::new(
            PtzHead::new(&MotorLimits::default(), start),
            CameraProfile::load("pitchcam-sim").expect("built in"),
            Duration::from_millis(250),
            now,
        )
    }

    #[test]
    fn a_drive_runs_until_the_watchdog_stops_it() {
        let t0 = Instant::now();
        let mut h = head(t0);
        // Right at code 4: 10 deg/s.
        let drive = Command::PanTiltDrive {
            pan_speed: 4,
            tilt_speed: 1,
            pan: Pan::Right,
            tilt: Tilt::Stop,
        };
        h.command(drive, t0).expect("drive");
        let at_200 = h.state(t0 + Duration::from_millis(200)).pan_deg;
        let at_2s = h.state(t0 + Duration::from_secs(2)).pan_deg;
        assert_eq!(h.watchdog_stops, 1);
        // 250 ms at up to 10 deg/s, then the motors run down (lag 50 ms): under 2.5 + 1 deg,
        // where a head left running would be near 20 deg.
        assert!(
            at_200 > 1.0 && at_2s > at_200 && at_2s < 3.5,
            "{at_200} {at_2s}"
        );
        let at_3s = h.state(t0 + Duration::from_secs(3)).pan_deg;
        assert!((at_3s - at_2s).abs() < 1e-9, "stopped: {at_2s} {at_3s}");
    }

    #[test]
    fn drives_kept_up_keep_the_head_moving() {
        let t0 = Instant::now();
        let mut h = head(t0);
        for i in 0..=20 {
            let drive = Command::PanTiltDrive {
                pan_speed: 4,
                tilt_speed: 2,
                pan: Pan::Left,
                tilt: Tilt::Up,
            };
            h.command(drive, t0 + Duration::from_millis(100 * i))
                .expect("drive");
        }
        let s = h.state(t0 + Duration::from_secs(2));
        assert_eq!(h.watchdog_stops, 0);
        // 2 s at 10 deg/s left and 3 deg/s up, short of the lag's and the ramp's start.
        assert!((s.pan_deg + 20.0).abs() < 1.0, "{s:?}");
        assert!((s.tilt_deg - 6.0).abs() < 0.5, "{s:?}");
    }

    #[test]
    fn positions_zoom_and_presets_end_where_they_say() {
        let t0 = Instant::now();
        let mut h = head(t0);
        let p = h.profile().clone();
        h.command(
            Command::AbsolutePosition {
                pan_speed: 24,
                tilt_speed: 20,
                pan: p.pan_units(25.0),
                tilt: p.tilt_units(-10.0),
            },
            t0,
        )
        .expect("move");
        h.command(Command::ZoomDirect(p.zoom_units(12.0)), t0)
            .expect("zoom");
        let t1 = t0 + Duration::from_secs(3);
        let s = h.state(t1);
        assert_eq!((s.pan_deg, s.tilt_deg), (25.0, -10.0));
        assert!((s.fov_deg - 12.0).abs() < 0.01, "{s:?}");
        h.command(Command::PresetSet(3), t1).expect("set");
        h.command(Command::Home, t1).expect("home");
        let t2 = t1 + Duration::from_secs(3);
        assert_eq!(h.state(t2).pan_deg, 0.0);
        h.command(Command::PresetRecall(3), t2).expect("recall");
        let s = h.state(t2 + Duration::from_secs(3));
        assert_eq!((s.pan_deg, s.tilt_deg), (25.0, -10.0));
        assert_eq!(
            h.command(Command::PresetRecall(9), t2),
            Err(ErrorCode::NotExecutable)
        );
        // The inquiry answers in the profile's units: 25 deg is 400 units, -10 deg -160.
        let data = h.inquire(Inquiry::PanTiltPosition, t2 + Duration::from_secs(3));
        assert_eq!(data, [0, 1, 9, 0, 0x0F, 0x0F, 6, 0]);
    }

    #[test]
    fn a_position_beyond_the_configured_range_stops_at_its_end() {
        // The profile reaches 170 deg, the configured head only 100.
        let t0 = Instant::now();
        let mut limits = MotorLimits::default();
        limits.pan.range_deg = [-100.0, 100.0];
        let start = PtzState {
            pan_deg: 0.0,
            tilt_deg: 0.0,
            fov_deg: 30.0,
        };
        let profile = CameraProfile::load("pitchcam-sim").expect("built in");
        let target = profile.pan_units(160.0);
        let mut h = ViscaHead::new(
            PtzHead::new(&limits, start),
            profile,
            Duration::from_millis(250),
            t0,
        );
        h.command(
            Command::AbsolutePosition {
                pan_speed: 24,
                tilt_speed: 20,
                pan: target,
                tilt: 0,
            },
            t0,
        )
        .expect("move");
        assert_eq!(h.state(t0 + Duration::from_secs(10)).pan_deg, 100.0);
    }
}
