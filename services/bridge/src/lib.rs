//! `pitchcam-bridge`: carries a pipeline's small messages (features, tracks, commands, pose,
//! programme) between this host's iceoryx2 topics and Zenoh, so that control on one host can
//! drive a camera on another. Frames stay in local shared memory: no frame topic can be
//! configured.
//!
//! Out (`[[bridge.export]]`): the main thread waits on the topics' listeners (a WaitSet) and
//! puts each message on `pitchcam/<site>/<camera>/<topic>` in an envelope naming its layout
//! ([`wire`]). In (`[[bridge.import]]`): Zenoh's callbacks hand the envelopes to one thread
//! that checks the layout, moves the message's clock times onto this host's clock, drops a
//! command older than `max_command_age_ms`, and publishes it on the local topic.

pub mod link;
pub mod routes;
pub mod wire;

use pitchcam_messages::clock::realtime_ns;
use std::cell::{Cell, RefCell};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use crossbeam::channel::{Receiver, Sender, TrySendError, bounded};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use pitchcam_messages::clock::monotonic_ns;
use pitchcam_messages::{
    CameraId, Features, HeadPose, Programme, PtzCommand, TopicError, TopicPublisher,
    TopicSubscriber, Tracks,
};
use pitchcam_runtime::config::{BridgeConfig, BridgeRoute};
use pitchcam_runtime::latency::LatencyHistogram;
use pitchcam_runtime::service::{EXIT_CONFIG, ExitKind, ServiceContext};
use pitchcam_runtime::stats::ServiceStats;
use pitchcam_runtime::worker::{Flow, WaitError, Wake, on_any_wakeup};
use zenoh::Wait;

use routes::Bridged;
use wire::{Refused, Sent};

/// Envelopes from Zenoh waiting for the import thread; more are dropped and counted.
const INBOUND_QUEUE: usize = 1024;
/// How often the link's state is looked at (and the live board written when idle).
const LINK_CHECK: Duration = Duration::from_millis(250);

