//! One start for a run's cameras. `pitchcam run` starts several pipelines at once, each
//! process after the one before it is ready and each grabber last; a grabber is ready once
//! its source is open, and a `raw:` source has then loaded its clip (156 MB at 1080p NV12).
//! A camera let go as soon as it was ready met the next cameras' start-up (the clip's
//! loading, the processes' first allocations) on the same cores with its first frames.
//!
//! With a gate each grabber, once ready, holds until the run says go ([`GateListener`]); the
//! run says it when every camera's pipeline has started or failed to ([`StartGate`]), so the
//! cameras' frames begin together, each on its own phase of the frame interval. The go is an
//! iceoryx2 event, waited for in a WaitSet with the termination request beside it.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{CallbackProgression, ServiceName, WaitSetBuilder, ipc};
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::port_factory::event::PortFactory;
use iceoryx2::waitset::WaitSetRunResult;

use crate::worker::WaitError;

/// What can go wrong at the gate.
#[derive(Debug, thiserror::Error)]
pub enum GateError {
    #[error("start gate {name}: not a service name")]
    InvalidName { name: String },
    #[error("start gate {name}: cannot open or create its event service: {source:?}")]
    Service {
        name: String,
        source: EventOpenOrCreateError,
    },
    #[error("start gate {name}: cannot make its {port}: {reason}")]
    Port {
        name: String,
        port: &'static str,
        reason: String,
    },
    #[error("start gate {name}: cannot say go: {reason}")]
    Notify { name: String, reason: String },
    #[error("start gate {name}: {source}")]
    Wait { name: String, source: WaitError },
}

/// How many grabbers may hold at one gate: the event service's listeners (a grabber past it
/// cannot open its listener: it fails naming the gate, and is started again without one).
pub const MAX_HELD: usize = 64;

fn service(node: &Node<ipc::Service>, name: &str) -> Result<PortFactory<ipc::Service>, GateError> {
    let service_name = ServiceName::new(name).map_err(|_| GateError::InvalidName {
        name: name.to_owned(),
    })?;
    node.service_builder(&service_name)
        .event()
        .max_listeners(MAX_HELD)
        .max_notifiers(MAX_HELD)
        .open_or_create()
        .map_err(|source| GateError::Service {
            name: name.to_owned(),
            source,
        })
}

/// A grabber's side: opened before it says it is ready, so that no go can come before it
/// listens.
#[derive(Debug)]
pub struct GateListener {
    name: String,
    listener: Listener<ipc::Service>,
    _service: PortFactory<ipc::Service>,
}

/// How the wait at the gate ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Opened {
    /// The run said go, after this long.
    Go(Duration),
    /// SIGINT or SIGTERM came first.
    Terminated,
}

impl GateListener {
    pub fn open(node: &Node<ipc::Service>, name: &str) -> Result<Self, GateError> {
        let service = service(node, name)?;
        let listener = service
            .listener_builder()
            .create()
            .map_err(|e| GateError::Port {
                name: name.to_owned(),
                port: "listener",
                reason: format!("{e:?}"),
            })?;
        Ok(Self {
            name: name.to_owned(),
            listener,
            _service: service,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Holds until the run says go or the process is asked to end. A signal that is not a
    /// termination (SIGCONT, a debugger) leaves it waiting.
    pub fn wait(&self) -> Result<Opened, GateError> {
        let failed = |source| GateError::Wait {
            name: self.name.clone(),
            source,
        };
        let started = std::time::Instant::now();
        let waitset = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| failed(WaitError::Create(e)))?;
        let _attached = waitset
            .attach_notification(&self.listener)
            .map_err(|e| failed(WaitError::Attach(e)))?;
        loop {
            // A go that came before the wait is there already.
            if self.listener.try_wait(|_| {}).is_ok_and(|n| n > 0) {
                return Ok(Opened::Go(started.elapsed()));
            }
            match waitset.wait_and_process_once(|_| CallbackProgression::Stop) {
                Ok(WaitSetRunResult::TerminationRequest) => return Ok(Opened::Terminated),
                Ok(_) => {}
                Err(e) => return Err(failed(WaitError::Run(e))),
            }
        }
    }
}

/// The run's side: says go once every camera has arrived.
#[derive(Debug)]
pub struct StartGate {
    name: String,
    remaining: AtomicUsize,
}

impl StartGate {
    /// A gate for `cameras` pipelines, named after this process (one run, one gate).
    pub fn new(cameras: usize) -> Self {
        Self {
            name: format!("pitchcam/start/{}", std::process::id()),
            remaining: AtomicUsize::new(cameras),
        }
    }

    /// The event service's name, which each grabber is given (`--start-gate`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The cameras not arrived yet.
    pub fn remaining(&self) -> usize {
        self.remaining.load(Ordering::Acquire)
    }

    /// One camera's pipeline has started, or failed to (each camera arrives once). The last
    /// to arrive says go to every grabber held; returns how many it reached then (`None`
    /// before the last).
    pub fn arrived(&self) -> Result<Option<usize>, GateError> {
        let before = self
            .remaining
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| n.checked_sub(1))
            .unwrap_or(0);
        if before != 1 {
            return Ok(None);
        }
        let port = |port, reason: String| GateError::Port {
            name: self.name.clone(),
            port,
            reason,
        };
        let node =
            crate::ipc::node("pitchcam-start-gate").map_err(|e| port("node", e.to_string()))?;
        let service = service(&node, &self.name)?;
        let notifier = service
            .notifier_builder()
            .create()
            .map_err(|e| port("notifier", format!("{e:?}")))?;
        let reached = notifier.notify().map_err(|e| GateError::Notify {
            name: self.name.clone(),
            reason: format!("{e:?}"),
        })?;
        Ok(Some(reached))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gate_named(cameras: usize, tag: &str) -> StartGate {
        let gate = StartGate::new(cameras);
        StartGate {
            name: format!("{}/{tag}", gate.name),
            ..gate
        }
    }

    /// Every listener is let go by the last arrival only, whichever thread it is on, and a
    /// go sent before the wait began is not lost.
    #[test]
    fn the_last_arrival_lets_every_listener_go() {
        let gate = gate_named(3, "last");
        let node = crate::ipc::node("gate-test").unwrap();
        let held: Vec<GateListener> = (0..2)
            .map(|_| GateListener::open(&node, gate.name()).unwrap())
            .collect();
        assert_eq!(gate.arrived().unwrap(), None);
        std::thread::scope(|s| {
            s.spawn(|| assert_eq!(gate.arrived().unwrap(), None));
        });
        assert_eq!(gate.remaining(), 1);
        for h in &held {
            assert_eq!(
                h.listener.try_wait(|_| {}).unwrap(),
                0,
                "no go before the last camera"
            );
        }
        let reached = std::thread::scope(|s| s.spawn(|| gate.arrived().unwrap()).join().unwrap());
        assert_eq!(reached, Some(2));
        for h in &held {
            assert!(matches!(h.wait().unwrap(), Opened::Go(_)));
        }
        // More arrivals than cameras change nothing (and say nothing again).
        assert_eq!(gate.arrived().unwrap(), None);
        assert_eq!(gate.remaining(), 0);
    }

    #[test]
    fn a_bad_name_is_refused_by_name() {
        let node = crate::ipc::node("gate-test-name").unwrap();
        let e = GateListener::open(&node, "").unwrap_err();
        assert!(e.to_string().contains("not a service name"), "{e}");
    }
}
