//! The simulated head's VISCA over IP endpoint: it takes datagrams from VISCA controllers,
//! moves the [`ViscaHead`] and replies to each sender's address and port.
//!
//! As real cameras do: a command gets an ACK and a completion (an interface clear its
//! completion alone), an inquiry its completion alone (`y0 50 .. FF`, no ACK), and every
//! reply echoes the request's sequence number. A malformed message gets the VISCA error
//! reply that names its fault; a datagram too short to have a sequence number, a reply sent
//! to us, or one from an address that is not allowed is dropped and logged.

use std::collections::HashMap;
use std::io;
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Instant;

use socket2::{Domain, Protocol, Socket, Type};

use crate::sim_head::ViscaHead;
use crate::visca::{
    Command, Datagram, ErrorCode, Message, ParseError, PayloadType, Reply, control,
};

/// The head, shared by the endpoint and the camera process.
pub type SharedHead = Arc<Mutex<ViscaHead>>;

/// What the endpoint counted.
#[derive(Debug, Default)]
pub struct EndpointCounters {
    pub datagrams: AtomicU64,
    pub commands: AtomicU64,
    pub inquiries: AtomicU64,
    /// Datagrams answered with an error (malformed, unknown, wrong sequence).
    pub errors: AtomicU64,
    /// Datagrams dropped: too short to answer, replies, or from addresses not allowed.
    pub dropped: AtomicU64,
    pub refused: AtomicU64,
}

/// A running endpoint; dropping it does not stop it, [`Endpoint::stop`] does.
#[derive(Debug)]
pub struct Endpoint {
    local: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    pub counters: Arc<EndpointCounters>,
    /// The socket again, to shut its reading side down: that wakes the endpoint's wait at
    /// once, however full its receive buffer is.
    waker: Socket,
    /// The lock that makes this process the address's one owner, held while it listens.
    _owner: Option<std::fs::File>,
}

/// Why the endpoint cannot start.
#[derive(Debug, thiserror::Error)]
pub enum EndpointError {
    #[error("cannot listen for VISCA on {addr}: {source}")]
    Bind { addr: SocketAddr, source: io::Error },
    #[error(
        "cannot listen for VISCA on {addr}: another process listens there already (it holds {lock})"
    )]
    Taken { addr: SocketAddr, lock: String },
    #[error("cannot start the VISCA endpoint thread: {0}")]
    Thread(io::Error),
}

/// The socket: SO_REUSEADDR, so that a controller such as visca-over-ip, which binds its
/// inquiry socket to the camera's port on all addresses, can run beside it (the endpoint then
/// takes its own address, such as 127.0.0.2).
fn bind(addr: SocketAddr) -> io::Result<UdpSocket> {
    let socket = Socket::new(Domain::for_address(addr), Type::DGRAM, Some(Protocol::UDP))?;
    socket.set_reuse_address(true)?;
    socket.bind(&addr.into())?;
    Ok(socket.into())
}

/// Takes the lock that makes this process `addr`'s one VISCA endpoint (released by the
/// kernel however the process ends).
fn own(addr: SocketAddr) -> Result<std::fs::File, EndpointError> {
    let name = format!("pitchcam-visca-{}-{}.lock", addr.ip(), addr.port()).replace(':', "_");
    let path = std::env::temp_dir().join(name);
    let lock = path.display().to_string();
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(|source| EndpointError::Bind { addr, source })?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(EndpointError::Taken { addr, lock }),
        Err(std::fs::TryLockError::Error(source)) => Err(EndpointError::Bind { addr, source }),
    }
}

