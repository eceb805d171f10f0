//! What a service reports when it stops: the supervisor reads these to build the run report.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use pitchcam_messages::LiveCounters;
pub use pitchcam_messages::live::MAX_SKIPPED_RUNS;
use pitchcam_messages::live::NO_SEQUENCE;

use crate::latency::{LatencyHistogram, LatencySummary};

/// Counters of one service process over its run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ServiceStats {
    /// The binary's name, e.g. `pitchcam-vision`.
    pub service: String,
    /// Messages (frames, features or commands) this service received.
    pub received: u64,
    /// Messages this service published.
    pub published: u64,
    /// Inputs never processed because a newer one had arrived.
    pub skipped: u64,
    /// Which: the first and last sequence of each run of them, the first
    /// [`MAX_SKIPPED_RUNS`] runs (`skipped` counts them all).
    #[serde(default)]
    pub skipped_runs: Vec<[u64; 2]>,
    /// Inputs refused as malformed (wrong frame size, unknown format...).
    pub rejected: u64,
    /// Sequence numbers of the first and last input processed.
    pub first_sequence: Option<u64>,
    pub last_sequence: Option<u64>,
    /// Inputs whose command arrived later than the budget after capture.
    pub over_budget: u64,
    /// Latency percentiles by stage name, e.g. `capture_to_command`.
    pub latency_us: BTreeMap<String, LatencySummary>,
    /// Free-form figures a service adds (final head position, ...).
    pub extra: BTreeMap<String, f64>,
    /// The latency histograms behind `latency_us`, so that the supervisor can merge a
    /// process's incarnations.
    #[serde(default)]
    pub histograms: BTreeMap<String, LatencyHistogram>,
    /// The capture time of the last input processed.
    #[serde(default)]
    pub last_capture_ns: u64,
    /// When the first and last output left (CLOCK_MONOTONIC ns), and the longest time
    /// between two outputs.
    #[serde(default)]
    pub first_output_ns: Option<u64>,
    #[serde(default)]
    pub last_output_ns: Option<u64>,
    #[serde(default)]
    pub longest_gap_ns: u64,
    /// The simulated head's pose (pan, tilt, fov) after the last command (camera).
    #[serde(default)]
    pub pose: Option<[f64; 3]>,
    /// Times the source (a live stream) was opened again after a stall.
    #[serde(default)]
    pub reopens: u32,
    /// The stream's end was seen.
    #[serde(default)]
    pub ended: bool,
    /// What the live board keeps beyond the above: frames dropped at a live source and
    /// missing from its stream, its queue, overflowed buffers, duplicates, refused and
    /// limited commands ([`LiveCounters`] says which process counts which).
    #[serde(default)]
    pub dropped_at_source: u64,
    #[serde(default)]
    pub missing_in_stream: u64,
    #[serde(default)]
    pub source_queue_ns: u64,
    #[serde(default)]
    pub source_queue_max_ns: u64,
    #[serde(default)]
    pub overflowed: u64,
    #[serde(default)]
    pub duplicates: u64,
    #[serde(default)]
    pub refused: u64,
    #[serde(default)]
    pub limited: u64,
    /// The camera's VISCA link: retries, timeouts, error replies, and when the camera last
    /// answered (CLOCK_MONOTONIC ns; 0: no VISCA link). [`LiveCounters`] says more.
    #[serde(default)]
    pub link_retries: u64,
    #[serde(default)]
    pub link_timeouts: u64,
    #[serde(default)]
    pub link_error_replies: u64,
    #[serde(default)]
    pub link_last_reply_ns: u64,
    /// The camera's framing, judged against a simulated cameraman while it films.
    #[serde(default)]
    pub framing: FramingCounts,
}

/// The footprint IoU a framing counts as good at (the framing issue's live target).
pub const GOOD_FRAMING_IOU: f64 = 0.85;

/// A robot's framing, frame by frame, against a cameraman's: how many frames were judged,
/// how many were good ([`GOOD_FRAMING_IOU`] or better), their IoUs and pan errors summed,
/// and the last IoU.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct FramingCounts {
    pub frames: u64,
    pub good: u64,
    pub iou_sum: f64,
    pub abs_pan_error_sum_deg: f64,
    pub last_iou: Option<f64>,
}

impl FramingCounts {
    pub fn add(&mut self, iou: f64, pan_error_deg: f64) {
        self.frames += 1;
        self.good += u64::from(iou >= GOOD_FRAMING_IOU);
        self.iou_sum += iou;
        self.abs_pan_error_sum_deg += pan_error_deg.abs();
        self.last_iou = Some(iou);
    }

