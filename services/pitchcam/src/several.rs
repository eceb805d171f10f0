//! Several cameras in one run: one supervisor per pipeline (each its own camera id, source,
//! topics, lock, processes and report), each on its own thread, so that a camera whose
//! source fails ends alone while the others go on. One metrics page shows every camera
//! (each sample labelled with its `camera`), the status shows a line per camera, and the
//! run's report has a section per camera.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde::Serialize;

use crate::report::{EXIT_FAILED, Report};
use crate::status_line::StatusLine;
use crate::supervise::{RunOptions, Scraper, SuperviseError, Supervisor};
use crate::supervise_director::{DirectorRun, RecordingRun};
use pitchcam_runtime::PipelineConfig;
use pitchcam_runtime::start_gate::StartGate;

/// One camera's part of the run.
#[derive(Debug, Serialize)]
pub struct CameraRun {
    pub camera: String,
    /// Its report, or why its pipeline could not run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub report: Option<Report>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// The run of several cameras.
#[derive(Debug, Serialize)]
pub struct SeveralReport {
    /// The worst camera's: `ok`, `recovered` or `failed`.
    pub outcome: String,
    /// The worst camera's exit code.
    pub exit_code: u8,
    pub cameras: Vec<CameraRun>,
    /// The director, when the run had one (`--director`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub director: Option<DirectorRun>,
    /// The programme's recording, when the run made one (`--record-programme`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub programme_recording: Option<RecordingRun>,
}

/// The director a run starts beside its pipelines.
#[derive(Debug, Clone)]
pub struct DirectorSetup {
    pub config: std::path::PathBuf,
    pub programme_log: Option<std::path::PathBuf>,
    /// Record the programme (the picture of the camera on air) here.
    pub record: Option<std::path::PathBuf>,
}

impl SeveralReport {
    pub fn table(&self) -> String {
        let mut out = String::new();
        for c in &self.cameras {
            match (&c.report, &c.error) {
                (Some(r), _) => out.push_str(&r.table()),
                (None, Some(e)) => out.push_str(&format!("camera {}: error: {e}\n", c.camera)),
                (None, None) => {}
            }
            out.push('\n');
        }
        if let Some(d) = &self.director {
            out.push_str(&d.table());
        }
        if let Some(r) = &self.programme_recording {
            out.push_str(&r.table());
        }
        out.push_str(&format!(
            "cameras: {}; outcome {} (exit {})\n",
            self.cameras.len(),
            self.outcome,
            self.exit_code
        ));
        out
    }
}

/// Runs every pipeline to its end; serves their metrics together at `metrics` when given,
/// and for `linger` after the end.
pub fn run(
    configs: Vec<PipelineConfig>,
    options: &RunOptions,
    metrics: Option<std::net::SocketAddr>,
    linger: Duration,
    director: Option<&DirectorSetup>,
) -> SeveralReport {
    let mut runs: Vec<CameraRun> = Vec::new();
    let last: Arc<Mutex<BTreeMap<String, String>>> = Arc::default();
    let (stop_director, director_stop) = crossbeam::channel::bounded::<()>(1);
    let (stop_recorder, recorder_stop) = crossbeam::channel::bounded::<()>(1);
    let recording = director.and_then(|d| d.record.clone());
    // Their frames begin together, once every pipeline is ready (each grabber holds until
    // then), rather than each as soon as it is: a camera's first frames do not meet the next
    // cameras' start-up on the cores.
    let mut options = options.clone();
    if configs.len() > 1 {
        options.start_gate = Some(Arc::new(StartGate::new(configs.len())));
    }
    let options = &options;
    type Results = Vec<(String, Result<Report, SuperviseError>)>;
    let (results, server, (director_run, recording_run)): (Results, _, _) = std::thread::scope(
        |scope| {
            let director_thread = director.map(|d| {
                let director_stop = director_stop.clone();
                std::thread::Builder::new()
                    .name("supervise-director".into())
                    .spawn_scoped(scope, move || {
                        crate::supervise_director::run(
                            &options.bin_dir,
                            &d.config,
                            d.programme_log.as_deref(),
                            &director_stop,
                        )
                    })
            });
            let recorder_thread = recording.map(|out| {
                let (recorder_stop, configs) = (recorder_stop.clone(), configs.clone());
                std::thread::Builder::new()
                    .name("supervise-recorder".into())
                    .spawn_scoped(scope, move || {
                        crate::supervise_director::record_programme(
                            &options.bin_dir,
                            &configs,
                            &out,
                            &recorder_stop,
                        )
                    })
            });
            // Each supervisor is made and run on its own thread (its children's death signal
            // follows the thread that starts them); it hands its scraper back first.
            let (ready_tx, ready) = crossbeam::channel::bounded(configs.len());
            let mut handles = Vec::new();
            for mut config in configs {
                let camera = config.camera.clone();
                // One page for them all, served here.
                config.metrics.listen = None;
                let (last, ready_tx) = (Arc::clone(&last), ready_tx.clone());
                let spawned = std::thread::Builder::new()
                    .name(format!("supervise-{camera}"))
                    .spawn_scoped(scope, move || {
                        let supervisor = match Supervisor::new(config, options.clone()) {
                            Ok(s) => s.without_status_line(),
                            Err(e) => {
                                // The others are not held for a camera that cannot start.
                                if let Some(gate) = &options.start_gate
                                    && let Err(e) = gate.arrived()
                                {
                                    tracing::error!(error = %e, "cannot let the run's cameras go");
                                }
                                let _ = ready_tx.send(None);
                                return Err(e);
                            }
                        };
                        let _ =
                            ready_tx.send(Some((supervisor.camera_name(), supervisor.scraper())));
                        let result = supervisor.run();
                        if let Ok(r) = &result
                            && let Ok(page) = crate::metrics::render(r)
                            && let Ok(mut l) = last.lock()
                        {
                            l.insert(r.camera.clone(), page);
                        }
                        result
                    });
                if spawned.is_err()
                    && let Some(gate) = &options.start_gate
                    && let Err(e) = gate.arrived()
                {
                    tracing::error!(error = %e, "cannot let the run's cameras go");
                }
                handles.push((camera, spawned));
            }
            drop(ready_tx);
            // Each thread says once (a thread that could not start says nothing).
            let started = handles.iter().filter(|(_, h)| h.is_ok()).count();
            let scrapers: Vec<(String, Scraper)> = ready.iter().take(started).flatten().collect();
            // One status line per camera; a camera whose supervisor has stopped answering has
            // ended (its report is in the table at the end).
            let status = {
                let scrapers = scrapers.clone();
                StatusLine::start(move || {
                    Some(
                        scrapers
                            .iter()
                            .map(|(camera, s)| match s.status() {
                                Some(line) => format!("camera {camera}: {line}"),
                                None => format!("camera {camera}: ended, or not answering"),
                            })
                            .collect(),
                    )
                })
            };
            let server = metrics.and_then(|addr| {
            let last = Arc::clone(&last);
            let count = scrapers.len();
            match crate::metrics::MetricsServer::start(addr, move |reply| {
                let pages: Vec<(String, String)> = scrapers
                    .iter()
                    .filter_map(|(camera, s)| {
                        let ended = last.lock().ok().and_then(|l| l.get(camera).cloned());
                        ended.or_else(|| s.scrape()).map(|p| (camera.clone(), p))
                    })
                    .collect();
                reply.send(merge_pages(&pages)).is_ok()
            }) {
                Ok(server) => {
                    tracing::info!(addr = %server.addr, cameras = count, "serving metrics at /metrics");
                    Some(server)
                }
                Err(e) => {
                    tracing::error!(error = %e, "cannot serve the metrics");
                    None
                }
            }
        });
            let results = handles
                .into_iter()
                .map(|(camera, handle)| {
                    let result = match handle {
                        Ok(h) => h.join().unwrap_or_else(|_| {
                            Err(SuperviseError::Panicked {
                                camera: camera.clone(),
                            })
                        }),
                        Err(e) => Err(SuperviseError::Thread(e)),
                    };
                    (camera, result)
                })
                .collect();
            status.stop();
            let _ = stop_director.send(());
            let _ = stop_recorder.send(());
            let recording_run = recorder_thread.map(|t| match t {
                Ok(h) => h.join().unwrap_or_else(|_| RecordingRun {
                    error: Some("its supervising thread panicked".into()),
                    ..RecordingRun::default()
                }),
                Err(e) => RecordingRun {
                    error: Some(format!("cannot start its supervising thread: {e}")),
                    ..RecordingRun::default()
                },
            });
            let director_run = director_thread.map(|t| match t {
                Ok(h) => h.join().unwrap_or_else(|_| DirectorRun {
                    error: Some("its supervising thread panicked".into()),
                    ..DirectorRun::default()
                }),
                Err(e) => DirectorRun {
                    error: Some(format!("cannot start its supervising thread: {e}")),
                    ..DirectorRun::default()
                },
            });
            (results, server, (director_run, recording_run))
        },
    );
    if let Some(server) = server {
        if !linger.is_zero() {
            tracing::info!(
                linger = linger.as_secs_f64(),
                "serving the run's last metrics"
            );
            std::thread::sleep(linger);
        }
        server.stop();
    }
    for (camera, result) in results {
        runs.push(match result {
            Ok(report) => CameraRun {
                camera,
                report: Some(report),
                error: None,
            },
            Err(e) => CameraRun {
                camera,
                report: None,
                error: Some(e.to_string()),
            },
        });
    }
    let exit_code = runs
        .iter()
        .map(|r| r.report.as_ref().map_or(EXIT_FAILED, |r| r.exit_code))
        .max()
        .unwrap_or(EXIT_FAILED);
    let outcome = if runs
        .iter()
        .any(|r| r.report.as_ref().is_none_or(|r| r.outcome == "failed"))
    {
        "failed"
    } else if runs
        .iter()
        .any(|r| r.report.as_ref().is_some_and(|r| r.outcome == "recovered"))
    {
        "recovered"
    } else {
        "ok"
    };
    SeveralReport {
        outcome: outcome.into(),
        exit_code,
        cameras: runs,
        director: director_run,
        programme_recording: recording_run,
    }
}

/// One OpenMetrics page of several cameras' pages: each metric family once, with every
/// camera's samples, each labelled `camera="..."`; one `# EOF`.
pub fn merge_pages(pages: &[(String, String)]) -> String {
    // Family name -> its metadata lines, and its samples in camera order.
    let mut order: Vec<String> = Vec::new();
    let mut families: BTreeMap<String, (Vec<String>, Vec<String>)> = BTreeMap::new();
    for (camera, page) in pages {
        let mut current = String::new();
        for line in page.lines() {
            if line == "# EOF" || line.is_empty() {
                continue;
            }
            if let Some(meta) = line.strip_prefix("# ") {
                // "# TYPE name type", "# HELP name text", "# UNIT name unit".
                let mut words = meta.splitn(3, ' ');
                let (_, name) = (words.next(), words.next().unwrap_or_default());
                current = name.to_owned();
                let entry = families.entry(current.clone()).or_insert_with(|| {
                    order.push(current.clone());
                    (Vec::new(), Vec::new())
                });
                if !entry.0.iter().any(|l| l == line) {
                    entry.0.push(line.to_owned());
                }
                continue;
            }
            let labelled = label_sample(line, camera);
            families
                .entry(current.clone())
                .or_insert_with(|| {
                    order.push(current.clone());
                    (Vec::new(), Vec::new())
                })
                .1
                .push(labelled);
        }
    }
    let mut out = String::new();
    for name in order {
        if let Some((meta, samples)) = families.get(&name) {
            for l in meta.iter().chain(samples) {
                out.push_str(l);
                out.push('\n');
            }
        }
    }
    out.push_str("# EOF\n");
    out
}

/// `name{a="b"} 1` as `name{camera="c",a="b"} 1`; `name 1` as `name{camera="c"} 1`.
fn label_sample(line: &str, camera: &str) -> String {
    let label = format!(
        "camera=\"{}\"",
        camera.replace('\\', "\\\\").replace('"', "\\\"")
    );
    let name_end = line.find(['{', ' ']).unwrap_or(line.len());
    let (name, rest) = line.split_at(name_end);
    match rest.strip_prefix('{') {
        Some(inner) if inner.starts_with('}') => format!("{name}{{{label}{inner}"),
        Some(inner) => format!("{name}{{{label},{inner}"),
        None => format!("{name}{{{label}}}{rest}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pages_merge_into_one_family_each_with_every_cameras_samples_labelled() {
        let a = "# HELP pitchcam_frames_published Frames.\n# TYPE pitchcam_frames_published counter\npitchcam_frames_published_total 10\n# TYPE pitchcam_stage_lost gauge\npitchcam_stage_lost{stage=\"vision\"} 0\n# EOF\n";
        let b = a.replace(" 10\n", " 20\n");
        let page = merge_pages(&[("cam1".into(), a.into()), ("cam2".into(), b)]);
        assert_eq!(
            page,
            "# HELP pitchcam_frames_published Frames.\n# TYPE pitchcam_frames_published counter\npitchcam_frames_published_total{camera=\"cam1\"} 10\npitchcam_frames_published_total{camera=\"cam2\"} 20\n# TYPE pitchcam_stage_lost gauge\npitchcam_stage_lost{camera=\"cam1\",stage=\"vision\"} 0\npitchcam_stage_lost{camera=\"cam2\",stage=\"vision\"} 0\n# EOF\n"
        );
    }
}
