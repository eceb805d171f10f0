//! `pitchcam tracking eval`: runs vision and the tracker over a video, frame by frame, as the
//! workers do (the same `Vision::process`, the same colours read from the frame, the same
//! `Tracker::step`), writes the tracks and the simulator's ground truth in MOTChallenge
//! format, and scores them with TrackEval from PyPI (HOTA, MOTA, IDF1, ID switches), beside a
//! baseline that matches boxes greedily by overlap, frame to frame, with no filter. On the
//! pitch through vision's own registration (the default), the ball is tracked too and scored
//! against the truth.

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, bail};
use opencv::core::{Mat, MatTraitConst, MatTraitConstManual};
use opencv::prelude::{VideoCaptureTrait, VideoCaptureTraitConst};
use opencv::videoio::{self, VideoCapture};
use pitchcam_runtime::config::{TrackingConfig, VisionConfig};
use pitchcam_runtime::{LatencyHistogram, LatencySummary};
use pitchcam_tracking::baseline::{GreedyIou, iou};
use pitchcam_tracking::{
    BallConfig, BallEstimate, BallSighting, BallStatus, BallTracker, BallView, CameraMotion,
    Detection, FrameImage, GrassColour, Ground, Homography, Tracker,
};
use pitchcam_vision::Vision;
use pitchcam_vision::eval::{Spread95, TruthBall};
use serde::{Deserialize, Serialize};

/// The scoring script, run by the environment's Python with TrackEval installed.
const SCORE_SCRIPT: &str = include_str!("trackeval_score.py");

