//! `pitchcam learn`: motor babbling. The robot is driven through its real processes (the
//! camera process with its simulated head and rendered view, and a vision worker on that
//! view) with random pan, tilt and zoom velocity commands; each command, and the field of
//! view it was given at, is paired with the camera motion the robot's vision then reports.
//! The samples and the models fitted to them go to a model file; the held-out prediction
//! error and query time of both model kinds are reported.
//!
//! Each sample takes four frames. The first lets the command settle: its stream time step is
//! `--settle-secs`, long enough for the head's lag and acceleration limits (the head moves in
//! stream time, from one frame's capture stamp to the next). The next three are one frame
//! interval each; the motions vision reports for the last two are measured, and the sample
//! is their mean when they agree (a frame whose tracking failed does not), else the command
//! counts as unmeasured.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use pitchcam_control::model::{
    Babbling, Command, InternalModels, Method, ModelFile, Motion, Sample, reject_outliers,
};
use pitchcam_messages::{
    CameraId, Features, FrameStamp, HeadPose, PtzCommand, commands_topic, features_topic,
    pose_topic,
};
use pitchcam_runtime::{PipelineConfig, config::check_range, monotonic_ns};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::supervise::{RunOptions, ServiceSpec, Supervisor};
use crate::{rms, round};

#[derive(Debug, Args)]
pub struct LearnArgs {
    /// Babbling samples to collect (each is four frames of the robot's view).
    #[arg(long, default_value_t = 2000)]
    pub samples: usize,
    /// Seed of the random commands (and of the RBF centres): the same seed gives the same
    /// model file.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Where to write the model file (versioned JSON, written atomically).
    #[arg(long)]
    pub model: PathBuf,
    /// Pipeline configuration: the head's limits and start pose, and the simulated world and
    /// frame size the robot sees.
    #[arg(long, default_value = "config/demo.toml")]
    pub config: PathBuf,
    /// The robot's frame size WIDTHxHEIGHT (overrides source.width and source.height).
    #[arg(long, value_parser = pitchcam_runtime::parse_size)]
    pub size: Option<(u32, u32)>,
    /// Frame rate of the robot's view (overrides source.fps).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Commands are drawn from [-max, max] on each axis, degrees per second.
    #[arg(long, default_value_t = 20.0)]
    pub max_pan_dps: f64,
    #[arg(long, default_value_t = 6.0)]
    pub max_tilt_dps: f64,
    #[arg(long, default_value_t = 10.0)]
    pub max_fov_dps: f64,
    /// The head is kept within these pans, tilts and fields of view (where it sees the
    /// pitch): a command that would leave them is turned back.
    #[arg(long, default_value = "-30,30", value_parser = parse_pair, allow_hyphen_values = true)]
    pub pan_range_deg: [f64; 2],
    #[arg(long, default_value = "-20,-6", value_parser = parse_pair, allow_hyphen_values = true)]
    pub tilt_range_deg: [f64; 2],
    #[arg(long, default_value = "12,48", value_parser = parse_pair)]
    pub fov_range_deg: [f64; 2],
    /// Stream time each command is given to settle before it is measured, seconds.
    #[arg(long, default_value_t = 0.5)]
    pub settle_secs: f64,
    /// Share of the samples held out to measure prediction error.
    #[arg(long, default_value_t = 0.2)]
    pub held_out: f64,
    /// Write the learn report as JSON to this file.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Directory holding the service binaries (default: beside this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

fn parse_pair(text: &str) -> Result<[f64; 2], String> {
    let (a, b) = text
        .split_once(',')
        .ok_or_else(|| format!("{text:?}: expected LOW,HIGH"))?;
    let parse = |s: &str| {
        s.trim()
            .parse::<f64>()
            .map_err(|e| format!("{text:?}: {s:?} is not a number: {e}"))
    };
    let (lo, hi) = (parse(a)?, parse(b)?);
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(format!("{text:?}: expected finite LOW < HIGH"));
    }
    Ok([lo, hi])
}

/// Residuals beyond this many robust standard deviations make a sample an outlier.
const OUTLIER_SIGMAS: f64 = 40.0;

