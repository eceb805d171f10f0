//! The VISCA over IP driver: pitchcam's velocity commands to a PTZ camera.
//!
//! Each command becomes VISCA speeds through the camera's profile. One message is in flight
//! at a time, numbered in sequence; a message with no reply is sent again, and after its
//! retries given up (the newest command goes next). Commands that come faster than the
//! camera takes them (its profile's spacing, one in flight) are coalesced: the newest wins.
//! Between commands the driver reads back the camera's position, which is the pose it
//! reports. When no command has come for the watchdog's time the driver stops the camera;
//! it stops it on shutdown too, and repeats a running drive at half the watchdog's time so
//! that a camera with its own watchdog (the simulated head's) keeps moving.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam::channel::{self, Receiver, RecvTimeoutError, Sender, TrySendError};

use crate::head::PtzState;
use crate::profile::CameraProfile;
use crate::visca::{
    Command, Datagram, ErrorCode, Inquiry, Message, Pan, PayloadType, Reply, Tilt, control,
    from_nibbles,
};

/// CLOCK_MONOTONIC in nanoseconds, the clock of frames' capture times.
pub fn monotonic_ns() -> u64 {
    nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC).map_or(0, |t| {
        t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
    })
}

/// How the driver talks to its camera.
#[derive(Debug, Clone)]
pub struct DriverConfig {
    pub addr: SocketAddr,
    pub profile: CameraProfile,
    /// How long to wait for a reply before sending again.
    pub reply_timeout: Duration,
    /// How many times a message is sent again before it is given up.
    pub retries: u32,
    /// How often the position is read back while commands flow.
    pub poll: Duration,
    /// Stop the camera when no command has come for this long.
    pub watchdog: Duration,
    /// The fastest the driver asks for, degrees per second (pan, tilt, field of view).
    pub max_dps: [f64; 3],
}

/// A velocity command, and the capture time of the frame it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    pub pan_dps: f64,
    pub tilt_dps: f64,
    pub fov_dps: f64,
    pub capture_ns: u64,
}

impl Drive {
    pub const STOP: Drive = Drive {
        pan_dps: 0.0,
        tilt_dps: 0.0,
        fov_dps: 0.0,
        capture_ns: 0,
    };
}

/// A datagram that carried a command for the first time: from its frame's capture to its
/// leaving the driver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sent {
    pub capture_ns: u64,
    pub sent_ns: u64,
}

/// What the driver counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriverReport {
    pub drives_received: u64,
    /// Drives that changed what the camera was told, sent in a datagram.
    pub drives_sent: u64,
    /// Drives that changed nothing (the camera already does that): nothing to send.
    pub drives_unchanged: u64,
    /// Drives superseded by a newer one (or by the shutdown) before they were sent.
    pub drives_coalesced: u64,
    pub datagrams_sent: u64,
    pub retries: u64,
    /// Messages given up after their retries.
    pub timeouts: u64,
    pub error_replies: u64,
    pub stale_replies: u64,
    pub watchdog_stops: u64,
    pub position_reads: u64,
    /// Tally commands sent (each a change of the lamp, or one again after a timeout).
    pub tallies_sent: u64,
}

/// The link to the camera as it stands, for a running driver: what its counters say so far,
/// and when the camera last answered.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkHealth {
    pub retries: u64,
    pub timeouts: u64,
    pub error_replies: u64,
    /// When the last datagram came from the camera, CLOCK_MONOTONIC ns (0: none yet).
    pub last_reply_ns: u64,
}

/// Why the driver cannot start.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    #[error("VISCA camera {addr}: {source}")]
    Socket { addr: SocketAddr, source: io::Error },
    #[error(
        "no VISCA reply from {addr} to a RESET, sent {tries} times {timeout_ms} ms apart: is the camera on, at that address and port, with VISCA over IP enabled?"
    )]
    NoReply {
        addr: SocketAddr,
        tries: u32,
        timeout_ms: u64,
    },
    #[error("cannot start the VISCA driver thread: {0}")]
    Thread(io::Error),
}

