//! Bad input exits non-zero with a message naming the problem.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot read its own output should fail loudly

use pitchcam_tests::{Isolation, bin, sim_config, stderr};

fn run_with(iso: &Isolation, config_text: &str, extra: &[&str]) -> (Option<i32>, String) {
    let config = iso.config("bad.toml", config_text);
    let output = iso
        .command(&bin("pitchcam"))
        .args(["run", "--config"])
        .arg(&config)
        .args(extra)
        .output()
        .unwrap();
    (output.status.code(), stderr(&output))
}

#[test]
fn a_missing_video_file_is_named() {
    let iso = Isolation::new("missing");
    let missing = iso.path("no-such-clip.mp4");
    let source = format!("file:{}", missing.display());
    let (code, err) = run_with(
        &iso,
        &sim_config("missing", 640, 360, 25.0, 10),
        &["--source", &source],
    );
    assert_ne!(code, Some(0));
    assert!(
        err.contains("not found") && err.contains("no-such-clip.mp4"),
        "{err}"
    );
    assert!(iso.leftovers().is_empty(), "{:?}", iso.leftovers());
}

#[test]
fn a_corrupt_video_file_is_named() {
    let iso = Isolation::new("corrupt");
    let corrupt = iso.path("corrupt.mp4");
    let noise: Vec<u8> = (0..200_000u32)
        .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
        .collect();
    std::fs::write(&corrupt, noise).unwrap();
    let source = format!("file:{}", corrupt.display());
    let (code, err) = run_with(
        &iso,
        &sim_config("corrupt", 640, 360, 25.0, 10),
        &["--source", &source],
    );
    assert_ne!(code, Some(0));
    assert!(err.contains("corrupt.mp4"), "{err}");
    assert!(iso.leftovers().is_empty(), "{:?}", iso.leftovers());
}

#[test]
fn an_unknown_source_is_refused() {
    let iso = Isolation::new("unknown");
    let (code, err) = run_with(
        &iso,
        &sim_config("unknown", 640, 360, 25.0, 10),
        &["--source", "webcam0"],
    );
    assert_eq!(code, Some(2));
    assert!(
        err.contains("unknown source") && err.contains("webcam0"),
        "{err}"
    );
}

#[test]
fn a_config_value_of_the_wrong_type_is_named() {
    let iso = Isolation::new("wrongtype");
    let text = sim_config("wrongtype", 640, 360, 25.0, 10).replace("fps = 25", "fps = \"fast\"");
    let (code, err) = run_with(&iso, &text, &[]);
    assert_eq!(code, Some(2));
    assert!(err.contains("fps") && err.contains("invalid type"), "{err}");
}

#[test]
fn an_unknown_config_key_is_named() {
    let iso = Isolation::new("unknownkey");
    let text = sim_config("unknownkey", 640, 360, 25.0, 10)
        .replace("[source]", "[source]\nframe_rate = 25");
    let (code, err) = run_with(&iso, &text, &[]);
    assert_eq!(code, Some(2));
    assert!(err.contains("frame_rate"), "{err}");
}

#[test]
fn a_missing_config_file_is_named() {
    let iso = Isolation::new("noconfig");
    let output = iso
        .command(&bin("pitchcam"))
        .args(["run", "--config", "/no/such/pitchcam.toml"])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("/no/such/pitchcam.toml"),
        "{}",
        stderr(&output)
    );
}

/// A faststart mp4 (its index at the front, so it declares every frame) cut in half, as a
/// copy that broke off would be.
fn half_written_mp4(iso: &Isolation) -> std::path::PathBuf {
    let full = iso.path("full.mp4");
    let status = std::process::Command::new("ffmpeg")
        .args(["-loglevel", "error", "-f", "lavfi", "-i"])
        .arg("testsrc=size=320x180:rate=25")
        .args(["-frames:v", "150", "-pix_fmt", "yuv420p", "-c:v", "libx264"])
        .args(["-movflags", "+faststart", "-y"])
        .arg(&full)
        .status()
        .unwrap();
    assert!(status.success(), "ffmpeg failed");
    let bytes = std::fs::read(&full).unwrap();
    let half = iso.path("half.mp4");
    std::fs::write(&half, &bytes[..bytes.len() / 2]).unwrap();
    half
}

