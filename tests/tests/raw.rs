//! `raw:` sources, as a capture card delivers: raw frames written by ffmpeg (y4m, UYVY, NV12)
//! go through a real pipeline at the frame rate, looping, each frame accounted for and
//! written into its sample before its tick; a file
//! that is not what it says is refused naming the problem, and the run fails as a source
//! failure; published in their own format (`source.pixel_format = "source"`), NV12 and UYVY
//! go through vision, tracking and the monitor as they lie.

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
        // Each frame but the first was in its sample before its tick, as a card's DMA
        // fills a buffer: at the tick it was only stamped and sent.
        assert_eq!(r["frames"]["written_ahead"], 59, "{name}: {r}");
        assert!(
            r["frames"]["dropped_at_source"].as_u64().unwrap() <= 2,
            "{name}: {r}"
        );
        assert_eq!(
            (r["width"].as_u64(), r["height"].as_u64()),
            (Some(320), Some(180))
        );
        assert_eq!(r["fps"].as_f64(), Some(25.0), "{name}");
        // At the frame rate: 60 frames at 25 fps take 2.4 s, not the instant a copy takes.
        assert!(took > 2.3, "{name}: {took} s");
        // Each frame's capture is its delivery: 40 ms apart, at the median.
        let captures: Vec<u64> = csv_column(&csv, 1);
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

/// `source.frame_phase_us`: a raw source's frames come on CLOCK_MONOTONIC's grid of the frame
/// interval at the phase asked for (two phases: a source off the grid would be within 4 ms
/// of both by chance once in 25 runs), and a phase the y4m file's own rate leaves no room for
/// is refused by the grabber, naming the key and the interval.
#[test]
fn raw_frames_come_at_their_phase_of_the_clocks_grid() {
    let _one = exclusive();
    let iso = Isolation::new("rawphase");
    let y4m = iso.path("clip.y4m");
    ffmpeg(&y4m, &["-pix_fmt", "yuv420p"]);
    let uri = format!("raw:{}", y4m.display());
    const INTERVAL_NS: u64 = 40_000_000;
    for phase_us in [7_300u64, 29_100] {
        let name = format!("rawphase{phase_us}");
        let text = config(&name, &uri, false).replace(
            "frames = 60\n",
            &format!("frames = 30\nframe_phase_us = {phase_us}\n"),
        );
        let cfg = iso.config(&format!("{name}.toml"), &text);
        let (mut command, report, csv) = iso.pipeline(&cfg);
        let out = command.output().unwrap();
        assert!(out.status.success(), "{name}: {}", stderr(&out));
        assert_eq!(json(&report)["frames"]["published"], 30, "{name}");
        let mut after: Vec<u64> = csv_column::<u64>(&csv, 1)
            .into_iter()
            .map(|c| (c % INTERVAL_NS + INTERVAL_NS - phase_us * 1000) % INTERVAL_NS)
            .collect();
        assert!(after.len() >= 25, "{name}: {} commands", after.len());
        after.sort_unstable();
        let median_ms = after[after.len() / 2] as f64 / 1e6;
        assert!(
            median_ms < 4.0,
            "{name}: frames {median_ms} ms after their instants"
        );
    }
    // 25 fps from the file's header: 40 ms, no room for a phase of 40 ms.
    let text = config("rawphasebad", &uri, false)
        .replace("frames = 60\n", "frames = 30\nframe_phase_us = 40000\n");
    let cfg = iso.config("rawphasebad.toml", &text);
    let (mut command, _, _) = iso.pipeline(&cfg);
    let out = command.output().unwrap();
    let err = stderr(&out);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("source.frame_phase_us") && err.contains("40000 us at 25 fps"),
        "{err}"
    );
}

