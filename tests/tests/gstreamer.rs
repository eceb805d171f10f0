//! GStreamer sources through the real pipeline: `videotestsrc` gives exactly its frames, in
//! its colours, where they belong; `filesrc ! decodebin` reads every frame of an ffmpeg clip;
//! a pipeline naming an element GStreamer lacks is refused with that element's name.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pitchcam_messages::{CameraId, frames_topic};
use pitchcam_tests::{Isolation, csv_sequences, exclusive, json, sim_config, stderr};

/// A pipeline configuration for `camera` reading `uri` at 320x240 and 25 fps.
/// These pipelines are not live (their elements make frames as fast as they are pulled):
/// the grabber's timer paces them.
fn config(camera: &str, uri: &str) -> String {
    sim_config(camera, 320, 240, 25.0, 1)
        .replace(
            "uri = \"sim\"",
            &format!("uri = {uri:?}\npace = \"timer\"\nextra_frame_readers = 1"),
        )
        .replace("frames = 1\n", "")
}

/// The SMPTE bars' colours, left to right, as (red, green, blue) on or off.
const BARS: [(bool, bool, bool); 7] = [
    (true, true, true),   // white
    (true, true, false),  // yellow
    (false, true, true),  // cyan
    (false, true, false), // green
    (true, false, true),  // magenta
    (true, false, false), // red
    (false, false, true), // blue
];

#[test]
fn a_videotestsrc_pipeline_gives_exactly_its_frames_in_its_colours() {
    let _one = exclusive();
    let iso = Isolation::new("gsttest");
    // SAFETY: this test reads the environment for iceoryx2 alone, before any node exists.
    unsafe { std::env::set_var("PITCHCAM_IPC_PREFIX", &iso.prefix) };
    const FRAMES: u64 = 60;
    let text = config(
        "gsttest",
        &format!(
            "gst:videotestsrc num-buffers={FRAMES} pattern=smpte ! video/x-raw,width=320,height=240,framerate=25/1"
        ),
    );
    let path = iso.config("gst.toml", &text);
    let node = pitchcam_runtime::ipc::node("gsttest").unwrap();
    let camera: CameraId = "gsttest".parse().unwrap();
    let frames = frames_topic(&node, &camera).unwrap().subscriber().unwrap();
    let (mut command, report, csv) = iso.pipeline(&path);
    let run = command
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Look at frames as they come (the newest each time), until the stream ends.
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut looked = 0;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(!left.is_zero(), "the stream did not end");
        frames.listener().timed_wait(|_| {}, left).unwrap();
        let Some(sample) = frames.receive_newest().unwrap() else {
            continue;
        };
        let header = *sample.user_header();
        if header.is_end_of_stream() {
            assert_eq!(
                header.stamp.sequence, FRAMES,
                "the end comes after frame {FRAMES}"
            );
            break;
        }
        assert!(header.stamp.sequence < FRAMES);
        assert_eq!((header.width, header.height), (320, 240));
        assert!(header.validate(sample.payload().len()).is_ok());
        let pixels = sample.payload();
        let stride = header.stride_bytes as usize;
        for (i, (r, g, b)) in BARS.iter().enumerate() {
            // The middle of bar i, a quarter of the way down.
            let x = (2 * i + 1) * 320 / 14;
            let at = 60 * stride + 3 * x;
            let (pb, pg, pr) = (pixels[at], pixels[at + 1], pixels[at + 2]);
            for (on, value, name) in [(r, pr, "red"), (g, pg, "green"), (b, pb, "blue")] {
                if *on {
                    assert!(value > 150, "bar {i} {name} {value}: BGR {pb},{pg},{pr}");
                } else {
                    assert!(value < 60, "bar {i} {name} {value}: BGR {pb},{pg},{pr}");
                }
            }
        }
        looked += 1;
    }
    let output = run.wait_with_output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(looked > 0, "no frame looked at");
    let r = json(&report);
    assert_eq!(r["frames"]["published"], FRAMES, "{r}");
    assert_eq!(r["frames"]["commands_received"], FRAMES, "{r}");
    assert_eq!(csv_sequences(&csv), (0..FRAMES).collect::<Vec<_>>());
    assert_eq!(r["outcome"], "ok", "{r}");
}

#[test]
fn filesrc_and_decodebin_read_every_frame_of_a_clip() {
    let _one = exclusive();
    let iso = Isolation::new("gstfile");
    let clip = iso.path("clip.mp4");
    let status = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-f", "lavfi", "-i"])
        .arg("testsrc=size=320x240:rate=25")
        .args([
            "-frames:v",
            "40",
            "-c:v",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            "-y",
        ])
        .arg(&clip)
        .status()
        .unwrap();
    assert!(status.success(), "ffmpeg failed");
    let text = config(
        "gstfile",
        &format!("gst:filesrc location={} ! decodebin", clip.display()),
    );
    let (mut command, report, csv) = iso.pipeline(&iso.config("file.toml", &text));
    let output = command.stdout(Stdio::null()).output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let r = json(&report);
    assert_eq!(r["frames"]["published"], 40, "{r}");
    assert_eq!(csv_sequences(&csv).len(), 40, "{r}");
}

#[test]
fn a_bad_pipeline_is_refused_with_the_element_gstreamer_lacks() {
    let iso = Isolation::new("gstbad");
    let text = config("gstbad", "gst:videotestsrc ! videoflipp method=1");
    let (mut command, report, _) = iso.pipeline(&iso.config("bad.toml", &text));
    let output = command.stdout(Stdio::null()).output().unwrap();
    let log = stderr(&output);
    // The grabber cannot start: the run fails at start-up (exit 4), naming the element.
    assert_eq!(output.status.code(), Some(4), "{log}");
    assert!(
        log.contains("GStreamer has no element \"videoflipp\""),
        "the error names the element: {log}"
    );
    assert!(!report.exists(), "no run, no report");
}
