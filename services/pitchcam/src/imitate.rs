//! `pitchcam imitate`: the robot camera copies a cameraman from his video. For each mode
//! (`flow`, the paper's, and `anchored`) it runs the real pipeline: the grabber on the
//! demonstrator's clip, vision on his frames and on the robot's own view, control with the
//! learnt inverse model, and the camera process with the simulated head, which logs its pose
//! for every frame. The robot's trajectory is then scored frame by frame against the
//! cameraman's ground truth, and pictured: a plot, a strip of frames, a side-by-side video.
//!
//! The robot's view is the simulated world of the clip (its `.world.toml`, written by
//! `pitchcam sim render`) seen from the cameraman's position: for a real video there is no
//! such world, so the robot films the configured simulated match, and only what needs no
//! truth is reported.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use opencv::core::{CV_8UC3, Mat, Scalar, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture, VideoWriter};
use pitchcam_control::model::ModelFile;
use pitchcam_runtime::PipelineConfig;
use pitchcam_runtime::config::{ImitationMode, InverseModelKind};
use pitchcam_sim::{PtzCamera, PtzState, SceneView, SimConfig};
use serde::{Deserialize, Serialize};

use crate::report::Report;
use crate::supervise::{RunOptions, Supervisor};
use crate::{rms, round};

#[derive(Debug, Args)]
pub struct ImitateArgs {
    /// The demonstrator's video (the cameraman's camera).
    #[arg(long)]
    pub demo: PathBuf,
    /// Its ground truth (`pitchcam sim render` writes CLIP.truth.jsonl): pan, tilt and field
    /// of view per frame. Without it the robot still imitates, and what needs no truth is
    /// reported.
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// The clip's simulated world (default: CLIP.world.toml beside it, when it exists).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// The learnt model file (`pitchcam learn --model PATH`).
    #[arg(long)]
    pub model: PathBuf,
    /// Which learnt inverse model: "rbf" or "knn".
    #[arg(long, default_value = "rbf", value_parser = parse_inverse)]
    pub inverse: InverseModelKind,
    /// Modes to run and compare, comma-separated: "flow", "anchored".
    #[arg(long, default_value = "flow,anchored", value_delimiter = ',', value_parser = parse_mode)]
    pub modes: Vec<ImitationMode>,
    /// Pipeline configuration for everything else (head limits, vision, control gains).
    #[arg(long, default_value = "config/demo.toml")]
    pub config: PathBuf,
    /// Stop after this many frames of the clip.
    #[arg(long)]
    pub frames: Option<u64>,
    /// Write the imitation report as JSON here.
    #[arg(long)]
    pub report: PathBuf,
    /// Where the pictures go (plot, strip, side-by-side video; default: beside the report).
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Skip the side-by-side video (it re-renders every robot frame).
    #[arg(long)]
    pub no_video: bool,
    /// Directory holding the service binaries (default: beside this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

fn parse_inverse(text: &str) -> Result<InverseModelKind, String> {
    match text {
        "rbf" => Ok(InverseModelKind::Rbf),
        "knn" => Ok(InverseModelKind::Knn),
        _ => Err(format!("{text:?}: expected \"rbf\" or \"knn\"")),
    }
}

fn parse_mode(text: &str) -> Result<ImitationMode, String> {
    match text {
        "flow" => Ok(ImitationMode::Flow),
        "anchored" => Ok(ImitationMode::Anchored),
        _ => Err(format!("{text:?}: expected \"flow\" or \"anchored\"")),
    }
}

fn mode_name(mode: ImitationMode) -> &'static str {
    match mode {
        ImitationMode::Flow => "flow",
        ImitationMode::Anchored => "anchored",
        ImitationMode::Policy => "policy",
    }
}

/// One frame of a camera's trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct Pose {
    pub frame: u64,
    pub pan_deg: f64,
    pub tilt_deg: f64,
    pub fov_deg: f64,
}

/// Reads a `sim render` truth file: the pose of the camera on air, per frame.
pub fn read_truth(path: &Path) -> anyhow::Result<Vec<Pose>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str::<Pose>(l)
                .with_context(|| format!("{} line {}: not a truth record", path.display(), i + 1))
        })
        .collect()
}