/// A raw source is a card: its frames come at every tick whether the grabber runs or not.
/// The grabber stopped for 1 s (SIGSTOP) at 25 fps misses some 25 of them: counted as
/// dropped at the source (the report's `source` row and the frame counts), the capture times
/// jumping over them on the grid, no command a stop's length after its capture (the grabber
/// takes the newest), every published frame accounted for. (The first test's runs, left
/// alone, drop 2 at most.)
#[test]
fn a_cards_frames_missed_by_a_stopped_grabber_are_dropped_at_the_source() {
    use nix::sys::signal::{Signal, kill};
    use nix::unistd::Pid;
    let _one = exclusive();
    let iso = Isolation::new("rawdrop");
    let y4m = iso.path("clip.y4m");
    ffmpeg(&y4m, &["-pix_fmt", "yuv420p"]);
    let uri = format!("raw:{}", y4m.display());
    let text = config("rawdrop", &uri, false).replace("frames = 60\n", "frames = 150\n");
    let cfg = iso.config("rawdrop.toml", &text);
    let (mut command, report, csv) = iso.pipeline(&cfg);
    let run = command
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let grabber = iso
        .find_process(
            "pitchcam-grabber",
            Some("--config"),
            std::time::Duration::from_secs(20),
        )
        .expect("the grabber runs");
    std::thread::sleep(std::time::Duration::from_secs(2));
    kill(Pid::from_raw(grabber), Signal::SIGSTOP).unwrap();
    std::thread::sleep(std::time::Duration::from_secs(1));
    kill(Pid::from_raw(grabber), Signal::SIGCONT).unwrap();
    let out = run.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let r = json(&report);
    let f = &r["frames"];
    let dropped = f["dropped_at_source"].as_u64().unwrap();
    assert!((20..=30).contains(&dropped), "dropped {dropped}: {r}");
    assert_eq!(f["published"], 150, "{r}");
    assert_eq!(f["unaccounted"], 0, "{r}");
    let stages = r["stages"].as_array().unwrap();
    let source = stages
        .iter()
        .find(|s| s["stage"] == "source")
        .expect("a source row");
    assert_eq!(source["input"].as_u64(), Some(150 + dropped), "{r}");
    assert_eq!(source["skipped"].as_u64(), Some(dropped), "{r}");
    // Across the stop, the capture times jump by the frames that went, each on the grid.
    let captures: Vec<u64> = csv_column(&csv, 1);
    let widest = captures.windows(2).map(|w| w[1] - w[0]).max().unwrap();
    let frames_apart = (widest as f64 / 40e6).round() as u64;
    assert!(
        frames_apart >= dropped.min(20),
        "widest gap {widest} ns: {r}"
    );
    assert_eq!(widest % 40_000_000, 0, "a gap off the grid: {widest} ns");
    // The first frame after the stop is the card's newest, not one from its start: no
    // command is a stop's length after its capture.
    let slowest = csv_column::<f64>(&csv, 3).into_iter().fold(0.0, f64::max);
    assert!(
        slowest < 500_000.0,
        "a command {slowest} us after its capture"
    );
}

/// A simulated match's frames as NV12 and as UYVY (`from_bgr`), `count` frames at `w` x `h`.
fn match_as_yuv(w: u32, h: u32, count: u64) -> (Vec<u8>, Vec<u8>) {
    use opencv::core::{CV_8UC3, Mat, MatTraitConstManual, Scalar};
    use pitchcam_messages::{PixelFormat, from_bgr};
    let mut feed =
        pitchcam_sim::SimFeed::new(&pitchcam_sim::SimConfig::new(w, h, 25.0, 7)).unwrap();
    let mut bgr =
        Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC3, Scalar::all(0.0)).unwrap();
    let (mut nv12, mut uyvy, mut out) = (Vec::new(), Vec::new(), Mat::default());
    for frame in 0..count {
        feed.render(frame, &mut bgr).unwrap();
        from_bgr(&bgr, PixelFormat::Nv12, &mut out).unwrap();
        nv12.extend_from_slice(out.data_bytes().unwrap());
        from_bgr(&bgr, PixelFormat::Uyvy, &mut out).unwrap();
        uyvy.extend_from_slice(out.data_bytes().unwrap());
    }
    (nv12, uyvy)
}