/// One model kind's held-out scores.
#[derive(Debug, Clone, Serialize)]
pub struct MethodScores {
    /// Forward model: RMSE of the predicted image motion, pixels per frame at the robot's
    /// frame size and rate (x, y), and of the zoom, per mille of scale per frame.
    pub forward_rmse_px_per_frame: [f64; 2],
    pub forward_zoom_rmse_permille_per_frame: f64,
    /// Inverse model: RMSE of the command recovered from the measured motion, deg/s (pan,
    /// tilt, fov).
    pub inverse_rmse_dps: [f64; 3],
    /// The inverse of the forward model: the command recovered from the forward model's
    /// predicted motion, RMSE deg/s (pan, tilt, fov).
    pub round_trip_rmse_dps: [f64; 3],
    /// Time of one inverse query, microseconds (mean over many), and one forward query.
    pub inverse_query_us: f64,
    pub forward_query_us: f64,
    /// Fitting time on the training share, milliseconds.
    pub fit_ms: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct LearnReport {
    pub model: String,
    pub samples: usize,
    pub unmeasured: u64,
    /// Measured samples the forward model could not explain, dropped.
    pub outliers: usize,
    pub train: usize,
    pub held_out: usize,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    pub babbling_secs: f64,
    pub methods: BTreeMap<String, MethodScores>,
    pub processes: Vec<crate::report::ProcessRecord>,
}

/// Runs the babbling and writes the model; returns the report.
pub fn run(args: &LearnArgs) -> anyhow::Result<LearnReport> {
    if args.samples < 20 {
        bail!("--samples {}: at least 20 are needed", args.samples);
    }
    for (name, v, range) in [
        ("--max-pan-dps", args.max_pan_dps, 0.1..=200.0),
        ("--max-tilt-dps", args.max_tilt_dps, 0.1..=200.0),
        ("--max-fov-dps", args.max_fov_dps, 0.0..=100.0),
        ("--settle-secs", args.settle_secs, 0.05..=10.0),
        ("--held-out", args.held_out, 0.05..=0.5),
    ] {
        check_range(name, v, range).map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let mut config = PipelineConfig::load(&args.config)?;
    if let Some((w, h)) = args.size {
        (config.source.width, config.source.height) = (Some(w), Some(h));
    }
    if let Some(fps) = args.fps {
        config.source.fps = Some(fps);
    }
    // The robot babbles under its own camera ids, beside any pipeline that runs.
    config.camera = "learn".into();
    config.camera_head.view_camera = "learn-view".into();
    config.camera_head.render_view = true;
    config.camera_head.latency_csv = None;
    config.camera_head.report_interval_secs = 0.0;
    config.source.uri = "sim".into();
    config.validate()?;
    let (width, height, fps) = (
        config.source.width.unwrap_or(1280),
        config.source.height.unwrap_or(720),
        config.source.fps.unwrap_or(25.0),
    );
    let bin_dir = crate::bin_dir(args.bin_dir.clone())?;
    let services = vec![
        ServiceSpec::new("pitchcam-camera"),
        ServiceSpec::robot_vision(&config),
    ];
    let supervisor = Supervisor::with_services(config.clone(), RunOptions::new(bin_dir), services)?;
    let started = Instant::now();
    let (report, babbled) = supervisor.run_driven(|| babble(args, &config))?;
    let (measured, unmeasured) = babbled?;
    let (samples, outliers) = reject_outliers(&measured, args.seed, OUTLIER_SIGMAS);
    let babbling_secs = started.elapsed().as_secs_f64();
    if !report.all_ok() {
        let failed: Vec<String> = report
            .processes
            .iter()
            .filter(|p| p.exit != "ok")
            .map(|p| format!("{}: {}", p.name, p.exit))
            .collect();
        tracing::warn!(failed = ?failed, "a babbling process did not exit cleanly");
    }
    let babbling = Babbling {
        seed: args.seed,
        width,
        height,
        fps,
        max_pan_dps: args.max_pan_dps,
        max_tilt_dps: args.max_tilt_dps,
        max_fov_dps: args.max_fov_dps,
        fov_range_deg: args.fov_range_deg,
        unmeasured,
        outliers: outliers as u64,
    };
    let methods = evaluate(&samples, &babbling, args.held_out);
    let file = ModelFile::new(babbling, samples);
    file.save(&args.model)?;
    let n = file.samples.len();
    let held = ((n as f64) * args.held_out).round() as usize;
    Ok(LearnReport {
        model: args.model.display().to_string(),
        samples: n,
        unmeasured,
        outliers,
        train: n - held,
        held_out: held,
        width,
        height,
        fps,
        babbling_secs: (babbling_secs * 10.0).round() / 10.0,
        methods,
        processes: report.processes,
    })
}

/// The babbling itself, against the camera and robot vision processes.
fn babble(args: &LearnArgs, config: &PipelineConfig) -> anyhow::Result<(Vec<Sample>, u64)> {
    let camera: CameraId = config.camera.parse()?;
    let view: CameraId = config.camera_head.view_camera.parse()?;
    let node = pitchcam_runtime::ipc::node("pitchcam-learn")?;
    let commands = commands_topic(&node, &camera)?.publisher()?;
    let features = features_topic(&node, &view)?.subscriber()?;
    let poses = pose_topic(&node, &camera)?.subscriber()?;
    let fps = config.source.fps.unwrap_or(25.0);
    let frame_ns = (1e9 / fps) as u64;
    let settle_ns = (args.settle_secs * 1e9) as u64;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let bar = crate::progress_bar(args.samples as u64, "babbling");
    bar.set_message("samples");
    let mut sequence = 0u64;
    let mut capture_ns = monotonic_ns();
    let h = &config.camera_head;
    let mut pose = HeadPose {
        pan_deg: h.start_pan_deg as f32,
        tilt_deg: h.start_tilt_deg as f32,
        fov_deg: h.start_fov_deg as f32,
        ..HeadPose::default()
    };
    let mut samples = Vec::with_capacity(args.samples);
    let mut unmeasured = 0u64;
    let mut send = |command: Command, step_ns: u64, sequence: u64| -> anyhow::Result<FrameStamp> {
        capture_ns += step_ns;
        let stamp = FrameStamp {
            sequence,
            capture_ns,
        };
        let now = monotonic_ns();
        commands.send_value(PtzCommand {
            stamp,
            frame_published_ns: now,
            vision_received_ns: now,
            features_ns: now,
            command_ns: now,
            pan_dps: command.pan_dps as f32,
            tilt_dps: command.tilt_dps as f32,
            fov_dps: command.fov_dps as f32,
            ..PtzCommand::default()
        })?;
        Ok(stamp)
    };
    // The first frame only starts the view.
    send(Command::default(), 0, sequence)?;
    wait_for(&features, &poses, sequence)?;
    while samples.len() < args.samples {
        if unmeasured as usize > args.samples * 2 + 50 {
            bail!(
                "the robot's vision measured no motion for {unmeasured} of the commands: it does not see the pitch (check --pan-range-deg, --tilt-range-deg)"
            );
        }
        let command = draw(&mut rng, args, &pose);
        // Settle, then three frames: the motions of the last two are measured, and must agree.
        let mut frames = Vec::with_capacity(4);
        for step in [settle_ns, frame_ns, frame_ns, frame_ns] {
            sequence += 1;
            send(command, step, sequence)?;
            frames.push(wait_for(&features, &poses, sequence)?);
        }
        let interval = frame_ns as f64 / 1e9;
        let a = Motion::from_features(&frames[2].0, interval);
        let b = Motion::from_features(&frames[3].0, interval);
        // The zoom state of the measured frames: between the poses they started from.
        let fov_deg = (frames[1].1.fov_deg as f64 + frames[2].1.fov_deg as f64) / 2.0;
        pose = frames[3].1;
        match (a, b) {
            (Some(a), Some(b)) if agree(&a, &b) => samples.push(Sample {
                fov_deg,
                command,
                motion: Motion {
                    x: (a.x + b.x) / 2.0,
                    y: (a.y + b.y) / 2.0,
                    zoom: (a.zoom + b.zoom) / 2.0,
                },
            }),
            _ => unmeasured += 1,
        }
        bar.set_position(samples.len() as u64);
    }
    bar.finish_and_clear();
    commands.send_value(PtzCommand {
        stamp: FrameStamp {
            sequence: sequence + 1,
            capture_ns: capture_ns + frame_ns,
        },
        flags: pitchcam_messages::flags::END_OF_STREAM,
        ..PtzCommand::default()
    })?;
    Ok((samples, unmeasured))
}

/// Two measurements of one steady motion agree: within 0.01 image widths per second (0.26 px
/// per frame at 1280 px and 50 fps) and 0.01 of zoom per second, plus 10 %. A frame whose
/// tracking failed reports motion far outside that.
fn agree(a: &Motion, b: &Motion) -> bool {
    let close = |p: f64, q: f64| (p - q).abs() <= 0.01 + 0.1 * p.abs().max(q.abs());
    close(a.x, b.x) && close(a.y, b.y) && close(a.zoom, b.zoom)
}

/// A random command, turned back on any axis where it would take the head out of range.
fn draw(rng: &mut ChaCha8Rng, args: &LearnArgs, pose: &HeadPose) -> Command {
    let mut c = Command {
        pan_dps: rng.gen_range(-args.max_pan_dps..=args.max_pan_dps),
        tilt_dps: rng.gen_range(-args.max_tilt_dps..=args.max_tilt_dps),
        fov_dps: if args.max_fov_dps > 0.0 {
            rng.gen_range(-args.max_fov_dps..=args.max_fov_dps)
        } else {
            0.0
        },
    };
    // Where the head would be after this sample's frames.
    let secs = args.settle_secs + 0.15;
    let turn = |v: &mut f64, at: f32, [lo, hi]: [f64; 2]| {
        let next = at as f64 + *v * secs;
        if next < lo || next > hi {
            *v = -*v;
        }
    };
    turn(&mut c.pan_dps, pose.pan_deg, args.pan_range_deg);
    turn(&mut c.tilt_dps, pose.tilt_deg, args.tilt_range_deg);
    turn(&mut c.fov_dps, pose.fov_deg, args.fov_range_deg);
    c
}

/// Waits, on the features topic's wake-ups, for the robot's vision to report `sequence`,
/// and returns its features with the head's pose of that frame.
fn wait_for(
    features: &pitchcam_messages::TopicSubscriber<Features, ()>,
    poses: &pitchcam_messages::TopicSubscriber<HeadPose, ()>,
    sequence: u64,
) -> anyhow::Result<(Features, HeadPose)> {
    const PATIENCE: Duration = Duration::from_secs(10);
    let deadline = Instant::now() + PATIENCE;
    let mut found: Option<Features> = None;
    let mut pose: Option<HeadPose> = None;
    loop {
        while let Some(p) = poses.receive_value()? {
            if p.stamp.sequence == sequence {
                pose = Some(p);
            }
        }
        while let Some(f) = features.receive_value()? {
            if f.is_end_of_stream() {
                bail!("the robot's vision ended before frame {sequence}");
            }
            if f.stamp.sequence == sequence {
                found = Some(f);
            }
        }
        if let (Some(f), Some(p)) = (found, pose) {
            return Ok((f, p));
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            bail!(
                "the robot's vision did not report frame {sequence} within {PATIENCE:?} (is pitchcam-vision running on the robot's view?)"
            );
        }
        features
            .listener()
            .timed_wait(|_| {}, left.min(Duration::from_millis(500)))
            .context("waiting for the robot's vision")?;
    }
}

/// Fits both kinds on the training share (a seeded shuffle) and scores them on the rest.
pub fn evaluate(
    samples: &[Sample],
    babbling: &Babbling,
    held_out: f64,
) -> BTreeMap<String, MethodScores> {
    let mut order: Vec<usize> = (0..samples.len()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(babbling.seed ^ 0x5eed);
    for i in (1..order.len()).rev() {
        order.swap(i, rng.gen_range(0..=i));
    }
    let held = ((samples.len() as f64) * held_out).round() as usize;
    let test: Vec<Sample> = order[..held].iter().map(|&i| samples[i]).collect();
    let train: Vec<Sample> = order[held..].iter().map(|&i| samples[i]).collect();
    let px = babbling.width as f64 / babbling.fps;
    let mut out = BTreeMap::new();
    for method in [Method::Knn, Method::Rbf] {
        let t = Instant::now();
        let models = InternalModels::fit(method, &train, babbling.seed);
        let fit_ms = t.elapsed().as_secs_f64() * 1000.0;
        let mut fwd = [Vec::new(), Vec::new(), Vec::new()];
        let mut inv = [Vec::new(), Vec::new(), Vec::new()];
        let mut trip = [Vec::new(), Vec::new(), Vec::new()];
        for s in &test {
            let m = models.expected_motion(s.fov_deg, s.command);
            fwd[0].push((m.x - s.motion.x) * px);
            fwd[1].push((m.y - s.motion.y) * px);
            fwd[2].push(((m.zoom - s.motion.zoom) / babbling.fps).exp_m1() * 1000.0);
            let c = models.command_for(s.fov_deg, s.motion).as_array();
            let back = models.command_for(s.fov_deg, m).as_array();
            for (i, truth) in s.command.as_array().iter().enumerate() {
                inv[i].push(c[i] - truth);
                trip[i].push(back[i] - truth);
            }
        }
        let queries = 20_000;
        let t = Instant::now();
        let mut sink = 0.0;
        for i in 0..queries {
            let s = &test[i % test.len().max(1)];
            sink += models.command_for(s.fov_deg, s.motion).pan_dps;
        }
        let inverse_query_us = t.elapsed().as_secs_f64() * 1e6 / queries as f64;
        let t = Instant::now();
        for i in 0..queries {
            let s = &test[i % test.len().max(1)];
            sink += models.expected_motion(s.fov_deg, s.command).x;
        }
        let forward_query_us = t.elapsed().as_secs_f64() * 1e6 / queries as f64;
        std::hint::black_box(sink);
        out.insert(
            method.to_string(),
            MethodScores {
                forward_rmse_px_per_frame: [
                    round(rms(fwd[0].iter().copied()), 4),
                    round(rms(fwd[1].iter().copied()), 4),
                ],
                forward_zoom_rmse_permille_per_frame: round(rms(fwd[2].iter().copied()), 4),
                inverse_rmse_dps: inv.map(|e| round(rms(e.into_iter()), 4)),
                round_trip_rmse_dps: trip.map(|e| round(rms(e.into_iter()), 4)),
                inverse_query_us: round(inverse_query_us, 3),
                forward_query_us: round(forward_query_us, 3),
                fit_ms: round(fit_ms, 1),
            },
        );
    }
    out
}

impl LearnReport {
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut out = String::new();
        let _ = writeln!(
            out,
            "pitchcam learn: {} samples ({} held out; {} commands unmeasured, {} outliers dropped) at {}x{}, {} fps, in {:.1} s -> {}",
            self.samples,
            self.held_out,
            self.unmeasured,
            self.outliers,
            self.width,
            self.height,
            self.fps,
            self.babbling_secs,
            self.model
        );
        let _ = writeln!(
            out,
            "{:<6} {:>22} {:>12} {:>26} {:>26} {:>10} {:>10}",
            "model",
            "forward px/frame x,y",
            "zoom o/oo",
            "inverse deg/s pan,tilt,fov",
            "round trip pan,tilt,fov",
            "inv us",
            "fwd us"
        );
        for (name, s) in &self.methods {
            let _ = writeln!(
                out,
                "{:<6} {:>22} {:>12.3} {:>26} {:>26} {:>10.2} {:>10.2}",
                name,
                format!(
                    "{:.3}, {:.3}",
                    s.forward_rmse_px_per_frame[0], s.forward_rmse_px_per_frame[1]
                ),
                s.forward_zoom_rmse_permille_per_frame,
                format!(
                    "{:.2}, {:.2}, {:.2}",
                    s.inverse_rmse_dps[0], s.inverse_rmse_dps[1], s.inverse_rmse_dps[2]
                ),
                format!(
                    "{:.2}, {:.2}, {:.2}",
                    s.round_trip_rmse_dps[0], s.round_trip_rmse_dps[1], s.round_trip_rmse_dps[2]
                ),
                s.inverse_query_us,
                s.forward_query_us
            );
        }
        out
    }
}
