//! Several cameras in one run: one `pitchcam run` with a configuration per camera supervises
//! a pipeline each; one metrics page (read by the Python client's OpenMetrics parser) shows
//! every camera; a camera whose source fails ends alone, and the others run to their end;
//! the report has a section per camera.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use std::net::TcpListener;
use std::process::Stdio;
use std::time::Duration;

use pitchcam_tests::metrics::scrape;
use pitchcam_tests::*;

#[test]
fn several_cameras_run_at_once_and_a_failed_source_stops_only_its_own() {
    let _one = exclusive();
    let iso = Isolation::new("cameras");
    const FRAMES: u64 = 150;
    let a = iso.config("cama.toml", &sim_config("cama", 320, 180, 25.0, FRAMES));
    let b = iso.config(
        "camb.toml",
        &sim_config("camb", 320, 180, 25.0, FRAMES).replace("seed = 7", "seed = 8"),
    );
    let missing = iso.path("no-such-clip.mp4");
    let c = iso.config(
        "camc.toml",
        &format!(
            "camera = \"camc\"\n[source]\nuri = \"file:{}\"\n",
            missing.display()
        ),
    );
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let report = iso.path("report.json");
    let mut run = iso
        .command(&bin("pitchcam"))
        .arg("run")
        .args(["--config".as_ref(), a.as_os_str()])
        .args(["--config".as_ref(), b.as_os_str()])
        .args(["--config".as_ref(), c.as_os_str()])
        .arg("--report")
        .arg(&report)
        .arg("--metrics")
        .arg(format!("127.0.0.1:{port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let rx = watch_log(run.stderr.take().unwrap(), &["pipeline running"]);
    // Both working cameras run (the third never starts: its file is missing).
    for _ in 0..2 {
        rx.recv_timeout(Duration::from_secs(30)).unwrap();
    }
    std::thread::sleep(Duration::from_secs(2));
    let page = scrape(&format!("http://127.0.0.1:{port}/metrics"));
    for camera in ["cama", "camb"] {
        let published = page.get(
            "pitchcam_frames_published_total",
            &format!("camera={camera}"),
        );
        assert!(
            published > 0.0 && published < FRAMES as f64,
            "{camera}: {published}"
        );
    }
    let status = run.wait().unwrap();
    let r = json(&report);
    let cameras = r["cameras"].as_array().unwrap();
    assert_eq!(cameras.len(), 3, "{r}");
    let by_name = |name: &str| {
        cameras
            .iter()
            .find(|c| c["camera"] == name)
            .unwrap_or_else(|| panic!("no camera {name}: {r}"))
    };
    for camera in ["cama", "camb"] {
        let c = &by_name(camera)["report"];
        assert_eq!(c["outcome"], "ok", "{camera}: {c}");
        assert_eq!(c["frames"]["published"], FRAMES, "{camera}: {c}");
        assert_eq!(c["frames"]["unaccounted"], 0, "{camera}: {c}");
    }
    let failed = by_name("camc");
    let said = failed["error"]
        .as_str()
        .map(str::to_owned)
        .unwrap_or_else(|| {
            failed["report"]["outcome"]
                .as_str()
                .unwrap_or_default()
                .to_owned()
        });
    assert!(
        said.contains("no-such-clip.mp4") || said == "failed",
        "{failed}"
    );
    assert_eq!(r["outcome"], "failed", "{r}");
    assert_eq!(status.code(), Some(4), "{r}");
}

#[test]
fn one_cameras_options_are_refused_with_several_and_a_camera_id_twice() {
    let iso = Isolation::new("camerasbad");
    let a = iso.config("x1.toml", &sim_config("x1", 320, 180, 25.0, 10));
    let b = iso.config("x2.toml", &sim_config("x2", 320, 180, 25.0, 10));
    let out = iso
        .command(&bin("pitchcam"))
        .arg("run")
        .args(["--config".as_ref(), a.as_os_str()])
        .args(["--config".as_ref(), b.as_os_str()])
        .args(["--source", "sim"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("--source is one camera's"),
        "{}",
        stderr(&out)
    );
    let out = iso
        .command(&bin("pitchcam"))
        .arg("run")
        .args(["--config".as_ref(), a.as_os_str()])
        .args(["--config".as_ref(), a.as_os_str()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("already another configuration's"),
        "{}",
        stderr(&out)
    );
}

/// `bench cameras` runs its pipelines and writes the JSON the issue asks for (no speed is
/// judged here: that is the benchmark's, on a quiet machine).
#[test]
fn bench_cameras_writes_every_cameras_figures_and_the_frame_copy() {
    let _one = exclusive();
    let iso = Isolation::new("benchcameras");
    // BGR, and NV12 published as it lies; the phases spread, and left to the sources.
    for (pixels, count, phase) in [("bgr", 2, "spread"), ("nv12", 1, "free")] {
        let out_path = iso.path(&format!("cameras-{pixels}.json"));
        let out = iso
            .command(&bin("pitchcam"))
            .args(["bench", "cameras", "--count", &count.to_string()])
            .args(["--size", "320x180", "--fps", "25", "--pixel-format", pixels])
            .args(["--phase", phase])
            .args([
                "--seconds",
                "2",
                "--clip-frames",
                "10",
                "--budget-us",
                "40000",
                "--json",
            ])
            .arg(&out_path)
            .output()
            .unwrap();
        assert!(out.status.success(), "{pixels}: {}", stderr(&out));
        let r = json(&out_path);
        assert_eq!(r["pixel_format"], pixels, "{r}");
        let cameras = r["cameras"].as_array().unwrap();
        assert_eq!(cameras.len(), count, "{r}");
        assert_eq!(
            (r["phase"].as_str(), r["command_path_fifo"].as_u64()),
            (Some(phase), Some(0))
        );
        let phases: Vec<_> = cameras
            .iter()
            .map(|c| c["frame_phase_us"].as_u64())
            .collect();
        if phase == "spread" {
            // Two cameras at 25 fps: at 0 and half the 40 ms interval.
            assert_eq!(phases, [Some(0), Some(20_000)], "{r}");
        } else {
            assert_eq!(phases, [None], "{r}");
        }
        for c in cameras {
            for key in ["p50", "p99", "p999"] {
                assert!(
                    c["capture_to_command_us"][key].as_f64().unwrap() > 0.0,
                    "{c}"
                );
            }
            assert_eq!(c["published"], 50, "{pixels}: {c}");
            assert!(
                (0.0..=1.0).contains(&c["within_budget_share"].as_f64().unwrap()),
                "{c}"
            );
            assert!(
                c["skipped"].is_u64() && c["dropped_at_source"].is_u64(),
                "{c}"
            );
            // Two cameras start together (each held at the run's gate); one alone is not held.
            assert_eq!(c["held_at_start_ms"].is_f64(), count > 1, "{c}");
            // Vision, control, the camera and the grabber each used some CPU.
            assert_eq!(
                c["cpu_share_by_process"].as_object().unwrap().len(),
                4,
                "{c}"
            );
            assert!(c["cpu_share"].as_f64().unwrap() > 0.0, "{c}");
            // Where the time went: every stage of the pipeline, each frame's vision inside its
            // capture to command (so its median too).
            let stages = c["stages_us"].as_object().unwrap();
            let names: Vec<&str> = stages.keys().map(String::as_str).collect();
            assert_eq!(
                names,
                [
                    "command_transport",
                    "control",
                    "frame_transport",
                    "grab",
                    "produce",
                    "vision"
                ],
                "{c}"
            );
            let vision = stages["vision"]["p50"].as_f64().unwrap();
            assert!(vision > 0.0, "{c}");
            assert!(
                vision <= c["capture_to_command_us"]["p50"].as_f64().unwrap(),
                "{c}"
            );
        }
        assert!(r["frame_copy_us"]["p50"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["frame_copy_us"]["p99"].as_f64().unwrap() > 0.0, "{r}");
    }
    for (args, named) in [
        (["--command-path-fifo", "100"], "--command-path-fifo 100"),
        (
            ["--command-path-fifo", "4294967295"],
            "--command-path-fifo 4294967295",
        ),
        (["--command-path-fifo", "-1"], "'-1'"),
        (["--phase", "genlock"], "--phase"),
    ] {
        let out = iso
            .command(&bin("pitchcam"))
            .args(["bench", "cameras"])
            .args(args)
            .output()
            .unwrap();
        assert!(
            !out.status.success() && stderr(&out).contains(named),
            "{args:?}: {}",
            stderr(&out)
        );
    }
}

/// `bench decode` decodes a clip it encodes into a sample-sized frame and splits the read
/// into decode and retrieve, beside a frame copy and a YUV conversion, then reads it through
/// OpenCV and the direct decoder in turn (no speed judged; the frames must agree); bad frame
/// counts are refused.
#[test]
fn bench_decode_splits_a_read_into_decode_and_retrieve() {
    let iso = Isolation::new("benchdecode");
    let out_path = iso.path("decode.json");
    let out = iso
        .command(&bin("pitchcam"))
        .args([
            "bench", "decode", "--size", "320x180", "--frames", "20", "--json",
        ])
        .arg(&out_path)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let r = json(&out_path);
    assert_eq!(r["frames"], 20, "{r}");
    // Every read timed in each part (the summaries are in ms to 0.01: a small frame's copy
    // may show as 0.00).
    for key in [
        "grab_ms",
        "retrieve_ms",
        "frame_copy_ms",
        "yuv420_to_bgr_ms",
        "opencv_read_ms",
        "direct_read_ms",
        "direct_nv12_read_ms",
    ] {
        assert_eq!(r[key]["count"], 20, "{key}: {r}");
        assert!(r[key]["p50"].as_f64().unwrap() >= 0.0, "{key}: {r}");
    }
    assert!(r["grab_ms"]["p50"].as_f64().unwrap() > 0.0, "{r}");
    let share = r["copy_share_of_retrieve_p50"].as_f64().unwrap();
    assert!(share >= 0.0 && share.is_finite(), "{r}");
    // The direct decoder read the same frames as OpenCV, each byte the same.
    assert_eq!(r["direct_frames_identical"], 20, "{r}");
    assert!(
        r["direct_saving_p50_ms"].as_f64().unwrap().is_finite(),
        "{r}"
    );
    for bad in ["0", "-1", "10001"] {
        let out = iso
            .command(&bin("pitchcam"))
            .args(["bench", "decode", "--frames", bad])
            .output()
            .unwrap();
        assert!(!out.status.success(), "--frames {bad}");
        assert!(stderr(&out).contains("--frames"), "{}", stderr(&out));
    }
}

/// `bench vision --idle-ms`: every other frame after an idle, timed apart; bad arguments
/// refused naming them.
#[test]
fn bench_vision_times_the_frames_after_an_idle_apart() {
    let iso = Isolation::new("benchvision");
    let out_path = iso.path("vision.json");
    let out = iso
        .command(&bin("pitchcam"))
        .args([
            "bench",
            "vision",
            "--size",
            "320x180",
            "--frames",
            "20",
            "--idle-ms",
            "3",
            "--json",
        ])
        .arg(&out_path)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let r = json(&out_path);
    // 25 warm-up frames, then 20: the odd ones after the idle.
    assert_eq!(r["vision_ms"]["count"], 10, "{r}");
    assert_eq!(r["after_idle"]["idle_ms"], 3, "{r}");
    assert_eq!(r["after_idle"]["vision_ms"]["count"], 10, "{r}");
    let steps = |v: &serde_json::Value| -> Vec<String> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|s| s["step"].as_str().unwrap().to_owned())
            .collect()
    };
    assert_eq!(steps(&r["after_idle"]["steps"]), steps(&r["steps"]), "{r}");
    assert!(
        r["after_idle"]["vision_ms"]["p50"].as_f64().unwrap() > 0.0,
        "{r}"
    );
    let out = iso
        .command(&bin("pitchcam"))
        .args([
            "bench", "vision", "--size", "320x180", "--frames", "4", "--json",
        ])
        .arg(&out_path)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(json(&out_path)["after_idle"].is_null());
    for (flag, bad) in [
        ("--idle-ms", "1001"),
        ("--idle-ms", "-1"),
        ("--frames", "0"),
        ("--frames", "18446744073709551615"),
        ("--target-ms", "NaN"),
        ("--target-ms", "inf"),
        ("--target-ms", "0"),
    ] {
        let out = iso
            .command(&bin("pitchcam"))
            .args(["bench", "vision", &format!("{flag}={bad}")])
            .output()
            .unwrap();
        assert!(!out.status.success(), "{flag} {bad}");
        assert!(
            stderr(&out).contains(flag),
            "{flag} {bad}: {}",
            stderr(&out)
        );
    }
}

/// The first capture time in a camera process's latency CSV.
fn first_capture_ns(csv: &std::path::Path) -> u64 {
    let text = std::fs::read_to_string(csv).unwrap();
    let row = text
        .lines()
        .nth(1)
        .unwrap_or_else(|| panic!("{}: no row", csv.display()));
    row.split(',').nth(1).unwrap().parse().unwrap()
}

/// Several cameras start together: each grabber, once ready, holds at the run's start gate
/// until every camera's pipeline is ready, so their first frames come within a frame
/// interval of each other although one pipeline takes longer to start (it tracks, and its
/// grabber loads a bigger clip). The camera ready first is the one held longest.
#[test]
fn several_cameras_first_frames_come_together_after_the_slowest_start() {
    let _one = exclusive();
    let iso = Isolation::new("gate");
    let clip = |name: &str, w: usize, h: usize, frames: usize| {
        let path = iso.path(name);
        let bytes: Vec<u8> = (0..w * h * 3 * frames).map(|i| (i % 251) as u8).collect();
        std::fs::write(&path, bytes).unwrap();
        path
    };
    let quick = clip("quick.bgr", 320, 180, 5);
    let slow = clip("slow.bgr", 1280, 720, 60);
    const FRAMES: u64 = 40;
    let config = |camera: &str, path: &std::path::Path, (w, h): (u32, u32), tracking: bool| {
        let csv = iso.path(&format!("{camera}.csv"));
        let text = format!(
            "camera = \"{camera}\"\nbudget_us = 40000\n[source]\nuri = \"raw:{}\"\nwidth = {w}\nheight = {h}\nfps = 25\nframes = {FRAMES}\n[control]\ninverse_model = \"hand\"\nmode = \"flow\"\n[tracking]\nenabled = {tracking}\n[camera_head]\nreport_interval_secs = 0.0\nlatency_csv = \"{}\"\n",
            path.display(),
            csv.display()
        );
        (iso.config(&format!("{camera}.toml"), &text), csv)
    };
    let (a, a_csv) = config("gatea", &quick, (320, 180), false);
    let (b, b_csv) = config("gateb", &slow, (1280, 720), true);
    let report = iso.path("report.json");
    let out = iso
        .command(&bin("pitchcam"))
        .arg("run")
        .args(["--config".as_ref(), a.as_os_str()])
        .args(["--config".as_ref(), b.as_os_str()])
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let r = json(&report);
    let held = |camera: &str| {
        let c = r["cameras"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["camera"] == camera)
            .unwrap_or_else(|| panic!("no camera {camera}: {r}"));
        let report = &c["report"];
        assert_eq!(report["frames"]["published"], FRAMES, "{camera}: {report}");
        assert_eq!(report["frames"]["unaccounted"], 0, "{camera}: {report}");
        report["held_at_start_ms"]
            .as_f64()
            .unwrap_or_else(|| panic!("{camera}: not held at the start gate: {report}"))
    };
    let (held_a, held_b) = (held("gatea"), held("gateb"));
    let apart_ms = first_capture_ns(&a_csv).abs_diff(first_capture_ns(&b_csv)) as f64 / 1e6;
    eprintln!("first frames {apart_ms:.1} ms apart; held {held_a:.1} and {held_b:.1} ms");
    assert!(
        apart_ms < 40.0,
        "first frames {apart_ms:.1} ms apart (held {held_a:.1} and {held_b:.1} ms)"
    );
    assert!(
        held_a > held_b + 20.0,
        "the quicker camera waits for the slower one: held {held_a:.1} and {held_b:.1} ms"
    );
    assert!(
        stderr(&out).contains("every camera is ready: go"),
        "{}",
        stderr(&out)
    );
}