/// Either decoder: the damaged samples past the cut are skipped to the file's end, which is
/// then found short of what the container declares.
#[test]
fn a_half_written_video_is_reported_truncated_with_the_frame_it_stopped_at() {
    let _one = pitchcam_tests::exclusive();
    let iso = Isolation::new("halfmp4");
    let half = half_written_mp4(&iso);
    let source = format!("file:{}", half.display());
    for decoder in ["opencv", "direct"] {
        let report = iso.path(&format!("report-{decoder}.json"));
        let config = sim_config("halfmp4", 640, 360, 25.0, 1000)
            .replace("frames = 1000\n", "")
            .replace(
                "uri = \"sim\"\n",
                &format!("uri = \"{source}\"\ndecoder = \"{decoder}\"\n"),
            );
        let (code, err) = run_with(&iso, &config, &["--report", report.to_str().unwrap()]);
        assert_eq!(code, Some(4), "{decoder}: the source failed: {err}");
        let frames = pitchcam_tests::json(&report)["frames"]["published"]
            .as_u64()
            .unwrap();
        assert!(
            (20..140).contains(&frames),
            "{decoder}: published {frames}: {err}"
        );
        assert!(
            err.contains(&format!(
                "video {} is truncated: it ended at frame {frames}, its container declares 150 frames",
                half.display()
            )),
            "{decoder}: {err}"
        );
        assert_eq!(
            pitchcam_tests::json(&report)["outcome"],
            "failed",
            "{decoder}"
        );
    }
}

#[test]
fn a_complete_video_is_not_taken_for_a_truncated_one() {
    let _one = pitchcam_tests::exclusive();
    let iso = Isolation::new("fullmp4");
    half_written_mp4(&iso);
    let source = format!("file:{}", iso.path("full.mp4").display());
    let report = iso.path("report.json");
    let (code, err) = run_with(
        &iso,
        &sim_config("fullmp4", 640, 360, 25.0, 1000).replace("frames = 1000\n", ""),
        &["--source", &source, "--report", report.to_str().unwrap()],
    );
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(
        pitchcam_tests::json(&report)["frames"]["published"],
        150,
        "{err}"
    );
}

#[test]
fn a_refused_stream_says_so() {
    let iso = Isolation::new("refused");
    // Nothing listens on a port just closed.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let url = format!("rtsp://127.0.0.1:{port}/live");
    let started = std::time::Instant::now();
    let (code, err) = run_with(
        &iso,
        &sim_config("refused", 640, 360, 25.0, 10),
        &["--source", &url],
    );
    assert_eq!(code, Some(4), "{err}");
    assert!(
        err.contains(&format!(
            "stream {url}: the connection to 127.0.0.1:{port} was refused"
        )),
        "{err}"
    );
    assert!(started.elapsed() < std::time::Duration::from_secs(5));
}

#[test]
fn a_silent_udp_stream_fails_after_the_open_timeout_naming_it() {
    let iso = Isolation::new("silent");
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = socket.local_addr().unwrap().port();
    drop(socket);
    let url = format!("udp://127.0.0.1:{port}");
    let text = sim_config("silent", 640, 360, 25.0, 10)
        .replace("[source]\n", "[source]\nopen_timeout_secs = 1.5\n");
    let started = std::time::Instant::now();
    let (code, err) = run_with(&iso, &text, &["--source", &url]);
    let took = started.elapsed().as_secs_f64();
    assert_eq!(code, Some(4), "{err}");
    assert!(
        err.contains(&format!(
            "stream {url}: no frame within 1.5 s (source.open_timeout_secs)"
        )),
        "{err}"
    );
    // Within the timeout (and the process start), not the supervisor's 15 s ready timeout.
    assert!((1.3..6.0).contains(&took), "failed after {took} s: {err}");
}

