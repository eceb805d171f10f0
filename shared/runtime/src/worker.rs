//! The event loops every stage runs: sleep in an iceoryx2 WaitSet until a publisher wakes the
//! stage (or a pacing interval fires), handle it, and repeat until the handler says stop or
//! the process gets SIGINT/SIGTERM. Nothing here polls or sleeps.

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{CallbackProgression, WaitSetBuilder, ipc};
use iceoryx2::waitset::{
    WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError, WaitSetRunResult,
};

use crate::instant_timer::InstantTimer;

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
    #[error("the pacing timer (timerfd) failed: {0}")]
    Timer(std::io::Error),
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
    on_event: impl FnMut(iceoryx2::waitset::WaitSetAttachmentId<ipc::Service>) -> Result<Flow, E>,
) -> Result<Ended, E> {
    let ended = run_until_stopped(waitset, on_event);
    leave_real_time_at_the_end();
    ended
}

/// A service's loop ends with its stream, a termination or an error, and the process then
/// ends: its teardown (shared memory unmapped, buffers freed, its record written, the exit
/// itself) leaves a real-time policy first, so that it takes no core from the pipelines still
/// running, as a process's start waits for its steady loop before taking one
/// ([`crate::sched::at_start`]). For a loop of a service's own (a source's blocking reads).
pub fn leave_real_time_at_the_end() {
    match crate::sched::leave_real_time() {
        Ok(true) => tracing::debug!("the loop ended: SCHED_OTHER from here"),
        Ok(false) => {}
        Err(e) => tracing::debug!(error = %e, "the loop ended: cannot leave the real-time policy"),
    }
}

fn run_until_stopped<E: From<WaitError>>(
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
    paced_on_grid(interval, None, |_| on_tick())
}

/// Calls `on_tick` at each instant of CLOCK_MONOTONIC's grid of `interval`, `phase` after a
/// whole number of intervals (`None`: the grid starts now), with that instant (ns): the time
/// the tick was due, however late the process got to run. Each tick waits for its own
/// instant on an [`InstantTimer`], so the ticks keep to the grid whatever the lateness of a
/// wake-up (iceoryx2's own interval keeps to the time it was attached at, which a busy
/// start-up makes late, and waits in whole milliseconds: its ticks came 0.1 to 1 ms late,
/// later by some 90 us each tick and then back, measured). Ticks
/// missed are not made up: a handler that ran past the next instant waits for the one
/// after, and a wake-up later than a whole interval (the process stopped, or waiting for a
/// core) is handed the newest instant; the caller tells what went by the instants' gap.
pub fn paced_on_grid<E: From<WaitError>>(
    interval: Duration,
    phase: Option<Duration>,
    on_tick: impl FnMut(u64) -> Result<Flow, E>,
) -> Result<Ended, E> {
    let ended = ticks_on_grid(interval, phase, on_tick);
    leave_real_time_at_the_end();
    ended
}

fn ticks_on_grid<E: From<WaitError>>(
    interval: Duration,
    phase: Option<Duration>,
    mut on_tick: impl FnMut(u64) -> Result<Flow, E>,
) -> Result<Ended, E> {
    let period = (interval.as_nanos() as u64).max(1);
    let phase = phase.unwrap_or(Duration::from_nanos(crate::monotonic_ns() % period));
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(WaitError::Create)?;
    let timer = InstantTimer::new().map_err(WaitError::Timer)?;
    let _attached = waitset
        .attach_notification(&timer)
        .map_err(WaitError::Attach)?;
    let latest = |at_ns: u64| at_ns - grid_offset_ns(at_ns, interval, phase).min(at_ns);
    loop {
        let now_ns = crate::monotonic_ns();
        // On the grid by construction.
        let target_ns = now_ns + until_grid(now_ns, interval, phase).as_nanos() as u64;
        timer.fire_at(target_ns).map_err(WaitError::Timer)?;
        // Until the timer has fired: a signal that is not a termination leaves the instant
        // standing.
        while !timer.take_expiry().map_err(WaitError::Timer)? {
            match waitset.wait_and_process_once(|_| CallbackProgression::Stop) {
                Ok(WaitSetRunResult::TerminationRequest) => return Ok(Ended::Terminated),
                Ok(_) => {}
                Err(e) => return Err(WaitError::Run(e).into()),
            }
        }
        // Woken late (stopped, or waiting for a core past more instants): the newest.
        let due_ns = target_ns.max(latest(crate::monotonic_ns()));
        if on_tick(due_ns)? == Flow::Stop {
            return Ok(Ended::Stopped);
        }
    }
}

