//! `pitchcam vision eval` through the command line: a rendered broadcast clip scored against
//! its truth, read as BGR and as a card's NV12 and UYVY (`--pixel-format`), each report
//! saying which; an unknown format is refused naming it.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use pitchcam_tests::*;

#[test]
fn vision_eval_scores_a_clip_in_each_pixel_format() {
    let iso = Isolation::new("visioneval");
    let clip = iso.path("clip.mp4");
    let out = iso
        .command(&bin("pitchcam"))
        .args(["sim", "render", "--feed", "broadcast", "--seed", "3"])
        .args(["--seconds", "4", "--size", "640x360", "--out"])
        .arg(&clip)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let mut reports = Vec::new();
    for pixels in ["bgr", "nv12", "uyvy"] {
        let report = iso.path(&format!("{pixels}.json"));
        let out = iso
            .command(&bin("pitchcam"))
            .args(["vision", "eval", "--pixel-format", pixels, "--video"])
            .arg(&clip)
            .arg("--report")
            .arg(&report)
            .output()
            .unwrap();
        assert!(out.status.success(), "{pixels}: {}", stderr(&out));
        let r = json(&report);
        assert_eq!(r["pixel_format"], pixels, "{r}");
        assert_eq!(r["frames"], 100, "{r}");
        reports.push(r);
    }
    let bgr = &reports[0];
    assert!(bgr["pitch_iou"].as_f64().unwrap() > 0.95, "{bgr}");
    for r in &reports[1..] {
        let iou = r["pitch_iou"].as_f64().unwrap();
        assert!(iou >= bgr["pitch_iou"].as_f64().unwrap() - 0.01, "{r}");
        let f1 = r["players"]["f1"].as_f64().unwrap();
        assert!(f1 >= bgr["players"]["f1"].as_f64().unwrap() - 0.05, "{r}");
    }
    let out = iso
        .command(&bin("pitchcam"))
        .args(["vision", "eval", "--pixel-format", "yuv", "--video"])
        .arg(&clip)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("unknown pixel format \"yuv\""),
        "{}",
        stderr(&out)
    );
}