enum Event {
    Drive(Drive),
    Tally(bool),
    Reply(Vec<u8>),
    Shutdown,
}

/// A running driver.
#[derive(Debug)]
pub struct Driver {
    events: Sender<Event>,
    sent: Receiver<Sent>,
    pose: Arc<Mutex<Option<PtzState>>>,
    link: Arc<Mutex<LinkHealth>>,
    socket: UdpSocket,
    thread: Option<JoinHandle<DriverReport>>,
    reader: Option<JoinHandle<()>>,
    /// Drives the driver's queue had no room for (it fell behind).
    pub dropped: u64,
    /// Whether the camera's profile takes the tally command.
    tally: bool,
}

/// Room for commands between the camera loop and the driver thread: it keeps only the
/// newest, so a few are plenty.
const QUEUE: usize = 64;

impl Driver {
    /// Opens the camera: a RESET of its sequence numbers must be answered.
    pub fn connect(config: DriverConfig) -> Result<Self, DriverError> {
        let addr = config.addr;
        let failed = |source| DriverError::Socket { addr, source };
        let socket = UdpSocket::bind(crate::any_port_beside(addr)).map_err(failed)?;
        socket.connect(addr).map_err(failed)?;
        reset(&socket, &config)?;
        tracing::info!(%addr, profile = %config.profile.name, "VISCA camera answers");
        let tally = config.profile.tally;
        let (events, queue) = channel::bounded(QUEUE);
        let (sent_tx, sent) = channel::bounded(QUEUE * 4);
        let pose = Arc::new(Mutex::new(None));
        // The RESET was answered just now.
        let link = Arc::new(Mutex::new(LinkHealth {
            last_reply_ns: monotonic_ns(),
            ..LinkHealth::default()
        }));
        let reader_socket = socket.try_clone().map_err(failed)?;
        let reader_events = events.clone();
        let reader = std::thread::Builder::new()
            .name("visca-reader".into())
            .spawn(move || read_replies(&reader_socket, &reader_events))
            .map_err(DriverError::Thread)?;
        let mut state = DriverState::new(
            config,
            socket.try_clone().map_err(failed)?,
            pose.clone(),
            link.clone(),
            sent_tx,
        );
        let thread = std::thread::Builder::new()
            .name("visca-driver".into())
            .spawn(move || state.run(&queue))
            .map_err(DriverError::Thread)?;
        Ok(Self {
            events,
            sent,
            pose,
            link,
            socket,
            thread: Some(thread),
            reader: Some(reader),
            dropped: 0,
            tally,
        })
    }

    /// Lights or puts out the camera's tally lamp (the newest wish wins); `false`, and
    /// nothing sent, when its profile does not take the tally command.
    pub fn set_tally(&mut self, on: bool) -> bool {
        if !self.tally {
            return false;
        }
        match self.events.try_send(Event::Tally(on)) {
            Ok(()) => true,
            Err(_) => {
                self.dropped += 1;
                false
            }
        }
    }