/// How long from `now_ns` (CLOCK_MONOTONIC) to the next instant `phase` after a whole
/// `interval`, never under 100 us (a nearer instant is let go for the one after).
fn until_grid(now_ns: u64, interval: Duration, phase: Duration) -> Duration {
    let period = (interval.as_nanos() as u64).max(1);
    let into = grid_offset_ns(now_ns, interval, phase);
    let mut wait = (period - into) % period;
    if wait < 100_000 {
        wait += period;
    }
    Duration::from_nanos(wait)
}

/// How far `now_ns` is past the grid's last instant (`phase` after a whole `interval`).
fn grid_offset_ns(now_ns: u64, interval: Duration, phase: Duration) -> u64 {
    let period = (interval.as_nanos() as u64).max(1);
    let phase = phase.as_nanos() as u64 % period;
    (now_ns % period + period - phase) % period
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn the_grid_is_the_phase_after_whole_intervals() {
        let (i, p) = (Duration::from_millis(20), Duration::from_millis(5));
        assert_eq!(grid_offset_ns(1_000 * MS + 5 * MS, i, p), 0);
        assert_eq!(grid_offset_ns(1_000 * MS + 7 * MS, i, p), 2 * MS);
        assert_eq!(grid_offset_ns(1_000 * MS + 4 * MS, i, p), 19 * MS);
        // The wait reaches the next instant...
        for now in [1_000 * MS, 1_000 * MS + 6 * MS, 1_000 * MS + 4 * MS + 123] {
            let wait = until_grid(now, i, p).as_nanos() as u64;
            assert_eq!(grid_offset_ns(now + wait, i, p), 0, "from {now}");
            assert!(wait <= 20 * MS + 100_000, "from {now}: {wait}");
        }
        // ...and lets one go that is nearer than 100 us.
        assert_eq!(
            until_grid(1_000 * MS + 5 * MS - 50_000, i, p).as_nanos() as u64,
            20 * MS + 50_000
        );
        // A phase of a whole interval or more wraps; a zero interval divides by nothing.
        assert_eq!(
            grid_offset_ns(1_000 * MS + 5 * MS, i, Duration::from_millis(25)),
            0
        );
        let _ = until_grid(123, Duration::ZERO, Duration::ZERO);
    }

    #[test]
    fn paced_ticks_fall_on_the_grid() {
        // Two phases of a 20 ms grid: ticks off the grid would fall anywhere in it, and come
        // within 2 ms of both phases' instants by chance once in a hundred runs.
        let interval = Duration::from_millis(20);
        for phase in [Duration::from_micros(3_700), Duration::from_micros(13_100)] {
            let (mut offsets, mut due) = (Vec::new(), Vec::new());
            let ended = paced_on_grid::<WaitError>(interval, Some(phase), |due_ns| {
                offsets.push(grid_offset_ns(crate::monotonic_ns(), interval, phase));
                due.push(due_ns);
                Ok(if offsets.len() == 10 {
                    Flow::Stop
                } else {
                    Flow::Continue
                })
            })
            .unwrap();
            assert_eq!(ended, Ended::Stopped);
            // Each tick is handed its instant: on the grid, one interval after the last.
            for (k, d) in due.iter().enumerate() {
                assert_eq!(grid_offset_ns(*d, interval, phase), 0, "tick {k}");
            }
            for w in due.windows(2) {
                assert!(w[1] > w[0] && (w[1] - w[0]) % (20 * MS) == 0, "{due:?}");
            }
            // Each tick comes a little after its instant; the median, against a loaded machine.
            offsets.sort_unstable();
            assert!(
                offsets[5] < 2 * MS,
                "{phase:?}: the median tick {} us after the grid: {offsets:?}",
                offsets[5] / 1000
            );
        }
    }

    #[test]
    fn a_late_handler_misses_its_next_tick_and_keeps_to_the_grid() {
        let interval = Duration::from_millis(10);
        let mut due = Vec::new();
        paced_on_grid::<WaitError>(interval, None, |due_ns| {
            due.push(due_ns);
            if due.len() == 2 {
                // Past the next instant: that tick is not made up.
                std::thread::sleep(Duration::from_millis(15));
            }
            Ok(if due.len() == 4 {
                Flow::Stop
            } else {
                Flow::Continue
            })
        })
        .unwrap();
        let steps: Vec<u64> = due.windows(2).map(|w| (w[1] - w[0]) / MS).collect();
        assert_eq!(steps, [10, 20, 10], "{due:?}");
    }
}
