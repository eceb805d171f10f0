//! The run report: counters and latency percentiles of a pipeline run, as JSON and as the
//! table `pitchcam run` prints.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::Duration;

use pitchcam_runtime::{LatencyHistogram, LatencySummary, PipelineConfig, ServiceStats};

use crate::round;
use serde::{Deserialize, Serialize};

/// `pitchcam run`'s exit code when every frame was processed or counted as skipped and no
/// process failed for good.
pub const EXIT_OK: u8 = 0;
/// A fault was recovered from (a process was restarted), with frames lost.
pub const EXIT_RECOVERED: u8 = 3;
/// A process failed for good (restart limit reached, or it would not stop), the source
/// failed, or the pipeline could not start.
pub const EXIT_FAILED: u8 = 4;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessRecord {
    pub name: String,
    pub pid: u32,
    /// `ok`, or `error: ...` naming what went wrong.
    pub exit: String,
    /// How the kernel scheduled it (`nice 0`, `fifo 10 on cpus 1`, `idle`), read back after
    /// its start (`[priority]`).
    #[serde(default)]
    pub scheduling: String,
}

/// One service of a run, every process incarnation of it, as the supervisor saw them.
#[derive(Debug, Clone, Default)]
pub struct ServiceRun {
    pub label: String,
    /// Each incarnation's counters (from its live board) with its latency (from its stats
    /// file), in start order.
    pub incarnations: Vec<ServiceStats>,
    /// For each restart: from the exit to the restarted process's first output, in ms (None
    /// when it put out nothing).
    pub restart_ms: Vec<Option<f64>>,
    /// The service failed and was not started again (restart limit, or it would not stop).
    pub failed: bool,
    /// The grabber's source failed for good (missing, truncated, refused, silent).
    pub source_failed: bool,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameCounts {
    pub published: u64,
    pub features: u64,
    pub commands: u64,
    /// Frames a worker never processed because a newer one had arrived.
    pub skipped: u64,
    /// Which: the first and last sequence of each run of them, in order, the first
    /// [`pitchcam_runtime::stats::MAX_SKIPPED_RUNS`] runs of each vision process (`skipped`
    /// counts them all).
    #[serde(default)]
    pub skipped_runs: Vec<[u64; 2]>,
    /// Frames vision refused as malformed (wrong size, unknown pixel format): with `features`
    /// and `skipped`, every frame vision saw.
    pub rejected: u64,
    /// Frames a live source delivered that the grabber dropped to catch up with it (never
    /// published: not in `published`), and frames its stream's presentation times skip
    /// (lost before the grabber: the network, the socket buffer).
    #[serde(default)]
    pub dropped_at_source: u64,
    #[serde(default)]
    pub missing_in_stream: u64,
    /// A raw source's frames written into their sample before their tick, as a card's DMA
    /// fills its buffer (the rest were written at their tick: the first, and the first after
    /// a restart).
    #[serde(default)]
    pub written_ahead: u64,
    /// Frames that vanished in a crash or a restart (in every stage).
    pub lost: u64,
    /// Messages a stage's own buffer overflowed with while it was slow or paused, in every
    /// stage on the command path; not a crash.
    #[serde(default)]
    pub overflowed: u64,
    /// Inputs every consumer dropped as a sequence it had already seen (a restarted
    /// publisher sending a frame again).
    #[serde(default)]
    pub duplicates: u64,
    /// Frames that never got a command: skipped, rejected or lost on the way.
    pub never_commanded: u64,
    /// published - (commanded + skipped + rejected + lost + overflowed): anything but 0 is a
    /// bug.
    pub unaccounted: i64,
    /// Frames whose command came later than the budget after capture, and frames that never
    /// got one.
    pub over_budget: u64,
    /// Commands that arrived later than the budget.
    pub late_commands: u64,
    /// The share of published frames whose command came within the budget.
    pub within_budget_share: f64,
    /// Commands the camera process received.
    pub commands_received: u64,
    /// Sequence gaps the camera process saw (frames skipped upstream, or commands lost).
    pub camera_gaps: u64,
    /// Frames of the robot's own view the camera process rendered (`camera_head.render_view`).
    pub robot_views: u64,
    /// Head poses whose view was not rendered because a newer pose came first (the view
    /// renders on its own thread, the newest pose only; every command still moved the head).
    #[serde(default)]
    pub robot_views_superseded: u64,
    /// The robot's view frames its vision worker processed, and skipped for a newer one.
    #[serde(default)]
    pub robot_features: u64,
    #[serde(default)]
    pub robot_skipped: u64,
    /// Robot views control registered to the demonstrator's frame (anchored imitation).
    #[serde(default)]
    pub anchors: u64,
    /// Tracks messages the tracking worker published (one per features message), and the
    /// features it tracked by position alone because their frame had been overwritten.
    #[serde(default)]
    pub tracks: u64,
    #[serde(default)]
    pub tracks_without_colours: u64,
    /// Frames the monitor drew, and those it let go by (it draws the newest, a few a
    /// second, and never holds the pipeline up).
    #[serde(default)]
    pub monitor_drawn: u64,
    #[serde(default)]
    pub monitor_skipped: u64,
    /// Of the frames the monitor drew, those drawn with their own features (not a nearby
    /// frame's).
    #[serde(default)]
    pub monitor_matched: u64,
    /// Of the frames the monitor drew, those drawn while a director's programme was known,
    /// and of those, the ones with this camera on air (its tally lit).
    #[serde(default)]
    pub monitor_with_programme: u64,
    #[serde(default)]
    pub monitor_on_air: u64,
}

/// What became of one stage's input: published = processed + skipped + rejected + lost.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StageCounts {
    pub stage: String,
    /// What the stage before it put out (frames, features or commands).
    pub input: u64,
    pub processed: u64,
    pub skipped: u64,
    pub rejected: u64,
    /// Messages the stage's own buffer lost while it was slow or paused (sequence gaps its
    /// upstream did not account for): apart from `lost`, which a crash or restart took.
    #[serde(default)]
    pub overflowed: u64,
    pub lost: u64,
}

