//! Render benchmark: the simulator's per-frame cost on one OpenCV thread at a given size, for
//! the full scene (stadium, players, ball) and, in the same run, for the pitch alone and for a
//! plain copy of a frame: the floor any renderer writing that many bytes pays.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use opencv::core::{CV_8UC3, Mat, MatTraitConst, Scalar};
use pitchcam_runtime::{LatencyHistogram, LatencySummary};
use pitchcam_sim::{CameraRole, Renderer, SceneLook, SimConfig, SimFeed};
use serde::Serialize;

const WARMUP_FRAMES: u64 = 25;

#[derive(Debug, Clone, clap::Args)]
pub struct RenderArgs {
    /// Sizes to measure, WIDTHxHEIGHT, comma-separated.
    #[arg(long, default_value = "1280x720,1920x1080")]
    pub sizes: String,
    /// Frames measured per size (after 25 warm-up frames).
    #[arg(long, default_value_t = 500)]
    pub frames: u64,
    /// Per-frame targets in milliseconds, one per size, comma-separated.
    #[arg(long, default_value = "8,15")]
    pub targets_ms: String,
    /// Write the results as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
pub struct SizeResult {
    pub width: u32,
    pub height: u32,
    pub target_ms: f64,
    /// Milliseconds per frame (the histogram keeps microseconds).
    pub full_scene_ms: LatencySummary,
    pub over_target: u64,
    pub pitch_only_ms: LatencySummary,
    pub frame_copy_ms: LatencySummary,
    /// Full scene p50 over frame copy p50.
    pub ratio_full_over_copy_p50: f64,
}

fn parse_list<T: std::str::FromStr>(text: &str, what: &str) -> anyhow::Result<Vec<T>> {
    text.split(',')
        .map(|s| {
            s.trim()
                .parse::<T>()
                .map_err(|_| anyhow::anyhow!("{what}: cannot read {s:?}"))
        })
        .collect()
}

pub fn run(args: &RenderArgs) -> anyhow::Result<()> {
    opencv::core::set_num_threads(1)?;
    let sizes: Vec<String> = parse_list(&args.sizes, "--sizes")?;
    let targets: Vec<f64> = parse_list(&args.targets_ms, "--targets-ms")?;
    if sizes.len() != targets.len() {
        bail!(
            "--sizes has {} entries, --targets-ms {}",
            sizes.len(),
            targets.len()
        );
    }
    let mut results = Vec::new();
    for (size, target_ms) in sizes.iter().zip(targets) {
        let (w, h) = size
            .split_once('x')
            .context("--sizes: expected WIDTHxHEIGHT")?;
        let (width, height): (u32, u32) = (w.parse()?, h.parse()?);
        results.push(measure(width, height, target_ms, args.frames)?);
    }
    let text = serde_json::to_string_pretty(&results)?;
    crate::write_then_print(args.json.as_deref(), &text)?;
    Ok(())
}

fn measure(width: u32, height: u32, target_ms: f64, frames: u64) -> anyhow::Result<SizeResult> {
    let mut img =
        Mat::new_rows_cols_with_default(height as i32, width as i32, CV_8UC3, Scalar::all(0.0))?;
    let mut feed = SimFeed::new(&SimConfig::new(width, height, 25.0, 1))?;
    let (mut full, mut pitch, mut copy) = (
        LatencyHistogram::new(),
        LatencyHistogram::new(),
        LatencyHistogram::new(),
    );
    let mut over_target = 0;
    let mut pitch_renderer = Renderer::new(&SceneLook::default(), 1)?;
    let source = img.clone();
    let mut copy_dst = img.clone();
    // Interleaved, so that the machine's noise falls on all three alike.
    for frame in 0..WARMUP_FRAMES + frames {
        let start = Instant::now();
        feed.render(frame, &mut img)?;
        let full_ns = start.elapsed().as_nanos() as u64;
        let camera = feed.camera(CameraRole::Main).clone();
        let start = Instant::now();
        pitch_renderer.render(&camera, None, &mut img)?;
        let pitch_ns = start.elapsed().as_nanos() as u64;
        let start = Instant::now();
        source.copy_to(&mut copy_dst)?;
        let copy_ns = start.elapsed().as_nanos() as u64;
        if frame >= WARMUP_FRAMES {
            full.record_ns(full_ns);
            pitch.record_ns(pitch_ns);
            copy.record_ns(copy_ns);
            if full_ns as f64 > target_ms * 1e6 {
                over_target += 1;
            }
        }
    }
    let (full, pitch, copy) = (full.summary_ms(), pitch.summary_ms(), copy.summary_ms());
    Ok(SizeResult {
        width,
        height,
        target_ms,
        ratio_full_over_copy_p50: if copy.p50 > 0.0 {
            (full.p50 / copy.p50 * 10.0).round() / 10.0
        } else {
            0.0
        },
        full_scene_ms: full,
        over_target,
        pitch_only_ms: pitch,
        frame_copy_ms: copy,
    })
}