    /// Hands the driver a command (it never blocks: a driver that has fallen behind by
    /// [`QUEUE`] commands loses this one, and counts it).
    pub fn drive(&mut self, drive: Drive) {
        match self.events.try_send(Event::Drive(drive)) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => self.dropped += 1,
            Err(TrySendError::Disconnected(_)) => self.dropped += 1,
        }
    }

    /// The camera's position as last read back.
    pub fn pose(&self) -> Option<PtzState> {
        *self.pose.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The link's health so far.
    pub fn link(&self) -> LinkHealth {
        *self.link.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The datagrams sent since the last call, each with its frame's capture time.
    pub fn take_sent(&self, mut f: impl FnMut(Sent)) {
        while let Ok(s) = self.sent.try_recv() {
            f(s);
        }
    }

    /// Stops the camera and the driver: what it counted, and the pose it read back last,
    /// once the camera had come to rest.
    pub fn finish(mut self) -> (DriverReport, Option<PtzState>) {
        let _ = self.events.send(Event::Shutdown);
        let report = match self.thread.take().map(JoinHandle::join) {
            Some(Ok(report)) => report,
            _ => DriverReport::default(),
        };
        // Wakes the reader out of its receive.
        let _ = socket2::SockRef::from(&self.socket).shutdown(std::net::Shutdown::Read);
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        (report, self.pose())
    }
}

/// The reader thread: every datagram from the camera goes to the driver thread.
fn read_replies(socket: &UdpSocket, events: &Sender<Event>) {
    let mut buffer = [0u8; 1500];
    loop {
        match socket.recv(&mut buffer) {
            // A shut-down socket reads 0 bytes.
            Ok(0) => return,
            Ok(n) => {
                if events.send(Event::Reply(buffer[..n].to_vec())).is_err() {
                    return;
                }
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            // The camera's host said its port is closed (ICMP): the driver's timeouts deal
            // with it.
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {}
            Err(e) => {
                tracing::debug!(error = %e, "VISCA reader stops");
                return;
            }
        }
    }
}

/// Sends RESET until it is answered.
fn reset(socket: &UdpSocket, config: &DriverConfig) -> Result<(), DriverError> {
    let addr = config.addr;
    let failed = |source| DriverError::Socket { addr, source };
    socket
        .set_read_timeout(Some(config.reply_timeout))
        .map_err(failed)?;
    let tries = config.retries + 1;
    let bytes = Datagram::encode(PayloadType::Control, 0, &control::RESET);
    let mut buffer = [0u8; 64];
    for _ in 0..tries {
        socket.send(&bytes).map_err(failed)?;
        let deadline = Instant::now() + config.reply_timeout;
        while Instant::now() < deadline {
            match socket.recv(&mut buffer) {
                Ok(n) => {
                    if let Ok(d) = Datagram::parse(&buffer[..n])
                        && d.payload_type == PayloadType::ControlReply
                        && d.payload == control::RESET_ACK
                    {
                        socket.set_read_timeout(None).map_err(failed)?;
                        return Ok(());
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock
                            | io::ErrorKind::TimedOut
                            | io::ErrorKind::ConnectionRefused
                    ) =>
                {
                    // A refused port answers at once: wait out the timeout before trying
                    // again, as for silence.
                    if e.kind() == io::ErrorKind::ConnectionRefused {
                        std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
                    }
                    break;
                }
                Err(e) => return Err(failed(e)),
            }
        }
    }
    Err(DriverError::NoReply {
        addr,
        tries,
        timeout_ms: config.reply_timeout.as_millis() as u64,
    })
}

/// What a message in flight is for.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    PanTilt(PanTiltCodes),
    Zoom(ZoomCode),
    Position,
    ZoomPosition,
    Reset,
    Tally(bool),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct PanTiltCodes {
    pan: Pan,
    pan_speed: u8,
    tilt: Tilt,
    tilt_speed: u8,
}

impl PanTiltCodes {
    fn moving(&self) -> bool {
        self.pan != Pan::Stop || self.tilt != Tilt::Stop
    }

    fn command(&self) -> Command {
        Command::PanTiltDrive {
            pan_speed: self.pan_speed,
            tilt_speed: self.tilt_speed,
            pan: self.pan,
            tilt: self.tilt,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ZoomCode {
    Stop,
    Tele(u8),
    Wide(u8),
}

impl ZoomCode {
    fn command(self) -> Command {
        match self {
            ZoomCode::Stop => Command::ZoomStop,
            ZoomCode::Tele(p) => Command::ZoomTele(Some(p)),
            ZoomCode::Wide(p) => Command::ZoomWide(Some(p)),
        }
    }
}

struct InFlight {
    kind: Kind,
    sequence: u32,
    bytes: Vec<u8>,
    deadline: Instant,
    tries: u32,
}

struct DriverState {
    config: DriverConfig,
    socket: UdpSocket,
    pose: Arc<Mutex<Option<PtzState>>>,
    link: Arc<Mutex<LinkHealth>>,
    /// When the camera last answered (CLOCK_MONOTONIC ns).
    last_reply_ns: u64,
    sent: Sender<Sent>,
    report: DriverReport,
    sequence: u32,
    desired: Drive,
    /// The capture time of a command that changes what the camera does and has not gone out
    /// yet.
    pending: Option<u64>,
    last_drive: Instant,
    watchdog_tripped: bool,
    in_flight: Option<InFlight>,
    last_send: Instant,
    /// What the camera was last told, and when; `None`: not known (at the start, after a
    /// message was given up), so it is told again.
    sent_pan_tilt: Option<(PanTiltCodes, Instant)>,
    sent_zoom: Option<(ZoomCode, Instant)>,
    /// The tally lamp as wanted, and as the camera was last told (`None`: not known).
    tally_wanted: Option<bool>,
    tally_told: Option<bool>,
    last_poll: Instant,
    /// Which message kind goes first next time, so none starves.
    turn: usize,
    read_position: bool,
    known: PtzState,
    zoom_units: u16,
    /// Set on shutdown: the time by which the stops must have been answered.
    shutdown_by: Option<Instant>,
    /// After the stops at shutdown: the last full position read, and whether the camera has
    /// come to rest (two reads alike), so that the pose reported last is where it stopped.
    last_read: Option<(u16, u16, u16)>,
    pan_tilt_read: Option<(u16, u16)>,
    settled: bool,
}

impl DriverState {
    fn new(
        config: DriverConfig,
        socket: UdpSocket,
        pose: Arc<Mutex<Option<PtzState>>>,
        link: Arc<Mutex<LinkHealth>>,
        sent: Sender<Sent>,
    ) -> Self {
        let now = Instant::now();
        let long_ago = now.checked_sub(Duration::from_secs(3600)).unwrap_or(now);
        Self {
            config,
            socket,
            pose,
            link,
            last_reply_ns: monotonic_ns(),
            sent,
            report: DriverReport::default(),
            sequence: 0,
            desired: Drive::STOP,
            pending: None,
            last_drive: now,
            watchdog_tripped: false,
            in_flight: None,
            last_send: long_ago,
            // A camera found moving (a crashed driver's) is stopped first.
            sent_pan_tilt: None,
            sent_zoom: None,
            tally_wanted: None,
            tally_told: None,
            last_poll: long_ago,
            turn: 0,
            read_position: true,
            known: PtzState {
                pan_deg: 0.0,
                tilt_deg: 0.0,
                fov_deg: 0.0,
            },
            zoom_units: 0,
            shutdown_by: None,
            last_read: None,
            pan_tilt_read: None,
            settled: false,
        }
    }

    /// How often the position is read: at the configured rate, and every 50 ms while the
    /// camera comes to rest at shutdown.
    fn poll(&self) -> Duration {
        if self.shutdown_by.is_some() {
            self.config.poll.min(Duration::from_millis(50))
        } else {
            self.config.poll
        }
    }

    fn spacing(&self) -> Duration {
        Duration::from_secs_f64(self.config.profile.min_command_spacing_ms / 1000.0)
    }

    fn run(&mut self, events: &Receiver<Event>) -> DriverReport {
        loop {
            let now = Instant::now();
            self.tick(now);
            if let Some(by) = self.shutdown_by {
                let stopped = self.stops_sent();
                // The lamp as last wanted (put out by a camera process that stops on air).
                let tally_told = self.tally_wanted.is_none_or(|w| self.tally_told == Some(w));
                if (stopped && self.settled && tally_told && self.in_flight.is_none()) || now >= by
                {
                    if !stopped {
                        tracing::warn!("VISCA: the camera did not confirm the stop at shutdown");
                    } else if !self.settled {
                        tracing::warn!(
                            "VISCA: the camera's position did not settle after the stop"
                        );
                    }
                    break;
                }
            }
            let deadline = self.next_deadline(now);
            let event = match deadline {
                Some(d) => events.recv_timeout(d.saturating_duration_since(now)),
                None => events.recv().map_err(|_| RecvTimeoutError::Disconnected),
            };
            match event {
                Ok(Event::Drive(d)) => self.drive(d),
                Ok(Event::Tally(on)) => self.tally_wanted = Some(on),
                Ok(Event::Reply(bytes)) => self.reply(&bytes),
                Ok(Event::Shutdown) | Err(RecvTimeoutError::Disconnected) => self.shut_down(),
                Err(RecvTimeoutError::Timeout) => {}
            }
            self.publish_link();
        }
        self.report
    }

    /// Hands the camera process the link's health (a copy under an uncontended lock).
    fn publish_link(&self) {
        let now = LinkHealth {
            retries: self.report.retries,
            timeouts: self.report.timeouts,
            error_replies: self.report.error_replies,
            last_reply_ns: self.last_reply_ns,
        };
        *self.link.lock().unwrap_or_else(PoisonError::into_inner) = now;
    }

    fn shut_down(&mut self) {
        if self.shutdown_by.is_none() {
            let c = &self.config;
            let answer = c.reply_timeout * (c.retries + 1);
            // Time for the stops, and for the camera to come to rest and be read.
            self.shutdown_by =
                Some(Instant::now() + (answer + self.spacing()) * 3 + Duration::from_secs(2));
            self.last_read = None;
            self.desired = Drive::STOP;
            if self.pending.take().is_some() {
                self.report.drives_coalesced += 1;
            }
            // Told to stop even if it was told so already.
            self.sent_pan_tilt = None;
            self.sent_zoom = None;
        }
    }

    fn drive(&mut self, d: Drive) {
        self.report.drives_received += 1;
        if self.shutdown_by.is_some() {
            self.report.drives_coalesced += 1;
            return;
        }
        let [max_pan, max_tilt, max_fov] = self.config.max_dps;
        let clamp = |v: f64, max: f64| {
            if v.is_finite() {
                v.clamp(-max, max)
            } else {
                0.0
            }
        };
        self.desired = Drive {
            pan_dps: clamp(d.pan_dps, max_pan),
            tilt_dps: clamp(d.tilt_dps, max_tilt),
            fov_dps: clamp(d.fov_dps, max_fov),
            capture_ns: d.capture_ns,
        };
        self.last_drive = Instant::now();
        if self.watchdog_tripped {
            self.watchdog_tripped = false;
            tracing::info!("commands again: the driver follows them");
        }
        if self.pending.take().is_some() {
            self.report.drives_coalesced += 1;
        }
        let same = self.sent_pan_tilt.map(|(c, _)| c) == Some(self.pan_tilt_codes())
            && self.sent_zoom.map(|(c, _)| c) == Some(self.zoom_code());
        if same {
            self.report.drives_unchanged += 1;
        } else {
            self.pending = Some(d.capture_ns);
        }
    }

    fn pan_tilt_codes(&self) -> PanTiltCodes {
        let p = &self.config.profile;
        let (pan_speed, _) = p.pan_speed(self.desired.pan_dps);
        let (tilt_speed, _) = p.tilt_speed(self.desired.tilt_dps);
        let pan = match pan_speed {
            0 => Pan::Stop,
            _ if self.desired.pan_dps > 0.0 => Pan::Right,
            _ => Pan::Left,
        };
        let tilt = match tilt_speed {
            0 => Tilt::Stop,
            _ if self.desired.tilt_dps > 0.0 => Tilt::Up,
            _ => Tilt::Down,
        };
        PanTiltCodes {
            pan,
            pan_speed: pan_speed.max(1),
            tilt,
            tilt_speed: tilt_speed.max(1),
        }
    }

    fn zoom_code(&self) -> ZoomCode {
        let p = &self.config.profile;
        // Field of view per second to zoom units per second at the current zoom.
        let ups = self.desired.fov_dps / p.fov_per_unit(self.zoom_units);
        match p.zoom_speed(ups) {
            None => ZoomCode::Stop,
            Some((code, _)) if ups > 0.0 => ZoomCode::Tele(code),
            Some((code, _)) => ZoomCode::Wide(code),
        }
    }

    /// Whether the camera was last told to stop, both pan-tilt and zoom.
    fn stops_sent(&self) -> bool {
        self.sent_pan_tilt.is_some_and(|(c, _)| !c.moving())
            && self.sent_zoom.is_some_and(|(c, _)| c == ZoomCode::Stop)
    }

    /// When each kind of message falls due, `None` when it has nothing to send. Pan-tilt and
    /// zoom: at once when what is wanted differs from what the camera was told (or that is
    /// not known), else at the keepalive while it moves. The position read: at its poll,
    /// but not while the stops of a shutdown are on their way.
    /// The tally: at once when what is wanted is not what the camera was told.
    fn due(&self) -> [Option<(Instant, Kind)>; 4] {
        let keepalive = self.config.watchdog / 2;
        let at_once = self.last_send;
        let when = |told: Option<Instant>, same: bool, moving: bool| match told {
            Some(at) if same => moving.then_some(at + keepalive),
            _ => Some(at_once),
        };
        let pan_tilt = self.pan_tilt_codes();
        let zoom = self.zoom_code();
        let pan_tilt_due = when(
            self.sent_pan_tilt.map(|(_, at)| at),
            self.sent_pan_tilt.is_some_and(|(c, _)| c == pan_tilt),
            pan_tilt.moving(),
        );
        let zoom_due = when(
            self.sent_zoom.map(|(_, at)| at),
            self.sent_zoom.is_some_and(|(c, _)| c == zoom),
            zoom != ZoomCode::Stop,
        );
        let stopping = self.shutdown_by.is_some() && !self.stops_sent();
        let read = if self.read_position {
            Kind::Position
        } else {
            Kind::ZoomPosition
        };
        [
            pan_tilt_due.map(|t| (t, Kind::PanTilt(pan_tilt))),
            zoom_due.map(|t| (t, Kind::Zoom(zoom))),
            (!self.settled && !stopping).then(|| (self.last_poll + self.poll(), read)),
            self.tally_wanted
                .filter(|on| self.tally_told != Some(*on))
                .map(|on| (at_once, Kind::Tally(on))),
        ]
    }

    /// When the driver next has something to do, if it is not woken before.
    fn next_deadline(&self, now: Instant) -> Option<Instant> {
        let ready = self.last_send + self.spacing();
        let sends = match &self.in_flight {
            Some(f) => [Some(f.deadline), None, None, None],
            None => self.due().map(|d| d.map(|(t, _)| t.max(ready))),
        };
        let watchdog = (!self.watchdog_tripped && self.desired != Drive::STOP)
            .then(|| self.last_drive + self.config.watchdog);
        sends
            .into_iter()
            .chain([watchdog, self.shutdown_by])
            .flatten()
            .min()
            .map(|d| d.max(now))
    }

    /// The next message due, if any: the kinds take turns, so none starves.
    fn next_message(&self, now: Instant) -> Option<Kind> {
        let due = self.due();
        (0..due.len())
            .map(|i| due[(self.turn + i) % due.len()])
            .find_map(|d| d.filter(|(t, _)| *t <= now).map(|(_, kind)| kind))
    }

    /// Forgets what the camera was told by a message it may not have taken.
    fn not_taken(&mut self, kind: Kind) {
        match kind {
            Kind::PanTilt(_) => self.sent_pan_tilt = None,
            Kind::Zoom(_) => self.sent_zoom = None,
            Kind::Tally(_) => self.tally_told = None,
            _ => {}
        }
    }

    fn tick(&mut self, now: Instant) {
        // A message whose reply is overdue: again, or given up.
        if let Some(f) = &mut self.in_flight
            && now >= f.deadline
        {
            if f.tries <= self.config.retries {
                f.tries += 1;
                f.deadline = now + self.config.reply_timeout;
                self.report.retries += 1;
                self.report.datagrams_sent += 1;
                let _ = self.socket.send(&f.bytes);
                tracing::debug!(
                    sequence = f.sequence,
                    tries = f.tries,
                    "VISCA: no reply, sent again"
                );
            } else {
                self.report.timeouts += 1;
                tracing::warn!(
                    sequence = f.sequence,
                    kind = ?f.kind,
                    tries = f.tries,
                    "VISCA: the camera did not answer; the message is given up"
                );
                let kind = f.kind;
                self.in_flight = None;
                self.not_taken(kind);
            }
        }
        // The driver's watchdog: no command for its time, stop the camera.
        if !self.watchdog_tripped
            && self.shutdown_by.is_none()
            && self.desired != Drive::STOP
            && now >= self.last_drive + self.config.watchdog
        {
            self.watchdog_tripped = true;
            self.report.watchdog_stops += 1;
            tracing::warn!(
                watchdog_ms = self.config.watchdog.as_millis() as u64,
                "no command from the pipeline: the driver stops the camera"
            );
            self.desired = Drive::STOP;
            if self.pending.take().is_some() {
                self.report.drives_coalesced += 1;
            }
        }
        if self.in_flight.is_none()
            && now >= self.last_send + self.spacing()
            && let Some(kind) = self.next_message(now)
        {
            self.send(kind, now);
        }
    }

    fn send(&mut self, kind: Kind, now: Instant) {
        let message = match kind {
            Kind::PanTilt(codes) => Message::Command(codes.command()),
            Kind::Zoom(code) => Message::Command(code.command()),
            Kind::Position => Message::Inquiry(Inquiry::PanTiltPosition),
            Kind::ZoomPosition => Message::Inquiry(Inquiry::ZoomPosition),
            Kind::Tally(on) => Message::Command(Command::Tally(on)),
            Kind::Reset => {
                self.sequence = 0;
                let bytes = Datagram::encode(PayloadType::Control, 0, &control::RESET);
                return self.transmit(kind, 0, bytes, now, None);
            }
        };
        self.sequence = self.sequence.wrapping_add(1);
        let payload_type = match message {
            Message::Inquiry(_) => PayloadType::Inquiry,
            Message::Command(_) => PayloadType::Command,
        };
        let bytes = Datagram::encode(payload_type, self.sequence, &message.encode());
        let mut carries = None;
        match kind {
            Kind::PanTilt(codes) => {
                carries = self.pending.take();
                self.sent_pan_tilt = Some((codes, now));
            }
            Kind::Zoom(code) => {
                carries = self.pending.take();
                self.sent_zoom = Some((code, now));
            }
            Kind::Position | Kind::ZoomPosition => {
                self.last_poll = now;
                self.read_position = !self.read_position;
            }
            Kind::Tally(on) => {
                self.tally_told = Some(on);
                self.report.tallies_sent += 1;
            }
            Kind::Reset => {}
        }
        self.turn = self.turn.wrapping_add(1);
        self.transmit(kind, self.sequence, bytes, now, carries);
    }

    /// Sends a message; `carries`: the capture time of the command it is the first
    /// datagram of.
    fn transmit(
        &mut self,
        kind: Kind,
        sequence: u32,
        bytes: Vec<u8>,
        now: Instant,
        carries: Option<u64>,
    ) {
        match self.socket.send(&bytes) {
            Ok(_) => {
                let sent_ns = monotonic_ns();
                self.report.datagrams_sent += 1;
                if let Some(capture_ns) = carries {
                    self.report.drives_sent += 1;
                    let _ = self.sent.try_send(Sent {
                        capture_ns,
                        sent_ns,
                    });
                }
            }
            Err(e) => tracing::debug!(error = %e, "VISCA: cannot send"),
        }
        self.last_send = now;
        self.in_flight = Some(InFlight {
            kind,
            sequence,
            bytes,
            deadline: now + self.config.reply_timeout,
            tries: 1,
        });
    }

    fn reply(&mut self, bytes: &[u8]) {
        let Ok(d) = Datagram::parse(bytes) else {
            tracing::debug!(len = bytes.len(), "VISCA: a malformed reply, ignored");
            return;
        };
        // The camera is there, whatever it answered.
        self.last_reply_ns = monotonic_ns();
        let Some(f) = &self.in_flight else {
            self.report.stale_replies += 1;
            return;
        };
        if d.sequence != f.sequence {
            self.report.stale_replies += 1;
            return;
        }
        let kind = f.kind;
        match d.payload_type {
            PayloadType::ControlReply => {
                if d.payload == control::RESET_ACK && kind == Kind::Reset {
                    self.in_flight = None;
                } else if d.payload == control::ERROR_SEQUENCE {
                    self.report.error_replies += 1;
                    tracing::warn!("VISCA: the camera refused our sequence number; resetting it");
                    self.in_flight = None;
                    self.send(Kind::Reset, Instant::now());
                } else {
                    self.report.error_replies += 1;
                    self.in_flight = None;
                }
            }
            PayloadType::Reply => match Reply::parse(d.payload) {
                Ok(Reply::Ack { .. }) => {}
                Ok(Reply::Completion { data, .. }) => {
                    self.in_flight = None;
                    self.completed(kind, &data);
                }
                Ok(Reply::Error { code, .. }) => {
                    self.report.error_replies += 1;
                    self.in_flight = None;
                    tracing::debug!(?code, ?kind, "VISCA: error reply");
                    if code == ErrorCode::CommandBufferFull {
                        // Not taken: it goes again after the spacing.
                        self.not_taken(kind);
                    }
                }
                Err(e) => tracing::debug!(error = ?e, "VISCA: a reply that does not parse"),
            },
            _ => {}
        }
    }

    fn completed(&mut self, kind: Kind, data: &[u8]) {
        let p = &self.config.profile;
        match kind {
            Kind::Position if data.len() == 8 => {
                if let (Some(pan), Some(tilt)) =
                    (from_nibbles(&data[..4]), from_nibbles(&data[4..]))
                {
                    self.pan_tilt_read = Some((pan, tilt));
                    self.known.pan_deg = p.pan_deg(pan as i16);
                    self.known.tilt_deg = p.tilt_deg(tilt as i16);
                    self.report.position_reads += 1;
                    self.publish_pose();
                }
            }
            Kind::ZoomPosition if data.len() == 4 => {
                if let Some(z) = from_nibbles(data) {
                    self.zoom_units = z;
                    if self.shutdown_by.is_some()
                        && let Some((pan, tilt)) = self.pan_tilt_read.take()
                    {
                        let read = (pan, tilt, z);
                        self.settled = self.last_read == Some(read);
                        self.last_read = Some(read);
                    }
                    self.known.fov_deg = p.fov_deg(z);
                    self.report.position_reads += 1;
                    self.publish_pose();
                }
            }
            _ => {}
        }
    }

    fn publish_pose(&self) {
        // A pose is known once both halves have been read.
        if self.known.fov_deg > 0.0 {
            *self.pose.lock().unwrap_or_else(PoisonError::into_inner) = Some(self.known);
        }
    }
}

/// Stops a camera at once, from any process: RESET of its sequence numbers, then a pan-tilt
/// stop and a zoom stop, sent without waiting for replies. The supervisor sends it when the
/// camera process that drove the camera died, so that the head does not run on until a new
/// process has started (or its own watchdog, if it has one, stops it).
pub fn emergency_stop(addr: SocketAddr) -> io::Result<()> {
    let socket = UdpSocket::bind(crate::any_port_beside(addr))?;
    socket.connect(addr)?;
    socket.send(&Datagram::encode(PayloadType::Control, 0, &control::RESET))?;
    let stops = [
        Command::PanTiltDrive {
            pan_speed: 1,
            tilt_speed: 1,
            pan: Pan::Stop,
            tilt: Tilt::Stop,
        },
        Command::ZoomStop,
    ];
    for (i, command) in stops.into_iter().enumerate() {
        let payload = Message::Command(command).encode();
        socket.send(&Datagram::encode(PayloadType::Command, i as u32, &payload))?;
    }
    Ok(())
}