/// Restarts and how long the pipeline went without commands.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Faults {
    /// Restarts per process.
    pub restarts: BTreeMap<String, u32>,
    /// Each restart: the process and the time from its exit to its successor's first output.
    pub restart_ms: Vec<(String, Option<f64>)>,
    pub longest_restart_ms: Option<f64>,
    /// The longest time between two commands reaching the camera, over every camera process.
    pub longest_command_gap_ms: f64,
    /// Times a live stream was opened again after a stall.
    pub source_reopens: u64,
    /// Times a live stream's presentation times jumped (a new stream on the same address)
    /// and it was opened again, and times it came with another frame size (rescaled to the
    /// published one).
    #[serde(default)]
    pub source_discontinuity_reopens: u64,
    #[serde(default)]
    pub source_format_changes: u64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StageLatencies {
    pub capture_to_features: LatencySummary,
    pub capture_to_command: LatencySummary,
    /// Where the time goes, stage by stage: `produce` (decode or render), `grab` (the
    /// grabber's write and send; for a video, its decode too), `frame_transport`, `vision`,
    /// `control` (with the features' transport) and `command_transport`.
    pub stages: BTreeMap<String, LatencySummary>,
    /// The visca backend: from a frame's capture to the first VISCA datagram that carries
    /// its command out of the driver.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capture_to_datagram: Option<LatencySummary>,
    /// The tracking worker: from a frame's capture to its tracks message.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capture_to_tracks: Option<LatencySummary>,
    /// Commands the camera received whose latency is in no histogram: a camera process
    /// killed since its last checkpoint (once a second) took their rows with it.
    #[serde(default)]
    pub commands_without_latency: u64,
}

/// A real camera's VISCA link health.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ViscaLink {
    /// Messages sent again for want of a reply, messages given up after their retries,
    /// and error replies, over every camera incarnation.
    pub retries: u64,
    pub timeouts: u64,
    pub error_replies: u64,
    /// How long before this report the camera last answered, s.
    pub last_reply_age_secs: f64,
}

impl ViscaLink {
    /// The link of the camera incarnations that drove a VISCA camera; `None` when none did.
    fn of<'a>(incarnations: impl Iterator<Item = &'a ServiceStats>) -> Option<Self> {
        let mut link: Option<Self> = None;
        let mut last_reply_ns = 0;
        for s in incarnations.filter(|s| s.link_last_reply_ns > 0) {
            let l = link.get_or_insert(Self {
                retries: 0,
                timeouts: 0,
                error_replies: 0,
                last_reply_age_secs: 0.0,
            });
            l.retries += s.link_retries;
            l.timeouts += s.link_timeouts;
            l.error_replies += s.link_error_replies;
            last_reply_ns = last_reply_ns.max(s.link_last_reply_ns);
        }
        link.map(|l| Self {
            last_reply_age_secs: round(
                pitchcam_runtime::monotonic_ns().saturating_sub(last_reply_ns) as f64 / 1e9,
                3,
            ),
            ..l
        })
    }
}

/// The bridge to other hosts (`[bridge]`), over every incarnation of `pitchcam-bridge`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BridgeLink {
    /// Messages carried, both ways (live, exact even for a killed bridge).
    pub forwarded: u64,
    /// Of those, sent out over Zenoh and published here from it, as each incarnation that
    /// stopped cleanly said (a killed one's split is not known).
    pub exported: u64,
    pub imported: u64,
    /// Envelopes refused: a layout of another version, or not an envelope.
    pub refused: u64,
    /// Commands older than `bridge.max_command_age_ms` on arrival, dropped.
    pub dropped_stale: u64,
    /// Envelopes the import queue lost while it was behind.
    pub overflowed: u64,
    /// Whether the last incarnation saw the other side when it last looked, and how many
    /// times a link was lost.
    pub link_up: bool,
    pub link_losses: u64,
    pub restarts: usize,
    /// From the exporter reading a message from iceoryx2 to the importer holding it here,
    /// microseconds: what the bridge adds (and the network between).
    pub transit_us: Option<LatencySummary>,
}

