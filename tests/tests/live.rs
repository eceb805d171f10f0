//! Live sources set the pace: an ffmpeg sender streams MPEG-TS over UDP in real time while
//! both cores are kept busy, and the pipeline reads it as it comes, stamping each frame with
//! the stream's own clock. Real processes, real iceoryx2, real FFmpeg.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use std::process::{Child, Command, Stdio};
use std::time::Duration;

use pitchcam_tests::{Isolation, exclusive, json, stderr};

/// CLOCK_MONOTONIC now, ns: the clock every capture time is on.
fn monotonic_ns() -> u64 {
    let t = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC).unwrap();
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

fn free_udp_port() -> u16 {
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    socket.local_addr().unwrap().port()
}

/// An H.264 stream at 50 fps over UDP (MPEG-TS), in real time, for `secs`.
fn send(port: u16, size: &str, secs: u32) -> Child {
    pitchcam_tests::send_udp_stream(
        &format!("testsrc2=size={size}:rate=50"),
        secs,
        &["-preset", "ultrafast", "-tune", "zerolatency", "-g", "50"],
        &format!("udp://127.0.0.1:{port}?pkt_size=1316"),
    )
}

/// Two busy loops, one a core, killed when dropped.
struct Load(Vec<Child>);

impl Load {
    fn both_cores() -> Self {
        Self(
            (0..2)
                .map(|_| {
                    Command::new("sh")
                        .args(["-c", "while :; do :; done"])
                        .spawn()
                        .unwrap()
                })
                .collect(),
        )
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn live_config(camera: &str, port: u16) -> String {
    format!(
        "camera = \"{camera}\"\nbudget_us = 20000\n[source]\nuri = \"udp://127.0.0.1:{port}\"\nopen_timeout_secs = 2.0\nreopen_attempts = 0\n[tracking]\nenabled = false\n[camera_head]\nreport_interval_secs = 0.0\n"
    )
}

/// One row of the latency log: sequence, frame age at publish (us), source queue (us).
#[derive(Debug, Clone, Copy)]
struct Row {
    sequence: u64,
    capture_ns: u64,
    frame_age_us: f64,
}

fn rows(csv: &std::path::Path) -> Vec<Row> {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (seq, cap, age) = (at("sequence"), at("capture_ns"), at("frame_age_us"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Row {
                sequence: f[seq].parse().unwrap(),
                capture_ns: f[cap].parse().unwrap(),
                frame_age_us: f[age].parse().unwrap(),
            }
        })
        .collect()
}

fn percentile(mut v: Vec<f64>, p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// A 60 s stream under load: the frame age (publish minus the stream-clock capture) stays
/// under two frame intervals at p99, and the last frame is published within 0.2 s of the
/// sender's last, whether the announced rate is right or given wrongly.
fn loaded_stream(camera: &str, extra_args: &[&str]) {
    let _one = exclusive();
    let iso = Isolation::new(camera);
    let port = free_udp_port();
    let config = iso.config("live.toml", &live_config(camera, port));
    let (mut command, report, csv) = iso.pipeline(&config);
    let run = command
        .args(extra_args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let load = Load::both_cores();
    let mut sender = send(port, "1280x720", 60);
    sender.wait().unwrap();
    let sender_done_ns = monotonic_ns();
    drop(load);
    let output = run.wait_with_output().unwrap();
    let err = stderr(&output);
    let r = json(&report);
    let rows = rows(&csv);
    // The stream is read at its own pace: the grabber publishes nearly every frame the sender
    // sent (3000; the first keyframe may come up to a second after the start).
    let published = r["frames"]["published"].as_u64().unwrap();
    assert!(
        published >= 2700,
        "{published} frames published: {r}\n{err}"
    );
    // How many of them reach a command is the machine's speed: with both cores busy, vision
    // gets a share of them and takes the newest frame each time, counting what it skipped
    // (`unaccounted` below). A quarter is a floor that a stalled worker would not reach;
    // the share itself (about half on this VM) is not the point of the test.
    assert!(
        rows.len() as u64 > published / 4,
        "{} of {published} frames commanded: {r}\n{err}",
        rows.len()
    );
    assert_eq!(
        rows.len() as u64,
        r["frames"]["commands_received"].as_u64().unwrap(),
        "{r}"
    );
    let ages: Vec<f64> = rows.iter().map(|r| r.frame_age_us).collect();
    let p50 = percentile(ages.clone(), 0.5);
    let p99 = percentile(ages, 0.99);
    eprintln!(
        "{camera}: {} frames commanded, frame age p50 {p50:.0} us, p99 {p99:.0} us; dropped at source {}, missing {}",
        rows.len(),
        r["frames"]["dropped_at_source"],
        r["frames"]["missing_in_stream"]
    );
    assert!(p99 < 40_000.0, "frame age p99 {p99} us: {r}");
    // The last frame commanded was captured (on the stream's clock) just before the sender
    // stopped: no backlog was left to work through after it.
    let last = rows.iter().max_by_key(|r| r.sequence).unwrap();
    let last_published_ns = last.capture_ns + (last.frame_age_us * 1000.0) as u64;
    let behind_s = (sender_done_ns as f64 - last_published_ns as f64) / 1e9;
    assert!(
        behind_s.abs() < 0.2,
        "the last frame was published {behind_s} s before the sender's end: {r}"
    );
    // The source's row adds up, and the stream's end was the run's (silence, with no
    // reopen: the run fails, as a stall does).
    let source = &r["stages"][0];
    assert_eq!(source["stage"], "source", "{r}");
    assert_eq!(
        source["input"].as_u64().unwrap(),
        r["frames"]["published"].as_u64().unwrap()
            + r["frames"]["dropped_at_source"].as_u64().unwrap(),
        "{r}"
    );
    assert_eq!(r["frames"]["unaccounted"], 0, "{r}");
}

#[test]
fn a_loaded_live_stream_is_read_at_its_own_pace() {
    loaded_stream("live50", &[]);
}

#[test]
fn a_live_stream_announced_at_the_wrong_rate_leaves_no_backlog() {
    loaded_stream("live25", &["--fps", "25"]);
}

/// A grabber stopped for a second drains to the newest frame: it counts the frames it
/// dropped, and within five frames its frames are as young as before (of the 50 after, at
/// most 5 older than the p99 before or 20 ms; of all after, the p95).
#[test]
fn a_stalled_grabber_drains_to_the_newest_frame() {
    let _one = exclusive();
    let iso = Isolation::new("livestall");
    let port = free_udp_port();
    let config = iso.config("live.toml", &live_config("livestall", port));
    let (run, report, csv) = iso.spawn_pipeline(&config);
    std::thread::sleep(Duration::from_millis(500));
    let mut sender = send(port, "640x360", 12);
    let grabber = iso
        .find_process("pitchcam-grabber", None, Duration::from_secs(10))
        .expect("no grabber");
    std::thread::sleep(Duration::from_secs(5));
    let pid = nix::unistd::Pid::from_raw(grabber);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGSTOP).unwrap();
    let stopped_ns = monotonic_ns();
    std::thread::sleep(Duration::from_secs(1));
    let resumed_ns = monotonic_ns();
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGCONT).unwrap();
    sender.wait().unwrap();
    let output = run.wait_with_output().unwrap();
    let err = stderr(&output);
    let r = json(&report);
    let rows = rows(&csv);
    let published_ns = |row: &Row| row.capture_ns + (row.frame_age_us * 1000.0) as u64;
    let before: Vec<f64> = rows
        .iter()
        .filter(|row| published_ns(row) < stopped_ns)
        .map(|row| row.frame_age_us)
        .collect();
    let normal = percentile(before, 0.99);
    let after: Vec<&Row> = rows
        .iter()
        .filter(|row| published_ns(row) > resumed_ns)
        .collect();
    assert!(after.len() > 200, "{r}\n{err}");
    let first = after[0].sequence;
    let young = normal.max(20_000.0);
    // Five frames on (by sequence), frames are back to the age frames had before. A backlog
    // left undrained would make the next 50 frames all late (a second old at first, younger
    // as it is worked through); the machine's own jitter makes a few late anywhere in the
    // run, which the before's p99 does not always catch in its 250 frames.
    let window: Vec<&&Row> = after
        .iter()
        .filter(|row| (first + 5..first + 55).contains(&row.sequence))
        .collect();
    let late: Vec<&&&Row> = window
        .iter()
        .filter(|row| row.frame_age_us > young)
        .collect();
    assert!(
        window.len() >= 40 && late.len() <= 5,
        "normal p99 {normal} us; late among the 50 frames after the stall: {late:?}"
    );
    let settled: Vec<f64> = after
        .iter()
        .filter(|row| row.sequence >= first + 5)
        .map(|row| row.frame_age_us)
        .collect();
    let p95 = percentile(settled, 0.95);
    assert!(
        p95 <= young,
        "normal p99 {normal} us; after the stall p95 {p95} us"
    );
    let dropped = r["frames"]["dropped_at_source"].as_u64().unwrap();
    let missing = r["frames"]["missing_in_stream"].as_u64().unwrap();
    eprintln!(
        "stalled grabber: dropped at source {dropped}, missing in stream {missing}, first frames after: {:?}",
        &after[..6.min(after.len())]
    );
    // The second's 50 frames went: dropped by the grabber, or lost before it when they did
    // not fit in the socket's buffer, each counted apart.
    assert!(dropped + missing >= 40, "{r}");
    assert!(dropped >= 5, "{r}");
}

/// A stream its source closes has ended (an SRT sender that finishes its clip): the run ends
/// with it, exit 0, every frame it published commanded or counted.
#[test]
fn a_stream_that_ends_ends_the_run_cleanly() {
    let _one = exclusive();
    let iso = Isolation::new("liveend");
    let port = free_udp_port();
    let clip = iso.path("clip.ts");
    let status = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-f", "lavfi", "-i"])
        .arg("testsrc2=size=640x360:rate=25")
        .args([
            "-t", "4", "-pix_fmt", "yuv420p", "-c:v", "libx264", "-g", "25",
        ])
        .args(["-f", "mpegts", "-y"])
        .arg(&clip)
        .status()
        .unwrap();
    assert!(status.success());
    let mut sender = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-re", "-i"])
        .arg(&clip)
        .args(["-c", "copy", "-f", "mpegts"])
        .arg(format!("srt://127.0.0.1:{port}?mode=listener"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let config = iso.config(
        "end.toml",
        &live_config("liveend", port).replace(
            &format!("udp://127.0.0.1:{port}"),
            &format!("srt://127.0.0.1:{port}?mode=caller"),
        ),
    );
    let (mut command, report, _) = iso.pipeline(&config);
    let output = command.stdout(Stdio::null()).output().unwrap();
    sender.wait().unwrap();
    let err = stderr(&output);
    let r = json(&report);
    assert_eq!(output.status.code(), Some(0), "{r}\n{err}");
    assert!(
        err.contains("the stream ended: its source closed it"),
        "{err}"
    );
    assert!(r["frames"]["published"].as_u64().unwrap() > 50, "{r}");
    assert_eq!(r["frames"]["unaccounted"], 0, "{r}");
    assert_eq!(r["outcome"], "ok", "{r}");
}

/// A stream that changes its frame size mid-run (its sender restarted at 1920x1080 on the
/// same address) keeps running: the grabber opens it again at the jump of its presentation
/// times and rescales its frames to the size it publishes, instead of converting them at
/// the old size (OpenCV's FFmpeg backend then fails every frame, "Slice parameters ... are
/// invalid", and publishes the last good picture again and again).
#[test]
fn a_stream_that_changes_its_frame_size_keeps_running() {
    let _one = exclusive();
    let iso = Isolation::new("livesize");
    let port = free_udp_port();
    let config = iso.config("live.toml", &live_config("livesize", port));
    let (run, report, csv) = iso.spawn_pipeline(&config);
    std::thread::sleep(Duration::from_millis(500));
    let mut small = send(port, "1280x720", 5);
    small.wait().unwrap();
    let changed_ns = monotonic_ns();
    let mut large = send(port, "1920x1080", 6);
    large.wait().unwrap();
    let output = run.wait_with_output().unwrap();
    let err = stderr(&output);
    let r = json(&report);
    assert!(
        !err.contains("Slice parameters"),
        "frames converted at the old size:\n{err}"
    );
    assert_eq!(r["faults"]["source_discontinuity_reopens"], 1, "{r}\n{err}");
    assert_eq!(r["faults"]["source_format_changes"], 1, "{r}\n{err}");
    assert_eq!(r["width"], 1280, "{r}");
    // The larger stream's frames were published and commanded: 6 s at 50 fps, less what
    // the reopen took (FFmpeg probes the new stream for about a second) and the backlog
    // the probe left, drained, and what a 2-core machine drops decoding 1080p50 and scaling
    // it: 110 and 145 frames were left in two runs here.
    let after = rows(&csv)
        .iter()
        .filter(|row| row.capture_ns > changed_ns)
        .count();
    assert!(after > 60, "{after} frames after the change: {r}\n{err}");
    assert_eq!(r["frames"]["unaccounted"], 0, "{r}");
    eprintln!(
        "changing stream: {after} frames commanded after the change to 1920x1080 (of 300 sent); {} published",
        r["frames"]["published"]
    );
}
