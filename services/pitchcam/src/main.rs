use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use pitchcam::{RunOptions, Supervisor, parse_size};
use pitchcam_runtime::PipelineConfig;
use pitchcam_runtime::config::Pace;

/// pitchcam: a robotic PTZ camera that films football the way a trained cameraman does.
#[derive(Debug, Parser)]
#[command(name = "pitchcam", version)]
struct Cli {
    #[command(subcommand)]
    command: Commands,
}

#[derive(Debug, Subcommand)]
enum Commands {
    /// Start a pipeline (grabber, vision, control, camera: one process each; the tracking
    /// worker when tracking.enabled is on, as by default; and a second vision worker on the
    /// robot's own view when camera_head.render_view is on and control imitates), supervise
    /// it, and print a latency table when it stops (Ctrl-C, SIGTERM, the source's end, or
    /// --frames).
    ///
    /// A process that exits before the end of the stream (a crash, kill -9, any exit) is
    /// started again and carries on: the grabber with the next frame, the camera with the
    /// head where it was and its latency log appended to. Ctrl-C or SIGTERM stops the source
    /// first and lets the workers finish their frames; a second one stops everything. The
    /// table and the report account for every frame, per stage: published = processed +
    /// skipped + rejected + lost.
    ///
    /// Exit codes: 0 every frame was processed or counted as skipped and no process failed
    /// for good; 2 a bad configuration or argument; 3 a fault was recovered from, with frames
    /// lost; 4 a process failed for good (its restart limit reached), the source failed
    /// (missing, truncated, refused, silent, or a stream that stalled past its reopen
    /// attempts), or the pipeline could not start (another one runs on the same camera id
    /// and prefix, a process never became ready); 1 the report could not be written.
    Run(RunArgs),
    /// Motor babbling: drive the robot camera (through its real camera and vision processes)
    /// with random pan, tilt and zoom commands, learn its forward and inverse models (KNN and
    /// RBF) from what its vision sees, write them to a model file, and report their held-out
    /// error and query time.
    Learn(pitchcam::learn::LearnArgs),
    /// Learn the framing policy (KNN and autoregressive) from the calibrated simulated
    /// cameraman and the first half of SkillCorner's broadcast tracking of a real match (or,
    /// with --style tight, from the simulator's tight operator alone), and write it to a
    /// policy file. The same seed gives the same file, byte for byte.
    LearnFraming(pitchcam::framing::LearnFramingArgs),
    /// Frame a match from positions on the pitch with a learnt policy: one camera pose and
    /// footprint per moment.
    Frame(pitchcam::framing::FrameArgs),
    /// The framing policy offline: score a policy file (on SkillCorner's held-out half and
    /// against the calibrated simulated cameraman, beside a camera aimed at the ball and the
    /// previous view held), score a policy-mode run against the cameraman, and picture it.
    #[command(subcommand)]
    Framing(FramingCommands),
    /// Learn the director (a hidden semi-Markov model over the broadcast cameras: shot
    /// lengths per camera, cuts by the ball's zone) from the simulator's director's cut of
    /// several matches and the main-camera runs of the first half of SkillCorner's broadcast
    /// tracking, and write it to a director file.
    LearnDirector(pitchcam::director::LearnDirectorArgs),
    /// The director offline: score a director file against the simulator's director on
    /// held-out matches and SkillCorner's held-out half, beside the baselines.
    #[command(subcommand)]
    Director(DirectorCommands),
    /// Imitate a cameraman from his video with the learnt inverse model, in the paper's `flow`
    /// mode and the drift-free `anchored` mode, through the real pipeline; score both against
    /// his ground truth, and plot and picture them.
    Imitate(pitchcam::imitate::ImitateArgs),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(BenchCommands),
    /// The football simulator: render clips with ground truth, or stills.
    #[command(subcommand)]
    Sim(SimCommands),
    /// Vision offline: score the feature extractor against the simulator's ground truth.
    #[command(subcommand)]
    Vision(VisionCommands),
    /// Player tracking offline: score the particle filter with TrackEval.
    #[command(subcommand)]
    Tracking(TrackingCommands),
}

