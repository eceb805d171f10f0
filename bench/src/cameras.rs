//! Cameras per machine: N pipelines at once (one `pitchcam run` with a configuration per
//! camera: each its own camera id, lock, processes and report section), each fed by a `raw:` source (the same clip, rendered once by
//! the simulator and held in memory, delivered at the frame rate as a capture card would), so
//! that nothing but the pipelines works on the cores. Per camera: capture to command, the
//! share within budget, what was skipped, and the CPU its processes used. In the same run, a
//! frame copy at the frame rate on the bench's own thread: the floor of touching a frame
//! once, under the same load.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use opencv::core::{CV_8UC3, Mat, MatTraitConstManual, Scalar};
use pitchcam_messages::PixelFormat;
use pitchcam_runtime::LatencyHistogram;
use pitchcam_sim::{SimConfig, SimFeed};
use serde::Serialize;

#[derive(Debug, Clone, clap::Args)]
pub struct CamerasArgs {
    /// Pipelines run at once (1..=8).
    #[arg(long, default_value_t = 1)]
    pub count: u32,
    /// Frame size WIDTHxHEIGHT.
    #[arg(long, default_value = "1920x1080")]
    pub size: String,
    /// Frames per second.
    #[arg(long, default_value_t = 50.0)]
    pub fps: f64,
    /// Seconds each pipeline runs.
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    /// Frames in the clip each raw source loops (rendered once by the simulator).
    #[arg(long, default_value_t = 50)]
    pub clip_frames: u32,
    /// The latency budget, microseconds.
    #[arg(long, default_value_t = 10_000)]
    pub budget_us: u64,
    /// The clip's pixel format: bgr, or nv12 or uyvy published as they lie
    /// (source.pixel_format = "source").
    #[arg(long, default_value = "bgr", value_parser = PixelFormat::from_name)]
    pub pixel_format: PixelFormat,
    /// Runs each pipeline's command path (grabber, vision, control, camera) under
    /// SCHED_FIFO at this priority (1..=99; `priority.command_path_fifo`, which needs
    /// CAP_SYS_NICE or RLIMIT_RTPRIO); 0 keeps the shipped nice levels.
    #[arg(long, default_value_t = 0)]
    pub command_path_fifo: u32,
    /// Keeps every core out of idle states slower than this to wake from, microseconds,
    /// while the run lasts (0..=1000000; `priority.cpu_dma_latency_us`, which needs root);
    /// unset: the cores as they are.
    #[arg(long)]
    pub cpu_dma_latency_us: Option<u32>,
    /// When each camera's frames arrive in the frame interval: `aligned` (all at once, as
    /// genlocked cameras deliver: the worst case), `spread` (camera i at i/N of the
    /// interval) or `free` (wherever each source happens to start; `source.frame_phase_us`).
    #[arg(long, default_value = "aligned", value_parser = ["aligned", "spread", "free"])]
    pub phase: String,
    /// Write the results as JSON to this file (before anything is printed).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Keep the run's folder (the clip, each camera's configuration, the run's report and
    /// log, and each camera's latency CSV, a line per frame) and say where it is, instead of
    /// removing it.
    #[arg(long)]
    pub keep_run: bool,
}

#[derive(Debug, Serialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
}

#[derive(Debug, Serialize)]
pub struct CameraResult {
    pub camera: String,
    /// Where in the frame interval its frames arrive, microseconds (none: `free`).
    pub frame_phase_us: Option<u64>,
    pub capture_to_command_us: Percentiles,
    /// Where that time went: each stage of the run's report (`grab`: the card's delivery
    /// instant to the frame's send; `produce`: the frame's write into its sample, within
    /// `grab`), p50 and p99.
    pub stages_us: std::collections::BTreeMap<String, MedianAndP99>,
    /// Frames whose command came within the budget, of those the card delivered (published,
    /// and dropped at the source).
    pub within_budget_share: f64,
    /// Frames vision skipped for a newer one, and frames never commanded for any reason.
    pub skipped: u64,
    /// Which frames vision skipped: the first and last sequence of each run (as the run's
    /// report lists them).
    pub skipped_runs: Vec<[u64; 2]>,
    pub never_commanded: u64,
    /// Frames the card delivered that its grabber did not get to (stopped, or starved of a
    /// core): never published.
    pub dropped_at_source: u64,
    /// How long its grabber held, ready, at the run's start gate until every camera was
    /// (none with one camera).
    pub held_at_start_ms: Option<f64>,
    /// CPU time of the camera's processes over the run's length (1.0: one core).
    pub cpu_share: f64,
    pub cpu_share_by_process: std::collections::BTreeMap<String, f64>,
    pub published: u64,
    pub outcome: String,
}

