//! Prometheus metrics of a running pipeline: `pitchcam run --metrics ADDR` serves
//! `/metrics` in the OpenMetrics text format (prometheus-client's encoder).
//!
//! Every scrape is the run's report as it stands (the supervisor builds it from the live
//! boards, exact even for a killed process, and the camera's latest histograms), so the
//! figures scraped are the report's: counters for what only grows (frames published,
//! processed, skipped, rejected per stage; late commands; restarts), gauges for what may
//! still change (frames not yet processed, lost or still in flight; the head's pose), and a
//! latency histogram per stage with buckets placed around the budget.

use std::sync::Mutex;
use std::time::Duration;

use crossbeam::channel::{Sender, bounded};
use prometheus_client::encoding::{EncodeLabelSet, EncodeMetric, MetricEncoder, NoLabelSet};
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::{MetricType, TypedMetric};
use prometheus_client::registry::Registry;

use crate::report::Report;

/// The latency buckets' upper bounds, as fractions of the budget: dense around it, so that
/// the share within budget and how far over it a frame went both read off the histogram.
pub const BUCKETS_OF_BUDGET: [f64; 12] = [
    0.1, 0.25, 0.5, 0.75, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0, 3.0, 5.0,
];

#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct StageLabel {
    stage: String,
}

#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct ProcessLabel {
    process: String,
}

#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct AxisLabel {
    axis: String,
}

/// Sum, count, and each bucket's upper bound and count (not cumulative).
type Counted = (f64, u64, Vec<(f64, u64)>);

/// A histogram whose buckets are already counted (from an HDR histogram): sum, count and
/// the count of each bucket, not cumulative, the last one `+Inf`.
#[derive(Debug, Default)]
struct CountedHistogram {
    inner: Mutex<Counted>,
}

impl TypedMetric for CountedHistogram {
    const TYPE: MetricType = MetricType::Histogram;
}

impl EncodeMetric for CountedHistogram {
    fn encode(&self, mut encoder: MetricEncoder) -> Result<(), std::fmt::Error> {
        let inner = self.inner.lock().map_err(|_| std::fmt::Error)?;
        encoder.encode_histogram::<NoLabelSet>(inner.0, inner.1, &inner.2, None)
    }

    fn metric_type(&self) -> MetricType {
        MetricType::Histogram
    }
}

