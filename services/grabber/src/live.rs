//! Reading a live source at its own pace: which decoded frames to publish and which to drop.
//! The grabber reads as fast as the source delivers (the read blocks); when it has fallen
//! behind, a frame whose successor is already due is dropped undecoded to colour (counted),
//! so that the grabber drains to the newest frame instead of letting a backlog grow. The
//! decisions are made here on presentation and read times alone, so they are tested without
//! a stream.

use crate::clock::{Stamp, StreamClock};

/// What to do with a frame the source delivered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Publish it.
    Publish(Stamp),
    /// Drop it: a newer frame is already waiting.
    Drop(Stamp),
}

/// The most stream time the grabber drops frames for to catch up after opening: a source
/// still ahead after that is not live, and its frames are all published.
const MAX_CATCH_UP_NS: i64 = 2_000_000_000;

/// The longest run of frames dropped in a row before one is published anyway: a source that
/// delivers faster than the grabber decodes still gets frames through, one a second.
fn longest_drain(interval_ns: u64) -> u32 {
    (1_000_000_000 / interval_ns.max(1)).clamp(1, 1000) as u32
}

/// The pacing state of one open live source.
#[derive(Debug, Clone)]
pub struct LiveReader {
    clock: StreamClock,
    /// The stream's frame interval, learnt from its presentation times.
    interval_ns: u64,
    /// Still reading what queued while the stream was being opened, since this
    /// presentation time.
    catching_up: bool,
    catch_up_from_pts: i64,
    drops_in_a_row: u32,
    /// Presentation-time steps learnt from.
    steps: u64,
    last: Option<(i64, Stamp, u64)>,
    /// Frames decoded and dropped to catch up with the source.
    pub dropped: u64,
    /// Frames the stream's presentation times skip: lost before the grabber (the network,
    /// the kernel's socket buffer).
    pub missing: u64,
}

impl LiveReader {
    /// A reader for a stream announced at `nominal_interval_ns` (corrected from the stream's
    /// own times as soon as two frames have come).
    pub fn new(nominal_interval_ns: u64) -> Self {
        Self {
            clock: StreamClock::default(),
            interval_ns: nominal_interval_ns.max(1),
            catching_up: true,
            catch_up_from_pts: 0,
            drops_in_a_row: 0,
            steps: 0,
            last: None,
            dropped: 0,
            missing: 0,
        }
    }

    /// Starts over on a reopened stream: a new presentation-time line, a new backlog.
    pub fn reopened(&mut self) {
        self.clock.reset();
        self.catching_up = true;
        self.last = None;
        self.drops_in_a_row = 0;
    }

    /// The stream's frame interval as its presentation times tell it.
    pub fn interval_ns(&self) -> u64 {
        self.interval_ns
    }

    /// How many times the clock was anchored again after a discontinuity.
    pub fn reanchors(&self) -> u64 {
        self.clock.reanchors
    }

    /// Judges a frame with presentation time `pts_ns` (from the stream), read at `read_ns`
    /// (CLOCK_MONOTONIC).
    pub fn judge(&mut self, pts_ns: i64, read_ns: u64) -> Verdict {
        let reanchors = self.clock.reanchors;
        let stamp = self.clock.stamp(pts_ns, read_ns);
        let discontinuity = self.clock.reanchors != reanchors;
        let previous = self.last.replace((pts_ns, stamp, read_ns));
        let Some((last_pts, _, last_read)) = previous.filter(|_| !discontinuity) else {
            // The first frame of a stream, or of a new presentation-time line: whether it
            // queued cannot be told yet, so it is dropped (one frame) rather than published
            // with a capture time that may hide its wait.
            self.catching_up = true;
            self.catch_up_from_pts = pts_ns;
            return self.dropped_or(stamp, true);
        };
        let pts_step = pts_ns.saturating_sub(last_pts).max(0) as u64;
        self.learn_interval(pts_step);
        if pts_step > self.interval_ns + self.interval_ns / 2 {
            self.missing += (pts_step + self.interval_ns / 2) / self.interval_ns - 1;
        }
        let read_step = read_ns.saturating_sub(last_read);
        if self.catching_up {
            // While queued frames come out, each is read sooner after the one before than
            // the stream made them; at the live edge the reads keep the stream's pace.
            let behind = read_step + pts_step / 4 < pts_step;
            if behind && pts_ns.saturating_sub(self.catch_up_from_pts) < MAX_CATCH_UP_NS {
                return self.dropped_or(stamp, true);
            }
            if behind {
                tracing::warn!(
                    "the source delivers faster than real time: it is not live (a file, or a GStreamer pipeline without a live element?); pace = \"timer\" plays it at its frame rate"
                );
            }
            self.catching_up = false;
            tracing::debug!(
                dropped = self.dropped,
                interval_us = self.interval_ns / 1000,
                "caught up with the live source"
            );
        }
        // Behind by more than one frame and a half: the next frame is already waiting.
        let behind = stamp.queued_ns > self.interval_ns + self.interval_ns / 2;
        self.dropped_or(stamp, behind)
    }

    fn dropped_or(&mut self, stamp: Stamp, drop: bool) -> Verdict {
        if drop && self.drops_in_a_row < longest_drain(self.interval_ns) {
            self.drops_in_a_row += 1;
            self.dropped += 1;
            Verdict::Drop(stamp)
        } else {
            if drop {
                tracing::warn!(
                    interval_us = self.interval_ns / 1000,
                    "the grabber cannot keep up with the source even dropping frames: one is published late"
                );
            }
            self.drops_in_a_row = 0;
            Verdict::Publish(stamp)
        }
    }