#[derive(Debug, Subcommand)]
enum DirectorCommands {
    /// Score a director file; print (and with --report write) the evaluation as JSON: the
    /// learnt director and the baselines (always the main camera, the best fixed rotation),
    /// each with agreement, cut_timing_within_1s, ks_simulator and ks_skillcorner.
    Eval(pitchcam::director::DirectorEvalArgs),
    /// Render the learnt director's programme of a simulated match: each frame from the
    /// camera it puts on air, labelled with it and with the simulator's director's choice.
    Clip(pitchcam::director::DirectorClipArgs),
}

#[derive(Debug, Subcommand)]
enum FramingCommands {
    /// Score a policy file; print (and with --report write) the comparison as JSON.
    Eval(pitchcam::framing::FramingEvalArgs),
    /// Score how a simulated run in policy mode framed the match (from the camera's latency
    /// log) against the cameraman of its policy's style on the same frames (the calibrated
    /// main one, or the tight operator): footprint IoU, pose error, the ball in view,
    /// smoothness.
    Score(pitchcam::framing::FramingScoreArgs),
    /// A side-by-side clip of a simulated run in policy mode: the cameraman's picture (of the
    /// policy's style) and the robot's, frame by frame.
    Clip(pitchcam::framing::FramingClipArgs),
}

#[derive(Debug, Subcommand)]
enum TrackingCommands {
    /// Run vision and the particle filter over a video, write tracks and ground truth in
    /// MOTChallenge format, and score them with TrackEval (HOTA, MOTA, IDF1, ID switches)
    /// beside a greedy-overlap baseline; print and optionally write the scores as JSON.
    /// Needs a Python with `trackeval` (scripts/python-env makes one in .venv).
    Eval(pitchcam::tracking_eval::EvalArgs),
    /// Score MOTChallenge files already written (any tracker's) with TrackEval; print the
    /// figures of each tracker as JSON.
    Score(pitchcam::tracking_eval::ScoreArgs),
}

#[derive(Debug, Subcommand)]
enum VisionCommands {
    /// Run vision over a video and score pitch IoU, players, camera motion, cuts and shot
    /// types against its ground truth; print and optionally write the scores as JSON.
    Eval(pitchcam::vision_eval::EvalArgs),
}

#[derive(Debug, Subcommand)]
enum SimCommands {
    /// Render a clip (H.264 MP4) and its ground truth (one JSON line per frame).
    Render(pitchcam::sim::RenderArgs),
    /// Render one still (PNG) for a quick look.
    Frame(pitchcam::sim::FrameArgs),
}

