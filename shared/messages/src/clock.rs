//! The one clock every pitchcam timestamp is taken from: CLOCK_MONOTONIC, which all processes
//! on a machine share, so a latency is one subtraction between two processes' readings; and
//! the wall clock, for what is read by people or by another machine.

use nix::time::{ClockId, clock_gettime};

/// Now, in CLOCK_MONOTONIC nanoseconds.
pub fn monotonic_ns() -> u64 {
    // CLOCK_MONOTONIC cannot fail on Linux for a valid clock id; 0 would only make a latency
    // look huge, never hide one.
    clock_gettime(ClockId::CLOCK_MONOTONIC)
        .map(|t| t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64)
        .unwrap_or(0)
}

/// Now, in CLOCK_REALTIME nanoseconds since the Unix epoch (UTC); 0 before 1970. Never for a
/// latency: it jumps when the time is set.
pub fn realtime_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_never_goes_back() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0);
        assert!(b >= a);
    }
}