impl BridgeLink {
    fn of(run: Option<&ServiceRun>) -> Option<Self> {
        let run = run?;
        let extra = |s: &ServiceStats, k: &str| s.extra.get(k).copied().unwrap_or(0.0) as u64;
        let mut transit = LatencyHistogram::new();
        for s in &run.incarnations {
            if let Some(h) = s.histograms.get("bridge_transit") {
                transit.merge(h);
            }
        }
        let last = run.incarnations.last();
        Some(Self {
            forwarded: sum(Some(run), |s| s.published),
            exported: run.incarnations.iter().map(|s| extra(s, "exported")).sum(),
            imported: run.incarnations.iter().map(|s| extra(s, "imported")).sum(),
            refused: sum(Some(run), |s| s.rejected),
            dropped_stale: sum(Some(run), |s| s.over_budget),
            overflowed: sum(Some(run), |s| s.overflowed),
            link_up: last.is_some_and(|s| {
                s.link_last_reply_ns > 0
                    && pitchcam_runtime::monotonic_ns().saturating_sub(s.link_last_reply_ns)
                        < 1_000_000_000
            }),
            link_losses: sum(Some(run), |s| s.link_timeouts),
            restarts: run.incarnations.len().saturating_sub(1),
            transit_us: (!transit.is_empty()).then(|| transit.summary()),
        })
    }
}

/// How the robot framed the match while it filmed on its own, against the simulated
/// cameraman's picture of the same frames (footprint IoU on the pitch), over every camera
/// incarnation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FramingLive {
    /// Frames judged.
    pub frames: u64,
    pub iou_mean: f64,
    /// The share of frames at `GOOD_FRAMING_IOU` (0.85) or better.
    pub good_share: f64,
    pub mean_abs_pan_error_deg: f64,
    /// The last frame's IoU.
    pub last_iou: Option<f64>,
    /// The monitor's own judgement, over the frames it drew (its overlay shows it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub monitor_iou_mean: Option<f64>,
    #[serde(default)]
    pub monitor_frames: u64,
}

impl FramingLive {
    /// The framing the camera incarnations judged; `None` when none judged a frame.
    fn of<'a>(
        incarnations: impl Iterator<Item = &'a ServiceStats>,
        monitor: Option<&ServiceRun>,
    ) -> Option<Self> {
        let mut all = pitchcam_runtime::stats::FramingCounts::default();
        for s in incarnations {
            let f = &s.framing;
            all.frames += f.frames;
            all.good += f.good;
            all.iou_sum += f.iou_sum;
            all.abs_pan_error_sum_deg += f.abs_pan_error_sum_deg;
            all.last_iou = f.last_iou.or(all.last_iou);
        }
        Some(Self {
            frames: all.frames,
            iou_mean: round(all.iou_mean()?, 4),
            good_share: round(all.good_share()?, 4),
            mean_abs_pan_error_deg: round(all.mean_abs_pan_error_deg()?, 3),
            last_iou: all.last_iou.map(|v| round(v, 4)),
            monitor_iou_mean: monitor
                .and_then(|m| m.incarnations.last())
                .and_then(|s| s.extra.get("framing_iou_mean"))
                .map(|v| round(*v, 4)),
            monitor_frames: sum(monitor, |s| {
                s.extra.get("framing_frames").copied().unwrap_or(0.0) as u64
            }),
        })
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// `ok`, `recovered` (frames lost to a fault the pipeline recovered from) or `failed`.
    pub outcome: String,
    /// The exit code `pitchcam run` ends with (see `EXIT_*`).
    pub exit_code: u8,
    pub frames: FrameCounts,
    pub stages: Vec<StageCounts>,
    pub faults: Faults,
    pub budget_us: u64,
    pub latency_us: StageLatencies,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    pub camera: String,
    pub source: String,
    /// How long the grabber held its first frame at the run's start gate, until every
    /// camera of the run was ready (several cameras started together; see
    /// `pitchcam_runtime::start_gate`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_at_start_ms: Option<f64>,
    /// What the run asked of the cores' idle states (`priority.cpu_dma_latency_us`) and
    /// what the kernel held them to.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_dma_latency: Option<crate::priority::WakeLatencyRecord>,
    /// When the run started, UTC (CLOCK_REALTIME), to line the report and the latency log's
    /// `capture_utc_ns` up with a broadcast's as-run log: as text, and in ns since the Unix
    /// epoch.
    #[serde(default)]
    pub started_utc: String,
    #[serde(default)]
    pub started_unix_ns: u64,
    pub duration_secs: f64,
    /// Where the simulated head ended, when the camera process reported it.
    pub final_head: BTreeMap<String, f64>,
    /// The head backend's counters (`visca_*`, `watchdog_stops`), summed over the camera's
    /// incarnations.
    #[serde(default)]
    pub head_backend: BTreeMap<String, f64>,
    pub processes: Vec<ProcessRecord>,
    /// A real camera's VISCA link, as the camera processes' live boards have it: what the
    /// driver counted over every incarnation, and how long ago the camera last answered.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub visca_link: Option<ViscaLink>,
    /// A robot filming a simulated match on its own: its framing against the cameraman's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub framing: Option<FramingLive>,
    /// The bridge to other hosts, when `[bridge]` carries topics.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bridge: Option<BridgeLink>,
    /// CPU time (user and system, seconds) per service, over the incarnations that ended
    /// and said so (a killed process's is not known).
    #[serde(default)]
    pub cpu_secs: BTreeMap<String, f64>,
    /// The camera processes' latency histograms, merged (`capture_to_command`,
    /// `stage_vision`...): what the metrics' histograms are read from. Not in the JSON.
    #[serde(skip)]
    pub histograms: BTreeMap<String, LatencyHistogram>,
    /// The head's pose (pan, tilt, fov) as the camera process's live board last had it.
    #[serde(skip)]
    pub live_pose: Option<[f64; 3]>,
    /// How long the last frame of a live source waited before the grabber read it, s, as
    /// the grabber's live board last had it.
    #[serde(skip)]
    pub source_queue_secs: f64,
}

