//! Framing-policy benchmark: the time of one policy step (what control does per tracks
//! message in policy mode), KNN and autoregressive, on a stream of moments with 22 players
//! and the ball, beside a camera aimed at the ball (its footprint's geometry) as the
//! baseline, in one run on one core.

use std::path::PathBuf;

use pitchcam_control::framing::{Moment, Mount, PolicyFile, PolicyKind};
use serde::Serialize;

use crate::models::{Timing, time};

#[derive(Debug, Clone, clap::Args)]
pub struct FramingArgs {
    /// The policy file (`pitchcam learn-framing --model PATH`).
    #[arg(long)]
    pub policy: PathBuf,
    /// Steps timed per policy.
    #[arg(long, default_value_t = 20_000)]
    pub steps: usize,
    /// Per-step target, microseconds.
    #[arg(long, default_value_t = 100.0)]
    pub target_us: f64,
    /// Write the results as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
pub struct FramingResult {
    pub samples: usize,
    pub steps: usize,
    pub target_us: f64,
    pub knn_step: Timing,
    pub autoregressive_step: Timing,
    /// The pose and footprint of a camera aimed at the ball: what a step adds on top.
    pub ball_aimed_view_and_footprint: Timing,
    pub knn_p99_over_target: f64,
    pub autoregressive_p99_over_target: f64,
}

/// A moment of play at 25 fps: the ball rolling round the pitch, 22 players near it.
fn moment(i: usize) -> Moment {
    let t = i as f64 * 0.04;
    let ball = [40.0 * (t * 0.05).sin(), 20.0 * (t * 0.07).cos()];
    let players = (0..22)
        .map(|k| {
            let a = k as f64 * 0.7 + t * 0.1;
            [
                ball[0] + 15.0 * a.sin(),
                ball[1] + 10.0 * (a * 1.3).cos(),
                (k % 2 + 1) as f64,
            ]
        })
        .collect();
    Moment {
        t_s: t,
        ball: Some(ball),
        players,
    }
}

pub fn run(args: &FramingArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.steps > 0, "--steps must be positive");
    anyhow::ensure!(
        args.target_us.is_finite() && args.target_us > 0.0,
        "--target-us must be a positive number"
    );
    let file = PolicyFile::load(&args.policy)?;
    let moments: Vec<Moment> = (0..args.steps).map(moment).collect();
    let mount = Mount([0.0, -101.0, 16.0]);
    let mut knn = file.policy(PolicyKind::Knn);
    let knn_step = time(args.steps, |i| knn.step(&moments[i]).aim[0]);
    let mut ar = file.policy(PolicyKind::Autoregressive);
    let autoregressive_step = time(args.steps, |i| ar.step(&moments[i]).aim[0]);
    let ball_aimed_view_and_footprint = time(args.steps, |i| {
        let b = moments[i].ball.unwrap_or_default();
        let view = mount.view_framing(b, 30.0);
        mount.footprint(view).len() as f64
    });
    let result = FramingResult {
        samples: file.samples.len(),
        steps: args.steps,
        target_us: args.target_us,
        knn_p99_over_target: knn_step.p99_us / args.target_us,
        autoregressive_p99_over_target: autoregressive_step.p99_us / args.target_us,
        knn_step,
        autoregressive_step,
        ball_aimed_view_and_footprint,
    };
    let text = serde_json::to_string_pretty(&result)?;
    crate::write_then_print(args.json.as_deref(), &text)?;
    Ok(())
}
