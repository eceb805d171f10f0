//! The real binaries as processes, over real iceoryx2 services, on the simulator and on a
//! video file made by ffmpeg.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot read its own output should fail loudly

use std::process::Stdio;
use std::time::Duration;

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pitchcam_tests::{Isolation, bin, csv_sequences, json, sim_config, stderr, stdout};

const REPORT_KEYS: [&str; 11] = [
    "outcome",
    "exit_code",
    "stages",
    "faults",
    "frames",
    "budget_us",
    "latency_us",
    "width",
    "height",
    "fps",
    "processes",
];
const FRAME_KEYS: [&str; 8] = [
    "published",
    "features",
    "commands",
    "skipped",
    "rejected",
    "lost",
    "never_commanded",
    "over_budget",
];
const PERCENTILES: [&str; 5] = ["p50", "p90", "p99", "p999", "max"];

fn assert_report_shape(report: &serde_json::Value) {
    for key in REPORT_KEYS {
        assert!(report.get(key).is_some(), "report lacks {key}: {report}");
    }
    for key in FRAME_KEYS {
        assert!(
            report["frames"][key].is_u64(),
            "report.frames lacks {key}: {report}"
        );
    }
    for stage in ["capture_to_features", "capture_to_command"] {
        for p in PERCENTILES {
            assert!(
                report["latency_us"][stage][p].is_number(),
                "report.latency_us.{stage} lacks {p}: {report}"
            );
        }
    }
    let processes = report["processes"].as_array().unwrap();
    // The robot's vision worker runs only when the head renders its view.
    let mut names: Vec<&str> = processes
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .filter(|name| *name != "pitchcam-vision@robot")
        .collect();
    names.sort_unstable();
    assert_eq!(
        names,
        [
            "pitchcam-camera",
            "pitchcam-control",
            "pitchcam-grabber",
            "pitchcam-tracking",
            "pitchcam-vision"
        ]
    );
    for p in processes {
        assert!(p["pid"].as_u64().unwrap() > 0);
        assert_eq!(p["exit"], "ok", "{p}");
    }
}

/// No frame is lost or skipped: every published frame produced features and a command, in
/// order. Vision at these sizes takes a few milliseconds of the 40 ms between frames, so it
/// has no reason to skip one.
fn assert_every_frame_reached_the_camera(
    report: &serde_json::Value,
    csv: &std::path::Path,
    frames: u64,
) {
    let f = &report["frames"];
    assert_eq!(f["published"], frames, "{report}");
    let features = f["features"].as_u64().unwrap();
    let skipped = f["skipped"].as_u64().unwrap();
    assert_eq!(
        features + skipped,
        frames,
        "every frame processed or counted as skipped: {report}"
    );
    assert_eq!(skipped, 0, "no frame skipped: {report}");
    assert_eq!(f["lost"], 0, "{report}");
    assert_eq!(f["unaccounted"], 0, "{report}");
    assert_eq!(
        f["rejected"], 0,
        "no frame of the source is malformed: {report}"
    );
    assert_eq!(f["commands"], features, "{report}");
    assert_eq!(f["commands_received"], features, "{report}");
    for stage in [
        "produce",
        "grab",
        "frame_transport",
        "vision",
        "control",
        "command_transport",
    ] {
        assert_eq!(
            report["latency_us"]["stages"][stage]["count"], features,
            "one {stage} sample per command: {report}"
        );
    }
    let sequences = csv_sequences(csv);
    assert_eq!(sequences.len() as u64, features);
    assert!(
        sequences.windows(2).all(|w| w[0] < w[1]),
        "commands arrive in frame order"
    );
    assert!(sequences.iter().all(|&s| s < frames));
    // The latency adds up: a command comes after its features, which come after vision's
    // work on the frame; the median is within the budget.
    let latency = &report["latency_us"];
    let p50 = |v: &serde_json::Value| v["p50"].as_f64().unwrap();
    let to_command = p50(&latency["capture_to_command"]);
    let to_features = p50(&latency["capture_to_features"]);
    let vision = p50(&latency["stages"]["vision"]);
    assert_eq!(latency["capture_to_command"]["count"], features, "{report}");
    assert!(to_command > to_features && to_features > vision, "{report}");
    let budget = report["budget_us"].as_f64().unwrap();
    assert!(to_command < budget, "{report}");
    let late = f["late_commands"].as_u64().unwrap();
    assert_eq!(f["over_budget"].as_u64().unwrap(), late, "{report}");
    let share = f["within_budget_share"].as_f64().unwrap();
    assert!(
        (share - (features - late) as f64 / frames as f64).abs() < 1e-3,
        "{report}"
    );
}