#[derive(Debug, Serialize)]
pub struct MedianAndP99 {
    pub p50: f64,
    pub p99: f64,
}

#[derive(Debug, Serialize)]
pub struct CamerasResult {
    pub count: u32,
    pub width: u32,
    pub height: u32,
    pub pixel_format: &'static str,
    pub fps: f64,
    pub seconds: f64,
    pub budget_us: u64,
    /// The command path's SCHED_FIFO priority asked for (0: none, the shipped nice levels).
    pub command_path_fifo: u32,
    /// The cores' idle states held to this wake-up latency, microseconds (none: as they
    /// are; whether the kernel granted it is in each camera's run report).
    pub cpu_dma_latency_us: Option<u32>,
    /// `aligned`, `spread` or `free` (`--phase`).
    pub phase: String,
    pub cameras: Vec<CameraResult>,
    /// A BGR frame copied on the bench's thread at the frame rate, during the run.
    pub frame_copy_us: MedianAndP99,
    /// Each camera's capture to command p99 over the copy's p50.
    pub p99_over_copy_p50: Vec<f64>,
}

fn parse_size(text: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = text
        .split_once('x')
        .context("--size: expected WIDTHxHEIGHT")?;
    let (w, h): (u32, u32) = (w.parse()?, h.parse()?);
    if !(16..=8192).contains(&w) || !(16..=8192).contains(&h) || w % 2 != 0 || h % 2 != 0 {
        bail!("--size {text}: each side must be even and within 16..=8192");
    }
    Ok((w, h))
}

fn check(args: &CamerasArgs) -> anyhow::Result<()> {
    if !(1..=8).contains(&args.count) {
        bail!("--count {}: must be within 1..=8", args.count);
    }
    if !(args.fps.is_finite() && args.fps > 0.0 && args.fps <= 240.0) {
        bail!("--fps {}: must be within (0, 240]", args.fps);
    }
    if !(args.seconds.is_finite() && args.seconds >= 1.0 && args.seconds <= 3600.0) {
        bail!("--seconds {}: must be within 1..=3600", args.seconds);
    }
    if !(1..=1000).contains(&args.clip_frames) {
        bail!(
            "--clip-frames {}: must be within 1..=1000",
            args.clip_frames
        );
    }
    if !(1..=10_000_000).contains(&args.budget_us) {
        bail!(
            "--budget-us {}: must be within 1..=10000000",
            args.budget_us
        );
    }
    if let Some(us) = args.cpu_dma_latency_us
        && us > pitchcam_runtime::config::MAX_CPU_DMA_LATENCY_US
    {
        bail!(
            "--cpu-dma-latency-us {us}: must be within 0..={}",
            pitchcam_runtime::config::MAX_CPU_DMA_LATENCY_US
        );
    }
    if args.command_path_fifo > 99 {
        bail!(
            "--command-path-fifo {}: must be 0 (none) or within 1..=99",
            args.command_path_fifo
        );
    }
    Ok(())
}

/// Renders the clip the raw sources loop: the simulator's main camera, frame after frame, in
/// `format`.
fn write_clip(
    path: &Path,
    (w, h): (u32, u32),
    fps: f64,
    frames: u32,
    format: PixelFormat,
) -> anyhow::Result<()> {
    let mut feed = SimFeed::new(&SimConfig::new(w, h, fps, 1))?;
    let mut frame = Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC3, Scalar::all(0.0))?;
    let mut picture = Mat::default();
    let mut out = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?,
    );
    for i in 0..frames {
        feed.render(u64::from(i), &mut frame)?;
        pitchcam_messages::from_bgr(&frame, format, &mut picture)?;
        out.write_all(picture.data_bytes()?)?;
    }
    out.flush()?;
    Ok(())
}