/// The mean blue, green and red of a video's first frames.
fn mean_colour(video: &Path, frames: usize) -> [f64; 3] {
    use opencv::core::{Mat, MatTraitConst};
    use opencv::prelude::VideoCaptureTrait;
    let mut capture =
        opencv::videoio::VideoCapture::from_file(video, opencv::videoio::CAP_FFMPEG).unwrap();
    let mut frame = Mat::default();
    let mut sum = [0.0; 3];
    for _ in 0..frames {
        assert!(
            capture.read(&mut frame).unwrap() && !frame.empty(),
            "{}",
            video.display()
        );
        let m = opencv::core::mean(&frame, &opencv::core::no_array()).unwrap();
        for (s, c) in sum.iter_mut().zip([m[0], m[1], m[2]]) {
            *s += c / frames as f64;
        }
    }
    sum
}

#[test]
fn frames_in_their_own_format_go_through_vision_tracking_and_the_monitor_as_they_lie() {
    let _one = exclusive();
    let iso = Isolation::new("rawown");
    let (nv12, uyvy) = match_as_yuv(640, 360, 25);
    let (nv12_path, uyvy_path) = (iso.path("match.nv12"), iso.path("match.uyvy"));
    std::fs::write(&nv12_path, &nv12).unwrap();
    std::fs::write(&uyvy_path, &uyvy).unwrap();
    let mut colours = Vec::new();
    for (name, path, pixels) in [
        ("ownbgr", &nv12_path, "bgr"),
        ("ownnv12", &nv12_path, "source"),
        ("ownuyvy", &uyvy_path, "source"),
    ] {
        let text = format!(
            "camera = \"{name}\"\nbudget_us = 40000\n[source]\nuri = \"raw:{}\"\nwidth = 640\nheight = 360\nfps = 25\nframes = 75\npixel_format = \"{pixels}\"\n[control]\ninverse_model = \"hand\"\nmode = \"flow\"\n[camera_head]\nreport_interval_secs = 0.0\n",
            path.display()
        );
        let cfg = iso.config(&format!("{name}.toml"), &text);
        let (mut command, report, _) = iso.pipeline(&cfg);
        let recording = iso.path(&format!("{name}.mp4"));
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        command
            .arg("--monitor")
            .arg(format!("127.0.0.1:{port}"))
            .arg("--record")
            .arg(&recording);
        let out = command.output().unwrap();
        assert!(out.status.success(), "{name}: {}", stderr(&out));
        let r = json(&report);
        assert_eq!(r["frames"]["published"], 75, "{name}: {r}");
        assert_eq!(r["frames"]["unaccounted"], 0, "{name}: {r}");
        let stage = |s: &str| {
            r["stages"]
                .as_array()
                .unwrap()
                .iter()
                .find(|x| x["stage"] == s)
                .unwrap_or_else(|| panic!("{name}: no {s} stage in {r}"))
                .clone()
        };
        let (vision, tracking) = (stage("vision"), stage("tracking"));
        // Every frame vision took was analysed, none refused for its layout.
        assert!(
            vision["processed"].as_u64().unwrap() >= 60,
            "{name}: {vision}"
        );
        assert_eq!(
            vision["rejected"].as_u64().unwrap_or(0),
            0,
            "{name}: {vision}"
        );
        assert!(
            tracking["processed"].as_u64().unwrap() >= 60,
            "{name}: {tracking}"
        );
        // The players' colours were read from the frame in its own format.
        let missed = r["frames"]["tracks_without_colours"].as_u64();
        assert!(missed.is_some_and(|m| m <= 15), "{name}: {r}");
        assert!(
            r["frames"]["monitor_drawn"].as_u64().unwrap() >= 10,
            "{name}: {r}"
        );
        colours.push((name, mean_colour(&recording, 10)));
    }
    // The monitor's picture of each is the same match, converted where it is shown: a frame
    // read in the wrong layout would not be within a few grey levels of BGR's.
    let (_, want) = colours[0];
    for (name, got) in &colours[1..] {
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 4.0, "{name}: {got:?} against {want:?}");
        }
    }
    // Grass green: the picture is colour, not luma shown as it lies.
    assert!(
        want[1] > want[0] + 20.0 && want[1] > want[2] + 20.0,
        "{want:?}"
    );
}
