//! Decoding a file into a frame's sample, as the grabber's file source does
//! (`VideoCapture::read` through OpenCV's FFmpeg backend into the loaned sample's `Mat`),
//! split into its two halves: `grab` (demux and decode) and `retrieve` (FFmpeg's colour
//! conversion into a buffer of OpenCV's own, then OpenCV's copy of it into ours: the hidden
//! copy). Measured in the same run on the same frames: a plain frame copy (what the hidden
//! copy costs, if that is all it is) and a YUV 4:2:0 to BGR conversion (about what the
//! conversion costs). No OpenCV API lets its FFmpeg backend convert into a buffer of ours.
//!
//! Then the grabber's direct decoder (`source.decoder = "direct"`: FFmpeg driven by the
//! grabber, swscale converting straight into the sample) reads the same clip, alternating
//! frame by frame with OpenCV's whole read into a second sample: the saving, measured, and
//! the frames compared byte for byte; and, in the same turns, the direct decoder publishing
//! the clip's 4:2:0 as NV12 (no colour conversion).

use std::time::Instant;

use anyhow::{Context as _, bail};
use opencv::core::{CV_8UC3, Mat, Scalar, Size};
use opencv::imgproc;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture, VideoWriter};
use pitchcam_grabber::direct::DirectVideo;
use pitchcam_messages::PixelFormat;
use pitchcam_runtime::{LatencyHistogram, LatencySummary, PipelineConfig};
use pitchcam_sim::{SimConfig, SimFeed};
use serde::Serialize;

const WARMUP_FRAMES: u64 = 10;
const FPS: f64 = 25.0;

#[derive(Debug, Clone, clap::Args)]
pub struct DecodeArgs {
    /// Frame size WIDTHxHEIGHT.
    #[arg(long, default_value = "1920x1080", value_parser = pitchcam_runtime::parse_size)]
    pub size: (u32, u32),
    /// Frames measured (after 10 warm-up frames), 1 to 10,000: the clip is rendered and
    /// encoded (H.264) first.
    #[arg(long, default_value_t = 200, allow_negative_numbers = true)]
    pub frames: u64,
    /// Write the results as JSON to this file.
    #[arg(long)]
    pub json: Option<std::path::PathBuf>,
}

#[derive(Debug, Serialize)]
pub struct DecodeResult {
    pub width: u32,
    pub height: u32,
    pub frames: u64,
    pub opencv: String,
    /// Demux and decode.
    pub grab_ms: LatencySummary,
    /// Colour conversion into OpenCV's buffer, and its copy into the sample.
    pub retrieve_ms: LatencySummary,
    /// A frame copy of the same size (the hidden copy's cost, if that is all it is).
    pub frame_copy_ms: LatencySummary,
    /// YUV 4:2:0 to BGR of the same size (about what retrieve's conversion costs).
    pub yuv420_to_bgr_ms: LatencySummary,
    /// The frame copy's p50 over retrieve's: the share of retrieve a decode straight into
    /// the sample would save.
    pub copy_share_of_retrieve_p50: f64,
    /// The frame copy's p50 over grab's and retrieve's together: the share of the whole read.
    pub copy_share_of_read_p50: f64,
    /// The whole read through OpenCV (`VideoCapture::read` into the sample), alternating
    /// with the direct decoder's.
    pub opencv_read_ms: LatencySummary,
    /// The grabber's direct decoder: decode, then swscale straight into the sample.
    pub direct_read_ms: LatencySummary,
    /// OpenCV's read p50 less the direct decoder's: the time a frame saves.
    pub direct_saving_p50_ms: f64,
    /// Frames the two gave byte for byte the same, of those measured.
    pub direct_frames_identical: u64,
    /// The direct decoder publishing the file's 4:2:0 as NV12 (`source.pixel_format =
    /// "source"`): decode, then the planes laid out into the sample, no colour conversion.
    pub direct_nv12_read_ms: LatencySummary,
}

