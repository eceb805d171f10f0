//! The event loops every stage runs: sleep in an iceoryx2 WaitSet until a publisher wakes the
//! stage (or a pacing interval fires), handle it, and repeat until the handler says stop or
//! the process gets SIGINT/SIGTERM. Nothing here polls or sleeps.

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{CallbackProgression, WaitSetBuilder, ipc};
use iceoryx2::waitset::{
    WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError, WaitSetRunResult,
};

/// What a handler wants next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Continue,
    Stop,
}

/// Why a handler was called.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// The listener was notified: samples are waiting.
    Notified,
    /// The interval passed.
    Interval,
}

/// How a loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// The handler returned [`Flow::Stop`].
    Stopped,
    /// SIGINT or SIGTERM.
    Terminated,
}

/// What can go wrong in the WaitSet itself.
#[derive(Debug, thiserror::Error)]
pub enum WaitError {
    #[error("cannot create the WaitSet: {0:?}")]
    Create(WaitSetCreateError),
    #[error("cannot attach to the WaitSet: {0:?}")]
    Attach(WaitSetAttachmentError),
    #[error("WaitSet failed: {0:?}")]
    Run(WaitSetRunError),
}

fn ended(result: WaitSetRunResult) -> Ended {
    match result {
        // `wait` goes on after an Interrupt; only a termination request ends a loop so.
        WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt => Ended::Terminated,
        WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled => Ended::Stopped,
    }
}

/// Calls `handler` with [`Wake::Notified`] each time `listener` is notified (its pending
/// wake-ups consumed first), and with [`Wake::Interval`] every `interval` when one is given.
/// The first error stops the loop and is returned.
pub fn on_wakeups<E: From<WaitError>>(
    listener: &Listener<ipc::Service>,
    interval: Option<Duration>,
    handler: impl FnMut(Wake) -> Result<Flow, E>,
) -> Result<Ended, E> {
    on_any_wakeup(&[listener], interval, handler)
}

/// [`on_wakeups`] for a stage that listens to several topics: `handler` is called with
/// [`Wake::Notified`] when any of `listeners` is notified, and reads every topic.
pub fn on_any_wakeup<E: From<WaitError>>(
    listeners: &[&Listener<ipc::Service>],
    interval: Option<Duration>,
    mut handler: impl FnMut(Wake) -> Result<Flow, E>,
) -> Result<Ended, E> {
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(WaitError::Create)?;
    let wakeups = listeners
        .iter()
        .map(|l| waitset.attach_notification(*l))
        .collect::<Result<Vec<_>, _>>()
        .map_err(WaitError::Attach)?;
    let tick = interval
        .map(|i| waitset.attach_interval(i))
        .transpose()
        .map_err(WaitError::Attach)?;
    run(&waitset, |id| {
        let wake = if tick.as_ref().is_some_and(|t| id.has_event_from(t)) {
            Wake::Interval
        } else if let Some(i) = wakeups.iter().position(|w| id.has_event_from(w)) {
            // A failed try_wait only means no wake-up could be read; the samples are what
            // counts.
            let _ = listeners[i].try_wait(|_| {});
            Wake::Notified
        } else {
            return Ok(Flow::Continue);
        };
        handler(wake)
    })
}

/// Runs the WaitSet, calling `on_event` for each event, until it says stop, fails (its error
/// is returned), or a termination is requested. A wait interrupted by any other signal
/// (SIGCONT after a pause, SIGSTOP, a debugger or `strace` attaching) is only that: the wait
/// goes on. iceoryx2 reports every EINTR as `Interrupt`, and checks for SIGINT and SIGTERM
/// at the start of each wait, so a real termination is seen on the next turn.
fn run<E: From<WaitError>>(
    waitset: &iceoryx2::waitset::WaitSet<ipc::Service>,
    mut on_event: impl FnMut(iceoryx2::waitset::WaitSetAttachmentId<ipc::Service>) -> Result<Flow, E>,
) -> Result<Ended, E> {
    let mut failure = None;
    let mut callback = |id| match on_event(id) {
        Ok(Flow::Continue) => CallbackProgression::Continue,
        Ok(Flow::Stop) => CallbackProgression::Stop,
        Err(e) => {
            failure = Some(e);
            CallbackProgression::Stop
        }
    };
    let result = loop {
        match waitset.wait_and_process(&mut callback) {
            Ok(WaitSetRunResult::Interrupt) => {
                tracing::debug!("wait interrupted by a signal; waiting on");
            }
            other => break other.map_err(WaitError::Run)?,
        }
    };
    match failure {
        Some(e) => Err(e),
        None => Ok(ended(result)),
    }
}

/// Calls `on_tick` every `interval` (the grabber's and the benchmarks' pacing).
pub fn paced<E: From<WaitError>>(
    interval: Duration,
    mut on_tick: impl FnMut() -> Result<Flow, E>,
) -> Result<Ended, E> {
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(WaitError::Create)?;
    let _tick = waitset
        .attach_interval(interval)
        .map_err(WaitError::Attach)?;
    run(&waitset, |_| on_tick())
}