/// Reads the camera process's per-frame log: the head's pose after each frame's command.
fn read_trajectory(path: &Path) -> anyhow::Result<Vec<Pose>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let parse = |k: usize| -> anyhow::Result<f64> {
            f.get(k)
                .and_then(|v| v.parse().ok())
                .with_context(|| format!("{} line {}: bad column {k}", path.display(), i + 1))
        };
        out.push(Pose {
            frame: parse(0)? as u64,
            pan_deg: parse(4)?,
            tilt_deg: parse(5)?,
            fov_deg: parse(6)?,
        });
    }
    Ok(out)
}

/// How one mode did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ModeScores {
    /// Frames with both a robot pose and a truth pose, and frames of the clip the robot has
    /// no pose for (no command reached the camera).
    pub frames_scored: usize,
    pub frames_missing: usize,
    pub pan_rmse_deg: Option<f64>,
    pub tilt_rmse_deg: Option<f64>,
    /// Mean of |robot fov - cameraman fov| / cameraman fov.
    pub fov_rel_err: Option<f64>,
    /// Slope of the pointing error (pan and tilt together) against time, and its standard
    /// error: a drift indistinguishable from zero has |slope| within about 2 standard errors.
    pub drift_deg_per_min: Option<f64>,
    pub drift_stderr_deg_per_min: Option<f64>,
    pub final_pan_err_deg: Option<f64>,
    /// Mean pointing error over the second before 1, 2 and 5 minutes (where the clip lasts).
    pub pointing_err_at_deg: BTreeMap<String, f64>,
    /// RMS jerk of the robot's pan and tilt (third differences at the frame rate) divided by
    /// the cameraman's: 1 is as smooth as he is.
    pub jerk_ratio: Option<f64>,
    pub robot_jerk_dps3: f64,
    pub max_pointing_err_deg: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct ImitateReport {
    pub demo: String,
    pub model: String,
    pub inverse: String,
    pub learning_samples: usize,
    pub frames: usize,
    pub fps: f64,
    pub cameraman_jerk_dps3: Option<f64>,
    pub modes: BTreeMap<String, ModeScores>,
    /// Each mode's pipeline run: counts and latency, as `pitchcam run --report` writes them.
    pub latency: BTreeMap<String, Report>,
    pub pictures: Vec<String>,
}

/// RMS jerk of pan and tilt, deg/s^3, from third differences of consecutive frames.
fn jerk(poses: &[Pose], fps: f64) -> f64 {
    let k = fps.powi(3);
    rms(poses.windows(4).flat_map(|w| {
        let d3 = |f: fn(&Pose) -> f64| (f(&w[3]) - 3.0 * f(&w[2]) + 3.0 * f(&w[1]) - f(&w[0])) * k;
        [d3(|p| p.pan_deg), d3(|p| p.tilt_deg)]
    }))
}

/// Least-squares slope of `y` against `x`, and its standard error.
fn slope(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = points.len() as f64;
    if points.len() < 3 {
        return None;
    }
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |a, p| (a.0 + p.0 / n, a.1 + p.1 / n));
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let b = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / sxx;
    let resid: f64 = points
        .iter()
        .map(|p| (p.1 - my - b * (p.0 - mx)).powi(2))
        .sum();
    let se = (resid / (n - 2.0) / sxx).sqrt();
    Some((b, se))
}