impl Endpoint {
    /// Listens on `addr` for the controllers at `allow` (an empty list allows none).
    pub fn start(
        addr: SocketAddr,
        allow: Vec<IpAddr>,
        head: SharedHead,
    ) -> Result<Self, EndpointError> {
        let socket = bind(addr).map_err(|source| EndpointError::Bind { addr, source })?;
        let local = socket
            .local_addr()
            .map_err(|source| EndpointError::Bind { addr, source })?;
        // SO_REUSEADDR lets a second endpoint bind the same address too: a lock per address
        // keeps one owner (a port the system chose is nobody else's anyway).
        let owner = if addr.port() == 0 {
            None
        } else {
            Some(own(addr)?)
        };
        let waker = Socket::from(
            socket
                .try_clone()
                .map_err(|source| EndpointError::Bind { addr, source })?,
        );
        let stop = Arc::new(AtomicBool::new(false));
        let counters = Arc::new(EndpointCounters::default());
        let mut server = Server {
            socket,
            allow,
            head,
            peers: HashMap::new(),
            refused_logged: Vec::new(),
            counters: counters.clone(),
            stop: stop.clone(),
        };
        let thread = std::thread::Builder::new()
            .name("visca-endpoint".into())
            .spawn(move || server.run())
            .map_err(EndpointError::Thread)?;
        tracing::info!(%local, "VISCA endpoint listening");
        Ok(Self {
            local,
            stop,
            thread: Some(thread),
            counters,
            waker,
            _owner: owner,
        })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Stops the endpoint: shutting the socket's reading side down ends its wait at once
    /// (a wake-up datagram could be lost in a receive buffer that a controller filled).
    pub fn stop(mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if self.waker.shutdown(std::net::Shutdown::Read).is_err()
            && let Ok(s) = UdpSocket::bind(crate::any_port_beside(self.local))
        {
            let _ = s.send_to(&[], self.local);
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One controller's sequence numbers.
#[derive(Debug, Clone, Copy, Default)]
struct Peer {
    last: Option<u32>,
}

struct Server {
    socket: UdpSocket,
    allow: Vec<IpAddr>,
    head: SharedHead,
    peers: HashMap<SocketAddr, Peer>,
    refused_logged: Vec<IpAddr>,
    counters: Arc<EndpointCounters>,
    stop: Arc<AtomicBool>,
}

fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

impl Server {
    fn head(&self) -> std::sync::MutexGuard<'_, ViscaHead> {
        self.head.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn run(&mut self) {
        let mut buffer = [0u8; 1500];
        loop {
            // Asleep until a datagram comes, or until the head's watchdog is due.
            let deadline = self.head().watchdog_deadline();
            let timeout = deadline.map(|d| d.saturating_duration_since(Instant::now()));
            let timeout = timeout.map(|t| t.max(std::time::Duration::from_millis(1)));
            if let Err(e) = self.socket.set_read_timeout(timeout) {
                tracing::error!(error = %e, "VISCA endpoint: cannot set the socket timeout");
                return;
            }
            let received = self.socket.recv_from(&mut buffer);
            if self.stop.load(Ordering::SeqCst) {
                return;
            }
            match received {
                Ok((n, from)) => self.datagram(&buffer[..n], from),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) =>
                {
                    // The watchdog's time: let the head stop itself.
                    self.head().advance(Instant::now());
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => {
                    // An ICMP error from an earlier reply's destination (gone controller):
                    // not the endpoint's fault.
                    tracing::debug!(error = %e, "VISCA endpoint: receive error");
                }
            }
        }
    }

    fn send(&self, to: SocketAddr, payload_type: PayloadType, sequence: u32, payload: &[u8]) {
        let bytes = Datagram::encode(payload_type, sequence, payload);
        tracing::debug!(%to, bytes = %hex(&bytes), "VISCA out");
        if let Err(e) = self.socket.send_to(&bytes, to) {
            tracing::debug!(%to, error = %e, "VISCA endpoint: cannot send a reply");
        }
    }

    fn reply(&self, to: SocketAddr, sequence: u32, reply: &Reply) {
        self.send(to, PayloadType::Reply, sequence, &reply.encode());
    }

    fn datagram(&mut self, bytes: &[u8], from: SocketAddr) {
        let c = self.counters.clone();
        c.datagrams.fetch_add(1, Ordering::Relaxed);
        if !self.allow.contains(&from.ip()) {
            c.refused.fetch_add(1, Ordering::Relaxed);
            if !self.refused_logged.contains(&from.ip()) {
                self.refused_logged.push(from.ip());
                tracing::warn!(%from, "VISCA from an address not in camera_head.visca.allow: ignored (logged once per address)");
            }
            return;
        }
        tracing::debug!(%from, bytes = %hex(bytes), "VISCA in");
        let datagram = match Datagram::parse(bytes) {
            Ok(d) => d,
            Err(e) => return self.malformed(bytes, from, e),
        };
        let sequence = datagram.sequence;
        match datagram.payload_type {
            PayloadType::Control => {
                if datagram.payload == control::RESET {
                    self.peers.insert(from, Peer::default());
                    self.send(
                        from,
                        PayloadType::ControlReply,
                        sequence,
                        &control::RESET_ACK,
                    );
                } else {
                    c.errors.fetch_add(1, Ordering::Relaxed);
                    self.send(
                        from,
                        PayloadType::ControlReply,
                        sequence,
                        &control::ERROR_MESSAGE_TYPE,
                    );
                }
            }
            PayloadType::Reply | PayloadType::ControlReply => {
                // A camera does not answer replies (nor do two endpoints answer each other).
                c.dropped.fetch_add(1, Ordering::Relaxed);
                tracing::debug!(%from, "VISCA endpoint: a reply sent to the camera, dropped");
            }
            PayloadType::DeviceSetting => {
                c.errors.fetch_add(1, Ordering::Relaxed);
                self.reply(
                    from,
                    sequence,
                    &Reply::Error {
                        socket: 0,
                        code: ErrorCode::Syntax,
                    },
                );
            }
            PayloadType::Command | PayloadType::Inquiry => {
                if !self.in_sequence(from, sequence) {
                    c.errors.fetch_add(1, Ordering::Relaxed);
                    tracing::debug!(%from, sequence, "VISCA endpoint: a sequence number from the past");
                    self.send(
                        from,
                        PayloadType::ControlReply,
                        sequence,
                        &control::ERROR_SEQUENCE,
                    );
                    return;
                }
                self.message(datagram.payload, from, sequence);
            }
        }
    }

    /// Whether `sequence` is not behind what this controller sent last (a retry repeats its
    /// number; one far behind is taken as the counter wrapping round).
    fn in_sequence(&mut self, from: SocketAddr, sequence: u32) -> bool {
        let peer = self.peers.entry(from).or_default();
        let fine = match peer.last {
            Some(last) => sequence.wrapping_sub(last) < 1 << 31,
            None => true,
        };
        if fine {
            peer.last = Some(sequence);
        }
        fine
    }

    /// Inquiries are told by their `81 09` prefix, whatever the payload type says
    /// (visca-over-ip sends them as commands).
    fn message(&mut self, payload: &[u8], from: SocketAddr, sequence: u32) {
        let now = Instant::now();
        match Message::parse(payload) {
            Ok(Message::Inquiry(inquiry)) => {
                self.counters.inquiries.fetch_add(1, Ordering::Relaxed);
                let data = self.head().inquire(inquiry, now);
                self.reply(from, sequence, &Reply::Completion { socket: 0, data });
            }
            Ok(Message::Command(Command::InterfaceClear)) => {
                self.counters.commands.fetch_add(1, Ordering::Relaxed);
                self.reply(
                    from,
                    sequence,
                    &Reply::Completion {
                        socket: 0,
                        data: Vec::new(),
                    },
                );
            }
            Ok(Message::Command(command)) => {
                self.counters.commands.fetch_add(1, Ordering::Relaxed);
                let result = self.head().command(command, now);
                match result {
                    Ok(()) => {
                        self.reply(from, sequence, &Reply::Ack { socket: 1 });
                        self.reply(
                            from,
                            sequence,
                            &Reply::Completion {
                                socket: 1,
                                data: Vec::new(),
                            },
                        );
                    }
                    Err(code) => {
                        self.counters.errors.fetch_add(1, Ordering::Relaxed);
                        self.reply(from, sequence, &Reply::Error { socket: 1, code });
                    }
                }
            }
            Err(e) => {
                self.counters.errors.fetch_add(1, Ordering::Relaxed);
                tracing::debug!(%from, error = ?e, "VISCA endpoint: malformed message");
                self.reply(
                    from,
                    sequence,
                    &Reply::Error {
                        socket: 0,
                        code: e.error_code(),
                    },
                );
            }
        }
    }

    /// A datagram whose header is wrong: answered when it has a sequence number to echo.
    fn malformed(&mut self, bytes: &[u8], from: SocketAddr, error: ParseError) {
        let c = &self.counters;
        let Some(header) = bytes.get(4..8) else {
            c.dropped.fetch_add(1, Ordering::Relaxed);
            tracing::debug!(%from, len = bytes.len(), "VISCA endpoint: a datagram too short for a header, dropped");
            return;
        };
        c.errors.fetch_add(1, Ordering::Relaxed);
        let sequence = u32::from_be_bytes([header[0], header[1], header[2], header[3]]);
        tracing::debug!(%from, error = ?error, "VISCA endpoint: malformed datagram");
        match error {
            ParseError::UnknownType(_) => self.send(
                from,
                PayloadType::ControlReply,
                sequence,
                &control::ERROR_MESSAGE_TYPE,
            ),
            other => self.reply(
                from,
                sequence,
                &Reply::Error {
                    socket: 0,
                    code: other.error_code(),
                },
            ),
        }
    }
}