fn sum(run: Option<&ServiceRun>, field: impl Fn(&ServiceStats) -> u64) -> u64 {
    run.map_or(0, |r| r.incarnations.iter().map(field).sum())
}

/// Frames a sequence-numbered stage never saw: before its first incarnation's first frame,
/// between incarnations, after the last one when it did not see the end, and those it took
/// but died before processing.
fn sequence_losses(run: Option<&ServiceRun>, end: u64) -> u64 {
    let Some(run) = run else {
        return end;
    };
    let mut lost = 0;
    let mut next = 0u64;
    let mut ended = false;
    for s in &run.incarnations {
        if let (Some(first), Some(last)) = (s.first_sequence, s.last_sequence) {
            lost += first.saturating_sub(next);
            next = next.max(last + 1);
        }
        lost += s.received.saturating_sub(s.published);
        ended = s.ended;
    }
    if !ended {
        lost += end.saturating_sub(next);
    }
    lost
}

impl Report {
    pub fn build(
        config: &PipelineConfig,
        services: &[ServiceRun],
        processes: Vec<ProcessRecord>,
        elapsed: Duration,
    ) -> Self {
        let find = |label: &str| services.iter().find(|s| s.label == label);
        let grabber = find("pitchcam-grabber");
        let vision = find("pitchcam-vision");
        let control = find("pitchcam-control");
        let camera = find("pitchcam-camera");
        let robot_vision = find(crate::supervise::ROBOT_VISION);
        let tracking = find(crate::supervise::TRACKING);
        let monitor = find(crate::supervise::MONITOR);

        let published = sum(grabber, |s| s.published);
        let end = grabber
            .into_iter()
            .flat_map(|g| &g.incarnations)
            .filter_map(|s| s.last_sequence)
            .max()
            .map_or(0, |l| l + 1);
        let dropped_at_source = sum(grabber, |s| s.dropped_at_source);
        let missing_in_stream = sum(grabber, |s| s.missing_in_stream);
        let mut features = sum(vision, |s| s.published);
        let commands = sum(control, |s| s.published);
        let received = sum(camera, |s| s.received);
        let v_skipped = sum(vision, |s| s.skipped);
        let v_rejected = sum(vision, |s| s.rejected);
        let mut v_lost = sequence_losses(vision, end).min(published);
        let c_overflowed = sum(control, |s| s.overflowed);
        // Control framing from another pipeline's tracks skips the frames that pipeline
        // skipped (the gaps in the tracks' sequences); any other control's skips are its
        // upstream's, counted there.
        let foreign_tracks = config.control.mode == pitchcam_runtime::config::ImitationMode::Policy
            && config
                .control
                .policy_tracks_camera
                .as_deref()
                .is_some_and(|c| c != config.camera);
        let c_skipped = if foreign_tracks {
            sum(control, |s| s.skipped)
        } else {
            0
        };
        // A vision worker killed between sending a frame's features and counting them on its
        // board sent them all the same: control, which takes features one for one (not in
        // policy mode, where it takes tracks), processed them. One frame at most per
        // incarnation that did not end; what control did not get stays lost.
        if config.control.mode != pitchcam_runtime::config::ImitationMode::Policy {
            let killed = vision.map_or(0, |v| v.incarnations.iter().filter(|s| !s.ended).count());
            let sent_uncounted = (commands + c_overflowed)
                .saturating_sub(features)
                .min(killed as u64)
                .min(v_lost);
            features += sent_uncounted;
            v_lost -= sent_uncounted;
        }
        let h_overflowed = sum(camera, |s| s.overflowed);
        let stages = vec![
            StageCounts {
                stage: "vision".into(),
                input: published,
                processed: features,
                skipped: v_skipped,
                rejected: v_rejected,
                lost: v_lost,
                ..StageCounts::default()
            },
            // Control and the camera take every message, in order. What their own buffer
            // lost shows as sequence gaps their upstream did not account for (overflowed);
            // what else their input had and they did not process vanished while they were
            // down or in their crash.
            StageCounts {
                stage: "control".into(),
                input: features,
                processed: commands,
                skipped: c_skipped,
                overflowed: c_overflowed,
                lost: features.saturating_sub(commands + c_skipped + c_overflowed),
                ..StageCounts::default()
            },
            StageCounts {
                stage: "camera".into(),
                input: commands,
                processed: received,
                overflowed: h_overflowed,
                lost: commands.saturating_sub(received + h_overflowed),
                ..StageCounts::default()
            },
        ];
        let lost: u64 = stages.iter().map(|s| s.lost).sum();
        let overflowed: u64 = stages.iter().map(|s| s.overflowed).sum();
        // A live source's row, and a raw source's (a card's): what it delivered, what the
        // grabber published, and what it dropped (outside `published`, so outside every
        // sum below).
        let mut stages = stages;
        if config.source.pace() == pitchcam_runtime::config::Pace::Source
            || matches!(
                config.source.kind(),
                Ok(pitchcam_runtime::config::SourceKind::Raw(_))
            )
        {
            stages.insert(
                0,
                StageCounts {
                    stage: "source".into(),
                    input: published + dropped_at_source,
                    processed: published,
                    skipped: dropped_at_source,
                    ..StageCounts::default()
                },
            );
        }
        let never_commanded = published.saturating_sub(received);
        let unaccounted = published as i64
            - (received + v_skipped + c_skipped + v_rejected + lost + overflowed) as i64;
        // Tracking is a branch beside control: it takes every features message, in order,
        // and its losses are its own (no command depends on it).
        let tracks = sum(tracking, |s| s.published);
        let mut tracking_lost = 0;
        if tracking.is_some() {
            let t_overflowed = sum(tracking, |s| s.overflowed);
            tracking_lost = features.saturating_sub(tracks + t_overflowed);
            stages.push(StageCounts {
                stage: "tracking".into(),
                input: features,
                processed: tracks,
                overflowed: t_overflowed,
                lost: tracking_lost,
                ..StageCounts::default()
            });
        }
        let late_commands = sum(camera, |s| s.over_budget);

        // Latency over every camera process: their histograms merged.
        let mut histograms: BTreeMap<String, LatencyHistogram> = BTreeMap::new();
        for s in camera.into_iter().flat_map(|c| &c.incarnations) {
            for (name, h) in &s.histograms {
                histograms.entry(name.clone()).or_default().merge(h);
            }
        }
        let latency = |key: &str| histograms.get(key).map(|h| h.summary()).unwrap_or_default();

        let mut faults = Faults::default();
        for run in services {
            faults
                .restarts
                .insert(run.label.clone(), run.restart_ms.len() as u32);
            for ms in &run.restart_ms {
                faults.restart_ms.push((run.label.clone(), *ms));
            }
        }
        faults.longest_restart_ms = faults
            .restart_ms
            .iter()
            .filter_map(|(_, ms)| *ms)
            .reduce(f64::max);
        let mut gap_ns = 0u64;
        let mut last_output: Option<u64> = None;
        for s in camera.into_iter().flat_map(|c| &c.incarnations) {
            gap_ns = gap_ns.max(s.longest_gap_ns);
            if let (Some(previous), Some(first)) = (last_output, s.first_output_ns) {
                gap_ns = gap_ns.max(first.saturating_sub(previous));
            }
            last_output = s.last_output_ns.or(last_output);
        }
        faults.longest_command_gap_ms = round(gap_ns as f64 / 1e6, 1);
        faults.source_reopens = sum(grabber, |s| u64::from(s.reopens));
        let extra = |key: &'static str| {
            move |s: &ServiceStats| s.extra.get(key).copied().unwrap_or(0.0) as u64
        };
        faults.source_discontinuity_reopens = sum(grabber, extra("source_discontinuity_reopens"));
        faults.source_format_changes = sum(grabber, extra("source_format_changes"));

