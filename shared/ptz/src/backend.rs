//! The backend trait the camera process drives a head through, and its implementations: the
//! simulated head in stream time, the simulated head in wall-clock time with a VISCA endpoint
//! beside the pipeline, and the VISCA driver of a real camera.

use std::net::{IpAddr, SocketAddr};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use crate::driver::{Drive, Driver, DriverConfig, DriverError, LinkHealth, Sent};
use crate::endpoint::{Endpoint, EndpointError};
use crate::head::{PtzHead, PtzState};
use crate::profile::CameraProfile;
use crate::sim_head::ViscaHead;

/// A PTZ head the camera process drives.
pub trait PtzBackend: Send {
    fn name(&self) -> &'static str;
    /// Applies a velocity command, `dt_secs` of stream time after the previous one.
    fn drive(&mut self, drive: Drive, dt_secs: f64);
    /// Whether the head moves in the stream's time (the simulated head of a pipeline), not
    /// in wall-clock time (a real camera, or a head VISCA controllers drive too).
    fn in_stream_time(&self) -> bool {
        false
    }
    /// Where the head is (for a real camera: as last read back).
    fn pose(&mut self) -> Option<PtzState>;
    /// The datagrams sent since the last call, with their frames' capture times.
    fn take_sent(&mut self, _f: &mut dyn FnMut(Sent)) {}
    /// Lights (or puts out) the head's tally lamp; `false` when it has none to light.
    fn set_tally(&mut self, _on: bool) -> bool {
        false
    }
    /// The link to a real camera (VISCA), as it stands; `None` for a simulated head.
    fn link(&self) -> Option<LinkHealth> {
        None
    }
    /// Stops the head and lets it go.
    fn finish(self: Box<Self>) -> Finished;
}

/// What a backend leaves at the end.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Finished {
    /// Where the head came to rest (a real camera's, read back after its stop).
    pub pose: Option<PtzState>,
    /// What the backend counted, by name.
    pub counters: Vec<(&'static str, f64)>,
}

/// The simulated head, moved in stream time: one frame interval per frame, as the world it
/// films moves.
#[derive(Debug)]
pub struct StreamHead(pub PtzHead);

impl PtzBackend for StreamHead {
    fn name(&self) -> &'static str {
        "sim"
    }

    fn drive(&mut self, d: Drive, dt_secs: f64) {
        self.0.step(d.pan_dps, d.tilt_dps, d.fov_dps, dt_secs);
    }

    fn in_stream_time(&self) -> bool {
        true
    }

    fn pose(&mut self) -> Option<PtzState> {
        Some(self.0.state())
    }

    fn finish(self: Box<Self>) -> Finished {
        Finished {
            pose: Some(self.0.state()),
            counters: Vec::new(),
        }
    }
}

/// The simulated head in wall-clock time, driven by the pipeline and by VISCA controllers
/// at its endpoint: the last command wins, as on a camera with two controllers.
#[derive(Debug)]
pub struct ListeningHead {
    head: Arc<Mutex<ViscaHead>>,
    endpoint: Option<Endpoint>,
}

impl ListeningHead {
    pub fn start(
        head: PtzHead,
        profile: CameraProfile,
        watchdog: Duration,
        listen: SocketAddr,
        allow: Vec<IpAddr>,
    ) -> Result<Self, EndpointError> {
        let head = Arc::new(Mutex::new(ViscaHead::new(
            head,
            profile,
            watchdog,
            Instant::now(),
        )));
        let endpoint = Endpoint::start(listen, allow, head.clone())?;
        Ok(Self {
            head,
            endpoint: Some(endpoint),
        })
    }

    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.endpoint.as_ref().map(Endpoint::local_addr)
    }

    fn head(&self) -> std::sync::MutexGuard<'_, ViscaHead> {
        self.head.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

impl PtzBackend for ListeningHead {
    fn name(&self) -> &'static str {
        "sim+visca"
    }

    fn drive(&mut self, d: Drive, _dt_secs: f64) {
        self.head()
            .drive_dps(d.pan_dps, d.tilt_dps, d.fov_dps, Instant::now());
    }

    fn pose(&mut self) -> Option<PtzState> {
        Some(self.head().state(Instant::now()))
    }

    fn finish(mut self: Box<Self>) -> Finished {
        use std::sync::atomic::Ordering::Relaxed;
        let mut out = Vec::new();
        if let Some(e) = self.endpoint.take() {
            let c = e.counters.clone();
            e.stop();
            out.extend([
                ("visca_datagrams", c.datagrams.load(Relaxed) as f64),
                ("visca_commands", c.commands.load(Relaxed) as f64),
                ("visca_inquiries", c.inquiries.load(Relaxed) as f64),
                ("visca_errors", c.errors.load(Relaxed) as f64),
                ("visca_dropped", c.dropped.load(Relaxed) as f64),
                ("visca_refused", c.refused.load(Relaxed) as f64),
            ]);
        }
        out.push(("watchdog_stops", self.head().watchdog_stops as f64));
        out.push(("tally", f64::from(u8::from(self.head().tally))));
        out.push(("tally_changes", self.head().tally_changes as f64));
        Finished {
            pose: Some(self.head().state(Instant::now())),
            counters: out,
        }
    }
}

/// A real camera over VISCA.
#[derive(Debug)]
pub struct ViscaCamera(Option<Driver>);

impl ViscaCamera {
    pub fn connect(config: DriverConfig) -> Result<Self, DriverError> {
        Ok(Self(Some(Driver::connect(config)?)))
    }
}

impl PtzBackend for ViscaCamera {
    fn name(&self) -> &'static str {
        "visca"
    }

    fn drive(&mut self, d: Drive, _dt_secs: f64) {
        if let Some(driver) = &mut self.0 {
            driver.drive(d);
        }
    }

    fn pose(&mut self) -> Option<PtzState> {
        self.0.as_ref().and_then(Driver::pose)
    }

    fn link(&self) -> Option<LinkHealth> {
        self.0.as_ref().map(Driver::link)
    }

    fn take_sent(&mut self, f: &mut dyn FnMut(Sent)) {
        if let Some(driver) = &self.0 {
            driver.take_sent(f);
        }
    }

    fn set_tally(&mut self, on: bool) -> bool {
        self.0.as_mut().is_some_and(|driver| driver.set_tally(on))
    }

    fn finish(mut self: Box<Self>) -> Finished {
        let Some(driver) = self.0.take() else {
            return Finished::default();
        };
        let dropped = driver.dropped;
        let (r, pose) = driver.finish();
        let counters = vec![
            ("visca_drives_received", r.drives_received as f64),
            ("visca_drives_sent", r.drives_sent as f64),
            ("visca_drives_unchanged", r.drives_unchanged as f64),
            ("visca_drives_coalesced", r.drives_coalesced as f64),
            ("visca_drives_dropped", dropped as f64),
            ("visca_datagrams_sent", r.datagrams_sent as f64),
            ("visca_retries", r.retries as f64),
            ("visca_timeouts", r.timeouts as f64),
            ("visca_error_replies", r.error_replies as f64),
            ("visca_stale_replies", r.stale_replies as f64),
            ("visca_position_reads", r.position_reads as f64),
            ("visca_tallies_sent", r.tallies_sent as f64),
            ("watchdog_stops", r.watchdog_stops as f64),
        ];
        Finished { pose, counters }
    }
}
