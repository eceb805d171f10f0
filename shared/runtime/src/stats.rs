//! What a service reports when it stops: the supervisor reads these to build the run report.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::latency::LatencySummary;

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
}

impl ServiceStats {
    pub fn new(service: &str) -> Self {
        Self {
            service: service.to_owned(),
            ..Self::default()
        }
    }

    /// Notes that the input with `sequence` was processed, counting the skipped ones in between.
    pub fn note_sequence(&mut self, sequence: u64) {
        if let Some(last) = self.last_sequence {
            self.skipped += sequence.saturating_sub(last).saturating_sub(1);
        } else {
            self.first_sequence = Some(sequence);
        }
        self.last_sequence = Some(sequence);
    }

    /// Notes that the stream ended before `end_sequence` (the first sequence that will never
    /// come): frames after the last one processed were skipped. Without this, a last frame
    /// overwritten by the end-of-stream marker would be lost without being counted.
    pub fn note_end(&mut self, end_sequence: u64) {
        if let Some(last) = self.last_sequence {
            self.skipped += end_sequence.saturating_sub(last).saturating_sub(1);
        }
    }

    pub fn write_json(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_gaps_count_as_skipped() {
        let mut s = ServiceStats::new("x");
        for seq in [3, 4, 7, 8, 12] {
            s.note_sequence(seq);
        }
        assert_eq!(s.first_sequence, Some(3));
        assert_eq!(s.last_sequence, Some(12));
        assert_eq!(s.skipped, 2 + 3);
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
        let mut t = ServiceStats::new("y");
        t.note_sequence(99);
        t.note_end(100);
        assert_eq!(t.skipped, 0);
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