/// Why the bridge stopped.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error(transparent)]
    Topic(#[from] TopicError),
    #[error(transparent)]
    Wait(#[from] WaitError),
    #[error("zenoh: {what}: {message}")]
    Zenoh { what: String, message: String },
    #[error("{what} {path}: {source}")]
    Secret {
        path: PathBuf,
        what: String,
        source: std::io::Error,
    },
    #[error("bridge route: {0}")]
    Camera(#[from] pitchcam_messages::CameraIdError),
    #[error("the import thread: {0}")]
    Import(String),
}

impl ExitKind for BridgeError {
    fn exit_code(&self) -> u8 {
        match self {
            BridgeError::Secret { .. } | BridgeError::Camera(_) => EXIT_CONFIG,
            _ => 1,
        }
    }
}

fn zenoh_error(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> BridgeError {
    let what = what.into();
    move |e| BridgeError::Zenoh {
        what,
        message: e.to_string(),
    }
}

/// What both directions count, read by the main thread for the live board.
#[derive(Debug, Default)]
pub struct Counters {
    /// Messages taken in: from iceoryx2 to send, from Zenoh to publish.
    pub taken_in: AtomicU64,
    pub exported: AtomicU64,
    pub imported: AtomicU64,
    /// Envelopes refused: another layout version, or not an envelope.
    pub refused: AtomicU64,
    /// Commands older than `max_command_age_ms` on arrival, dropped.
    pub stale: AtomicU64,
    /// Envelopes dropped because the import thread was behind by [`INBOUND_QUEUE`].
    pub overflowed: AtomicU64,
    /// Puts Zenoh refused.
    pub send_failed: AtomicU64,
}

fn add(counter: &AtomicU64) -> u64 {
    counter.fetch_add(1, Ordering::Relaxed) + 1
}

fn route_camera(route: &BridgeRoute, own: &CameraId) -> Result<CameraId, BridgeError> {
    Ok(match &route.camera {
        Some(c) => CameraId::new(c)?,
        None => *own,
    })
}

// ---------------------------------------------------------------- out: iceoryx2 -> Zenoh

trait Outbound {
    fn listener(&self) -> &Listener<ipc::Service>;
    /// Sends what is waiting.
    fn drain(&self, counters: &Counters) -> Result<(), BridgeError>;
    /// Whether its stream has ended (a topic without an end never does).
    fn ended(&self) -> Option<bool>;
}

struct Export<T: Bridged> {
    subscriber: TopicSubscriber<T, ()>,
    publisher: zenoh::pubsub::Publisher<'static>,
    key: String,
    buffer: RefCell<Vec<u8>>,
    ended: Cell<bool>,
}

impl<T: Bridged> Outbound for Export<T> {
    fn listener(&self) -> &Listener<ipc::Service> {
        self.subscriber.listener()
    }

    fn drain(&self, counters: &Counters) -> Result<(), BridgeError> {
        let mut buffer = self.buffer.borrow_mut();
        while let Some(value) = self.subscriber.receive_value()? {
            let received_mono_ns = monotonic_ns();
            add(&counters.taken_in);
            let sent = Sent {
                received_mono_ns,
                sent_mono_ns: monotonic_ns(),
                sent_unix_ns: realtime_ns(),
            };
            wire::encode(&value, sent, &mut buffer);
            match self.publisher.put(buffer.as_slice()).wait() {
                Ok(()) => {
                    add(&counters.exported);
                }
                Err(e) => {
                    if add(&counters.send_failed).is_power_of_two() {
                        tracing::warn!(key = self.key, error = %e, "zenoh refused a put");
                    }
                }
            }
            tracing::trace!(
                key = self.key,
                sequence = value.stamp().sequence,
                "exported"
            );
            if value.is_end() {
                self.ended.set(true);
            }
        }
        Ok(())
    }

    fn ended(&self) -> Option<bool> {
        (T::TOPIC != Programme::TOPIC).then_some(self.ended.get())
    }
}

fn export<T: Bridged>(
    ctx: &ServiceContext,
    session: &zenoh::Session,
    camera: &CameraId,
) -> Result<Box<dyn Outbound>, BridgeError> {
    let subscriber = T::open(&ctx.node, camera)?.subscriber()?;
    let key = routes::key(&ctx.config.bridge.site, camera, T::TOPIC);
    // Commands and poses go first and unbatched; a congested link drops rather than queues
    // (a late command is worth nothing).
    let (priority, express) = match T::TOPIC {
        "commands" | "pose" => (zenoh::qos::Priority::RealTime, true),
        _ => (zenoh::qos::Priority::Data, false),
    };
    let publisher = session
        .declare_publisher(key.clone())
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .priority(priority)
        .express(express)
        .wait()
        .map_err(zenoh_error(format!("declaring the publisher of {key}")))?;
    tracing::info!(from = subscriber.name(), to = key, "exporting");
    Ok(Box::new(Export::<T> {
        subscriber,
        publisher,
        key,
        buffer: RefCell::new(Vec::new()),
        ended: Cell::new(false),
    }))
}

// ---------------------------------------------------------------- in: Zenoh -> iceoryx2

trait Inbound {
    fn forward(&mut self, bytes: &[u8], counters: &Counters, transit: &mut LatencyHistogram);
}

struct Import<T: Bridged> {
    publisher: TopicPublisher<T, ()>,
    key: String,
    /// Commands only: older than this on arrival, dropped.
    max_age_ns: Option<u64>,
}

impl<T: Bridged> Inbound for Import<T> {
    fn forward(&mut self, bytes: &[u8], counters: &Counters, transit: &mut LatencyHistogram) {
        add(&counters.taken_in);
        let (mut value, sent) = match wire::decode::<T>(bytes) {
            Ok(v) => v,
            Err(e) => {
                let n = add(&counters.refused);
                if n.is_power_of_two() {
                    let layout = matches!(e, Refused::Layout { .. });
                    tracing::warn!(key = self.key, refused = n, layout, "refused: {e}");
                }
                return;
            }
        };
        let (now_mono, now_unix) = (monotonic_ns(), realtime_ns());
        // The sender's monotonic clock onto ours, through the wall clocks both keep (NTP or
        // PTP across hosts; one clock on one host, where the offset is 0 to a microsecond).
        let offset = (now_mono as i128 - now_unix as i128)
            - (sent.sent_mono_ns as i128 - sent.sent_unix_ns as i128);
        let offset = offset.clamp(i64::MIN as i128, i64::MAX as i128) as i64;
        value.shift_clock(offset);
        transit.record_between(
            sent.received_mono_ns.saturating_add_signed(offset),
            now_mono,
        );
        let stamp = value.stamp();
        if let Some(max) = self.max_age_ns
            && !value.is_end()
            && now_mono.saturating_sub(stamp.capture_ns) > max
        {
            let n = add(&counters.stale);
            tracing::debug!(
                key = self.key,
                sequence = stamp.sequence,
                age_us = now_mono.saturating_sub(stamp.capture_ns) / 1000,
                stale = n,
                "a command older than max_command_age_ms dropped"
            );
            return;
        }
        match self.publisher.send_value(value) {
            Ok(_) => {
                add(&counters.imported);
            }
            Err(e) => tracing::warn!(key = self.key, error = %e, "cannot publish"),
        }
    }
}

fn import<T: Bridged>(
    node: &iceoryx2::node::Node<ipc::Service>,
    camera: &CameraId,
    key: String,
    max_age_ns: u64,
) -> Result<Box<dyn Inbound>, BridgeError> {
    let publisher = T::open(node, camera)?.publisher()?;
    tracing::info!(from = key, %camera, topic = T::TOPIC, "importing");
    Ok(Box::new(Import::<T> {
        publisher,
        key,
        max_age_ns: (T::TOPIC == PtzCommand::TOPIC).then_some(max_age_ns),
    }))
}

/// One import: its local camera and topic, and its key.
#[derive(Debug, Clone)]
struct ImportRoute {
    camera: CameraId,
    topic: String,
    key: String,
}

/// The import thread: opens the local publishers, says so on `ready`, then publishes what
/// comes until every sender is gone. Returns the link's transit times.
fn import_thread(
    routes: Vec<ImportRoute>,
    max_age_ns: u64,
    counters: Arc<Counters>,
    inbound: Receiver<(usize, Vec<u8>)>,
    ready: Sender<Result<(), String>>,
) -> LatencyHistogram {
    let mut transit = LatencyHistogram::new();
    let node = match pitchcam_runtime::ipc::node("pitchcam-bridge-in") {
        Ok(n) => n,
        Err(e) => {
            let _ = ready.send(Err(e.to_string()));
            return transit;
        }
    };
    let opened = routes
        .iter()
        .map(|r| {
            let key = r.key.clone();
            match r.topic.as_str() {
                "features" => import::<Features>(&node, &r.camera, key, max_age_ns),
                "tracks" => import::<Tracks>(&node, &r.camera, key, max_age_ns),
                "commands" => import::<PtzCommand>(&node, &r.camera, key, max_age_ns),
                "pose" => import::<HeadPose>(&node, &r.camera, key, max_age_ns),
                _ => import::<Programme>(&node, &r.camera, key, max_age_ns),
            }
        })
        .collect::<Result<Vec<_>, _>>();
    let mut ports = match opened {
        Ok(p) => {
            let _ = ready.send(Ok(()));
            p
        }
        Err(e) => {
            let _ = ready.send(Err(e.to_string()));
            return transit;
        }
    };
    for (route, bytes) in inbound.iter() {
        if let Some(port) = ports.get_mut(route) {
            port.forward(&bytes, &counters, &mut transit);
        }
    }
    transit
}

// ---------------------------------------------------------------- the process

/// Runs the bridge until every exported stream has ended, or SIGINT/SIGTERM.
pub fn run(ctx: &ServiceContext) -> Result<ServiceStats, BridgeError> {
    let config: &BridgeConfig = &ctx.config.bridge;
    let counters = Arc::new(Counters::default());
    let session = zenoh::open(link::zenoh_config(config)?)
        .wait()
        .map_err(zenoh_error("opening the session"))?;
    tracing::info!(
        zid = %session.zid(),
        site = config.site,
        listen = ?config.listen,
        connect = ?config.connect,
        "zenoh session open"
    );

    let mut exports = Vec::new();
    for route in &config.export {
        let camera = route_camera(route, &ctx.camera)?;
        exports.push(match route.topic.as_str() {
            "features" => export::<Features>(ctx, &session, &camera)?,
            "tracks" => export::<Tracks>(ctx, &session, &camera)?,
            "commands" => export::<PtzCommand>(ctx, &session, &camera)?,
            "pose" => export::<HeadPose>(ctx, &session, &camera)?,
            _ => export::<Programme>(ctx, &session, &camera)?,
        });
    }

    let mut imports = Vec::new();
    for route in &config.import {
        let camera = route_camera(route, &ctx.camera)?;
        let site = route.site.as_deref().unwrap_or_default();
        imports.push(ImportRoute {
            camera,
            topic: route.topic.clone(),
            key: routes::key(site, &camera, &route.topic),
        });
    }
    let (inbound_tx, inbound) = bounded::<(usize, Vec<u8>)>(INBOUND_QUEUE);
    let (ready_tx, ready) = bounded(1);
    let max_age_ns = config.max_command_age_ms * 1_000_000;
    let thread = {
        let (routes, counters) = (imports.clone(), Arc::clone(&counters));
        std::thread::Builder::new()
            .name("import".into())
            .spawn(move || import_thread(routes, max_age_ns, counters, inbound, ready_tx))
            .map_err(|e| BridgeError::Import(e.to_string()))?
    };
    ready
        .recv()
        .map_err(|e| BridgeError::Import(e.to_string()))?
        .map_err(BridgeError::Import)?;
    let mut subscribers = Vec::new();
    for (i, route) in imports.iter().enumerate() {
        let (tx, counters) = (inbound_tx.clone(), Arc::clone(&counters));
        let subscriber = session
            .declare_subscriber(route.key.clone())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes().into_owned();
                match tx.try_send((i, bytes)) {
                    Ok(()) => {}
                    Err(TrySendError::Full(_)) => {
                        add(&counters.overflowed);
                    }
                    Err(TrySendError::Disconnected(_)) => {}
                }
            })
            .wait()
            .map_err(zenoh_error(format!(
                "declaring the subscriber of {}",
                route.key
            )))?;
        subscribers.push(subscriber);
    }
    drop(inbound_tx);

    let mut stats = ServiceStats::new(ctx.name);
    let mut link = LinkState::default();
    link.check(&session);
    ctx.announce_ready();
    let listeners: Vec<&Listener<ipc::Service>> = exports.iter().map(|e| e.listener()).collect();
    let ended = on_any_wakeup(
        &listeners,
        Some(LINK_CHECK),
        |wake| -> Result<Flow, BridgeError> {
            if wake == Wake::Interval {
                link.check(&session);
            } else {
                for e in &exports {
                    e.drain(&counters)?;
                }
            }
            fill(&mut stats, &counters, &link);
            ctx.publish_live(&stats);
            // Every stream with an end has ended: nothing more will come to send.
            let ends: Vec<bool> = exports.iter().filter_map(|e| e.ended()).collect();
            let all_ended = !ends.is_empty() && ends.iter().all(|e| *e);
            Ok(if all_ended {
                Flow::Stop
            } else {
                Flow::Continue
            })
        },
    )?;
    stats.ended = matches!(ended, pitchcam_runtime::worker::Ended::Stopped);
    drop(listeners);
    drop(exports);
    drop(subscribers);
    let _ = session.close().wait();
    let transit = thread.join().unwrap_or_default();
    fill(&mut stats, &counters, &link);
    if !transit.is_empty() {
        stats
            .latency_us
            .insert("bridge_transit".into(), transit.summary());
        stats.histograms.insert("bridge_transit".into(), transit);
    }
    tracing::info!(
        exported = counters.exported.load(Ordering::Relaxed),
        imported = counters.imported.load(Ordering::Relaxed),
        refused = counters.refused.load(Ordering::Relaxed),
        stale = counters.stale.load(Ordering::Relaxed),
        "bridge stopped"
    );
    Ok(stats)
}

/// Whether the session sees another bridge (or its router), and how often it lost them.
#[derive(Debug, Default)]
struct LinkState {
    up: bool,
    peers: usize,
    losses: u64,
    last_up_ns: u64,
}

impl LinkState {
    fn check(&mut self, session: &zenoh::Session) {
        let info = session.info();
        let peers = info.peers_zid().wait().count() + info.routers_zid().wait().count();
        let up = peers > 0;
        if up != self.up {
            if up {
                tracing::info!(peers, "link up");
            } else {
                self.losses += 1;
                tracing::warn!(losses = self.losses, "link down: no other bridge in reach");
            }
        }
        self.up = up;
        self.peers = peers;
        if up {
            self.last_up_ns = monotonic_ns();
        }
    }
}

/// The counters onto the stats the live board and the report read: `received` what came in,
/// `published` what was forwarded, `rejected` refused envelopes, `over_budget` stale
/// commands dropped, `overflowed` envelopes the import thread's queue lost.
fn fill(stats: &mut ServiceStats, c: &Counters, link: &LinkState) {
    let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
    let (exported, imported) = (load(&c.exported), load(&c.imported));
    stats.received = load(&c.taken_in);
    stats.published = exported + imported;
    stats.rejected = load(&c.refused);
    stats.over_budget = load(&c.stale);
    stats.overflowed = load(&c.overflowed);
    stats.link_timeouts = link.losses;
    stats.link_last_reply_ns = link.last_up_ns;
    stats.note_output(monotonic_ns());
    for (key, value) in [
        ("exported", exported as f64),
        ("imported", imported as f64),
        ("send_failed", load(&c.send_failed) as f64),
        ("link_up", f64::from(u8::from(link.up))),
        ("peers", link.peers as f64),
        ("link_losses", link.losses as f64),
    ] {
        stats.extra.insert(key.into(), value);
    }
}
