//! Vision on a capture card's own pixel formats: the same simulated broadcast, given as BGR,
//! as NV12 and as UYVY (made from the BGR the way a card's 4:2:0 and 4:2:2 carry it), scored
//! against the simulator's truth. The formats lose chroma resolution, so the scores may
//! differ a little; a chroma or luma read from the wrong place would lose the pitch, the
//! players or the motion altogether.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly

use opencv::core::{CV_8UC3, Mat, Scalar};
use pitchcam_messages::PixelFormat;
use pitchcam_runtime::config::VisionConfig;
use pitchcam_sim::{FeedKind, SimConfig, SimFeed};
use pitchcam_vision::Vision;
use pitchcam_vision::eval::{Scorer, Scores, TruthFrame};

fn convert(bgr: &Mat, format: PixelFormat) -> Mat {
    let mut out = Mat::default();
    pitchcam_messages::from_bgr(bgr, format, &mut out).unwrap();
    out
}

/// Scores vision on `frames` frames of a seeded broadcast at `w` x `h`, in each format.
fn scores(w: u32, h: u32, seed: u64, frames: u64) -> Vec<(PixelFormat, Scores)> {
    let mut sim = SimConfig::new(w, h, 25.0, seed);
    sim.feed = FeedKind::Broadcast;
    let mut feed = SimFeed::new(&sim).unwrap();
    let mut image =
        Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC3, Scalar::all(0.0)).unwrap();
    let mut runs: Vec<(PixelFormat, Vision, Scorer)> = PixelFormat::ALL
        .iter()
        .map(|f| {
            (
                *f,
                Vision::new(&VisionConfig::default()).unwrap(),
                Scorer::new(),
            )
        })
        .collect();
    for frame in 0..frames {
        let truth = feed.render(frame, &mut image).unwrap();
        let truth: TruthFrame =
            serde_json::from_value(serde_json::to_value(&truth).unwrap()).unwrap();
        for (format, vision, scorer) in &mut runs {
            let picture = convert(&image, *format);
            let analysis = vision.process_frame(&picture, *format).unwrap();
            scorer
                .add(&truth, &analysis, vision.pitch_region(), w, h)
                .unwrap();
        }
    }
    runs.into_iter().map(|(f, _, s)| (f, s.finish())).collect()
}

fn check(w: u32, h: u32) {
    // Seed 3's director cuts twice in these 15 s.
    let runs = scores(w, h, 3, 375);
    let (_, bgr) = &runs[0];
    for (format, s) in &runs {
        eprintln!(
            "{w}x{h} {}: pitch IoU {:.4}, players P {:.4} R {:.4}, motion median {:.4} p90 {:.4} px, cuts {:?}, shot type {:.4}",
            format.name(),
            s.pitch_iou,
            s.players.precision,
            s.players.recall,
            s.motion_error_px.median,
            s.motion_error_px.p90,
            (
                s.cuts.true_positives,
                s.cuts.false_positives,
                s.cuts.false_negatives
            ),
            s.shot_type_accuracy
        );
    }
    assert!(bgr.pitch_iou > 0.95 && bgr.players.f1 > 0.85, "{bgr:?}");
    assert!(
        bgr.cuts.true_positives >= 1,
        "a cut to find: {:?}",
        bgr.cuts
    );
    for (format, s) in &runs[1..] {
        let name = format.name();
        // No worse than BGR by more than these (4:2:0's averaged chroma may do better).
        assert!(
            s.pitch_iou >= bgr.pitch_iou - 0.01,
            "{name}: pitch IoU {}",
            s.pitch_iou
        );
        assert!(
            s.players.f1 >= bgr.players.f1 - 0.03,
            "{name}: players {:?}",
            s.players
        );
        // Luma read wrongly (a byte off, the chroma plane) loses the motion entirely.
        assert!(
            s.motion_error_px.median <= bgr.motion_error_px.median + 0.05
                && s.motion_error_px.p90 <= bgr.motion_error_px.p90 + 0.1,
            "{name}: motion {:?} against BGR's {:?}",
            s.motion_error_px,
            bgr.motion_error_px
        );
        assert_eq!(
            (s.cuts.true_positives, s.cuts.false_positives),
            (bgr.cuts.true_positives, bgr.cuts.false_positives),
            "{name}: cuts"
        );
        assert!(
            (s.shot_type_accuracy - bgr.shot_type_accuracy).abs() <= 0.02,
            "{name}: shot type {}",
            s.shot_type_accuracy
        );
    }
}

#[test]
fn nv12_and_uyvy_score_as_bgr_at_720p() {
    check(1280, 720);
}

#[test]
fn nv12_and_uyvy_score_as_bgr_at_1080p() {
    check(1920, 1080);
}

/// Read as it lies, a card's frame gives vision the same colours as the frame converted to
/// BGR whole: the pitch, the players, the skin and the shot agree exactly, frame by frame;
/// only the flow, on luma rather than on the gray of the converted BGR, may differ a little.
#[test]
fn a_cards_frame_reads_as_the_same_frame_converted_whole() {
    let (w, h) = (1280, 720);
    let mut sim = SimConfig::new(w, h, 25.0, 5);
    sim.feed = FeedKind::Broadcast;
    let mut image =
        Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC3, Scalar::all(0.0)).unwrap();
    for format in [PixelFormat::Nv12, PixelFormat::Uyvy] {
        let mut feed = SimFeed::new(&sim).unwrap();
        let mut own = Vision::new(&VisionConfig::default()).unwrap();
        let mut whole = Vision::new(&VisionConfig::default()).unwrap();
        let mut converted = Mat::default();
        for frame in 0..40 {
            feed.render(frame, &mut image).unwrap();
            let picture = convert(&image, format);
            pitchcam_messages::to_bgr(&picture, format, &mut converted).unwrap();
            let a = own.process_frame(&picture, format).unwrap();
            let b = whole.process(&converted).unwrap();
            let name = format.name();
            assert_eq!(a.pitch_fraction, b.pitch_fraction, "{name} frame {frame}");
            assert_eq!(a.players, b.players, "{name} frame {frame}");
            assert_eq!(a.skin_fraction, b.skin_fraction, "{name} frame {frame}");
            assert_eq!(a.shot, b.shot, "{name} frame {frame}");
            assert_eq!(a.cut, b.cut, "{name} frame {frame}");
            assert!(
                (a.flow_dx_px - b.flow_dx_px).abs() < 0.3
                    && (a.flow_dy_px - b.flow_dy_px).abs() < 0.3,
                "{name} frame {frame}: flow {:?} against {:?}",
                (a.flow_dx_px, a.flow_dy_px),
                (b.flow_dx_px, b.flow_dy_px)
            );
        }
    }
}
