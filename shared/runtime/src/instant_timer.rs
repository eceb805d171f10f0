//! A timer that fires at an absolute CLOCK_MONOTONIC instant, to the microsecond, and that a
//! WaitSet waits on like a listener: a Linux timerfd set with `TFD_TIMER_ABSTIME`.
//!
//! iceoryx2's own intervals and deadlines wait in `epoll_wait`, whose timeout is whole
//! milliseconds (iceoryx2 rounds it up): a tick comes 0 to 1 ms after it was due. A timerfd
//! wakes the WaitSet when the kernel's high-resolution timer expires.

use std::os::fd::{AsFd, AsRawFd};

use iceoryx2_bb_posix::file_descriptor::{FileDescriptor, FileDescriptorBased};
use iceoryx2_bb_posix::file_descriptor_set::SynchronousMultiplexing;
use nix::sys::time::TimeSpec;
use nix::sys::timerfd::{ClockId, Expiration, TimerFd, TimerFlags, TimerSetTimeFlags};

/// A one-shot timer at an absolute CLOCK_MONOTONIC instant (see the module).
pub struct InstantTimer {
    timer: TimerFd,
    /// The timer's descriptor as iceoryx2 sees it (not owned: `timer` closes it).
    fd: FileDescriptor,
}

impl std::fmt::Debug for InstantTimer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InstantTimer")
            .field("fd", &self.timer.as_fd().as_raw_fd())
            .finish()
    }
}

impl InstantTimer {
    /// A timer not yet set (non-blocking, closed on exec).
    pub fn new() -> std::io::Result<Self> {
        let timer = TimerFd::new(
            ClockId::CLOCK_MONOTONIC,
            TimerFlags::TFD_NONBLOCK | TimerFlags::TFD_CLOEXEC,
        )?;
        let fd = FileDescriptor::non_owning_new(timer.as_fd().as_raw_fd()).ok_or_else(|| {
            std::io::Error::other("the timerfd's descriptor is not a valid file descriptor")
        })?;
        Ok(Self { timer, fd })
    }

    /// Fires once at `at_ns` (CLOCK_MONOTONIC): at once if that has passed. An expiry not yet
    /// taken is cleared first, so the WaitSet wakes for this instant only.
    pub fn fire_at(&self, at_ns: u64) -> std::io::Result<()> {
        self.take_expiry()?;
        // The timer's zero means "disarmed": an instant of 0 is the earliest that is not.
        let at = TimeSpec::from_duration(std::time::Duration::from_nanos(at_ns.max(1)));
        self.timer
            .set(
                Expiration::OneShot(at),
                TimerSetTimeFlags::TFD_TIMER_ABSTIME,
            )
            .map_err(std::io::Error::from)
    }

    /// Takes the expiry the timer holds, if any: true if it had fired.
    pub fn take_expiry(&self) -> std::io::Result<bool> {
        let mut count = [0u8; 8];
        match nix::unistd::read(self.timer.as_fd().as_raw_fd(), &mut count) {
            Ok(_) => Ok(true),
            Err(nix::errno::Errno::EAGAIN) => Ok(false),
            Err(e) => Err(e.into()),
        }
    }
}

impl FileDescriptorBased for InstantTimer {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.fd
    }
}

impl SynchronousMultiplexing for InstantTimer {}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::{CallbackProgression, WaitSetBuilder, ipc};

    #[test]
    fn a_waitset_wakes_at_the_instant_not_before() {
        let timer = InstantTimer::new().unwrap();
        let waitset = WaitSetBuilder::new().create::<ipc::Service>().unwrap();
        let _guard = waitset.attach_notification(&timer).unwrap();
        for ahead_us in [300u64, 2_500, 7_700] {
            let at = crate::monotonic_ns() + ahead_us * 1_000;
            timer.fire_at(at).unwrap();
            waitset
                .wait_and_process_once(|_| CallbackProgression::Stop)
                .unwrap();
            let woke = crate::monotonic_ns();
            assert!(woke >= at, "{ahead_us} us: woke {} ns early", at - woke);
            assert!(timer.take_expiry().unwrap(), "{ahead_us} us: no expiry");
            // Woken by the timer, not by a spurious event: nothing more is held.
            assert!(!timer.take_expiry().unwrap());
        }
    }

    #[test]
    fn an_instant_past_fires_at_once_and_a_new_one_replaces_an_expiry_not_taken() {
        let timer = InstantTimer::new().unwrap();
        timer.fire_at(1).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(1));
        // Set again before its expiry was taken: the old expiry is cleared.
        timer
            .fire_at(crate::monotonic_ns() + 3_600_000_000_000)
            .unwrap();
        assert!(!timer.take_expiry().unwrap());
        timer.fire_at(crate::monotonic_ns()).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(1));
        assert!(timer.take_expiry().unwrap());
    }
}