    pub fn iou_mean(&self) -> Option<f64> {
        (self.frames > 0).then(|| self.iou_sum / self.frames as f64)
    }

    pub fn good_share(&self) -> Option<f64> {
        (self.frames > 0).then(|| self.good as f64 / self.frames as f64)
    }

    pub fn mean_abs_pan_error_deg(&self) -> Option<f64> {
        (self.frames > 0).then(|| self.abs_pan_error_sum_deg / self.frames as f64)
    }
}

impl ServiceStats {
    pub fn new(service: &str) -> Self {
        Self {
            service: service.to_owned(),
            // Made once: a skip on the frame path allocates nothing.
            skipped_runs: Vec::with_capacity(MAX_SKIPPED_RUNS),
            ..Self::default()
        }
    }

    /// Notes that the input with `sequence` was processed, counting the skipped ones in between.
    pub fn note_sequence(&mut self, sequence: u64) {
        if let Some(last) = self.last_sequence {
            self.note_skipped(last, sequence);
        } else {
            self.first_sequence = Some(sequence);
        }
        self.last_sequence = Some(sequence);
    }

    /// Whether an input of `sequence` comes at or before the last one processed: a
    /// duplicate (a publisher restarted after a kill between its send and its count sends
    /// the same frame again), which a consumer drops and counts, so that no frame gets two
    /// commands.
    pub fn already_seen(&mut self, sequence: u64) -> bool {
        let seen = self.last_sequence.is_some_and(|last| sequence <= last);
        if seen {
            self.duplicates += 1;
            tracing::debug!(sequence, "a sequence already seen: dropped");
        }
        seen
    }

    /// Notes that the stream ended before `end_sequence` (the first sequence that will never
    /// come): frames after the last one processed were skipped. Without this, a last frame
    /// overwritten by the end-of-stream marker would be lost without being counted.
    pub fn note_end(&mut self, end_sequence: u64) {
        if let Some(last) = self.last_sequence {
            self.note_skipped(last, end_sequence);
        }
    }

    /// The inputs strictly between `last` and `next`, skipped: counted, and their run kept
    /// while fewer than [`MAX_SKIPPED_RUNS`] are.
    fn note_skipped(&mut self, last: u64, next: u64) {
        let gap = next.saturating_sub(last).saturating_sub(1);
        if gap == 0 {
            return;
        }
        self.skipped += gap;
        if self.skipped_runs.len() < MAX_SKIPPED_RUNS {
            self.skipped_runs.push([last + 1, next - 1]);
        }
        tracing::debug!(
            first = last + 1,
            last = next - 1,
            "inputs skipped for a newer one"
        );
    }

    /// Notes that an output left at `now_ns`.
    pub fn note_output(&mut self, now_ns: u64) {
        if let Some(last) = self.last_output_ns {
            self.longest_gap_ns = self.longest_gap_ns.max(now_ns.saturating_sub(last));
        } else {
            self.first_output_ns = Some(now_ns);
        }
        self.last_output_ns = Some(now_ns);
    }

    /// The counters as the live board keeps them.
    pub fn live(&self) -> LiveCounters {
        let [pan_deg, tilt_deg, fov_deg] = self.pose.unwrap_or_default();
        LiveCounters {
            received: self.received,
            published: self.published,
            skipped: self.skipped,
            rejected: self.rejected,
            over_budget: self.over_budget,
            first_sequence: self.first_sequence.unwrap_or(NO_SEQUENCE),
            last_sequence: self.last_sequence.unwrap_or(NO_SEQUENCE),
            last_capture_ns: self.last_capture_ns,
            first_output_ns: self.first_output_ns.unwrap_or(0),
            last_output_ns: self.last_output_ns.unwrap_or(0),
            longest_gap_ns: self.longest_gap_ns,
            pan_deg,
            tilt_deg,
            fov_deg,
            has_pose: self.pose.is_some().into(),
            reopens: self.reopens,
            ended: self.ended.into(),
            dropped_at_source: self.dropped_at_source,
            missing_in_stream: self.missing_in_stream,
            source_queue_ns: self.source_queue_ns,
            source_queue_max_ns: self.source_queue_max_ns,
            overflowed: self.overflowed,
            duplicates: self.duplicates,
            refused: self.refused,
            limited: self.limited,
            link_retries: self.link_retries,
            link_timeouts: self.link_timeouts,
            link_error_replies: self.link_error_replies,
            link_last_reply_ns: self.link_last_reply_ns,
            framing_frames: self.framing.frames,
            framing_good: self.framing.good,
            framing_iou_sum: self.framing.iou_sum,
            framing_abs_pan_error_sum_deg: self.framing.abs_pan_error_sum_deg,
            framing_last_iou: self.framing.last_iou.unwrap_or(f64::NAN),
            skipped_runs: std::array::from_fn(|i| {
                self.skipped_runs.get(i).copied().unwrap_or_default()
            }),
            skipped_runs_kept: self.skipped_runs.len().min(MAX_SKIPPED_RUNS) as u32,
        }
    }

