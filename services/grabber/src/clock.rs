//! The source's own clock. A live frame's capture time is its presentation time (PTS) mapped
//! to CLOCK_MONOTONIC, not the moment the grabber happened to read it: a frame that waited in
//! FFmpeg's or the kernel's buffers then shows that wait as latency instead of hiding it
//! before the first stamp.
//!
//! The mapping is an offset, `monotonic = pts + offset`, anchored at the first frame. Since a
//! frame can never be read before it arrived, the offset is the smallest `read - pts` seen:
//! a frame read sooner than the mapping says lowers it. That smallest value is kept over a
//! sliding window (two windows of [`WINDOW_NS`]), so that the offset also follows the small
//! drift between the sender's clock and ours instead of letting it pile up as false
//! latency over a match. A PTS that jumps back, or forward by more than
//! [`DISCONTINUITY_NS`] beyond the time that passed, is a discontinuity (a new stream, an
//! encoder restart, a wrap): the mapping is anchored again there, and counted.

/// Length of one window of the offset's sliding minimum.
pub const WINDOW_NS: u64 = 10_000_000_000;

/// A PTS step that differs from the time between the reads by more than this is a
/// discontinuity.
pub const DISCONTINUITY_NS: i128 = 1_000_000_000;

/// One frame's times on the monotonic clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamp {
    /// When the frame was captured: its PTS, mapped.
    pub capture_ns: u64,
    /// How long it waited between its capture and the grabber's read.
    pub queued_ns: u64,
}

/// Maps presentation times to CLOCK_MONOTONIC.
#[derive(Debug, Clone, Default)]
pub struct StreamClock {
    /// `read - pts` of the window before the current one, and of the current one.
    previous_min: Option<i128>,
    current_min: Option<i128>,
    window_start_ns: u64,
    last: Option<(i128, u64)>,
    /// How many times the mapping was anchored again after a discontinuity.
    pub reanchors: u64,
}

impl StreamClock {
    /// Forgets the mapping: the next frame anchors it (a reopened stream has a new PTS line).
    pub fn reset(&mut self) {
        *self = Self {
            reanchors: self.reanchors,
            ..Self::default()
        };
    }

    /// Whether a frame has anchored the mapping.
    pub fn is_anchored(&self) -> bool {
        self.last.is_some()
    }

