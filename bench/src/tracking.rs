//! Tracking benchmark: the particle filter's time per frame for a crowd of players (25 by
//! default, 200 particles each), in the image (camera motion compensated) and on the pitch
//! plane (through a homography), with the players' colours read from a frame, beside the
//! greedy-overlap baseline's time on the same boxes, all in one run on one core.
//!
//! The players walk on a simulated pitch at constant velocities with turns, crossing each
//! other; the camera pans. Boxes come from the players' true positions, so that every track
//! is busy every frame (no detector in the loop: that is vision's benchmark).

use std::path::PathBuf;
use std::time::Instant;

use pitchcam_runtime::LatencyHistogram;
use pitchcam_tracking::baseline::GreedyIou;
use pitchcam_tracking::{
    Appearance, CameraMotion, Detection, FrameImage, GrassColour, Ground, Homography, Tracker,
    TrackerConfig,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

#[derive(Debug, Clone, clap::Args)]
pub struct TrackingArgs {
    /// Players in view every frame.
    #[arg(long, default_value_t = 25)]
    pub players: usize,
    /// Particles per player.
    #[arg(long, default_value_t = 200)]
    pub particles: usize,
    /// Frames timed (after 20 that let the tracks be born and confirmed).
    #[arg(long, default_value_t = 2000)]
    pub frames: usize,
    /// Per-frame target for the filter step, milliseconds.
    #[arg(long, default_value_t = 1.0)]
    pub target_ms: f64,
    /// Write the results as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
pub struct TrackingResult {
    pub players: usize,
    pub particles: usize,
    pub frames: usize,
    pub target_ms: f64,
    /// The filter's step, in the image and on the pitch plane, ms per frame.
    pub image_step_ms: pitchcam_runtime::LatencySummary,
    pub pitch_step_ms: pitchcam_runtime::LatencySummary,
    /// Reading every player's colours (box tightened, shirt and shorts histograms) from a
    /// 1280x720 frame, ms per frame: the worker's other per-frame work.
    pub colours_ms: pitchcam_runtime::LatencySummary,
    /// The greedy-overlap baseline's step on the same boxes, microseconds per frame.
    pub baseline_step_us: pitchcam_runtime::LatencySummary,
    /// Tracks alive at the end (every player should have one).
    pub image_tracks: usize,
    pub pitch_tracks: usize,
    /// p99 of the slower step over the target: below 1 meets it.
    pub p99_over_target: f64,
    /// The filter's p50 over the baseline's.
    pub image_over_baseline_p50: f64,
}

/// A player walking on the pitch, metres and metres per frame.
#[derive(Debug, Clone, Copy)]
struct Walker {
    at: [f32; 2],
    v: [f32; 2],
    kit: usize,
}

/// 10 px a metre, the image centre over `pan_m` on the x axis.
fn homography(pan_m: f32) -> Homography {
    let pan = f64::from(pan_m);
    #[allow(clippy::expect_used)] // a constant, invertible matrix
    Homography::new([
        [10.0, 0.0, 640.0 - 10.0 * pan],
        [0.0, -10.0, 360.0],
        [0.0, 0.0, 1.0],
    ])
    .expect("an invertible homography")
}

fn kit(k: usize) -> Appearance {
    let mut shirt = [0.0; pitchcam_tracking::appearance::BINS];
    shirt[[0, 8][k]] = 1.0;
    Appearance {
        shirt,
        shorts: shirt,
    }
}

pub fn run(args: &TrackingArgs) -> anyhow::Result<()> {
    if args.players == 0 || args.particles == 0 || args.frames == 0 {
        anyhow::bail!("--players, --particles and --frames must be positive");
    }
    if !(args.target_ms.is_finite() && args.target_ms > 0.0) {
        anyhow::bail!("--target-ms must be a positive number");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut walkers: Vec<Walker> = (0..args.players)
        .map(|i| Walker {
            at: [rng.gen_range(-50.0..50.0), rng.gen_range(-30.0..30.0)],
            v: [rng.gen_range(-0.25..0.25), rng.gen_range(-0.15..0.15)],
            kit: i % 2,
        })
        .collect();
    let config = TrackerConfig {
        particles: args.particles,
        ..TrackerConfig::default()
    };
    let mut image = Tracker::new(config);
    let mut pitch = Tracker::new(config);
    image.set_view(1280.0, 720.0);
    pitch.set_view(1280.0, 720.0);
    let mut baseline = GreedyIou::default();
    let frame = vec![90u8; 1280 * 720 * 3];
    let picture = FrameImage {
        data: &frame,
        width: 1280,
        height: 720,
        stride_bytes: 1280 * 3,
        format: pitchcam_messages::PixelFormat::Bgr8,
    };
    let grass = GrassColour::default();
    let (mut t_image, mut t_pitch, mut t_colours, mut t_baseline) = (
        LatencyHistogram::new(),
        LatencyHistogram::new(),
        LatencyHistogram::new(),
        LatencyHistogram::new(),
    );
    let warm_up = 20;
    let mut pan = 0.0f32;
    for f in 0..warm_up + args.frames {
        // The camera pans slowly to and fro; the players walk, turning at random.
        let pan_speed = 0.1 * ((f as f32) / 100.0).sin();
        pan += pan_speed;
        for w in &mut walkers {
            if rng.gen_bool(0.02) {
                w.v = [rng.gen_range(-0.25..0.25), rng.gen_range(-0.15..0.15)];
            }
            w.at = [w.at[0] + w.v[0], w.at[1] + w.v[1]];
            // Kept in view: they bounce off its edges.
            if (w.at[0] - pan).abs() > 60.0 {
                w.v[0] = -w.v[0];
            }
            if w.at[1].abs() > 33.0 {
                w.v[1] = -w.v[1];
            }
        }
        let h = homography(pan);
        let boxes: Vec<[f32; 4]> = walkers
            .iter()
            .filter_map(|w| {
                let [x, y] = h.to_image(w.at)?;
                Some([x - 8.0, y - 40.0, x + 8.0, y])
            })
            .collect();
        let detections: Vec<Detection> = boxes
            .iter()
            .zip(&walkers)
            .map(|(b, w)| Detection {
                appearance: Some(kit(w.kit)),
                ..Detection::new(b[0], b[1], b[2], b[3])
            })
            .collect();
        let motion = CameraMotion {
            shift: [-10.0 * pan_speed, 0.0],
            centre: [640.0, 360.0],
            ..CameraMotion::NONE
        };

        let start = Instant::now();
        for b in &boxes {
            let tight = picture.refine(*b, &grass);
            std::hint::black_box(picture.appearance(tight, &grass));
        }
        let colours_ns = start.elapsed().as_nanos() as u64;
        let start = Instant::now();
        image.step(&motion, &detections);
        let image_ns = start.elapsed().as_nanos() as u64;
        let start = Instant::now();
        pitch.step_on(&Ground::Pitch(h), &detections);
        let pitch_ns = start.elapsed().as_nanos() as u64;
        let start = Instant::now();
        std::hint::black_box(baseline.step(&boxes));
        let baseline_ns = start.elapsed().as_nanos() as u64;
        if f >= warm_up {
            t_colours.record_ns(colours_ns);
            t_image.record_ns(image_ns);
            t_pitch.record_ns(pitch_ns);
            t_baseline.record_ns(baseline_ns);
        }
    }
    let (image_ms, pitch_ms, baseline_us) = (
        t_image.summary_ms(),
        t_pitch.summary_ms(),
        t_baseline.summary(),
    );
    let result = TrackingResult {
        players: args.players,
        particles: args.particles,
        frames: args.frames,
        target_ms: args.target_ms,
        p99_over_target: image_ms.p99.max(pitch_ms.p99) / args.target_ms,
        image_over_baseline_p50: t_image.summary().p50 / baseline_us.p50.max(1e-3),
        image_step_ms: image_ms,
        pitch_step_ms: pitch_ms,
        colours_ms: t_colours.summary_ms(),
        baseline_step_us: baseline_us,
        image_tracks: image.tracks().len(),
        pitch_tracks: pitch.tracks().len(),
    };
    let text = serde_json::to_string_pretty(&result)?;
    crate::write_then_print(args.json.as_deref(), &text)?;
    Ok(())
}