/// The metrics page of a report.
pub fn render(report: &Report) -> Result<String, std::fmt::Error> {
    let mut registry = Registry::with_prefix("pitchcam");
    let f = &report.frames;
    let counter = |v: u64| {
        let c: Counter = Counter::default();
        c.inc_by(v);
        c
    };
    registry.register(
        "frames_published",
        "Frames the grabber published",
        counter(f.published),
    );
    registry.register(
        "commands_received",
        "Commands the camera process received",
        counter(f.commands_received),
    );
    registry.register(
        "late_commands",
        "Commands that reached the camera later than the budget after capture",
        counter(f.late_commands),
    );
    let over: Gauge = Gauge::default();
    over.set(f.over_budget as i64);
    registry.register(
        "frames_over_budget",
        "Frames over budget: late commands, and frames without a command (lost, skipped, or still in flight)",
        over,
    );
    let unaccounted: Gauge = Gauge::default();
    unaccounted.set(f.unaccounted);
    registry.register(
        "frames_unaccounted",
        "published - (commanded + skipped + rejected + lost): anything but 0 at the end is a bug",
        unaccounted,
    );

    registry.register(
        "frames_dropped_at_source",
        "Frames a live source delivered that the grabber dropped to catch up with it (never published)",
        counter(f.dropped_at_source),
    );
    registry.register(
        "frames_missing_in_stream",
        "Frames a live stream's presentation times skip: lost before the grabber (network, socket buffer)",
        counter(f.missing_in_stream),
    );
    let queue: Gauge<f64, std::sync::atomic::AtomicU64> = Gauge::default();
    queue.set(report.source_queue_secs);
    registry.register(
        "source_queue_seconds",
        "How long the last frame of a live source waited in the source's queue before the grabber read it",
        queue,
    );

    if let Some(link) = &report.visca_link {
        registry.register(
            "visca_retries",
            "VISCA messages sent again for want of a reply",
            counter(link.retries),
        );
        registry.register(
            "visca_timeouts",
            "VISCA messages given up after their retries",
            counter(link.timeouts),
        );
        registry.register(
            "visca_error_replies",
            "VISCA error replies from the camera",
            counter(link.error_replies),
        );
        let age: Gauge<f64, std::sync::atomic::AtomicU64> = Gauge::default();
        age.set(link.last_reply_age_secs);
        registry.register(
            "visca_last_reply_age_seconds",
            "How long ago the VISCA camera last answered",
            age,
        );
    }

    if let Some(b) = &report.bridge {
        for (name, help, value) in [
            (
                "bridge_forwarded",
                "Messages the bridge carried between iceoryx2 and Zenoh, both ways",
                b.forwarded,
            ),
            (
                "bridge_refused",
                "Envelopes the bridge refused: another layout version, or not an envelope",
                b.refused,
            ),
            (
                "bridge_dropped_stale",
                "Commands older than bridge.max_command_age_ms on arrival, dropped",
                b.dropped_stale,
            ),
            (
                "bridge_overflowed",
                "Envelopes lost while the bridge's import queue was full",
                b.overflowed,
            ),
            (
                "bridge_link_losses",
                "Times the bridge lost sight of every other bridge",
                b.link_losses,
            ),
        ] {
            registry.register(name, help, counter(value));
        }
        let up: Gauge = Gauge::default();
        up.set(i64::from(b.link_up));
        registry.register(
            "bridge_link_up",
            "1 while the bridge sees another bridge (or its router), else 0",
            up,
        );
    }

    if let Some(fr) = &report.framing {
        registry.register(
            "framing_frames",
            "Frames whose framing was judged against the simulated cameraman's",
            counter(fr.frames),
        );
        for (name, help, value) in [
            (
                "framing_iou_mean",
                "Footprint IoU of the robot's view against the simulated cameraman's, mean over the frames judged",
                Some(fr.iou_mean),
            ),
            (
                "framing_iou_last",
                "Footprint IoU of the robot's view against the simulated cameraman's, the last frame judged",
                fr.last_iou,
            ),
            (
                "framing_good_share",
                "The share of frames judged whose footprint IoU is 0.85 or better",
                Some(fr.good_share),
            ),
        ] {
            if let Some(v) = value {
                let g: Gauge<f64, std::sync::atomic::AtomicU64> = Gauge::default();
                g.set(v);
                registry.register(name, help, g);
            }
        }
    }

    let input = Family::<StageLabel, Counter>::default();
    let processed = Family::<StageLabel, Counter>::default();
    let skipped = Family::<StageLabel, Counter>::default();
    let rejected = Family::<StageLabel, Counter>::default();
    let lost = Family::<StageLabel, Gauge>::default();
    let overflowed = Family::<StageLabel, Counter>::default();
    for s in &report.stages {
        overflowed
            .get_or_create(&StageLabel {
                stage: s.stage.clone(),
            })
            .inc_by(s.overflowed);
        let label = StageLabel {
            stage: s.stage.clone(),
        };
        input.get_or_create(&label).inc_by(s.input);
        processed.get_or_create(&label).inc_by(s.processed);
        skipped.get_or_create(&label).inc_by(s.skipped);
        rejected.get_or_create(&label).inc_by(s.rejected);
        lost.get_or_create(&label).set(s.lost as i64);
    }
    registry.register("stage_input", "What the stage before it put out", input);
    registry.register("stage_processed", "What the stage processed", processed);
    registry.register("stage_skipped", "Inputs skipped for a newer one", skipped);
    registry.register("stage_rejected", "Inputs refused as malformed", rejected);
    registry.register(
        "stage_overflowed",
        "Inputs the stage's own buffer lost while it was slow or paused (not a crash)",
        overflowed,
    );
    registry.register(
        "stage_lost",
        "Inputs neither processed, skipped nor rejected: lost to a fault, or (while the run goes on) still in flight; at the end, the report's lost",
        lost,
    );

    let restarts = Family::<ProcessLabel, Counter>::default();
    for (process, n) in &report.faults.restarts {
        restarts
            .get_or_create(&ProcessLabel {
                process: process.clone(),
            })
            .inc_by(u64::from(*n));
    }
    registry.register("restarts", "Restarts per process", restarts);

    let pose = Family::<AxisLabel, Gauge<f64, std::sync::atomic::AtomicU64>>::default();
    for (i, (key, axis)) in [("pan_deg", "pan"), ("tilt_deg", "tilt"), ("fov_deg", "fov")]
        .into_iter()
        .enumerate()
    {
        let value = report
            .live_pose
            .map(|p| p[i])
            .or_else(|| report.final_head.get(key).copied());
        if let Some(v) = value {
            pose.get_or_create(&AxisLabel { axis: axis.into() }).set(v);
        }
    }
    registry.register(
        "head_pose_degrees",
        "The PTZ head's pose: pan, tilt, horizontal field of view",
        pose,
    );

    let latency = Family::<StageLabel, CountedHistogram>::default();
    for (key, stage) in [
        ("capture_to_command", "capture_to_command"),
        ("capture_to_features", "capture_to_features"),
        ("stage_source_queue", "source_queue"),
        ("stage_produce", "produce"),
        ("stage_grab", "grab"),
        ("stage_frame_transport", "frame_transport"),
        ("stage_vision", "vision"),
        ("stage_control", "control"),
        ("stage_command_transport", "command_transport"),
    ] {
        let Some(h) = report.histograms.get(key) else {
            continue;
        };
        let mut buckets = Vec::with_capacity(BUCKETS_OF_BUDGET.len() + 1);
        let mut below = 0;
        for k in BUCKETS_OF_BUDGET {
            // Whole microseconds, so that the bounds print as the decimals they are.
            let bound_s = (k * report.budget_us as f64).round() / 1e6;
            let at_most = h.count_at_most((bound_s * 1e9) as u64);
            buckets.push((bound_s, at_most.saturating_sub(below)));
            below = at_most;
        }
        // prometheus-client writes the bound f64::MAX as "+Inf" (f64::INFINITY as "inf",
        // which OpenMetrics parsers refuse).
        buckets.push((f64::MAX, h.len().saturating_sub(below)));
        let metric = latency.get_or_create(&StageLabel {
            stage: stage.into(),
        });
        if let Ok(mut inner) = metric.inner.lock() {
            *inner = (h.sum_ns() / 1e9, h.len(), buckets);
        }
    }
    registry.register(
        "latency_seconds",
        "Latency by stage (capture_to_command: a frame's capture to its command at the camera; the others, each stage's share)",
        latency,
    );

    let mut text = String::new();
    prometheus_client::encoding::text::encode(&mut text, &registry)?;
    Ok(text)
}