    /// The capture time of a frame with presentation time `pts_ns`, read at `read_ns`.
    pub fn stamp(&mut self, pts_ns: i64, read_ns: u64) -> Stamp {
        let pts = i128::from(pts_ns);
        let read = i128::from(read_ns);
        if let Some((last_pts, last_read)) = self.last {
            let pts_step = pts - last_pts;
            let read_step = read - i128::from(last_read);
            if pts_step < 0 || pts_step - read_step > DISCONTINUITY_NS {
                tracing::debug!(
                    pts_step_ns = pts_step as i64,
                    read_step_ns = read_step as i64,
                    "presentation time discontinuity: the clock is anchored again"
                );
                self.reanchors += 1;
                self.previous_min = None;
                self.current_min = None;
            }
        }
        if self.current_min.is_none() && self.previous_min.is_none() {
            self.window_start_ns = read_ns;
        } else if read_ns.saturating_sub(self.window_start_ns) >= WINDOW_NS {
            self.previous_min = self.current_min;
            self.current_min = None;
            self.window_start_ns = read_ns;
        }
        let offset = read - pts;
        self.current_min = Some(self.current_min.map_or(offset, |m| m.min(offset)));
        self.last = Some((pts, read_ns));
        let offset = match (self.previous_min, self.current_min) {
            (Some(p), Some(c)) => p.min(c),
            (p, c) => p.or(c).unwrap_or(offset),
        };
        let capture = (pts + offset).clamp(0, read);
        Stamp {
            capture_ns: capture as u64,
            queued_ns: (read - capture) as u64,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const FRAME: u64 = 20 * MS;

    #[test]
    fn a_frame_read_on_time_has_waited_nothing() {
        let mut clock = StreamClock::default();
        for i in 0..100u64 {
            let s = clock.stamp((i * FRAME) as i64, 5_000 * MS + i * FRAME);
            assert_eq!(s.queued_ns, 0, "frame {i}");
            assert_eq!(s.capture_ns, 5_000 * MS + i * FRAME);
        }
    }

    /// A grabber that falls behind reads frames late: each one's wait is measured from the
    /// stream's clock, as the latency it is.
    #[test]
    fn frames_read_late_show_their_wait() {
        let mut clock = StreamClock::default();
        for i in 0..50u64 {
            clock.stamp((i * FRAME) as i64, 1_000 * MS + i * FRAME);
        }
        // Stopped for a second: the next frames come out of the buffer at once.
        let resumed = 1_000 * MS + 50 * FRAME + 1_000 * MS;
        for k in 0..5u64 {
            let i = 50 + k;
            let s = clock.stamp((i * FRAME) as i64, resumed + k * MS);
            assert_eq!(s.capture_ns, 1_000 * MS + i * FRAME);
            assert_eq!(s.queued_ns, resumed + k * MS - s.capture_ns);
            assert!(s.queued_ns > 900 * MS);
        }
    }

    /// The first frame anchors the mapping even when it was read late (while FFmpeg probed
    /// the stream): the first frame read on time brings the offset down to the truth.
    #[test]
    fn a_late_anchor_is_corrected_by_the_first_frame_read_on_time() {
        let mut clock = StreamClock::default();
        let late = clock.stamp(0, 300 * MS);
        assert_eq!(late.queued_ns, 0);
        let s = clock.stamp(FRAME as i64, 300 * MS + MS);
        assert_eq!(s.queued_ns, 0);
        // Caught up: later frames are measured against the true offset.
        let s = clock.stamp(10 * FRAME as i64, 300 * MS + MS + 9 * FRAME + 7 * MS);
        assert_eq!(s.queued_ns, 7 * MS);
    }

    #[test]
    fn a_jump_in_presentation_time_anchors_the_clock_again() {
        let mut clock = StreamClock::default();
        for i in 0..10u64 {
            clock.stamp((i * FRAME) as i64, i * FRAME);
        }
        // The encoder restarted: its PTS starts again near zero.
        let s = clock.stamp(0, 10 * FRAME);
        assert_eq!((s.capture_ns, s.queued_ns), (10 * FRAME, 0));
        assert_eq!(clock.reanchors, 1);
        // A jump forward by an hour.
        let s = clock.stamp(3_600_000 * MS as i64, 11 * FRAME);
        assert_eq!((s.capture_ns, s.queued_ns), (11 * FRAME, 0));
        assert_eq!(clock.reanchors, 2);
        // An ordinary step is not a discontinuity.
        clock.stamp((3_600_000 * MS + FRAME) as i64, 12 * FRAME);
        assert_eq!(clock.reanchors, 2);
    }

    /// A sender whose clock runs 100 ppm slow: without the sliding window the offset would
    /// stay at the first frame's and the drift would grow into false latency (0.36 s an
    /// hour); with it, the wait stays within the drift of two windows.
    #[test]
    fn the_offset_follows_clock_drift() {
        let mut clock = StreamClock::default();
        let mut worst = 0;
        for i in 0..(3_600 * 50u64) {
            let pts = i * FRAME;
            let read = pts + pts / 10_000;
            let s = clock.stamp(pts as i64, read);
            if i > 50 * 60 {
                worst = worst.max(s.queued_ns);
            }
        }
        let bound = 2 * WINDOW_NS / 10_000 + MS;
        assert!(worst <= bound, "worst wait {worst} ns > {bound} ns");
        assert!(worst > 0);
    }

    #[test]
    fn reset_forgets_the_mapping_and_keeps_the_count() {
        let mut clock = StreamClock::default();
        clock.stamp(0, 0);
        clock.stamp(-5, 10);
        assert_eq!(clock.reanchors, 1);
        clock.reset();
        assert!(!clock.is_anchored());
        let s = clock.stamp(1_000_000 * MS as i64, 50 * MS);
        assert_eq!((s.capture_ns, s.queued_ns), (50 * MS, 0));
        assert_eq!(clock.reanchors, 1);
    }
}