#[test]
fn sim_pipeline_turns_every_frame_into_a_command() {
    let _one_at_a_time = pitchcam_tests::exclusive();
    let iso = Isolation::new("sim");
    let config = iso.config("sim.toml", &sim_config("simtest", 640, 360, 25.0, 300));
    let (mut command, report_path, csv) = iso.pipeline(&config);
    let output = command.output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        stdout(&output).contains("capture -> command"),
        "prints the latency table: {}",
        stdout(&output)
    );
    let report = json(&report_path);
    assert_report_shape(&report);
    assert_eq!(
        (report["width"].as_u64(), report["height"].as_u64()),
        (Some(640), Some(360))
    );
    assert_every_frame_reached_the_camera(&report, &csv, 300);
    assert_eq!(
        iso.all_leftovers(),
        Vec::<std::path::PathBuf>::new(),
        "shared-memory files left behind"
    );
}

/// A 640x360, 25 fps H.264 clip of `seconds`, made by ffmpeg.
fn ffmpeg_clip(iso: &Isolation, seconds: u32) -> std::path::PathBuf {
    let clip = iso.path("clip.mp4");
    let ffmpeg = std::process::Command::new("ffmpeg")
        .args([
            "-loglevel",
            "error",
            "-f",
            "lavfi",
            "-i",
            "testsrc2=size=640x360:rate=25",
        ])
        .args([
            "-t",
            &seconds.to_string(),
            "-c:v",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            "-y",
        ])
        .arg(&clip)
        .output()
        .unwrap();
    assert!(ffmpeg.status.success(), "ffmpeg: {}", stderr(&ffmpeg));
    clip
}

#[test]
fn file_pipeline_turns_every_frame_of_an_ffmpeg_clip_into_a_command() {
    file_pipeline("opencv", "decoder = \"opencv\"");
}

#[test]
fn a_file_decoded_straight_into_the_sample_turns_every_frame_into_a_command() {
    file_pipeline("direct", "decoder = \"direct\"");
}

#[test]
fn a_file_decoded_straight_into_nv12_turns_every_frame_into_a_command() {
    file_pipeline(
        "directnv12",
        "decoder = \"direct\"\npixel_format = \"source\"",
    );
}

/// A 100-frame clip through a whole pipeline with `source` lines added (its decoder).
fn file_pipeline(name: &str, source: &str) {
    let _one_at_a_time = pitchcam_tests::exclusive();
    let iso = Isolation::new(&format!("file{name}"));
    // 4 s at 25 fps: exactly 100 frames.
    let clip = ffmpeg_clip(&iso, 4);
    let config = iso.config(
        "file.toml",
        &format!("camera = \"filetest\"\nbudget_us = 20000\n[source]\nuri = \"file:{}\"\n{source}\n[camera_head]\nreport_interval_secs = 0.0\n", clip.display()),
    );
    let (mut command, report_path, csv) = iso.pipeline(&config);
    let output = command.output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let report = json(&report_path);
    assert_report_shape(&report);
    assert_eq!(report["fps"], 25.0);
    assert_eq!(
        (report["width"].as_u64(), report["height"].as_u64()),
        (Some(640), Some(360))
    );
    assert_every_frame_reached_the_camera(&report, &csv, 100);
    assert_eq!(
        iso.all_leftovers(),
        Vec::<std::path::PathBuf>::new(),
        "shared-memory files left behind"
    );
}

#[test]
fn a_video_named_on_the_command_line_keeps_its_own_size_and_rate() {
    let _one_at_a_time = pitchcam_tests::exclusive();
    let iso = Isolation::new("override");
    let clip = ffmpeg_clip(&iso, 2);
    // The configuration is the simulator's, at 1280x720 and 50 fps.
    let config = iso.config(
        "sim.toml",
        &sim_config("overridetest", 1280, 720, 50.0, 1000),
    );
    let (mut command, report_path, _) = iso.pipeline(&config);
    let output = command
        .arg("--source")
        .arg(format!("file:{}", clip.display()))
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let report = json(&report_path);
    assert_eq!(
        (report["width"].as_u64(), report["height"].as_u64()),
        (Some(640), Some(360)),
        "{report}"
    );
    assert_eq!(report["fps"], 25.0, "{report}");
    assert_eq!(report["frames"]["published"], 50, "{report}");
}

#[test]
fn a_camera_attached_mid_run_gets_commands_and_detaching_it_leaves_the_pipeline_running() {
    let _one_at_a_time = pitchcam_tests::exclusive();
    let iso = Isolation::new("attach");
    // 12 s of frames at 25 fps: the second camera comes and goes in the middle.
    let config = iso.config(
        "attach.toml",
        &sim_config("attachtest", 640, 360, 25.0, 300),
    );
    let (mut command, report_path, csv) = iso.pipeline(&config);
    let pipeline = command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    let attached_stats = iso.path("attached.json");
    let attached = iso
        .command(&bin("pitchcam-camera"))
        .arg("--config")
        .arg(&config)
        .arg("--stats")
        .arg(&attached_stats)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    kill(Pid::from_raw(attached.id() as i32), Signal::SIGTERM).unwrap();
    let detached = attached.wait_with_output().unwrap();
    assert!(detached.status.success(), "{}", stderr(&detached));
    let stats = json(&attached_stats);
    let received = stats["received"].as_u64().unwrap();
    // 3 s at 25 fps is 75 commands, less the camera's start: every command from the first it
    // got to the last, none missed.
    let (first, last) = (
        stats["first_sequence"].as_u64().unwrap(),
        stats["last_sequence"].as_u64().unwrap(),
    );
    assert_eq!(received, last - first + 1, "{stats}");
    assert_eq!(stats["skipped"], 0, "{stats}");
    assert!(
        (68..=77).contains(&received),
        "attached camera received {received}: {stats}"
    );

    let output = pipeline.wait_with_output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let report = json(&report_path);
    assert_report_shape(&report);
    assert_every_frame_reached_the_camera(&report, &csv, 300);
    assert_eq!(
        iso.all_leftovers(),
        Vec::<std::path::PathBuf>::new(),
        "shared-memory files left behind"
    );
}