/// Scores a robot trajectory against the cameraman's (when there is truth).
pub fn score(robot: &[Pose], truth: Option<&[Pose]>, clip_frames: usize, fps: f64) -> ModeScores {
    let by_frame: BTreeMap<u64, &Pose> = robot.iter().map(|p| (p.frame, p)).collect();
    let robot_jerk = jerk(robot, fps);
    let mut s = ModeScores {
        robot_jerk_dps3: round(robot_jerk, 2),
        frames_missing: clip_frames.saturating_sub(by_frame.len()),
        ..ModeScores::default()
    };
    let Some(truth) = truth else {
        s.frames_scored = 0;
        return s;
    };
    let pairs: Vec<(&Pose, &Pose)> = truth
        .iter()
        .take(clip_frames)
        .filter_map(|t| by_frame.get(&t.frame).map(|r| (*r, t)))
        .collect();
    s.frames_scored = pairs.len();
    if pairs.is_empty() {
        return s;
    }
    let pan: Vec<f64> = pairs.iter().map(|(r, t)| r.pan_deg - t.pan_deg).collect();
    let tilt: Vec<f64> = pairs.iter().map(|(r, t)| r.tilt_deg - t.tilt_deg).collect();
    let pointing: Vec<(f64, f64)> = pairs
        .iter()
        .zip(pan.iter().zip(&tilt))
        .map(|((_, t), (p, q))| (t.frame as f64 / fps, p.hypot(*q)))
        .collect();
    s.pan_rmse_deg = Some(round(rms(pan.iter().copied()), 4));
    s.tilt_rmse_deg = Some(round(rms(tilt.iter().copied()), 4));
    s.fov_rel_err = Some(round(
        pairs
            .iter()
            .map(|(r, t)| (r.fov_deg - t.fov_deg).abs() / t.fov_deg)
            .sum::<f64>()
            / pairs.len() as f64,
        5,
    ));
    if let Some((b, se)) = slope(&pointing) {
        s.drift_deg_per_min = Some(round(b * 60.0, 4));
        s.drift_stderr_deg_per_min = Some(round(se * 60.0, 4));
    }
    s.final_pan_err_deg = pan.last().map(|v| round(*v, 4));
    s.max_pointing_err_deg = Some(round(pointing.iter().map(|p| p.1).fold(0.0, f64::max), 4));
    for minute in [1.0, 2.0, 5.0] {
        let at = minute * 60.0;
        let window: Vec<f64> = pointing
            .iter()
            .filter(|(t, _)| *t > at - 1.0 && *t <= at)
            .map(|p| p.1)
            .collect();
        if !window.is_empty() {
            s.pointing_err_at_deg.insert(
                format!("{}s", at as u64),
                round(window.iter().sum::<f64>() / window.len() as f64, 4),
            );
        }
    }
    let truth_scored: Vec<Pose> = pairs.iter().map(|(_, t)| **t).collect();
    let cameraman = jerk(&truth_scored, fps);
    // A camera that never changes its acceleration has no jerk to compare with.
    if cameraman > 1e-6 {
        s.jerk_ratio = Some(round(robot_jerk / cameraman, 4));
    }
    s
}

/// The world to render the robot's view in: the clip's, or none for a real video.
fn world(args: &ImitateArgs) -> anyhow::Result<Option<pitchcam_runtime::config::SourceConfig>> {
    let path = match &args.world {
        Some(p) => p.clone(),
        None => {
            let p = crate::sim::world_path(&args.demo);
            if !p.exists() {
                return Ok(None);
            }
            p
        }
    };
    Ok(Some(PipelineConfig::load(&path)?.source))
}