/// Sends an H.264 test stream over UDP (MPEG-TS) for `secs` seconds, in real time.
fn send_udp(port: u16, secs: u32) -> std::process::Child {
    pitchcam_tests::send_udp_stream(
        "testsrc=size=320x180:rate=25",
        secs,
        &["-g", "12", "-tune", "zerolatency"],
        &format!("udp://127.0.0.1:{port}"),
    )
}

#[test]
fn a_stream_that_stalls_is_reopened_counted_and_its_end_told() {
    let _one = pitchcam_tests::exclusive();
    let iso = Isolation::new("stall");
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = socket.local_addr().unwrap().port();
    drop(socket);
    let text = sim_config("stall", 640, 360, 25.0, 10)
        .replace("frames = 10\n", "")
        .replace(
            "[source]\n",
            "[source]\nopen_timeout_secs = 1.5\nreopen_attempts = 2\nreopen_backoff_secs = 0.2\n",
        );
    let config = iso.config("stall.toml", &text);
    let url = format!("udp://127.0.0.1:{port}");
    let report = iso.path("report.json");
    // Three seconds of stream, 2.5 s of silence (longer than the 1.5 s read timeout), three
    // seconds more.
    let sender = std::thread::spawn(move || {
        send_udp(port, 3).wait().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(2500));
        send_udp(port, 3).wait().unwrap();
    });
    std::thread::sleep(std::time::Duration::from_millis(200));
    let output = iso
        .command(&bin("pitchcam"))
        .args(["run", "--config"])
        .arg(&config)
        .args(["--source", &url, "--report"])
        .arg(&report)
        .output()
        .unwrap();
    sender.join().unwrap();
    let err = stderr(&output);
    let r = pitchcam_tests::json(&report);
    // The stall was a reopen, logged and counted, and the frames of the second burst came.
    assert!(
        r["faults"]["source_reopens"].as_u64().unwrap() >= 1,
        "{r}\n{err}"
    );
    assert!(err.contains("stream stalled; opening it again"), "{err}");
    // Both bursts came from the source (each opening's probe leaves a backlog, which the
    // grabber drops to catch up with the stream: counted, not published).
    let published = r["frames"]["published"].as_u64().unwrap();
    let dropped = r["frames"]["dropped_at_source"].as_u64().unwrap();
    // More than one burst holds (75 frames): the second one came.
    assert!(published + dropped > 75, "only the first burst came: {r}");
    assert!(published > 50, "{r}");
    // When it stopped for good, the run says so.
    assert!(
        err.contains(&format!("stream {url} stopped at frame {published}")),
        "{err}"
    );
    assert_eq!(output.status.code(), Some(4), "{err}");
    assert_eq!(r["frames"]["unaccounted"], 0, "{r}");
}

/// A worker whose standard error is gone (its supervisor died, and the pipe with it) still
/// exits with its own code, here the bad configuration's, instead of panicking (101) when it
/// writes its error.
#[test]
fn a_worker_with_its_stderr_closed_exits_with_its_code_not_a_panic() {
    let iso = Isolation::new("nostderr");
    let config = iso.config(
        "bad.toml",
        &sim_config("nostderr", 640, 360, 25.0, 10).replace("fps = 25", "fps = -1"),
    );
    for binary in [
        "pitchcam-grabber",
        "pitchcam-vision",
        "pitchcam-control",
        "pitchcam-camera",
    ] {
        let mut child = iso
            .command(&bin(binary))
            .arg("--config")
            .arg(&config)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // The reading end goes away before the worker writes anything.
        drop(child.stderr.take());
        let status = child.wait().unwrap();
        assert_eq!(status.code(), Some(2), "{binary}: {status:?}");
    }
}