    /// Takes the counters from a live board (exact, even for a process that was killed),
    /// keeping this record's latency and extra figures.
    pub fn with_live(mut self, live: &LiveCounters) -> Self {
        self.received = live.received;
        self.published = live.published;
        self.skipped = live.skipped;
        self.skipped_runs.clear();
        self.skipped_runs.extend_from_slice(live.skipped_runs());
        self.rejected = live.rejected;
        self.over_budget = live.over_budget;
        let sequences = live.sequences();
        self.first_sequence = sequences.map(|s| s.0);
        self.last_sequence = sequences.map(|s| s.1);
        self.last_capture_ns = live.last_capture_ns;
        self.first_output_ns = (live.first_output_ns > 0).then_some(live.first_output_ns);
        self.last_output_ns = (live.last_output_ns > 0).then_some(live.last_output_ns);
        self.longest_gap_ns = live.longest_gap_ns;
        self.pose = (live.has_pose == 1).then_some([live.pan_deg, live.tilt_deg, live.fov_deg]);
        self.reopens = live.reopens;
        self.ended = live.ended == 1;
        self.dropped_at_source = live.dropped_at_source;
        self.missing_in_stream = live.missing_in_stream;
        self.source_queue_ns = live.source_queue_ns;
        self.source_queue_max_ns = live.source_queue_max_ns;
        self.overflowed = live.overflowed;
        self.duplicates = live.duplicates;
        self.refused = live.refused;
        self.limited = live.limited;
        self.link_retries = live.link_retries;
        self.link_timeouts = live.link_timeouts;
        self.link_error_replies = live.link_error_replies;
        self.link_last_reply_ns = live.link_last_reply_ns;
        self.framing = FramingCounts {
            frames: live.framing_frames,
            good: live.framing_good,
            iou_sum: live.framing_iou_sum,
            abs_pan_error_sum_deg: live.framing_abs_pan_error_sum_deg,
            last_iou: live
                .framing_last_iou
                .is_finite()
                .then_some(live.framing_last_iou),
        };
        self
    }

    pub fn write_json(&self, path: &Path) -> std::io::Result<()> {
        // Compact: the camera checkpoints its histograms in it once a second.
        let text = serde_json::to_string(self).map_err(std::io::Error::other)?;
        // Write then rename, so that a reader never sees half a file.
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, text)?;
        std::fs::rename(&tmp, path)
    }

    pub fn read_json(path: &Path) -> std::io::Result<Self> {
        let text = std::fs::read_to_string(path)?;
        serde_json::from_str(&text).map_err(std::io::Error::other)
    }
}

/// A consumer's view of what its publisher's side accounted for: the running total of
/// frames the stages upstream let go by without a message (vision's skips, an upstream
/// buffer's overflow), and which upstream processes counted it. A sequence gap beyond what
/// that total grew by was lost in this consumer's own buffer: it overflowed while the
/// consumer was slow or paused.
#[derive(Debug, Clone, Copy, Default)]
pub struct Upstream {
    last: Option<(u64, u64)>,
}

impl Upstream {
    /// The messages before this one that overflowed this consumer's buffer, given the last
    /// sequence it processed, the message's upstream total and the upstream processes that
    /// counted it (`incarnation`: their pids). Across a restart upstream nothing is counted:
    /// what the dead process took is the report's `lost`, told from its sequences.
    pub fn overflowed_before(
        &mut self,
        sequence: u64,
        total: u64,
        incarnation: u64,
        last: Option<u64>,
    ) -> u64 {
        let previous = self.last.replace((incarnation, total));
        let (Some(last), Some((was, previous))) = (last, previous) else {
            return 0;
        };
        if was != incarnation {
            return 0;
        }
        let gap = sequence.saturating_sub(last).saturating_sub(1);
        gap.saturating_sub(total.saturating_sub(previous))
    }

