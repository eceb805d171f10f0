//! `pitchcam vision eval`: runs the vision library over a video, frame by frame, and scores it
//! against the simulator's ground truth. The same `Vision::process` the worker calls.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use opencv::core::{Mat, MatTraitConst};
use opencv::prelude::{VideoCaptureTrait, VideoCaptureTraitConst};
use opencv::videoio::{self, VideoCapture};
use pitchcam_messages::PixelFormat;
use pitchcam_runtime::config::VisionConfig;
use pitchcam_runtime::{LatencyHistogram, LatencySummary};
use pitchcam_vision::Vision;
use pitchcam_vision::eval::{Scorer, Scores, TruthFrame};
use serde::Serialize;

#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// The video to analyse (as `pitchcam sim render` writes it).
    #[arg(long)]
    pub video: PathBuf,
    /// Its ground truth, one JSON line per frame (default: NAME.truth.jsonl beside the video).
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Write the scores as JSON to this file.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Pipeline configuration whose [vision] section to use (default: the built-in defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Write one CSV line per frame here: the features (pitch fraction, skin, cut, shot,
    /// players, flow, zoom), the frame's scores, the cut cues (histogram distance, inlier
    /// share) and the true cut. The pitch fraction over time is the paper's figure 6.
    #[arg(long)]
    pub series: Option<PathBuf>,
    /// The pixel format vision reads each decoded frame in: bgr, or nv12 or uyvy (each frame
    /// made a capture card's frame first, outside the timing), as a raw source publishes them
    /// with source.pixel_format = "source".
    #[arg(long, default_value = "bgr", value_parser = PixelFormat::from_name)]
    pub pixel_format: PixelFormat,
}

#[derive(Debug, Serialize)]
pub struct EvalReport {
    #[serde(flatten)]
    pub scores: Scores,
    /// vision's time per frame on one OpenCV thread, decode excluded, milliseconds.
    pub ms_per_frame: LatencySummary,
    pub width: u32,
    pub height: u32,
    pub pixel_format: &'static str,
    pub video: String,
}

/// The truth file `pitchcam sim render` writes beside a clip: NAME.truth.jsonl.
pub(crate) fn truth_path(video: &Path) -> PathBuf {
    let stem = video
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    video.with_file_name(format!("{stem}.truth.jsonl"))
}

pub fn run(args: &EvalArgs) -> anyhow::Result<EvalReport> {
    let config = match &args.config {
        Some(path) => pitchcam_runtime::PipelineConfig::load(path)?.vision,
        None => VisionConfig::default(),
    };
    opencv::core::set_num_threads(1)?;
    let truth_file = args
        .truth
        .clone()
        .unwrap_or_else(|| truth_path(&args.video));
    let truth_reader = std::io::BufReader::new(
        std::fs::File::open(&truth_file)
            .with_context(|| format!("cannot read truth file {}", truth_file.display()))?,
    );
    let uri = args.video.to_string_lossy().into_owned();
    if !args.video.is_file() {
        bail!("no video file at {uri}");
    }
    let mut capture = VideoCapture::from_file(&uri, videoio::CAP_FFMPEG)?;
    if !capture.is_opened()? {
        bail!("cannot open {uri}: OpenCV's FFmpeg backend refused it");
    }
    let declared = capture.get(videoio::CAP_PROP_FRAME_COUNT)?.max(0.0) as u64;
    let bar = crate::progress_bar(declared, "vision eval");
    let mut series = match &args.series {
        Some(path) => {
            let mut w = std::io::BufWriter::new(
                std::fs::File::create(path)
                    .with_context(|| format!("cannot write {}", path.display()))?,
            );
            use std::io::Write;
            writeln!(
                w,
                "frame,pitch_fraction,skin_fraction,cut,shot,players,flow_dx_px,flow_dy_px,zoom_scale,truth_shot,pitch_iou,tp,fp,fn,motion_error_px,histogram_distance,inlier_ratio,truth_cut"
            )?;
            Some(w)
        }
        None => None,
    };
    let mut vision = Vision::new(&config)?;
    let mut scorer = Scorer::new().with_ball(config.find_ball);
    let mut timing = LatencyHistogram::new();
    let mut frame = Mat::default();
    let mut converted = Mat::default();
    let (mut width, mut height) = (0, 0);
    for (index, line) in truth_reader.lines().enumerate() {
        let line = line.with_context(|| format!("cannot read {}", truth_file.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        let truth: TruthFrame = serde_json::from_str(&line).with_context(|| {
            format!(
                "{} line {}: not a truth line",
                truth_file.display(),
                index + 1
            )
        })?;
        if !capture.read(&mut frame)? || frame.empty() {
            bail!(
                "{uri} ends after {index} frames, but its truth has more lines: truncated video or the wrong truth file"
            );
        }
        (width, height) = (frame.cols() as u32, frame.rows() as u32);
        let picture = if args.pixel_format == PixelFormat::Bgr8 {
            &frame
        } else {
            pitchcam_messages::from_bgr(&frame, args.pixel_format, &mut converted)?;
            &converted
        };
        let start = Instant::now();
        let analysis = vision.process_frame(picture, args.pixel_format)?;
        timing.record_ns(start.elapsed().as_nanos() as u64);
        let score = scorer.add(&truth, &analysis, vision.pitch_region(), width, height)?;
        if let Some(w) = &mut series {
            use std::io::Write;
            writeln!(
                w,
                "{},{:.4},{:.5},{},{},{},{:.3},{:.3},{:.5},{},{},{},{},{:.4},{},{}",
                truth.frame,
                analysis.pitch_fraction,
                analysis.skin_fraction,
                analysis.cut as u8,
                analysis.shot.name(),
                analysis.players.len(),
                analysis.flow_dx_px,
                analysis.flow_dy_px,
                analysis.motion.map_or(1.0, |m| m.scale),
                truth.shot,
                score.pitch_iou.map_or(String::new(), |v| format!("{v:.4}")),
                score
                    .players
                    .map_or(",,".into(), |[tp, fp, fn_]| format!("{tp},{fp},{fn_}")),
                score
                    .motion_error_px
                    .map_or(String::new(), |v| format!("{v:.3}")),
                analysis.histogram_distance,
                analysis
                    .inlier_ratio
                    .map_or(String::new(), |v| format!("{v:.3}")),
                truth.cut as u8,
            )?;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    if let Some(mut w) = series {
        use std::io::Write;
        w.flush()?;
    }
    let scores = scorer.finish();
    if scores.frames == 0 {
        bail!("{} holds no truth lines", truth_file.display());
    }
    Ok(EvalReport {
        scores,
        ms_per_frame: timing.summary_ms(),
        width,
        height,
        pixel_format: args.pixel_format.name(),
        video: uri,
    })
}
