//! The monitor in a real browser: headless Chromium loads its page during a run and takes a
//! screenshot, which must hold the frame (grass) with the overlay (the pitch outline's
//! magenta along the pitch's edge). The recording holds the same drawing, and a pipeline with
//! the monitor on loses no frame it did not lose without it.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use std::net::TcpListener;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use opencv::core::{Mat, Vec3b};
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};
use pitchcam_tests::{Isolation, exclusive, json, sim_config, stderr};
use serde_json::Value;

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn magenta(p: &Vec3b) -> bool {
    p[0] > 190 && p[1] < 90 && p[2] > 190
}

fn grass(p: &Vec3b) -> bool {
    i32::from(p[1]) > i32::from(p[2]) + 30 && i32::from(p[1]) > i32::from(p[0]) + 30
}

/// Magenta pixels in `img`, and how many of the image's columns show the outline within a
/// few rows of where the grass begins (its edge against the boards and the crowd).
fn outline_on_the_edge(img: &Mat) -> (usize, usize, usize) {
    let (w, h) = (img.cols(), img.rows());
    let mut magenta_pixels = 0;
    let mut grass_pixels = 0;
    for y in 0..h {
        for x in 0..w {
            let p = img.at_2d::<Vec3b>(y, x).unwrap();
            magenta_pixels += usize::from(magenta(p));
            grass_pixels += usize::from(grass(p));
        }
    }
    let mut on_edge = 0;
    for x in (w / 5..4 * w / 5).step_by(8) {
        let first = |test: &dyn Fn(&Vec3b) -> bool, run: i32| {
            (0..h - run).find(|&y| (0..run).all(|k| test(img.at_2d::<Vec3b>(y + k, x).unwrap())))
        };
        // The grass proper: ten rows of it in a row.
        if let (Some(m), Some(g)) = (first(&magenta, 1), first(&grass, 10))
            && (m - g).abs() <= 8
        {
            on_edge += 1;
        }
    }
    (magenta_pixels, grass_pixels, on_edge)
}

/// Runs a pipeline of `frames` at 640x360, with the monitor when `monitor` is given (its
/// listen address and recording), and `during` called once it runs; returns the report.
fn run(
    iso: &Isolation,
    name: &str,
    frames: u64,
    monitor: Option<(u16, &Path)>,
    during: impl FnOnce(),
) -> Value {
    let text = sim_config(name, 640, 360, 25.0, frames);
    let config = iso.config(&format!("{name}.toml"), &text);
    let (mut command, report, _) = iso.pipeline(&config);
    if let Some((port, record)) = monitor {
        command
            .arg("--monitor")
            .arg(format!("127.0.0.1:{port}"))
            .arg("--record")
            .arg(record);
    }
    let child = command
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    iso.find_process("pitchcam-grabber", None, Duration::from_secs(30))
        .expect("the pipeline starts");
    during();
    let output = child.wait_with_output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    json(&report)
}

#[test]
fn a_browser_shows_the_frame_with_its_overlay_and_nothing_more_is_lost() {
    let _one = exclusive();
    let iso = Isolation::new("monitor");
    const FRAMES: u64 = 200;
    let without = run(&iso, "monplain", FRAMES, None, || {});
    std::fs::rename(iso.path("report.json"), iso.path("without.json")).unwrap();

    let port = free_port();
    let record = iso.path("annotated.mp4");
    let shot = iso.path("shot.png");
    let with = run(&iso, "monitor", FRAMES, Some((port, &record)), || {
        // The page, in a real browser, while the run goes on.
        let url = format!("http://127.0.0.1:{port}/");
        let deadline = Instant::now() + Duration::from_secs(20);
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(Instant::now() < deadline, "the monitor does not serve");
            std::thread::sleep(Duration::from_millis(100));
        }
        std::thread::sleep(Duration::from_secs(1));
        let out = Command::new("chromium")
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                "--window-size=640,360",
                "--timeout=3000",
            ])
            .arg(format!("--screenshot={}", shot.display()))
            .arg(&url)
            .output()
            .unwrap();
        assert!(out.status.success(), "chromium: {}", stderr(&out));
    });

    // The screenshot: the frame (grass) with the overlay (the outline along the pitch edge).
    let img = opencv::imgcodecs::imread(&shot, opencv::imgcodecs::IMREAD_COLOR).unwrap();
    assert_eq!((img.cols(), img.rows()), (640, 360));
    let (magenta_pixels, grass_pixels, on_edge) = outline_on_the_edge(&img);
    assert!(
        grass_pixels > 640 * 360 / 5,
        "the frame is on the page: {grass_pixels} grass pixels"
    );
    assert!(
        magenta_pixels > 300,
        "the outline is drawn: {magenta_pixels} pixels"
    );
    assert!(
        on_edge >= 20,
        "the outline follows the pitch edge in {on_edge} of 48 columns"
    );

    // The recording: the same drawing, one frame per drawing.
    let mut video = VideoCapture::from_file(&record, videoio::CAP_FFMPEG).unwrap();
    assert!(video.is_opened().unwrap());
    let mut frame = Mat::default();
    let mut recorded = 0u64;
    let mut with_outline = 0;
    while video.read(&mut frame).unwrap() {
        recorded += 1;
        if recorded.is_multiple_of(10) && outline_on_the_edge(&frame).0 > 300 {
            with_outline += 1;
        }
    }
    let f = &with["frames"];
    let drawn = f["monitor_drawn"].as_u64().unwrap();
    assert_eq!(recorded, drawn, "{with}");
    assert!(
        with_outline >= (recorded / 10) * 8 / 10,
        "{with_outline} of {}",
        recorded / 10
    );
    // About 10 a second of 8 s: it draws a few frames a second and lets the rest go.
    assert!((40..=100).contains(&drawn), "{drawn} drawn: {with}");
    // Each drawing's overlay is its own frame's.
    let matched = f["monitor_matched"].as_u64().unwrap();
    assert!(
        matched * 10 >= drawn * 9,
        "{matched} of {drawn} with their own features: {with}"
    );
    // What it did not draw it counts as skipped: all but the few frames before its first.
    let seen = drawn + f["monitor_skipped"].as_u64().unwrap();
    assert!(seen <= FRAMES && FRAMES - seen <= 10, "{seen}: {with}");

    // Nothing lost that was not lost without the monitor.
    let g = &without["frames"];
    assert!(
        f["lost"].as_u64() <= g["lost"].as_u64(),
        "{with}\n{without}"
    );
    assert_eq!(f["unaccounted"], 0, "{with}");
    assert_eq!(f["published"], FRAMES);
    assert_eq!(g["published"], FRAMES);
}
