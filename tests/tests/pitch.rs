//! The game in metres from a real vision worker, over real iceoryx2: this test publishes the
//! simulator's main-camera frames at 960x540 the way the grabber does, to a `pitchcam-vision`
//! process configured with the camera's mount and the ball finder, and reads the features
//! back: each frame registered to the pitch with the true pose, and the ball found where the
//! truth has it and placed on the pitch. A `pitchcam-tracking` process beside it tracks the
//! players on the pitch through those registrations: its tracks carry positions in metres,
//! where the truth has players.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use std::io::{BufRead, BufReader};
use std::process::Stdio;
use std::time::{Duration, Instant};

use opencv::core::Mat;
use pitchcam_messages::{
    CameraId, Features, FrameHeader, FrameStamp, Tracks, features_topic, flags, frames_topic,
    registration, track_flags, tracks_topic,
};
use pitchcam_sim::{PtzCamera, SimConfig, SimFeed};
use pitchcam_tests::{Isolation, bin, sim_config};

const CAMERA: &str = "pitchworker";
const W: u32 = 960;
const H: u32 = 540;

/// Waits (on the features topic's event) for the features of `sequence`.
fn features_of(
    features: &pitchcam_messages::TopicSubscriber<Features, ()>,
    sequence: u64,
    deadline: Instant,
) -> Features {
    loop {
        while let Some(f) = features.receive_value().unwrap() {
            if f.stamp.sequence == sequence {
                return f;
            }
        }
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(
            !left.is_zero(),
            "no features of frame {sequence} before the deadline"
        );
        features.listener().timed_wait(|_| {}, left).unwrap();
    }
}

/// Waits (on the tracks topic's event) for the tracks of `sequence`.
fn tracks_of(
    tracks: &pitchcam_messages::TopicSubscriber<Tracks, ()>,
    sequence: u64,
    deadline: Instant,
) -> Tracks {
    loop {
        while let Some(t) = tracks.receive_value().unwrap() {
            if t.stamp.sequence == sequence {
                return t;
            }
        }
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(
            !left.is_zero(),
            "no tracks of frame {sequence} before the deadline"
        );
        tracks.listener().timed_wait(|_| {}, left).unwrap();
    }
}