    /// [`Upstream::overflowed_before`] for a features message.
    pub fn overflowed(&mut self, features: &pitchcam_messages::Features, last: Option<u64>) -> u64 {
        self.overflowed_before(
            features.stamp.sequence,
            features.skipped_total,
            u64::from(features.publisher_pid),
            last,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gap_beyond_what_upstream_skipped_is_this_buffers_overflow() {
        let mut u = Upstream::default();
        assert_eq!(u.overflowed_before(0, 0, 7, None), 0);
        // 1..=4 skipped by vision (its total went from 0 to 4): no overflow here.
        assert_eq!(u.overflowed_before(5, 4, 7, Some(0)), 0);
        // 6..=15 missing and vision skipped only 2 of them: 8 overflowed here.
        assert_eq!(u.overflowed_before(16, 6, 7, Some(5)), 8);
        // A restarted vision worker (another pid) counts from 0 again: the frame its
        // predecessor died with is not this buffer's.
        assert_eq!(u.overflowed_before(18, 0, 9, Some(16)), 0);
        assert_eq!(u.overflowed_before(19, 0, 9, Some(18)), 0);
        assert_eq!(u.overflowed_before(22, 1, 9, Some(19)), 1);
    }

    #[test]
    fn a_sequence_already_seen_is_a_duplicate() {
        let mut s = ServiceStats::new("x");
        assert!(!s.already_seen(3));
        s.note_sequence(3);
        assert!(s.already_seen(3));
        assert!(s.already_seen(2));
        assert!(!s.already_seen(4));
        assert_eq!(s.duplicates, 2);
    }

    #[test]
    fn sequence_gaps_count_as_skipped() {
        let mut s = ServiceStats::new("x");
        for seq in [3, 4, 7, 8, 12] {
            s.note_sequence(seq);
        }
        assert_eq!(s.first_sequence, Some(3));
        assert_eq!(s.last_sequence, Some(12));
        assert_eq!(s.skipped, 2 + 3);
        assert_eq!(s.skipped_runs, [[5, 6], [9, 11]]);
    }

    #[test]
    fn the_first_runs_are_kept_and_every_skip_counted() {
        let mut s = ServiceStats::new("x");
        let capacity = s.skipped_runs.capacity();
        for seq in 0..100u64 {
            s.note_sequence(3 * seq);
        }
        assert_eq!(s.skipped, 2 * 99);
        assert_eq!(s.skipped_runs.len(), MAX_SKIPPED_RUNS);
        assert_eq!(s.skipped_runs[0], [1, 2]);
        assert_eq!(s.skipped_runs[MAX_SKIPPED_RUNS - 1], [94, 95]);
        // Kept in the room made at the start: no allocation on a skip.
        assert_eq!(s.skipped_runs.capacity(), capacity);
        // And through the live board, as a killed process leaves them.
        let back = ServiceStats::new("x").with_live(&s.live());
        assert_eq!(back.skipped_runs, s.skipped_runs);
        assert_eq!(back.skipped, s.skipped);
    }

    #[test]
    fn frames_lost_to_the_end_of_stream_count_as_skipped() {
        let mut s = ServiceStats::new("x");
        for seq in 0..=97 {
            s.note_sequence(seq);
        }
        // Frames 98 and 99 were published, then the end of stream (sequence 100) overwrote them.
        s.note_end(100);
        assert_eq!(s.skipped, 2);
        assert_eq!(s.skipped_runs, [[98, 99]]);
        let mut t = ServiceStats::new("y");
        t.note_sequence(99);
        t.note_end(100);
        assert_eq!(t.skipped, 0);
    }

    #[test]
    fn counters_survive_the_live_board_layout() {
        let mut s = ServiceStats::new("pitchcam-camera");
        for seq in [5, 6, 9] {
            s.note_sequence(seq);
        }
        s.received = 3;
        s.over_budget = 1;
        s.note_output(1_000);
        s.note_output(41_000);
        s.note_output(51_000);
        s.pose = Some([1.5, -2.0, 30.0]);
        s.reopens = 2;
        let back = ServiceStats::new("pitchcam-camera").with_live(&s.live());
        assert_eq!(back, s);
        assert_eq!(back.longest_gap_ns, 40_000);
        assert_eq!(
            ServiceStats::new("x").with_live(&ServiceStats::new("x").live()),
            ServiceStats::new("x")
        );
    }

    #[test]
    fn stats_round_trip_through_json() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = ServiceStats::new("pitchcam-camera");
        s.received = 5;
        s.latency_us.insert(
            "capture_to_command".into(),
            LatencySummary {
                count: 5,
                p50: 1.5,
                ..Default::default()
            },
        );
        let path = dir.path().join("camera.json");
        s.write_json(&path).unwrap();
        assert_eq!(ServiceStats::read_json(&path).unwrap(), s);
    }
}
