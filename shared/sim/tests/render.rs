//! The rendered picture agrees with the simulator's own geometry and ground truth.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::Point3;
use opencv::core::{CV_8UC3, Mat, MatTraitConst, MatTraitConstManual, Scalar, Vec3b};
use pitchcam_sim::{FeedKind, PtzCamera, PtzState, Renderer, SceneLook, SimConfig, SimFeed, pitch};

fn blank(width: u32, height: u32) -> Mat {
    Mat::new_rows_cols_with_default(height as i32, width as i32, CV_8UC3, Scalar::all(0.0)).unwrap()
}

fn brightness(img: &Mat, x: i32, y: i32) -> f64 {
    let p = img.at_2d::<Vec3b>(y, x).unwrap();
    (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0
}

/// Centre of the line in a 1-D window: the brightness-weighted centre of what stands clearly
/// above the grass there (far away the line is filtered down to a faint stroke).
fn line_centre(samples: impl Iterator<Item = (i32, f64)>) -> Option<f64> {
    let samples: Vec<(i32, f64)> = samples.collect();
    let grass = samples.iter().map(|s| s.1).fold(f64::MAX, f64::min);
    let peak = samples.iter().map(|s| s.1).fold(f64::MIN, f64::max);
    if peak - grass < 25.0 {
        return None;
    }
    let floor = grass + (peak - grass) * 0.3;
    let (mut sum, mut weight) = (0.0, 0.0);
    for (at, b) in samples {
        let w = (b - floor).max(0.0);
        sum += at as f64 * w;
        weight += w;
    }
    Some(sum / weight)
}

#[test]
fn the_halfway_line_and_centre_circle_land_where_the_camera_model_says() {
    let mut renderer = Renderer::new(&SceneLook::default(), 4).unwrap();
    let mut camera = PtzCamera::main_broadcast(1280, 720);
    camera.ptz = PtzState {
        pan_deg: 3.0,
        tilt_deg: -14.0,
        fov_deg: 28.0,
    };
    let mut img = blank(1280, 720);
    renderer.render(&camera, None, &mut img).unwrap();
    let inside = |x: f64, y: f64| x > 8.0 && x < 1271.0 && y > 8.0 && y < 711.0;

    let mut checked = 0;
    // The halfway line runs up the image: find it along rows.
    for i in -30..=30 {
        let p = camera.project(&Point3::new(0.0, i as f64, 0.0)).unwrap();
        if !inside(p.x, p.y) {
            continue;
        }
        let row = p.y.round() as i32;
        let x0 = p.x.round() as i32;
        let found = line_centre((x0 - 8..=x0 + 8).map(|x| (x, brightness(&img, x, row))))
            .expect("line pixels near the halfway line");
        assert!(
            (found - p.x).abs() <= 1.0,
            "halfway line at y={i} m: drawn at x={found:.2}, model {:.2}",
            p.x
        );
        checked += 1;
    }
    // The near and far arcs of the centre circle run across the image: find them along columns.
    for k in 0..72 {
        let a = (k as f64 * 5.0).to_radians();
        if a.sin().abs() < 0.8 {
            continue;
        }
        let world = Point3::new(
            pitch::CENTRE_CIRCLE_RADIUS_M * a.cos(),
            pitch::CENTRE_CIRCLE_RADIUS_M * a.sin(),
            0.0,
        );
        let p = camera.project(&world).unwrap();
        // Not where the circle crosses the halfway line: that column is all line.
        if !inside(p.x, p.y) || world.x.abs() < 1.5 {
            continue;
        }
        let col = p.x.round() as i32;
        let y0 = p.y.round() as i32;
        let column: Vec<f64> = (y0 - 6..=y0 + 6)
            .map(|y| brightness(&img, col, y))
            .collect();
        let found = line_centre((y0 - 6..=y0 + 6).map(|y| (y, brightness(&img, col, y))))
            .unwrap_or_else(|| {
                panic!(
                    "no line near the circle at {k} ({:.1}, {:.1}): {column:?}",
                    p.x, p.y
                )
            });
        assert!(
            (found - p.y).abs() <= 1.0,
            "centre circle at {k}: drawn at y={found:.2}, model {:.2}",
            p.y
        );
        checked += 1;
    }
    assert!(checked >= 30, "only {checked} points checked");
}

fn render_clip(config: &SimConfig, frames: u64) -> (Vec<Vec<u8>>, Vec<pitchcam_sim::FrameTruth>) {
    let mut feed = SimFeed::new(config).unwrap();
    let mut img = blank(config.width, config.height);
    let mut pixels = Vec::new();
    let mut truth = Vec::new();
    for f in 0..frames {
        truth.push(feed.render(f * 10, &mut img).unwrap());
        pixels.push(img.data_bytes().unwrap().to_vec());
    }
    (pixels, truth)
}

#[test]
fn the_same_seed_renders_the_same_frames_and_truth() {
    let mut config = SimConfig::new(320, 180, 25.0, 11);
    config.feed = FeedKind::Broadcast;
    let (pixels_a, truth_a) = render_clip(&config, 20);
    let (pixels_b, truth_b) = render_clip(&config, 20);
    assert_eq!(truth_a, truth_b);
    assert!(pixels_a == pixels_b, "same seed, different pixels");
    config.seed = 12;
    let (pixels_c, truth_c) = render_clip(&config, 20);
    assert_ne!(truth_a, truth_c);
    assert!(pixels_a != pixels_c, "another seed renders another match");
}

#[test]
fn truth_boxes_hold_the_rendered_players() {
    let config = SimConfig::new(1280, 720, 25.0, 5);
    let mut feed = SimFeed::new(&config).unwrap();
    let look = SceneLook::default();
    let mut img = blank(1280, 720);
    let count = |img: &Mat, colour: Scalar, b: [f64; 4]| {
        let mut n = 0;
        for y in b[1].ceil() as i32..b[3].floor() as i32 {
            for x in b[0].ceil() as i32..b[2].floor() as i32 {
                if x < 0 || y < 0 || x >= 1280 || y >= 720 {
                    continue;
                }
                let p = img.at_2d::<Vec3b>(y, x).unwrap();
                if (0..3).all(|c| (p[c] as f64 - colour[c]).abs() <= 10.0) {
                    n += 1;
                }
            }
        }
        n
    };
    let mut checked = 0;
    for frame in [50, 200, 400] {
        let truth = feed.render(frame, &mut img).unwrap();
        let boxes: Vec<[f64; 4]> = truth.players.iter().filter_map(|p| p.bbox).collect();
        for p in truth
            .players
            .iter()
            .filter(|p| p.team != pitchcam_sim::Side::Official)
        {
            let Some(b) = p.bbox else { continue };
            let (w, h) = (b[2] - b[0], b[3] - b[1]);
            // Whole, large enough, and apart from everyone else's box.
            let alone = boxes
                .iter()
                .filter(|o| o[0] < b[2] && b[0] < o[2] && o[1] < b[3] && b[1] < o[3])
                .count()
                == 1;
            if h < 24.0 || b[0] <= 0.0 || b[1] <= 0.0 || b[2] >= 1280.0 || b[3] >= 720.0 || !alone {
                continue;
            }
            let shirt = look.kit(&pitchcam_sim::Person {
                id: p.id,
                side: p.team,
                number: p.number,
                goalkeeper: p.number == 1,
                position_m: [p.x_m, p.y_m],
                velocity_mps: [0.0; 2],
            });
            let inside = count(&img, shirt.shirt, b);
            assert!(
                inside as f64 >= 0.05 * w * h,
                "player {} frame {frame}: {inside} shirt pixels in {b:?}",
                p.id
            );
            // The same box moved two widths aside holds far fewer: the box is where the player is.
            let beside = count(
                &img,
                shirt.shirt,
                [b[0] + 2.0 * w, b[1], b[2] + 2.0 * w, b[3]],
            );
            assert!(
                beside * 4 < inside,
                "player {} frame {frame}: {beside} beside vs {inside} inside",
                p.id
            );
            checked += 1;
        }
    }
    assert!(checked >= 10, "only {checked} players checked");
}

#[test]
fn the_director_cuts_between_cameras_and_flags_each_cut() {
    let mut config = SimConfig::new(320, 180, 25.0, 3);
    config.feed = FeedKind::Broadcast;
    let mut feed = SimFeed::new(&config).unwrap();
    let mut img = blank(320, 180);
    let mut previous: Option<&'static str> = None;
    let (mut cuts, mut cameras) = (0, std::collections::BTreeSet::new());
    for frame in 0..(90 * 25) {
        let t = feed.render(frame, &mut img).unwrap();
        cameras.insert(t.camera);
        if let Some(p) = previous {
            assert_eq!(
                t.cut,
                p != t.camera,
                "frame {frame}: cut flag {} going {p} -> {}",
                t.cut,
                t.camera
            );
        }
        cuts += t.cut as u32;
        previous = Some(t.camera);
    }
    assert!(cuts >= 4, "{cuts} cuts in 90 s");
    assert!(cameras.len() >= 3, "{cameras:?}");
}

/// A one-camera feed shows that camera alone, never cutting: its pictures are the ones the
/// broadcast feed shows while the director has that camera on air (same match, same
/// operators), and every feed the configuration names is one the simulator has.
#[test]
fn a_single_cameras_feed_is_the_broadcasts_picture_of_that_camera() {
    use pitchcam_sim::CameraRole;
    for name in pitchcam_runtime::config::SIM_FEEDS {
        name.parse::<FeedKind>()
            .unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    assert!("behind".parse::<FeedKind>().is_err());
    let feed_of = |kind| {
        let mut config = SimConfig::new(320, 180, 25.0, 3);
        config.feed = kind;
        SimFeed::new(&config).unwrap()
    };
    let mut broadcast = feed_of(FeedKind::Broadcast);
    let mut one = [CameraRole::Tight, CameraRole::BehindGoal, CameraRole::Crowd]
        .map(|role| (role, feed_of(FeedKind::Camera(role))));
    let (mut a, mut b) = (blank(320, 180), blank(320, 180));
    let mut compared = std::collections::BTreeMap::new();
    for frame in 0..(90 * 25) {
        let on_air = broadcast.render(frame, &mut a).unwrap();
        for (role, feed) in &mut one {
            let t = feed.render(frame, &mut b).unwrap();
            assert_eq!(t.camera, role.name(), "frame {frame}");
            assert!(!t.cut, "frame {frame}: a one-camera feed cut");
            if on_air.camera == role.name() {
                assert_eq!(
                    a.data_bytes().unwrap(),
                    b.data_bytes().unwrap(),
                    "frame {frame}: {} differs from the broadcast's",
                    role.name()
                );
                *compared.entry(role.name()).or_insert(0) += 1;
            }
        }
    }
    // Seed 3's 90 s put the tight and behind-goal cameras on air (see the test above).
    assert!(
        compared.get("tight").is_some_and(|n| *n > 25),
        "{compared:?}"
    );
    assert!(compared.len() >= 2, "{compared:?}");
}

#[test]
fn motion_blur_smears_along_the_pan_only() {
    let look = SceneLook {
        exposure_secs: 0.04,
        ..SceneLook::default()
    };
    let mut renderer = Renderer::new(&look, 2).unwrap();
    let camera = PtzCamera::main_broadcast(640, 360);
    let mut sharp = blank(640, 360);
    renderer.render(&camera, None, &mut sharp).unwrap();
    let mut blurred = sharp.clone();
    renderer
        .blur_motion(&camera, 40.0, 0.0, &mut blurred)
        .unwrap();
    // Sum of absolute differences between neighbours, across and down the image.
    let energy = |img: &Mat, dx: i32, dy: i32| {
        let mut sum = 0.0;
        for y in 0..359 {
            for x in 0..639 {
                sum += (brightness(img, x, y) - brightness(img, x + dx, y + dy)).abs();
            }
        }
        sum
    };
    let across = energy(&blurred, 1, 0) / energy(&sharp, 1, 0);
    let down = energy(&blurred, 0, 1) / energy(&sharp, 0, 1);
    assert!(across < 0.5, "horizontal detail kept {across:.2}");
    assert!(
        down > across + 0.2,
        "vertical detail kept {down:.2}, horizontal {across:.2}"
    );
    let mut still = sharp.clone();
    renderer.blur_motion(&camera, 0.0, 0.0, &mut still).unwrap();
    assert_eq!(
        still.data_bytes().unwrap(),
        sharp.data_bytes().unwrap(),
        "a still camera is not blurred"
    );
}

/// The master view sees the whole pitch: its four corners are inside the image with a
/// margin, every player on the pitch is in view with a box, and its truth is the fixed
/// camera's, frame after frame.
#[test]
fn the_master_view_sees_the_whole_pitch_from_a_fixed_camera() {
    let (w, h) = (960u32, 540u32);
    let camera = PtzCamera::master(w, h);
    let (hl, hw) = (pitch::LENGTH_M / 2.0, pitch::WIDTH_M / 2.0);
    for (x, y) in [(-hl, -hw), (hl, -hw), (-hl, hw), (hl, hw)] {
        let p = camera.project(&Point3::new(x, y, 0.0)).unwrap();
        assert!(
            p.x > 0.02 * w as f64
                && p.x < 0.98 * w as f64
                && p.y > 0.02 * h as f64
                && p.y < 0.98 * h as f64,
            "corner ({x}, {y}) at {p}"
        );
    }
    let mut config = SimConfig::new(w, h, 25.0, 8);
    config.feed = "master".parse().unwrap();
    let mut feed = SimFeed::new(&config).unwrap();
    let mut img = blank(w, h);
    let mut first = None;
    for frame in 0..50 {
        let truth = feed.render(frame, &mut img).unwrap();
        assert_eq!(truth.camera, "master");
        assert_eq!(truth.shot, pitchcam_sim::ShotType::Wide);
        assert!(!truth.cut);
        let pose = (
            truth.pan_deg,
            truth.tilt_deg,
            truth.fov_deg,
            truth.image_from_pitch,
        );
        assert_eq!(
            *first.get_or_insert(pose),
            pose,
            "frame {frame}: the camera moved"
        );
        for p in &truth.players {
            if p.x_m.abs() <= hl && p.y_m.abs() <= hw {
                assert!(p.visible && p.bbox.is_some(), "frame {frame}: {p:?}");
            }
        }
    }
}