    /// The interval is the stream's first presentation-time step, then follows the steps
    /// near it (a gap of lost frames is not a step). The announced rate may be wrong by any
    /// factor: a stream reporting none, or `--fps` given wrongly.
    fn learn_interval(&mut self, step_ns: u64) {
        if step_ns == 0 {
            return;
        }
        if self.steps == 0 {
            self.interval_ns = step_ns;
        } else if step_ns * 2 > self.interval_ns && step_ns < self.interval_ns * 2 {
            self.interval_ns = (self.interval_ns * 7 + step_ns) / 8;
        }
        self.steps += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn publish(v: Verdict) -> Option<Stamp> {
        match v {
            Verdict::Publish(s) => Some(s),
            Verdict::Drop(_) => None,
        }
    }

    /// A 50 fps stream read on time: after the first frame, nothing is dropped, and each
    /// frame's wait is what it waited.
    #[test]
    fn a_stream_read_on_time_loses_nothing() {
        let mut r = LiveReader::new(40 * MS);
        let mut published = 0;
        for i in 0..500u64 {
            let read = 1_000 * MS + i * 20 * MS + (i % 3) * MS;
            if let Some(s) = publish(r.judge((i * 20 * MS) as i64, read)) {
                published += 1;
                assert!(s.queued_ns <= 2 * MS, "frame {i}: {s:?}");
            }
        }
        assert!(published >= 498, "{published}");
        assert_eq!(r.missing, 0);
        let interval = r.interval_ns();
        assert!((19 * MS..=21 * MS).contains(&interval), "{interval}");
    }

    /// The frames that queued while the stream was opened come out at once: they are
    /// dropped, and the first frame at the live edge is published.
    #[test]
    fn the_backlog_left_by_opening_is_dropped() {
        let mut r = LiveReader::new(20 * MS);
        // 25 frames queued over half a second, read 2 ms apart, then the live edge.
        let mut verdicts = Vec::new();
        for i in 0..25u64 {
            verdicts.push(r.judge((i * 20 * MS) as i64, 600 * MS + i * 2 * MS));
        }
        for i in 25..40u64 {
            verdicts.push(r.judge(
                (i * 20 * MS) as i64,
                600 * MS + 48 * MS + (i - 24) * 20 * MS,
            ));
        }
        let first_published = verdicts.iter().position(|v| publish(*v).is_some()).unwrap();
        assert!((24..=26).contains(&first_published), "{verdicts:?}");
        assert!(
            verdicts[first_published..]
                .iter()
                .all(|v| publish(*v).is_some())
        );
        assert!(r.dropped >= 24);
    }

    /// A grabber stopped for a second: the frames buffered meanwhile are dropped until one
    /// is within a frame and a half of its capture, a few frames later.
    #[test]
    fn a_stalled_grabber_drains_to_the_newest_frame() {
        let mut r = LiveReader::new(20 * MS);
        for i in 0..100u64 {
            r.judge((i * 20 * MS) as i64, i * 20 * MS);
        }
        let dropped_before = r.dropped;
        // Stopped for 1 s; 50 frames wait and come out 1 ms apart.
        let resumed = 99 * 20 * MS + 1_000 * MS;
        let mut back = None;
        for k in 0..60u64 {
            let i = 100 + k;
            if let Some(s) = publish(r.judge((i * 20 * MS) as i64, resumed + k * MS)) {
                back = Some((k, s));
                break;
            }
        }
        let (k, s) = back.expect("never caught up");
        assert!(s.queued_ns <= 30 * MS, "{s:?}");
        assert!((45..=55).contains(&k), "caught up after {k} frames");
        assert_eq!(r.dropped - dropped_before, k);
    }

    #[test]
    fn frames_missing_from_the_stream_are_counted_apart() {
        let mut r = LiveReader::new(20 * MS);
        let times = (0..10u64).chain(15..20).chain(22..30);
        for i in times {
            r.judge((i * 20 * MS) as i64, i * 20 * MS);
        }
        // Frames 10 to 14, 20 and 21.
        assert_eq!(r.missing, 5 + 2, "interval {}", r.interval_ns());
        // Only the first frame, whose wait cannot be told.
        assert_eq!(r.dropped, 1);
    }

    /// A rate given wrongly (25 fps for a 50 fps stream) is corrected by the stream's times.
    #[test]
    fn a_wrong_nominal_rate_is_corrected() {
        let mut r = LiveReader::new(40 * MS);
        for i in 0..100u64 {
            r.judge((i * 20 * MS) as i64, i * 20 * MS);
        }
        let interval = r.interval_ns();
        assert!((19 * MS..=21 * MS).contains(&interval), "{interval}");
        assert_eq!(r.missing, 0);
    }

    /// A source that is not live (a file read through GStreamer) gives every frame at once:
    /// after two seconds of its time, the reader stops dropping and publishes them all.
    #[test]
    fn a_source_that_is_not_live_is_not_drained_for_ever() {
        let mut r = LiveReader::new(40 * MS);
        let published = (0..500u64)
            .filter(|i| publish(r.judge((i * 40 * MS) as i64, i * MS)).is_some())
            .count();
        assert!((440..=451).contains(&published), "{published}");
    }

    /// A source faster than the grabber: never a run of drops longer than a second's worth.
    #[test]
    fn a_source_faster_than_the_grabber_still_gets_frames_through() {
        let mut r = LiveReader::new(20 * MS);
        let mut published = 0;
        for i in 0..500u64 {
            // Each read takes 30 ms: the grabber falls ever further behind.
            if publish(r.judge((i * 20 * MS) as i64, i * 30 * MS)).is_some() {
                published += 1;
            }
        }
        assert!(published >= 5, "{published}");
    }
}
