//! `pitchcam sim`: renders the simulator to a video file with its ground truth, or one still.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use opencv::core::{CV_8UC3, Mat, Scalar, Size, Vector};
use opencv::prelude::{VideoWriterTrait, VideoWriterTraitConst};
use opencv::videoio::VideoWriter;
use pitchcam_runtime::config::LookConfig;
use pitchcam_sim::{SceneLook, SimConfig, SimFeed};

/// Options common to `sim render` and `sim frame`.
#[derive(Debug, Clone, clap::Args)]
pub struct SceneArgs {
    /// Frame size WIDTHxHEIGHT.
    #[arg(long, default_value = "1280x720", value_parser = crate::parse_size)]
    pub size: (u32, u32),
    /// Frames per second.
    #[arg(long, default_value_t = 25.0)]
    pub fps: f64,
    /// Seed of every random process (match, operators, director, textures).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// "main" (the main camera, no cuts), "broadcast" (the director's cut), "master" (one
    /// fixed wide camera, high on the main stand, that sees the whole pitch), or "tight",
    /// "behind-goal", "crowd" (that broadcast camera alone, as its operator films it).
    #[arg(long, default_value = "main")]
    pub feed: String,
    /// The main camera's operator: "classic" (40 m back, 15 m up, wide: 14-42 deg) or
    /// "broadcast" (calibrated to a real match's main camera: 67 m back, 16 m up, 12-19.5 deg).
    #[arg(long, default_value = "classic")]
    pub cameraman: String,
    /// "synthetic" (a seeded game) or "hawkeye:PATH" (replay a Hawk-Eye .centroids file and the
    /// .ball file beside it; scripts/fetch-data puts samples in data/kloppy/).
    #[arg(long = "match", default_value = "synthetic")]
    pub match_spec: String,
    /// Per-pixel sensor noise, standard deviation in grey levels.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// Motion blur: exposure time in seconds (e.g. 0.02); the picture smears along the
    /// camera's pan and tilt during it.
    #[arg(long, default_value_t = 0.0)]
    pub exposure: f64,
    /// Grass hue, degrees on a 0-360 scale (the standard grass, BGR 40,130,50, is at 113).
    #[arg(long, default_value_t = LookConfig::default().grass_hue_deg)]
    pub grass_hue: f64,
    /// Grass saturation, 0-1.
    #[arg(long, default_value_t = LookConfig::default().grass_saturation)]
    pub grass_saturation: f64,
    /// Grass value (brightness), 0-1.
    #[arg(long, default_value_t = LookConfig::default().grass_value)]
    pub grass_value: f64,
    /// Contrast of the mowing stripes, 0-1.
    #[arg(long, default_value_t = LookConfig::default().stripes)]
    pub stripes: f64,
    /// Overall lighting, a multiplier of every pixel, 0.3-1.5.
    #[arg(long, default_value_t = 1.0)]
    pub light: f64,
    /// Change of the lighting from the clip's start to its end, as when clouds pass or
    /// floodlights come up: -0.3 ends 30 % darker (-0.9 to 2).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub light_drift: f64,
    /// Drive the main camera at a constant velocity PAN,TILT,FOV (degrees per second, e.g.
    /// "8,0,0" or "0,0,-3") from its start pose, instead of by its operator: known motion to
    /// test imitation on.
    #[arg(long, value_parser = parse_motion, allow_hyphen_values = true)]
    pub main_motion: Option<[f64; 3]>,
}

fn parse_motion(text: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = text.split(',').collect();
    let [a, b, c] = parts.as_slice() else {
        return Err(format!(
            "{text:?}: expected PAN,TILT,FOV in degrees per second"
        ));
    };
    let mut out = [0.0; 3];
    for (o, p) in out.iter_mut().zip([a, b, c]) {
        *o = p
            .trim()
            .parse::<f64>()
            .map_err(|e| format!("{text:?}: {p:?}: {e}"))?;
        if !(o.is_finite() && o.abs() <= 60.0) {
            return Err(format!(
                "{text:?}: each speed must be within -60..=60 deg/s"
            ));
        }
    }
    Ok(out)
}