#[derive(Debug, Args)]
struct RunArgs {
    /// Pipeline configuration (TOML); see config/demo.toml (the simulator) and
    /// config/live.toml (a live stream driving a VISCA camera).
    /// Given more than once, one pipeline per file runs at once (several cameras: each its
    /// own camera id, source, processes and report section; one metrics page for all).
    #[arg(long, default_value = "config/demo.toml")]
    config: Vec<PathBuf>,
    /// Print the configuration as it resolves (the file, every default, and the options
    /// given here) as TOML, checked, and exit without running.
    #[arg(long)]
    print_config: bool,
    /// Stop after this many frames (overrides source.frames).
    #[arg(long)]
    frames: Option<u64>,
    /// Write the run report as JSON to this file.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Frame source (overrides source.uri): "sim", "file:PATH", a stream URL (rtsp://...),
    /// "gst:PIPELINE" (a GStreamer pipeline: decklinkvideosrc, v4l2src, srtsrc, NDI...),
    /// "v4l2:/dev/videoN", or "raw:PATH" (raw frames, .y4m/.uyvy/.nv12/.bgr, held in memory
    /// and delivered at the frame rate, as a capture card).
    /// A video or stream named here keeps its own frame size and rate (the configuration's
    /// are for the simulator) unless --size or --fps is given too.
    #[arg(long)]
    source: Option<String>,
    /// Frame size WIDTHxHEIGHT (overrides source.width and source.height).
    #[arg(long, value_parser = parse_size)]
    size: Option<(u32, u32)>,
    /// Frames per second (overrides source.fps).
    #[arg(long)]
    fps: Option<f64>,
    /// Who sets the pace (overrides source.pace): "source" (a live stream or capture, read as
    /// it delivers; the default for them), "timer" (one frame per frame interval; the default
    /// for files and the simulator) or "unpaced" (as fast as frames can be made).
    #[arg(long, value_parser = parse_pace)]
    pace: Option<Pace>,
    /// Start the video again when it ends (sets source.loop).
    #[arg(long = "loop")]
    loop_video: bool,
    /// Camera id (overrides camera); services are named pitchcam/<camera>/...
    #[arg(long)]
    camera: Option<String>,
    /// Per-frame latency budget in microseconds (overrides budget_us).
    #[arg(long)]
    budget_us: Option<u64>,
    /// Write one CSV line per frame (sequence, latencies, head position) to this file.
    #[arg(long)]
    latency_csv: Option<PathBuf>,
    /// Run the director beside the pipelines (see config/director.toml): it chooses the
    /// camera on air among the run's cameras and publishes it on pitchcam/programme; the
    /// report gets a director section.
    #[arg(long)]
    director: Option<PathBuf>,
    /// With --director: log each cut of the programme to this file, CSV, as it happens.
    #[arg(long, requires = "director")]
    programme_log: Option<PathBuf>,
    /// With --director: record the programme (the picture of the camera on air, cut as the
    /// director cuts) to this file, H.264 (.mp4 or .mkv), at the first camera's size and
    /// rate. Each camera's pipeline needs source.extra_frame_readers = 1.
    #[arg(long, requires = "director")]
    record_programme: Option<PathBuf>,
    /// Directory holding the service binaries (default: beside this executable).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// Serve Prometheus metrics at http://ADDR/metrics (overrides metrics.listen), e.g.
    /// 127.0.0.1:9464: frames per stage, over budget, restarts, latency histograms, pose.
    #[arg(long)]
    metrics: Option<String>,
    /// Run the monitor and serve its drawing at http://ADDR/ (overrides monitor.listen),
    /// e.g. 127.0.0.1:8090: the frames with the pitch outline, players, tracks, flow, shot,
    /// cut, the robot's command and the latency, as MJPEG in a small page.
    #[arg(long)]
    monitor: Option<String>,
    /// Run the monitor and write its drawing to this video file (overrides monitor.record).
    #[arg(long)]
    record: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
enum BenchCommands {
    /// Frame latency between two processes: iceoryx2 zero-copy with event wake-up, and a Unix
    /// domain socket (copying) as the baseline, in the same run.
    Transport(pitchcam_bench::transport::TransportArgs),
    /// Simulator render time per frame on one core, with a pitch-only render and a frame copy
    /// measured in the same run.
    Render(pitchcam_bench::render::RenderArgs),
    /// Vision's time per frame on one core (with each step's), against a frame copy and a
    /// full-resolution HSV conversion measured in the same run.
    Vision(pitchcam_bench::vision::VisionArgs),
    /// One internal-model query (KNN and RBF, inverse and forward) and one anchored
    /// registration, against the hand-written model, on one core.
    Models(pitchcam_bench::models::ModelsArgs),
    /// The framing policy's step (KNN and autoregressive), what control does per tracks
    /// message in policy mode, beside the geometry of a camera aimed at the ball.
    Framing(pitchcam_bench::framing::FramingArgs),
    /// One step of the learnt director (what pitchcam-director does per tracks message),
    /// against the simulator's rule-based director's step, in the same run on one core.
    Director(pitchcam_bench::director::DirectorArgs),
    /// What pitchcam-bridge adds to a command's latency over loopback: a command through two
    /// bridges and Zenoh, from one iceoryx2 prefix to another, against iceoryx2 alone.
    Bridge(pitchcam_bench::bridge::BridgeArgs),
    /// The particle filter's time per frame for 25 players with 200 particles each, in the
    /// image and on the pitch plane, with the colours read, against the greedy-overlap
    /// baseline in the same run.
    Tracking(pitchcam_bench::tracking::TrackingArgs),
    /// N camera pipelines at once from raw: sources (a simulated clip held in memory,
    /// delivered at the frame rate): capture to command, the share within budget, skips and
    /// CPU per camera, against a frame copy measured in the same run.
    Cameras(pitchcam_bench::cameras::CamerasArgs),
    /// Decoding a file into a frame's sample through OpenCV's FFmpeg backend, split into
    /// decode and retrieve (conversion and OpenCV's copy into the sample), against a frame
    /// copy and a YUV to BGR conversion measured in the same run.
    Decode(pitchcam_bench::decode::DecodeArgs),
    /// The receiving side of `bench transport` (started by it).
    #[command(hide = true)]
    TransportPeer(pitchcam_bench::transport::PeerArgs),
}

fn parse_pace(text: &str) -> Result<Pace, String> {
    match text {
        "source" => Ok(Pace::Source),
        "timer" | "realtime" => Ok(Pace::Timer),
        "unpaced" | "fast" => Ok(Pace::Unpaced),
        _ => Err(format!(
            "{text:?}: expected \"source\", \"timer\" or \"unpaced\""
        )),
    }
}

fn main() -> ExitCode {
    let _log = pitchcam_runtime::service::init_tracing();
    pitchcam_runtime::ipc::owner_only_files();
    let cli = Cli::parse();
    let result = match cli.command {
        Commands::Run(args) => run(args),
        Commands::Bench(BenchCommands::Transport(args)) => {
            pitchcam_bench::transport::run(&args).map(|()| ExitCode::SUCCESS)
        }
        Commands::Bench(BenchCommands::Render(args)) => {
            pitchcam_bench::render::run(&args).map(|()| ExitCode::SUCCESS)
        }
        Commands::Bench(BenchCommands::Models(args)) => {
            pitchcam_bench::models::run(&args).map(|()| ExitCode::SUCCESS)
        }
        Commands::Bench(BenchCommands::Director(args)) => {
            pitchcam_bench::director::run(&args).map(|()| ExitCode::SUCCESS)
        }
        Commands::Bench(BenchCommands::Bridge(args)) => {
            pitchcam_bench::bridge::run(&args).map(|()| ExitCode::SUCCESS)
        }
        Commands::Bench(BenchCommands::Framing(args)) => {
            pitchcam_bench::framing::run(&args).map(|()| ExitCode::SUCCESS)
        }
        Commands::Bench(BenchCommands::Tracking(args)) => {
            pitchcam_bench::tracking::run(&args).map(|()| ExitCode::SUCCESS)
        }
        Commands::Bench(BenchCommands::Decode(args)) => {
            pitchcam_bench::decode::run(&args).map(|()| ExitCode::SUCCESS)
        }
        Commands::Bench(BenchCommands::Cameras(args)) => {
            pitchcam_bench::cameras::run(&args).map(|()| ExitCode::SUCCESS)
        }
        Commands::Bench(BenchCommands::Vision(args)) => {
            pitchcam_bench::vision::run(&args).map(|()| ExitCode::SUCCESS)
        }
        Commands::Sim(SimCommands::Render(args)) => {
            pitchcam::sim::render(&args).map(|()| ExitCode::SUCCESS)
        }
        Commands::Sim(SimCommands::Frame(args)) => {
            pitchcam::sim::frame(&args).map(|()| ExitCode::SUCCESS)
        }
        Commands::Vision(VisionCommands::Eval(args)) => {
            pitchcam::vision_eval::run(&args).and_then(|r| print_report(&r, args.report.as_ref()))
        }
        Commands::Tracking(TrackingCommands::Eval(args)) => {
            pitchcam::tracking_eval::run(&args).and_then(|r| print_report(&r, args.report.as_ref()))
        }
        Commands::Tracking(TrackingCommands::Score(args)) => {
            pitchcam::tracking_eval::run_score(&args).and_then(|scores| print_report(&scores, None))
        }
        Commands::Learn(args) => learn(&args),
        Commands::LearnFraming(args) => {
            pitchcam::framing::learn(&args).and_then(|r| print_report(&r, None))
        }
        Commands::Frame(args) => pitchcam::framing::frame(&args).map(|n| {
            pitchcam::print_quietly(&format!(
                "pitchcam frame: {n} moments framed -> {}\n",
                args.out.display()
            ));
            ExitCode::SUCCESS
        }),
        Commands::Framing(FramingCommands::Clip(args)) => pitchcam::framing::clip(&args).map(|n| {
            pitchcam::print_quietly(&format!(
                "pitchcam framing clip: {n} frames -> {}\n",
                args.out.display()
            ));
            ExitCode::SUCCESS
        }),
        Commands::Framing(FramingCommands::Score(args)) => {
            pitchcam::framing::score(&args).and_then(|r| print_report(&r, args.report.as_ref()))
        }
        Commands::LearnDirector(args) => {
            pitchcam::director::learn(&args).and_then(|r| print_report(&r, None))
        }
        Commands::Director(DirectorCommands::Clip(args)) => {
            pitchcam::director::clip(&args).map(|n| {
                pitchcam::print_quietly(&format!(
                    "pitchcam director clip: {n} frames -> {}\n",
                    args.out.display()
                ));
                ExitCode::SUCCESS
            })
        }
        Commands::Director(DirectorCommands::Eval(args)) => {
            pitchcam::director::eval(&args).and_then(|r| print_report(&r, args.report.as_ref()))
        }
        Commands::Framing(FramingCommands::Eval(args)) => {
            pitchcam::framing::eval(&args).and_then(|r| print_report(&r, args.report.as_ref()))
        }
        Commands::Imitate(args) => pitchcam::imitate::run(&args).map(|r| {
            pitchcam::print_quietly(&r.table());
            ExitCode::SUCCESS
        }),
        Commands::Bench(BenchCommands::TransportPeer(args)) => {
            pitchcam_bench::transport::run_peer(&args).map(|()| ExitCode::SUCCESS)
        }
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("pitchcam: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Prints an evaluation's report as JSON, and writes it to `path` when one is given.
fn print_report(
    report: &impl serde::Serialize,
    path: Option<&PathBuf>,
) -> anyhow::Result<ExitCode> {
    let text = serde_json::to_string_pretty(report)?;
    if let Some(path) = path {
        std::fs::write(path, &text)
            .with_context(|| format!("cannot write report {}", path.display()))?;
    }
    pitchcam::print_quietly(&format!("{text}\n"));
    Ok(ExitCode::SUCCESS)
}

fn learn(args: &pitchcam::learn::LearnArgs) -> anyhow::Result<ExitCode> {
    let report = pitchcam::learn::run(args)?;
    if let Some(path) = &args.report {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("cannot write report {}", path.display()))?;
    }
    pitchcam::print_quietly(&report.table());
    Ok(ExitCode::SUCCESS)
}

fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    // A director chooses between cameras: a run with one goes the several cameras' way.
    let several = args.config.len() > 1 || args.director.is_some();
    if several {
        let per_camera = [
            ("--source", args.source.is_some()),
            ("--size", args.size.is_some()),
            ("--fps", args.fps.is_some()),
            ("--camera", args.camera.is_some()),
            ("--latency-csv", args.latency_csv.is_some()),
            ("--monitor", args.monitor.is_some()),
            ("--record", args.record.is_some()),
        ];
        if let Some((option, _)) = per_camera.iter().find(|(_, given)| *given) {
            eprintln!(
                "pitchcam: error: {option} is one camera's: with several --config, set it in that camera's configuration file"
            );
            return Ok(ExitCode::from(2));
        }
    }
    let mut configs = Vec::new();
    for path in &args.config {
        let mut config = match PipelineConfig::load(path) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("pitchcam: error: {e}");
                return Ok(ExitCode::from(2));
            }
        };
        apply_overrides(&args, &mut config);
        if let Err(e) = config.validate() {
            eprintln!("pitchcam: error: {}: {e}", path.display());
            return Ok(ExitCode::from(2));
        }
        if let Some(other) = configs
            .iter()
            .find(|c: &&PipelineConfig| c.camera == config.camera)
        {
            eprintln!(
                "pitchcam: error: {}: camera {:?} is already another configuration's: each camera needs its own id",
                path.display(),
                other.camera
            );
            return Ok(ExitCode::from(2));
        }
        configs.push(config);
    }
    if args.print_config {
        for mut config in configs {
            config.source.pace = Some(config.source.pace());
            pitchcam::print_quietly(&config.to_toml());
        }
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(path) = &args.director {
        let (director, _) = match pitchcam_director::config::DirectorConfig::load(path) {
            Ok(d) => d,
            Err(e) => {
                eprintln!("pitchcam: error: {e}");
                return Ok(ExitCode::from(2));
            }
        };
        if let Some(c) = director
            .cameras
            .iter()
            .find(|c| !configs.iter().any(|p| p.camera == c.id))
        {
            eprintln!(
                "pitchcam: error: {}: camera {:?} is not one of the run's pipelines ({}); give its --config too",
                path.display(),
                c.id,
                configs
                    .iter()
                    .map(|p| p.camera.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            return Ok(ExitCode::from(2));
        }
    }
    if args.record_programme.is_some()
        && let Some(c) = configs.iter().find(|c| c.source.extra_frame_readers == 0)
    {
        eprintln!(
            "pitchcam: error: --record-programme: camera {:?} has no room for the recorder among its frames' readers; set source.extra_frame_readers = 1 in its configuration",
            c.camera
        );
        return Ok(ExitCode::from(2));
    }
    let bin_dir = pitchcam::bin_dir(args.bin_dir.clone())?;
    if several {
        return run_several(&args, configs, RunOptions::new(bin_dir));
    }
    let Some(config) = configs.pop() else {
        return Ok(ExitCode::from(2));
    };
    let report = match Supervisor::new(config, RunOptions::new(bin_dir)).and_then(|s| s.run()) {
        Ok(report) => report,
        Err(e) => {
            eprintln!("pitchcam: error: {e}");
            return Ok(ExitCode::from(pitchcam::report::EXIT_FAILED));
        }
    };
    write_then_print(args.report.as_ref(), &report, &report.table())?;
    Ok(ExitCode::from(report.exit_code))
}

/// The report is written before anything is printed: a closed stdout (`| head`) loses the
/// table, never the report.
fn write_then_print(
    path: Option<&PathBuf>,
    report: &impl serde::Serialize,
    table: &str,
) -> anyhow::Result<()> {
    if let Some(path) = path {
        let text = serde_json::to_string_pretty(report)?;
        std::fs::write(path, text)
            .with_context(|| format!("cannot write report {}", path.display()))?;
    }
    pitchcam::print_quietly(table);
    Ok(())
}

/// Several cameras at once, one pipeline each: one report with a section per camera, one
/// metrics page for them all.
fn run_several(
    args: &RunArgs,
    configs: Vec<PipelineConfig>,
    options: RunOptions,
) -> anyhow::Result<ExitCode> {
    let listen = args
        .metrics
        .clone()
        .or_else(|| configs.iter().find_map(|c| c.metrics.listen.clone()));
    let metrics = match listen.as_deref().map(str::parse::<std::net::SocketAddr>) {
        Some(Ok(addr)) => Some(addr),
        Some(Err(e)) => {
            eprintln!("pitchcam: error: --metrics {listen:?}: {e}");
            return Ok(ExitCode::from(2));
        }
        None => None,
    };
    let linger = configs
        .iter()
        .map(|c| c.metrics.linger_secs)
        .fold(0.0, f64::max);
    let director = args
        .director
        .clone()
        .map(|config| pitchcam::several::DirectorSetup {
            config,
            programme_log: args.programme_log.clone(),
            record: args.record_programme.clone(),
        });
    let report = pitchcam::several::run(
        configs,
        &options,
        metrics,
        std::time::Duration::from_secs_f64(linger),
        director.as_ref(),
    );
    write_then_print(args.report.as_ref(), &report, &report.table())?;
    Ok(ExitCode::from(report.exit_code))
}

/// The command line's options over a configuration file's values.
fn apply_overrides(args: &RunArgs, config: &mut PipelineConfig) {
    if let Some(frames) = args.frames {
        config.source.frames = Some(frames);
    }
    if let Some(source) = &args.source {
        if source != "sim" {
            (config.source.width, config.source.height, config.source.fps) = (None, None, None);
        }
        config.source.uri = source.clone();
    }
    if let Some((w, h)) = args.size {
        (config.source.width, config.source.height) = (Some(w), Some(h));
    }
    if let Some(fps) = args.fps {
        config.source.fps = Some(fps);
    }
    if let Some(pace) = args.pace {
        config.source.pace = Some(pace);
    }
    if args.loop_video {
        config.source.loop_video = true;
    }
    if let Some(camera) = &args.camera {
        config.camera = camera.clone();
    }
    if let Some(budget) = args.budget_us {
        config.budget_us = budget;
    }
    if let Some(addr) = &args.metrics {
        config.metrics.listen = Some(addr.clone());
    }
    if let Some(addr) = &args.monitor {
        config.monitor.listen = Some(addr.clone());
    }
    if let Some(path) = &args.record {
        config.monitor.record = Some(std::path::absolute(path).unwrap_or(path.clone()));
    }
    if let Some(csv) = &args.latency_csv {
        config.camera_head.latency_csv = Some(std::path::absolute(csv).unwrap_or(csv.clone()));
    }
}