/// Camera `i`'s frame phase (`--phase`), microseconds into the frame interval.
fn frame_phase_us(i: u32, args: &CamerasArgs) -> Option<u64> {
    let interval_us = 1e6 / args.fps;
    match args.phase.as_str() {
        "aligned" => Some(0),
        "spread" => Some((interval_us * f64::from(i) / f64::from(args.count)).floor() as u64),
        _ => None,
    }
}

fn pipeline_config(
    camera: &str,
    clip: &Path,
    w: u32,
    h: u32,
    phase_us: Option<u64>,
    latency_csv: Option<&Path>,
    args: &CamerasArgs,
) -> String {
    let frames = (args.seconds * args.fps).round() as u64;
    let phase = phase_us.map_or(String::new(), |us| format!("frame_phase_us = {us}\n"));
    let latency_csv = latency_csv.map_or(String::new(), |p| {
        format!("latency_csv = \"{}\"\n", p.display())
    });
    format!(
        r#"# pitchcam bench cameras: one camera's pipeline (the command path only: no tracking).
camera = "{camera}"
budget_us = {budget}
[source]
uri = "raw:{clip}"
width = {w}
height = {h}
fps = {fps}
frames = {frames}
pixel_format = "{pixels}"
{phase}[control]
inverse_model = "hand"
mode = "flow"
[tracking]
enabled = false
[camera_head]
report_interval_secs = 0.0
{latency_csv}[priority]
command_path_fifo = {fifo}
{wake}"#,
        fifo = args.command_path_fifo,
        wake = args
            .cpu_dma_latency_us
            .map_or(String::new(), |us| format!("cpu_dma_latency_us = {us}\n")),
        budget = args.budget_us,
        clip = clip.display(),
        fps = args.fps,
        pixels = if args.pixel_format == PixelFormat::Bgr8 {
            "bgr"
        } else {
            "source"
        },
    )
}