/// What the metrics server asks the supervisor for: the page as it stands.
pub type Scrape = Sender<String>;

/// Serves `/metrics` on `addr`: each request asks `ask` (the supervisor) for the page, or
/// once the run is over serves its last page. Runs until `stop` is called.
pub struct MetricsServer {
    server: std::sync::Arc<tiny_http::Server>,
    thread: Option<std::thread::JoinHandle<()>>,
    last: std::sync::Arc<Mutex<Option<String>>>,
    pub addr: std::net::SocketAddr,
}

impl std::fmt::Debug for MetricsServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MetricsServer")
            .field("addr", &self.addr)
            .finish()
    }
}

impl MetricsServer {
    pub fn start(
        addr: std::net::SocketAddr,
        ask: impl Fn(Scrape) -> bool + Send + 'static,
    ) -> Result<Self, String> {
        let server = std::sync::Arc::new(
            tiny_http::Server::http(addr)
                .map_err(|e| format!("cannot serve metrics on {addr}: {e}"))?,
        );
        let addr = server
            .server_addr()
            .to_ip()
            .ok_or_else(|| format!("cannot serve metrics on {addr}: not an IP address"))?;
        let last: std::sync::Arc<Mutex<Option<String>>> = std::sync::Arc::default();
        let (s, l) = (server.clone(), last.clone());
        let thread = std::thread::spawn(move || {
            for request in s.incoming_requests() {
                let response = if request.url() != "/metrics" {
                    tiny_http::Response::from_string("not found: the metrics are at /metrics\n")
                        .with_status_code(404)
                } else {
                    let final_page = l.lock().ok().and_then(|g| g.clone());
                    let page = final_page.or_else(|| {
                        let (tx, rx) = bounded(1);
                        if !ask(tx) {
                            return None;
                        }
                        rx.recv_timeout(Duration::from_secs(5)).ok()
                    });
                    match page {
                        Some(text) => tiny_http::Response::from_string(text).with_header(
                            tiny_http::Header::from_bytes(
                                &b"Content-Type"[..],
                                &b"application/openmetrics-text; version=1.0.0; charset=utf-8"[..],
                            )
                            .unwrap_or_else(|()| {
                                tiny_http::Header::from_bytes(&b"X-Header"[..], &b"invalid"[..])
                                    .unwrap_or_else(|()| unreachable!("a valid header"))
                            }),
                        ),
                        None => tiny_http::Response::from_string("the pipeline is stopping\n")
                            .with_status_code(503),
                    }
                };
                if let Err(e) = request.respond(response) {
                    tracing::debug!(error = %e, "metrics: cannot answer a scrape");
                }
            }
        });
        Ok(Self {
            server,
            thread: Some(thread),
            last,
            addr,
        })
    }

