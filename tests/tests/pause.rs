//! A paused worker is not a finished one: `kill -STOP`, then `kill -CONT`, must leave vision
//! running to the end of the stream, with the frames published meanwhile counted as skipped.
//! (The WaitSet reports the EINTR of the SIGCONT as an interrupt; it used to end the loop as
//! if SIGINT had come, and vision exited 0 for good in about a third of tries.)

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Stdio;
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pitchcam_tests::{Isolation, csv_sequences, json, sim_config, stderr};

/// The pid of the running `binary` of this test's pipeline, once it has started.
fn find(iso: &Isolation, binary: &str, within: Duration) -> Option<i32> {
    let deadline = Instant::now() + within;
    while Instant::now() < deadline {
        if let Some((pid, _)) = iso
            .processes()
            .into_iter()
            .find(|(_, p)| p.ends_with(binary))
        {
            return Some(pid);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    None
}

#[test]
fn a_paused_and_continued_vision_worker_runs_to_the_end_and_counts_what_it_missed() {
    let _one = pitchcam_tests::exclusive();
    let iso = Isolation::new("pause");
    let frames = 375; // 15 s at 25 fps
    let config = iso.config(
        "pause.toml",
        &sim_config("pausetest", 320, 180, 25.0, frames),
    );
    let (mut command, report_path, csv) = iso.pipeline(&config);
    let run = command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let vision = find(&iso, "/pitchcam-vision", Duration::from_secs(10)).expect("vision runs");
    std::thread::sleep(Duration::from_secs(3));
    // Three pauses of a second: each SIGCONT interrupts the WaitSet's wait.
    for _ in 0..3 {
        kill(Pid::from_raw(vision), Signal::SIGSTOP).unwrap();
        std::thread::sleep(Duration::from_secs(1));
        kill(Pid::from_raw(vision), Signal::SIGCONT).unwrap();
        std::thread::sleep(Duration::from_millis(700));
    }
    let output = run.wait_with_output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let report = json(&report_path);
    let f = &report["frames"];
    assert_eq!(f["published"], frames, "{report}");
    let features = f["features"].as_u64().unwrap();
    let skipped = f["skipped"].as_u64().unwrap();
    assert_eq!(
        features + skipped,
        frames,
        "every frame processed or skipped: {report}"
    );
    // Three seconds paused at 25 fps: about 75 frames came and went meanwhile.
    assert!(
        (60..=110).contains(&skipped),
        "the frames published while vision was paused are skipped, and only they: {report}"
    );
    let visions = report["processes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["name"] == "pitchcam-vision")
        .count();
    assert_eq!(visions, 1, "vision ran once, to the end: {report}");
    let sequences = csv_sequences(&csv);
    assert!(
        sequences.last().is_some_and(|&s| s + 5 >= frames),
        "commands until the last frames: {:?}",
        sequences.last()
    );
    // Which frames went: a run at least for each pause, every skipped frame in one, and none
    // of them commanded.
    let runs: Vec<[u64; 2]> = serde_json::from_value(f["skipped_runs"].clone()).unwrap();
    assert!(runs.len() >= 3, "a run for each pause: {runs:?}");
    let listed: u64 = runs.iter().map(|[first, last]| last - first + 1).sum();
    assert_eq!(listed, skipped, "every skipped frame listed: {runs:?}");
    let commanded: std::collections::HashSet<u64> = sequences.iter().copied().collect();
    for &[first, last] in &runs {
        assert!(
            first <= last && (first..=last).all(|s| !commanded.contains(&s)),
            "a frame of {first}-{last} was listed as skipped but commanded"
        );
    }
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(
        text.contains("skipped by vision for a newer frame: "),
        "the report says which frames went: {text}"
    );
}
