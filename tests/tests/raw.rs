//! `raw:` sources, as a capture card delivers: raw frames written by ffmpeg (y4m, UYVY, NV12)
//! go through a real pipeline at the frame rate, looping, each frame accounted for; a file
//! that is not what it says is refused naming the problem, and the run fails as a source
//! failure.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use pitchcam_tests::*;
use std::path::Path;

fn ffmpeg(out: &Path, args: &[&str]) {
    let status = std::process::Command::new("ffmpeg")
        .args(["-loglevel", "error", "-y", "-f", "lavfi", "-i"])
        .arg("testsrc2=size=320x180:rate=25:duration=1")
        .args(args)
        .arg(out)
        .status()
        .unwrap();
    assert!(status.success(), "ffmpeg failed");
}

fn config(name: &str, uri: &str, size: bool) -> String {
    let size = if size {
        "width = 320\nheight = 180\nfps = 25\n"
    } else {
        ""
    };
    format!(
        "camera = \"{name}\"\nbudget_us = 40000\n[source]\nuri = \"{uri}\"\n{size}frames = 60\n[control]\ninverse_model = \"hand\"\nmode = \"flow\"\n[tracking]\nenabled = false\n[camera_head]\nreport_interval_secs = 0.0\n"
    )
}

#[test]
fn raw_frames_from_ffmpeg_are_delivered_at_the_frame_rate_looping_and_counted() {
    let _one = exclusive();
    let iso = Isolation::new("raw");
    let y4m = iso.path("clip.y4m");
    ffmpeg(&y4m, &["-pix_fmt", "yuv420p"]);
    let uyvy = iso.path("clip.uyvy");
    ffmpeg(&uyvy, &["-f", "rawvideo", "-pix_fmt", "uyvy422"]);
    let nv12 = iso.path("clip.nv12");
    ffmpeg(&nv12, &["-f", "rawvideo", "-pix_fmt", "nv12"]);
    for (name, path, size) in [
        ("rawy4m", &y4m, false),
        ("rawuyvy", &uyvy, true),
        ("rawnv12", &nv12, true),
    ] {
        let uri = format!("raw:{}", path.display());
        let cfg = iso.config(&format!("{name}.toml"), &config(name, &uri, size));
        let (mut command, report, csv) = iso.pipeline(&cfg);
        let started = std::time::Instant::now();
        let out = command.output().unwrap();
        let took = started.elapsed().as_secs_f64();
        assert!(out.status.success(), "{name}: {}", stderr(&out));
        let r = json(&report);
        // 60 frames of a 25-frame clip: it loops, as a card's input goes on.
        assert_eq!(r["frames"]["published"], 60, "{name}: {r}");
        assert_eq!(r["frames"]["unaccounted"], 0, "{name}: {r}");
        assert_eq!(
            (r["width"].as_u64(), r["height"].as_u64()),
            (Some(320), Some(180))
        );
        assert_eq!(r["fps"].as_f64(), Some(25.0), "{name}");
        // At the frame rate: 60 frames at 25 fps take 2.4 s, not the instant a copy takes.
        assert!(took > 2.3, "{name}: {took} s");
        // Each frame's capture is its delivery: 40 ms apart, at the median.
        let text = std::fs::read_to_string(&csv).unwrap();
        let captures: Vec<u64> = text
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
            .collect();
        assert!(captures.len() >= 55, "{name}: {} commands", captures.len());
        let mut gaps: Vec<u64> = captures.windows(2).map(|w| w[1] - w[0]).collect();
        gaps.sort_unstable();
        let median_ms = gaps[gaps.len() / 2] as f64 / 1e6;
        assert!((median_ms - 40.0).abs() < 2.0, "{name}: {median_ms} ms");
    }
}

#[test]
fn a_raw_file_that_is_not_what_it_says_is_refused_naming_it() {
    let iso = Isolation::new("rawbad");
    let short = iso.path("short.uyvy");
    std::fs::write(&short, vec![0u8; 1000]).unwrap();
    let uri = format!("raw:{}", short.display());
    let cfg = iso.config("rawbad.toml", &config("rawbad", &uri, true));
    let (mut command, _, _) = iso.pipeline(&cfg);
    let out = command.output().unwrap();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(4), "{err}");
    assert!(
        err.contains("short.uyvy") && err.contains("not a whole number of 320x180 UYVY frames"),
        "{err}"
    );
}