    /// From now on, serve this page (the run's last).
    pub fn finish(&self, page: String) {
        if let Ok(mut g) = self.last.lock() {
            *g = Some(page);
        }
    }

    pub fn stop(mut self) {
        self.server.unblock();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::{ProcessRecord, ServiceRun};
    use pitchcam_runtime::{PipelineConfig, ServiceStats};

    fn value(page: &str, name: &str) -> Option<f64> {
        page.lines()
            .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.parse().ok())
    }

    #[test]
    fn a_robots_framing_is_scraped_over_every_camera_incarnation_and_only_when_judged() {
        let text = "camera = \"m\"\n[source]\nuri = \"sim\"\nwidth = 64\nheight = 36\nfps = 25\n";
        let config = PipelineConfig::parse(text, std::path::Path::new("m.toml")).unwrap();
        let mut first = ServiceStats::new("pitchcam-camera");
        for iou in [0.9, 0.8, 0.95] {
            first.framing.add(iou, 1.0);
        }
        let mut second = ServiceStats::new("pitchcam-camera");
        second.framing.add(0.6, -3.0);
        let camera = ServiceRun {
            label: "pitchcam-camera".into(),
            incarnations: vec![first, second],
            ..ServiceRun::default()
        };
        let processes = vec![ProcessRecord {
            name: "pitchcam-camera".into(),
            pid: 1,
            exit: "ok".into(),
            scheduling: String::new(),
        }];
        let report = Report::build(&config, &[camera], processes.clone(), Duration::ZERO);
        let page = render(&report).unwrap();
        assert_eq!(value(&page, "pitchcam_framing_frames_total"), Some(4.0));
        let mean = value(&page, "pitchcam_framing_iou_mean").unwrap();
        assert!((mean - 0.8125).abs() < 1e-4, "{page}");
        assert_eq!(value(&page, "pitchcam_framing_iou_last"), Some(0.6));
        assert_eq!(value(&page, "pitchcam_framing_good_share"), Some(0.5));
        assert!(report.table().contains("framing: footprint IoU 0.812 mean"));

        let unjudged = ServiceRun {
            label: "pitchcam-camera".into(),
            incarnations: vec![ServiceStats::new("pitchcam-camera")],
            ..ServiceRun::default()
        };
        let report = Report::build(&config, &[unjudged], processes, Duration::ZERO);
        assert!(!render(&report).unwrap().contains("framing"));
        assert!(!report.table().contains("framing"));
    }
}