pub fn run(args: &DecodeArgs) -> anyhow::Result<()> {
    if !(1..=10_000).contains(&args.frames) {
        bail!("--frames {}: give 1 to 10000 frames", args.frames);
    }
    let (width, height) = args.size;
    let dir = tempfile::tempdir()?;
    let clip = dir.path().join("decode.mp4");
    let clip_name = clip.to_string_lossy().into_owned();
    let total = WARMUP_FRAMES + args.frames;
    {
        let mut feed = SimFeed::new(&SimConfig::new(width, height, FPS, 1))?;
        let mut frame = Mat::new_rows_cols_with_default(
            height as i32,
            width as i32,
            CV_8UC3,
            Scalar::all(0.0),
        )?;
        let mut writer = VideoWriter::new(
            &clip_name,
            VideoWriter::fourcc('a', 'v', 'c', '1')?,
            FPS,
            Size::new(width as i32, height as i32),
            true,
        )?;
        if !writer.is_opened()? {
            bail!("cannot write {clip_name}: OpenCV's FFmpeg backend has no H.264 encoder");
        }
        for index in 0..total {
            feed.render(index, &mut frame)?;
            writer.write(&frame)?;
        }
        writer.release()?;
    }
    opencv::core::set_num_threads(1)?;
    let mut capture = VideoCapture::from_file(&clip_name, videoio::CAP_FFMPEG)?;
    if !capture.is_opened()? {
        bail!("cannot open {clip_name} with OpenCV's FFmpeg backend");
    }
    // The sample, as the grabber's file source reads into it: a BGR frame of the size.
    let mut sample =
        Mat::new_rows_cols_with_default(height as i32, width as i32, CV_8UC3, Scalar::all(0.0))?;
    let mut copied = sample.clone();
    let mut i420 = Mat::default();
    let mut converted = sample.clone();
    let (mut grab, mut retrieve, mut copy, mut convert) = (
        LatencyHistogram::new(),
        LatencyHistogram::new(),
        LatencyHistogram::new(),
        LatencyHistogram::new(),
    );
    for index in 0..total {
        let t0 = Instant::now();
        if !capture.grab()? {
            bail!("{clip_name}: frame {index} of {total} did not decode");
        }
        let t1 = Instant::now();
        if !capture.retrieve(&mut sample, 0)? {
            bail!("{clip_name}: frame {index} could not be retrieved");
        }
        let t2 = Instant::now();
        sample.copy_to(&mut copied)?;
        let t3 = Instant::now();
        if index == 0 {
            imgproc::cvt_color(&sample, &mut i420, imgproc::COLOR_BGR2YUV_I420, 0)
                .context("the YUV frame")?;
        }
        let t4 = Instant::now();
        imgproc::cvt_color(&i420, &mut converted, imgproc::COLOR_YUV2BGR_I420, 0)?;
        let t5 = Instant::now();
        if index < WARMUP_FRAMES {
            continue;
        }
        let ns = |a: Instant, b: Instant| (b - a).as_nanos() as u64;
        grab.record_ns(ns(t0, t1));
        retrieve.record_ns(ns(t1, t2));
        copy.record_ns(ns(t2, t3));
        convert.record_ns(ns(t4, t5));
    }
    let reads = alternate(&clip_name, &sample, total)?;
    let (opencv_read_ms, direct_read_ms) = (reads.opencv.summary_ms(), reads.direct.summary_ms());
    let (grab_ms, retrieve_ms, frame_copy_ms) =
        (grab.summary_ms(), retrieve.summary_ms(), copy.summary_ms());
    let share = |part: f64, whole: f64| {
        if whole > 0.0 {
            (part / whole * 1000.0).round() / 1000.0
        } else {
            0.0
        }
    };
    let result = DecodeResult {
        width,
        height,
        frames: args.frames,
        opencv: opencv::core::get_version_string()?,
        copy_share_of_retrieve_p50: share(frame_copy_ms.p50, retrieve_ms.p50),
        copy_share_of_read_p50: share(frame_copy_ms.p50, grab_ms.p50 + retrieve_ms.p50),
        grab_ms,
        retrieve_ms,
        frame_copy_ms,
        yuv420_to_bgr_ms: convert.summary_ms(),
        direct_saving_p50_ms: ((opencv_read_ms.p50 - direct_read_ms.p50) * 1000.0).round() / 1000.0,
        opencv_read_ms,
        direct_read_ms,
        direct_frames_identical: reads.identical,
        direct_nv12_read_ms: reads.direct_nv12.summary_ms(),
    };
    let text = serde_json::to_string_pretty(&result)?;
    crate::write_then_print(args.json.as_deref(), &text)?;
    Ok(())
}

/// The reads of [`alternate`].
struct Reads {
    opencv: LatencyHistogram,
    direct: LatencyHistogram,
    direct_nv12: LatencyHistogram,
    /// Measured frames OpenCV and the direct decoder gave byte for byte the same (BGR).
    identical: u64,
}

/// OpenCV's whole read, the direct decoder's into BGR and its read into NV12, frame by frame
/// in turn, each into its own sample (BGR of `like`'s size, or NV12 of it).
fn alternate(clip: &str, like: &Mat, total: u64) -> anyhow::Result<Reads> {
    let mut capture = VideoCapture::from_file(clip, videoio::CAP_FFMPEG)?;
    if !capture.is_opened()? {
        bail!("cannot open {clip} with OpenCV's FFmpeg backend");
    }
    let open = |extra: &str| -> anyhow::Result<DirectVideo> {
        let text = format!(
            "camera = \"decode\"\n[source]\nuri = \"file:{clip}\"\ndecoder = \"direct\"\n{extra}"
        );
        let config = PipelineConfig::parse(&text, std::path::Path::new("decode.toml"))?;
        Ok(DirectVideo::open(clip, &config.source)?)
    };
    let (mut direct, mut direct_nv12) = (open("")?, open("pixel_format = \"source\"\n")?);
    let (mut theirs, mut ours) = (like.clone(), like.clone());
    let mut nv12 = Mat::new_rows_cols_with_default(
        PixelFormat::Nv12.rows(like.rows() as usize) as i32,
        like.cols(),
        pitchcam_messages::mat_type(PixelFormat::Nv12),
        Scalar::all(0.0),
    )?;
    let mut reads = Reads {
        opencv: LatencyHistogram::new(),
        direct: LatencyHistogram::new(),
        direct_nv12: LatencyHistogram::new(),
        identical: 0,
    };
    for index in 0..total {
        let t0 = Instant::now();
        if !capture.read(&mut theirs)? {
            bail!("{clip}: OpenCV read no frame {index}");
        }
        let t1 = Instant::now();
        if !direct.produce(index, &mut ours)? {
            bail!("{clip}: the direct decoder read no frame {index}");
        }
        let t2 = Instant::now();
        if !direct_nv12.produce(index, &mut nv12)? {
            bail!("{clip}: the direct decoder read no NV12 frame {index}");
        }
        let t3 = Instant::now();
        if index < WARMUP_FRAMES {
            continue;
        }
        let ns = |a: Instant, b: Instant| (b - a).as_nanos() as u64;
        reads.opencv.record_ns(ns(t0, t1));
        reads.direct.record_ns(ns(t1, t2));
        reads.direct_nv12.record_ns(ns(t2, t3));
        reads.identical += u64::from(theirs.data_bytes()? == ours.data_bytes()?);
    }
    Ok(reads)
}