/// Runs the imitation and writes the report and pictures.
pub fn run(args: &ImitateArgs) -> anyhow::Result<ImitateReport> {
    if !args.demo.is_file() {
        bail!("--demo {}: no such video file", args.demo.display());
    }
    // The model is checked before anything starts: a bad file is told here, by name.
    let model = ModelFile::load(&args.model)?;
    let base = PipelineConfig::load(&args.config)?;
    let world = world(args)?;
    let truth = args.truth.as_deref().map(read_truth).transpose()?;
    let out_dir = args.out_dir.clone().unwrap_or_else(|| {
        args.report
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default()
    });
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    let bin_dir = crate::bin_dir(args.bin_dir.clone())?;
    let work = tempfile::tempdir()?;
    let mut trajectories = BTreeMap::new();
    let mut runs = BTreeMap::new();
    let mut fps = 0.0;
    for &mode in &args.modes {
        let mut config = base.clone();
        if let Some(w) = &world {
            config.source = w.clone();
        } else {
            (config.source.width, config.source.height, config.source.fps) = (None, None, None);
        }
        config.source.uri = format!("file:{}", args.demo.display());
        config.source.loop_video = false;
        config.source.pace = Some(pitchcam_runtime::config::Pace::Timer);
        if let Some(n) = args.frames {
            config.source.frames = Some(n);
        }
        config.camera_head.render_view = true;
        let csv = work.path().join(format!("{}.csv", mode_name(mode)));
        config.camera_head.latency_csv = Some(csv.clone());
        config.control.inverse_model = args.inverse;
        config.control.model_path = Some(std::path::absolute(&args.model)?);
        config.control.mode = mode;
        config.validate()?;
        tracing::info!(mode = mode_name(mode), demo = %args.demo.display(), "imitating");
        let report = Supervisor::new(config, RunOptions::new(bin_dir.clone()))?.run()?;
        if !report.all_ok() {
            bail!(
                "the {} run failed: {}",
                mode_name(mode),
                report
                    .processes
                    .iter()
                    .filter(|p| p.exit != "ok")
                    .map(|p| format!("{}: {}", p.name, p.exit))
                    .collect::<Vec<_>>()
                    .join("; ")
            );
        }
        fps = report.fps;
        trajectories.insert(mode_name(mode).to_owned(), read_trajectory(&csv)?);
        runs.insert(mode_name(mode).to_owned(), report);
    }
    let clip_frames = runs
        .values()
        .map(|r| r.frames.published as usize)
        .max()
        .unwrap_or(0);
    let fps = if fps > 0.0 { fps } else { 25.0 };
    let modes = trajectories
        .iter()
        .map(|(name, t)| (name.clone(), score(t, truth.as_deref(), clip_frames, fps)))
        .collect();
    let mut pictures = Vec::new();
    for (name, t) in &trajectories {
        let path = out_dir.join(format!("imitation-{name}.csv"));
        write_series(&path, t, truth.as_deref())?;
        pictures.push(path.display().to_string());
    }
    let plot = out_dir.join("imitation.png");
    crate::plot::trajectories(&plot, truth.as_deref(), &trajectories, clip_frames, fps)?;
    pictures.push(plot.display().to_string());
    if let Some(w) = &world {
        let sim = SimConfig::from_source(w)?;
        let strip = out_dir.join("imitation-strip.png");
        let video = (!args.no_video).then(|| out_dir.join("imitation-side-by-side.mp4"));
        pictures_of(&args.demo, &sim, &trajectories, &strip, video.as_deref())?;
        pictures.push(strip.display().to_string());
        if let Some(v) = video {
            pictures.push(v.display().to_string());
        }
    }
    let cameraman_jerk = truth
        .as_ref()
        .map(|t| round(jerk(&t[..t.len().min(clip_frames)], fps), 2));
    let report = ImitateReport {
        demo: args.demo.display().to_string(),
        model: args.model.display().to_string(),
        inverse: match args.inverse {
            InverseModelKind::Knn => "knn",
            InverseModelKind::Rbf => "rbf",
            InverseModelKind::Hand => "hand",
        }
        .into(),
        learning_samples: model.samples.len(),
        frames: clip_frames,
        fps,
        cameraman_jerk_dps3: cameraman_jerk,
        modes,
        latency: runs,
        pictures,
    };
    std::fs::write(&args.report, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write {}", args.report.display()))?;
    Ok(report)
}

/// Writes a mode's trajectory, frame by frame, beside the cameraman's.
fn write_series(path: &Path, robot: &[Pose], truth: Option<&[Pose]>) -> anyhow::Result<()> {
    use std::fmt::Write as _;
    let by_frame: BTreeMap<u64, &Pose> = truth
        .unwrap_or_default()
        .iter()
        .map(|p| (p.frame, p))
        .collect();
    let mut text =
        String::from("frame,pan_deg,tilt_deg,fov_deg,truth_pan_deg,truth_tilt_deg,truth_fov_deg\n");
    for p in robot {
        let _ = write!(
            text,
            "{},{:.4},{:.4},{:.4}",
            p.frame, p.pan_deg, p.tilt_deg, p.fov_deg
        );
        match by_frame.get(&p.frame) {
            Some(t) => {
                let _ = writeln!(text, ",{:.4},{:.4},{:.4}", t.pan_deg, t.tilt_deg, t.fov_deg);
            }
            None => text.push_str(",,,\n"),
        }
    }
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// The strip of frames 0, 100, 200 and 300 (cameraman above, each mode's robot below) and
/// the side-by-side video (cameraman | each mode's robot), at half size. The robot's frames
/// are rendered again from its logged poses: the same renderer, world and pose as in the run.
fn pictures_of(
    demo: &Path,
    sim: &SimConfig,
    trajectories: &BTreeMap<String, Vec<Pose>>,
    strip_path: &Path,
    video_path: Option<&Path>,
) -> anyhow::Result<()> {
    let mut capture = VideoCapture::from_file(demo, videoio::CAP_FFMPEG)?;
    if !capture.is_opened()? {
        bail!("cannot open {} again to picture it", demo.display());
    }
    let (w, h) = (sim.width as i32, sim.height as i32);
    let (hw, hh) = (w / 2, h / 2);
    let modes: Vec<(&String, BTreeMap<u64, Pose>)> = trajectories
        .iter()
        .map(|(n, t)| (n, t.iter().map(|p| (p.frame, *p)).collect()))
        .collect();
    let mut views = modes
        .iter()
        .map(|_| SceneView::new(sim))
        .collect::<Result<Vec<_>, _>>()?;
    let panels = 1 + modes.len() as i32;
    let mut writer = match video_path {
        Some(p) => {
            let fourcc = VideoWriter::fourcc('a', 'v', 'c', '1')?;
            let wr = VideoWriter::new(p, fourcc, sim.fps, Size::new(hw * panels, hh), true)?;
            if !wr.is_opened()? {
                bail!("cannot write {}: no H.264 encoder", p.display());
            }
            Some(wr)
        }
        None => None,
    };
    let strip_frames = [0u64, 100, 200, 300];
    let (qw, qh) = (w / 4, h / 4);
    let mut strip = Mat::new_rows_cols_with_default(
        qh * panels,
        qw * strip_frames.len() as i32,
        CV_8UC3,
        Scalar::all(40.0),
    )?;
    let last = modes
        .iter()
        .filter_map(|(_, t)| t.keys().next_back().copied())
        .max()
        .unwrap_or(0);
    let mut demo_frame = Mat::default();
    let mut robot = Mat::new_rows_cols_with_default(h, w, CV_8UC3, Scalar::all(0.0))?;
    let mut row = Mat::new_rows_cols_with_default(hh, hw * panels, CV_8UC3, Scalar::all(0.0))?;
    let mut small = Mat::default();
    let mut camera = PtzCamera::main_broadcast(sim.width, sim.height);
    let want_video = writer.is_some();
    for frame in 0..=last {
        if !capture.read(&mut demo_frame)? || demo_frame.empty() {
            break;
        }
        let in_strip = strip_frames.iter().position(|f| *f == frame);
        if !want_video && in_strip.is_none() {
            if frame > 300 {
                break;
            }
            continue;
        }
        // Each panel goes straight from its image into the video row and the strip: no
        // frame is copied whole.
        let mut place = |i: usize, image: &Mat, label: &str| -> opencv::Result<()> {
            if want_video {
                imgproc::resize(
                    image,
                    &mut small,
                    Size::new(hw, hh),
                    0.0,
                    0.0,
                    imgproc::INTER_AREA,
                )?;
                label_on(&mut small, label)?;
                let mut roi =
                    Mat::roi_mut(&mut row, opencv::core::Rect::new(hw * i as i32, 0, hw, hh))?;
                small.copy_to(&mut roi)?;
            }
            if let Some(col) = in_strip {
                imgproc::resize(
                    image,
                    &mut small,
                    Size::new(qw, qh),
                    0.0,
                    0.0,
                    imgproc::INTER_AREA,
                )?;
                label_on(&mut small, &format!("{label} {frame}"))?;
                let mut roi = Mat::roi_mut(
                    &mut strip,
                    opencv::core::Rect::new(qw * col as i32, qh * i as i32, qw, qh),
                )?;
                small.copy_to(&mut roi)?;
            }
            Ok(())
        };
        place(0, &demo_frame, "cameraman")?;
        for (i, ((name, trajectory), view)) in modes.iter().zip(&mut views).enumerate() {
            match trajectory.get(&frame) {
                Some(p) => {
                    camera.ptz = PtzState {
                        pan_deg: p.pan_deg,
                        tilt_deg: p.tilt_deg,
                        fov_deg: p.fov_deg,
                    };
                    view.render(frame, &camera, &mut robot)?;
                }
                // No pose for this frame (no command reached the camera): a black panel.
                None => {
                    robot.set_to_def(&Scalar::all(0.0))?;
                }
            }
            place(i + 1, &robot, name)?;
        }
        if let Some(wr) = &mut writer {
            wr.write(&row)?;
        }
    }
    if let Some(mut wr) = writer {
        wr.release()?;
    }
    if !opencv::imgcodecs::imwrite(strip_path, &strip, &Vector::new())? {
        bail!("cannot write {}", strip_path.display());
    }
    Ok(())
}

fn label_on(image: &mut Mat, text: &str) -> opencv::Result<()> {
    imgproc::put_text(
        image,
        text,
        opencv::core::Point::new(6, 16),
        imgproc::FONT_HERSHEY_SIMPLEX,
        0.45,
        Scalar::new(255.0, 255.0, 255.0, 0.0),
        1,
        imgproc::LINE_AA,
        false,
    )
}

impl ImitateReport {
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut out = String::new();
        let _ = writeln!(
            out,
            "pitchcam imitate: {} ({} frames at {} fps), {} model from {} samples",
            self.demo, self.frames, self.fps, self.inverse, self.learning_samples
        );
        let opt = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.3}"));
        let _ = writeln!(
            out,
            "{:<9} {:>9} {:>9} {:>9} {:>14} {:>10} {:>9} {:>8} {:>8} {:>8}",
            "mode",
            "pan rmse",
            "tilt rmse",
            "fov err",
            "drift deg/min",
            "final pan",
            "jerk x",
            "at 1min",
            "at 2min",
            "at 5min"
        );
        for (name, s) in &self.modes {
            let at = |k: &str| {
                s.pointing_err_at_deg
                    .get(k)
                    .map_or("-".to_owned(), |v| format!("{v:.3}"))
            };
            let _ = writeln!(
                out,
                "{:<9} {:>9} {:>9} {:>9} {:>14} {:>10} {:>9} {:>8} {:>8} {:>8}",
                name,
                opt(s.pan_rmse_deg),
                opt(s.tilt_rmse_deg),
                s.fov_rel_err
                    .map_or("-".to_owned(), |v| format!("{:.2} %", v * 100.0)),
                match (s.drift_deg_per_min, s.drift_stderr_deg_per_min) {
                    (Some(d), Some(e)) => format!("{d:.3}+-{e:.3}"),
                    _ => "-".into(),
                },
                opt(s.final_pan_err_deg),
                opt(s.jerk_ratio),
                at("60s"),
                at("120s"),
                at("300s"),
            );
        }
        for (name, r) in &self.latency {
            let l = &r.latency_us.capture_to_command;
            let _ = writeln!(
                out,
                "{name}: capture -> command p50 {:.0} us, p99 {:.0} us; control p99 {:.0} us; {} frames, {} commands, {} skipped",
                l.p50,
                l.p99,
                r.latency_us.stages.get("control").map_or(0.0, |s| s.p99),
                r.frames.published,
                r.frames.commands,
                r.frames.skipped
            );
        }
        for p in &self.pictures {
            let _ = writeln!(out, "wrote {p}");
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: u64, pan: impl Fn(f64) -> f64) -> Vec<Pose> {
        (0..n)
            .map(|i| Pose {
                frame: i,
                pan_deg: pan(i as f64 / 25.0),
                tilt_deg: -12.0,
                fov_deg: 30.0,
            })
            .collect()
    }

    #[test]
    fn a_growing_error_is_a_drift_and_a_constant_one_is_not() {
        let truth = line(1500, |t| 5.0 * (t / 3.0).sin());
        let drifting = line(1500, |t| 5.0 * (t / 3.0).sin() + 0.5 * t / 60.0);
        let s = score(&drifting, Some(&truth), 1500, 25.0);
        assert!(
            (s.drift_deg_per_min.unwrap_or(0.0) - 0.5).abs() < 0.01,
            "{s:?}"
        );
        assert!((s.final_pan_err_deg.unwrap_or(0.0) - 0.5 * 59.96 / 60.0).abs() < 1e-3);
        let offset = line(1500, |t| 5.0 * (t / 3.0).sin() + 0.2);
        let s = score(&offset, Some(&truth), 1500, 25.0);
        assert!(s.drift_deg_per_min.unwrap_or(1.0).abs() < 1e-6, "{s:?}");
        assert!((s.pan_rmse_deg.unwrap_or(0.0) - 0.2).abs() < 1e-6);
        // The same smooth path is as smooth as the cameraman.
        assert!((s.jerk_ratio.unwrap_or(0.0) - 1.0).abs() < 1e-3, "{s:?}");
    }

    #[test]
    fn missing_frames_are_counted_and_a_shaky_robot_is_jerky() {
        let truth = line(200, |t| 2.0 * t);
        let mut shaky = line(200, |t| 2.0 * t);
        for (i, p) in shaky.iter_mut().enumerate() {
            p.pan_deg += if i % 2 == 0 { 0.01 } else { -0.01 };
        }
        shaky.truncate(180);
        let s = score(&shaky, Some(&truth), 200, 25.0);
        assert_eq!((s.frames_scored, s.frames_missing), (180, 20));
        assert!(
            s.jerk_ratio.is_none(),
            "a straight pan has no jerk to compare to"
        );
        assert!(s.robot_jerk_dps3 > 100.0, "{s:?}");
    }
}
