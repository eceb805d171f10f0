//! `pitchcam tracking eval`: runs vision and the tracker over a video, frame by frame, as the
//! workers do (the same `Vision::process`, the same colours read from the frame, the same
//! `Tracker::step`), writes the tracks and the simulator's ground truth in MOTChallenge
//! format, and scores them with TrackEval from PyPI (HOTA, MOTA, IDF1, ID switches), beside a
//! baseline that matches boxes greedily by overlap, frame to frame, with no filter.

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
    BgrImage, CameraMotion, Detection, GrassColour, Ground, Homography, Tracker,
};
use pitchcam_vision::Vision;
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
    /// built-in defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Keep the MOTChallenge files here (gt/SEQ/gt/gt.txt, trackers/NAME/data/SEQ.txt)
    /// instead of a temporary directory.
    #[arg(long)]
    pub mot_dir: Option<PathBuf>,
    /// What the particle filter keeps players in: "pitch" (the pitch plane, through each
    /// frame's ground homography from the truth file, as a calibrated camera would give it),
    /// "registered" (the pitch plane, through vision's own registration of each frame: needs
    /// `vision.mount_m` in --config; a frame it could not register is tracked in the image)
    /// or "image" (image pixels, the camera's motion from vision compensated). With "pitch"
    /// or "registered" the report also scores the image-plane filter, as
    /// `particle_filter_image`.
    #[arg(long, default_value = "pitch", value_parser = ["pitch", "registered", "image"])]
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

#[derive(Debug, Serialize)]
pub struct EvalReport {
    pub particle_filter: TrackerScores,
    /// "pitch" or "image": what `particle_filter` kept the players in.
    pub ground: String,
    /// The image-plane filter, when `particle_filter` is the pitch-plane one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub particle_filter_image: Option<TrackerScores>,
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

pub fn run(args: &EvalArgs) -> anyhow::Result<EvalReport> {
    let (vision_config, tracking_config) = match &args.config {
        Some(path) => {
            let c = pitchcam_runtime::PipelineConfig::load(path)?;
            (c.vision, c.tracking)
        }
        None => (VisionConfig::default(), TrackingConfig::default()),
    };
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
    let on_pitch = args.ground != "image";
    let registered = args.ground == "registered";
    if registered && vision_config.mount_m.is_none() {
        bail!(
            "--ground registered needs the camera's mount: set [vision] mount_m in the --config file"
        );
    }
    let names: &[&str] = if on_pitch {
        &["particle_filter", "baseline", "particle_filter_image"]
    } else {
        &["particle_filter", "baseline"]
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
    let mut image_tracker = Tracker::new(tracker_config);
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
        let image = BgrImage {
            data: frame.data_bytes()?,
            width: width as usize,
            height: height as usize,
            stride_bytes: width as usize * 3,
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
            if !on_pitch {
                tracker.reset();
            }
            image_tracker.reset();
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
        let ground = if registered {
            let h = analysis
                .registration
                .filter(|r| r.state != pitchcam_vision::field::RegistrationState::Lost)
                .and_then(|r| r.image_from_pitch)
                .and_then(|m| Homography::new([0, 1, 2].map(|r| [0, 1, 2].map(|c| m[(r, c)]))));
            match h {
                Some(h) => Ground::Pitch(h),
                None => Ground::Image(motion),
            }
        } else if on_pitch {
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
            Ground::Pitch(h)
        } else {
            Ground::Image(motion)
        };
        tracker.set_view(width, height);
        tracker.step_on(&ground, &detections);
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
        if on_pitch {
            image_tracker.set_view(width, height);
            image_tracker.step(&motion, &detections);
            for t in image_tracker.tracks().iter().filter(|t| t.confirmed) {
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
        particle_filter_image: if on_pitch {
            Some(take("particle_filter_image")?)
        } else {
            None
        },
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
