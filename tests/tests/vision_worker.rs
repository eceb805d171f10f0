//! The vision worker as a process, between real iceoryx2 services: this test publishes
//! simulated frames (and malformed ones) the way the grabber does, and reads the Features
//! messages back. Malformed frames are refused, counted once, and the stream goes on.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use std::io::{BufRead, BufReader};
use std::process::Stdio;
use std::time::{Duration, Instant};

use opencv::core::Mat;
use pitchcam_messages::{
    CameraId, Features, FrameHeader, FrameStamp, PixelFormat, features_topic, flags, frames_topic,
    shot,
};
use pitchcam_sim::{SimConfig, SimFeed};
use pitchcam_tests::{Isolation, bin, sim_config};

const CAMERA: &str = "visionworker";

/// Waits (on the features topic's event, never by polling) for the next features message.
fn next_features(
    features: &pitchcam_messages::TopicSubscriber<Features, ()>,
    deadline: Instant,
) -> Features {
    loop {
        if let Some(f) = features.receive_value().unwrap() {
            return f;
        }
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(!left.is_zero(), "no features message before the deadline");
        features.listener().timed_wait(|_| {}, left).unwrap();
    }
}

#[test]
fn the_worker_publishes_features_and_refuses_bad_frames_without_stopping() {
    let iso = Isolation::new("visionworker");
    // SAFETY: this test binary holds this one test: nothing else reads the environment.
    unsafe { std::env::set_var("PITCHCAM_IPC_PREFIX", &iso.prefix) };
    let config = iso.config("vision.toml", &sim_config(CAMERA, 640, 360, 25.0, 40));
    let stats = iso.path("vision-stats.json");
    let mut child = iso
        .command(&bin("pitchcam-vision"))
        .arg("--config")
        .arg(&config)
        .arg("--stats")
        .arg(&stats)
        .arg("--announce-ready")
        .env("PITCHCAM_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut ready = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut ready)
        .unwrap();
    assert_eq!(ready.trim(), "ready");

    // The worker created the frames service for its configuration's readers: this test opens
    // it as every process of that pipeline would.
    let pipeline = pitchcam_runtime::PipelineConfig::load(&config).unwrap();
    pitchcam_messages::set_frame_readers(pipeline.frame_readers());
    pitchcam_messages::set_message_buffer(pipeline.message_buffer());
    let node = pitchcam_runtime::ipc::node("visionworkertest").unwrap();
    let camera: CameraId = CAMERA.parse().unwrap();
    let frames = frames_topic(&node, &camera)
        .unwrap()
        .publisher(640 * 360 * 3)
        .unwrap();
    let features = features_topic(&node, &camera)
        .unwrap()
        .subscriber()
        .unwrap();
    let mut feed = SimFeed::new(&SimConfig::new(640, 360, 25.0, 3)).unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    let header = |sequence: u64| FrameHeader {
        stamp: FrameStamp {
            sequence,
            capture_ns: pitchcam_messages::clock::monotonic_ns(),
        },
        camera,
        ..FrameHeader::default()
    };
    let mut received = Vec::new();
    for sequence in 0..30u64 {
        match sequence {
            // Too small to analyse: a well-formed 16 x 16 frame.
            10 => {
                let sample = frames.port().loan_slice_uninit(16 * 16 * 3).unwrap();
                let mut sample = sample.write_from_fn(|_| 90u8);
                *sample.user_header_mut() = FrameHeader {
                    width: 16,
                    height: 16,
                    stride_bytes: 48,
                    pixel_format: PixelFormat::Bgr8 as u32,
                    ..header(sequence)
                };
                frames.send(sample).unwrap();
            }
            // A pixel format this build does not know.
            20 => {
                let sample = frames.port().loan_slice_uninit(640 * 360 * 3).unwrap();
                let mut sample = sample.write_from_fn(|_| 90u8);
                *sample.user_header_mut() = FrameHeader {
                    width: 640,
                    height: 360,
                    stride_bytes: 640 * 3,
                    pixel_format: 99,
                    ..header(sequence)
                };
                frames.send(sample).unwrap();
            }
            _ => {
                let sent = frames
                    .publish_bgr(
                        640,
                        360,
                        |image: &mut Mat| -> Result<bool, anyhow::Error> {
                            feed.render(sequence, image)?;
                            Ok(true)
                        },
                        || header(sequence),
                    )
                    .unwrap();
                assert!(sent);
            }
        }
        if sequence == 10 || sequence == 20 {
            // Nothing comes back for a refused frame; give the worker time to take it before
            // the next frame would overwrite it (then it would count as skipped, and the
            // accounting below tells which).
            std::thread::sleep(Duration::from_millis(500));
            continue;
        }
        received.push(next_features(&features, deadline));
    }
    frames.send_end_of_stream(header(30).stamp, camera).unwrap();
    let end = next_features(&features, deadline);
    assert!(end.is_end_of_stream());
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(status.success(), "{status:?}: {err}");

    // Every good frame got its features, in order, with the frame's stamp.
    let sequences: Vec<u64> = received.iter().map(|f| f.stamp.sequence).collect();
    let expected: Vec<u64> = (0..30).filter(|s| *s != 10 && *s != 20).collect();
    assert_eq!(sequences, expected);
    for f in &received {
        assert_eq!((f.image_width, f.image_height), (640, 360));
        assert!(f.features_ns >= f.received_ns && f.received_ns >= f.frame_published_ns);
        assert!(f.pitch_fraction > 0.5, "{f:?}");
        assert_eq!(f.shot, shot::WIDE, "{f:?}");
        assert!(
            f.player_count >= 5 && f.player_count as usize == f.players().len(),
            "{f:?}"
        );
        assert!(f.hull_count >= 3, "{f:?}");
    }
    // Motion is measured from the second frame on, and not across a refused frame's gap only
    // when tracking could not bridge it; the flow flag agrees with the point count.
    let with_motion = received
        .iter()
        .filter(|f| f.flags & flags::MOTION_VALID != 0)
        .count();
    assert!(with_motion >= 25, "{with_motion} of {}", received.len());
    assert!(received.iter().all(|f| f.flags & flags::CUT == 0));
    // The refused frames are named in the log and counted once each, as rejected.
    assert!(err.contains("too small"), "{err}");
    assert!(err.contains("unknown pixel format 99"), "{err}");
    let counts: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    assert_eq!(counts["rejected"], 2, "{counts}");
    assert_eq!(counts["skipped"], 0, "{counts}");
    assert_eq!(counts["received"], 28, "{counts}");
    drop((frames, features, node));
    assert!(iso.leftovers().is_empty(), "{:?}", iso.leftovers());
}