#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// The video to track players in (as `pitchcam sim render` writes it).
    #[arg(long)]
    pub video: PathBuf,
    /// Its ground truth, one JSON line per frame (default: NAME.truth.jsonl beside the video).
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Write the scores as JSON to this file.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Pipeline configuration whose [vision] and [tracking] sections to use (default: the
    /// clip's world file, NAME.world.toml beside the video as `pitchcam sim render` writes it,
    /// with the camera's mount; else the built-in defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Keep the MOTChallenge files here (gt/SEQ/gt/gt.txt, trackers/NAME/data/SEQ.txt)
    /// instead of a temporary directory.
    #[arg(long)]
    pub mot_dir: Option<PathBuf>,
    /// What the particle filter keeps players in: "registered" (the pitch plane, through
    /// vision's own registration of each frame, as the tracking worker does; needs
    /// `vision.mount_m`; a frame it could not register is tracked in the image; the ball is
    /// tracked too), "pitch" (the pitch plane, through each frame's true homography from the
    /// truth file) or "image" (image pixels, the camera's motion from vision compensated).
    /// With "registered" the report also scores the filter on the true homography, as
    /// `particle_filter`; with "pitch", the image-plane filter, as `particle_filter_image`.
    #[arg(long, default_value = "registered", value_parser = ["registered", "pitch", "image"])]
    pub ground: String,
    /// The Python with `trackeval` installed (default: $PITCHCAM_PYTHON, else .venv/bin/python
    /// under the current directory, as scripts/python-env makes it).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

/// `pitchcam tracking score`: MOTChallenge files already written, scored with TrackEval.
#[derive(Debug, Clone, clap::Args)]
pub struct ScoreArgs {
    /// The directory holding gt/SEQ/gt/gt.txt and trackers/NAME/data/SEQ.txt.
    #[arg(long)]
    pub mot_dir: PathBuf,
    /// The sequence's name.
    #[arg(long, default_value = "pitchcam")]
    pub seq: String,
    /// The sequence's length in frames (frames run from 1).
    #[arg(long)]
    pub frames: u64,
    /// The trackers to score (directories under trackers/).
    #[arg(long = "tracker", required = true)]
    pub trackers: Vec<String>,
    /// The Python with `trackeval` installed (as for `eval`).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

/// Scores the files `args` names.
pub fn run_score(
    args: &ScoreArgs,
) -> anyhow::Result<std::collections::BTreeMap<String, TrackerScores>> {
    if args.frames == 0 {
        bail!("--frames must be positive");
    }
    let gt = args
        .mot_dir
        .join("gt")
        .join(&args.seq)
        .join("gt")
        .join("gt.txt");
    if !gt.is_file() {
        bail!("no ground truth at {}", gt.display());
    }
    for t in &args.trackers {
        let path = args
            .mot_dir
            .join("trackers")
            .join(t)
            .join("data")
            .join(format!("{}.txt", args.seq));
        if !path.is_file() {
            bail!("no tracks for {t} at {}", path.display());
        }
    }
    let names: Vec<&str> = args.trackers.iter().map(String::as_str).collect();
    score(
        &python(args.python.as_ref())?,
        &args.mot_dir,
        &args.seq,
        args.frames,
        &names,
    )
}

/// TrackEval's figures for one tracker, fractions in 0..1.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackerScores {
    pub hota: f64,
    pub deta: f64,
    pub assa: f64,
    pub mota: f64,
    pub idf1: f64,
    pub id_switches: u64,
    pub fragmentations: u64,
    pub gt_ids: u64,
    pub tracker_ids: u64,
}

/// The ball tracker's scores on a clip (`--ground registered`).
#[derive(Debug, Clone, Serialize)]
pub struct BallTrackScores {
    /// Frames with the ball in the image (hidden behind a player or not).
    pub frames_with_ball: u64,
    /// Of those, the share whose tracked ball was within 2 m of the truth over the pitch.
    pub tracked_within_2m_share: f64,
    /// Metres from the truth over the pitch, on the frames it was placed.
    pub error_m: Spread95,
    /// Metres from the true height, on the frames the ball was more than 1 m up.
    pub height_error_m: Spread95,
    /// Shares of those frames the tracker called the ball seen, predicted, held and lost.
    pub seen_share: f64,
    pub predicted_share: f64,
    pub held_share: f64,
    pub lost_share: f64,
}

/// Accumulates [`BallTrackScores`].
#[derive(Debug, Default)]
struct BallTally {
    frames: u64,
    within_2m: u64,
    states: [u64; 4],
    errors: Vec<f64>,
    height_errors: Vec<f64>,
}

impl BallTally {
    fn add(&mut self, truth: &TruthBall, estimate: &BallEstimate) {
        if truth.bbox.is_none() {
            return;
        }
        self.frames += 1;
        self.states[match estimate.status {
            BallStatus::Seen => 0,
            BallStatus::Predicted => 1,
            BallStatus::Held(_) => 2,
            BallStatus::Lost => 3,
        }] += 1;
        if let Some(p) = estimate.position_m {
            let e = (p[0] - truth.x_m).hypot(p[1] - truth.y_m);
            self.errors.push(e);
            if e <= 2.0 {
                self.within_2m += 1;
            }
            if truth.z_m > 1.0 {
                self.height_errors.push((p[2] - truth.z_m).abs());
            }
        }
    }

    fn finish(&self) -> BallTrackScores {
        let share = |n: u64| crate::round(n as f64 / self.frames.max(1) as f64, 4);
        BallTrackScores {
            frames_with_ball: self.frames,
            tracked_within_2m_share: share(self.within_2m),
            error_m: Spread95::of(&self.errors),
            height_error_m: Spread95::of(&self.height_errors),
            seen_share: share(self.states[0]),
            predicted_share: share(self.states[1]),
            held_share: share(self.states[2]),
            lost_share: share(self.states[3]),
        }
    }
}

#[derive(Debug, Serialize)]
pub struct EvalReport {
    /// With `--ground registered` or `pitch`: the pitch-plane filter on the true homography;
    /// with `image`, the image-plane filter.
    pub particle_filter: TrackerScores,
    /// "registered", "pitch" or "image": what the main filter kept the players in.
    pub ground: String,
    /// The pitch-plane filter on vision's own registration (`--ground registered`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub particle_filter_registered: Option<TrackerScores>,
    /// The image-plane filter (`--ground pitch`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub particle_filter_image: Option<TrackerScores>,
    /// The frames vision registered (`--ground registered`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub registered_frames: Option<u64>,
    /// The ball tracker's (`--ground registered`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ball: Option<BallTrackScores>,
    pub baseline: TrackerScores,
    /// The tracker's time per frame (colours read and filter stepped; vision excluded), ms.
    pub ms_per_frame: LatencySummary,
    /// Vision's time per frame, ms, for scale.
    pub vision_ms_per_frame: LatencySummary,
    pub frames: u64,
    /// Ground-truth boxes scored, and the detections vision gave.
    pub truth_boxes: u64,
    pub detections: u64,
    /// Of the confirmed tracks' frames matched to a player (box overlap at least 0.5), the
    /// share whose team agrees with the player's under the best mapping of the tracker's two
    /// teams to the simulator's; officials and team-less tracks leave it.
    pub team_agreement: Option<f64>,
    pub particles: usize,
    pub video: String,
}

#[derive(Debug, Deserialize)]
struct TruthFrame {
    frame: u64,
    image_from_pitch: Option<[[f64; 3]; 3]>,
    players: Vec<TruthPerson>,
    #[serde(default)]
    ball: Option<TruthBall>,
}

#[derive(Debug, Deserialize)]
struct TruthPerson {
    id: u32,
    team: String,
    bbox: Option<[f64; 4]>,
    visible: bool,
}

fn mot_line(frame: u64, id: u32, b: [f32; 4], confidence: f32) -> String {
    format!(
        "{},{},{:.2},{:.2},{:.2},{:.2},{:.4},-1,-1,-1\n",
        frame + 1,
        id,
        b[0],
        b[1],
        b[2] - b[0],
        b[3] - b[1],
        confidence
    )
}

/// The Python to score with.
fn python(given: Option<&PathBuf>) -> anyhow::Result<PathBuf> {
    if let Some(p) = given {
        return Ok(p.clone());
    }
    if let Some(p) = std::env::var_os("PITCHCAM_PYTHON") {
        return Ok(PathBuf::from(p));
    }
    let venv = PathBuf::from(".venv/bin/python");
    if venv.is_file() {
        return Ok(venv);
    }
    bail!(
        "no Python with trackeval: run scripts/python-env (it makes .venv), then run this from the checkout, or give --python or PITCHCAM_PYTHON"
    )
}

/// Scores the trackers whose files are under `root` with TrackEval.
pub fn score(
    python_bin: &Path,
    root: &Path,
    seq: &str,
    frames: u64,
    names: &[&str],
) -> anyhow::Result<std::collections::BTreeMap<String, TrackerScores>> {
    let out = Command::new(python_bin)
        .arg("-c")
        .arg(SCORE_SCRIPT)
        .arg(root)
        .arg(seq)
        .arg(frames.to_string())
        .args(names)
        .output()
        .with_context(|| format!("cannot run {}", python_bin.display()))?;
    if !out.status.success() {
        bail!(
            "trackeval failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    serde_json::from_slice(&out.stdout).with_context(|| {
        format!(
            "trackeval printed no scores: {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// Counts team agreement: for each (tracker team, true team) how many matched frames.
#[derive(Debug, Default)]
struct TeamTally {
    counts: [[u64; 2]; 2],
}

impl TeamTally {
    fn add(&mut self, tracker_team: u32, truth_team: &str) {
        let t = match truth_team {
            "home" => 0,
            "away" => 1,
            _ => return,
        };
        if (1..=2).contains(&tracker_team) {
            self.counts[tracker_team as usize - 1][t] += 1;
        }
    }

    fn agreement(&self) -> Option<f64> {
        let c = &self.counts;
        let total = c[0][0] + c[0][1] + c[1][0] + c[1][1];
        (total > 0).then(|| (c[0][0] + c[1][1]).max(c[0][1] + c[1][0]) as f64 / total as f64)
    }
}

/// The configuration's [vision] and [tracking]: `--config`, else the clip's world file when
/// there is one, else the defaults; and where they came from.
fn eval_config(args: &EvalArgs) -> anyhow::Result<(VisionConfig, TrackingConfig, String)> {
    let world = crate::sim::world_path(&args.video);
    let path = match &args.config {
        Some(p) => p.clone(),
        None if world.is_file() => world,
        None => {
            return Ok((
                VisionConfig::default(),
                TrackingConfig::default(),
                "the built-in defaults".into(),
            ));
        }
    };
    let c = pitchcam_runtime::PipelineConfig::load(&path)?;
    Ok((c.vision, c.tracking, path.display().to_string()))
}

/// What the main filter keeps the players in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Plane {
    Registered,
    Pitch,
    Image,
}

pub fn run(args: &EvalArgs) -> anyhow::Result<EvalReport> {
    let (mut vision_config, tracking_config, config_from) = eval_config(args)?;
    let plane = match args.ground.as_str() {
        "registered" => Plane::Registered,
        "pitch" => Plane::Pitch,
        _ => Plane::Image,
    };
    if plane == Plane::Registered {
        if vision_config.mount_m.is_none() {
            bail!(
                "--ground registered needs the camera's mount, and {config_from} gives none: set [vision] mount_m in a --config file (a clip `pitchcam sim render` made of the main camera or the master view has it in its .world.toml), or use --ground pitch"
            );
        }
        // On the pitch the ball is tracked too.
        vision_config.find_ball = true;
    }
    let python_bin = python(args.python.as_ref())?;
    opencv::core::set_num_threads(1)?;
    let truth_file = args
        .truth
        .clone()
        .unwrap_or_else(|| crate::vision_eval::truth_path(&args.video));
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
    let temp;
    let root = match &args.mot_dir {
        Some(d) => d.clone(),
        None => {
            temp = tempfile::tempdir()?;
            temp.path().to_path_buf()
        }
    };
    let seq = "pitchcam";
    // The main filter's tracks, the baseline's, and the second filter's.
    let names: &[&str] = match plane {
        Plane::Registered => &["particle_filter_registered", "baseline", "particle_filter"],
        Plane::Pitch => &["particle_filter", "baseline", "particle_filter_image"],
        Plane::Image => &["particle_filter", "baseline"],
    };
    std::fs::create_dir_all(root.join("gt").join(seq).join("gt"))?;
    let create = |path: PathBuf| -> anyhow::Result<std::io::BufWriter<std::fs::File>> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        Ok(std::io::BufWriter::new(
            std::fs::File::create(&path)
                .with_context(|| format!("cannot write {}", path.display()))?,
        ))
    };
    let mut gt = create(root.join("gt").join(seq).join("gt").join("gt.txt"))?;
    let mut outputs = names
        .iter()
        .map(|n| {
            create(
                root.join("trackers")
                    .join(n)
                    .join("data")
                    .join(format!("{seq}.txt")),
            )
        })
        .collect::<anyhow::Result<Vec<_>>>()?;

    let declared = capture.get(videoio::CAP_PROP_FRAME_COUNT)?.max(0.0) as u64;
    let bar = crate::progress_bar(declared, "tracking eval");
    let mut vision = Vision::new(&vision_config)?;
    let tracker_config = pitchcam_tracking::tracker_config(&tracking_config);
    let mut tracker = Tracker::new(tracker_config);
    let mut second = Tracker::new(tracker_config);
    let mut ball = BallTracker::new(BallConfig::default());
    let mut balls = BallTally::default();
    let mut players_on_pitch = Vec::new();
    let mut registered_frames = 0u64;
    let fps = capture.get(videoio::CAP_PROP_FPS)?;
    let frame_secs = if fps.is_finite() && fps > 0.0 {
        1.0 / fps
    } else {
        0.04
    };
    let mut baseline = GreedyIou::default();
    let grass = GrassColour::default();
    let mut timing = LatencyHistogram::new();
    let mut vision_timing = LatencyHistogram::new();
    let mut teams = TeamTally::default();
    let mut frame = Mat::default();
    let (mut frames, mut truth_boxes, mut detections_total) = (0u64, 0u64, 0u64);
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
        if truth.frame != frames {
            bail!(
                "{} line {}: frame {} where frame {frames} was due",
                truth_file.display(),
                index + 1,
                truth.frame
            );
        }
        let (width, height) = (frame.cols() as f32, frame.rows() as f32);
        let start = Instant::now();
        let analysis = vision.process(&frame)?;
        vision_timing.record_ns(start.elapsed().as_nanos() as u64);

        let start = Instant::now();
        if !frame.is_continuous() {
            bail!("{uri}: the decoder gave a frame with padded rows");
        }
        let image = FrameImage {
            data: frame.data_bytes()?,
            width: width as usize,
            height: height as usize,
            stride_bytes: width as usize * 3,
            format: pitchcam_messages::PixelFormat::Bgr8,
        };
        // Both trackers take the same boxes: vision's, tightened to the player's pixels.
        let boxes: Vec<[f32; 4]> = analysis
            .players
            .iter()
            .map(|b| image.refine(*b, &grass))
            .collect();
        let detections: Vec<Detection> = boxes
            .iter()
            .map(|b| Detection {
                appearance: image.appearance(*b, &grass),
                ..Detection::new(b[0], b[1], b[2], b[3])
            })
            .collect();
        // At a cut the image-plane trackers start again (the players are elsewhere in the
        // new picture); on the pitch plane the players stay where they are, and the new
        // camera's homography shows where they now appear.
        if analysis.cut {
            if plane == Plane::Image {
                tracker.reset();
            }
            if plane == Plane::Pitch {
                second.reset();
            }
            baseline.reset();
        }
        let motion = match &analysis.motion {
            Some(m) if !analysis.cut => CameraMotion {
                scale: m.scale,
                rotation_rad: m.rotation_rad,
                centre: [width / 2.0, height / 2.0],
                shift: [m.centre_dx_px, m.centre_dy_px],
            },
            _ => CameraMotion::NONE,
        };
        let true_ground = || -> anyhow::Result<Ground> {
            let h = truth
                .image_from_pitch
                .and_then(Homography::new)
                .with_context(|| {
                    format!(
                        "{} line {}: no usable image_from_pitch homography (use --ground image)",
                        truth_file.display(),
                        index + 1
                    )
                })?;
            Ok(Ground::Pitch(h))
        };
        tracker.set_view(width, height);
        second.set_view(width, height);
        match plane {
            Plane::Registered => {
                let registration = analysis.registration.filter(|r| {
                    r.state != pitchcam_vision::field::RegistrationState::Lost
                        && r.image_from_pitch.is_some()
                });
                if registration.is_some_and(|r| {
                    r.state == pitchcam_vision::field::RegistrationState::Registered
                }) {
                    registered_frames += 1;
                }
                let h = registration.and_then(|r| r.image_from_pitch);
                let ground = h
                    .and_then(|m| Homography::new([0, 1, 2].map(|r| [0, 1, 2].map(|c| m[(r, c)]))))
                    .map_or(Ground::Image(motion), Ground::Pitch);
                tracker.step_on(&ground, &detections);
                second.step_on(&true_ground()?, &detections);
                // The ball, as the tracking worker tracks it.
                let view = registration.and_then(|r| {
                    BallView::new(
                        &r.image_from_pitch?,
                        r.pose?.fov_deg,
                        f64::from(width),
                        f64::from(height),
                    )
                });
                let sighting = analysis.ball.map(|b| BallSighting {
                    image_px: [b.x_px, b.y_px],
                    shadow_px: b.shadow_px,
                });
                tracker.players_on_pitch(&mut players_on_pitch);
                let estimate = ball.step(
                    frame_secs,
                    view.as_ref(),
                    sighting.as_ref(),
                    &players_on_pitch,
                );
                if let Some(b) = &truth.ball {
                    balls.add(b, &estimate);
                }
            }
            Plane::Pitch => {
                tracker.step_on(&true_ground()?, &detections);
                second.step(&motion, &detections);
            }
            Plane::Image => tracker.step_on(&Ground::Image(motion), &detections),
        }
        timing.record_ns(start.elapsed().as_nanos() as u64);
        detections_total += detections.len() as u64;

        let people: Vec<(&TruthPerson, [f64; 4])> = truth
            .players
            .iter()
            .filter(|p| p.visible)
            .filter_map(|p| p.bbox.map(|b| (p, b)))
            .filter(|(_, b)| b[2] > b[0] && b[3] > b[1])
            .collect();
        for (p, b) in &people {
            truth_boxes += 1;
            writeln!(
                gt,
                "{},{},{:.2},{:.2},{:.2},{:.2},1,1,1",
                frames + 1,
                p.id + 1,
                b[0],
                b[1],
                b[2] - b[0],
                b[3] - b[1]
            )?;
        }
        for t in tracker
            .tracks()
            .iter()
            .filter(|t| t.confirmed && !t.out_of_view() && t.misses <= 6)
        {
            let b = t.bounds();
            let bbox = [b.x0, b.y0, b.x1, b.y1];
            outputs[0].write_all(mot_line(frames, t.id, bbox, t.confidence()).as_bytes())?;
            if let Some((p, _)) = people
                .iter()
                .map(|(p, pb)| (p, iou(bbox, pb.map(|v| v as f32))))
                .filter(|(_, o)| *o >= 0.5)
                .max_by(|a, b| a.1.total_cmp(&b.1))
            {
                teams.add(t.team, &p.team);
            }
        }
        for (id, b) in baseline.step(&boxes) {
            outputs[1].write_all(mot_line(frames, *id, *b, 1.0).as_bytes())?;
        }
        // The second filter: on the pitch as the main one is, its tracks as reported; the
        // image-plane one's, confirmed.
        let on_the_pitch = plane == Plane::Registered;
        if plane != Plane::Image {
            for t in second.tracks().iter().filter(|t| {
                if on_the_pitch {
                    t.confirmed && !t.out_of_view() && t.misses <= 6
                } else {
                    t.confirmed
                }
            }) {
                let b = t.bounds();
                let bbox = [b.x0, b.y0, b.x1, b.y1];
                outputs[2].write_all(mot_line(frames, t.id, bbox, t.confidence()).as_bytes())?;
            }
        }
        frames += 1;
        bar.inc(1);
    }
    bar.finish_and_clear();
    if frames == 0 {
        bail!("{} holds no truth lines", truth_file.display());
    }
    gt.flush()?;
    for o in &mut outputs {
        o.flush()?;
    }
    drop((gt, outputs));
    let mut scores = score(&python_bin, &root, seq, frames, names)?;
    let mut take = |name: &str| {
        scores
            .remove(name)
            .with_context(|| format!("trackeval gave no scores for {name}"))
    };
    Ok(EvalReport {
        particle_filter: take("particle_filter")?,
        ground: args.ground.clone(),
        particle_filter_registered: if plane == Plane::Registered {
            Some(take("particle_filter_registered")?)
        } else {
            None
        },
        particle_filter_image: if plane == Plane::Pitch {
            Some(take("particle_filter_image")?)
        } else {
            None
        },
        registered_frames: (plane == Plane::Registered).then_some(registered_frames),
        ball: (plane == Plane::Registered).then(|| balls.finish()),
        baseline: take("baseline")?,
        ms_per_frame: timing.summary_ms(),
        vision_ms_per_frame: vision_timing.summary_ms(),
        frames,
        truth_boxes,
        detections: detections_total,
        team_agreement: teams.agreement().map(|a| crate::round(a, 4)),
        particles: tracker_config.particles,
        video: uri,
    })
}
