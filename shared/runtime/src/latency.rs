//! Latency statistics: an HDR histogram of nanosecond samples, summarised in microseconds.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Highest latency recorded exactly; a larger one is clamped to it (and shows as the max).
const HIGHEST_NS: u64 = 60_000_000_000;

/// A histogram of latencies, recorded in nanoseconds with three significant figures.
#[derive(Debug, Clone, PartialEq)]
pub struct LatencyHistogram {
    histogram: Histogram<u64>,
}

/// Percentiles of a latency histogram, in microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    pub count: u64,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

/// A histogram travels (in a service's stats file) as its recorded values and their counts,
/// so that the supervisor can merge the histograms of a process's incarnations.
impl Serialize for LatencyHistogram {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let pairs: Vec<[u64; 2]> = self
            .histogram
            .iter_recorded()
            .map(|v| [v.value_iterated_to(), v.count_at_value()])
            .collect();
        pairs.serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for LatencyHistogram {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let pairs = Vec::<[u64; 2]>::deserialize(deserializer)?;
        let mut h = Self::new();
        for [value, count] in pairs {
            h.histogram
                .record_n(value.clamp(1, HIGHEST_NS), count)
                .map_err(|e| serde::de::Error::custom(format!("latency {value} ns: {e}")))?;
        }
        Ok(h)
    }
}

impl LatencyHistogram {
    pub fn new() -> Self {
        // The bounds are constants within hdrhistogram's limits, so creation cannot fail.
        #[allow(clippy::expect_used)]
        let histogram =
            Histogram::new_with_bounds(1, HIGHEST_NS, 3).expect("valid histogram bounds");
        Self { histogram }
    }

    /// Records one latency in nanoseconds.
    pub fn record_ns(&mut self, latency_ns: u64) {
        self.histogram.saturating_record(latency_ns.max(1));
    }

    /// Records the latency from `from_ns` to `to_ns` (0 if the clock readings are reversed).
    pub fn record_between(&mut self, from_ns: u64, to_ns: u64) {
        self.record_ns(to_ns.saturating_sub(from_ns));
    }

    pub fn len(&self) -> u64 {
        self.histogram.len()
    }

    pub fn is_empty(&self) -> bool {
        self.histogram.is_empty()
    }

    /// Adds another histogram's samples to this one.
    pub fn merge(&mut self, other: &LatencyHistogram) {
        // Both come from `new`, with the same bounds, so adding cannot fail.
        let _ = self.histogram.add(&other.histogram);
    }

    /// How many samples are at most `ns` (to hdrhistogram's precision, 3 significant
    /// digits): a cumulative bucket count.
    pub fn count_at_most(&self, ns: u64) -> u64 {
        if self.histogram.is_empty() {
            return 0;
        }
        self.histogram.count_between(0, ns.min(HIGHEST_NS))
    }

    /// The sum of the samples, nanoseconds (each counted at its bucket's middle).
    pub fn sum_ns(&self) -> f64 {
        self.histogram.mean() * self.histogram.len() as f64
    }

    /// The summary in milliseconds (two decimals) instead of microseconds.
    pub fn summary_ms(&self) -> LatencySummary {
        let s = self.summary();
        let ms = |us: f64| (us / 10.0).round() / 100.0;
        LatencySummary {
            count: s.count,
            p50: ms(s.p50),
            p90: ms(s.p90),
            p99: ms(s.p99),
            p999: ms(s.p999),
            max: ms(s.max),
        }
    }

    pub fn summary(&self) -> LatencySummary {
        let us = |ns: u64| (ns as f64 / 100.0).round() / 10.0;
        if self.histogram.is_empty() {
            return LatencySummary::default();
        }
        LatencySummary {
            count: self.histogram.len(),
            p50: us(self.histogram.value_at_quantile(0.50)),
            p90: us(self.histogram.value_at_quantile(0.90)),
            p99: us(self.histogram.value_at_quantile(0.99)),
            p999: us(self.histogram.value_at_quantile(0.999)),
            max: us(self.histogram.max()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_uniform_ramp_fall_where_expected() {
        let mut h = LatencyHistogram::new();
        for us in 1..=1000u64 {
            h.record_ns(us * 1000);
        }
        let s = h.summary();
        assert_eq!(s.count, 1000);
        // Three significant figures: within 0.1 % of the exact value.
        let close = |got: f64, want: f64| (got - want).abs() <= want * 0.001 + 0.1;
        assert!(close(s.p50, 500.0), "{s:?}");
        assert!(close(s.p90, 900.0), "{s:?}");
        assert!(close(s.p99, 990.0), "{s:?}");
        assert!(close(s.p999, 999.0), "{s:?}");
        assert!(close(s.max, 1000.0), "{s:?}");
    }

    #[test]
    fn a_single_outlier_shows_in_the_max_but_not_the_median() {
        let mut h = LatencyHistogram::new();
        for _ in 0..999 {
            h.record_ns(50_000);
        }
        h.record_ns(9_000_000);
        let s = h.summary();
        assert!((s.p50 - 50.0).abs() < 0.1, "{s:?}");
        assert!((s.max - 9000.0).abs() < 9.0, "{s:?}");
    }

    #[test]
    fn empty_histogram_summarises_to_zeros_and_reversed_clocks_record_zero() {
        let mut h = LatencyHistogram::new();
        assert_eq!(h.summary(), LatencySummary::default());
        h.record_between(10, 5);
        assert_eq!(h.len(), 1);
        assert!(h.summary().max < 0.01);
    }

    #[test]
    fn a_histogram_survives_json_exactly() {
        let mut h = LatencyHistogram::new();
        for us in [3u64, 40, 40, 900, 12_000, 70_000_000] {
            h.record_ns(us * 1000);
        }
        let text = serde_json::to_string(&h).unwrap();
        let back: LatencyHistogram = serde_json::from_str(&text).unwrap();
        assert_eq!(back.summary(), h.summary());
        assert_eq!(back.len(), 6);
    }

    #[test]
    fn bucket_counts_are_cumulative() {
        let mut h = LatencyHistogram::new();
        for us in [100, 200, 300, 5_000, 20_000] {
            h.record_ns(us * 1000);
        }
        assert_eq!(h.count_at_most(50_000), 0);
        assert_eq!(h.count_at_most(250_000), 2);
        assert_eq!(h.count_at_most(10_000_000), 4);
        assert_eq!(h.count_at_most(u64::MAX), 5);
        let sum_us = h.sum_ns() / 1000.0;
        assert!((sum_us - 25_600.0).abs() < 30.0, "{sum_us}");
    }

    #[test]
    fn merged_histograms_count_both() {
        let mut a = LatencyHistogram::new();
        let mut b = LatencyHistogram::new();
        a.record_ns(1_000);
        b.record_ns(3_000_000);
        a.merge(&b);
        assert_eq!(a.len(), 2);
        assert!((a.summary().max - 3000.0).abs() < 3.0);
    }
}