        let failed = services.iter().any(|s| s.failed || s.source_failed) || processes.is_empty();
        let (outcome, exit_code) = if failed {
            ("failed", EXIT_FAILED)
        } else if lost > 0 || tracking_lost > 0 || unaccounted != 0 {
            ("recovered", EXIT_RECOVERED)
        } else {
            ("ok", EXIT_OK)
        };

        let extra = |key: &str| {
            grabber
                .and_then(|g| g.incarnations.first())
                .and_then(|s| s.extra.get(key).copied())
        };
        let camera_last = camera.and_then(|c| c.incarnations.last());
        Self {
            outcome: outcome.into(),
            exit_code,
            frames: FrameCounts {
                published,
                features,
                commands,
                // Vision is the one worker that takes the newest frame and drops older ones; a
                // gap downstream of it is the same frame again, not a second skip.
                skipped: v_skipped,
                skipped_runs: {
                    let mut runs: Vec<[u64; 2]> = vision
                        .into_iter()
                        .flat_map(|v| &v.incarnations)
                        .flat_map(|s| s.skipped_runs.iter().copied())
                        .collect();
                    runs.sort_unstable();
                    runs
                },
                rejected: v_rejected,
                dropped_at_source,
                missing_in_stream,
                written_ahead: sum(grabber, |s| {
                    s.extra.get("written_ahead").copied().unwrap_or(0.0) as u64
                }),
                lost,
                overflowed,
                duplicates: sum(vision, |s| s.duplicates)
                    + sum(control, |s| s.duplicates)
                    + sum(camera, |s| s.duplicates)
                    + sum(tracking, |s| s.duplicates),
                never_commanded,
                unaccounted,
                over_budget: late_commands + never_commanded,
                late_commands,
                within_budget_share: if published == 0 {
                    0.0
                } else {
                    round(
                        received.saturating_sub(late_commands) as f64 / published as f64,
                        4,
                    )
                },
                commands_received: received,
                camera_gaps: sum(camera, |s| s.skipped),
                robot_views: sum(camera, |s| s.published),
                robot_views_superseded: sum(camera, |s| {
                    s.extra.get("views_superseded").copied().unwrap_or(0.0) as u64
                }),
                robot_features: sum(robot_vision, |s| s.published),
                robot_skipped: sum(robot_vision, |s| s.skipped),
                anchors: sum(control, |s| {
                    s.extra.get("anchors").copied().unwrap_or(0.0) as u64
                }),
                tracks,
                tracks_without_colours: sum(tracking, |s| {
                    s.extra.get("colours_missed").copied().unwrap_or(0.0) as u64
                }),
                monitor_drawn: sum(monitor, |s| s.received),
                monitor_skipped: sum(monitor, |s| s.skipped),
                monitor_matched: sum(monitor, |s| {
                    s.extra.get("matched").copied().unwrap_or(0.0) as u64
                }),
                monitor_with_programme: sum(monitor, |s| {
                    s.extra.get("with_programme").copied().unwrap_or(0.0) as u64
                }),
                monitor_on_air: sum(monitor, |s| {
                    s.extra.get("on_air").copied().unwrap_or(0.0) as u64
                }),
            },
            stages,
            faults,
            budget_us: config.budget_us,
            latency_us: StageLatencies {
                capture_to_features: latency("capture_to_features"),
                capture_to_command: latency("capture_to_command"),
                stages: histograms
                    .iter()
                    .filter_map(|(k, h)| {
                        k.strip_prefix("stage_")
                            .map(|name| (name.to_owned(), h.summary()))
                    })
                    .collect(),
                capture_to_datagram: histograms.get("capture_to_datagram").map(|h| h.summary()),
                commands_without_latency: received
                    .saturating_sub(histograms.get("capture_to_command").map_or(0, |h| h.len())),
                capture_to_tracks: tracking.map(|t| {
                    let mut h = LatencyHistogram::default();
                    for s in &t.incarnations {
                        if let Some(x) = s.histograms.get("capture_to_tracks") {
                            h.merge(x);
                        }
                    }
                    h.summary()
                }),
            },
            width: extra("width").map_or(config.source.width.unwrap_or(0), |w| w as u32),
            height: extra("height").map_or(config.source.height.unwrap_or(0), |h| h as u32),
            fps: extra("fps").or(config.source.fps).unwrap_or(0.0),
            camera: config.camera.clone(),
            source: config.source.uri.clone(),
            held_at_start_ms: extra("held_at_start_ms").map(|ms| round(ms, 1)),
            cpu_dma_latency: None,
            started_utc: String::new(),
            started_unix_ns: 0,
            duration_secs: round(elapsed.as_secs_f64(), 3),
            final_head: camera_last
                .map(|s| {
                    s.extra
                        .iter()
                        .filter(|(k, _)| k.ends_with("_deg"))
                        .map(|(k, v)| (k.clone(), *v))
                        .collect()
                })
                .unwrap_or_default(),
            head_backend: {
                let mut counters = BTreeMap::new();
                for s in camera.iter().flat_map(|c| &c.incarnations) {
                    for (k, v) in &s.extra {
                        if k.starts_with("visca_")
                            || k == "watchdog_stops"
                            || k.starts_with("tally_")
                        {
                            *counters.entry(k.clone()).or_insert(0.0) += v;
                        }
                    }
                }
                counters
            },
            processes,
            visca_link: ViscaLink::of(camera.iter().flat_map(|c| &c.incarnations)),
            framing: FramingLive::of(camera.iter().flat_map(|c| &c.incarnations), monitor),
            bridge: BridgeLink::of(find(crate::supervise::BRIDGE)),
            cpu_secs: services
                .iter()
                .filter_map(|run| {
                    let secs: Vec<f64> = run
                        .incarnations
                        .iter()
                        .filter_map(|s| s.extra.get("cpu_secs").copied())
                        .collect();
                    (!secs.is_empty())
                        .then(|| (run.label.clone(), round(secs.iter().sum::<f64>(), 3)))
                })
                .collect(),
            histograms,
            live_pose: camera_last.and_then(|s| s.pose),
            source_queue_secs: grabber
                .and_then(|g| g.incarnations.last())
                .map_or(0.0, |s| s.source_queue_ns as f64 / 1e9),
        }
    }

    /// Stamps the report with the run's start, `unix_ns` since the Unix epoch (UTC).
    pub fn started_at(mut self, unix_ns: u64) -> Self {
        self.started_unix_ns = unix_ns;
        self.started_utc = utc_text(unix_ns);
        self
    }

    /// Whether every process exited cleanly.
    pub fn all_ok(&self) -> bool {
        self.processes.iter().all(|p| p.exit == "ok")
    }

    pub fn table(&self) -> String {
        let mut out = String::new();
        let f = &self.frames;
        let _ = writeln!(
            out,
            "pitchcam run: camera {} from {}, {}x{} at {} fps, {:.1} s, budget {} us",
            self.camera,
            self.source,
            self.width,
            self.height,
            self.fps,
            self.duration_secs,
            self.budget_us
        );
        match &self.cpu_dma_latency {
            Some(crate::priority::WakeLatencyRecord {
                asked_us,
                effective_us: Some(effective),
                ..
            }) => {
                let _ = writeln!(
                    out,
                    "cores kept out of idle states slower than {effective} us to wake from (asked {asked_us} us, priority.cpu_dma_latency_us)"
                );
            }
            Some(crate::priority::WakeLatencyRecord {
                asked_us, error, ..
            }) => {
                let _ = writeln!(
                    out,
                    "priority.cpu_dma_latency_us = {asked_us} not granted: {}",
                    error.as_deref().unwrap_or("refused")
                );
            }
            None => {}
        }
        if let Some(ms) = self.held_at_start_ms {
            let _ = writeln!(
                out,
                "started with the run's other cameras: its source held {ms:.1} ms at the start gate until every one was ready"
            );
        }
        let _ = writeln!(
            out,
            "frames: {} published, {} commanded, {} never commanded; {} within budget ({:.1} %), {} over budget (late or never commanded)",
            f.published,
            f.commands_received,
            f.never_commanded,
            f.commands_received.saturating_sub(f.late_commands),
            f.within_budget_share * 100.0,
            f.over_budget
        );
        let _ = writeln!(
            out,
            "{:<10} {:>9} {:>9} {:>9} {:>9} {:>10} {:>9}",
            "stage", "input", "processed", "skipped", "rejected", "overflowed", "lost"
        );
        for st in &self.stages {
            let _ = writeln!(
                out,
                "{:<10} {:>9} {:>9} {:>9} {:>9} {:>10} {:>9}",
                st.stage, st.input, st.processed, st.skipped, st.rejected, st.overflowed, st.lost
            );
        }
        if f.skipped > 0 {
            let runs: Vec<String> = f
                .skipped_runs
                .iter()
                .map(|&[first, last]| {
                    if first == last {
                        first.to_string()
                    } else {
                        format!("{first}-{last}")
                    }
                })
                .collect();
            let listed: u64 = f.skipped_runs.iter().map(|[a, b]| b - a + 1).sum();
            let rest = f.skipped.saturating_sub(listed);
            let _ = writeln!(
                out,
                "skipped by vision for a newer frame: {}{}",
                if runs.is_empty() {
                    "(which not known)".to_owned()
                } else {
                    runs.join(", ")
                },
                if rest > 0 && !runs.is_empty() {
                    format!(" and {rest} more")
                } else {
                    String::new()
                }
            );
        }
        if f.overflowed > 0 {
            let _ = writeln!(
                out,
                "overflowed: {} messages lost in a buffer while its stage was slow or paused (longer than supervisor.longest_stall_secs)",
                f.overflowed
            );
        }
        if f.dropped_at_source > 0 || f.missing_in_stream > 0 {
            let _ = writeln!(
                out,
                "source: {} frames dropped at the source (a live stream's to keep up with it, a card's while the grabber did not run), {} missing from its stream (lost before the grabber)",
                f.dropped_at_source, f.missing_in_stream
            );
        }
        if let Some(b) = &self.bridge {
            let _ = writeln!(
                out,
                "bridge: {} forwarded ({} exported, {} imported), {} refused, {} stale commands dropped, {} overflowed; link {} ({} losses, {} restarts){}",
                b.forwarded,
                b.exported,
                b.imported,
                b.refused,
                b.dropped_stale,
                b.overflowed,
                if b.link_up { "up" } else { "down" },
                b.link_losses,
                b.restarts,
                b.transit_us.map_or_else(String::new, |t| format!(
                    "; transit p50 {} us, p99 {} us",
                    t.p50, t.p99
                )),
            );
        }
        if f.unaccounted != 0 {
            let _ = writeln!(
                out,
                "UNACCOUNTED: {} frames are in no column (a bug: please report it)",
                f.unaccounted
            );
        }
        if f.robot_views > 0 && f.robot_features == 0 && f.anchors == 0 {
            // Policy mode: the robot's view is the programme, and no worker analyses it.
            let _ = writeln!(
                out,
                "robot view: {} rendered ({} superseded by a newer pose): the programme, not analysed",
                f.robot_views, f.robot_views_superseded
            );
        } else if f.robot_views > 0 {
            let _ = writeln!(
                out,
                "robot view: {} rendered ({} superseded by a newer pose), {} features, {} not processed (skipped or lost), {} registered to the frame",
                f.robot_views,
                f.robot_views_superseded,
                f.robot_features,
                f.robot_views.saturating_sub(f.robot_features),
                f.anchors
            );
        }
        if let Some(fr) = &self.framing {
            let _ = writeln!(
                out,
                "framing: footprint IoU {:.3} mean against the simulated cameraman over {} frames, {:.1} % at {} or better; pan error {:.2} deg mean",
                fr.iou_mean,
                fr.frames,
                fr.good_share * 100.0,
                pitchcam_runtime::stats::GOOD_FRAMING_IOU,
                fr.mean_abs_pan_error_deg
            );
        }
        let restarts: u32 = self.faults.restarts.values().sum();
        let longest = self
            .faults
            .longest_restart_ms
            .map_or("-".to_owned(), |ms| format!("{ms:.0} ms"));
        let _ = writeln!(
            out,
            "faults: {restarts} restarts (longest, exit to first output: {longest}), longest gap between commands {:.1} ms, {} stream reopens (and {} at a new stream, {} sizes changed); outcome {} (exit {})",
            self.faults.longest_command_gap_ms,
            self.faults.source_reopens,
            self.faults.source_discontinuity_reopens,
            self.faults.source_format_changes,
            self.outcome,
            self.exit_code
        );
        let _ = writeln!(
            out,
            "{:<20} {:>9} {:>9} {:>9} {:>9} {:>9}",
            "latency (us)", "p50", "p90", "p99", "p99.9", "max"
        );
        for (name, s) in [
            ("capture -> features", &self.latency_us.capture_to_features),
            ("capture -> command", &self.latency_us.capture_to_command),
        ] {
            let _ = writeln!(
                out,
                "{name:<20} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
                s.p50, s.p90, s.p99, s.p999, s.max
            );
        }
        let stage_order = [
            ("source_queue", "  source queue"),
            ("produce", "  decode/render"),
            ("grab", "  grab and send"),
            ("frame_transport", "  frame transport"),
            ("vision", "  vision"),
            ("control", "  control"),
            ("command_transport", "  command transport"),
        ];
        for (key, label) in stage_order {
            if let Some(s) = self.latency_us.stages.get(key) {
                let _ = writeln!(
                    out,
                    "{label:<20} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
                    s.p50, s.p90, s.p99, s.p999, s.max
                );
            }
        }
        if let Some(s) = &self.latency_us.capture_to_tracks {
            let _ = writeln!(
                out,
                "{:<20} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
                "capture -> tracks", s.p50, s.p90, s.p99, s.p999, s.max
            );
        }
        let _ = writeln!(
            out,
            "{:<22} {:>9}  {:<16} exit",
            "process", "pid", "scheduling"
        );
        for p in &self.processes {
            let _ = writeln!(
                out,
                "{:<22} {:>9}  {:<16} {}",
                p.name, p.pid, p.scheduling, p.exit
            );
        }
        out
    }
}