impl SceneArgs {
    pub fn look(&self) -> LookConfig {
        LookConfig {
            grass_hue_deg: self.grass_hue,
            grass_saturation: self.grass_saturation,
            grass_value: self.grass_value,
            stripes: self.stripes,
            light: self.light,
            light_drift: self.light_drift,
        }
    }
}

#[derive(Debug, Clone, clap::Args)]
pub struct RenderArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Length of the clip, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// The video file to write (H.264 in MP4).
    #[arg(long)]
    pub out: PathBuf,
    /// The ground truth, one JSON line per frame (default: beside --out, as NAME.truth.jsonl).
    #[arg(long)]
    pub truth: Option<PathBuf>,
}

#[derive(Debug, Clone, clap::Args)]
pub struct FrameArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Time of the still, seconds into the match.
    #[arg(long, default_value_t = 0.0)]
    pub at: f64,
    /// The image to write (PNG or JPEG, by extension).
    #[arg(long)]
    pub out: PathBuf,
}

/// The feed `scene` describes; a lighting drift spreads over `clip_secs`.
fn feed(scene: &SceneArgs, clip_secs: f64) -> anyhow::Result<SimFeed> {
    if !(scene.fps.is_finite() && scene.fps > 0.0 && scene.fps <= 1000.0) {
        bail!("--fps {} must be within (0, 1000]", scene.fps);
    }
    let (width, height) = scene.size;
    if width < 16 || height < 16 || width % 2 != 0 || height % 2 != 0 {
        bail!("--size {width}x{height}: width and height must be even and at least 16");
    }
    let mut config = SimConfig::new(width, height, scene.fps, scene.seed);
    config.feed = scene.feed.parse()?;
    config.cameraman = scene.cameraman.parse()?;
    config.match_spec = scene.match_spec.clone();
    if !(scene.noise >= 0.0 && scene.exposure >= 0.0 && scene.exposure < 1.0) {
        bail!("--noise must be at least 0 and --exposure within [0, 1) s");
    }
    config.look = SceneLook::from_config(&scene.look(), clip_secs)?;
    config.look.noise_sigma = scene.noise;
    config.look.exposure_secs = scene.exposure;
    config.main_motion = scene.main_motion;
    Ok(SimFeed::new(&config)?)
}

/// The world file beside a clip: `clip.world.toml`.
pub fn world_path(clip: &Path) -> PathBuf {
    let stem = clip
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "clip".into());
    clip.with_file_name(format!("{stem}.world.toml"))
}

/// Writes the clip's simulated world as a pipeline configuration's `[source]`: what a robot
/// camera beside the clip's cameraman needs to see the same match (`pitchcam imitate` reads
/// it).
fn write_world(scene: &SceneArgs, frames: u64, clip: &Path) -> anyhow::Result<PathBuf> {
    let minimal = format!(
        "[source]\nuri = \"sim\"\nwidth = {}\nheight = {}\nfps = {}\n",
        scene.size.0, scene.size.1, scene.fps
    );
    let mut config = pitchcam_runtime::PipelineConfig::parse(&minimal, clip)?;
    let source = &mut config.source;
    (source.width, source.height, source.fps) =
        (Some(scene.size.0), Some(scene.size.1), Some(scene.fps));
    source.seed = scene.seed;
    source.feed = scene.feed.clone();
    source.cameraman = scene.cameraman.clone();
    source.match_spec = scene.match_spec.clone();
    source.look = scene.look();
    source.frames = Some(frames);
    // A fixed mount (the main camera's head, the master camera) is known, as an installer
    // measures it: the field registration starts from it. The broadcast feed cuts between
    // cameras on several mounts: the main camera's is its own, the behind-goal camera's is
    // searched after each cut too. The behind-goal camera's own feed has its mount. (The
    // tight camera's is left out: its close-ups show too few lines to register, and a claim
    // on one counts as false; the crowd camera sees no pitch.)
    let cameraman: pitchcam_sim::Cameraman = scene.cameraman.parse()?;
    let (w, h) = scene.size;
    let mount = match scene.feed.as_str() {
        "main" | "broadcast" => Some(cameraman.camera(w, h)),
        "master" => Some(pitchcam_sim::PtzCamera::master(w, h)),
        "behind-goal" => {
            pitchcam_sim::broadcast_camera(pitchcam_sim::CameraRole::BehindGoal, w, h, cameraman)
        }
        _ => None,
    };
    if scene.feed == "broadcast" {
        use pitchcam_sim::CameraRole;
        config.vision.other_mounts_m = pitchcam_sim::broadcast_mounts()
            .into_iter()
            .filter(|(role, _)| matches!(role, CameraRole::BehindGoal))
            .map(|(_, p)| [p.x, p.y, p.z])
            .collect();
    }
    if let Some(camera) = mount {
        let p = camera.position_m;
        config.vision.mount_m = Some([p.x, p.y, p.z]);
        let fov = camera.ptz.fov_deg;
        let [lo, hi] = config.vision.fov_range_deg;
        config.vision.fov_range_deg = [lo.min(fov), hi.max(fov * 1.1)];
        config.vision.find_ball = true;
        // The master view stands still: its mount is calibrated from its frames (from this
        // one as the guess) and checked on every one.
        config.vision.fixed_camera = scene.feed == "master";
    }
    let path = world_path(clip);
    let text = format!(
        "# The simulated world of {}: its [source] is what a robot camera beside the clip's\n# cameraman needs to see the same match (read by `pitchcam imitate`); its [vision] has the\n# camera's mount, when it has one (read by `pitchcam tracking eval`).\n{}",
        clip.display(),
        config.to_toml()
    );
    std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}

