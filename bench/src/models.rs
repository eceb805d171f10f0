//! Internal-model benchmark: the time of one inverse-model query (what control does per
//! frame), KNN and RBF, with the forward queries and the hand-written pinhole model as the
//! baseline, and the anchored mode's registration of one frame's player boxes, all in one run
//! on one core. The queries are the model file's own samples, so they cover the range the
//! robot babbled.

use std::path::PathBuf;
use std::time::Instant;

use pitchcam_control::HandInverseModel;
use pitchcam_control::anchor;
use pitchcam_control::model::{Method, ModelFile};
use pitchcam_messages::{Features, PlayerBox};
use pitchcam_runtime::config::ControlConfig;
use serde::Serialize;

#[derive(Debug, Clone, clap::Args)]
pub struct ModelsArgs {
    /// The model file (`pitchcam learn --model PATH`).
    #[arg(long)]
    pub model: PathBuf,
    /// Queries timed per model.
    #[arg(long, default_value_t = 20_000)]
    pub queries: usize,
    /// Per-query target for the inverse models, microseconds.
    #[arg(long, default_value_t = 50.0)]
    pub target_us: f64,
    /// Write the results as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Percentiles of one timed operation, microseconds.
#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
}

#[derive(Debug, Serialize)]
pub struct ModelsResult {
    pub samples: usize,
    pub queries: usize,
    pub target_us: f64,
    pub inverse_knn: Timing,
    pub inverse_rbf: Timing,
    pub forward_knn: Timing,
    pub forward_rbf: Timing,
    pub inverse_hand: Timing,
    /// Registration of a frame of 25 player boxes with the robot's view of them, from the
    /// last registration, and by the search over every pairing (views 240 px apart, no
    /// prior).
    pub anchor_register_25_players: Timing,
    pub anchor_search_25_players: Timing,
    /// Inverse p99 over the target: below 1 meets it.
    pub knn_p99_over_target: f64,
    pub rbf_p99_over_target: f64,
    /// RBF inverse p50 over the hand-written model's p50.
    pub rbf_over_hand_p50: f64,
}

pub(crate) fn time(queries: usize, mut f: impl FnMut(usize) -> f64) -> Timing {
    let mut ns = Vec::with_capacity(queries);
    let mut sink = 0.0;
    for i in 0..queries {
        let t = Instant::now();
        sink += f(i);
        ns.push(t.elapsed().as_nanos() as f64);
    }
    std::hint::black_box(sink);
    ns.sort_by(f64::total_cmp);
    let at = |q: f64| ns[((ns.len() - 1) as f64 * q) as usize] / 1000.0;
    let round = |v: f64| (v * 1000.0).round() / 1000.0;
    Timing {
        p50_us: round(at(0.5)),
        p99_us: round(at(0.99)),
        max_us: round(at(1.0)),
        mean_us: round(ns.iter().sum::<f64>() / ns.len() as f64 / 1000.0),
    }
}

fn boxes(shift: f32) -> Features {
    let mut f = Features {
        image_width: 1280,
        image_height: 720,
        player_count: 25,
        ..Features::default()
    };
    for i in 0..25 {
        let x = 60.0 + 45.0 * i as f32 + shift;
        let y = 240.0 + 17.0 * ((i * 7) % 19) as f32;
        let h = 30.0 + y / 16.0;
        f.players[i] = PlayerBox {
            x0: x,
            y0: y,
            x1: x + h * 0.4,
            y1: y + h,
        };
    }
    f
}

pub fn run(args: &ModelsArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.queries > 0, "--queries must be positive");
    let file = ModelFile::load(&args.model)?;
    let knn = file.models(Method::Knn);
    let rbf = file.models(Method::Rbf);
    let hand = HandInverseModel::new(&ControlConfig::default());
    let samples = &file.samples;
    let n = args.queries;
    let s = |i: usize| &samples[i % samples.len()];
    let inverse_knn = time(n, |i| knn.command_for(s(i).fov_deg, s(i).motion).pan_dps);
    let inverse_rbf = time(n, |i| rbf.command_for(s(i).fov_deg, s(i).motion).pan_dps);
    let forward_knn = time(n, |i| knn.expected_motion(s(i).fov_deg, s(i).command).x);
    let forward_rbf = time(n, |i| rbf.expected_motion(s(i).fov_deg, s(i).command).x);
    let inverse_hand = time(n, |i| {
        hand.velocity_for_flow(s(i).motion.x * 51.2, s(i).motion.y * 51.2, 1280, 0.04)
            .0
    });
    let (demo, robot) = (boxes(-17.0), boxes(0.0));
    // With the last registration as the prior (the robot following, as in anchored
    // imitation), and with none (the search over every pairing of boxes).
    let found = anchor::register(&demo, &robot, None);
    let prior = found.map(|r| (r.scale, r.dx_px, r.dy_px));
    let anchor_register_25_players = time(n.min(5000), |_| {
        anchor::register(&demo, &robot, prior).map_or(0.0, |r| r.dx_px)
    });
    let far = boxes(-240.0);
    let anchor_search_25_players = time(n.min(2000), |_| {
        anchor::register(&far, &robot, None).map_or(0.0, |r| r.dx_px)
    });
    let result = ModelsResult {
        samples: samples.len(),
        queries: n,
        target_us: args.target_us,
        knn_p99_over_target: inverse_knn.p99_us / args.target_us,
        rbf_p99_over_target: inverse_rbf.p99_us / args.target_us,
        rbf_over_hand_p50: inverse_rbf.p50_us / inverse_hand.p50_us.max(1e-3),
        inverse_knn,
        inverse_rbf,
        forward_knn,
        forward_rbf,
        inverse_hand,
        anchor_register_25_players,
        anchor_search_25_players,
    };
    let text = serde_json::to_string_pretty(&result)?;
    crate::write_then_print(args.json.as_deref(), &text)?;
    Ok(())
}