/// `unix_ns` as RFC 3339 UTC with milliseconds, `2026-12-17T15:14:16.123Z` (the civil date
/// from the day count, after Howard Hinnant's `civil_from_days`).
pub fn utc_text(unix_ns: u64) -> String {
    let secs = unix_ns / 1_000_000_000;
    let millis = (unix_ns / 1_000_000) % 1000;
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{millis:03}Z",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_text_is_rfc_3339() {
        assert_eq!(utc_text(0), "1970-01-01T00:00:00.000Z");
        // `date -u -d @1797520456.789 +%FT%T.%3NZ`
        assert_eq!(
            utc_text(1_797_520_456_789_000_000),
            "2026-12-17T15:14:16.789Z"
        );
        assert_eq!(
            utc_text(951_782_400_000_000_000),
            "2000-02-29T00:00:00.000Z"
        );
    }

    /// A pipeline's service that saw frames 0..n, published `published` of them.
    fn run(label: &str, n: u64, published: u64, skipped: u64) -> ServiceRun {
        let mut stats = ServiceStats::new(label);
        stats.received = published;
        stats.published = published;
        stats.skipped = skipped;
        stats.first_sequence = Some(0);
        stats.last_sequence = Some(n - 1);
        stats.ended = true;
        ServiceRun {
            label: label.into(),
            incarnations: vec![stats],
            restart_ms: Vec::new(),
            failed: false,
            source_failed: false,
        }
    }

    /// The report of a 4 s run of `services`, each one process that exited well.
    fn report(config: &PipelineConfig, services: &[ServiceRun]) -> Report {
        let processes = services
            .iter()
            .map(|s| ProcessRecord {
                name: s.label.clone(),
                pid: 1,
                exit: "ok".into(),
                scheduling: String::new(),
            })
            .collect();
        Report::build(config, services, processes, Duration::from_secs(4))
    }

    #[test]
    fn frames_whose_tracks_another_pipeline_skipped_are_skipped_at_control_not_lost() {
        // A tight robot framing from the master pipeline's tracks: its own 100 frames all
        // reached its vision; the master skipped 4, so 96 tracks came and 96 commands went.
        let text = "camera = \"tight\"\n[source]\nuri = \"sim\"\nwidth = 64\nheight = 36\nfps = 25\n[control]\nmode = \"policy\"\npolicy_path = \"t.policy\"\npolicy_tracks_camera = \"master\"\n";
        let config = PipelineConfig::parse(text, std::path::Path::new("t.toml")).unwrap();
        let build = |control_skipped: u64| {
            let services = [
                run("pitchcam-grabber", 100, 100, 0),
                run("pitchcam-vision", 100, 100, 0),
                run("pitchcam-control", 100, 96, control_skipped),
                run("pitchcam-camera", 100, 96, 0),
            ];
            report(&config, &services)
        };
        let r = build(4);
        let control = r.stages.iter().find(|s| s.stage == "control").unwrap();
        assert_eq!((control.skipped, control.lost), (4, 0), "{control:?}");
        assert_eq!(r.frames.unaccounted, 0, "{:?}", r.frames);
        assert_eq!(r.outcome, "ok");
        // Had control not counted them, they would be lost, and the run a recovery.
        let r = build(0);
        let control = r.stages.iter().find(|s| s.stage == "control").unwrap();
        assert_eq!((control.skipped, control.lost), (0, 4), "{control:?}");
        assert_eq!(r.outcome, "recovered");
    }

    #[test]
    fn a_control_on_its_own_pipelines_messages_adds_no_skips_of_its_own() {
        // Imitating, control counts the gaps its upstream left (vision's losses, its own
        // buffer's overflow) as skipped on its board: they are counted where they were made.
        let text =
            "camera = \"main\"\n[source]\nuri = \"sim\"\nwidth = 64\nheight = 36\nfps = 25\n";
        let config = PipelineConfig::parse(text, std::path::Path::new("m.toml")).unwrap();
        let mut vision = run("pitchcam-vision", 100, 98, 0);
        vision.incarnations[0].received = 100;
        let services = [
            run("pitchcam-grabber", 100, 100, 0),
            vision,
            run("pitchcam-control", 100, 98, 2),
            run("pitchcam-camera", 100, 98, 0),
        ];
        let r = report(&config, &services);
        let control = r.stages.iter().find(|s| s.stage == "control").unwrap();
        assert_eq!((control.skipped, control.lost), (0, 0), "{control:?}");
        assert_eq!(r.frames.unaccounted, 0, "{:?}", r.frames);
    }
}