fn frame_mat(scene: &SceneArgs) -> opencv::Result<Mat> {
    Mat::new_rows_cols_with_default(
        scene.size.1 as i32,
        scene.size.0 as i32,
        CV_8UC3,
        Scalar::all(0.0),
    )
}

fn default_truth_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "clip".into());
    out.with_file_name(format!("{stem}.truth.jsonl"))
}

pub fn render(args: &RenderArgs) -> anyhow::Result<()> {
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        bail!("--seconds {} must be positive", args.seconds);
    }
    let mut sim = feed(&args.scene, args.seconds)?;
    let (width, height) = args.scene.size;
    let fourcc = VideoWriter::fourcc('a', 'v', 'c', '1')?;
    let out = args.out.to_string_lossy().into_owned();
    let mut writer = VideoWriter::new(
        &out,
        fourcc,
        args.scene.fps,
        Size::new(width as i32, height as i32),
        true,
    )?;
    if !writer.is_opened()? {
        bail!("cannot write {out}: OpenCV's FFmpeg backend has no H.264 encoder for it");
    }
    let truth_path = args
        .truth
        .clone()
        .unwrap_or_else(|| default_truth_path(&args.out));
    let file = std::fs::File::create(&truth_path)
        .with_context(|| format!("cannot write {}", truth_path.display()))?;
    let mut truth = BufWriter::new(file);
    let mut image = frame_mat(&args.scene)?;
    let frames = (args.seconds * args.scene.fps).round() as u64;
    for frame in 0..frames {
        let t = sim.render(frame, &mut image)?;
        writer.write(&image)?;
        serde_json::to_writer(&mut truth, &t)?;
        truth.write_all(b"\n")?;
    }
    writer.release()?;
    truth.flush()?;
    let world = write_world(&args.scene, frames, &args.out)?;
    println!(
        "wrote {frames} frames to {out}, their ground truth to {} and the world to {}",
        truth_path.display(),
        world.display()
    );
    Ok(())
}

pub fn frame(args: &FrameArgs) -> anyhow::Result<()> {
    // A still shows the lighting of its moment in a clip that ends at --at.
    let mut sim = feed(&args.scene, args.at)?;
    let mut image = frame_mat(&args.scene)?;
    let index = (args.at.max(0.0) * args.scene.fps).round() as u64;
    let truth = sim.render(index, &mut image)?;
    let out = args.out.to_string_lossy().into_owned();
    if !opencv::imgcodecs::imwrite(&out, &image, &Vector::new())? {
        bail!("cannot write image {out}");
    }
    println!(
        "frame {index} ({:.2} s), camera {}, shot {:?}, pan {:.2} tilt {:.2} fov {:.2} -> {out}",
        truth.time, truth.camera, truth.shot, truth.pan_deg, truth.tilt_deg, truth.fov_deg
    );
    Ok(())
}
