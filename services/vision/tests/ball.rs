//! The ball and the pitch, on rendered frames with known answers: the main camera following
//! a seeded game at 960x540, registered from its mount, the ball found in it and placed on
//! the pitch, all scored against the simulator's truth.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly

use opencv::core::{CV_8UC3, Mat, Scalar};
use pitchcam_runtime::config::{LookConfig, VisionConfig};
use pitchcam_sim::{PtzCamera, SimConfig, SimFeed};
use pitchcam_vision::Vision;
use pitchcam_vision::eval::{Scorer, TruthFrame};

const W: u32 = 960;
const H: u32 = 540;

fn scored(seed: u64, look: LookConfig, frames: u64) -> pitchcam_vision::eval::Scores {
    let mut sim = SimConfig::new(W, H, 25.0, seed);
    sim.look = pitchcam_sim::SceneLook::from_config(&look, 0.0).unwrap();
    let mut feed = SimFeed::new(&sim).unwrap();
    let mount = PtzCamera::main_broadcast(W, H).position_m;
    let config = VisionConfig {
        mount_m: Some([mount.x, mount.y, mount.z]),
        find_ball: true,
        ..VisionConfig::default()
    };
    let mut vision = Vision::new(&config).unwrap();
    let mut scorer = Scorer::new().with_ball(true);
    let mut image =
        Mat::new_rows_cols_with_default(H as i32, W as i32, CV_8UC3, Scalar::all(0.0)).unwrap();
    for frame in 0..frames {
        let truth = feed.render(frame, &mut image).unwrap();
        let analysis = vision.process(&image).unwrap();
        let truth: TruthFrame =
            serde_json::from_value(serde_json::to_value(&truth).unwrap()).unwrap();
        scorer
            .add(&truth, &analysis, vision.pitch_region(), W, H)
            .unwrap();
    }
    scorer.finish()
}

#[test]
fn the_ball_is_found_and_placed_on_the_pitch_on_a_look_chosen_at_random() {
    // A look drawn from the seed, away from the default one the code was written against.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(19);
    let look = LookConfig {
        grass_hue_deg: rng.gen_range(90.0..130.0),
        grass_saturation: rng.gen_range(0.5..0.8),
        grass_value: rng.gen_range(0.4..0.6),
        stripes: rng.gen_range(0.05..0.25),
        ..LookConfig::default()
    };
    let s = scored(41, look, 150);
    let ball = s.ball.as_ref().unwrap();
    let reg = s.registration.as_ref().unwrap();
    eprintln!(
        "look {look:?}\nball: {:?}\nground error {:?}\nregistration: share {:.3}, reprojection {:?}, pan {:?}, fov {:?}",
        ball.detection,
        ball.ground_error_m,
        reg.registered_share,
        reg.reprojection_px,
        reg.pan_error_deg,
        reg.fov_error_rel
    );
    assert!(ball.detection.precision >= 0.95, "{:?}", ball.detection);
    assert!(ball.detection.recall >= 0.9, "{:?}", ball.detection);
    assert!(ball.ground_error_m.count > 50, "{:?}", ball.ground_error_m);
    assert!(
        ball.ground_error_m.median < 0.5,
        "{:?}",
        ball.ground_error_m
    );
    assert!(reg.registered_share >= 0.9, "{}", reg.registered_share);
    assert!(
        reg.reprojection_px.median < 1.5,
        "{:?}",
        reg.reprojection_px
    );
    assert!(reg.reprojection_px.p95 < 4.0, "{:?}", reg.reprojection_px);
}
