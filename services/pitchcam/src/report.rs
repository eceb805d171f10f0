//! The run report: counters and latency percentiles of a pipeline run, as JSON and as the
//! table `pitchcam run` prints.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::Duration;

use pitchcam_runtime::{LatencySummary, PipelineConfig, ServiceStats};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessRecord {
    pub name: String,
    pub pid: u32,
    /// `ok`, or `error: ...` naming what went wrong.
    pub exit: String,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameCounts {
    pub published: u64,
    pub features: u64,
    pub commands: u64,
    /// Frames a worker never processed because a newer one had arrived.
    pub skipped: u64,
    /// Frames vision refused as malformed (wrong size, unknown pixel format): with `features`
    /// and `skipped`, every frame vision saw.
    pub rejected: u64,
    /// Frames whose command came later than the budget after capture.
    pub over_budget: u64,
    /// Commands the camera process received.
    pub commands_received: u64,
    /// Sequence gaps the camera process saw (frames skipped upstream, or commands lost).
    pub camera_gaps: u64,
    /// Frames of the robot's own view the camera process rendered (`camera_head.render_view`).
    pub robot_views: u64,
    /// The robot's view frames its vision worker processed, and skipped for a newer one.
    #[serde(default)]
    pub robot_features: u64,
    #[serde(default)]
    pub robot_skipped: u64,
    /// Robot views control registered to the demonstrator's frame (anchored imitation).
    #[serde(default)]
    pub anchors: u64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StageLatencies {
    pub capture_to_features: LatencySummary,
    pub capture_to_command: LatencySummary,
    /// Where the time goes, stage by stage: `produce` (decode or render), `grab` (the
    /// grabber's write and send; for a video, its decode too), `frame_transport`, `vision`,
    /// `control` (with the features' transport) and `command_transport`.
    pub stages: BTreeMap<String, LatencySummary>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub frames: FrameCounts,
    pub budget_us: u64,
    pub latency_us: StageLatencies,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    pub camera: String,
    pub source: String,
    pub duration_secs: f64,
    /// Where the simulated head ended, when the camera process reported it.
    pub final_head: BTreeMap<String, f64>,
    pub processes: Vec<ProcessRecord>,
}

fn sum(stats: Option<&Vec<ServiceStats>>, field: impl Fn(&ServiceStats) -> u64) -> u64 {
    stats.map_or(0, |v| v.iter().map(field).sum())
}

impl Report {
    pub fn build(
        config: &PipelineConfig,
        by_service: &BTreeMap<String, Vec<ServiceStats>>,
        processes: Vec<ProcessRecord>,
        elapsed: Duration,
    ) -> Self {
        let grabber = by_service.get("pitchcam-grabber");
        let vision = by_service.get("pitchcam-vision");
        let control = by_service.get("pitchcam-control");
        let camera = by_service.get("pitchcam-camera");
        let robot_vision = by_service.get(crate::supervise::ROBOT_VISION);
        // The camera incarnation that saw most frames speaks for the latency.
        let camera_main = camera.and_then(|v| v.iter().max_by_key(|s| s.received));
        let latency = |key: &str| {
            camera_main
                .and_then(|s| s.latency_us.get(key).copied())
                .unwrap_or_default()
        };
        let extra = |key: &str| {
            grabber
                .and_then(|v| v.first())
                .and_then(|s| s.extra.get(key).copied())
        };
        Self {
            frames: FrameCounts {
                published: sum(grabber, |s| s.published),
                features: sum(vision, |s| s.published),
                commands: sum(control, |s| s.published),
                // Vision is the one worker that takes the newest frame and drops older ones; a
                // gap downstream of it is the same frame again, not a second skip.
                skipped: sum(vision, |s| s.skipped),
                rejected: sum(vision, |s| s.rejected),
                over_budget: sum(camera, |s| s.over_budget),
                commands_received: sum(camera, |s| s.received),
                camera_gaps: sum(camera, |s| s.skipped),
                robot_views: sum(camera, |s| s.published),
                robot_features: sum(robot_vision, |s| s.published),
                robot_skipped: sum(robot_vision, |s| s.skipped),
                anchors: sum(control, |s| {
                    s.extra.get("anchors").copied().unwrap_or(0.0) as u64
                }),
            },
            budget_us: config.budget_us,
            latency_us: StageLatencies {
                capture_to_features: latency("capture_to_features"),
                capture_to_command: latency("capture_to_command"),
                stages: camera_main
                    .map(|s| {
                        s.latency_us
                            .iter()
                            .filter_map(|(k, v)| {
                                k.strip_prefix("stage_").map(|name| (name.to_owned(), *v))
                            })
                            .collect()
                    })
                    .unwrap_or_default(),
            },
            width: extra("width").map_or(config.source.width.unwrap_or(0), |w| w as u32),
            height: extra("height").map_or(config.source.height.unwrap_or(0), |h| h as u32),
            fps: extra("fps").or(config.source.fps).unwrap_or(0.0),
            camera: config.camera.clone(),
            source: config.source.uri.clone(),
            duration_secs: (elapsed.as_secs_f64() * 1000.0).round() / 1000.0,
            final_head: camera_main.map(|s| s.extra.clone()).unwrap_or_default(),
            processes,
        }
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
        let _ = writeln!(
            out,
            "frames: {} published, {} features, {} commands ({} received), {} skipped, {} rejected, {} over budget",
            f.published,
            f.features,
            f.commands,
            f.commands_received,
            f.skipped,
            f.rejected,
            f.over_budget
        );
        if f.robot_views > 0 {
            let _ = writeln!(
                out,
                "robot view: {} rendered, {} features, {} skipped, {} registered to the frame",
                f.robot_views, f.robot_features, f.robot_skipped, f.anchors
            );
        }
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
        let _ = writeln!(out, "{:<22} {:>9}  exit", "process", "pid");
        for p in &self.processes {
            let _ = writeln!(out, "{:<22} {:>9}  {}", p.name, p.pid, p.exit);
        }
        out
    }
}