pub fn run(args: &CamerasArgs) -> anyhow::Result<()> {
    check(args)?;
    let (w, h) = parse_size(&args.size)?;
    let dir = tempfile::Builder::new()
        .prefix("pitchcam-cameras-")
        .tempdir()?;
    let clip = dir
        .path()
        .join(format!("clip.{}", args.pixel_format.name()));
    write_clip(&clip, (w, h), args.fps, args.clip_frames, args.pixel_format)?;
    let exe = std::env::current_exe().context("cannot find the pitchcam binary")?;
    let id = std::process::id();
    // One run, one supervisor per camera (`pitchcam run --config A --config B ...`).
    let mut command = Command::new(&exe);
    command.arg("run");
    let mut names = Vec::new();
    for i in 0..args.count {
        let camera = format!("bench{id}cam{i}");
        let config = dir.path().join(format!("{camera}.toml"));
        let phase = frame_phase_us(i, args);
        // A kept run keeps each frame's latencies too (the camera process's recorder thread
        // writes them, off the command path).
        let csv = dir.path().join(format!("{camera}-latency.csv"));
        let csv = args.keep_run.then_some(csv.as_path());
        std::fs::write(
            &config,
            pipeline_config(&camera, &clip, w, h, phase, csv, args),
        )?;
        command.arg("--config").arg(&config);
        names.push((camera, phase));
    }
    let report = dir.path().join("report.json");
    let log_path = dir.path().join("run.log");
    let mut child = command
        .arg("--report")
        .arg(&report)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log_path)?)
        .spawn()
        .context("cannot start pitchcam run")?;
    // The floor, under the same load: a frame copied at the frame rate while they run.
    let src = vec![7u8; w as usize * h as usize * 3];
    let mut dst = vec![0u8; src.len()];
    let mut copy = LatencyHistogram::new();
    let interval = Duration::from_secs_f64(1.0 / args.fps);
    let started = Instant::now();
    let mut next = started;
    loop {
        let t = pitchcam_runtime::monotonic_ns();
        dst.copy_from_slice(&src);
        std::hint::black_box(&mut dst);
        copy.record_between(t, pitchcam_runtime::monotonic_ns());
        next += interval;
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
        if child.try_wait()?.is_some() {
            break;
        }
    }
    let copy_summary = copy.summary();
    let status = child.wait()?;
    let Ok(text) = std::fs::read_to_string(&report) else {
        // The run's folder is kept for its log.
        let kept = dir.keep();
        bail!(
            "no report ({status}); the run's log is {}",
            kept.join("run.log").display()
        );
    };
    let all: serde_json::Value = serde_json::from_str(&text)?;
    let mut cameras = Vec::new();
    for (camera, frame_phase_us) in names {
        // One camera's run reports it alone; several runs' report has a section each.
        let r = if all["cameras"].is_null() {
            &all
        } else {
            let section = all["cameras"]
                .as_array()
                .and_then(|c| c.iter().find(|c| c["camera"] == camera.as_str()))
                .with_context(|| format!("camera {camera}: not in the run's report"))?;
            if section["report"].is_null() {
                bail!("camera {camera}: {}", section["error"]);
            }
            &section["report"]
        };
        let latency = &r["latency_us"]["capture_to_command"];
        let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
        let duration = f(&r["duration_secs"]).max(1e-9);
        let cpu: std::collections::BTreeMap<String, f64> = r["cpu_secs"]
            .as_object()
            .map(|m| {
                m.iter()
                    .map(|(k, v)| (k.clone(), (f(v) / duration * 1000.0).round() / 1000.0))
                    .collect()
            })
            .unwrap_or_default();
        cameras.push(CameraResult {
            camera,
            frame_phase_us,
            capture_to_command_us: Percentiles {
                p50: f(&latency["p50"]),
                p99: f(&latency["p99"]),
                p999: f(&latency["p999"]),
            },
            stages_us: r["latency_us"]["stages"]
                .as_object()
                .map(|m| {
                    m.iter()
                        .filter(|(stage, _)| *stage != "source_queue")
                        .map(|(stage, v)| {
                            let (p50, p99) = (f(&v["p50"]), f(&v["p99"]));
                            (stage.clone(), MedianAndP99 { p50, p99 })
                        })
                        .collect()
                })
                .unwrap_or_default(),
            within_budget_share: {
                // The run's share is of the frames published; a frame dropped at the source
                // got no command either.
                let published = f(&r["frames"]["published"]);
                let dropped = f(&r["frames"]["dropped_at_source"]).max(0.0);
                let share = f(&r["frames"]["within_budget_share"]) * published
                    / (published + dropped).max(1.0);
                (share * 10_000.0).round() / 10_000.0
            },
            skipped: r["frames"]["skipped"].as_u64().unwrap_or(0),
            skipped_runs: serde_json::from_value(r["frames"]["skipped_runs"].clone())
                .unwrap_or_default(),
            never_commanded: r["frames"]["never_commanded"].as_u64().unwrap_or(0),
            dropped_at_source: r["frames"]["dropped_at_source"].as_u64().unwrap_or(0),
            held_at_start_ms: r["held_at_start_ms"].as_f64(),
            cpu_share: (cpu.values().sum::<f64>() * 1000.0).round() / 1000.0,
            cpu_share_by_process: cpu,
            published: r["frames"]["published"].as_u64().unwrap_or(0),
            outcome: r["outcome"].as_str().unwrap_or("").to_owned(),
        });
    }
    let result = CamerasResult {
        count: args.count,
        width: w,
        height: h,
        pixel_format: args.pixel_format.name(),
        fps: args.fps,
        seconds: args.seconds,
        budget_us: args.budget_us,
        command_path_fifo: args.command_path_fifo,
        cpu_dma_latency_us: args.cpu_dma_latency_us,
        phase: args.phase.clone(),
        p99_over_copy_p50: cameras
            .iter()
            .map(|c| ((c.capture_to_command_us.p99 / copy_summary.p50) * 10.0).round() / 10.0)
            .collect(),
        cameras,
        frame_copy_us: MedianAndP99 {
            p50: copy_summary.p50,
            p99: copy_summary.p99,
        },
    };
    let text = serde_json::to_string_pretty(&result)?;
    crate::write_then_print(args.json.as_deref(), &text)?;
    if args.keep_run {
        let kept = dir.keep();
        tracing::info!(folder = %kept.display(), "the run's folder is kept");
    }
    Ok(())
}