#[test]
fn the_camera_process_renders_the_robots_view_off_the_command_path() {
    let _one_at_a_time = pitchcam_tests::exclusive();
    let iso = Isolation::new("view");
    let text = sim_config("viewrun", 320, 180, 25.0, 100).replace(
        "[camera_head]",
        "[camera_head]\nrender_view = true\nview_camera = \"viewrun-robot\"",
    );
    let config = iso.config("view.toml", &text);
    let (mut command, report_path, _) = iso.pipeline(&config);
    let output = command.output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let report = json(&report_path);
    assert_report_shape(&report);
    let received = report["frames"]["commands_received"].as_u64().unwrap();
    assert!(received > 90, "{report}");
    // Every command's pose was rendered, or superseded by a newer one before the view's
    // thread got to it.
    let f = &report["frames"];
    let views = f["robot_views"].as_u64().unwrap();
    assert_eq!(
        views + f["robot_views_superseded"].as_u64().unwrap(),
        received,
        "{report}"
    );
    assert!(views > received / 2, "{report}");
    // A second vision worker processed every view, or counted it as skipped.
    assert_eq!(
        f["robot_features"].as_u64().unwrap() + f["robot_skipped"].as_u64().unwrap(),
        views,
        "{report}"
    );
    assert!(
        report["processes"]
            .as_array()
            .unwrap()
            .iter()
            .any(|p| p["name"] == "pitchcam-vision@robot" && p["exit"] == "ok"),
        "{report}"
    );
    assert_eq!(
        iso.all_leftovers(),
        Vec::<std::path::PathBuf>::new(),
        "shared-memory files left behind"
    );
}

/// A pipeline killed while a process made one of its services leaves that service half-made
/// (iceoryx2 writes its configuration locked and makes it read-only when done), and every
/// later open of it waits and is refused (`HangsInCreation`). The next run under the prefix
/// starts anyway, and leaves no file behind: with no process left under the prefix, the
/// supervisor clears it first.
#[test]
fn a_service_left_half_made_by_a_killed_pipeline_does_not_stop_the_next_run() {
    use std::os::unix::fs::PermissionsExt as _;
    let _one_at_a_time = pitchcam_tests::exclusive();
    let iso = Isolation::new("halfmade");
    let camera = pitchcam_messages::CameraId::new("halftest").unwrap();
    // The pose service's configuration file, as a process made it, left locked and stale.
    let services = std::path::Path::new("/tmp/iceoryx2/services");
    let before: Vec<_> = std::fs::read_dir(services).map_or(Vec::new(), |d| {
        d.flatten().map(|e| e.path()).collect::<Vec<_>>()
    });
    let node = pitchcam_runtime::ipc::node_with_prefix("halfmade-test", &iso.prefix).unwrap();
    let topic = pitchcam_messages::pose_topic(&node, &camera).unwrap();
    let made: Vec<_> = std::fs::read_dir(services)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            !before.contains(p)
                && p.file_name()
                    .unwrap()
                    .to_string_lossy()
                    .starts_with(&iso.prefix)
        })
        .collect();
    assert!(
        !made.is_empty(),
        "no service file under {}",
        services.display()
    );
    let kept: Vec<Vec<u8>> = made.iter().map(|p| std::fs::read(p).unwrap()).collect();
    drop(topic);
    drop(node);
    for (path, bytes) in made.iter().zip(&kept) {
        std::fs::write(path, bytes).unwrap();
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).unwrap();
        std::fs::File::open(path)
            .unwrap()
            .set_modified(std::time::SystemTime::now() - Duration::from_secs(60))
            .unwrap();
    }

    let config = iso.config("half.toml", &sim_config("halftest", 320, 180, 25.0, 50));
    let (mut command, report_path, csv) = iso.pipeline(&config);
    let output = command.output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("removed the shared-memory files of processes that died"),
        "{}",
        stderr(&output)
    );
    assert_every_frame_reached_the_camera(&json(&report_path), &csv, 50);
    assert_eq!(
        iso.all_leftovers(),
        Vec::<std::path::PathBuf>::new(),
        "shared-memory files left behind"
    );
}
