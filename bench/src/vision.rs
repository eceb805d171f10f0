//! Vision benchmark: `Vision::process` per frame on one OpenCV thread, on simulated frames of
//! a given size (the main camera following play), with the time of each of its steps, and, in
//! the same run, two baselines on the same frames: a plain frame copy and a BGR to HSV
//! conversion at full resolution (the first step of a naive full-resolution pass). With
//! `--pixel-format nv12` or `uyvy` each rendered frame is made a card's frame in that format
//! first (outside the timing), and vision reads it as it lies.

use std::path::PathBuf;
use std::time::Instant;

use opencv::core::{CV_8UC3, Mat, MatTraitConst, Scalar};
use opencv::imgproc;
use pitchcam_messages::PixelFormat;
use pitchcam_runtime::config::VisionConfig;
use pitchcam_runtime::{LatencyHistogram, LatencySummary};
use pitchcam_sim::{SimConfig, SimFeed};
use pitchcam_vision::{STEPS, Vision};
use serde::Serialize;

const WARMUP_FRAMES: u64 = 25;

#[derive(Debug, Clone, clap::Args)]
pub struct VisionArgs {
    /// Frame size WIDTHxHEIGHT.
    #[arg(long, default_value = "1920x1080", value_parser = pitchcam_runtime::parse_size)]
    pub size: (u32, u32),
    /// Frames measured (after 25 warm-up frames).
    #[arg(long, default_value_t = 500)]
    pub frames: u64,
    /// Per-frame target, milliseconds.
    #[arg(long, default_value_t = 3.0)]
    pub target_ms: f64,
    /// Simulator seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Pipeline configuration whose [vision] section to use (default: the built-in one).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The frames' pixel format: bgr, nv12 or uyvy (as a capture card's raw source publishes
    /// them with source.pixel_format = "source").
    #[arg(long, default_value = "bgr", value_parser = PixelFormat::from_name)]
    pub pixel_format: PixelFormat,
    /// Milliseconds of idle before every other frame (0..=1000; 0: none), as a paced
    /// camera's frames leave vision's core idle between them (13 at 50 fps, vision taking
    /// some 7): those frames are timed apart, as `after_idle`, and the rest back to back.
    #[arg(long, default_value_t = 0)]
    pub idle_ms: u64,
    /// Write the results as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
pub struct StepResult {
    pub step: &'static str,
    pub ms: LatencySummary,
}

#[derive(Debug, Serialize)]
pub struct VisionResult {
    pub width: u32,
    pub height: u32,
    pub pixel_format: &'static str,
    pub target_ms: f64,
    pub vision_ms: LatencySummary,
    pub over_target: u64,
    pub steps: Vec<StepResult>,
    pub frame_copy_ms: LatencySummary,
    pub full_resolution_hsv_ms: LatencySummary,
    /// Vision p50 over the full-resolution HSV conversion's p50.
    pub ratio_vision_over_full_hsv_p50: f64,
    /// With `--idle-ms`: the frames after the idle (`vision_ms` and `steps` are then the
    /// frames timed back to back, half of them).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub after_idle: Option<AfterIdle>,
}

#[derive(Debug, Serialize)]
pub struct AfterIdle {
    pub idle_ms: u64,
    pub vision_ms: LatencySummary,
    pub steps: Vec<StepResult>,
}

fn step_results(steps: &[LatencyHistogram]) -> Vec<StepResult> {
    STEPS
        .iter()
        .zip(steps)
        .map(|(step, h)| StepResult {
            step,
            ms: h.summary_ms(),
        })
        .collect()
}

pub fn run(args: &VisionArgs) -> anyhow::Result<()> {
    if !(1..=100_000).contains(&args.frames) {
        anyhow::bail!("--frames {}: must be within 1..=100000", args.frames);
    }
    if !(args.target_ms.is_finite() && args.target_ms > 0.0 && args.target_ms <= 1000.0) {
        anyhow::bail!("--target-ms {}: must be within (0, 1000]", args.target_ms);
    }
    if args.idle_ms > 1000 {
        anyhow::bail!("--idle-ms {}: must be within 0..=1000", args.idle_ms);
    }
    opencv::core::set_num_threads(1)?;
    let (width, height) = args.size;
    let mut feed = SimFeed::new(&SimConfig::new(width, height, 50.0, args.seed))?;
    let mut frame =
        Mat::new_rows_cols_with_default(height as i32, width as i32, CV_8UC3, Scalar::all(0.0))?;
    let vision_config = match &args.config {
        Some(path) => pitchcam_runtime::PipelineConfig::load(path)?.vision,
        None => VisionConfig::default(),
    };
    let mut vision = Vision::new(&vision_config)?;
    let mut total = LatencyHistogram::new();
    let mut steps: Vec<LatencyHistogram> = STEPS.iter().map(|_| LatencyHistogram::new()).collect();
    let mut idle_total = LatencyHistogram::new();
    let mut idle_steps: Vec<LatencyHistogram> =
        STEPS.iter().map(|_| LatencyHistogram::new()).collect();
    let (mut copy, mut hsv) = (LatencyHistogram::new(), LatencyHistogram::new());
    let (mut copy_dst, mut hsv_dst) = (Mat::default(), Mat::default());
    let mut over_target = 0;
    let mut picture = Mat::default();
    for index in 0..WARMUP_FRAMES + args.frames {
        feed.render(index, &mut frame)?;
        pitchcam_messages::from_bgr(&frame, args.pixel_format, &mut picture)?;
        let after_idle = args.idle_ms > 0 && index % 2 == 1;
        if after_idle {
            std::thread::sleep(std::time::Duration::from_millis(args.idle_ms));
        }
        let start = Instant::now();
        vision.process_frame(&picture, args.pixel_format)?;
        let vision_ns = start.elapsed().as_nanos() as u64;
        let start = Instant::now();
        frame.copy_to(&mut copy_dst)?;
        let copy_ns = start.elapsed().as_nanos() as u64;
        let start = Instant::now();
        imgproc::cvt_color(&frame, &mut hsv_dst, imgproc::COLOR_BGR2HSV, 0)?;
        let hsv_ns = start.elapsed().as_nanos() as u64;
        if index < WARMUP_FRAMES {
            continue;
        }
        if after_idle {
            idle_total.record_ns(vision_ns);
            for (h, ns) in idle_steps.iter_mut().zip(vision.step_ns()) {
                h.record_ns(*ns);
            }
            continue;
        }
        total.record_ns(vision_ns);
        copy.record_ns(copy_ns);
        hsv.record_ns(hsv_ns);
        for (h, ns) in steps.iter_mut().zip(vision.step_ns()) {
            h.record_ns(*ns);
        }
        if vision_ns as f64 > args.target_ms * 1e6 {
            over_target += 1;
        }
    }
    let vision_ms = total.summary_ms();
    let full_resolution_hsv_ms = hsv.summary_ms();
    let result = VisionResult {
        width,
        height,
        pixel_format: args.pixel_format.name(),
        target_ms: args.target_ms,
        vision_ms,
        over_target,
        steps: step_results(&steps),
        frame_copy_ms: copy.summary_ms(),
        ratio_vision_over_full_hsv_p50: if full_resolution_hsv_ms.p50 > 0.0 {
            (vision_ms.p50 / full_resolution_hsv_ms.p50 * 100.0).round() / 100.0
        } else {
            0.0
        },
        full_resolution_hsv_ms,
        after_idle: (args.idle_ms > 0).then(|| AfterIdle {
            idle_ms: args.idle_ms,
            vision_ms: idle_total.summary_ms(),
            steps: step_results(&idle_steps),
        }),
    };
    let text = serde_json::to_string_pretty(&result)?;
    crate::write_then_print(args.json.as_deref(), &text)?;
    Ok(())
}