#[test]
fn vision_registers_the_pitch_and_finds_the_ball_and_tracking_places_players_in_metres() {
    let iso = Isolation::new("pitchworker");
    // SAFETY: this test binary holds this one test: nothing else reads the environment.
    unsafe { std::env::set_var("PITCHCAM_IPC_PREFIX", &iso.prefix) };
    let mount = PtzCamera::main_broadcast(W, H).position_m;
    let text = format!(
        "{}[vision]\nmount_m = [{:.3}, {:.3}, {:.3}]\nfind_ball = true\n",
        sim_config(CAMERA, W, H, 25.0, 60),
        mount.x,
        mount.y,
        mount.z
    );
    let config = iso.config("vision.toml", &text);
    let mut child = iso
        .command(&bin("pitchcam-vision"))
        .arg("--config")
        .arg(&config)
        .arg("--announce-ready")
        .env("PITCHCAM_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut ready = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut ready)
        .unwrap();
    assert_eq!(ready.trim(), "ready");
    let mut tracking = iso
        .command(&bin("pitchcam-tracking"))
        .arg("--config")
        .arg(&config)
        .arg("--announce-ready")
        .env("PITCHCAM_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut ready = String::new();
    BufReader::new(tracking.stdout.take().unwrap())
        .read_line(&mut ready)
        .unwrap();
    assert_eq!(ready.trim(), "ready");
    let pipeline = pitchcam_runtime::PipelineConfig::load(&config).unwrap();
    pitchcam_messages::set_frame_readers(pipeline.frame_readers());
    pitchcam_messages::set_message_buffer(pipeline.message_buffer());
    let node = pitchcam_runtime::ipc::node("pitchworkertest").unwrap();
    let camera: CameraId = CAMERA.parse().unwrap();
    let frames = frames_topic(&node, &camera)
        .unwrap()
        .publisher(W as usize * H as usize * 3)
        .unwrap();
    let features = features_topic(&node, &camera)
        .unwrap()
        .subscriber()
        .unwrap();
    let tracks = tracks_topic(&node, &camera).unwrap().subscriber().unwrap();
    let mut feed = SimFeed::new(&SimConfig::new(W, H, 25.0, 5)).unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    let (mut registered, mut balls, mut with_ball, mut on_pitch) = (0, 0, 0, 0);
    let (mut worst_pan, mut worst_ground) = (0.0f64, 0.0f64);
    let (mut reported, mut on_a_player) = (0u64, 0u64);
    for sequence in 0..40u64 {
        let mut truth = None;
        let sent = frames
            .publish_bgr(
                W,
                H,
                |image: &mut Mat| -> Result<bool, anyhow::Error> {
                    truth = Some(feed.render(sequence, image)?);
                    Ok(true)
                },
                || FrameHeader {
                    stamp: FrameStamp {
                        sequence,
                        capture_ns: pitchcam_messages::clock::monotonic_ns(),
                    },
                    camera,
                    ..FrameHeader::default()
                },
            )
            .unwrap();
        assert!(sent);
        let truth = truth.unwrap();
        // One frame at a time: the workers take each (none skipped, whatever a search costs).
        let f = features_of(&features, sequence, deadline);
        let t = tracks_of(&tracks, sequence, deadline);
        if sequence >= 10 {
            for s in t.tracks() {
                if s.flags & track_flags::REPORTED == 0 {
                    continue;
                }
                assert!(
                    s.flags & track_flags::PITCH_VALID != 0,
                    "frame {sequence}: {s:?}"
                );
                reported += 1;
                let nearest = truth
                    .players
                    .iter()
                    .map(|p| (f64::from(s.pitch_x_m) - p.x_m).hypot(f64::from(s.pitch_y_m) - p.y_m))
                    .fold(f64::INFINITY, f64::min);
                if nearest < 1.5 {
                    on_a_player += 1;
                }
            }
        }
        if f.registration == registration::REGISTERED {
            registered += 1;
            worst_pan = worst_pan.max((f64::from(f.pan_deg) - truth.pan_deg).abs());
        }
        let b = &truth.ball;
        if let Some(bx) = b.bbox.filter(|bx| b.visible && bx[2] - bx[0] >= 3.0) {
            with_ball += 1;
            if f.flags & flags::BALL_SEEN != 0 {
                let (cx, cy) = ((bx[0] + bx[2]) / 2.0, (bx[1] + bx[3]) / 2.0);
                let off = (f64::from(f.ball_x_px) - cx).hypot(f64::from(f.ball_y_px) - cy);
                assert!(off < 4.0, "frame {sequence}: the ball {off:.1} px off");
                balls += 1;
                if f.flags & flags::BALL_ON_PITCH != 0 && b.z_m < 0.25 {
                    on_pitch += 1;
                    let e = (f64::from(f.ball_x_m) - b.x_m).hypot(f64::from(f.ball_y_m) - b.y_m);
                    worst_ground = worst_ground.max(e);
                }
            }
        }
    }
    eprintln!("tracks on the pitch: {on_a_player} of {reported} reported within 1.5 m of a player");
    assert!(reported > 100, "{reported} tracks reported");
    assert!(
        on_a_player * 10 >= reported * 9,
        "{on_a_player} of {reported}"
    );
    eprintln!(
        "registered {registered} of 40 (worst pan error {worst_pan:.3} deg); ball found {balls} of {with_ball}, {on_pitch} placed on the pitch (worst {worst_ground:.2} m)"
    );
    assert!(registered >= 38, "{registered} of 40 registered");
    assert!(worst_pan < 0.2, "{worst_pan}");
    assert!(balls * 10 >= with_ball * 9, "{balls} of {with_ball}");
    assert!(
        on_pitch > 0 && worst_ground < 1.5,
        "{on_pitch}, {worst_ground}"
    );
    frames
        .send_end_of_stream(
            FrameStamp {
                sequence: 40,
                capture_ns: pitchcam_messages::clock::monotonic_ns(),
            },
            camera,
        )
        .unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "{status}");
    let status = tracking.wait().unwrap();
    assert!(status.success(), "tracking: {status}");
}
